"""phuav's changes to numba's compiler (``phuav._jit``) compile what numba's own
compiler compiles: the linear IR inliner ("numba's IR inliner, made linear"), the
one-step read of the compiler flags, the array operators' answer for scalars, the
typing of phuav's inlined overloads without a compile of their own, and the
garbage collector's threshold while phuav compiles.

The reference is numba's stock compiler itself (``PHUAV_STOCK_NUMBA=1``), in
a process of its own with its own cache: the EB-PBC's batched wrench, potential
and dissipation and SE(3)'s exp and log (cores that inline cores that inline
cores), and the kernel's two stage calls of the inlined EB-PBC (numba's overload
templates, and its inlining of typed IR), give the same bits on the same random
inputs both ways, and the linear one reused IR it had computed.  The whole loop is
checked the same way by hand (the three built-in scenarios' logs, md5 in
benchmarks/RESULTS.md, 2026-12-22 evening): a cold compile of it is a minute,
too long for CI twice."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import warnings
from collections import namedtuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit
from numba.core import types as nbt
from numba.core.compiler import Flags
from numba.core.registry import cpu_target
from numba.core.targetconfig import TargetConfig

import phuav._jit as jit

PROBE = r"""
import numpy as np
import phuav, phuav._jit as jit
from phuav.control.ebpbc import EBPBC
from phuav.lie import se3
rng = np.random.default_rng(7)
A = rng.uniform(-1, 1, (6, 6))
c = EBPBC(K_t=np.diag([12.0, 9.0, 7.0]), K_o=np.diag([0.5, 0.8, 1.1]), K_d=A @ A.T + np.eye(6),
          mass=1.73, g=9.81)
tw = rng.normal(size=(64, 6))
H = se3.exp(tw)
H_D = se3.exp(rng.normal(size=(64, 6)))
T = rng.normal(size=(64, 6))
out = [c.wrench(H, T, H_D), c.potential(H, H_D), c.dissipation(T), H, se3.log(H)]
# the stage calls of the loop's kernel: numba's overload templates and typed inlining
from numba import njit
from phuav.control.interface import CONTROLLER_INPUT, dissipation_of, stage_wrench_of
spec = c.compiled()
fns = spec.functions.as_tuple()  # the inlined set
@njit
def stage(fns, inp, p, x, W):
    stage_wrench_of(fns, inp, p, x, W)
    return dissipation_of(fns, inp, p, x)
rec = np.zeros(1, dtype=CONTROLLER_INPUT)
W = np.empty(6)
for k in range(8):
    rec[0]["H"], rec[0]["T"], rec[0]["H_ref"] = H[k], T[k], H_D[k]
    d = stage(fns, rec[0], spec.params, spec.x0, W)
    out.append(np.r_[W, d])
print(jit.LINEAR_INLINER, jit.FAST_FLAGS, jit.SCALAR_OPERATORS, jit.TYPED_ONLY_OVERLOADS,
      jit.UNTYPED_REUSED["n"])
