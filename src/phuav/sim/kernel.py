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

Energy integrals (columns of ``acc``), all in J:

``ACC_DAMP``   ∫ Tᵀ K_d T dt, the damping-injection dissipation (51);
``ACC_MISM``   ∫ Tᵀ (W_act − W_cl) dt, the power of the mismatch between the
               actual rotor wrench and the continuous-time law at the true
               state (saturation ΔW_c, zero-order hold, motor lag, sensing;
               Remark 3);
``ACC_CDISS``  energy dissipated in the contact (damper and friction);
``ACC_WIND``   ∫ Tᵀ W_wind dt, work done by the wind on the vehicle;
``ACC_ACT``    ∫ Tᵀ W_act dt, work done by the rotors;
``ACC_CWORK``  ∫ (power into the wall) dt;
``ACC_SAT``    ∫ Tᵀ ΔW_c dt, the part of ``ACC_MISM`` due to the allocation's
               clipping alone, ΔW_c = M λ − W_des held over the tick (Remark 3);
``ACC_EXT``    ∫ Tᵀ W_ext dt, work of a user environment's wrench, held
               between controller ticks.

``held`` (N, 15) carries what is held between ticks: the wind velocity in Ψ_I
(m/s), a user environment's body wrench (τ, f), and the allocation's ΔW_c.

The step allocates nothing: fixed-size temporaries are :func:`~phuav._jit.local`
stack arrays, and what scales with the rotor count lives in one workspace
``wk`` (:data:`WK_SIZE`, n_rotors) per vehicle and call.  Inside
:func:`_advance_one` the arrays are :func:`~phuav._jit.borrow`-ed, so views of
them are not reference counted (atomic updates that threads working on rows
of the same batch array would contend for).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from phuav._jit import JIT, borrow, core, inline_core, local
from phuav.control.ebpbc import _damping_power, _ebpbc_wrench_into
from phuav.lie.se3 import _ad_apply, _mul4_into, _se3_exp_into
from phuav.model.dynamics import _pdot_into, _twist_into

# vehicle parameters (per vehicle)
V_M, V_G, V_JINV, V_RE, V_MEFF = 0, 1, 2, 11, 14
V_SIZE = 15
# per-rotor parameters
R_COL, R_KF, R_TAU = 0, 6, 7
R_SIZE = 8
# environment parameters (per vehicle)
E_WALL, E_WP, E_WN, E_WK, E_WC, E_WMU, E_WEPS, E_DLIN, E_DQUAD = 0, 1, 4, 7, 8, 9, 10, 11, 12
E_SIZE = 13
# energy accumulators
ACC_DAMP, ACC_MISM, ACC_CDISS, ACC_WIND, ACC_ACT, ACC_CWORK, ACC_EXT, ACC_SAT = range(8)
ACC_SIZE = 8
HELD_SIZE = 15
# rows of the per-vehicle rotor workspace ``wk`` (WK_SIZE, n_rotors): the four
# stages' rotor accelerations, the stage's rotor speeds, and the saved speeds
# of the two nested refinement levels (see _step_refined)
WK_DW, WK_WS, WK_W0 = 0, 4, 5
WK_SIZE = 7
# status codes
ST_OK, ST_NONFINITE, ST_UNBOUNDED = 0, 1, 2
#: Bounds beyond which a run is declared diverged.
MAX_POSITION = 1.0e3  # m


