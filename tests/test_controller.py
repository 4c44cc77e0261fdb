"""Properties of the EB-PBC controller (33)–(40), its closed-loop analysis (50)–(55)
and the split SO(3) × R³ baseline of Remark 2.

Conventions are those of docs/model.md §1: twists (ω, v) and wrenches (τ, f), angular
part first; H^D_CS = (H^I_D)⁻¹ H^I_B H^B_CS; g = g ẑ_I points up.

Draws are bounded: positions |ξ| ≤ 2 m (the centre of stiffness ≤ 0.6 m from the
CoM), principal stiffnesses of K_t in [1, 15] N/m and of K_o in [0.2, 3] N·m/rad,
rotations by any angle in [0, π] about a random axis.  The gains are non-diagonal
(random principal axes).  Hypothesis only provides the seed of a numpy Generator,
so a failure is reproduced from the seed it prints.

Tolerances are of three classes, each justified next to its assertion with the
worst value observed over 2000 random draws (the "observed" figures): double
round-off of a short computation on numbers ≲ 1e2 (a few ulp, 1e-15..1e-13;
bounds 5–10× the observed worst case); LAPACK round-off (eigh, eigvals, inv:
≈ ε_mach ‖A‖ cond(A); bounds ≈ 10× observed, as it varies with the CPU and BLAS);
central finite differences with ε = 1e-6 (truncation O(ε²) plus round-off
ε_mach |f| / ε ≈ 1e-9; bounds 5–10× observed).  One threshold is an effect size,
not an accuracy (the split baseline's frame dependence).
"""

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from phuav.control.analysis import (
    equilibria,
    frequency_response,
    impedance_modes,
    linearised_stiffness,
    numerical_stiffness,
    tip_impedance,
)
from phuav.control.ebpbc import EBPBC, AssumptionWarning, costiffness, principal_axes, stiffness
from phuav.control.splitpd import SplitPD
from phuav.lie import se3
from phuav.model.vehicle import Hexarotor

EPS = np.finfo(np.float64).eps
PAPER_K_T = np.diag([12.0, 12.0, 12.0])
PAPER_K_O = np.diag([0.8, 0.8, 0.5])
PAPER_K_D = np.diag([3.6, 3.5, 2.1, 7.0, 7.0, 7.0])
MASS = 1.73

seeds = given(seed=st.integers(min_value=0, max_value=2**32 - 1))


# --------------------------------------------------------------- samplers
def rand_rot(rng, max_angle=np.pi):
    """Rotation by an angle uniform in [0, max_angle] about a uniform random axis."""
    n = rng.standard_normal(3)
    return se3.so3_exp(rng.uniform(0.0, max_angle) * n / np.linalg.norm(n))


def rand_pose(rng, max_xi=2.0, max_angle=np.pi):
    return se3.make_pose(rand_rot(rng, max_angle), rng.uniform(-max_xi, max_xi, 3) / np.sqrt(3))


def rand_poses(rng, n, max_xi=2.0):
    return np.stack([rand_pose(rng, max_xi) for _ in range(n)])


def spd(rng, lams):
    """Symmetric matrix with eigenvalues lams along random (non-coordinate) axes."""
    Q = rand_rot(rng)
    return Q @ np.diag(lams) @ Q.T


def distinct(rng, lo, hi, gap):
    """Three values in [lo, hi], pairwise at least `gap` apart (Assumption 1)."""
    while True:
        lam = rng.uniform(lo, hi, 3)
        if np.min(np.abs(np.subtract.outer(lam, lam))[np.triu_indices(3, 1)]) >= gap:
            return lam


def rand_ctrl(rng, *, g=0.0, offset=True, K_o_lams=None):
    K_o_lams = distinct(rng, 0.2, 3.0, 0.05) if K_o_lams is None else K_o_lams
    return EBPBC(
        K_t=spd(rng, rng.uniform(1.0, 15.0, 3)),
        K_o=spd(rng, K_o_lams),
        K_d=spd6(rng),
        mass=MASS,
        H_B_CS=rand_pose(rng, 0.6) if offset else None,
        g=g,
    )


def spd6(rng):
    A = rng.uniform(-1.0, 1.0, (6, 6))
    return A @ A.T + np.diag(rng.uniform(0.5, 5.0, 6))


def blockdiag(A, B):
    K = np.zeros((6, 6))
    K[:3, :3] = A
    K[3:, 3:] = B
    return K


