"""Compilation settings shared by every compiled kernel of phuav.

phuav has exactly one implementation of each equation: a small numba
``@njit`` *core* that works on one element (one pose, one twist, one vehicle)
and writes into preallocated outputs, so that the simulator's inner loop
allocates nothing.  The batched public functions (``phuav.se3.exp``,
``EBPBC.wrench`` ...) are numba generalised ufuncs built from the same cores,
so the code the tests check is the code the simulator runs.

A core's own fixed-size temporaries (a 4x4 pose, a 6-vector) are
:func:`local` arrays on the core's stack frame, not heap arrays: a heap
allocation costs ~20 ns, as much as a 4x4 matrix product, and the kernel
does hundreds per physics step otherwise.

Numba's on-disk cache does not notice when a function a cached function calls
changes in another module, and a stale entry can crash the interpreter.  So
phuav keeps its cache in a folder named by a hash of its own source files
(``~/.cache/phuav/numba/<hash>``, or under ``$XDG_CACHE_HOME``): any edit,
``git pull`` or upgrade starts a fresh cache.  ``NUMBA_CACHE_DIR`` set by the
user wins; if the folder cannot be written, numba's default is used.

Numba's gufunc signatures cannot name a fixed output size (``(6)->(4,4)`` is
rejected), so an output dimension that is not an input dimension is carried by
a small dummy input array (``_D3``, ``_D4``, ``_D6``) whose length fixes it.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
import numpy as np
from numba import guvectorize, njit
from numba.core import cgutils
from numba.core import types as nbtypes
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array


def _source_keyed_cache_dir() -> str | None:
    """A numba cache folder unique to this exact phuav source (see module docstring)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    h = hashlib.sha256(numba.__version__.encode())
    for p in sorted(Path(__file__).parent.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    d = base / "phuav" / "numba" / h.hexdigest()[:16]
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / ".write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError:
        return None
    return str(d)


CACHE_DIR = _source_keyed_cache_dir()
if CACHE_DIR is not None:
    numba.config.CACHE_DIR = CACHE_DIR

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


def inline_core(fn):
    """A core for the physics' inner loop, inlined into its compiled callers.

    A call between compiled functions passes each array as ~7 machine words
    and counts its references; for the cores evaluated at every Runge–Kutta
    stage that costs as much as their arithmetic (~30 % of a step).  Numba's
    on-disk cache does not notice an edit of a core in another module (inlined
    or not): delete the ``*.nbi``/``*.nbc`` files after editing one.
    """
    return njit(inline="always", **JIT)(fn)


def gufunc(types, layout):
    """Build a batched generalised ufunc (float64) from a core wrapper."""
    return guvectorize(types, layout, cache=True, nopython=True)


@intrinsic(prefer_literal=True)
def local(typingctx, shape):
    """``local(n)`` or ``local((n, m))``: an uninitialised C-contiguous float64
    scratch array on the stack frame of the calling core (compiled code only).

    The shape must be compile-time integer constants.  The array lives until
    the calling function returns: use it for temporaries only, never return
    it or keep a reference to it.  It is placed once per function frame, so a
    ``local`` inside a loop is the same memory on every iteration.
    """
    dims = tuple(shape) if isinstance(shape, nbtypes.BaseTuple) else (shape,)
    if not all(isinstance(d, nbtypes.IntegerLiteral) and d.literal_value > 0 for d in dims):
        return None
    dims = tuple(d.literal_value for d in dims)
    arrty = nbtypes.Array(nbtypes.float64, len(dims), "C")

    def codegen(context, builder, sig, args):
        size = 1
        for d in dims:
            size *= d
        data = cgutils.alloca_once(builder, context.get_data_type(nbtypes.float64), size=size)
        strides = []
        s = 8
        for d in reversed(dims):
            strides.insert(0, s)
            s *= d
        ary = make_array(arrty)(context, builder)

        def intp(x):
            return context.get_constant(nbtypes.intp, x)

        populate_array(
            ary,
            data=data,
            shape=[intp(d) for d in dims],
            strides=[intp(x) for x in strides],
            itemsize=intp(8),
            meminfo=None,
        )
        return ary._getvalue()

    return arrty(shape), codegen


@intrinsic
def borrow(typingctx, a):
    """The array ``a`` without its reference count (compiled code only).

    Numba counts references to every array it passes around, with atomic
    updates of a counter shared by all the views of one buffer: a few
    nanoseconds each, and contended when several threads work on rows of the
    same array.  A borrowed view is not counted.  Use it only while the owner
    of ``a`` keeps it alive (e.g. for the duration of a call that received
    ``a``), and never return it or keep it.
    """
    if not isinstance(a, nbtypes.Array):
        return None

    def codegen(context, builder, sig, args):
        ary = make_array(a)(context, builder, value=args[0])
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()

    return a(a), codegen
