"""A controller whose wrench is commanded from outside: ``W = p``.

Its parameters are the desired body wrench (τ, f) (Ψ_B at the centre of mass,
N m then N), held for the tick; a :class:`~phuav.sim.simulator.Session` sets
them between steps (:meth:`~phuav.sim.simulator.Session.set_params`).  The
Gymnasium environments' ``"wrench"`` actions drive the vehicle through it
(:mod:`phuav.bridges.gym`).  It declares no potential, so a run's closed-loop
energy balance is not computed (NaN); the physical one is.
"""

from __future__ import annotations

import functools

import numpy as np

from phuav.control.interface import ControllerSpec, compile_controller

__all__ = ["CommandedWrench"]


def _commanded_wrench(inp, p, x, W):
    for i in range(6):
        W[i] = p[i]


@functools.cache
def commanded_functions():
    """The compiled functions (compiled once per process)."""
    # inlined (phuav.control.interface): the Gymnasium environments' loop calls it directly
    return compile_controller(_commanded_wrench, inline="phuav.commanded")


class CommandedWrench:
    """``W = p``: the wrench (τ, f) a caller commands (default zero)."""

    def __init__(self, W=None):
        W = np.zeros(6) if W is None else np.asarray(W, dtype=np.float64)
        if W.shape != (6,) or not np.all(np.isfinite(W)):
            raise ValueError(f"W must be a finite wrench (τ, f) of 6 values; got {W!r}")
        self.W = W

    def compiled(self) -> ControllerSpec:
        return ControllerSpec(commanded_functions(), self.W, name="commanded wrench")
