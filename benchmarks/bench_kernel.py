"""The compiled physics alone: µs per physics step and heap allocations per step.

``python benchmarks/bench_kernel.py`` times ``phuav._kernel.advance_serial`` and
``advance_parallel`` on the arrays ``Simulator.run`` packs for four states (free
flight and pushing the wall, each with real and ideal actuation), for one vehicle
and for a batch of 1000 (the same state, slightly spread), with ``nsub`` = 10 (one
100 Hz tick at 1 ms) and 1000 steps per kernel call.  Figures are the fastest of
several repeats (the least disturbed by other processes).

``--save FILE`` / ``--check FILE`` store or compare the states after a fixed run of
kernel calls for every case (bit-for-bit, else the largest relative difference):
run ``--save`` before an optimisation and ``--check`` after it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_step import MUTABLE, NSUB, STATUS, KernelSpy, allocations, make_sim, table  # noqa: E402

from phuav import _kernel as K  # noqa: E402

REPEATS = 7
#: (label, scenario, ideal, tick at which the arguments are captured)
CASES = [
    ("free flight, real", "free-flight", False, 50),
    ("free flight, ideal", "free-flight", True, 50),
    ("wall contact, real", "wall-push", False, 4000),  # t = 40 s: pushing the wall
    ("wall contact, ideal", "wall-push", True, 4000),
]


def capture(scenario, ideal, tick):
    """The kernel's arguments and mutable state at controller tick ``tick``."""
    import dataclasses
    import warnings

    from phuav.schema import build, load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if scenario == "free-flight":
            sim, H0, T0 = make_sim(ideal=ideal)
        else:
            sim, H0, T0 = build(load_scenario(scenario, ideal=ideal))
    sim = dataclasses.replace(sim, parallel=False)
    spy = KernelSpy(False)
    real, seen = spy.fn, []

    def grab(*a):
        if len(seen) == tick:
            seen.append((a, [a[i].copy() for i in MUTABLE]))
        elif len(seen) < tick:
            seen.append(None)
        real(*a)

    setattr(K, spy.name, grab)
    try:
        sim.run(sim.timing.control_dt * (tick + 1), H0=H0, T0=T0)
    finally:
        setattr(K, spy.name, real)
    args, snap = seen[tick]
    return list(args), snap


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
        args, snap = capture(scenario, ideal, tick)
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
    print("µs per vehicle and physics step (physics_dt = 1 ms)\n")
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
