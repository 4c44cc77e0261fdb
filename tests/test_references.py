"""Independent references for the physical models (issue [4b/6] item 1).

An energy balance cannot see a wrong model: an error in friction, drag, motor
lag, noise or clipping enters both the state and the account.  Each test here
compares phuav with a value that does not come from its own code path: numbers
written from the geometry, a closed-form solution (first-order step response,
terminal velocity, a sliding block at constant speed), a formula from the
documentation (Hunt–Crossley, Coulomb), the sample statistics of the noise it
was asked for.  The vehicle is driven by a commanded wrench
(``CommandedWrench``) through a ``Session``, so that no controller stands
between the test and the model.

Tolerances: each says where it comes from; RKMK4 with 1 ms steps is accurate
to ~1e-10 on these smooth problems, sample statistics to a few standard errors.
"""

import warnings

import numpy as np
import pytest

import phuav
from phuav.app.schema import build, load_scenario
from phuav.control.commanded import CommandedWrench
from phuav.lie import se3
from phuav.model.environment import CI, Environment, ForceSensor, Wall, Wind
from phuav.model.sensing import Sensing
from phuav.sim import loop as L
from phuav.sim.simulator import Simulator

G = 9.81


@pytest.fixture(scope="module")
def betax():
    return phuav.Hexarotor.betax()


def _session(veh, W, *, H0=None, T0=None, **kw):
    sim = Simulator(veh, CommandedWrench(W), gravity=G, **kw)
    return sim.start(H0=H0, T0=T0)


def _hover(veh):
    return np.r_[0.0, 0.0, 0.0, 0.0, 0.0, veh.mass * G]


# ------------------------------------------------------------------ allocation (12)
def test_the_betax_allocation_matrix_written_from_the_geometry(betax):
    """Columns 1 and 2 worked out by hand (L = 0.34 m, α* = 47°, γ = 0.0135 m,
    σ_k = (−1)^k, MODEL.md §2), to the 6 digits written; the other four from
    the same rule, written with explicit trigonometry."""
    M = betax.allocation_matrix
    # rotor 1: ψ = 0, α = +47°: u = (0, −sin 47°, cos 47°), ξ = (0.34, 0, 0), σ = −1
    col1 = [0.0, -0.222006, -0.257867, 0.0, -0.731354, 0.681998]
    # rotor 2: ψ = 60°, α = −47°: u = (−0.633371, 0.365677, 0.681998), σ = +1
    col2 = [0.192263, -0.111003, 0.257867, -0.633371, 0.365677, 0.681998]
    np.testing.assert_allclose(M[:, 0], col1, atol=1e-6)
    np.testing.assert_allclose(M[:, 1], col2, atol=1e-6)
    a, L, gam = np.radians(47.0), 0.34, 0.0135
    for k in range(1, 7):
        psi, al, sig = (k - 1) * np.pi / 3, (-1) ** (k + 1) * a, (-1) ** k
        u = np.array([np.sin(psi) * np.sin(al), -np.cos(psi) * np.sin(al), np.cos(al)])
        xi = L * np.array([np.cos(psi), np.sin(psi), 0.0])
        np.testing.assert_allclose(M[:, k - 1], np.r_[np.cross(xi, u) + gam * sig * u, u],
                                   atol=1e-12, err_msg=f"rotor {k}")  # fmt: skip


def test_the_clip_binds_at_both_limits_and_is_exactly_clip(betax):
    """λ_cmd = clip(M⁻¹ W, λ_min, λ_max) at every tick (numpy's solve and clip),
    with a wrench that drives some rotors past the top and others below idle."""
    M = betax.allocation_matrix
    lo, hi = betax.thrust_min, betax.thrust_max
    s = _session(betax, np.zeros(6))
    seen_lo = seen_hi = False
    rng = np.random.default_rng(0)
    for _ in range(40):
        W = _hover(betax) + rng.normal(0, 1, 6) * np.r_[4, 4, 4, 15, 15, 40]
        s.set_params(W)
        s.step()
        Yr = s.batch.Yr[0]
        lam_u, lam_cmd = Yr[L.YR.lam_u], Yr[L.YR.lam_cmd]
        np.testing.assert_allclose(lam_u, np.linalg.solve(M, W), rtol=1e-10, atol=1e-9)
        np.testing.assert_array_equal(lam_cmd, np.clip(lam_u, lo, hi))
        seen_lo |= bool(np.any(lam_u < lo))
        seen_hi |= bool(np.any(lam_u > hi))
    assert seen_lo and seen_hi  # both limits were made to bind


