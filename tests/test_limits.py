"""Static actuator limits (phuav.control.limits): Sections III and VII of the paper.

Tolerances, each next to its assertion with the value observed: double round-off of
closed forms and of pinv (SVD) on thrusts and wrenches ≲ 60 N (a few ulp; bounds
5–10× observed); the limits found by brentq, to its xtol; the brackets ±ε around a
limit, set 100× above the round-off of the thrust margin at the limit (so a limit
wrong by more than ε fails); and the documented numbers, to the digits the README
prints (0.3496 N, 25.92°, 9.62 N).  pytest.approx(x, rel=r) alone keeps its default
abs=1e-12, so abs=0 is given with rel.
"""

import math

import numpy as np
import pytest

from phuav.control import limits as L
from phuav.lie import se3
from phuav.model import betax as betax_numbers
from phuav.model.vehicle import BETAX, Hexarotor, Rotor

G = 9.81
# A binding rotor sits at its limit to the round-off of thrusts ≲ 17 N (ulp 3.6e-15)
# and of brentq's root (xtol 1e-14 rad, ~1e-13 N): observed 2.1e-14 N at most.
TOL_AT_LIMIT = 2e-13  # N
# Every other rotor must be clear of both limits: observed ≥ 2.18 N away in all cases
# tested, so a missed binding rotor (or a wrong binding set) would show well inside this.
CLEAR_OF_LIMIT = 0.2  # N


@pytest.fixture(scope="module")
def betax():
    return Hexarotor.betax()


@pytest.fixture(scope="module")
def betax0():
    return Hexarotor.betax(thrust_min=0.0)


def _required_wrench(v, roll, pitch, push):
    """The brief's W, built independently from se3 and the tip pose."""
    R = se3.rpy_to_R(roll, pitch, 0.3)  # yaw must not matter
    f = v.mass * R.T @ np.array([0.0, 0.0, G]) + push * np.array([1.0, 0.0, 0.0])
    xi_e = v.H_B_E[:3, 3]
    tau = -np.cross(xi_e, -push * np.array([1.0, 0.0, 0.0]))
    return np.concatenate([tau, f])


# ------------------------------------------------------------------ hover thrusts
@pytest.mark.parametrize("roll,pitch,push", [(0, 0, 0), (0.3, -0.2, 4.0), (-0.5, 0.4, -2.0)])
def test_hover_thrusts_reproduce_required_wrench(betax, roll, pitch, push):
    lam = L.hover_thrusts(betax, roll, pitch, push)
    W = _required_wrench(betax, roll, pitch, push)
    # |W| ≲ 17 N through pinv and back (obs. 9.3e-15), and the same closed form (1.8e-15)
    np.testing.assert_allclose(betax.allocation_matrix @ lam, W, rtol=0, atol=5e-14)
    np.testing.assert_allclose(L.hover_wrench(betax, roll, pitch, push), W, rtol=0, atol=1e-14)


def test_hover_thrusts_tip_moment_from_H_B_E(betax):
    # move the tip off the body x axis: the push now has a moment the rotors cancel
    H = se3.make_pose(xi=np.array([0.5, 0.1, -0.05]))
    v = betax.with_params(H_B_E=H)
    lam = L.hover_thrusts(v, 0.1, 0.05, 3.0)
    W = v.allocation_matrix @ lam
    # pinv and back on |W| ≲ 17 N: observed 7.1e-15
    np.testing.assert_allclose(W, _required_wrench(v, 0.1, 0.05, 3.0), rtol=0, atol=5e-14)
    assert np.linalg.norm(W[:3]) > 0.1


def test_hover_thrusts_batched(betax):
    roll = np.linspace(-0.4, 0.4, 5)
    push = np.array([[0.0], [2.0], [5.0]])
    lam = L.hover_thrusts(betax, roll, 0.1, push)
    assert lam.shape == (3, 5, 6)
    for i in range(3):
        for j in range(5):
            # batched against one at a time, thrusts ≲ 5 N: observed 8.9e-16
            np.testing.assert_allclose(
                lam[i, j], L.hover_thrusts(betax, roll[j], 0.1, push[i, 0]), rtol=0, atol=5e-15
            )


