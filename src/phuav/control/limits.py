"""Static actuator limits of a fully-actuated multirotor (Sections III and VII of [R19]).

A rotor can only push, between an idle thrust ``λ_min`` and ``λ_max = k_f
ω_max²``; a body wrench ``W = (τ, f)`` is *statically feasible* when every
allocated thrust ``λ = M⁻¹ W`` lies in that box.  This module turns the box
into the numbers of the paper's Section VII: thrusts to hover and push
(:func:`hover_thrusts`), the largest hover roll/pitch (:func:`max_hover_roll`,
:func:`max_hover_pitch`) and push/body force (:func:`max_push_force`,
:func:`max_hover_force`), the feasible wrench set and margins to it, the fit of
the idle thrust (:func:`fit_idle_thrust`), the trade-off with the cant angle α*
(:func:`limits_table`, :func:`plot_limits`) and the CLI report
(:func:`format_report`).

docs/limits.md is the reasoning behind the numbers: why the binding rotors come
in pairs (rotors k and k+3 of the betaX), how :data:`DEFAULT_IDLE_THRUST` =
0.3496 N was chosen from the paper's 25° roll and ≈ 10 N push, and what α* =
47° trades.

Conventions: inertial z up, ``g`` = :data:`GRAVITY`; attitudes are ZYX Euler
angles ``R = Rz(yaw) Ry(pitch) Rx(roll)`` in rad (yaw does not matter for
hover); rotors are numbered 1…n as in the paper; thrusts in N.

[R19] R. Rashad, F. Califano, S. Stramigioli, IEEE RA-L 4(4):4378–4385, 2019.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from phuav.model.betax import BETAX, IDLE_THRUST
from phuav.model.checks import finite
from phuav.model.constants import GRAVITY  # re-exported: phuav.control.limits.GRAVITY
from phuav.model.vehicle import Hexarotor, Multirotor

__all__ = [
    "GRAVITY",
    "DEFAULT_IDLE_THRUST",
    "PAPER_MAX_ROLL_DEG",
    "PAPER_MAX_PUSH",
    "Limit",
    "IdleThrustFit",
    "hover_wrench",
    "hover_thrusts",
    "thrust_margin",
    "wrench_margin",
    "feasible_wrench_vertices",
    "max_hover_roll",
    "max_hover_pitch",
    "max_push_force",
    "max_hover_force",
    "body_force_limits",
    "force_set_metrics",
    "fit_idle_thrust",
    "limits_table",
    "plot_limits",
    "format_report",
]


DEFAULT_IDLE_THRUST = IDLE_THRUST
"""Default idle thrust λ_min (N) of :meth:`Hexarotor.betax` (its home: ``phuav.model.betax``).

