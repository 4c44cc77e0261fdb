"""The EB-PBC with an energy tank: passivity at the actuator limits (docs/model.md §3.8).

The law is the EB-PBC's (36)–(40), the same core
(:func:`phuav.control.ebpbc._ebpbc_wrench_into`), evaluated with a *virtual*
set-point ``H*_D`` and stiffnesses ``K*_t, K*_o`` kept in the controller's
state.  A virtual storage, the tank (``T = ½ x_t²`` in ``[T_min, T_max]``),
pays for every non-passive power of the controller, measured at the controller
rate on the estimated state:

* moving the set-point or the stiffness toward the commanded ones (the spring
  energy the move injects; the move is cut short when the tank cannot pay);
* the saturation power ``ΔW_cᵀ Δq`` of the last tick, when positive;
* the sampled-data mismatch that a time-domain passivity observer measures
  (hold, latency, noise), net of what damping injection (40) dissipated, which
  fills the tank.

When the tank would fall below ``T_min`` the controller retreats the virtual
set-point toward the vehicle until the released spring energy covers the
deficit; when the observer sees the loop generate energy faster than a
threshold (latency, the hold), a passivity controller scales the damping
injection down until it stops (:class:`Passivity`).  Everything is logged
as the controller's state (``ctrl_tank`` and one cumulative column per flow, J).

:class:`TankEBPBC` is a compiled controller of :mod:`phuav.control.interface`
like :class:`~phuav.control.ebpbc.EBPBC`; ``enforce=False`` keeps the ledger
but lets every move through (a variable-stiffness EB-PBC whose tank only
watches).
"""

from __future__ import annotations

import functools
import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from phuav._jit import core, inline_core, local
from phuav._layout import Layout
from phuav.control.ebpbc import (
    EBPBC,
    _damping_power,
    _ebpbc_potential,
    _ebpbc_wrench_into,
)
from phuav.control.ebpbc import PARAMS as EB
from phuav.control.interface import ControllerSpec, compile_controller, input_arrays
from phuav.lie.se3 import (
    _cross_into,
    _inv_into,
    _mul4_into,
    _se3_exp_into,
    _se3_log_into,
    _so3_exp_into,
)
from phuav.model.checks import matrix, require_positive_definite
from phuav.model.vehicle import AL, ALLOCATION, MAX_PRIORITY_ROTORS, allocation_rows

__all__ = [
    "TankEBPBC",
    "Observer",
    "Passivity",
    "Governor",
    "TANK_STATE",
    "TANK_PARAMS",
    "MAX_STIFFNESS_KEYFRAMES",
    "MAX_DELAY_TICKS",
]

EB_SIZE = EB.size
E_ = EB.idx
#: Most stiffness keyframes a TankEBPBC takes (a fixed table in its parameters).
MAX_STIFFNESS_KEYFRAMES = 32
#: Bisection halvings for a partial set-point move or retreat (2⁻²⁴ of the way).
BISECTIONS = 24
#: The leak of the observer's recent generation per tick (a ~10-tick window).
GEN_WINDOW = 0.9
#: Longest sensing latency, in controller ticks, the passivity observer pairs for.
MAX_DELAY_TICKS = 4
_HIST = MAX_DELAY_TICKS + 1
#: Most rotors the governor's allocation model holds (as the priority allocation).
MAX_GOV_ROTORS = MAX_PRIORITY_ROTORS
_ALW = ALLOCATION.size

#: The tank controller's parameters: the EB-PBC's block, then the tank's.
TANK_PARAMS = Layout(
    "tank_ebpbc",
    [
        ("eb", EB_SIZE, "", "the EB-PBC's parameters (phuav.control.ebpbc.PARAMS)"),
        ("T_min", 1, "J", "lowest tank energy"),
        ("T_max", 1, "J", "highest tank energy (more is spilled)"),
        ("enforce", 1, "flag", "1: limit the moves and retreat; 0: only keep the ledger"),
        ("delay", 1, "ticks", "sensing latency: the observer pairs a wrench with the "
         "displacement measured this many ticks later"),
        ("tau_m", 1, "s", "motor time constant the observer models (0: none)"),
        ("beta_min", 1, "", "lowest scale of the damping injection K_d"),
        ("beta_down", 1, "", "its factor at a tick the tank is empty and the loop generated"),
        ("beta_up", 1, "1/tick", "its recovery per tick otherwise"),
        ("gen_max", 1, "J", "recent generation that triggers it even with energy in the tank"),
        ("n_k", 1, "", "stiffness keyframes in the table"),
        ("k_t", MAX_STIFFNESS_KEYFRAMES, "s", "their times (increasing)"),
        ("k_Kt", 9 * MAX_STIFFNESS_KEYFRAMES, "N/m", "K_t at each, row-major"),
        ("k_Ko", 9 * MAX_STIFFNESS_KEYFRAMES, "N m/rad", "K_o at each, row-major"),
        ("gov", 1, "flag", "1: the feasibility governor and the attitude yield are on"),
        ("margin", 1, "N", "thrust kept clear of each rotor's limits by the governor"),
        ("yield_max", 1, "rad", "largest yield of the attitude set-point"),
        ("yield_rate", 1, "rad/s", "fastest change of the yield"),
        ("n_rot", 1, "", "rotors in the governor's allocation model"),
        ("alloc", _ALW * MAX_GOV_ROTORS, "m, 1, N",
         "the flight stack's allocation rows (phuav.model.vehicle.ALLOCATION)"),
    ],
)  # fmt: skip
P_ = TANK_PARAMS.idx

