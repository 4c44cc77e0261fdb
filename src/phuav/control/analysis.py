"""Closed-loop analysis of the EB-PBC controller (Section VI of [R19]).

Frames and symbols are those of docs/model.md §1 and :mod:`phuav.control.ebpbc`: the
error pose is ``H^D_CS = (H^I_D)⁻¹ H^I_B H^B_CS`` with ``R := R^D_CS``,
``ξ := ξ^D_CS``; twists are (ω, v) and wrenches (τ, f), angular part first.

Free flight (Section VI-A).  The closed loop has the equilibria (50)::

    ξ* = 0,  P* = 0,  R*_i = exp(π ẽ_oi) (i = 1, 2, 3),  R*_4 = I,

``e_oi`` the principal axes of K_o (35).  Near R*_i the spring wrench of
(37)–(38) is linear in a small displacement (52)::

    W^CS_p = −K*_i δX,   K*_i = blockdiag(tr(G_o R*_i) I − (G_o R*_i)ᵀ,
                                          ½ ((R*_i)ᵀ K_t R*_i + K_t)),

where ``δX = (δθ, δξ)`` is the displacement of Ψ_CS expressed in Ψ_CS, i.e.
``H^D_CS = H*_i exp(δX̃)``.  The paper writes ``R^D_CS = R* − R* δθ̃^CS_D``,
``ξ^D_CS = −R* δξ^CS_D``, i.e. its ``δT^CS_D = −δX`` (the displacement of Ψ_D
seen from Ψ_CS), hence its ``W_p = K*_i δT^CS_D = −K*_i δT^{B,I}_B``; with
Ψ_CS = Ψ_B (free flight) ``δX = δT^{B,I}_B``.  At ``R*_4 = I`` the stiffness
is ``K_s = blockdiag(K_o, K_t)`` (53), positive definite; at the other three
the orientation block has the eigenvalue ``−λ_i < 0`` (λ_i the principal
stiffness about e_oi), so they are unstable.

Interaction (Section VI-B).  With Ψ_CS = Ψ_E the linearised tip dynamics are
the impedance (55)::

    I_E δT̈ + K^E_d δṪ + K_s δT = W^E_int,
    I_E = Ad_{H^B_E}ᵀ I Ad_{H^B_E},   K^E_d = Ad_{H^B_E}ᵀ K_d Ad_{H^B_E}.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from phuav.control.ebpbc import EBPBC, AssumptionWarning, principal_axes
from phuav.lie import se3
from phuav.model.checks import matrix, require_positive_definite

__all__ = [
    "Equilibrium",
    "equilibria",
    "linearised_stiffness",
    "numerical_stiffness",
    "tip_impedance",
    "impedance_modes",
    "frequency_response",
]


@dataclass(frozen=True, eq=False)
class Equilibrium:
    """One free-flight equilibrium x*_i = (H*_i, 0) of (50) and its linearisation (52).

    R : (3, 3) equilibrium orientation R*_i = R^D_CS.
    H_D_CS : (4, 4) equilibrium error pose [[R*_i, 0], [0, 1]] (ξ* = 0).
    K_star : (6, 6) linearised stiffness K*_i of (52), rotational block first.
    eigenvalues : (6,) eigenvalues of K_star, ascending (N·m/rad, then N/m).
    stable : K_star is positive definite (only R* = I, (53)).
    label : the paper's name, e.g. ``"R*_4 = I"``.
    isolated : the equilibrium is an isolated point (Assumption 1); False for a
        rotation by π about an axis whose principal co-stiffness is repeated.
    axis : (3,) principal axis e_oi of K_o, or None for R*_4 = I.
    """

    R: np.ndarray
    H_D_CS: np.ndarray
    K_star: np.ndarray
    eigenvalues: np.ndarray
    stable: bool
    label: str
    isolated: bool = True
    axis: np.ndarray | None = None


def _check_ctrl(ctrl) -> EBPBC:
    if not isinstance(ctrl, EBPBC):
        raise TypeError(f"ctrl must be a phuav.control.ebpbc.EBPBC; got {type(ctrl).__name__}")
    return ctrl


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def linearised_stiffness(ctrl, R_star) -> np.ndarray:
    """Linearised stiffness K*(R*) of (52) at ξ* = 0, batched (..., 3, 3) → (..., 6, 6).

    ``K* = blockdiag(tr(G_o R*) I − (G_o R*)ᵀ, ½ ((R*)ᵀ K_t R* + K_t))``.  It is
    the Jacobian of the spring wrench only where ``sk(G_o R*) = 0``, i.e. at the
    equilibria (50); elsewhere it is just the formula.
    """
    ctrl = _check_ctrl(ctrl)
    R = np.asarray(R_star, dtype=np.float64)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"R_star must have shape (..., 3, 3); got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError("R_star contains NaN or Inf")
    err = se3.rotation_error(R)
    if np.any(err > se3.ROTATION_TOL) or np.any(np.linalg.det(R) < 0):
        raise ValueError(
            f"R_star must be a rotation matrix (‖RᵀR − I‖_F = {np.max(err):.3g}, "
            f"tolerance {se3.ROTATION_TOL:g}, det R > 0)"
        )
    A = ctrl.G_o @ R
    Rt = np.swapaxes(R, -1, -2)
    K = np.zeros(R.shape[:-2] + (6, 6))
    K[..., :3, :3] = np.trace(A, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - np.swapaxes(
        A, -1, -2
    )
    K[..., 3:, 3:] = 0.5 * (Rt @ ctrl.K_t @ R + ctrl.K_t)
    return K


def _repeated(gam, i, tol) -> bool:
    """Is the co-stiffness γ_i equal to another one (its eigenspace is not a line)?"""
    return any(abs(gam[i] - gam[j]) < tol for j in range(3) if j != i)


def equilibria(ctrl) -> list[Equilibrium]:
    """The four free-flight equilibria of (50) with their stiffness K*_i (52).

    Returned in the order ``R*_4 = I`` (the stable one, K* = K_s of (53)), then
    ``R*_i = exp(π ẽ_oi)`` for i = 1, 2, 3, the principal axes e_oi of K_o from
    :func:`phuav.control.ebpbc.principal_axes` (ascending principal stiffness).

    If Assumption 1 fails (repeated principal co-stiffnesses, e.g. the paper's
    K_o = diag(0.8, 0.8, 0.5)) the four points are still returned, but a
    rotation by π about an axis of a repeated co-stiffness lies on a continuum
    of equilibria (its K* is singular) and is marked ``isolated=False``; the
    axes inside a repeated eigenspace are then an arbitrary orthonormal choice.
    R* = I is always isolated (K_s is positive definite).
    """
    ctrl = _check_ctrl(ctrl)
    _, gam, Rx = principal_axes(ctrl.K_o)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(gam))))  # as the controller's own check
    rots = [np.eye(3)] + [se3.so3_exp(np.pi * Rx[:, i]) for i in range(3)]
    labels = ["R*_4 = I"] + [f"R*_{i + 1} = exp(π ẽ_o{i + 1})" for i in range(3)]
    axes = [None] + [Rx[:, i] for i in range(3)]
    isolated = [True] + [not _repeated(gam, i, tol) for i in range(3)]
    out = []
    for R, label, axis, iso in zip(rots, labels, axes, isolated):
        K = linearised_stiffness(ctrl, R)
        ev = np.linalg.eigvalsh(0.5 * (K + K.T))
        out.append(
            Equilibrium(
                R=_frozen(R),
                H_D_CS=_frozen(se3.make_pose(R=R)),
                K_star=_frozen(K),
                eigenvalues=_frozen(ev),
                stable=bool(ev[0] > 0.0),
                label=label,
                isolated=bool(iso),
                axis=None if axis is None else _frozen(axis),
            )
        )
    return out


def _without_gravity(ctrl: EBPBC) -> EBPBC:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)  # the caller has been told already
        return EBPBC(
            K_t=ctrl.K_t, K_o=ctrl.K_o, K_d=ctrl.K_d, mass=ctrl.mass, H_B_CS=ctrl.H_B_CS, g=0.0
        )


def numerical_stiffness(ctrl, H_D_CS_star, eps: float = 1e-6, *, frame: str = "CS"):
    """Stiffness −∂W/∂δX of the controller's spring by central differences, (..., 6, 6).

    The check of (52) against the implemented law (36)–(38): the wrench is
    computed by ``ctrl.wrench`` with g = 0, zero twist, ``H^I_D = I`` and
    ``H^I_B = H^D_CS H^CS_B``, for displaced error poses.

    frame="CS": displacement ``H^D_CS = H*  exp(δX̃)`` of Ψ_CS expressed in Ψ_CS
        and wrench ``W^CS_p = Ad_{H^B_CS}ᵀ W^B_c`` (inverse of (36)); at an
        equilibrium of (50) this is K*_i of (52).
    frame="B": body displacement ``H^I_B exp(δT̃)`` and body wrench W^B_c; at an
        equilibrium this is ``Ad_{H^CS_B}ᵀ K*_i Ad_{H^CS_B}`` (by (5)).

    Column j is ``−(W(+eps e_j) − W(−eps e_j)) / (2 eps)``: truncation error
    O(eps²), rounding error O(ε_mach |W| / eps).
    """
    ctrl = _check_ctrl(ctrl)
    H0 = se3.check_pose(H_D_CS_star, "H_D_CS_star")
    eps = float(eps)
    if not (np.isfinite(eps) and 0.0 < eps < 1.0):
        raise ValueError(f"eps must be a finite step in (0, 1) (rad, m); got {eps!r}")
    if frame not in ("CS", "B"):
        raise ValueError(f'frame must be "CS" or "B"; got {frame!r}')
    c0 = _without_gravity(ctrl)
    H_CS_B = se3.inv(ctrl.H_B_CS)
    steps = np.concatenate([eps * np.eye(6), -eps * np.eye(6)])  # (12, 6)
    E = se3.exp(steps)  # (12, 4, 4)
    H0 = H0[..., None, :, :]
    if frame == "CS":
        H_IB = H0 @ E @ H_CS_B
    else:
        H_IB = H0 @ H_CS_B @ E
    W = c0.wrench(H_IB, np.zeros(6), np.eye(4))  # (..., 12, 6)
    if frame == "CS":
        W = np.einsum("ji,...kj->...ki", se3.Ad(ctrl.H_B_CS), W)
    D = -(W[..., :6, :] - W[..., 6:, :]) / (2.0 * eps)  # row j = −∂W/∂X_j
    return np.swapaxes(D, -1, -2)


def tip_impedance(ctrl, inertia, H_B_E=None):
    """Apparent impedance (I_E, K^E_d, K_s) of the end-effector, (55) and (53).

    ``I_E = Ad_{H^B_E}ᵀ I Ad_{H^B_E}``, ``K^E_d = Ad_{H^B_E}ᵀ K_d Ad_{H^B_E}``,
    ``K_s = blockdiag(K_o, K_t)``, each (6, 6), rotational block first.

    inertia : (6, 6) generalised inertia I = blockdiag(J, m I₃) of (13) in Ψ_B
        (e.g. ``Hexarotor.betax().inertia``).
    H_B_E : (4, 4) tip pose Ψ_E in Ψ_B; default ``ctrl.H_B_CS``.  (55) holds
        with Ψ_CS = Ψ_E, so it must equal the controller's centre of stiffness.
    """
    ctrl = _check_ctrl(ctrl)
    I6 = matrix("inertia", inertia, 6, "kg m^2 and kg")
    require_positive_definite("inertia", I6)
    H = ctrl.H_B_CS if H_B_E is None else se3.check_pose(H_B_E, "H_B_E")
    if np.max(np.abs(H - ctrl.H_B_CS)) > 1e-9:
        raise ValueError(
            "H_B_E differs from the controller's centre of stiffness ctrl.H_B_CS; the "
            "impedance (55) holds with Ψ_CS = Ψ_E: use ctrl.with_center_of_stiffness(H_B_E)"
        )
    A = se3.Ad(H)
    I_E = A.T @ I6 @ A
    K_d_E = A.T @ ctrl.K_d @ A
    K_s = np.zeros((6, 6))
    K_s[:3, :3] = ctrl.K_o
    K_s[3:, 3:] = ctrl.K_t
    return 0.5 * (I_E + I_E.T), 0.5 * (K_d_E + K_d_E.T), K_s


def _square(name, a):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ValueError(f"{name} must have shape (..., n, n); got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or Inf")
    return a


def _impedance_args(I_E, K_d_E, K_s):
    M = _square("I_E", I_E)
    D = _square("K_d_E", K_d_E)
    K = _square("K_s", K_s)
    n = M.shape[-1]
    if D.shape[-1] != n or K.shape[-1] != n:
        raise ValueError(
            f"I_E, K_d_E and K_s must have the same size; got {M.shape}, {D.shape}, {K.shape}"
        )
    return M, D, K


def impedance_modes(I_E, K_d_E, K_s) -> np.ndarray:
    """Eigenvalues s of I_E ẍ + K^E_d ẋ + K_s x = 0 (the impedance (55)), (..., 2n).

    Computed from the companion matrix ``[[0, I], [−I_E⁻¹ K_s, −I_E⁻¹ K^E_d]]``
    and sorted by real part, then imaginary part (numpy's complex order).  All
    real parts are negative for SPD I_E, K^E_d, K_s.
    """
    M, D, K = _impedance_args(I_E, K_d_E, K_s)
    n = M.shape[-1]
    batch = np.broadcast_shapes(M.shape[:-2], D.shape[:-2], K.shape[:-2])
    try:
        MK = np.linalg.solve(np.broadcast_to(M, batch + (n, n)), K)
        MD = np.linalg.solve(np.broadcast_to(M, batch + (n, n)), D)
    except np.linalg.LinAlgError as e:
        raise ValueError("I_E is singular; the inertia must be positive definite") from e
    A = np.zeros(batch + (2 * n, 2 * n))
    A[..., :n, n:] = np.eye(n)
    A[..., n:, :n] = -MK
    A[..., n:, n:] = -MD
    return np.sort(np.linalg.eigvals(A).astype(complex), axis=-1)


def frequency_response(I_E, K_d_E, K_s, omegas) -> np.ndarray:
    """Compliance (I_E s² + K^E_d s + K_s)⁻¹ at s = jω of the impedance (55).

    omegas : rad/s, any shape Ω; the result is complex with shape
    broadcast(Ω, batch of the matrices) + (n, n): the tip displacement δT (rad,
    m) per unit interaction wrench W^E_int (N·m, N) at each frequency.  At ω = 0
    it is K_s⁻¹.
    """
    M, D, K = _impedance_args(I_E, K_d_E, K_s)
    w = np.asarray(omegas)
    if np.iscomplexobj(w) or not np.all(np.isfinite(w)):
        raise ValueError("omegas must be finite real frequencies (rad/s)")
    s = 1j * w.astype(np.float64)[..., None, None]
    Z = M * s**2 + D * s + K
    try:
        return np.linalg.inv(Z)
    except np.linalg.LinAlgError as e:
        raise ValueError(
            "I_E s² + K_d_E s + K_s is singular at one of the frequencies (an undamped "
            "resonance, or a singular K_s at ω = 0)"
        ) from e
