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
user gives the folder, and phuav keys a subfolder ``phuav-<hash>`` in it the same
way (without it, an edit to a kernel would load stale code that calls it); if
the folder cannot be written, numba's default is used.

The batched gufuncs are built on first call, not at import: loading one from
the cache costs ~10 ms, and a run of the simulator calls only a few of them.

The first time numba compiles or loads anything it imports
``scipy.linalg.cython_blas`` and ``cython_lapack`` (the BLAS/LAPACK behind
``np.dot`` and ``np.linalg`` in compiled code), and with them all of
``scipy.linalg`` -- 0.1-0.2 s, mostly ``numpy.ma``, ``numpy.f2py`` and
``numpy.testing`` pulled in by SciPy's array-API layer.  Unless scipy.linalg is
already imported, :func:`_preload_cython_blas` loads just those two extension
modules; a later ``import scipy.linalg`` is the ordinary one, and finds them.

Numba's gufunc signatures cannot name a fixed output size (``(6)->(4,4)`` is
rejected), so an output dimension that is not an input dimension is carried by
a small dummy input array (``_D3``, ``_D4``, ``_D6``) whose length fixes it.
"""

from __future__ import annotations

import ast
import contextlib
import copy
import functools
import gc
import hashlib
import importlib.machinery
import importlib.util
import inspect
import os
import sys
import textwrap
import threading
import warnings
from pathlib import Path

import numba
import numpy as np
from numba import guvectorize, njit
from numba.core import cgutils
from numba.core import types as nbtypes
from numba.core.consts import ConstantInference
from numba.core.ir_utils import build_definitions
from numba.extending import intrinsic


def _source_keyed_cache_dir() -> str | None:
    """A numba cache folder unique to this exact phuav source (see module docstring)."""
    h = hashlib.sha256(numba.__version__.encode())
    root = Path(__file__).parent
    for p in sorted(root.rglob("*.py")):  # every subpackage: a kernel may call into any
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:  # the user's folder, and in it one keyed by the source as ours is
        d = Path(user) / f"phuav-{h.hexdigest()[:16]}"
    else:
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


_CYTHON_MODULES = ("cython_blas", "cython_lapack")


class _BindCythonModules:
    """Meta-path hook: when ``scipy.linalg`` itself is imported (after
    :func:`_preload_cython_blas`), set the preloaded modules as its attributes,
    as an ordinary import of them would have."""

    @staticmethod
    def find_spec(name, path=None, target=None):
        if name != "scipy.linalg":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_bind(module):
            exec_module(module)
            if _BindCythonModules in sys.meta_path:
                sys.meta_path.remove(_BindCythonModules)
            for sub in _CYTHON_MODULES:
                m = sys.modules.get(f"scipy.linalg.{sub}")
                if m is not None and not hasattr(module, sub):
                    setattr(module, sub, m)

        spec.loader.exec_module = exec_and_bind  # this spec's own loader instance
        return spec


def _preload_cython_blas() -> None:
    """Import scipy.linalg's cython_blas/cython_lapack without scipy.linalg (see
    the module docstring); on any problem, leave it to the ordinary import."""
    if "scipy.linalg" in sys.modules or any(
        f"scipy.linalg.{sub}" in sys.modules for sub in _CYTHON_MODULES
    ):
        return
    try:
        parent = importlib.util.find_spec("scipy.linalg")  # imports scipy, not scipy.linalg
        where = parent.submodule_search_locations if parent is not None else None
        if not where:
            return
        specs = []
        for sub in _CYTHON_MODULES:
            spec = importlib.machinery.PathFinder.find_spec(f"scipy.linalg.{sub}", where)
            if spec is None or not isinstance(spec.loader, importlib.machinery.ExtensionFileLoader):
                return
            specs.append(spec)
        loaded = []
        try:
            for spec in specs:  # cython_lapack imports cython_blas: blas first
                module = importlib.util.module_from_spec(spec)
                sys.modules[spec.name] = module
                loaded.append(spec.name)
                spec.loader.exec_module(module)
        except Exception:
            for name in loaded:
                sys.modules.pop(name, None)
            return
        if "scipy.linalg" not in sys.modules:
            sys.meta_path.insert(0, _BindCythonModules)
    except Exception:  # pragma: no cover - fall back to numba's own import
        return


_preload_cython_blas()

CACHE_DIR = _source_keyed_cache_dir()
if CACHE_DIR is not None:
    numba.config.CACHE_DIR = CACHE_DIR


# -- numba's IR inliner, made linear for phuav's own cores -----------------------------
#
# An ``inline="always"`` core is inlined by numba's InlineWorker: at every call
# site it runs the untyped pipeline on the callee afresh (and so, recursively, on
# every core the callee inlines), then deep-copies the callee's IR twice, block by
# block, each block with its own copy of the function's whole scope: a cost in
# (blocks x variables) per copy.  numba's overload templates run the same
# pipeline on an ``inline=`` overload's implementation at every resolution (the
# controller calls of phuav.control.interface).  With the controller's law
# inlined at each integrator stage that was a fifth of the loop's first compile.
# For phuav's own functions (module ``phuav.*``, no closure, no ``locals=``) the
# three methods below do the same work once: the untyped IR of a function is
# computed once per compile context (contexts, flags, SSA or not, and the objects
# its globals name, which numba reads as compile-time constants; not those of the
# cores it inlines: phuav rebinds no module global that compiled code reads) and
# kept unchanged; the inliner, which copies it before it changes anything, gets
# it as it is, and any other caller gets a copy; and a copy is one deep copy of all the
# blocks (one scope, as in the original IR).  The compiled code is the same: the
# three built-in scenarios' logs are bit for bit those of the stock inliner, and
# tests/test_inliner.py compares the two.  Everything else numba compiles keeps
# numba's own path, and so does everything if numba's code is not the text this
# was written for (then the first compile is slower, nothing else), or if
# PHUAV_STOCK_NUMBA is set.

_STOCK_COPY = """\
def copy_ir(the_ir):
    kernel_copy = the_ir.copy()
    kernel_copy.blocks = {}
    for block_label, block in the_ir.blocks.items():
        new_block = copy.deepcopy(the_ir.blocks[block_label])
        kernel_copy.blocks[block_label] = new_block
    return kernel_copy
