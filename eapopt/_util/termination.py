"""SIGTERM and SIGHUP end a run as Ctrl-C does.

Python's default for SIGTERM and SIGHUP ends the process at once: no ``finally`` block runs, so
the worker processes of a sweep (and multiprocessing's resource tracker) are left behind under
PID 1.  :func:`signals_as_interrupt` turns them into :class:`Terminated`, a
:class:`KeyboardInterrupt`, so that the same clean-up runs as for Ctrl-C: the records written so
far stay, the workers are ended, the output folder's lock is released.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["Terminated", "signals_as_interrupt", "exit_status"]


class Terminated(KeyboardInterrupt):
    """The run was ended by a signal (``signum``: SIGTERM, SIGHUP)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)

    def __str__(self) -> str:
        return signal.Signals(self.signum).name


def _raise(signum, _frame) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def signals_as_interrupt(signums: tuple[int, ...] | None = None):
    """Inside the block, the signals ``signums`` (default SIGTERM and SIGHUP) raise :class:`Terminated`.

    Parameters
    ----------
    signums : tuple of int, optional
        The signals to catch; those this platform lacks are skipped.  Outside the main thread
        (where Python cannot set handlers) the block runs unchanged.
    """
    if signums is None:
        signums = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise) for s in signums}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def exit_status(exc: KeyboardInterrupt) -> int:
    """The shell's exit status of a run ended by ``exc``: 128 + the signal number (130 for Ctrl-C).

    Parameters
    ----------
    exc : KeyboardInterrupt
        A :class:`Terminated` or a plain Ctrl-C.
    """
    return 128 + int(getattr(exc, "signum", signal.SIGINT))