@inline_core
def contact_force(env, H, T, r_E, F_B, out):
    """Unilateral compliant wall at the tip, plus wind drag; body wrench in F_B.

    Wall: penetration ``d = n·(p_w − p_E)``; normal force
    ``F_n = max(0, k d + c d ḋ)`` for d > 0 (a Hunt–Crossley spring-damper that
    never pulls and is continuous at first touch); smooth Coulomb friction
    ``F_t = −μ F_n v_t/√(|v_t|² + ε²)``.
    Wind: drag ``−(c₁ + c₂|v_rel|) v_rel`` at the CoM, v_rel = R v − w
    (``out[3:6]`` holds w on entry).

    ``out`` (9,) receives (F_n, power into the wall, contact dissipation rate,
    wind power into the vehicle, -, -, F) with F (out[6:9]) the contact force
    on the vehicle in Ψ_I (N), what the wall's force sensor reacts to.
    """
    for i in range(6):
        F_B[i] = 0.0
    Fn = 0.0
    p_in = 0.0
    diss = 0.0
    cx = 0.0
    cy = 0.0
    cz = 0.0
    if env[E_WALL] > 0.5:
        rx, ry, rz = r_E[0], r_E[1], r_E[2]
        # tip velocity in Ψ_I: R (v + ω × r_E)
        vb0 = T[3] + T[1] * rz - T[2] * ry
        vb1 = T[4] + T[2] * rx - T[0] * rz
        vb2 = T[5] + T[0] * ry - T[1] * rx
        vI0 = H[0, 0] * vb0 + H[0, 1] * vb1 + H[0, 2] * vb2
        vI1 = H[1, 0] * vb0 + H[1, 1] * vb1 + H[1, 2] * vb2
        vI2 = H[2, 0] * vb0 + H[2, 1] * vb1 + H[2, 2] * vb2
        p0 = H[0, 3] + H[0, 0] * rx + H[0, 1] * ry + H[0, 2] * rz
        p1 = H[1, 3] + H[1, 0] * rx + H[1, 1] * ry + H[1, 2] * rz
        p2 = H[2, 3] + H[2, 0] * rx + H[2, 1] * ry + H[2, 2] * rz
        n0, n1, n2 = env[E_WN], env[E_WN + 1], env[E_WN + 2]
        d = n0 * (env[E_WP] - p0) + n1 * (env[E_WP + 1] - p1) + n2 * (env[E_WP + 2] - p2)
        if d > 0.0:
            vn = n0 * vI0 + n1 * vI1 + n2 * vI2
            ddot = -vn
            k = env[E_WK]
            Fn = d * (k + env[E_WC] * ddot)
            if Fn < 0.0:
                Fn = 0.0
            vt0 = vI0 - vn * n0
            vt1 = vI1 - vn * n1
            vt2 = vI2 - vn * n2
            vt2n = vt0 * vt0 + vt1 * vt1 + vt2 * vt2
            eps = env[E_WEPS]
            mu = env[E_WMU] * Fn / math.sqrt(vt2n + eps * eps)
            F0 = Fn * n0 - mu * vt0
            F1 = Fn * n1 - mu * vt1
            F2 = Fn * n2 - mu * vt2
            cx, cy, cz = F0, F1, F2
            p_in = -(F0 * vI0 + F1 * vI1 + F2 * vI2)
            diss = p_in - k * d * ddot
            fb0 = H[0, 0] * F0 + H[1, 0] * F1 + H[2, 0] * F2
            fb1 = H[0, 1] * F0 + H[1, 1] * F1 + H[2, 1] * F2
            fb2 = H[0, 2] * F0 + H[1, 2] * F1 + H[2, 2] * F2
            F_B[0] = ry * fb2 - rz * fb1
            F_B[1] = rz * fb0 - rx * fb2
            F_B[2] = rx * fb1 - ry * fb0
            F_B[3] = fb0
            F_B[4] = fb1
            F_B[5] = fb2
    p_wind = 0.0
    c1 = env[E_DLIN]
    c2 = env[E_DQUAD]
    if c1 > 0.0 or c2 > 0.0:
        v0 = H[0, 0] * T[3] + H[0, 1] * T[4] + H[0, 2] * T[5]
        v1 = H[1, 0] * T[3] + H[1, 1] * T[4] + H[1, 2] * T[5]
        v2 = H[2, 0] * T[3] + H[2, 1] * T[4] + H[2, 2] * T[5]
        r0 = v0 - out[3]
        r1 = v1 - out[4]
        r2 = v2 - out[5]
        s = -(c1 + c2 * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2))
        F0 = s * r0
        F1 = s * r1
        F2 = s * r2
        p_wind = F0 * v0 + F1 * v1 + F2 * v2
        F_B[3] += H[0, 0] * F0 + H[1, 0] * F1 + H[2, 0] * F2
        F_B[4] += H[0, 1] * F0 + H[1, 1] * F1 + H[2, 1] * F2
        F_B[5] += H[0, 2] * F0 + H[1, 2] * F1 + H[2, 2] * F2
    out[0] = Fn
    out[1] = p_in
    out[2] = diss
    out[3] = p_wind
    out[6] = cx
    out[7] = cy
    out[8] = cz


