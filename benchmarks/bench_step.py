"""Throughput of phuav's simulator on this machine: kernel, Simulator.run, batches, CLI.

``python benchmarks/bench_step.py`` (``make bench``) prints tables, asserts nothing; every
case is the built-in ``free-flight`` scenario.  The kernel is timed on exactly the arrays
``Simulator.run`` packs: :class:`KernelSpy` stands in for ``phuav._kernel.advance_*``
during a run, times each call and keeps the last tick's arguments.  "Py per tick" is
(run time - time in the kernel) / ticks, so it includes the run's setup and its Result.
Figures are medians after a warm-up call.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numba
import numpy as np

from phuav import _kernel as K
from phuav.schema import build, load_scenario

REPEATS = 5
_ARGS = list(inspect.signature(K.advance_serial.py_func).parameters)
NSUB, STATUS = _ARGS.index("nsub"), _ARGS.index("status")
MUTABLE = tuple(_ARGS.index(k) for k in ("H", "P", "wr", "acc", "status", "contact"))  # written
BATCH = {1: 2.0, 100: 0.5, 1000: 0.1, 10000: 0.05}  # N -> simulated seconds per repeat


class KernelSpy:
    """Replaces ``K.advance_<kind>`` while active: times calls, keeps the last tick's args."""

    def __init__(self, parallel: bool, capture: bool = False):
        self.name = "advance_parallel" if parallel else "advance_serial"
        self.fn, self.capture = getattr(K, self.name), capture
        self.t, self.calls, self.args, self.snap = 0.0, 0, None, None

    def __call__(self, *a):
        if self.capture and a[NSUB] > 0:  # the run's own arrays: same types, no recompilation
            self.args, self.snap = a, [a[i].copy() for i in MUTABLE]
        t0 = time.perf_counter()
        self.fn(*a)
        self.t += time.perf_counter() - t0
        self.calls += 1

    def __enter__(self):
        setattr(K, self.name, self)
        return self

    def __exit__(self, *exc):  # restore the real kernel
        setattr(K, self.name, self.fn)


def make_sim(ideal=False, control_rate=100.0, n=None, parallel=False):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scenario's AssumptionWarning on K_o
        sc = load_scenario("free-flight", ideal=ideal, timing__control_rate=control_rate)
        sim, H0, T0 = build(sc)
    return dataclasses.replace(sim, n=n, parallel=parallel), H0, T0


def time_run(sim, H0, T0, duration, repeats=REPEATS):
    """Median (run s, kernel s, ticks) over repeats of sim.run(duration)."""
    sim.run(sim.timing.control_dt, H0=H0, T0=T0)  # warm-up: compile or load the cache
    rows = []
    for _ in range(repeats):
        with KernelSpy(sim.parallel) as spy:
            t0 = time.perf_counter()
            res = sim.run(duration, H0=H0, T0=T0)
            total = time.perf_counter() - t0
        if not res.ok:
            print(f"  warning: run diverged ({res.reason()})")
        rows.append((total, spy.t, spy.calls - 1))  # the first call (k = 0) has nsub = 0
    return sorted(rows)[len(rows) // 2]


def with_state(args, snap, nsub):  # the captured arguments, state restored, nsub steps
    for i, s in zip(MUTABLE, snap):
        args[i][...] = s
    return [*args[:NSUB], nsub, *args[NSUB + 1 :]]


def time_kernel(fn, args, snap, nsub, steps=2000):
    """Median seconds for `steps` physics steps done as steps // nsub kernel calls."""
    calls = max(1, steps // nsub)
    fn(*with_state(args, snap, nsub))  # warm-up
    out = []
    for _ in range(REPEATS):
        a = with_state(args, snap, nsub)
        t0 = time.perf_counter()
        for _ in range(calls):
            fn(*a)
        out.append(time.perf_counter() - t0)
        if np.any(a[STATUS] != K.ST_OK):
            print("  warning: a vehicle left the valid state during the kernel timing")
    return float(np.median(out)), calls * nsub


def allocations(fn, args, snap):
    """numba NRT heap allocations (per physics step, per call); None if numba hides them."""
    try:
        from numba.core.runtime import _nrt_python, rtsys

        _nrt_python.memsys_enable_stats()
    except (ImportError, AttributeError):
        return None
    counts = []
    for nsub in (0, 1000):
        a = with_state(args, snap, nsub)
        s0 = rtsys.get_allocation_stats().alloc
        fn(*a)
        counts.append(rtsys.get_allocation_stats().alloc - s0)
    _nrt_python.memsys_disable_stats()
    return (counts[1] - counts[0]) / 1000, counts[0]


def _spin(n, inner, alloc):
    out = np.zeros(n)
    for i in numba.prange(n):
        x = 0.0
        for j in range(inner):
            if alloc:
                a = np.empty(6)  # one small heap allocation + free, as in the kernel
                a[0] = j
                x += a[0]
            else:
                x += math.sin(i + j)
        out[i] = x
    return out


def probe(f, n, inner, alloc=False):
    f(2, 2, alloc)  # compile first
    t0 = time.perf_counter()
    f(n, inner, alloc)
    return time.perf_counter() - t0


def table(head, rows, left=2):
    """Aligned text table; the first `left` columns left-aligned, the others right-aligned."""
    cells = [head] + [[str(c) for c in r] for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(head))]
    cells.insert(1, ["-" * x for x in w])
    for r in cells:
        print(
            "  ".join(c.ljust(x) if i < left else c.rjust(x) for i, (c, x) in enumerate(zip(r, w)))
        )
    print()


def rate(x):  # steps per second, human-readable
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.1f} k"


