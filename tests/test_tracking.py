"""Tracking with the EB-PBC's feedforward (issue [3/6] item 2; docs/model.md §3.9).

References from outside the law's code: the feedforward recomputed here with
numpy from its definition (T_r = Ad_X T_D, Ṫ_r = Ad_X Ṫ_D − ad_T T_r, W_ff =
K_d T_r + I Ṫ_r − C(P) T_r, with phuav.lie.se3's Ad and ad), and two steady
errors derived by hand for a reference moving at constant speed v along x: the
feedforward leaves only the zero-order hold's half-tick lag, e = −v Δ/2 (the
spring's mean force over a tick must vanish), and the regulation law lags by
the damping's force balance, e = −(k_d v / k_t + v Δ/2).

Tolerances: W_ff to double round-off of O(5) N numbers (observed 2.8e-14 N;
bound 3e-13 N); the steady errors of an ideal run to 5e-9 m (what is left of the
start's transient after 9 s: observed 1.9e-10 and 7.5e-10 m); the energy
balance to RKMK4's truncation error (observed 2.1e-11 J on the line, 6.2e-9 J
on the realistic figure-eight; bounds 10x).
"""

import warnings

import numpy as np
import pytest

import phuav
from phuav.lie import se3
from phuav.model.reference import Keyframe, Schedule
from phuav.sim.simulator import Simulator

GAINS = dict(K_t=[12.0] * 3, K_o=[0.8, 0.7, 0.5], K_d=[3.6, 3.5, 2.1, 7.0, 7.0, 7.0])


def _ctrl(veh, ff, advance=0.0):
    return phuav.EBPBC(**GAINS, mass=veh.mass, inertia=veh.J if ff else None, advance=advance)


def _line(v=0.5):
    """At rest until 1 s, a 2 s min-jerk start to speed v along x, 10 s at v, a 2 s stop."""
    return Schedule([
        Keyframe(0.0, (0, 0, 0)), Keyframe(1.0, (0, 0, 0)),
        Keyframe(3.0, (v, 0, 0), velocity=(v, 0, 0)),
        Keyframe(13.0, (11 * v, 0, 0), velocity=(v, 0, 0)), Keyframe(15.0, (12 * v, 0, 0)),
    ], "min-jerk")  # fmt: skip


@pytest.mark.parametrize(
    "ff, advance, want",
    [(True, 0.005, 0.0),  # the hold's half tick undone: no steady error
     (True, 0.0, -0.5 * 0.01 / 2),  # the held reference: v Δ/2 behind
     (False, 0.0, -(7.0 * 0.5 / 12.0 + 0.5 * 0.01 / 2))],  # and the damping's k_d v/k_t
)  # fmt: skip
def test_the_steady_lag_on_a_line_is_the_derived_one(ff, advance, want):
    """An ideal vehicle (no latency) on a line at v = 0.5 m/s, Δ = 10 ms."""
    veh = phuav.Hexarotor.betax()
    res = Simulator(veh, _ctrl(veh, ff, advance), reference=_line(0.5), ideal=True).run(20.0)
    e = res.series["H"][:, 0, :3, 3] - res.series["HID"][:, 0, :3, 3]
    k = int(np.searchsorted(res.t, 12.0))  # 9 s at constant speed
    np.testing.assert_allclose(e[k], [want, 0.0, 0.0], rtol=0, atol=5e-9)
    # and at rest again, the error goes to zero (observed 1.7e-8, 1.3e-10, 1.9e-6 m)
    assert np.abs(e[-1]).max() < (2e-7 if advance else 1e-9 if ff else 1e-5)
    s = res.summary()
    assert s["energy_balance_residual_J"] < 2e-10  # observed 2.1e-11 J


