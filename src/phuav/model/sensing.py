"""What the controller sees: motion-capture pose and a twist estimate.

On the real betaX the pose came from motion capture fused with the IMU and the
offboard controller ran at 100 Hz (docs/model.md §2).  phuav models the estimate
the controller receives at each tick as the true state ``latency`` seconds
ago (rounded to whole controller ticks), with white
noise: position ``+ N(0, σ_p²)``, attitude ``R exp(N(0, σ_R²))~``, angular
rate ``+ N(0, σ_ω²)`` (the gyro), linear velocity ``+ N(0, σ_v²)``
(mocap differentiation fused with the accelerometer).  All zero is ideal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phuav._jit import core, local
from phuav._layout import Layout
from phuav.lie.se3 import _so3_exp_into
from phuav.model.checks import nonneg
from phuav.model.constants import MAX_LATENCY

__all__ = ["Sensing", "Timing"]

#: A row of the estimator's ring buffer of past true states.
PAST = Layout("past_state", [("H", 16, "m", "pose H^I_B"), ("T", 6, "rad/s, m/s", "body twist")])
B = PAST.idx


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
        nonneg("sensing.position_noise", self.position_noise, "m")
        nonneg("sensing.attitude_noise", self.attitude_noise, "rad")
        nonneg("sensing.gyro_noise", self.gyro_noise, "rad/s")
        nonneg("sensing.velocity_noise", self.velocity_noise, "m/s")
        nonneg("sensing.latency", self.latency, "s")
        if self.latency > MAX_LATENCY:
            raise ValueError(
                f"sensing.latency = {self.latency:g} s is beyond the stated bound "
                f"{MAX_LATENCY:g} s (the paper's loop has tens of ms); lower it"
            )

    @property
    def ideal(self) -> bool:
        return (
            self.position_noise == 0
            and self.attitude_noise == 0
            and self.gyro_noise == 0
            and self.velocity_noise == 0
            and self.latency == 0
        )


@core
def _measure_into(k, H, T, buf, delay, sig, slots, nz, Hm, Tm):
    """The estimate at tick k of one vehicle: the state ``delay`` ticks ago, corrupted.

    ``buf`` (delay + 1, PAST.size) is the vehicle's ring buffer of past (H, T) (tick j
    in row j mod (delay + 1); before tick ``delay`` the oldest is tick 0);
    ``sig`` = (σ_R, σ_p, σ_ω, σ_v) and ``slots`` their rows in the tick's
    standard-normal draws ``nz`` (n_kinds, 3), −1 for a noise that is off.
    Attitude noise multiplies on the right: ``R exp(σ_R n)~``.
    """
    D = buf.shape[0]
    w = k % D
    for a in range(4):
        for b in range(4):
            buf[w, B.H + 4 * a + b] = H[a, b]
    for a in range(6):
        buf[w, B.T + a] = T[a]
    r = (k - delay) % D if k >= delay else 0
    for a in range(4):
        for b in range(4):
            Hm[a, b] = buf[r, B.H + 4 * a + b]
    for a in range(6):
        Tm[a] = buf[r, B.T + a]
    j = int(slots[0])
    if j >= 0:
        u = local(3)
        dR = local((3, 3))
        R = local((3, 3))
        for a in range(3):
            u[a] = sig[0] * nz[j, a]
        _so3_exp_into(u, dR)
        for a in range(3):
            for b in range(3):
                R[a, b] = Hm[a, b]
        for a in range(3):
            for b in range(3):
                Hm[a, b] = R[a, 0] * dR[0, b] + R[a, 1] * dR[1, b] + R[a, 2] * dR[2, b]
    j = int(slots[1])
    if j >= 0:
        for a in range(3):
            Hm[a, 3] += sig[1] * nz[j, a]
    j = int(slots[2])
    if j >= 0:
        for a in range(3):
            Tm[a] += sig[2] * nz[j, a]
    j = int(slots[3])
    if j >= 0:
        for a in range(3):
            Tm[3 + a] += sig[3] * nz[j, a]


class Estimator:
    """The estimator's settings for N vehicles: delay in ticks and noise streams.

    The estimate itself is :func:`_measure_into`, run by the compiled loop; the
    simulator draws the noise from each vehicle's seeded generator (``rngs``,
    one each), a block of ticks at a time (per tick: attitude, position, gyro,
    velocity, 3 numbers each, for the noises that are on).
    """

    def __init__(self, sensing: Sensing, control_dt: float, rngs):
        self.rngs = rngs  # a sequence, read only for the noises that are on
        self.delay = int(round(sensing.latency / control_dt))
        s = sensing
        self.sig = np.array(
            [s.attitude_noise, s.position_noise, s.gyro_noise, s.velocity_noise], dtype=np.float64
        )
        self.n_kinds = int(np.count_nonzero(self.sig > 0))
        self.slots = np.full(4, -1.0)
        self.slots[self.sig > 0] = np.arange(self.n_kinds)
