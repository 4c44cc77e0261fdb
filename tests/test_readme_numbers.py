"""Every number the README quotes for the two experiments, free flight, and the
tables of "Passivity at the actuator limits" (the failing cases with and without
the tank and the priority allocation, wall-push-stiff, the stronger wind over
seeds 0-11, the contact loss), to the precision it quotes (issue [4b/6] item 2):
the runs are seeded, so the numbers are the README's or the README is out of
date; and the rest of the README's results (the experiments' paragraphs, the log's
size, the animation's speed, the Python API block, `phuav limits`, the idle-thrust
choices, the tank's notes).  Each value is checked to within half a unit of its
last printed digit; the paper-versus-simulation rows as printed.

The references are the README's own text (copied here, not computed); if a
change of the model moves one of them, update both, and say why in the commit.
"""

import warnings
from pathlib import Path

import numpy as np
import pytest

import phuav

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def _quoted(*texts):
    """Each text is in the README as written (a README edit must come here too)."""
    for t in texts:
        assert t in README, f"the README no longer says {t!r}: update this test with it"


@pytest.fixture(scope="module")
def wall():
    return phuav.simulate(phuav.scenario("wall-push"), quiet_warnings=True)


@pytest.fixture(scope="module")
def tilt():
    return phuav.simulate(phuav.scenario("tilted-hover"), quiet_warnings=True)


def _to_digits(value, quoted: str):
    """|value − quoted| within half a unit of the quoted number's last digit."""
    q = float(quoted)
    mant = quoted.split("e")[0]
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    exp = int(quoted.split("e")[1]) if "e" in quoted else 0
    half = 0.5 * 10.0 ** (exp - decimals)
    assert abs(value - q) <= half * (1 + 1e-9), f"{value!r} is not {quoted} to its digits"


def _rows(res):
    return {r["quantity"]: r["simulation"] for r in res.meta["paper"]["compare"]}


def test_the_wall_push_numbers(wall):
    s = wall.summary()
    assert wall.ok and s["reason"] == "finished at t = 160.000 s"
    _to_digits(s["max_position_error_m"], "0.849")
    _to_digits(s["final_position_error_m"], "0.8490")
    _to_digits(s["max_attitude_error_deg"], "11.49")
    _to_digits(s["max_force_normal_N"], "10.26")
    for got, quoted in zip(s["time_saturated_s"], ["0.0", "1.3", "0.0", "0.0", "49.9", "0.0"]):
        _to_digits(got, quoted)
    _to_digits(s["energy_balance_residual_J"], "1.18e-08")
    _to_digits(s["energy_balance_relative"], "2.7e-09")
    assert s["settling_time_s"] != s["settling_time_s"]  # NaN: "not settled"
    _quoted("│ max / final position error │ 0.849 / 0.8490 m",
            "│ max attitude error         │ 11.49 deg",
            "│ max contact force          │ 10.26 N", "0.0, 1.3, 0.0, 0.0, 49.9, 0.0 s",
            "1.18e-08 J (2.7e-09 of max H_cl)", "not settled after the last set-point move",
            "10.11 N mean from t =", "rotor 5 for 39.8 s (of", "9.62 N (static")  # fmt: skip
    rows = _rows(wall)
    assert rows["normal force from the momentum observer, no sensor (phuav's addition)"] == (
        "RMS error 0.096 N from t = 120 s (mean -0.001 N); lag on the ramp 0.20 s (1/K_O = 0.20 s)"
    )
    _quoted("RMS error 0.096 N from", "lag on the ramp", "0.20 s (1/K_O = 0.20 s)")
    assert rows["normal force at the plateau"] == (
        "10.11 N mean from t = 120 s (peak 10.26 N, sensor peak 10.28 N)"
    )
    assert rows["rotors at their lower limit (0 % PWM) on the plateau"] == (
        "rotor 5 for 39.8 s (of 40 s)"
    )
    assert rows["largest push of the vehicle (level hover)"].startswith("9.62 N (static")


