"""phuav's speed and scale on this machine, in one table (``make bench``).

``python benchmarks/bench_all.py`` measures, in one run, and prints one table with the
machine it ran on (and writes it to ``benchmarks/RESULTS.md``):

1. one vehicle, in free flight (``free-flight``) and pushing a wall (``wall-push``: its
   wall, sensing noise, latency and force sensor, started in contact with the tip
   set-point held 0.5 m inside the wall, a steady ~6 N push): physics steps/s of the
   physics kernel alone (``phuav.sim.kernel.advance_serial``) and of ``Simulator.run`` at
   the real 100 Hz controller rate, the whole call and its compiled loop alone;
2. batches: vehicle-steps/s of one ``Simulator(..., n=N, parallel=True).run(...,
   record="summary")`` call, the whole call and its compiled loop alone, with the
   call's Python time outside the loop (setup, between blocks, Result);
3. memory per vehicle at N = 100,000 (and 10,000): peak RSS growth of a fresh process
   (``resource.getrusage``), next to the ``nbytes`` of the arrays the compiled loop is
   given (state, statistics, log, a block's noise draws);
4. the whole-process wall time of ``phuav run free-flight --duration 60 --no-plots``
   (numba cache warm, and cold: an empty ``NUMBA_CACHE_DIR``) against RotorPy's 60 s
   hover step response (``benchmarks/rotorpy_hover.py``, rotorpy 3.0.0 in its own venv,
   ``benchmarks/.rotorpy-venv``, created with ``python3 -m venv`` and pip on first use),
   each after one warm-up run and with Python's bytecode cache on (any
   ``PYTHONDONTWRITEBYTECODE`` is removed from both processes' environment);
5. sweep throughput: runs/s of ``run_sweep("free-flight", ...)`` with 2 local worker
   processes and on a loopback Dask ``LocalCluster`` with 2 single-threaded workers;
6. the Gymnasium vector environments (``gymnasium.make_vec("phuav/Hover-v0" or
   "phuav/WallPush-v0", num_envs=1000, action=...)``, both action modes) stepped with
   random actions (``action_space.sample()``, autoresets included): environment steps/s
   (one step = one 100 Hz controller tick of one vehicle), the same in physics
   vehicle-steps/s (10 RKMK4 steps of 1 ms per environment step: the unit of section 2),
   and the share of the compiled ``Session.step`` in it (timed by a spy during those
   steps; the column "compiled loop only" is the rate that share alone would give).

Asserts nothing.  Figures are medians of the repeats given in the table, after a warm-up
(compile or load numba's cache).  Every benchmark scenario (built-in EB-PBC, set-point
known in advance, no Python environment) runs compiled end to end: ``Simulator.run``
packs the arrays, then calls ``phuav.sim.loop.run_block_serial``/``run_block_parallel``
once per block of many controller ticks, then builds the Result.  Since the open-core
redesign these two are plain Python drivers, ``(k0, k1, refs, noise, bt, pr, fns, gp,
lg)``, around one compiled ``_run_block`` that calls the controller's compiled functions
through function pointers; ``run_block_parallel`` splits the vehicles over
``numba.get_num_threads()`` threads (a thread pool) instead of numba's ``prange``.  A spy
(``bench_kernel.LoopSpy``) stands in for both during a run and times each call (a nested
``run_block_serial`` inside ``run_block_parallel``, as at N = 1, counts once).  Hence the
two kinds of "compiled" figure:

- "compiled loop": the time inside the ``run_block_*`` calls, i.e. the whole closed loop
  at every tick: set-point, estimator (noise, latency), EB-PBC law, allocation, wall
  sensor, gusts, running statistics and energy balance, log, and the physics (and the
  drivers' own few microseconds of Python per call: argument kinds, thread pool);
- "kernel only": ``phuav.sim.kernel.advance_serial(body, plant, drive, law, h, nsub,
  status, contact)``, the physics alone (RKMK4 steps with motor lag, wall and wind; the
  controller's compiled law at every stage, as in a run), timed on arguments built from
  a ``run_block`` call's arrays after a short run (the state, the last tick's rotor
  commands ``bt.Yr[:, YR.w_cmd]``, held inputs and stage input record ``bt.inp[:, 1]``),
  each repeat restarting from a copy of that state, ``nsub`` steps per call, called as a
  user would, through numba's dispatcher (which types the named tuples at every call);
  the details give the same calls through ``phuav.sim.loop.Bound`` (the loop's own way
  to call compiled code without that typing).  ``advance_parallel`` no longer exists.

"Py/tick" is the run's time outside the compiled loop (setup, noise draws between
blocks, Result) per controller tick; "setup" is the time before the first ``run_block``
call (packing the batch), "Result" the time after the last.  ``--quick`` is a smoke
test (small N, one repeat, no cold run) and writes no RESULTS.md.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import gc
import io
import json
import logging
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_kernel import LoopSpy, arrays, capture, time_kernel  # noqa: E402

from phuav.app.schema import build, load_scenario  # noqa: E402
from phuav.sim import kernel as K  # noqa: E402
from phuav.sim import loop as L  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
ROTORPY = "rotorpy==3.0.0"
ROTORPY_VENV = HERE / ".rotorpy-venv"
ROTORPY_SCRIPT = HERE / "rotorpy_hover.py"
GB = 2.0e9  # the memory budget for N = 100,000, in bytes
#: the wall-push scenario started in contact: the tip 0.6 mm into the wall (k = 1e4 N/m:
#: ~6 N) and its set-point held 0.5 m inside (K_t = 12 N/m: ~6 N), so it pushes throughout
WALL = {
    "reference__keyframes": [{"t": 0.0, "position": [1.5, 0.0, 1.5]}],
    "initial__position": [0.5006, 0.0, 1.5],
}
TARGETS = {
    "ratio": 10.0,  # x faster than RotorPy, whole process
    "single": 50_000.0,  # single-vehicle physics steps/s
    "batch10k": 2.0e6,  # vehicle-steps/s at N = 10,000
    "gym": 1.0e6,  # vehicle-steps/s of the Gymnasium vector form at N = 1000
}


# ------------------------------------------------------------------ helpers
def log(msg):
    print(msg, file=sys.stderr, flush=True)


def make_sim(scenario="free-flight", n=None, parallel=False, **overrides):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scenarios' AssumptionWarning on K_o
        over = WALL if scenario == "wall" else {}
        sim, H0, T0 = build(load_scenario("wall-push" if over else scenario, **over, **overrides))
    return dataclasses.replace(sim, n=n, parallel=parallel), H0, T0


def time_run(sim, H0, T0, duration, repeats, record="summary"):
    """Median (by total) of repeats of sim.run(duration): dict of seconds and ticks.

    "loop" is the time inside ``phuav.sim.loop.run_block_*`` (the compiled closed loop);
    "ticks" the physics ticks run (the run's last tick steps nothing).
    """
    rows = []
    for _ in range(repeats):
        with LoopSpy() as spy:
            t0 = time.perf_counter()
            res = sim.run(duration, H0=H0, T0=T0, record=record)
            t1 = time.perf_counter()
        spy.check()
        if not res.ok:
            log(f"  warning: a run diverged ({res.reason()})")
        total = t1 - t0
        rows.append(
            {
                "total": total,
                "loop": spy.t,
                "setup": spy.first - t0,
                "between": spy.last - spy.first - spy.t,
                "finish": t1 - spy.last,
                "py_tick": (total - spy.t) / spy.ticks,
                "ticks": spy.ticks,
                "blocks": spy.calls,
                "kind": spy.kind.removeprefix("run_block_"),
                "steps": spy.ticks * sim.timing.substeps,
            }
        )
    rows.sort(key=lambda r: r["total"])
    return rows[len(rows) // 2]


def rate(x, unit="steps/s"):
    if not np.isfinite(x):
        return "-"
    if x >= 1e6:
        return f"{x / 1e6:.2f} M {unit}"
    return f"{x / 1e3:.1f} k {unit}" if x >= 1e3 else f"{x:.2f} {unit}"


def med(xs):
    """Median of the finite values (nan if none)."""
    xs = [x for x in xs if np.isfinite(x)]
    return float(np.median(xs)) if xs else float("nan")


def cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def mem_total():
    try:
        m = re.search(r"MemTotal:\s+(\d+) kB", Path("/proc/meminfo").read_text())
        return f"{int(m.group(1)) / 2**20:.1f} GiB"
    except (OSError, AttributeError):
        return "?"


def git_rev():
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "src"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        return rev + (" (src modified)" if dirty else "") if rev else "?"
    except OSError:
        return "?"


def cpu_sample():
    """(wall s, all CPUs' busy s, steal s, this process's and its waited children's CPU s)."""
    own = sum(
        r.ru_utime + r.ru_stime
        for r in (
            resource.getrusage(resource.RUSAGE_SELF),
            resource.getrusage(resource.RUSAGE_CHILDREN),
        )
    )
    try:
        v = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return time.perf_counter(), None, None, own
    hz = os.sysconf("SC_CLK_TCK")
    busy = (v[0] + v[1] + v[2] + v[5] + v[6]) / hz  # user nice system irq softirq
    return time.perf_counter(), busy, (v[7] / hz if len(v) > 7 else 0.0), own


def other_load(a, b):
    """Average CPU cores used by other processes between two cpu_sample()s (None: unknown)."""
    if a[1] is None or b[1] is None or b[0] <= a[0]:
        return None, None
    dt = b[0] - a[0]
    return max(0.0, (b[1] - a[1]) - (b[3] - a[3])) / dt, (b[2] - a[2]) / dt


def machine_info():
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return [
        ("date", datetime.datetime.now().astimezone().isoformat(timespec="seconds")),
        ("platform", platform.platform()),
        ("CPU", cpu_model()),
        ("cores", f"{os.cpu_count()} logical, {usable} usable"),
        ("memory", mem_total()),
        ("python", platform.python_version()),
        ("numpy / numba", f"{np.__version__} / {numba.__version__}"),
        ("numba threads", f"{numba.get_num_threads()}"),
        ("phuav commit", git_rev()),
    ]


def md_table(head, rows):
    cells = [head] + [[str(c) for c in r] for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(head))]
    out = ["| " + " | ".join(c.ljust(x) for c, x in zip(cells[0], w)) + " |"]
    out.append("|" + "|".join("-" * (x + 2) for x in w) + "|")
    out += ["| " + " | ".join(c.ljust(x) for c, x in zip(r, w)) + " |" for r in cells[1:]]
    return "\n".join(out)


class Bench:
    """Collects the table's rows and the figures the targets are checked against."""

    HEAD = ["#", "measurement", "case", "result", "compiled loop only", "details", "repeats"]

    def __init__(self, quick):
        self.quick = quick
        self.rows = []
        self.fig = {}
        self.notes = []
        self.load = {}

    def row(self, sec, what, case, result, loop="-", details="", repeats=""):
        self.rows.append([sec, what, case, result, loop, details, repeats])

    def section(self, sec, title, fn):
        log(f"[{sec}/6] {title} ...")
        a = cpu_sample()
        try:
            fn()
        except Exception as e:  # a benchmark reports, it does not stop
            self.row(sec, title, "failed", "-", details=f"{type(e).__name__}: {e}")
        b = cpu_sample()
        self.load[sec] = other_load(a, b)
        other, steal = self.load[sec]
        busy = "" if other is None else f", other processes {other:.2f} cores, steal {steal:.2f}"
        log(f"      {b[0] - a[0]:.0f} s{busy}")

    # -------------------------------------------------------------- 1. one vehicle
    def single(self):
        reps = 1 if self.quick else 5
        for label, scen in (("free flight", "free-flight"), ("wall contact", "wall")):
            sim, H0, T0 = make_sim(scen)
            args, snap = capture(sim, H0, T0, 3)  # the state at tick 3
            bound = L.Bound(K.advance_serial)  # the loop's call without per-call typing
            for nsub, what in ((10, "one 100 Hz tick per call"), (1000, "1 s per call")):
                t, steps = time_kernel(K.advance_serial, args, snap, nsub)
                tb, _ = time_kernel(bound, args, snap, nsub)
                self.row(
                    1,
                    "1 vehicle, physics kernel only (sim.kernel.advance_serial)",
                    f"{label}, nsub = {nsub} ({what}), rotor commands held",
                    rate(steps / t),
                    details=f"{t / steps * 1e6:.2f} us/step; physics alone, no controller tick"
                    + ("; with one Python call per 10 steps" if nsub == 10 else "")
                    + f"; through loop.Bound {rate(steps / tb)} ({tb / steps * 1e6:.2f} us/step)",
                    repeats=f"median of 5 x {steps} steps",
                )
                self.fig[f"kernel {label} {nsub}"] = steps / t
                self.fig[f"kernel bound {label} {nsub}"] = steps / tb
            dur = 2.0
            time_run(sim, H0, T0, 0.05, 1, "full")  # warm-up
            r = time_run(sim, H0, T0, dur, reps, "full")
            rs = r["steps"] / r["total"]
            self.fig[f"run {label}"] = rs
            self.fig[f"loop {label}"] = r["steps"] / r["loop"]
            self.row(
                1,
                "1 vehicle, Simulator.run, 100 Hz control",
                f"{label}, {dur:g} s simulated, record=full",
                rate(rs),
                rate(r["steps"] / r["loop"]),
                f"{r['total'] / r['steps'] * 1e6:.2f} us/step; compiled loop "
                f"(run_block_{r['kind']}, {r['blocks']} call(s)) "
                f"{100 * r['loop'] / r['total']:.0f} %; "
                f"Py outside it {r['py_tick'] * 1e6:.1f} us/tick "
                f"(setup {r['setup'] * 1e3:.2f} ms, Result {r['finish'] * 1e3:.2f} ms)",
                f"median of {reps}",
            )

    # -------------------------------------------------------------- 2. batches
    def batches(self):
        plan = {1: (2.0, 5), 100: (0.5, 5), 1000: (0.2, 5), 10000: (0.2, 5), 100000: (0.05, 3)}
        if self.quick:
            plan = {1: (0.5, 1), 100: (0.1, 1), 1000: (0.05, 1), 10000: (0.02, 1)}
        cases = [("free flight", "free-flight", N, *plan[N]) for N in plan]
        if 10000 in plan:
            # the wall-push scenario as it starts: wall, force sensor and every sensing
            # noise and latency on, the tip not yet touching (the "full model" at its
            # cheapest contact state), then pushing (contact resolved by substeps)
            cases.append(
                (
                    "wall present, all noise, before contact",
                    "wall-push",
                    10000,
                    plan[10000][0],
                    min(3, plan[10000][1]),
                )
            )
            cases.append(
                ("wall contact", "wall", 10000, plan[10000][0] / 2, min(3, plan[10000][1]))
            )
        for label, scen, N, dur, reps in cases:
            sim, H0, T0 = make_sim(scen, n=N, parallel=True)
            # warm-up: load the compiled loop, start numba's threads
            w = dataclasses.replace(sim, n=min(N, 1000))
            w.run(2 * sim.timing.control_dt, H0=H0, T0=T0, record="summary")
            r = time_run(sim, H0, T0, dur, reps)
            vs = N * r["steps"]
            run_rate, loop_rate = vs / r["total"], vs / r["loop"]
            self.fig[f"batch {label} {N}"] = (run_rate, loop_rate)
            self.row(
                2,
                f"batch N = {N:,}, Simulator.run parallel",
                f"{label}, {dur:g} s ({r['ticks']} ticks), record=summary",
                rate(run_rate, "veh-steps/s"),
                rate(loop_rate, "veh-steps/s"),
                f"compiled loop (run_block_{r['kind']}, {r['blocks']} call(s)) "
                f"{100 * r['loop'] / r['total']:.0f} % of {r['total']:.3f} s; "
                f"Py outside it: setup {r['setup']:.3f} s, between blocks "
                f"{r['between']:.3f} s, Result {r['finish']:.3f} s",
                f"median of {reps}",
            )

    # -------------------------------------------------------------- 3. memory
    def memory(self):
        plan = [(10000, 0.05), (100000, 0.02)] if not self.quick else [(10000, 0.02)]
        for N, dur in plan:
            p = subprocess.run(
                [sys.executable, __file__, "--memory-probe", str(N), str(dur)],
                capture_output=True,
                text=True,
                cwd=ROOT,
            )
            if p.returncode != 0:
                tail = (p.stderr.strip().splitlines() or ["?"])[-1]
                self.row(3, f"memory N = {N:,}", "probe failed", "-", details=tail)
                continue
            m = json.loads(p.stdout.strip().splitlines()[-1])
            per = m["growth_kb"] * 1024 / N
            fits = m["peak_kb"] * 1024 < GB
            self.fig[f"memory {N}"] = (per, m["peak_kb"] * 1024, fits)
            self.row(
                3,
                f"memory N = {N:,}, record=summary",
                f"free flight, {dur:g} s, fresh process",
                f"{per / 1024:.2f} KiB/vehicle (peak RSS growth)",
                "-",
                f"peak RSS ({m['how']}): {m['base_kb'] / 1024:.0f} MiB after warm-up -> "
                f"{m['peak_kb'] / 1024:.0f} MiB process peak; nbytes of the compiled "
                f"loop's arrays {m['nbytes'] / N:.0f} B/vehicle"
                + (f"; fits in 2 GB: {'yes' if fits else 'NO'}" if N >= 100000 else ""),
                "1 run",
            )

    # -------------------------------------------------------------- 4. CLI vs RotorPy
    def rotorpy_python(self):
        """The RotorPy venv's python, creating the venv and installing rotorpy if needed."""
        py = ROTORPY_VENV / "bin" / "python"
        check = [
            str(py),
            "-c",
            "import importlib.metadata as m, rotorpy; print(m.version('rotorpy'))",
        ]
        want = ROTORPY.split("==")[1]
        if py.exists():
            p = subprocess.run(check, capture_output=True, text=True)
            if p.returncode == 0 and p.stdout.strip() == want:
                return py, None
        base = shutil.which("python3") or sys.executable
        log(f"      installing {ROTORPY} into {ROTORPY_VENV} (python3 -m venv + pip, once)")
        try:
            if not py.exists():
                subprocess.run([base, "-m", "venv", str(ROTORPY_VENV)], check=True, timeout=300)
            pip = [str(py), "-m", "pip", "install", "--quiet", ROTORPY]
            p = subprocess.run(pip, capture_output=True, text=True, timeout=900)
            if p.returncode != 0:
                tail = (p.stderr.strip().splitlines() or ["?"])[-1]
                return None, f"pip install {ROTORPY} failed: {tail}"
            p = subprocess.run(check, capture_output=True, text=True)
            if p.returncode != 0 or p.stdout.strip() != want:
                return None, f"{ROTORPY} does not import in {ROTORPY_VENV}"
        except (OSError, subprocess.SubprocessError) as e:
            return None, f"could not create {ROTORPY_VENV}: {type(e).__name__}: {e}"
        self.notes.append(f"installed {ROTORPY} into {ROTORPY_VENV.relative_to(ROOT)}")
        return py, None

    def cli(self):
        reps = 1 if self.quick else 3
        exe = Path(sys.executable).with_name("phuav")
        cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "phuav.app.cli"]

        # both programs run as a user's shell would start them: with Python's bytecode
        # cache (a PYTHONDONTWRITEBYTECODE in this environment would make every start
        # recompile every imported module from source, for phuav and RotorPy alike)
        user_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}

        def timed(c, env=None):
            t0 = time.perf_counter()
            p = subprocess.run(c, env=env or user_env, capture_output=True, text=True, cwd=ROOT)
            return time.perf_counter() - t0, p

        with tempfile.TemporaryDirectory() as tmp:
            args = ["run", "free-flight", "--duration", "60", "--no-plots", "--out", f"{tmp}/o"]
            phuav_cmd = "phuav run free-flight --duration 60 --no-plots --out <tmp>"
            timed(cmd + args)  # warm-up: fills the default numba cache if needed
            warm, insim = [], []
            for _ in range(reps):
                t, p = timed(cmd + args)
                warm.append(t)
                m = re.search(r"wall-clock\D*([\d.]+) s", p.stdout)
                insim.append(float(m.group(1)) if m else float("nan"))
                if p.returncode:
                    log(f"  warning: phuav run exited {p.returncode}: {p.stderr[-300:]}")
            self.fig["phuav warm"] = med(warm)
            self.row(
                4,
                "whole process, numba cache warm",
                phuav_cmd,
                f"{med(warm):.2f} s",
                "-",
                f"of which in Simulator.run {med(insim):.2f} s (as printed); "
                f"all: {', '.join(f'{x:.2f}' for x in warm)} s",
                f"median of {reps}",
            )
            if not self.quick:
                env = dict(user_env, NUMBA_CACHE_DIR=str(Path(tmp) / "numba-cache"))
                t, p = timed(cmd + args, env)
                self.fig["phuav cold"] = t
                self.row(
                    4,
                    "whole process, numba cache cold",
                    phuav_cmd + " (empty NUMBA_CACHE_DIR)",
                    f"{t:.2f} s",
                    "-",
                    f"numba compiles everything first; exit {p.returncode}",
                    "1 run",
                )

        py, why = self.rotorpy_python()
        if py is None:
            self.row(4, "RotorPy 3.0.0 hover, 60 s", "skipped", "-", details=why)
            self.fig["rotorpy skipped"] = why
            return
        rp = []
        out = ""
        timed([str(py), str(ROTORPY_SCRIPT), "1"])  # warm-up, as for phuav (bytecode caches)
        for _ in range(reps):
            t, p = timed([str(py), str(ROTORPY_SCRIPT), "60"])
            if p.returncode:
                tail = (p.stderr.strip().splitlines() or ["?"])[-1]
                self.row(4, "RotorPy 3.0.0 hover, 60 s", "failed", "-", details=tail)
                self.fig["rotorpy skipped"] = f"rotorpy_hover.py failed: {tail}"
                return
            rp.append(t)
            out = p.stdout.strip().splitlines()[-1]
        m = re.search(r"in ([\d.]+) s \((\d+) steps\)", out)
        self.fig["rotorpy"] = med(rp)
        self.row(
            4,
            "whole process, RotorPy 3.0.0",
            f"{ROTORPY_VENV.name}/bin/python benchmarks/{ROTORPY_SCRIPT.name} 60",
            f"{med(rp):.2f} s",
            "-",
            (
                f"of which in Environment.run {float(m.group(1)):.2f} s, {m.group(2)} steps; "
                if m
                else ""
            )
            + f"all: {', '.join(f'{x:.2f}' for x in rp)} s",
            f"median of {reps}",
        )
        ratio = med(rp) / self.fig["phuav warm"]
        self.fig["ratio"] = ratio
        cold = self.fig.get("phuav cold")
        self.row(
            4,
            "RotorPy / phuav, whole process",
            "60 s simulated each",
            f"phuav {ratio:.1f}x faster (warm)",
            "-",
            (f"cold cache: {med(rp) / cold:.2f}x; " if cold else "")
            + "phuav: hexarotor, EB-PBC, 1 ms RKMK4 steps; RotorPy: quadrotor, SE3 control, "
            "RK45 per 10 ms step; both 100 Hz control",
            "",
        )

    # -------------------------------------------------------------- 5. sweeps
    def sweeps(self):
        from phuav.app.sweep import run_sweep

        n, dur, reps = (8, 1.0, 1) if self.quick else (40, 5.0, 3)
        kw = dict(
            vary={"vehicle.mass": "1.6:1.9"}, seed=0, duration=dur, progress=False, plot=False
        )
        case = f"free-flight, n = {n}, {dur:g} s each, vary vehicle.mass"

        def go(tmp, tag, **extra):
            out = []
            for i in range(reps):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    t0 = time.perf_counter()
                    df = run_sweep("free-flight", n, out=Path(tmp) / f"{tag}{i}", **kw, **extra)
                    t = time.perf_counter() - t0
                out.append((n / t, df.attrs["runs_per_s"]))
            return out

        with tempfile.TemporaryDirectory() as tmp:
            # local first: with a Dask cluster's threads in this process the pool cannot fork
            loc = go(tmp, "local", workers=2)
            self.fig["sweep local"] = med([x[0] for x in loc])
            self.row(
                5,
                "sweep, local ProcessPool, workers=2",
                case,
                f"{med([x[0] for x in loc]):.2f} runs/s",
                "-",
                f"whole run_sweep call (pool start, parquet parts, results.parquet); "
                f"its own runs_per_s {med([x[1] for x in loc]):.2f}",
                f"median of {reps}",
            )
            try:
                from dask.distributed import LocalCluster
            except ImportError as e:
                self.row(5, "sweep, Dask LocalCluster", "skipped", "-", details=str(e))
                return
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "port 8787 in use": its HTTP server moves
                cluster = LocalCluster(
                    n_workers=2,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            addr = cluster.scheduler_address
            start = time.perf_counter() - t0
            try:
                dk = go(tmp, "dask", scheduler=addr)
            finally:
                with contextlib.redirect_stderr(io.StringIO()):
                    cluster.close()
            self.fig["sweep dask"] = med([x[0] for x in dk])
            self.row(
                5,
                "sweep, Dask LocalCluster, 2 workers x 1 thread",
                case + ", loopback",
                f"{med([x[0] for x in dk]):.2f} runs/s",
                "-",
                f"whole run_sweep call; its own runs_per_s {med([x[1] for x in dk]):.2f}; "
                f"first sweep (workers load the compiled loop) {dk[0][0]:.2f} runs/s; "
                f"cluster start {start:.1f} s, not counted; scheduler {addr}",
                f"median of {reps}",
            )

    # -------------------------------------------------------------- 6. Gymnasium
    def gym(self):
        try:
            import gymnasium as gym

            import phuav.gym  # noqa: F401
        except ModuleNotFoundError as e:
            self.row(6, "Gymnasium vector env", "skipped", "-", details=str(e))
            return
        N = 100 if self.quick else 1000
        n_steps, reps = (20, 1) if self.quick else (100, 5)
        for env_id in ("phuav/Hover-v0", "phuav/WallPush-v0"):
            for action in ("wrench", "residual"):
                envs = gym.make_vec(env_id, num_envs=N, action=action)
                envs.reset(seed=0)
                envs.action_space.seed(0)
                sess = envs.unwrapped.session
                nsub = envs.unwrapped.task.timing.substeps
                for _ in range(10):  # warm-up: the compiled loop, the kinds of the arrays
                    envs.step(envs.action_space.sample())
                env_t, sess_t, ends = [], [], 0
                spent = [0.0]
                real_step = sess.step

                def timed_step(n=1, real_step=real_step, spent=spent):  # a spy: the compiled step
                    t = time.perf_counter()
                    real_step(n)
                    spent[0] += time.perf_counter() - t

                sess.step = timed_step
                for _ in range(reps):
                    acts = [envs.action_space.sample() for _ in range(n_steps)]
                    spent[0] = 0.0
                    t0 = time.perf_counter()
                    for a in acts:
                        _, _, term, trunc, _ = envs.step(a)
                        ends += int(term.sum() + trunc.sum())
                    env_t.append(time.perf_counter() - t0)
                    sess_t.append(spent[0])
                envs.close()
                er = N * n_steps / med(env_t)
                sr = N * n_steps / med(sess_t)
                self.fig[f"gym {env_id} {action}"] = er * nsub
                self.row(
                    6,
                    f"Gymnasium vector env, N = {N:,}",
                    f"{env_id}, action={action}, random actions",
                    f"{rate(er * nsub, 'veh-steps/s')}",
                    f"{rate(sr * nsub, 'veh-steps/s')}",
                    f"{rate(er, 'env-steps/s')} ({1e6 * med(env_t) / n_steps:.0f} us per "
                    f"step of {N} vehicles; {nsub} physics steps each); inside it the "
                    f"compiled Session.step {100 * med(sess_t) / med(env_t):.0f} % "
                    f"({rate(sr, 'env-steps/s')}), observations, rewards, actions and "
                    f"autoresets the rest; {ends} episode ends in the timed steps",
                    f"median of {reps} x {n_steps} steps",
                )

    # -------------------------------------------------------------- targets
    def targets(self):
        f = self.fig
        out = []

        def line(name, got, ok):
            out.append(f"- {name}: {got} -> {'met' if ok else 'NOT met'}")

        if "ratio" in f:
            line(
                f">= {TARGETS['ratio']:g}x faster than RotorPy, whole process",
                f"{f['ratio']:.1f}x (warm cache)",
                f["ratio"] >= TARGETS["ratio"],
            )
        elif "rotorpy skipped" in f:
            out.append(f"- RotorPy ratio: not measured ({f['rotorpy skipped']})")
        if "run free flight" in f:
            worst = min(f["run free flight"], f.get("run wall contact", np.inf))
            line(
                f">= {TARGETS['single']:,.0f} single-vehicle steps/s (Simulator.run, 100 Hz)",
                f"{rate(f['run free flight'])} free flight, "
                f"{rate(f.get('run wall contact', float('nan')))} wall contact; "
                f"compiled loop alone {rate(f.get('loop free flight', float('nan')))}, "
                f"physics kernel alone {rate(f.get('kernel free flight 10', float('nan')))}",
                worst >= TARGETS["single"],
            )
        if "batch free flight 10000" in f:
            run_rate, loop_rate = f["batch free flight 10000"]
            full = f.get("batch wall present, all noise, before contact 10000")
            line(
                ">= 2 M vehicle-steps/s at N = 10,000",
                f"{rate(run_rate, 'veh-steps/s')} whole run, "
                f"{rate(loop_rate, 'veh-steps/s')} compiled loop alone (free flight)"
                + (
                    f"; {rate(full[0], 'veh-steps/s')} with the wall, sensor and all noise on "
                    "(before contact)"
                    if full
                    else ""
                ),
                min(run_rate, full[0] if full else np.inf) >= TARGETS["batch10k"],
            )
        if "memory 100000" in f:
            per, peak, fits = f["memory 100000"]
            line(
                "N = 100,000 in 2 GB (record=summary)",
                f"peak RSS {peak / 2**20:.0f} MiB ({per / 1024:.2f} KiB/vehicle growth)",
                fits,
            )
        gym = {k: v for k, v in f.items() if k.startswith("gym ")}
        if gym:
            worst = min(gym, key=gym.get)
            line(
                f">= {TARGETS['gym'] / 1e6:g} M vehicle-steps/s, Gymnasium vector form at N = "
                "1000, random actions",
                "; ".join(f"{k[4:]} {rate(v, 'veh-steps/s')}" for k, v in gym.items())
                + " (physics vehicle-steps, 10 per environment step: divide by 10 for "
                "environment steps/s)",
                gym[worst] >= TARGETS["gym"],
            )
        return out


def _rss_kb():
    """(current RSS, its high-water mark) in KiB, from /proc/self/status; None elsewhere."""
    try:
        st = Path("/proc/self/status").read_text()
    except OSError:
        return None
    return tuple(int(re.search(k + r":\s+(\d+) kB", st).group(1)) for k in ("VmRSS", "VmHWM"))


def memory_probe(N, duration):
    """Run in a fresh process: peak RSS growth of one N-vehicle run, as JSON on stdout.

    The baseline is the RSS after the warm-up (imports, numba's cache loaded, both compiled
    specialisations run): there the high-water mark is reset (5 to /proc/self/clear_refs),
    and the peak is read after the run as VmHWM from /proc/self/status: the counter that
    ``getrusage``'s ru_maxrss reads, without the pre-exec peak that ru_maxrss keeps from
    the (large) benchmark process that forked this one.  Elsewhere: ru_maxrss as it is.
    """
    sim, H0, T0 = make_sim("free-flight", parallel=True)
    for n in (1, 2):  # load the compiled loop and start numba's threads before the baseline
        dataclasses.replace(sim, n=n).run(0.02, H0=H0, T0=T0, record="summary")
    gc.collect()
    try:
        Path("/proc/self/clear_refs").write_text("5")
        how = "VmHWM, reset after warm-up"
    except OSError:
        how = "getrusage ru_maxrss"
    rss = _rss_kb()
    base = rss[0] if rss else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    seen = []
    real = L.run_block_parallel

    def grab(*a):  # keeps references only: no copies that would add to the peak
        if not seen:
            seen.append(a)
        real(*a)

    L.run_block_parallel = grab
    try:
        t0 = time.perf_counter()
        dataclasses.replace(sim, n=N).run(duration, H0=H0, T0=T0, record="summary")
        wall = time.perf_counter() - t0
    finally:
        L.run_block_parallel = real
    if not seen:
        raise RuntimeError("Simulator.run made no phuav.sim.loop.run_block_parallel call")
    rss = _rss_kb()
    peak = rss[1] if rss and how.startswith("VmHWM") else None
    if peak is None:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    nbytes = sum(x.nbytes for x in arrays(seen[0]))  # through Batch, Params, Logs, Refs
    out = {"N": N, "base_kb": base, "peak_kb": peak, "growth_kb": peak - base, "how": how}
    print(json.dumps(out | {"nbytes": nbytes, "wall_s": wall}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke test: small N, one repeat")
    ap.add_argument(
        "--results",
        type=Path,
        default=None,
        help="write the table here (default: benchmarks/RESULTS.md, not with --quick)",
    )
    ap.add_argument("--memory-probe", nargs=2, metavar=("N", "DURATION"), help=argparse.SUPPRESS)
    opt = ap.parse_args()
    if opt.memory_probe:
        memory_probe(int(opt.memory_probe[0]), float(opt.memory_probe[1]))
        return
    info = machine_info()
    t0 = time.perf_counter()
    b = Bench(opt.quick)
    b.section(1, "one vehicle", b.single)
    b.section(2, "batches", b.batches)
    b.section(3, "memory", b.memory)
    b.section(4, "whole process vs RotorPy", b.cli)
    b.section(5, "sweeps", b.sweeps)
    b.section(6, "Gymnasium", b.gym)
    total = time.perf_counter() - t0

    lines = ["phuav benchmark (benchmarks/bench_all.py)", ""]
    lines += [f"- {k}: {v}" for k, v in info]
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel compiled code ran
        layer = "?"
    lines += [f"- numba threading layer: {layer}"]
    known = {k: v for k, v in b.load.items() if v[0] is not None}
    if known:
        per = ", ".join(f"{k}: {o:.2f}" for k, (o, _) in known.items())
        steal = max(s for _, s in known.values())
        lines.append(
            f"- CPU used by other processes during each section (cores, /proc/stat less this "
            f"benchmark's own): {per}; largest steal {steal:.2f}"
        )
        if max(o for o, _ in known.values()) > 0.2 or steal > 0.2:
            lines.append(
                "- WARNING: the machine was not idle during the benchmark; figures of the "
                "busy sections are low (parallel runs suffer most)"
            )
    lines.append("")
    lines += [md_table(Bench.HEAD, b.rows), "", "Targets of issue [5/5] Speed and scale:"]
    lines += b.targets()
    lines += [""] + [f"Note: {n}" for n in b.notes]
    lines += [f"total benchmark time: {total:.0f} s" + (" (--quick)" if opt.quick else "")]
    text = "\n".join(lines)
    print(text)
    path = opt.results if opt.results else (None if opt.quick else HERE / "RESULTS.md")
    if path is not None:
        head = (
            "# phuav benchmark results\n\n"
            "Measured by `make bench` (`benchmarks/bench_all.py`); every figure is from the "
            "machine listed below.  Columns: see the docstring of `benchmarks/bench_all.py`.\n\n"
        )
        body = text.replace("phuav benchmark (benchmarks/bench_all.py)\n\n", "## Machine\n\n", 1)
        body = body.replace("\n| #", "\n## Results\n\n| #", 1)
        body = body.replace("Targets of issue", "## Targets\n\nOf issue", 1)
        # sections written by hand after the generated ones (a before/after study) stay
        kept = ""
        if path.exists():
            old = path.read_text()
            m = re.search(r"^## (?!Machine$|Results$|Targets$).*$", old, flags=re.M)
            kept = "\n" + old[m.start() :] if m else ""
        path.write_text(head + body + "\n" + kept)
        log(f"wrote {path}")


if __name__ == "__main__":
    main()
