"""The energy-balancing passivity-based controller on SE(3) (Section V of [R19]).

Error coordinates: ``H^D_CS = (H^I_D)⁻¹ H^I_B H^B_CS``, ``R := R^D_CS``,
``ξ := ξ^D_CS``.  The added energy is the spatial-spring potential (33)::

    H_p(R, ξ) = ¼ ξᵀ K_t ξ + ¼ ξᵀ R K_t Rᵀ ξ − tr(G_o (R − I))

minus gravity (32); the control law (36)–(40)::

    τ̃^CS_p = −2 sk(G_o R) − sk(G_t Rᵀ ξ̃ ξ̃ R)                 (37)
    f^CS_p  = −½ (Rᵀ K_t + K_t Rᵀ) ξ                          (38), (43), (46)
    f^CS_grv = −m Rᵀ R^D_I g,  τ^CS_grv = ξ̃^CS_B f^CS_grv      (39), (47)
    W^B_di = −K_d T^{B,I}_B                                   (40)
    W^B_c = Ad_{H^CS_B}ᵀ (W^CS_p − W^CS_grv) + W^B_di          (36)

with co-stiffness ``G = ½ tr(K) I − K`` (34).  The closed-loop energy is
``H_cl = ½ Pᵀ I⁻¹ P + H_p`` and, with ideal actuation,
``dH_cl/dt = −Tᵀ K_d T + Tᵀ W^B_int`` (51), (54).

The law is one numba core, :func:`_ebpbc_wrench_into`, used by the batched
:meth:`EBPBC.wrench` and, through :meth:`EBPBC.compiled`, by the simulator's
compiled loop like any other controller (:mod:`phuav.control.interface`).
"""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np

from phuav._jit import core, gufunc, inline_core, local
from phuav._layout import Layout
from phuav.control.interface import ControllerSpec, compile_controller, input_arrays
from phuav.lie import se3
from phuav.lie.se3 import (
    _Ad_apply,
    _ad_apply,
    _AdT_apply,
    _cross_into,
    _inv_into,
    _mul4_into,
    _se3_exp_into,
)
from phuav.model.checks import matrix, require_positive_definite
from phuav.model.constants import GRAVITY

__all__ = ["EBPBC", "costiffness", "stiffness", "principal_axes", "AssumptionWarning"]

#: The EB-PBC's packed parameters ``p`` (row-major matrices).
PARAMS = Layout(
    "ebpbc",
    [
        ("m", 1, "kg", "mass m̂ used for gravity compensation (39)"),
        ("g", 1, "m/s^2", "gravitational acceleration"),
        ("K_t", 9, "N/m", "translational stiffness (33)"),
        ("G_t", 9, "N/m", "its co-stiffness (34)"),
        ("G_o", 9, "N m/rad", "orientational co-stiffness (34)"),
        ("K_d", 36, "N m s/rad, N s/m", "damping injection (40)"),
        ("H_B_CS", 16, "m", "centre of stiffness Ψ_CS in Ψ_B"),
        ("H_CS_B", 16, "m", "its inverse, (H^B_CS)⁻¹ (constant: computed once)"),
        ("ff", 1, "flag", "tracking feedforward on (docs/model.md §3.9)"),
        ("J", 9, "kg m^2", "the feedforward's model inertia J (with m̂)"),
        ("adv", 1, "s", "the feedforward's shift of the held reference along its twist"),
    ],
)
C = PARAMS.idx


class AssumptionWarning(UserWarning):
    """A gain choice breaks an assumption of the paper's analysis."""


