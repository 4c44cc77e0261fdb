"""The Dask backend: chunks of run ids submitted to a Dask cluster (``phuav[dask]``).

A worker that dies has its chunks rescheduled by Dask (``retries=2``); the
parent writes the part files, so the workers need no shared file system.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import uuid

from phuav.app.sweep.job import _run_chunk
from phuav.app.sweep.runner import _chunks

__all__ = ["DaskMissingError"]

_DASK_HINT = "phuav sweep --scheduler needs Dask: pip install 'phuav[dask]'"


class DaskMissingError(ImportError, ValueError):
    """``scheduler=`` was given but Dask (``dask.distributed``) is not installed.

    Also a :class:`ValueError`, so ``phuav sweep`` reports it in one line.
    """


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