"""

_LINEAR_COPY = """\
def copy_ir(the_ir):
    kernel_copy = the_ir.copy()
    if _phuav_owns(the_ir.func_id.func):
        kernel_copy.blocks = copy.deepcopy(the_ir.blocks)
        return kernel_copy
    kernel_copy.blocks = {}
    for block_label, block in the_ir.blocks.items():
        new_block = copy.deepcopy(the_ir.blocks[block_label])
        kernel_copy.blocks[block_label] = new_block
    return kernel_copy
"""

#: sha256 (first 16 hex digits) of the source of numba's three methods as these were
#: written and checked for (numba 0.68.1): any other text keeps numba's own path.
_STOCK_SOURCES = {
    "inline_ir": "26fd2b7600c9d929",
    "inline_function": "1b53f183258e659d",
    "run_untyped_passes": "b6ca82e78918c615",
}

#: (function, its globals, enable_ssa, typing and target contexts, flags) ->
#: (its untyped IR, never changed; the flags' enable_ssa after the stock method)
_UNTYPED_IR: dict = {}
#: How often a memoised untyped IR was reused (the test of this path reads it).
UNTYPED_REUSED = {"n": 0}


def _phuav_owns(fn) -> bool:
    return (getattr(fn, "__module__", None) or "").partition(".")[0] == "phuav"


def _flag_values(flags) -> tuple:
    v = {k: repr(x) for k, x in flags.values().items()}
    v.pop("enable_ssa", None)  # run_untyped_passes sets it: its argument is in the key
    return tuple(sorted(v.items()))


def _is_checked_text(fn, digest: str) -> bool:
    """Is numba's ``fn`` the text phuav's change to it was written for (sha256[:16])?"""
    return hashlib.sha256(inspect.getsource(fn).encode()).hexdigest()[:16] == digest


def _rewritten(method, stock_lines: str, new_lines: str, namespace: dict):
    """numba's ``method`` compiled with ``stock_lines`` (which must occur once, at
    any indentation) replaced by ``new_lines``, in ``namespace``; a traceback
    names numba's file and, up to the replaced lines, its line numbers."""
    lines, first = inspect.getsourcelines(method)
    src = textwrap.dedent("".join(lines))
    at = next(ln for ln in src.splitlines() if ln.strip() == stock_lines.splitlines()[0])
    at = at[: len(at) - len(at.lstrip())]  # the stock lines' indentation
    stock = textwrap.indent(stock_lines, at)
    if src.count(stock) != 1:
        raise ValueError(f"{method.__qualname__}: not the text this was written for")
    tree = ast.parse(src.replace(stock, textwrap.indent(new_lines, at)))
    ast.increment_lineno(tree, first - 1)
    ns = dict(namespace, _phuav_owns=_phuav_owns)
    exec(compile(tree, inspect.getsourcefile(method), "exec", dont_inherit=True), ns)
    out = ns[method.__name__]
    out.__doc__, out.__qualname__ = method.__doc__, method.__qualname__
    out.stock = method
    return out


