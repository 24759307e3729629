"""Running a batch here: in this process, or on a pool of spawned worker processes that end with their parent."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

from engine.errors import MienError
from engine.workflows.batch import BatchSettings, Job, JobResult, worker_state, process


def run_local(jobs: Sequence[Job], settings: BatchSettings, workers: int = 1,
              on_result: Callable[[JobResult], None] | None = None) -> list[JobResult]:
    """Process ``jobs`` in this process (``workers=1``) or on a pool of ``workers`` processes.

    Parameters
    ----------
    jobs : sequence of Job
        The photos to do.
    settings : BatchSettings
        What to render.
    workers : int, default 1
        1: this process; more: a pool of spawned processes.
    on_result : callable or None
        Called with each result as it arrives (the progress line).

    Returns
    -------
    list of JobResult
        One per job.

    Raises
    ------
    MienError
        A pool worker died (killed by the system or a signal): the pool cannot go on.
    """
    results = []
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            results.append(process(job, settings))
            if on_result:
                on_result(results[-1])
        return results
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # spawn: a fresh interpreter per worker (forking a process that holds OpenCV's and BLAS's threads can hang)
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("spawn"),
                             initializer=_init_worker, initargs=(settings.model,)) as pool:
        futures = [pool.submit(process, job, settings) for job in jobs]
        try:
            for fut in as_completed(futures):
                results.append(fut.result())
                if on_result:
                    on_result(results[-1])
        except BrokenProcessPool:  # a worker was killed (the system out of memory, a kill -9): the pool is gone
            raise MienError(f"a worker process died (killed, or out of memory?) after {len(results)} of "
                            f"{len(jobs)} photos; the finished ones are kept: run the same command again to resume "
                            "(fewer --workers use less memory)") from None
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    return results


def _init_worker(model_path: str | None) -> None:
    _exit_with_parent()
    import engine  # noqa: F401  (single-threaded BLAS before numpy loads)

    worker_state(model_path)


def _exit_with_parent() -> None:
    """In a pool worker: end this process as soon as its parent is gone. A parent killed by SIGKILL closes no pipe
    the worker reads from, so the worker would wait on it for good, holding its model (about 120 MB); the parent's
    sentinel (the end of a pipe only the parent holds open) becomes readable when it dies."""
    import multiprocessing as mp
    import threading
    from multiprocessing.connection import wait

    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="mien-exit-with-parent", daemon=True).start()
