"""The paper's closed-loop claims, demonstrated by running the simulator.

Section VI: passivity (51), (54); almost-global asymptotic stability of
(I, 0) with the three other equilibria (50) unstable; the tip impedance (55);
and the energy bookkeeping that makes these checkable with saturation,
sensing and contact (Remark 3).

Tolerances, by class: energy balances close to RKMK4/RK4 truncation error at
h = 1 ms (deterministic, so bounds sit ~2-10x above the observed residual);
stability and convergence checks are bounded a few times above the observed,
deterministic decay (at 1e-15 m the round-off floor); copies of the same
number (summary vs full log, sensor vs contact force) agree to double
round-off; "it really happened" guards (saturation, contact, wind work) sit
well below the observed value and only check the scenario exercises the term.
"""

import warnings

import numpy as np
import pytest
import scipy.linalg

from phuav.control.analysis import equilibria, tip_impedance
from phuav.control.ebpbc import EBPBC
from phuav.lie import se3
from phuav.model.environment import Environment, ForceSensor, Wall, Wind
from phuav.model.sensing import Sensing, Timing
from phuav.model.vehicle import Hexarotor
from phuav.sim import kernel as K
from phuav.sim.simulator import Simulator

PAPER = dict(K_t=[12.0, 12.0, 12.0], K_d=[3.6, 3.5, 2.1, 7.0, 7.0, 7.0])