def _linear_inliner() -> bool:
    """Install the three methods (see above); True if they are in use."""
    if os.environ.get("PHUAV_STOCK_NUMBA"):
        return False
    try:
        from numba.core import inline_closurecall as ic

        worker = ic.InlineWorker
        if getattr(worker.inline_function, "stock", None) is not None:
            return True  # installed already (this module was reloaded)
        if not all(_is_checked_text(getattr(worker, k), d) for k, d in _STOCK_SOURCES.items()):
            return False
        linear_inline_ir = _rewritten(worker.inline_ir, _STOCK_COPY, _LINEAR_COPY, vars(ic))
    except Exception:  # pragma: no cover - numba's code is not what this was written for
        return False
    stock_inline_function = worker.inline_function
    stock_untyped = worker.run_untyped_passes

    def untyped(self, func, enable_ssa):
        """The memoised untyped IR of ``func`` (never changed: callers get copies)."""
        names = func.__code__.co_names  # the globals it reads, as they are now
        seen = tuple(id(func.__globals__.get(n)) for n in names)
        key = (func, seen, enable_ssa, self.typingctx, self.targetctx, _flag_values(self.flags))
        found = _UNTYPED_IR.get(key)
        if found is None:
            found = _UNTYPED_IR[key] = (stock_untyped(self, func, enable_ssa),
                                        self.flags.enable_ssa)  # fmt: skip
        else:
            UNTYPED_REUSED["n"] += 1
            self.flags.enable_ssa = found[1]  # what the stock method leaves in the flags
        return found[0]

    def reusable(self, func):
        return _phuav_owns(func) and not self.locals and not func.__code__.co_freevars

    def run_untyped_passes(self, func, enable_ssa=False):
        if not reusable(self, func):
            return stock_untyped(self, func, enable_ssa)
        found = untyped(self, func, enable_ssa)
        out = found.copy()  # the caller changes it (numba's overload templates do)
        out.blocks = copy.deepcopy(found.blocks)
        out.block_entry_vars = {}
        out._definitions = build_definitions(out.blocks)
        out._consts = ConstantInference(out)
        return out

    def inline_function(self, caller_ir, block, i, function, arg_typs=None):
        if not reusable(self, function):
            return stock_inline_function(self, caller_ir, block, i, function, arg_typs)
        callee_ir = untyped(self, function, False)  # inline_ir copies it before any change
        return self.inline_ir(caller_ir, block, i, callee_ir, (), arg_typs=arg_typs)

    inline_function.__doc__ = stock_inline_function.__doc__
    inline_function.stock = stock_inline_function
    run_untyped_passes.__doc__ = stock_untyped.__doc__
    worker.inline_ir = linear_inline_ir
    worker.inline_function = inline_function
    worker.run_untyped_passes = run_untyped_passes
    return True


#: True when phuav's cores are inlined by the linear methods above.
LINEAR_INLINER = _linear_inliner()


# -- numba's compiler flags, read in one step ------------------------------------------
#
# numba's overload templates key their cache of implementations by the compiler
# flags in force, and so compare and hash a ``Flags`` object at every resolution of
# an overloaded call: ~280 000 times in the first compile of the paper's loop.  Each
# builds the dict of all 22 options, one Python property call per option, which
# was an eighth of that compile (5 s).  The dict is the options' defaults updated
# by the options set on the object (what each property returns), so it is built
# here in one step, with the same keys in the same order and the same values;
# should the object hold anything else, numba's own method answers.  Installed only
# if numba's method and the properties are the text this was written for (numba
# 0.68.1), and not if PHUAV_STOCK_NUMBA is set.

