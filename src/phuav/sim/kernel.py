"""The simulator's compiled physics: one RKMK4 step on SE(3) × R^k, batched.

This is the only implementation of the closed-loop physics.  One call
advances N vehicles by ``nsub`` fixed steps of length ``h`` while the rotor
speed commands are held (the controller's zero-order hold).  The state of one
vehicle is

* the pose H^I_B on SE(3), advanced by a Runge–Kutta–Munthe-Kaas method of
  order 4 (RKMK4, Hairer–Lubich–Wanner, Geometric Numerical Integration,
  IV.8): the pose is always ``H₀ exp(u)``, exactly on the group;
* the momentum P^B (15)–(16), the rotor speeds (first-order motor lag) and
  the running energy integrals, advanced by the classical RK4 weights of the
  same stages, so that every integral is integrated by the same method as the
  state it accounts for.

The energy integrals are the fields of :data:`ACC` (J); what is held between
controller ticks (the wind, a user environment's wrench, ΔW_c) those of
:data:`HELD`; the vehicle's and the rotors' packed parameters those of
:data:`VEHICLE` and :data:`ROTOR`.

The controller is whatever the loop passes in ``law`` (:class:`Law`): its
compiled functions (:mod:`phuav.control.interface`) are called through
function pointers, so this one compiled kernel serves every controller (or,
for an inlined set such as the paper's EB-PBC, inlined, in a kernel compiled
for it: :func:`~phuav.control.interface.stage_wrench_of`).  Its
``wrench`` is the continuous law W_cl, evaluated at every stage on the true
state (the controller's state and reference held over the tick): it is the
actuator wrench when ``law.ideal``, and the reference of ``E_mismatch``.

Arguments travel in small named tuples (:class:`Body`, :class:`Plant`,
:class:`Drive`, :class:`Law`) of one vehicle's arrays.

The step allocates nothing: fixed-size temporaries are :func:`~phuav._jit.local`
stack arrays, and what scales with the rotor count lives in one workspace
``wk`` (:data:`WK_SIZE`, n_rotors) per vehicle and call.  Inside
:func:`_advance_one` the arrays are :func:`~phuav._jit.borrow`-ed, so views of
them are not reference counted (atomic updates that threads working on rows
of the same batch array would contend for).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from phuav._jit import JIT, borrow, core, inline_core, local
from phuav._layout import Layout
from phuav.control.interface import dissipation_of, stage_wrench_of
from phuav.lie.se3 import _ad_apply, _cross_into, _mul4_into, _se3_exp_into
from phuav.model.dynamics import _pdot_into, _twist_into
from phuav.model.environment import CI, CONTACT_SIZE, E, _gap, contact_force

#: A vehicle's packed parameters, one row per vehicle.
VEHICLE = Layout(
    "vehicle",
    [
        ("m", 1, "kg", "mass"),
        ("g", 1, "m/s^2", "gravitational acceleration"),
        ("Jinv", 9, "1/(kg m^2)", "J⁻¹, row-major"),
        ("r_E", 3, "m", "end-effector tip in Ψ_B"),
        ("m_eff", 1, "kg", "the tip's effective mass for tangential pushes"),
        ("J", 9, "kg m^2", "J, row-major (the wrench observer's model)"),
    ],
)
V = VEHICLE.idx
#: One rotor's packed parameters, a row per rotor.
ROTOR = Layout(
    "rotor",
    [
        ("col", 6, "m, 1", "the rotor's column of M (12): wrench per newton of thrust"),
        ("k_f", 1, "N/(rad/s)^2", "thrust constant"),
        ("tau_m", 1, "s", "motor time constant"),
    ],
)
R = ROTOR.idx
#: The energy integrals advanced with the state (J).
ACC = Layout(
    "acc",
    [
        ("E_damp", 1, "J", "∫ D dt, the controller's dissipation (Tᵀ K_d T for EB-PBC, (51))"),
        ("E_mismatch", 1, "J", "∫ Tᵀ (W_act − W_cl) dt: actual rotor wrench against the "
         "continuous law at the true state (saturation, hold, lag, sensing; Remark 3)"),
        ("E_contact", 1, "J", "energy dissipated in the contact (damper, friction)"),
        ("E_wind", 1, "J", "∫ Tᵀ W_wind dt, work of the wind on the vehicle"),
        ("E_act", 1, "J", "∫ Tᵀ W_act dt, work of the rotors"),
        ("E_wall_work", 1, "J", "∫ (power into the wall) dt"),
        ("E_ext", 1, "J", "∫ Tᵀ W_ext dt, work of a user environment's held wrench"),
        ("E_saturation", 1, "J", "∫ Tᵀ ΔW_c dt, the part of E_mismatch due to the "
         "allocation's clipping alone (Remark 3)"),
    ],
)  # fmt: skip
A = ACC.idx
ACC_SIZE = ACC.size
#: What is held between controller ticks.
HELD = Layout(
    "held",
    [
        ("wind", 3, "m/s", "wind velocity in Ψ_I"),
        ("W_ext", 6, "N m, N", "a user environment's body wrench (τ, f)"),
        ("dW_c", 6, "N m, N", "the allocation's ΔW_c = M λ − W_des (Remark 3)"),
    ],
)
HD = HELD.idx
# rows of the per-vehicle rotor workspace ``wk`` (WK_SIZE, n_rotors): the four
# stages' rotor accelerations, the stage's rotor speeds, and the saved speeds
# of the two nested refinement levels (see _step_refined)
WORKSPACE = Layout("workspace", [("dw", 4), ("ws", 1), ("w0", 2)])
WK = WORKSPACE.idx
WK_SIZE = WORKSPACE.size
# status codes
ST_OK, ST_NONFINITE, ST_UNBOUNDED = 0, 1, 2
#: Bounds beyond which a run is declared diverged.
MAX_POSITION = 1.0e3  # m

#: One vehicle's integrated state: pose (4, 4), momentum (6,), rotor speeds (n,),
#: energy integrals (ACC).
Body = namedtuple("Body", ["H", "P", "wr", "acc"])
#: One vehicle's parameters: VEHICLE row, ROTOR rows (n, ·), ENV row.
Plant = namedtuple("Plant", ["veh", "rot", "env"])
#: What is held over a controller tick: the HELD row and the rotor speed commands.
Drive = namedtuple("Drive", ["held", "wcmd"])
#: The controller as the kernel sees it: its function tuple, parameters p,
#: state x, a scratch input record (reference fields set by the loop), and
#: flags: ``stage`` (it has a compiled law), ``ideal``, ``energy``.
Law = namedtuple("Law", ["fns", "p", "x", "inp", "stage", "ideal", "energy"])


@core
def _jinv(veh, Jinv):
    """J⁻¹ (3, 3) from a VEHICLE row."""
    for a in range(3):
        for b in range(3):
            Jinv[a, b] = veh[V.Jinv + 3 * a + b]


@inline_core
def _deriv(H, P, wr, plant, drive, law, T, dP, dwr, dacc):
    """Right-hand side at one stage: body twist T, Ṗ, rotor accelerations and
    the energy integrands."""
    veh, rot, env = plant.veh, plant.rot, plant.env
    held, wcmd = drive.held, drive.wcmd
    m = veh[V.m]
    Jinv = local((3, 3))
    _jinv(veh, Jinv)
    _twist_into(Jinv, m, P, T)
    n = wr.shape[0]
    Wcl = local(6)
    if law.stage:
        inp = law.inp
        for a in range(4):
            for b in range(4):
                inp.H[a, b] = H[a, b]
        for i in range(6):
            inp.T[i] = T[i]
        stage_wrench_of(law.fns, inp, law.p, law.x, Wcl)
    else:
        for i in range(6):
            Wcl[i] = 0.0
    W = local(6)  # the actuator wrench
    if law.ideal:
        for i in range(6):
            W[i] = Wcl[i]
        for k in range(n):
            dwr[k] = 0.0
    else:
        for i in range(6):
            W[i] = 0.0
        for k in range(n):
            lam = rot[k, R.k_f] * wr[k] * wr[k]
            for i in range(6):
                W[i] += rot[k, R.col + i] * lam
            tau = rot[k, R.tau_m]
            dwr[k] = (wcmd[k] - wr[k]) / tau if tau > 0.0 else 0.0
    p_act = 0.0
    p_mism = 0.0
    for i in range(6):
        p_act += T[i] * W[i]
        p_mism += T[i] * (W[i] - Wcl[i])
    Wint = local(6)
    cinfo = local(CONTACT_SIZE)
    contact_force(env, H, T, veh[V.r_E : V.r_E + 3], held[HD.wind : HD.wind + 3], Wint, cinfo)
    Wtot = local(6)
    p_ext = 0.0
    p_sat = 0.0
    for i in range(6):
        Wtot[i] = W[i] + Wint[i] + held[HD.W_ext + i]
        p_ext += T[i] * held[HD.W_ext + i]
        p_sat += T[i] * held[HD.dW_c + i]
    _pdot_into(m, veh[V.g], H, P, T, Wtot, dP)
    dacc[A.E_damp] = dissipation_of(law.fns, law.inp, law.p, law.x) if law.energy else 0.0
    dacc[A.E_mismatch] = p_mism if law.stage else 0.0
    dacc[A.E_contact] = cinfo[CI.P_diss]
    dacc[A.E_wind] = cinfo[CI.P_wind]
    dacc[A.E_act] = p_act
    dacc[A.E_wall_work] = cinfo[CI.P_wall]
    dacc[A.E_ext] = p_ext
    dacc[A.E_saturation] = p_sat


@core
def _dexpinv(u, K, out):
    """out = K + ½[u, K] + (1/12)[u, [u, K]]: dexp⁻¹_{−u} truncated for order 4."""
    b1 = local(6)
    b2 = local(6)
    _ad_apply(u, K, b1)
    _ad_apply(u, b1, b2)
    for i in range(6):
        out[i] = K[i] + 0.5 * b1[i] + b2[i] / 12.0


@core
def _rkmk4_step(b, h, plant, drive, law, wk):
    """One RKMK4 step of length h of the Body ``b``, in place; ``wk`` is the
    rotor workspace (rows dw .. ws are used)."""
    H, P, wr, acc = b.H, b.P, b.wr, b.acc
    n = wr.shape[0]
    H0 = local((4, 4))
    for i in range(4):
        for j in range(4):
            H0[i, j] = H[i, j]
    Hs = local((4, 4))
    E4 = local((4, 4))
    Ks = local((4, 6))
    dPs = local((4, 6))
    das = local((4, ACC_SIZE))
    Ps = local(6)
    T = local(6)
    u = local(6)
    ws = wk[WK.ws]
    for s in range(4):
        if s == 0:
            for i in range(4):
                for j in range(4):
                    Hs[i, j] = H0[i, j]
            for i in range(6):
                Ps[i] = P[i]
            for k in range(n):
                ws[k] = wr[k]
        else:
            c = 1.0 if s == 3 else 0.5
            dws = wk[WK.dw + s - 1]
            for i in range(6):
                u[i] = c * h * Ks[s - 1, i]
            _se3_exp_into(u, E4)
            _mul4_into(H0, E4, Hs)
            for i in range(6):
                Ps[i] = P[i] + c * h * dPs[s - 1, i]
            for k in range(n):
                ws[k] = wr[k] + c * h * dws[k]
        _deriv(Hs, Ps, ws, plant, drive, law, T, dPs[s], wk[WK.dw + s], das[s])
        if s == 0:
            for i in range(6):
                Ks[0, i] = T[i]
        else:
            _dexpinv(u, T, Ks[s])
    for i in range(6):
        u[i] = h / 6.0 * (Ks[0, i] + 2.0 * Ks[1, i] + 2.0 * Ks[2, i] + Ks[3, i])
        P[i] += h / 6.0 * (dPs[0, i] + 2.0 * dPs[1, i] + 2.0 * dPs[2, i] + dPs[3, i])
    for k in range(n):
        wr[k] += h / 6.0 * (wk[0, k] + 2.0 * wk[1, k] + 2.0 * wk[2, k] + wk[3, k])
    for a in range(ACC_SIZE):
        acc[a] += h / 6.0 * (das[0, a] + 2.0 * das[1, a] + 2.0 * das[2, a] + das[3, a])
    _se3_exp_into(u, E4)
    _mul4_into(H0, E4, H)


#: Steps that cross contact onset or release are redone as this many substeps:
#: the Hunt–Crossley force is continuous there but its slope is not, which
#: costs a fixed-step RK4 its order on that one step (error O(h²) instead of
#: O(h⁵)); 16 substeps make it 256× smaller.
CONTACT_REFINE = 16
#: Largest h·λ allowed in one substep, λ the fastest contact rate: friction
#: slope μ F_n/(ε m_t) over the tip's tangential effective mass, wall damping
#: c d/m_n and wall frequency √(k/m_n) over its normal effective mass.  The
#: regularised Coulomb law is stiff at high normal force; RK4 is stable to
#: h λ ≈ 2.8, and its energy error per step is ~(h λ)⁵/120.
CONTACT_STEP = 0.1
#: The same bound for the friction slope alone: friction only dissipates, and
#: a looser bound keeps steady sliding contact at 2 substeps per step at 10 N.
FRICTION_STEP = 0.5
MAX_SUBSTEPS = 256


@core
def _contact_at(b, plant, drive, Jinv, info):
    """:func:`~phuav.model.environment.contact_force`'s ``info`` (CONTACT) at the
    Body's state; fills ``Jinv`` too."""
    veh = plant.veh
    _jinv(veh, Jinv)
    T = local(6)
    _twist_into(Jinv, veh[V.m], b.P, T)
    F = local(6)
    held = drive.held
    contact_force(plant.env, b.H, T, veh[V.r_E : V.r_E + 3], held[HD.wind : HD.wind + 3], F, info)