def test_the_tilted_hover_numbers(tilt):
    s = tilt.summary()
    assert tilt.ok and s["reason"] == "finished at t = 220.000 s"
    _to_digits(s["settling_time_s"], "29.21")
    _to_digits(s["max_position_error_m"], "0.405")
    _to_digits(s["final_position_error_m"], "0.0072")
    _to_digits(s["max_attitude_error_deg"], "15.05")
    for got, quoted in zip(s["time_saturated_s"], ["26.1", "0.0", "0.0", "25.9", "0.0", "0.0"]):
        _to_digits(got, quoted)
    _to_digits(s["energy_balance_residual_J"], "4.20e-08")
    _to_digits(s["energy_balance_relative"], "4.2e-08")
    _quoted("29.21 s after the last set-point move (t = 130", "0.405 / 0.0072 m", "15.05 deg",
            "26.1, 0.0, 0.0, 25.9, 0.0, 0.0 s", "4.20e-08 J (4.2e-08 of max H_cl)",
            "24.50° mean (largest", "horizontal drift 0.386", "rotor 4: 25.8 s in all,",
            "longest stretch 11.2 s", "rotor 1 for 26.1 s;", "25.9° (static")  # fmt: skip
    rows = _rows(tilt)
    assert rows["roll held for t ≥ 130 s"] == "24.50° mean (largest horizontal drift 0.386 m)"
    assert rows["rotor 4 commanded to zero for t ≥ 130 s"] == (
        "rotor 4: 25.8 s in all, longest stretch 11.2 s"
    )
    assert rows["rotors at their lower limit for t ≥ 130 s"] == (
        "rotor 1 for 26.1 s; rotor 4 for 25.8 s (of 90 s)"
    )
    assert rows["largest static hover roll"].startswith("25.9° (static")


def test_the_digits_helper_can_fail():
    _to_digits(1.2349, "1.235")
    with pytest.raises(AssertionError):
        _to_digits(1.2356, "1.235")
    with pytest.raises(AssertionError):
        _to_digits(1.30e-8, "1.18e-08")


@pytest.mark.parametrize("ideal, residual", [(False, "3.4e-10"), (True, "1.2e-10")])
def test_the_free_flight_numbers(ideal, residual):
    """ "Both runs settle in about 17 s; the energy-balance residuals are 3.4e-10 J
    and 1.2e-10 J" (realistic, then ideal actuation)."""
    _quoted("17 s; the energy-balance residuals are 3.4e-10 J and 1.2e-10 J")
    s = phuav.simulate(phuav.scenario("free-flight", ideal=ideal), quiet_warnings=True).summary()
    _to_digits(s["settling_time_s"], "17")
    _to_digits(s["energy_balance_residual_J"], residual)


# ---------------------------------------------------------------- issue [2/6]'s tables
# The README's "Passivity at the actuator limits" section: each failing case of the
# issue, with the paper's controller, the priority allocation, the tank, and both.
BOTH = ["controller.tank.enabled=true", "vehicle.allocation=priority"]
PRIORITY = ["vehicle.allocation=priority"]
TANK = ["controller.tank.enabled=true"]
OFF = ["controller.tank.governor=false"]
K20 = "controller.K_t=[20,20,20]"
K50 = "controller.K_t=[50,50,50]"
WIND = ["environment.wind.mean=[0,-0.5,0]", "environment.wind.gust_std=0.5"]


def _sim(name, *over):
    return phuav.simulate(phuav.scenario(name, overrides=list(over)), quiet_warnings=True)


def _lost_after_40(res):
    """The share of the ticks after t = 40 s (the push) with the tip off the wall
    (normal force ≤ 0.5 N: a bounce, not the sensor's noise)."""
    d = res.to_pandas()
    return float((d[d.t > 40].force_normal <= 0.5).mean())


#: Initial-position offsets (m) of the runs each losing case is checked on: when a
#: vehicle is lost near the force limit is chaotic (README, "When a vehicle is lost
#: is chaotic"), so one run's time would check this CPU's round-off, not the model.
PERTURB = (0.0, 1e-12, -1e-12, 1e-11, -1e-11)


def lost(res):
    """The run was lost (diverged), not stopped for another reason."""
    return not res.ok and "diverged" in res.reason()