def test_the_pwm_map(betax):
    """PWM % = 100 (ω − ω_idle)/(ω_max − ω_idle) of the commanded speed √(λ/k_f),
    and µs = 1100 + 8 × % (PX4's 1100–1900 µs)."""
    pwm = betax.pwm
    w_idle, w_max = betax.omega_idle, betax.omega_max
    np.testing.assert_allclose(pwm.percent(w_idle, w_idle, w_max), 0.0, atol=1e-12)
    np.testing.assert_allclose(pwm.percent(w_max, w_idle, w_max), 100.0, atol=1e-12)
    np.testing.assert_allclose(pwm.microseconds([0.0, 50.0, 100.0]), [1100.0, 1500.0, 1900.0])
    # through a run: the logged PWM of a hover from the logged commanded thrust
    sim = Simulator(betax, CommandedWrench(_hover(betax)), gravity=G)
    res = sim.run(0.1)
    lam = res.series["lam_cmd"][-1, 0]
    w = np.sqrt(lam / betax.rotors[0].k_f)
    np.testing.assert_allclose(res.series["pwm"][-1, 0], 100 * (w - w_idle) / (w_max - w_idle),
                               rtol=1e-12)  # fmt: skip


def test_motor_lag_is_the_first_order_step_response(betax):
    """ω(t) = ω₁ + (ω₀ − ω₁) e^{−t/τ_m} after a step of the command at a tick
    (τ_m = 0.0182 s; RKMK4 at h = 1 ms: relative error ~ (h/τ)⁵/120 per step)."""
    tau = betax.rotors[0].tau_m
    assert tau == pytest.approx(0.0182)
    s = _session(betax, _hover(betax))
    s.step(5)
    w0 = s.rotor_speeds[0].copy()
    W1 = _hover(betax) + np.r_[0, 0, 0, 0, 0, 6.0]
    s.set_params(W1)
    w1 = np.sqrt(np.linalg.solve(betax.allocation_matrix, W1) / betax.rotors[0].k_f)
    for k in range(1, 11):  # 10 ticks = 100 ms ≈ 5.5 τ
        s.step()
        t = k * 0.01
        np.testing.assert_allclose(s.rotor_speeds[0], w1 + (w0 - w1) * np.exp(-t / tau),
                                   rtol=1e-8, err_msg=f"tick {k}")  # fmt: skip


