"""Throughput of one tree of phuav against another, for before/after comparisons.

    PYTHONPATH=/path/to/other/tree/src python benchmarks/ab_throughput.py free-flight 10 1
    python benchmarks/ab_throughput.py free-flight 0.5 1000

runs SCENARIO for DURATION seconds with N vehicles (``record="summary"``; N > 1 in one
parallel batch) seven times after a warm-up and prints the best, in vehicle-steps/s:
one vehicle timed by the process's CPU time (less disturbed by a shared VM), a batch by
wall-clock.  It imports the scenario API of the open-core layout (``phuav.app.schema``)
or of the flat one before it (``phuav.schema``), so the same script measures both; run
the trees alternately, several rounds, and compare medians (benchmarks/RESULTS.md).
"""

from __future__ import annotations

import dataclasses
import sys
import time
import warnings

import phuav

try:
    from phuav.app.schema import build, load_scenario
except ImportError:  # the flat layout before the open-core redesign
    from phuav.schema import build, load_scenario


def main(scenario: str, duration: float, n: int) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim, H0, T0 = build(load_scenario(scenario))
        if n > 1:
            sim = dataclasses.replace(sim, n=n, parallel=True)
        sim.run(0.05, H0=H0, T0=T0, record="summary")  # compile or load, warm up
        clock = time.process_time if n == 1 else time.perf_counter
        best = float("inf")
        for _ in range(7):
            t0 = clock()
            sim.run(duration, H0=H0, T0=T0, record="summary")
            best = min(best, clock() - t0)
    steps = round(duration / sim.timing.control_dt) * sim.timing.substeps * n
    return steps / best


if __name__ == "__main__":
    scen, dur, N = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    rate = main(scen, dur, N)
    print(f"{phuav.__file__} {scen} N={N}: {rate / 1e6:.3f} M vehicle-steps/s")