def perturbed_runs(name, over, record="full"):
    """The scenario run from each initial position of PERTURB, one at a time."""
    from phuav.app.schema import build

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = phuav.scenario(name, overrides=list(over))
        sim, H0, T0 = build(sc)
    for dx in PERTURB:
        H = np.array(H0)
        H[0, 3] += dx
        yield sim.run(sc.duration, H0=H, T0=T0, record=record)


def _lost_times(name, over):
    """End times of the runs of PERTURB (NaN for a run that holds)."""
    out = []
    for res in perturbed_runs(name, over, record="summary"):
        assert lost(res) or res.ok, res.reason()  # lost or held; never another failure
        out.append(res.end_time(0) if lost(res) else float("nan"))
    return np.array(out)


@pytest.mark.parametrize(
    "name, over, lo, hi, need, text",
    [
        ("wall-push", [K20], 108, 157, 5, "diverges at t = 108–157 s"),
        ("wall-push", [K20, *PRIORITY], 123.5, 124.5, 5, "| diverges at 123.6–124 s |"),
        ("wall-push", [K20, *TANK, *OFF], 121, 148, 5, "tank only then diverges, at 121–148 s"),
        ("wall-push", ["sensing.latency=0.02"], 19.4, 23.3, 5,
         "diverges at first contact, 19.4–23.3 s"),
        ("wall-push", ["sensing.latency=0.02", *PRIORITY], 15.7, 15.9, 5,
         "| diverges at 15.7–15.9 s |"),
        ("wall-push", ["sensing.latency=0.03"], 20.5, 31.7, 5, "| diverges at 20.5–31.7 s |"),
        ("wall-push", [K50], 73, 95, 5, "diverges at 73–95 s (on wall-push)"),
        ("wall-push", [K50, *TANK], 83, 101, 5, "diverges at 83–101 s (on wall-push)"),
        ("wall-push-stiff", [K50, *OFF], 99, 159, 3,
         "diverges at 99–159 s (not by the end, 160 s, in 2 of 15 runs)"),
        ("wall-push-stiff", ["sensing.latency=0.03", "controller.tank.max_yield_deg=20"], 140, 160,
         3, "is lost at t = 140–160 s (13 of 15 runs)"),
    ],
)  # fmt: skip
def test_the_cases_that_diverge(name, over, lo, hi, need, text):
    """Each losing case of the README's table, run five times a few picometres
    apart: at least ``need`` of them are lost (all five, but for the two cases the
    README says are not lost by the end in 2 of 15 runs), the median of their loss
    times is in the quoted range widened by a quarter of its width on each side, and
    each one within half a width.  The quoted range is the min-max of 15 runs on an
    AMD EPYC VM and the unperturbed run on the Intel Xeon VM of the earlier quotes,
    rounded outward; these five are among those 15 (on the AMD VM, K_t = 20: 112.08,
    109.62, 130.67, 118.90 and 111.28 s), so the margin is for another CPU, whose
    runs are new samples of the same spread (a median of five outside the min-max
    of sixteen ~2 % of the time).  A change of the model that moves the losses by
    more than a quarter of the spread fails it."""
    t = _lost_times(name, over)
    lost = t[~np.isnan(t)]
    assert len(lost) >= need, f"{len(lost)} of {len(t)} runs lost: {t}"
    w = hi - lo
    med = float(np.median(lost))
    assert lo - w / 4 <= med <= hi + w / 4, (
        f"median loss time {med:.2f} s (of {t}), quoted {lo}–{hi} s"
    )
    assert np.all((lost >= lo - w / 2) & (lost <= hi + w / 2)), f"{t}: quoted {lo}–{hi} s"
    _quoted(text)


L2, L3 = "sensing.latency=0.02", "sensing.latency=0.03"


