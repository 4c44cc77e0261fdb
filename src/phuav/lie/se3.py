"""The Lie groups SO(3) and SE(3), their algebras and their adjoint maps.

Conventions (docs/model.md §1, the paper's Section II), used everywhere in phuav:

* pose ``H = [[R, ξ], [0, 1]]``, shape ``(..., 4, 4)``;
* twist ``T = (ω, v)``, **angular part first**, shape ``(..., 6)``
  (jaxlie, manif and Sophus use (v, ω): do not mix), ``T̃ = [[ω̃, v], [0, 0]]``;
* wrench ``W = (τ, f)``, torque first; the pairing ``Wᵀ T = τ·ω + f·v`` is power;
* ``hat(ω) = ω̃`` with ``ω̃ x = ω × x``, ``vee`` its inverse;
* ``Ad_H = [[R, 0], [ξ̃ R, R]]`` maps twists ``T^k = Ad_{H^k_j} T^j``; wrenches
  go the other way, ``W^j = Ad_{H^k_j}ᵀ W^k`` (5).

Every public function broadcasts over leading batch axes; a single element is
batch shape ``()``.  Each is a numba gufunc around one element-wise core (the
``_*_into`` functions), which the simulator's compiled kernels call directly.
"""

from __future__ import annotations

import math

import numpy as np

from phuav._jit import _D4, _D6, core, gufunc, inline_core, local

__all__ = [
    "hat",
    "vee",
    "sk",
    "sym",
    "exp",
    "log",
    "inv",
    "Ad",
    "ad",
    "so3_exp",
    "so3_log",
    "rot_x",
    "rot_y",
    "rot_z",
    "rpy_to_R",
    "R_to_rpy",
    "make_pose",
    "rotation_error",
    "check_pose",
]

# Below this angle the closed forms lose digits to cancellation and their
# Taylor series (truncated after the θ⁴ term, error < θ⁶ ≈ 1e-18) are used.
_SMALL = 1e-3


# ----------------------------------------------------------------- 3x3 cores
@core
def _hat3_into(w, out):
    out[0, 0] = 0.0
    out[0, 1] = -w[2]
    out[0, 2] = w[1]
    out[1, 0] = w[2]
    out[1, 1] = 0.0
    out[1, 2] = -w[0]
    out[2, 0] = -w[1]
    out[2, 1] = w[0]
    out[2, 2] = 0.0


@core
def _cross_into(a, b, out):
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


@core
def _so3_coeffs(th):
    """A = sinθ/θ, B = (1−cosθ)/θ², C = (θ−sinθ)/θ³ with small-angle series."""
    if th < _SMALL:
        t2 = th * th
        A = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        B = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
        C = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
    else:
        s = math.sin(th)
        sh = math.sin(0.5 * th)
        A = s / th
        B = 2.0 * sh * sh / (th * th)  # (1 − cosθ)/θ², half-angle form: no cancellation
        C = (th - s) / (th * th * th)
    return A, B, C


@inline_core
def _rodrigues_into(w, th, A, B, R):
    """Rodrigues' formula R = I + A ω̃ + B ω̃², ω̃² = ωωᵀ − θ² I, into ``R[:3, :3]``.

    ``th`` = |ω| and ``A``, ``B`` from :func:`_so3_coeffs`; ``R`` is a 3x3
    rotation or a 4x4 pose, whose other entries are left alone.  The one
    implementation, inlined into :func:`_so3_exp_into` and :func:`_se3_exp_into`.
    """
    t2 = th * th
    for i in range(3):
        for j in range(3):
            R[i, j] = B * w[i] * w[j]
        R[i, i] += 1.0 - B * t2
    R[0, 1] -= A * w[2]
    R[0, 2] += A * w[1]
    R[1, 0] += A * w[2]
    R[1, 2] -= A * w[0]
    R[2, 0] -= A * w[1]
    R[2, 1] += A * w[0]