@pytest.mark.parametrize("alpha", [30.0, 47.0, 60.0])
@pytest.mark.parametrize("idle", [0.0, 0.5])
def test_level_hover_symmetric(alpha, idle):
    v = Hexarotor.betax(alpha_deg=alpha, thrust_min=idle)
    lam = L.hover_thrusts(v)
    expected = BETAX["mass"] * G / (6.0 * math.cos(math.radians(alpha)))
    # pinv (SVD) of the allocation: observed 2.2e-15 relative, 9× that
    np.testing.assert_allclose(lam, expected, rtol=2e-14, atol=0)


def test_pure_force_pairs_equal(betax):
    """Rotors k and k+3 get equal thrust for any zero-torque wrench (the tie)."""
    rng = np.random.default_rng(0)
    f = rng.normal(size=(20, 3))
    lam = np.concatenate([np.zeros((20, 3)), f], axis=1) @ betax.allocation_pinv.T
    # the two rows of pinv agree to its SVD's round-off: observed 4.7e-15 on |λ| ≲ 3 N
    np.testing.assert_allclose(lam[:, :3], lam[:, 3:], rtol=0, atol=4e-14)


# ------------------------------------------------------------------ hover angle
def _check_limit(v, lim, thrusts_at):
    lo, hi = v.thrust_min, v.thrust_max
    assert lim.binding, "some rotor must bind"
    for k, bound in lim.binding:
        target = lo[k - 1] if bound == "lower" else hi[k - 1]
        assert abs(lim.thrusts[k - 1] - target) < TOL_AT_LIMIT
    others = [i for i in range(v.n_rotors) if i + 1 not in lim.binding_rotors]
    assert np.all(lim.thrusts[others] > lo[others] + CLEAR_OF_LIMIT)
    assert np.all(lim.thrusts[others] < hi[others] - CLEAR_OF_LIMIT)
    # the same thrusts recomputed at the limit: observed bit-equal (angles) and 4e-15 (push)
    np.testing.assert_allclose(thrusts_at(lim.value), lim.thrusts, rtol=0, atol=4e-14)


@pytest.mark.parametrize("which", ["roll", "pitch"])
@pytest.mark.parametrize("direction", [1, -1])
def test_max_hover_angle_binds_exactly(betax, which, direction):
    fn = L.max_hover_roll if which == "roll" else L.max_hover_pitch

    def thrusts_at(a):
        return L.hover_thrusts(betax, a, 0.0) if which == "roll" else L.hover_thrusts(betax, 0, a)

    lim = fn(betax, direction)
    assert np.sign(lim.value) == direction
    _check_limit(betax, lim, thrusts_at)
    # brentq finds the angle to xtol = 1e-14 rad; the margin there is round-off, ≲ 5e-15
    # N; 1e-13 rad past / short of it the margin is ∓1e-12 N (observed), 100× that
    eps = 1e-13 * direction  # rad
    assert L.thrust_margin(betax, thrusts_at(lim.value + eps)) < 0.0
    assert L.thrust_margin(betax, thrusts_at(lim.value - eps)) > 0.0
    # feasible all the way from level hover to the limit
    grid = np.linspace(0.0, lim.value - eps, 200)
    assert np.all(L.thrust_margin(betax, thrusts_at(grid)) > 0.0)


def test_max_roll_binding_rotors_vs_paper(betax):
    pos = L.max_hover_roll(betax)
    assert pos.binding == ((1, "lower"), (4, "lower"))  # paper: rotor 4 (tied with 1)
    assert 4 in pos.binding_rotors and pos.bound == "lower"
    neg = L.max_hover_roll(betax, -1)
    assert neg.binding_rotors == (2, 3, 5, 6) and neg.bound == "lower"


def test_negative_roll_limit_is_cant_angle_for_ideal_rotors():
    # at roll −α* the gravity force lies along rotors 1 and 4: the others drop to 0
    for a in (35.0, 47.0, 60.0):
        v = Hexarotor.betax(alpha_deg=a, thrust_min=0.0)
        # brentq converges to the ulp: observed 7.1e-15° (1 ulp of 60°), bound 10 ulp
        assert L.max_hover_roll(v, -1).degrees == pytest.approx(-a, abs=7e-14)


def test_max_roll_decreases_with_idle_thrust():
    idle = np.linspace(0.0, 1.5, 7)
    roll = [L.max_hover_roll(Hexarotor.betax(thrust_min=t)).value for t in idle]
    push = [L.max_push_force(Hexarotor.betax(thrust_min=t)).value for t in idle]
    assert np.all(np.diff(roll) < 0.0)
    assert np.all(np.diff(push) < 0.0)