# ------------------------------------------------------------------ cores
@inline_core
def _unpack_into(c, off, A):
    """A (n×n) = the row-major block c[off : off + n²].

    Inlined: compiled on its own, n is a run-time size and its loops stay loops;
    inlined, n is the stack matrix's constant and the copy vanishes into the
    law's arithmetic.  The law unpacks five blocks at every integrator stage:
    inlining this alone made a physics step 10-13 % faster (benchmarks/RESULTS.md,
    2026-12-22), for 3 s more of first compile."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            A[i, j] = c[off + n * i + j]


@core
def _mm3_into(A, B, C):
    """C = A B (3×3; C may not alias A or B)."""
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@core
def _mv3_into(A, x, y):
    """y = A x (3×3; y may not alias x)."""
    for i in range(3):
        y[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@core
def _mtv3_into(A, x, y):
    """y = Aᵀ x (3×3; y may not alias x)."""
    for i in range(3):
        y[i] = A[0, i] * x[0] + A[1, i] * x[1] + A[2, i] * x[2]


@inline_core
def _error_pose(c, H_IB, H_ID, H_DCS):
    """H^D_CS = (H^I_D)⁻¹ H^I_B H^B_CS (Section V-A)."""
    Hdi = local((4, 4))
    tmp = local((4, 4))
    H_BCS = local((4, 4))
    _inv_into(H_ID, Hdi)
    _mul4_into(Hdi, H_IB, tmp)
    _unpack_into(c, C.H_B_CS, H_BCS)
    _mul4_into(tmp, H_BCS, H_DCS)


@inline_core
def _spring_wrench_cs(c, R, xi, W):
    """W^CS_p = (τ_p, f_p) of (37)–(38) at R = R^D_CS, ξ = ξ^D_CS."""
    Kt = local((3, 3))
    G = local((3, 3))
    A = local((3, 3))
    _unpack_into(c, C.K_t, Kt)
    # τ_o = −2 vee sk(G_o R) (42)
    _unpack_into(c, C.G_o, G)
    _mm3_into(G, R, A)
    t0 = -(A[2, 1] - A[1, 2])
    t1 = -(A[0, 2] - A[2, 0])
    t2 = -(A[1, 0] - A[0, 1])
    # τ_t2 = −vee sk(G_t Rᵀ ξ̃ ξ̃ R) (45); Rᵀ ξ̃ ξ̃ R = (Rᵀξ)~²
    y = local(3)
    _mtv3_into(R, xi, y)
    Y2 = local((3, 3))
    yy = y[0] * y[0] + y[1] * y[1] + y[2] * y[2]
    for i in range(3):
        for j in range(3):
            Y2[i, j] = y[i] * y[j]
        Y2[i, i] -= yy
    _unpack_into(c, C.G_t, G)
    _mm3_into(G, Y2, A)
    W[0] = t0 - 0.5 * (A[2, 1] - A[1, 2])
    W[1] = t1 - 0.5 * (A[0, 2] - A[2, 0])
    W[2] = t2 - 0.5 * (A[1, 0] - A[0, 1])
    # f_p = −½ (Rᵀ K_t ξ + K_t Rᵀ ξ) (43), (46)
    k = local(3)
    a = local(3)
    b = local(3)
    _mv3_into(Kt, xi, k)
    _mtv3_into(R, k, a)
    _mv3_into(Kt, y, b)
    for i in range(3):
        W[3 + i] = -0.5 * (a[i] + b[i])


@inline_core
def _ebpbc_wrench_into(c, H_IB, T, H_ID, out):
    """Body control wrench W^B_c (τ, f) of (36)–(40) for one vehicle."""
    H_DCS = local((4, 4))
    _error_pose(c, H_IB, H_ID, H_DCS)
    R = H_DCS[:3, :3]
    xi = H_DCS[:3, 3]
    Wcs = local(6)
    _spring_wrench_cs(c, R, xi, Wcs)
    # gravity compensation (39), (47): f_grv = −m Rᵀ R^D_I g ẑ; R^D_I ẑ = row 3 of R^I_D
    mg = c[C.m] * c[C.g]
    gD = local(3)
    gD[0] = H_ID[2, 0] * mg
    gD[1] = H_ID[2, 1] * mg
    gD[2] = H_ID[2, 2] * mg
    fg = local(3)
    _mtv3_into(R, gD, fg)
    H_CSB = local((4, 4))
    _unpack_into(c, C.H_CS_B, H_CSB)
    # τ_grv = ξ^CS_B × f_grv, with f_grv = −fg
    tg = local(3)
    _cross_into(H_CSB[:3, 3], fg, tg)
    for i in range(3):
        Wcs[i] += tg[i]
    Wcs[3] += fg[0]
    Wcs[4] += fg[1]
    Wcs[5] += fg[2]
    _AdT_apply(H_CSB, Wcs, out)
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += c[C.K_d + 6 * i + j] * T[j]
        out[i] -= s


@core
def _ebpbc_potential(c, H_IB, H_ID):
    """Elastic potential H_p of (33) at the error pose."""
    H_DCS = local((4, 4))
    _error_pose(c, H_IB, H_ID, H_DCS)
    R = H_DCS[:3, :3]
    xi = H_DCS[:3, 3]
    Kt = local((3, 3))
    _unpack_into(c, C.K_t, Kt)
    Rtx = local(3)
    a = local(3)
    b = local(3)
    _mtv3_into(R, xi, Rtx)
    _mv3_into(Kt, xi, a)
    _mv3_into(Kt, Rtx, b)
    e = 0.25 * (xi[0] * a[0] + xi[1] * a[1] + xi[2] * a[2])
    e += 0.25 * (Rtx[0] * b[0] + Rtx[1] * b[1] + Rtx[2] * b[2])
    for i in range(3):
        for j in range(3):
            e -= c[C.G_o + 3 * i + j] * (R[j, i] - (1.0 if i == j else 0.0))
    return e


@inline_core
def _damping_power(c, T):
    """Tᵀ K_d T, the power dissipated by damping injection (40), (51).

    Summed as Σᵢ Tᵢ (K_d T)ᵢ: six independent row sums, then one of six.  It runs
    at every integrator stage (E_damp); as one running sum of its 36 terms it was a
    chain of 36 dependent multiply-adds, the hottest block of a physics step (a
    fifth of its samples under perf), and a free-flight step is ~4 % faster split
    (benchmarks/RESULTS.md, 2026-12-22).  For a diagonal K_d both orders give the
    same bits."""
    s = 0.0
    for i in range(6):
        r = 0.0
        for j in range(6):
            r += c[C.K_d + 6 * i + j] * T[j]
        s += T[i] * r
    return s


@core
def _feedforward_into(c, H, T, HD, TD, dTD, out):
    """W_ff = K_d T_r + I Ṫ_r − C(P) T_r of the tracking law (docs/model.md §3.9):
    T_r = Ad_X T_D, Ṫ_r = Ad_X Ṫ_D − ad_T T_r, X = H⁻¹ H_D, P = I T."""
    Hi = local((4, 4))
    X = local((4, 4))
    _inv_into(H, Hi)
    _mul4_into(Hi, HD, X)
    Tr = local(6)
    dTr = local(6)
    adT = local(6)
    _Ad_apply(X, TD, Tr)
    _Ad_apply(X, dTD, dTr)
    _ad_apply(T, Tr, adT)
    for i in range(6):
        dTr[i] -= adT[i]
    m = c[C.m]
    Pw = local(3)
    for i in range(3):
        Pw[i] = c[C.J + 3 * i] * T[0] + c[C.J + 3 * i + 1] * T[1] + c[C.J + 3 * i + 2] * T[2]
    Pv = local(3)
    for i in range(3):
        Pv[i] = m * T[3 + i]
    a = local(3)
    b = local(3)
    _cross_into(Pw, Tr[:3], a)
    _cross_into(Pv, Tr[3:], b)
    for i in range(3):  # I Ṫ_r − C(P) T_r, rotational then translational rows
        Jd = c[C.J + 3 * i] * dTr[0] + c[C.J + 3 * i + 1] * dTr[1] + c[C.J + 3 * i + 2] * dTr[2]
        out[i] = Jd - a[i] - b[i]
    _cross_into(Pv, Tr[:3], a)
    for i in range(3):
        out[3 + i] = m * dTr[3 + i] - a[i]
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += c[C.K_d + 6 * i + j] * Tr[j]
        out[i] += s


@inline_core
def _advanced(p, inp, HD):
    """With the feedforward, the held reference moved ahead along its own twist
    by ``adv`` seconds, H_D exp(a T̂_D) (docs/model.md §3.9): a = Δ/2 removes the
    zero-order hold's half-tick lag, a = Δ/2 − L also the lead that a latency L
    of the estimate causes.  Without the feedforward (or with a = 0), unchanged."""
    if p[C.adv] == 0.0:
        return
    u = local(6)
    for i in range(6):
        u[i] = p[C.adv] * inp.T_ref[i]
    E = local((4, 4))
    _se3_exp_into(u, E)
    H0 = local((4, 4))
    for a in range(4):
        for b in range(4):
            H0[a, b] = HD[a, b]
    _mul4_into(H0, E, HD)


# ---------------------------------------------- the controller interface
# Two sets of functions: the paper's law, and the law with the tracking
# feedforward.  They are compiled apart so that the paper's law carries none of
# the feedforward's code (the law runs at every integrator stage: with the
# feedforward's branches in the one law, alternating A/B runs at N = 1000 were
# 8-13 % slower than before it); ebpbc_functions(ff) picks one.
def _law(inp, p, x, W):
    """The EB-PBC wrench (36)–(40) at the input's pose, twist and set-point."""
    H, T, HD = input_arrays(inp)
    _ebpbc_wrench_into(p, H, T, HD, W)