#: The tank controller's state (logged as ``ctrl_<name>``).
TANK_STATE = Layout(
    "tank_state",
    [
        ("tank", 1, "J", "tank energy T = ½ x_t²"),
        ("tank_damp", 1, "J", "filled by damping injection (40), cumulative"),
        ("tank_mismatch", 1, "J", "drained by the sampled-data mismatch (TDPO), cumulative"),
        ("tank_sat", 1, "J", "drained by positive saturation power ΔW_cᵀ Δq, cumulative"),
        ("tank_ref", 1, "J", "paid for set-point and stiffness moves (net), cumulative"),
        ("tank_spill", 1, "J", "not stored above T_max, cumulative"),
        ("tank_unpaid", 1, "J", "deficit no retreat could cover, cumulative (0 expected)"),
        ("sp", 12, "m", "virtual set-point H*_D: R row-major, then position"),
        ("Kt", 9, "N/m", "virtual K*_t, row-major"),
        ("Ko", 9, "N m/rad", "virtual K*_o, row-major"),
        ("prev", 12, "m", "last tick's estimated pose (R row-major, position)"),
        ("W_last", 6, "N m, N", "the wrench sent at the last tick"),
        ("lag_w", 6, "N m, N", "the rotors' modelled wrench now (its desired part)"),
        ("lag_d", 6, "N m, N", "and its saturation part (ΔW_c)"),
        (
            "W_hist",
            6 * _HIST,
            "N m, N",
            "the modelled delivered wrench over each past tick, newest first",
        ),
        ("dW_hist", 6 * _HIST, "N m, N", "its saturation part, newest first"),
        ("beta", 1, "", "scale of the damping injection K_d in force (1: the paper's)"),
        ("gen", 1, "J", "the observer's recent generation: leaky sum of E_mis"),
        ("t_prev", 1, "s", "last tick's time"),
        ("armed", 1, "flag", "1 after the first tick"),
        (
            "gov_v",
            1,
            "N",
            "the set-point's static demand: its largest thrust-limit "
            "violation (≤ 0: feasible with the margin)",
        ),
        ("gov_s", 1, "", "the fraction of the set-point's move the governor let through"),
        ("att_yield", 1, "rad", "the attitude set-point's yield"),
        ("att_axis", 3, "", "its axis (world frame, unit)"),
    ],
)
X = TANK_STATE.idx


# ------------------------------------------------------------------ cores
@inline_core
def _pose_from(x, off, H):
    """H (4, 4) from the 12 numbers x[off : off + 12] (R row-major, position)."""
    for a in range(3):
        for b in range(3):
            H[a, b] = x[off + 3 * a + b]
        H[a, 3] = x[off + 9 + a]
        H[3, a] = 0.0
    H[3, 3] = 1.0


@inline_core
def _pose_to(H, x, off):
    for a in range(3):
        for b in range(3):
            x[off + 3 * a + b] = H[a, b]
        x[off + 9 + a] = H[a, 3]


@inline_core
def _log_between(A, B, xi):
    """xi = log(A⁻¹ B)∨ (ω, v): the body twist that carries pose A to pose B."""
    Ai = local((4, 4))
    _inv_into(A, Ai)
    rel = local((4, 4))
    _mul4_into(Ai, B, rel)
    _se3_log_into(rel, xi)


@inline_core
def _set_stiffness(c, Kt, Ko):
    """Write K_t, G_t = ½ tr(K_t) I − K_t and G_o (34) into an EB-PBC block ``c``."""
    trt = 0.5 * (Kt[0] + Kt[4] + Kt[8])
    tro = 0.5 * (Ko[0] + Ko[4] + Ko[8])
    for a in range(3):
        for b in range(3):
            j = 3 * a + b
            d = 1.0 if a == b else 0.0
            c[E_.K_t + j] = Kt[j]
            c[E_.G_t + j] = trt * d - Kt[j]
            c[E_.G_o + j] = tro * d - Ko[j]


@inline_core
def _eb_block(p, Kt, Ko, c):
    """The EB-PBC parameter block of ``p`` with the stiffnesses Kt, Ko."""
    for j in range(EB_SIZE):
        c[j] = p[P_.eb + j]
    _set_stiffness(c, Kt, Ko)


@inline_core
def _block(p, x, c):
    """The EB-PBC parameter block with the state's virtual stiffnesses and its
    damping injection scaled by β."""
    _eb_block(p, x[X.Kt : X.Kt + 9], x[X.Ko : X.Ko + 9], c)
    b = x[X.beta]
    for j in range(36):
        c[E_.K_d + j] *= b


