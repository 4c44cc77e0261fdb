"""The port-Hamiltonian rigid body (14)–(16) and its RKMK4 integrator.

Tolerances, each next to its assertion with the value observed: double round-off of
a short computation on O(1–10) numbers (a few ulp, bounds 5–10× observed); the
round-off random walk of a long integration (≈ √N eps after N steps, bounds ≈ 10×
observed, as the rounding differs between CPUs); RKMK4's convergence order (the
log-log slope of the error, within 10× its observed distance from 4).
"""

import numpy as np
import pytest

from phuav.lie import se3
from phuav.model.dynamics import hamiltonian, kinetic_energy, momentum_rhs, twist_from_momentum
from phuav.model.sensing import Timing
from phuav.model.vehicle import Hexarotor, Multirotor, Rotor
from phuav.sim.simulator import Simulator


class ZeroWrench:
    """Controller protocol: always asks for no wrench."""

    def wrench(self, H_IB, T_B, H_ID):
        return np.zeros((np.shape(H_IB)[0], 6))


def free_body(J=(0.05, 0.08, 0.11), mass=1.5):
    """An asymmetric body whose rotors can switch fully off (thrust_min = 0)."""
    hexa = Hexarotor.betax(thrust_min=0.0)
    return hexa.with_params(J=np.diag(J), mass=mass)


def run_free(T0, *, dt, duration, control_rate=None, g=0.0, H0=None):
    veh = free_body()
    rate = control_rate if control_rate is not None else 1.0 / (dt * max(1, round(0.1 / dt)))
    sim = Simulator(veh, ZeroWrench(), timing=Timing(physics_dt=dt, control_rate=rate), gravity=g)
    return sim.run(duration, H0=np.eye(4) if H0 is None else H0, T0=T0), veh


T_SPIN = np.array([1.5, -2.0, 3.0, 0.3, -0.2, 0.1])


def test_momentum_rhs_matches_euler_equations():
    # Ṗ_ω = P_ω × ω + P_v × v + τ reduces to Euler's J ω̇ = Jω × ω + τ when v ∥ P_v.
    rng = np.random.default_rng(0)
    veh = free_body()
    T = rng.normal(size=6)
    P = veh.inertia @ T
    W = rng.normal(size=6)
    H = se3.exp(rng.normal(size=6))
    dP = momentum_rhs(veh.inertia, H, P, W, g=9.81)
    w, v = T[:3], T[3:]
    J = veh.J
    m = veh.mass
    # Round-off of a few products of O(1) numbers (and m g ≈ 15 N, ulp 1.8e-15):
    # observed bit-equal, 1.8e-15 and 5.6e-17 (T = J⁻¹ P_ω, P_v / m of O(1) entries).
    Euler = np.cross(J @ w, w) + np.cross(m * v, v) + W[:3]
    np.testing.assert_allclose(dP[:3], Euler, rtol=0, atol=5e-15)
    g_body = H[:3, :3].T @ np.array([0.0, 0.0, 9.81])
    np.testing.assert_allclose(dP[3:], np.cross(m * v, w) + W[3:] - m * g_body, rtol=0, atol=1e-14)
    np.testing.assert_allclose(twist_from_momentum(veh.inertia, P), T, rtol=0, atol=5e-16)


def test_power_balance_of_the_port():
    # dH/dt = Tᵀ W (14)-(16): the gyroscopic term (P)× is skew and gravity is potential.
    rng = np.random.default_rng(1)
    veh = free_body()
    for _ in range(20):
        T = rng.normal(size=6)
        P = veh.inertia @ T
        W = rng.normal(size=6)
        H = se3.exp(rng.normal(size=6))
        dP = momentum_rhs(veh.inertia, H, P, W, g=9.81)
        # d/dt of ½ Pᵀ I⁻¹ P = Tᵀ Ṗ, and d/dt m g z = m g (R v)_z
        dH = T @ dP + veh.mass * 9.81 * (H[:3, :3] @ T[3:])[2]
        # two 6-term dot products of O(1–15) numbers: observed 1.3e-15 of 1 + |Wᵀ T|
        assert abs(dH - W @ T) < 1e-14 * (1 + abs(W @ T))


def test_hamiltonian_is_kinetic_plus_gravity():
    veh = free_body()
    H = se3.make_pose(xi=[0.0, 0.0, 2.0])
    P = veh.inertia @ T_SPIN
    e = hamiltonian(veh.inertia, H, P, g=9.81)
    # a quadratic form of six terms and m g z: a few ulp (observed bit-equal for H,
    # 1.4e-16 relative for the kinetic energy), bounds ≈ 5–10 eps relative (abs=0:
    # approx's default absolute 1e-12 would otherwise be the looser bound)
    assert e == pytest.approx(
        0.5 * T_SPIN @ veh.inertia @ T_SPIN + veh.mass * 9.81 * 2.0, rel=2e-15, abs=0
    )
    assert kinetic_energy(veh.inertia, P) == pytest.approx(0.5 * T_SPIN @ P, rel=1e-15, abs=0)


def _state_error(ra, rb):
    Ha, Hb = ra.series["H"][-1, 0], rb.series["H"][-1, 0]
    Pa, Pb = ra.series["P"][-1, 0], rb.series["P"][-1, 0]
    return np.linalg.norm(se3.log(se3.inv(Hb) @ Ha)) + np.linalg.norm(Pa - Pb)


