"""Properties of phuav.lie.se3: group axioms, hat/vee, the paper's identities (6)-(11),
exp/log, the adjoint maps and the input checks.

Conventions are those of docs/model.md §1: twists (ω, v) angular first, wrenches (τ, f),
Ad_H = [[R, 0], [ξ̃ R, R]].

Every property runs over the batch shapes (), (1,), (3,), (3, 1, 2) and, where it
draws random elements, over three samplings (the jaxlie scheme): uniform, exp(randn)
and exp(1e-7 randn).  Hypothesis only provides the seed of a numpy Generator, so a
failure is reproduced from the seed it prints.

Tolerances.  Draws are bounded (|ω| ≤ 3 < π, |v|, |ξ| ≤ 10, matrix entries ≤ 10/3),
so every quantity compared is at most ~1e3 in size and comes out of at most a few
dozen floating-point operations.  Each comparison has its own absolute bound: the
double round-off of that computation, set 5–10× above the worst error observed over
200 hypothesis examples × every batch shape and sampling (800–3200 draws; "obs." in
the comments), which is a few ulp of the compared quantity (eps = 2.2e-16 is the
machine epsilon of float64; the ulp of 10 is 1.8e-15, of 100 1.4e-14).  The worst
case always comes from the uniform or exp(randn) draws; the exp(1e-7 randn) draws,
whose quantities are ~1e-7, err far less.  Where the observed error is exactly 0
(the same operations in the same order) the bound is a few ulp all the same, unless
exactness is guaranteed (copies, multiplication by the identity).  Other classes: a
central difference (step h, truncation O(h²) plus round-off eps/h) in
test_identity_6_relative_twists, against scipy's expm (relative), relative bounds
on tiny rotation vectors, and the principal branch of log (a spec).
"""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st

from phuav.lie import se3

EPS = np.finfo(np.float64).eps
W_MAX, V_MAX = 3.0, 10.0  # bounds on |ω| (rad) and |v|, |ξ|; |ω| < π keeps log unique

BATCH_SHAPES = [(), (1,), (3,), (3, 1, 2)]
SAMPLINGS = ["uniform", "exp_randn", "exp_small"]

over_shapes = pytest.mark.parametrize("batch", BATCH_SHAPES, ids=str)
over_samplings = pytest.mark.parametrize("sampling", SAMPLINGS)
seeds = given(seed=st.integers(min_value=0, max_value=2**32 - 1))


# --------------------------------------------------------------- samplers
def draw(rng, batch, core, sampling, bound):
    """Array of shape batch + core; the last axis has Euclidean norm ≤ bound.

    uniform: components uniform; exp_randn: standard normal (clipped to the bound);
    exp_small: 1e-7 standard normal (the near-identity regime of exp and log).
    """
    shape = tuple(batch) + tuple(core)
    b = bound / np.sqrt(core[-1])  # per component, so the norm of the last axis ≤ bound
    if sampling == "uniform":
        return rng.uniform(-b, b, shape)
    if sampling == "exp_randn":
        return np.clip(rng.standard_normal(shape), -b, b)
    return 1e-7 * rng.standard_normal(shape)


def draw_twist(rng, batch, sampling):
    """Twist (ω, v) with |ω| ≤ W_MAX and |v| ≤ V_MAX."""
    w = draw(rng, batch, (3,), sampling, W_MAX)
    v = draw(rng, batch, (3,), sampling, V_MAX)
    return np.concatenate([w, v], axis=-1)