Chosen by :func:`fit_idle_thrust` (least squares on the relative errors of the
paper's max hover roll 25° and max push 10 N); see docs/limits.md.  A
literal (in :mod:`phuav.model.betax`) so that importing this module stays
cheap; a test checks it equals ``fit_idle_thrust().thrust_min`` to 1e-3 N.
"""

PAPER_MAX_ROLL_DEG = 25.0
"""The paper's maximum hover roll (deg), rotor 4 at its lower limit (Section VII)."""

PAPER_MAX_PUSH = 10.0
"""The paper's maximum normal force on the wall (N), rotor 2 at its lower limit."""

#: Rotors within this distance (N) of a limit count as binding (ties are exact
#: up to rounding for the symmetric hexarotor).
BIND_TOL = 1e-7

_X = np.array([1.0, 0.0, 0.0])


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class Limit:
    """A static limit and the rotors that set it.

    Attributes
    ----------
    value : float
        The limit: an angle in rad (hover angles) or a force in N.
        ``inf`` / ``π`` (angles) if no rotor limit was met in the searched range.
    binding : tuple of (int, str)
        Every rotor at a thrust limit there, as ``(rotor, "lower" | "upper")``
        with 1-based rotor numbers.  More than one entry means a tie (for the
        symmetric hexarotor, rotors k and k+3 bind together; docs/limits.md).
    thrusts : ndarray, shape (n,)
        The rotor thrusts λ (N) at the limit.
    """

    value: float
    binding: tuple[tuple[int, str], ...]
    thrusts: np.ndarray

    @property
    def binding_rotors(self) -> tuple[int, ...]:
        """1-based numbers of all rotors at a limit."""
        return tuple(k for k, _ in self.binding)

    @property
    def binding_rotor(self) -> int | None:
        """The lowest-numbered binding rotor (``None`` if none binds)."""
        return self.binding[0][0] if self.binding else None

    @property
    def bound(self) -> str:
        """``"lower"``, ``"upper"``, ``"mixed"`` or ``"none"``."""
        kinds = {b for _, b in self.binding}
        if not kinds:
            return "none"
        return kinds.pop() if len(kinds) == 1 else "mixed"

    @property
    def degrees(self) -> float:
        """``value`` converted from rad to deg (for angle limits)."""
        return math.degrees(self.value)

    def describe(self) -> str:
        """E.g. ``"rotors 1, 4 at lower limit"``."""
        if not self.binding:
            return "no rotor limit reached"
        bounds = {b for _, b in self.binding}
        if len(bounds) == 1:
            word = "rotor" if len(self.binding) == 1 else "rotors"
            ks = ", ".join(str(k) for k in self.binding_rotors)
            return f"{word} {ks} at {bounds.pop()} limit"
        return ", ".join(f"rotor {k} at {b} limit" for k, b in self.binding)


@dataclass(frozen=True)
class IdleThrustFit:
    """Result of :func:`fit_idle_thrust` (all thrusts in N, angles in deg).

    Attributes
    ----------
    thrust_min : least-squares idle thrust (N).
    max_roll_deg, max_push : predicted limits at ``thrust_min``.
    roll_binding, push_binding : their binding rotors, as in :attr:`Limit.binding`.
    roll_rel_error, push_rel_error : (predicted − paper)/paper.
    thrust_min_roll_exact : idle thrust matching the roll exactly; ``push_at_roll_exact``
        the push it predicts.
    thrust_min_push_exact : idle thrust matching the push exactly; ``roll_at_push_exact``
        the roll it predicts.
    """

    thrust_min: float
    max_roll_deg: float
    max_push: float
    roll_binding: tuple[tuple[int, str], ...]
    push_binding: tuple[tuple[int, str], ...]
    roll_rel_error: float
    push_rel_error: float
    thrust_min_roll_exact: float
    push_at_roll_exact: float
    thrust_min_push_exact: float
    roll_at_push_exact: float


# ------------------------------------------------------------------ checks
def _check_vehicle(vehicle) -> Multirotor:
    if not isinstance(vehicle, Multirotor):
        raise TypeError(
            f"vehicle must be a phuav.model.vehicle.Multirotor (e.g. Hexarotor.betax()); "
            f"got {type(vehicle).__name__}"
        )
    return vehicle


def _direction(direction) -> int:
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1; got {direction!r}")
    return int(direction)


# ------------------------------------------------------------------ hover
def hover_wrench(vehicle, roll=0.0, pitch=0.0, push=0.0) -> np.ndarray:
    """Body control wrench W = (τ, f) for static hover while pushing (N·m, N).

    Gravity: ``f_g = m Rᵀ g ẑ`` (the paper's upward g, Section IV), which only
    depends on roll and pitch: ``Rᵀ ẑ = (−sin θ, sin φ cos θ, cos φ cos θ)``.
    Push: the vehicle pushes with ``push`` (N) along body +x at the end-effector
    tip ξ_E (from ``vehicle.H_B_E``); the wall reacts with ``−push x̂`` at the
    tip, whose moment ``ξ_E × (−push x̂)`` the rotors must cancel::

        f = m Rᵀ g ẑ + push x̂,    τ = −ξ_E × (−push x̂) = push ξ_E × x̂.

    Parameters
    ----------
    vehicle : Multirotor
    roll, pitch : float or array, rad (ZYX Euler angles; broadcast together).
    push : float or array, N; negative means pulling.

    Returns
    -------
    ndarray, shape (..., 6)
    """
    v = _check_vehicle(vehicle)
    phi = finite("roll", roll)
    th = finite("pitch", pitch)
    p = finite("push", push)
    phi, th, p = np.broadcast_arrays(phi, th, p)
    z_b = np.stack([-np.sin(th), np.sin(phi) * np.cos(th), np.cos(phi) * np.cos(th)], axis=-1)
    xi_e = np.asarray(v.H_B_E[:3, 3])
    f = v.mass * GRAVITY * z_b + p[..., None] * _X
    tau = p[..., None] * np.cross(xi_e, _X)
    return np.concatenate([tau, f], axis=-1)


def hover_thrusts(vehicle, roll=0.0, pitch=0.0, push=0.0) -> np.ndarray:
    """Rotor thrusts λ = M⁻¹ W (N) to hover statically while pushing (Section III).

    ``W`` is :func:`hover_wrench`; ``M⁻¹`` is ``vehicle.allocation_pinv`` (the
    inverse for six rotors, the minimum-norm allocation ``M⁺`` otherwise).  The
    thrusts are *not* clipped: compare them with ``vehicle.thrust_min`` /
    ``thrust_max`` (or use :func:`thrust_margin`).

    Parameters
    ----------
    vehicle : Multirotor
    roll, pitch : float or array, rad (ZYX, broadcast together with ``push``).
    push : float or array, N, along body +x at the tip (Section VII, experiment 1).

    Returns
    -------
    ndarray, shape (..., n)

    Examples
    --------
    Level hover of the paper's vehicle: every rotor carries m g / (6 cos 47°).

    >>> from phuav.model.vehicle import Hexarotor
    >>> hover_thrusts(Hexarotor.betax()).round(3)
    array([4.147, 4.147, 4.147, 4.147, 4.147, 4.147])
    """
    W = hover_wrench(vehicle, roll, pitch, push)
    return W @ np.asarray(vehicle.allocation_pinv).T


# ------------------------------------------------------------------ margins
def thrust_margin(vehicle, thrusts) -> np.ndarray:
    """Signed distance (N) of thrusts λ to the box ``[λ_min, λ_max]ⁿ``; > 0 inside.

    Inside, the distance to the nearest face, ``min_k min(λ_k − λ_min,k,
    λ_max,k − λ_k)``; outside, minus the Euclidean distance to the box.

    Parameters
    ----------
    vehicle : Multirotor
    thrusts : array, shape (..., n), N.

    Returns
    -------
    ndarray, shape (...)
    """
    v = _check_vehicle(vehicle)
    lam = finite("thrusts", thrusts)
    if lam.shape[-1:] != (v.n_rotors,):
        raise ValueError(f"thrusts must have shape (..., {v.n_rotors}); got {lam.shape}")
    lo, hi = v.thrust_min, v.thrust_max
    inside = np.minimum(lam - lo, hi - lam).min(axis=-1)
    outside = np.linalg.norm(lam - np.clip(lam, lo, hi), axis=-1)
    return np.where(outside > 0.0, -outside, inside)


def wrench_margin(vehicle, W) -> np.ndarray:
    """Signed distance (N) of the allocated thrusts ``M⁻¹ W`` to the thrust box.

    ``> 0``: the body wrench W = (τ, f) (N·m, N) is produced without saturating
    any rotor, with that much thrust to spare on the closest rotor limit;
    ``< 0``: the allocation of the real vehicle clips (ΔW_c ≠ 0, Remark 3).
    For more than six rotors this measures the minimum-norm allocation ``M⁺ W``.

    Parameters
    ----------
    vehicle : Multirotor
    W : array, shape (..., 6).

    Returns
    -------
    ndarray, shape (...)
    """
    v = _check_vehicle(vehicle)
    W = finite("W", W)
    if W.shape[-1:] != (6,):
        raise ValueError(f"W must have shape (..., 6) (torque, force); got {W.shape}")
    return thrust_margin(v, W @ np.asarray(v.allocation_pinv).T)


def feasible_wrench_vertices(vehicle, *, return_thrusts: bool = False):
    """Vertices of the feasible wrench set, the zonotope ``M [λ_min, λ_max]ⁿ`` (12).

    Row i is ``M λ`` with ``λ_k = λ_max,k`` if bit k−1 of i is set, else
    ``λ_min,k``.  For six rotors with M invertible the zonotope is a
    parallelotope and all 2⁶ = 64 points are vertices; for more rotors some of
    the 2ⁿ points are interior.

    Parameters
    ----------
    vehicle : Multirotor (at most 16 rotors).
    return_thrusts : also return the box corners λ.

    Returns
    -------
    W : ndarray, shape (2ⁿ, 6), N·m and N.
    lam : ndarray, shape (2ⁿ, n), N (only if ``return_thrusts``).
    """
    v = _check_vehicle(vehicle)
    n = v.n_rotors
    if n > 16:
        raise ValueError(f"vehicle has {n} rotors; 2^n vertices are only listed for n <= 16")
    bits = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1
    lam = np.where(bits == 1, v.thrust_max, v.thrust_min)
    W = lam @ np.asarray(v.allocation_matrix).T
    return (W, lam) if return_thrusts else W


def _binding(v: Multirotor, lam: np.ndarray, tol: float) -> tuple[tuple[int, str], ...]:
    out = []
    for k, (x, lo, hi) in enumerate(zip(lam, v.thrust_min, v.thrust_max), start=1):
        if abs(x - lo) <= tol:
            out.append((k, "lower"))
        elif abs(x - hi) <= tol:
            out.append((k, "upper"))
    return tuple(out)


# ------------------------------------------------------------------ hover angle
def _max_angle(v, axis: str, direction: int, step_deg: float, tol: float) -> Limit:
    from scipy.optimize import brentq

    def thrusts(a):
        return hover_thrusts(v, roll=a, pitch=0.0) if axis == "roll" else hover_thrusts(v, 0.0, a)

    def margin(a):
        return float(thrust_margin(v, thrusts(a)))

    if margin(0.0) < 0.0:
        raise ValueError(
            f"vehicle {v.name!r} cannot hover level within its thrust limits "
            f"(thrust_min={v.thrust_min.max():.4g} N, thrust_max={v.thrust_max.min():.4g} N)"
        )
    if not step_deg > 0.0:
        raise ValueError(f"step_deg must be > 0 deg; got {step_deg}")
    grid = direction * np.radians(np.arange(0.0, 180.0 + step_deg, step_deg).clip(max=180.0))
    s = thrust_margin(v, thrusts(grid))
    bad = np.flatnonzero(s < 0.0)
    if bad.size == 0:
        a = float(grid[-1])
        return Limit(a, (), thrusts(a))
    i = int(bad[0])
    a0, a1 = float(grid[i - 1]), float(grid[i])
    # grid and scalar evaluations may round differently at an exact zero
    if margin(a0) <= 0.0:
        root = a0
    elif margin(a1) >= 0.0:
        root = a1
    else:
        root = brentq(margin, a0, a1, xtol=1e-14, rtol=4 * np.finfo(float).eps, maxiter=200)
    lam = thrusts(root)
    return Limit(float(root), _binding(v, lam, tol), lam)


def max_hover_roll(
    vehicle, direction: int = 1, *, step_deg: float = 0.25, tol: float = BIND_TOL
) -> Limit:
    """Largest static hover roll (rad) with all hover thrusts inside their limits.

    The feasibility margin :func:`thrust_margin` of :func:`hover_thrusts`
    (pitch 0, no push) is scanned from 0 to ±π on a ``step_deg`` grid; the first
    sign change is refined by ``brentq`` (to ~1e-14 rad).  Section VII,
    experiment 2: the paper's vehicle hovers at 25° with rotor 4 at its lower
    limit; for the symmetric model rotors 1 and 4 bind together (module
    docstring).

    Parameters
    ----------
    vehicle : Multirotor
    direction : +1 for positive roll, −1 for negative roll (then ``value < 0``).
    step_deg : grid step of the scan (deg); an infeasible pocket narrower than
        this could be missed.
    tol : rotors within ``tol`` N of a limit are reported as binding.

    Returns
    -------
    Limit
        ``value`` in rad (signed), the binding rotors and the thrusts there.

    Raises
    ------
    ValueError
        If the vehicle cannot even hover level within its thrust limits.
    """
    v = _check_vehicle(vehicle)
    return _max_angle(v, "roll", _direction(direction), float(step_deg), float(tol))


def max_hover_pitch(
    vehicle, direction: int = 1, *, step_deg: float = 0.25, tol: float = BIND_TOL
) -> Limit:
    """Largest static hover pitch (rad); as :func:`max_hover_roll` with roll 0."""
    v = _check_vehicle(vehicle)
    return _max_angle(v, "pitch", _direction(direction), float(step_deg), float(tol))


# ------------------------------------------------------------------ forces
def _max_along(v: Multirotor, lam0: np.ndarray, d: np.ndarray, tol: float) -> Limit:
    """Largest s ≥ 0 with λ0 + s d inside the box (λ0 inside)."""
    lo, hi = v.thrust_min, v.thrust_max
    s_k = np.full(v.n_rotors, np.inf)
    pos, neg = d > 0.0, d < 0.0
    s_k[pos] = (hi[pos] - lam0[pos]) / d[pos]
    s_k[neg] = (lo[neg] - lam0[neg]) / d[neg]
    s = float(max(s_k.min(), 0.0))
    if not np.isfinite(s):
        return Limit(math.inf, (), lam0.copy())
    lam = lam0 + s * d
    # rotors whose own limit is reached at s (ties included)
    reach = np.full(v.n_rotors, np.inf)
    act = pos | neg
    reach[act] = np.abs(s_k[act] - s) * np.abs(d[act])
    binding = tuple(
        (int(k) + 1, "upper" if d[k] > 0 else "lower") for k in np.flatnonzero(reach <= tol)
    )
    return Limit(s, binding, lam)


def _require_feasible(v: Multirotor, lam0: np.ndarray, what: str) -> None:
    m = float(thrust_margin(v, lam0))
    if m < 0.0:
        raise ValueError(
            f"vehicle {v.name!r} cannot hover statically at {what} within its thrust "
            f"limits (margin {m:.4g} N)"
        )


def max_push_force(vehicle, roll=0.0, pitch=0.0, *, tol: float = BIND_TOL) -> Limit:
    """Largest push (N) along body +x at the tip while hovering at roll, pitch (rad).

    Section VII, experiment 1 (the wall push): the paper reaches ≈ 10 N with
    rotor 2 at its lower limit; for the symmetric model rotors 2 and 5 bind
    together (docs/limits.md).  Since the thrusts :func:`hover_thrusts` are
    affine in the push, ``λ(p) = λ(0) + p ∂λ/∂p``, the limit is found exactly as
    the smallest ratio over the rotors (no iteration).

    Parameters
    ----------
    vehicle : Multirotor
    roll, pitch : float, rad.
    tol : rotors within ``tol`` N of a limit are reported as binding.

    Returns
    -------
    Limit
        ``value`` in N (``inf`` if no rotor ever binds).

    Raises
    ------
    ValueError
        If the vehicle cannot hover at that attitude at all.
    """
    v = _check_vehicle(vehicle)
    r = float(finite("roll", roll))
    p = float(finite("pitch", pitch))
    lam0 = hover_thrusts(v, r, p, 0.0)
    _require_feasible(v, lam0, f"roll={r:.4g} rad, pitch={p:.4g} rad")
    d = hover_thrusts(v, r, p, 1.0) - lam0
    return _max_along(v, lam0, d, float(tol))


def max_hover_force(vehicle, direction, roll=0.0, pitch=0.0, *, tol: float = BIND_TOL) -> Limit:
    """Largest extra pure body force (N) along a body direction on top of hover.

    The largest ``s ≥ 0`` with ``M⁻¹ (0, m g Rᵀẑ + s e)`` inside the thrust
    box: the force the rotors can add along the unit vector ``e`` (body frame)
    with zero torque, while still holding the vehicle against gravity at
    (roll, pitch).  (Without gravity a pure force is not a meaningful limit:
    with ``λ_min > 0`` the zero wrench itself is infeasible.)

    Parameters
    ----------
    vehicle : Multirotor
    direction : (3,) body direction (normalised here).
    roll, pitch : float, rad.
    tol : binding tolerance, N.

    Returns
    -------
    Limit (``value`` in N).
    """
    v = _check_vehicle(vehicle)
    e = finite("direction", direction)
    if e.shape != (3,) or not np.linalg.norm(e) > 1e-12:
        raise ValueError(f"direction must be a non-zero 3-vector; got {direction!r}")
    e = e / np.linalg.norm(e)
    r = float(finite("roll", roll))
    p = float(finite("pitch", pitch))
    lam0 = hover_thrusts(v, r, p, 0.0)
    _require_feasible(v, lam0, f"roll={r:.4g} rad, pitch={p:.4g} rad")
    d = np.asarray(v.allocation_pinv)[:, 3:] @ e
    return _max_along(v, lam0, d, float(tol))


def body_force_limits(vehicle) -> dict[str, Limit]:
    """:func:`max_hover_force` at level hover along ±x, ±y, ±z of Ψ_B."""
    out = {}
    for i, ax in enumerate("xyz"):
        for sgn, ch in ((1.0, "+"), (-1.0, "-")):
            e = np.zeros(3)
            e[i] = sgn
            out[ch + ax] = max_hover_force(vehicle, e)
    return out


def force_set_metrics(vehicle, roll=0.0, pitch=0.0) -> dict[str, float]:
    """Size of the feasible force set of a vehicle (Section III-B's design objective).

    Returns
    -------
    dict with
        ``force_radius`` (N): radius of the largest ball of zero-torque body
        forces about the hover force ``m g Rᵀẑ`` that stays feasible (0 if the
        hover itself is infeasible);
        ``force_volume`` (N³): volume of the zero-torque force set
        ``{f : λ_min ≤ M⁻¹(0, f) ≤ λ_max}`` (independent of mass and attitude);
        ``wrench_volume`` (N³·(N·m)³): volume ``|det M| Π(λ_max − λ_min)`` of the
        6-D wrench zonotope (six rotors only; NaN otherwise).
    """
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    v = _check_vehicle(vehicle)
    D = np.asarray(v.allocation_pinv)[:, 3:]
    lo, hi = v.thrust_min, v.thrust_max
    radius = _force_radius(v, hover_thrusts(v, roll, pitch))
    # a strictly interior force: centre of the thrust box mapped back
    A = np.vstack([D, -D])
    b = np.concatenate([-hi, lo])
    lam_c = 0.5 * (lo + hi)
    f_c = np.linalg.lstsq(D, lam_c, rcond=None)[0]
    if np.all(A @ f_c + b < 0.0):
        hs = HalfspaceIntersection(np.hstack([A, b[:, None]]), f_c)
        volume = float(ConvexHull(hs.intersections).volume)
    else:  # pragma: no cover - degenerate geometry
        volume = math.nan
    if v.n_rotors == 6:
        wvol = float(abs(np.linalg.det(v.allocation_matrix)) * np.prod(hi - lo))
    else:
        wvol = math.nan
    return {"force_radius": radius, "force_volume": volume, "wrench_volume": wvol}


def _force_radius(v: Multirotor, lam0: np.ndarray) -> float:
    """Radius (N) of the largest zero-torque force ball about λ0's force inside the box."""
    D = np.asarray(v.allocation_pinv)[:, 3:]
    nrm = np.linalg.norm(D, axis=1)
    r = min(((lam0 - v.thrust_min) / nrm).min(), ((v.thrust_max - lam0) / nrm).min())
    return max(float(r), 0.0)


# ------------------------------------------------------------------ idle thrust
def _limits_for_idle(thrust_min: float, **overrides) -> tuple[Limit, Limit]:
    v = Hexarotor.betax(thrust_min=thrust_min, **overrides)
    return max_hover_roll(v), max_push_force(v)


def fit_idle_thrust(
    target_roll_deg: float = PAPER_MAX_ROLL_DEG,
    target_push: float = PAPER_MAX_PUSH,
    *,
    bounds: tuple[float, float] = (0.0, 2.0),
    **overrides,
) -> IdleThrustFit:
    """Idle thrust λ_min (N) of betaX that best reproduces the paper's limits.

    Section VII reports a maximum hover roll of 25° (rotor 4 at its lower
    limit) and a maximum push of ≈ 10 N (rotor 2 at its lower limit).  Both
    :func:`max_hover_roll` and :func:`max_push_force` of
    ``Hexarotor.betax(thrust_min=λ_min, **overrides)`` fall monotonically as
    λ_min rises; this minimises ``((φ_max − φ*)/φ*)² + ((f_max − f*)/f*)²``
    over ``bounds`` (bounded Brent) and also solves each target alone
    (``brentq``).  :data:`DEFAULT_IDLE_THRUST` is its result.

    Parameters
    ----------
    target_roll_deg : deg, the paper's max roll.
    target_push : N, the paper's max push.
    bounds : (N, N) search interval for λ_min.
    **overrides : passed to :meth:`Hexarotor.betax` (e.g. ``mass=1.77``).

    Returns
    -------
    IdleThrustFit
    """
    from scipy.optimize import brentq, minimize_scalar

    phi_t = float(finite("target_roll_deg", target_roll_deg))
    f_t = float(finite("target_push", target_push))
    if not phi_t > 0.0:
        raise ValueError(f"target_roll_deg must be > 0 deg; got {phi_t}")
    if not f_t > 0.0:
        raise ValueError(f"target_push must be > 0 N; got {f_t}")
    lo, hi = (float(b) for b in finite("bounds", bounds))
    if not 0.0 <= lo < hi:
        raise ValueError(f"bounds must satisfy 0 <= low < high (N); got {bounds!r}")

    def roll_deg(t):
        return max_hover_roll(Hexarotor.betax(thrust_min=t, **overrides)).degrees

    def push(t):
        return max_push_force(Hexarotor.betax(thrust_min=t, **overrides)).value

    def cost(t):
        r, p = _limits_for_idle(t, **overrides)
        return ((r.degrees - phi_t) / phi_t) ** 2 + ((p.value - f_t) / f_t) ** 2

    res = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-7})
    t = float(res.x)
    r, p = _limits_for_idle(t, **overrides)
    t_roll = float(brentq(lambda x: roll_deg(x) - phi_t, lo, hi, xtol=1e-10))
    t_push = float(brentq(lambda x: push(x) - f_t, lo, hi, xtol=1e-10))
    return IdleThrustFit(
        thrust_min=t,
        max_roll_deg=r.degrees,
        max_push=p.value,
        roll_binding=r.binding,
        push_binding=p.binding,
        roll_rel_error=(r.degrees - phi_t) / phi_t,
        push_rel_error=(p.value - f_t) / f_t,
        thrust_min_roll_exact=t_roll,
        push_at_roll_exact=push(t_roll),
        thrust_min_push_exact=t_push,
        roll_at_push_exact=roll_deg(t_push),
    )


