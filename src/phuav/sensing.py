"""What the controller sees: motion-capture pose and a twist estimate.

On the real betaX the pose came from motion capture fused with the IMU and the
offboard controller ran at 100 Hz (MODEL.md §2).  phuav models the estimate
the controller receives at each tick as the true state ``latency`` seconds
ago (rounded to whole controller ticks), with white
noise: position ``+ N(0, σ_p²)``, attitude ``R exp(N(0, σ_R²))~``, angular
rate ``+ N(0, σ_ω²)`` (the gyro), linear velocity ``+ N(0, σ_v²)``
(mocap differentiation fused with the accelerometer).  All zero is ideal.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from . import se3
from .vehicle import _nonneg

__all__ = ["Sensing", "Timing"]


@dataclass(frozen=True)
class Timing:
    """Physics step and controller rate.

    physics_dt : s, fixed RKMK4 step (default 1 ms).
    control_rate : Hz, controller rate with a zero-order hold (default 100 Hz,
        the real vehicle's offboard rate); must divide 1/physics_dt.
    """

    physics_dt: float = 1.0e-3
    control_rate: float = 100.0

    def __post_init__(self):
        if not (np.isfinite(self.physics_dt) and self.physics_dt > 0):
            raise ValueError(f"timing.physics_dt must be > 0 s; got {self.physics_dt}")
        if not (np.isfinite(self.control_rate) and self.control_rate > 0):
            raise ValueError(f"timing.control_rate must be > 0 Hz; got {self.control_rate}")
        r = 1.0 / (self.control_rate * self.physics_dt)
        if r < 1 - 1e-9 or abs(r - round(r)) > 1e-6:
            raise ValueError(
                f"timing: the control period 1/{self.control_rate} Hz must be a whole number of "
                f"physics steps of {self.physics_dt} s (got {r:.4g}); e.g. control_rate=100, "
                f"physics_dt=0.001"
            )

    @property
    def substeps(self) -> int:
        """Physics steps per controller tick."""
        return int(round(1.0 / (self.control_rate * self.physics_dt)))

    @property
    def control_dt(self) -> float:
        return self.substeps * self.physics_dt


@dataclass(frozen=True)
class Sensing:
    """Motion capture and twist estimate as seen by the controller.

    position_noise : m; attitude_noise : rad; gyro_noise : rad/s;
    velocity_noise : m/s (standard deviations); latency : s, rounded to whole
    controller ticks.
    """

    position_noise: float = 0.0
    attitude_noise: float = 0.0
    gyro_noise: float = 0.0
    velocity_noise: float = 0.0
    latency: float = 0.0

    def __post_init__(self):
        _nonneg("sensing.position_noise", self.position_noise, "m")
        _nonneg("sensing.attitude_noise", self.attitude_noise, "rad")
        _nonneg("sensing.gyro_noise", self.gyro_noise, "rad/s")
        _nonneg("sensing.velocity_noise", self.velocity_noise, "m/s")
        _nonneg("sensing.latency", self.latency, "s")

    @property
    def ideal(self) -> bool:
        return (
            self.position_noise == 0
            and self.attitude_noise == 0
            and self.gyro_noise == 0
            and self.velocity_noise == 0
            and self.latency == 0
        )


class Estimator:
    """Delays and corrupts the true state for N vehicles (seeded)."""

    def __init__(self, sensing: Sensing, control_dt: float, rng: np.random.Generator):
        self.s = sensing
        self.rng = rng
        self.delay = int(round(sensing.latency / control_dt))
        self.buf: deque = deque(maxlen=self.delay + 1)

    def measure(self, H: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.buf.append((H.copy(), T.copy()))
        Hm, Tm = self.buf[0]
        s = self.s
        if s.ideal:
            return Hm, Tm
        Hm = Hm.copy()
        Tm = Tm.copy()
        n = H.shape[0]
        if s.attitude_noise > 0:
            dR = se3.so3_exp(s.attitude_noise * self.rng.standard_normal((n, 3)))
            Hm[:, :3, :3] = Hm[:, :3, :3] @ dR
        if s.position_noise > 0:
            Hm[:, :3, 3] += s.position_noise * self.rng.standard_normal((n, 3))
        if s.gyro_noise > 0:
            Tm[:, :3] += s.gyro_noise * self.rng.standard_normal((n, 3))
        if s.velocity_noise > 0:
            Tm[:, 3:] += s.velocity_noise * self.rng.standard_normal((n, 3))
        return Hm, Tm