def Ad_explicit(H):
    """Ad_H = [[R, 0], [ξ̃ R, R]] written out from docs/model.md §1, independently of se3.Ad."""
    R, x = H[:3, :3], H[:3, 3]
    xt = np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])
    return np.block([[R, np.zeros((3, 3))], [xt @ R, R]])


# ------------------------------------------------- the law (36)–(40)
@seeds
def test_wrench_is_minus_gradient_of_potential(seed):
    """W^B_c(g=0, T=0) = −∂H_p/∂ε_i along H^I_B exp(ε ẽ_i) (33), (36)–(38).

    Tolerance: central differences with ε = 1e-6 have truncation error
    ε² |H_p'''| / 6 ≲ 1e-10 and rounding error ≈ ε_mach |H_p| / ε ≲ 1e-8 (|H_p| ≲
    1e2 for the bounded draws).  Observed worst case 8.8e-10 of max(1, |W|) over
    2000 draws (1.5e-9 in an earlier 2000); the bound 5e-9 is 3–6× that.
    """
    rng = np.random.default_rng(seed)
    ctrl = rand_ctrl(rng, K_o_lams=rng.uniform(0.2, 3.0, 3))
    H_IB, H_ID = rand_pose(rng), rand_pose(rng)
    W = ctrl.wrench(H_IB, np.zeros(6), H_ID)
    eps = 1e-6
    E = se3.exp(np.concatenate([eps * np.eye(6), -eps * np.eye(6)]))
    Hp = ctrl.potential(H_IB @ E, H_ID)
    W_fd = -(Hp[:6] - Hp[6:]) / (2 * eps)
    assert np.max(np.abs(W_fd - W)) <= 5e-9 * max(1.0, np.max(np.abs(W)))


@seeds
def test_gravity_is_cancelled_exactly(seed):
    """wrench(g) − wrench(0) = (0, m (R^I_B)ᵀ g ẑ): (39), (47) undo the gravity of (16).

    Tolerance 1e-14 m g ≈ 1.7e-13 N: the difference of two wrenches ≲ 1e2 whose
    gravity terms (m g ≈ 17 N, lever arm ≤ 0.6 m) come out of a few dozen
    operations; observed worst case 2.8e-14 N (≈ 8 ulp of m g), so the bound is 6×.
    """
    rng = np.random.default_rng(seed)
    c0 = rand_ctrl(rng)
    c9 = EBPBC(K_t=c0.K_t, K_o=c0.K_o, K_d=c0.K_d, mass=MASS, H_B_CS=c0.H_B_CS, g=9.81)
    H_IB, H_ID = rand_poses(rng, 8), rand_poses(rng, 8)
    T = rng.uniform(-2.0, 2.0, (8, 6))
    d = c9.wrench(H_IB, T, H_ID) - c0.wrench(H_IB, T, H_ID)
    expected = np.zeros((8, 6))
    expected[:, 3:] = MASS * 9.81 * H_IB[:, 2, :3]  # Rᵀ ẑ = third row of R
    np.testing.assert_allclose(d, expected, rtol=0, atol=1e-14 * MASS * 9.81)


@seeds
def test_damping_is_affine_in_twist_with_slope_minus_K_d(seed):
    """wrench(T) = wrench(0) − K_d T (40).

    Tolerance 3e-15 of max(1, |K_d T|): one 6×6 product and the subtraction of
    two wrenches ≲ 1e2, a few ulp; observed worst case 3.2e-16 of max(1, |K_d T|)
    (3.6e-15 absolute), so the bound is ≈ 9× that.
    """
    rng = np.random.default_rng(seed)
    ctrl = rand_ctrl(rng, g=9.81)
    H_IB, H_ID = rand_pose(rng), rand_pose(rng)
    T = rng.uniform(-3.0, 3.0, (5, 6))
    d = ctrl.wrench(H_IB, T, H_ID) - ctrl.wrench(H_IB, np.zeros(6), H_ID)
    slope = -T @ ctrl.K_d.T
    assert np.max(np.abs(d - slope)) <= 3e-15 * max(1.0, np.max(np.abs(slope)))