@core
def _so3_exp_into(w, R):
    """exp(ω̃) by Rodrigues' formula (:func:`_rodrigues_into`)."""
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    A, B, _ = _so3_coeffs(th)
    _rodrigues_into(w, th, A, B, R)


@core
def _so3_log_into(R, w):
    """Inverse of Rodrigues, accurate at every angle in [0, π].

    θ = atan2(|vee sk R|, (tr R − 1)/2) is well conditioned everywhere.  Near 0
    ω = θ/sinθ · vee(sk R) with a series for θ/sinθ; above π/2 the axis comes
    from the symmetric part, sym R = cosθ I + (1 − cosθ) a aᵀ, and its sign
    from the skew part, whose magnitude sinθ vanishes at π.
    """
    sx = 0.5 * (R[2, 1] - R[1, 2])
    sy = 0.5 * (R[0, 2] - R[2, 0])
    sz = 0.5 * (R[1, 0] - R[0, 1])
    s = math.sqrt(sx * sx + sy * sy + sz * sz)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    th = math.atan2(s, c)
    if th < _SMALL:
        t2 = th * th
        f = 1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0
        w[0] = f * sx
        w[1] = f * sy
        w[2] = f * sz
        return
    if c > -0.5:  # θ < 2π/3: sinθ ≥ 0.87, the skew part is well conditioned
        f = th / s
        w[0] = f * sx
        w[1] = f * sy
        w[2] = f * sz
        return
    d = 1.0 - c
    k = 0
    if R[1, 1] > R[k, k]:
        k = 1
    if R[2, 2] > R[k, k]:
        k = 2
    # column k of a aᵀ = (sym R − cosθ I)/(1 − cosθ)
    a0 = 0.5 * (R[0, k] + R[k, 0]) / d
    a1 = 0.5 * (R[1, k] + R[k, 1]) / d
    a2 = 0.5 * (R[2, k] + R[k, 2]) / d
    if k == 0:
        a0 = (R[0, 0] - c) / d
    elif k == 1:
        a1 = (R[1, 1] - c) / d
    else:
        a2 = (R[2, 2] - c) / d
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if a0 * sx + a1 * sy + a2 * sz < 0.0:
        n = -n
    w[0] = th * a0 / n
    w[1] = th * a1 / n
    w[2] = th * a2 / n


@core
def _pose_error_into(H, H_D, e_p, e_R):
    """The error of pose H from the set-point H_D: ``e_p = p − p_D`` (in the
    frame both are given in) and ``e_R = log(R_Dᵀ R)`` (rad, in Ψ_D's axes)."""
    for a in range(3):
        e_p[a] = H[a, 3] - H_D[a, 3]
    Re = local((3, 3))
    for a in range(3):
        for b in range(3):
            Re[a, b] = H_D[0, a] * H[0, b] + H_D[1, a] * H[1, b] + H_D[2, a] * H[2, b]
    _so3_log_into(Re, e_R)


# ----------------------------------------------------------------- 4x4 cores
@inline_core
def _se3_exp_into(T, H):
    """exp(T̃) = [[R, V v], [0, 1]], V = I + B ω̃ + C ω̃²."""
    w = T[:3]
    v = T[3:]
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    A, B, C = _so3_coeffs(th)
    _rodrigues_into(w, th, A, B, H)  # R = exp(ω̃)
    # V v = v + B ω×v + C ω×(ω×v)
    wxv0 = w[1] * v[2] - w[2] * v[1]
    wxv1 = w[2] * v[0] - w[0] * v[2]
    wxv2 = w[0] * v[1] - w[1] * v[0]
    wwv0 = w[1] * wxv2 - w[2] * wxv1
    wwv1 = w[2] * wxv0 - w[0] * wxv2
    wwv2 = w[0] * wxv1 - w[1] * wxv0
    H[0, 3] = v[0] + B * wxv0 + C * wwv0
    H[1, 3] = v[1] + B * wxv1 + C * wwv1
    H[2, 3] = v[2] + B * wxv2 + C * wwv2
    H[3, 0] = 0.0
    H[3, 1] = 0.0
    H[3, 2] = 0.0
    H[3, 3] = 1.0