@pytest.mark.parametrize(
    "name, over, peak, att, lost",
    [
        ("wall-push", [K20, *TANK], None, "16", None),
        ("wall-push", [L2, *TANK], None, "17", None),
        ("wall-push", [L3, *TANK], None, "23", None),
        ("wall-push", [L2, *BOTH], "11.3", "16", "0.3"),
        ("wall-push", [L3, *BOTH], "11.1", "22", "0.15"),
        ("wall-push-stiff", [L2], "13.8", "33", "0.1"),
        ("wall-push-stiff", [L3], "20.4", "40", "0.1"),
        ("wall-push", [L2, *BOTH, *OFF], "11.2", "22", "0.3"),
        ("wall-push", [L3, *BOTH, *OFF], "11.3", "23", "0.15"),
        ("wall-push-stiff", [L2, *OFF], "14.3", "46", "0.1"),
        ("wall-push-stiff", [L3, *OFF], "20.4", "58", "0.1"),
    ],
)
def test_the_cases_that_hold(name, over, peak, att, lost):
    res = _sim(name, *over)
    s = res.summary()
    assert res.ok, res.reason()
    _to_digits(s["max_attitude_error_deg"], att)
    if peak is not None:
        _to_digits(s["max_force_normal_N"], peak)
        _to_digits(100.0 * _lost_after_40(res), lost)
    _quoted(
        "**holds** (16° max attitude error)", "**holds** (17°)", "**holds** (23°)",
        "**holds**: 11.3 N peak, 16°, contact lost 0.3 %",
        "**holds**: 11.1 N peak, 22°, contact lost 0.15 %",
        "**holds**: 13.8 / 20.4 N peak, 33° / 40° max attitude error, contact lost 0.1 %",
        "holds: 11.2 N peak, 22°, contact lost 0.3 %",
        "holds: 11.3 N peak, 23°, contact lost 0.15 %", "holds: 14.3 / 20.4 N peak, 46° / 58° |",
        "(33° and\n  40° at 20 and 30 ms, of which 15° is the yield)",
    )  # fmt: skip


def test_thirty_ms_with_the_tank_alone_and_no_governor_flips_over_at_the_wall():
    """ "flips over at the wall with 30 ms of latency": the run ends, but upside down."""
    s = _sim("wall-push", "sensing.latency=0.03", *TANK, *OFF).summary()
    assert s["max_attitude_error_deg"] > 170.0 and s["max_force_normal_N"] > 100.0
    _quoted("flips\nover at the wall with 30 ms of latency")


def test_the_stiffest_spring_is_held():
    """The table's K_t = 50 N/m cell with both: "12.7 N over the last 20 s, 23°"."""
    res = _sim("wall-push-stiff", K50)
    assert res.ok, res.reason()
    d = res.to_pandas()
    _to_digits(d[d.t > 140].force_normal.mean(), "12.7")
    _to_digits(res.summary()["max_attitude_error_deg"], "23")
    _quoted("**holds**: 12.7 N over the last 20 s, 23° |")


