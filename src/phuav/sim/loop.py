"""The closed loop at the controller rate, compiled: one implementation, two drivers.

A controller tick of one vehicle is three steps:

* :func:`_tick_begin`: the true twist, the set-point (and the energy E_ref it
  injects when it moves), the wall sensor, and the controller's input record
  (:data:`~phuav.control.interface.CONTROLLER_INPUT`: the estimate of
  :func:`phuav.model.sensing._measure_into`, the reference and its twist, the
  sensed wrench);
* the controller: its compiled ``wrench`` and ``update`` through function
  pointers (:func:`_tick_law`), or a Python controller called between the
  compiled halves;
* :func:`_tick_end`: the allocation (:func:`phuav.model.vehicle._allocate_into`),
  rotor speed commands, the held wind, user wrench and ΔW_c, the running
  statistics (:func:`phuav.sim.results._stats_update` with the energies of
  :func:`phuav.sim.results._energy_terms`), the log, and the physics up to the
  next tick (:func:`phuav.sim.kernel._advance_one`).

:func:`run_block_serial`/:func:`run_block_parallel` run whole blocks of ticks
of a compiled controller for each vehicle in one call (vehicles in parallel
threads, each one's state staying in cache); a Python controller runs between
:func:`begin_serial` and :func:`end_serial`, one tick at a time.  Both call
the same cores, so they give the same numbers, and no controller is a special
case: the loop is compiled once and calls whatever functions it is given.

Vehicles are independent: a vehicle whose state diverges stops at the tick
that finds it (logged as its last tick); the others go on.

The arrays travel in named tuples of batch arrays (N vehicles, n rotors, all
C-ordered float64 unless said): :class:`Batch` (state and per-tick outputs),
:class:`Params`, :class:`Logs` and :class:`Refs`; every packed row has a
declared :class:`~phuav._layout.Layout` below.  ``gp`` (:data:`SETTINGS`) holds
the loop's settings, ``noise`` (N, B, n_kinds, 3) a block's standard-normal
draws (each vehicle's own: :func:`phuav.sim.simulator.vehicle_streams`).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from phuav._jit import JIT, borrow, compiling, core, inline_core, local
from phuav._layout import Layout
from phuav.control.interface import Inline, potential_of, update_of, wrench_of
from phuav.lie.se3 import _mul4_into
from phuav.model.dynamics import _tip_into, _twist_into
from phuav.model.environment import (
    CI,
    CONTACT_SIZE,
    E,
    _gap,
    _gust_advance,
    _sensed_body_wrench,
    _sensor_read_into,
    _wall_withdrawn,
)
from phuav.model.sensing import Obs, _measure_into, _observer_begin, _observer_end
from phuav.model.vehicle import AL, _allocate_into, _allocate_priority_into
from phuav.sim import kernel as K
from phuav.sim.kernel import HD, Body, Drive, Law, Plant, V
from phuav.sim.results import EN, ENERGY_SIZE, EnergyInputs, _energy_terms, _stats_update

#: The loop's settings, one row for the batch.
SETTINGS = Layout(
    "settings",
    [
        ("dt_c", 1, "s", "controller period"),
        ("h", 1, "s", "physics step"),
        ("nsub", 1, "", "physics steps per tick"),
        ("nticks", 1, "", "ticks of the run"),
        ("log_every", 1, "", "log every n-th tick"),
        ("summary", 1, "flag", "log only the first and last ticks"),
        ("ideal", 1, "flag", "the continuous law drives the vehicle, no hold or limits"),
        ("stage", 1, "flag", "the controller has a compiled law (E_mismatch, ideal)"),
        ("energy", 1, "flag", "the controller declares its potential and dissipation"),
        ("delay", 1, "ticks", "sensing latency"),
        ("sig", 4, "rad, m, rad/s, m/s", "estimate noise σ_R, σ_p, σ_ω, σ_v"),
        ("nz_est", 4, "", "their rows in the tick's noise draws (−1: off)"),
        ("wind_mean", 3, "m/s", "mean wind, Ψ_I"),
        ("gust_a", 1, "", "gust filter a"),
        ("gust_b", 1, "m/s", "gust filter b"),
        ("nz_gust", 1, "", "the gusts' noise row (−1: off)"),
        ("sensor_bias", 6, "N m, N", "wall-sensor bias (τ, f)"),
        ("sensor_sig", 2, "N m, N", "wall-sensor noise σ_τ, σ_f"),
        ("nz_sensor", 2, "", "their noise rows (−1: off)"),
        ("sensor_alpha", 1, "", "wall-sensor low-pass coefficient"),
        ("has_ws", 1, "flag", "the controller gets a sensed wrench"),
        ("allocation", 1, "", "index in model.vehicle.ALLOCATIONS: 0 clip, 1 and 2 priority"),
        ("torque_weight", 1, "", "the priority allocation's w_τ (model.vehicle.torque_weight)"),
        ("obs", 1, "flag", "the external-wrench observer runs (model.sensing.WrenchObserver)"),
        ("obs_gain", 6, "1/s", "its gain K_O per axis"),
        ("obs_ws", 1, "flag", "its estimate is the controller's sensed wrench"),
    ],
)
G = SETTINGS.idx
#: Per-vehicle loop state.
STATE = Layout(
    "loop_state",
    [
        ("E_ref", 1, "J", "energy injected by moving the set-point or the controller state"),
        ("fail", 1, "s", "time the state diverged (NaN: it did not)"),
        ("stop", 1, "tick", "the vehicle's last tick (−1: running)"),
        ("log_k", 1, "row", "its last log row"),
        ("gust", 3, "m/s", "the gust velocity"),
        ("y", 6, "N m, N", "the wall sensor's (filtered) reading (τ, f)"),
        ("bal0", 1, "J", "closed-loop balance at t = 0"),
        ("balp0", 1, "J", "physical balance at t = 0"),
        ("k0", 1, "tick", "the tick its run began (0; a Session restarts vehicles)"),
        ("obs_P", 6, "kg m^2/s, kg m/s", "the observer's momentum P̂ = I T̂"),
        ("obs_P0", 6, "kg m^2/s, kg m/s", "P̂ at the observer's first tick"),
        ("obs_I", 6, "N s", "the observer's integral"),
        ("obs_r", 6, "N m, N", "its estimate of the external wrench, Ψ_B at the CoM"),
        ("obs_rate", 6, "N m, N", "the model's Ṗ at the last tick"),
    ],
)
S = STATE.idx
#: Per-vehicle outputs of a tick.
TICK = Layout(
    "tick",
    [
        ("dW", 6, "N m, N", "ΔW_c (Remark 3)"),
        ("W_act", 6, "N m, N", "the rotors' wrench M λ"),
        ("f_meas", 1, "N", "measured normal force"),
    ],
)
Y = TICK.idx
#: Per-rotor outputs of a tick (one row each, n rotors wide).
ROTOR_TICK = Layout(
    "rotor_tick",
    [
        ("lam_cmd", 1, "N", "commanded (clipped) thrust"),
        ("lam_u", 1, "N", "unclipped thrust M⁺ W"),
        ("lam", 1, "N", "actual thrust k_f ω²"),
        ("w_cmd", 1, "rad/s", "commanded rotor speed"),
        ("sat_lo", 1, "flag", "at the lower thrust limit"),
        ("sat_hi", 1, "flag", "at the upper thrust limit"),
    ],
)
YR = ROTOR_TICK.idx
#: A log row (one per logged tick and vehicle); per-rotor rows are ROTOR_TICK's.
LOG = Layout(
    "log",
    [
        ("H", 16, "m", "pose H^I_B"),
        ("T", 6, "rad/s, m/s", "body twist (ω, v)"),
        ("HID", 16, "m", "set-point H^I_D"),
        ("P", 6, "kg m^2/s, kg m/s", "momentum"),
        ("acc", K.ACC_SIZE, "J", "energy integrals (kernel.ACC)"),
        ("E_ref", 1, "J", "energy injected by the set-point / controller state"),
        ("contact", CONTACT_SIZE, "N, W", "contact state (environment.CONTACT)"),
        ("W_des", 6, "N m, N", "desired wrench"),
        ("dW", 6, "N m, N", "ΔW_c"),
        ("W_act", 6, "N m, N", "rotor wrench"),
        ("ft_meas", 6, "N m, N", "wall sensor reading"),
        ("f_meas", 1, "N", "measured normal force"),
        ("H_p", 1, "J", "the controller's potential V_c"),
        ("W_est", 6, "N m, N", "the observer's estimate of the external wrench"),
    ],
)
LG_ = LOG.idx
#: Per-vehicle facts about the controller that the loop needs.
CTRL_META = Layout(
    "ctrl_meta",
    [
        ("m_hat", 1, "kg", "mass whose weight the law compensates"),
        ("H_B_CS", 16, "m", "the point whose error the statistics report"),
    ],
)
CM = CTRL_META.idx

#: The batch's state and per-tick outputs (N leading).  ``inp`` (N, 2) holds
#: the controller's input records: [0] what the controller sees, [1] scratch for
#: the true state (the kernel's stages, energies).
Batch = namedtuple(
    "Batch",
    ["H", "P", "wr", "acc", "held", "contact", "status", "Tt", "W", "ext", "Y", "Yr", "S",
     "ST", "sat_time", "buf", "x", "xn", "inp"],
)  # fmt: skip
#: One vehicle's views of a Batch (``status`` apart) and its rotor workspace ``wk``.
One = namedtuple(
    "One",
    ["H", "P", "wr", "acc", "held", "contact", "Tt", "W", "ext", "Y", "Yr", "S", "ST",
     "sat_time", "buf", "x", "xn", "inp", "wk"],
)  # fmt: skip
#: Parameters: VEHICLE, ROTOR, allocation, ENV rows, controller params, CTRL_META.
Params = namedtuple("Params", ["veh", "rot", "alm", "env", "p", "cm"])
#: The log: LOG rows (L, N, ·), ROTOR_TICK rows (L, N, ·, n), controller state (L, N, n_x).
Logs = namedtuple("Logs", ["LG", "LR", "LX"])
#: Set-points: poses (K or 1, N or 1, 4, 4) and (T_ref, dT_ref) (K or 1, N or 1, 12).
Refs = namedtuple("Refs", ["H", "tw"])


@inline_core
def _one(i, bt, pr, wk):
    """Vehicle i's views of the batch (not reference counted: the batch arrays
    outlive every call that uses them), with its rotor workspace ``wk``.
    Inlined: a borrowed view must never be returned across a call."""
    v = One(
        borrow(bt.H[i]), borrow(bt.P[i]), borrow(bt.wr[i]), borrow(bt.acc[i]),
        borrow(bt.held[i]), borrow(bt.contact[i]), borrow(bt.Tt[i]),
        borrow(bt.W[i]), borrow(bt.ext[i]), borrow(bt.Y[i]), borrow(bt.Yr[i]), borrow(bt.S[i]),
        borrow(bt.ST[i]), borrow(bt.sat_time[i]), borrow(bt.buf[i]), borrow(bt.x[i]),
        borrow(bt.xn[i]), borrow(bt.inp[i]), borrow(wk),
    )  # fmt: skip
    q = Params(
        borrow(pr.veh[i]), borrow(pr.rot[i]), borrow(pr.alm[i]), borrow(pr.env[i]),
        borrow(pr.p[i]), borrow(pr.cm[i]),
    )  # fmt: skip
    return v, q


# _copy_pose and _potential_at take a pose either as an array or as a field of
# an input record (two specialisations); inlined, each call site gets its own.
@inline_core
def _copy_pose(src, dst):
    for a in range(4):
        for b in range(4):
            dst[a, b] = src[a, b]


@inline_core
def _potential_at(v, fns, q, H_ref, x):
    """The controller's potential at the true pose, reference ``H_ref``, state ``x``."""
    inq = v.inp[1]
    _copy_pose(v.H, inq.H)
    _copy_pose(H_ref, inq.H_ref)
    return potential_of(fns, inq, q.p, x)