@seeds
def test_zero_wrench_and_potential_at_the_goal(seed):
    """At H^I_B = H^I_D (H^B_CS)⁻¹, T = 0, g = 0: W = 0 and H_p = 0 (33).

    Tolerance 3e-14: H^D_CS = I up to the rounding of the pose products (|ξ| ≤ 2),
    times gains ≤ 15; observed worst cases 4.5e-15 (W) and 3.7e-15 (H_p), so the
    bound is 7–8× that.
    """
    rng = np.random.default_rng(seed)
    ctrl = rand_ctrl(rng)
    H_ID = rand_pose(rng)
    H_IB = H_ID @ se3.inv(ctrl.H_B_CS)
    assert np.max(np.abs(ctrl.wrench(H_IB, np.zeros(6), H_ID))) <= 3e-14
    assert abs(ctrl.potential(H_IB, H_ID)) <= 3e-14


@seeds
def test_potential_is_nonnegative_everywhere(seed):
    """H_p ≥ 0 for every K_t, K_o positive definite, even when G_o is indefinite.

    Why: with R = exp(θ ñ), tr(G_o R) = cos θ tr G_o + (1 − cos θ) nᵀ G_o n, so the
    orientation term is −tr(G_o (R − I)) = (1 − cos θ) nᵀ (tr(G_o) I − G_o) n =
    (1 − cos θ) nᵀ K_o n ≥ 0 by (34); the two translational terms are quadratic
    forms of K_t.  The closed form is checked to 5e-14 (terms ≲ 10, a few dozen
    operations; observed worst case 6.2e-15) and non-negativity to −3e-14, the
    rounding of H_p at its zero (3.7e-15 observed in
    test_zero_wrench_and_potential_at_the_goal).  K_o's eigenvalues are drawn in
    [0.2, 3], so G_o = ½ tr(K_o) I − K_o is often indefinite.
    """
    rng = np.random.default_rng(seed)
    ctrl = rand_ctrl(rng, K_o_lams=rng.uniform(0.2, 3.0, 3))
    H_ID = rand_pose(rng)
    H_IB = rand_poses(rng, 16)
    assert np.all(ctrl.potential(H_IB, H_ID) >= -3e-14)
    w = rng.standard_normal((16, 3))
    w *= rng.uniform(0.0, np.pi, (16, 1)) / np.linalg.norm(w, axis=-1, keepdims=True)
    H_DCS = se3.make_pose(se3.so3_exp(w))  # ξ = 0: only the orientation term
    H_IB = H_ID @ H_DCS @ se3.inv(ctrl.H_B_CS)
    th = np.linalg.norm(w, axis=-1)
    n = w / th[:, None]
    closed = (1 - np.cos(th)) * np.einsum("ki,ij,kj->k", n, ctrl.K_o, n)
    np.testing.assert_allclose(ctrl.potential(H_IB, H_ID), closed, rtol=0, atol=5e-14)


@seeds
def test_costiffness_and_stiffness_are_inverse_and_share_axes(seed):
    """G = ½ tr(K) I − K and K = tr(G) I − G are inverse maps (34) with common
    eigenvectors (35).

    Tolerances (observed worst cases in brackets): the maps are a handful of
    operations on entries ≤ 15 (ulp 1.8e-15), 5e-14 [8.9e-15]; the determinant of
    eigh's orthonormal R_x, 1e-14 [2e-15]; the diagonalisation, eigh's backward
    error ≈ ε_mach ‖K‖ ≈ 3e-15 per entry, 2e-13 [2.1e-14] (10×: LAPACK's rounding
    varies with the CPU); γ = ½ tr Λ − λ, three operations on λ ≤ 15, 1e-14
    [bit-equal here: principal_axes evaluates the same formula].
    """
    rng = np.random.default_rng(seed)
    K = np.stack([spd(rng, rng.uniform(0.1, 15.0, 3)) for _ in range(4)])
    G = costiffness(K)
    np.testing.assert_allclose(stiffness(G), K, rtol=0, atol=5e-14)
    np.testing.assert_allclose(costiffness(stiffness(K)), K, rtol=0, atol=5e-14)
    np.testing.assert_allclose(K @ G, G @ K, rtol=0, atol=5e-14)  # commuting: same axes
    for Kk, Gk in zip(K, G):
        lam, gam, Rx = principal_axes(Kk)
        assert abs(np.linalg.det(Rx) - 1.0) <= 1e-14
        np.testing.assert_allclose(Rx.T @ Kk @ Rx, np.diag(lam), rtol=0, atol=2e-13)
        np.testing.assert_allclose(Rx.T @ Gk @ Rx, np.diag(gam), rtol=0, atol=2e-13)
        np.testing.assert_allclose(gam, 0.5 * lam.sum() - lam, rtol=0, atol=1e-14)


