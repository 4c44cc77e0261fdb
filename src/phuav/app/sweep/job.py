"""What a worker runs: the sweep's job (small, picklable) and one run's row of the table."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import socket
import time
import warnings
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class _Job:
    """Everything a worker needs to run any run id of the sweep (small, picklable)."""

    source: str  # built-in name or path
    text: str | None  # the file's text for a path, so remote workers need no shared disk
    sha256: str
    overrides: tuple  # ((field, value), ...): --set and --duration
    dists: tuple
    seed: int

    def draw(self, i: int) -> tuple[int, dict, dict]:
        """Run ``i``'s simulation seed, its sampled inputs and its overrides."""
        rng = np.random.default_rng([self.seed, i])
        sim_seed = int(rng.integers(0, 2**31 - 1))
        inputs: dict = {}
        ov: dict = {}
        for d in self.dists:
            v = d.draw(rng)
            inputs[d.key] = v
            d.apply(v, ov)
        return sim_seed, inputs, ov

    def overrides_for(self, sim_seed: int, ov: dict) -> dict:
        return {"seed": sim_seed, **dict(self.overrides), **ov}


_TMP_SOURCES: dict[str, str] = {}


def _scenario_path(job: _Job) -> str:
    if job.text is None or (
        Path(job.source).is_file()
        and hashlib.sha256(Path(job.source).read_bytes()).hexdigest() == job.sha256
    ):
        return job.source
    p = _TMP_SOURCES.get(job.sha256)
    if p is None or not Path(p).is_file():
        import tempfile

        fd, p = tempfile.mkstemp(prefix="phuav-sweep-", suffix=".toml")
        with os.fdopen(fd, "w") as fh:
            fh.write(job.text)
        _TMP_SOURCES[job.sha256] = p
    return p


def _outcome(res, i: int = 0) -> dict:
    """Run i's row of the table from a Result (of it alone, or of a batch: the
    row is the same either way)."""
    # the settling-time tolerances of the run statistics (imported here: numba)
    from phuav.sim.results import ATT_TOL_DEG, POS_TOL

    s = res.summary(i)
    s["reason"] = res.reason(i, alone=True)
    st = res.status_of(i)
    att = s["final_attitude_error_deg"]
    sat = s["time_saturated_s"]
    finished = st.name == "FINISHED"
    pos = s["final_position_error_m"]
    out = {
        "converged": bool(
            finished
            and np.isfinite(pos)
            and pos < POS_TOL
            and np.isfinite(att)
            and att < ATT_TOL_DEG
        ),
        "status": st.name.lower(),
        "reason": s["reason"],
        "t_end_s": res.end_time(i),
        "settling_time_s": s["settling_time_s"],
        "max_position_error_m": s["max_position_error_m"],
        "final_position_error_m": pos,
        "max_attitude_error_deg": s["max_attitude_error_deg"],
        "final_attitude_error_deg": att,
        "max_force_normal_N": s["max_force_normal_N"],
        "final_force_normal_N": float(res.series["contact"][-1, i, 0]),
        "time_saturated_s": float(sum(sat)),
    }
    for k, x in enumerate(sat):
        out[f"time_saturated_s_{k + 1}"] = x
    out["energy_balance_residual_J"] = s.get("energy_balance_residual_J", float("nan"))
    return out


@dataclasses.dataclass
class _Prepared:
    """A run of a chunk, built and ready (or already a row: invalid)."""

    row: dict
    sc: object = None
    sim: object = None
    H0: object = None
    T0: object = None
    t0: float = 0.0
    prep: float = 0.0  # s spent loading and building it


def _prepare(job: _Job, i: int) -> _Prepared:
    from phuav.app.schema import ScenarioError, build, load_scenario

    t0 = time.perf_counter()
    sim_seed, inputs, ov = job.draw(i)
    row: dict = {"run_id": i, "sim_seed": sim_seed, **inputs}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the parent has shown the scenario's warnings
            sc = load_scenario(_scenario_path(job), job.overrides_for(sim_seed, ov))
            row["sim_seed"] = sc.seed
            sim, H0, T0 = build(sc)
    except ScenarioError as e:
        row.update(converged=False, status="invalid", reason=str(e).splitlines()[0])
        return _Prepared(row, t0=t0)
    except (ValueError, ArithmeticError) as e:
        row.update(converged=False, status="error", reason=f"{type(e).__name__}: {e}")
        return _Prepared(row, t0=t0)
    return _Prepared(row, sc, sim, H0, T0, t0, time.perf_counter() - t0)


def _finish(p: _Prepared, wall: float) -> dict:
    p.row["wall_time_s"] = wall
    p.row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return p.row


