"""Monte-Carlo sweeps: N perturbed copies of a scenario, on local cores or a Dask cluster.

``phuav sweep wall-push --n 200 --vary vehicle.mass=1.6:1.9 --out out/mass`` runs
the scenario 200 times, each time with the fields named by ``--vary`` drawn
from their distributions, and writes one row per run to
``out/mass/results.parquet``.  :func:`run_sweep` is the same thing from Python.

Distributions (``--vary FIELD=SPEC``)
-------------------------------------
``LOW:HIGH`` (or ``uniform:LOW:HIGH``)
    uniform on [LOW, HIGH]; for an integer field (``seed``) an integer in
    LOW..HIGH, both included.
``normal:MEAN:STD``
    normal; a draw the schema rejects (a negative mass) is recorded as an
    ``invalid`` run rather than stopping the sweep.
``loguniform:LOW:HIGH``
    log-uniform on [LOW, HIGH], 0 < LOW.
``choice:A,B,C``
    one of the values, each equally likely; values in TOML syntax
    (``choice:body,tip``, ``choice:0.0,0.01,0.02``, ``choice:true,false``).
``scale:LOW:HIGH``
    multiply the scenario's value by one factor drawn uniformly from
    [LOW, HIGH].  For a vector or matrix field (``vehicle.J``,
    ``controller.K_t``, ``controller.K_d``) the same factor multiplies every
    entry, so a positive-definite gain stays positive definite.

One entry of a vector field is named with an index: ``environment.wind.mean[1]=-0.5:0.5``
varies the y component of the mean wind and keeps the others.  A field of a
table the scenario leaves out (``environment.wind`` in ``wall-push``) switches
that table on with its schema defaults for the other fields.  Every FIELD is
checked against the schema (with a suggestion for a typo) and the ends of its
range are checked by loading the scenario with them, before anything runs.

Reproducibility
---------------
Run ``i`` draws from ``numpy.random.default_rng([seed, i])``: first its own
simulation seed (the scenario's ``seed``, for gusts and sensor noise; unless
``--set seed=...`` fixes it for every run), then one value per ``--vary``, in
the order given.  So a run's inputs depend only on (seed, i, the vary list),
not on N, the chunking, the number of workers or the scheduler; rerunning a
sweep gives the same rows.

The table
---------
One row per run, sorted by ``run_id`` (0..N-1):

- ``run_id``, ``sim_seed``;
- one column per ``--vary``, named as written (``vehicle.mass``,
  ``environment.wind.mean[1]``); for a ``scale:`` spec the column holds the
  factor, not the scaled vector;
- ``converged``: the run finished and its final position error is below
  :data:`CONVERGED_POSITION_M` (5 cm) and its final attitude error below
  :data:`CONVERGED_ATTITUDE_DEG` (2 deg).  (A push into a wall is, by design,
  never "converged": its set-point is inside the wall; look at the forces.)
- ``status`` (``finished``, ``diverged_nonfinite``, ``diverged_unbounded``,
  ``invalid`` for a draw the schema rejects, ``error`` for a run that raised a
  numerical error) and ``reason`` (a sentence);
- ``t_end_s``, ``settling_time_s``, ``max_position_error_m``,
  ``final_position_error_m``, ``max_attitude_error_deg``,
  ``final_attitude_error_deg``, ``max_force_normal_N``,
  ``final_force_normal_N``, ``time_saturated_s`` (summed over rotors) and
  ``time_saturated_s_1`` .. ``time_saturated_s_6`` (per rotor),
  ``energy_balance_residual_J`` (see :meth:`phuav.Result.summary`);
- ``wall_time_s`` (of that run) and ``worker`` (``host:pid`` that ran it).

Files and resuming
------------------
``DIR/sweep.json`` records the sweep (scenario and a hash of its file, N,
seed, vary, overrides, duration).  Each finished chunk of runs is written at
once to ``DIR/parts/chunk-FIRSTID.parquet`` (written to a temporary name, then
renamed, so a part is whole or absent).  At the end the parts are combined
into ``DIR/results.parquet`` (each run once, even if a retried task delivered
a chunk twice) and a figure ``DIR/summary.png``.  Running the same command
again after an interruption (Ctrl-C, a killed job, a lost node) runs only the
missing run ids; a different sweep into the same DIR is refused.

Execution
---------
Locally, chunks of run ids go to a :class:`concurrent.futures.ProcessPoolExecutor`
(``workers`` processes, default: the usable cores); the compiled kernel is
warmed in the parent first.  With ``scheduler="tcp://HOST:PORT"`` the chunks
are submitted to a Dask cluster (``pip install 'phuav[dask]'``) with
``retries=2``; a worker that dies has its chunks rescheduled by Dask.  The
parent writes the part files, so the workers need no shared file system (only
phuav installed).
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import hashlib
import importlib.util
import json
import math
import os
import re
import signal
import socket
import sys
import threading
import time
import types
import typing
import uuid
import warnings
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CONVERGED_ATTITUDE_DEG",
    "CONVERGED_POSITION_M",
    "DaskMissingError",
    "Distribution",
    "SweepInterrupted",
    "add_sweep_arguments",
    "parse_vary",
    "plot_summary",
    "run_sweep",
    "run_sweep_cli",
    "summary_text",
]


def _parse_value(text: str):
    """A TOML value (see :func:`phuav.schema._parse_value`); the schema (pydantic)
    is imported on first use, so that ``phuav`` builds its parser quickly."""
    from phuav.app.schema import _parse_value as parse

    return parse(text)


#: A finished run counts as converged when its final position error (m) is below this ...
CONVERGED_POSITION_M = 0.05
#: ... and its final attitude error (deg) below this.
CONVERGED_ATTITUDE_DEG = 2.0

_FORMAT = 1
_DASK_HINT = "phuav sweep --scheduler needs Dask: pip install 'phuav[dask]'"
_KINDS = ("uniform", "normal", "loguniform", "choice", "scale")
_KEY_RE = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\[(\d+)\])?$")


class DaskMissingError(ImportError, ValueError):
    """``scheduler=`` was given but Dask (``dask.distributed``) is not installed.

    Also a :class:`ValueError`, so ``phuav sweep`` reports it in one line.
    """


class SweepInterrupted(KeyboardInterrupt):
    """A sweep was interrupted; what finished is saved and a rerun resumes it."""

    def __init__(self, message: str, *, done: int, n: int, out: Path):
        super().__init__(message)
        self.done, self.n, self.out = done, n, out


# ================================================================== distributions
@dataclasses.dataclass(frozen=True)
class Distribution:
    """What one ``--vary FIELD=SPEC`` draws.

    Attributes
    ----------
    key : the field as written, e.g. ``"vehicle.mass"`` or ``"environment.wind.mean[1]"``.
    path : the dotted field path (without the index).
    index : the entry of a vector field, or None.
    kind : ``"uniform"``, ``"normal"``, ``"loguniform"``, ``"choice"`` or ``"scale"``.
    params : (LOW, HIGH), (MEAN, STD), or the choices.
    vtype : ``"float"``, ``"int"`` or ``"other"`` (strings, booleans: choice only);
        filled in when the field is checked against the schema.
    base : the scenario's value (the vector for an indexed or scaled vector field).
    """

    key: str
    path: str
    index: int | None
    kind: str
    params: tuple
    vtype: str = "float"
    base: Any = None

    @property
    def spec(self) -> str:
        """The canonical ``FIELD=SPEC`` text (recorded in ``sweep.json``)."""
        if self.kind == "choice":
            vals = ",".join(_toml_value(v) for v in self.params)
            return f"{self.key}=choice:{vals}"
        return f"{self.key}={self.kind}:" + ":".join(repr(float(p)) for p in self.params)

    def edges(self) -> list:
        """The values (or factors) whose validity is checked before a sweep starts."""
        if self.kind == "normal":
            return [self.params[0]]
        if self.kind == "choice":
            return list(self.params)
        lo, hi = self.params
        if self.vtype == "int":
            return [int(lo), int(hi)]
        return [lo, hi] if lo != hi else [lo]

    def draw(self, rng: np.random.Generator):
        """One value (for ``scale``: the factor) from ``rng``."""
        k, p = self.kind, self.params
        if k == "choice":
            return p[int(rng.integers(len(p)))]
        if k == "normal":
            return float(rng.normal(p[0], p[1]))
        if k == "loguniform":
            return float(math.exp(rng.uniform(math.log(p[0]), math.log(p[1]))))
        if self.vtype == "int":
            return int(rng.integers(int(p[0]), int(p[1]) + 1))
        return float(rng.uniform(p[0], p[1]))

    def apply(self, value, current: dict) -> None:
        """Put the override for a drawn ``value`` into ``current`` (field path → value)."""
        if self.kind == "scale":
            if isinstance(self.base, list):
                if self.index is None:
                    current[self.path] = [b * value for b in self.base]
                    return
                value = self.base[self.index] * value
            else:
                current[self.path] = self.base * value
                return
        if self.index is None:
            current[self.path] = value
            return
        vec = list(current.get(self.path, self.base))
        vec[self.index] = value
        current[self.path] = vec


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def _number(text: str, key: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ValueError(
            f"--vary {key}: {what} must be a number; got {text!r} "
            "(forms: LOW:HIGH, normal:MEAN:STD, loguniform:LOW:HIGH, choice:A,B,C, scale:LOW:HIGH)"
        ) from None
    if not math.isfinite(x):
        raise ValueError(f"--vary {key}: {what} must be finite; got {text!r}")
    return x


def parse_vary(text: str, spec: str | tuple | list | None = None) -> Distribution:
    """Parse one ``FIELD=SPEC`` (or a field and its spec) into a :class:`Distribution`.

    Parameters
    ----------
    text : ``"FIELD=SPEC"``, or the FIELD alone when ``spec`` is given.
    spec : ``"LOW:HIGH"``, ``"normal:MEAN:STD"``, ``"loguniform:LOW:HIGH"``,
        ``"choice:A,B,C"``, ``"scale:LOW:HIGH"``, or a tuple ``(LOW, HIGH)``
        (uniform) or a list of choices.

    Raises
    ------
    ValueError
        when the text is not one of these forms; the message shows them.
    """
    if spec is None:
        if "=" not in text:
            raise ValueError(
                f"--vary {text!r} must look like FIELD=SPEC, e.g. vehicle.mass=1.6:1.9"
            )
        key, spec = (s.strip() for s in text.split("=", 1))
    else:
        key = text.strip()
    m = _KEY_RE.match(key)
    if not m:
        raise ValueError(
            f"--vary {key!r}: a field is a dotted path like vehicle.mass or "
            "environment.wind.mean[1]"
        )
    path, index = m.group(1), (int(m.group(2)) if m.group(2) is not None else None)
    if isinstance(spec, tuple):
        if len(spec) != 2:
            raise ValueError(f"--vary {key}: a tuple spec is (LOW, HIGH); got {spec!r}")
        spec = f"{spec[0]}:{spec[1]}"
    elif isinstance(spec, list):
        spec = "choice:" + ",".join(_toml_value(v) for v in spec)
    elif not isinstance(spec, str):
        raise ValueError(f"--vary {key}: the spec must be a string like 1.6:1.9; got {spec!r}")
    parts = spec.split(":")
    head = parts[0].strip().lower()
    if head == "choice":
        body = spec.split(":", 1)[1] if ":" in spec else ""
        vals = [_parse_value(v.strip()) for v in body.split(",") if v.strip()]
        if not vals:
            raise ValueError(f"--vary {key}=choice: give at least one value, e.g. choice:A,B,C")
        if any(isinstance(v, (list, dict)) for v in vals):
            raise ValueError(f"--vary {key}: choice values must be numbers, booleans or strings")
        nums = [isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals]
        if any(nums) and not all(nums):
            raise ValueError(
                f"--vary {key}: choice values must all be numbers or all be words; got {body!r}"
            )
        if all(nums) and any(isinstance(v, float) for v in vals):
            vals = [float(v) for v in vals]
        return Distribution(key, path, index, "choice", tuple(vals))
    if head in _KINDS:
        kind, nums_txt = head, parts[1:]
    elif len(parts) == 2:
        kind, nums_txt = "uniform", parts
    else:
        raise ValueError(
            f"--vary {key}={spec}: unknown distribution; use LOW:HIGH, normal:MEAN:STD, "
            "loguniform:LOW:HIGH, choice:A,B,C or scale:LOW:HIGH"
        )
    if len(nums_txt) != 2:
        want = "MEAN:STD" if kind == "normal" else "LOW:HIGH"
        raise ValueError(f"--vary {key}={spec}: {kind} takes two numbers, {kind}:{want}")
    a = _number(nums_txt[0], key, "MEAN" if kind == "normal" else "LOW")
    b = _number(nums_txt[1], key, "STD" if kind == "normal" else "HIGH")
    if kind == "normal":
        if b < 0:
            raise ValueError(f"--vary {key}={spec}: the standard deviation must be >= 0")
    elif a > b:
        raise ValueError(f"--vary {key}={spec}: LOW must not exceed HIGH (swap them)")
    if kind == "loguniform" and a <= 0:
        raise ValueError(f"--vary {key}={spec}: loguniform needs 0 < LOW")
    return Distribution(key, path, index, kind, (a, b))


def _as_distributions(vary) -> list[Distribution]:
    if vary is None:
        return []
    if isinstance(vary, str):
        vary = [vary]
    if isinstance(vary, dict):
        out = [d if isinstance(d, Distribution) else parse_vary(k, d) for k, d in vary.items()]
    else:
        out = [v if isinstance(v, Distribution) else parse_vary(v) for v in vary]
    seen: dict[str, str] = {}
    for d in out:
        if d.key in seen:
            raise ValueError(f"--vary {d.key} is given twice; keep one")
        other = [k for k in seen if _path_of(k) == d.path and (k == d.path or d.key == d.path)]
        if other:
            raise ValueError(
                f"--vary {d.key} and --vary {other[0]} change the same field; vary either the "
                "whole field or its entries"
            )
        seen[d.key] = d.path
    return out


def _path_of(key: str) -> str:
    return key.split("[", 1)[0]


# ================================================================== schema checks
def _leaf_type(ann) -> str:
    """'float', 'int', 'bool', 'str', 'vector' (list of numbers) or 'other'."""
    origin = typing.get_origin(ann)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        return _leaf_type(args[0]) if len(args) == 1 else "other"
    if origin is typing.Literal:
        return "str"
    if origin is list:
        (arg,) = typing.get_args(ann) or (None,)
        return "vector" if arg in (float, int) else "other"
    if ann is bool:
        return "bool"
    if ann is int:
        return "int"
    if ann is float:
        return "float"
    if ann is str:
        return "str"
    return "other"


def _resolve(d: Distribution, base) -> Distribution:
    """Check ``d``'s field against the schema; fill in its type and the scenario's value."""
    from phuav.app.schema import Scenario, _submodel

    model, obj = Scenario, base
    keys = d.path.split(".")
    for depth, k in enumerate(keys):
        f = model.model_fields.get(k)
        if f is None:
            scope = ".".join(keys[:depth])
            names = [f"{scope}.{n}" if scope else n for n in model.model_fields]
            cands = difflib.get_close_matches(d.path, names, n=1, cutoff=0.5)
            if not cands:
                cands = [
                    f"{scope}.{c}" if scope else c
                    for c in difflib.get_close_matches(k, list(model.model_fields), n=1, cutoff=0.5)
                ]
            hint = f"; did you mean '{cands[0]}'?" if cands else ""
            where = f"in {scope}" if scope else "at the top level"
            raise ValueError(
                f"--vary {d.key}: unknown field '{k}' {where}{hint} "
                "(`phuav show NAME` prints a scenario's fields)"
            )
        obj = getattr(obj, k, None) if obj is not None else None
        sub = _submodel(f.annotation, in_lists=False)  # a list of tables is a value here
        if depth < len(keys) - 1:
            if sub is None:
                raise ValueError(
                    f"--vary {d.key}: '{'.'.join(keys[: depth + 1])}' is a value, not a table"
                )
            if obj is None:  # an optional table the scenario leaves out: its defaults
                try:
                    obj = sub()
                except ValueError:
                    obj = None
            model = sub
            continue
        if sub is not None:
            raise ValueError(
                f"--vary {d.key}: '{d.path}' is a table; vary one of its fields, e.g. "
                f"{d.path}.{next(iter(sub.model_fields))}"
            )
        leaf = _leaf_type(f.annotation)
        value = obj if obj is not None else (None if f.is_required() else f.get_default())
    return _check_leaf(d, leaf, value)


def _check_leaf(d: Distribution, leaf: str, value) -> Distribution:
    key, kind = d.key, d.kind
    if leaf == "other":
        raise ValueError(f"--vary {key}: this field cannot be sampled (only numbers and words)")
    if leaf == "vector":
        vec = [float(x) for x in (value or [])]
        if d.index is None:
            if kind != "scale":
                raise ValueError(
                    f"--vary {key}: {d.path} is a list of {len(vec)} numbers; scale all its "
                    f"entries with {d.path}=scale:LOW:HIGH or vary one with {d.path}[0]=LOW:HIGH"
                )
        elif not 0 <= d.index < len(vec):
            raise ValueError(
                f"--vary {key}: {d.path} has {len(vec)} entries here; the index must be "
                f"0..{len(vec) - 1}"
            )
        if kind == "choice" and not all(isinstance(v, (int, float)) for v in d.params):
            raise ValueError(f"--vary {key}: the choices must be numbers")
        return dataclasses.replace(d, vtype="float", base=vec)
    if d.index is not None:
        raise ValueError(f"--vary {key}: {d.path} is a single value; drop the [index]")
    if leaf in ("str", "bool"):
        if kind != "choice":
            raise ValueError(
                f"--vary {key}: {d.path} is a {'word' if leaf == 'str' else 'boolean'}; "
                "use choice:A,B (e.g. "
                + ("choice:true,false)" if leaf == "bool" else "choice:body,tip)")
            )
        return dataclasses.replace(d, vtype="other", base=value)
    if kind == "choice" and not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in d.params
    ):
        raise ValueError(f"--vary {key}: {d.path} is a number; the choices must be numbers")
    if leaf == "int":
        if kind in ("normal", "loguniform", "scale"):
            raise ValueError(
                f"--vary {key}: {d.path} is an integer; use LOW:HIGH (integers, both "
                "included) or choice:A,B,C"
            )
        if kind == "uniform" and not all(float(p).is_integer() for p in d.params):
            raise ValueError(f"--vary {key}: {d.path} is an integer; LOW and HIGH must be too")
        if kind == "choice" and not all(float(p).is_integer() for p in d.params):
            raise ValueError(f"--vary {key}: {d.path} is an integer; the choices must be too")
        return dataclasses.replace(d, vtype="int", base=value)
    if kind == "scale" and value is None:
        raise ValueError(
            f"--vary {key}: {d.path} is not set in this scenario, so there is nothing to scale; "
            "give LOW:HIGH instead"
        )
    return dataclasses.replace(d, vtype="float", base=value)


# ================================================================== the job and one run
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
            and pos < CONVERGED_POSITION_M
            and np.isfinite(att)
            and att < CONVERGED_ATTITUDE_DEG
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


def _worker_init() -> None:
    """Pool workers: leave Ctrl-C to the parent, and exit when the parent is gone.

    A parent killed with SIGKILL cannot stop its pool; its workers notice that
    they were re-parented (their parent process id changes) and exit.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ppid = os.getppid()

    def watch():
        while os.getppid() == ppid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="phuav-sweep-watchdog", daemon=True).start()


