"""Set-points over time: the desired frame Ψ_D as a function of t.

The paper regulates to a constant Ψ_D (Section V); its experiments move the
set-point slowly (the desired tip position into the wall, the desired roll in
steps).  A :class:`Schedule` holds keyframes ``(t, position, roll/pitch/yaw)``
and interpolates between them, linearly, as steps, or along minimum-jerk
segments (quintics through the keyframes' positions and angles, with the
keyframes' velocities if given and zero accelerations there: smooth references
for tracking, docs/model.md §3.9).  Between two controller ticks Ψ_D is held, so
the energy it injects is accounted exactly (``E_ref``); its body twist and
that twist's rate at each tick (:meth:`Schedule.twists`) are the reference
twist ``T_ref`` and rate ``dT_ref`` a controller receives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phuav.lie import se3

__all__ = ["Keyframe", "Schedule"]


@dataclass(frozen=True)
class Keyframe:
    """Desired pose at time t: position (m) of Ψ_CS's target and ZYX angles (deg)."""

    t: float
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: m/s, the position's rate here (``"min-jerk"`` only; None: at rest)
    velocity: tuple[float, float, float] | None = None
    #: deg/s, the ZYX angles' rates here (``"min-jerk"`` only; None: at rest)
    rpy_rate_deg: tuple[float, float, float] | None = None
    #: m/s², the position's second rate here (``"min-jerk"`` only; None: zero)
    acceleration: tuple[float, float, float] | None = None


INTERPOLATIONS = ("linear", "step", "min-jerk")


def _quintic(t, t0, t1, y0, y1, v0, v1, a0, a1):
    """Value, rate and second rate at t of the quintic from (y0, v0, a0) at t0 to
    (y1, v1, a1) at t1 (the quintic Hermite segment; minimum jerk for zero rates
    at both ends).  t (...,), the rest (..., k)."""
    T = (t1 - t0)[..., None]
    s = np.clip(t - t0, 0.0, t1 - t0)[..., None]
    h = y1 - y0
    c2 = 0.5 * a0
    c3 = (20.0 * h - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T * T) / (2.0 * T**3)
    c4 = (-30.0 * h + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T * T) / (2.0 * T**4)
    c5 = (12.0 * h - 6.0 * (v1 + v0) * T + (a1 - a0) * T * T) / (2.0 * T**5)
    y = y0 + s * (v0 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    dy = v0 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + 5.0 * s * c5)))
    ddy = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + 20.0 * s * c5))
    return y, dy, ddy