def test_the_wall_push_stiff_numbers():
    """The table's "both" cell for K_t = 20 (the built-in wall-push-stiff; the same
    run as `wall-push --set K_t=[20,20,20]` with the tank and priority), the
    paragraph under the table, and the same without the governor."""
    res = _sim("wall-push-stiff")
    same = _sim("wall-push", K20, *BOTH)
    d_same = same.to_pandas()  # wall-push runs the wrench observer, which only adds columns
    assert res.to_pandas().equals(d_same.drop(columns=[c for c in d_same if "W_est" in c]))
    s, d = res.summary(), res.to_pandas()
    _to_digits(d[d.t > 140].force_normal.mean(), "12.5")
    _to_digits(s["max_force_normal_N"], "12.7")
    _to_digits(s["max_attitude_error_deg"], "15")
    first = d[d.ctrl_gov_s < 1.0].iloc[0]  # the governor stops the set-point
    _to_digits(first.t, "75.5")
    _to_digits(first.force_normal, "9.1")
    _to_digits(d[np.degrees(d.ctrl_att_yield) >= 15.0 - 1e-9].t.iloc[0], "120")  # the cap
    end = d.iloc[-1]
    _to_digits(end.x_d - end.ctrl_sp_9, "0.22")
    _to_digits(end.ctrl_tank_ref, "4.05")
    assert abs(end.ctrl_tank_ref / end.E_ref - 1.0) < 0.0002  # "agreeing ... to 0.02 %"
    _to_digits(d.ctrl_tank.min(), "1.04")
    _to_digits(s["time_saturated_s"][4], "16")  # rotor 5 at idle
    _to_digits(s["energy_balance_residual_J"], "1.2e-8")
    _to_digits(s["energy_balance_relative"], "3.0e-9")
    assert 0.1 - 1e-12 <= d.ctrl_tank.min() and d.ctrl_tank.max() <= 10.0 + 1e-12
    assert end.ctrl_tank_unpaid == 0.0
    _quoted(
        "12.5 N over the last 20 s (12.7 N peak), 15° max attitude error",
        "at t = 75.5 s, at 9.1 N, the governor stops", "its 15° cap at t = 120 s",
        "settles at 12.5 N", "ends 0.22 m short", "(4.05 J of set-point energy",
        "`E_ref` to 0.02 %", "(its\nlowest 1.04 J)", "idle for 16 s, against 82 s",
        "(1.2e-8 J, 3.0e-9 of max\nH_cl)",
    )  # fmt: skip
    # without the governor: the tank alone retreats the set-point
    res = _sim("wall-push-stiff", *OFF)
    s, d = res.summary(), res.to_pandas()
    _to_digits(d[d.t > 140].force_normal.mean(), "11.5")
    _to_digits(s["max_force_normal_N"], "13.0")
    _to_digits(s["max_attitude_error_deg"], "34")
    _to_digits(d[d.t <= 97].E_ref.iloc[-1], "4.5")  # the ramp's spring energy by 97 s
    assert 96.0 < d[d.ctrl_tank <= 0.1 + 1e-6].t.iloc[0] < 97.0  # the tank empties
    end = d.iloc[-1]
    _to_digits(end.x_d - end.ctrl_sp_9, "0.27")  # the virtual set-point's retreat
    _to_digits(s["time_saturated_s"][4], "82")  # rotor 5 at idle
    assert end.ctrl_tank_unpaid == 0.0
    _quoted(
        "holds: 11.5 N over the last 20 s (13.0 N peak), 34° |", "4.5 J by t = 97 s",
        "(it ends 0.27 m short)", "settles at\n11.5 N, with 34°",
    )  # fmt: skip


@pytest.mark.parametrize(
    "over, seed3, lo, hi",
    [
        ([], "8.1", "0.8", "11.5"),
        (PRIORITY, "7.8", "0.8", "11.5"),
        (BOTH, "0.19", "0.08", "0.21"),
        (TANK, "0.18", "0.08", "0.24"),
        (BOTH + OFF, "8.9", "0.8", "12.4"),
        (["vehicle.allocation=priority-force"], "7.9", None, None),
    ],
)
def test_the_stronger_wind_drifts(over, seed3, lo, hi):
    """The tilted hover in 0.5 m/s of wind and 0.5 m/s of gusts, seeds 0–11 (seed 3
    the issue's): the largest position error of each run."""
    seeds = range(12) if lo is not None else [3]
    runs = {k: _sim("tilted-hover", *WIND, *over, f"seed={k}") for k in seeds}
    drift = {k: r.summary()["max_position_error_m"] for k, r in runs.items()}
    _to_digits(drift[3], seed3)
    if lo is not None:
        _to_digits(min(drift.values()), lo)
        _to_digits(max(drift.values()), hi)
    if not over:  # the section on the wind quotes the paper's controller over seeds 0-7
        _to_digits(max(drift[k] for k in range(8)), "10.8")
        _quoted("drifts 0.8–10.8 m over\n  seeds 0–7")
    if over == BOTH:  # what it gives up: roll, by the yield
        yielded = [r.to_pandas().ctrl_att_yield.max() for r in runs.values()]
        _to_digits(np.degrees(max(yielded)), "9.0")
    _quoted("drifts 8.1 m (seeds 0–11: 0.8–11.5 m) | 7.8 m (0.8–11.5 m); `priority-force`: "
            "7.9 m | 0.18 m (0.08–0.24 m) | **0.19 m (seeds 0–11: 0.08–0.21 m)**, yielding at "
            "most 9.0° of roll | 8.9 m (0.8–12.4 m) |",
            "the position holds within 0.21 m over the twelve seeds")  # fmt: skip


