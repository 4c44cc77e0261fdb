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

    def __call__(self, t: float) -> np.ndarray:
        return self.poses(t)