@inline_core
def _deriv(H, P, wr, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, T, dP, dwr, dacc):
    """Right-hand side at one stage: body twist T, Ṗ, rotor accelerations and
    the energy integrands."""
    m = veh[V_M]
    Jinv = local((3, 3))
    for i in range(3):
        for j in range(3):
            Jinv[i, j] = veh[V_JINV + 3 * i + j]
    _twist_into(Jinv, m, P, T)
    n = wr.shape[0]
    Wcl = local(6)
    if has_ctrl:
        _ebpbc_wrench_into(ctrl, H, T, HID, Wcl)
    else:
        for i in range(6):
            Wcl[i] = 0.0
    W = local(6)  # the actuator wrench
    if ideal:
        for i in range(6):
            W[i] = Wcl[i]
        for k in range(n):
            dwr[k] = 0.0
    else:
        for i in range(6):
            W[i] = 0.0
        for k in range(n):
            lam = rot[k, R_KF] * wr[k] * wr[k]
            for i in range(6):
                W[i] += rot[k, R_COL + i] * lam
            tau = rot[k, R_TAU]
            dwr[k] = (wcmd[k] - wr[k]) / tau if tau > 0.0 else 0.0
    p_act = 0.0
    p_mism = 0.0
    for i in range(6):
        p_act += T[i] * W[i]
        p_mism += T[i] * (W[i] - Wcl[i])
    Wint = local(6)
    cinfo = local(9)
    cinfo[3] = held[0]
    cinfo[4] = held[1]
    cinfo[5] = held[2]
    contact_force(env, H, T, veh[V_RE : V_RE + 3], Wint, cinfo)
    Wtot = local(6)
    p_ext = 0.0
    p_sat = 0.0
    for i in range(6):
        Wtot[i] = W[i] + Wint[i] + held[3 + i]
        p_ext += T[i] * held[3 + i]
        p_sat += T[i] * held[9 + i]
    _pdot_into(m, veh[V_G], H, P, T, Wtot, dP)
    dacc[ACC_DAMP] = _damping_power(ctrl, T) if has_ctrl else 0.0
    dacc[ACC_MISM] = p_mism if has_ctrl else 0.0
    dacc[ACC_CDISS] = cinfo[2]
    dacc[ACC_WIND] = cinfo[3]
    dacc[ACC_ACT] = p_act
    dacc[ACC_CWORK] = cinfo[1]
    dacc[ACC_EXT] = p_ext
    dacc[ACC_SAT] = p_sat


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
def _rkmk4_step(H, P, wr, acc, h, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk):
    """One RKMK4 step of length h, in place; ``wk`` is the rotor workspace
    (rows WK_DW .. WK_WS are used)."""
    n = wr.shape[0]
    H0 = local((4, 4))
    for i in range(4):
        for j in range(4):
            H0[i, j] = H[i, j]
    Hs = local((4, 4))
    E = local((4, 4))
    Ks = local((4, 6))
    dPs = local((4, 6))
    das = local((4, ACC_SIZE))
    Ps = local(6)
    T = local(6)
    u = local(6)
    ws = wk[WK_WS]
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
            dws = wk[WK_DW + s - 1]
            for i in range(6):
                u[i] = c * h * Ks[s - 1, i]
            _se3_exp_into(u, E)
            _mul4_into(H0, E, Hs)
            for i in range(6):
                Ps[i] = P[i] + c * h * dPs[s - 1, i]
            for k in range(n):
                ws[k] = wr[k] + c * h * dws[k]
        _deriv(
            Hs,
            Ps,
            ws,
            veh,
            rot,
            ctrl,
            HID,
            env,
            held,
            wcmd,
            ideal,
            has_ctrl,
            T,
            dPs[s],
            wk[WK_DW + s],
            das[s],
        )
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
    _se3_exp_into(u, E)
    _mul4_into(H0, E, H)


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
def _gap(env, H, r_E):
    """Penetration d = n·(p_w − p_E) of the tip into the wall (> 0 in contact)."""
    d = 0.0
    for a in range(3):
        p = H[a, 3] + H[a, 0] * r_E[0] + H[a, 1] * r_E[1] + H[a, 2] * r_E[2]
        d += env[E_WN + a] * (env[E_WP + a] - p)
    return d


