"""The physics kernel alone: µs per physics step and heap allocations per step.

``python benchmarks/bench_kernel.py`` times ``phuav.sim.kernel.advance_serial`` and
``advance_parallel``, the pure physics (RKMK4 steps with motor lag, wall and wind;
no controller, estimator, allocation or statistics), for four states (free flight
and pushing the wall, each with real and ideal actuation), for one vehicle and for
a batch of 1000 (the same state, slightly spread), with ``nsub`` = 10 (one 100 Hz
tick at 1 ms) and 1000 steps per kernel call.  Figures are the fastest of several
repeats (the least disturbed by other processes).

``Simulator.run`` no longer calls the kernel itself: with the built-in EB-PBC it runs
whole blocks of ticks in ``phuav.sim.loop.run_block_serial``/``run_block_parallel``
(the compiled closed loop).  The kernel's arguments are therefore built from the
arrays of such a call (:class:`LoopSpy`, :func:`kernel_args`): ``Simulator.run`` of a
scenario up to a tick leaves in them the state at that tick with that tick's rotor
commands and held inputs, exactly what the kernel would be given next.

This module also holds the helpers ``bench_all.py`` (``make bench``) shares.

``--save FILE`` / ``--check FILE`` store or compare the states after a fixed run of
kernel calls for every case (bit-for-bit, else the largest relative difference):
run ``--save`` before an optimisation and ``--check`` after it.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import time
import warnings
from pathlib import Path

import numpy as np

from phuav.app.schema import build, load_scenario
from phuav.sim import kernel as K
from phuav.sim import loop as L

REPEATS = 7
#: the kernel's parameters, in order, and those it writes
_ARGS = list(inspect.signature(K.advance_serial.py_func).parameters)
NSUB, STATUS = _ARGS.index("nsub"), _ARGS.index("status")
MUTABLE = tuple(_ARGS.index(k) for k in ("H", "P", "wr", "acc", "status", "contact"))
#: the compiled loop's parameters, in order
_BLOCK = list(inspect.signature(L.run_block_serial.py_func).parameters)
#: (label, scenario, ideal, tick at which the state is taken)
CASES = [
    ("free flight, real", "free-flight", False, 50),
    ("free flight, ideal", "free-flight", True, 50),
    ("wall contact, real", "wall-push", False, 4000),  # t = 40 s: pushing the wall
    ("wall contact, ideal", "wall-push", True, 4000),
]


class LoopSpy:
    """Stands in for ``phuav.sim.loop.run_block_serial`` and ``run_block_parallel`` while
    active (``Simulator.run`` looks them up at call time).

    Times every call (``t``, ``calls``), notes when the first one starts and the last
    one ends (``first``, ``last``) and counts the physics ticks run (``ticks``: ticks
    k0 .. k1 − 1 of each block, less the run's last tick n_ticks, which steps nothing).
    With ``capture=True`` it keeps the last call's arguments (``args``): the run's own
    arrays, which hold the run's final state once it has returned.
    """

    NAMES = ("run_block_serial", "run_block_parallel")

    def __init__(self, capture: bool = False):
        self.real = {n: getattr(L, n) for n in self.NAMES}
        self.capture = capture
        self.t, self.calls, self.ticks = 0.0, 0, 0
        self.first = self.last = self.args = self.kind = None

    def _wrap(self, name):
        fn = self.real[name]

        def call(*a):
            t0 = time.perf_counter()
            if self.first is None:
                self.first = t0
            fn(*a)
            self.last = time.perf_counter()
            self.t += self.last - t0
            self.calls += 1
            k0, k1, gp = a[0], a[1], a[-1]
            self.ticks += max(0, min(k1, int(gp[L.G_NTICKS])) - k0)
            self.kind = name
            if self.capture:
                self.args = a

        return call

    def __enter__(self):
        for n in self.NAMES:
            setattr(L, n, self._wrap(n))
        return self

    def __exit__(self, *exc):  # restore the real compiled loop
        for n, fn in self.real.items():
            setattr(L, n, fn)

    def check(self):
        if not self.calls:
            raise RuntimeError(
                "Simulator.run made no phuav.sim.loop.run_block_* call: "
                "not the compiled-loop path this benchmark measures"
            )


def kernel_args(block_args):
    """``K.advance_*``'s arguments from a ``run_block`` call's (the same arrays; the
    rotor commands made contiguous; ``nsub`` the run's substeps)."""
    b = dict(zip(_BLOCK, block_args))
    gp = b["gp"]
    src = b | {
        "HID": b["HIDc"],
        "wcmd": np.ascontiguousarray(b["Yr"][:, L.YR_WCMD]),
        "h": float(gp[L.G_H]),
        "nsub": int(gp[L.G_NSUB]),
        "ideal": bool(gp[L.G_IDEAL]),
        "has_ctrl": bool(gp[L.G_HASCTRL]),
    }
    return [src[k] for k in _ARGS]


def snapshot(args):
    """Copies of the arrays the kernel writes, to start every repeat from."""
    return [args[i].copy() for i in MUTABLE]


def capture(sim, H0, T0, ticks):
    """(kernel arguments, snapshot) at controller tick ``ticks`` of ``sim.run``."""
    with LoopSpy(capture=True) as spy:
        sim.run(sim.timing.control_dt * ticks, H0=H0, T0=T0, record="summary")
    spy.check()
    args = kernel_args(spy.args)
    return args, snapshot(args)


def with_state(args, snap, nsub):
    """The arguments with the snapshot's state restored in place and ``nsub`` steps."""
    for i, s in zip(MUTABLE, snap):
        args[i][...] = s
    return [*args[:NSUB], nsub, *args[NSUB + 1 :]]


def time_kernel(fn, args, snap, nsub, steps=2000, repeats=5):
    """Median seconds for `steps` physics steps done as steps // nsub kernel calls."""
    calls = max(1, steps // nsub)
    fn(*with_state(args, snap, nsub))  # warm-up: compile or load the cache
    out = []
    for _ in range(repeats):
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


def case_args(scenario, ideal, tick):
    """The kernel's arguments and mutable state at controller tick ``tick`` of a scenario."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scenarios' AssumptionWarning on K_o
        sim, H0, T0 = build(load_scenario(scenario, ideal=ideal))
    return capture(dataclasses.replace(sim, n=None, parallel=False), H0, T0, tick)


def batch(args, snap, n):
    """The same vehicle n times, positions and momenta spread by ~1 mm, 1e-3."""
    rng = np.random.default_rng(0)
    a = [
        np.ascontiguousarray(np.repeat(x, n, axis=0)) if isinstance(x, np.ndarray) else x
        for x in args
    ]
    s = [np.ascontiguousarray(np.repeat(x, n, axis=0)) for x in snap]
    s[0][:, :3, 3] += rng.normal(0.0, 1e-3, (n, 3))
    s[1] += rng.normal(0.0, 1e-3, s[1].shape)
    for i, x in zip(MUTABLE, s):
        a[i] = x.copy()
    return a, s


def fresh(args, snap, nsub):
    a = list(args)
    for i, s in zip(MUTABLE, snap):
        a[i] = s.copy()
    a[NSUB] = nsub
    return a


def us_per_step(fn, args, snap, nsub, steps):
    """Fastest µs per vehicle-step over repeats of `steps` steps from the captured state."""
    n = args[0].shape[0]
    calls = max(1, steps // nsub)
    fn(*fresh(args, snap, nsub))  # warm-up (compile or load the cache)
    best = np.inf
    for _ in range(REPEATS):
        a = fresh(args, snap, nsub)
        t0 = time.perf_counter()
        for _ in range(calls):
            fn(*a)
        best = min(best, time.perf_counter() - t0)
        if np.any(a[STATUS] != K.ST_OK):
            print(f"  warning: a vehicle left the valid state (N = {n}, nsub = {nsub})")
    return best / (calls * nsub * n) * 1e6


def run_fixed(args, snap, calls=50):
    """States after `calls` kernel calls (serial and parallel), for --save/--check."""
    out = []
    for fn in (K.advance_serial, K.advance_parallel):
        a = fresh(args, snap, args[NSUB] or 10)
        for _ in range(calls):
            fn(*a)
        out += [a[i].copy() for i in MUTABLE]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", type=Path, help="store the end states of every case")
    ap.add_argument("--check", type=Path, help="compare the end states with a --save file")
    ap.add_argument("--quick", action="store_true", help="fewer steps per timing")
    opt = ap.parse_args()
    steps1, stepsN = (1000, 20) if opt.quick else (2000, 50)
    rows, notes, states = [], [], {}
    for label, scenario, ideal, tick in CASES:
        args, snap = case_args(scenario, ideal, tick)
        big = batch(args, snap, 1000)
        states[label + " N=1"] = run_fixed(args, snap)
        states[label + " N=7"] = run_fixed(*batch(args, snap, 7))
        row = [label]
        for fn in (K.advance_serial, K.advance_parallel):
            row += [
                f"{us_per_step(fn, args, snap, 10, steps1):.3f}",
                f"{us_per_step(fn, args, snap, 1000, steps1):.3f}",
                f"{us_per_step(fn, *big, 10, stepsN):.3f}",
            ]
        rows.append(row)
        al = allocations(K.advance_serial, args, snap)
        if al is not None:
            notes.append(
                f"{label}: {al[0]:.2f} NRT heap allocations per physics step "
                f"(+{al[1]} per kernel call, N = 1)"
            )
    print("physics kernel alone: µs per vehicle and physics step (physics_dt = 1 ms)\n")
    table(
        [
            "case",
            "serial N=1 nsub=10",
            "nsub=1000",
            "N=1000",
            "parallel N=1 nsub=10",
            "nsub=1000",
            "N=1000",
        ],
        rows,
        left=1,
    )
    print("\n".join("  " + n for n in notes))
    if opt.save:
        np.savez(opt.save, **{f"{k}|{i}": x for k, v in states.items() for i, x in enumerate(v)})
        print(f"\nsaved the end states to {opt.save}")
    if opt.check:
        ref = np.load(opt.check)
        worst = 0.0
        for k, v in states.items():
            for i, x in enumerate(v):
                r = ref[f"{k}|{i}"]
                if not np.array_equal(r, x):
                    d = np.max(np.abs(x - r) / (1.0 + np.abs(r)))
                    worst = max(worst, d)
        print(
            f"\nvs {opt.check}: "
            + (
                "bit-for-bit identical"
                if worst == 0.0
                else f"largest relative difference {worst:.3g}"
            )
        )


if __name__ == "__main__":
    main()