@core
def _se3_log_into(H, T):
    """log: ω = log R, v = V⁻¹ ξ, V⁻¹ = I − ½ ω̃ + D ω̃²."""
    _so3_log_into(H[:3, :3], T[:3])
    w0 = T[0]
    w1 = T[1]
    w2 = T[2]
    th = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if th < _SMALL:
        t2 = th * th
        D = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    else:
        # D = (1 − θ sinθ / (2(1 − cosθ)))/θ² = (1 − (θ/2) cot(θ/2))/θ²
        h = 0.5 * th
        D = (1.0 - h * math.cos(h) / math.sin(h)) / (th * th)
    x0 = H[0, 3]
    x1 = H[1, 3]
    x2 = H[2, 3]
    wx0 = w1 * x2 - w2 * x1
    wx1 = w2 * x0 - w0 * x2
    wx2 = w0 * x1 - w1 * x0
    ww0 = w1 * wx2 - w2 * wx1
    ww1 = w2 * wx0 - w0 * wx2
    ww2 = w0 * wx1 - w1 * wx0
    T[3] = x0 - 0.5 * wx0 + D * ww0
    T[4] = x1 - 0.5 * wx1 + D * ww1
    T[5] = x2 - 0.5 * wx2 + D * ww2


@core
def _inv_into(H, out):
    """H⁻¹ = [[Rᵀ, −Rᵀ ξ], [0, 1]]."""
    for i in range(3):
        for j in range(3):
            out[i, j] = H[j, i]
    for i in range(3):
        out[i, 3] = -(H[0, i] * H[0, 3] + H[1, i] * H[1, 3] + H[2, i] * H[2, 3])
        out[3, i] = 0.0
    out[3, 3] = 1.0


@core
def _mul4_into(A, B, out):
    """out = A B for poses (out may not alias A or B)."""
    for i in range(3):
        for j in range(4):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
        out[i, 3] += A[i, 3]
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@core
def _Ad_into(H, out):
    """Ad_H = [[R, 0], [ξ̃ R, R]] (Section II)."""
    x0 = H[0, 3]
    x1 = H[1, 3]
    x2 = H[2, 3]
    for i in range(3):
        for j in range(3):
            r = H[i, j]
            out[i, j] = r
            out[i + 3, j + 3] = r
            out[i, j + 3] = 0.0
    for j in range(3):
        r0 = H[0, j]
        r1 = H[1, j]
        r2 = H[2, j]
        out[3, j] = x1 * r2 - x2 * r1
        out[4, j] = x2 * r0 - x0 * r2
        out[5, j] = x0 * r1 - x1 * r0


@core
def _Ad_apply(H, T, out):
    """out = Ad_H T without forming the 6x6 matrix (out may not alias T)."""
    for i in range(3):
        out[i] = H[i, 0] * T[0] + H[i, 1] * T[1] + H[i, 2] * T[2]
        out[i + 3] = H[i, 0] * T[3] + H[i, 1] * T[4] + H[i, 2] * T[5]
    x0 = H[0, 3]
    x1 = H[1, 3]
    x2 = H[2, 3]
    out[3] += x1 * out[2] - x2 * out[1]
    out[4] += x2 * out[0] - x0 * out[2]
    out[5] += x0 * out[1] - x1 * out[0]


