"""The external-wrench observer (issue [3/6] item 1; docs/model.md §5).

The references come from outside the observer's code: the discrete first-order
response r_k = W (1 − (1 − K_O Δ)^k) that its recursion must give for a known,
constant external wrench on a vehicle held at rest (derived in docs/model.md by
hand), the noise level K_O m σ_v √(2 / (2 − K_O Δ)) that white velocity noise
must give (the variance of the recursion, derived below), and the wall's true
contact force for the wall push.

Tolerances: the exact-response tests are round-off of O(1) N numbers over a
few hundred ticks (observed 8.7e-15 N; bound 1e-13 N); the noise test is a sample
standard deviation of 3 000 ticks (relative sampling error 1/√(2n) = 1.3 %;
bound 5 %, about 4 standard errors); the wall push is seeded and deterministic
(its numbers are the README's, to their digits, in test_readme_numbers).
"""

import numpy as np
import pytest

import phuav
from phuav.control.commanded import CommandedWrench
from phuav.model.environment import Environment
from phuav.model.sensing import Sensing, WrenchObserver
from phuav.sim.simulator import Simulator

G = 9.81
W_EXT = np.array([0.05, -0.03, 0.02, 1.5, -0.8, 0.6])  # N m, N: body frame, at the CoM


class _Constant:
    """A test environment: a constant body wrench."""

    def __init__(self, W):
        self.W = np.asarray(W, dtype=float)

    def wrench(self, t, H, T):
        return np.broadcast_to(self.W, (H.shape[0], 6)).copy()


def _held_at_rest(observer, sensing=None, duration=3.0, seed=0):
    """betax at rest, level: the rotors cancel gravity and the external wrench
    exactly (a commanded wrench, allocated without clipping), so P stays 0 and
    the observer must see exactly W_EXT."""
    veh = phuav.Hexarotor.betax()
    hover = np.r_[0.0, 0.0, 0.0, 0.0, 0.0, veh.mass * G]
    sens = sensing or Sensing()
    sens = Sensing(**{**sens.__dict__, "observer": observer})
    sim = Simulator(veh, CommandedWrench(hover - W_EXT), gravity=G, sensing=sens, seed=seed,
                    environment=Environment(external=_Constant(W_EXT)))  # fmt: skip
    return veh, sim.run(duration)


def test_a_constant_wrench_is_found_with_the_designed_time_constant():
    veh, res = _held_at_rest(WrenchObserver(gain=5.0))
    assert res.ok
    # the vehicle really stays at rest (the test's premise), to round-off that
    # accumulates over 3000 steps: observed 2.6e-12 N s
    assert np.abs(res.series["P"][:, 0]).max() < 3e-11
    dt = 0.01
    k = np.rint(res.t / dt)
    want = W_EXT * (1.0 - (1.0 - 5.0 * dt) ** k)[:, None]
    # the drift is consistent with the model the observer integrates, so the
    # estimate keeps to round-off of O(1) N numbers: observed 8.7e-15 N
    np.testing.assert_allclose(res.series["W_est"][:, 0], want, rtol=0, atol=1e-13)
    # the time constant: 63 % of the step after −Δ/ln(1 − K_O Δ) = 0.195 s
    tau = -dt / np.log(1.0 - 5.0 * dt)
    assert tau == pytest.approx(0.19496, abs=1e-5)
    i = int(np.searchsorted(res.t, tau))
    frac = res.series["W_est"][i, 0] / W_EXT
    np.testing.assert_allclose(frac, frac[0], rtol=1e-12)  # every axis alike
    assert 0.60 < frac[0] < 0.66  # 1 − e⁻¹ = 0.632 at the tick nearest τ
    d = res.to_pandas()
    assert [c for c in d.columns if c.startswith("W_est_")] == [
        "W_est_tau_x", "W_est_tau_y", "W_est_tau_z", "W_est_f_x", "W_est_f_y", "W_est_f_z",
    ]  # fmt: skip
    assert res.meta["observer"] == {"gain": [5.0] * 6, "as_sensed": False}


def test_per_axis_gains():
    gains = (2.0, 4.0, 6.0, 8.0, 10.0, 12.0)
    _, res = _held_at_rest(WrenchObserver(gain=gains), duration=1.0)
    k = np.rint(res.t / 0.01)[:, None]
    want = W_EXT * (1.0 - (1.0 - 0.01 * np.array(gains)) ** k)
    np.testing.assert_allclose(res.series["W_est"][:, 0], want, rtol=0, atol=1e-13)


def test_the_noise_level_is_the_gain_times_the_momentum_noise():
    """White velocity noise σ_v: r = K_O (P̂ − P̂_0 − I) passes m σ_v through at the
    gain, and I, a low-pass of the same noise with a = K_O Δ, adds var a/(2 − a):
    std(r_f) = K_O m σ_v √(2/(2 − a)) once the start's bias has decayed."""
    sig = 0.01
    veh, res = _held_at_rest(WrenchObserver(gain=5.0), Sensing(velocity_noise=sig),
                             duration=32.0, seed=4)  # fmt: skip
    late = res.t > 2.0  # 10 time constants: the bias of P̂_0's noise is gone
    f = res.series["W_est"][late, 0, 3:] - W_EXT[3:]
    a = 5.0 * 0.01
    want = 5.0 * veh.mass * sig * np.sqrt(2.0 / (2.0 - a))
    np.testing.assert_allclose(f.std(axis=0), want, rtol=0.05)
    assert np.abs(f.mean(axis=0)).max() < 4 * want / np.sqrt(late.sum() / 20)  # unbiased
    # no gyro noise: the torque estimate stays the noise-free response
    k = np.rint(res.t[late] / 0.01)[:, None]
    want_tau = W_EXT[:3] * (1.0 - (1.0 - a) ** k)
    np.testing.assert_allclose(res.series["W_est"][late, 0, :3], want_tau, rtol=0, atol=1e-13)


