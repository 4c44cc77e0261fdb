"""Monte-Carlo sweeps: reproducible rows, nothing lost on interruption, Dask, clear errors.

CI runs short sweeps (a few runs of a 2-6 s free flight); the large sweep is
behind ``-m slow``.

Tolerances: rows are compared exactly (same seed, same row, bit for bit); a
sum of six logged times and a log-uniform draw's range to double round-off;
the Monte Carlo's final error is its physical offset (m − m̂) g / K_t plus the
seeded, deterministic remainder of the transient at 30 s, bounded a few times
above the observed remainder.
"""

import importlib.util
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from phuav.app.sweep import PAUSE_ENV, DaskMissingError, parse_vary, run_sweep
from phuav.app.sweep.parts import _write_part, fingerprint

#: the paper's K_o has equal co-stiffnesses (Assumption 1): expected, not the subject here
pytestmark = pytest.mark.filterwarnings("ignore::phuav.control.ebpbc.AssumptionWarning")

PHUAV = [sys.executable, "-m", "phuav.app.cli"]
VARY = {"vehicle.mass": "1.6:1.9", "controller.K_d": "scale:0.8:1.2"}
#: columns that depend on the run, not on where or when it ran
VOLATILE = ["wall_time_s", "worker"]


def sweep(out, n=6, vary=VARY, **kw):
    kw = {"seed": 3, "duration": 2.0, "progress": False, **kw}
    return run_sweep("free-flight", n, vary, out=out, **kw)


def stable(df):
    return df.drop(columns=VOLATILE).reset_index(drop=True)


def _fingerprint_of(out):
    import json

    identity = json.loads((Path(out) / "sweep.json").read_text())
    return fingerprint({k: v for k, v in identity.items() if k != "info"})


def n_parts(out):
    return len(list((Path(out) / "parts").glob("chunk-*.parquet")))


# ------------------------------------------------------------------ local sweeps
def test_local_sweep_has_every_run_once_and_a_rerun_runs_nothing(tmp_path):
    df = sweep(tmp_path, workers=2, chunk=2)
    table = pd.read_parquet(tmp_path / "results.parquet")
    assert len(table) == 6
    assert table["run_id"].tolist() == list(range(6))
    assert table["vehicle.mass"].between(1.6, 1.9).all()
    assert table["controller.K_d"].between(0.8, 1.2).all()
    assert table["vehicle.mass"].nunique() == 6  # really sampled
    assert (table["status"] == "finished").all()
    assert table["t_end_s"].eq(2.0).all()
    # the perturbations reach the simulation: different masses, different flights
    assert table["final_position_error_m"].nunique() == 6
    per_rotor = table[[f"time_saturated_s_{k}" for k in range(1, 7)]].sum(axis=1)
    # a sum of six numbers: ≤ 5 ulp (observed identical)
    np.testing.assert_allclose(table["time_saturated_s"], per_rotor, rtol=1e-15, atol=0)
    assert df.attrs["executed"] == 6
    assert n_parts(tmp_path) == 3
    assert (tmp_path / "summary.png").stat().st_size > 0
    pd.testing.assert_frame_equal(df.reset_index(drop=True), table)

    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "parts").iterdir()}
    again = sweep(tmp_path, workers=2, chunk=2)
    assert again.attrs["executed"] == 0  # resume found everything done
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "parts").iterdir()} == stamps
    # identical to the byte-level values, wall times and workers included
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "results.parquet"), table)


def test_rows_depend_only_on_the_seed_and_run_id(tmp_path):
    a = sweep(tmp_path / "a", workers=2, chunk=1)
    b = sweep(tmp_path / "b", workers=1, chunk=4)  # in-process, other chunking
    pd.testing.assert_frame_equal(stable(a), stable(b))
    # the documented draw: default_rng([seed, i]) gives the simulation seed, then each input
    for i in range(6):
        rng = np.random.default_rng([3, i])
        assert a["sim_seed"][i] == rng.integers(0, 2**31 - 1)
        assert a["vehicle.mass"][i] == rng.uniform(1.6, 1.9)
        assert a["controller.K_d"][i] == rng.uniform(0.8, 1.2)
    # a larger sweep with the same seed starts with the same runs
    c = sweep(tmp_path / "c", n=8, workers=1)
    pd.testing.assert_frame_equal(stable(c.iloc[:6]), stable(a))
    # another seed draws other inputs
    d = sweep(tmp_path / "d", seed=4, workers=1)
    assert not np.allclose(d["vehicle.mass"], a["vehicle.mass"])


