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
  :data:`CONVERGED_ATTITUDE_DEG` (2 deg), the tolerances of the settling time
  (``POS_TOL`` and ``ATT_TOL_DEG`` of :mod:`phuav.sim.results`, of which these
  names are aliases).  (A push into a wall is, by design, never "converged":
  its set-point is inside the wall; look at the forces.)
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

Modules
-------
:mod:`~phuav.app.sweep.spec`
    the ``--vary`` grammar (:class:`Distribution`, :func:`parse_vary`) and
    the check of each field against the scenario schema;
:mod:`~phuav.app.sweep.job`
    what a worker runs: the picklable job and one run's row;
:mod:`~phuav.app.sweep.runner`
    local execution on a process pool;
:mod:`~phuav.app.sweep.dask`
    the Dask backend;
:mod:`~phuav.app.sweep.parts`
    ``sweep.json``, the part files and resuming;
:mod:`~phuav.app.sweep.run`
    :func:`run_sweep`, which checks, runs and combines;
:mod:`~phuav.app.sweep.summary`
    the summary figure and text;
:mod:`~phuav.app.sweep.cli`
    the ``phuav sweep`` arguments and command.

Importing this package loads only numpy (the command line builds its parser
from it); the schema, the simulator and pandas are imported when a sweep runs.
"""

from __future__ import annotations

from phuav.app.sweep.cli import add_sweep_arguments, run_sweep_cli
from phuav.app.sweep.dask import DaskMissingError
from phuav.app.sweep.run import PAUSE_ENV as PAUSE_ENV  # the tests' fault injection
from phuav.app.sweep.run import SweepInterrupted, run_sweep
from phuav.app.sweep.spec import Distribution, parse_vary
from phuav.app.sweep.summary import plot_summary, summary_text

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

#: A finished run counts as converged when its final position error (m) is below
#: CONVERGED_POSITION_M and its final attitude error (deg) below CONVERGED_ATTITUDE_DEG:
#: phuav.sim.results' POS_TOL and ATT_TOL_DEG, read on first use (that module loads numba).
_TOLERANCES = {"CONVERGED_POSITION_M": "POS_TOL", "CONVERGED_ATTITUDE_DEG": "ATT_TOL_DEG"}


def __getattr__(name: str):
    if name in _TOLERANCES:
        from phuav.sim import results

        value = getattr(results, _TOLERANCES[name])
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