@inline_core
def _contact_substeps(b, h, plant, drive):
    """Substeps that keep the contact resolved at the current normal force."""
    veh, env, H = plant.veh, plant.env, b.H
    d = _gap(env, H, veh[V.r_E : V.r_E + 3])
    n = 1
    if d > 0.0:  # in contact
        n = _contact_substeps_at(b, h, plant, drive, d)
    return n


@core
def _contact_substeps_at(b, h, plant, drive, d):
    """:func:`_contact_substeps` in contact, at penetration d > 0."""
    veh, env, H = plant.veh, plant.env, b.H
    Jinv = local((3, 3))
    info = local(CONTACT_SIZE)
    _contact_at(b, plant, drive, Jinv, info)
    # normal effective mass 1/(1/m + (r × n_B)ᵀ J⁻¹ (r × n_B)), n_B = Rᵀ n
    r = veh[V.r_E : V.r_E + 3]
    nb = local(3)
    for a in range(3):
        nb[a] = H[0, a] * env[E.normal] + H[1, a] * env[E.normal + 1] + H[2, a] * env[E.normal + 2]
    rn = local(3)
    _cross_into(r, nb, rn)
    q = 0.0
    for a in range(3):
        q += (rn[0] * Jinv[a, 0] + rn[1] * Jinv[a, 1] + rn[2] * Jinv[a, 2]) * rn[a]
    m_n = 1.0 / (1.0 / veh[V.m] + q)
    lam = max(env[E.c] * d / m_n, math.sqrt(env[E.k] / m_n))
    lam_f = env[E.mu] * info[CI.F_n] / (env[E.eps] * veh[V.m_eff])
    n = int(math.ceil(max(lam * h / CONTACT_STEP, lam_f * h / FRICTION_STEP)))
    return min(max(n, 1), MAX_SUBSTEPS)


