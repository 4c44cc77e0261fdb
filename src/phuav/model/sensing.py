"""What the controller sees: motion-capture pose and a twist estimate.

On the real betaX the pose came from motion capture fused with the IMU and the
offboard controller ran at 100 Hz (docs/model.md §2).  phuav models the estimate
the controller receives at each tick as the true state ``latency`` seconds
ago (rounded to whole controller ticks), with white
noise: position ``+ N(0, σ_p²)``, attitude ``R exp(N(0, σ_R²))~``, angular
rate ``+ N(0, σ_ω²)`` (the gyro), linear velocity ``+ N(0, σ_v²)``
(mocap differentiation fused with the accelerometer).  All zero is ideal.

:class:`WrenchObserver` estimates the external wrench from that estimate and the
commanded rotor wrench (the momentum observer of docs/model.md §5): force
without a force sensor.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from phuav._jit import core, local
from phuav._layout import Layout
from phuav.lie.se3 import _so3_exp_into
from phuav.model.checks import finite, nonneg
from phuav.model.constants import MAX_LATENCY
from phuav.model.dynamics import _pdot_into

__all__ = ["Sensing", "Timing", "WrenchObserver"]

#: A row of the estimator's ring buffer of past true states.
PAST = Layout("past_state", [("H", 16, "m", "pose H^I_B"), ("T", 6, "rad/s, m/s", "body twist")])
B = PAST.idx
#: The observer's state, one vehicle's views (6 each): P̂ now, P̂ at its start,
#: the integral I, the estimate r, the model's Ṗ at the last tick.
Obs = namedtuple("Obs", ["P", "P0", "I", "r", "rate"])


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
class WrenchObserver:
    """The generalized-momentum observer of the external wrench (docs/model.md §5).

    gain : 1/s, K_O, one number or six (τ_x, τ_y, τ_z, f_x, f_y, f_z): each axis
        of the estimate follows the true external wrench through a first-order
        lag of time constant ≈ 1/K_O (exactly −Δ/ln(1 − K_O Δ) at the controller
        period Δ; K_O Δ must stay below 1).
    as_sensed : the controller's sensed wrench is the observer's estimate
        (instead of the wall's F/T sensor, or of nothing when there is none).

    It runs at the controller rate on the estimated pose and twist (their noise
    and latency included) and the commanded, clipped rotor wrench M λ_cmd, with
    the vehicle's own mass and inertia as its model; its estimate is logged as
    ``W_est_*``: the wrench the environment applies to the vehicle, in Ψ_B, at
    the centre of mass.
    """

    gain: float | tuple = 5.0
    as_sensed: bool = False

    def __post_init__(self):
        g = finite("sensing.observer.gain", self.gain)
        if g.ndim > 1 or g.size not in (1, 6) or np.any(g <= 0):
            raise ValueError(
                f"sensing.observer.gain = {self.gain!r}: give one positive number or six "
                "(1/s, per axis τ_x … f_z), e.g. 5.0"
            )
        object.__setattr__(self, "gain", tuple(float(x) for x in np.broadcast_to(g, (6,))))

    def check_rate(self, control_dt: float) -> None:
        """K_O Δ < 1: the discrete observer converges without overshoot."""
        worst = max(self.gain) * control_dt
        if worst >= 1.0:
            raise ValueError(
                f"sensing.observer.gain = {max(self.gain):g} 1/s is too fast for the "
                f"{control_dt * 1e3:g} ms controller period (K_O Δ = {worst:.2f} ≥ 1): "
                f"use at most {0.5 / control_dt:g} 1/s"
            )


@dataclass(frozen=True)
class Sensing:
    """Motion capture and twist estimate as seen by the controller.

    position_noise : m; attitude_noise : rad; gyro_noise : rad/s;
    velocity_noise : m/s (standard deviations); latency : s, rounded to whole
    controller ticks; observer : a :class:`WrenchObserver`, or None (off).
    """

    position_noise: float = 0.0
    attitude_noise: float = 0.0
    gyro_noise: float = 0.0
    velocity_noise: float = 0.0
    latency: float = 0.0
    observer: WrenchObserver | None = None

    def __post_init__(self):
        if self.observer is not None and not isinstance(self.observer, WrenchObserver):
            raise TypeError(
                f"sensing.observer must be a WrenchObserver or None, not "
                f"{type(self.observer).__name__}"
            )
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


@core
def _observer_begin(first, J, m, T_hat, gain, dt, ob):
    """The observer's tick (docs/model.md §5): P̂ = I T̂ into ``ob.P``, then
    I += Δ (Ṗ_model + r) from the last tick and r = K_O (P̂ − P̂_0 − I); at its
    first tick P̂_0 = P̂ and r = 0.  ``ob`` is the Observer record of views."""
    for a in range(3):
        ob.P[a] = J[3 * a] * T_hat[0] + J[3 * a + 1] * T_hat[1] + J[3 * a + 2] * T_hat[2]
        ob.P[3 + a] = m * T_hat[3 + a]
    for a in range(6):
        if first:
            ob.P0[a] = ob.P[a]
            ob.I[a] = 0.0
        else:
            ob.I[a] += dt * (ob.rate[a] + ob.r[a])
        ob.r[a] = gain[a] * (ob.P[a] - ob.P0[a] - ob.I[a])


@core
def _observer_end(m, g, H_hat, T_hat, W_cmd, ob):
    """The model's momentum rate (15)–(16) on the estimate with the commanded
    rotor wrench, held for the next tick's integral (``H_hat``'s rotation block
    is the R that _pdot_into reads)."""
    _pdot_into(m, g, H_hat, ob.P, T_hat, W_cmd, ob.rate)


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
