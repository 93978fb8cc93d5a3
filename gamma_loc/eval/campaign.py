"""Running many independent trials: seeding, a process pool, progress bars, CPU accounting.

Seeds: every task gets a ``numpy.random.SeedSequence`` built from the campaign seed and the task's
key (e.g. ``(trial, mode)``), so a trial's outcome does not depend on ``--jobs``, on the order the
pool runs tasks in, or on which other trials run. Tasks that should share random numbers (the
same start position for every step mode of one trial) use the shared part of the key.

Workers warm up once (imports and the numba JIT, loaded from its on-disk cache) before their first
task, so that compilation is not charged to any trial. ``jobs=1`` runs in this process.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import resource
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm


def seed_sequence(seed: int, *key: int):
    """The SeedSequence of a task: the campaign seed plus the task's integer key."""
    import numpy as np

    return np.random.SeedSequence([int(seed), *[int(k) for k in key]])


@dataclass
class CampaignTiming:
    wall_s: float
    cpu_s: float  # user + system of this process and its (finished) workers
    jobs: int

    def as_dict(self) -> dict:
        return {"wall_s": self.wall_s, "cpu_s": self.cpu_s, "jobs": self.jobs}


def _cpu_now() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _init_worker(warmup: Callable[[], None] | None) -> None:
    # One BLAS / numba thread per worker: the pool is the parallelism.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):
        pass
    if warmup is not None:
        warmup()


def run_tasks(
    fn: Callable[[Any], Any],
    tasks: Iterable[Any],
    jobs: int = 1,
    warmup: Callable[[], None] | None = None,
    desc: str = "trials",
    progress: bool = True,
    on_result: Callable[[int, Any], None] | None = None,
) -> tuple[list[Any], CampaignTiming]:
    """``[fn(t) for t in tasks]`` (in task order) on ``jobs`` processes, with a progress bar.

    ``fn`` and ``warmup`` must be picklable (module-level functions). A task that raises stops
    the campaign with that error (a trial failure is a bug, not an outcome). ``on_result(i, r)``
    is called (in this process) as each task finishes, in completion order: a long campaign on a
    loaded machine can save its records as they come.
    """
    task_list = list(tasks)
    jobs = max(1, int(jobs))
    t0 = time.perf_counter()
    c0 = _cpu_now()
    results: list[Any] = [None] * len(task_list)
    bar = tqdm(total=len(task_list), desc=desc, disable=not progress, file=sys.stderr,
               dynamic_ncols=True)  # fmt: skip
    if jobs == 1:
        if warmup is not None:
            warmup()
        for i, task in enumerate(task_list):
            results[i] = fn(task)
            if on_result is not None:
                on_result(i, results[i])
            bar.update(1)
    else:
        ctx = mp.get_context("spawn")  # no forked numba/threads state
        with cf.ProcessPoolExecutor(
            max_workers=jobs, mp_context=ctx, initializer=_init_worker, initargs=(warmup,)
        ) as pool:
            futures = {pool.submit(fn, task): i for i, task in enumerate(task_list)}
            try:
                for fut in cf.as_completed(futures):
                    i = futures[fut]
                    results[i] = fut.result()
                    if on_result is not None:
                        on_result(i, results[i])
                    bar.update(1)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
    bar.close()
    return results, CampaignTiming(time.perf_counter() - t0, _cpu_now() - c0, jobs)