# ------------------------------------------------------------ validation
GOOD = dict(K_t=PAPER_K_T, K_o=np.diag([0.5, 0.8, 1.1]), K_d=PAPER_K_D, mass=MASS)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(K_t=[[12.0, 0.5, 0.0], [0.0, 12.0, 0.0], [0.0, 0.0, 12.0]]), "K_t must be symmetric"),
        (dict(K_o=np.diag([1.0, -0.2, 1.0])), r"K_o .*eigenvalue -0\.2 along axis \[-?0\.0, -?1"),
        (dict(K_d=np.diag([3.6, 3.5, 2.1, 7.0, 7.0, -1.0])), "K_d must be positive definite"),
        (dict(K_t=np.eye(2)), r"K_t must have 3 entries .*or be a 3x3 matrix .*shape \(2, 2\)"),
        (dict(K_t=[[np.nan, 0, 0], [0, 1, 0], [0, 0, 1]]), "K_t contains NaN"),
        (dict(K_o=None), "exactly one of K_o"),
        (dict(G_o=np.eye(3)), "exactly one of K_o"),
        (dict(mass=0.0), "mass must be"),
        (dict(H_B_CS=np.diag([1.0, 2.0, 1.0, 1.0])), "H_B_CS"),
    ],
    ids=[
        "asymmetric",
        "negative-eigenvalue",
        "K_d-not-PD",
        "shape",
        "nan",
        "neither",
        "both",
        "mass",
        "H_B_CS-not-a-pose",
    ],
)
def test_constructor_rejects_bad_gains(change, match):
    with pytest.raises(ValueError, match=match):
        EBPBC(**{**GOOD, **change})


def test_paper_orientation_gains_break_assumption_1():
    """The paper's K_o = diag(0.8, 0.8, 0.5) has G_o = diag(0.25, 0.25, 0.55):
    repeated co-stiffnesses, so the equilibria (50) are not isolated (docs/model.md §4)."""
    with pytest.warns(AssumptionWarning, match="Assumption 1"):
        EBPBC(K_t=PAPER_K_T, K_o=PAPER_K_O, K_d=PAPER_K_D, mass=MASS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        EBPBC(**GOOD)


def test_analysis_and_baseline_reject_bad_input():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)
        ctrl = EBPBC(**GOOD)
    with pytest.raises(ValueError, match="R_star must be a rotation"):
        linearised_stiffness(ctrl, 2.0 * np.eye(3))
    with pytest.raises(ValueError, match="R_star must have shape"):
        linearised_stiffness(ctrl, np.eye(4))
    with pytest.raises(ValueError, match="eps must be"):
        numerical_stiffness(ctrl, np.eye(4), eps=0.0)
    with pytest.raises(ValueError, match="frame must be"):
        numerical_stiffness(ctrl, np.eye(4), frame="I")
    with pytest.raises(TypeError, match="EBPBC"):
        equilibria("not a controller")
    with pytest.raises(ValueError, match="inertia must be positive definite"):
        tip_impedance(ctrl, -np.eye(6))
    with pytest.raises(ValueError, match="centre of stiffness"):
        tip_impedance(ctrl, np.eye(6), se3.make_pose(xi=[0.5, 0.0, 0.0]))
    with pytest.raises(ValueError, match="same size"):
        impedance_modes(np.eye(6), np.eye(6), np.eye(3))
    with pytest.raises(ValueError, match="omegas"):
        frequency_response(np.eye(6), np.eye(6), np.eye(6), [1.0, np.nan])
    with pytest.raises(ValueError, match="K_p must be positive definite"):
        SplitPD(
            K_p=[1.0, -1.0, 1.0],
            K_v=1.0 * np.ones(3),
            K_R=np.ones(3),
            K_omega=np.ones(3),
            mass=MASS,
        )
    with pytest.raises(ValueError, match="T_B must have shape"):
        SplitPD(
            K_p=np.ones(3), K_v=np.ones(3), K_R=np.ones(3), K_omega=np.ones(3), mass=MASS
        ).wrench(np.eye(4), np.zeros(3), np.eye(4))