@inline_core
def _virtual(p, x, c, HD):
    """The spring the state holds: its EB-PBC block ``c`` and set-point ``HD``."""
    _block(p, x, c)
    _pose_from(x, X.sp, HD)


@core
def _commanded_stiffness(p, t, Kt, Ko):
    """K_t(t), K_o(t) of the keyframe table: linear between keyframes, held outside."""
    n = int(p[P_.n_k])
    i = 0
    while i + 1 < n and p[P_.k_t + i + 1] <= t:
        i += 1
    if i + 1 >= n or t <= p[P_.k_t + i]:
        w = 0.0
        j = i
    else:
        t0 = p[P_.k_t + i]
        t1 = p[P_.k_t + i + 1]
        w = (t - t0) / (t1 - t0)
        j = i + 1
    for m in range(9):
        Kt[m] = (1.0 - w) * p[P_.k_Kt + 9 * i + m] + w * p[P_.k_Kt + 9 * j + m]
        Ko[m] = (1.0 - w) * p[P_.k_Ko + 9 * i + m] + w * p[P_.k_Ko + 9 * j + m]


#: A set-point and stiffness move, from (HD0, Kt0, Ko0) along the twist xi
#: to (Kt1, Ko1); its state at a fraction s goes into an :data:`End`.
Move = namedtuple("Move", ["HD0", "xi", "Kt0", "Ko0", "Kt1", "Ko1"])
End = namedtuple("End", ["HD", "Kt", "Ko"])


@core
def _move_state(mv, s, end):
    """The state after the fraction s of the move ``mv``, into ``end``: set-point
    ``HD0 exp(s xi)``, stiffness ``(1 − s) K0 + s K1``."""
    u = local(6)
    for j in range(6):
        u[j] = s * mv.xi[j]
    E4 = local((4, 4))
    _se3_exp_into(u, E4)
    _mul4_into(mv.HD0, E4, end.HD)
    for j in range(9):
        end.Kt[j] = (1.0 - s) * mv.Kt0[j] + s * mv.Kt1[j]
        end.Ko[j] = (1.0 - s) * mv.Ko0[j] + s * mv.Ko1[j]


@core
def _move_cost(p, H, mv, s, end):
    """H_p at pose H after the fraction s of the move ``mv`` (its state into ``end``)."""
    _move_state(mv, s, end)
    c = local(EB_SIZE)
    _eb_block(p, end.Kt, end.Ko, c)
    return _ebpbc_potential(c, H, end.HD)


@core
def _bisect(p, H, mv, V0, bound, end, grow):
    """The fraction of the move whose cost H_p(s) − V0 is ``bound``, by bisection
    from the side where the cost is within it: s = 0 (``grow``: the largest such
    s) or s = 1 (the smallest); the move's state there into ``end``; returns the cost."""
    good = 0.0 if grow else 1.0
    bad = 1.0 - good
    for _ in range(BISECTIONS):
        mid = 0.5 * (good + bad)
        if _move_cost(p, H, mv, mid, end) - V0 <= bound:
            good = mid
        else:
            bad = mid
    return _move_cost(p, H, mv, good, end) - V0


@inline_core
def _push(x, off, w):
    """Shift the wrench history x[off : off + 6·_HIST] by one and put w first."""
    for j in range(6 * _HIST - 1, 5, -1):
        x[off + j] = x[off + j - 6]
    for j in range(6):
        x[off + j] = w[j]


# ------------------------------------------------ the feasibility governor
@core
def _static_violation(p, Kt, Ko, pos, HD, f_w):
    """The static demand of the set-point ``HD`` (docs/model.md §3.8, the governor):
    the wrench (36) that holds the vehicle at rest with Ψ_CS at ``pos`` and the
    set-point's attitude, against the spring (stiffness Kt, Ko) toward HD and
    gravity.  Returns its largest violation of the thrust box less the margin,
    max_k max(λ_min,k + m − λ_k, λ_k − λ_max,k + m) with λ = M⁺ W (N; ≤ 0:
    feasible); its force in the world frame goes into ``f_w``."""
    c = local(EB_SIZE)
    _eb_block(p, Kt, Ko, c)
    Hcs = local((4, 4))
    for a in range(4):
        for b in range(4):
            Hcs[a, b] = HD[a, b]
    for a in range(3):
        Hcs[a, 3] = pos[a]
    HcsB = local((4, 4))
    for a in range(4):
        for b in range(4):
            HcsB[a, b] = p[P_.eb + E_.H_CS_B + 4 * a + b]
    H = local((4, 4))
    _mul4_into(Hcs, HcsB, H)
    zero = local(6)
    for j in range(6):
        zero[j] = 0.0
    W = local(6)
    _ebpbc_wrench_into(c, H, zero, HD, W)
    for a in range(3):
        f_w[a] = H[a, 0] * W[3] + H[a, 1] * W[4] + H[a, 2] * W[5]
    m = p[P_.margin]
    v = -math.inf
    for k in range(int(p[P_.n_rot])):
        o = P_.alloc + _ALW * k
        lam = 0.0
        for j in range(6):
            lam += p[o + AL.M_pinv + j] * W[j]
        v = max(v, p[o + AL.lo] + m - lam, lam - p[o + AL.hi] + m)
    return v


