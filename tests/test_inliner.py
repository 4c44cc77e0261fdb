"""phuav's linear IR inliner (``phuav._jit``, "numba's IR inliner, made linear")
compiles what numba's own inliner compiles.

The reference is numba's stock inliner itself (``PHUAV_STOCK_INLINER=1``), in
a process of its own with its own cache: the EB-PBC's batched wrench, potential
and dissipation and SE(3)'s exp and log (cores that inline cores that inline
cores), and the kernel's two stage calls of the inlined EB-PBC (numba's overload
templates, and its inlining of typed IR), give the same bits on the same random
inputs both ways, and the linear one reused IR it had computed.  The whole loop is
checked the same way by hand (the three built-in scenarios' logs, md5 in
benchmarks/RESULTS.md, 2026-12-22 evening): a cold compile of it is a minute,
too long for CI twice."""

from __future__ import annotations

import os
import subprocess
import sys

from numba import njit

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
print(jit.LINEAR_INLINER, jit.UNTYPED_REUSED["n"])
print(np.concatenate([np.ravel(o) for o in out]).tobytes().hex())
"""


def _probe(tmp_path, name, **env):
    """The probe in a process of its own, with its own empty cache (started, not waited for)."""
    e = {k: v for k, v in os.environ.items() if k != "PHUAV_STOCK_INLINER"}
    e.update(NUMBA_CACHE_DIR=str(tmp_path / name), **env)
    return subprocess.Popen([sys.executable, "-c", PROBE], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=e)  # fmt: skip


def _result(p):
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    flag, n, bits = out.split()
    return flag, n, bits


def test_the_linear_inliner_compiles_the_same_bits_as_numbas_own(tmp_path):
    linear, stock = _probe(tmp_path, "linear"), _probe(tmp_path, "stock", PHUAV_STOCK_INLINER="1")
    (on, n_on, linear), (off, n_off, stock) = _result(linear), _result(stock)  # both at once
    assert off == "False" and n_off == "0"  # the reference really is numba's own path
    if jit.LINEAR_INLINER:  # this numba is the one it was written for: it is in use
        assert on == "True" and int(n_on) > 0  # and it reused what it memoised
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