def test_the_contact_loss_table():
    from phuav.app.schema import build, load_scenario
    from phuav.sim.results import contact_loss_metrics

    cells = {
        "true": ("2.90", "8.3", "0.94", "0.77", "0.866", "1.4e-8"),
        "false": ("4.33", "10.1", "1.04", "0.93", "0.867", "1.9e-8"),
    }
    speed = {}
    for tank, quoted in cells.items():
        over = [f"controller.tank.enabled={tank}"]
        res = _sim("contact-loss", *over)
        with warnings.catch_warnings():  # its K_o's Assumption 1 warning, as in _sim
            warnings.simplefilter("ignore")
            sim, _, _ = build(load_scenario("contact-loss", overrides=over))
        w = sim.environment.wall
        m = contact_loss_metrics(res, w.until, w.point, w.normal, sim.vehicles[0].H_B_E[:3, 3])
        d = res.to_pandas()
        got = (m["spring_energy_before_J"], d[(d.t > 70) & (d.t < 80)].force_normal.mean(),
               m["peak_speed_after_m_s"], m["peak_kinetic_energy_after_J"],
               m["overshoot_past_wall_m"], res.summary()["energy_balance_residual_J"])  # fmt: skip
        for g, q in zip(got, quoted):
            _to_digits(g, q)
        speed[tank] = m["peak_speed_after_m_s"]
        if tank == "true":
            b = d[d.t < 80].iloc[-1]
            _to_digits(0.85 - (b.x_d - b.ctrl_sp_9), "0.70")  # the virtual set-point's depth
            _to_digits(d[(d.t > 80) & (d.t <= 82)].ctrl_tank.max(), "3.0")  # the refill
    _to_digits(100.0 * (1.0 - speed["true"] / speed["false"]), "9")
    _to_digits(0.5 * 12.0 * 0.85**2, "4.33")
    _quoted("| 2.90 J | 8.3 N | 0.94 m/s | 0.77 J | 0.866 m |",
            "| 4.33 J (½ · 12 · 0.85²) | 10.1 N (saturated) | 1.04 m/s | 0.93 J | 0.867 m |",
            "1.4e-8 J, 1.9e-8 J without the tank", "stops 0.70 m into the wall, at 8.3 N",
            "differs by 9 % in speed", "(to 3.0 J within 2 s)")  # fmt: skip


# ---------------------------------------------------------------- the rest of the README
def _block(after: str, fence: str = "```") -> str:
    """The README's code block that follows the text ``after``."""
    i = README.index(after)
    start = README.index(fence, i)
    start = README.index("\n", start) + 1
    return README[start : README.index("```", start)]


def test_the_experiments_described_in_words(wall, tilt):
    """The paragraphs under the two experiments' printouts."""
    d = wall.to_pandas()
    plateau = d[d.t > 120]
    yaw, pitch, roll = plateau[["yaw", "pitch", "roll"]].mean()  # the log is in degrees
    _to_digits(yaw, "-8")
    _to_digits(pitch, "5")
    _to_digits(roll, "-2")
    m = plateau.force_normal.mean()
    _to_digits(m, "10.1")
    _to_digits(d[d.force_normal >= 0.99 * m].t.iloc[0], "115")  # where the plateau starts
    _to_digits(100.0 * (m / 9.62 - 1.0), "5")  # above the static limit (9.62 N: limits)
    _to_digits(plateau.pwm_2.mean(), "22.5")  # the other member of the pair 2/5
    _quoted("plateaus at 10.1 N from t ≈ 115 s", "(yaw ≈ −8°, pitch ≈ +5°, roll ≈ −2°)",
            "static limit by 5 %", "rotor 2 recovers to ≈ 22.5 %")  # fmt: skip
    e = tilt.to_pandas()
    _to_digits(e[(e.sat_low_1 > 0) | (e.sat_low_4 > 0)].t.iloc[0], "143")  # first touch
    both = ((e.sat_low_1 > 0) & (e.sat_low_4 > 0)).to_numpy()
    edges = np.flatnonzero(np.diff(both.astype(int)))  # the longest stretch of both at zero
    runs = [(e.t.iloc[b + 1], e.t.iloc[a + 1]) for a, b in zip(edges[1::2], edges[::2])]
    start, end = max(runs, key=lambda r: r[1] - r[0])
    _to_digits(start, "147")
    _to_digits(end, "159")
    h = e[e.t >= 130]
    drift = np.hypot(h.x - h.x_d, h.y - h.y_d).to_numpy()
    _to_digits(100.0 * drift.max(), "39")
    _to_digits(h.t.iloc[int(np.argmax(drift))], "156")
    _to_digits(e[e.t > end + 1][["pwm_1", "pwm_4"]].max().max(), "7")  # the chatter after
    _quoted("first touch zero at t ≈ 143 s and stay there from 147 s to 159 s",
            "39 cm off its position (largest at t = 156 s)", "between 0 and ≈ 7 %")  # fmt: skip


