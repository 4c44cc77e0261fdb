"""The UAV as a floating rigid body on SE(3) in port-Hamiltonian form (Section IV).

State ``x̄ = (H^I_B, P^B)`` (13), with momentum ``P^B = I T^{B,I}_B`` and the
generalised inertia ``I = blockdiag(J, m I₃)``.  The Hamiltonian (14) is::

    H(x̄) = ½ Pᵀ I⁻¹ P + m (ξ^I_B)ᵀ g,      g = g ẑ_I  (the paper's "inverse" gravity)

and the dynamics (15)–(16), written out in body coordinates (docs/model.md §3)::

    Ḣ^I_B = H^I_B T̃,                 T = I⁻¹ P = (ω, v)
    Ṗ_ω = P_ω × ω + P_v × v + τ
    Ṗ_v = P_v × ω + f − m (R^I_B)ᵀ g,   W^B = W^B_c + W^B_int = (τ, f).

The power port is (W^B, T): ``dH/dt = Tᵀ (W^B_c + W^B_int)``.
"""

from __future__ import annotations

import numpy as np

from phuav._jit import core, gufunc, inline_core, local
from phuav.model.constants import GRAVITY

__all__ = ["hamiltonian", "kinetic_energy", "momentum_rhs", "twist_from_momentum"]


@core
def _twist_into(Jinv, m, P, T):
    """T = I⁻¹ P for I = blockdiag(J, m I₃) (13)."""
    for i in range(3):
        T[i] = Jinv[i, 0] * P[0] + Jinv[i, 1] * P[1] + Jinv[i, 2] * P[2]
        T[i + 3] = P[i + 3] / m


@core
def _pdot_into(m, g, R, P, T, W, Pdot):
    """Momentum dynamics (15)–(16): Ṗ = (P)× T + W − (0, m Rᵀ g ẑ).

    ``(P)× = [[P̃_ω, P̃_v], [P̃_v, 0]]``; ``W`` is the total body wrench (τ, f).
    """
    pw0, pw1, pw2 = P[0], P[1], P[2]
    pv0, pv1, pv2 = P[3], P[4], P[5]
    w0, w1, w2 = T[0], T[1], T[2]
    v0, v1, v2 = T[3], T[4], T[5]
    Pdot[0] = pw1 * w2 - pw2 * w1 + pv1 * v2 - pv2 * v1 + W[0]
    Pdot[1] = pw2 * w0 - pw0 * w2 + pv2 * v0 - pv0 * v2 + W[1]
    Pdot[2] = pw0 * w1 - pw1 * w0 + pv0 * v1 - pv1 * v0 + W[2]
    mg = m * g
    # (R^I_B)ᵀ ẑ is the third row of R
    Pdot[3] = pv1 * w2 - pv2 * w1 + W[3] - mg * R[2, 0]
    Pdot[4] = pv2 * w0 - pv0 * w2 + W[4] - mg * R[2, 1]
    Pdot[5] = pv0 * w1 - pv1 * w0 + W[5] - mg * R[2, 2]


@core
def _kinetic_into(Jinv, m, P, T):
    """½ Pᵀ I⁻¹ P (14), the kinetic co-energy; fills the twist T = I⁻¹ P too."""
    _twist_into(Jinv, m, P, T)
    ek = 0.0
    for a in range(6):
        ek += P[a] * T[a]
    return 0.5 * ek


@core
def _hamiltonian(Jinv, m, g, H, P):
    """H = ½ Pᵀ I⁻¹ P + m ξ_z g (14)."""
    T = local(6)
    return _kinetic_into(Jinv, m, P, T) + m * g * H[2, 3]


@inline_core
def _tip_into(H, r, out):
    """The position ξ + R r of a point r of Ψ_B in Ψ_I (the end-effector tip)."""
    for a in range(3):
        out[a] = H[a, 3] + H[a, 0] * r[0] + H[a, 1] * r[1] + H[a, 2] * r[2]


def _inertia_parts(inertia):
    I6 = np.asarray(inertia, dtype=np.float64)
    if I6.shape[-2:] != (6, 6):
        raise ValueError(f"inertia must have shape (..., 6, 6); got {I6.shape}")
    J = I6[..., :3, :3]
    m = I6[..., 3, 3]
    return np.linalg.inv(J), m


@gufunc(["void(f8[:,:], f8, f8[:], f8[:])"], "(n,n),(),(m)->(m)")
def _g_twist(Jinv, m, P, T):
    _twist_into(Jinv, m, P, T)


@gufunc(["void(f8, f8, f8[:,:], f8[:], f8[:], f8[:], f8[:])"], "(),(),(n,n),(m),(m),(m)->(m)")
def _g_momentum_rhs(m, g, R, P, T, W, Pdot):
    _pdot_into(m, g, R, P, T, W, Pdot)


@gufunc(["void(f8[:,:], f8, f8, f8[:,:], f8[:], f8[:])"], "(n,n),(),(),(k,k),(m)->()")
def _g_hamiltonian(Jinv, m, g, H, P, out):
    out[0] = _hamiltonian(Jinv, m, g, H, P)


def twist_from_momentum(inertia, P) -> np.ndarray:
    """Body twist T = I⁻¹ P (13), batched; ``inertia`` is (..., 6, 6)."""
    Jinv, m = _inertia_parts(inertia)
    return _g_twist(Jinv, m, np.asarray(P, dtype=np.float64))


def momentum_rhs(inertia, H_IB, P, W, g: float = GRAVITY) -> np.ndarray:
    """Ṗ of (15)–(16) for a total body wrench W = (τ, f), batched (..., 6)."""
    Jinv, m = _inertia_parts(inertia)
    H = np.asarray(H_IB, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    T = _g_twist(Jinv, m, P)
    return _g_momentum_rhs(m, g, H[..., :3, :3], P, T, np.asarray(W, dtype=np.float64))


def kinetic_energy(inertia, P) -> np.ndarray:
    """H_kin = ½ Pᵀ I⁻¹ P (14), batched (...)."""
    P = np.asarray(P, dtype=np.float64)
    return 0.5 * np.sum(P * twist_from_momentum(inertia, P), axis=-1)


def hamiltonian(inertia, H_IB, P, g: float = GRAVITY) -> np.ndarray:
    """H = ½ Pᵀ I⁻¹ P + m (ξ^I_B)ᵀ g (14), batched (...)."""
    Jinv, m = _inertia_parts(inertia)
    return _g_hamiltonian(
        Jinv, m, g, np.asarray(H_IB, dtype=np.float64), np.asarray(P, dtype=np.float64)
    )