@core
def _AdT_apply(H, W, out):
    """out = Ad_Hᵀ W for a wrench W = (τ, f) (5); out may not alias W.

    Ad_Hᵀ = [[Rᵀ, −Rᵀ ξ̃], [0, Rᵀ]], so out = (Rᵀ (τ − ξ × f), Rᵀ f).
    """
    x0 = H[0, 3]
    x1 = H[1, 3]
    x2 = H[2, 3]
    t0 = W[0] - (x1 * W[5] - x2 * W[4])
    t1 = W[1] - (x2 * W[3] - x0 * W[5])
    t2 = W[2] - (x0 * W[4] - x1 * W[3])
    for i in range(3):
        out[i] = H[0, i] * t0 + H[1, i] * t1 + H[2, i] * t2
        out[i + 3] = H[0, i] * W[3] + H[1, i] * W[4] + H[2, i] * W[5]


@core
def _ad_apply(X, Y, out):
    """Lie bracket out = ad_X Y = [X, Y], ad_X = [[ω̃, 0], [ṽ, ω̃]]."""
    w0 = X[0]
    w1 = X[1]
    w2 = X[2]
    v0 = X[3]
    v1 = X[4]
    v2 = X[5]
    out[0] = w1 * Y[2] - w2 * Y[1]
    out[1] = w2 * Y[0] - w0 * Y[2]
    out[2] = w0 * Y[1] - w1 * Y[0]
    out[3] = w1 * Y[5] - w2 * Y[4] + v1 * Y[2] - v2 * Y[1]
    out[4] = w2 * Y[3] - w0 * Y[5] + v2 * Y[0] - v0 * Y[2]
    out[5] = w0 * Y[4] - w1 * Y[3] + v0 * Y[1] - v1 * Y[0]


# ---------------------------------------------------------------- gufuncs
@gufunc(["void(f8[:], f8[:,:])"], "(n)->(n,n)")
def _g_hat3(w, out):
    _hat3_into(w, out)


@gufunc(["void(f8[:], f8[:], f8[:,:])"], "(n),(m)->(m,m)")
def _g_hat6(T, d4, out):
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.0
    _hat3_into(T[:3], out[:3, :3])
    out[0, 3] = T[3]
    out[1, 3] = T[4]
    out[2, 3] = T[5]


@gufunc(["void(f8[:,:], f8[:])"], "(n,n)->(n)")
def _g_vee3(A, out):
    out[0] = A[2, 1]
    out[1] = A[0, 2]
    out[2] = A[1, 0]


@gufunc(["void(f8[:,:], f8[:], f8[:])"], "(n,n),(m)->(m)")
def _g_vee6(A, d6, out):
    out[0] = A[2, 1]
    out[1] = A[0, 2]
    out[2] = A[1, 0]
    out[3] = A[0, 3]
    out[4] = A[1, 3]
    out[5] = A[2, 3]


@gufunc(["void(f8[:], f8[:,:])"], "(n)->(n,n)")
def _g_so3_exp(w, R):
    _so3_exp_into(w, R)


@gufunc(["void(f8[:,:], f8[:])"], "(n,n)->(n)")
def _g_so3_log(R, w):
    _so3_log_into(R, w)


@gufunc(["void(f8[:], f8[:], f8[:,:])"], "(n),(m)->(m,m)")
def _g_exp(T, d4, H):
    _se3_exp_into(T, H)


@gufunc(["void(f8[:,:], f8[:], f8[:])"], "(n,n),(m)->(m)")
def _g_log(H, d6, T):
    _se3_log_into(H, T)


@gufunc(["void(f8[:,:], f8[:,:])"], "(n,n)->(n,n)")
def _g_inv(H, out):
    _inv_into(H, out)


@gufunc(["void(f8[:,:], f8[:], f8[:,:])"], "(n,n),(m)->(m,m)")
def _g_Ad(H, d6, out):
    _Ad_into(H, out)


@gufunc(["void(f8[:], f8[:,:])"], "(n)->(n,n)")
def _g_ad(T, out):
    e = local(6)
    col = local(6)
    for j in range(6):
        e[j] = 0.0
    for j in range(6):
        e[j] = 1.0
        _ad_apply(T, e, col)
        for i in range(6):
            out[i, j] = col[i]
        e[j] = 0.0