# ---------------------------------------------------- equilibria (50)–(53)
@seeds
def test_equilibria_and_their_stiffness(seed):
    """Four equilibria (50); only R* = I is stable, with K* = blockdiag(K_o, K_t) (53);
    K*_i of (52) is the Jacobian of the implemented law at all four.

    Tolerances (observed worst cases in brackets).  The spring wrench at each R*_i
    is zero to 8e-14 [7.8e-15] (R*_i = exp(π e_i) from eigh's axes, gains ≤ 15:
    LAPACK rounding, 10×).  K* at I is assembled from K_o, K_t: 5e-15 [8.9e-16].
    The finite-difference stiffness (ε = 1e-6) has truncation error ≈ ε² |W''| ≲
    1e-10 and rounding error ≈ ε_mach |W| ‖Ad‖ / ε ≲ 1e-9: 1e-8 [1.0e-9] in Ψ_CS,
    5e-9 [7.2e-10] in Ψ_B.  The eigenvalues against eigvalsh, and the unstable one
    against −λ_i (λ_i the principal stiffness about e_oi, in closed form): eigvalsh
    is accurate to ≈ ε_mach ‖K*‖ ≈ 3e-15, bounds 2e-13 [2e-14] and 3e-14 [4e-15].
    The axes come from the same eigh as R_x [bit-equal]: 1e-15, a few ulp of a unit
    vector.  R*_i R*_i = I: 5e-14 [5.6e-15].
    """
    rng = np.random.default_rng(seed)
    ctrl = rand_ctrl(rng)
    eqs = equilibria(ctrl)
    assert len(eqs) == 4
    assert [e.stable for e in eqs] == [True, False, False, False]
    assert all(e.isolated for e in eqs)
    np.testing.assert_allclose(eqs[0].K_star, blockdiag(ctrl.K_o, ctrl.K_t), rtol=0, atol=5e-15)
    lam, _, Rx = principal_axes(ctrl.K_o)
    A_CS_B = se3.Ad(se3.inv(ctrl.H_B_CS))
    for i, e in enumerate(eqs):
        H_IB = e.H_D_CS @ se3.inv(ctrl.H_B_CS)
        assert np.max(np.abs(ctrl.wrench(H_IB, np.zeros(6), np.eye(4)))) <= 8e-14
        K_num = numerical_stiffness(ctrl, e.H_D_CS, eps=1e-6)
        np.testing.assert_allclose(K_num, e.K_star, rtol=0, atol=1e-8)
        K_body = numerical_stiffness(ctrl, e.H_D_CS, eps=1e-6, frame="B")
        np.testing.assert_allclose(K_body, A_CS_B.T @ e.K_star @ A_CS_B, rtol=0, atol=5e-9)
        np.testing.assert_allclose(e.eigenvalues, np.linalg.eigvalsh(e.K_star), rtol=0, atol=2e-13)
        if i > 0:
            np.testing.assert_allclose(np.abs(e.axis), np.abs(Rx[:, i - 1]), rtol=0, atol=1e-15)
            assert e.eigenvalues[0] < 0
            assert abs(e.eigenvalues[0] + lam[i - 1]) <= 3e-14  # −λ_i: unstable direction
            np.testing.assert_allclose(e.R @ e.R, np.eye(3), rtol=0, atol=5e-14)  # a π rotation


def test_linearised_stiffness_is_batched():
    rng = np.random.default_rng(0)
    ctrl = rand_ctrl(rng)
    R = np.stack([rand_rot(rng) for _ in range(6)]).reshape(2, 3, 3, 3)
    K = linearised_stiffness(ctrl, R)
    assert K.shape == (2, 3, 6, 6)
    # the same formula on a stacked array: bit-equal here; 1e-14 (a few ulp of entries
    # ≤ 15) allows a BLAS that blocks stacked and single products differently
    np.testing.assert_allclose(K[1, 2], linearised_stiffness(ctrl, R[1, 2]), rtol=0, atol=1e-14)


