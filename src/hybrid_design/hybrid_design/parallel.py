"""Independent cases (evaluation cases, gamma1 sweep points) through Dask, or serially.

``scheduler``: ``'local'`` starts a ``dask.distributed.LocalCluster`` (processes, one thread each, ``n_workers``
defaults to the number of cores), ``'serial'`` runs in this process, anything else is the address of a running
Dask scheduler (``tcp://host:8786``).  Results come back in job order and do not depend on the scheduler: every
job runs under :func:`hybrid_common.blas_threads.numeric_blas_threads`, so the parent and the workers use the same
BLAS thread count whatever their environments say.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

from hybrid_common.blas_threads import call_with_numeric_blas_threads


def parallel_map(fn: Callable[[Any], Any], jobs: Sequence[Any], scheduler: str = "local",
                 n_workers: int | None = None, progress: Callable[[int, int, Any], None] | None = None) -> list[Any]:
    """``[fn(j) for j in jobs]`` on the chosen scheduler; ``progress(done, total, result)`` after each case."""
    jobs = list(jobs)
    fn = partial(call_with_numeric_blas_threads, fn)
    if scheduler == "serial" or not jobs:
        out = []
        for i, j in enumerate(jobs):
            out.append(fn(j))
            if progress:
                progress(i + 1, len(jobs), out[-1])
        return out
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler == "local":
        n_workers = min(n_workers or os.cpu_count() or 1, len(jobs))
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futures = client.map(fn, jobs, pure=False)
        if progress:
            for i, fut in enumerate(as_completed(futures), start=1):
                progress(i, len(jobs), fut.result())
        return client.gather(futures)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
