"""Simulator.start: a run advanced step by step (phuav.sim.simulator.Session).

The expected values come from Simulator.run (the session must be the same
run, to the last bit, when nothing is changed between steps), from a fresh
session (a restarted vehicle is a new run) and from the numpy EB-PBC
(the potential jump a moved set-point injects).

Tolerances, by class: a session against its run is bit for bit (exact
equality); the same quantity by two routes (the loop's E_ref and W_des against
the numpy EB-PBC, a constant-force flight against ½ (F/m) t²) to double
round-off; the energy balance to RKMK4 truncation error at h = 1 ms, 10x the
observed residual; "it pushed" guards sit well below the observed force."""

import json
import warnings

import numpy as np
import pytest

import phuav
from phuav.app.schema import build
from phuav.control.commanded import CommandedWrench
from phuav.lie import se3
from phuav.model.environment import CI, E
from phuav.sim import loop as L
from phuav.sim.simulator import Simulator


def _sim(name, n=1, overrides=None, **fields):
    sc = phuav.scenario(name, overrides, **fields)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim, H0, T0 = build(sc)
    if n > 1:
        sim = Simulator(
            sim.vehicle, sim.controller, reference=sim.reference, environment=sim.environment,
            timing=sim.timing, sensing=sim.sensing, n=n, seed=sim.seed,
        )  # fmt: skip
        H0 = np.stack([H0 @ se3.exp(np.r_[0, 0, 0.1 * i, 0.05 * i, 0, 0]) for i in range(n)])
    return sim, H0, T0


# the wall-push scenario with a fixed tip set-point 0.3 m into the wall: contact,
# the F/T sensor, sensing noise and latency, all on
PUSH = ["reference.keyframes=[{t = 0.0, position = [1.3, 0.0, 1.5]}]"]


@pytest.mark.parametrize("threads", [1, 2])
def test_a_session_stepped_to_the_end_is_the_run(threads):
    sim, H0, T0 = _sim("wall-push", n=3, overrides=PUSH)
    ticks = 230
    ref = sim.run(ticks * sim.timing.control_dt, H0=H0, T0=T0, record="summary")
    s = sim.start(H0=H0, T0=T0, threads=threads)
    for n in (1, 7, 50, 1, 171):  # blocks of any size draw the same noise
        s.step(n)
    assert s.k == ticks
    got = s.result()
    for name, a in ref.series.items():
        np.testing.assert_array_equal(got.series[name], a, err_msg=name)
    np.testing.assert_array_equal(got.stats.rows, ref.stats.rows)
    assert json.dumps(got.summary(), default=str) == json.dumps(ref.summary(), default=str)


def test_the_contact_run_is_in_contact_and_noisy():
    """The run above is the case it claims: the tip pushes, the sensor sees it."""
    sim, H0, T0 = _sim("wall-push", overrides=PUSH)
    s = sim.start(H0=H0, T0=T0)
    s.step(300)
    assert s.contact_force[0] > 1.0
    f_s = s.sensed_wrench[0, 3:]
    assert np.linalg.norm(f_s) > 1.0
    H_est, _ = s.estimate()
    assert not np.array_equal(H_est, s.H)  # noise and latency


def test_a_restarted_vehicle_is_a_new_run():
    """Vehicle 1, restarted at tick 60 from vehicle 0's start, goes through
    every part of the loop's state tick for tick as vehicle 0 did from tick 0:
    the wall pushed (contact state, its energy), 30 ms of latency (the delay
    buffer), a low-pass wall sensor, the wall withdrawn at 0.4 s of the
    vehicle's own time, the statistics; noise off, so that both see the same."""
    quiet = ["sensing.position_noise=0.0", "sensing.attitude_noise=0.0",
             "sensing.gyro_noise=0.0", "sensing.velocity_noise=0.0", "sensing.latency=0.03",
             "environment.wall.sensor={noise_std = 0.0, torque_noise_std = 0.0, cutoff_hz = 20.0}",
             "environment.wall.until=0.4"]  # fmt: skip
    sim, H0, T0 = _sim("wall-push", n=2, overrides=PUSH + quiet)
    H0 = H0[0].copy()
    H0[0, 3] = 0.48  # the tip 2 cm from the wall
    s = sim.start(H0=H0, T0=T0)
    bt = s.batch
    names = ("H", "P", "wr", "acc", "held", "contact", "Tt", "W", "Y", "Yr", "ST", "sat_time",
             "x")  # fmt: skip

    def snap(i):
        out = {n: getattr(bt, n)[i].copy() for n in names}
        out["S"] = np.delete(bt.S[i], L.S.k0)
        out["env"] = s._r.pr.env[i].copy()
        for f in ("t", "H", "T", "H_ref", "W_s", "dW_c"):
            out["inp_" + f] = bt.inp[i, 0][f].copy()
        return out

    first = [snap(0)]
    for _ in range(60):
        s.step()
        first.append(snap(0))
    assert max(f["contact"][CI.F_n] for f in first[:40]) > 1.0  # it pushed the wall
    assert first[0]["env"][E.wall] == 1.0 and first[60]["env"][E.wall] == 0.0  # withdrawn
    s.restart([1], H0, T0)
    assert s.ticks.tolist() == [60, 0]
    for k in range(61):
        got = snap(1)
        for name, a in first[k].items():
            np.testing.assert_array_equal(got[name], a, err_msg=f"tick {k}, {name}")
        if k < 60:
            s.step()
    with pytest.raises(ValueError, match="restarted vehicles"):
        s.result()