def test_level_hover_infeasible_raises():
    v = Hexarotor.betax(thrust_min=5.0)  # above the 4.15 N hover thrust
    with pytest.raises(ValueError, match="cannot hover"):
        L.max_hover_roll(v)
    with pytest.raises(ValueError, match="cannot hover"):
        L.max_push_force(v)
    assert "cannot hover" in L.format_report(v)


# ------------------------------------------------------------------ push
@pytest.mark.parametrize("roll,pitch", [(0.0, 0.0), (0.2, 0.0), (-0.1, 0.15)])
def test_max_push_binds_exactly(betax, roll, pitch):
    from scipy.optimize import brentq

    lim = L.max_push_force(betax, roll, pitch)

    def thrusts_at(p):
        return L.hover_thrusts(betax, roll, pitch, p)

    _check_limit(betax, lim, thrusts_at)
    # the closed form's margin is round-off, ≲ 2e-15 N; 5e-13 N past / short of the
    # limit it is ∓2e-13 N (observed), 100× that
    assert L.thrust_margin(betax, thrusts_at(lim.value + 5e-13)) < 0.0
    assert L.thrust_margin(betax, thrusts_at(lim.value - 5e-13)) > 0.0
    # the closed form agrees with a root search on the margin, which brackets the root
    # to xtol + 4 eps |x| ≈ 1e-14 N: observed 5.3e-15 N
    p = brentq(lambda x: L.thrust_margin(betax, thrusts_at(x)), 0.0, 40.0, xtol=1e-15)
    assert lim.value == pytest.approx(p, abs=5e-14)


def test_max_push_binding_rotors_vs_paper(betax):
    lim = L.max_push_force(betax)
    assert lim.binding == ((2, "lower"), (5, "lower"))  # paper: rotor 2 (tied with 5)
    # two closed forms of the same limit: observed 5.5e-16 relative
    np.testing.assert_allclose(
        lim.value, L.max_hover_force(betax, [1, 0, 0]).value, rtol=5e-15, atol=0
    )


def test_body_force_limits(betax):
    lims = L.body_force_limits(betax)
    assert set(lims) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    # ±x symmetric, up limited by all rotors at the top, down by all at idle; closed
    # forms through pinv: observed 9.2e-16, 9.3e-16 and 2.3e-16 relative
    assert lims["+x"].value == pytest.approx(lims["-x"].value, rel=5e-15, abs=0)
    up = 6 * betax.thrust_max[0] * math.cos(math.radians(47.0)) - betax.mass * G
    down = betax.mass * G - 6 * betax.thrust_min[0] * math.cos(math.radians(47.0))
    assert lims["+z"].value == pytest.approx(up, rel=5e-15, abs=0)
    assert lims["-z"].value == pytest.approx(down, rel=2e-15, abs=0)
    assert lims["+z"].bound == "upper" and lims["-z"].bound == "lower"


# ------------------------------------------------------------------ wrench set
def test_feasible_wrench_vertices(betax):
    W, lam = L.feasible_wrench_vertices(betax, return_thrusts=True)
    assert W.shape == (64, 6) and lam.shape == (64, 6)
    assert len({tuple(r) for r in np.round(W, 9)}) == 64
    # vertices |W| ≲ 1e2 back through pinv to thrusts ≲ 17 N: observed 3.9e-14 and
    # 3.8e-14 (the margin of a vertex is 0)
    np.testing.assert_allclose(W @ betax.allocation_pinv.T, lam, rtol=0, atol=3e-13)
    np.testing.assert_allclose(L.wrench_margin(betax, W), 0.0, rtol=0, atol=3e-13)
    # the centre of the zonotope is inside with margin (λ_max − λ_min)/2 (a mean of 64
    # vertices: observed 1.7e-15 relative)
    c = W.mean(axis=0)
    half = 0.5 * (betax.thrust_max[0] - betax.thrust_min[0])
    assert L.wrench_margin(betax, c) == pytest.approx(half, rel=1e-14, abs=0)