@core
def _yielded(Rr, axis, th, HD):
    """HD[:3, :3] = exp(th axis~) Rr: the attitude set-point yielded (the rest kept)."""
    w = local(3)
    for a in range(3):
        w[a] = th * axis[a]
    Q = local((3, 3))
    _so3_exp_into(w, Q)
    for a in range(3):
        for b in range(3):
            HD[a, b] = Q[a, 0] * Rr[0, b] + Q[a, 1] * Rr[1, b] + Q[a, 2] * Rr[2, b]


@core
def _yield_tick(inp, p, x, pos, HD0, Href, xn, Rt):
    """The attitude yield of the tick (docs/model.md §3.8): the smallest rotation
    of the commanded attitude, about the axis that turns the thrust axis toward the
    static demand's force, that makes the demand feasible at the virtual set-point's
    position (at most ``yield_max``); the state's yield moves toward it at
    ``yield_rate``.  The yielded attitude goes into ``Rt``; returns the violation
    at the virtual set-point as it stands (``gov_v``)."""
    Kt = x[X.Kt : X.Kt + 9]
    Ko = x[X.Ko : X.Ko + 9]
    f = local(3)
    v_now = _static_violation(p, Kt, Ko, pos, HD0, f)
    HD = local((4, 4))
    for a in range(4):
        for b in range(4):
            HD[a, b] = HD0[a, b]
    for a in range(3):
        for b in range(3):
            HD[a, b] = Href[a, b]
    v0 = _static_violation(p, Kt, Ko, pos, HD, f)
    want = 0.0
    axis = local(3)
    for a in range(3):
        axis[a] = x[X.att_axis + a]
    if v0 > 0.0:
        # the thrust axis (body z) of the vehicle at the commanded attitude
        z = local(3)
        for a in range(3):
            z[a] = 0.0
            for b in range(3):
                z[a] += HD[a, b] * p[P_.eb + E_.H_CS_B + 4 * b + 2]
        n = local(3)
        _cross_into(z, f, n)
        sn = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        cs = z[0] * f[0] + z[1] * f[1] + z[2] * f[2]
        if sn > 1e-9 * (abs(cs) + sn):
            cap = min(math.atan2(sn, cs), p[P_.yield_max])
            for a in range(3):
                n[a] /= sn
            _yielded(Href, n, cap, HD)
            v_cap = _static_violation(p, Kt, Ko, pos, HD, f)
            if v_cap < v0:
                for a in range(3):
                    axis[a] = n[a]
                if v_cap > 0.0:
                    want = cap
                else:  # the smallest feasible yield, by bisection
                    good = cap
                    bad = 0.0
                    for _ in range(BISECTIONS):
                        mid = 0.5 * (good + bad)
                        _yielded(Href, n, mid, HD)
                        if _static_violation(p, Kt, Ko, pos, HD, f) <= 0.0:
                            good = mid
                        else:
                            bad = mid
                    want = good
    dt = max(inp.t - x[X.t_prev], 0.0) if x[X.armed] > 0.5 else 0.0
    step = p[P_.yield_rate] * dt
    th = x[X.att_yield]
    th += min(max(want - th, -step), step)
    xn[X.att_yield] = th
    for a in range(3):
        xn[X.att_axis + a] = axis[a]
    _yielded(Href, axis, th, HD)
    for a in range(3):
        for b in range(3):
            Rt[a, b] = HD[a, b]
    return v_now


@core
def _governed(p, pos, mv, end):
    """The largest fraction s of the move ``mv`` whose static demand violates the
    thrust box by no more than at s = 0 (or not at all), by bisection from s = 0
    (docs/model.md §3.8, the governor); the move's state at s stays in ``end``."""
    f = local(3)
    _move_state(mv, 0.0, end)
    bound = max(_static_violation(p, end.Kt, end.Ko, pos, end.HD, f), 0.0)
    _move_state(mv, 1.0, end)
    if _static_violation(p, end.Kt, end.Ko, pos, end.HD, f) <= bound:
        return 1.0
    good = 0.0
    bad = 1.0
    for _ in range(BISECTIONS):
        mid = 0.5 * (good + bad)
        _move_state(mv, mid, end)
        if _static_violation(p, end.Kt, end.Ko, pos, end.HD, f) <= bound:
            good = mid
        else:
            bad = mid
    _move_state(mv, good, end)
    return good


@core
def _storage(p, x, H):
    """S(H) = H_p(H; H*_D, K*) − m̂ g z: the controller's storage seen from its port."""
    c = local(EB_SIZE)
    HD = local((4, 4))
    _virtual(p, x, c, HD)
    return _ebpbc_potential(c, H, HD) - p[P_.eb + E_.m] * p[P_.eb + E_.g] * H[2, 3]