print(np.concatenate([np.ravel(o) for o in out]).tobytes().hex())
"""


def _probe(tmp_path, name, **env):
    """The probe in a process of its own, with its own empty cache (started, not waited for)."""
    e = {k: v for k, v in os.environ.items() if k != "PHUAV_STOCK_NUMBA"}
    e.update(NUMBA_CACHE_DIR=str(tmp_path / name), **env)
    return subprocess.Popen([sys.executable, "-c", PROBE], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=e)  # fmt: skip


def _result(p):
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    linear, *others, n, bits = out.split()
    return linear, tuple(others), n, bits


def test_the_linear_inliner_compiles_the_same_bits_as_numbas_own(tmp_path):
    linear, stock = _probe(tmp_path, "linear"), _probe(tmp_path, "stock", PHUAV_STOCK_NUMBA="1")
    (on, fast, n_on, linear), (off, slow, n_off, stock) = _result(linear), _result(stock)
    assert off == "False" and slow == ("False",) * 3 and n_off == "0"  # numba's own path
    if jit.LINEAR_INLINER:  # this numba is the one the inliner was written for: it is in use
        assert on == "True" and int(n_on) > 0  # and it reused what it memoised
    for used, there in zip((jit.FAST_FLAGS, jit.SCALAR_OPERATORS, jit.TYPED_ONLY_OVERLOADS), fast):
        if used:  # and each of the other changes
            assert there == "True"
    assert len(linear) == len(stock) > 0
    assert linear == stock


def _users_core(x):
    return 2.0 * x + 1.0


def test_a_users_inlined_function_keeps_numbas_own_path():
    core = njit(inline="always")(_users_core)

    @njit
    def caller(x):
        return core(x) - core(0.5 * x)

    assert caller(3.0) == (7.0 - 4.0)
    assert not any(key[0] is _users_core for key in jit._UNTYPED_IR)
    assert not jit._phuav_owns(_users_core)
    from phuav.control.ebpbc import _ebpbc_wrench_into

    assert jit._phuav_owns(_ebpbc_wrench_into.py_func)


# -- the compiler flags, read in one step

_BOOLS = sorted(k for k, o in Flags.options.items() if isinstance(o.default, bool))
_SET = {
    **{k: st.booleans() for k in _BOOLS},
    "error_model": st.sampled_from(["python", "numpy"]),
    "fastmath": st.sampled_from([True, False, {"contract"}, {"nnan", "ninf"}]),
    "inline": st.sampled_from(["always", "never"]),
}


@settings(max_examples=200, deadline=None)
@given(st.fixed_dictionaries({}, optional=_SET), st.booleans())
def test_the_flags_read_in_one_step_are_numbas_own(chosen, copied):
    f = Flags()
    for k, v in chosen.items():
        setattr(f, k, v)
    if copied:  # as numba's compiler copies them
        f = f.copy()
    if not jit.FAST_FLAGS:
        pytest.skip("numba is not the version the one-step read was written for")
    stock = TargetConfig.values.stock
    fast, ref = f.values(), stock(f)
    assert list(fast.items()) == list(ref.items())  # same keys, order and values
    assert all(fast[k] is ref[k] for k in ref)  # the very objects
    g = Flags()  # built the other way round: equal as numba's own method says
    for k, v in reversed(chosen.items()):
        setattr(g, k, v)
    assert (f == g) == (stock(f) == stock(g)) and hash(f) == hash(g)
    g.nrt = not f.nrt  # and one option apart: unequal
    assert f != g and stock(f) != stock(g)


def test_flags_holding_something_else_get_numbas_own_answer():
    if not jit.FAST_FLAGS:
        pytest.skip("numba is not the version the one-step read was written for")
    f = Flags()
    f.nrt = True
    f._values["not_an_option"] = 1  # no property wrote this: numba's method ignores it
    assert f.values() == TargetConfig.values.stock(f) and "not_an_option" not in f.values()


# -- the collector while phuav compiles


def test_compiling_collects_less_often_and_gives_the_thresholds_back():
    before = gc.get_threshold()
    try:
        gc.set_threshold(700, 10, 10)
        with jit.compiling():
            assert gc.get_threshold() == (jit.COMPILE_GC_THRESHOLD, 10, 10)
            with jit.compiling():  # nested: the outer one gives them back
                pass
            assert gc.get_threshold() == (jit.COMPILE_GC_THRESHOLD, 10, 10)
        assert gc.get_threshold() == (700, 10, 10)
        gc.set_threshold(0)  # the caller turned the collector off: it stays off
        with jit.compiling():
            assert gc.get_threshold()[0] == 0
        assert gc.get_threshold()[0] == 0
        gc.set_threshold(50_000, 5, 5)  # a caller's higher threshold is kept
        with jit.compiling():
            assert gc.get_threshold() == (50_000, 5, 5)
        gc.set_threshold(700, 10, 10)
        with pytest.raises(RuntimeError), jit.compiling():  # a failed compile gives them back
            assert gc.get_threshold()[0] == jit.COMPILE_GC_THRESHOLD
            raise RuntimeError("typing failed")
        assert gc.get_threshold() == (700, 10, 10)
        with jit.compiling():  # the caller's own change during a compile is kept
            gc.set_threshold(jit.COMPILE_GC_THRESHOLD, 3, 3)
        assert gc.get_threshold() == (jit.COMPILE_GC_THRESHOLD, 3, 3)
    finally:
        gc.set_threshold(*before)


def test_compiling_silences_numbas_first_class_function_warning_only():
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with jit.compiling():
            warnings.warn("First-class function type feature is experimental", stacklevel=1)
            warnings.warn("something else", stacklevel=1)
    assert [str(w.message) for w in seen] == ["something else"]


# -- numba's array operators, declined at once for scalars

_SCALARS = [
    *(nbt.int64, nbt.int8, nbt.uint64, nbt.intp, nbt.boolean, nbt.none),
    *(nbt.float64, nbt.float32, nbt.complex128, nbt.UniTuple(nbt.float64, 3)),
    *(nbt.IntegerLiteral(3), nbt.NPDatetime("s"), nbt.NPTimedelta("s"), nbt.unicode_type),
    *(nbt.Bytes(nbt.uint8, 1, "C"), nbt.NamedUniTuple(nbt.float64, 2, namedtuple("P", "x y"))),
    nbt.Record.make_c_struct([("a", nbt.float64), ("b", nbt.int32)]),
]
_ARRAYS = [
    *(nbt.float64[:], nbt.float64[:, ::1], nbt.int64[:], nbt.boolean[:]),
    *(nbt.Array(nbt.float32, 2, "A"), nbt.Array(nbt.float64, 1, "C", readonly=True)),
]
_ARGS = st.sampled_from(_SCALARS + _ARRAYS).flatmap(
    lambda t: st.sampled_from([t, nbt.Optional(t)] if t is not nbt.none else [t])
)


def _operator_templates():
    from numba.core.typing import npydecl

    return [t for t in npydecl.NumpyRulesArrayOperator.__subclasses__()
            if t.__name__.startswith("NumpyRulesArrayOperator_")]  # fmt: skip


def _answer(template, args):
    """(signature or None, or the numba error's class) of ``template`` for ``args``."""
    from numba.core.errors import NumbaError

    try:
        return template.generic(template(cpu_target.typing_context), args, {})
    except NumbaError as e:
        return type(e)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 17), st.tuples(_ARGS, _ARGS))