def _potential(inp, p, x):
    """H_p (33): the spring's storage (the gravity term m̂ g z is the loop's)."""
    H, T, HD = input_arrays(inp)
    return _ebpbc_potential(p, H, HD)


def _dissipation(inp, p, x):
    """Tᵀ K_d T (51)."""
    return _damping_power(p, inp.T)


# The tracking law's three parts at a given set-point HD (advanced in place),
# for this controller and for those built on it (control.force).
@inline_core
def _ff_wrench_into(c, inp, H, T, HD, W):
    """The law with the tracking feedforward W_ff, at the advanced reference (§3.9)."""
    _advanced(c, inp, HD)
    _ebpbc_wrench_into(c, H, T, HD, W)
    ff = local(6)
    _feedforward_into(c, H, T, HD, inp.T_ref, inp.dT_ref, ff)
    for i in range(6):
        W[i] += ff[i]


@inline_core
def _ff_potential(c, inp, H, HD):
    """H_p (33) at the advanced reference."""
    _advanced(c, inp, HD)
    return _ebpbc_potential(c, H, HD)


@inline_core
def _ff_dissipation(c, inp, H, T, HD):
    """Tᵀ K_d T (51) less the feedforward's power Tᵀ W_ff (§3.9)."""
    _advanced(c, inp, HD)
    ff = local(6)
    _feedforward_into(c, H, T, HD, inp.T_ref, inp.dT_ref, ff)
    d = _damping_power(c, T)
    for i in range(6):
        d -= T[i] * ff[i]
    return d


