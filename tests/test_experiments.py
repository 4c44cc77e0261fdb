"""The paper's two experiments (Section VII) as properties of the runs.

The full scenarios (160 s and 220 s, about a second each with the compiled
loop) run in CI, next to shortened timelines with the same vehicle, gains,
wall, wind and sensing, and the tilted hover over the twelve seeds the README
quotes.

Tolerances, by class: energy balances close to RKMK4 truncation error at
h = 1 ms, bounded at 10x the observed (and README-quoted) residual; the runs
are seeded, so forces, roll, drift and rotor-off times are deterministic and
their bounds sit a few times above the observed deviation from the README's
numbers (or the static analysis of `phuav limits`); "stays stable" limits
(attitude, contact, force overshoot) are specifications, not accuracies.
"""

import warnings

import numpy as np
import pytest

from phuav.app.schema import build, load_scenario
from phuav.control import limits
from phuav.model.vehicle import Hexarotor


def run(name, **overrides):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario(name, overrides)
        sim, H0, T0 = build(sc)
    res = sim.run(sc.duration, H0=H0, T0=T0)
    return res, res.to_pandas()


def short_wall_push():
    # approach in 5 s, then 5 cm/s into the wall (the paper: "slowly"; 1 cm/s in
    # the full scenario), to 0.85 m past it (10.2 N demanded), hold 15 s
    kf = [
        {"t": 0.0, "position": [0.5, 0.0, 1.5]},
        {"t": 6.0, "position": [1.0, 0.0, 1.5]},
        {"t": 8.0, "position": [1.0, 0.0, 1.5]},
        {"t": 25.0, "position": [1.85, 0.0, 1.5]},
    ]
    return run("wall-push", **{"reference.keyframes": kf, "duration": 40.0})


def check_wall_push(res, df, t_hold):
    veh = Hexarotor.betax()
    static_limit = limits.max_push_force(veh).value
    assert res.ok
    hold = df["t"] >= t_hold
    f = df["force_normal"][hold]
    # the force plateaus near the vehicle's limit: the vehicle tilts a little in
    # contact and gains 5 % over the level-hover static limit (README: 10.11 N,
    # "exceeds ... by 5 %"; seeded, observed +5.09 % full, +5.13 % short)
    assert abs(f.mean() / static_limit - 1.05) < 0.01
    # and steady (a spec: ±0.3 N; observed 0.30 N and 0.28 N peak to peak)
    assert f.max() - f.min() < 0.6
    # a spec, no large overshoot: observed peak 6.6 % above the static limit
    assert df["force_normal"].max() < 1.15 * static_limit
    # in contact throughout the hold, and saturated: one rotor of the pair that
    # `limits` predicts (2 and 5) sits at its lower limit (a spec; observed min 9.96 N)
    assert f.min() > 5.0
    low = [k for k in range(1, 7) if df[f"sat_low_{k}"][hold].mean() > 0.9]
    assert low and set(low) <= {2, 5}
    # stays stable while saturated: attitude within 15° of level (a spec;
    # observed 9.0° full, 10.7° short)
    assert np.abs(df[["roll", "pitch", "yaw"]][hold]).max().max() < 15.0
    # and the energy books balance through it all: the residual is integration
    # error, 3e-9 J (short) and 1.18e-8 J (full, the README's number); 10x each
    full = df["t"].iloc[-1] > 100.0
    assert np.abs(df["balance"]).max() < (1.2e-7 if full else 3e-8)


def test_wall_push_short():
    res, df = short_wall_push()
    check_wall_push(res, df, t_hold=28.0)


def test_wall_push_full():
    res, df = run("wall-push")
    check_wall_push(res, df, t_hold=118.0)


def check_tilted_hover(res, df, t25, t_end, min_off):
    assert res.ok
    at25 = (df["t"] >= t25 + 15.0) & (df["t"] <= t_end)
    # it holds the tilt: seeded, observed median within 0.02° of 25° (both runs)
    assert abs(df["roll"][at25].median() - 25.0) < 0.2
    dt = float(df["t"].iloc[1] - df["t"].iloc[0])
    off4 = float((df["pwm_4"][at25] <= 0.0).sum() * dt)
    # rotor 4 commanded to zero: it hovers on five rotors or fewer (seeded: observed
    # 25.8 s full, the README's number, and 8.3 s short)
    assert off4 > min_off
    drift = np.hypot(df["x_cs"] - df["x_d"], df["y_cs"] - df["y_d"])
    full = df["t"].iloc[-1] > 100.0
    # drifts in the wind but is not lost: 0.041 m (short), 0.386 m (full: the
    # README's number, which test_readme_numbers checks to its digits)
    assert drift.max() < (0.5 if full else 0.1)
    # integration error: 1.8e-8 J (short), 4.2e-8 J (full, the README's); 10x each
    assert np.abs(df["balance"]).max() < (4.2e-7 if full else 1.8e-7)


def test_tilted_hover_short():
    # 0 -> 15 -> 25 deg at 10 s and 30 s, then 60 s of hovering at 25 deg
    kf = [
        {"t": 0.0, "position": [0.0, 0.0, 1.5], "rpy_deg": [0.0, 0.0, 0.0]},
        {"t": 10.0, "position": [0.0, 0.0, 1.5], "rpy_deg": [15.0, 0.0, 0.0]},
        {"t": 30.0, "position": [0.0, 0.0, 1.5], "rpy_deg": [25.0, 0.0, 0.0]},
    ]
    res, df = run("tilted-hover", **{"reference.keyframes": kf, "duration": 90.0})
    check_tilted_hover(res, df, 30.0, 90.0, min_off=7.0)


