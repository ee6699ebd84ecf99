"""Independent jobs on both cores: :func:`parallel_map`.

The course's machines have two cores and every trainer uses one torch thread,
so work made of independent jobs (students of a sweep, conditions of a
replay, planned episodes) runs on two processes. Each job must fix its own
randomness (its seeds are in its arguments): a job then gives the same bits in
a worker as in the parent, and the result does not depend on how the jobs are
dealt. Workers draw no progress bars; ``desc`` gives the parent one over the jobs.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable, TypeVar

from .progress import progress_bar

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """One per core this process may use, at most 2 (``LUNARLAB_WORKERS`` overrides it)."""
    if os.environ.get("LUNARLAB_WORKERS"):
        return max(1, int(os.environ["LUNARLAB_WORKERS"]))
    return min(len(os.sched_getaffinity(0)), 2)


def parallel_map(fn: Callable[[T], R], jobs: Iterable[T], workers: int | None = None,
                 desc: str | None = None) -> list[R]:
    """``[fn(job) for job in jobs]``, in order, on up to ``workers`` forked processes
    (default :func:`default_workers`). One worker, or one job, runs in this process.
    ``fn`` may be a closure: the workers are forked, so nothing needs pickling but
    the jobs and the results. ``desc``: a progress bar over the jobs, so named."""
    jobs = list(jobs)
    workers = min(default_workers() if workers is None else int(workers), len(jobs))
    bar = progress_bar(total=len(jobs), desc=desc, disable=desc is None)
    if workers <= 1:
        results = []
        for job in jobs:
            results.append(fn(job))
            bar.update(1)
        bar.close()
        return results
    global _FN
    _FN, results = fn, []
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
            for result in pool.map(_call, jobs):
                results.append(result)
                bar.update(1)
    finally:
        _FN = None
        bar.close()
    return results


_FN: Callable | None = None


def _call(job):
    os.environ["LUNARLAB_PROGRESS"] = "0"     # a worker draws no bars: the parent's counts the jobs
    return _FN(job)