def test_paper_gains_have_a_continuum_of_equilibria():
    """With K_o = diag(0.8, 0.8, 0.5) the π-rotations about any horizontal axis are
    equilibria: the two in-plane ones are marked not isolated, K* is singular there.

    Tolerances: the axis, from eigh of a diagonal K_o, 1e-15 (observed exact); the
    two zero eigenvalues, eigvalsh's ≈ ε_mach ‖K*‖ ≈ 3e-15 of a matrix with entries
    ≤ 12, 1e-14 (observed 1e-33); the spring wrench at the π rotations, 1e-15
    (observed 9.8e-17: so3_exp(π n) is a π rotation to an ulp).
    """
    with pytest.warns(AssumptionWarning):
        ctrl = EBPBC(K_t=PAPER_K_T, K_o=PAPER_K_O, K_d=PAPER_K_D, mass=MASS)
    eqs = equilibria(ctrl)
    assert [e.stable for e in eqs] == [True, False, False, False]
    # principal stiffnesses ascending: 0.5 about z, then 0.8, 0.8 in the horizontal plane
    assert [e.isolated for e in eqs] == [True, True, False, False]
    np.testing.assert_allclose(np.abs(eqs[1].axis), [0.0, 0.0, 1.0], rtol=0, atol=1e-15)
    for e in eqs[2:]:
        assert np.min(np.abs(e.eigenvalues)) <= 1e-14
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)
        c0 = EBPBC(K_t=PAPER_K_T, K_o=PAPER_K_O, K_d=PAPER_K_D, mass=MASS, g=0.0)
    psi = np.linspace(0.0, np.pi, 7)
    axes = np.stack([np.cos(psi), np.sin(psi), np.zeros(7)], axis=-1)
    H_DCS = se3.make_pose(se3.so3_exp(np.pi * axes))  # H^I_D = I, Ψ_CS = Ψ_B
    assert np.max(np.abs(c0.wrench(H_DCS, np.zeros(6), np.eye(4)))) <= 1e-15


# ----------------------------------------------------- interaction (55)
def test_tip_impedance_matches_definition_and_parallel_axis_theorem():
    """I_E = Ad_{H^B_E}ᵀ I Ad_{H^B_E} (55) is symmetric PD and is the rigid-body
    inertia about the tip: [[J + m r̃ᵀ r̃, m r̃ᵀ], [m r̃, m I]] (r = ξ^B_E).

    Tolerance 1e-14: entries ≤ 2 (ulp 4.4e-16) from a handful of 6×6 products;
    observed bit-equal here (the same products in the same order); the bound allows
    a BLAS that sums them in another order.
    """
    veh = Hexarotor.betax()
    ctrl = EBPBC(
        K_t=PAPER_K_T, K_o=np.diag([0.5, 0.8, 1.1]), K_d=PAPER_K_D, mass=veh.mass, H_B_CS=veh.H_B_E
    )
    I_E, K_d_E, K_s = tip_impedance(ctrl, veh.inertia, veh.H_B_E)
    A = Ad_explicit(veh.H_B_E)
    np.testing.assert_allclose(I_E, A.T @ veh.inertia @ A, rtol=0, atol=1e-14)
    np.testing.assert_allclose(K_d_E, A.T @ ctrl.K_d @ A, rtol=0, atol=1e-14)
    np.testing.assert_allclose(K_s, blockdiag(ctrl.K_o, ctrl.K_t), rtol=0, atol=0)
    np.testing.assert_allclose(I_E, I_E.T, rtol=0, atol=0)
    assert np.linalg.eigvalsh(I_E)[0] > 0
    r = veh.H_B_E[:3, 3]
    rt = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    m = veh.mass
    expected = np.block([[veh.J + m * rt.T @ rt, m * rt.T], [m * rt, m * np.eye(3)]])
    np.testing.assert_allclose(I_E, expected, rtol=0, atol=1e-14)
    # default H_B_E is the controller's centre of stiffness
    np.testing.assert_allclose(tip_impedance(ctrl, veh.inertia)[0], I_E, rtol=0, atol=0)


