"""Force regulation: an explicit force loop around the EB-PBC (docs/model.md §3.10).

The paper's impedance asks for a contact force through a penetration: a
set-point ``d`` inside the wall gives ``K_t d`` once the tip is stopped there.
:class:`ForceEBPBC` asks for the force itself.  Its state holds a depth δ along
the surface's inward normal, and at every tick it moves δ by an integral
(admittance) law on the force error,

    δ_{k+1} = clip(δ_k + Δ k_F (F*(t_k) − F̂_n,k), 0, δ_max),
    F̂_n = n · R f_s,

with ``f_s`` the sensed wrench's force (the wall's F/T sensor, or the wrench
observer's estimate with ``sensing.observer.as_sensed``) and ``n`` the surface
normal, out of the wall, so that the EB-PBC pulls its set-point ``p_D − δ n``
deeper until the sensed force is the target.  A guard handles the contact
loss of issue [2/6]: once contact has been seen, when the sensed force falls
below ``lost_force`` while δ is more than ``lost_depth`` (pushed that deep, the
surface should push back), the surface is gone: δ drops to 0 (the set-point
back where the reference puts it) and the loop stays off.  Every move of δ
changes the spring's potential; the loop books it in ``E_ref`` like any move
of the set-point, so the energy balance closes.  The target F*(t) is piecewise
linear through ``(t, F)`` pairs.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from phuav._jit import core, inline_core, local
from phuav._layout import Layout
from phuav.control.ebpbc import (
    EBPBC,
    _damping_power,
    _ebpbc_potential,
    _ebpbc_wrench_into,
    _ff_dissipation,
    _ff_potential,
    _ff_wrench_into,
)
from phuav.control.ebpbc import PARAMS as EB
from phuav.control.interface import ControllerSpec, compile_controller, input_arrays

__all__ = ["ForceEBPBC", "FORCE_PARAMS", "FORCE_STATE"]

EB_SIZE = EB.size
EBI = EB.idx
#: most (t, F) breakpoints of the force target
MAX_BREAKS = 16

#: The force loop's packed parameters.
FORCE_PARAMS = Layout(
    "force_ebpbc",
    [
        ("eb", EB_SIZE, "", "the EB-PBC's parameters (phuav.control.ebpbc.PARAMS)"),
        ("n", 3, "", "the surface's unit normal, out of it, Ψ_I"),
        ("gain", 1, "m/(N s)", "k_F: depth rate per newton of force error"),
        ("depth_max", 1, "m", "δ_max: the deepest set-point offset"),
        ("lost_force", 1, "N", "below this sensed force, with δ > lost_depth: contact lost"),
        ("lost_depth", 1, "m", "the depth beyond which a missing force means a lost surface"),
        ("dt", 1, "s", "the controller period Δ"),
        ("n_breaks", 1, "", "breakpoints of the target in use"),
        ("bt", MAX_BREAKS, "s", "the target's breakpoint times"),
        ("bF", MAX_BREAKS, "N", "the target force at each"),
    ],
)
F_ = FORCE_PARAMS.idx
#: The force loop's state (logged as ctrl_depth, ctrl_force, ctrl_target, ctrl_lost,
#: ctrl_armed).
FORCE_STATE = Layout(
    "force_state",
    [
        ("depth", 1, "m", "δ: the set-point's offset into the surface"),
        ("force", 1, "N", "the sensed normal force F̂_n at the last tick"),
        ("target", 1, "N", "the target F* at the last tick"),
        ("lost", 1, "flag", "1 once the guard found the surface gone"),
        ("armed", 1, "flag", "1 once contact was seen (F̂_n above lost_force): the guard is on"),
    ],
)
X = FORCE_STATE.idx


@inline_core
def _shifted(p, x, HD, out):
    """The EB-PBC's set-point, moved δ into the surface: p_D − δ n."""
    for a in range(4):
        for b in range(4):
            out[a, b] = HD[a, b]
    for a in range(3):
        out[a, 3] -= x[X.depth] * p[F_.n + a]


@inline_core
def _eb(p):
    return p[F_.eb : F_.eb + EB_SIZE]


def _wrench(inp, p, x, W):
    H, T, HD = input_arrays(inp)
    Hs = local((4, 4))
    _shifted(p, x, HD, Hs)
    c = _eb(p)
    if c[EBI.ff] > 0.5:  # the EB-PBC's tracking law, at the shifted set-point
        _ff_wrench_into(c, inp, H, T, Hs, W)
    else:
        _ebpbc_wrench_into(c, H, T, Hs, W)


@core
def _target(p, t):
    """F*(t): piecewise linear through the breakpoints, held outside them."""
    n = int(p[F_.n_breaks])
    if t <= p[F_.bt]:
        return p[F_.bF]
    for i in range(1, n):
        t1 = p[F_.bt + i]
        if t <= t1:
            t0 = p[F_.bt + i - 1]
            F0 = p[F_.bF + i - 1]
            return F0 + (p[F_.bF + i] - F0) * (t - t0) / (t1 - t0)
    return p[F_.bF + n - 1]


