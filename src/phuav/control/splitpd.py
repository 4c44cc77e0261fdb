"""A split SO(3) × R³ PD controller, the comparison of Remark 2 of [R19].

Conventions as in MODEL.md §1: body twist ``T^{B,I}_B = (ω, v)``, body wrench
``(τ, f)``, angular part first; gravity ``g = g ẑ_I`` points up (the paper's
"inverse" gravity), so hovering needs the body force ``m (R^I_B)ᵀ g ẑ``.
"""

from __future__ import annotations

import math

import numpy as np

from phuav.control.ebpbc import _matrix, _require_pd
from phuav.lie.se3 import vee

__all__ = ["SplitPD"]


def _gain(name, value, unit):
    K = _matrix(name, value, (3, 3), unit)
    _require_pd(name, K)
    return K


def _batch(name, a, core):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < len(core) or a.shape[a.ndim - len(core) :] != core:
        want = "(..., " + ", ".join(map(str, core)) + ")"
        raise ValueError(f"{name} must have shape {want}; got shape {a.shape}")
    return a


class SplitPD:
    """Split attitude / position PD controller for a fully-actuated vehicle.

    The comparison of Remark 2: the rotational and translational errors are
    treated separately, the attitude on SO(3) as in Lee, Leok and McClamroch,
    "Geometric tracking control of a quadrotor UAV on SE(3)", CDC 2010, and the
    position by a PD in the inertial frame Ψ_I with gravity compensation.  For
    a fully-actuated vehicle the force is applied directly (no thrust-axis
    projection)::

        f_I = −K_p (ξ^I_B − ξ^I_D) − K_v ξ̇^I_B + m g ẑ_I,   ξ̇^I_B = R^I_B v,
        f   = (R^I_B)ᵀ f_I,
        e_R = ½ vee(R_Dᵀ R − Rᵀ R_D),   τ = −K_R e_R − K_ω ω,

    with ``R = R^I_B``, ``R_D = R^I_D`` and regulation (Ψ_D constant).

    Why it is not frame invariant: K_p and K_v act on vectors expressed in Ψ_I.
    If the inertial frame is rotated by R_h (H^I_B, H^I_D ↦ H H^I_B, H H^I_D),
    the body force becomes ``−Rᵀ R_hᵀ K_p R_h (ξ_B − ξ_D) …``, which equals the
    original only if ``R_hᵀ K_p R_h = K_p``; for a non-diagonal (indeed any
    anisotropic) K_p the stiffness ellipsoid is attached to Ψ_I, not to the
    vehicle or to Ψ_D.  The attitude error ``R_Dᵀ R`` is invariant, and so is
    the law with isotropic K_p, K_v and g = 0.  The EB-PBC potential (33)
    depends only on H^D_CS and has no such preferred frame.  Gravity singles
    out ẑ_I in both controllers.

    Parameters (keyword only)
    ----------
    K_p : (3, 3) or (3,) N/m, position stiffness in Ψ_I, symmetric PD.
    K_v : (3, 3) or (3,) N·s/m, velocity damping in Ψ_I, symmetric PD.
    K_R : (3, 3) or (3,) N·m/rad, attitude stiffness in Ψ_B, symmetric PD.
    K_omega : (3, 3) or (3,) N·m·s/rad, angular-rate damping in Ψ_B, symmetric PD.
    mass : kg, used for gravity compensation.
    g : m/s², gravitational acceleration.
    """

    def __init__(self, *, K_p, K_v, K_R, K_omega, mass, g=9.81):
        self.K_p = _gain("K_p", K_p, "N/m")
        self.K_v = _gain("K_v", K_v, "N s/m")
        self.K_R = _gain("K_R", K_R, "N m/rad")
        self.K_omega = _gain("K_omega", K_omega, "N m s/rad")
        self.mass = float(mass)
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"mass must be a finite positive number (kg); got {mass!r}")
        self.g = float(g)
        if not math.isfinite(self.g):
            raise ValueError(f"g must be finite; got {g!r}")

    def wrench(self, H_IB, T_B, H_ID) -> np.ndarray:
        """Body control wrench (τ, f) in N·m and N, batched (..., 6).

        H_IB : (..., 4, 4) body pose; T_B : (..., 6) body twist (ω, v);
        H_ID : (..., 4, 4) desired pose.  Leading axes broadcast.
        """
        H = _batch("H_IB", H_IB, (4, 4))
        T = _batch("T_B", T_B, (6,))
        HD = _batch("H_ID", H_ID, (4, 4))
        R, xi = H[..., :3, :3], H[..., :3, 3]
        RD, xiD = HD[..., :3, :3], HD[..., :3, 3]
        w, v = T[..., :3], T[..., 3:]
        xidot = np.einsum("...ij,...j->...i", R, v)
        f_I = (
            -np.einsum("ij,...j->...i", self.K_p, xi - xiD)
            - np.einsum("ij,...j->...i", self.K_v, xidot)
            + self.mass * self.g * np.array([0.0, 0.0, 1.0])
        )
        f = np.einsum("...ji,...j->...i", R, f_I)
        Rt = np.swapaxes(R, -1, -2)
        RDt = np.swapaxes(RD, -1, -2)
        e_R = 0.5 * vee(RDt @ R - Rt @ RD)
        tau = -np.einsum("ij,...j->...i", self.K_R, e_R) - np.einsum(
            "ij,...j->...i", self.K_omega, w
        )
        tau, f = np.broadcast_arrays(tau, f)
        return np.concatenate([tau, f], axis=-1)

    def __repr__(self) -> str:
        return (
            f"SplitPD(K_p={np.round(self.K_p, 4).tolist()}, K_R={np.round(self.K_R, 4).tolist()}, "
            f"mass={self.mass}, g={self.g})"
        )