@core
def _withdraw_wall(v, q, Jinv):
    """Remove the wall (a contact loss at ``Wall.until``): its stored energy
    ½ k d² goes with it, booked in E_contact so that the balance still closes,
    and the contact state is that of no wall."""
    env, veh = q.env, q.veh
    d = _gap(env, v.H, veh[V.r_E : V.r_E + 3])
    if d > 0.0:
        v.acc[K.A.E_contact] += 0.5 * env[E.k] * d * d
    env[E.wall] = 0.0
    K._contact_at(Body(v.H, v.P, v.wr, v.acc), Plant(veh, q.rot, env), Drive(v.held, v.held),
                  Jinv, v.contact)  # fmt: skip


@inline_core
def _obs(S_):
    """The observer's record of views into a STATE row."""
    return Obs(S_[S.obs_P : S.obs_P + 6], S_[S.obs_P0 : S.obs_P0 + 6],
               S_[S.obs_I : S.obs_I + 6], S_[S.obs_r : S.obs_r + 6],
               S_[S.obs_rate : S.obs_rate + 6])  # fmt: skip


@core
def _tick_begin(k, ref, rtw, v, q, fns, gp, nz):
    """First part of tick k of one vehicle (see the module docstring)."""
    veh, S_ = q.veh, v.S
    Jinv = local((3, 3))
    K._jinv(veh, Jinv)
    _twist_into(Jinv, veh[V.m], v.P, v.Tt)
    inp = v.inp[0]
    changed = k == 0
    for a in range(4):
        for b in range(4):
            if ref[a, b] != inp.H_ref[a, b]:
                changed = True
    for i in range(6):  # a potential may read the reference's twist too (a feedforward's)
        if rtw[i] != inp.T_ref[i] or rtw[6 + i] != inp.dT_ref[i]:
            changed = True
    if changed:
        if k > 0 and gp[G.energy] > 0.5:
            # the set-point moved: the spring's potential jumps (E_ref); the stage
            # record holds the last tick's reference twist until it gets this one's
            old = _potential_at(v, fns, q, inp.H_ref, v.x)
            inq = v.inp[1]
            for i in range(6):
                inq.T_ref[i] = rtw[i]
                inq.dT_ref[i] = rtw[6 + i]
            S_[S.E_ref] += _potential_at(v, fns, q, ref, v.x) - old
        _copy_pose(ref, inp.H_ref)
    for i in range(6):
        inp.T_ref[i] = rtw[i]
        inp.dT_ref[i] = rtw[6 + i]
    inp.t = k * gp[G.dt_c]
    held = v.held
    for i in range(6):
        inp.dW_c[i] = held[HD.dW_c + i]  # the last tick's (zeros before the first)
    for i in range(3):
        held[HD.wind + i] = gp[G.wind_mean + i] + S_[S.gust + i]
    if _wall_withdrawn(q.env, inp.t):
        _withdraw_wall(v, q, Jinv)
    if k == 0:  # the contact at the initial state
        K._contact_at(Body(v.H, v.P, v.wr, v.acc), Plant(veh, q.rot, q.env), Drive(held, held),
                      Jinv, v.contact)  # fmt: skip
    # the wall sensor
    p_tip = local(3)
    _tip_into(v.H, veh[V.r_E : V.r_E + 3], p_tip)
    v.Y[Y.f_meas] = _sensor_read_into(
        q.env, v.contact[CI.F : CI.F + 3], p_tip, gp[G.sensor_bias : G.sensor_bias + 6],
        gp[G.sensor_sig : G.sensor_sig + 2], gp[G.nz_sensor : G.nz_sensor + 2], nz,
        gp[G.sensor_alpha], k == 0, S_[S.y : S.y + 6],
    )  # fmt: skip
    if gp[G.ideal] > 0.5:
        _copy_pose(v.H, inp.H)
        for i in range(6):
            inp.T[i] = v.Tt[i]
    else:
        _measure_into(
            k, v.H, v.Tt, v.buf, int(gp[G.delay]), gp[G.sig : G.sig + 4],
            gp[G.nz_est : G.nz_est + 4], nz, inp.H, inp.T,
        )  # fmt: skip
    if gp[G.has_ws] > 0.5:
        _sensed_body_wrench(q.env, S_[S.y : S.y + 6], inp.H, inp.W_s)
        inp.has_ws = 1.0
    if gp[G.obs] > 0.5:  # the external-wrench observer, on the estimate
        ob = _obs(S_)
        _observer_begin(k == 0, veh[V.J : V.J + 9], veh[V.m], inp.T,
                        gp[G.obs_gain : G.obs_gain + 6], gp[G.dt_c], ob)  # fmt: skip
        if gp[G.obs_ws] > 0.5:
            for i in range(6):
                inp.W_s[i] = ob.r[i]
            inp.has_ws = 1.0
    # the stage record carries the tick's reference and sensed wrench
    inq = v.inp[1]
    inq.t = inp.t
    inq.has_ws = inp.has_ws
    _copy_pose(inp.H_ref, inq.H_ref)
    for i in range(6):
        inq.T_ref[i] = inp.T_ref[i]
        inq.dT_ref[i] = inp.dT_ref[i]
        inq.W_s[i] = inp.W_s[i]
        inq.dW_c[i] = inp.dW_c[i]


