"""Environments: a compliant wall touched by the end-effector, and wind.

The physics of both lives in the compiled kernel (``_kernel.contact_force``),
evaluated at every integrator stage; this module holds their parameters, the
seeded gust generator and the wall's force/torque sensor.

Contact (documented choices; the paper gives no numbers): the wall is a plane
through ``point`` with unit ``normal`` pointing out of the wall, into free
space.  At the tip's penetration ``d > 0`` it pushes back with
``F_n = max(0, k d + c d ḋ)``: a Hunt–Crossley spring-damper that never pulls.
Its damping grows with the penetration, so the force is continuous at first
touch (a Kelvin–Voigt ``k d + c ḋ`` jumps by ``c ḋ`` there, which costs the
fixed-step integrator its accuracy at every impact).  ``k = 1e4 N/m`` (1 mm of
deflection per 10 N, the order of a rigidly mounted ATI Mini40 on an aluminium
frame plus the rod's tip compliance) and ``c = 1e5 N·s/m²`` (an equivalent
viscous damping of 100 N·s/m, 0.4 of critical for 1.73 kg, at 1 mm) keep the
contact stiff yet resolved by the 1 ms physics step (ω h ≈ 0.08).  Friction is
Coulomb's, regularised as ``−μ F_n v_t / √(|v_t|² + ε²)`` with μ = 0.3 and
ε = 1 cm/s: a smaller ε makes the friction law stiffer than the 1 ms step
resolves (its slope μ F_n/ε over the tip's effective mass must stay well
below 1/h; with ε = 1 mm/s the energy balance no longer closed).  The contact
is passive: the energy it stores (½ k d²) and dissipates are both reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from phuav._jit import core, local
from phuav.model.vehicle import _nonneg
from phuav.sim.kernel import (
    E_DLIN,
    E_DQUAD,
    E_SIZE,
    E_WALL,
    E_WC,
    E_WEPS,
    E_WK,
    E_WMU,
    E_WN,
    E_WP,
)

__all__ = ["Wall", "Wind", "ForceSensor", "Environment"]


def _vec3(name, v):
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers; got {v!r}")
    return a


@dataclass(frozen=True)
class ForceSensor:
    """The wall's 6-axis force/torque sensor (the paper's ATI Mini40).

    The wall is mounted on it: it measures the wrench the tip applies to the
    wall, expressed at the wall's ``point`` with the axes of Ψ_I, as (τ, f).

    noise_std : N, white noise on each force axis (Mini40 resolution ≈ 0.01 N).
    bias : N, constant offset on each force axis.
    torque_noise_std : N·m, white noise on each torque axis (resolution ≈ 0.0005 N·m).
    torque_bias : N·m, constant offset on each torque axis.
    cutoff_hz : first-order low-pass cut-off on every axis; 0 disables filtering.
    """

    noise_std: float = 0.02
    bias: float = 0.0
    cutoff_hz: float = 0.0
    torque_noise_std: float = 0.0005
    torque_bias: float = 0.0

    def __post_init__(self):
        _nonneg("sensor.noise_std", self.noise_std, "N")
        _nonneg("sensor.cutoff_hz", self.cutoff_hz, "Hz")
        _nonneg("sensor.torque_noise_std", self.torque_noise_std, "N m")


@dataclass(frozen=True)
class Wall:
    """A plane the tip can push on (unilateral, compliant, with friction)."""

    point: tuple[float, float, float] = (1.0, 0.0, 0.0)
    normal: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    stiffness: float = 1.0e4
    damping: float = 1.0e5
    friction: float = 0.3
    friction_eps: float = 1.0e-2
    sensor: ForceSensor = field(default_factory=ForceSensor)

    def __post_init__(self):
        p = _vec3("wall.point", self.point)
        n = _vec3("wall.normal", self.normal)
        nn = np.linalg.norm(n)
        if nn < 1e-9:
            raise ValueError("wall.normal must be non-zero")
        object.__setattr__(self, "point", tuple(p.tolist()))
        object.__setattr__(self, "normal", tuple((n / nn).tolist()))
        if not float(self.stiffness) > 0:
            raise ValueError(f"wall.stiffness must be > 0 N/m; got {self.stiffness}")
        _nonneg("wall.damping", self.damping, "N s/m^2, Hunt-Crossley")
        _nonneg("wall.friction", self.friction, "Coulomb coefficient")
        if not float(self.friction_eps) > 0:
            raise ValueError(f"wall.friction_eps must be > 0 m/s; got {self.friction_eps}")


@dataclass(frozen=True)
class Wind:
    """Wind acting on the body as drag: constant mean plus seeded gusts.

    mean : m/s, mean wind velocity in Ψ_I.
    gust_std : m/s, standard deviation of the gusts on each axis.
    correlation_time : s, of the first-order (Dryden-form) gust filter
        ``u_{k+1} = a u_k + σ √(1 − a²) n_k``, ``a = exp(−Δt/τ)``; for the
        Dryden model τ = L/V (turbulence scale over airspeed).
    drag_linear : N·s/m; drag_quadratic : N·s²/m² (≈ ½ ρ C_d A; 0.06 for a
        0.5 m hexarotor with C_d A ≈ 0.1 m²).
    """

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    correlation_time: float = 2.0
    drag_linear: float = 0.0
    drag_quadratic: float = 0.06

    def __post_init__(self):
        object.__setattr__(self, "mean", tuple(_vec3("wind.mean", self.mean).tolist()))
        _nonneg("wind.gust_std", self.gust_std, "m/s")
        if not float(self.correlation_time) > 0:
            raise ValueError(f"wind.correlation_time must be > 0 s; got {self.correlation_time}")
        _nonneg("wind.drag_linear", self.drag_linear, "N s/m")
        _nonneg("wind.drag_quadratic", self.drag_quadratic, "N s^2/m^2")


class ExternalWrench:
    """Protocol of a user environment evaluated in Python at the controller rate.

    ``wrench(t, H_IB, T_B) -> (N, 6)`` body wrench (τ, f), held between ticks;
    its work is reported in the energy balance (``E_ext``).  Built-in walls and
    wind are evaluated at every integrator stage instead.
    """

    def wrench(self, t: float, H_IB: np.ndarray, T_B: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class Environment:
    """What acts on the vehicle besides its rotors and gravity."""

    wall: Wall | None = None
    wind: Wind | None = None
    external: object | None = None

    def params(self) -> np.ndarray:
        """Packed parameter vector read by the kernel, (E_SIZE,)."""
        e = np.zeros(E_SIZE)
        if self.wall is not None:
            w = self.wall
            e[E_WALL] = 1.0
            e[E_WP : E_WP + 3] = w.point
            e[E_WN : E_WN + 3] = w.normal
            e[E_WK] = w.stiffness
            e[E_WC] = w.damping
            e[E_WMU] = w.friction
            e[E_WEPS] = w.friction_eps
        if self.wind is not None:
            e[E_DLIN] = self.wind.drag_linear
            e[E_DQUAD] = self.wind.drag_quadratic
        return e


class GustState:
    """Seeded gusts for N vehicles: ``u_{k+1} = a u_k + σ √(1 − a²) n_k`` once per tick.

    The update runs in the compiled loop (:func:`_gust_advance`); this holds
    the initial gusts (drawn from the stationary N(0, σ²)), the filter's
    coefficients and the generator, which draws (N, 3) per tick.
    """

    def __init__(self, wind: Wind | None, n: int, dt: float, rng: np.random.Generator):
        self.wind = wind
        self.rng = rng
        self.u = np.zeros((n, 3))
        self.mean = np.zeros(3) if wind is None else np.asarray(wind.mean, dtype=np.float64)
        self.active = wind is not None and wind.gust_std > 0
        self.a = 1.0
        self.b = 0.0
        if self.active:
            self.u = wind.gust_std * rng.standard_normal((n, 3))
            self.a = float(np.exp(-dt / wind.correlation_time))
            self.b = wind.gust_std * float(np.sqrt(1.0 - self.a**2))

    @property
    def n_kinds(self) -> int:
        return 1 if self.active else 0


@core
def _gust_advance(u, a, b, n):
    """u ← a u + b n, the first-order gust filter of :class:`Wind` (one vehicle)."""
    for i in range(3):
        u[i] = a * u[i] + b * n[i]


class SensorState:
    """The wall sensor's settings for N vehicles: bias, noise streams, filter.

    The reading itself is :func:`_sensor_read_into`, run by the compiled loop;
    the generator draws, per tick, torque noise then force noise, each (N, 3),
    for the noises that are on.
    """

    def __init__(self, wall: Wall | None, n: int, dt: float, rng: np.random.Generator):
        self.wall = wall
        self.sensor = wall.sensor if wall is not None else ForceSensor(0.0, torque_noise_std=0.0)
        self.rng = rng
        s = self.sensor
        fc = s.cutoff_hz
        self.alpha = 1.0 if fc <= 0 else 1.0 - float(np.exp(-2 * np.pi * fc * dt))
        self.bias = np.array([s.torque_bias] * 3 + [s.bias] * 3, dtype=np.float64)
        self.sig = np.array([s.torque_noise_std, s.noise_std], dtype=np.float64)
        self.n_kinds = int(np.count_nonzero(self.sig > 0))
        self.slots = np.full(2, -1.0)
        self.slots[self.sig > 0] = np.arange(self.n_kinds)


@core
def _sensor_read_into(env, F, p_tip, bias, sig, slots, nz, alpha, first, y):
    """One tick of the wall sensor of one vehicle; returns the measured normal force.

    The true reading is the wrench (τ, f) of the tip on the wall at the wall's
    point, Ψ_I axes: f = −F (F the contact force on the vehicle), τ = (p_tip −
    p_w) × f; plus ``bias`` (6,) and noise ``sig`` = (σ_τ, σ_f) on each axis;
    low-passed ``y ← y + α (z − y)`` (``first``: y = z).  The normal force is
    f·(−n).  With no wall, env's point and normal are zero.
    """
    z = local(6)
    f0, f1, f2 = -F[0], -F[1], -F[2]
    a0 = p_tip[0] - env[E_WP]
    a1 = p_tip[1] - env[E_WP + 1]
    a2 = p_tip[2] - env[E_WP + 2]
    z[0] = a1 * f2 - a2 * f1
    z[1] = a2 * f0 - a0 * f2
    z[2] = a0 * f1 - a1 * f0
    z[3] = f0
    z[4] = f1
    z[5] = f2
    for i in range(6):
        z[i] += bias[i]
    for part in range(2):
        j = int(slots[part])
        if j >= 0:
            for i in range(3):
                z[3 * part + i] += sig[part] * nz[j, i]
    for i in range(6):
        y[i] = z[i] if first else y[i] + alpha * (z[i] - y[i])
    return -(y[3] * env[E_WN] + y[4] * env[E_WN + 1] + y[5] * env[E_WN + 2])