def _update(inp, p, x, W, x_next):
    for j in range(x.shape[0]):
        x_next[j] = x[j]
    F_star = _target(p, inp.t)
    x_next[X.target] = F_star
    if inp.has_ws < 0.5:  # nothing sensed: the depth holds
        return
    H = inp.H
    Fn = 0.0
    for a in range(3):
        fI = H[a, 0] * inp.W_s[3] + H[a, 1] * inp.W_s[4] + H[a, 2] * inp.W_s[5]
        Fn += p[F_.n + a] * fI
    x_next[X.force] = Fn
    if x[X.lost] > 0.5:
        x_next[X.depth] = 0.0
        return
    if Fn >= p[F_.lost_force]:
        x_next[X.armed] = 1.0
    if x[X.armed] > 0.5 and Fn < p[F_.lost_force] and x[X.depth] > p[F_.lost_depth]:
        x_next[X.lost] = 1.0  # the surface is gone: back to the reference, loop off
        x_next[X.depth] = 0.0
        return
    d = x[X.depth] + p[F_.dt] * p[F_.gain] * (F_star - Fn)
    x_next[X.depth] = min(max(d, 0.0), p[F_.depth_max])


def _potential(inp, p, x):
    H, T, HD = input_arrays(inp)
    Hs = local((4, 4))
    _shifted(p, x, HD, Hs)
    c = _eb(p)
    if c[EBI.ff] > 0.5:
        return _ff_potential(c, inp, H, Hs)
    return _ebpbc_potential(c, H, Hs)


def _dissipation(inp, p, x):
    c = _eb(p)
    if c[EBI.ff] < 0.5:
        return _damping_power(c, inp.T)
    H, T, HD = input_arrays(inp)
    Hs = local((4, 4))
    _shifted(p, x, HD, Hs)
    return _ff_dissipation(c, inp, H, T, Hs)


@functools.cache
def force_functions():
    """The force loop's compiled functions (compiled or loaded once)."""
    return compile_controller(_wrench, _update, potential=_potential, dissipation=_dissipation)


def _finite_positive(name, value, unit):
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"force loop: {name} must be a finite number > 0 ({unit}); got {value!r}")
    return v


class ForceEBPBC:
    """The EB-PBC with an explicit force loop on its set-point (module docstring).

    ebpbc : the :class:`~phuav.control.ebpbc.EBPBC` (its centre of stiffness
        should be the tip that touches the surface).
    normal : the surface's normal, out of it, Ψ_I (normalised here).
    target : ``[(t, F), ...]`` the force target (N) through time (s), piecewise
        linear, held before the first and after the last; up to 16 pairs.
    period : s, the controller period (the update's Δ).
    gain : m/(N s), k_F; default 0.02: with the wall's stiffness in series with
        K_t the loop's time constant is ≈ 1/(k_F K_t) ≈ 4 s at K_t = 12 N/m.
    depth_max : m, the deepest offset (default 1 m).
    lost_force, lost_depth : the contact-loss guard (default 0.3 N beyond 0.3 m).
    """

    def __init__(self, *, ebpbc: EBPBC, normal, target, period, gain=0.02, depth_max=1.0,
                 lost_force=0.3, lost_depth=0.3):  # fmt: skip
        if not isinstance(ebpbc, EBPBC):
            raise TypeError(f"ForceEBPBC wraps an EBPBC, not {type(ebpbc).__name__}")
        self.ebpbc = ebpbc
        n = np.asarray(normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
            raise ValueError(f"force loop: normal must be a nonzero 3-vector; got {normal!r}")
        self.normal = n / np.linalg.norm(n)
        tgt = np.asarray(target, dtype=float)
        if tgt.ndim != 2 or tgt.shape[1] != 2 or not 1 <= len(tgt) <= MAX_BREAKS:
            raise ValueError(
                f"force loop: target must be 1 to {MAX_BREAKS} (t, F) pairs; got {target!r}"
            )
        if not np.all(np.isfinite(tgt)) or np.any(np.diff(tgt[:, 0]) <= 0) or np.any(tgt[:, 1] < 0):
            raise ValueError(
                "force loop: target times must increase and forces be finite and >= 0 N; "
                f"got {target!r}"
            )
        self.target = tgt
        self.period = _finite_positive("period", period, "s")
        self.gain = _finite_positive("gain", gain, "m/(N s)")
        self.depth_max = _finite_positive("depth_max", depth_max, "m")
        self.lost_force = _finite_positive("lost_force", lost_force, "N")
        self.lost_depth = _finite_positive("lost_depth", lost_depth, "m")
        p = np.zeros(FORCE_PARAMS.size)
        p[FORCE_PARAMS.slice("eb")] = ebpbc.params
        p[FORCE_PARAMS.slice("n")] = self.normal
        p[F_.gain], p[F_.depth_max] = self.gain, self.depth_max
        p[F_.lost_force], p[F_.lost_depth], p[F_.dt] = self.lost_force, self.lost_depth, period
        p[F_.n_breaks] = len(tgt)
        p[F_.bt : F_.bt + len(tgt)] = tgt[:, 0]
        p[F_.bF : F_.bF + len(tgt)] = tgt[:, 1]
        p.setflags(write=False)
        self._p = p

    @property
    def params(self) -> np.ndarray:
        return self._p

    def compiled(self) -> ControllerSpec:
        return ControllerSpec(
            force_functions(),
            self._p,
            state_names=FORCE_STATE.entry_names(),
            x0=np.zeros(FORCE_STATE.size),
            gravity_mass=self.ebpbc.mass,
            H_B_CS=self.ebpbc.H_B_CS,
            name="EB-PBC + force loop",
        )

    def __repr__(self) -> str:
        return (
            f"ForceEBPBC({self.ebpbc!r}, target {self.target.tolist()} N, k_F {self.gain}, "
            f"depth ≤ {self.depth_max} m)"
        )
