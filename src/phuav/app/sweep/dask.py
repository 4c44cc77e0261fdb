"""The Dask backend: chunks of run ids submitted to a Dask cluster (``phuav[dask]``).

A worker that dies has its chunks rescheduled by Dask (``retries=2``); the
parent writes the part files, so the workers need no shared file system.  A
chunk whose worker dies at every try (Dask's ``KilledWorker``) gets rows that
say so, and the sweep goes on (Dask blames every task its dying worker held,
so with tasks queued on the workers an innocent chunk can share that fate).  A
cluster left with no workers at all for :data:`NO_WORKERS_TIMEOUT_S` seconds
(``PHUAV_DASK_NO_WORKERS_S`` overrides it) stops the sweep with one line,
keeping what is done.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import os
import time
import uuid

from phuav.app.sweep.job import _run_chunk
from phuav.app.sweep.runner import _chunks

__all__ = ["DaskMissingError", "NoWorkersError", "NO_WORKERS_TIMEOUT_S"]

#: Seconds a sweep waits for a cluster that has no workers before it stops.
NO_WORKERS_TIMEOUT_S = 60.0

_DASK_HINT = "phuav sweep --scheduler needs Dask: pip install 'phuav[dask]'"


class DaskMissingError(ImportError, ValueError):
    """``scheduler=`` was given but Dask (``dask.distributed``) is not installed.

    Also a :class:`ValueError`, so ``phuav sweep`` reports it in one line.
    """


class NoWorkersError(RuntimeError):
    """The Dask cluster has had no workers for the timeout: the sweep stopped."""


def _no_workers_timeout() -> float:
    v = os.environ.get("PHUAV_DASK_NO_WORKERS_S")
    if not v:
        return NO_WORKERS_TIMEOUT_S
    try:
        t = float(v)
    except ValueError:
        t = math.nan
    if not (math.isfinite(t) and t > 0):
        raise ValueError(
            f"PHUAV_DASK_NO_WORKERS_S must be a number of seconds > 0; got {v!r} "
            f"(unset it for the default, {NO_WORKERS_TIMEOUT_S:g} s)"
        )
    return t


def _check_dask() -> float:
    """Refuse a missing Dask or a bad ``PHUAV_DASK_NO_WORKERS_S`` before anything
    runs; returns the no-workers timeout (s)."""
    timeout = _no_workers_timeout()
    for mod in ("dask", "distributed"):
        if importlib.util.find_spec(mod) is None:
            raise DaskMissingError(_DASK_HINT, name=mod)
    return timeout


def _execute_dask(job, ids, address, chunk, on_done) -> None:
    timeout = _check_dask()
    from dask.distributed import Client, as_completed
    from distributed import KilledWorker

    from phuav.app.sweep.job import _failed_row

    client = Client(address, timeout="30s")
    futures = []
    try:
        if chunk is None:
            threads = sum(client.nthreads().values()) or 1
            chunk = max(1, min(50, math.ceil(len(ids) / (4 * threads))))
        token = hashlib.sha256(json.dumps([job.sha256, job.seed]).encode()).hexdigest()[:10]
        chunks = _chunks(ids, chunk)
        futures = [
            client.submit(
                _run_chunk,
                job,
                c,
                retries=2,
                pure=False,
                key=f"phuav-sweep-{token}-{c[0]}-{uuid.uuid4().hex[:6]}",
            )
            for c in chunks
        ]
        runs_of = {f.key: c for f, c in zip(futures, chunks)}
        ac = as_completed(futures)
        alone_since = None  # when the cluster was last seen without workers
        checked = time.monotonic()
        while not ac.is_empty():
            batch = ac.next_batch(block=False)
            for f in batch:
                try:
                    rows = f.result()
                except KilledWorker as e:  # its worker died every time Dask tried it
                    c = runs_of[f.key]
                    why = (f"a Dask worker died running its chunk (runs {c[0]}-{c[-1]}) at "
                           "every try (killed, or out of memory?): "
                           f"{str(e).splitlines()[0]}")  # fmt: skip
                    rows = [_failed_row(job, i, why) for i in c]
                on_done(rows)
                f.release()  # saved: a worker lost later need not compute it again
            if batch:
                alone_since = None  # a result came: there was a worker
                continue
            time.sleep(0.05)
            now = time.monotonic()
            if now - checked < 1.0:
                continue
            checked = now
            if client.scheduler_info().get("workers"):
                alone_since = None
            elif alone_since is None:
                alone_since = now
            elif now - alone_since > timeout:
                raise NoWorkersError(
                    f"the Dask cluster at {address} has had no workers for {timeout:g} s"
                )
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        client.close()