def test_index_choice_and_set_forms(tmp_path):
    vary = [
        "environment.wind.mean[1]=normal:0.0:0.3",
        "sensing.latency=choice:0.0,0.01,0.02",
        "controller.center_of_stiffness=choice:body,tip",
        "vehicle.J=scale:0.9:1.1",
    ]
    df = run_sweep(
        "free-flight",
        4,
        vary,
        seed=1,
        out=tmp_path,
        duration=1.0,
        overrides=["controller.mass=1.73"],
        workers=1,
        progress=False,
        plot=False,
    )
    assert set(df["sensing.latency"]) <= {0.0, 0.01, 0.02}
    assert set(df["controller.center_of_stiffness"]) <= {"body", "tip"}
    assert df["vehicle.J"].between(0.9, 1.1).all()
    assert (df["status"] == "finished").all()
    assert not (tmp_path / "summary.png").exists()


def test_a_different_sweep_into_the_same_folder_is_refused(tmp_path):
    sweep(tmp_path, n=2, workers=1, duration=0.5, plot=False)
    with pytest.raises(ValueError, match=r"different sweep \(n differ.*new --out"):
        sweep(tmp_path, n=3, workers=1, duration=0.5, plot=False)
    with pytest.raises(ValueError, match=r"vary differ"):
        sweep(tmp_path, n=2, workers=1, duration=0.5, vary={"vehicle.mass": "1.6:1.8"})
    with pytest.raises(ValueError, match=r"overrides differ"):
        sweep(tmp_path, n=2, workers=1, duration=0.6)


def test_a_scenario_file_is_pinned_by_its_contents(tmp_path):
    from phuav.app.schema import builtin_text

    f = tmp_path / "mine.toml"
    f.write_text(builtin_text("free-flight"))
    kw = dict(seed=2, duration=0.5, workers=1, progress=False, plot=False)
    df = run_sweep(f, 3, {"vehicle.mass": "1.6:1.9"}, out=tmp_path / "s", **kw)
    ref = run_sweep("free-flight", 3, {"vehicle.mass": "1.6:1.9"}, out=tmp_path / "b", **kw)
    pd.testing.assert_frame_equal(stable(df), stable(ref))
    # an edited file is another experiment: resuming into the old folder is refused
    f.write_text(builtin_text("free-flight").replace("duration = 30.0", "duration = 31.0"))
    with pytest.raises(ValueError, match=r"scenario_sha256 differ"):
        run_sweep(f, 3, {"vehicle.mass": "1.6:1.9"}, out=tmp_path / "s", **kw)


def test_a_retried_chunk_written_twice_counts_once(tmp_path):
    df = sweep(tmp_path, n=4, workers=1, chunk=2, plot=False)
    parts = tmp_path / "parts"
    # a task that ran twice (Dask retry) delivers its chunk again, under another name
    (parts / "chunk-00000.parquet").rename(parts / "chunk-00000.parquet.bak")
    (parts / "chunk-00000.parquet.bak").rename(parts / "chunk-00000.parquet")
    first = pd.read_parquet(parts / "chunk-00000.parquet")
    inputs = list(VARY)
    _write_part(parts, first.iloc[1:].to_dict("records"), inputs, _fingerprint_of(tmp_path))
    again = sweep(tmp_path, n=4, workers=1, chunk=2, plot=False)
    assert again.attrs["executed"] == 0
    assert again["run_id"].tolist() == [0, 1, 2, 3]
    pd.testing.assert_frame_equal(stable(again), stable(df))