@core
def _delivered(inp, p, x, xn, dt):
    """The wrench the rotors delivered over the last tick, modelled: the command
    W_{k−1} + ΔW_{k−1} held, followed by a first-order lag τ_m (the motors, as
    the kernel has them); its average over the tick, desired and saturation
    parts apart, goes first in W_hist and dW_hist (docs/model.md §3.8)."""
    tau = p[P_.tau_m]
    if tau > 0.0 and dt > 0.0:
        eps = math.exp(-dt / tau)
        phi = tau / dt * (1.0 - eps)
    else:
        eps = 0.0
        phi = 0.0
    first = x[X.armed] < 1.5  # the motors start at their first command
    avg_w = local(6)
    avg_d = local(6)
    for j in range(6):
        w = x[X.W_last + j]
        dw = inp.dW_c[j]
        a = w if first else x[X.lag_w + j]
        b = dw if first else x[X.lag_d + j]
        avg_w[j] = w + (a - w) * phi
        avg_d[j] = dw + (b - dw) * phi
        xn[X.lag_w + j] = w + (a - w) * eps
        xn[X.lag_d + j] = dw + (b - dw) * eps
    _push(xn, X.W_hist, avg_w)
    _push(xn, X.dW_hist, avg_d)


@core
def _observe(inp, p, x, H, xn):
    """The tank's flows over the last tick (docs/model.md §3.8) into ``xn``;
    returns the tank energy after them."""
    T = xn[X.tank]
    if x[X.armed] < 0.5:
        return T
    Hp = local((4, 4))
    _pose_from(x, X.prev, Hp)
    dq = local(6)
    _log_between(Hp, H, dq)
    dt = inp.t - x[X.t_prev]
    _delivered(inp, p, x, xn, dt)
    # the displacement measured now happened `delay` ticks ago, under the wrench
    # delivered then (docs/model.md §3.8)
    d = 6 * int(p[P_.delay])
    e_del = 0.0
    e_sat = 0.0
    for j in range(6):
        e_del += xn[X.W_hist + d + j] * dq[j]
        e_sat += xn[X.dW_hist + d + j] * dq[j]
    c = local(EB_SIZE)
    _block(p, x, c)
    d_hat = _damping_power(c, inp.T) * max(dt, 0.0)
    e_mis = e_del + _storage(p, x, H) - _storage(p, x, Hp) + d_hat
    e_sat = max(e_sat, 0.0)
    T1 = T + d_hat - e_mis - e_sat
    # the passivity controller: when the loop generated more than gen_max over the
    # last ~10 ticks, the damping injection (the term that latency and the hold
    # turn active) is scaled down; it recovers while the loop is passive
    w = GEN_WINDOW * x[X.gen] + e_mis
    xn[X.gen] = w
    if p[P_.enforce] > 0.5 and w > p[P_.gen_max]:
        xn[X.beta] = max(p[P_.beta_min], x[X.beta] * p[P_.beta_down])
    else:
        xn[X.beta] = min(1.0, x[X.beta] + p[P_.beta_up])
    xn[X.tank_damp] += d_hat
    xn[X.tank_mismatch] += e_mis
    xn[X.tank_sat] += e_sat
    return T1


@core
def _potential_with(p, H, HD, Kt, Ko):
    """H_p (33) at pose H of the spring toward HD with stiffness Kt, Ko."""
    c = local(EB_SIZE)
    _eb_block(p, Kt, Ko, c)
    return _ebpbc_potential(c, H, HD)


@core
def _one_move(p, H, mv, V0, T, xn, retreat, end):
    """The move ``mv`` of the virtual spring (V0 its potential at s = 0) paid from
    the tank at energy T: cut short where the tank would fall below T_min, or
    (``retreat``) the smallest retreat that refills it to T_min; its state into
    ``end``; returns its cost, the spring energy it injects (a deficit that even a
    full retreat cannot cover is added to ``tank_unpaid``)."""
    T_min = p[P_.T_min]
    if retreat:
        need = T_min - T
        if V0 <= need:  # all of the spring's energy is not enough
            cost = _move_cost(p, H, mv, 1.0, end) - V0
            xn[X.tank_unpaid] += need + cost  # the tank is refilled to T_min by it
            return cost
        return _bisect(p, H, mv, V0, -need, end, False)  # releases `need`
    cost = _move_cost(p, H, mv, 1.0, end) - V0
    budget = T - T_min
    if p[P_.enforce] > 0.5 and cost > budget:
        cost = _bisect(p, H, mv, V0, max(budget, 0.0), end, True)
    return cost


