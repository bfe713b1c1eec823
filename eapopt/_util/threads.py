"""One BLAS/OpenMP thread for the small dense algebra of a fit, a tune or a task (``threadpoolctl``).

eapopt's matrices are small (tens of parameters) and its vectors long: a multi-threaded BLAS
gains nothing on them and loses much when the cores are busy (on a loaded 2-core machine a
default fit spent 1.0 s of its 1.7 s CPU time in thread hand-offs of 10 x 10 solves).  It also sums
in another order, so that the last bits of a result would depend on the thread count; with one
thread everywhere (serial runs, process pools, dask workers) every backend agrees exactly.
"""

from __future__ import annotations

import contextlib
import threading

__all__ = ["one_blas_thread"]

_INSIDE = threading.local()


@contextlib.contextmanager
def one_blas_thread():
    """A context manager limiting BLAS/OpenMP to one thread (a no-op without ``threadpoolctl``).

    Inside another one in the same thread (a fit's inner fits) it does nothing: the limit holds
    already, and ``threadpoolctl`` takes milliseconds to find the loaded libraries each time.

    Returns
    -------
    contextlib.AbstractContextManager
        ``threadpoolctl.threadpool_limits(limits=1)`` for the outermost call.
    """
    if getattr(_INSIDE, "active", False):
        yield
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency of eapopt
        yield
        return
    with threadpool_limits(limits=1):
        _INSIDE.active = True
        try:
            yield
        finally:
            _INSIDE.active = False