@core
def _save(src, dst):
    """Copy Body ``src`` into Body ``dst``."""
    for i in range(4):
        for j in range(4):
            dst.H[i, j] = src.H[i, j]
    for i in range(6):
        dst.P[i] = src.P[i]
    for k in range(src.wr.shape[0]):
        dst.wr[k] = src.wr[k]
    for a in range(ACC_SIZE):
        dst.acc[a] = src.acc[a]


# With a wall, the common path of a physics step (out of contact, or in contact
# without crossing onset or release) is inlined into the loop's tick:
# _contact_substeps, _step_refined and _step_crossing.  Each was a call that passed
# the Body/Plant/Drive/Law tuples, and together they cost 18-27 % of a step near the
# wall (1.30 against 0.95 µs per step before contact, 2.14 against 1.76 µs pushing
# it; benchmarks/RESULTS.md, 2026-12-22).  The rare paths stay calls
# (_contact_substeps_at in contact, _step_redone after a crossing), and each inlined
# core returns once, at its end: numba's IR inliner has miscompiled inlined code
# before (RESULTS.md), so every such change is checked on the built-in logs, bit
# for bit.
@inline_core
def _step_crossing(b, h, plant, drive, law, wk, b0):
    """One RKMK4 step of ``b``; if it crossed contact onset or release, ``b``
    is put back to its start (saved in ``b0``) and True is returned."""
    r_E = plant.veh[V.r_E : V.r_E + 3]
    env = plant.env
    d0 = _gap(env, b.H, r_E)
    _save(b, b0)
    _rkmk4_step(b, h, plant, drive, law, wk)
    crossed = (d0 > 0.0) != (_gap(env, b.H, r_E) > 0.0)
    if crossed:
        _save(b0, b)
    return crossed