@core
def _tank_update(inp, p, x, W, xn):
    """The tank controller's tick (docs/model.md §3.8)."""
    for j in range(x.shape[0]):
        xn[j] = x[j]
    H, _, Href = input_arrays(inp)
    T = _observe(inp, p, x, H, xn)
    enforce = p[P_.enforce] > 0.5
    HD0 = local((4, 4))
    _pose_from(x, X.sp, HD0)
    Kt0 = x[X.Kt : X.Kt + 9]
    Ko0 = x[X.Ko : X.Ko + 9]
    c = local(EB_SIZE)
    _block(p, x, c)
    V0 = _ebpbc_potential(c, H, HD0)
    Kt1 = local(9)
    Ko1 = local(9)
    target = local((4, 4))
    retreat = enforce and T < p[P_.T_min]
    if retreat:  # toward the estimated pose of Ψ_CS, stiffness kept
        Hcs = local((4, 4))
        for a in range(4):
            for b in range(4):
                Hcs[a, b] = p[P_.eb + E_.H_B_CS + 4 * a + b]
        _mul4_into(H, Hcs, target)
        for j in range(9):
            Kt1[j] = Kt0[j]
            Ko1[j] = Ko0[j]
    else:
        for a in range(4):
            for b in range(4):
                target[a, b] = Href[a, b]
        _commanded_stiffness(p, inp.t, Kt1, Ko1)
    end = End(local((4, 4)), local(9), local(9))
    gov = p[P_.gov] > 0.5
    xi = local(6)
    if retreat or not gov:
        _log_between(HD0, target, xi)
        cost = _one_move(p, H, Move(HD0, xi, Kt0, Ko0, Kt1, Ko1), V0, T, xn, retreat, end)
        if gov:  # the retreat overrides the governor: nothing of the command goes through
            f = local(3)
            xn[X.gov_v] = _static_violation(p, Kt0, Ko0, target[:3, 3], HD0, f)
            xn[X.gov_s] = 0.0
    else:  # the governor: the attitude yield, then the governed move (docs/model.md §3.8)
        pos = local(3)
        Hcs = local((4, 4))
        for a in range(4):
            for b in range(4):
                Hcs[a, b] = p[P_.eb + E_.H_B_CS + 4 * a + b]
        _mul4_into(H, Hcs, target)
        for a in range(3):
            pos[a] = target[a, 3]
        for a in range(4):
            for b in range(4):
                target[a, b] = HD0[a, b]
        xn[X.gov_v] = _yield_tick(inp, p, x, pos, HD0, Href, xn, target)
        # the yield: the set-point's attitude, at its position (what the tank can pay)
        _log_between(HD0, target, xi)
        cost = _one_move(p, H, Move(HD0, xi, Kt0, Ko0, Kt0, Ko0), V0, T, xn, False, end)
        HD1 = local((4, 4))
        for a in range(4):
            for b in range(4):
                HD1[a, b] = end.HD[a, b]
                target[a, b] = end.HD[a, b]
        for a in range(3):
            target[a, 3] = Href[a, 3]
        # then the position and stiffness, as far as the static demand stays feasible:
        # the fraction s of the move, then that much of it paid from the tank
        _log_between(HD1, target, xi)
        s_gov = _governed(p, pos, Move(HD1, xi, Kt0, Ko0, Kt1, Ko1), end)
        xn[X.gov_s] = s_gov
        for j in range(6):
            xi[j] *= s_gov
        for j in range(9):
            Kt1[j] = end.Kt[j]
            Ko1[j] = end.Ko[j]
        V1 = _potential_with(p, H, HD1, Kt0, Ko0)
        mv = Move(HD1, xi, Kt0, Ko0, Kt1, Ko1)
        cost += _one_move(p, H, mv, V1, T - cost, xn, False, end)
    T -= cost
    T += xn[X.tank_unpaid] - x[X.tank_unpaid]
    xn[X.tank_ref] += cost
    _pose_to(end.HD, xn, X.sp)
    for j in range(9):
        xn[X.Kt + j] = end.Kt[j]
        xn[X.Ko + j] = end.Ko[j]
    T_max = p[P_.T_max]
    if T > T_max:
        xn[X.tank_spill] += T - T_max
        T = T_max
    xn[X.tank] = T
    _pose_to(H, xn, X.prev)
    for j in range(6):
        xn[X.W_last + j] = W[j]
    xn[X.t_prev] = inp.t
    xn[X.armed] = min(x[X.armed] + 1.0, 2.0)


# ---------------------------------------------- the controller interface
def _wrench(inp, p, x, W):
    """(36)–(40) with the virtual set-point and stiffness of the state."""
    H, T, _ = input_arrays(inp)
    c = local(EB_SIZE)
    HD = local((4, 4))
    _virtual(p, x, c, HD)
    _ebpbc_wrench_into(c, H, T, HD, W)


def _update(inp, p, x, W, x_next):
    _tank_update(inp, p, x, W, x_next)


def _potential(inp, p, x):
    """H_p (33) of the virtual spring (the tank is the controller's, not the loop's)."""
    H, T, _ = input_arrays(inp)
    c = local(EB_SIZE)
    HD = local((4, 4))
    _virtual(p, x, c, HD)
    return _ebpbc_potential(c, H, HD)


def _dissipation(inp, p, x):
    """β Tᵀ K_d T (51), with the damping scale in force."""
    c = local(EB_SIZE)
    _block(p, x, c)
    return _damping_power(c, inp.T)


@functools.cache
def tank_functions():
    """The tank controller's compiled functions (compiled or loaded once)."""
    return compile_controller(_wrench, _update, potential=_potential, dissipation=_dissipation)


def _positive(name, value):
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"tank {name} must be a finite energy > 0 J; got {value!r}")
    return v