# ------------------------------------------------------------- public API
def _as_float(x, name: str, core_shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    k = len(core_shape)
    if a.ndim < k or a.shape[a.ndim - k :] != core_shape:
        want = "(..., " + ", ".join(map(str, core_shape)) + ")"
        raise ValueError(f"{name} must have shape {want}; got shape {a.shape}")
    return a


def hat(x) -> np.ndarray:
    """ω ∈ (..., 3) → ω̃ (..., 3, 3); T = (ω, v) ∈ (..., 6) → T̃ (..., 4, 4) (2)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim >= 1 and a.shape[-1] == 3:
        return _g_hat3(a)
    if a.ndim >= 1 and a.shape[-1] == 6:
        return _g_hat6(a, _D4)
    raise ValueError(f"hat takes (..., 3) or (..., 6); got shape {a.shape}")


def vee(A) -> np.ndarray:
    """Inverse of :func:`hat`: (..., 3, 3) → (..., 3); (..., 4, 4) → (..., 6)."""
    a = np.asarray(A, dtype=np.float64)
    if a.ndim >= 2 and a.shape[-2:] == (3, 3):
        return _g_vee3(a)
    if a.ndim >= 2 and a.shape[-2:] == (4, 4):
        return _g_vee6(a, _D6)
    raise ValueError(f"vee takes (..., 3, 3) or (..., 4, 4); got shape {a.shape}")


def sk(A) -> np.ndarray:
    """Skew-symmetric part (A − Aᵀ)/2, batched."""
    A = np.asarray(A, dtype=np.float64)
    return 0.5 * (A - np.swapaxes(A, -1, -2))


def sym(A) -> np.ndarray:
    """Symmetric part (A + Aᵀ)/2, batched."""
    A = np.asarray(A, dtype=np.float64)
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def so3_exp(w) -> np.ndarray:
    """Rotation exp(ω̃) of a rotation vector ω (rad), (..., 3) → (..., 3, 3)."""
    return _g_so3_exp(_as_float(w, "w", (3,)))


def _on_so3(R, name: str):
    """Refuse a matrix off SO(3) (beyond :data:`ROTATION_TOL`), naming the measure:
    the maps below are defined on rotations only, and would return a silent
    wrong answer for anything else (so3_log(2 I) would be zero)."""
    if not np.all(np.isfinite(R)):
        raise ValueError(f"{name} contains NaN or Inf")
    _require_rotation(R, name, ROTATION_TOL, "is not a rotation")


def _require_rotation(R, what: str, tol: float, off: str) -> None:
    """The SO(3) test of :func:`_on_so3` and :func:`check_pose`: ‖RᵀR − I‖_F ≤ tol
    and det R > 0, else ``ValueError`` "WHAT OFF: ‖RᵀR − I‖_F = …" naming the fix."""
    err = rotation_error(R)
    if np.any(err > tol):
        raise ValueError(
            f"{what} {off}: ‖RᵀR − I‖_F = {np.max(err):.3g} > {tol:g}; "
            "project it onto SO(3) first (e.g. U Vᵀ of its SVD R = U S Vᵀ)"
        )
    if np.any(np.linalg.det(R) < 0):
        raise ValueError(f"{what} has det R = −1 (a reflection), not a rotation")


def so3_log(R) -> np.ndarray:
    """Rotation vector ω with exp(ω̃) = R and |ω| ≤ π, (..., 3, 3) → (..., 3);
    R must be on SO(3) (``ValueError`` otherwise)."""
    R = _as_float(R, "R", (3, 3))
    _on_so3(R, "R")
    return _g_so3_log(R)


def exp(T) -> np.ndarray:
    """Exponential map se(3) → SE(3): twist (ω, v) (..., 6) → pose (..., 4, 4)."""
    return _g_exp(_as_float(T, "T", (6,)), _D4)


def log(H) -> np.ndarray:
    """Logarithm SE(3) → se(3): pose (..., 4, 4) → twist (ω, v) (..., 6), |ω| ≤ π."""
    return _g_log(check_pose(H, "H"), _D6)


def inv(H) -> np.ndarray:
    """Inverse pose H⁻¹ = [[Rᵀ, −Rᵀ ξ], [0, 1]], (..., 4, 4)."""
    return _g_inv(check_pose(H, "H"))


def Ad(H) -> np.ndarray:
    """Adjoint Ad_H = [[R, 0], [ξ̃ R, R]] (Section II), (..., 4, 4) → (..., 6, 6)."""
    return _g_Ad(check_pose(H, "H"), _D6)


def ad(T) -> np.ndarray:
    """Lie-algebra adjoint ad_T = [[ω̃, 0], [ṽ, ω̃]]: ad_X Y = [X̃, Ỹ]∨, (..., 6, 6)."""
    return _g_ad(_as_float(T, "T", (6,)))


def rot_x(a) -> np.ndarray:
    """Rotation about x by angle a (rad), batched."""
    a = np.asarray(a, dtype=np.float64)
    return so3_exp(a[..., None] * np.array([1.0, 0.0, 0.0]))


def rot_y(a) -> np.ndarray:
    """Rotation about y by angle a (rad), batched."""
    a = np.asarray(a, dtype=np.float64)
    return so3_exp(a[..., None] * np.array([0.0, 1.0, 0.0]))


def rot_z(a) -> np.ndarray:
    """Rotation about z by angle a (rad), batched."""
    a = np.asarray(a, dtype=np.float64)
    return so3_exp(a[..., None] * np.array([0.0, 0.0, 1.0]))


def rpy_to_R(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (ZYX Euler angles, rad), batched."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def R_to_rpy(R) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) in rad of R = Rz Ry Rx, (..., 3)."""
    R = _as_float(R, "R", (3, 3))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def make_pose(R=None, xi=None) -> np.ndarray:
    """Pose [[R, ξ], [0, 1]] from a rotation (..., 3, 3) and a position (..., 3)."""
    R = np.eye(3) if R is None else _as_float(R, "R", (3, 3))
    xi = np.zeros(3) if xi is None else _as_float(xi, "xi", (3,))
    batch = np.broadcast_shapes(R.shape[:-2], xi.shape[:-1])
    H = np.zeros(batch + (4, 4))
    H[..., :3, :3] = R
    H[..., :3, 3] = xi
    H[..., 3, 3] = 1.0
    return H


def rotation_error(R) -> np.ndarray:
    """Distance of R from SO(3): ‖RᵀR − I‖_F, batched (…,)."""
    R = _as_float(R, "R", (3, 3))
    E = np.swapaxes(R, -1, -2) @ R - np.eye(3)
    return np.sqrt(np.sum(E * E, axis=(-2, -1)))


#: Default tolerance on ‖RᵀR − I‖_F accepted as a rotation at an API boundary.
ROTATION_TOL = 1e-6


def check_pose(H, name: str = "H", tol: float = ROTATION_TOL) -> np.ndarray:
    """Validate a pose at an API boundary: shape, finiteness, R on SO(3), last row.

    Raises ``ValueError`` naming ``name``, the measure (‖RᵀR − I‖_F, det R) and
    the tolerance; returns the pose as a float64 array.
    """
    H = _as_float(H, name, (4, 4))
    if not np.all(np.isfinite(H)):
        raise ValueError(f"{name} contains NaN or Inf")
    _require_rotation(H[..., :3, :3], f"{name}: rotation part", tol, "is not on SO(3)")
    last = H[..., 3, :]
    if np.any(np.abs(last - np.array([0.0, 0.0, 0.0, 1.0])) > tol):
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1]; got {last.reshape(-1, 4)[0]}")
    return H