_STOCK_FLAG_SOURCES = {"values": "12a29dc810f6a91b", "__init__": "f2ff91c25728a971"}


def _fast_flag_values() -> bool:
    """Install the one-step ``TargetConfig.values`` (see above); True if it is in use."""
    if os.environ.get("PHUAV_STOCK_NUMBA"):
        return False
    try:
        from numba.core import targetconfig as tc

        if getattr(tc.TargetConfig.values, "stock", None) is not None:
            return True  # installed already (this module was reloaded)
        checked = {"values": tc.TargetConfig.values, "__init__": tc._MetaTargetConfig.__init__}
        if not all(_is_checked_text(f, _STOCK_FLAG_SOURCES[k]) for k, f in checked.items()):
            return False
    except Exception:  # pragma: no cover - numba's code is not what this was written for
        return False
    stock = tc.TargetConfig.values
    defaults: dict = {}  # class -> its options' defaults, in the options' order

    def values(self):
        d = defaults.get(type(self))
        if d is None:
            d = defaults[type(self)] = {k: o.default for k, o in type(self).options.items()}
        v = self._values
        return {**d, **v} if v.keys() <= d.keys() else stock(self)

    values.__doc__ = stock.__doc__
    values.stock = stock  # for the test that compares the two
    tc.TargetConfig.values = values
    return True


#: True when numba's compiler flags are read by the one-step method above.
FAST_FLAGS = _fast_flag_values()


# -- numba's array operators, declined at once for scalars -----------------------------
#
# numba types ``a * b`` by asking each template of ``operator.mul`` in turn, and
# the first is NumPy's array operator: it matches the arguments against the
# ufunc's loops (a scan of ``np.multiply.types`` with a cast check per entry) and
# then declines unless an argument is an array.  For the loop's scalar arithmetic
# that scan ran at every binary operator, once to type it and again to lower it:
# 1.6 s of the first compile of the paper's loop.  The template's answer for
# arguments none of which is an array (after numba strips ``Optional``, as the
# template does) is None whatever the scan finds, so it is given at once; any
# other arguments go to numba's own method.  (Where the scan would have raised a
# numba typing error, numba records that this template did not match and goes on
# to the next in both cases; only the text of an error that no template answers
# differs.)  Installed only if numba's method is the text this was written for
# (numba 0.68.1), and not if PHUAV_STOCK_NUMBA is set.

_STOCK_OPERATOR_SOURCE = "4647f17d50ba1ade"


def _scalar_operators_declined() -> bool:
    """Install the array operators' answer for scalars (see above); True if in use."""
    if os.environ.get("PHUAV_STOCK_NUMBA"):
        return False
    try:
        from numba.core.typing import npydecl

        template = npydecl.NumpyRulesArrayOperator
        if getattr(template.generic, "stock", None) is not None:
            return True  # installed already (this module was reloaded)
        if not _is_checked_text(template.generic, _STOCK_OPERATOR_SOURCE):
            return False
    except Exception:  # pragma: no cover - numba's code is not what this was written for
        return False
    stock = template.generic
    optional, arrays = nbtypes.Optional, nbtypes.ArrayCompatible

    def generic(self, args, kws):
        for a in args:
            if isinstance(a.type if isinstance(a, optional) else a, arrays):
                return stock(self, args, kws)
        return None

    generic.__doc__ = stock.__doc__
    generic.stock = stock  # for the test that compares the two
    template.generic = generic
    return True


#: True when numba's array-operator templates decline scalar arguments at once.
SCALAR_OPERATORS = _scalar_operators_declined()


# -- an inlined overload of phuav's typed without compiling it -------------------------
#
# To type a call of an ``inline="always"`` overload numba compiles the overload's
# implementation in full, types, LLVM and machine code, twice asked for (once "to
# make sure that it can be fully compiled" when the implementation is built, once
# so that a ``literally`` in it, which would re-dispatch, is met early), then runs
# the frontend and type inference on it again for the inliner, and never uses the
# compiled code: the call is replaced by the typed IR.  For the paper's law,
# inlined at every integrator stage (phuav.control.interface), that unused compile
# was 1.5 s of the first compile of its loop.  For phuav's own overloads (module
# ``phuav.*``; they use no ``literally``, which numba's own path does not take in
# an always-inlined overload either: one that did would fail to compile, with an
# internal error here, not compile wrongly) the compile is left out and the
# arguments are folded as the compile would have folded them; a typing error in
# the implementation is then raised by the type inference that follows, and the
# typing, the inlined IR and so the compiled loop are what they were.  Every other
# overload keeps numba's path, and so does everything if numba's two methods are
# not the text this was written for (numba 0.68.1) or if PHUAV_STOCK_NUMBA is set.