# ------------------------------------------------------------------ trade-off
def limits_table(alphas_deg, idle_thrusts, **overrides) -> dict[str, np.ndarray]:
    """Static limits of betaX for each (cant angle α*, idle thrust λ_min) pair.

    Each entry uses ``Hexarotor.betax(alpha_deg=a, thrust_min=t, **overrides)``
    (Section III-B's cant angle; Section VII's limits).

    Parameters
    ----------
    alphas_deg : 1-D array, deg, each in (0, 90).
    idle_thrusts : 1-D array, N, each ≥ 0.
    **overrides : other :meth:`Hexarotor.betax` parameters.

    Returns
    -------
    dict of arrays, shape (len(alphas_deg), len(idle_thrusts)) unless noted:
        ``alpha_deg`` (na,), ``idle_thrust`` (nt,);
        ``max_roll_deg``, ``min_roll_deg`` (the negative-roll limit, < 0),
        ``max_pitch_deg``; ``max_push`` (N);
        ``roll_binding``, ``push_binding`` (object arrays of
        :attr:`Limit.binding` tuples); ``force_radius`` (N, see
        :func:`force_set_metrics`); ``hover_thrust`` (N, level hover, the
        largest rotor).  Pairs for which the vehicle cannot hover level (or
        cannot be built, λ_min ≥ λ_max) are NaN / ``None``.
    """
    a = finite("alphas_deg", alphas_deg)
    t = finite("idle_thrusts", idle_thrusts)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"alphas_deg must be a non-empty 1-D array (deg); got shape {a.shape}")
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"idle_thrusts must be a non-empty 1-D array (N); got shape {t.shape}")
    if np.any((a <= 0.0) | (a >= 90.0)):
        raise ValueError(f"alphas_deg must lie in (0, 90) deg; got {a.tolist()}")
    if np.any(t < 0.0):
        raise ValueError(f"idle_thrusts must be >= 0 N; got {t.tolist()}")
    shape = (a.size, t.size)
    out = {
        "alpha_deg": a.copy(),
        "idle_thrust": t.copy(),
        "max_roll_deg": np.full(shape, np.nan),
        "min_roll_deg": np.full(shape, np.nan),
        "max_pitch_deg": np.full(shape, np.nan),
        "max_push": np.full(shape, np.nan),
        "roll_binding": np.full(shape, None, dtype=object),
        "push_binding": np.full(shape, None, dtype=object),
        "force_radius": np.full(shape, np.nan),
        "hover_thrust": np.full(shape, np.nan),
    }
    for i, ai in enumerate(a):
        for j, tj in enumerate(t):
            try:
                v = Hexarotor.betax(alpha_deg=float(ai), thrust_min=float(tj), **overrides)
                roll = max_hover_roll(v)
                push = max_push_force(v)
            except ValueError:
                continue
            out["max_roll_deg"][i, j] = roll.degrees
            out["min_roll_deg"][i, j] = max_hover_roll(v, -1).degrees
            out["max_pitch_deg"][i, j] = max_hover_pitch(v).degrees
            out["max_push"][i, j] = push.value
            out["roll_binding"][i, j] = roll.binding
            out["push_binding"][i, j] = push.binding
            lam0 = hover_thrusts(v)
            out["force_radius"][i, j] = _force_radius(v, lam0)
            out["hover_thrust"][i, j] = float(lam0.max())
    return out


