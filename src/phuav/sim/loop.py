"""The closed loop at the controller rate, compiled: one implementation, two drivers.

A controller tick of one vehicle is two cores:

* :func:`_tick_begin`: the true twist, the set-point (and the energy E_ref it
  injects when it moves), and the estimate the controller sees
  (:func:`phuav.sensing._measure_into`);
* :func:`_tick_end`: given the desired wrench, the allocation
  (:func:`phuav.vehicle._allocate_into`), rotor speed commands, the held wind,
  user wrench and ΔW_c, the wall sensor, the running statistics
  (:func:`phuav.results._stats_update` with the energies of
  :func:`phuav.results._energy_terms`), the log, and the physics up to the
  next tick (:func:`phuav._kernel._advance_one`).

Between them comes the controller.  For the built-in EB-PBC it is the
compiled law (36)–(40) and :func:`run_block_serial`/:func:`run_block_parallel`
run whole blocks of ticks for each vehicle in one call (vehicles in parallel,
each one's state staying in cache); any other controller is called from Python
between :func:`begin_*` and :func:`end_*`, one tick at a time.  Both drivers
call the same two cores, so they give the same numbers.

Vehicles are independent: a vehicle whose state diverges stops at the tick
that finds it (logged as its last tick); the others go on.

Arrays (N vehicles, n rotors), all C-ordered float64 unless said:

``H`` (N, 4, 4), ``P`` (N, 6), ``wr`` (N, n), ``acc`` (N, ACC_SIZE), ``held``
(N, HELD_SIZE), ``contact`` (N, 7), ``status`` (N,) int64: the kernel's state.
``HIDc`` (N, 4, 4) the set-point in use; ``Tt``, ``Hm``, ``Tm``, ``W`` the
tick's true twist, estimate and desired wrench; ``Y`` (N, Y_SIZE) and ``Yr``
(N, YR_SIZE, n) the tick's other outputs; ``S`` (N, S_SIZE) per-vehicle loop
state; ``ST`` (N, ST_SIZE) and ``sat_time`` (N, n) the statistics; ``buf``
(N, delay + 1, 22) the estimator's ring buffer; ``LG`` (L, N, L_SIZE) and
``LR`` (L, N, LR_SIZE, n) the log; ``gp`` (G_SIZE,) the loop's settings;
``noise`` (B, n_kinds, N, 3) the block's standard-normal draws.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from phuav._jit import JIT, borrow, core, local
from phuav.control.ebpbc import C_HCS, C_M, _ebpbc_potential, _ebpbc_wrench_into, _unpack_into
from phuav.lie.se3 import _mul4_into
from phuav.model.dynamics import _twist_into
from phuav.model.environment import _gust_advance, _sensor_read_into
from phuav.model.sensing import _measure_into
from phuav.model.vehicle import A_HI, A_LO, _allocate_into
from phuav.sim import kernel as K
from phuav.sim.results import _energy_terms, _stats_update

# settings gp
(G_DT_C, G_H, G_NSUB, G_NTICKS, G_LOGEVERY, G_SUMMARY, G_IDEAL, G_HASCTRL, G_DELAY) = range(9)
G_SIG = 9  # (σ_R, σ_p, σ_ω, σ_v)
G_NZE = 13  # their noise rows
G_WMEAN = 17  # mean wind (3)
G_GA, G_GB, G_NZG = 20, 21, 22  # gust filter a, b, noise row
G_SBIAS = 23  # sensor bias (6)
G_SSIG = 29  # sensor (σ_τ, σ_f)
G_NZS = 31  # their noise rows
G_SALPHA = 33
G_SIZE = 34

# per-vehicle loop state S
S_EREF, S_FAIL, S_STOP, S_LOGK, S_GU, S_Y, S_BAL0, S_BALP0 = 0, 1, 2, 3, 4, 7, 13, 14
S_SIZE = 15
# tick outputs Y
Y_DW, Y_WACT, Y_FT, Y_FMEAS = 0, 6, 12, 18
Y_SIZE = 19
# per-rotor tick outputs Yr
YR_LCMD, YR_LU, YR_LACT, YR_WCMD, YR_SLO, YR_SHI = range(6)
YR_SIZE = 6
# log row LG
L_H, L_T, L_HID, L_P, L_ACC, L_EREF, L_CONTACT = 0, 16, 22, 38, 44, 52, 53
L_W, L_DW, L_WACT, L_FT, L_FMEAS, L_HP = 60, 66, 72, 78, 84, 85
L_SIZE = 86
# per-rotor log row LR: Yr's first rows
LR_SIZE = YR_SIZE


@core
def _tick_begin(k, ref, H, P, HIDc, Tt, Hm, Tm, S, buf, veh, ctrl, gp, nz):
    """First half of tick k of one vehicle (see the module docstring)."""
    Jinv = local((3, 3))
    for a in range(3):
        for b in range(3):
            Jinv[a, b] = veh[K.V_JINV + 3 * a + b]
    _twist_into(Jinv, veh[K.V_M], P, Tt)
    changed = k == 0
    for a in range(4):
        for b in range(4):
            if ref[a, b] != HIDc[a, b]:
                changed = True
    if changed:
        if k > 0 and gp[G_HASCTRL] > 0.5:
            # the set-point moved: the spring's potential jumps (E_ref)
            S[S_EREF] += _ebpbc_potential(ctrl, H, ref) - _ebpbc_potential(ctrl, H, HIDc)
        for a in range(4):
            for b in range(4):
                HIDc[a, b] = ref[a, b]
    if gp[G_IDEAL] < 0.5:
        _measure_into(
            k, H, Tt, buf, int(gp[G_DELAY]), gp[G_SIG : G_SIG + 4], gp[G_NZE : G_NZE + 4], nz,
            Hm, Tm,
        )  # fmt: skip


@core
def _log_slot(k, last, gp):
    """The log row of tick k, or −1 if it is not logged (``last``: the vehicle's
    last tick, always logged)."""
    if gp[G_SUMMARY] > 0.5:
        if k == 0:
            return 0
        return 1 if last else -1
    every = int(gp[G_LOGEVERY])
    if k % every == 0:
        return k // every
    if last:  # the final tick, or a vehicle's stop: the next row
        return k // every + 1
    return -1


@core
def _tick_end(
    k, H, P, wr, acc, held, contact, status, HIDc, Tt, W, ext, Y, Yr, S, ST, sat_time,
    veh, rot, alm, ctrl, env, gp, nz, LG, LR, wk,
):  # fmt: skip
    """Second half of tick k of one vehicle; returns its status after the tick."""
    H, P, wr, acc, held = borrow(H), borrow(P), borrow(wr), borrow(acc), borrow(held)
    contact, HIDc, Tt, W, ext = borrow(contact), borrow(HIDc), borrow(Tt), borrow(W), borrow(ext)
    Y, Yr, S, ST, sat_time = borrow(Y), borrow(Yr), borrow(S), borrow(ST), borrow(sat_time)
    veh, rot, alm, ctrl, env = borrow(veh), borrow(rot), borrow(alm), borrow(ctrl), borrow(env)
    gp, nz, LG, LR, wk = borrow(gp), borrow(nz), borrow(LG), borrow(LR), borrow(wk)
    n = wr.shape[0]
    ideal = gp[G_IDEAL] > 0.5
    has_ctrl = gp[G_HASCTRL] > 0.5
    dt_c = gp[G_DT_C]
    t = k * dt_c
    lam = Yr[YR_LCMD]
    lam_u = Yr[YR_LU]
    slo = Yr[YR_SLO]
    shi = Yr[YR_SHI]
    dW = Y[Y_DW : Y_DW + 6]
    Wa = Y[Y_WACT : Y_WACT + 6]
    _allocate_into(alm, W, lam, lam_u, slo, shi, Wa, dW)
    if ideal:  # no limits: the rotors deliver M⁺ W exactly
        for j in range(n):
            lam[j] = lam_u[j]
            slo[j] = 1.0 if lam_u[j] < alm[j, A_LO] else 0.0
            shi[j] = 1.0 if lam_u[j] > alm[j, A_HI] else 0.0
        for i in range(6):
            dW[i] = 0.0
    wcmd = Yr[YR_WCMD]
    for j in range(n):
        wcmd[j] = np.sqrt(max(lam[j], 0.0) / rot[j, K.R_KF])
    if k == 0:
        for j in range(n):
            wr[j] = wcmd[j]  # motors start at their first command (spun up, armed)
    for i in range(3):
        held[i] = gp[G_WMEAN + i] + S[S_GU + i]
    for i in range(6):
        held[3 + i] = ext[i]
        held[9 + i] = dW[i]
    if k == 0:  # the contact at the initial state
        K._advance_one(
            H, P, wr, acc, veh, rot, ctrl, HIDc, env, held, wcmd, gp[G_H], 0, ideal, has_ctrl,
            contact, wk,
        )  # fmt: skip
    lam_act = Yr[YR_LACT]
    for j in range(n):
        lam_act[j] = lam_u[j] if ideal else rot[j, K.R_KF] * wr[j] * wr[j]
    for i in range(6):
        s = 0.0
        for j in range(n):
            s += rot[j, K.R_COL + i] * lam_act[j]
        Wa[i] = s
    # the wall sensor
    p_tip = local(3)
    for a in range(3):
        p_tip[a] = H[a, 3]
        for b in range(3):
            p_tip[a] += H[a, b] * veh[K.V_RE + b]
    Y[Y_FMEAS] = _sensor_read_into(
        env, contact[4:7], p_tip, gp[G_SBIAS : G_SBIAS + 6], gp[G_SSIG : G_SSIG + 2],
        gp[G_NZS : G_NZS + 2], nz, gp[G_SALPHA], k == 0, S[S_Y : S_Y + 6],
    )  # fmt: skip
    for i in range(6):
        Y[Y_FT + i] = S[S_Y + i]
    last = k == int(gp[G_NTICKS]) or status != K.ST_OK
    # running statistics, energy balance included
    H_CS = local((4, 4))
    Hp = 0.0
    if has_ctrl:
        Hb = local((4, 4))
        _unpack_into(ctrl, C_HCS, Hb)
        _mul4_into(H, Hb, H_CS)
        Hp = _ebpbc_potential(ctrl, H, HIDc)
    else:
        for a in range(4):
            for b in range(4):
                H_CS[a, b] = H[a, b]
    en = local(6)
    _energy_terms(H, P, acc, S[S_EREF], Hp, veh, env, ctrl[C_M], has_ctrl, en)
    if k == 0:
        S[S_BAL0] = en[5]
        S[S_BALP0] = en[3]
    _stats_update(
        ST, sat_time, t, H_CS, HIDc, contact[0], slo, shi, 0.0 if last else dt_c, has_ctrl,
        en[5] - S[S_BAL0], en[4],
    )  # fmt: skip
    slot = _log_slot(k, last, gp)
    if slot >= 0:
        row = LG[slot]
        for a in range(4):
            for b in range(4):
                row[L_H + 4 * a + b] = H[a, b]
                row[L_HID + 4 * a + b] = HIDc[a, b]
        for i in range(6):
            row[L_T + i] = Tt[i]
            row[L_P + i] = P[i]
            row[L_W + i] = W[i]
            row[L_DW + i] = dW[i]
            row[L_WACT + i] = Wa[i]
            row[L_FT + i] = Y[Y_FT + i]
        for i in range(K.ACC_SIZE):
            row[L_ACC + i] = acc[i]
        row[L_EREF] = S[S_EREF]
        for i in range(7):
            row[L_CONTACT + i] = contact[i]
        row[L_FMEAS] = Y[Y_FMEAS]
        row[L_HP] = Hp  # H_p (33), 0 without an EB-PBC controller
        for r in range(YR_SIZE):
            for j in range(n):
                LR[slot, r, j] = Yr[r, j]
        S[S_LOGK] = slot
    if last:
        S[S_STOP] = k
        return status
    st = K._advance_one(
        H, P, wr, acc, veh, rot, ctrl, HIDc, env, held, wcmd, gp[G_H], int(gp[G_NSUB]), ideal,
        has_ctrl, contact, wk,
    )  # fmt: skip
    if st != K.ST_OK:
        S[S_FAIL] = t + dt_c
    if gp[G_NZG] >= 0:
        _gust_advance(S[S_GU : S_GU + 3], gp[G_GA], gp[G_GB], nz[int(gp[G_NZG])])
    return st


@core
def _run_vehicle(
    i, k0, k1, refs, noise, H, P, wr, acc, held, contact, status, HIDc, Tt, Hm, Tm, W, ext,
    Y, Yr, S, ST, sat_time, buf, LG, LR, veh, rot, alm, ctrl, env, gp, wk,
):  # fmt: skip
    """Ticks k0 .. k1 − 1 of vehicle i with the EB-PBC law (36)–(40); returns its status."""
    ideal = gp[G_IDEAL] > 0.5
    ir = i if refs.shape[1] > 1 else 0
    st = status[i]
    for k in range(k0, k1):
        kr = k if refs.shape[0] > 1 else 0
        nz = noise[k - k0, :, i]
        _tick_begin(
            k, refs[kr, ir], H[i], P[i], HIDc[i], Tt[i], Hm[i], Tm[i], S[i], buf[i], veh[i],
            ctrl[i], gp, nz,
        )  # fmt: skip
        if ideal:
            _ebpbc_wrench_into(ctrl[i], H[i], Tt[i], HIDc[i], W[i])
        else:
            _ebpbc_wrench_into(ctrl[i], Hm[i], Tm[i], HIDc[i], W[i])
        st = _tick_end(
            k, H[i], P[i], wr[i], acc[i], held[i], contact[i], st, HIDc[i], Tt[i], W[i],
            ext[i], Y[i], Yr[i], S[i], ST[i], sat_time[i], veh[i], rot[i], alm[i], ctrl[i],
            env[i], gp, nz, LG[:, i], LR[:, i], wk,
        )  # fmt: skip
        if S[i, S_STOP] >= 0:
            break
    return st


def _make_block(loop):
    """Whole blocks of ticks of the built-in EB-PBC loop, ``loop`` over vehicles
    (``range`` or ``prange``; a factory for the reason given in
    :func:`phuav._kernel._make_advance`)."""

    def run_block(
        k0, k1, refs, noise, H, P, wr, acc, held, contact, status, HIDc, Tt, Hm, Tm, W, ext,
        Y, Yr, S, ST, sat_time, buf, LG, LR, veh, rot, alm, ctrl, env, gp,
    ):  # fmt: skip
        for i0 in loop(H.shape[0]):
            i = np.int64(i0)  # prange's index may be unsigned
            if S[i, S_STOP] >= 0:
                continue
            wk = np.empty((K.WK_SIZE, wr.shape[1]))
            status[i] = _run_vehicle(
                i, k0, k1, refs, noise, H, P, wr, acc, held, contact, status, HIDc, Tt, Hm, Tm,
                W, ext, Y, Yr, S, ST, sat_time, buf, LG, LR, veh, rot, alm, ctrl, env, gp, wk,
            )  # fmt: skip

    return run_block


def _make_begin(loop):
    """:func:`_tick_begin` of tick k for every running vehicle."""

    def begin(k, b, refs, noise, H, P, HIDc, Tt, Hm, Tm, S, buf, veh, ctrl, gp):
        for i0 in loop(H.shape[0]):
            i = np.int64(i0)  # prange's index may be unsigned
            if S[i, S_STOP] >= 0:
                continue
            _tick_begin(
                k, refs[0, i if refs.shape[1] > 1 else 0], H[i], P[i], HIDc[i], Tt[i], Hm[i],
                Tm[i], S[i], buf[i], veh[i], ctrl[i], gp, noise[b, :, i],
            )  # fmt: skip

    return begin


def _make_end(loop):
    """:func:`_tick_end` of tick k for every running vehicle."""

    def end(
        k, b, noise, H, P, wr, acc, held, contact, status, HIDc, Tt, W, ext, Y, Yr, S, ST,
        sat_time, LG, LR, veh, rot, alm, ctrl, env, gp,
    ):  # fmt: skip
        for i0 in loop(H.shape[0]):
            i = np.int64(i0)  # prange's index may be unsigned
            if S[i, S_STOP] >= 0:
                continue
            wk = np.empty((K.WK_SIZE, wr.shape[1]))
            status[i] = _tick_end(
                k, H[i], P[i], wr[i], acc[i], held[i], contact[i], status[i], HIDc[i], Tt[i],
                W[i], ext[i], Y[i], Yr[i], S[i], ST[i], sat_time[i], veh[i], rot[i], alm[i],
                ctrl[i], env[i], gp, noise[b, :, i], LG[:, i], LR[:, i], wk,
            )  # fmt: skip

    return end


run_block_serial = njit(**JIT)(_make_block(range))
run_block_parallel = njit(parallel=True, **JIT)(_make_block(prange))
begin_serial = njit(**JIT)(_make_begin(range))
begin_parallel = njit(parallel=True, **JIT)(_make_begin(prange))
end_serial = njit(**JIT)(_make_end(range))
end_parallel = njit(parallel=True, **JIT)(_make_end(prange))