@dataclass(frozen=True)
class Observer:
    """What the tank's passivity observer knows of the loop (docs/model.md §3.8).

    delay : the sensing latency in controller ticks (0 to MAX_DELAY_TICKS): each
        wrench is paired with the displacement measured that much later.
    tau_m : s, the motor time constant the observer models (0: the rotors deliver
        the command at once, as in the ideal loop).
    """

    delay: int = 0
    tau_m: float = 0.0


@dataclass(frozen=True)
class Passivity:
    """The passivity controller on the damping injection (docs/model.md §3.8):
    when the observer's recent generation passes ``gen_max`` (J) the damping's
    scale β is multiplied by ``beta_down`` (not below ``beta_min``); otherwise
    it recovers by ``beta_up`` per tick, up to 1."""

    beta_min: float = 0.1
    beta_down: float = 0.8
    beta_up: float = 0.002
    gen_max: float = 0.15


@dataclass(frozen=True)
class Governor:
    """The feasibility governor and the attitude yield (docs/model.md §3.8).

    Each tick the set-point's *static demand* (the wrench that would hold the
    vehicle at rest where it is, at the set-point's attitude, against the spring)
    is allocated with the flight stack's M⁺ and checked against the thrust limits
    less ``margin``.  Its attitude yields, by at most ``max_yield_deg`` and at
    ``yield_rate_deg`` per second, toward the smallest turn of the thrust axis
    that makes the demand feasible; its position (and stiffness) moves toward the
    commanded one only as far as the demand stays feasible (or no less feasible
    than it is).  What each costs the spring is paid from the tank, as any move.

    vehicle : the :class:`~phuav.model.vehicle.Multirotor` whose allocation the
        flight stack runs (its M⁺ and thrust limits).
    margin : N of thrust kept clear of each rotor's limits.
    max_yield_deg, yield_rate_deg : the largest yield and its fastest change.
    """

    vehicle: object
    margin: float = 0.2
    max_yield_deg: float = 15.0
    yield_rate_deg: float = 10.0


