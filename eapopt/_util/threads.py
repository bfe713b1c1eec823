"""One BLAS/OpenMP thread for the small dense algebra of a fit or a task (``threadpoolctl``).

eapopt's matrices are small (tens of parameters) and its vectors long: a multi-threaded BLAS
gains nothing on them and loses much when the cores are busy (on a loaded 2-core machine a
default fit spent 1.0 s of its 1.7 s CPU time in thread hand-offs of 10 x 10 solves).  It also sums
in another order, so that the last bits of a result would depend on the thread count; with one
thread everywhere (serial runs, process pools, dask workers) every backend agrees exactly.
"""

from __future__ import annotations

import contextlib

__all__ = ["one_blas_thread"]


def one_blas_thread():
    """A context manager limiting BLAS/OpenMP to one thread (a no-op without ``threadpoolctl``).

    Returns
    -------
    contextlib.AbstractContextManager
        ``threadpoolctl.threadpool_limits(limits=1)``.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency of eapopt
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)
