"""Sizes checked before the work: a request that cannot fit in memory is one line, at once.

One number of a request (a duration, a count of points, of draws, of samples) sets how much
memory the work needs.  :func:`check_memory` compares that need with what this machine can
give now (the available memory, bounded by the process's address-space limit and its cgroup's
memory limit) and refuses, naming the size, when it exceeds a fraction of it.
"""

from __future__ import annotations

import os

from eapopt.errors import ResourceError

__all__ = ["available_memory_bytes", "check_memory", "check_count", "format_bytes", "BYTES_PER_SAMPLE",
           "MEMORY_FRACTION"]

#: Bytes a simulated or sampled signal needs per sample in the work that uses it: the simulation's
#: six output rows, time and reference, and the per-sample Python lists of its loop (about 270 bytes
#: per sample measured, tests/benchmarks/bench_memory.py); 512 keeps the estimate between 1x and
#: 8x of the measured growth for ``simulate`` and ``experiment``.
BYTES_PER_SAMPLE = 512
#: The largest fraction of the available memory one request may ask for.
MEMORY_FRACTION = 0.5


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_limit() -> int | None:
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path, encoding="ascii") as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 1 << 60:
            return int(text)
    return None


def available_memory_bytes() -> int:
    """The memory this process can use now (bytes).

    The smallest of the system's available memory (``MemAvailable``, else the free physical
    pages), the address-space limit (``RLIMIT_AS``) and the cgroup's memory limit.
    """
    found = [v for v in (_meminfo_available(), _cgroup_limit()) if v]
    if not found:
        try:
            found.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
            found.append(1 << 34)
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
            found.append(int(soft))
    except (ImportError, ValueError, OSError):  # pragma: no cover - not POSIX
        pass
    return int(min(found))


def format_bytes(n: float) -> str:
    """``"18.6 GiB"``: a byte count in binary units, three significant digits."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if abs(n) < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{n:.0f} B"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def check_memory(n_bytes: float, what: str, *, available: int | None = None,
                 fraction: float = MEMORY_FRACTION) -> None:
    """Refuse work that needs more than ``fraction`` of the memory this machine can give now.

    Parameters
    ----------
    n_bytes : float
        The memory the work needs (bytes; inf or nan count as too much).
    what : str
        The work and the numbers that size it, for the message (``"a 1e+09 s record at Ts = 0.004 s"``).
    available : int, optional
        The available memory (default :func:`available_memory_bytes`).
    fraction : float
        The share of the available memory one request may take.

    Raises
    ------
    ResourceError
        ``n_bytes`` exceeds ``fraction * available``.
    """
    avail = available_memory_bytes() if available is None else int(available)
    if not (n_bytes == n_bytes and n_bytes <= fraction * avail):
        need = format_bytes(n_bytes) if n_bytes == n_bytes and n_bytes != float("inf") else "unbounded memory"
        raise ResourceError(f"{what} would need {need} of memory; this machine has {format_bytes(avail)} "
                            f"available (at most {100 * fraction:g} % of it is used for one request)")


def check_count(n: float, what: str, *, bytes_each: float, available: int | None = None) -> int:
    """Check a count of items that each take ``bytes_each`` (:func:`check_memory`); returns ``int(n)``.

    Parameters
    ----------
    n : float
        The number of items (samples, points, draws).
    what : str
        What is counted, for the message (``"--vary ms=1.2:2:1e8: 100000000 points"``).
    bytes_each : float
        Memory per item (bytes).
    available : int, optional
        The available memory (default :func:`available_memory_bytes`).

    Raises
    ------
    ResourceError
        The items would not fit (:func:`check_memory`).
    """
    check_memory(float(n) * float(bytes_each), what, available=available)
    return int(n)
