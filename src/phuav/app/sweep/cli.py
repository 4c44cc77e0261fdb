"""``phuav sweep``: its arguments and the command (the parser needs only numpy)."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from phuav.app.sweep.run import SweepInterrupted, run_sweep
from phuav.app.sweep.summary import summary_text

__all__ = ["add_sweep_arguments", "run_sweep_cli"]

_EPILOG = """\
distributions (--vary FIELD=SPEC, repeatable):
  FIELD=LOW:HIGH              uniform (integers LOW..HIGH for an integer field)
  FIELD=normal:MEAN:STD       normal
  FIELD=loguniform:LOW:HIGH   log-uniform, 0 < LOW
  FIELD=choice:A,B,C          one of the values (TOML syntax: 0.01, true, body)
  FIELD=scale:LOW:HIGH        the scenario's value times a uniform factor; for a
                              vector/matrix (vehicle.J, controller.K_d) one factor
                              multiplies every entry
  FIELD[k]=...                entry k of a vector, e.g. environment.wind.mean[1]=-0.5:0.5

Run i draws from numpy default_rng([SEED, i]), so the rows do not depend on
--workers, --chunk or --scheduler.  Finished chunks are saved in OUT/parts at once;
rerun the same command after an interruption to finish only the missing runs.
A run is 'converged' when it finished within 5 cm and 2 deg of its set-point.

example:
  phuav sweep wall-push --n 100 --duration 40 --vary vehicle.mass=1.6:1.9 \\
      --vary controller.K_d=scale:0.8:1.2 --out out/wall-push-sweep
"""


def add_sweep_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``phuav sweep`` arguments to an (sub)parser; returns it."""
    parser.description = (
        "Run N copies of a scenario with sampled inputs (Monte Carlo), locally on all cores "
        "or on a Dask cluster; one row per run in OUT/results.parquet."
    )
    parser.epilog = _EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("scenario", help="built-in name (see `phuav list`) or a .toml file")
    parser.add_argument("--n", type=int, required=True, help="number of runs")
    parser.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="FIELD=SPEC",
        help="a sampled field, e.g. vehicle.mass=1.6:1.9 (forms below)",
    )
    parser.add_argument("--seed", type=int, default=0, help="the sweep's seed (default 0)")
    parser.add_argument(
        "--out", default=None, help="output folder (default out/NAME-sweep); rerun to resume"
    )
    parser.add_argument("--duration", type=float, default=None, help="override the duration (s)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="fix a field for every run, e.g. controller.mass=1.73",
    )
    parser.add_argument(
        "--scheduler", default=None, metavar="tcp://HOST:PORT", help="run on a Dask cluster"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: all cores)"
    )
    parser.add_argument("--chunk", type=int, default=None, help="runs per task (default: auto)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--no-plot", action="store_true", help="skip summary.png")
    return parser


def run_sweep_cli(args: argparse.Namespace) -> int:
    """``phuav sweep``: run the sweep the parsed ``args`` describe; 0 on success."""
    out = args.out
    if out is None:
        stem = Path(str(args.scenario)).stem if str(args.scenario).endswith(".toml") else None
        out = Path("out") / f"{stem or args.scenario}-sweep"
    seen: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None):
        if str(message) not in seen:  # once, as it happens (before the runs start)
            seen.add(str(message))
            print(f"phuav: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        try:
            df = run_sweep(
                args.scenario,
                args.n,
                list(args.vary),
                seed=args.seed,
                out=out,
                overrides=list(args.set),
                duration=args.duration,
                scheduler=args.scheduler,
                workers=args.workers,
                chunk=args.chunk,
                progress=not args.quiet,
                plot=not args.no_plot,
            )
        except SweepInterrupted as e:  # its one line says what is saved
            print(f"phuav: {e}", file=sys.stderr)
            return 130
    print(summary_text(df))
    if not args.no_plot:
        print(f"  wrote {Path(out) / 'summary.png'}")
    return 0