@core
def _tick_law(v, q, fns, gp):
    """The compiled controller's tick: W from ``wrench``, the next state from
    ``update``; a change of state that moves the potential is E_ref too."""
    inp = v.inp[0]
    wrench_of(fns, inp, q.p, v.x, v.W)
    n_x = v.x.shape[0]
    if n_x == 0:
        return
    update_of(fns, inp, q.p, v.x, v.W, v.xn)
    moved = False
    for j in range(n_x):
        if v.xn[j] != v.x[j]:
            moved = True
    if moved and gp[G.energy] > 0.5:
        v.S[S.E_ref] += _potential_at(v, fns, q, inp.H_ref, v.xn) - _potential_at(
            v, fns, q, inp.H_ref, v.x
        )
    for j in range(n_x):
        v.x[j] = v.xn[j]


@core
def _log_slot(k, last, gp):
    """The log row of tick k, or −1 if it is not logged (``last``: the vehicle's
    last tick, always logged)."""
    if gp[G.summary] > 0.5:
        if k == 0:
            return 0
        return 1 if last else -1
    every = int(gp[G.log_every])
    if k % every == 0:
        return k // every
    if last:  # the final tick, or a vehicle's stop: the next row
        return k // every + 1
    return -1


@core
def _write_log(slot, v, lg, Hp, i):
    """Log row ``slot`` of vehicle i."""
    row = lg.LG[slot, i]
    HID = v.inp[0].H_ref
    for a in range(4):
        for b in range(4):
            row[LG_.H + 4 * a + b] = v.H[a, b]
            row[LG_.HID + 4 * a + b] = HID[a, b]
    for j in range(6):
        row[LG_.T + j] = v.Tt[j]
        row[LG_.P + j] = v.P[j]
        row[LG_.W_des + j] = v.W[j]
        row[LG_.dW + j] = v.Y[Y.dW + j]
        row[LG_.W_act + j] = v.Y[Y.W_act + j]
        row[LG_.ft_meas + j] = v.S[S.y + j]
        row[LG_.W_est + j] = v.S[S.obs_r + j]
    for j in range(K.ACC_SIZE):
        row[LG_.acc + j] = v.acc[j]
    row[LG_.E_ref] = v.S[S.E_ref]
    for j in range(CONTACT_SIZE):
        row[LG_.contact + j] = v.contact[j]
    row[LG_.f_meas] = v.Y[Y.f_meas]
    row[LG_.H_p] = Hp  # the controller's potential, 0 without one
    Yr = v.Yr
    for r in range(Yr.shape[0]):
        for j in range(Yr.shape[1]):
            lg.LR[slot, i, r, j] = Yr[r, j]
    for j in range(v.x.shape[0]):
        lg.LX[slot, i, j] = v.x[j]
    v.S[S.log_k] = slot