@inline_core
def _step_refined(b, h, plant, drive, law, wk):
    """One RKMK4 step; redone as CONTACT_REFINE substeps if it crosses contact
    onset or release, and each of those that crosses again as CONTACT_REFINE
    plain substeps (no recursion: numba's cache cannot load recursive code)."""
    b0 = Body(local((4, 4)), local(6), wk[WK.w0], local(ACC_SIZE))
    if _step_crossing(b, h, plant, drive, law, wk, b0):
        _step_redone(b, h, plant, drive, law, wk)


@core
def _step_redone(b, h, plant, drive, law, wk):
    """:func:`_step_refined`'s step that crossed, as CONTACT_REFINE substeps."""
    hs = h / CONTACT_REFINE
    b1 = Body(local((4, 4)), local(6), wk[WK.w0 + 1], local(ACC_SIZE))
    for _ in range(CONTACT_REFINE):
        if _step_crossing(b, hs, plant, drive, law, wk, b1):
            hss = hs / CONTACT_REFINE
            for _ in range(CONTACT_REFINE):
                _rkmk4_step(b, hss, plant, drive, law, wk)


# _step, _check and _advance_one are inlined into the loop's tick: passing the
# Body/Plant/Drive/Law tuples of arrays down two more calls per physics step cost
# ~5 % of a free-flight step (A/B in benchmarks/RESULTS.md, 2026-12-22); inlining
# _rkmk4_step too gained ~5 % more but doubled the first compile (38 -> 83 s); with
# one call site (the refinement as one loop) it took 76 s and its log came out wrong.
@inline_core
def _step(b, h, plant, drive, law, wk):
    """One physics step of length h, split where contact makes it stiff or rough.

    Without a wall this is one RKMK4 step.  With a wall the step is split into
    substeps that resolve the contact (:data:`CONTACT_STEP`), and a (sub)step
    that crosses contact onset or release is redone as :data:`CONTACT_REFINE`
    substeps, twice nested (the crossing's error falls by 16⁴).  ``wk`` is the
    vehicle's rotor workspace, (WK_SIZE, n_rotors).
    """
    if plant.env[E.wall] < 0.5:
        _rkmk4_step(b, h, plant, drive, law, wk)
        return
    n = _contact_substeps(b, h, plant, drive)
    for _ in range(n):
        _step_refined(b, h / n, plant, drive, law, wk)