def controller(veh, K_o=(0.9, 0.7, 0.5), K_t=None, H_B_CS=None, K_d=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return EBPBC(
            K_t=PAPER["K_t"] if K_t is None else K_t,
            K_o=np.diag(K_o) if np.ndim(K_o) == 1 else K_o,
            K_d=PAPER["K_d"] if K_d is None else K_d,
            mass=veh.mass,
            H_B_CS=H_B_CS,
        )


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


# ---------------------------------------------------------------- energy
def test_ideal_energy_balance_closes_and_H_cl_never_rises():
    # (51): with ideal actuation dH_cl/dt = −Tᵀ K_d T.  The dissipation is
    # integrated by the same RKMK4 stages as the state, so the balance closes to
    # the integrator's truncation error at h = 1 ms: observed 4.5e-9 J (both
    # balances), 2.2x under 1e-8 J; deterministic (no noise), so the margin holds.
    veh = Hexarotor.betax()
    ctrl = controller(veh, K_o=(0.8, 0.8, 0.5))
    H0 = se3.make_pose(se3.rpy_to_R(*np.radians([20, 20, 90])), [0.6, -0.6, -0.5])
    res = Simulator(veh, ctrl, ideal=True).run(30.0, H0=H0, T0=[0.5, -0.3, 0.2, 0.4, 0.1, -0.2])
    s = res.series
    assert res.ok
    assert np.max(np.abs(s["balance"][:, 0])) < 1e-8
    H_cl = s["H_cl"][:, 0]
    # never rises: 1e-9 J per 10 ms tick allows integration error late in the run
    # (where the decrease is slowest); observed max ΔH_cl = −3.2e-9 J, it always falls
    assert np.max(np.diff(H_cl)) < 1e-9
    # exponential decay, deterministic: observed H_cl(30 s) = 1.0e-7 H_cl(0)
    assert H_cl[-1] < 1e-6 * H_cl[0]
    # the physical energy balance, independent of the controller, closes too
    assert np.max(np.abs(s["balance_phys"][:, 0])) < 1e-8


def test_realistic_energy_balance_closes_with_saturation_noise_and_latency():
    # With a 100 Hz zero-order hold, motor lag, clipping, mocap noise and latency the
    # passivity argument's ΔW term is non-zero (Remark 3); it is integrated too, so
    # the balance still closes to integration error.  The paper's 10 ms of latency:
    # with 20 ms these gains lose the vehicle (257 m away after 15 s).
    veh = Hexarotor.betax()
    ctrl = controller(veh)
    sens = Sensing(position_noise=1e-3, attitude_noise=3e-3, gyro_noise=1e-2, latency=0.01)
    H0 = se3.make_pose(se3.rpy_to_R(*np.radians([35, 0, 60])), [1.0, 0.0, 0.0])
    res = Simulator(veh, ctrl, sensing=sens, seed=3).run(15.0, H0=H0)
    half = Simulator(veh, ctrl, sensing=sens, seed=3, timing=Timing(physics_dt=5e-4)).run(
        15.0, H0=H0
    )
    s = res.series
    assert res.ok
    # it recovers from the 35° start: observed 1.7 mm left, the 1 mm noise's level
    assert res.summary()["final_position_error_m"] < 1e-2
    assert np.any(s["sat_lo"][:, 0])  # the rotors did saturate
    # guards, not accuracies (observed 70 J and 67 J)
    assert abs(s["acc"][-1, 0, K.A.E_mismatch]) > 1e-3  # and ΔW did work
    # the clipping's own share ∫ Tᵀ ΔW_c is reported apart (Remark 3); it is zero
    # (to round-off of M M⁻¹ W − W) in a run that never saturates
    assert abs(s["acc"][-1, 0, K.A.E_saturation]) > 1e-4
    calm = Simulator(veh, ctrl).run(2.0, H0=se3.make_pose(xi=[0.05, 0.0, 0.0]))
    assert not calm.series["sat_lo"].any()
    # round-off: ε |W| |T| ≈ 2e-16 · 17 N · 0.05 m/s over 2 s ≈ 4e-16 J; observed 4.8e-17 J
    assert abs(calm.series["acc"][-1, 0, K.A.E_saturation]) < 5e-16
    # Each noisy command excites a motor transient (τ_m = 18 ms); RK4's error on
    # it is (h/τ_m)⁴-small but adds up: observed 1.4e-8 J over 15 s at h = 1 ms,
    # 1.6e-10 of max H_cl (the README's realistic runs: 1e-8 J, ~1e-9 relative);
    # the bounds are 10x.  That it is truncation error shows in its h⁴ scaling
    # (observed ratio 16.3).
    e1 = np.max(np.abs(s["balance"][:, 0]))
    e2 = np.max(np.abs(half.series["balance"][:, 0]))
    assert e1 < 1.5e-7
    assert res.summary()["energy_balance_relative"] < 2e-9
    assert 12.0 < e1 / e2 < 22.0  # 2⁴ = 16 for a 4th-order method (3rd order gives 8)
    # saturation is visible: ΔW_c in the log equals achieved − desired wrench
    df = res.to_pandas()
    sat_rows = df[[f"sat_low_{k}" for k in range(1, 7)]].to_numpy().any(axis=1)
    assert np.abs(df.loc[sat_rows, "dW_c_f_z"]).max() > 0


# --------------------------------------------------------- stability (50)
def test_almost_global_stability_from_random_states():
    # From uniformly random attitudes (upside-down included), positions within
    # 1 m and random twists, every run converges to (I, 0) (Section VI-A).
    rng = np.random.default_rng(7)
    n = 24
    veh = Hexarotor.betax()
    ctrl = controller(veh, K_o=(0.8, 0.8, 0.5))
    H0 = se3.make_pose(random_rotations(rng, n), rng.uniform(-1, 1, size=(n, 3)))
    T0 = np.concatenate([rng.normal(scale=1.0, size=(n, 3)), rng.normal(scale=0.5, size=(n, 3))], 1)
    sim = Simulator(veh, ctrl, ideal=True, n=n, timing=Timing(physics_dt=2e-3, control_rate=10.0))
    res = sim.run(60.0, H0=H0, T0=T0)
    assert res.ok
    H = res.series["H"][-1]
    ang = np.degrees(np.linalg.norm(se3.so3_log(H[:, :3, :3]), axis=-1))
    # deterministic convergence: the position is at the round-off floor (observed
    # 1.5e-16 m), the slowest attitude mode still decays (observed 0.013 deg)
    assert np.max(np.linalg.norm(H[:, :3, 3], axis=-1)) < 1.5e-15
    assert np.max(ang) < 0.1
    # h = 2 ms and tumbling starts: 16x the 1 ms truncation error; observed 8.5e-7 J
    assert np.max(np.abs(res.series["balance"])) < 8e-6


def test_the_three_other_equilibria_are_unstable():
    # (50)-(52): at R* = exp(π ẽ_oi) with zero velocity the closed loop stays (it is
    # an equilibrium); a 1e-3 rad nudge grows and the vehicle turns to R* = I.
    # The unstable mode is heavily damped (rate ≈ λ_i / K_d,ω ≈ 0.24 /s), so
    # leaving takes ~35 s.
    veh = Hexarotor.betax()
    ctrl = controller(veh, K_o=(0.9, 0.7, 0.5))
    eqs = [e for e in equilibria(ctrl) if not e.stable]
    assert len(eqs) == 3
    n = len(eqs)
    R_star = np.stack([e.R for e in eqs])
    nudge = se3.so3_exp(np.tile([1e-3, -1e-3, 1e-3], (n, 1)) / np.sqrt(3))
    H0 = np.concatenate([se3.make_pose(R_star), se3.make_pose(R_star @ nudge)])
    sim = Simulator(veh, ctrl, ideal=True, n=2 * n, timing=Timing(control_rate=10.0))
    res = sim.run(100.0, H0=H0)
    # stays: round-off (1e-16 rad) grows as e^{0.24 t} to ~1e-14 rad = 7e-13 deg at
    # t = 20 s; observed 1.0e-12 deg.  The position's round-off is ε g t²/2 ≈ 4e-14 m
    # at most (observed 8e-31 m: the forces cancel exactly on this machine, which
    # another CPU's fused multiply-adds need not repeat; the bound is round-off's).
    k20 = int(np.searchsorted(res.t, 20.0))
    H20 = res.series["H"][k20]
    ang20 = np.degrees(np.linalg.norm(se3.so3_log(H20[:n, :3, :3]), axis=-1))
    np.testing.assert_allclose(ang20, 180.0, rtol=0, atol=1e-11)
    np.testing.assert_allclose(H20[:n, :3, 3], 0.0, atol=1e-13)
    H = res.series["H"][-1]
    ang = np.degrees(np.linalg.norm(se3.so3_log(H[:, :3, :3]), axis=-1))
    # leaves and converges to I: deterministic, observed at most 8.1e-4 deg at t = 100 s
    assert np.all(ang[n:] < 5e-3)


# -------------------------------------------------------- impedance (55)
def test_small_motion_at_the_tip_follows_the_linearised_impedance():
    # Interaction mode (Ψ_CS = Ψ_E): I_E δT̈ + K^E_d δṪ + K_s δT = 0 (55) for a small
    # free motion.  Nonlinear terms are O(amplitude) ≈ 1e-5 relative, so the
    # simulated and linear responses agree to 1e-5 relative (observed 1.7e-6).
    veh = Hexarotor.betax()
    K_t = np.array([[14.0, 3.0, -1.0], [3.0, 10.0, 2.0], [-1.0, 2.0, 12.0]])
    K_o = np.array([[0.9, 0.1, 0.0], [0.1, 0.7, 0.05], [0.0, 0.05, 0.5]])
    ctrl = controller(veh, K_o=K_o, K_t=K_t, H_B_CS=veh.H_B_CS_tip)
    I_E, Kd_E, K_s = tip_impedance(ctrl, veh.inertia, veh.H_B_CS_tip)
    amp = 1e-5
    x0 = amp * np.array([1.0, -0.5, 0.8, 0.6, 1.0, -0.7])
    v0 = amp * np.array([-2.0, 1.0, 0.5, 1.0, -1.0, 2.0])
    H_D = se3.make_pose(xi=[1.0, 0.0, 2.0])
    H_B_CS = veh.H_B_CS_tip
    H0 = H_D @ se3.exp(x0) @ se3.inv(H_B_CS)
    T0 = se3.Ad(H_B_CS) @ v0  # body twist whose tip twist is v0
    res = Simulator(veh, ctrl, reference=H_D, ideal=True, timing=Timing(control_rate=100.0)).run(
        4.0, H0=H0, T0=T0
    )
    H = res.series["H"][:, 0]
    x_sim = se3.log(se3.inv(H_D) @ H @ H_B_CS)
    n = 6
    A = np.block(
        [[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(I_E, K_s), -np.linalg.solve(I_E, Kd_E)]]
    )
    z0 = np.concatenate([x0, v0])
    x_lin = np.stack([(scipy.linalg.expm(A * t) @ z0)[:n] for t in res.t])
    err = np.max(np.linalg.norm(x_sim - x_lin, axis=1)) / np.max(np.linalg.norm(x_lin, axis=1))
    assert err < 1e-5


# -------------------------------------------------------------- contact
def pushing(ideal, *, duration=12.0, depth=0.4, friction=0.3, sensing=None, seed=0):
    veh = Hexarotor.betax()
    ctrl = controller(veh, K_o=(0.8, 0.8, 0.5), H_B_CS=veh.H_B_CS_tip)
    wall = Wall(
        point=(1.0, 0.0, 0.0),
        normal=(-1.0, 0.0, 0.0),
        friction=friction,
        sensor=ForceSensor(noise_std=0.0, torque_noise_std=0.0),
    )
    H_D = se3.make_pose(xi=[1.0 + depth, 0.05, 0.0])  # desired tip beyond the wall
    H0 = se3.make_pose(se3.rot_z(0.1), [0.45, 0.0, 0.0])  # tip 5 cm from the wall
    sim = Simulator(
        veh,
        ctrl,
        reference=H_D,
        environment=Environment(wall=wall),
        ideal=ideal,
        sensing=sensing or Sensing(),
        seed=seed,
    )
    return sim.run(duration, H0=H0)


@pytest.mark.parametrize("ideal", [True, False])
def test_contact_is_passive(ideal):
    # The wall never returns more energy than it received: its total work input is
    # ≥ 0 at every instant and its dissipation never decreases.
    res = pushing(ideal)
    acc = res.series["acc"][:, 0]
    # a guard: the steady push is 4.8 N (the impact peaks at 53-63 N)
    assert res.series["contact"][:, 0, 0].max() > 3.0  # it really pushed
    # ∫ F·v is integrated (RK4, h = 1 ms) and V_wall is not: they agree to the
    # integration error, observed 9.5e-10 J (last assert), so the work may dip
    # below 0 by that much; observed min 0
    assert np.min(acc[:, K.A.E_wall_work]) > -1e-9
    # the dissipated power c d ḋ² + friction ≥ 0 is computed as p_in − k d ḋ, so it
    # may dip below 0 by round-off, ε |p_in| h per step ≪ 1e-15 J; observed min 0
    assert np.min(np.diff(acc[:, K.A.E_contact])) > -1e-15
    np.testing.assert_allclose(
        acc[:, K.A.E_wall_work],
        res.series["V_wall"][:, 0] + acc[:, K.A.E_contact],
        rtol=0,
        atol=5e-9,
    )


def test_contact_stability_inequality_54():
    # (54): dH_cl/dt ≤ Tᵀ W_int with ideal actuation.  Integrated: H_cl(t) − H_cl(0)
    # ≤ −(work done on the wall), with equality up to the damping term.
    res = pushing(True)
    s = res.series
    H_cl = s["H_cl"][:, 0]
    into_wall = s["acc"][:, 0, K.A.E_wall_work]
    lhs = H_cl - H_cl[0]
    # the slack is E_damp, which grows from t = 0, so 1e-9 J of integration error
    # suffices; observed max(lhs + into_wall) = 0 (at t = 0)
    assert np.all(lhs <= -into_wall + 1e-9)
    # RKMK4 at h = 1 ms, the balance's truncation error: observed 3.0e-9 J
    np.testing.assert_allclose(lhs + into_wall, -s["acc"][:, 0, K.A.E_damp], rtol=0, atol=1e-8)
    # the steady contact force is the spring's: K_t (x_d − x_wall) less the wall's give,
    # i.e. K_t in series with k = 1e4 N/m; observed 3.2e-5 off (the transient at 12 s)
    f = s["contact"][-1, 0, 0]
    assert f == pytest.approx(12.0 * 0.4 / (1 + 12.0 / 1e4), rel=3e-4)


def test_energy_balance_with_contact_wind_and_noise():
    veh = Hexarotor.betax()
    ctrl = controller(veh, K_o=(0.8, 0.8, 0.5), H_B_CS=veh.H_B_CS_tip)
    env = Environment(
        wall=Wall(point=(1.0, 0.0, 0.0), normal=(-1.0, 0.0, 0.0)),
        wind=Wind(mean=(0.2, 0.4, 0.0), gust_std=0.5, correlation_time=1.0, drag_linear=0.4),
    )
    sens = Sensing(
        position_noise=5e-4, attitude_noise=2e-3, gyro_noise=5e-3, velocity_noise=1e-2, latency=0.01
    )
    res = Simulator(
        veh, ctrl, reference=se3.make_pose(xi=[1.5, 0, 0]), environment=env, sensing=sens, seed=11
    ).run(10.0, H0=se3.make_pose(xi=[0.4, 0, 0]))
    s = res.series
    assert res.ok
    assert abs(s["acc"][-1, 0, K.A.E_wind]) > 5e-3  # a guard: the wind did work (0.022 J)
    # RKMK4 at h = 1 ms, seeded noise (deterministic): observed 1.5e-9 J and 2.2e-9 J
    assert np.max(np.abs(s["balance"][:, 0])) < 1.5e-8
    assert np.max(np.abs(s["balance_phys"][:, 0])) < 2e-8


# --------------------------------------------------- runs and their ends
def test_same_seed_same_log_bit_for_bit():
    a = pushing(False, duration=3.0, sensing=Sensing(position_noise=1e-3, latency=0.01), seed=5)
    b = pushing(False, duration=3.0, sensing=Sensing(position_noise=1e-3, latency=0.01), seed=5)
    c = pushing(False, duration=3.0, sensing=Sensing(position_noise=1e-3, latency=0.01), seed=6)
    assert a.to_pandas().equals(b.to_pandas())
    assert not a.to_pandas().equals(c.to_pandas())


class Destabilising:
    """A controller protocol object that pumps energy in (negative damping)."""

    def wrench(self, H_IB, T_B, H_ID):
        W = 5.0 * T_B
        W[:, 5] += 1.73 * 9.81
        return W


def test_a_diverging_run_stops_with_the_reason_and_keeps_its_log(tmp_path):
    veh = Hexarotor.betax()
    res = Simulator(veh, Destabilising()).run(200.0, T0=[0, 0, 0, 0.5, 0, 0])
    assert not res.ok
    assert "diverged" in res.reason()
    assert res.t[-1] < 200.0
    assert len(res.t) > 10
    res.save(tmp_path)
    assert (tmp_path / "log.csv").stat().st_size > 0


def test_batched_vehicles_match_single_runs():
    # One call for N vehicles gives each exactly what it gets alone.
    veh = Hexarotor.betax()
    ctrl = controller(veh)
    rng = np.random.default_rng(2)
    H0 = se3.make_pose(random_rotations(rng, 3) @ np.eye(3), rng.uniform(-1, 1, (3, 3)))
    H0[:, :3, :3] = se3.so3_exp(0.3 * rng.normal(size=(3, 3)))
    batch = Simulator(veh, ctrl, n=3, parallel=True).run(3.0, H0=H0)
    for i in range(3):
        one = Simulator(veh, ctrl).run(3.0, H0=H0[i])
        np.testing.assert_array_equal(one.series["H"][:, 0], batch.series["H"][:, i])


def test_summary_recording_gives_the_full_logs_numbers():
    # record="summary" keeps no time series but the same headline numbers, energy
    # balance included; both are checked here against the full log, recomputed with
    # numpy from its columns.
    veh = Hexarotor.betax()
    ctrl = controller(veh, K_o=(0.8, 0.8, 0.5), H_B_CS=veh.H_B_CS_tip)
    env = Environment(wall=Wall(point=(1.0, 0.0, 0.0), normal=(-1.0, 0.0, 0.0)))
    rng = np.random.default_rng(4)
    H0 = se3.make_pose(se3.so3_exp(0.2 * rng.normal(size=(3, 3))), [[0.4, 0, 0]] * 3)
    kw = dict(
        reference=se3.make_pose(xi=[1.3, 0, 0]),
        environment=env,
        n=3,
        sensing=Sensing(position_noise=1e-3),
        seed=1,
    )
    full = Simulator(veh, ctrl, **kw).run(6.0, H0=H0)
    summ = Simulator(veh, ctrl, **kw).run(6.0, H0=H0, record="summary")
    assert summ.series["H"].shape[0] == 2
    np.testing.assert_array_equal(summ.series["H"][-1], full.series["H"][-1])
    s = full.series
    e_pos = np.linalg.norm(s["H_CS"][..., :3, 3] - s["HID"][..., :3, 3], axis=-1)
    Re = np.swapaxes(s["HID"][..., :3, :3], -1, -2) @ s["H_CS"][..., :3, :3]
    e_att = np.degrees(np.linalg.norm(se3.so3_log(Re), axis=-1))
    sat = (s["sat_lo"] | s["sat_hi"])[:-1].sum(axis=0) * 0.01  # the last tick weighs 0
    assert sat.max() > 0.05  # a guard: the allocation really clipped (observed 0.09 s)
    # The same numbers computed twice (in the loop, and by numpy from the log): they
    # may differ by double round-off only, 1e-12 relative; observed bit-identical.
    for i in range(3):
        a, b = full.summary(i), summ.summary(i)
        assert a.keys() == b.keys()
        for key in a:
            if key == "reason":
                assert a[key] == b[key]
            else:
                np.testing.assert_allclose(b[key], a[key], rtol=1e-12, atol=1e-15, err_msg=key)
        np.testing.assert_allclose(a["max_position_error_m"], e_pos[:, i].max(), rtol=1e-12)
        np.testing.assert_allclose(a["final_attitude_error_deg"], e_att[-1, i], rtol=1e-12)
        np.testing.assert_allclose(a["max_force_normal_N"], s["contact"][:, i, 0].max(), rtol=1e-12)
        # 0.01 s summed per tick against count × 0.01 s: n ε t ≈ 1e-13 s at most
        np.testing.assert_allclose(a["time_saturated_s"], sat[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            a["energy_balance_residual_J"], np.abs(s["balance"][:, i]).max(), rtol=1e-12, atol=0
        )


class Wrapped:
    """The EB-PBC law behind the Python controller protocol (run tick by tick)."""

    def __init__(self, ctrl):
        self.ctrl = ctrl

    def wrench(self, H_IB, T_B, H_ID):
        return self.ctrl.wrench(H_IB, T_B, H_ID)


def test_compiled_loop_and_python_controller_loop_agree():
    # The built-in EB-PBC runs the whole loop compiled; any other controller is called
    # from Python at every tick.  Both run the same compiled halves of the tick, so the
    # law behind the protocol gives the same trajectory, bit for bit, with noise,
    # latency, gusts, the wall and its sensor all on.
    veh = Hexarotor.betax()
    ctrl = controller(veh, K_o=(0.8, 0.8, 0.5), H_B_CS=veh.H_B_CS_tip)
    env = Environment(
        wall=Wall(point=(1.0, 0.0, 0.0), normal=(-1.0, 0.0, 0.0)),
        wind=Wind(mean=(0.5, 0.2, 0.0), gust_std=0.5, correlation_time=0.5),
    )
    H0 = se3.make_pose(se3.rot_z(0.1), [[0.45, 0.0, 0.0], [0.4, 0.1, 0.0]])
    kw = dict(
        reference=se3.make_pose(xi=[1.3, 0.05, 0]),
        environment=env,
        n=2,
        sensing=Sensing(position_noise=1e-3, attitude_noise=2e-3, gyro_noise=0.01, latency=0.02),
        seed=3,
    )
    a = Simulator(veh, ctrl, **kw).run(4.0, H0=H0)
    b = Simulator(veh, Wrapped(ctrl), **kw).run(4.0, H0=H0)
    assert a.series["contact"][:, :, 0].max() > 1.0  # it touched the wall
    for key in ("H", "P", "W_des", "lam", "pwm", "f_meas", "ft_meas", "contact"):
        np.testing.assert_array_equal(a.series[key], b.series[key], err_msg=key)
    # only the EB-PBC run keeps the closed-loop energy
    assert "balance" in a.series and "balance" not in b.series
    np.testing.assert_allclose(a.series["balance_phys"], b.series["balance_phys"], atol=0)


class Recorder(Wrapped):
    """Keeps what the controller was given (the arrays themselves: they are its own)."""

    def __init__(self, ctrl):
        super().__init__(ctrl)
        self.H = []

    def wrench(self, H_IB, T_B, H_ID):
        self.H.append(H_IB)
        return super().wrench(H_IB, T_B, H_ID)


class _ThroughPointers:
    """The EB-PBC's own functions, compiled without ``inline``: the loop calls them
    through function pointers, as it calls any controller of a user's."""

    def __init__(self, eb):
        self.eb = eb

    def compiled(self):
        import dataclasses

        from phuav.control import ebpbc as E
        from phuav.control.interface import compile_controller

        fns = compile_controller(E._law, potential=E._potential, dissipation=E._dissipation)
        return dataclasses.replace(self.eb.compiled(), functions=fns)


def test_the_inlined_eb_pbc_and_the_same_law_through_pointers_agree_bit_for_bit():
    """The paper's EB-PBC runs in a loop compiled with its law inlined
    (control.interface.Inline); the same functions through function pointers run in
    the loop every other controller shares.  With contact, wind, sensing noise and
    latency (the paths of the experiments), every logged array is identical."""
    from phuav.control.interface import Inline

    veh = Hexarotor.betax()
    eb = controller(veh, K_o=(0.8, 0.8, 0.5), H_B_CS=veh.H_B_CS_tip)
    ptr = _ThroughPointers(eb)
    assert isinstance(eb.compiled().functions.as_tuple(), Inline)  # the two paths differ
    assert isinstance(ptr.compiled().functions.as_tuple(), tuple)
    env = Environment(
        wall=Wall(point=(1.0, 0.0, 0.0), normal=(-1.0, 0.0, 0.0)),
        wind=Wind(mean=(0.2, 0.4, 0.0), gust_std=0.5, correlation_time=1.0, drag_linear=0.4),
    )
    sens = Sensing(
        position_noise=5e-4, attitude_noise=2e-3, gyro_noise=5e-3, velocity_noise=1e-2, latency=0.01
    )
    out = []
    for c in (eb, ptr):
        sim = Simulator(veh, c, reference=se3.make_pose(xi=[1.5, 0, 0]), environment=env,
                        sensing=sens, seed=11)  # fmt: skip
        out.append(sim.run(3.0, H0=se3.make_pose(xi=[0.4, 0, 0])))
    # a guard: the run pushes the wall (observed peak 73 N, the impact)
    assert out[0].to_pandas().force_normal.max() > 1.0
    a, b = (r.series for r in out)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


def test_the_estimate_is_the_state_latency_ticks_ago():
    veh = Hexarotor.betax()
    rec = Recorder(controller(veh))
    H0 = se3.make_pose(se3.rot_x(0.3), [0.3, -0.2, 0.1])
    res = Simulator(veh, rec, sensing=Sensing(latency=0.03)).run(1.0, H0=H0)
    Hm = np.array(rec.H)[:, 0]
    H = res.series["H"][:, 0]
    assert len(Hm) == len(H) == 101
    np.testing.assert_array_equal(Hm[3:], H[:-3])  # 3 ticks of 10 ms
    np.testing.assert_array_equal(Hm[:3], np.broadcast_to(H[0], (3, 4, 4)))  # before: the first


class DestabiliseFirst(Wrapped):
    """EB-PBC for every vehicle but the first, which gets energy pumped in."""

    def wrench(self, H_IB, T_B, H_ID):
        W = np.array(super().wrench(H_IB, T_B, H_ID))
        W[0] = 5.0 * T_B[0]
        W[0, 5] += 1.73 * 9.81
        return W


def test_a_diverging_vehicle_stops_alone():
    veh = Hexarotor.betax()
    ctrl = DestabiliseFirst(controller(veh))
    H0 = se3.make_pose(np.eye(3), [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
    T0 = [[0, 0, 0, 0.5, 0, 0], [0, 0, 0, 0, 0, 0]]
    res = Simulator(veh, ctrl, n=2).run(60.0, H0=H0, T0=T0)
    assert res.status_of(0).name.startswith("DIVERGED") and res.status_of(1).name == "FINISHED"
    # its headline numbers say so: no small "max error" for a state that left
    e = res.summary(0)["max_position_error_m"]
    assert np.isnan(e) or e > K.MAX_POSITION
    # a sparser log still ends with the state it stopped in
    sparse = Simulator(veh, ctrl, n=2).run(60.0, H0=H0, T0=T0, log_every=7)
    np.testing.assert_array_equal(sparse.series["H"][-1], res.series["H"][-1])
    assert sparse.t[-1] == res.t[-1]
    assert res.fail_time[0] < 60.0 and np.isnan(res.fail_time[1])
    assert res.t[-1] == pytest.approx(60.0, rel=1e-12)  # the clock is k × 10 ms: round-off
    # the first vehicle's log ends where it stopped: later rows repeat its last one
    H = res.series["H"][:, 0]
    k = int(np.argmax(np.all(H == H[-1], axis=(1, 2))))
    assert 10 < k < len(H) - 10
    # converged to the round-off floor (observed 1.2e-15 m at t = 60 s)
    assert res.summary(1)["final_position_error_m"] < 1e-14
    assert "diverged" in res.reason(0) and "finished" in res.reason(1)


def test_wall_sensor_reads_the_contact_wrench():
    # The wall sits on a 6-axis sensor: without noise it reads the tip's wrench on
    # the wall at the wall's point (Ψ_I axes); its normal force is F_n, and the
    # moment is the lever arm from the wall's point to the tip times the force.
    res = pushing(False, duration=6.0, friction=0.3)
    df = res.to_pandas()
    hold = df["force_normal"] > 1.0
    assert hold.sum() > 100
    # the same force by two routes: double round-off, 2 ulp of the 63 N peak;
    # observed 1.8e-15 N (and 4.4e-16 N m for the moment, whose bound is ε |r| |F|
    # ≈ 7e-15 N m as numpy recomputes the lever arm)
    np.testing.assert_allclose(
        df["force_measured"][hold], df["force_normal"][hold], rtol=0, atol=1.5e-14
    )
    np.testing.assert_allclose(
        df["sensor_fx"][hold], df["force_normal"][hold], rtol=0, atol=1.5e-14
    )
    veh = Hexarotor.betax()
    H = res.series["H"][:, 0]
    p_tip = H[:, :3, 3] + H[:, :3, :3] @ veh.H_B_E[:3, 3]
    f = df[["sensor_fx", "sensor_fy", "sensor_fz"]].to_numpy()
    tau = np.cross(p_tip - np.array([1.0, 0.0, 0.0]), f)
    np.testing.assert_allclose(
        df[["sensor_tx", "sensor_ty", "sensor_tz"]].to_numpy(), tau, rtol=0, atol=1e-14
    )
    # friction shows as a tangential force (the desired tip is offset sideways);
    # a guard: observed 4.0 N
    assert np.abs(df["sensor_fy"][hold]).max() > 0.5


def test_a_full_log_too_large_for_the_machine_is_refused_with_the_fix():
    veh = Hexarotor.betax()
    with pytest.raises(MemoryError, match="record='summary'.*log_every"):
        Simulator(veh, controller(veh), n=100_000).run(3600.0)


def test_bad_log_every_and_reference_shapes():
    veh = Hexarotor.betax()
    sim = Simulator(veh, controller(veh), n=2, reference=np.eye(4)[None])  # (1, 4, 4): shared
    assert sim.run(0.05).ok
    with pytest.raises(ValueError, match="log_every must be a whole number"):
        sim.run(0.05, log_every=2.5)
    bad = Simulator(veh, controller(veh), n=2, reference=np.stack([np.eye(4)] * 3))
    with pytest.raises(ValueError, match=r"one per vehicle \(2, 4, 4\)"):
        bad.run(0.05)