def test_wrench_margin_signed(betax):
    lo, hi = betax.thrust_min, betax.thrust_max
    lam = np.array([lo[0] + 0.3, 5.0, 6.0, 7.0, 8.0, 9.0])
    # thrusts ≲ 17 N to a wrench and back through pinv: observed 4.5e-15 and 3.2e-15
    assert L.wrench_margin(betax, betax.wrench(lam)) == pytest.approx(0.3, abs=3e-14)
    out = lam.copy()
    out[0], out[3] = lo[0] - 0.3, hi[3] + 0.4
    assert L.wrench_margin(betax, betax.wrench(out)) == pytest.approx(-0.5, abs=3e-14)
    batch = np.stack([betax.wrench(lam), betax.wrench(out)])
    np.testing.assert_allclose(L.wrench_margin(betax, batch), [0.3, -0.5], rtol=0, atol=3e-14)


def test_force_set_metrics(betax):
    m = L.force_set_metrics(betax)
    f0 = L.hover_wrench(betax)[3:]
    r = m["force_radius"]
    rng = np.random.default_rng(1)
    e = rng.normal(size=(500, 3))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    # the direction in which the ball touches the set: the closest constraint's normal
    D = betax.allocation_pinv[:, 3:]
    lam0 = D @ f0
    n = np.linalg.norm(D, axis=1)
    k = int(np.argmin((lam0 - betax.thrust_min) / n))  # the lower limits are closest
    e_worst = -D[k] / n[k]
    e = np.vstack([e, e_worst])
    W = np.concatenate([np.zeros((501, 3)), f0 + r * e], axis=1)
    # inside, to the round-off of a margin on thrusts ≲ 17 N where the ball touches the
    # boundary (along e_worst: observed −1.2e-15 N; the random directions ≥ 0.016 N)
    assert np.all(L.wrench_margin(betax, W) > -1e-14)
    # a ball larger by 1e-12 leaves the set (margin −5.4e-12 N, 500× the round-off)
    w_out = np.concatenate([np.zeros(3), f0 + (1.0 + 1e-12) * r * e_worst])
    assert L.wrench_margin(betax, w_out) < 0.0
    assert r <= L.max_hover_force(betax, [0, 1, 0]).value  # 7.34 N against 8.33 N
    dv = np.prod(betax.thrust_max - betax.thrust_min)
    # the same LAPACK determinant (observed bit-equal): a few ulp
    vol = abs(np.linalg.det(betax.allocation_matrix)) * dv
    assert m["wrench_volume"] == pytest.approx(vol, rel=1e-14, abs=0)
    assert m["force_volume"] > 0.0


# ------------------------------------------------------------------ the betaX numbers
def test_the_betax_numbers_have_one_home(betax):
    """phuav.model.betax holds them; the vehicle, a rotor and a scenario read them there."""
    from phuav.app.schema import Scenario

    assert BETAX is betax_numbers.BETAX
    cfg = Scenario().vehicle
    for k, v in BETAX.items():
        assert getattr(cfg, k) == (list(v) if isinstance(v, tuple) else v), k
    assert cfg.thrust_min is None  # Hexarotor.betax() then takes IDLE_THRUST
    rotor = Rotor(position=(1.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), spin=1)
    for k in ("drag_ratio", "k_f", "omega_max", "tau_m"):
        assert getattr(rotor, k) == BETAX[k], k
        assert getattr(betax.rotors[0], k) == BETAX[k], k
    assert betax.mass == BETAX["mass"]
    np.testing.assert_array_equal(np.diag(betax.J), BETAX["J"])
    np.testing.assert_array_equal(betax.thrust_min, betax_numbers.IDLE_THRUST)


def test_gravity_has_one_home():
    from phuav.model.constants import GRAVITY

    assert L.GRAVITY is GRAVITY == G