def test_drag_gives_the_analytic_terminal_velocity(betax):
    """A level vehicle pushed by F = 2 N along x in still air reaches
    F = c₁ v + c₂ v², v = (−c₁ + √(c₁² + 4 c₂ F)) / (2 c₂) = 3.333… m/s
    (c₁ = 0.4 N s/m, c₂ = 0.06 N s²/m²); its time constant is m/(c₁ + 2 c₂ v) ≈ 2.2 s,
    so after 40 s it is there to ~1e-8."""
    c1, c2, F = 0.4, 0.06, 2.0
    env = Environment(wind=Wind(mean=(0, 0, 0), drag_linear=c1, drag_quadratic=c2))
    s = _session(betax, _hover(betax) + np.r_[0, 0, 0, F, 0, 0], environment=env)
    s.step(4000)
    v = (-c1 + np.sqrt(c1**2 + 4 * c2 * F)) / (2 * c2)
    np.testing.assert_allclose(s.twist[0, 3:], [v, 0, 0], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(s.H[0, :3, :3], np.eye(3), atol=1e-9)  # no torque: level


def test_coulomb_friction_on_a_tip_sliding_at_constant_speed(betax):
    """The tip presses the wall with F_n = 5 N and slides along it at 0.2 m/s;
    the commanded wrench cancels exactly μ F_n v/√(v² + ε²) (and its moment
    about the CoM), so the tip must keep its speed: a friction that were off by
    any fraction would accelerate or brake it (halved: 0.43 m/s² here)."""
    mu, eps, k = 0.3, 1e-2, 1.0e4
    wall = Wall(point=(1.0, 0, 0), normal=(-1.0, 0, 0), stiffness=k, damping=1e5, friction=mu,
                friction_eps=eps, sensor=ForceSensor(0.0, torque_noise_std=0.0))  # fmt: skip
    F_n, v = 5.0, 0.2
    r = betax.H_B_E[:3, 3]
    assert np.allclose(r, [0.5, 0, 0])
    H0 = se3.make_pose(xi=[1.0 - r[0] + F_n / k, 0.0, 1.0])  # tip F_n/k into the wall
    f_t = mu * F_n * v / np.sqrt(v**2 + eps**2)
    W = np.r_[0, 0, r[0] * f_t, F_n, f_t, betax.mass * G]  # the friction's moment too
    s = _session(betax, W, H0=H0, T0=np.r_[0, 0, 0, 0, v, 0], environment=Environment(wall=wall))
    np.testing.assert_allclose(s.contact_force[0], F_n, rtol=1e-12)  # k d at the start
    # the wall's force on the vehicle, Ψ_I: the normal push back (−x) and the friction (−y)
    np.testing.assert_allclose(s.batch.contact[0, CI.F : CI.F + 3], [-F_n, -f_t, 0], rtol=1e-9)
    s.step(100)  # 1 s of sliding
    np.testing.assert_allclose(s.twist[0, 3:], [0, v, 0], atol=1e-6)
    np.testing.assert_allclose(s.H[0, 1, 3], v * 1.0, rtol=1e-6)
    np.testing.assert_allclose(s.contact_force[0], F_n, rtol=1e-6)


@pytest.mark.parametrize("d, ddot", [(1e-3, 0.0), (2e-3, 0.05), (2e-3, -0.01), (1e-3, -0.5)])
def test_the_wall_force_is_hunt_crossley(betax, d, ddot):
    """F_n = max(0, k d + c d ḋ) at penetration d and rate ḋ (docs/model.md §5),
    read at the initial state, where the loop computes the contact first."""
    k, c = 1.0e4, 1.0e5
    wall = Wall(point=(1.0, 0, 0), normal=(-1.0, 0, 0), stiffness=k, damping=c, friction=0.0,
                sensor=ForceSensor(0.0, torque_noise_std=0.0))  # fmt: skip
    H0 = se3.make_pose(xi=[0.5 + d, 0.0, 1.0])
    s = _session(betax, _hover(betax), H0=H0, T0=np.r_[0, 0, 0, ddot, 0, 0],
                 environment=Environment(wall=wall))  # fmt: skip
    np.testing.assert_allclose(s.contact_force[0], max(0.0, k * d + c * d * ddot), rtol=1e-12)


def test_the_noise_has_the_levels_it_was_given(betax):
    """A vehicle at rest (the hover wrench, level: it does not move) seen through
    noisy sensing: the estimate's errors have the configured standard deviations
    (3000 ticks x 3 axes: 5 % is ~3.9 standard errors of the sample std)
    and zero mean; so do the F/T sensor's force readings out of contact."""
    sig = dict(position_noise=0.004, attitude_noise=0.01, gyro_noise=0.02, velocity_noise=0.03)
    wall = Wall(point=(50.0, 0, 0), normal=(-1.0, 0, 0), sensor=ForceSensor(0.05))
    H0 = se3.make_pose(xi=[0.0, 0.0, 1.0])
    s = _session(betax, _hover(betax), H0=H0, sensing=Sensing(**sig),
                 environment=Environment(wall=wall))  # fmt: skip
    errs = {k: [] for k in (*sig, "force")}
    for _ in range(3000):
        H, T = s.estimate()
        Ht, Tt = s.H[0], s.twist[0]
        errs["position_noise"].append(H[0, :3, 3] - Ht[:3, 3])
        errs["attitude_noise"].append(se3.so3_log(Ht[:3, :3].T @ H[0, :3, :3]))
        errs["gyro_noise"].append(T[0, :3] - Tt[:3])
        errs["velocity_noise"].append(T[0, 3:] - Tt[3:])
        errs["force"].append(s.sensed_wrench[0, 3:])
        s.step()
    assert np.abs(s.H[0, :3, 3] - H0[:3, 3]).max() < 1e-6  # it did stay at rest (vs mm noise)
    for name, want in [*sig.items(), ("force", 0.05)]:
        e = np.asarray(errs[name])
        np.testing.assert_allclose(e.std(axis=0), want, rtol=0.05, err_msg=name)
        assert np.all(np.abs(e.mean(axis=0)) < 4 * want / np.sqrt(len(e))), name


def test_the_energy_terms_with_a_nondiagonal_K_d_and_a_controller_mass_not_the_vehicles():
    """Ideal actuation: H_cl = ½ Pᵀ I⁻¹ P + V_c + (m − m̂) g z equals the logged
    energy, and the balance H_cl + E_damp = const closes with the full damping
    power Tᵀ K_d T (K_d with off-diagonal terms; m̂ = 1.60 kg for a 1.73 kg
    vehicle).  Independent here: the kinetic energy and the (m − m̂) g z term,
    written in the test; V_c comes from the EB-PBC's own potential (the same
    core the loop calls: tests/test_controller.py checks it by finite
    differences).  The balance residual of an ideal run is integration error,
    ~1e-9 J (README); the bound is 10x that."""
    rng = np.random.default_rng(2)
    A = rng.normal(0, 0.6, (6, 6))
    K_d = np.diag([3.6, 3.5, 2.1, 7.0, 7.0, 7.0]) + 0.5 * (A + A.T) * 0.3
    assert np.all(np.linalg.eigvalsh(K_d) > 0) and np.abs(K_d - np.diag(np.diag(K_d))).max() > 0.2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, H0, T0 = build(load_scenario("free-flight"))
    veh = phuav.Hexarotor.betax()
    ctrl = phuav.EBPBC(K_t=[12, 12, 12], K_o=[0.9, 0.7, 0.5], K_d=K_d, mass=1.60)
    sim = Simulator(veh, ctrl, reference=np.eye(4), ideal=True)
    res = sim.run(8.0, H0=H0, T0=T0)
    H, P, HID = res.series["H"][:, 0], res.series["P"][:, 0], res.series["HID"][:, 0]
    kin = 0.5 * np.einsum("ki,ij,kj->k", P, np.linalg.inv(veh.inertia), P)
    H_cl = kin + ctrl.potential(H, HID) + (veh.mass - 1.60) * G * H[:, 2, 3]
    np.testing.assert_allclose(res.series["H_cl"][:, 0], H_cl, rtol=1e-12, atol=1e-12)
    assert abs(H_cl[0] - H_cl[-1]) > 1.0  # a real descent, not a run at rest
    bal = res.series["balance"][:, 0]
    assert np.abs(bal).max() < 1e-8, np.abs(bal).max()


def test_the_damping_power_is_the_full_quadratic_form():
    """Tᵀ K_d T (51) with a K_d that couples every pair of axes, against numpy's
    einsum, batched: a damping power that kept only K_d's diagonal would differ by
    O(1) W.  Round-off of 36 products of O(10) numbers: ~1e-14 W relative; the
    bound is 1e-12 relative."""
    rng = np.random.default_rng(7)
    A = rng.normal(0, 0.4, (6, 6))
    K_d = np.diag([3.6, 3.5, 2.1, 7.0, 7.0, 7.0]) + 0.5 * (A + A.T)
    assert np.all(np.linalg.eigvalsh(K_d) > 0)
    ctrl = phuav.EBPBC(K_t=[12, 12, 12], K_o=[0.9, 0.7, 0.5], K_d=K_d, mass=1.73)
    T = rng.normal(0, 1.5, (50, 6))
    want = np.einsum("ki,ij,kj->k", T, K_d, T)
    got = ctrl.dissipation(T)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    diag_only = np.einsum("ki,i,ki->k", T, np.diag(K_d), T)
    assert np.abs(diag_only - want).max() > 1.0  # the test can tell the two apart


@pytest.mark.parametrize("start", ["rotated", "level"])
def test_the_settling_time_is_the_documented_definition(start):
    """From the full log: the last time the centre of stiffness was more than
    5 cm or 2° from the set-point (README, RunStats), one tick later; the
    summary's number must be that.  Two starts, so that each tolerance is the
    one that binds once: the free-flight start (its 90° of yaw settle last) and
    a level start 1 m away (the position settles last)."""
    fields = {"duration": 25.0}
    if start == "level":
        fields["initial.rpy_deg"] = [0.0, 0.0, 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim, H0, T0 = build(load_scenario("free-flight", fields))
    res = sim.run(25.0, H0=H0, T0=T0)  # it settles at ~17 s
    H, HID, t = res.series["H"][:, 0], res.series["HID"][:, 0], res.t
    e_p = np.linalg.norm(H[:, :3, 3] - HID[:, :3, 3], axis=1)
    R_e = np.swapaxes(HID[:, :3, :3], -1, -2) @ H[:, :3, :3]
    e_R = np.degrees(np.arccos(np.clip((np.trace(R_e, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    last_p = t[np.flatnonzero(e_p > 0.05)[-1]]
    last_R = t[np.flatnonzero(e_R > 2.0)[-1]] if np.any(e_R > 2.0) else -1.0
    assert (last_R > last_p) if start == "rotated" else (last_p > last_R + 1.0)
    expect = max(last_p, last_R) + 0.01
    np.testing.assert_allclose(res.summary()["settling_time_s"], expect, atol=1e-9)


def test_the_gusts_have_the_configured_level_and_correlation(betax):
    """u_{k+1} = a u_k + σ √(1 − a²) n_k: stationary with std σ and lag-one
    correlation a = exp(−Δt/τ_c), here over 1000 vehicles' independent streams
    (3000 samples a tick: the sample std within 8 % is > 5 standard errors)."""
    sigma, tau_c = 0.4, 0.5
    env = Environment(wind=Wind(mean=(0, 0, 0), gust_std=sigma, correlation_time=tau_c,
                                drag_linear=0.0, drag_quadratic=0.0))  # fmt: skip
    sim = Simulator(betax, CommandedWrench(_hover(betax)), gravity=G, environment=env, n=1000)
    s = sim.start()
    gust = L.STATE.slice("gust")
    u0 = s.batch.S[:, gust].copy()
    s.step(50)
    u1 = s.batch.S[:, gust].copy()
    s.step()
    u2 = s.batch.S[:, gust].copy()
    for u in (u0, u1, u2):
        np.testing.assert_allclose(u.std(), sigma, rtol=0.08)
    # the correlation over 50 ticks (0.5 s = τ_c): a⁵⁰ = e⁻¹ = 0.368 (frozen gusts
    # would give 1, a filter stepped at the 1 ms physics step e⁻¹⁰); its sampling
    # error over 3000 pairs is ~0.016, the bound is 3 of those
    a = np.exp(-0.01 / tau_c)
    corr50 = np.mean(u0 * u1) / np.mean(u0 * u0)
    assert abs(corr50 - a**50) < 0.05, (corr50, a**50)
    # and over one tick, a = 0.980: 1 − corr within 40 % of 1 − a (sampling ~18 %)
    corr1 = np.mean(u1 * u2) / np.mean(u1 * u1)
    assert abs((1 - corr1) / (1 - a) - 1) < 0.4, (corr1, a)
    s.close()
