"""phuav: port-Hamiltonian passivity-based control on SE(3) of fully-actuated UAVs.

Implements Rashad, Califano, Stramigioli, "Port-Hamiltonian Passivity-Based
Control on SE(3) of a Fully Actuated UAV for Aerial Physical Interaction
Near-Hovering", IEEE RA-L 4(4):4378–4385, 2019 [R19].  Equation numbers (n)
in docstrings are the paper's.
"""

from __future__ import annotations

__version__ = "0.1.0"

from . import se3  # noqa: E402

__all__ = ["se3", "__version__"]