def test_tilted_hover_full():
    res, df = run("tilted-hover")
    check_tilted_hover(res, df, 130.0, 220.0, min_off=23.0)
    after = df[df["t"] >= 130.0]
    off = after["pwm_4"].to_numpy() <= 0.0
    # rotor 4 goes to zero and later comes back on (wind drift)
    first_off = np.argmax(off)
    assert off.any() and (~off[first_off:]).any()


def test_free_flight_reaches_rest():
    res, df = run("free-flight")
    s = res.summary()
    assert res.ok
    # no sensing noise here: still converging at 30 s, observed 5.9e-6 m
    assert s["final_position_error_m"] < 5e-5
    assert np.isfinite(s["settling_time_s"])
    # with realistic actuation H_cl may rise only through the actuation mismatch;
    # 1e-9 J allows the balance's integration error (README: 3.4e-10 J); observed
    # max(rise − dmis) = −3.8e-9 J, the damping's slack
    rise = np.diff(df["energy"].to_numpy())
    dmis = np.diff(df["E_mismatch"].to_numpy())
    assert np.all(rise <= dmis + 1e-9)


def test_free_flight_ideal_never_gains_energy():
    res, df = run("free-flight", ideal=True)
    # never rises, to integration error; observed max ΔH_cl = −3.2e-9 J: it always falls
    assert np.max(np.diff(df["energy"])) < 1e-9
    # RKMK4 at h = 1 ms; README and observed: 1.2e-10 J
    assert np.abs(df["balance"]).max() < 1.2e-9


def test_simulated_roll_limit_matches_the_static_analysis():
    # Ramp the desired roll slowly through the limit without wind or noise: the
    # roll at which rotor 4 (with its twin 1) first reaches idle is the static
    # limit of `phuav limits` (the ramp is quasi-static: 0.1 °/s).
    kf = [
        {"t": 0.0, "position": [0.0, 0.0, 1.5], "rpy_deg": [22.0, 0.0, 0.0]},
        {"t": 5.0, "position": [0.0, 0.0, 1.5], "rpy_deg": [22.0, 0.0, 0.0]},
        {"t": 65.0, "position": [0.0, 0.0, 1.5], "rpy_deg": [28.0, 0.0, 0.0]},
    ]
    over = {
        "reference.keyframes": kf,
        "reference.interpolation": "linear",
        "duration": 65.0,
        "initial.rpy_deg": [22.0, 0.0, 0.0],
        "environment.wind": None,
        "sensing.position_noise": 0.0,
        "sensing.attitude_noise": 0.0,
        "sensing.gyro_noise": 0.0,
        "sensing.velocity_noise": 0.0,
        "sensing.latency": 0.0,
    }
    res, df = run("tilted-hover", **over)
    first = int(np.argmax(df["sat_low_4"].to_numpy() > 0))
    assert first > 0
    roll_sim = df["roll"].iloc[first]
    roll_static = np.degrees(limits.max_hover_roll(Hexarotor.betax()).value)
    # quasi-static: one tick of the 0.1 °/s ramp is 0.001°, and the tracking lag
    # is small; observed 0.0017° off
    assert roll_sim == pytest.approx(roll_static, abs=0.015)


def test_simulated_push_limit_matches_the_static_analysis():
    # The force at which rotors 2/5 first reach idle in a slow, noise-free push is
    # the static push limit, but for the vehicle's small tilt in contact: observed
    # 0.042 % off (the 5 % gain of the saturated plateau comes later).
    kf = [
        {"t": 0.0, "position": [0.99, 0.0, 1.5]},
        {"t": 2.0, "position": [1.0, 0.0, 1.5]},
        {"t": 62.0, "position": [1.9, 0.0, 1.5]},
    ]
    over = {
        "reference.keyframes": kf,
        "duration": 62.0,
        "initial.position": [0.49, 0.0, 1.5],
        "sensing.position_noise": 0.0,
        "sensing.attitude_noise": 0.0,
        "sensing.gyro_noise": 0.0,
        "sensing.velocity_noise": 0.0,
        "sensing.latency": 0.0,
    }
    res, df = run("wall-push", **over)
    sat = (df["sat_low_2"] > 0) | (df["sat_low_5"] > 0)
    first = int(np.argmax(sat.to_numpy()))
    assert first > 0
    f_static = limits.max_push_force(Hexarotor.betax()).value
    assert df["force_normal"].iloc[first] == pytest.approx(f_static, rel=3e-3)


def test_tilted_hover_over_seeds_as_the_readme_says():
    # README: "over seeds 0-11 the simulation gives 9-26 s [of rotor 4 at zero PWM at
    # 25 deg] and a largest drift of 3-39 cm"; every seed hovers on, none is lost.
    off, drift = [], []
    for seed in range(12):
        res, df = run("tilted-hover", seed=seed)
        assert res.ok, seed
        at25 = df["t"] >= 130.0
        off.append(float((df["pwm_4"][at25] <= 0.0).sum() * 0.01))
        d = np.hypot(df["x_cs"] - df["x_d"], df["y_cs"] - df["y_d"])
        drift.append(float(d[at25].max()))
    # seeded, so deterministic: the README's numbers to their last digit (within half
    # a unit of it); observed 9.41-25.85 s and 2.58-38.57 cm
    assert abs(min(off) - 9) <= 0.5 and abs(max(off) - 26) <= 0.5, off
    assert abs(100 * min(drift) - 3) <= 0.5 and abs(100 * max(drift) - 39) <= 0.5, drift
