"""Robustness of EB-PBC to model uncertainty: Monte-Carlo sweeps of the paper's experiments.

The paper (Section VII) claims that the controller is robust to uncertainties
and to the actuator limits: pushing a wall to the force limit and hovering at
the largest roll do not destabilise it.  This script perturbs what the
controller does not know and counts the runs that stay stable:

- the true mass (1.68-1.78 kg: the authors' own configurations say 1.70-1.77)
  while the controller compensates gravity with the nominal 1.73 kg
  (``controller.mass`` is fixed);
- the inertia (every entry of J times 0.8-1.2);
- the wind (the mean along y; a light gust for the wall push, which has none);
- the latency of the pose estimate (0, 10 or 20 ms: whole control periods).

Stable means: the run finished (no divergence) and the vehicle did not tip
over (final attitude error below 45 deg); for the wall push the end-effector is
still pressing on the wall at the end (> 5 N), for the tilted hover the vehicle
is not lost (never more than 3 m from its set-point).  "Held" is stricter: the
pose at the end is within 15 deg (wall push) or 5 deg (tilted hover) of the
set-point.  "Converged" is the sweep's own criterion (within 5 cm and 2 deg at
the end), which a push into a wall never meets by design.  The stable fraction
is also broken down by latency, the perturbation that matters most here.

Defaults are quick (8 runs of 30 s per experiment, timelines compressed into
30 s; well under a minute on two cores)::

    python examples/robustness_study.py
    python examples/robustness_study.py --n 200 --full        # the paper's timelines
    python examples/robustness_study.py --scheduler tcp://HOST:8786 --n 1000 --full

Results go to ``out/robustness/NAME-...`` (``results.parquet``,
``summary.png``); rerunning the same command resumes an interrupted study.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from _check import check  # examples/_check.py: an exception, not assert

from phuav import AssumptionWarning
from phuav.app.sweep import run_sweep

#: what the controller does not know, shared by both experiments
UNCERTAINTY = {
    "vehicle.mass": "1.68:1.78",
    "vehicle.J": "scale:0.8:1.2",
    "sensing.latency": "choice:0.0,0.01,0.02",
}
NOMINAL = {"controller.mass": 1.73}


def wall_push(duration: float, full: bool) -> tuple[dict, dict]:
    """Overrides and perturbations of the wall push (timeline compressed unless ``full``)."""
    ov = dict(NOMINAL)
    if not full:
        # approach, touch, then push 0.85 m past the wall (10.2 N asked, ~9.6 N possible)
        # and hold for the last third of the run: tests/test_experiments.py, compressed
        f = duration / 40.0
        ov["reference.keyframes"] = [
            {"t": 0.0, "position": [0.5, 0.0, 1.5]},
            {"t": 6.0 * f, "position": [1.0, 0.0, 1.5]},
            {"t": 8.0 * f, "position": [1.0, 0.0, 1.5]},
            {"t": 25.0 * f, "position": [1.85, 0.0, 1.5]},
        ]
        ov["duration"] = duration
    ov["environment.wind.gust_std"] = 0.1  # the scenario has no wind: add a light one
    vary = {**UNCERTAINTY, "environment.wind.mean[1]": "-0.5:0.5"}
    return ov, vary


def tilted_hover(duration: float, full: bool) -> tuple[dict, dict]:
    """Overrides and perturbations of the tilted hover (0 -> 15 -> 25 deg of roll)."""
    ov = dict(NOMINAL)
    if not full:
        f = duration / 90.0
        ov["reference.keyframes"] = [
            {"t": 0.0, "position": [0.0, 0.0, 1.5], "rpy_deg": [0.0, 0.0, 0.0]},
            {"t": 10.0 * f, "position": [0.0, 0.0, 1.5], "rpy_deg": [15.0, 0.0, 0.0]},
            {"t": 30.0 * f, "position": [0.0, 0.0, 1.5], "rpy_deg": [25.0, 0.0, 0.0]},
        ]
        ov["duration"] = duration
    # the scenario's wind is 0.3 m/s along -y: from calm to 0.5 m/s
    vary = {**UNCERTAINTY, "environment.wind.mean[1]": "-0.5:0.0"}
    return ov, vary


def stable(df, name: str):
    """Runs that did not diverge, did not tip over, and kept contact / were not lost."""
    ok = (df["status"] == "finished") & (df["final_attitude_error_deg"] < 45.0)
    if name == "wall-push":
        return ok & (df["final_force_normal_N"] > 5.0)
    return ok & (df["max_position_error_m"] < 3.0)


def held(df, name: str):
    """Stable runs that also end close to the set-point's attitude."""
    tol = 15.0 if name == "wall-push" else 5.0
    return stable(df, name) & (df["final_attitude_error_deg"] < tol)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=8, help="runs per experiment (default 8)")
    p.add_argument(
        "--duration", type=float, default=30.0, help="s per run, compressed timeline (default 30)"
    )
    p.add_argument("--full", action="store_true", help="the paper's full timelines (160 s, 220 s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    p.add_argument("--scheduler", default=None, help="a Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--out", default="out/robustness")
    p.add_argument(
        "--only", choices=["wall-push", "tilted-hover"], default=None, help="one experiment"
    )
    args = p.parse_args(argv)

    t0 = time.perf_counter()
    results = {}
    for name, setup in (("wall-push", wall_push), ("tilted-hover", tilted_hover)):
        if args.only and name != args.only:
            continue
        ov, vary = setup(args.duration, args.full)
        tag = "full" if args.full else f"d{args.duration:g}"
        out = Path(args.out) / f"{name}-n{args.n}-{tag}-s{args.seed}"
        print(f"{name}: {args.n} runs, varying {', '.join(vary)} -> {out}", flush=True)
        with warnings.catch_warnings():
            # the paper's K_o has equal co-stiffnesses (Assumption 1); not the subject here
            warnings.simplefilter("ignore", AssumptionWarning)
            df = run_sweep(
                name,
                args.n,
                vary,
                seed=args.seed,
                out=out,
                overrides=ov,
                scheduler=args.scheduler,
                workers=args.workers,
            )
        # every run is there once, and every draw was a valid scenario
        check(df["run_id"].tolist() == list(range(args.n)), "every run is there once")
        check(not df["status"].isin(["invalid", "error"]).any(), f"valid draws: {df['reason']}")
        results[name] = df

    print(f"\n{'experiment':14s} {'runs':>5s} {'stable':>8s} {'held':>8s} {'converged':>10s}")
    for name, df in results.items():
        print(
            f"{name:14s} {len(df):5d} {100 * stable(df, name).mean():7.1f}% "
            f"{100 * held(df, name).mean():7.1f}% {100 * df['converged'].mean():9.1f}%"
        )
    print("\nstable fraction by pose-estimate latency:")
    for name, df in results.items():
        by = stable(df, name).groupby(df["sensing.latency"]).agg(["mean", "size"])
        cells = [
            f"{1000 * lat:.0f} ms: {100 * m:.0f}% of {int(k)}" for lat, (m, k) in by.iterrows()
        ]
        print(f"  {name:14s} " + ", ".join(cells))
    for name, df in results.items():
        bad = df[~stable(df, name)]
        if len(bad):
            print(f"\n{name}: runs that were not stable")
            cols = ["run_id", *[c for c in df.columns if "." in c], "status"]
            cols += ["final_attitude_error_deg", "max_position_error_m", "final_force_normal_N"]
            print(bad[cols].to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    print(
        f"\n{time.perf_counter() - t0:.1f} s in all.  The paper: 'the nonlinear saturation of "
        "the motor inputs did not destabilize the system' (Section VII)."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