class Schedule:
    """Desired pose H^I_D(t) through keyframes: piecewise linear, piecewise
    constant, or minimum-jerk.

    Before the first keyframe and after the last the pose is held.
    ``interpolation`` is ``"linear"``, ``"step"`` or ``"min-jerk"`` (each
    segment a quintic in the position and in the ZYX angles, with zero
    acceleration at the keyframes (or their position ``acceleration``) and their
    ``velocity``/``rpy_rate_deg``, zero when not given; the first and last
    keyframes must be at rest, since the pose is held beyond them).
    """

    def __init__(self, keyframes, interpolation: str = "linear"):
        kf = sorted(
            (k if isinstance(k, Keyframe) else Keyframe(**k) for k in keyframes), key=lambda k: k.t
        )
        if not kf:
            raise ValueError("a reference schedule needs at least one keyframe")
        if interpolation not in INTERPOLATIONS:
            raise ValueError(
                f"interpolation must be one of {', '.join(map(repr, INTERPOLATIONS))}; "
                f"got {interpolation!r}"
            )
        if interpolation != "min-jerk":
            for k in kf:
                given = [n for n in ("velocity", "rpy_rate_deg", "acceleration")
                         if getattr(k, n) is not None]  # fmt: skip
                if given:
                    raise ValueError(
                        f"the keyframe at t = {k.t:g} s gives {', '.join(given)}: that needs "
                        "interpolation = 'min-jerk' (linear segments and steps set their own "
                        "rates); drop it or change the interpolation"
                    )
        self.keyframes = kf
        self.interpolation = interpolation
        self._t = np.array([k.t for k in kf], dtype=np.float64)
        self._p = np.array([k.position for k in kf], dtype=np.float64)
        self._a = np.radians(np.array([k.rpy_deg for k in kf], dtype=np.float64))
        zero = (0.0, 0.0, 0.0)
        self._v = np.array([k.velocity or zero for k in kf], dtype=np.float64)
        self._da = np.radians(np.array([k.rpy_rate_deg or zero for k in kf], dtype=np.float64))
        self._acc = np.array([k.acceleration or zero for k in kf], dtype=np.float64)
        arrays = (self._t, self._p, self._a, self._v, self._da, self._acc)
        if not all(np.all(np.isfinite(x)) for x in arrays):
            raise ValueError("reference keyframes must be finite")
        if interpolation == "min-jerk":
            if len(kf) > 1 and np.any(np.diff(self._t) <= 0.0):
                raise ValueError(
                    "min-jerk keyframes need increasing times (two keyframes share a time)"
                )
            for j in (0, -1):
                rates = (("velocity", self._v), ("rpy_rate_deg", self._da),
                         ("acceleration", self._acc))  # fmt: skip
                moving = [n for n, a in rates if np.any(a[j] != 0.0)]
                if moving:
                    raise ValueError(
                        f"the {'first' if j == 0 else 'last'} keyframe (t = {self._t[j]:g} s) "
                        "must be at rest, since the pose is held beyond it: drop its "
                        + ", ".join(moving)
                    )

    def _segments(self, t, y, dy, ddy):
        """Value, rate and second rate of the min-jerk segments at t, (..., k) each."""
        i = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._t) - 2)
        ends = (y[i], y[i + 1], dy[i], dy[i + 1], ddy[i], ddy[i + 1])
        return _quintic(t, self._t[i], self._t[i + 1], *ends)

    def _interp(self, t, y, dy=None, ddy=None):
        t = np.asarray(t, dtype=np.float64)
        if self.interpolation == "step":
            i = np.maximum(np.searchsorted(self._t, t, side="right") - 1, 0)
            return y[i]
        if self.interpolation == "min-jerk" and len(self._t) > 1:
            return self._segments(t, y, dy, ddy)[0]
        return np.stack([np.interp(t, self._t, y[:, j]) for j in range(y.shape[1])], axis=-1)

    def position(self, t) -> np.ndarray:
        """Desired position (m) at time(s) t, (..., 3)."""
        return self._interp(t, self._p, self._v, self._acc)

    def rpy(self, t) -> np.ndarray:
        """Desired (roll, pitch, yaw) in rad at time(s) t, (..., 3)."""
        return self._interp(t, self._a, self._da, np.zeros_like(self._da))

    def poses(self, t) -> np.ndarray:
        """H^I_D at an array of times, (..., 4, 4)."""
        a = self.rpy(t)
        return se3.make_pose(se3.rpy_to_R(a[..., 0], a[..., 1], a[..., 2]), self.position(t))

    def twists(self, t) -> np.ndarray:
        """Body twist T^{D,I}_D = (ω, v) of Ψ_D and its rate at time(s) t, (..., 12).

        With the position's rates (ṗ, p̈) and the angles' (ȧ, ä): v = Rᵀ ṗ,
        ω = E(a) ȧ with E the ZYX map, v̇ = Rᵀ p̈ − ω × v and ω̇ = E(a) ä +
        (∂E/∂a · ȧ) ȧ.  On a linear segment p̈ = ä = 0; both are zero while a
        keyframe holds, and for ``"step"`` interpolation (the jumps carry no
        twist).  At a keyframe the segment that starts there is used.
        """
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros(t.shape + (12,))
        if self.interpolation == "step" or len(self._t) < 2:
            return out
        i = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._t) - 2)
        inside = (t >= self._t[0]) & (t < self._t[-1])
        if self.interpolation == "min-jerk":
            _, pdot, pddot = self._segments(t, self._p, self._v, self._acc)
            a, adot, addot = self._segments(t, self._a, self._da, np.zeros_like(self._da))
        else:
            dt = self._t[i + 1] - self._t[i]
            pdot = (self._p[i + 1] - self._p[i]) / dt[..., None]
            adot = (self._a[i + 1] - self._a[i]) / dt[..., None]
            pddot = addot = np.zeros_like(pdot)
            a = self.rpy(t)
        r, p = a[..., 0], a[..., 1]
        dr, dp, dy = adot[..., 0], adot[..., 1], adot[..., 2]
        sr, cr, sp, cp = np.sin(r), np.cos(r), np.sin(p), np.cos(p)
        w = np.stack([dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp], axis=-1)
        ddr, ddp, ddy = addot[..., 0], addot[..., 1], addot[..., 2]
        dw = np.stack(
            [
                -dy * cp * dp + ddr - ddy * sp,
                -dp * sr * dr + dy * (cr * cp * dr - sr * sp * dp) + ddp * cr + ddy * sr * cp,
                -dp * cr * dr + dy * (-sr * cp * dr - cr * sp * dp) - ddp * sr + ddy * cr * cp,
            ],
            axis=-1,
        )
        R = se3.rpy_to_R(r, p, a[..., 2])
        v = np.einsum("...ji,...j->...i", R, pdot)
        dv = np.einsum("...ji,...j->...i", R, pddot) - np.cross(w, v)
        tw = np.concatenate([w, v, dw, dv], axis=-1)
        return np.where(inside[..., None], tw, 0.0)

    def __call__(self, t: float) -> np.ndarray:
        return self.poses(t)