# _tick_end and _run_vehicle (and the session's _session_vehicle) are inlined into
# their callers, and return once, at their end (numba's IR inliner has miscompiled
# inlined code: benchmarks/RESULTS.md).  As calls, each was compiled by LLVM over
# again: as itself, and, linked in, as part of each function up the chain to the
# driver (_tick_end in _run_vehicle and in _run_block).  Inlined, the first compile
# of the paper's loop is ~4 s shorter, and a tick no longer passes the vehicle's
# views down one more call (benchmarks/RESULTS.md, 2026-12-24).  _tick_begin and
# _tick_law stay calls: inlined as well they gained nothing more, and both at once
# miscompiled before.
@inline_core
def _tick_end(k, i, status, v, q, fns, gp, nz, lg):
    """Last part of tick k of vehicle i (``status`` before the tick); returns
    its status after the tick."""
    wr, Yr, S_, alm = v.wr, v.Yr, v.S, q.alm
    n = wr.shape[0]
    ideal = gp[G.ideal] > 0.5
    dt_c = gp[G.dt_c]
    t = k * dt_c
    lam, lam_u, slo, shi = Yr[YR.lam_cmd], Yr[YR.lam_u], Yr[YR.sat_lo], Yr[YR.sat_hi]
    dW = v.Y[Y.dW : Y.dW + 6]
    Wa = v.Y[Y.W_act : Y.W_act + 6]
    if gp[G.allocation] > 0.5:
        _allocate_priority_into(alm, v.W, lam, lam_u, slo, shi, Wa, dW, gp[G.torque_weight])
    else:
        _allocate_into(alm, v.W, lam, lam_u, slo, shi, Wa, dW)
    if ideal:  # no limits: the rotors deliver M⁺ W exactly
        for j in range(n):
            lam[j] = lam_u[j]
            slo[j] = 1.0 if lam_u[j] < alm[j, AL.lo] else 0.0
            shi[j] = 1.0 if lam_u[j] > alm[j, AL.hi] else 0.0
        for j in range(6):
            dW[j] = 0.0
    if gp[G.obs] > 0.5:  # the model's Ṗ with the commanded wrench W + ΔW_c = M λ_cmd
        W_cmd = local(6)
        for j in range(6):
            W_cmd[j] = v.W[j] + dW[j]
        inp = v.inp[0]
        _observer_end(q.veh[V.m], q.veh[V.g], inp.H, inp.T, W_cmd, _obs(S_))
    wcmd = Yr[YR.w_cmd]
    for j in range(n):
        wcmd[j] = np.sqrt(max(lam[j], 0.0) / q.rot[j, K.R.k_f])
    if k == 0:
        for j in range(n):
            wr[j] = wcmd[j]  # motors start at their first command (spun up, armed)
    held = v.held
    for j in range(6):
        held[HD.W_ext + j] = v.ext[j]
        held[HD.dW_c + j] = dW[j]
    lam_act = Yr[YR.lam]
    for j in range(n):
        lam_act[j] = lam_u[j] if ideal else q.rot[j, K.R.k_f] * wr[j] * wr[j]
    for a in range(6):
        s = 0.0
        for j in range(n):
            s += q.rot[j, K.R.col + a] * lam_act[j]
        Wa[a] = s
    last = k == int(gp[G.nticks]) or status != K.ST_OK
    # running statistics, energy balance included
    energy = gp[G.energy] > 0.5
    HID = v.inp[0].H_ref
    Hb = local((4, 4))
    H_CS = local((4, 4))
    for a in range(4):
        for b in range(4):
            Hb[a, b] = q.cm[CM.H_B_CS + 4 * a + b]
    _mul4_into(v.H, Hb, H_CS)
    Hp = _potential_at(v, fns, q, HID, v.x) if energy else 0.0
    en = local(ENERGY_SIZE)
    _energy_terms(
        v.H, v.P, v.acc, q.veh, q.env, EnergyInputs(S_[S.E_ref], Hp, q.cm[CM.m_hat], energy), en
    )
    if k == 0:
        S_[S.bal0] = en[EN.balance]
        S_[S.balp0] = en[EN.balance_phys]
    _stats_update(
        v.ST, v.sat_time, t, H_CS, HID, v.contact[CI.F_n], slo, shi, 0.0 if last else dt_c, energy,
        en[EN.balance] - S_[S.bal0], en[EN.H_cl],
    )  # fmt: skip
    slot = _log_slot(k, last, gp)
    if slot >= 0:
        _write_log(slot, v, lg, Hp, i)
    st = status
    if last:
        S_[S.stop] = k
    else:
        law = Law(fns, q.p, v.x, v.inp[1], gp[G.stage] > 0.5, ideal, energy)
        st = K._advance_one(
            Body(v.H, v.P, wr, v.acc), Plant(q.veh, q.rot, q.env), Drive(held, wcmd), law,
            gp[G.h], int(gp[G.nsub]), v.contact, v.wk,
        )  # fmt: skip
        if st != K.ST_OK:
            S_[S.fail] = t + dt_c
        if gp[G.nz_gust] >= 0:
            gust = S_[S.gust : S.gust + 3]
            _gust_advance(gust, gp[G.gust_a], gp[G.gust_b], nz[int(gp[G.nz_gust])])
    return st


