"""Set-points over time: the desired frame Ψ_D as a function of t.

The paper regulates to a constant Ψ_D (Section V); its experiments move the
set-point slowly (the desired tip position into the wall, the desired roll in
steps).  A :class:`Schedule` holds keyframes ``(t, position, roll/pitch/yaw)``
and interpolates between them, linearly or as steps.  Between two controller
ticks Ψ_D is held, so the energy it injects is accounted exactly (``E_ref``).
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


class Schedule:
    """Piecewise-linear (or piecewise-constant) desired pose H^I_D(t).

    Before the first keyframe and after the last the pose is held.
    ``interpolation`` is ``"linear"`` or ``"step"``.
    """

    def __init__(self, keyframes, interpolation: str = "linear"):
        kf = sorted(
            (k if isinstance(k, Keyframe) else Keyframe(**k) for k in keyframes), key=lambda k: k.t
        )
        if not kf:
            raise ValueError("a reference schedule needs at least one keyframe")
        if interpolation not in ("linear", "step"):
            raise ValueError(f"interpolation must be 'linear' or 'step'; got {interpolation!r}")
        self.keyframes = kf
        self.interpolation = interpolation
        self._t = np.array([k.t for k in kf], dtype=np.float64)
        self._p = np.array([k.position for k in kf], dtype=np.float64)
        self._a = np.radians(np.array([k.rpy_deg for k in kf], dtype=np.float64))
        if not (
            np.all(np.isfinite(self._t))
            and np.all(np.isfinite(self._p))
            and np.all(np.isfinite(self._a))
        ):
            raise ValueError("reference keyframes must be finite")

    def _interp(self, t, y):
        t = np.asarray(t, dtype=np.float64)
        if self.interpolation == "step":
            i = np.maximum(np.searchsorted(self._t, t, side="right") - 1, 0)
            return y[i]
        return np.stack([np.interp(t, self._t, y[:, j]) for j in range(y.shape[1])], axis=-1)

    def position(self, t) -> np.ndarray:
        """Desired position (m) at time(s) t, (..., 3)."""
        return self._interp(t, self._p)

    def rpy(self, t) -> np.ndarray:
        """Desired (roll, pitch, yaw) in rad at time(s) t, (..., 3)."""
        return self._interp(t, self._a)

    def poses(self, t) -> np.ndarray:
        """H^I_D at an array of times, (..., 4, 4)."""
        a = self.rpy(t)
        return se3.make_pose(se3.rpy_to_R(a[..., 0], a[..., 1], a[..., 2]), self.position(t))

    def twists(self, t) -> np.ndarray:
        """Body twist T^{D,I}_D = (ω, v) of Ψ_D and its rate at time(s) t, (..., 12).

        On a linear segment the position and the angles move at constant rates
        (ṗ, ȧ), so v = Rᵀ ṗ, ω = E(a) ȧ with E the ZYX map, v̇ = −ω × v and ω̇ =
        (∂E/∂a · ȧ) ȧ; both are zero while a keyframe holds, and for ``"step"``
        interpolation (the jumps carry no twist).  At a keyframe the segment
        that starts there is used.
        """
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros(t.shape + (12,))
        if self.interpolation == "step" or len(self._t) < 2:
            return out
        i = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._t) - 2)
        inside = (t >= self._t[0]) & (t < self._t[-1])
        dt = self._t[i + 1] - self._t[i]
        pdot = (self._p[i + 1] - self._p[i]) / dt[..., None]
        adot = (self._a[i + 1] - self._a[i]) / dt[..., None]
        a = self.rpy(t)
        r, p = a[..., 0], a[..., 1]
        dr, dp, dy = adot[..., 0], adot[..., 1], adot[..., 2]
        sr, cr, sp, cp = np.sin(r), np.cos(r), np.sin(p), np.cos(p)
        w = np.stack([dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp], axis=-1)
        dw = np.stack(
            [
                -dy * cp * dp,
                -dp * sr * dr + dy * (cr * cp * dr - sr * sp * dp),
                -dp * cr * dr + dy * (-sr * cp * dr - cr * sp * dp),
            ],
            axis=-1,
        )
        R = se3.rpy_to_R(r, p, a[..., 2])
        v = np.einsum("...ji,...j->...i", R, pdot)
        dv = -np.cross(w, v)
        tw = np.concatenate([w, v, dw, dv], axis=-1)
        return np.where(inside[..., None], tw, 0.0)

    def __call__(self, t: float) -> np.ndarray:
        return self.poses(t)