@inline_core
def _check(H, P):
    for i in range(3):
        for j in range(4):
            if not math.isfinite(H[i, j]):
                return ST_NONFINITE
    for i in range(6):
        if not math.isfinite(P[i]):
            return ST_NONFINITE
    if abs(H[0, 3]) > MAX_POSITION or abs(H[1, 3]) > MAX_POSITION or abs(H[2, 3]) > MAX_POSITION:
        return ST_UNBOUNDED
    return ST_OK


@inline_core
def _advance_one(b, plant, drive, law, h, nsub, contact, wk):
    """Advance one vehicle by ``nsub`` steps of ``h``; returns its status.

    ``contact`` (CONTACT) receives the contact state at the end state, for the
    force sensor; ``wk`` is the rotor workspace.
    """
    st = ST_OK
    for _ in range(nsub):
        _step(b, h, plant, drive, law, wk)
        st = _check(b.H, b.P)
        if st != ST_OK:
            break
    Jinv = local((3, 3))
    _contact_at(b, plant, drive, Jinv, contact)
    return st


@njit(**JIT)
def advance_serial(body, plant, drive, law, h, nsub, status, contact):
    """Advance every vehicle of a batch whose status is OK by ``nsub`` steps of ``h``.

    The batch arguments are the named tuples of (N, ...) arrays (``law.fns``
    and the flags shared); the physics kernel alone, for tests and benchmarks.
    Each vehicle's views are borrowed (not reference counted) for the call.
    """
    for i in range(body.H.shape[0]):
        if status[i] != ST_OK:
            continue
        wk = np.empty((WK_SIZE, body.wr.shape[1]))
        status[i] = _advance_one(
            Body(borrow(body.H[i]), borrow(body.P[i]), borrow(body.wr[i]), borrow(body.acc[i])),
            Plant(borrow(plant.veh[i]), borrow(plant.rot[i]), borrow(plant.env[i])),
            Drive(borrow(drive.held[i]), borrow(drive.wcmd[i])),
            Law(law.fns, borrow(law.p[i]), borrow(law.x[i]), law.inp[i], law.stage, law.ideal,
                law.energy),
            h, nsub, borrow(contact[i]), borrow(wk),
        )  # fmt: skip