def test_the_estimate_can_be_the_controllers_sensed_wrench():
    """as_sensed = true: the controller's W_s is the observer's estimate (the
    session shows what the controller was given)."""
    veh = phuav.Hexarotor.betax()
    hover = np.r_[0.0, 0.0, 0.0, 0.0, 0.0, veh.mass * G]
    sens = Sensing(observer=WrenchObserver(gain=5.0, as_sensed=True))
    sim = Simulator(veh, CommandedWrench(hover), gravity=G, sensing=sens)
    s = sim.start()
    assert np.all(s.sensed_wrench == 0.0)
    for _ in range(5):
        s.step()
    res = s.result()
    np.testing.assert_array_equal(s.sensed_wrench[0], res.series["W_est"][-1, 0])
    off = Simulator(veh, CommandedWrench(hover), gravity=G,
                    sensing=Sensing(observer=WrenchObserver(gain=5.0))).start()  # fmt: skip
    off.step()
    assert np.all(off.sensed_wrench == 0.0)  # as_sensed = false, no wall: nothing sensed


def test_the_wall_push_runs_it_beside_the_sensor():
    res = phuav.simulate(phuav.scenario("wall-push"), quiet_warnings=True)
    from phuav.sim.results import observer_metrics

    m = observer_metrics(res, [-1.0, 0.0, 0.0], 120.0)
    # the aim: ≤ 0.3 N RMS on the plateau with the default sensing
    # (observed 0.096 N: K_O m σ_v √(2/(2 − a)) = 0.088 N of it is the velocity noise)
    assert m["rms_error_N"] < 0.3
    assert abs(m["mean_error_N"]) < 0.01  # unbiased in steady contact (observed −0.001 N)
    # a ramp of 0.12 N/s is followed with a lag of about the time constant
    assert m["ramp_rate_N_s"] == pytest.approx(0.12, rel=0.02)
    assert 0.15 < m["ramp_lag_s"] < 0.25  # 0.195 s + 10 ms latency − the motors' 18 ms
    # fig5 draws the estimate beside the sensor and the truth
    from phuav.app.plotting import plot_fig5
    from phuav.sim.results import observer_normal_force

    lines = {ln.get_label(): ln for ln in plot_fig5(res).axes[0].get_lines()}
    est = lines["momentum observer (no sensor)"].get_ydata()
    np.testing.assert_array_equal(est, observer_normal_force(res, [-1.0, 0.0, 0.0]))
    rows = {r["quantity"]: r["simulation"] for r in res.meta["paper"]["compare"]}
    assert any(q.startswith("normal force from the momentum observer") for q in rows)
    # off, the columns are not there and the other scenarios' logs are unchanged
    ff = phuav.simulate(phuav.scenario("free-flight"), quiet_warnings=True)
    assert not any(c.startswith("W_est") for c in ff.columns())
    with pytest.raises(ValueError, match="no external-wrench observer"):
        observer_metrics(ff, [-1.0, 0.0, 0.0], 10.0)


@pytest.mark.parametrize(
    "gain, match",
    [(0.0, "one positive number or six"), ([1.0, 2.0], "one positive number or six"),
     (float("nan"), "NaN or Inf"), ("fast", "real number")],
)  # fmt: skip
def test_bad_gains_are_refused_with_one_line(gain, match):
    with pytest.raises(ValueError, match=match):
        WrenchObserver(gain=gain)


def test_a_gain_too_fast_for_the_controller_rate_is_refused():
    veh = phuav.Hexarotor.betax()
    sim = Simulator(veh, CommandedWrench(np.zeros(6)), sensing=Sensing(
        observer=WrenchObserver(gain=150.0)))  # fmt: skip
    with pytest.raises(ValueError, match=r"too fast for the 10 ms controller period"):
        sim.run(0.1)


@pytest.mark.filterwarnings("ignore::UserWarning")  # free flight's K_o: Assumption 1
def test_the_scenario_switch():
    from phuav.app.schema import ScenarioError, build, load_scenario

    sc = load_scenario("free-flight", overrides=["sensing.observer.enabled=true",
                                                 "sensing.observer.gain=[1,2,3,4,5,6]",
                                                 "sensing.observer.as_sensed=true"])  # fmt: skip
    sim, _, _ = build(sc)
    assert sim.sensing.observer == WrenchObserver(gain=(1, 2, 3, 4, 5, 6), as_sensed=True)
    sim, _, _ = build(load_scenario("free-flight"))
    assert sim.sensing.observer is None  # off by default
    with pytest.raises(ScenarioError, match="gain"):
        load_scenario("free-flight", overrides=["sensing.observer.gain=[1,2]"])
