"""Compilation settings shared by every compiled kernel of phuav.

phuav has exactly one implementation of each equation: a small numba
``@njit`` *core* that works on one element (one pose, one twist, one vehicle)
and writes into preallocated outputs, so that the simulator's inner loop
allocates nothing.  The batched public functions (``phuav.se3.exp``,
``EBPBC.wrench`` ...) are numba generalised ufuncs built from the same cores,
so the code the tests check is the code the simulator runs.

Numba's gufunc signatures cannot name a fixed output size (``(6)->(4,4)`` is
rejected), so an output dimension that is not an input dimension is carried by
a small dummy input array (``_D3``, ``_D4``, ``_D6``) whose length fixes it.
"""

from __future__ import annotations

import numpy as np
from numba import guvectorize, njit

#: Options of every core: cached on disk (first import compiles, later ones
#: load), no fast-math (the energy balances are checked to 1e-10).
JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")

_D1 = np.empty(1)
_D3 = np.empty(3)
_D4 = np.empty(4)
_D6 = np.empty(6)


def core(fn):
    """Compile an element-wise core with the project's settings."""
    return njit(**JIT)(fn)


def gufunc(types, layout):
    """Build a batched generalised ufunc (float64) from a core wrapper."""
    return guvectorize(types, layout, cache=True, nopython=True)
