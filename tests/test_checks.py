"""The shared input checks (phuav.model.checks): one message per kind of mistake."""

import numpy as np
import pytest

from phuav.model import checks


def test_finite_refuses_nan_inf_and_non_numbers():
    np.testing.assert_array_equal(checks.finite("x", [1, 2]), [1.0, 2.0])
    with pytest.raises(ValueError, match="x contains NaN or Inf"):
        checks.finite("x", [1.0, np.nan])
    with pytest.raises(ValueError, match="x must be a real number or array; got 'ten'"):
        checks.finite("x", "ten")


def test_positive_and_nonneg_name_the_unit():
    assert checks.positive("mass", 1.5, "kg") == 1.5
    with pytest.raises(ValueError, match="mass must be > 0 kg; got 0.0"):
        checks.positive("mass", 0.0, "kg")
    assert checks.nonneg("latency", 0.0, "s") == 0.0
    with pytest.raises(ValueError, match=r"latency must be a finite number >= 0 \(s\)"):
        checks.nonneg("latency", -1.0, "s")


def test_matrix_forms():
    np.testing.assert_array_equal(checks.matrix("K", [1, 2, 3], 3, "N/m"), np.diag([1, 2, 3]))
    full = [[2.0, 1.0], [1.0, 3.0]]
    np.testing.assert_array_equal(checks.matrix("K", full, 2, "N/m"), full)
    flat = [2.0, 1.0, 1.0, 3.0]
    np.testing.assert_array_equal(checks.matrix("K", flat, 2, "N/m", row_major=True), full)
    with pytest.raises(ValueError, match=r"K must have 2 entries \(the diagonal\), or be a 2x2"):
        checks.matrix("K", flat, 2, "N/m")
    with pytest.raises(ValueError, match=r"J must be a 3x3 matrix \(kg m\^2\); got shape \(3,\)"):
        checks.matrix("J", [1, 2, 3], 3, "kg m^2", diagonal=False)
    with pytest.raises(ValueError, match=r"K must be symmetric; max \|K − Kᵀ\| = 0.5"):
        checks.matrix("K", [[2.0, 1.0], [0.5, 3.0]], 2, "N/m")
    # asymmetry at rounding level is accepted and removed exactly
    a = np.array([[2.0, 1.0], [1.0 + 1e-15, 3.0]])
    s = checks.matrix("K", a, 2, "N/m")
    assert np.array_equal(s, s.T)
    # without the symmetry check the matrix comes back as given
    np.testing.assert_array_equal(checks.matrix("A", a, 2, "1", symmetric=False), a)


def test_positive_definite_names_the_bad_axis():
    checks.require_positive_definite("K", np.diag([1.0, 2.0]))
    with pytest.raises(ValueError, match=r"K must be positive definite; its eigenvalue -1 along"):
        checks.require_positive_definite("K", np.diag([-1.0, 2.0]))


def test_a_scenario_gain_goes_through_the_same_checks():
    from phuav.app.schema import ScenarioError, load_scenario

    # NaN is refused by the schema itself, naming the entry (not a later "symmetric")
    with pytest.raises(ScenarioError, match=r"controller.K_t.1 is NaN \(not a number\)"):
        load_scenario("free-flight", {"controller.K_t": [12.0, float("nan"), 12.0]})
    with pytest.raises(ScenarioError, match="controller.K_o must be symmetric"):
        load_scenario("free-flight", {"controller.K_o": [1, 0.1, 0, 0, 1, 0, 0, 0, 1]})
    forms = r"controller.K_d must have 6 entries \(the diagonal\) or 36 entries \(row-major\)"
    with pytest.raises(ScenarioError, match=forms):
        load_scenario("free-flight", {"controller.K_d": [1, 1, 1, 1]})