def test_an_array_operator_declines_scalars_as_numbas_own_method_does(which, args):
    if not jit.SCALAR_OPERATORS:
        pytest.skip("numba is not the version the scalar short cut was written for")
    template = _operator_templates()[which]
    fast = _answer(template, args)
    stock = template.generic.stock
    try:
        ref = stock(template(cpu_target.typing_context), args, {})
    except Exception as e:  # a numba error: numba records "no match" for it and goes on
        from numba.core.errors import NumbaError

        assert isinstance(e, NumbaError) and fast in (None, type(e))
        return
    assert fast == ref  # the same signature, or None for both


def test_the_operator_templates_are_the_eighteen_binary_ones():
    if not jit.SCALAR_OPERATORS:
        pytest.skip("numba is not the version the scalar short cut was written for")
    names = sorted(t.__name__ for t in _operator_templates())
    assert len(names) == 18 and "NumpyRulesArrayOperator_add" in names


def test_scalar_arithmetic_still_compiles_and_array_arithmetic_too():
    @njit
    def f(a, b, x):
        return a * b + a / b - (a > b), x * a + x

    s, v = f(3.0, 2, np.arange(3.0))
    assert s == 3.0 * 2 + 1.5 - 1.0 and np.array_equal(v, np.arange(3.0) * 4.0)


# -- phuav's inlined overloads, typed without compiling them


def _ov_target_phuav(x):
    return lambda x: 2.0 * x + 1.0


def _ov_target_users(x):
    return lambda x: 3.0 * x


def _ov_target_wrong(x):
    return lambda x: x + "a string"  # fails to type for a float


_ov_target_phuav.__module__ = _ov_target_wrong.__module__ = "phuav.test_probe"


def _overloaded(impl):
    from numba.extending import overload

    def target(x):
        pass

    overload(target, inline="always")(impl)
    return target


def _impl_dispatchers(fn):
    ty = cpu_target.typing_context.resolve_value_type(fn)
    return [d for t in ty.templates for d, _ in getattr(t, "_impl_cache", {}).values() if d]


def test_phuavs_inlined_overload_is_typed_without_a_compile_of_its_own():
    if not jit.TYPED_ONLY_OVERLOADS:
        pytest.skip("numba is not the version the overload typing was written for")
    mine, users = _overloaded(_ov_target_phuav), _overloaded(_ov_target_users)

    @njit
    def caller(x):
        return mine(x) + users(x)

    assert caller(2.0) == 5.0 + 6.0
    (d_mine,), (d_users,) = _impl_dispatchers(mine), _impl_dispatchers(users)
    assert not d_mine.overloads  # inlined, never compiled
    assert d_users.overloads  # numba's own path compiles a user's, as it always has


def test_phuavs_inlined_overload_that_does_not_type_is_still_a_typing_error():
    from numba.core.errors import TypingError

    wrong = _overloaded(_ov_target_wrong)

    @njit
    def caller(x):
        return wrong(x)

    with pytest.raises(TypingError, match=r"(?s)_ov_target_wrong.*add\(float64, Literal\[str\]"):
        caller(1.0)  # the implementation's own error, named, as numba's path gives it
