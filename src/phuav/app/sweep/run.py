"""``run_sweep``: check everything, run the missing run ids, combine the parts."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from phuav.app.sweep.dask import NoWorkersError, _check_dask, _execute_dask
from phuav.app.sweep.job import _Job
from phuav.app.sweep.parts import (
    _FORMAT,
    _atomic_parquet,
    _ordered,
    _prepare_dir,
    _read_parts,
    _write_part,
    fingerprint,
)
from phuav.app.sweep.runner import _chunks, _execute_local, _usable_cpus
from phuav.app.sweep.spec import _as_distributions, _parse_value, _resolve
from phuav.app.sweep.summary import plot_summary

__all__ = ["SweepInterrupted", "run_sweep"]

#: Environment variable of the tests' fault injection (see ``run_sweep``).
PAUSE_ENV = "PHUAV_SWEEP_PAUSE_AFTER_PARTS"


class SweepInterrupted(KeyboardInterrupt):
    """A sweep was interrupted; what finished is saved and a rerun resumes it."""

    def __init__(self, message: str, *, done: int, n: int, out: Path):
        super().__init__(message)
        self.done, self.n, self.out = done, n, out


def _normalise_overrides(overrides) -> list[tuple[str, Any]]:
    if overrides is None:
        return []
    if isinstance(overrides, dict):
        return [(str(k), v) for k, v in overrides.items()]
    if isinstance(overrides, str):
        overrides = [overrides]
    items = []
    for o in overrides:
        if not isinstance(o, str) or "=" not in o:
            raise ValueError(f"override {o!r} must look like field.path=value (as --set)")
        k, v = o.split("=", 1)
        items.append((k.strip(), _parse_value(v.strip())))
    return items


def _source(scenario) -> tuple[str, str | None, str, str]:
    """(source for load_scenario, file text or None, sha256, label for sweep.json)."""
    from phuav.app.schema import scenario_source

    src = str(scenario)
    text, p = scenario_source(src)  # a ScenarioError names a missing file or suggests a name
    sha = hashlib.sha256(text.encode()).hexdigest()
    if p is not None:
        return str(p.resolve()), text, sha, str(p.resolve())
    return src, None, sha, src


def _positive_int(value, name: str, flag: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a whole number >= 1 ({flag}); got {value!r}")
    return int(value)


def run_sweep(
    scenario: str | Path,
    n: int,
    vary=None,
    *,
    seed: int = 0,
    out: str | Path,
    overrides=None,
    duration: float | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    chunk: int | None = None,
    progress: bool = True,
    plot: bool = True,
):
    """Run ``n`` copies of a scenario with sampled inputs; return the table of outcomes.

    Parameters
    ----------
    scenario : a built-in name (``"wall-push"``) or a path to a TOML scenario.
    n : number of runs (run ids 0..n-1).
    vary : the sampled fields: a mapping ``{"vehicle.mass": "1.6:1.9",
        "controller.K_d": "scale:0.8:1.2"}`` (a spec may also be a tuple
        ``(LOW, HIGH)`` or a list of choices) or a list of ``"FIELD=SPEC"``
        strings as on the command line; see :mod:`phuav.app.sweep` for the
        forms.  None or empty: every run differs only by its simulation seed.
    seed : the sweep's seed; run i draws from ``default_rng([seed, i])``.
    out : folder for ``sweep.json``, ``parts/``, ``results.parquet`` and
        ``summary.png``; rerunning into it resumes.
    overrides : fixed changes to the scenario for every run, a mapping
        ``{"sensing.latency": 0.02}`` or ``"field=value"`` strings (``--set``).
    duration : override the scenario's duration (s).
    scheduler : a Dask scheduler address ``"tcp://HOST:PORT"``; None runs locally.
    workers : local worker processes (default: the usable cores; 1 runs in
        this process).  Ignored with a scheduler.
    chunk : runs per task (default: about four tasks per worker, at most 50
        runs).  A chunk is the unit that is saved, and lost on an interruption.
    progress : show a progress bar on stderr when it is a terminal.
    plot : write ``summary.png``.

    Returns
    -------
    pandas.DataFrame
        One row per run sorted by ``run_id`` (columns in the module
        docstring).  ``df.attrs`` holds ``executed`` (runs computed by this
        call; 0 when everything was already done), ``wall_time_s``,
        ``runs_per_s``, ``workers``, ``n``, ``scenario``, ``out``.

    Raises
    ------
    ValueError
        for an unknown field (with a suggestion), a bad distribution, an
        invalid end of a range, or an ``out`` folder that holds a different sweep.
    DaskMissingError
        when ``scheduler`` is given and Dask is not installed.
    SweepInterrupted
        on Ctrl-C; finished chunks are saved and the same call resumes.
    """
    from phuav.app.schema import ScenarioError, build, load_scenario

    n = _positive_int(n, "n (the number of runs)", "--n")
    if n is None:
        raise ValueError("n (the number of runs) is required (--n)")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a whole number >= 0 (--seed); got {seed!r}")
    seed = int(seed)
    workers = _positive_int(workers, "workers", "--workers")
    chunk = _positive_int(chunk, "chunk", "--chunk")
    if scheduler is not None:
        if not isinstance(scheduler, str) or "://" not in scheduler:
            raise ValueError(
                "scheduler must be a Dask scheduler address like tcp://HOST:PORT; "
                f"got {scheduler!r}"
            )
        _check_dask()
    if duration is not None and not (
        isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0
    ):
        raise ValueError(f"duration must be a positive number of seconds; got {duration!r}")
    dists = _as_distributions(vary)
    source, text, sha, label = _source(scenario)
    base_ov = _normalise_overrides(overrides)
    if duration is not None:
        base_ov.append(("duration", float(duration)))

    # --- check everything before running anything
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        base = load_scenario(source, dict(base_ov))
    dists = [_resolve(d, base) for d in dists]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for d in dists:
            for v in d.edges():
                ov: dict = {}
                d.apply(v, ov)
                try:  # validated and built: the vehicle's and controller's checks too
                    build(load_scenario(source, {**dict(base_ov), **ov}))
                except (ScenarioError, ValueError) as e:
                    what = "factor" if d.kind == "scale" else "value"
                    msg = str(e).split(": ", 1)[-1]
                    raise ValueError(
                        f"--vary {d.spec}: the {what} {v!r} gives an invalid scenario: {msg}"
                    ) from None
    base_sim = build(load_scenario(source, dict(base_ov)))  # its warnings reach the caller
    job = _Job(source, text, sha, tuple(base_ov), tuple(dists), seed)
    identity = json.loads(
        json.dumps(
            {
                "format": _FORMAT,
                "scenario": label,
                "scenario_sha256": sha,
                "n": n,
                "seed": seed,
                "vary": [d.spec for d in dists],
                "overrides": [[k, v] for k, v in base_ov],
            },
            default=str,
        )
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _one_sweep_at_a_time(out):
        return _run_locked(out, identity, job, n, dists, workers, chunk, scheduler, base,
                           base_sim, progress, plot)  # fmt: skip


def _run_locked(out, identity, job, n, dists, workers, chunk, scheduler, base, base_sim,
                progress, plot):  # fmt: skip
    """The rest of :func:`run_sweep`, with the folder's lock held."""
    _prepare_dir(out, identity)
    sweep = fingerprint(identity)
    parts = out / "parts"
    inputs = [d.key for d in dists]

    done_df = _read_parts(parts, n, sweep)
    done = set() if done_df is None else set(int(i) for i in done_df["run_id"])
    todo = [i for i in range(n) if i not in done]
    if workers is None:
        workers = _usable_cpus()
    workers = max(1, min(workers, len(todo) or 1))
    if chunk is None and scheduler is None:
        chunk = max(1, min(50, math.ceil(len(todo) / (4 * workers)))) if todo else 1

    executed = 0
    t0 = time.perf_counter()
    if todo:
        _warm(base, base_sim)  # also fills numba's disk cache for workers on this machine
        show = progress and sys.stderr.isatty()
        bar = _Bar(show, f"{base.name} sweep", n, len(done))
        lock = threading.Lock()
        # Fault injection for the interruption tests: after writing this many
        # parts the parent waits (interruptibly), so a signal sent then finds an
        # exact number of parts saved however fast or loaded the machine is.
        pause_after = int(os.environ.get(PAUSE_ENV, "0") or 0)
        written = 0

        def on_done(rows):
            nonlocal executed, written
            with lock:
                _write_part(parts, rows, inputs, sweep)
                executed += len(rows)
                written += 1
                bar.advance(len(rows))
            if pause_after and written == pause_after:
                time.sleep(300)

        try:
            if scheduler is None:
                _execute_local(job, _chunks(todo, chunk), workers, on_done, bar.start)
            else:
                bar.start()
                _execute_dask(job, todo, scheduler, chunk, on_done)
        except NoWorkersError as e:
            bar.stop()
            raise ValueError(
                f"{e}: the sweep stopped; {len(done) + executed} of {n} runs are saved in "
                f"{parts}; start workers and run the same command again"
            ) from None
        except KeyboardInterrupt:
            bar.stop()
            saved = len(done) + executed
            raise SweepInterrupted(
                f"sweep interrupted: {saved} of {n} runs are saved in {parts}; "
                "run the same command again to finish the rest",
                done=saved,
                n=n,
                out=out,
            ) from None
        finally:
            bar.stop()
    wall = time.perf_counter() - t0

    df = _read_parts(parts, n, sweep)
    if df is None or len(df) != n or not np.array_equal(df["run_id"].to_numpy(), np.arange(n)):
        have = 0 if df is None else len(df)
        raise RuntimeError(f"the sweep in {out} has {have} of {n} runs after running; rerun it")
    df = _ordered(df, inputs)
    _atomic_parquet(df, out / "results.parquet")
    if plot:
        scaled = [d.key for d in dists if d.kind == "scale"]
        plot_summary(df, inputs, out / "summary.png", title=f"{base.name}: {n} runs", scaled=scaled)
    df.attrs.update(
        executed=executed,
        wall_time_s=wall,
        runs_per_s=executed / wall if executed and wall > 0 else float("nan"),
        workers="dask" if scheduler else workers,
        n=n,
        scenario=base.name,
        out=str(out),
    )
    return df