def _run_alone(p: _Prepared) -> dict:
    if p.sim is not None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = p.sim.run(p.sc.duration, H0=p.H0, T0=p.T0, record="summary")
        except (ValueError, ArithmeticError) as e:  # a numerical failure of this run
            p.row.update(converged=False, status="error", reason=f"{type(e).__name__}: {e}")
        else:
            p.row.update(_outcome(res))
    return _finish(p, time.perf_counter() - p.t0)


def _batch_key(p: _Prepared):
    """Runs with equal keys can share one batched Simulator call: they differ
    only in what a batch holds per vehicle (the vehicle, the EB-PBC's gains and
    mass, the initial state, the seed).  None: run it alone."""
    from phuav.control.ebpbc import EBPBC

    sim = p.sim
    if sim is None or type(sim.controller) is not EBPBC or sim.allocation_model is not None:
        return None
    d = p.sc.model_dump(mode="json")
    for k in ("seed", "initial", "name", "description", "paper"):
        d.pop(k, None)
    for k in ("K_t", "K_o", "K_d", "mass"):  # the controller list holds these per vehicle
        d["controller"].pop(k, None)
    vehicle = d.pop("vehicle")  # the vehicle list holds it per vehicle, except:
    d["allocation"] = vehicle.get("allocation")  # the Simulator's, one for the batch
    # and what the Simulator itself takes once for the batch, as it will use it
    batch_wide = [sim.allocation, sim.ideal, sim.gravity, sim.controller.g, sim.timing,
                  sim.sensing, sim.environment, sim.vehicle.n_rotors]  # fmt: skip
    return json.dumps([d, [repr(x) for x in batch_wide]], sort_keys=True, default=str)


def _run_batch(group: list[_Prepared]) -> list[dict]:
    """Runs of one key in one Simulator call (vehicles one after the other on
    this worker's thread); each gets its own seed's streams, so its row is the
    one it gets alone, bit for bit (tests/test_sweep.py).  A failure of the
    call runs them one by one instead."""
    t0 = time.perf_counter()
    sim = group[0].sim
    batch = dataclasses.replace(
        sim,
        vehicle=[p.sim.vehicle for p in group],
        controller=[p.sim.controller for p in group],
        seed=[p.sim.seed for p in group],
        gravity=sim.gravity if sim.gravity is not None else sim.controller.g,
        n=None,
        parallel=False,
    )
    H0 = np.stack([np.asarray(p.H0, dtype=np.float64) for p in group])
    T0 = np.stack([np.zeros(6) if p.T0 is None else np.asarray(p.T0, float) for p in group])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = batch.run(group[0].sc.duration, H0=H0, T0=T0, record="summary")
    except (ValueError, ArithmeticError):
        return [_run_alone(p) for p in group]
    share = (time.perf_counter() - t0) / len(group)  # each run's part of the call
    out = []
    for j, p in enumerate(group):
        p.row.update(_outcome(res, j))
        out.append(_finish(p, p.prep + share))
    return out


def _failed_row(job: _Job, i: int, reason: str) -> dict:
    """The row of run ``i`` that could not be run (its inputs, and why)."""
    sim_seed, inputs, _ = job.draw(i)
    return {"run_id": i, "sim_seed": sim_seed, **inputs, "converged": False,
            "status": "error", "reason": reason, "wall_time_s": float("nan"),
            "worker": ""}  # fmt: skip


def _run_one(job: _Job, i: int) -> dict:
    return _run_alone(_prepare(job, i))


#: Fault injection for the tests, on Dask workers (set in their environment):
#: the worker running this run id dies (the local pool has its own, runner.KILL_ENV).
DASK_KILL_ENV = "PHUAV_SWEEP_TEST_KILL_RUN_DASK"


def _run_chunk(job: _Job, ids: list[int]) -> list[dict]:
    """Run the given run ids (a task of the pool or of Dask): those that differ
    only per vehicle share one batched Simulator call; rows in the order of ids."""
    spec = os.environ.get(DASK_KILL_ENV)
    if spec and int(spec) in ids:
        os._exit(1)
    prepared = [_prepare(job, int(i)) for i in ids]
    groups: dict = {}
    for k, p in enumerate(prepared):
        key = _batch_key(p)
        groups.setdefault(key if key is not None else ("alone", k), []).append(p)
    rows = {}
    for group in groups.values():
        done = _run_batch(group) if len(group) > 1 else [_run_alone(group[0])]
        for r in done:
            rows[r["run_id"]] = r
    return [rows[int(i)] for i in ids]