@core
def _contact_at(env, H, P, veh, held, Jinv, info):
    """:func:`contact_force`'s ``info`` (9,) at the state (H, P); fills ``Jinv`` too."""
    for a in range(3):
        for b in range(3):
            Jinv[a, b] = veh[V_JINV + 3 * a + b]
    T = local(6)
    _twist_into(Jinv, veh[V_M], P, T)
    F = local(6)
    info[3] = held[0]
    info[4] = held[1]
    info[5] = held[2]
    contact_force(env, H, T, veh[V_RE : V_RE + 3], F, info)


@core
def _contact_substeps(env, H, P, veh, h, held):
    """Substeps that keep the contact resolved at the current normal force."""
    d = _gap(env, H, veh[V_RE : V_RE + 3])
    if d <= 0.0:
        return 1
    Jinv = local((3, 3))
    info = local(9)
    _contact_at(env, H, P, veh, held, Jinv, info)
    # normal effective mass 1/(1/m + (r × n_B)ᵀ J⁻¹ (r × n_B)), n_B = Rᵀ n
    r = veh[V_RE : V_RE + 3]
    nb = local(3)
    for a in range(3):
        nb[a] = H[0, a] * env[E_WN] + H[1, a] * env[E_WN + 1] + H[2, a] * env[E_WN + 2]
    rn = local(3)
    rn[0] = r[1] * nb[2] - r[2] * nb[1]
    rn[1] = r[2] * nb[0] - r[0] * nb[2]
    rn[2] = r[0] * nb[1] - r[1] * nb[0]
    q = 0.0
    for a in range(3):
        q += (rn[0] * Jinv[a, 0] + rn[1] * Jinv[a, 1] + rn[2] * Jinv[a, 2]) * rn[a]
    m_n = 1.0 / (1.0 / veh[V_M] + q)
    lam = max(env[E_WC] * d / m_n, math.sqrt(env[E_WK] / m_n))
    lam_f = env[E_WMU] * info[0] / (env[E_WEPS] * veh[V_MEFF])
    n = int(math.ceil(max(lam * h / CONTACT_STEP, lam_f * h / FRICTION_STEP)))
    return min(max(n, 1), MAX_SUBSTEPS)


@core
def _save(H, P, wr, acc, H0, P0, w0, a0):
    """(H0, P0, w0, a0) = (H, P, wr, acc)."""
    for i in range(4):
        for j in range(4):
            H0[i, j] = H[i, j]
    for i in range(6):
        P0[i] = P[i]
    for k in range(wr.shape[0]):
        w0[k] = wr[k]
    for a in range(ACC_SIZE):
        a0[a] = acc[a]


@core
def _step_refined(
    H, P, wr, acc, h, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk, depth
):
    """One RKMK4 step; redone as CONTACT_REFINE substeps (each checked again,
    ``depth`` levels deep) if it crosses contact onset or release."""
    r_E = veh[V_RE : V_RE + 3]
    d0 = _gap(env, H, r_E)
    H0 = local((4, 4))
    P0 = local(6)
    a0 = local(ACC_SIZE)
    w0 = wk[WK_W0]
    _save(H, P, wr, acc, H0, P0, w0, a0)
    _rkmk4_step(H, P, wr, acc, h, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk)
    if depth == 0 or (d0 > 0.0) == (_gap(env, H, r_E) > 0.0):
        return
    _save(H0, P0, w0, a0, H, P, wr, acc)
    hs = h / CONTACT_REFINE
    for _ in range(CONTACT_REFINE):
        if depth == 1:
            _rkmk4_step(
                H, P, wr, acc, hs, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk
            )
        else:
            _step_refined1(
                H, P, wr, acc, hs, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk
            )