def test_impedance_modes_and_frequency_response():
    """Modes of (55) are stable for the paper's gains at the tip; a decoupled 1-DOF
    system has the roots of m s² + d s + k; the compliance is K_s⁻¹ at ω = 0 and
    inverts the impedance at any ω.

    Tolerances (LAPACK, so ≈ 10× the observed value, which varies with the CPU):
    the roots of the decoupled system against np.roots, eigenvalues of companion
    matrices with entries ≲ 10, accurate to ≈ ε_mach ‖A‖: 1e-14 (observed 1.3e-15);
    C(0) against inv(K_s), ≈ ε_mach cond(K_s) ‖K_s⁻¹‖ ≈ 1e-14: 1e-14 (observed
    bit-equal); Z C = I, ≈ ε_mach cond(Z): 5e-15 (observed 6.8e-16).
    """
    veh = Hexarotor.betax()
    ctrl = EBPBC(
        K_t=PAPER_K_T, K_o=np.diag([0.5, 0.8, 1.1]), K_d=PAPER_K_D, mass=veh.mass, H_B_CS=veh.H_B_E
    )
    I_E, K_d_E, K_s = tip_impedance(ctrl, veh.inertia)
    s = impedance_modes(I_E, K_d_E, K_s)
    assert s.shape == (12,)
    assert np.all(s.real < 0)
    assert np.all(np.diff(s.real) >= 0)
    m, d, k = np.array([1.7, 2.0, 0.5]), np.array([7.0, 0.3, 1.0]), np.array([12.0, 0.8, 3.0])
    s1 = impedance_modes(np.diag(m), np.diag(d), np.diag(k))
    roots = np.sort(np.concatenate([np.roots([mi, di, ki]) for mi, di, ki in zip(m, d, k)]))
    np.testing.assert_allclose(s1, roots, rtol=0, atol=1e-14)
    w = np.array([0.0, 0.5, 3.0, 40.0])
    C = frequency_response(I_E, K_d_E, K_s, w)
    assert C.shape == (4, 6, 6)
    np.testing.assert_allclose(C[0], np.linalg.inv(K_s), rtol=0, atol=1e-14)
    for wi, Ci in zip(w, C):
        Z = -(wi**2) * I_E + 1j * wi * K_d_E + K_s
        np.testing.assert_allclose(Z @ Ci, np.eye(6), rtol=0, atol=5e-15)


# ------------------------------------------------ frame invariance (Remark 2)
@seeds
def test_ebpbc_is_invariant_to_a_change_of_inertial_frame(seed):
    """W(H H^I_B, T, H H^I_D) = W(H^I_B, T, H^I_D) for any H, g = 0 (gravity would
    single out ẑ_I), non-diagonal K_t and K_o, offset Ψ_CS.

    Tolerance 2e-14 of max(1, |W|): the only difference is the rounding of
    (H H^I_D)⁻¹ (H H^I_B) with |ξ| ≤ 7, times gains ≤ 15; observed worst case
    2.6e-15 of max(1, |W|) (7e-14 absolute), so the bound is ≈ 8× that.
    """
    rng = np.random.default_rng(seed)
    ctrl = rand_ctrl(rng)
    H_IB, H_ID, H = rand_poses(rng, 4), rand_poses(rng, 4), rand_pose(rng, 5.0)
    T = rng.uniform(-2.0, 2.0, (4, 6))
    W = ctrl.wrench(H_IB, T, H_ID)
    W_moved = ctrl.wrench(H @ H_IB, T, H @ H_ID)
    assert np.max(np.abs(W_moved - W)) <= 2e-14 * max(1.0, np.max(np.abs(W)))


@seeds
def test_ebpbc_with_gravity_is_invariant_to_yaw_and_translation(seed):
    """With g ≠ 0 invariance remains for the changes of Ψ_I that keep ẑ_I: a rotation
    about ẑ plus any translation.  Tolerance as above (observed worst case 2.1e-15
    of max(1, |W|))."""
    rng = np.random.default_rng(seed)
    ctrl = rand_ctrl(rng, g=9.81)
    H_IB, H_ID = rand_poses(rng, 4), rand_poses(rng, 4)
    H = se3.make_pose(se3.rot_z(rng.uniform(-np.pi, np.pi)), rng.uniform(-5.0, 5.0, 3))
    T = rng.uniform(-2.0, 2.0, (4, 6))
    W = ctrl.wrench(H_IB, T, H_ID)
    assert np.max(np.abs(ctrl.wrench(H @ H_IB, T, H @ H_ID) - W)) <= 2e-14 * max(
        1.0, np.max(np.abs(W))
    )


def split(K_p, K_v=None, g=0.0):
    return SplitPD(
        K_p=K_p,
        K_v=np.eye(3) * 2.0 if K_v is None else K_v,
        K_R=np.diag([1.0, 1.5, 0.7]),
        K_omega=np.diag([0.3, 0.3, 0.2]),
        mass=MASS,
        g=g,
    )


