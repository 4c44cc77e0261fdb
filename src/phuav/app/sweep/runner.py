"""Local execution: chunks of run ids on a pool of worker processes (or in this one)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

from phuav.app.sweep.job import _run_chunk

#: the worker's copy of the parent's KILL_ENV at the pool's start (tests only)
_KILL_SPEC = ""


def _worker_init(kill_spec: str = "") -> None:
    """Pool workers: leave Ctrl-C to the parent, and exit when the parent is gone.

    A parent killed with SIGKILL cannot stop its pool; its workers notice that
    they were re-parented (their parent process id changes) and exit.
    ``kill_spec`` is the parent's :data:`KILL_ENV` (passed, not inherited: a
    forkserver started earlier would hand its workers a stale environment).
    """
    global _KILL_SPEC
    _KILL_SPEC = kill_spec
    if kill_spec == "start":
        os._exit(1)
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


#: How many times a run is tried when the worker process running it dies
#: (killed, or crashed: out of memory ...); then its row says so and the sweep goes on.
MAX_ATTEMPTS = 3
#: Fault injection for the tests: ``RUN_ID`` makes the worker running that run
#: die (SIGKILL) every time; ``RUN_ID:PATH`` only while PATH does not exist
#: (it is created first, so the retry runs); ``start`` makes every worker die
#: as it starts, before it runs anything.
KILL_ENV = "PHUAV_SWEEP_TEST_KILL_RUN"


def _marked_chunk(job, ids, key, marks):
    """A pool task: note that chunk ``key`` started (a file in ``marks``: a worker
    killed at any moment cannot leave it half-written), then run it."""
    Path(marks, f"{key}.started").touch()
    spec = _KILL_SPEC
    if spec:
        rid, _, once = spec.partition(":")
        if int(rid) in ids and not (once and Path(once).exists()):
            if once:
                Path(once).touch()
            os.kill(os.getpid(), signal.SIGKILL)
    return _run_chunk(job, ids)


def _execute_local(job, chunks, workers, on_done, on_start) -> None:
    """Run ``chunks`` on ``workers`` processes (or in this one), calling
    ``on_done(rows)`` as each finishes.

    A worker that dies costs only the chunks it was running.  Those (the ones
    that had started and not finished: one of them killed it, the others were
    its neighbours on other workers) are run again *alone*, one chunk in a pool
    of one worker, so that a death there names its chunk; a chunk found so is
    split into single runs, each tried alone up to :data:`MAX_ATTEMPTS` times,
    and a run that still kills its worker gets a row that says so.  The chunks
    that had not started go back to the full pool."""
    if workers == 1:  # in this process: no start-up cost, plain tracebacks
        on_start()
        for ids in chunks:
            on_done(_run_chunk(job, ids))
        return
    import shutil
    import tempfile

    todo = [(list(ids), 0) for ids in chunks]  # (run ids, deaths seen running them alone)
    suspects: list = []
    marks = tempfile.mkdtemp(prefix="phuav-sweep-marks-")
    first = True
    idle = 0  # pools in a row that died before any chunk started
    try:
        while todo or suspects:
            if todo:
                n_before = len(todo)
                todo, hit = _pool_round(job, todo, workers, on_done,
                                        on_start if first else None, marks)  # fmt: skip
                first = False
                suspects += hit
                idle = idle + 1 if todo and not hit and len(todo) == n_before else 0
            else:
                ids, tries = suspects.pop(0)
                waiting, hit = _pool_round(job, [(ids, tries)], 1, on_done, None, marks)
                if waiting:  # the lone worker died before it started the chunk
                    suspects.insert(0, (ids, tries))
                    idle += 1
                elif hit:  # alone in its pool, it killed its worker
                    idle = 0
                    tries += 1
                    if len(ids) > 1:
                        suspects += [([i], tries - 1) for i in ids]  # find which of its runs
                    elif tries >= MAX_ATTEMPTS:
                        on_done([_lost_row(job, i, tries) for i in ids])
                    else:
                        suspects.append((ids, tries))
                else:
                    idle = 0  # it ran: it was a neighbour of the run that killed
            if idle >= MAX_ATTEMPTS:
                raise ChildProcessError(
                    f"the sweep's worker processes died {idle} times before running "
                    "anything (killed at start-up, out of memory, a broken install?); the "
                    "finished runs are saved: run the same command again, or with --workers 1"
                )
    finally:
        shutil.rmtree(marks, ignore_errors=True)


def _pool_round(job, todo, workers, on_done, on_start, marks):
    """One pool for the chunks ``todo``.  Returns (the chunks that had not
    started, the chunks that had started but not finished) when a worker died,
    ([], []) when all finished."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    for f in Path(marks).iterdir():
        f.unlink()
    ex = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=_pool_context(),
        initializer=_worker_init,
        initargs=(os.environ.get(KILL_ENV, ""),),
    )
    futures = {}
    finished = set()
    try:
        try:  # a worker may die while chunks are still being submitted, too
            for key, (ids, _) in enumerate(todo):
                futures[ex.submit(_marked_chunk, job, ids, key, marks)] = key
            if on_start is not None:
                on_start()  # after the workers are forked: the progress bar runs a thread
            for f in as_completed(futures):
                on_done(f.result())
                finished.add(futures[f])
        except BrokenProcessPool:
            pass
        else:
            ex.shutdown(wait=True)
            return [], []
    except BaseException:
        _stop_pool(ex, futures)
        raise
    _stop_pool(ex, futures)
    started = {int(p.name.split(".")[0]) for p in Path(marks).iterdir()}
    waiting = [c for k, c in enumerate(todo) if k not in finished and k not in started]
    running = [c for k, c in enumerate(todo) if k not in finished and k in started]
    return waiting, running


def _lost_row(job, i, tries):
    from phuav.app.sweep.job import _failed_row

    return _failed_row(
        job,
        i,
        f"the worker process died running it alone, {tries} times (killed, or "
        "crashed: out of memory?); the other runs went on without it",
    )


def _stop_pool(ex, futures):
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