def test_the_feedforward_is_its_definition():
    """The logged W_des of a noise-free run against EBPBC.wrench + W_ff from numpy."""
    veh = phuav.Hexarotor.betax()
    adv = 0.004
    ctrl = _ctrl(veh, True, adv)
    ref = Schedule([
        Keyframe(0.0, (0, 0, 0)),
        Keyframe(1.5, (0.6, -0.3, 0.2), (8.0, -5.0, 60.0), velocity=(0.5, 0.2, 0.0),
                 rpy_rate_deg=(3.0, 0.0, 30.0), acceleration=(0.1, 0.0, 0.2)),
        Keyframe(3.0, (1.0, 0.2, 0.0), (0.0, 0.0, 90.0)),
    ], "min-jerk")  # fmt: skip
    res = Simulator(veh, ctrl, reference=ref).run(3.0)  # realistic actuation, exact sensing
    s = res.series
    H, T, HD, W = s["H"][:, 0], s["T"][:, 0], s["HID"][:, 0], s["W_des"][:, 0]
    tw = ref.twists(res.t)
    HD = HD @ se3.exp(adv * tw[:, :6])  # the held reference moved ahead by `advance`
    X = np.linalg.inv(H) @ HD
    Ad = se3.Ad(X)
    Tr = np.einsum("kij,kj->ki", Ad, tw[:, :6])
    dTr = np.einsum("kij,kj->ki", Ad, tw[:, 6:]) - np.einsum("kij,kj->ki", se3.ad(T), Tr)
    I6 = np.zeros((6, 6))
    I6[:3, :3], I6[3:, 3:] = veh.J, veh.mass * np.eye(3)
    P = T @ I6.T
    C = np.concatenate([np.cross(P[:, :3], Tr[:, :3]) + np.cross(P[:, 3:], Tr[:, 3:]),
                        np.cross(P[:, 3:], Tr[:, :3])], axis=1)  # fmt: skip
    W_ff = Tr @ ctrl.K_d.T + dTr @ I6.T - C
    assert np.abs(W_ff).max() > 0.5  # a real feedforward
    np.testing.assert_allclose(W - ctrl.wrench(H, T, HD), W_ff, rtol=0, atol=3e-13)


def test_with_a_reference_that_holds_the_law_is_the_papers_bit_for_bit():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # free flight's K_o: Assumption 1
        a = phuav.simulate(phuav.scenario("free-flight"))
        b = phuav.simulate(phuav.scenario("free-flight", {"controller.feedforward": True}))
    assert b.meta["controller"] == "EB-PBC with feedforward"
    for key in ("H", "P", "W_des", "acc", "balance"):
        np.testing.assert_array_equal(a.series[key], b.series[key])


def test_feedforward_and_tank_together_are_refused():
    """The tank's law is the regulation law: the feedforward is refused with it
    (and with stiffness keyframes, which run through the tank), not dropped."""
    from phuav.app.schema import ScenarioError, build, load_scenario
    from phuav.control.tank import TankEBPBC

    with pytest.raises(ScenarioError, match="feedforward with controller.tank.enabled"):
        load_scenario("figure-eight", overrides=["controller.tank.enabled=true"])
    sc = load_scenario("figure-eight", overrides=[
        "reference.keyframes=[{t=0, position=[0,0,0]}, {t=5, position=[0,0,0], K_t=[15,15,15]}]",
    ])  # fmt: skip
    with pytest.raises(ScenarioError, match="feedforward with keyframes that set K_t or K_o"):
        build(sc)
    veh = phuav.Hexarotor.betax()
    with pytest.raises(ValueError, match="give it an EBPBC without inertia="):
        TankEBPBC(ebpbc=_ctrl(veh, True))
    assert "with the tracking feedforward" in repr(_ctrl(veh, True))


# ----------------------------------------------------------- the figure-eight scenario
def _gerono(t):
    """The figure-eight of the scenario's header, written out again here: x = A sin θ,
    y = (A/2) sin 2θ, θ̇ = ω s with s a min-jerk ramp 0 → 1 over 4 s from t = 2 s,
    held for two laps, ramped back; (p, ṗ, p̈)."""
    A, w, Tr, t0 = 1.0, 1.0 / np.sqrt(2.0), 4.0, 2.0

    def s(u):
        u = np.clip(u, 0, 1)
        return 10 * u**3 - 15 * u**4 + 6 * u**5, (30 * u**2 - 60 * u**3 + 30 * u**4)

    def ramp(u):
        u = np.clip(u, 0, 1)
        return 2.5 * u**4 - 3 * u**5 + u**6

    th_r = w * Tr * ramp(1.0)
    t1 = t0 + Tr
    t2 = t1 + (4 * np.pi - 2 * th_r) / w
    t3 = t2 + Tr
    if t < t0:
        th = thd = thdd = 0.0
    elif t < t1:
        th, (sv, ds) = w * Tr * ramp((t - t0) / Tr), s((t - t0) / Tr)
        thd, thdd = w * sv, w * ds / Tr
    elif t < t2:
        th, thd, thdd = th_r + w * (t - t1), w, 0.0
    else:
        th, (sv, ds) = 4 * np.pi - w * Tr * ramp((t3 - t) / Tr), s((t3 - t) / Tr)
        thd, thdd = w * sv, -w * ds / Tr
    dp = np.array([A * np.cos(th), A * np.cos(2 * th), 0.0])
    ddp = np.array([-A * np.sin(th), -2 * A * np.sin(2 * th), 0.0])
    p = np.array([A * np.sin(th), 0.5 * A * np.sin(2 * th), 0.0])
    return p, dp * thd, ddp * thd**2 + dp * thdd, t3


