"""glibc's allocator settings for the duration of a task, where a worker's environment fixed them.

dask's nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (its
``distributed.nanny.pre-spawn-environ``), so that a worker gives freed memory back to the
operating system.  Setting that variable also switches off glibc's *dynamic* mmap threshold:
every block above 128 kB is then ``mmap``-ed and ``munmap``-ed on each allocation.  A tuning
task allocates and frees such arrays (the batched simulations) hundreds of thousands of times,
and each new mapping is paid again in page faults: measured on paper-robust tunes, 14x the
minor faults, 7x the system time and 16-20 % more wall time per task than in a plain process
(docs/scale.md).

:func:`task_allocator` raises the two thresholds to glibc's own upper defaults for the task and,
when the last running task ends, puts back the settings the environment asked for and trims
the heap (``malloc_trim(0)``), so the worker still returns its memory between tasks, as dask
intends.  Elsewhere (no such variable, not glibc) it does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
import threading

__all__ = ["task_allocator", "fixed_trim_threshold"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: glibc's static mmap threshold (in force once an environment variable fixed the trim threshold).
_GLIBC_MMAP_THRESHOLD = 128 * 1024
#: glibc's DEFAULT_MMAP_THRESHOLD_MAX on 64-bit: the largest its dynamic threshold grows to; the
#: trim threshold follows it at twice that, as glibc's dynamic rule sets it.
_TASK_MMAP_THRESHOLD = 32 * 1024 * 1024
_TASK_TRIM_THRESHOLD = 2 * _TASK_MMAP_THRESHOLD

_lock = threading.Lock()
_running = 0


def fixed_trim_threshold(environ=None) -> int | None:
    """The trim threshold (bytes) that ``MALLOC_TRIM_THRESHOLD_`` fixes in this process, or None."""
    value = (os.environ if environ is None else environ).get("MALLOC_TRIM_THRESHOLD_")
    try:
        n = int(value) if value is not None else -1
    except ValueError:
        return None
    return min(n, 2**31 - 1) if n >= 0 else None


@functools.lru_cache(maxsize=None)
def _glibc():
    """This process's glibc (``mallopt``, ``malloc_trim``), looked up once; None elsewhere."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 - glibc only (musl has neither this nor a real mallopt)
        libc.mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
        libc.malloc_trim.argtypes = (ctypes.c_size_t,)
    except (OSError, AttributeError):
        return None
    return libc


@contextlib.contextmanager
def task_allocator():
    """Run the body with glibc's large-block thresholds raised, where the environment fixed them.

    Re-entrant and thread-safe: with several tasks running in one worker, the settings are
    raised by the first to start and restored (then the heap trimmed) by the last to end.
    """
    global _running
    trim = fixed_trim_threshold()
    libc = _glibc() if trim is not None else None
    if libc is None:
        yield
        return
    with _lock:
        if _running == 0:
            libc.mallopt(_M_MMAP_THRESHOLD, _TASK_MMAP_THRESHOLD)
            libc.mallopt(_M_TRIM_THRESHOLD, _TASK_TRIM_THRESHOLD)
        _running += 1
    try:
        yield
    finally:
        with _lock:
            _running -= 1
            if _running == 0:
                libc.mallopt(_M_MMAP_THRESHOLD, _GLIBC_MMAP_THRESHOLD)
                libc.mallopt(_M_TRIM_THRESHOLD, trim)
                libc.malloc_trim(0)