def pack_vehicles(vehicles, gravity: float):
    """The VEHICLE rows (N, ·) and ROTOR rows (N, n, ·) of a batch of vehicles."""
    from phuav.model.vehicle import per_vehicle

    n = {v.n_rotors for v in {id(v): v for v in vehicles}.values()}
    if len(n) != 1:
        raise ValueError(
            f"all vehicles of a batch must have the same number of rotors; got {sorted(n)}"
        )
    nr = n.pop()

    def veh_row(v):
        row = np.zeros(VEHICLE.size)
        row[V.m] = v.mass
        row[V.g] = gravity
        row[VEHICLE.slice("Jinv")] = np.linalg.inv(v.J).ravel()
        r_E = v.H_B_E[:3, 3]
        row[VEHICLE.slice("r_E")] = r_E
        # effective mass of the tip for tangential pushes: 1/m + |r_E|²/J_min
        row[V.m_eff] = 1.0 / (1.0 / v.mass + r_E @ r_E / np.linalg.eigvalsh(v.J)[0])
        row[VEHICLE.slice("J")] = np.asarray(v.J, dtype=float).ravel()
        return row

    def rot_rows(v):
        r = np.zeros((nr, ROTOR.size))
        r[:, ROTOR.slice("col")] = v.allocation_matrix.T
        r[:, R.k_f] = v.k_f
        r[:, R.tau_m] = v.tau_m
        return r

    return per_vehicle(vehicles, veh_row), per_vehicle(vehicles, rot_rows)