def test_the_figure_eight_keyframes_are_the_curve():
    from phuav.app.schema import load_scenario

    sc = load_scenario("figure-eight")
    kfs = sc.reference.keyframes
    t3 = _gerono(0.0)[3]
    assert kfs[-1].t == pytest.approx(t3, abs=1e-10) and len(kfs) == 46
    for k in kfs:
        p, v, a, _ = _gerono(k.t)
        np.testing.assert_allclose(k.position, p, rtol=0, atol=1e-11)  # printed to 12 digits
        if k.velocity is not None:
            np.testing.assert_allclose(k.velocity, v, rtol=0, atol=1e-11)
            np.testing.assert_allclose(k.acceleration, a, rtol=0, atol=1e-11)
    from phuav.app.schema import build

    sim = build(sc)[0]
    t = np.linspace(0.0, 26.0, 2601)
    speed = np.linalg.norm(sim.reference.twists(t)[:, 3:6], axis=1)
    assert speed.max() == pytest.approx(1.0, abs=1e-3)  # "peak speed about 1 m/s"
    p = sim.reference.position(t)
    curve = np.array([_gerono(x)[0] for x in t])
    assert np.abs(p - curve).max() < 2e-5  # the quintics stay on the curve (observed 6.8e-6)


def test_the_figure_eight_tracks_with_the_feedforward():
    res = phuav.simulate(phuav.scenario("figure-eight"), quiet_warnings=True)
    assert res.ok and res.summary()["energy_balance_residual_J"] < 6.2e-8  # observed 6.2e-9
    rows = {r["quantity"]: r["simulation"] for r in res.meta["paper"]["compare"]}
    assert rows["tracking error while the reference moves (this run)"].startswith(
        "with feedforward"
    )
    from phuav.app.paper import tracking_errors

    e_ff, _ = tracking_errors(res.to_pandas(), 2.0)
    off = phuav.simulate(phuav.scenario("figure-eight", {"controller.feedforward": False}),
                         quiet_warnings=True)  # fmt: skip
    e_off, _ = tracking_errors(off.to_pandas(), 2.0)
    assert e_ff < 0.05 * e_off  # the feedforward removes the damping's lag


def test_the_tracking_figure(tmp_path):
    from phuav.app.plotting import plot_tracking, save_figures

    res = phuav.simulate(phuav.scenario("figure-eight"), quiet_warnings=True)
    res.meta["scenario_name"] = "figure-eight"
    paths = save_figures(res, tmp_path, kind="figure-eight")
    assert tmp_path / "tracking.png" in paths and (tmp_path / "tracking.png").stat().st_size > 1e4
    fig = plot_tracking(res)
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    d = res.to_pandas()
    np.testing.assert_array_equal(lines["reference"].get_xdata(), d["x_d"])
    np.testing.assert_array_equal(lines["actual (Ψ_CS)"].get_ydata(), d["y_cs"])
    err = fig.axes[1].get_lines()[0].get_ydata()  # the position error in mm, as the metric's
    from phuav.app.paper import tracking_errors

    moving = (d.t >= 2.0) & (d.t <= 23.78)
    rms = np.sqrt(np.mean(err[moving.to_numpy()] ** 2)) / 1e3
    assert rms == pytest.approx(tracking_errors(d, 2.0)[0], rel=1e-12)  # the same ticks
    assert fig.get_suptitle() == "figure-eight (realistic): tracking, with the feedforward"