_STOCK_OVERLOAD_SOURCES = {"_build_impl": "12c12b30a1b79938", "generic": "6c20b70f62c5793c"}

#: method -> (numba's lines, the lines that replace them)
_OVERLOAD_REWRITES = {
    "_build_impl": (
        """\
disp_type.get_call_type(self.context, args, kws)
""",
        """\
if not (_phuav_owns(self._overload_func) and self._inline.is_always_inline):
    disp_type.get_call_type(self.context, args, kws)
""",
    ),
    "generic": (
        """\
resolve = disp_type.dispatcher.get_call_template
template, pysig, folded_args, kws = resolve(new_args, kws)
""",
        """\
if _phuav_owns(self._overload_func) and self._inline.is_always_inline:
    pysig, folded_args = disp._compiler.fold_argument_types(new_args, kws)
    kws = {}
else:
    resolve = disp_type.dispatcher.get_call_template
    template, pysig, folded_args, kws = resolve(new_args, kws)
""",
    ),
}


def _inlined_overloads_typed_only() -> bool:
    """Install the overload typing above; True if it is in use."""
    if os.environ.get("PHUAV_STOCK_NUMBA"):
        return False
    try:
        from numba.core.typing import templates as tm

        template = tm._OverloadFunctionTemplate
        if getattr(template.generic, "stock", None) is not None:
            return True  # installed already (this module was reloaded)
        methods = {k: getattr(template, k) for k in _STOCK_OVERLOAD_SOURCES}
        if not all(_is_checked_text(m, _STOCK_OVERLOAD_SOURCES[k]) for k, m in methods.items()):
            return False
        new = {k: _rewritten(m, *_OVERLOAD_REWRITES[k], vars(tm)) for k, m in methods.items()}
    except Exception:  # pragma: no cover - numba's code is not what this was written for
        return False
    for k, m in new.items():
        setattr(template, k, m)
    return True


#: True when phuav's inlined overloads are typed without a compile of their own.
TYPED_ONLY_OVERLOADS = _inlined_overloads_typed_only()


def cache_state() -> tuple[str | None, int]:
    """(the numba cache folder in use, how many compiled kernels it holds)."""
    d = CACHE_DIR or numba.config.CACHE_DIR or None
    n = len(list(Path(d).rglob("*.nbi"))) if d and Path(d).is_dir() else 0
    return d, n


