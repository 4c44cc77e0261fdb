"""The paper's two experiments (Section VII) as properties of the runs.

The full scenarios (160 s and 220 s, about a second each with the compiled
loop) run in CI, next to shortened timelines with the same vehicle, gains,
wall, wind and sensing, and the tilted hover over the twelve seeds the README
quotes.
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
    # the force plateaus near the vehicle's limit: within 10 % of the static
    # limit (the vehicle may tilt a little and gain some), and steady (±0.3 N)
    assert abs(f.mean() - static_limit) < 0.1 * static_limit
    assert f.max() - f.min() < 0.6
    assert df["force_normal"].max() < 1.15 * static_limit
    # in contact throughout the hold, and saturated: one rotor of the pair that
    # `limits` predicts (2 and 5) sits at its lower limit
    assert f.min() > 5.0
    low = [k for k in range(1, 7) if df[f"sat_low_{k}"][hold].mean() > 0.9]
    assert low and set(low) <= {2, 5}
    # stays stable while saturated: attitude within 15° of level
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
    # it holds the tilt: roll within 2° of 25°
    assert abs(df["roll"][at25].median() - 25.0) < 2.0
    dt = float(df["t"].iloc[1] - df["t"].iloc[0])
    off4 = float((df["pwm_4"][at25] <= 0.0).sum() * dt)
    assert off4 > min_off  # rotor 4 commanded to zero: it hovers on five rotors or fewer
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
    check_tilted_hover(res, df, 30.0, 90.0, min_off=5.0)


def test_tilted_hover_full():
    res, df = run("tilted-hover")
    check_tilted_hover(res, df, 130.0, 220.0, min_off=10.0)
    after = df[df["t"] >= 130.0]
    off = after["pwm_4"].to_numpy() <= 0.0
    # rotor 4 goes to zero and later comes back on (wind drift)
    first_off = np.argmax(off)
    assert off.any() and (~off[first_off:]).any()


def test_free_flight_reaches_rest():
    res, df = run("free-flight")
    s = res.summary()
    assert res.ok
    assert s["final_position_error_m"] < 1e-3
    assert np.isfinite(s["settling_time_s"])
    # with realistic actuation H_cl may rise only through the actuation mismatch
    rise = np.diff(df["energy"].to_numpy())
    dmis = np.diff(df["E_mismatch"].to_numpy())
    assert np.all(rise <= dmis + 1e-9)


def test_free_flight_ideal_never_gains_energy():
    res, df = run("free-flight", ideal=True)
    assert np.max(np.diff(df["energy"])) < 1e-9
    assert np.abs(df["balance"]).max() < 1e-8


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
    assert roll_sim == pytest.approx(roll_static, abs=0.3)


def test_simulated_push_limit_matches_the_static_analysis():
    # The force at which rotors 2/5 first reach idle in a slow, noise-free push is
    # the static push limit (3 % for the vehicle's small tilt in contact).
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
    assert df["force_normal"].iloc[first] == pytest.approx(f_static, rel=0.03)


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
    assert 8.0 < min(off) < 11.0 and 24.0 < max(off) < 28.0, off
    assert 0.02 < min(drift) < 0.05 and 0.35 < max(drift) < 0.45, drift
