"""Command line: ``phuav run | list | show | limits``.

Errors a user can cause (a typo in a scenario, a missing file, a bad gain)
print one line and exit with status 2; ``--debug`` shows the traceback.  A run
that diverges saves what it logged, says why, and exits with status 3.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

__all__ = ["main"]


def _parser(sweep: bool = True) -> argparse.ArgumentParser:
    """The command-line parser; ``sweep=False`` leaves out the arguments of
    ``phuav sweep`` (and the import of :mod:`phuav.app.sweep`) when they cannot be
    needed."""
    p = argparse.ArgumentParser(
        prog="phuav",
        description="Port-Hamiltonian passivity-based control on SE(3) of a fully-actuated "
        "hexarotor (Rashad, Califano, Stramigioli, RA-L 2019): simulator and experiments.",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="run a scenario (built-in name or a .toml file)")
    r.add_argument("scenario", help="built-in name (see `phuav list`) or path to a .toml file")
    r.add_argument("--out", default=None, help="output folder (default out/NAME)")
    r.add_argument("--duration", type=float, default=None, help="override the duration (s)")
    r.add_argument(
        "--ideal",
        action="store_true",
        help="ideal actuation: continuous law, no motor lag, no limits",
    )
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a scenario field, e.g. controller.K_t=[20,20,20]",
    )
    r.add_argument("--seed", type=int, default=None, help="override the seed")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--animate",
        action="store_true",
        help="also write a 3D animation: animation.gif, and animation.mp4 with the video extra",
    )
    r.add_argument(
        "--mcap", action="store_true", help="also write DIR/bag, a ROS 2 bag (MCAP; the ros extra)"
    )
    r.add_argument("--parquet", action="store_true", help="also write log.parquet")
    r.add_argument("--mat", action="store_true", help="also write a MATLAB log.mat")

    rep = sub.add_parser("report", help="write a self-contained HTML page of a run's folder")
    rep.add_argument("dir", help="a folder written by `phuav run`")

    sw = sub.add_parser("sweep", help="run N perturbed copies of a scenario (Monte Carlo)")
    if sweep:
        from phuav.app.sweep import add_sweep_arguments

        add_sweep_arguments(sw)

    doc = sub.add_parser("doctor", help="versions, the numba cache, threads, Chromium")
    doc.add_argument("--compile", action="store_true",
                     help="compile (or load) phuav's kernels now, and time it")  # fmt: skip

    sub.add_parser("list", help="list the built-in scenarios")
    s = sub.add_parser("show", help="print a built-in scenario's TOML, for copying")
    s.add_argument("name")

    from phuav.model.betax import BETAX  # plain numbers, no imports

    li = sub.add_parser("limits", help="actuator limits: largest hover roll and push force")
    li.add_argument("--out", default=None, help="folder for the trade-off plot")
    li.add_argument("--idle", type=float, default=None, help="idle thrust (N)")
    li.add_argument("--alpha", type=float, default=BETAX["alpha_deg"], help="cant angle α* (deg)")

    ex = sub.add_parser("export", help="a run's folder as a ROS 2 bag (MCAP), for Foxglove")
    ex.add_argument("dir", help="the run's folder (log.csv, metadata.json)")
    ex.add_argument("--format", choices=["mcap"], default="mcap", help="rosbag2 in MCAP storage")
    ex.add_argument("--out", default=None, help="the bag's folder (default DIR/bag)")
    ex.add_argument("--every", type=int, default=1, help="keep every k-th sample (default 1)")

    px = sub.add_parser("px4", help="PX4: an airframe file for a phuav vehicle")
    pxs = px.add_subparsers(dest="px4_cmd", required=True, metavar="{airframe}")
    af = pxs.add_parser("airframe", help="PX4 control-allocation parameters, to stdout")
    af.add_argument(
        "--vehicle",
        default="wall-push",
        metavar="SCENARIO",
        help="the [vehicle] of a built-in scenario or a .toml file (default wall-push)",
    )
    af.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a vehicle field, e.g. --set vehicle.alpha_deg=40",
    )
    af.add_argument("--name", default=None, help="the airframe's @name (default: the scenario's)")
    return p


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    return _main(_parser(sweep="sweep" in argv).parse_args(argv))


def console() -> None:
    """The ``phuav`` command: :func:`main`, then exit with its status.

    When no other thread is running, the process ends at once after the
    ``atexit`` handlers have run and stdout and stderr are flushed, skipping
    the interpreter's teardown of every imported module (~0.2 s once numba,
    pandas and pyarrow are loaded); every file phuav wrote is closed by then.
    Otherwise (or if a flush fails: a closed pipe) it exits the ordinary way.
    """
    rc = main()
    _exit_now(rc)
    sys.exit(rc)


def _main(args) -> int:
    try:
        return _dispatch(args)
    except KeyboardInterrupt:
        print("phuav: interrupted", file=sys.stderr)
        return 130
    # ModuleNotFoundError: an extra's one line; MemoryError: a refused log size
    except (ValueError, TypeError, OSError, ModuleNotFoundError, MemoryError) as e:
        if args.debug:
            raise
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"phuav: error: {msg}", file=sys.stderr)
        return 2


def _exit_now(rc: int) -> None:
    """``os._exit(rc)`` after the atexit handlers and a flush, if nothing else runs."""
    import atexit
    import os
    import threading

    if threading.active_count() > 1 or not hasattr(atexit, "_run_exitfuncs"):
        return
    atexit._run_exitfuncs()
    try:
        for f in (sys.stdout, sys.stderr):
            if f is not None:
                f.flush()
    except (OSError, ValueError):
        return
    os._exit(rc)


def _dispatch(args) -> int:
    if args.cmd == "list":
        from phuav.app.schema import builtin_names, load_scenario

        for n in builtin_names():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sc = load_scenario(n)
            print(f"{n:16s} {sc.description}")
        return 0
    if args.cmd == "doctor":
        return _doctor(args)
    if args.cmd == "show":
        from phuav.app.schema import builtin_text

        print(builtin_text(args.name), end="")
        return 0
    if args.cmd == "limits":
        return _limits(args)
    if args.cmd == "export":
        return _export(args)
    if args.cmd == "px4":
        from phuav.app.schema import build_vehicle, load_scenario
        from phuav.bridges.px4 import airframe_text

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the controller's warnings: not about the airframe
            sc = load_scenario(args.vehicle, args.set)
        print(airframe_text(build_vehicle(sc), name=args.name or sc.name), end="")
        return 0
    if args.cmd == "report":
        from phuav.app.report import write_report

        print(f"wrote {write_report(args.dir)}")
        return 0
    if args.cmd == "sweep":
        from phuav.app.sweep import run_sweep_cli

        return run_sweep_cli(args)
    return _run(args)


def _cache_state():
    from phuav._jit import cache_state  # imports numba: only when a command needs it

    return cache_state()


#: Kernels in a warm cache after a run of a built-in scenario (fewer: still cold).
WARM_KERNELS = 20
COMPILE_NOTICE = "compiling phuav's kernels, once per install and version: about 30 s"


def _warm_up(sc) -> float:
    """Compile (or load) the kernels a run of ``sc`` needs, by running two of its
    ticks; returns the seconds it took."""
    from phuav.app.schema import build

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        short = sc.model_copy(update={"duration": 2.0 / sc.timing.control_rate})
        sim, H0, T0 = build(short)
        sim.run(short.duration, H0=H0, T0=T0)
    return time.perf_counter() - t0


def _doctor(args) -> int:
    import os
    import shutil

    import numba

    from phuav.sim.results import provenance

    p = provenance()
    d, n = _cache_state()
    print(f"phuav {p['phuav_version']}  python {p['python']}  numpy {p['numpy']}  "
          f"numba {p['numba']}")  # fmt: skip
    commit = p["git_commit"]
    print(f"checkout: {commit + (' (dirty)' if p['git_dirty'] else '') if commit else 'none'}")
    print(f"platform: {p['platform']}")
    c = p["cpu"]
    print(f"cpu: {c['model']} (numba compiles for {c['numba_target']}: "
          f"{c['simd'] or 'features unknown'}; another CPU can round differently)")  # fmt: skip
    print(f"numba cache: {d} ({n} compiled kernels: "
          f"{'warm' if n >= WARM_KERNELS else 'cold, the next run compiles them'})")  # fmt: skip
    print(f"numba threads: {numba.get_num_threads()} (of {os.cpu_count()} CPUs; "
          "NUMBA_NUM_THREADS sets it)")  # fmt: skip
    chromium = next((shutil.which(c) for c in ("chromium", "chromium-browser", "google-chrome")
                     if shutil.which(c)), None)  # fmt: skip
    print(f"Chromium (the report tests render pages in it; reports do not need it): "
          f"{chromium or 'not found'}")  # fmt: skip
    if args.compile:
        from phuav.app.schema import load_scenario

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = load_scenario("wall-push")
        cold = n < WARM_KERNELS
        if cold:
            print(f"{COMPILE_NOTICE}...")
        t = _warm_up(sc)
        print(f"kernels: {'compiled' if cold else 'loaded from the cache'} in {t:.1f} s")
    return 0


def _export(args) -> int:
    import json

    d = Path(args.dir)
    log, meta = d / "log.csv", d / "metadata.json"
    if not (log.is_file() and meta.is_file()):
        raise FileNotFoundError(f"{d}: no log.csv and metadata.json there (a folder of phuav run)")
    import pandas as pd

    from phuav.bridges.ros import write_mcap

    out = Path(args.out) if args.out else d / "bag"
    m = json.loads(meta.read_text())
    from phuav.sim.results import check_files

    check_files(d, m)  # a bag only from a log that belongs to its metadata
    write_mcap(pd.read_csv(log), m, out, every=args.every)
    files = sorted(out.glob("*.mcap"))
    print(f"wrote {out} (rosbag2 in MCAP storage; open {files[0] if files else out} in Foxglove)")
    return 0


def _limits(args) -> int:
    from phuav.control import limits
    from phuav.model.vehicle import Hexarotor

    veh = Hexarotor.betax(thrust_min=args.idle, alpha_deg=args.alpha)
    print(limits.format_report(veh))
    if args.out:
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        fig = limits.plot_limits()
        fig.savefig(d / "limits.png", dpi=110)
        print(f"wrote {d / 'limits.png'}")
    return 0


def _run(args) -> int:
    t_start = time.perf_counter()
    cold = _cache_state()[1] < WARM_KERNELS  # before anything compiles
    if cold and not args.quiet:
        print(f"phuav: {COMPILE_NOTICE} on a laptop (see `phuav doctor`)...", file=sys.stderr)
    from phuav.app.schema import build, load_scenario

    overrides = list(args.set)
    if args.duration is not None:
        overrides.append(f"duration={args.duration!r}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.ideal:
        overrides.append("ideal=true")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = load_scenario(args.scenario, overrides)
        sim, H0, T0 = build(sc)
    # each warning once, one line; --quiet silences them (they are kept in metadata.json)
    said = list(dict.fromkeys(str(w.message).strip().splitlines()[0] for w in caught))
    if not args.quiet:
        for m in said:
            print(f"phuav: warning: {m}", file=sys.stderr)
    # the ideal run has its own default folder: it must not replace the realistic one
    default = Path("out") / (f"{sc.name}-ideal" if sc.ideal else sc.name)
    out = Path(args.out) if args.out else default
    _check_out(out)  # before the run: not after minutes of simulation
    _note_replaced_run(out, args.quiet)
    if cold:
        _warm_up(sc)
        if not args.quiet:
            print(f"phuav: compiled in {time.perf_counter() - t_start:.1f} s (not counted in "
                  "the run's wall-clock)", file=sys.stderr)  # fmt: skip
    show = not args.quiet and sys.stderr.isatty()
    t0 = time.perf_counter()
    res = _run_with_progress(sim, sc, H0, T0, show)
    wall = time.perf_counter() - t0
    res.meta["scenario_name"] = sc.name
    res.meta["scenario"] = sc.model_dump(mode="json")  # as phuav.run does: figures read it
    res.meta["warnings"] = said
    if sc.paper.notes or sc.paper.compare:
        from phuav.app.paper import record

        record(res, sc)
    res.save(out, parquet=args.parquet, mat=args.mat)
    if not args.no_plots:
        from phuav.app.plotting import save_figures

        save_figures(res, out, kind=sc.name)
    if args.mcap:
        import shutil

        from phuav.bridges.ros import write_mcap

        if (out / "bag").is_dir():
            shutil.rmtree(out / "bag")  # the run replaces its folder's bag with the rest
        write_mcap(res.to_pandas(), res.meta, out / "bag")
    animated = _animate(res, out, args.quiet) if args.animate else []
    _print_summary(res, sc, out, wall, plots=not args.no_plots, animated=animated, mcap=args.mcap)
    return 0 if res.ok else 3


def _animate(res, out: Path, quiet: bool) -> list[str]:
    """animation.gif, and animation.mp4 with the video extra, from one rendering,
    with a progress bar; returns the names written."""
    from phuav.app.animation import animate, mp4_available

    paths = [out / "animation.gif"] + ([out / "animation.mp4"] if mp4_available() else [])
    if not quiet:
        names = " and ".join(str(p) for p in paths)
        print(f"phuav: rendering {names} (up to 300 frames, about 20 s)...", file=sys.stderr)
        if not mp4_available():
            print('phuav: note: no MP4 without the video extra (pip install "phuav[video]")',
                  file=sys.stderr)  # fmt: skip
    if quiet or not sys.stderr.isatty():
        animate(res, paths)
    else:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(TextColumn("[bold]rendering"), BarColumn(),
                      TextColumn("{task.completed:.0f}/{task.total:.0f} frames"),
                      TimeRemainingColumn(), transient=True) as prog:  # fmt: skip
            task = prog.add_task("frames", total=1)  # the frame count comes with frame 1
            animate(res, paths, progress=lambda j, n: prog.update(task, completed=j, total=n))
    return [p.name for p in paths]


def _check_out(out: Path) -> None:
    """Refuse an output folder that cannot be written, in one line."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} is a file, not a folder; give a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".phuav-write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as e:
        why = e.strerror or e
        raise OSError(f"--out {out} cannot be written ({why}); pick another folder") from None


