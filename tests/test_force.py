"""Force regulation and sliding (issue [3/6] items 3 and 4; docs/model.md §3.10).

References from outside the force loop's code: the steady depth K_t-spring
balance δ = F*/K_t + F*/k_wall (the spring and the wall in series), the
tangential lag of an impedance dragged along a Coulomb surface at constant
speed v, μ F_n v/√(v² + ε²)/k_t + k_d v/k_t (the friction and the damping
against the spring), and the true contact force of the wall.

Tolerances: the seeded runs are deterministic; the steady depth to 1 % (the
vehicle tilts a little in contact: observed 0.45 %), the tangential lag to 10 %
(the tilt and the set-point's lag couple in: observed 5 %), force errors
within 3x of what is observed (0.131 N, 0.117 N: the README's numbers, to their
digits, are in test_readme_numbers).
"""

import numpy as np
import pytest

import phuav
from phuav.app.schema import ScenarioError, build, load_scenario
from phuav.control.force import ForceEBPBC


@pytest.fixture(scope="module")
def slide():
    return phuav.simulate(phuav.scenario("wall-slide"), quiet_warnings=True)


def test_the_slide_holds_the_force_and_the_contact(slide):
    assert slide.ok, slide.reason()
    d = slide.to_pandas()
    pressing = (d.t > 22) & (d.t < 58)
    assert d.force_normal[pressing].min() > 2.0  # contact held throughout (observed 2.47 N)
    sliding = (d.t >= 30) & (d.t <= 50)
    err = d.force_normal[sliding] - d.ctrl_target[sliding]
    assert np.sqrt(np.mean(err**2)) < 0.4  # observed 0.131 N
    # the energy balance closes with the loop's depth moves booked in E_ref
    assert slide.summary()["energy_balance_residual_J"] < 7.5e-8  # observed 7.4e-9 J
    assert d.E_ref.abs().max() > 0.5  # and they are real moves (observed 1.7 J)
    # it leaves: no contact once the tip is away
    assert d.force_normal[d.t > 66].max() == 0.0


def test_the_steady_depth_and_the_tangential_lag_are_the_derived_ones(slide):
    d = slide.to_pandas()
    steady = (d.t > 36) & (d.t < 46)  # constant speed along the wall, 5 N
    F = 5.0
    np.testing.assert_allclose(d.ctrl_depth[steady].mean(), F / 12.0 + F / 1e4, rtol=0.01)
    v, mu, eps = 0.05, 0.3, 0.01
    lag = mu * F * v / np.sqrt(v * v + eps * eps) / 12.0 + 7.0 * v / 12.0
    np.testing.assert_allclose((d.y_d - d.y_cs)[steady].mean(), lag, rtol=0.10)


def test_the_observer_replaces_a_bad_sensor():
    """With a sensor 250x noisier (5 N) the loop that reads it is lost in the
    noise; the one that reads the momentum observer is not."""
    errs = {}
    for as_sensed in (False, True):
        sc = phuav.scenario("wall-slide", {"environment.wall.sensor.noise_std": 5.0,
                                           "sensing.observer.as_sensed": as_sensed})  # fmt: skip
        d = phuav.simulate(sc, quiet_warnings=True).to_pandas()
        s = (d.t >= 30) & (d.t <= 50)
        errs[as_sensed] = np.sqrt(np.mean((d.force_normal[s] - 5.0) ** 2))
    assert errs[True] < 0.35 and errs[False] > 2.0  # observed 0.117 N and 5.0 N


def test_the_guard_catches_a_lost_surface():
    """The wall gives way while the loop presses: the guard drops the depth and
    the tip stops within centimetres; without it the loop drives the set-point
    to depth_max and the tip follows through where the wall was."""
    over = {"environment.wall.until": 40.0}
    res = phuav.simulate(phuav.scenario("wall-slide", over), quiet_warnings=True)
    d = res.to_pandas()
    after = d[d.t > 40.0]
    assert after.ctrl_lost.iloc[0] == 1.0 and after.ctrl_depth.max() == 0.0
    assert after.x_cs.max() - 1.0 < 0.02  # observed 6.3 mm past the lost wall
    off = dict(over, **{"controller.force.lost_force": 1e-9, "controller.force.lost_depth": 10.0})
    d2 = phuav.simulate(phuav.scenario("wall-slide", off), quiet_warnings=True).to_pandas()
    assert d2[d2.t > 40.0].ctrl_depth.max() == 1.0  # no guard: to depth_max
    assert d2[d2.t > 40.0].x_cs.max() - 1.0 > 0.9
    assert res.summary()["energy_balance_residual_J"] < 1e-7


def test_a_constant_target_is_met_without_steady_error():
    """The tip at the wall by 10 s, the target 3 N from 12 s on (a force loop
    that starts before contact winds its depth up: the target rises after the
    approach, as in wall-slide)."""
    sc = phuav.scenario("wall-slide", {"controller.force.target": [[10.0, 0.0], [12.0, 3.0]],
                                       "reference.keyframes": [
                                           {"t": 0.0, "position": [0.5, 0.0, 1.5]},
                                           {"t": 10.0, "position": [1.0, 0.0, 1.5]}],
                                       "sensing.position_noise": 0.0, "sensing.attitude_noise": 0.0,
                                       "sensing.gyro_noise": 0.0, "sensing.velocity_noise": 0.0,
                                       "duration": 60.0})  # fmt: skip
    sc = sc.model_copy(update={"paper": sc.paper.model_copy(update={"compare": []})})
    d = phuav.simulate(sc, quiet_warnings=True).to_pandas()
    late = d[d.t > 50]
    # the integral loop: zero steady error, but for the sensor's white noise (σ
    # 0.02 N, integrated by k_F with a time constant of ~4 s): observed 1.3e-5 N
    assert abs(late.force_normal.mean() - 3.0) < 1e-4


def test_bad_force_loops_are_refused_with_one_line():
    with pytest.raises(ScenarioError, match="needs an \\[environment.wall\\]"):
        build(load_scenario("free-flight", overrides=["controller.force.enabled=true"]))
    with pytest.raises(ScenarioError, match="controller.force.target times must increase"):
        build(load_scenario("wall-slide", overrides=["controller.force.target=[[5,1],[2,3]]"]))
    with pytest.raises(ScenarioError, match="force with controller.tank.enabled"):
        load_scenario("wall-slide", overrides=["controller.tank.enabled=true"])
    eb = phuav.EBPBC(K_t=[12] * 3, K_o=[1, 2, 3], K_d=[1] * 6, mass=1.5)
    with pytest.raises(ValueError, match="normal must be a nonzero 3-vector"):
        ForceEBPBC(ebpbc=eb, normal=[0, 0, 0], target=[[0, 1]], period=0.01)
    with pytest.raises(ValueError, match="gain must be a finite number > 0"):
        ForceEBPBC(ebpbc=eb, normal=[1, 0, 0], target=[[0, 1]], period=0.01, gain=-1)