@inline_core
def _borrow_logs(lg):
    return Logs(borrow(lg.LG), borrow(lg.LR), borrow(lg.LX))


@inline_core
def _run_vehicle(i, k0, k1, refs, noise, bt, pr, fns, gp, lg):
    """Ticks k0 .. k1 − 1 of vehicle i with its compiled controller; returns its status."""
    # the batch-wide arrays, borrowed for the block: the per-tick views of them
    # would otherwise count references on counters that every thread shares
    refs, lg = Refs(borrow(refs.H), borrow(refs.tw)), _borrow_logs(lg)
    noise, gp = borrow(noise), borrow(gp)
    ir = i if refs.H.shape[1] > 1 else 0
    st = bt.status[i]
    wk = np.empty((K.WK_SIZE, bt.wr.shape[1]))  # the one heap allocation per vehicle and call
    v, q = _one(i, bt, pr, wk)
    for k in range(k0, k1):
        kr = k if refs.H.shape[0] > 1 else 0
        nz = noise[i, k - k0]
        _tick_begin(k, refs.H[kr, ir], refs.tw[kr, ir], v, q, fns, gp, nz)
        _tick_law(v, q, fns, gp)
        st = _tick_end(k, i, st, v, q, fns, gp, nz, lg)
        if v.S[S.stop] >= 0:
            break
    return st