#: Options of every core: cached on disk (first import compiles, later ones
#: load).  Of fast-math only ``contract``: a·b + c may be one fused multiply-add
#: (one rounding instead of two, ~13 % faster physics); no reassociation, no
#: reciprocal or NaN/Inf shortcuts (the energy balances are checked to 1e-10).
#: The batched gufuncs are compiled with the same options, so the public
#: functions compute what the simulator's loop computes, bit for bit.
JIT = dict(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")

_D1 = np.empty(1)
_D3 = np.empty(3)
_D4 = np.empty(4)
_D6 = np.empty(6)


#: The youngest generation's collection threshold while phuav compiles (see
#: :func:`compiling`); Python's default is 700.
COMPILE_GC_THRESHOLD = 20_000


class _FewerCollections:
    """The collector's thresholds while compiles are under way in this process
    (see :func:`compiling`): raised when the first starts, given back when the
    last ends, unless someone changed them meanwhile."""

    def __init__(self):
        self.lock = threading.Lock()
        self.depth = 0  # compiles under way
        self.before = self.during = None  # the thresholds before the first, and as set

    def __enter__(self):
        with self.lock:
            if self.depth == 0:
                self.before = old = gc.get_threshold()
                if 0 < old[0] < COMPILE_GC_THRESHOLD:  # 0: the caller turned it off
                    gc.set_threshold(COMPILE_GC_THRESHOLD, *old[1:])
                self.during = gc.get_threshold()
            self.depth += 1

    def __exit__(self, *exc):
        with self.lock:
            self.depth -= 1
            if self.depth == 0:
                if gc.get_threshold() == self.during:  # not changed meanwhile
                    gc.set_threshold(*self.before)
                self.before = self.during = None


_FEWER_COLLECTIONS = _FewerCollections()


@contextlib.contextmanager
def compiling():
    """The context of every compile phuav starts (its loop, a controller's
    functions, a batched gufunc) and of its typing of controller function
    pointers.

    It silences numba's "first-class function type feature is experimental"
    warning (a filter set at import would be lost inside a caller's
    catch_warnings).  And it lets Python's cyclic garbage collector run less
    often: numba's compiler makes millions of short-lived objects, so with the
    default threshold (a collection of the youngest generation every 700
    allocations) the collector ran ~3000 times and scanned the whole heap 21
    times in the first compile of the paper's loop, 7 s of it.  With
    :data:`COMPILE_GC_THRESHOLD` it runs ~100 times and scans the heap once
    or not at all, ~2 s, for ~60 MB more memory at the peak.  The thresholds
    are the caller's again when the last compile under way ends; a collector
    the caller turned off stays off.
    """
    with _FEWER_COLLECTIONS, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="First-class function type feature")
        yield


#: Options of a core that only compiled code calls: no CPython wrapper (the
#: code that unboxes every argument from Python objects, as large as the core
#: itself for the loop's named tuples of arrays) and no C wrapper.  Compiling
#: and caching the wrappers of the loop's ~60 cores was about a third of a
#: cold start.  A function called from Python is compiled with ``JIT`` alone
#: (``njit(**JIT)``), as the loop's drivers and ``kernel.advance_serial`` are.
CORE = dict(JIT, no_cpython_wrapper=True, no_cfunc_wrapper=True)


def core(fn):
    """Compile an element-wise core with the project's settings (called from
    compiled code only: see :data:`CORE`)."""
    return njit(**CORE)(fn)


def inline_core(fn):
    """A core for the physics' inner loop, inlined into its compiled callers.

    A call between compiled functions passes each array as ~7 machine words
    and counts its references; for the cores evaluated at every Runge–Kutta
    stage that costs as much as their arithmetic (~30 % of a step).  Numba's
    on-disk cache does not notice an edit of a core in another module (inlined
    or not): delete the ``*.nbi``/``*.nbc`` files after editing one.
    """
    return njit(inline="always", **JIT)(fn)


class LazyGUFunc:
    """A numba generalised ufunc that is built (compiled, or loaded from the
    on-disk cache) on its first call; it then behaves as the gufunc itself."""

    def __init__(self, fn, types, layout):
        self._fn = fn
        self._types = types
        self._layout = layout
        self._gufunc = None
        self._lock = threading.Lock()
        functools.update_wrapper(self, fn)

    def build(self):
        """The numba gufunc (built once)."""
        g = self._gufunc
        if g is None:
            with self._lock:
                g = self._gufunc
                if g is None:
                    opts = dict(cache=True, nopython=True, fastmath=JIT["fastmath"])
                    with compiling():
                        g = guvectorize(self._types, self._layout, **opts)(self._fn)
                    self._gufunc = g
        return g

    def __call__(self, *args, **kwargs):
        g = self._gufunc
        if g is None:
            g = self.build()
        return g(*args, **kwargs)

    def __getattr__(self, name):
        if name.startswith("__") or name in ("_fn", "_types", "_layout", "_gufunc", "_lock"):
            raise AttributeError(name)
        return getattr(self.build(), name)

    def __reduce__(self):
        return self.__qualname__  # pickled by reference, as a module-level function

    def __repr__(self):
        return f"<phuav gufunc {self._fn.__name__} {self._layout!r}>"


def gufunc(types, layout):
    """Build a batched generalised ufunc (float64) from a core wrapper (on first call)."""

    def wrap(fn):
        return LazyGUFunc(fn, types, layout)

    return wrap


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
        from numba.np.arrayobj import make_array, populate_array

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
        from numba.np.arrayobj import make_array

        ary = make_array(a)(context, builder, value=args[0])
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()

    return a(a), codegen