def _law_ff(inp, p, x, W):
    H, T, HD = input_arrays(inp)
    _ff_wrench_into(p, inp, H, T, HD, W)


def _potential_ff(inp, p, x):
    H, T, HD = input_arrays(inp)
    return _ff_potential(p, inp, H, HD)


def _dissipation_ff(inp, p, x):
    H, T, HD = input_arrays(inp)
    return _ff_dissipation(p, inp, H, T, HD)


@functools.cache
def ebpbc_functions(ff: bool = False):
    """The EB-PBC's compiled controller functions, with the tracking feedforward
    or without (compiled or loaded once each)."""
    fns = (_law_ff, _potential_ff, _dissipation_ff) if ff else (_law, _potential, _dissipation)
    # the paper's law is inlined into a loop of its own (interface docstring): the
    # experiments' and the benchmarks' loop runs it as fast as the law written in
    return compile_controller(fns[0], potential=fns[1], dissipation=fns[2],
                              inline=None if ff else "phuav.ebpbc")  # fmt: skip


@gufunc(["void(f8[:], f8[:,:], f8[:], f8[:,:], f8[:])"], "(p),(n,n),(m),(n,n)->(m)")
def _g_wrench(c, H_IB, T, H_ID, out):
    _ebpbc_wrench_into(c, H_IB, T, H_ID, out)


@gufunc(["void(f8[:], f8[:,:], f8[:,:], f8[:])"], "(p),(n,n),(n,n)->()")
def _g_potential(c, H_IB, H_ID, out):
    out[0] = _ebpbc_potential(c, H_IB, H_ID)


@gufunc(["void(f8[:], f8[:], f8[:])"], "(p),(m)->()")
def _g_dissipation(c, T, out):
    out[0] = _damping_power(c, T)