# ------------------------------------------------------------------ idle thrust
def test_default_idle_thrust_equals_fit(betax):
    fit = L.fit_idle_thrust()
    # the default is the fit as the README prints it, 0.3496 N: to half its last digit
    # (a spec; observed 1.4e-6 N)
    assert L.DEFAULT_IDLE_THRUST == pytest.approx(fit.thrust_min, abs=5e-5)
    np.testing.assert_array_equal(betax.thrust_min, L.DEFAULT_IDLE_THRUST)
    assert L.DEFAULT_IDLE_THRUST is betax_numbers.IDLE_THRUST  # an alias, not a copy
    # the documented predictions, to half the last digit printed (`phuav limits`,
    # README): observed 25.9167 and 9.6218, i.e. 0.0033 and 0.0018 off
    assert fit.max_roll_deg == pytest.approx(25.92, abs=0.005)
    assert fit.max_push == pytest.approx(9.62, abs=0.005)
    assert fit.roll_binding == ((1, "lower"), (4, "lower"))
    assert fit.push_binding == ((2, "lower"), (5, "lower"))
    # single-target fits bracket the least-squares one
    assert fit.thrust_min_push_exact < fit.thrust_min < fit.thrust_min_roll_exact
    # brentq solves for these idle thrusts to xtol = 1e-10 N, i.e. to ≈ 7e-10° of roll
    # and 2.5e-10 N of push (slopes −6.6°/N, −2.5 N/N); observed exact
    r = L.max_hover_roll(Hexarotor.betax(thrust_min=fit.thrust_min_roll_exact))
    assert r.degrees == pytest.approx(L.PAPER_MAX_ROLL_DEG, abs=1e-9)
    p = L.max_push_force(Hexarotor.betax(thrust_min=fit.thrust_min_push_exact))
    assert p.value == pytest.approx(L.PAPER_MAX_PUSH, abs=1e-9)


# ------------------------------------------------------------------ trade-off
def test_limits_table_consistent():
    alphas = [30.0, 47.0, 60.0]
    idle = [0.0, L.DEFAULT_IDLE_THRUST]
    T = L.limits_table(alphas, idle)
    assert T["max_roll_deg"].shape == (3, 2) and T["max_push"].shape == (3, 2)
    v = Hexarotor.betax(alpha_deg=47.0)
    # the same computations (observed bit-equal): a few ulp of 26° and 9.6 N
    assert T["max_roll_deg"][1, 1] == pytest.approx(L.max_hover_roll(v).degrees, abs=3e-14)
    assert T["max_push"][1, 1] == pytest.approx(L.max_push_force(v).value, abs=3e-14)
    # as in test_negative_roll_limit_is_cant_angle_for_ideal_rotors (observed exact)
    assert T["min_roll_deg"][1, 0] == pytest.approx(-47.0, abs=7e-14)
    # more cant: more lateral authority
    assert np.all(np.diff(T["max_roll_deg"], axis=0) > 0)
    assert np.all(np.diff(T["max_push"], axis=0) > 0)
    # an idle thrust above the hover thrust gives NaN, not an error
    T2 = L.limits_table([47.0], [5.0])
    assert np.isnan(T2["max_roll_deg"][0, 0]) and T2["roll_binding"][0, 0] is None


def test_plot_limits():
    from matplotlib.figure import Figure

    fig = L.plot_limits([20.0, 47.0, 70.0], [0.0, L.DEFAULT_IDLE_THRUST])
    assert isinstance(fig, Figure)
    axes = fig.get_axes()
    assert len(axes) == 2
    assert len(axes[0].get_lines()) >= 2


def test_format_report(betax):
    text = L.format_report(betax)
    assert "max roll (+)" in text and "rotors 1, 4 at lower limit" in text
    assert "max push" in text and "rotors 2, 5 at lower limit" in text
    assert "4.147" in text and "17.19" in text
    assert len(text.splitlines()) >= 9


# ------------------------------------------------------------------ bad input
def test_bad_input(betax):
    with pytest.raises(ValueError, match="roll"):
        L.hover_thrusts(betax, roll=float("nan"))
    with pytest.raises(ValueError, match="push"):
        L.hover_thrusts(betax, push="ten")
    with pytest.raises(ValueError, match="W must have shape"):
        L.wrench_margin(betax, np.zeros(5))
    with pytest.raises(ValueError, match="thrusts"):
        L.thrust_margin(betax, np.zeros(4))
    with pytest.raises(ValueError, match="direction"):
        L.max_hover_roll(betax, 0)
    with pytest.raises(ValueError, match="direction"):
        L.max_hover_force(betax, [0, 0, 0])
    with pytest.raises(ValueError, match="alphas_deg"):
        L.limits_table([0.0, 47.0], [0.1])
    with pytest.raises(ValueError, match="idle_thrusts"):
        L.limits_table([47.0], [-0.1])
    with pytest.raises(ValueError, match="target_push"):
        L.fit_idle_thrust(target_push=-1.0)
    with pytest.raises(TypeError, match="vehicle"):
        L.hover_thrusts("betaX")
