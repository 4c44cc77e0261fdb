"""The physics kernel alone: µs per physics step and heap allocations per step.

``python benchmarks/bench_kernel.py`` times ``phuav.sim.kernel.advance_serial``, the
pure physics (RKMK4 steps with motor lag, wall and wind; no controller tick,
estimator, allocation or statistics: the controller's compiled ``wrench`` is still
evaluated at every stage, for ``E_mismatch`` or the ideal loop, as in a run), for four
states (free flight and pushing the wall, each with real and ideal actuation), for one
vehicle and for a batch of 1000 (the same state, slightly spread), with ``nsub`` = 10
(one 100 Hz tick at 1 ms) and 1000 steps per kernel call.  Figures are the fastest of
several repeats (the least disturbed by other processes).

The kernel takes named tuples of batch arrays since the open-core redesign:
``K.advance_serial(body, plant, drive, law, h, nsub, status, contact)`` with
``K.Body(H, P, wr, acc)``, ``K.Plant(veh, rot, env)``, ``K.Drive(held, wcmd)`` and
``K.Law(fns, p, x, inp, stage, ideal, energy)``.  It is timed through
``phuav.sim.loop.Bound``, as the loop's drivers call it: a plain call from Python types
every argument first, ~0.2 ms for these tuples (the structured input record array
alone ~0.16 ms), which swamped the one-vehicle columns until 2026-12-22.
``advance_parallel`` no longer
exists (vehicles run in parallel only in the compiled loop, whose
``run_block_parallel`` splits them over threads), so its columns are gone.

``Simulator.run`` does not call the kernel itself: with a compiled controller it runs
whole blocks of ticks in ``phuav.sim.loop.run_block_serial``/``run_block_parallel``
(plain Python drivers around the compiled ``_run_block``).  The kernel's arguments
are therefore built from the arrays of such a call (:class:`LoopSpy`,
:func:`kernel_args`): ``Simulator.run`` of a scenario up to a tick leaves in them the
state at that tick with that tick's rotor commands, held inputs and controller input
record, exactly what the kernel would be given next.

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
from numba.core.errors import NumbaExperimentalFeatureWarning

from phuav.app.schema import build, load_scenario
from phuav.sim import kernel as K
from phuav.sim import loop as L

# numba warns that first-class functions (the controller's, in K.Law) are experimental;
# phuav.control.interface silences it, but only for as long as its import's filter lives
warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

REPEATS = 7
#: the kernel's parameters, in order: (body, plant, drive, law, h, nsub, status, contact)
_ARGS = list(inspect.signature(K.advance_serial.py_func).parameters)
NSUB, STATUS, CONTACT = (_ARGS.index(k) for k in ("nsub", "status", "contact"))
BODY = _ARGS.index("body")
#: the compiled loop's drivers' parameters, in order: (k0, k1, refs, noise, bt, pr, fns, gp, lg)
_BLOCK = list(inspect.signature(L.run_block_serial).parameters)
GP = _BLOCK.index("gp")  # its settings: args[-2] (the log ``lg`` is last)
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

    ``run_block_parallel`` calls ``run_block_serial`` itself when there is one thread's
    worth of vehicles (N = 1): such a nested call is part of the outer one and is not
    counted again.
    """

    NAMES = ("run_block_serial", "run_block_parallel")

    def __init__(self, capture: bool = False):
        self.real = {n: getattr(L, n) for n in self.NAMES}
        self.capture = capture
        self.t, self.calls, self.ticks = 0.0, 0, 0
        self.first = self.last = self.args = self.kind = None
        self._depth = 0

    def _wrap(self, name):
        fn = self.real[name]

        def call(*a):
            if self._depth:  # inside a call already being timed
                fn(*a)
                return
            self._depth += 1
            t0 = time.perf_counter()
            if self.first is None:
                self.first = t0
            try:
                fn(*a)
            finally:
                self._depth -= 1
            self.last = time.perf_counter()
            self.t += self.last - t0
            self.calls += 1
            k0, k1, gp = a[0], a[1], a[GP]
            self.ticks += max(0, min(k1, int(gp[L.G.nticks])) - k0)
            self.kind = name
            if self.capture:
                self.args = a

        return call

    def __enter__(self):
        for n in self.NAMES:
            setattr(L, n, self._wrap(n))
        return self

    def __exit__(self, *exc):  # restore the real drivers
        for n, fn in self.real.items():
            setattr(L, n, fn)

    def check(self):
        if not self.calls:
            raise RuntimeError(
                "Simulator.run made no phuav.sim.loop.run_block_* call: "
                "not the compiled-loop path this benchmark measures"
            )


def arrays(x):
    """The distinct numpy arrays in x (an array, or nested tuples such as Batch, Params)."""
    out, seen = [], set()

    def walk(a):
        if isinstance(a, np.ndarray):
            if id(a) not in seen:
                seen.add(id(a))
                out.append(a)
        elif isinstance(a, tuple):
            for b in a:
                walk(b)

    walk(x)
    return out


