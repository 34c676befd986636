"""hybrid_common.blas_threads: the one BLAS thread count of the numerics, read back through threadpoolctl."""

from __future__ import annotations

import threading

import numpy  # noqa: F401  (load the BLAS libraries before reading their counts)
import pytest
import scipy.linalg  # noqa: F401
from hybrid_common.blas_threads import (
    NUMERIC_BLAS_THREADS,
    BlasThreadsError,
    call_with_numeric_blas_threads,
    numeric_blas_threads,
)
from threadpoolctl import threadpool_info, threadpool_limits

OTHER = NUMERIC_BLAS_THREADS + 1


def _blas_threads() -> set[int]:
    return {d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


def _blas_threads_by_library() -> dict[str, int]:
    return {d["filepath"]: d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


def test_sets_the_count_in_every_blas_and_restores_it() -> None:
    """Inside the block every loaded BLAS runs NUMERIC_BLAS_THREADS threads; afterwards each has its count from
    before again.  (A single-threaded build — SCS bundles one, loaded with cvxpy — stays at 1 under any limit.)"""
    with threadpool_limits(limits=OTHER):
        before = _blas_threads_by_library()
        assert OTHER in before.values()  # numpy's OpenBLAS took the other count: the block has something to change
        with numeric_blas_threads():
            assert _blas_threads() == {NUMERIC_BLAS_THREADS}
            with numeric_blas_threads():  # re-entrant
                assert _blas_threads() == {NUMERIC_BLAS_THREADS}
            assert _blas_threads() == {NUMERIC_BLAS_THREADS}
        assert _blas_threads_by_library() == before
        assert call_with_numeric_blas_threads(lambda _: _blas_threads(), None) == {NUMERIC_BLAS_THREADS}


def test_cases_in_two_threads_do_not_restore_under_each_other() -> None:
    """The count is process-wide: a second thread's case waits until the first has left, and each sees the
    numeric count for its whole body."""
    first_inside, release = threading.Event(), threading.Event()
    seen: dict[str, set[int]] = {}

    def case(name: str, hold: bool) -> None:
        with numeric_blas_threads():
            if hold:
                first_inside.set()
                release.wait(10)
            seen[name] = _blas_threads()

    first = threading.Thread(target=case, args=("first", True))
    first.start()
    assert first_inside.wait(10)
    second = threading.Thread(target=case, args=("second", False))
    second.start()
    second.join(0.5)
    assert second.is_alive()  # waits for the first case
    release.set()
    first.join(10)
    second.join(10)
    assert seen == {"first": {NUMERIC_BLAS_THREADS}, "second": {NUMERIC_BLAS_THREADS}}


def test_a_limit_held_by_another_thread_is_an_error_not_a_silent_count() -> None:
    """threadpoolctl lets one thread own OpenBLAS's process-wide count; a case elsewhere must not run at it."""
    if not any(d["internal_api"] == "openblas" and d.get("threading_layer") == "pthreads"
               for d in threadpool_info()):
        pytest.skip("needs a pthreads OpenBLAS (process-wide count)")
    errors: list[BaseException] = []

    def case() -> None:
        try:
            with numeric_blas_threads():
                pass
        except BlasThreadsError as exc:
            errors.append(exc)

    with threadpool_limits(limits=OTHER):  # this thread now owns the count
        t = threading.Thread(target=case)
        t.start()
        t.join(10)
    assert len(errors) == 1 and "another thread" in str(errors[0])