@contextlib.contextmanager
def _one_sweep_at_a_time(out: Path):
    """Hold ``out/.sweep.lock`` (a POSIX record lock, ``lockf``: released when the
    process dies and, unlike ``flock``, not inherited by forked workers, so an
    orphaned worker cannot keep it) for the sweep: a second sweep into the same
    folder is refused, in one line, instead of mixing its rows into the first one's."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    f = open(out / ".sweep.lock", "a+")
    try:
        try:
            fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            who = f.read().strip() or "another process"
            raise ValueError(
                f"another sweep is running in {out} ({who}); wait for it to finish or "
                "choose another --out"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()}")
        f.flush()
        yield
    finally:
        f.close()


def _warm(sc, built) -> None:
    """Compile (or load from numba's cache) the kernel once, before workers fork."""
    sim, H0, T0 = built
    sim.run(min(sc.duration, 2.0 / sc.timing.control_rate), H0=H0, T0=T0)


class _Bar:
    """A rich progress bar on stderr, or nothing."""

    def __init__(self, show: bool, label: str, total: int, completed: int):
        self.show, self.label, self.total, self.completed = show, label, total, completed
        self._p = None

    def start(self):
        if not self.show or self._p is not None:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._p = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("runs"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        self._p.start()
        self._task = self._p.add_task(self.label, total=self.total, completed=self.completed)

    def advance(self, k: int):
        if self._p is not None:
            self._p.advance(self._task, k)

    def stop(self):
        if self._p is not None:
            self._p.stop()
            self._p = None