def kernel_args(block_args):
    """``K.advance_serial``'s arguments from a ``run_block`` call's, as the loop builds
    them for a tick's physics: the same state and parameter arrays, the tick's rotor
    commands ``bt.Yr[:, YR.w_cmd]`` made contiguous, the controller's stage input record
    ``bt.inp[:, 1]`` (the tick's reference and sensed wrench) as a contiguous copy, and
    h, nsub and the flags from the loop's settings ``gp``."""
    b = dict(zip(_BLOCK, block_args))
    bt, pr, gp = b["bt"], b["pr"], b["gp"]
    law = K.Law(
        b["fns"],
        pr.p,
        bt.x,
        np.ascontiguousarray(bt.inp[:, 1]),
        bool(gp[L.G.stage] > 0.5),
        bool(gp[L.G.ideal] > 0.5),
        bool(gp[L.G.energy] > 0.5),
    )
    src = {
        "body": K.Body(bt.H, bt.P, bt.wr, bt.acc),
        "plant": K.Plant(pr.veh, pr.rot, pr.env),
        "drive": K.Drive(bt.held, np.ascontiguousarray(bt.Yr[:, L.YR.w_cmd])),
        "law": law,
        "h": float(gp[L.G.h]),
        "nsub": int(gp[L.G.nsub]),
        "status": bt.status,
        "contact": bt.contact,
    }
    return [src[k] for k in _ARGS]


def mutable(args):
    """The arrays the kernel writes (the Body's, status, contact), in a fixed order."""
    return [*args[BODY], args[STATUS], args[CONTACT]]


def snapshot(args):
    """Copies of the arrays the kernel writes, to start every repeat from."""
    return [a.copy() for a in mutable(args)]


def capture(sim, H0, T0, ticks):
    """(kernel arguments, snapshot) at controller tick ``ticks`` of ``sim.run``."""
    with LoopSpy(capture=True) as spy:
        sim.run(sim.timing.control_dt * ticks, H0=H0, T0=T0, record="summary")
    spy.check()
    args = kernel_args(spy.args)
    return args, snapshot(args)


def with_state(args, snap, nsub):
    """The arguments with the snapshot's state restored in place and ``nsub`` steps."""
    for a, s in zip(mutable(args), snap):
        a[...] = s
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


def _repeat(x, n):
    """x (an array or a named tuple of them; anything else as is) n times along axis 0."""
    if isinstance(x, np.ndarray):
        return np.ascontiguousarray(np.repeat(x, n, axis=0))
    if isinstance(x, tuple) and hasattr(x, "_fields") and not isinstance(x, K.Law):
        return type(x)(*(_repeat(a, n) for a in x))
    if isinstance(x, K.Law):  # fns and the flags are shared by the batch
        return x._replace(p=_repeat(x.p, n), x=_repeat(x.x, n), inp=_repeat(x.inp, n))
    return x


def batch(args, snap, n):
    """The same vehicle n times, positions and momenta spread by ~1 mm, 1e-3."""
    rng = np.random.default_rng(0)
    a = [_repeat(x, n) for x in args]
    s = [np.ascontiguousarray(np.repeat(x, n, axis=0)) for x in snap]
    s[0][:, :3, 3] += rng.normal(0.0, 1e-3, (n, 3))
    s[1] += rng.normal(0.0, 1e-3, s[1].shape)
    for dst, src in zip(mutable(a), s):
        dst[...] = src
    return a, s


def fresh(args, snap, nsub):
    """The arguments with fresh copies of the snapshot's state and ``nsub`` steps."""
    a = list(args)
    c = [x.copy() for x in snap]
    a[BODY] = K.Body(*c[:4])
    a[STATUS], a[CONTACT] = c[4], c[5]
    a[NSUB] = nsub
    return a


def us_per_step(fn, args, snap, nsub, steps):
    """Fastest µs per vehicle-step over repeats of `steps` steps from the captured state."""
    n = args[BODY].H.shape[0]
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
    """States after `calls` kernel calls, for --save/--check."""
    a = fresh(args, snap, args[NSUB] or 10)
    for _ in range(calls):
        K.advance_serial(*a)
    return [x.copy() for x in mutable(a)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", type=Path, help="store the end states of every case")
    ap.add_argument("--check", type=Path, help="compare the end states with a --save file")
    ap.add_argument("--quick", action="store_true", help="fewer steps per timing")
    opt = ap.parse_args()
    steps1, stepsN = (1000, 20) if opt.quick else (2000, 50)
    rows, notes, states = [], [], {}
    # called as the loop calls it, without numba's typing of every argument at every
    # call (the input record array alone takes ~0.16 ms to type, as much as 150 steps)
    fn = L.Bound(K.advance_serial)
    for label, scenario, ideal, tick in CASES:
        args, snap = case_args(scenario, ideal, tick)
        big = batch(args, snap, 1000)
        states[label + " N=1"] = run_fixed(args, snap)
        states[label + " N=7"] = run_fixed(*batch(args, snap, 7))
        rows.append(
            [
                label,
                f"{us_per_step(fn, args, snap, 10, steps1):.3f}",
                f"{us_per_step(fn, args, snap, 1000, steps1):.3f}",
                f"{us_per_step(fn, *big, 10, stepsN):.3f}",
            ]
        )
        al = allocations(fn, args, snap)
        if al is not None:
            notes.append(
                f"{label}: {al[0]:.2f} NRT heap allocations per physics step "
                f"(+{al[1]} per kernel call, N = 1)"
            )
    print("physics kernel alone: µs per vehicle and physics step (physics_dt = 1 ms)\n")
    table(["case", "serial N=1 nsub=10", "nsub=1000", "N=1000 nsub=10"], rows, left=1)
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