def test_a_foreign_or_corrupted_part_is_run_again(tmp_path):
    """A part copied in from another sweep (another seed) and a part whose value
    changed silently (a flipped byte that still parses) are both left out, with a
    warning, and their runs are run again: the table equals the clean one."""
    clean = sweep(tmp_path / "clean", n=4, workers=1, chunk=2, plot=False)
    sweep(tmp_path / "other", n=4, workers=1, chunk=2, plot=False, seed=99)
    d = tmp_path / "mixed"
    sweep(d, n=4, workers=1, chunk=2, plot=False)
    parts = d / "parts"
    (parts / "chunk-00000.parquet").write_bytes(
        (tmp_path / "other" / "parts" / "chunk-00000.parquet").read_bytes()
    )
    import pyarrow.parquet as pq

    t = pq.read_table(parts / "chunk-00002.parquet")
    df = t.to_pandas()
    df.loc[0, "final_position_error_m"] *= 1.0000001  # the silent change
    import pyarrow as pa

    changed = pa.Table.from_pandas(df, preserve_index=False)
    changed = changed.replace_schema_metadata(t.schema.metadata)
    pq.write_table(changed, parts / "chunk-00002.parquet")
    with pytest.warns(UserWarning) as caught:
        again = sweep(d, n=4, workers=1, chunk=2, plot=False)
    said = " ".join(str(w.message) for w in caught)
    assert "belongs to another sweep" in said and "do not match their checksum" in said
    assert again.attrs["executed"] == 4
    pd.testing.assert_frame_equal(stable(again), stable(clean))


# ------------------------------------------------------------------ interruption
def _pid_alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_an_interrupted_sweep_resumes_to_the_uninterrupted_table(tmp_path, sig):
    # The sweep is told (PAUSE_ENV) to wait after saving 3 parts: the real signal
    # then lands at a known point, however fast or loaded the machine is.
    n, out = 40, tmp_path / "cut"
    args = [*PHUAV, "sweep", "free-flight", "--n", str(n), "--duration", "4", "--seed", "7"]
    args += ["--vary", "vehicle.mass=1.6:1.9", "--vary", "controller.K_t=scale:0.9:1.1"]
    args += ["--chunk", "2", "--workers", "2", "--quiet", "--no-plot", "--out", str(out)]
    env = {**os.environ, PAUSE_ENV: "3"}
    # A shell without job control starts background jobs with SIGINT ignored, and
    # Python then keeps ignoring it; a user's terminal has the default: restore it.
    proc = subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 120
        while n_parts(out) < 3:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no part file appeared"
            time.sleep(0.005)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    cut = n_parts(out)
    assert cut == 3, "the sweep should have been stopped after its third part"
    assert not (out / "results.parquet").exists()
    before = pd.concat(pd.read_parquet(p) for p in (out / "parts").glob("chunk-*.parquet"))
    if sig == signal.SIGINT:
        assert proc.returncode == 130
        assert "run the same command again" in err
    else:
        assert proc.returncode == -signal.SIGKILL
        # the orphaned pool workers notice their parent is gone and exit
        pids = {int(w.rsplit(":", 1)[1]) for w in before["worker"]}
        deadline = time.monotonic() + 10
        while any(_pid_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_pid_alive(p) for p in pids)

    rerun = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    df = pd.read_parquet(out / "results.parquet")
    assert df["run_id"].tolist() == list(range(n))
    # the runs saved before the interruption were kept, not run again
    kept = df.set_index("run_id").loc[before["run_id"], "wall_time_s"]
    np.testing.assert_array_equal(kept.to_numpy(), before["wall_time_s"].to_numpy())
    assert f"ran {n - len(before)} runs" in rerun.stdout

    ref = run_sweep(
        "free-flight",
        n,
        ["vehicle.mass=1.6:1.9", "controller.K_t=scale:0.9:1.1"],
        seed=7,
        duration=4.0,
        out=tmp_path / "whole",
        workers=2,
        progress=False,
        plot=False,
    )
    inputs = ["run_id", "sim_seed", "vehicle.mass", "controller.K_t"]
    pd.testing.assert_frame_equal(df[inputs], ref[inputs])
    pd.testing.assert_frame_equal(stable(df), stable(ref))  # and the outcomes too


# ------------------------------------------------------------------ the package
def test_every_public_name_is_importable_from_the_package():
    import phuav.app.sweep as sw

    for name in sw.__all__:
        assert getattr(sw, name) is not None, name
    assert sw.PAUSE_ENV == PAUSE_ENV == "PHUAV_SWEEP_PAUSE_AFTER_PARTS"


def test_converged_uses_the_tolerances_of_the_run_statistics():
    import phuav.app.sweep as sw
    from phuav.app.sweep.cli import _EPILOG
    from phuav.sim.results import ATT_TOL_DEG, POS_TOL

    assert sw.CONVERGED_POSITION_M is POS_TOL and sw.CONVERGED_ATTITUDE_DEG is ATT_TOL_DEG
    # the help text says the same numbers
    assert f"within {POS_TOL * 100:g} cm and {ATT_TOL_DEG:g} deg of its set-point" in _EPILOG


