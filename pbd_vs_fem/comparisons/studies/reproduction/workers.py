"""Where the runs of `reproduce` execute: here, on worker processes, or on
a Dask cluster. A job is a top-level function and its argument, returning
(key, result), so that it can travel to a worker."""

from __future__ import annotations

import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterable, Optional

from tqdm.auto import tqdm

from ....cluster import on_cluster


def _worker_init():
    """Workers leave Ctrl-C to the parent, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _on_dask(jobs_in, scheduler: str):
    for _job, result in on_cluster(scheduler, jobs_in):
        yield result


def _on_processes(jobs_in, n: int):
    pool = ProcessPoolExecutor(n, initializer=_worker_init)
    try:
        futures = [pool.submit(fn, arg) for fn, arg in jobs_in]
        for f in as_completed(futures):
            yield f.result()
    finally:
        pool.shutdown(cancel_futures=True)


def run_jobs(jobs_in: Iterable[tuple[Callable, object]], jobs: Optional[int] = None, *, scheduler: Optional[str] = None,
             progress: bool = True, desc: str = "reproduce") -> dict:
    """{key: result} of every job, on `scheduler` (a Dask scheduler's
    address) or on `jobs` processes (default: all cores; 1: here)."""
    jobs_in = list(jobs_in)
    if not jobs_in:
        return {}
    n = min(jobs or os.cpu_count() or 1, len(jobs_in))
    if scheduler:
        done = _on_dask(jobs_in, scheduler)
    elif n == 1:
        done = (fn(arg) for fn, arg in jobs_in)
    else:
        done = _on_processes(jobs_in, n)
    results = {}
    try:
        with tqdm(total=len(jobs_in), desc=desc, unit="run", disable=not progress) as bar:
            for key, result in done:
                results[key] = result
                bar.update(1)
                bar.set_postfix_str(str(key[0]))
    except KeyboardInterrupt as err:  # the runs finished so far go with the interrupt
        err.partial = results
        raise
    return results