def test_the_log_files(wall, tilt, tmp_path):
    """ "about 85 columns ...; 91 in wall-push ...; about 25 MB (wall-push) and 28 MB
    (tilted-hover)"."""
    for res, mb, name, ncol in ((wall, "25", "w", 91), (tilt, "28", "t", 85)):
        assert len(res.to_pandas().columns) == ncol
        path = res.save(tmp_path / name) / "log.csv"
        _to_digits(path.stat().st_size / 1e6, mb)
    _quoted("about 85 columns", "91 in wall-push, whose wrench observer adds `W_est_*`",
            "about 25 MB (wall-push) and 28 MB (tilted-hover)")  # fmt: skip


def test_the_animation_plays_a_160_s_run_at_the_quoted_speed():
    """ "played at 10.7× real time": a 160 s run in 15 s (300 frames at 20 fps)."""
    from phuav.app.animation import _frames

    frames, speed = _frames(np.arange(16001) * 0.01, 20, None, 300)
    _to_digits(speed, "10.7")
    _to_digits(len(frames) / 20, "15")
    _quoted('played at 10.7× real time": a 160 s run in\n15 s')


def test_the_python_api_example(tmp_path, monkeypatch):
    """The README's Python API block runs as written and prints what its comments say."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    code = _block("## Python API", "```python")
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the README's own code
    assert ns["res"].reason() == "finished at t = 20.000 s"
    _to_digits(ns["res"].summary()["settling_time_s"], "17.62")
    assert "# finished at t = 20.000 s" in code and "# 17.62" in code
    assert (tmp_path / "out" / "my-run" / "log.csv").exists()


def test_the_limits_printout(capsys):
    """`phuav limits` prints exactly the README's block (every limit, to its digits)."""
    from phuav.app.cli import main

    assert main(["limits"]) == 0
    block = _block("## `phuav limits`")
    assert block.startswith("$ phuav limits\n")
    assert capsys.readouterr().out.strip() == block.removeprefix("$ phuav limits\n").strip()


def test_the_idle_thrust_choices():
    """ "0.4899 N gives 25.00° exactly but a 9.27 N push, 0.2003 N gives 10.00 N but
    26.89°, 0 N (ideal rotors) gives 28.2° and 10.5 N ... roll limit 25.9° (+3.7 %),
    static push limit 9.62 N (−3.8 %)"."""
    from phuav.control import limits as L

    fit = L.fit_idle_thrust()
    _to_digits(fit.thrust_min, "0.3496")
    cases = [(fit.thrust_min_roll_exact, "25.00", "9.27"),
             (fit.thrust_min_push_exact, "26.89", "10.00"), (0.0, "28.2", "10.5")]  # fmt: skip
    for idle, roll, push in cases:
        v = phuav.Hexarotor.betax(thrust_min=idle)
        _to_digits(L.max_hover_roll(v).degrees, roll)
        _to_digits(L.max_push_force(v).value, push)
    _to_digits(fit.thrust_min_roll_exact, "0.4899")
    _to_digits(fit.thrust_min_push_exact, "0.2003")
    _to_digits(100.0 * (fit.max_roll_deg / 25.0 - 1.0), "3.7")
    _to_digits(100.0 * (fit.max_push / 10.0 - 1.0), "-3.8")
    _quoted("Idle thrust 0.3496 N", "0.4899 N gives 25.00° exactly but a 9.27 N\n  push",
            "0.2003 N gives 10.00 N but 26.89°, 0 N (ideal rotors) gives 28.2° and\n  10.5 N",
            "25.9° (+3.7 %), static push limit 9.62 N (−3.8 %)")  # fmt: skip