# ------------------------------------------------------------------ bad input
def test_unknown_field_is_named_with_a_suggestion_before_anything_runs(tmp_path):
    with pytest.raises(ValueError, match=r"vehicle\.mas.*did you mean 'vehicle\.mass'"):
        sweep(tmp_path / "a", vary={"vehicle.mas": "1.6:1.9"})
    with pytest.raises(ValueError, match=r"unknown field 'vehicel'.*did you mean 'vehicle'"):
        sweep(tmp_path / "a", vary={"vehicel.mass": "1.6:1.9"})
    with pytest.raises(ValueError, match=r"'K_dd' in controller; did you mean 'controller\.K_d'"):
        sweep(tmp_path / "a", vary={"controller.K_dd": "scale:0.8:1.2"})
    assert not (tmp_path / "a").exists()  # checked before the folder is even made

    out = subprocess.run(
        [*PHUAV, "sweep", "free-flight", "--n", "3", "--vary", "vehicle.mas=1:2"]
        + ["--out", str(tmp_path / "b")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert "did you mean 'vehicle.mass'" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1  # one line, no traceback


@pytest.mark.parametrize(
    "spec, message",
    [
        ("vehicle.mass=gauss:1:2", "unknown distribution"),
        ("vehicle.mass=1.9:1.6", "LOW must not exceed HIGH"),
        ("vehicle.mass=1.6:heavy", "HIGH must be a number"),
        ("vehicle.mass=1.6", "unknown distribution"),
        ("vehicle.mass=normal:1.7:-0.1", "standard deviation must be >= 0"),
        ("vehicle.mass=loguniform:0:2", "loguniform needs 0 < LOW"),
        ("vehicle.mass=choice:", "at least one value"),
        ("vehicle.mass=choice:1.7,heavy", "all be numbers or all be words"),
        ("vehicle.mass", "must look like FIELD=SPEC"),
        ("vehicle.mass=-1:2", r"value -1\.0 gives an invalid scenario.*greater than 0"),
        ("controller.K_t=10:20", r"list of 3 numbers.*scale:LOW:HIGH"),
        ("controller.K_t=scale:-1:1", r"factor -1\.0 gives an invalid scenario.*positive definite"),
        ("environment.wind.mean[3]=0:1", r"index must be 0\.\.2"),
        ("vehicle.mass[0]=1:2", "single value; drop the"),
        ("controller.center_of_stiffness=0:1", "choice:A,B"),
        ("seed=normal:1:2", "integer"),
        ("environment.wind=0:1", "is a table"),
        ("reference.keyframes=scale:1:2", "cannot be sampled"),
        ("controller.mass=scale:0.9:1.1", "nothing to scale"),
    ],
)
def test_bad_distribution_specs_are_explained(tmp_path, spec, message):
    with pytest.raises(ValueError, match=message):
        run_sweep("free-flight", 2, [spec], out=tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


def test_same_field_twice_and_bad_counts_are_refused(tmp_path):
    with pytest.raises(ValueError, match="same field"):
        sweep(tmp_path, vary=["vehicle.J=scale:0.9:1.1", "vehicle.J[0]=0.04:0.06"])
    with pytest.raises(ValueError, match=r"n \(the number of runs\) must be .*--n"):
        sweep(tmp_path, n=0)
    with pytest.raises(ValueError, match=r"workers must be .*--workers"):
        sweep(tmp_path, workers=0)
    with pytest.raises(ValueError, match="tcp://HOST:PORT"):
        sweep(tmp_path, scheduler="localhost")


def test_scheduler_without_dask_says_how_to_install_it(tmp_path, monkeypatch):
    real = importlib.util.find_spec

    def no_dask(name, *a, **k):
        return None if name.split(".")[0] in ("dask", "distributed") else real(name, *a, **k)

    monkeypatch.setattr(importlib.util, "find_spec", no_dask)
    with pytest.raises(DaskMissingError, match=r"needs Dask: pip install 'phuav\[dask\]'") as e:
        sweep(tmp_path / "d", scheduler="tcp://127.0.0.1:8786")
    assert isinstance(e.value, ImportError) and isinstance(e.value, ValueError)
    assert not (tmp_path / "d").exists()


@given(
    lo=st.floats(-1e3, 1e3),
    width=st.floats(0, 1e3),
    i=st.integers(0, 10**6),
)
def test_uniform_and_loguniform_draws_stay_in_range(lo, width, i):
    hi = lo + width
    d = parse_vary("vehicle.mass", f"{lo!r}:{hi!r}")
    rng = np.random.default_rng([0, i])
    assert lo <= d.draw(rng) <= hi
    if lo > 0:
        g = parse_vary("vehicle.mass", f"loguniform:{lo!r}:{hi!r}")
        # exp(log-uniform): round-off ε |ln x| ≤ 2.2e-16 · 708 ≈ 1.6e-13 for normal
        # floats; observed up to 5.7e-14 over 3000 random ranges
        assert lo * (1 - 1e-12) <= g.draw(rng) <= hi * (1 + 1e-12)


# ------------------------------------------------------------------ a real Monte Carlo
@pytest.mark.parametrize("n", [pytest.param(120, marks=pytest.mark.slow), 12],
                         ids=["full", "short"])  # fmt: skip
def test_free_flight_converges_under_mass_inertia_and_damping_uncertainty(tmp_path, n):
    # the controller keeps the nominal 1.73 kg: the true mass (the authors' configs
    # say 1.70-1.77 kg) leaves a steady offset (m - m̂) g / K_t of at most 3.3 cm;
    # CI runs the short form (12 runs), -m slow the full one
    df = run_sweep(
        "free-flight",
        n,
        {
            "vehicle.mass": "1.70:1.77",
            "vehicle.J": "scale:0.8:1.2",
            "controller.K_d": "scale:0.7:1.3",
        },
        seed=11,
        out=tmp_path,
        overrides={"controller.mass": 1.73},
        progress=False,
    )
    assert df["run_id"].tolist() == list(range(n))
    assert (df["status"] == "finished").all()
    assert df["converged"].all()
    offset = (df["vehicle.mass"] - 1.73).abs() * 9.81 / 12.0
    # what is left of the transient at 30 s (seeded, deterministic): observed at most
    # 7.7e-9 m over the 12 runs, 1.9e-7 m over the 120 (its least-damped draws)
    slack = 5e-8 if n == 12 else 2e-6
    assert (df["final_position_error_m"] < offset + slack).all()


def test_a_batched_chunk_is_its_runs_one_by_one(tmp_path, monkeypatch):
    """Runs of a chunk that differ only per vehicle share one Simulator call;
    with per-vehicle random streams their rows are those of the runs alone,
    bit for bit (tilted hover: gusts, sensing noise and latency on)."""
    from phuav.sim.simulator import Simulator

    calls = []
    real = Simulator.run

    def count(self, *a, **k):
        calls.append(self.N)
        return real(self, *a, **k)

    monkeypatch.setattr(Simulator, "run", count)
    vary = {
        "vehicle.mass": "1.5:1.9",
        "controller.K_t": "scale:0.5:2",
        "controller.K_d": "scale:0.8:1.2",
    }
    kw = dict(seed=5, duration=1.5, workers=1, progress=False)
    alone = run_sweep("tilted-hover", 6, vary, out=tmp_path / "a", chunk=1, **kw)
    assert calls.count(1) >= 6 and max(calls) == 1  # (and the sweep's check of the base)
    calls.clear()
    batched = run_sweep("tilted-hover", 6, vary, out=tmp_path / "b", chunk=6, **kw)
    assert calls.count(6) == 1 and calls.count(1) <= 1
    pd.testing.assert_frame_equal(stable(alone), stable(batched))
    assert alone["final_position_error_m"].nunique() == 6


def test_a_diverged_vehicle_of_a_batch_has_the_row_it_has_alone():
    import warnings

    from phuav.app.schema import build, load_scenario
    from phuav.app.sweep.job import _outcome
    from phuav.sim.simulator import Simulator

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim, H0, _ = build(load_scenario("free-flight"))
    T0 = np.array([np.zeros(6), [0, 0, 0, 1e200, 0, 0]])  # vehicle 1 cannot be integrated
    batch = Simulator(sim.vehicle, sim.controller, reference=sim.reference, n=2, seed=[1, 2])
    res = batch.run(0.5, H0=H0, T0=T0, record="summary")
    alone = Simulator(sim.vehicle, sim.controller, reference=sim.reference, seed=2)
    one = alone.run(0.5, H0=H0, T0=T0[1], record="summary")
    assert res.status_of(1).name != "FINISHED" and res.t[-1] == 0.5
    row_b, row_a = _outcome(res, 1), _outcome(one)
    assert row_b["t_end_s"] == row_a["t_end_s"] < 0.5
    assert row_b.keys() == row_a.keys()
    for k in row_a:  # equal, NaN where NaN (a diverged run's errors)
        assert row_b[k] == row_a[k] or (row_a[k] != row_a[k] and row_b[k] != row_b[k]), k
    assert "batch ran" in res.reason(1) and "batch" not in res.reason(1, alone=True)


def test_runs_that_differ_in_a_batch_wide_field_are_not_batched(tmp_path, monkeypatch):
    """vehicle.allocation is the Simulator's, one for a batch: runs that differ in
    it run in separate calls, and their rows are the ones they get alone."""
    from phuav.sim.simulator import Simulator

    seen = []
    real = Simulator.run

    def spy(self, *a, **k):
        seen.append((self.N, self.allocation))
        return real(self, *a, **k)

    monkeypatch.setattr(Simulator, "run", spy)
    vary = {"vehicle.allocation": "choice:clip,priority,priority-force", "vehicle.mass": "1.6:1.9"}
    kw = dict(seed=2, duration=1.0, workers=1, progress=False,
              overrides={"initial.twist": [3.0, 0.0, 0.0, 0.0, 0.0, 0.0]})  # fmt: skip
    alone = run_sweep("free-flight", 6, vary, out=tmp_path / "a", chunk=1, **kw)
    seen.clear()
    batched = run_sweep("free-flight", 6, vary, out=tmp_path / "b", chunk=6, **kw)
    counts = batched["vehicle.allocation"].value_counts().to_dict()
    calls = {a: n for n, a in seen if n > 1}
    assert calls and all(calls[a] == counts[a] for a in calls)  # one call per allocation
    pd.testing.assert_frame_equal(stable(alone), stable(batched))
    # the allocation does reach the runs: the rows differ between the modes
    assert batched.groupby("vehicle.allocation")["max_attitude_error_deg"].mean().nunique() > 1


def test_workers_that_die_at_start_up_stop_the_sweep_with_one_line(tmp_path, monkeypatch):
    from phuav.app.sweep.runner import KILL_ENV

    monkeypatch.setenv(KILL_ENV, "start")
    with pytest.raises(ChildProcessError, match="died 3 times before running anything"):
        sweep(tmp_path, n=4, workers=2, chunk=2)


@pytest.mark.parametrize("always", [False, True], ids=["once", "always"])
def test_a_dead_local_worker_costs_only_its_chunk(tmp_path, monkeypatch, always):
    """The worker running run 3 is killed (SIGKILL): once, the sweep runs that
    chunk again and its table is the undisturbed one; every time, run 3 gets a
    row saying so after MAX_ATTEMPTS tries and all the others are as undisturbed."""
    from phuav.app.sweep.runner import KILL_ENV, MAX_ATTEMPTS

    ref = sweep(tmp_path / "ref", n=8, workers=2, chunk=2)
    once = tmp_path / "killed-once"
    monkeypatch.setenv(KILL_ENV, "3" if always else f"3:{once}")
    df = sweep(tmp_path / "hit", n=8, workers=2, chunk=2)
    assert df["run_id"].tolist() == list(range(8))
    if not always:
        assert once.exists()  # the kill did happen
        pd.testing.assert_frame_equal(stable(df), stable(ref))
        return
    bad = df["run_id"] == 3
    assert df.loc[bad, "status"].item() == "error"
    assert f"died running it alone, {MAX_ATTEMPTS} times" in df.loc[bad, "reason"].item()
    assert not df.loc[bad, "converged"].item()
    keep = [c for c in ["run_id", "sim_seed", *VARY] if c in df]
    want = ref.loc[ref["run_id"] == 3, keep].reset_index(drop=True)
    pd.testing.assert_frame_equal(df.loc[bad, keep].reset_index(drop=True), want)
    pd.testing.assert_frame_equal(stable(df[~bad]), stable(ref[~bad]), check_dtype=False)


# ------------------------------------------------------------------ Dask (last: it leaves threads)
def test_dask_sweep_survives_a_worker_killed_mid_sweep(tmp_path):
    pytest.importorskip("distributed")
    from dask.distributed import Client, LocalCluster

    n, chunk = 24, 2
    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        host="127.0.0.1",
        processes=True,
        dashboard_address=None,
    )
    try:
        with Client(cluster) as client:
            pids = client.run(os.getpid)
        victim = sorted(pids.values())[0]
        out = tmp_path / "dask"
        when: dict = {}
        stop = threading.Event()

        def killer():
            while n_parts(out) < 2 and not stop.is_set():
                time.sleep(0.005)
            if not stop.is_set():
                when["parts"] = n_parts(out)
                os.kill(victim, signal.SIGKILL)

        t = threading.Thread(target=killer, daemon=True)
        t.start()
        try:
            df = sweep(
                out,
                n=n,
                vary={"vehicle.mass": "1.6:1.9"},
                duration=6.0,
                scheduler=cluster.scheduler_address,
                chunk=chunk,
                plot=False,
            )
        finally:
            stop.set()
            t.join(10)
        assert "parts" in when and when["parts"] < n // chunk, "the worker died mid-sweep"
        table = pd.read_parquet(out / "results.parquet")
        assert table["run_id"].tolist() == list(range(n))
        pd.testing.assert_frame_equal(df.reset_index(drop=True), table)
        assert (table["status"] == "finished").all()
        # the same rows as a local sweep: the scheduler does not change the draws
        ref = sweep(tmp_path / "local", n=n, vary={"vehicle.mass": "1.6:1.9"}, duration=6.0)
        pd.testing.assert_frame_equal(stable(table), stable(ref))
    finally:
        cluster.close()


def test_two_sweeps_into_one_folder_at_once_are_refused(tmp_path):
    """Two sweeps started together used to both exit 0 with their rows mixed in one
    results.parquet; the folder's lock now refuses the second, in one line, and the
    first finishes whole."""
    n, out = 8, tmp_path / "both"
    common = ["--chunk", "2", "--workers", "1", "--quiet", "--no-plot", "--out", str(out)]
    args = [*PHUAV, "sweep", "free-flight", "--n", str(n), "--duration", "1", *common]
    first = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, PAUSE_ENV: "1"})  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while n_parts(out) < 1:  # the first holds the lock and waits after its first part
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "no part file appeared"
            time.sleep(0.01)
        # another sweep (another seed) into the same folder, while the first runs
        second = subprocess.run([*args, "--seed", "2"], capture_output=True, text=True,
                                timeout=300)  # fmt: skip
        assert second.returncode == 2, second.stderr
        assert "another sweep is running in" in second.stderr and "Traceback" not in second.stderr
    finally:
        first.kill()
        first.wait()
    # the lock goes with its process: a rerun of the first finishes it
    rerun = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert len(pd.read_parquet(out / "results.parquet")) == n


