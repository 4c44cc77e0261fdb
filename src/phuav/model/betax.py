"""The paper's vehicle, the authors' betaX: every number of it, once, with its source.

"docs/model.md §2" means a value read from the authors' public betaX configuration
files and recorded on the project's checked sheet; the paper prints none of
these vehicle numbers (docs/model.md §6 lists them all).  The cant angle is the
paper's own (Section III-B).  The idle thrust is phuav's choice, fitted to the
paper's limits: docs/limits.md explains how.

:meth:`phuav.model.vehicle.Hexarotor.betax` builds the vehicle from
:data:`BETAX` and :data:`IDLE_THRUST`; the defaults of :class:`~phuav.model.vehicle.Rotor`
and of a scenario's ``[vehicle]`` table (:mod:`phuav.app.schema`) read them
from here.  This module imports nothing, so that the command line and the
schema can read it for free.
"""

from __future__ import annotations

__all__ = ["BETAX", "IDLE_THRUST", "EE_LENGTH"]

#: Parameters of :meth:`Hexarotor.planar` for the paper's vehicle (all but the idle thrust).
BETAX = dict(
    mass=1.73,  # kg; docs/model.md §2 (the configs also use 1.70 and 1.77)
    J=(0.05097, 0.05027, 0.09434),  # kg m², diagonal inertia at the CoM in Ψ_B; docs/model.md §2
    L=0.34,  # m, arm length; docs/model.md §2
    alpha_deg=47.0,  # deg, cant angle α*; the paper, Section III-B
    drag_ratio=0.0135,  # m, drag-to-thrust ratio γ; docs/model.md §2
    k_f=2.031e-5,  # N/(rad/s)², thrust constant; docs/model.md §2
    omega_max=920.0,  # rad/s, top rotor speed (λ_max = k_f ω_max² = 17.19 N); docs/model.md §2
    tau_m=0.0182,  # s, first-order motor time constant (on speed); docs/model.md §2
    ee_control_point=0.5,  # m, end-effector tip along body +x; docs/model.md §2
)

#: N, idle thrust λ_min of an armed motor at PWM_MIN (the lower thrust limit).
#: phuav's choice: the least-squares fit of the paper's max hover roll (25°) and
#: max push (≈ 10 N) by :func:`phuav.control.limits.fit_idle_thrust`
#: (docs/limits.md); tests/test_limits.py checks that the fit reproduces it.
IDLE_THRUST = 0.3496

#: m, length of the end-effector rod along body +x, for drawings; docs/model.md §2.
EE_LENGTH = 0.55
