"""One BLAS thread count for the numerics, whatever the environment says.

OpenBLAS splits a product differently for different thread counts, so the same case run in a process with
two threads and in one with one thread agrees only to the last bits.  The parent process takes its count from
the environment (``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, else the number of cores); a Dask nanny sets
``1`` in its workers (``distributed.nanny.pre-spawn-environ``, unless the variable is already set), and a
remote worker has whatever its host says.  Every case that is meant to give the same numbers on every
scheduler runs inside :func:`numeric_blas_threads`, which sets :data:`NUMERIC_BLAS_THREADS` in every BLAS and
OpenMP library the process has loaded (``threadpoolctl``), checks that it took, and puts the previous counts
back afterwards.

OpenBLAS's count is process-wide, so two threads of one process (a Dask worker with ``--nthreads 2``) must not
set and restore it under each other: the cases of one process run one at a time (run remote workers with
``--nthreads 1`` and as many processes as cores).  The numbers then depend only on the inputs and the BLAS
build (library version and CPU kernel): workers on a host with another CPU family may still pick another
kernel.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

from threadpoolctl import ThreadpoolController

#: Threads per BLAS/OpenMP library while a case runs.  One: the cases run in parallel, one per worker process.
NUMERIC_BLAS_THREADS = 1

_T = TypeVar("_T")
_one_case_at_a_time = threading.RLock()


class BlasThreadsError(RuntimeError):
    """The BLAS thread count could not be set (another thread of this process holds threadpoolctl's limits)."""


def _load_blas() -> None:
    """Load the BLAS libraries of numpy and scipy now, so the limit reaches them (threadpoolctl sets only the
    libraries already loaded)."""
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401


@contextmanager
def numeric_blas_threads() -> Iterator[None]:
    """Run the body with :data:`NUMERIC_BLAS_THREADS` threads in every loaded BLAS/OpenMP library.

    Re-entrant; bodies in different threads of one process run one after the other.  Raises
    :class:`BlasThreadsError` when a library still reports another count (threadpoolctl leaves OpenBLAS to the
    one thread that holds its limits, so a ``threadpool_limits`` block open in another thread wins).
    """
    with _one_case_at_a_time:
        _load_blas()
        controller = ThreadpoolController()
        with controller.limit(limits=NUMERIC_BLAS_THREADS):
            wrong = [(lib["filepath"], lib["num_threads"]) for lib in controller.info()
                     if lib["num_threads"] != NUMERIC_BLAS_THREADS]
            if wrong:
                raise BlasThreadsError(f"BLAS threads: could not set {NUMERIC_BLAS_THREADS} thread(s) in "
                                       f"{wrong}; another thread of this process holds threadpoolctl's limits")
            yield


def call_with_numeric_blas_threads(fn: Callable[[Any], _T], arg: Any) -> _T:
    """``fn(arg)`` inside :func:`numeric_blas_threads` (module level, so ``functools.partial`` of it pickles)."""
    with numeric_blas_threads():
        return fn(arg)