def test_split_baseline_is_not_frame_invariant_with_anisotropic_gains():
    """Observed: with a non-diagonal K_p the body force of SplitPD changes by several
    newtons when Ψ_I is rotated (the stiffness ellipsoid is tied to Ψ_I).  A diagonal
    but anisotropic K_p is not invariant either (any rotation that does not permute
    its axes); a pure translation of Ψ_I leaves every K_p invariant; the torque is
    always invariant (e_R depends on R_Dᵀ R only).  Threshold 1 N, an effect size, not
    an accuracy: this draw gives differences of 15.1 N (non-diagonal) and 14.2 N
    (diagonal, anisotropic), against ≈ 1e-14 N for K_p = 6 I.  The invariances are
    rounding (|ξ| ≤ 7, gains ≤ 12): torque 4e-15 (observed 4.4e-16), translation
    5e-14 (observed 5.3e-15), the EB-PBC 1e-13 (observed 1.1e-14)."""
    rng = np.random.default_rng(20190805)
    H_IB, H_ID = rand_poses(rng, 4), rand_poses(rng, 4)
    T = rng.uniform(-2.0, 2.0, (4, 6))
    H = rand_pose(rng, 5.0)
    K_p_full = spd(rng, [3.0, 6.0, 12.0])
    for K_p in (K_p_full, np.diag([3.0, 6.0, 12.0])):
        c = split(K_p)
        d = c.wrench(H @ H_IB, T, H @ H_ID) - c.wrench(H_IB, T, H_ID)
        assert np.max(np.abs(d[:, 3:])) > 1.0
        assert np.max(np.abs(d[:, :3])) <= 4e-15
        Ht = se3.make_pose(xi=rng.uniform(-5.0, 5.0, 3))
        d_t = c.wrench(Ht @ H_IB, T, Ht @ H_ID) - c.wrench(H_IB, T, H_ID)
        assert np.max(np.abs(d_t)) <= 5e-14
    # the EB-PBC with the same non-diagonal translational stiffness is invariant
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)
        e = EBPBC(K_t=K_p_full, K_o=np.diag([0.5, 0.8, 1.1]), K_d=PAPER_K_D, mass=MASS, g=0.0)
    d_e = e.wrench(H @ H_IB, T, H @ H_ID) - e.wrench(H_IB, T, H_ID)
    assert np.max(np.abs(d_e)) <= 1e-13


@seeds
def test_split_baseline_is_invariant_with_isotropic_gains(seed):
    """Sanity of the comparison: with K_p = k I, K_v = c I and g = 0 the split law is
    frame invariant too, so the difference above is due to the anisotropy alone.

    Tolerance 1e-14 of max(1, |W|): rounding of R_hᵀ-rotated vectors (|ξ| ≤ 7,
    gains ≤ 12), as for the EB-PBC test; observed worst case 1.3e-15 of max(1, |W|).
    """
    rng = np.random.default_rng(seed)
    c = split(rng.uniform(1.0, 12.0) * np.eye(3), K_v=rng.uniform(0.5, 5.0) * np.eye(3))
    H_IB, H_ID, H = rand_poses(rng, 4), rand_poses(rng, 4), rand_pose(rng, 5.0)
    T = rng.uniform(-2.0, 2.0, (4, 6))
    W = c.wrench(H_IB, T, H_ID)
    assert np.max(np.abs(c.wrench(H @ H_IB, T, H @ H_ID) - W)) <= 1e-14 * max(
        1.0, np.max(np.abs(W))
    )


def test_split_baseline_hovers_at_the_goal_and_broadcasts():
    """At H^I_B = H^I_D with zero twist SplitPD returns the hover wrench (0, m Rᵀ g ẑ),
    as the EB-PBC does; leading axes broadcast.  Tolerance 5e-14, ≈ 14 ulp of
    m g ≈ 17 N (observed 7.1e-15 against the EB-PBC, bit-equal against the formula)."""
    rng = np.random.default_rng(1)
    H = rand_poses(rng, 3)
    c = split(spd(rng, [3.0, 6.0, 12.0]), g=9.81)
    W = c.wrench(H, np.zeros(6), H)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)
        e = EBPBC(K_t=PAPER_K_T, K_o=PAPER_K_O, K_d=PAPER_K_D, mass=MASS)
    np.testing.assert_allclose(W, e.wrench(H, np.zeros(6), H), rtol=0, atol=5e-14)
    expected = np.zeros((3, 6))
    expected[:, 3:] = MASS * 9.81 * H[:, 2, :3]
    np.testing.assert_allclose(W, expected, rtol=0, atol=5e-14)
    assert c.wrench(H[:, None], np.zeros((5, 6)), np.eye(4)).shape == (3, 5, 6)