def test_a_dask_cluster_without_workers_stops_the_sweep_with_one_line(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    from dask.distributed import LocalCluster

    monkeypatch.setenv("PHUAV_DASK_NO_WORKERS_S", "2")
    cluster = LocalCluster(n_workers=0, host="127.0.0.1", processes=True,
                           dashboard_address=None)  # fmt: skip
    try:
        with pytest.raises(ValueError, match=r"has had no workers for 2 s: the sweep stopped; "
                                             r"0 of 4 runs are saved"):  # fmt: skip
            sweep(tmp_path, n=4, scheduler=cluster.scheduler_address, chunk=1, plot=False)
    finally:
        cluster.close()


def test_a_dask_chunk_that_kills_every_worker_gets_rows_that_say_so(tmp_path):
    pytest.importorskip("distributed")
    import dask
    from dask.distributed import LocalCluster

    from phuav.app.sweep.job import DASK_KILL_ENV

    # tasks wait on the scheduler, not on the worker: Dask blames every task a
    # dying worker holds, and only the poisoned chunk's should fail here
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1",
                               processes=True, dashboard_address=None,
                               env={DASK_KILL_ENV: "3"})  # fmt: skip
        try:
            df = sweep(tmp_path, n=6, scheduler=cluster.scheduler_address, chunk=2, plot=False)
        finally:
            cluster.close()
    assert df["run_id"].tolist() == list(range(6))
    bad = df["run_id"].isin([2, 3])
    assert (df.loc[bad, "status"] == "error").all()
    assert df.loc[bad, "reason"].str.contains("a Dask worker died running its chunk").all()
    assert (df.loc[~bad, "status"] == "finished").all()