def plot_limits(alphas_deg=None, idle_thrusts=None, *, table=None, **overrides):
    """Figure: max hover roll and max push vs the cant angle α* (Section III-B, VII).

    One curve per idle thrust; the paper's α* = 47° is marked by a vertical
    line and the paper's limits (25°, 10 N) by horizontal lines and a star.
    Uses ``matplotlib.figure.Figure`` directly (no pyplot, backend-safe);
    save it with ``fig.savefig(path)``.

    Parameters
    ----------
    alphas_deg : array, deg (default 20°…70° every 1°).
    idle_thrusts : array, N (default 0, 0.2, :data:`DEFAULT_IDLE_THRUST`, 0.5).
    table : a :func:`limits_table` result to plot instead of computing one.
    **overrides : other :meth:`Hexarotor.betax` parameters.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    if table is None:
        if alphas_deg is None:
            alphas_deg = np.arange(20.0, 70.0 + 0.5, 1.0)
        if idle_thrusts is None:
            idle_thrusts = (0.0, 0.2, DEFAULT_IDLE_THRUST, 0.5)
        table = limits_table(alphas_deg, idle_thrusts, **overrides)
    a = table["alpha_deg"]
    fig = Figure(figsize=(9.0, 3.8), layout="constrained")
    ax_r, ax_p = fig.subplots(1, 2, sharex=True)
    for j, t in enumerate(table["idle_thrust"]):
        label = f"λ_min = {t:.4g} N" + (" (default)" if t == DEFAULT_IDLE_THRUST else "")
        ax_r.plot(a, table["max_roll_deg"][:, j], label=label)
        ax_p.plot(a, table["max_push"][:, j], label=label)
    alpha = BETAX["alpha_deg"]  # the paper's α*
    for ax, ref, unit in ((ax_r, PAPER_MAX_ROLL_DEG, "°"), (ax_p, PAPER_MAX_PUSH, " N")):
        ax.axvline(alpha, color="0.4", ls="--", lw=1.0, label=f"paper's α* = {alpha:g}°")
        ax.axhline(ref, color="0.4", ls=":", lw=1.0, label=f"paper's limit {ref:g}{unit}")
        ax.plot([alpha], [ref], marker="*", ms=12, color="k", ls="none", label="paper's vehicle")
        ax.set_xlabel("Cant angle α* [deg]")
        ax.grid(True, alpha=0.3)
    ax_r.set_ylabel("Max static hover roll [deg]")
    ax_p.set_ylabel("Max push along body +x [N]")
    ax_r.set_title("Max static hover roll")
    ax_p.set_title("Max wall push at level hover")
    ax_r.legend(fontsize=8)
    ax_p.legend(fontsize=8)
    return fig


# ------------------------------------------------------------------ report
def format_report(vehicle) -> str:
    """Multi-line text summary of a vehicle's static limits, for the CLI.

    Thrust limits, level-hover thrusts, max hover roll (±) and pitch, max push
    (Section VII) and their binding rotors.
    """
    v = _check_vehicle(vehicle)
    lam0 = hover_thrusts(v)
    uniform = np.ptp(v.thrust_min) == 0.0 and np.ptp(v.thrust_max) == 0.0
    lines = [
        f"Static actuator limits of {v.name!r} ({v.n_rotors} rotors, m = {v.mass:g} kg, "
        f"g = {GRAVITY} m/s^2)",
        f"  thrust limits      : [{v.thrust_min.min():.4g}, {v.thrust_max.max():.4g}] N per rotor"
        + ("" if uniform else " (extremes over the rotors)"),
        "  level-hover thrusts: " + ", ".join(f"{x:.3f}" for x in lam0) + " N",
        f"  level-hover margin : {float(thrust_margin(v, lam0)):.3f} N",
    ]
    if float(thrust_margin(v, lam0)) < 0.0:
        lines.append("  the vehicle cannot hover level within its thrust limits")
        return "\n".join(lines)
    for name, lim in (
        ("max roll (+)", max_hover_roll(v, 1)),
        ("max roll (-)", max_hover_roll(v, -1)),
        ("max pitch (+)", max_hover_pitch(v, 1)),
        ("max pitch (-)", max_hover_pitch(v, -1)),
    ):
        lines.append(f"  {name:<19}: {lim.degrees:+7.2f} deg  ({lim.describe()})")
    push = max_push_force(v)
    lines.append(f"  {'max push (+x, tip)':<19}: {push.value:7.2f} N    ({push.describe()})")
    lines.append(
        f"  paper (Section VII): {PAPER_MAX_ROLL_DEG:g} deg roll (rotor 4 lower), "
        f"~{PAPER_MAX_PUSH:g} N push (rotor 2 lower)"
    )
    return "\n".join(lines)
