"""Independent jobs on both cores: :func:`parallel_map`.

The course's machines have two cores and every trainer uses one torch thread,
so work made of independent jobs (students of a sweep, conditions of a
replay, planned episodes) runs on two processes. Each job must fix its own
randomness (its seeds are in its arguments): a job then gives the same bits in
a worker as in the parent, and the result does not depend on how the jobs are
dealt. Workers draw no progress bars; ``desc`` gives the parent one over the jobs.

Workers are forked, which only Linux does safely (macOS may crash a forked
process that uses its system libraries, Windows cannot fork): elsewhere the
jobs run one after another in this process, with the same results.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable, TypeVar

from .progress import progress_bar

T = TypeVar("T")
R = TypeVar("R")


def cpu_seconds() -> float:
    """CPU seconds used so far by this process and by the workers it forked that have
    finished (on a platform without the ``resource`` module, this process's alone). Their
    difference across a piece of work is what it cost on this machine, however many other
    processes shared the cores meanwhile; wall-clock time is not."""
    try:
        import resource
    except ImportError:
        return time.process_time()
    own, workers = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + workers.ru_utime + workers.ru_stime


def can_fork() -> bool:
    """Whether this platform forks workers safely (Linux)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def default_workers() -> int:
    """One per core this process may use, at most 2; 1 where workers cannot be forked.
    ``LUNARLAB_WORKERS`` (a positive integer) overrides it."""
    setting = os.environ.get("LUNARLAB_WORKERS", "").strip()
    if setting:
        if not (setting.isdigit() and int(setting) >= 1):
            raise ValueError(f"LUNARLAB_WORKERS must be a positive integer, got {setting!r}")
        return int(setting)
    if not can_fork():
        return 1
    return min(len(os.sched_getaffinity(0)), 2)


def parallel_map(fn: Callable[[T], R], jobs: Iterable[T], workers: int | None = None,
                 desc: str | None = None) -> list[R]:
    """``[fn(job) for job in jobs]``, in order, on up to ``workers`` forked processes
    (default :func:`default_workers`). One worker, one job, or a platform that cannot
    fork (:func:`can_fork`), runs them in this process.
    ``fn`` may be a closure: the workers are forked, so nothing needs pickling but
    the jobs and the results. ``desc``: a progress bar over the jobs, so named."""
    jobs = list(jobs)
    workers = min(default_workers() if workers is None else int(workers), len(jobs))
    if not can_fork():
        workers = 1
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