def _note_replaced_run(out: Path, quiet: bool) -> None:
    """Say so when ``out`` already holds a run, which this one replaces."""
    meta = out / "metadata.json"
    if quiet or not meta.is_file():
        return
    import json

    try:
        m = json.loads(meta.read_text())
        what = f"{m.get('scenario_name', '?')}, seed {m.get('seed', '?')}"
        when = m.get("provenance", {}).get("created", "")
    except (OSError, ValueError):
        what, when = "unreadable metadata", ""
    print(f"phuav: note: replacing the run in {out} ({what}{', ' + when if when else ''})",
          file=sys.stderr)  # fmt: skip


def _run_with_progress(sim, sc, H0, T0, show):
    if not show:
        return sim.run(sc.duration, H0=H0, T0=T0)
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.0f}/{task.total:.0f} s"),
        TimeRemainingColumn(),
        transient=True,
    ) as prog:
        task = prog.add_task(sc.name, total=sc.duration)
        last = [0.0]

        def tick(t):
            if t - last[0] >= 0.5 or t >= sc.duration:
                prog.update(task, completed=t)
                last[0] = t

        return sim.run(sc.duration, H0=H0, T0=T0, progress=tick)


def _print_summary(res, sc, out, wall, plots=True, animated=(), mcap=False):
    from rich.console import Console
    from rich.table import Table

    s = res.summary()
    con = Console(highlight=False)
    tab = Table(
        title=f"{sc.name} ({'ideal' if sc.ideal else 'realistic'} actuation)", show_header=False
    )
    tab.add_row("ended", s["reason"])
    t_move = s.get("settling_from_s", 0.0)
    settle = _fmt(s["settling_time_s"], "s")
    if t_move > 0 and res.t[-1] < t_move:
        settle = f"does not apply: the set-point moves until t = {t_move:g} s"
    elif t_move > 0:  # a moving set-point: settling counts from its last move
        settle += f" after the last set-point move (t = {t_move:g} s)"
    tab.add_row("settling time", settle)
    tab.add_row(
        "max / final position error",
        f"{s['max_position_error_m']:.3f} / {s['final_position_error_m']:.4f} m",
    )
    tab.add_row("max attitude error", f"{s['max_attitude_error_deg']:.2f} deg")
    if sc.environment.wall is not None:
        tab.add_row("max contact force", f"{s['max_force_normal_N']:.2f} N")
    tab.add_row(
        "time saturated per rotor", ", ".join(f"{x:.1f}" for x in s["time_saturated_s"]) + " s"
    )
    if "energy_balance_residual_J" in s:
        tab.add_row(
            "energy-balance residual",
            f"{s['energy_balance_residual_J']:.2e} J "
            f"({s['energy_balance_relative']:.1e} of max H_cl)",
        )
    tab.add_row("wall-clock", f"{wall:.2f} s")
    con.print(tab)
    n = res.meta.get("n_rotors", 6)
    if sc.environment.wall is not None:
        df = res.to_pandas()  # pandas only when needed: it is slow to import
        fmax = df["force_normal"].max()
        i = int(df["force_normal"].to_numpy().argmax())
        low = [k + 1 for k in range(n) if df[f"sat_low_{k + 1}"].iloc[max(i - 50, 0) :].any()]
        con.print(
            f"max normal force {fmax:.2f} N (measured {df['force_measured'].max():.2f} N); "
            f"rotors at the lower limit: {low or 'none'}"
        )
    w = sc.environment.wall
    if w is not None and w.until is not None and res.t[-1] >= w.until:
        from phuav.sim.results import contact_loss_metrics

        # the tip in Ψ_B, as Hexarotor.betax places it (the CoM offset moves Ψ_B)
        r_E = [sc.vehicle.ee_control_point - sc.vehicle.com_offset[0],
               -sc.vehicle.com_offset[1], -sc.vehicle.com_offset[2]]  # fmt: skip
        c = contact_loss_metrics(res, w.until, w.point, w.normal, r_E)
        tank = " (tank on)" if sc.controller.tank.enabled else " (no tank)"
        con.print(
            f"contact loss at t = {w.until:g} s{tank}: the spring held "
            f"{c['spring_energy_before_J']:.2f} J; after it peak speed "
            f"{c['peak_speed_after_m_s']:.2f} m/s, peak kinetic energy "
            f"{c['peak_kinetic_energy_after_J']:.2f} J, tip overshoot past the lost wall "
            f"{c['overshoot_past_wall_m']:.3f} m"
        )
    paper = res.meta.get("paper", {})
    if paper.get("compare"):
        ptab = Table(title="paper vs simulation", title_justify="left", show_lines=False)
        for col in ("quantity", "paper", "simulation"):
            ptab.add_column(col, overflow="fold")
        for row in paper["compare"]:
            ptab.add_row(row["quantity"], row["paper"], row["simulation"])
        con.print(ptab)
    if sc.paper.notes:
        con.print(f"paper: {sc.paper.notes}")
    extra = (["figures"] if plots else []) + list(animated) + (["bag/"] if mcap else [])
    con.print(f"wrote {out}/log.csv, metadata.json" + (f" and {', '.join(extra)}" if extra else ""))
    if not res.ok:
        con.print(
            f"[red]run diverged: {res.reason()}[/red]; the log up to that point is in {out}. "
            "Check the gains, the controller's mass and the thrust limits (`phuav limits`)."
        )


def _fmt(x, unit):
    return "not settled" if not math.isfinite(x) else f"{x:.2f} {unit}"


if __name__ == "__main__":  # pragma: no cover
    console()