class TankEBPBC:
    """The EB-PBC (36)–(40) with an energy tank and variable stiffness (docs/model.md §3.8).

    Parameters (keyword only)
    ----------
    ebpbc : :class:`~phuav.control.ebpbc.EBPBC`, the law, its damping, mass and
        centre of stiffness; its K_t and K_o are the stiffness at t = 0.
    initial, min, max : J, the tank's initial energy T(0) and its bounds
        0 < min ≤ initial ≤ max.
    stiffness : optional list of ``(t, K_t, K_o)`` keyframes (s; (3,), (3, 3);
        linear in between, held outside); default: the EB-PBC's gains throughout.
    enforce : True limits the moves and retreats the set-point when the tank is
        low; False only keeps the ledger (every move goes through).
    H_ID0 : (4, 4) the initial virtual set-point (the reference at t = 0).
    observer : :class:`Observer`, what the passivity observer knows of the loop
        (the sensing latency in ticks, the motor time constant).
    passivity : :class:`Passivity`, the passivity controller on the damping.
    governor : :class:`Governor` (or None: no governor, no yield), what the
        set-point may ask of the rotors.
    """

    def __init__(self, *, ebpbc: EBPBC, initial=5.0, min=0.1, max=10.0, stiffness=None,
                 enforce=True, H_ID0=None, observer=None, passivity=None,
                 governor=None):  # fmt: skip
        if getattr(ebpbc, "inertia", None) is not None:
            raise ValueError(
                "TankEBPBC: the tank's law is the regulation law; give it an EBPBC without "
                "inertia= (the tracking feedforward is not built for the tank yet)"
            )
        self.ebpbc = ebpbc
        self.T0 = _positive("initial", initial)
        self.T_min = _positive("min", min)
        self.T_max = _positive("max", max)
        if not self.T_min <= self.T0 <= self.T_max:
            raise ValueError(
                f"tank energies must satisfy 0 < min <= initial <= max; got min={min}, "
                f"initial={initial}, max={max} (J)"
            )
        self.enforce = bool(enforce)
        observer = observer or Observer()
        passivity = passivity or Passivity()
        self.observer, self.passivity = observer, passivity
        delay, tau_m = observer.delay, observer.tau_m
        if not (isinstance(delay, (int, np.integer)) and 0 <= delay <= MAX_DELAY_TICKS):
            raise ValueError(
                f"tank delay must be a whole number of controller ticks in [0, "
                f"{MAX_DELAY_TICKS}] (the sensing latency over the controller period); got "
                f"{delay!r}"
            )
        self.delay = int(delay)
        kf = stiffness or [(0.0, ebpbc.K_t, ebpbc.K_o)]
        if len(kf) > MAX_STIFFNESS_KEYFRAMES:
            raise ValueError(
                f"at most {MAX_STIFFNESS_KEYFRAMES} stiffness keyframes; got {len(kf)}"
            )
        rows = []
        for i, (t, Kt, Ko) in enumerate(kf):
            Kt = matrix(f"stiffness keyframe {i} K_t", Kt, 3, "N/m")
            Ko = matrix(f"stiffness keyframe {i} K_o", Ko, 3, "N m/rad")
            require_positive_definite(f"stiffness keyframe {i} K_t", Kt)
            require_positive_definite(f"stiffness keyframe {i} K_o", Ko)
            rows.append((float(t), Kt, Ko))
        ts = [r[0] for r in rows]
        if any(b <= a for a, b in zip(ts, ts[1:])) or not all(map(math.isfinite, ts)):
            raise ValueError(f"stiffness keyframe times must be finite and increasing; got {ts}")
        self.stiffness = rows
        self.H_ID0 = np.eye(4) if H_ID0 is None else np.asarray(H_ID0, dtype=np.float64)
        p = np.zeros(TANK_PARAMS.size)
        p[TANK_PARAMS.slice("eb")] = ebpbc.params
        p[P_.T_min], p[P_.T_max] = self.T_min, self.T_max
        p[P_.enforce] = 1.0 if self.enforce else 0.0
        p[P_.delay] = self.delay
        tau_m = float(tau_m)
        if not (math.isfinite(tau_m) and tau_m >= 0):
            raise ValueError(f"tank tau_m must be a motor time constant >= 0 s; got {tau_m!r}")
        p[P_.tau_m] = tau_m
        pc = passivity
        for name, v in (("beta_min", pc.beta_min), ("beta_down", pc.beta_down),
                        ("beta_up", pc.beta_up)):  # fmt: skip
            v = float(v)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"tank {name} must be in (0, 1]; got {v!r}")
            p[getattr(P_, name)] = v
        p[P_.gen_max] = _positive("gen_max", pc.gen_max)
        p[P_.n_k] = len(rows)
        for i, (t, Kt, Ko) in enumerate(rows):
            p[P_.k_t + i] = t
            p[P_.k_Kt + 9 * i : P_.k_Kt + 9 * i + 9] = Kt.ravel()
            p[P_.k_Ko + 9 * i : P_.k_Ko + 9 * i + 9] = Ko.ravel()
        self.governor = governor
        if governor is not None and self.enforce:
            self._pack_governor(p, governor)
        p.setflags(write=False)
        self._p = p

    @staticmethod
    def _pack_governor(p, g: Governor):
        v = g.vehicle
        n = v.n_rotors
        if n > MAX_GOV_ROTORS:
            raise ValueError(f"tank governor: at most {MAX_GOV_ROTORS} rotors; the vehicle has {n}")
        rows = allocation_rows(v.allocation_matrix, v.allocation_pinv, v.thrust_min,
                               v.thrust_max)  # fmt: skip
        margin = float(g.margin)
        span = float(np.min(v.thrust_max - v.thrust_min))
        if not (math.isfinite(margin) and 0.0 <= margin < 0.5 * span):
            raise ValueError(
                f"tank governor margin must be in [0, {0.5 * span:.3g}) N (half the "
                f"smallest thrust range); got {g.margin!r}"
            )
        for name, val, what in (
            ("max_yield_deg", g.max_yield_deg, "an angle in [0, 90] deg"),
            ("yield_rate_deg", g.yield_rate_deg, "a rate >= 0 deg/s"),
        ):
            val = float(val)
            top = 90.0 if name == "max_yield_deg" else math.inf
            if not (math.isfinite(val) and 0.0 <= val <= top):
                raise ValueError(f"tank governor {name} must be {what}; got {val!r}")
        p[P_.gov] = 1.0
        p[P_.margin] = margin
        p[P_.yield_max] = math.radians(float(g.max_yield_deg))
        p[P_.yield_rate] = math.radians(float(g.yield_rate_deg))
        p[P_.n_rot] = n
        p[P_.alloc : P_.alloc + rows.size] = rows.ravel()

    @property
    def params(self) -> np.ndarray:
        return self._p

    def x0(self) -> np.ndarray:
        """The initial state: full tank at T(0), the virtual set-point at H_ID0
        and the stiffness of the first keyframe."""
        x = np.zeros(TANK_STATE.size)
        x[X.tank] = self.T0
        x[X.beta] = 1.0
        H = self.H_ID0
        x[TANK_STATE.slice("sp")] = np.concatenate([H[:3, :3].ravel(), H[:3, 3]])
        x[TANK_STATE.slice("prev")] = x[TANK_STATE.slice("sp")]
        x[TANK_STATE.slice("Kt")] = self.stiffness[0][1].ravel()
        x[TANK_STATE.slice("Ko")] = self.stiffness[0][2].ravel()
        x[X.gov_s] = 1.0
        x[X.att_axis] = 1.0
        return x

    def compiled(self) -> ControllerSpec:
        return ControllerSpec(
            tank_functions(),
            self._p,
            state_names=TANK_STATE.entry_names(),
            x0=self.x0(),
            gravity_mass=self.ebpbc.mass,
            H_B_CS=self.ebpbc.H_B_CS,
            name="EB-PBC + tank" if self.enforce else "EB-PBC (tank watching)",
        )

    def __repr__(self) -> str:
        return (
            f"TankEBPBC({self.ebpbc!r}, tank {self.T0} J in [{self.T_min}, {self.T_max}] J, "
            f"{len(self.stiffness)} stiffness keyframe(s), enforce={self.enforce})"
        )