# --------------------------------------------------------------- helpers
def costiffness(K) -> np.ndarray:
    """Co-stiffness G = ½ tr(K) I − K (34), batched (..., 3, 3)."""
    K = np.asarray(K, dtype=np.float64)
    return 0.5 * np.trace(K, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - K


def stiffness(G) -> np.ndarray:
    """Stiffness K = tr(G) I − G (34), the inverse of :func:`costiffness`."""
    G = np.asarray(G, dtype=np.float64)
    return np.trace(G, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - G


def principal_axes(K):
    """Principal stiffnesses Λ and axes R_x with K = R_x Λ R_xᵀ (35).

    Returns ``(Lambda, Gamma, R_x)``: principal stiffnesses, the co-stiffnesses
    γ_i = ½ tr(Λ) − λ_i of (34) along the same axes, and R_x ∈ SO(3) whose
    columns e_x1..e_x3 are the axes.
    """
    K = np.asarray(K, dtype=np.float64)
    lam, Rx = np.linalg.eigh(K)
    if np.linalg.det(Rx) < 0:
        Rx[:, 2] *= -1.0
    gam = 0.5 * lam.sum() - lam
    return lam, gam, Rx


class EBPBC:
    """Energy-balancing passivity-based controller of [R19], (33)–(40).

    Parameters (keyword only)
    ----------
    K_t : (3, 3) or (3,) N/m, translational stiffness, symmetric positive definite
        (non-diagonal allowed: its eigenvectors are the principal axes).
    K_o : (3, 3) or (3,) N·m/rad, orientational stiffness; or give ``G_o``, the
        co-stiffness (34), instead.
    K_d : (6, 6) or (6,), damping injection (40), rotational (N·m·s/rad) first.
    mass : kg, the mass used for gravity compensation (39).
    H_B_CS : (4, 4) centre of stiffness Ψ_CS in Ψ_B: identity for motion control,
        the end-effector tip for interaction control (Section VI).
    g : m/s², gravitational acceleration (g = g ẑ_I points up, docs/model.md §1).
    inertia : (3, 3) or (3,) kg·m², optional: the model inertia J that turns on
        the tracking feedforward ``W_ff = K_d T_r + I Ṫ_r − C(P) T_r``
        (docs/model.md §3.9; with ``mass`` as the model mass), computed in the
        compiled loop from the reference twist and its rate; with a reference
        that holds it is zero and the law is the paper's.  The three-argument
        :meth:`wrench` has no reference twist and gives the regulation law.
    advance : s (with ``inertia``): the feedforward moves the held reference
        ahead along its twist by this time.  Δ/2 (Δ the controller period)
        removes the zero-order hold's half-tick lag; Δ/2 − L also the lead that
        a sensing latency L causes (the estimate is L old); 0: no shift.
    """

    def __init__(
        self,
        *,
        K_t,
        K_d,
        mass,
        K_o=None,
        G_o=None,
        H_B_CS=None,
        g=GRAVITY,
        inertia=None,
        advance=0.0,
    ):
        self.K_t = matrix("K_t", K_t, 3, "N/m")
        require_positive_definite("K_t", self.K_t)
        if (K_o is None) == (G_o is None):
            raise ValueError("give exactly one of K_o (stiffness) or G_o (co-stiffness)")
        if K_o is not None:
            self.K_o = matrix("K_o", K_o, 3, "N m/rad")
        else:
            self.K_o = stiffness(matrix("G_o", G_o, 3, "N m/rad"))
        require_positive_definite("K_o", self.K_o)
        self.K_d = matrix("K_d", K_d, 6, "rotational N m s/rad, then N s/m")
        require_positive_definite("K_d", self.K_d)
        self.mass = float(mass)
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"mass must be a finite positive number (kg); got {mass!r}")
        self.g = float(g)
        if not math.isfinite(self.g):
            raise ValueError(f"g must be finite; got {g!r}")
        self.H_B_CS = np.eye(4) if H_B_CS is None else se3.check_pose(H_B_CS, "H_B_CS").copy()
        self.G_t = costiffness(self.K_t)
        self.G_o = costiffness(self.K_o)
        self.inertia = None if inertia is None else matrix("inertia", inertia, 3, "kg m^2")
        if self.inertia is not None:
            require_positive_definite("inertia", self.inertia)
        self._check_assumption_1()
        c = np.zeros(PARAMS.size)
        self.advance = float(advance)
        if not math.isfinite(self.advance):
            raise ValueError(f"advance must be a finite number of seconds; got {advance!r}")
        if self.inertia is not None:
            c[C.ff] = 1.0
            c[PARAMS.slice("J")] = self.inertia.ravel()
            c[C.adv] = self.advance
        for name, value in (("m", self.mass), ("g", self.g), ("K_t", self.K_t),
                            ("G_t", self.G_t), ("G_o", self.G_o), ("K_d", self.K_d),
                            ("H_B_CS", self.H_B_CS), ("H_CS_B", se3.inv(self.H_B_CS))):  # fmt: skip
            c[PARAMS.slice(name)] = np.ravel(value)
        c.setflags(write=False)
        self._c = c

    def _check_assumption_1(self):
        _, gam, _ = principal_axes(self.K_o)
        gap = np.min(np.abs(np.subtract.outer(gam, gam))[np.triu_indices(3, 1)])
        if gap < 1e-9 * max(1.0, np.max(np.abs(gam))):
            warnings.warn(
                f"Assumption 1 fails: the principal orientational co-stiffnesses "
                f"{np.round(np.sort(gam), 6).tolist()} (G_o = ½ tr(K_o) I − K_o) are not "
                f"distinct, so the equilibria (50) are not isolated (a continuum of "
                f"rotations by π); make the principal stiffnesses of K_o distinct",
                AssumptionWarning,
                stacklevel=3,
            )

    # -------------------------------------------------------- the law
    @property
    def params(self) -> np.ndarray:
        """Packed parameter vector read by the compiled kernel (read-only)."""
        return self._c

    def wrench(self, H_IB, T_B, H_ID) -> np.ndarray:
        """Body control wrench W^B_c = (τ, f) of (36)–(40), batched (..., 6): the
        regulation law (without the tracking feedforward, which needs the
        reference's twist: the compiled loop adds it).

        H_IB : (..., 4, 4) body pose; T_B : (..., 6) body twist (ω, v);
        H_ID : (..., 4, 4) pose of the desired frame Ψ_D in Ψ_I.
        """
        return _g_wrench(self._c, _pose(H_IB, "H_IB"), _twist(T_B), _pose(H_ID, "H_ID"))

    def potential(self, H_IB, H_ID) -> np.ndarray:
        """Elastic potential H_p of (33) at the error pose, batched (...)."""
        return _g_potential(self._c, _pose(H_IB, "H_IB"), _pose(H_ID, "H_ID"))

    def energy(self, inertia, H_IB, P, H_ID) -> np.ndarray:
        """Closed-loop energy H_cl = ½ Pᵀ I⁻¹ P + H_p (48), batched (...)."""
        from phuav.model.dynamics import kinetic_energy

        return kinetic_energy(inertia, P) + self.potential(H_IB, H_ID)

    def dissipation(self, T_B) -> np.ndarray:
        """Damping power Tᵀ K_d T (51), batched (...).  With the feedforward the
        loop's declared dissipation is this less Tᵀ W_ff (docs/model.md §3.9),
        which needs the reference's twist: it is computed in the compiled loop."""
        return _g_dissipation(self._c, _twist(T_B))

    def compiled(self) -> ControllerSpec:
        """This controller for the simulator's compiled loop (:mod:`phuav.control.interface`)."""
        return ControllerSpec(
            ebpbc_functions(self.inertia is not None),
            self._c,
            gravity_mass=self.mass,
            H_B_CS=self.H_B_CS,
            name="EB-PBC" if self.inertia is None else "EB-PBC with feedforward",
        )

    def with_center_of_stiffness(self, H_B_CS) -> EBPBC:
        """The same gains with another centre of stiffness."""
        return EBPBC(
            K_t=self.K_t,
            K_o=self.K_o,
            K_d=self.K_d,
            mass=self.mass,
            H_B_CS=H_B_CS,
            g=self.g,
            inertia=self.inertia,
            advance=self.advance,
        )

    def __repr__(self) -> str:
        return (
            f"EBPBC(K_t={np.round(self.K_t, 4).tolist()}, K_o={np.round(self.K_o, 4).tolist()}, "
            f"K_d=diag{np.round(np.diag(self.K_d), 4).tolist()}, mass={self.mass}, "
            f"CS at {np.round(self.H_B_CS[:3, 3], 4).tolist()}"
            + ("" if self.inertia is None else ", with the tracking feedforward")
            + ")"
        )


def _f(x):
    return np.asarray(x, dtype=np.float64)


def _pose(x, name):
    a = _f(x)
    if a.ndim < 2 or a.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must be a pose of shape (..., 4, 4); got shape {a.shape}")
    return a


def _twist(x, name="T_B"):
    a = _f(x)
    if a.ndim < 1 or a.shape[-1] != 6:
        raise ValueError(f"{name} must be a twist (ω, v) of shape (..., 6); got shape {a.shape}")
    return a
