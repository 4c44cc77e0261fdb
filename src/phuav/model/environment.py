"""Environments: a compliant wall touched by the end-effector, and wind.

The force laws of both are compiled cores here (:func:`contact_force`), which
the simulator's kernel evaluates at every integrator stage; this module also
holds their parameters (packed as :data:`ENV`), the seeded gust generator and
the wall's force/torque sensor.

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

import math
from dataclasses import dataclass, field

import numpy as np

from phuav._jit import core, inline_core, local
from phuav._layout import Layout
from phuav.lie.se3 import _cross_into
from phuav.model.checks import finite, nonneg
from phuav.model.dynamics import _tip_into

__all__ = ["Wall", "Wind", "ForceSensor", "Environment", "ENV", "CONTACT"]

#: The environment's packed parameters, one row per vehicle.
ENV = Layout(
    "env",
    [
        ("wall", 1, "flag", "1.0 when there is a wall"),
        ("point", 3, "m", "a point of the wall plane, Ψ_I"),
        ("normal", 3, "", "the wall's unit normal, out of the wall, Ψ_I"),
        ("k", 1, "N/m", "wall stiffness"),
        ("c", 1, "N s/m^2", "Hunt-Crossley damping"),
        ("mu", 1, "", "Coulomb friction coefficient"),
        ("eps", 1, "m/s", "friction regularisation speed"),
        ("drag_linear", 1, "N s/m", "linear drag"),
        ("drag_quadratic", 1, "N s^2/m^2", "quadratic drag"),
        ("until", 1, "s", "the wall is removed at this time (inf: never; a contact loss)"),
    ],
)
E = ENV.idx
E_SIZE = ENV.size
#: What :func:`contact_force` reports besides the wrench (and the simulator
#: keeps per vehicle at the end of each tick, for the sensor).
CONTACT = Layout(
    "contact",
    [
        ("F_n", 1, "N", "normal contact force"),
        ("P_wall", 1, "W", "power into the wall"),
        ("P_diss", 1, "W", "power dissipated in the contact (damper, friction)"),
        ("P_wind", 1, "W", "power of the wind drag on the vehicle"),
        ("F", 3, "N", "contact force on the vehicle, Ψ_I"),
    ],
)
CI = CONTACT.idx
CONTACT_SIZE = CONTACT.size


def _vec3(name, v):
    a = finite(name, v)
    if a.shape != (3,):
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
        nonneg("sensor.noise_std", self.noise_std, "N")
        nonneg("sensor.cutoff_hz", self.cutoff_hz, "Hz")
        nonneg("sensor.torque_noise_std", self.torque_noise_std, "N m")


@dataclass(frozen=True)
class Wall:
    """A plane the tip can push on (unilateral, compliant, with friction).

    ``until`` (s): the wall is withdrawn at this controller tick (a panel that
    gives way, a door that opens: a contact loss, docs/model.md §5); its stored
    elastic energy ½ k d² leaves with it and is booked in ``E_contact``.
    Default: never.
    """

    point: tuple[float, float, float] = (1.0, 0.0, 0.0)
    normal: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    stiffness: float = 1.0e4
    damping: float = 1.0e5
    friction: float = 0.3
    friction_eps: float = 1.0e-2
    sensor: ForceSensor = field(default_factory=ForceSensor)
    until: float = math.inf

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
        nonneg("wall.damping", self.damping, "N s/m^2, Hunt-Crossley")
        nonneg("wall.friction", self.friction, "Coulomb coefficient")
        if not float(self.friction_eps) > 0:
            raise ValueError(f"wall.friction_eps must be > 0 m/s; got {self.friction_eps}")
        if not float(self.until) > 0:  # NaN fails too
            raise ValueError(f"wall.until must be a time > 0 s (or inf: never); got {self.until}")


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
        nonneg("wind.gust_std", self.gust_std, "m/s")
        if not float(self.correlation_time) > 0:
            raise ValueError(f"wind.correlation_time must be > 0 s; got {self.correlation_time}")
        nonneg("wind.drag_linear", self.drag_linear, "N s/m")
        nonneg("wind.drag_quadratic", self.drag_quadratic, "N s^2/m^2")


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
            e[E.wall] = 1.0
            e[ENV.slice("point")] = w.point
            e[ENV.slice("normal")] = w.normal
            e[E.k] = w.stiffness
            e[E.c] = w.damping
            e[E.mu] = w.friction
            e[E.eps] = w.friction_eps
            e[E.until] = w.until
        if self.wind is not None:
            e[E.drag_linear] = self.wind.drag_linear
            e[E.drag_quadratic] = self.wind.drag_quadratic
        return e


@inline_core
def contact_force(env, H, T, r_E, wind, F_B, out):
    """Unilateral compliant wall at the tip, plus wind drag; body wrench in F_B.

    Wall: penetration ``d = n·(p_w − p_E)``; normal force
    ``F_n = max(0, k d + c d ḋ)`` for d > 0 (a Hunt–Crossley spring-damper that
    never pulls and is continuous at first touch); smooth Coulomb friction
    ``F_t = −μ F_n v_t/√(|v_t|² + ε²)``.
    Wind: drag ``−(c₁ + c₂|v_rel|) v_rel`` at the CoM, v_rel = R v − w
    (``wind`` = w, m/s in Ψ_I).

    ``out`` (:data:`CONTACT`) receives the normal force, the power into the
    wall, the contact's dissipation rate, the wind's power into the vehicle
    and F, the contact force on the vehicle in Ψ_I (N), what the wall's force
    sensor reacts to.
    """
    for i in range(6):
        F_B[i] = 0.0
    Fn = 0.0
    p_in = 0.0
    diss = 0.0
    cx = 0.0
    cy = 0.0
    cz = 0.0
    if env[E.wall] > 0.5:
        rx, ry, rz = r_E[0], r_E[1], r_E[2]
        # tip velocity in Ψ_I: R (v + ω × r_E)
        vb0 = T[3] + T[1] * rz - T[2] * ry
        vb1 = T[4] + T[2] * rx - T[0] * rz
        vb2 = T[5] + T[0] * ry - T[1] * rx
        vI0 = H[0, 0] * vb0 + H[0, 1] * vb1 + H[0, 2] * vb2
        vI1 = H[1, 0] * vb0 + H[1, 1] * vb1 + H[1, 2] * vb2
        vI2 = H[2, 0] * vb0 + H[2, 1] * vb1 + H[2, 2] * vb2
        # the tip ξ + R r_E, as dynamics._tip_into, written out here: through a
        # stack array LLVM contracts it differently (1 ulp in a few wall-push
        # contact forces), and the built-in logs are kept byte-identical
        p0 = H[0, 3] + H[0, 0] * rx + H[0, 1] * ry + H[0, 2] * rz
        p1 = H[1, 3] + H[1, 0] * rx + H[1, 1] * ry + H[1, 2] * rz
        p2 = H[2, 3] + H[2, 0] * rx + H[2, 1] * ry + H[2, 2] * rz
        n0, n1, n2 = env[E.normal], env[E.normal + 1], env[E.normal + 2]
        d = n0 * (env[E.point] - p0) + n1 * (env[E.point + 1] - p1) + n2 * (env[E.point + 2] - p2)
        if d > 0.0:
            vn = n0 * vI0 + n1 * vI1 + n2 * vI2
            ddot = -vn
            k = env[E.k]
            Fn = d * (k + env[E.c] * ddot)
            if Fn < 0.0:
                Fn = 0.0
            vt0 = vI0 - vn * n0
            vt1 = vI1 - vn * n1
            vt2 = vI2 - vn * n2
            vt2n = vt0 * vt0 + vt1 * vt1 + vt2 * vt2
            eps = env[E.eps]
            mu = env[E.mu] * Fn / math.sqrt(vt2n + eps * eps)
            F0 = Fn * n0 - mu * vt0
            F1 = Fn * n1 - mu * vt1
            F2 = Fn * n2 - mu * vt2
            cx, cy, cz = F0, F1, F2
            p_in = -(F0 * vI0 + F1 * vI1 + F2 * vI2)
            diss = p_in - k * d * ddot
            fb0 = H[0, 0] * F0 + H[1, 0] * F1 + H[2, 0] * F2
            fb1 = H[0, 1] * F0 + H[1, 1] * F1 + H[2, 1] * F2
            fb2 = H[0, 2] * F0 + H[1, 2] * F1 + H[2, 2] * F2
            F_B[0] = ry * fb2 - rz * fb1
            F_B[1] = rz * fb0 - rx * fb2
            F_B[2] = rx * fb1 - ry * fb0
            F_B[3] = fb0
            F_B[4] = fb1
            F_B[5] = fb2
    p_wind = 0.0
    c1 = env[E.drag_linear]
    c2 = env[E.drag_quadratic]
    if c1 > 0.0 or c2 > 0.0:
        v0 = H[0, 0] * T[3] + H[0, 1] * T[4] + H[0, 2] * T[5]
        v1 = H[1, 0] * T[3] + H[1, 1] * T[4] + H[1, 2] * T[5]
        v2 = H[2, 0] * T[3] + H[2, 1] * T[4] + H[2, 2] * T[5]
        r0 = v0 - wind[0]
        r1 = v1 - wind[1]
        r2 = v2 - wind[2]
        s = -(c1 + c2 * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2))
        F0 = s * r0
        F1 = s * r1
        F2 = s * r2
        p_wind = F0 * v0 + F1 * v1 + F2 * v2
        F_B[3] += H[0, 0] * F0 + H[1, 0] * F1 + H[2, 0] * F2
        F_B[4] += H[0, 1] * F0 + H[1, 1] * F1 + H[2, 1] * F2
        F_B[5] += H[0, 2] * F0 + H[1, 2] * F1 + H[2, 2] * F2
    out[CI.F_n] = Fn
    out[CI.P_wall] = p_in
    out[CI.P_diss] = diss
    out[CI.P_wind] = p_wind
    out[CI.F] = cx
    out[CI.F + 1] = cy
    out[CI.F + 2] = cz


@core
def _wall_withdrawn(env, t):
    """The wall of ``env`` exists but is withdrawn at time t (``Wall.until``)."""
    return env[E.wall] > 0.5 and t >= env[E.until]


@core
def _gap(env, H, r_E):
    """Penetration d = n·(p_w − p_E) of the tip into the wall (> 0 in contact)."""
    p = local(3)
    _tip_into(H, r_E, p)
    d = 0.0
    for a in range(3):
        d += env[E.normal + a] * (env[E.point + a] - p[a])
    return d


class GustState:
    """Seeded gusts for N vehicles: ``u_{k+1} = a u_k + σ √(1 − a²) n_k`` once per tick.

    The update runs in the compiled loop (:func:`_gust_advance`); this holds
    the initial gusts (drawn from the stationary N(0, σ²)), the filter's
    coefficients and the vehicles' generators ``rngs`` (one each), which draw
    3 numbers per vehicle and tick.
    """

    def __init__(self, wind: Wind | None, n: int, dt: float, rngs):
        self.wind = wind
        self.rngs = rngs  # a sequence, read only for the noises that are on
        self.u = np.zeros((n, 3))
        self.mean = np.zeros(3) if wind is None else np.asarray(wind.mean, dtype=np.float64)
        self.active = wind is not None and wind.gust_std > 0
        self.a = 1.0
        self.b = 0.0
        if self.active:
            self.u = self.stationary(self.rngs)
            self.a = float(np.exp(-dt / wind.correlation_time))
            self.b = wind.gust_std * float(np.sqrt(1.0 - self.a**2))

    def stationary(self, rngs) -> np.ndarray:
        """(len(rngs), 3) gusts drawn from the stationary N(0, σ²), one per generator."""
        return self.wind.gust_std * np.stack([g.standard_normal(3) for g in rngs])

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
    each vehicle's generator (``rngs``, one each) draws, per tick, torque noise
    then force noise, 3 numbers each, for the noises that are on.
    """

    def __init__(self, wall: Wall | None, n: int, dt: float, rngs):
        self.wall = wall
        self.sensor = wall.sensor if wall is not None else ForceSensor(0.0, torque_noise_std=0.0)
        self.rngs = rngs  # a sequence, read only for the noises that are on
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
    a = local(3)
    for i in range(3):
        z[3 + i] = -F[i]
        a[i] = p_tip[i] - env[E.point + i]
    _cross_into(a, z[3:6], z[0:3])
    for i in range(6):
        z[i] += bias[i]
    for part in range(2):
        j = int(slots[part])
        if j >= 0:
            for i in range(3):
                z[3 * part + i] += sig[part] * nz[j, i]
    for i in range(6):
        y[i] = z[i] if first else y[i] + alpha * (z[i] - y[i])
    return -(y[3] * env[E.normal] + y[4] * env[E.normal + 1] + y[5] * env[E.normal + 2])


@core
def _sensed_body_wrench(env, y, H, out):
    """The wrench (τ, f) the environment applies to the vehicle, in Ψ_B at the
    centre of mass, from the wall sensor's reading ``y`` (the tip's wrench on
    the wall at the wall's point, Ψ_I axes) and the pose ``H`` the controller
    knows: f = −y_f, τ = −y_τ + (p_w − ξ) × f, both rotated by Rᵀ."""
    f = local(3)
    d = local(3)
    tI = local(3)
    for a in range(3):
        f[a] = -y[3 + a]
        d[a] = env[E.point + a] - H[a, 3]
    _cross_into(d, f, tI)
    for a in range(3):
        tI[a] -= y[a]
    for a in range(3):
        out[a] = H[0, a] * tI[0] + H[1, a] * tI[1] + H[2, a] * tI[2]
        out[3 + a] = H[0, a] * f[0] + H[1, a] * f[1] + H[2, a] * f[2]
