"""What a worker runs: the sweep's job (small, picklable) and one run's row of the table."""

from __future__ import annotations

import dataclasses
import hashlib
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


def _outcome(res) -> dict:
    # the settling-time tolerances of the run statistics (imported here: numba)
    from phuav.sim.results import ATT_TOL_DEG, POS_TOL

    s = res.summary()
    st = res.status_of(0)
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
        "t_end_s": float(res.t[-1]),
        "settling_time_s": s["settling_time_s"],
        "max_position_error_m": s["max_position_error_m"],
        "final_position_error_m": pos,
        "max_attitude_error_deg": s["max_attitude_error_deg"],
        "final_attitude_error_deg": att,
        "max_force_normal_N": s["max_force_normal_N"],
        "final_force_normal_N": float(res.series["contact"][-1, 0, 0]),
        "time_saturated_s": float(sum(sat)),
    }
    for k, x in enumerate(sat):
        out[f"time_saturated_s_{k + 1}"] = x
    out["energy_balance_residual_J"] = s.get("energy_balance_residual_J", float("nan"))
    return out


def _run_one(job: _Job, i: int) -> dict:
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
            res = sim.run(sc.duration, H0=H0, T0=T0, record="summary")
    except ScenarioError as e:
        row.update(converged=False, status="invalid", reason=str(e).splitlines()[0])
    except (ValueError, ArithmeticError) as e:  # a numerical failure of this perturbed run
        row.update(converged=False, status="error", reason=f"{type(e).__name__}: {e}")
    else:
        row.update(_outcome(res))
    row["wall_time_s"] = time.perf_counter() - t0
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


def _run_chunk(job: _Job, ids: list[int]) -> list[dict]:
    """Run the given run ids one after the other (a task of the pool or of Dask)."""
    return [_run_one(job, int(i)) for i in ids]