def test_a_moved_set_point_is_booked_as_the_spring_energy_it_injects():
    sim, H0, T0 = _sim("free-flight")
    s = sim.start(H0=H0, T0=T0)
    s.step(150)
    H_old = s.reference[0]
    H_new = H_old @ se3.exp(np.r_[0.0, 0.0, 0.3, 0.2, -0.1, 0.05])
    ctrl = sim.controller
    jump = ctrl.potential(s.H[0], H_new) - ctrl.potential(s.H[0], H_old)
    s.set_reference(H_new)
    np.testing.assert_array_equal(s.reference[0], H_new)
    s.step(150)
    res = s.result()
    assert abs(jump) > 0.1
    E_ref = res.series["E_ref"][-1, 0]
    # double round-off (observed bit-identical)
    np.testing.assert_allclose(E_ref, jump, rtol=1e-12, atol=1e-12)
    # with the jump booked the closed-loop balance closes as in a run without one:
    # RKMK4 at h = 1 ms, observed 4.8e-10 J (README: 3.4e-10 J for free flight),
    # against 0.16 J were the jump not booked
    assert abs(res.summary()["energy_balance_residual_J"]) < 5e-9


def test_changed_gains_are_booked_and_take_effect():
    sim, H0, T0 = _sim("free-flight")
    s = sim.start(H0=H0, T0=T0)
    s.step(10)
    ctrl = sim.controller
    stiff = phuav.EBPBC(K_t=4 * ctrl.K_t, K_o=ctrl.K_o, K_d=ctrl.K_d, mass=ctrl.mass)
    jump = stiff.potential(s.H[0], s.reference[0]) - ctrl.potential(s.H[0], s.reference[0])
    s.set_params(stiff.params)
    np.testing.assert_array_equal(s.params[0], stiff.params)
    s.step()
    res = s.result()
    np.testing.assert_allclose(res.series["E_ref"][-1, 0], jump, rtol=1e-12)  # round-off
    # the law of the new gains drove the last tick (ideal sensing: W of the true state)
    ser = {k: res.series[k][-1, 0] for k in ("H", "T", "HID", "W_des")}
    W = stiff.wrench(ser["H"], ser["T"], ser["HID"])
    # compiled law against numpy: double round-off of a 40 N wrench (observed bit-identical)
    np.testing.assert_allclose(ser["W_des"], W, rtol=1e-12, atol=1e-12)


def test_a_commanded_wrench_drives_the_vehicle():
    """W = p: the hover wrench (m g along the body's up axis, level) holds the
    vehicle; 1 N more lifts it as the impulse-momentum law says."""
    sim, H0, T0 = _sim("free-flight")
    v = sim.vehicle
    m, g = v.mass, 9.81
    sim = Simulator(v, CommandedWrench(), gravity=g)
    s = sim.start()
    hover = np.r_[0, 0, 0, 0, 0, m * g]
    s.set_params(hover + np.r_[0, 0, 0, 0, 0, 1.0])
    s.step(100)  # 1 s; the motors start at their first command, which holds
    # RK4 is exact on a constant acceleration: round-off over 1000 steps, observed
    # 1.4e-14 m (position) and 2.4e-14 (rotation)
    np.testing.assert_allclose(s.H[0, :3, 3], [0, 0, 0.5 / m], rtol=0, atol=1e-13)  # z = ½ (F/m) t²
    np.testing.assert_allclose(s.H[0, :3, :3], np.eye(3), rtol=0, atol=2e-13)


def test_session_refusals_are_one_clear_line():
    sim, H0, T0 = _sim("wall-push")  # a moving set-point
    with pytest.raises(ValueError, match="fixed set-point"):
        sim.start(H0=H0, T0=T0)

    class Py:
        def wrench(self, H, T, HD):
            return np.zeros((len(H), 6))

    with pytest.raises(ValueError, match="compiled controller"):
        Simulator(sim.vehicle, Py()).start()
    s = _sim("free-flight")[0].start()
    with pytest.raises(ValueError, match="indices"):
        s.restart([5])
    with pytest.raises(ValueError, match="parameters must have shape"):
        s.set_params(np.zeros(3))
    with pytest.raises(ValueError, match="parameters must be finite"):
        s.set_params(np.full_like(s.params[0], np.nan))
    with pytest.raises(ValueError, match=r"H0 must be one pose \(4, 4\) or one per vehicle"):
        s.restart([0], np.stack([np.eye(4)] * 2))
    with pytest.raises(ValueError, match="T0 must be finite"):
        s.restart([0], None, np.full(6, np.nan))
    with pytest.raises(ValueError, match="ticks per step"):
        s.step(1.5)
    with pytest.raises(ValueError, match="reference"):
        s.set_reference(np.ones((4, 4)))
    with pytest.raises(ValueError, match="at least one step"):
        s.result()
    s.close()
    with pytest.raises(ValueError, match="closed"):
        s.step()