def test_rkmk4_is_fourth_order():
    # Torque-free tumbling of an asymmetric body for 1 s: the error against a
    # fine reference must fall as h⁴.  The issue asked for a log-log slope of 4 ± 0.3;
    # observed 3.9992 (errors 9.0e-7, 5.7e-8, 3.5e-9; the reference is good to 5e-14),
    # so the window is 4 ± 0.008, 10× the observed distance from 4 (the O(h⁵) terms).
    ref, _ = run_free(T_SPIN, dt=2.5e-4, duration=1.0, control_rate=10.0)
    hs = [0.02, 0.01, 0.005]
    errs = [
        _state_error(run_free(T_SPIN, dt=h, duration=1.0, control_rate=10.0)[0], ref) for h in hs
    ]
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(slope - 4.0) <= 0.008, (slope, errs)


def test_torque_free_energy_and_angular_momentum_conserved():
    # 10 s at h = 1 ms, tumbling at 2 rad/s (115 °/s, an aggressive manoeuvre for a
    # hexarotor) about all three axes of an asymmetric body.  RK4 conserves neither
    # quantity exactly: its truncation error per step is ~(|ω| h)⁵ ≈ 3e-14, about
    # 3e-11 after 1e4 steps, inside the 1e-10 (a spec; the drift grows as
    # |ω|⁵: at 3.9 rad/s the momentum drift reaches 1.7e-10).  Observed: angular
    # momentum 1.1e-11 (bound: the 1e-10, 9×); kinetic energy 2.6e-14, the
    # round-off random walk √(1e4) eps ≈ 2e-14 (the truncation does not show in it),
    # bound 2e-13; orthogonality 1.9e-14, bound 1e-13.
    T0 = np.array([0.8, -1.0, 1.5, 0.3, -0.2, 0.1])
    res, veh = run_free(T0, dt=1e-3, duration=10.0, control_rate=10.0)
    e = res.series["E_kin"][:, 0]
    assert np.max(np.abs(e - e[0])) / e[0] < 2e-13
    # inertial angular momentum about the origin: R P_ω + ξ × R P_v
    H = res.series["H"][:, 0]
    P = res.series["P"][:, 0]
    R = H[:, :3, :3]
    p_lin = np.einsum("kij,kj->ki", R, P[:, 3:])
    L = np.einsum("kij,kj->ki", R, P[:, :3]) + np.cross(H[:, :3, 3], p_lin)
    assert np.max(np.linalg.norm(L - L[0], axis=1)) / np.linalg.norm(L[0]) < 1e-10
    assert np.max(se3.rotation_error(R)) < 1e-13


def test_free_fall_is_exact():
    # With gravity and no thrust the CoM falls as ξ_z = −½ g t² (RK4 is exact for
    # polynomials of degree ≤ 4), whatever the body does: what is left is round-off
    # over 1000 steps of |ξ| ≲ 5 m, observed 7.6e-12 m (bound 5e-11 m), and in the
    # physical energy balance 5.1e-11 J (bound 5e-10 J).
    res, _ = run_free(T_SPIN, dt=1e-3, duration=1.0, control_rate=10.0, g=9.81)
    t = res.t
    H = res.series["H"][:, 0]
    vz0 = (H[0, :3, :3] @ T_SPIN[3:])[2]
    np.testing.assert_allclose(H[:, 2, 3], vz0 * t - 0.5 * 9.81 * t**2, rtol=0, atol=5e-11)
    bal = res.series["balance_phys"][:, 0]
    assert np.max(np.abs(bal)) < 5e-10


def _orthogonality_after(steps):
    dt = 1e-3
    res, _ = run_free(T_SPIN * 3.0, dt=dt, duration=steps * dt, control_rate=1.0)
    return float(se3.rotation_error(res.series["H"][-1, 0, :3, :3]))


def test_pose_stays_on_se3_short():
    # The pose is always H₀ exp(u): ‖RᵀR − I‖ grows only by round-off, a random walk of
    # ~eps per step: √(2e4) eps ≈ 3e-14 after 20 000 steps; observed 2.2e-14.
    assert _orthogonality_after(20_000) < 2e-13


@pytest.mark.slow
def test_pose_stays_on_se3_million_steps():
    # √(1e6) eps ≈ 2.2e-13 after 1e6 steps; observed 2.6e-13, bound 3.9× that.
    assert _orthogonality_after(1_000_000) < 1e-12


def test_not_fully_actuated_is_refused():
    rotors = [
        Rotor(position=(np.cos(a), np.sin(a), 0.0), axis=(0, 0, 1), spin=(-1) ** k)
        for k, a in enumerate(np.linspace(0, 2 * np.pi, 6, endpoint=False))
    ]
    with pytest.raises(ValueError, match="not fully actuated: rank"):
        Multirotor(tuple(rotors), 1.0, np.eye(3))


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(mass=-1.0), "mass"),
        (dict(mass=float("nan")), "NaN"),
        (dict(J=np.diag([0.1, -0.1, 0.1])), "positive definite"),
        (dict(J=np.ones((2, 2))), "3x3"),
    ],
)
def test_bad_vehicle_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        free_body().with_params(**kw)


def test_bad_initial_state_is_refused():
    veh = free_body()
    sim = Simulator(veh, ZeroWrench())
    H = np.eye(4)
    H[0, 0] = 1.1
    with pytest.raises(ValueError, match="SO\\(3\\)"):
        sim.run(0.1, H0=H)
    with pytest.raises(ValueError, match="T0"):
        sim.run(0.1, T0=[0.0, np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="duration"):
        sim.run(-1.0)


def test_rotor_thrust_limits_are_validated():
    with pytest.raises(ValueError, match="thrust_min"):
        Hexarotor.betax(thrust_min=-0.1)
    with pytest.raises(ValueError, match="thrust_min"):
        Hexarotor.betax(thrust_min=20.0)