# ================================================================== files
#: Environment variable of the tests' fault injection (see ``run_sweep``).
PAUSE_ENV = "PHUAV_SWEEP_PAUSE_AFTER_PARTS"

_FIRST = ["run_id", "sim_seed"]
_OUTCOMES = [
    "converged",
    "status",
    "reason",
    "t_end_s",
    "settling_time_s",
    "max_position_error_m",
    "final_position_error_m",
    "max_attitude_error_deg",
    "final_attitude_error_deg",
    "max_force_normal_N",
    "final_force_normal_N",
    "time_saturated_s",
]


def _ordered(df, inputs: list[str]):
    per_rotor = sorted(
        (c for c in df.columns if c.startswith("time_saturated_s_")),
        key=lambda c: int(c.rsplit("_", 1)[1]),
    )
    head = _FIRST + inputs + _OUTCOMES + per_rotor
    head += ["energy_balance_residual_J", "wall_time_s", "worker"]
    cols = [c for c in head if c in df.columns]
    return df[cols + [c for c in df.columns if c not in cols]]


def _atomic_parquet(df, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        df.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_part(parts: Path, rows: list[dict], inputs: list[str]) -> None:
    import pandas as pd

    df = _ordered(pd.DataFrame(rows), inputs)
    first = int(df["run_id"].min())
    _atomic_parquet(df, parts / f"chunk-{first:05d}.parquet")


def _read_parts(parts: Path, n: int):
    """The rows already done (deduplicated by run id), or None."""
    import pandas as pd

    frames = []
    for p in sorted(parts.glob("chunk-*.parquet")):
        try:
            frames.append(pd.read_parquet(p))
        except (OSError, ValueError) as e:  # unreadable: its runs are simply run again
            warnings.warn(f"ignoring unreadable part {p}: {e}", stacklevel=3)
    if not frames:
        return None
    df = pd.concat(frames, ignore_index=True)
    df = df[(df["run_id"] >= 0) & (df["run_id"] < n)]
    return df.drop_duplicates("run_id", keep="last").sort_values("run_id", ignore_index=True)


def _prepare_dir(out: Path, identity: dict) -> None:
    """Make ``out``; record the sweep in ``sweep.json``, or check that it is the same one."""
    from phuav import __version__

    out.mkdir(parents=True, exist_ok=True)
    meta = out / "sweep.json"
    parts = out / "parts"
    has_parts = parts.exists() and any(parts.glob("chunk-*.parquet"))
    if meta.exists() and has_parts:
        try:
            old = json.loads(meta.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(
                f"{meta} is not valid JSON ({e}); choose a new --out or delete {out}"
            ) from None
        old_id = {k: v for k, v in old.items() if k != "info"}
        if old_id != identity:
            diff = sorted(
                k for k in set(old_id) | set(identity) if old_id.get(k) != identity.get(k)
            )
            k = diff[0]
            raise ValueError(
                f"{out} holds a different sweep ({', '.join(diff)} differ; e.g. {k}: "
                f"{_short(old_id.get(k))} there, {_short(identity.get(k))} now); "
                f"choose a new --out (or delete {out} to start over)"
            )
    elif has_parts:
        raise ValueError(
            f"{out}/parts holds results but no sweep.json says which sweep they belong to; "
            "choose a new --out"
        )
    else:  # new, or a sweep that stopped before any run was saved: nothing to lose
        info = {"phuav_version": __version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        tmp = meta.with_name(f".sweep.json.{uuid.uuid4().hex[:8]}.tmp")
        tmp.write_text(json.dumps({**identity, "info": info}, indent=2) + "\n")
        os.replace(tmp, meta)
    parts.mkdir(exist_ok=True)


def _short(v) -> str:
    s = json.dumps(v)
    return s if len(s) <= 60 else s[:57] + "..."


# ================================================================== execution
def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _chunks(ids: list[int], size: int) -> list[list[int]]:
    return [ids[k : k + size] for k in range(0, len(ids), size)]


def _pool_context():
    import multiprocessing as mp

    # fork shares the warmed kernel with the workers for free, but is unsafe
    # when other threads run in this process (e.g. a Dask client); then a
    # fresh interpreter per worker (it loads the kernel from numba's disk cache)
    methods = mp.get_all_start_methods()
    if "fork" in methods and threading.active_count() == 1:
        return mp.get_context("fork")
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


def _execute_local(job, chunks, workers, on_done, on_start) -> None:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    if workers == 1:  # in this process: no start-up cost, plain tracebacks
        on_start()
        for ids in chunks:
            on_done(_run_chunk(job, ids))
        return
    ex = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=_pool_context(),
        initializer=_worker_init,
    )
    futures = []
    try:
        futures = [ex.submit(_run_chunk, job, ids) for ids in chunks]
        on_start()  # after the workers are forked: the progress bar runs a thread
        for f in as_completed(futures):
            on_done(f.result())
    except BaseException:
        for f in futures:
            f.cancel()
        # stop the chunks in flight now rather than waiting for them; a pool whose
        # workers were terminated can deadlock in shutdown(wait=True), so do not wait
        procs = list((getattr(ex, "_processes", None) or {}).values())
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(timeout=5)
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _check_dask() -> None:
    for mod in ("dask", "distributed"):
        if importlib.util.find_spec(mod) is None:
            raise DaskMissingError(_DASK_HINT, name=mod)


def _execute_dask(job, ids, address, chunk, on_done) -> None:
    _check_dask()
    from dask.distributed import Client, as_completed

    client = Client(address, timeout="30s")
    futures = []
    try:
        if chunk is None:
            threads = sum(client.nthreads().values()) or 1
            chunk = max(1, min(50, math.ceil(len(ids) / (4 * threads))))
        token = hashlib.sha256(json.dumps([job.sha256, job.seed]).encode()).hexdigest()[:10]
        futures = [
            client.submit(
                _run_chunk,
                job,
                c,
                retries=2,
                pure=False,
                key=f"phuav-sweep-{token}-{c[0]}-{uuid.uuid4().hex[:6]}",
            )
            for c in _chunks(ids, chunk)
        ]
        for f in as_completed(futures):
            on_done(f.result())
            f.release()  # saved: a worker lost later need not compute it again
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        client.close()


# ================================================================== the sweep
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
        strings as on the command line; see the module docstring for the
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
                try:
                    load_scenario(source, {**dict(base_ov), **ov})
                except ScenarioError as e:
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
    _prepare_dir(out, identity)
    parts = out / "parts"
    inputs = [d.key for d in dists]

    done_df = _read_parts(parts, n)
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
                _write_part(parts, rows, inputs)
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

    df = _read_parts(parts, n)
    if df is None or len(df) != n or not np.array_equal(df["run_id"].to_numpy(), np.arange(n)):
        have = 0 if df is None else len(df)
        raise RuntimeError(f"the sweep in {out} has {have} of {n} runs after running; rerun it")
    df = _ordered(df, inputs)
    _atomic_parquet(df, out / "results.parquet")
    if plot:
        plot_summary(df, inputs, out / "summary.png", title=f"{base.name}: {n} runs")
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


# ================================================================== reporting
def _outcome_to_plot(df) -> str:
    f = df.get("max_force_normal_N")
    if f is not None and np.nanmax(np.r_[f.to_numpy(dtype=float), 0.0]) > 0:
        return "max_force_normal_N"
    return "final_position_error_m"


def plot_summary(df, inputs: list[str], path=None, *, outcome: str | None = None, title=""):
    """Histogram of an outcome and its scatter against every varied input.

    Converged runs are blue, the others red.  ``outcome`` defaults to the
    largest contact force when there was contact, else the final position
    error (log scale when it spans more than a factor 100).  Returns the
    :class:`matplotlib.figure.Figure` (saved to ``path`` when given).
    """
    from matplotlib.figure import Figure

    outcome = outcome or _outcome_to_plot(df)
    if outcome not in df.columns:
        raise ValueError(f"outcome {outcome!r} is not a column; pick one of {list(df.columns)}")
    y = df[outcome].to_numpy(dtype=float)
    ok = df["converged"].to_numpy(dtype=bool) if "converged" in df else np.zeros(len(df), bool)
    fin = np.isfinite(y)
    k = 1 + len(inputs)
    ncol = min(k, 3)
    nrow = math.ceil(k / ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.3 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    groups = [(ok, "tab:blue", "converged"), (~ok, "tab:red", "not converged")]
    ax = axes[0]
    data = [y[m & fin] for m, _, _ in groups]
    nb = min(30, max(5, int(np.sqrt(fin.sum())) + 1))
    log = bool(fin.any() and np.all(y[fin] > 0) and y[fin].max() > 100 * y[fin].min())
    if fin.any():
        if log:
            bins = np.geomspace(y[fin].min(), y[fin].max(), nb + 1)
            ax.set_xscale("log")
        else:
            bins = np.histogram_bin_edges(y[fin], bins=nb)
        ax.hist(
            data,
            bins=bins,
            stacked=True,
            color=[c for _, c, _ in groups],
            label=[f"{lab} ({int(m.sum())})" for m, _, lab in groups],
        )
    ax.set_xlabel(outcome)
    ax.set_ylabel("runs")
    lost = int((~fin).sum())
    ax.set_title(f"{title}" + (f" ({lost} not finite, not shown)" if lost else ""), fontsize=9)
    if fin.any():
        ax.legend(fontsize=8)
    for ax, name in zip(axes[1:], inputs):
        x = df[name].to_numpy()
        if x.dtype == bool:
            x = x.astype(int)
        for m, c, lab in groups:
            sel = m & fin
            if sel.any():
                ax.scatter(x[sel], y[sel], s=14, color=c, alpha=0.8, label=lab)
        ax.set_xlabel(name)
        ax.set_ylabel(outcome)
        if log:
            ax.set_yscale("log")
    for ax in axes[k:]:
        ax.set_visible(False)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def summary_text(df) -> str:
    """A few lines on a sweep's table: runs, converged, diverged, throughput."""
    n = len(df)
    conv = int(df["converged"].sum())
    status = df["status"].value_counts()
    div = int(sum(v for k, v in status.items() if str(k).startswith("diverged")))
    lines = [
        f"{df.attrs.get('scenario', 'sweep')}: {n} runs, {conv} converged "
        f"({100.0 * conv / max(n, 1):.1f} %), {div} diverged"
    ]
    other = {k: int(v) for k, v in status.items() if k in ("invalid", "error")}
    if other:
        lines.append("  " + ", ".join(f"{v} {k}" for k, v in other.items()) + " (see 'reason')")
    ex = df.attrs.get("executed")
    if ex is not None:
        if ex:
            lines.append(
                f"  ran {ex} runs in {df.attrs['wall_time_s']:.1f} s wall time "
                f"({df.attrs['runs_per_s']:.2f} runs/s, workers: {df.attrs['workers']})"
            )
        else:
            lines.append("  all runs were already done (resumed); nothing ran")
    if "out" in df.attrs:
        lines.append(f"  wrote {df.attrs['out']}/results.parquet")
    return "\n".join(lines)


# ================================================================== command line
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
        except SweepInterrupted as e:
            print(f"phuav: {e}", file=sys.stderr)
            raise
    print(summary_text(df))
    if not args.no_plot:
        print(f"  wrote {Path(out) / 'summary.png'}")
    return 0