def section_single():
    print("1. One vehicle, serial kernel (physics_dt = 1 ms)")
    rows, notes = [], []
    for ideal in (False, True):
        mode = "ideal" if ideal else "real"
        sim, H0, T0 = make_sim(ideal=ideal)
        with KernelSpy(False, capture=True) as spy:
            sim.run(3 * sim.timing.control_dt, H0=H0, T0=T0)
        for nsub in (1000, 10, 1):
            t, steps = time_kernel(K.advance_serial, spy.args, spy.snap, nsub)
            rows.append(
                [
                    mode,
                    f"kernel only, {steps // nsub} call(s)",
                    nsub,
                    rate(steps / t),
                    f"{t / steps * 1e6:.2f}",
                    "100",
                    "-",
                ]
            )
        for cr in (100.0, 10.0):
            sim, H0, T0 = make_sim(ideal=ideal, control_rate=cr)
            total, tk, ticks = time_run(sim, H0, T0, 2.0)
            steps = ticks * sim.timing.substeps
            rows.append(
                [
                    mode,
                    f"Simulator.run, {cr:g} Hz, 2 s",
                    sim.timing.substeps,
                    rate(steps / total),
                    f"{total / steps * 1e6:.2f}",
                    f"{100 * tk / total:.0f}",
                    f"{(total - tk) / ticks * 1e6:.0f}",
                ]
            )
        al = allocations(K.advance_serial, spy.args, spy.snap) or (math.nan, "?")
        notes.append(
            f"{mode}: {al[0]:.0f} NRT heap allocations per physics step "
            f"(+{al[1]} per kernel call, N = 1)"
        )
    table(["mode", "measurement", "substeps", "steps/s", "us/step", "kernel %", "Py us/tick"], rows)
    ns = probe(numba.njit(_spin), 1, 1_000_000, alloc=True) * 1e3
    print("\n".join("  " + n for n in notes))
    print(f"  one np.empty(6) + free inside numba: {ns:.0f} ns\n")


def section_batch():
    print("2. Batches: Simulator(..., n=N, parallel=...) at 100 Hz, 10 substeps per tick")
    rows = []
    for N, dur in BATCH.items():
        serial_rate = None
        for par in (False, True):
            sim, H0, T0 = make_sim(n=N, parallel=par)
            total, tk, ticks = time_run(sim, H0, T0, dur, 3 if N >= 1000 else REPEATS)
            vs = N * ticks * sim.timing.substeps
            speed = "" if serial_rate is None else f"{(vs / tk) / serial_rate:.2f}x"
            serial_rate = vs / tk
            rows.append(
                [
                    N,
                    "parallel" if par else "serial",
                    f"{dur:g} s",
                    ticks,
                    rate(vs / total),
                    rate(vs / tk),
                    speed,
                    f"{100 * tk / total:.0f}",
                    f"{(total - tk) / ticks * 1e3:.2f}",
                ]
            )
    table(
        [
            "N",
            "kernel",
            "sim time",
            "ticks",
            "veh-steps/s run",
            "veh-steps/s kernel",
            "par/ser",
            "kernel %",
            "Py ms/tick",
        ],
        rows,
    )
    speedup = probe(numba.njit(_spin), 1000, 20000) / probe(
        numba.njit(parallel=True)(_spin), 1000, 20000
    )
    print(
        f"  numba threading layer: {numba.threading_layer()}, {numba.get_num_threads()} threads; "
        f"a trivially parallel numba loop: parallel/serial speed = {speedup:.2f}x\n"
    )


def section_cli():
    print("3. Whole process: phuav run free-flight --duration 60 --no-plots --out <tmp>")
    exe = Path(sys.executable).with_name("phuav")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "phuav.cli"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # a fresh numba cache, so the first run compiles everything as on a new install
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "numba-cache"))
        args = ["run", "free-flight", "--duration", "60", "--no-plots", "--out", f"{tmp}/out"]
        imports = [sys.executable, "-c", "import phuav.schema, phuav.simulator, phuav.plotting"]
        for label, c in (
            ("first run (empty numba cache)", cmd + args),
            ("second run (cache warm)", cmd + args),
            ("imports of the run path only (warm)", imports),
        ):
            t0 = time.perf_counter()
            p = subprocess.run(c, env=env, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            m = re.search(r"wall-clock\D*([\d.]+) s", p.stdout)
            rows.append(
                [label, f"{wall:.2f}", f"{float(m.group(1)):.2f}" if m else "-", p.returncode]
            )
    table(["process", "wall s", "in sim.run s", "exit"], rows, left=1)


def main():
    print("phuav simulator benchmark")
    print(f"  platform: {platform.platform()}  ({platform.processor() or platform.machine()})")
    print(
        f"  python {platform.python_version()}, CPUs: {os.cpu_count()}, "
        f"numpy {np.__version__}, numba {numba.__version__}\n"
    )
    t0 = time.perf_counter()
    section_single()
    section_batch()
    section_cli()
    print(f"total benchmark time: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