def quat_to_R(q):
    """Rotation of a unit quaternion (w, x, y, z), written out independently of se3."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def pose(R, xi):
    H = np.zeros(R.shape[:-2] + (4, 4))
    H[..., :3, :3] = R
    H[..., :3, 3] = xi
    H[..., 3, 3] = 1.0
    return H


def draw_rotation(rng, batch):
    """Haar-uniform rotation (normalised Gaussian quaternion): every angle in [0, π]."""
    q = rng.standard_normal(tuple(batch) + (4,))
    return quat_to_R(q / np.linalg.norm(q, axis=-1, keepdims=True))


def draw_pose(rng, batch, sampling):
    """Pose: Haar rotation and uniform ξ (uniform), else exp of a drawn twist."""
    if sampling == "uniform":
        return pose(draw_rotation(rng, batch), draw(rng, batch, (3,), sampling, V_MAX))
    return se3.exp(draw_twist(rng, batch, sampling))


def draw_axis(rng, batch):
    a = rng.standard_normal(tuple(batch) + (3,))
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def rodrigues(theta, a):
    """exp(θ ã) = cosθ I + sinθ ã + (1 − cosθ) a aᵀ, written out independently of se3."""
    c, s = np.cos(theta), np.sin(theta)
    a_hat = np.zeros(a.shape + (3,))
    a_hat[..., 0, 1], a_hat[..., 0, 2], a_hat[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    a_hat = a_hat - np.swapaxes(a_hat, -1, -2)
    return c * np.eye(3) + s * a_hat + (1 - c) * a[..., :, None] * a[..., None, :]


def mv(M, x):
    return np.einsum("...ij,...j->...i", M, x)


def tr(A):
    return np.trace(A, axis1=-2, axis2=-1)


def assert_close(actual, expected, tol):
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, (actual.shape, expected.shape)
    np.testing.assert_allclose(actual, expected, rtol=0.0, atol=tol)


I4 = np.eye(4)


# --------------------------------------------------------- group axioms
@over_shapes
@over_samplings
@seeds
def test_identity_and_inverse(batch, sampling, seed):
    rng = np.random.default_rng(seed)
    H = draw_pose(rng, batch, sampling)
    eye = np.broadcast_to(I4, H.shape)
    assert_close(se3.exp(np.zeros(tuple(batch) + (6,))), eye, tol=0.0)  # exact by construction
    assert_close(H @ se3.exp(np.zeros(6)), H, tol=0.0)  # times I: no rounding
    # |ξ| ≤ 10 enters H H⁻¹'s translation (−R Rᵀ ξ + ξ), not H⁻¹ H's: obs. 8e-15, 2e-15
    assert_close(H @ se3.inv(H), eye, tol=5e-14)
    assert_close(se3.inv(H) @ H, eye, tol=1e-14)
    assert_close(se3.inv(se3.inv(H)), H, tol=5e-14)  # obs. 8e-15


@over_shapes
@over_samplings
@seeds
def test_associativity_and_closure(batch, sampling, seed):
    rng = np.random.default_rng(seed)
    H1, H2, H3 = (draw_pose(rng, batch, sampling) for _ in range(3))
    assert_close((H1 @ H2) @ H3, H1 @ (H2 @ H3), tol=2e-14)  # entries ≲ 30; obs. 3.6e-15
    # A product of rotations loses orthonormality only by rounding, ~10 eps ≈ 2e-15
    # (obs. 3.2e-15).
    for G in (H1 @ H2, se3.inv(H1) @ H3, se3.exp(draw_twist(rng, batch, sampling))):
        assert np.all(se3.rotation_error(G[..., :3, :3]) < 2e-14)
        assert np.all(np.linalg.det(G[..., :3, :3]) > 0)
        assert_close(G[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], G.shape[:-1]), tol=0.0)


# -------------------------------------------------------------- hat / vee
@over_shapes
@over_samplings
@seeds
def test_hat_vee(batch, sampling, seed):
    rng = np.random.default_rng(seed)
    w, x = (draw(rng, batch, (3,), sampling, V_MAX) for _ in range(2))
    T = draw_twist(rng, batch, sampling)
    W_hat, T_hat = se3.hat(w), se3.hat(T)
    assert W_hat.shape == tuple(batch) + (3, 3) and T_hat.shape == tuple(batch) + (4, 4)
    # hat and vee only copy entries: exact equality.
    assert_close(se3.vee(W_hat), w, tol=0.0)
    assert_close(se3.vee(T_hat), T, tol=0.0)
    assert_close(se3.hat(se3.vee(W_hat)), W_hat, tol=0.0)
    assert_close(se3.hat(se3.vee(T_hat)), T_hat, tol=0.0)
    assert_close(W_hat, -np.swapaxes(W_hat, -1, -2), tol=0.0)
    assert_close(T_hat[..., :3, :3], se3.hat(T[..., :3]), tol=0.0)
    assert_close(T_hat[..., :3, 3], T[..., 3:], tol=0.0)
    assert_close(T_hat[..., 3, :], np.zeros(tuple(batch) + (4,)), tol=0.0)
    # products of entries ≤ 10: 5e-14 is a few ulp of 100 (obs. bit-equal)
    assert_close(mv(W_hat, x), np.cross(w, x), tol=5e-14)


# ------------------------------------------------- identities (6)-(11)
@over_shapes
@over_samplings
@seeds
def test_identities_7_8_9(batch, sampling, seed):
    rng = np.random.default_rng(seed)
    v, w = (draw(rng, batch, (3,), sampling, V_MAX) for _ in range(2))
    R = se3.exp(draw_twist(rng, batch, sampling))[..., :3, :3]
    v_hat, w_hat = se3.hat(v), se3.hat(w)
    # |v|, |w| ≤ 10: the trace is ≲ 200 (ulp 2.8e-14; obs. 2.8e-14), the products ≲ 100
    # (obs. bit-equal: the same products), the rotated hat ≲ 10 (obs. 4.8e-15).
    assert_close(tr(v_hat @ w_hat), -2.0 * np.sum(v * w, axis=-1), tol=2e-13)  # (7)
    assert_close(mv(v_hat, w), -mv(w_hat, v), tol=5e-14)  # (8)
    assert_close(mv(v_hat, w), mv(np.swapaxes(w_hat, -1, -2), v), tol=5e-14)  # (8)
    assert_close(se3.hat(mv(R, v)), R @ v_hat @ np.swapaxes(R, -1, -2), tol=3e-14)  # (9)


@over_shapes
@over_samplings
@seeds
def test_identities_10_11(batch, sampling, seed):
    rng = np.random.default_rng(seed)
    A, B = (draw(rng, batch, (3, 3), sampling, V_MAX) for _ in range(2))
    w = draw(rng, batch, (3,), sampling, V_MAX)
    # entries of A ≤ 10/3 (ulp 4.4e-16): obs. 8.9e-16; the traces of products ≲ 100:
    # obs. 2.8e-14; ṽ ≲ 70: obs. 1.4e-14.
    assert_close(se3.sk(A) + se3.sym(A), A, tol=5e-15)
    tr_AB = tr(se3.sym(A) @ se3.sym(B)) + tr(se3.sk(A) @ se3.sk(B))
    assert_close(tr(A @ B), tr_AB, tol=2e-13)  # (10)
    # (11), forward direction: v = (tr(A) I − Aᵀ) w  ⇒  ṽ = 2 sk(A w̃).
    v = mv(tr(A)[..., None, None] * np.eye(3) - np.swapaxes(A, -1, -2), w)
    assert_close(se3.hat(v), 2.0 * se3.sk(A @ se3.hat(w)), tol=1e-13)


@over_shapes
@over_samplings
@seeds
def test_identity_6_relative_twists(batch, sampling, seed):
    """(6) T^{j,k}_j = −T^{k,j}_j for H^k_j(t) = exp(tX) H0.

    T̃^{j,k}_j = (H^k_j)⁻¹ Ḣ^k_j (twist of Ψ_j relative to Ψ_k, in Ψ_j) and
    T̃^{k,j}_j = Ḣ^j_k (H^j_k)⁻¹ with H^j_k = (H^k_j)⁻¹ (Ψ_k relative to Ψ_j, in Ψ_j).
    Analytically T^{j,k}_j = Ad_{H0⁻¹} X.  (The paper's text prints the right side
    as "T j,j k", a PDF-extraction artefact.)
    """
    rng = np.random.default_rng(seed)
    X = draw_twist(rng, batch, sampling)
    H0 = draw_pose(rng, batch, sampling)

    def H(t):
        return se3.exp(t * X) @ H0

    h = 1e-5
    dH = (H(h) - H(-h)) / (2 * h)
    dH_inv = (se3.inv(H(h)) - se3.inv(H(-h))) / (2 * h)
    T_jk_j = se3.vee(se3.inv(H0) @ dH)
    T_kj_j = se3.vee(dH_inv @ H0)
    # Central differences: truncation ≤ h²/6 ‖X̃‖³ ‖H0⁻¹‖ ‖H0‖ (the third derivative of
    # H(t) = exp(tX) H0), rounding ≤ 4 eps ‖H‖ ‖H0⁻¹‖ / h; ‖X̃‖ ≤ |ω| + |v|.  In the
    # sum T_jk + T_kj the truncation cancels exactly (the two differences are the odd
    # series ±H0⁻¹ sinh-like(hX̃) H0), so only rounding is left: eps ‖H‖ ‖H0⁻¹‖ / h.
    # Observed worst cases over 1500 seeds × every shape: 0.20 of the rounding bound
    # for the sum, 0.13 of the full bound for the analytic twist (uniform and exp(randn)
    # draws; the exp(1e-7 randn) draws err ~1e-8 of it: both terms are ~0 there).
    nX = np.linalg.norm(X[..., :3], axis=-1) + np.linalg.norm(X[..., 3:], axis=-1)
    nH = np.linalg.norm(H0, axis=(-2, -1)) * np.linalg.norm(se3.inv(H0), axis=(-2, -1))
    tol_round = EPS * nH / h
    assert np.all(np.abs(T_jk_j + T_kj_j).max(axis=-1) <= tol_round)
    tol = h**2 / 6 * nX**3 * nH + 4 * tol_round
    T_analytic = mv(se3.Ad(se3.inv(H0)), X)
    assert np.all(np.abs(T_jk_j - T_analytic).max(axis=-1) <= tol)
    # Exact forms: d/dt (H0⁻¹ e^{−tX}) at 0 is −H0⁻¹ X̃, so T̃^{k,j}_j = −H0⁻¹ X̃ H0
    # (entries ≲ 1e2 after two products; obs. 1.4e-14).
    assert_close(se3.vee(-se3.inv(H0) @ se3.hat(X) @ H0), -T_analytic, tol=1e-13)


# ---------------------------------------------------------------- exp / log
@over_shapes
@over_samplings
@seeds
def test_exp_log_round_trips(batch, sampling, seed):
    rng = np.random.default_rng(seed)
    T = draw_twist(rng, batch, sampling)  # |ω| ≤ 3 < π: log is the inverse of exp
    assert_close(se3.log(se3.exp(T)), T, tol=3e-14)  # |v| ≤ 10; obs. 4.4e-15
    H = draw_pose(rng, batch, sampling)  # uniform: every angle up to π
    assert_close(se3.exp(se3.log(H)), H, tol=2e-14)  # obs. 3.6e-15
    # the principal branch (a spec): |ω| ≤ π up to the rounding of π itself
    assert np.all(np.linalg.norm(se3.log(H)[..., :3], axis=-1) <= np.pi + 4 * EPS)
    w = T[..., :3]
    assert_close(se3.so3_log(se3.so3_exp(w)), w, tol=5e-15)  # |ω| ≤ 3; obs. 1.1e-15
    # the same closed form (obs. bit-equal); a few ulp of entries ≤ 1
    assert_close(se3.so3_exp(w), se3.exp(T)[..., :3, :3], tol=1e-15)


@over_shapes
@over_samplings
@seeds
def test_exp_matches_expm(batch, sampling, seed):
    T = draw_twist(np.random.default_rng(seed), batch, sampling)
    H, H_ref = se3.exp(T), scipy.linalg.expm(se3.hat(T))
    # expm (Padé, scaling and squaring) is accurate to a few eps relative, as are the
    # closed forms: observed worst case 2.0e-15 relative (Frobenius); 2e-14 is 10× that
    # (scipy's expm may round differently elsewhere).  The cancellation the closed
    # forms once had near the series switch is test_log_accuracy_just_above_series_switch.
    err = np.linalg.norm(H - H_ref, axis=(-2, -1))
    assert np.all(err <= 2e-14 * np.linalg.norm(H_ref, axis=(-2, -1)))


@over_shapes
@pytest.mark.parametrize("angle", [1e-7, 1e-12, 0.0])
@seeds
def test_exp_log_near_zero(batch, angle, seed):
    rng = np.random.default_rng(seed)
    w = angle * draw_axis(rng, batch)
    T = np.concatenate([w, draw(rng, batch, (3,), "uniform", V_MAX)], axis=-1)
    T_back = se3.log(se3.exp(T))
    assert_close(T_back, T, tol=5e-15)  # |v| ≤ 10 (ulp 1.8e-15); obs. 8.9e-16
    # The rotation vector must be recovered to relative accuracy (an absolute bound
    # would accept log ≡ 0); the series branch involves no cancellation, error ~ eps |ω|
    # (obs. 2.7e-16 |ω|, exact at 1e-12 and 0), bound 9 eps |ω|.
    assert np.all(np.abs(T_back[..., :3] - w).max(axis=-1) <= 2e-15 * angle)
    assert_close(se3.so3_log(se3.so3_exp(w)), w, tol=2e-15 * angle)
    H = draw_pose(rng, batch, "uniform") @ se3.exp(T)
    assert_close(se3.exp(se3.log(se3.inv(H) @ H)), np.broadcast_to(I4, H.shape), tol=1e-14)


@over_shapes
@pytest.mark.parametrize("delta", [1e-3, 1e-6, 1e-9, 0.0])
@seeds
def test_exp_log_near_pi(batch, delta, seed):
    rng = np.random.default_rng(seed)
    a = draw_axis(rng, batch)
    T = np.concatenate([(np.pi - delta) * a, draw(rng, batch, (3,), "uniform", V_MAX)], axis=-1)
    H = se3.exp(T)
    T_back = se3.log(H)
    # observed worst cases (1600 draws per δ): 3.6e-15, 5.8e-15 (|v| ≤ 10), 1.3e-15 (ω)
    assert_close(se3.exp(T_back), H, tol=2e-14)
    if delta > 0:
        assert_close(T_back, T, tol=3e-14)
    else:  # at exactly π, ω and −ω give the same rotation: either sign is right
        w = T_back[..., :3]
        err = np.minimum(np.abs(w - np.pi * a).max(axis=-1), np.abs(w + np.pi * a).max(axis=-1))
        assert np.all(err <= 1e-14)


@over_shapes
@pytest.mark.parametrize("delta", [1e-6, 1e-7, 1e-9, 1e-12])
@seeds
def test_so3_log_accuracy_near_pi(batch, delta, seed):
    """so3_log within 1e-6 of π: the axis comes from sym R, which is well conditioned
    there, so a few eps is achievable: observed 1.3e-15 (6 ulp of π), bound 1e-14; the
    rotation is built by an independent Rodrigues formula."""
    a = draw_axis(np.random.default_rng(seed), batch)
    theta = np.pi - delta
    assert_close(se3.so3_log(rodrigues(theta, a)), theta * a, tol=1e-14)


@over_shapes
def test_log_accuracy_just_above_series_switch(batch):
    # Regression: D = (1 − θ sinθ / (2(1 − cosθ)))/θ² used to cancel just above the
    # series switch θ = 1e-3 (1 − cosθ has relative error eps/θ²); the half-angle
    # form (1 − (θ/2) cot(θ/2))/θ² does not.
    # θ = 1.0001e-3, ξ ⟂ ω, |ξ| = 10 (inside the bounded draws): the error was
    # δD θ² |ξ| ≈ 2.6e-10, against ~1e-15 at every other angle (obs. 1.8e-15 now; the
    # bound 1e-14 is 5× that and 26000× below the regression).
    T = np.broadcast_to([1.0001e-3, 0.0, 0.0, 0.0, 10.0, 0.0], tuple(batch) + (6,))
    assert_close(se3.log(scipy.linalg.expm(se3.hat(T))), T, tol=1e-14)


# -------------------------------------------------------------- adjoints
@over_shapes
@over_samplings
@seeds
def test_adjoint_conjugation_and_homomorphism(batch, sampling, seed):
    rng = np.random.default_rng(seed)
    H, G = draw_pose(rng, batch, sampling), draw_pose(rng, batch, sampling)
    T = draw_twist(rng, batch, sampling)
    AdH = se3.Ad(H)
    assert AdH.shape == tuple(batch) + (6, 6)
    # entries ≲ 1e2 (ξ̃ R with |ξ| ≤ 10, products of two of them); observed worst cases
    # 1.4e-14, 1.2e-14, 7.6e-15, 8.9e-15 (LAPACK's inv: 9×), 8.9e-15
    assert_close(H @ se3.exp(T) @ se3.inv(H), se3.exp(mv(AdH, T)), tol=1e-13)
    assert_close(H @ se3.hat(T) @ se3.inv(H), se3.hat(mv(AdH, T)), tol=1e-13)
    assert_close(se3.Ad(H @ G), AdH @ se3.Ad(G), tol=5e-14)
    assert_close(se3.Ad(se3.inv(H)), np.linalg.inv(AdH), tol=8e-14)
    assert_close(se3.Ad(se3.inv(H)) @ AdH, np.broadcast_to(np.eye(6), AdH.shape), tol=5e-14)


@over_shapes
@over_samplings
@seeds
def test_ad_is_the_matrix_commutator(batch, sampling, seed):
    rng = np.random.default_rng(seed)
    X, Y = draw_twist(rng, batch, sampling), draw_twist(rng, batch, sampling)
    X_hat, Y_hat = se3.hat(X), se3.hat(Y)
    # [X, Y] ≲ 60 (ulp 7e-15): obs. 3.6e-15 against the commutator, bit-equal against
    # −ad(Y) X (the same products); 5e-14 is a few ulp for either
    assert_close(mv(se3.ad(X), Y), se3.vee(X_hat @ Y_hat - Y_hat @ X_hat), tol=2e-14)
    assert_close(mv(se3.ad(X), Y), -mv(se3.ad(Y), X), tol=5e-14)


@over_shapes
@over_samplings
@seeds
def test_power_pairing_is_frame_invariant(batch, sampling, seed):
    """(5): with T^k = Ad_H T^j and W^j = Ad_Hᵀ W^k, the power (W^j)ᵀ T^j = (W^k)ᵀ T^k."""
    rng = np.random.default_rng(seed)
    H, T = draw_pose(rng, batch, sampling), draw_twist(rng, batch, sampling)
    W = np.concatenate([draw(rng, batch, (3,), sampling, V_MAX) for _ in range(2)], axis=-1)
    AdH = se3.Ad(H)
    power_j = np.sum(mv(np.swapaxes(AdH, -1, -2), W) * T, axis=-1)
    power_k = np.sum(W * mv(AdH, T), axis=-1)
    assert_close(power_j, power_k, tol=5e-13)  # powers ≲ 1e3 (ulp 1.1e-13); obs. 5.7e-14


# ----------------------------------------------------------- rotations, rpy
@over_shapes
@seeds
def test_elementary_rotations_are_right_handed(batch, seed):
    a = np.random.default_rng(seed).uniform(-np.pi, np.pi, batch)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)

    def mat(rows):
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    # cos and sin of the same angle, possibly by another libm: obs. 4.4e-16 (2 ulp)
    assert_close(se3.rot_x(a), mat([[o, z, z], [z, c, -s], [z, s, c]]), tol=3e-15)
    assert_close(se3.rot_y(a), mat([[c, z, s], [z, o, z], [-s, z, c]]), tol=3e-15)
    assert_close(se3.rot_z(a), mat([[c, -s, z], [s, c, z], [z, z, o]]), tol=3e-15)


@over_shapes
@seeds
def test_rpy_round_trip(batch, seed):
    rng = np.random.default_rng(seed)
    roll, yaw = rng.uniform(-np.pi, np.pi, (2,) + tuple(batch))
    pitch = rng.uniform(-np.pi / 2 + 0.01, np.pi / 2 - 0.01, batch)
    R = se3.rpy_to_R(roll, pitch, yaw)
    # entries ≤ 1 from two products (obs. bit-equal): a few ulp
    assert_close(R, se3.rot_z(yaw) @ se3.rot_y(pitch) @ se3.rot_x(roll), tol=2e-15)
    # |pitch| ≤ π/2 − 0.01 bounds the conditioning of arcsin and atan2 by 1/cos ≈ 100,
    # so the angles are good to ~1e2 eps (obs. 2.2e-14 ≈ 1e2 eps); compared modulo 2π
    # (atan2 returns (−π, π]).
    diff = se3.R_to_rpy(R) - np.stack([roll, pitch, yaw], axis=-1)
    assert_close(np.angle(np.exp(1j * diff)), np.zeros(tuple(batch) + (3,)), tol=2e-13)


# -------------------------------------------------------------- bad input
@over_shapes
def test_wrong_shapes_raise_naming_the_argument(batch):
    b = tuple(batch)
    with pytest.raises(ValueError, match=r"T must have shape \(\.\.\., 6\)"):
        se3.exp(np.zeros(b + (5,)))
    with pytest.raises(ValueError, match=r"H must have shape \(\.\.\., 4, 4\)"):
        se3.log(np.zeros(b + (3, 3)))
    with pytest.raises(ValueError, match="H must have shape"):
        se3.Ad(np.zeros(b + (6, 6)))
    with pytest.raises(ValueError, match="T must have shape"):
        se3.ad(np.zeros(b + (3,)))
    with pytest.raises(ValueError, match="R must have shape"):
        se3.so3_log(np.zeros(b + (4, 4)))
    with pytest.raises(ValueError, match="hat takes"):
        se3.hat(np.zeros(b + (4,)))


@over_shapes
@pytest.mark.parametrize(
    ("R", "message"),
    [
        (1.1 * np.eye(3), "not on SO\\(3\\)"),
        (np.full((3, 3), np.nan), "NaN"),
        (np.diag([1.0, 1.0, -1.0]), "reflection"),
    ],
    ids=["scaled", "nan", "reflection"],
)
def test_check_pose_rejects_non_rotations(batch, R, message):
    H = np.array(np.broadcast_to(I4, tuple(batch) + (4, 4)))
    assert_close(se3.check_pose(H), H, tol=0.0)
    H.reshape(-1, 4, 4)[-1, :3, :3] = R  # one bad element in an otherwise valid batch
    with pytest.raises(ValueError, match="H_I_B") as info:
        se3.check_pose(H, name="H_I_B")
    assert info.match(message)
