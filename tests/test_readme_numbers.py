"""Every number the README quotes for the two experiments, to the precision it
quotes (issue [4b/6] item 2): the runs are seeded, so the numbers are the
README's or the README is out of date.  Each value is checked to within half a
unit of its last printed digit; the paper-versus-simulation rows as printed.

The references are the README's own text (copied here, not computed); if a
change of the model moves one of them, update both, and say why in the commit.
"""

from pathlib import Path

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
