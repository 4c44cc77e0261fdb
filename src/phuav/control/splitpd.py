"""A split SO(3) × R³ PD controller, the comparison of Remark 2 of [R19].

Conventions as in docs/model.md §1: body twist ``T^{B,I}_B = (ω, v)``, body
wrench ``(τ, f)``, angular part first; gravity ``g = g ẑ_I`` points up (the
paper's "inverse" gravity), so hovering needs the body force ``m (R^I_B)ᵀ g ẑ``.

The law is one numba core, :func:`_splitpd_wrench_into`, behind the batched
:meth:`SplitPD.wrench` and, through :meth:`SplitPD.compiled`, the simulator's
compiled loop (:mod:`phuav.control.interface`), like the EB-PBC.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from phuav._jit import core, gufunc, local
from phuav._layout import Layout
from phuav.control.interface import ControllerSpec, compile_controller
from phuav.model.checks import matrix, require_positive_definite
from phuav.model.constants import GRAVITY

__all__ = ["SplitPD"]

#: SplitPD's packed parameters ``p`` (row-major matrices).
PARAMS = Layout(
    "splitpd",
    [
        ("K_p", 9, "N/m", "position stiffness in Ψ_I"),
        ("K_v", 9, "N s/m", "velocity damping in Ψ_I"),
        ("K_R", 9, "N m/rad", "attitude stiffness in Ψ_B"),
        ("K_w", 9, "N m s/rad", "angular-rate damping in Ψ_B"),
        ("m", 1, "kg", "mass used for gravity compensation"),
        ("g", 1, "m/s^2", "gravitational acceleration"),
    ],
)
C = PARAMS.idx


@core
def _mat3_vec(p, off, x, y):
    """y = A x with A the row-major 3×3 block p[off : off + 9]."""
    for i in range(3):
        y[i] = p[off + 3 * i] * x[0] + p[off + 3 * i + 1] * x[1] + p[off + 3 * i + 2] * x[2]


@core
def _splitpd_parts(p, H, T, HD, e, xidot, e_R):
    """The errors of the split law: e = ξ − ξ_D, ξ̇ = R v (Ψ_I) and
    e_R = ½ vee(R_Dᵀ R − Rᵀ R_D)."""
    for i in range(3):
        e[i] = H[i, 3] - HD[i, 3]
        xidot[i] = H[i, 0] * T[3] + H[i, 1] * T[4] + H[i, 2] * T[5]
    A = local((3, 3))  # R_Dᵀ R
    for i in range(3):
        for j in range(3):
            A[i, j] = HD[0, i] * H[0, j] + HD[1, i] * H[1, j] + HD[2, i] * H[2, j]
    # R_Dᵀ R − Rᵀ R_D = A − Aᵀ
    e_R[0] = 0.5 * (A[2, 1] - A[1, 2])
    e_R[1] = 0.5 * (A[0, 2] - A[2, 0])
    e_R[2] = 0.5 * (A[1, 0] - A[0, 1])


@core
def _splitpd_wrench_into(p, H, T, HD, out):
    """Body wrench (τ, f) of the split law (see :class:`SplitPD`) for one vehicle."""
    e = local(3)
    xidot = local(3)
    e_R = local(3)
    _splitpd_parts(p, H, T, HD, e, xidot, e_R)
    a = local(3)
    b = local(3)
    _mat3_vec(p, C.K_p, e, a)
    _mat3_vec(p, C.K_v, xidot, b)
    f_I = local(3)
    for i in range(3):
        f_I[i] = -a[i] - b[i]
    f_I[2] += p[C.m] * p[C.g]
    for i in range(3):  # f = Rᵀ f_I
        out[3 + i] = H[0, i] * f_I[0] + H[1, i] * f_I[1] + H[2, i] * f_I[2]
    _mat3_vec(p, C.K_R, e_R, a)
    _mat3_vec(p, C.K_w, T[0:3], b)
    for i in range(3):
        out[i] = -a[i] - b[i]


@core
def _splitpd_potential(p, H, HD):
    """½ eᵀ K_p e + ½ tr(K_R (I − R_Dᵀ R)): the springs' storage, exact for an
    isotropic K_R (then ωᵀ τ_R = −d/dt of the second term)."""
    e = local(3)
    a = local(3)
    for i in range(3):
        e[i] = H[i, 3] - HD[i, 3]
    _mat3_vec(p, C.K_p, e, a)
    V = 0.5 * (e[0] * a[0] + e[1] * a[1] + e[2] * a[2])
    for i in range(3):
        for j in range(3):
            A_ji = HD[0, j] * H[0, i] + HD[1, j] * H[1, i] + HD[2, j] * H[2, i]  # (R_Dᵀ R)_ji
            V += 0.5 * p[C.K_R + 3 * i + j] * ((1.0 if i == j else 0.0) - A_ji)
    return V


@core
def _splitpd_dissipation(p, H, T):
    """ωᵀ K_ω ω + ξ̇ᵀ K_v ξ̇, the power of the two dampers."""
    xidot = local(3)
    for i in range(3):
        xidot[i] = H[i, 0] * T[3] + H[i, 1] * T[4] + H[i, 2] * T[5]
    a = local(3)
    b = local(3)
    _mat3_vec(p, C.K_w, T[0:3], a)
    _mat3_vec(p, C.K_v, xidot, b)
    s = 0.0
    for i in range(3):
        s += T[i] * a[i] + xidot[i] * b[i]
    return s


def _law(inp, p, x, W):
    _splitpd_wrench_into(p, inp.H, inp.T, inp.H_ref, W)


def _potential(inp, p, x):
    return _splitpd_potential(p, inp.H, inp.H_ref)


def _dissipation(inp, p, x):
    return _splitpd_dissipation(p, inp.H, inp.T)


@functools.cache
def splitpd_functions(with_energy: bool):
    """SplitPD's compiled controller functions; ``with_energy`` declares the
    potential and dissipation (true to the law only for an isotropic K_R)."""
    if with_energy:
        return compile_controller(_law, potential=_potential, dissipation=_dissipation)
    return compile_controller(_law)


@gufunc(["void(f8[:], f8[:,:], f8[:], f8[:,:], f8[:])"], "(p),(n,n),(m),(n,n)->(m)")
def _g_wrench(p, H, T, HD, out):
    _splitpd_wrench_into(p, H, T, HD, out)


def _gain(name, value, unit):
    K = matrix(name, value, 3, unit)
    require_positive_definite(name, K)
    return K


def _batch(name, a, core_shape):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < len(core_shape) or a.shape[a.ndim - len(core_shape) :] != core_shape:
        want = "(..., " + ", ".join(map(str, core_shape)) + ")"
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

    Energy: with an isotropic K_R = k I the law is the gradient of
    ``V = ½ eᵀ K_p e + ½ k tr(I − R_Dᵀ R) − m g z`` plus the dampers
    (``Tᵀ W = −dV/dt − ωᵀ K_ω ω − ξ̇ᵀ K_v ξ̇``), and the simulator's closed-loop
    energy balance checks it; with an anisotropic K_R ``ωᵀ K_R e_R`` is not the
    rate of any potential, and only the physical balance is kept.

    Parameters (keyword only)
    ----------
    K_p : (3, 3) or (3,) N/m, position stiffness in Ψ_I, symmetric PD.
    K_v : (3, 3) or (3,) N·s/m, velocity damping in Ψ_I, symmetric PD.
    K_R : (3, 3) or (3,) N·m/rad, attitude stiffness in Ψ_B, symmetric PD.
    K_omega : (3, 3) or (3,) N·m·s/rad, angular-rate damping in Ψ_B, symmetric PD.
    mass : kg, used for gravity compensation.
    g : m/s², gravitational acceleration.
    """

    def __init__(self, *, K_p, K_v, K_R, K_omega, mass, g=GRAVITY):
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
        p = np.zeros(PARAMS.size)
        for name, value in (("K_p", self.K_p), ("K_v", self.K_v), ("K_R", self.K_R),
                            ("K_w", self.K_omega), ("m", self.mass), ("g", self.g)):  # fmt: skip
            p[PARAMS.slice(name)] = np.ravel(value)
        p.setflags(write=False)
        self._p = p

    @property
    def params(self) -> np.ndarray:
        """Packed parameter vector read by the compiled loop (read-only)."""
        return self._p

    @property
    def has_potential(self) -> bool:
        """True when K_R is isotropic: the law then has the potential of the class docstring."""
        k = self.K_R[0, 0]
        return bool(np.allclose(self.K_R, k * np.eye(3), rtol=0.0, atol=1e-12 * max(1.0, k)))

    def wrench(self, H_IB, T_B, H_ID) -> np.ndarray:
        """Body control wrench (τ, f) in N·m and N, batched (..., 6).

        H_IB : (..., 4, 4) body pose; T_B : (..., 6) body twist (ω, v);
        H_ID : (..., 4, 4) desired pose.  Leading axes broadcast.
        """
        H = _batch("H_IB", H_IB, (4, 4))
        T = _batch("T_B", T_B, (6,))
        HD = _batch("H_ID", H_ID, (4, 4))
        return _g_wrench(self._p, H, T, HD)

    def compiled(self) -> ControllerSpec:
        """This controller for the simulator's compiled loop (:mod:`phuav.control.interface`)."""
        return ControllerSpec(
            splitpd_functions(self.has_potential),
            self._p,
            gravity_mass=self.mass,
            name="SplitPD",
        )

    def __repr__(self) -> str:
        return (
            f"SplitPD(K_p={np.round(self.K_p, 4).tolist()}, K_R={np.round(self.K_R, 4).tolist()}, "
            f"mass={self.mass}, g={self.g})"
        )