@njit(**JIT)
def _run_block(span, refs, noise, bt, pr, fns, gp, lg):
    """Ticks span[0] .. span[1] − 1 of vehicles span[2] .. span[3] − 1.

    Compiled without the GIL (``nogil``): :func:`run_block_parallel` runs it
    on several threads at once, each on its own vehicles.  (numba's
    ``prange`` cannot take the controller's function pointers.)"""
    k0, k1, i0, i1 = span
    for i in range(i0, i1):
        if bt.S[i, S.stop] >= 0:
            continue
        bt.status[i] = _run_vehicle(i, k0, k1, refs, noise, bt, pr, fns, gp, lg)


def run_block_serial(k0, k1, refs, noise, bt, pr, fns, gp, lg):
    """Ticks k0 .. k1 − 1 of every running vehicle, on this thread."""
    _run_block_bound((k0, k1, 0, bt.H.shape[0]), refs, noise, bt, pr, fns, gp, lg)


class Bound:
    """A compiled driver called without numba's per-call typing.

    numba types every argument at every call; for the named tuples of arrays
    this loop takes that is ~0.5 ms (a Python path per array), as much as
    hundreds of physics steps.  A :class:`Bound` resolves the compiled entry
    point once per *kind* of arguments (dtype, rank, layout and writability of
    every array, named tuples included) and calls it directly; the kind of a
    named tuple is computed once per object (the loop reuses a run's tuples).
    """

    def __init__(self, dispatcher):
        self.dispatcher = dispatcher
        self.entries = {}
        self.seen = {}

    def _kind(self, a):
        if isinstance(a, np.ndarray):
            return (a.dtype.str, a.ndim, a.flags.c_contiguous, a.flags.writeable)
        if isinstance(a, tuple):
            hit = self.seen.get(id(a))
            if hit is not None and hit[0] is a:
                return hit[1]
            k = (type(a).__name__, tuple(self._kind(x) for x in a))
            self.seen[id(a)] = (a, k)  # the reference keeps the id from being reused
            return k
        if isinstance(a, (bool, np.bool_)):
            return "bool"
        if isinstance(a, (int, np.integer)):
            return "int"
        if isinstance(a, (float, np.floating)):
            return "float"
        if isinstance(a, Inline):
            return ("inline", a.key)  # its key is its numba type
        return type(a).__name__  # a first-class function: its class names its signature

    def release(self):
        """Forget the run's tuples (and so free its arrays): at the end of a run."""
        self.seen.clear()

    def __call__(self, *args):
        key = tuple(self._kind(a) for a in args)
        entry = self.entries.get(key)
        if entry is None:
            import numba

            with compiling():
                entry = self.dispatcher.compile(tuple(numba.typeof(a) for a in args))
            self.entries[key] = entry
        return entry(*args)


