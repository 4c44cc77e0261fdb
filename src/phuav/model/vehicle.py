"""Fully-actuated multirotors built from a list of rotors (Section III of [R19]).

A rotor k sits at ``ξ_k`` in the body frame Ψ_B, thrusts ``λ_k ≥ 0`` along the
unit axis ``u_k`` and produces a drag torque ``γ σ_k λ_k`` along ``u_k``.  The
body control wrench is (12)::

    W^B_c = (τ, f) = M λ,   column k of M = (ξ_k × u_k + γ σ_k u_k ; u_k).

``Hexarotor.betax()`` is the paper's fixed-tilt planar hexarotor with the
parameters of docs/model.md §2 (:mod:`phuav.model.betax`, each number with its source).

Actuation (as on the real vehicle): the desired wrench is allocated by
``λ = M⁺ W`` (``M⁻¹`` for six rotors) and clipped to ``[thrust_min,
thrust_max]``; the rotors follow their commanded speed ``ω_cmd = √(λ/k_f)``
with a first-order lag; the thrust is ``k_f ω²``.  An armed motor never stops:
at PWM_MIN it idles, so ``thrust_min`` is an idle thrust, not zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from phuav._jit import core, gufunc, inline_core, local
from phuav._layout import Layout
from phuav.lie import se3
from phuav.model.betax import BETAX, IDLE_THRUST
from phuav.model.betax import EE_LENGTH as EE_LENGTH  # re-exported (drawings)
from phuav.model.checks import finite, positive, require_positive_definite, require_symmetric

__all__ = [
    "Rotor",
    "Multirotor",
    "Hexarotor",
    "LinearSpeedPWM",
    "Allocation",
    "BETAX",
    "allocate",
    "allocation_rows",
    "per_vehicle",
]


@dataclass(frozen=True)
class Rotor:
    """One rotor: geometry in Ψ_B and its motor.

    Parameters
    ----------
    position : (3,) m, the rotor's centre ξ_k in Ψ_B.
    axis : (3,) unit thrust direction u_k in Ψ_B (normalised here).
    spin : ±1, σ_k, the propeller's direction of rotation.
    drag_ratio : m, γ, drag torque per unit thrust.
    k_f : N/(rad/s)², thrust constant, λ = k_f ω².
    omega_max : rad/s, top rotor speed (sets thrust_max = k_f ω_max²).
    thrust_min : N, idle thrust of an armed motor (lower thrust limit).
    tau_m : s, first-order motor time constant (0 means instantaneous).
    """

    position: tuple[float, float, float]
    axis: tuple[float, float, float]
    spin: int
    drag_ratio: float = BETAX["drag_ratio"]
    k_f: float = BETAX["k_f"]
    omega_max: float = BETAX["omega_max"]
    thrust_min: float = 0.0
    tau_m: float = BETAX["tau_m"]

    def __post_init__(self):
        pos = finite("rotor position", self.position)
        ax = finite("rotor axis", self.axis)
        if pos.shape != (3,) or ax.shape != (3,):
            raise ValueError("rotor position and axis must each have 3 components")
        n = np.linalg.norm(ax)
        if n < 1e-9:
            raise ValueError("rotor axis must be non-zero")
        object.__setattr__(self, "position", tuple(pos.tolist()))
        object.__setattr__(self, "axis", tuple((ax / n).tolist()))
        if self.spin not in (-1, 1):
            raise ValueError(f"rotor spin must be +1 or -1; got {self.spin}")
        finite("drag_ratio", self.drag_ratio)
        positive("k_f", self.k_f, "N/(rad/s)^2")
        positive("omega_max", self.omega_max, "rad/s")
        tmin = float(finite("thrust_min", self.thrust_min))
        if tmin < 0.0:
            raise ValueError(f"thrust_min must be >= 0 N (rotors are unidirectional); got {tmin}")
        if tmin >= self.thrust_max:
            raise ValueError(
                f"thrust_min ({tmin} N) must be below thrust_max = k_f omega_max^2 "
                f"= {self.thrust_max:.3f} N"
            )
        if float(self.tau_m) < 0.0:
            raise ValueError(f"tau_m must be >= 0 s; got {self.tau_m}")

    @property
    def thrust_max(self) -> float:
        """Largest thrust k_f ω_max² (N)."""
        return self.k_f * self.omega_max**2

    @property
    def omega_idle(self) -> float:
        """Idle speed √(thrust_min/k_f) (rad/s)."""
        return math.sqrt(self.thrust_min / self.k_f)

    def column(self) -> np.ndarray:
        """Column of the allocation matrix (12): (ξ × u + γ σ u ; u)."""
        xi = np.array(self.position)
        u = np.array(self.axis)
        return np.concatenate([np.cross(xi, u) + self.drag_ratio * self.spin * u, u])


@dataclass(frozen=True)
class LinearSpeedPWM:
    """PWM % linear in rotor speed: 0 % at the idle speed, 100 % at ω_max.

    docs/model.md §2: the real PWM→thrust curve is not published, so phuav assumes
    ``PWM% = 100 (pwm − 1100)/(1900 − 1100)`` linear in rotor speed.  A rotor
    whose commanded thrust is at or below its idle thrust is commanded 0 %, as
    rotors 2 and 4 are in the paper's Fig. 5 and 7.  Replace it by any object
    with the same ``percent`` and ``microseconds`` methods.
    """

    pwm_min_us: float = 1100.0
    pwm_max_us: float = 1900.0

    def percent(self, omega_cmd, omega_idle, omega_max) -> np.ndarray:
        """Commanded PWM in % for commanded rotor speeds (rad/s), batched."""
        p = 100.0 * (np.asarray(omega_cmd) - omega_idle) / (omega_max - omega_idle)
        return np.clip(p, 0.0, 100.0)

    def microseconds(self, percent) -> np.ndarray:
        """PWM pulse width in µs for a PWM %."""
        return self.pwm_min_us + np.asarray(percent) / 100.0 * (self.pwm_max_us - self.pwm_min_us)


@dataclass(frozen=True)
class Allocation:
    """Result of allocating a desired wrench (batched over leading axes).

    thrust : (..., n) N, clipped thrusts λ sent to the motors.
    thrust_unclipped : (..., n) N, M⁺ W before clipping.
    saturated_low, saturated_high : (..., n) bool, which rotors hit a limit.
    wrench : (..., 6) achieved M λ; delta_wrench ΔW_c = M λ − W_desired (Remark 3).
    """

    thrust: np.ndarray
    thrust_unclipped: np.ndarray
    saturated_low: np.ndarray
    saturated_high: np.ndarray
    wrench: np.ndarray
    delta_wrench: np.ndarray


def per_vehicle(objs, fn) -> np.ndarray:
    """``np.stack([fn(o) for o in objs])``, evaluating ``fn`` once per distinct object.

    A batch of N copies of one vehicle (``Simulator(..., n=N)``) then costs one
    evaluation and a broadcast, not N.
    """
    objs = list(objs)
    ids = list(map(id, objs))
    first = dict(zip(ids, objs))  # one object per distinct id
    cache = {i: np.asarray(fn(o)) for i, o in first.items()}
    if len(cache) == 1:
        (only,) = cache.values()
        return np.array(np.broadcast_to(only, (len(objs),) + only.shape), order="C")
    return np.stack([cache[i] for i in ids])


#: One rotor's row of the packed allocation model (n, ALLOCATION.size).
ALLOCATION = Layout(
    "allocation",
    [
        ("M", 6, "m, 1", "the rotor's column of M (12)"),
        ("M_pinv", 6, "1/m, 1", "its row of M⁺"),
        ("lo", 1, "N", "lower thrust limit (idle)"),
        ("hi", 1, "N", "upper thrust limit"),
    ],
)
AL = ALLOCATION.idx


@inline_core
def _achieved_into(alm, W, lam, Wa, dW):
    """The wrench M λ the thrusts λ achieve, and ΔW_c = M λ − W (Remark 3)."""
    for i in range(6):
        s = 0.0
        for k in range(lam.shape[0]):
            s += alm[k, AL.M + i] * lam[k]
        Wa[i] = s
        dW[i] = s - W[i]


@core
def _allocate_into(alm, W, lam, lam_u, sat_lo, sat_hi, Wa, dW):
    """λ = clip(M⁺ W, λ_min, λ_max), achieved M λ and ΔW_c = M λ − W (Remark 3),
    for one vehicle; ``alm`` (n, ALLOCATION.size) is its packed model, flags are 1.0/0.0."""
    n = alm.shape[0]
    for k in range(n):
        s = 0.0
        for j in range(6):
            s += alm[k, AL.M_pinv + j] * W[j]
        lam_u[k] = s
        lo = alm[k, AL.lo]
        hi = alm[k, AL.hi]
        lam[k] = min(max(s, lo), hi)
        sat_lo[k] = 1.0 if s <= lo else 0.0
        sat_hi[k] = 1.0 if s >= hi else 0.0
    _achieved_into(alm, W, lam, Wa, dW)


#: Allocation modes (the loop's SETTINGS ``allocation``).
ALLOCATIONS = ("clip", "priority", "priority-force")
#: "priority": weight of a torque error against a force error (docs/model.md §2.4);
#: "priority-force" uses its inverse (the force first).
TORQUE_WEIGHT = 10.0


def torque_weight(mode: str) -> float:
    """w_τ of an allocation mode (1 for "clip", which does not use it)."""
    return {"priority": TORQUE_WEIGHT, "priority-force": 1.0 / TORQUE_WEIGHT}.get(mode, 1.0)


#: Most rotors the priority allocation handles (its dense solve is on the stack).
MAX_PRIORITY_ROTORS = 12


def check_allocation_mode(mode, n_rotors: int) -> None:
    """Refuse an unknown allocation mode, or "priority" beyond MAX_PRIORITY_ROTORS."""
    if mode not in ALLOCATIONS:
        raise ValueError(f"allocation must be one of {list(ALLOCATIONS)}; got {mode!r}")
    if mode != "clip" and n_rotors > MAX_PRIORITY_ROTORS:
        raise ValueError(
            f'allocation "{mode}" handles at most {MAX_PRIORITY_ROTORS} rotors; this vehicle '
            f'has {n_rotors}: use allocation="clip"'
        )


_REG = 1e-9  # relative regularisation of the Hessian (n > 6 rotors)


@core
def _free_solve(Q, b, lam, state, n):
    """λ_F = Q_FF⁻¹ (b_F − Q_FA λ_A) over the free rotors (state 0), by Cholesky,
    into ``lam``; the others keep their (bound) values.  Returns False if Q_FF
    is not positive definite."""
    idx = local(MAX_PRIORITY_ROTORS)  # the free rotors' numbers (as floats)
    m = 0
    for k in range(n):
        if state[k] == 0.0:
            idx[m] = k
            m += 1
    if m == 0:
        return True
    L = local((MAX_PRIORITY_ROTORS, MAX_PRIORITY_ROTORS))
    r = local(MAX_PRIORITY_ROTORS)
    for a in range(m):
        ka = int(idx[a])
        s = b[ka]
        for k in range(n):
            if state[k] != 0.0:
                s -= Q[ka, k] * lam[k]
        r[a] = s
    for a in range(m):  # Cholesky Q_FF = L Lᵀ
        for c in range(a + 1):
            s = Q[int(idx[a]), int(idx[c])]
            for j in range(c):
                s -= L[a, j] * L[c, j]
            if a == c:
                if s <= 0.0:
                    return False
                L[a, a] = math.sqrt(s)
            else:
                L[a, c] = s / L[c, c]
    for a in range(m):  # L y = r
        s = r[a]
        for j in range(a):
            s -= L[a, j] * r[j]
        r[a] = s / L[a, a]
    for a in range(m - 1, -1, -1):  # Lᵀ λ_F = y
        s = r[a]
        for j in range(a + 1, m):
            s -= L[j, a] * r[j]
        r[a] = s / L[a, a]
    for a in range(m):
        lam[int(idx[a])] = r[a]
    return True


@core
def _priority_thrusts(alm, W, lam, wt):
    """λ* = argmin ½‖S (M λ − W)‖² over λ_min ≤ λ ≤ λ_max (docs/model.md §2.4), by a
    primal active-set method started from the clipped M⁺ W (feasible); ``lam``
    holds that start on entry and λ* on return."""
    n = alm.shape[0]
    Q = local((MAX_PRIORITY_ROTORS, MAX_PRIORITY_ROTORS))
    b = local(MAX_PRIORITY_ROTORS)
    tr = 0.0
    for k in range(n):
        s = 0.0
        for i in range(6):
            w2 = wt * wt if i < 3 else 1.0
            s += alm[k, AL.M + i] * w2 * W[i]
        b[k] = s
        for j in range(n):
            s = 0.0
            for i in range(6):
                w2 = wt * wt if i < 3 else 1.0
                s += alm[k, AL.M + i] * w2 * alm[j, AL.M + i]
            Q[k, j] = s
        tr += Q[k, k]
    if n > 6:  # Mᵀ S² M has rank 6: regularise (a square M needs none)
        for k in range(n):
            Q[k, k] += _REG * tr / n
    state = local(MAX_PRIORITY_ROTORS)  # 0 free, −1 at lo, +1 at hi
    for k in range(n):
        lo = alm[k, AL.lo]
        hi = alm[k, AL.hi]
        state[k] = -1.0 if lam[k] <= lo else (1.0 if lam[k] >= hi else 0.0)
    trial = local(MAX_PRIORITY_ROTORS)
    for _ in range(4 * n + 4):
        for k in range(n):
            trial[k] = lam[k]
        if not _free_solve(Q, b, trial, state, n):
            return
        # step from the feasible λ toward the trial point, up to the first bound
        alpha = 1.0
        block = -1
        for k in range(n):
            if state[k] != 0.0:
                continue
            d = trial[k] - lam[k]
            if trial[k] < alm[k, AL.lo] and d < 0.0:
                a = (alm[k, AL.lo] - lam[k]) / d
                if a < alpha:
                    alpha, block = a, k
            elif trial[k] > alm[k, AL.hi] and d > 0.0:
                a = (alm[k, AL.hi] - lam[k]) / d
                if a < alpha:
                    alpha, block = a, k
        alpha = max(alpha, 0.0)
        for k in range(n):
            if state[k] == 0.0:
                lam[k] += alpha * (trial[k] - lam[k])
        if block >= 0:
            state[block] = -1.0 if trial[block] < alm[block, AL.lo] else 1.0
            lam[block] = alm[block, AL.lo] if state[block] < 0 else alm[block, AL.hi]
            continue
        # all free rotors within their limits: release the bound rotor whose
        # multiplier has the wrong sign the most (g = Q λ − b; KKT: g ≥ 0 at lo, ≤ 0 at hi)
        worst = 0.0
        rel = -1
        for k in range(n):
            if state[k] == 0.0:
                continue
            g = -b[k]
            for j in range(n):
                g += Q[k, j] * lam[j]
            v = -g if state[k] < 0 else g
            if v > worst * (1.0 + 1e-9) + 1e-12 * tr:
                worst, rel = v, k
        if rel < 0:
            return
        state[rel] = 0.0


@core
def _allocate_priority_into(alm, W, lam, lam_u, sat_lo, sat_hi, Wa, dW, wt):
    """As :func:`_allocate_into`, with the thrusts of :func:`_priority_thrusts`
    (torque weight ``wt``) when M⁺ W is outside the limits (the same λ when it
    is inside)."""
    _allocate_into(alm, W, lam, lam_u, sat_lo, sat_hi, Wa, dW)
    n = alm.shape[0]
    inside = True
    for k in range(n):
        if lam[k] != lam_u[k]:
            inside = False
    if inside:
        return
    _priority_thrusts(alm, W, lam, wt)
    for k in range(n):
        sat_lo[k] = 1.0 if lam[k] <= alm[k, AL.lo] else 0.0
        sat_hi[k] = 1.0 if lam[k] >= alm[k, AL.hi] else 0.0
    _achieved_into(alm, W, lam, Wa, dW)


@gufunc(
    ["void(f8[:,:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:])"],
    "(n,a),(m)->(n),(n),(n),(n),(m),(m)",
)
def _g_allocate(alm, W, lam, lam_u, sat_lo, sat_hi, Wa, dW):
    _allocate_into(alm, W, lam, lam_u, sat_lo, sat_hi, Wa, dW)


@gufunc(
    ["void(f8[:,:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:])"],
    "(n,a),(m),()->(n),(n),(n),(n),(m),(m)",
)
def _g_allocate_priority(alm, W, wt, lam, lam_u, sat_lo, sat_hi, Wa, dW):
    _allocate_priority_into(alm, W, lam, lam_u, sat_lo, sat_hi, Wa, dW, wt[0])


def allocation_rows(M, M_pinv, thrust_min, thrust_max) -> np.ndarray:
    """The packed allocation model (..., n, ALLOCATION.size) read by the compiled allocation."""
    M = np.asarray(M, dtype=np.float64)
    Mp = np.asarray(M_pinv, dtype=np.float64)
    lo = np.asarray(thrust_min, dtype=np.float64)
    hi = np.asarray(thrust_max, dtype=np.float64)
    n = M.shape[-1]
    if M.shape[-2:] != (6, n) or Mp.shape[-2:] != (n, 6):
        raise ValueError(
            f"M must be (..., 6, n) and M_pinv (..., n, 6); got {M.shape} and {Mp.shape}"
        )
    lead = np.broadcast_shapes(M.shape[:-2], Mp.shape[:-2], lo.shape[:-1], hi.shape[:-1])
    alm = np.empty(lead + (n, ALLOCATION.size))
    alm[..., ALLOCATION.slice("M")] = np.swapaxes(M, -1, -2)
    alm[..., ALLOCATION.slice("M_pinv")] = Mp
    alm[..., AL.lo] = lo
    alm[..., AL.hi] = hi
    return alm


def allocate(M, M_pinv, thrust_min, thrust_max, W_desired, mode: str = "clip") -> Allocation:
    """Thrusts for a desired wrench; ΔW_c = M λ − W (Remark 3).

    ``mode`` "clip": λ = M⁺ W clipped to [thrust_min, thrust_max] (the paper's);
    "priority": the torque-first box-constrained least squares of docs/model.md §2.4;
    "priority-force": the same with the force first.
    Batched over leading axes: M (..., 6, n), M_pinv (..., n, 6), limits
    (..., n), W_desired (..., 6).  The simulator runs the same compiled cores.
    """
    W = np.asarray(W_desired, dtype=np.float64)
    if W.shape[-1:] != (6,):
        raise ValueError(f"W_desired must have shape (..., 6); got {W.shape}")
    alm = allocation_rows(M, M_pinv, thrust_min, thrust_max)
    check_allocation_mode(mode, alm.shape[-2])
    if mode == "clip":
        lam, lam_u, lo, hi, Wa, dW = _g_allocate(alm, W)
    else:
        lam, lam_u, lo, hi, Wa, dW = _g_allocate_priority(alm, W, torque_weight(mode))
    return Allocation(lam, lam_u, lo > 0.5, hi > 0.5, Wa, dW)


@dataclass(frozen=True, eq=False)
class Multirotor:
    """A rigid multirotor: mass, inertia at the CoM, rotors and an end-effector.

    Parameters
    ----------
    rotors : sequence of :class:`Rotor` (any number ≥ 6; M must have rank 6).
    mass : kg.
    J : (3, 3) kg·m², body inertia about the CoM in Ψ_B (symmetric PD).
    H_B_E : (4, 4) pose of the end-effector tip frame Ψ_E in Ψ_B.
    pwm : the PWM map (default :class:`LinearSpeedPWM`).
    name : label used in logs and plots.
    """

    rotors: tuple[Rotor, ...]
    mass: float
    J: np.ndarray
    H_B_E: np.ndarray = field(default_factory=lambda: np.eye(4))
    pwm: LinearSpeedPWM = field(default_factory=LinearSpeedPWM)
    name: str = "multirotor"

    def __post_init__(self):
        rotors = tuple(self.rotors)
        if len(rotors) == 0 or not all(isinstance(r, Rotor) for r in rotors):
            raise TypeError("rotors must be a non-empty sequence of phuav.Rotor")
        object.__setattr__(self, "rotors", rotors)
        object.__setattr__(self, "mass", positive("mass", self.mass, "kg"))
        J = np.array(finite("J", self.J), dtype=np.float64)  # own copy: frozen below
        if J.shape != (3, 3):
            raise ValueError(f"J must be a 3x3 inertia matrix (kg m^2); got shape {J.shape}")
        require_symmetric("J", J)
        require_positive_definite("J", J)
        e = np.linalg.eigvalsh(J)  # ascending principal moments
        if e[0] + e[1] < e[2] * (1.0 - 1e-9):
            raise ValueError(
                f"J: principal moments {np.round(e, 6).tolist()} kg m^2 break the triangle "
                "inequality (J1 + J2 >= J3): no rigid body has this inertia; check J"
            )
        J.setflags(write=False)
        object.__setattr__(self, "J", J)
        H = se3.check_pose(self.H_B_E, "H_B_E").copy()
        H.setflags(write=False)
        object.__setattr__(self, "H_B_E", H)
        M = np.stack([r.column() for r in rotors], axis=1)
        rank = np.linalg.matrix_rank(M, tol=1e-9 * max(1.0, np.abs(M).max()))
        if rank < 6:
            raise ValueError(
                f"not fully actuated: rank {rank} (the allocation matrix M of (12) must "
                f"have rank 6; tilt the rotors or change their spin directions)"
            )
        M.setflags(write=False)
        object.__setattr__(self, "_M", M)
        Mp = np.linalg.pinv(M)
        Mp.setflags(write=False)
        object.__setattr__(self, "_M_pinv", Mp)

    # ---------------------------------------------------------- properties
    @property
    def n_rotors(self) -> int:
        return len(self.rotors)

    @property
    def inertia(self) -> np.ndarray:
        """Generalised inertia I = blockdiag(J, m I₃) in Ψ_B (13), (6, 6)."""
        I6 = np.zeros((6, 6))
        I6[:3, :3] = self.J
        I6[3:, 3:] = self.mass * np.eye(3)
        return I6

    @property
    def allocation_matrix(self) -> np.ndarray:
        """M of (12), (6, n): rows (τ, f), one column per rotor."""
        return self._M

    @property
    def allocation_pinv(self) -> np.ndarray:
        """M⁺ (M⁻¹ for a hexarotor), (n, 6)."""
        return self._M_pinv

    @property
    def thrust_min(self) -> np.ndarray:
        """Per-rotor idle (lowest) thrust in N, (n,)."""
        return np.array([r.thrust_min for r in self.rotors])

    @property
    def thrust_max(self) -> np.ndarray:
        """Per-rotor largest thrust in N, (n,)."""
        return np.array([r.thrust_max for r in self.rotors])

    @property
    def k_f(self) -> np.ndarray:
        return np.array([r.k_f for r in self.rotors])

    @property
    def omega_max(self) -> np.ndarray:
        return np.array([r.omega_max for r in self.rotors])

    @property
    def omega_idle(self) -> np.ndarray:
        return np.array([r.omega_idle for r in self.rotors])

    @property
    def tau_m(self) -> np.ndarray:
        return np.array([r.tau_m for r in self.rotors])

    @property
    def H_B_CS_tip(self) -> np.ndarray:
        """Centre of stiffness at the tip for interaction control: Ψ_CS = Ψ_E
        translated, with the orientation of Ψ_B (docs/model.md §1)."""
        H = np.eye(4)
        H[:3, 3] = self.H_B_E[:3, 3]
        return H

    # ---------------------------------------------------------- actuation
    def allocate(self, W_desired) -> Allocation:
        """Default allocation of the real vehicle: λ = M⁺ W clipped to the limits.

        W_desired : (..., 6) body wrench (τ, f) in N·m, N.
        """
        return allocate(self._M, self._M_pinv, self.thrust_min, self.thrust_max, W_desired)

    def wrench(self, thrust) -> np.ndarray:
        """Body control wrench W^B_c = M λ (12), (..., 6)."""
        return np.asarray(thrust, dtype=np.float64) @ self._M.T

    def pwm_percent(self, thrust_cmd) -> np.ndarray:
        """Commanded PWM % of commanded thrusts (N), batched (..., n)."""
        lam = np.clip(np.asarray(thrust_cmd, dtype=np.float64), self.thrust_min, self.thrust_max)
        om = np.sqrt(lam / self.k_f)
        return self.pwm.percent(om, self.omega_idle, self.omega_max)

    def with_params(self, **changes) -> Multirotor:
        """A copy with some fields changed (e.g. ``mass=1.8``)."""
        return replace(self, **changes)

    def with_rotor_params(self, **changes) -> Multirotor:
        """A copy with the same change applied to every rotor (e.g. ``thrust_min=0.3``)."""
        return replace(self, rotors=tuple(replace(r, **changes) for r in self.rotors))


class Hexarotor(Multirotor):
    """Planar hexarotor with alternating fixed cant angles (Section III-A)."""

    @classmethod
    def planar(
        cls,
        *,
        mass: float,
        J,
        L: float,
        alpha_deg: float,
        drag_ratio: float,
        k_f: float,
        omega_max: float,
        thrust_min: float,
        tau_m: float,
        ee_control_point: float = 0.0,
        com_offset=(0.0, 0.0, 0.0),
        name: str = "hexarotor",
    ) -> Hexarotor:
        """ξ_k = Rz(ψ_k)[L,0,0], u_k = Rz(ψ_k)Rx(α_k)ê₃, ψ_k = (k−1)π/3,
        α_k = (−1)^{k+1} α*, σ_k = (−1)^k (Section III).

        ``com_offset`` (m) places the centre of mass away from the geometric
        centre (Ψ_B stays at the CoM, so the rotors and the tip move by −c in
        Ψ_B); the paper's model has c = 0.
        """
        a = math.radians(alpha_deg)
        c = finite("com_offset", com_offset)
        if c.shape != (3,):
            raise ValueError(f"com_offset must be 3 numbers (m); got {com_offset!r}")
        rotors = []
        for k in range(1, 7):
            psi = (k - 1) * math.pi / 3.0
            Rz = se3.rot_z(psi)
            xi = Rz @ np.array([L, 0.0, 0.0]) - c
            u = Rz @ se3.rot_x((-1) ** (k + 1) * a) @ np.array([0.0, 0.0, 1.0])
            rotors.append(
                Rotor(
                    position=tuple(xi),
                    axis=tuple(u),
                    spin=(-1) ** k,
                    drag_ratio=drag_ratio,
                    k_f=k_f,
                    omega_max=omega_max,
                    thrust_min=thrust_min,
                    tau_m=tau_m,
                )
            )
        J = np.asarray(J, dtype=np.float64)
        if J.shape == (3,):
            J = np.diag(J)
        H_B_E = se3.make_pose(xi=np.array([ee_control_point, 0.0, 0.0]) - c)
        return cls(tuple(rotors), mass, J, H_B_E, name=name)

    @classmethod
    def betax(cls, *, thrust_min: float | None = None, **overrides) -> Hexarotor:
        """The authors' betaX (docs/model.md §2); any parameter can be overridden.

        ``thrust_min`` defaults to :data:`phuav.model.betax.IDLE_THRUST`, the
        idle thrust chosen from the paper's own limits (docs/limits.md).
        """
        p = dict(BETAX)
        p.update(overrides)
        return cls.planar(
            thrust_min=IDLE_THRUST if thrust_min is None else thrust_min,
            name="betaX",
            **p,
        )