@core
def _step_refined1(H, P, wr, acc, h, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk):
    # numba has no general recursion: the second refinement level is spelled out
    r_E = veh[V_RE : V_RE + 3]
    d0 = _gap(env, H, r_E)
    H0 = local((4, 4))
    P0 = local(6)
    a0 = local(ACC_SIZE)
    w0 = wk[WK_W0 + 1]
    _save(H, P, wr, acc, H0, P0, w0, a0)
    _rkmk4_step(H, P, wr, acc, h, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk)
    if (d0 > 0.0) == (_gap(env, H, r_E) > 0.0):
        return
    _save(H0, P0, w0, a0, H, P, wr, acc)
    hs = h / CONTACT_REFINE
    for _ in range(CONTACT_REFINE):
        _rkmk4_step(H, P, wr, acc, hs, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk)


@core
def _step(H, P, wr, acc, h, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk):
    """One physics step of length h, split where contact makes it stiff or rough.

    Without a wall this is one RKMK4 step.  With a wall the step is split into
    substeps that resolve the contact (:data:`CONTACT_STEP`), and a (sub)step
    that crosses contact onset or release is redone as :data:`CONTACT_REFINE`
    substeps, twice nested (the crossing's error falls by 16⁴).  ``wk`` is the
    vehicle's rotor workspace, (WK_SIZE, n_rotors).
    """
    if env[E_WALL] < 0.5:
        _rkmk4_step(H, P, wr, acc, h, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk)
        return
    n = _contact_substeps(env, H, P, veh, h, held)
    for _ in range(n):
        _step_refined(
            H, P, wr, acc, h / n, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk, 2
        )


@core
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


@core
def _advance_one(
    H, P, wr, acc, veh, rot, ctrl, HID, env, held, wcmd, h, nsub, ideal, has_ctrl, contact, wk
):
    """Advance one vehicle by ``nsub`` steps of ``h``; returns its status.

    ``contact`` receives (F_n, power into wall, dissipation rate, wind power)
    at the end state, for the force sensor; ``wk`` is the rotor workspace.
    """
    # the caller keeps every array alive during the call: no reference counting below
    H, P, wr, acc = borrow(H), borrow(P), borrow(wr), borrow(acc)
    veh, rot, ctrl, HID = borrow(veh), borrow(rot), borrow(ctrl), borrow(HID)
    env, held, wcmd = borrow(env), borrow(held), borrow(wcmd)
    contact, wk = borrow(contact), borrow(wk)
    st = ST_OK
    for _ in range(nsub):
        _step(H, P, wr, acc, h, veh, rot, ctrl, HID, env, held, wcmd, ideal, has_ctrl, wk)
        st = _check(H, P)
        if st != ST_OK:
            break
    Jinv = local((3, 3))
    info = local(9)
    _contact_at(env, H, P, veh, held, Jinv, info)
    for a in range(4):
        contact[a] = info[a]
    for a in range(3):
        contact[4 + a] = info[6 + a]
    return st


def _make_advance(loop):
    """The batch driver over vehicles, with ``loop`` = ``range`` or ``prange``.

    A factory rather than one function compiled twice: numba's on-disk cache
    keys a function by its bytecode and signature but not by ``parallel``, so
    the serial and parallel compilations of one function would load each
    other's machine code.  The closure's ``loop`` tells them apart.
    """

    def _advance(
        H,
        P,
        wr,
        acc,
        veh,
        rot,
        ctrl,
        HID,
        env,
        held,
        wcmd,
        h,
        nsub,
        ideal,
        has_ctrl,
        status,
        contact,
    ):
        """Advance every vehicle with status OK by ``nsub`` steps of ``h``.

        ``contact[i]`` (7,) receives (F_n, power into wall, dissipation rate, wind
        power) at the end state, for the force sensor.
        """
        N = H.shape[0]
        for i in loop(N):
            if status[i] != ST_OK:
                continue
            wk = np.empty((WK_SIZE, wr.shape[1]))  # the one heap allocation per vehicle and call
            status[i] = _advance_one(
                H[i],
                P[i],
                wr[i],
                acc[i],
                veh[i],
                rot[i],
                ctrl[i],
                HID[i],
                env[i],
                held[i],
                wcmd[i],
                h,
                nsub,
                ideal,
                has_ctrl,
                contact[i],
                wk,
            )

    return _advance


advance_serial = njit(**JIT)(_make_advance(range))
advance_parallel = njit(parallel=True, **JIT)(_make_advance(prange))