def run_block_parallel(k0, k1, refs, noise, bt, pr, fns, gp, lg):
    """Ticks k0 .. k1 − 1 of every running vehicle, the vehicles split over
    ``numba.get_num_threads()`` threads (contiguous slices, one call each)."""
    import numba

    N = bt.H.shape[0]
    n = max(1, min(numba.get_num_threads(), N))
    if n == 1:
        run_block_serial(k0, k1, refs, noise, bt, pr, fns, gp, lg)
        return
    from concurrent.futures import ThreadPoolExecutor

    cuts = [N * j // n for j in range(n + 1)]
    # threads for this call only: a pool left alive would make later code (a
    # sweep's process pool) see a threaded process and start its workers slowly
    with ThreadPoolExecutor(n, thread_name_prefix="phuav-loop") as pool:
        jobs = [
            pool.submit(_run_block_bound, (k0, k1, a, b), refs, noise, bt, pr, fns, gp, lg)
            for a, b in zip(cuts[:-1], cuts[1:])
        ]
        for job in jobs:
            job.result()


@njit(**JIT)
def _begin(k, b, refs, noise, bt, pr, fns, gp):
    """:func:`_tick_begin` of tick k for every running vehicle (``b``: the
    tick's row of the block's noise; ``refs`` the tick's set-points)."""
    for i in range(bt.H.shape[0]):
        if bt.S[i, S.stop] >= 0:
            continue
        v, q = _one(i, bt, pr, bt.Yr[i])  # no physics here: any 2-D array for wk
        ir = i if refs.H.shape[1] > 1 else 0
        _tick_begin(k, refs.H[0, ir], refs.tw[0, ir], v, q, fns, gp, noise[i, b])


@njit(**JIT)
def _law(bt, pr, fns, gp):
    """:func:`_tick_law` for every running vehicle (a compiled controller between
    Python steps: a reference given as a function of time, a Python environment)."""
    for i in range(bt.H.shape[0]):
        if bt.S[i, S.stop] >= 0:
            continue
        v, q = _one(i, bt, pr, bt.Yr[i])
        _tick_law(v, q, fns, gp)


@njit(**JIT)
def _end(k, b, noise, bt, pr, fns, gp, lg):
    """:func:`_tick_end` of tick k for every running vehicle."""
    for i in range(bt.H.shape[0]):
        if bt.S[i, S.stop] >= 0:
            continue
        wk = np.empty((K.WK_SIZE, bt.wr.shape[1]))
        v, q = _one(i, bt, pr, wk)
        bt.status[i] = _tick_end(k, i, bt.status[i], v, q, fns, gp, noise[i, b], lg)


# ------------------------------------------------------------ a Session's drivers
# A Session (phuav.sim.simulator.Session) stops between a tick's measurement and
# its law, where its caller acts (a Gymnasium step: the policy sees the tick's
# estimate, then its action drives the law).  Each vehicle counts its own ticks
# from S.k0 (the global tick its run began), so that one vehicle can restart
# while the others go on; a Simulator.run has k0 = 0 for every vehicle.  The
# cores are the ones above, called in the same order tick by tick.


@inline_core
def _session_vehicle(i, k0, k1, refs, noise, bt, pr, fns, gp, lg):
    """The law and end of ticks k0 .. k1 − 1 of vehicle i, each followed by
    the begin of the next tick; ``noise`` holds the rows of ticks k0 .. k1.
    Returns the vehicle's status."""
    refs, lg = Refs(borrow(refs.H), borrow(refs.tw)), _borrow_logs(lg)
    noise, gp = borrow(noise), borrow(gp)
    ir = i if refs.H.shape[1] > 1 else 0
    st = bt.status[i]
    wk = np.empty((K.WK_SIZE, bt.wr.shape[1]))
    v, q = _one(i, bt, pr, wk)
    o = int(v.S[S.k0])
    for k in range(k0, k1):
        _tick_law(v, q, fns, gp)
        st = _tick_end(k - o, i, st, v, q, fns, gp, noise[i, k - k0], lg)
        if v.S[S.stop] >= 0:
            break
        nz = noise[i, k + 1 - k0]
        _tick_begin(k + 1 - o, refs.H[0, ir], refs.tw[0, ir], v, q, fns, gp, nz)
    return st


@njit(**JIT)
def _session_block(span, refs, noise, bt, pr, fns, gp, lg):
    """:func:`_session_vehicle` for the running vehicles span[2] .. span[3] − 1
    (ticks span[0] .. span[1] − 1); without the GIL, as :func:`_run_block`."""
    k0, k1, i0, i1 = span
    for i in range(i0, i1):
        if bt.S[i, S.stop] >= 0:
            continue
        bt.status[i] = _session_vehicle(i, k0, k1, refs, noise, bt, pr, fns, gp, lg)


@njit(**JIT)
def _session_begin(idx, k, refs, noise, bt, pr, fns, gp):
    """:func:`_tick_begin` of global tick k for vehicles ``idx`` (their own tick
    k − k0: 0 for a vehicle that starts now); ``noise`` (N, 1, n_kinds, 3)."""
    for i in idx:
        v, q = _one(i, bt, pr, bt.Yr[i])
        ir = i if refs.H.shape[1] > 1 else 0
        kl = k - int(v.S[S.k0])
        _tick_begin(kl, refs.H[0, ir], refs.tw[0, ir], v, q, fns, gp, noise[i, 0])


@njit(**JIT)
def _session_move_reference(idx, H_new, refs, bt, pr, fns, gp):
    """Set vehicles ``idx``'s set-point to ``H_new[i]`` before their next law
    (in force at once); the spring's potential jump is E_ref, as when a
    keyframe moves it (:func:`_tick_begin`)."""
    for i in idx:
        v, q = _one(i, bt, pr, bt.Yr[i])
        inp = v.inp[0]
        if gp[G.energy] > 0.5:
            v.S[S.E_ref] += _potential_at(v, fns, q, H_new[i], v.x) - _potential_at(
                v, fns, q, inp.H_ref, v.x
            )
        _copy_pose(H_new[i], refs.H[0, i])
        _copy_pose(H_new[i], inp.H_ref)
        _copy_pose(H_new[i], v.inp[1].H_ref)


@njit(**JIT)
def _session_set_params(idx, p_new, bt, pr, fns, gp):
    """Give vehicles ``idx`` the controller parameters ``p_new[i]`` from their
    next law on; the jump of the controller's potential is E_ref (energy the
    change of gains injects)."""
    for i in idx:
        v, q = _one(i, bt, pr, bt.Yr[i])
        if gp[G.energy] > 0.5:
            H_ref = v.inp[0].H_ref
            old = _potential_at(v, fns, q, H_ref, v.x)
            for j in range(pr.p.shape[1]):
                pr.p[i, j] = p_new[i, j]
            v.S[S.E_ref] += _potential_at(v, fns, q, H_ref, v.x) - old
            _copy_pose(H_ref, v.inp[1].H_ref)
        else:
            for j in range(pr.p.shape[1]):
                pr.p[i, j] = p_new[i, j]


_run_block_bound = Bound(_run_block)
_session_block_bound = Bound(_session_block)
session_begin = Bound(_session_begin)
session_move_reference = Bound(_session_move_reference)
session_set_params = Bound(_session_set_params)


def session_block(k0, k1, refs, noise, bt, pr, fns, gp, lg, pool=None):
    """Ticks k0 .. k1 − 1 of a Session's running vehicles (:func:`_session_vehicle`),
    split over the threads of ``pool`` (a ThreadPoolExecutor the Session keeps)
    or on this thread."""
    N = bt.H.shape[0]
    n = 1 if pool is None else max(1, min(pool._max_workers, N))
    if n == 1:
        _session_block_bound((k0, k1, 0, N), refs, noise, bt, pr, fns, gp, lg)
        return
    cuts = [N * j // n for j in range(n + 1)]
    jobs = [
        pool.submit(_session_block_bound, (k0, k1, a, b), refs, noise, bt, pr, fns, gp, lg)
        for a, b in zip(cuts[:-1], cuts[1:])
    ]
    for job in jobs:
        job.result()


#: The Python-driven tick's compiled parts, for every running vehicle.
begin_serial = Bound(_begin)
law_serial = Bound(_law)
end_serial = Bound(_end)


def release():
    """Let go of the arrays of the run that just ended (:meth:`Bound.release`)."""
    for b in (_run_block_bound, begin_serial, law_serial, end_serial, _session_block_bound,
              session_begin, session_move_reference, session_set_params):  # fmt: skip
        b.release()
