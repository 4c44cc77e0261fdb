"""Local execution: chunks of run ids on a pool of worker processes (or in this one)."""

from __future__ import annotations

import os
import signal
import threading
import time

from phuav.app.sweep.job import _run_chunk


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