def test_the_numbers_of_the_tank_notes():
    """β's mean at 30 ms; the spring energy at the force limit for K_t = 50; the wall's
    damping ratio at 1 mm; a push of 12.75 N at K_t = 15 (examples/parameter_sweep.py
    checks that it is lost)."""
    res = _sim("wall-push", "sensing.latency=0.03", *BOTH)
    _to_digits(res.to_pandas().ctrl_beta.mean(), "0.45")
    _to_digits(0.5 * 9.62**2 / 50.0, "0.9")
    sc = phuav.scenario("wall-push")
    k, c, m = sc.environment.wall.stiffness, sc.environment.wall.damping, sc.vehicle.mass
    _to_digits(c * 1e-3 / (2.0 * np.sqrt(k * m)), "0.4")  # c d against 2 √(k m), d = 1 mm
    _to_digits(15.0 * 0.85, "12.75")
    _quoted("(to 0.45 of K_d on average at 30 ms)", "(½ F²/K ≈ 0.9 J)",
            "≈ 0.4 of critical damping at 1 mm", "lost at 15 N/m (12.75 N)")  # fmt: skip


def test_the_figure_eight_table():
    from phuav.app.paper import tracking_errors

    rows = []
    for ff in (True, False):
        sc = phuav.scenario("figure-eight", {"controller.feedforward": ff})
        rows.append(tracking_errors(phuav.simulate(sc, quiet_warnings=True).to_pandas(), 2.0))
    (p1, a1), (p0, a0) = rows
    _to_digits(1e3 * p1, "6.9")
    _to_digits(a1, "0.09")
    _to_digits(1e3 * p0, "345.3")
    _to_digits(a0, "0.08")
    _to_digits(7.0 * 0.5 / 12.0, "0.29")
    ideal = phuav.simulate(phuav.scenario("figure-eight", {"ideal": True}), quiet_warnings=True)
    _to_digits(1e3 * tracking_errors(ideal.to_pandas(), 2.0)[0], "2.0")
    _quoted("| with the feedforward | 6.9 mm | 0.09° |",
            "| without (the paper's law chasing the set-point) | 345.3 mm | 0.08° |",
            "`k_d v / k_t` (0.29 m at\n0.5 m/s)", "(2.0 mm ideal,\n6.9 mm realistic)")  # fmt: skip


def test_the_wall_slide_table():
    from phuav.app.paper import slide_errors

    got = []
    for as_sensed in (False, True):
        sc = phuav.scenario("wall-slide", {"sensing.observer.as_sensed": as_sensed})
        got.append(slide_errors(phuav.simulate(sc, quiet_warnings=True).to_pandas(), 30.0, 50.0))
    (f0, t0), (f1, t1) = got
    _to_digits(f0, "0.131")
    _to_digits(1e3 * t0, "131.3")
    _to_digits(f1, "0.117")
    _to_digits(1e3 * t1, "131.6")
    _to_digits((0.3 * 5.0 + 7.0 * 0.05) / 12.0, "0.15")
    _quoted("| the wall's F/T sensor | 0.131 N | 131.3 mm |",
            "(`--set sensing.observer.as_sensed=true`) | 0.117 N | 131.6 mm |",
            "`(μ F_n + k_d v)/k_t` ≈ 0.15 m", "(5.0 N RMS)", "(0.117 N: tests/test_force.py)",
            "the guard stops the tip\n6 mm past the wall")  # fmt: skip
    # the guard's 6 mm (tests/test_force.py checks it against 2 cm; here to its digits)
    d = phuav.simulate(phuav.scenario("wall-slide", {"environment.wall.until": 40.0}),
                       quiet_warnings=True).to_pandas()  # fmt: skip
    _to_digits(1e3 * (d[d.t > 40.0].x_cs.max() - 1.0), "6")
    for as_sensed, quoted in ((False, "5.0"), (True, "0.117")):  # a sensor 250x noisier
        sc = phuav.scenario("wall-slide", {"environment.wall.sensor.noise_std": 5.0,
                                           "sensing.observer.as_sensed": as_sensed})  # fmt: skip
        _to_digits(slide_errors(phuav.simulate(sc, quiet_warnings=True).to_pandas(), 30, 50)[0],
                   quoted)  # fmt: skip
