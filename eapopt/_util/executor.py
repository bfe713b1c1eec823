"""One executor for every sweep: serial, local processes, or a dask cluster.

A sweep is a list of :class:`Task` objects (a stable ``key``, a module-level function and
its keyword arguments).  :func:`make_executor` picks the backend:

* ``SerialExecutor``: in this process, one task after the other;
* ``ProcessExecutor``: ``N`` local worker processes (:class:`concurrent.futures.ProcessPoolExecutor`,
  started with ``spawn``; the standard library, so local parallelism needs no optional package);
* ``DaskExecutor``: an existing ``dask.distributed`` cluster (``Client(address)``, ``Client.map``,
  ``as_completed``); dask is the optional extra ``eapopt[distributed]``, imported only here and
  only when a scheduler is named.

Every backend returns the same :class:`TaskOutcome` per task, in task order, and the same
values: a task's randomness comes from :func:`task_seed` of its key (given to it when the task
is built), never from the worker that runs it, and every task runs with a single BLAS thread
(as dask's workers do), so that no backend sums in another order.  A task that raises is a failed outcome (the
exception's type and message), never the end of the sweep.  Progress (done/total, failures,
elapsed, ETA) goes to stderr.  See ``docs/scale.md``.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

from eapopt._util.numeric_range import SEED_RANGE, checked_number
from eapopt._util.threads import one_blas_thread
from eapopt.errors import ExecutorError

__all__ = [
    "Task", "TaskOutcome", "Executor", "SerialExecutor", "ProcessExecutor", "DaskExecutor",
    "make_executor", "check_address", "check_seed", "task_seed", "Progress", "SCHEDULER_ENV", "DEFAULT_CONNECT_TIMEOUT_S", "worker_peaks",
]

#: The environment variable that names a dask scheduler (``tcp://HOST:PORT``).
SCHEDULER_ENV = "EAPOPT_SCHEDULER"
#: How long :class:`DaskExecutor` waits for a scheduler to answer (s).
DEFAULT_CONNECT_TIMEOUT_S = 10.0
_INSTALL = "pip install 'eapopt[distributed]'"


#: Seeds are 32-bit unsigned integers (numpy's legacy generator and every sweep's task seeds).
MAX_SEED = 2**32 - 1


def check_seed(seed, what: str = "seed") -> int:
    """``seed`` as an int when it is a whole number in 0..2**32-1, else a one-line error.

    Parameters
    ----------
    seed : int
        The seed.
    what : str
        Its name, for the message (``--seed``).

    Raises
    ------
    ExecutorError
        A seed that is not a whole number, or outside 0..2**32-1 (a larger one would silently
        equal a smaller one, since the sweeps use 32 bits of it).
    """
    return checked_number(seed, what, ExecutorError, SEED_RANGE)


def task_seed(key: str, seed: int = 0) -> int:
    """A 32-bit seed derived from a task's key (and a sweep seed), the same on every machine.

    ``numpy.random.SeedSequence`` of the sweep seed and the SHA-256 words of ``key``: two keys
    give independent streams, and a task gets the same seed whichever worker runs it.
    """
    import numpy as np

    seed = check_seed(seed)
    words = [int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[i:i + 4], "little") for i in range(0, 32, 4)]
    return int(np.random.SeedSequence([seed, *words]).generate_state(1)[0])


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(**kwargs)``; ``fn`` must be importable by the workers (module level)."""

    key: str
    fn: Callable[..., Any]
    kwargs: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TaskOutcome:
    """What a task gave: its value, or the one-line error that stopped it.

    ``worker`` (``host:pid``), ``time_s`` and ``peak_rss_mb`` (the worker process's peak resident
    memory after the task) describe where and how it ran; they are not part of the result.
    """

    key: str
    ok: bool
    value: Any = None
    error: str = ""
    time_s: float = 0.0
    worker: str = ""
    peak_rss_mb: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "ok": self.ok, "error": self.error, "time_s": self.time_s,
                "worker": self.worker, "peak_rss_mb": self.peak_rss_mb}


def _peak_rss_mb() -> float:
    """This process's peak resident memory (MB) since it started its program.

    Linux's ``VmHWM`` (per address space, so a process started by fork + exec does not inherit
    its parent's peak, as ``getrusage``'s ``ru_maxrss`` does); ``ru_maxrss`` elsewhere.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource
    except ImportError:  # pragma: no cover - not on POSIX
        return float("nan")
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / (1024.0 * 1024.0) if sys.platform == "darwin" else kb / 1024.0


def run_task(task: Task) -> TaskOutcome:
    """Run one task where it is (any backend calls this): an exception becomes a failed outcome."""
    import socket

    from eapopt._util.allocator import task_allocator

    t0 = time.perf_counter()
    where = f"{socket.gethostname()}:{os.getpid()}"
    try:
        with one_blas_thread(), task_allocator():
            value = task.fn(**task.kwargs)
    except Exception as exc:  # noqa: BLE001 - a failed task is reported, never the end of the sweep
        msg = " ".join(str(exc).split()) or "(no message)"
        return TaskOutcome(task.key, False, None, f"{type(exc).__name__}: {msg}", time.perf_counter() - t0,
                           where, _peak_rss_mb())
    return TaskOutcome(task.key, True, value, "", time.perf_counter() - t0, where, _peak_rss_mb())


class Progress:
    """``label: done/total (failed), elapsed, ETA`` lines on a stream, at most one a second (and the last).

    ``noun`` names what the tasks are (``points``, ``files``) and ``resumable`` says whether the
    finished ones are kept on disk for ``--resume``: both only shape the message of a lost scheduler.
    """

    def __init__(self, total: int, label: str = "eapopt", enabled: bool = True, stream=None,
                 min_interval_s: float = 1.0, noun: str = "tasks", resumable: bool = False):
        self.total, self.label, self.enabled = int(total), label, bool(enabled)
        self.noun, self.resumable = noun, bool(resumable)
        self.stream = stream
        self.min_interval_s = min_interval_s
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self._last = -1e9

    def line(self) -> str:
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else float("nan")
        fail = f", {self.failed} failed" if self.failed else ""
        eta_s = f"ETA {eta:.0f} s" if eta == eta else "ETA -"
        return f"{self.label}: {self.done}/{self.total} done{fail}, {el:.1f} s elapsed, {eta_s}"

    def update(self, outcome: TaskOutcome) -> None:
        self.done += 1
        self.failed += 0 if outcome.ok else 1
        now = time.perf_counter()
        if self.enabled and (self.done == self.total or now - self._last >= self.min_interval_s):
            self._last = now
            stream = self.stream or sys.stderr
            stream.write(self.line() + "\n")
            stream.flush()


Callback = Callable[[int, TaskOutcome], None]


class Executor:
    """The interface of every backend: :meth:`map` runs tasks and returns their outcomes in order."""

    name = "executor"
    workers = 1

    def map(self, tasks: Sequence[Task], *, progress: Progress | None = None,
            on_done: Callback | None = None) -> tuple[TaskOutcome, ...]:
        """Run ``tasks``; ``on_done(index, outcome)`` is called in this process as each one ends."""
        raise NotImplementedError

    def describe(self) -> str:
        return self.name

    def close(self) -> None:
        """Release the workers (a no-op for the serial backend)."""

    def __enter__(self):
        return self

    def abort(self) -> None:
        """Stop at once (an interrupt, a signal): running tasks are abandoned, workers ended."""
        self.close()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            self.abort()
        else:
            self.close()


def _finish(i: int, out: TaskOutcome, results: list, progress: Progress | None, on_done: Callback | None) -> None:
    results[i] = out
    if progress is not None:
        progress.update(out)
    if on_done is not None:
        on_done(i, out)


class SerialExecutor(Executor):
    """Every task in this process, in order."""

    name = "serial"

    def map(self, tasks, *, progress=None, on_done=None):
        results: list = [None] * len(tasks)
        for i, t in enumerate(tasks):
            _finish(i, run_task(t), results, progress, on_done)
        return tuple(results)


#: What dask's nanny sets in its workers' environment, set in ours too (a BLAS thread pool per
#: worker process would compete with the other workers for the same cores).
_ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@contextlib.contextmanager
def _single_threaded_children():
    """``_ONE_THREAD_ENV`` in ``os.environ`` while worker processes are spawned (they inherit it),
    where the user has not set those variables; restored afterwards."""
    added = {k: v for k, v in _ONE_THREAD_ENV.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _unpicklable(task: Task) -> str:
    """"" when ``task`` pickles (so a worker process can receive it), else the one-line reason."""
    import pickle

    try:
        pickle.dumps(task)
    except Exception as exc:  # noqa: BLE001 - pickling raises many types
        return f"{type(exc).__name__}: the task cannot be sent to a worker process ({' '.join(str(exc).split())})"
    return ""


class ProcessExecutor(Executor):
    """``workers`` local processes (``concurrent.futures.ProcessPoolExecutor``, ``spawn`` start).

    The pool is started on the first :meth:`map` and kept until :meth:`close`.  A worker that
    dies (killed, out of memory) breaks the pool: the tasks it took down are run once more in a
    fresh pool, and fail (reported) if that one breaks too.
    """

    name = "processes"

    def __init__(self, workers: int):
        self.workers = int(workers)
        self._pool = None

    def describe(self) -> str:
        return f"{self.workers} local processes"

    def _get_pool(self):
        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
        return self._pool

    def map(self, tasks, *, progress=None, on_done=None):
        try:
            return self._map(tasks, progress, on_done)
        except BaseException:  # Ctrl-C, SIGTERM, SIGHUP or an error of on_done: no worker outlives the sweep
            self.abort()
            raise

    def _map(self, tasks, progress, on_done):
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        results: list = [None] * len(tasks)
        pending = []
        for i, t in enumerate(tasks):  # a task that cannot be sent is a failed task, not a stuck pool
            why = _unpicklable(t)
            if why:
                _finish(i, TaskOutcome(t.key, False, None, why), results, progress, on_done)
            else:
                pending.append(i)
        for attempt in range(2):
            pool = self._get_pool()
            with _single_threaded_children():  # the workers are spawned by the first submit
                futs = {pool.submit(run_task, tasks[i]): i for i in pending}
            broken = []
            for fut in as_completed(futs):
                i = futs[fut]
                try:
                    out = fut.result()
                except BrokenProcessPool:
                    broken.append(i)
                    continue
                _finish(i, out, results, progress, on_done)
            if not broken:
                break
            self.close()  # a broken pool cannot be reused
            pending = sorted(broken)
            if attempt == 1:
                for i in pending:
                    _finish(i, TaskOutcome(tasks[i].key, False, None, "BrokenProcessPool: the worker process "
                                           "running it died (twice)"), results, progress, on_done)
        return tuple(results)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def abort(self) -> None:
        """End the worker processes now (terminate, then kill those still alive after 5 s)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            with contextlib.suppress(OSError, AttributeError):
                proc.terminate()
        deadline = time.monotonic() + 5.0
        for proc in procs:
            with contextlib.suppress(OSError, AttributeError, AssertionError):
                proc.join(max(0.0, deadline - time.monotonic()))
                if proc.is_alive():
                    proc.kill()
                    proc.join(1.0)
        with contextlib.suppress(Exception):
            pool.shutdown(wait=False, cancel_futures=True)


def _quiet_dask_logs():
    """Silence dask's client-side loggers while a :class:`DaskExecutor` is open; returns the undo.

    A lost scheduler is reported once, by :class:`DaskExecutor` (one line naming the address and
    the tasks kept); the client's own reconnection tracebacks would bury that line.
    """
    import logging

    loggers = [logging.getLogger(n) for n in ("distributed.client", "distributed.comm", "distributed.core",
                                                "distributed.batched", "distributed.utils")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)

    def restore() -> None:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)

    return restore


class DaskExecutor(Executor):
    """An existing ``dask.distributed`` cluster, reached at its scheduler's address.

    Raises
    ------
    ExecutorError
        dask.distributed is not installed (the message says what to install), or no
        scheduler answers at ``address`` within ``timeout_s``.
    """

    name = "dask"

    def __init__(self, address: str, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S):
        try:
            from distributed import Client
        except ImportError:
            raise ExecutorError(f"--scheduler needs dask.distributed, which is not installed: {_INSTALL}") from None
        self.address = address
        self.client = None
        self._quiet = _quiet_dask_logs()
        try:
            self.client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            self._quiet()
            why = " ".join(str(exc).split())[:120]
            raise ExecutorError(f"no dask scheduler answers at {address} (waited {timeout_s:g} s: {why})") from None
        self.workers = max(1, sum(int(w.get("nthreads", 1)) for w in
                                  self.client.scheduler_info().get("workers", {}).values()))

    def describe(self) -> str:
        return f"dask cluster at {self.address} ({self.workers} worker threads)"

    def _lost(self, exc: BaseException | None = None) -> bool:
        """Whether the client has lost its scheduler (a cancelled future is then no task's failure)."""
        status = getattr(self.client, "status", "closed")
        text = " ".join(str(exc).split()).lower() if exc is not None else ""
        return status not in ("running", "newly-created") or "scheduler-connection-lost" in text \
            or "connection to scheduler" in text

    def map(self, tasks, *, progress=None, on_done=None):
        try:
            return self._map(tasks, progress, on_done)
        except BaseException:
            self.abort()
            raise

    def _lost_error(self, results: list, progress: Progress | None) -> ExecutorError:
        done = sum(r is not None for r in results)
        noun = progress.noun if progress is not None else "tasks"
        kept = (f"the {done} finished are kept; rerun with --resume" if progress is not None and progress.resumable
                else "rerun it (with --out DIR a rerun with --resume keeps the finished ones)")
        return ExecutorError(f"lost the dask scheduler at {self.address} after {done} of {len(results)} {noun}; "
                             f"{kept}")

    def _map(self, tasks, progress, on_done):
        import uuid

        from distributed import as_completed

        results: list = [None] * len(tasks)
        if not tasks:
            return ()
        tag = uuid.uuid4().hex[:12]
        futs = self.client.map(run_task, list(tasks), key=[f"eapopt-{tag}-{i}" for i in range(len(tasks))],
                               pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        for fut in as_completed(futs, loop=self.client.loop):
            i = index[fut.key]
            try:
                out = fut.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker, CancelledError...: reported, not raised
                if self._lost(exc):
                    raise self._lost_error(results, progress) from None
                out = TaskOutcome(tasks[i].key, False, None, f"{type(exc).__name__}: {' '.join(str(exc).split())}")
            _finish(i, out, results, progress, on_done)
        if any(r is None for r in results) or self._lost():
            raise self._lost_error(results, progress)
        return tuple(results)

    def close(self) -> None:
        client, self.client = getattr(self, "client", None), None
        if client is not None:
            try:
                client.close(timeout=2)
            except Exception:  # noqa: BLE001 - a client whose scheduler is gone cannot close cleanly
                pass
        restore = getattr(self, "_quiet", None)
        if restore is not None:
            self._quiet = None
            restore()

    def abort(self) -> None:
        """Drop the client at once (its scheduler may be gone: no wait for an answer)."""
        self.close()

    def __del__(self) -> None:
        self.client = None


#: The protocols of dask's communication layer that a scheduler address may name.
SCHEDULER_PROTOCOLS = ("tcp", "tls", "ws", "wss", "ucx", "inproc")


def check_address(address: str) -> str:
    """``address`` when it reads as a dask scheduler address (``[PROTOCOL://]HOST:PORT``), else a one-line error.

    Checked before dask is imported or a connection tried, so a typo is refused at once.

    Parameters
    ----------
    address : str
        The scheduler address, e.g. ``tcp://10.1.2.3:8786``.

    Raises
    ------
    ExecutorError
        An unknown protocol, no host, or a port that is not a number in 1..65535.
    """
    text = str(address).strip()
    proto, sep, rest = text.partition("://")
    if not sep:
        proto, rest = "tcp", text
    hint = "give [PROTOCOL://]HOST:PORT, e.g. tcp://127.0.0.1:8786"
    if proto not in SCHEDULER_PROTOCOLS:
        raise ExecutorError(f"--scheduler {text!r}: unknown protocol {proto!r} (dask knows "
                            f"{', '.join(SCHEDULER_PROTOCOLS)}); {hint}")
    if proto == "inproc":
        return text
    host, colon, port = rest.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ExecutorError(f"--scheduler {text!r} is not a scheduler address ({'no port' if not colon else 'bad host or port'}); {hint}")
    return text


def default_workers() -> int:
    """The CPUs this process may use (the default worker count of the sweeps)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def make_executor(workers: int | None = None, scheduler: str | None = None, *,
                  default: int | None = None, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                  environ: Mapping[str, str] | None = None) -> Executor:
    """The backend for a sweep.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (1: serial, in this process).
    scheduler : str, optional
        A dask scheduler address (``tcp://HOST:PORT``); else ``$EAPOPT_SCHEDULER`` when
        ``workers`` is not given.
    default : int, optional
        The worker count when neither is given (default: the CPUs of this machine).
    timeout_s : float
        How long to wait for the scheduler.

    Raises
    ------
    ExecutorError
        ``workers`` below 1, both a scheduler and ``workers`` given, dask not installed or
        the scheduler not answering.
    """
    env = os.environ if environ is None else environ
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise ExecutorError(f"--workers must be a whole number >= 1, got {workers}")
    if scheduler is not None and workers is not None:
        raise ExecutorError("give --workers (local processes) or --scheduler (a dask cluster), not both")
    if scheduler is not None and not str(scheduler).strip():
        raise ExecutorError("--scheduler is empty (give tcp://HOST:PORT)")
    address = scheduler or (env.get(SCHEDULER_ENV) or None if workers is None else None)
    if address:
        return DaskExecutor(check_address(address.strip()), timeout_s=timeout_s)
    n = int(workers) if workers is not None else (default if default is not None else default_workers())
    return SerialExecutor() if n <= 1 else ProcessExecutor(n)


def worker_peaks(outcomes: Iterable[TaskOutcome]) -> dict[str, float]:
    """``host:pid`` -> the largest peak resident memory (MB) its tasks reported."""
    out: dict[str, float] = {}
    for o in outcomes:
        if o.worker and o.peak_rss_mb == o.peak_rss_mb:
            out[o.worker] = max(out.get(o.worker, 0.0), float(o.peak_rss_mb))
    return dict(sorted(out.items()))


def peaks_text(peaks: Mapping[str, float]) -> str:
    """``"; peak memory per worker 301-312 MB (2 workers)"`` ("" without any)."""
    if not peaks:
        return ""
    lo, hi = min(peaks.values()), max(peaks.values())
    span = f"{lo:.0f}" if round(lo) == round(hi) else f"{lo:.0f}-{hi:.0f}"
    return f"; peak memory per worker {span} MB ({len(peaks)} worker{'s' if len(peaks) > 1 else ''})"


def as_executor(executor: Executor | None) -> Executor:
    """``executor``, or the serial backend for None."""
    return SerialExecutor() if executor is None else executor


def run_all(tasks: Iterable[Task], executor: Executor | None = None, *, label: str = "eapopt",
            progress: bool = False, on_done: Callback | None = None, noun: str = "tasks",
            resumable: bool = False) -> tuple[TaskOutcome, ...]:
    """Run ``tasks`` on ``executor`` (serial when None) with a progress line on stderr if asked.

    ``noun`` (``points``, ``files``) and ``resumable`` (the finished tasks are on disk for
    ``--resume``) shape the one-line error of a lost scheduler.
    """
    tasks = list(tasks)
    ex = as_executor(executor)
    return ex.map(tasks, progress=Progress(len(tasks), label, enabled=progress, noun=noun, resumable=resumable),
                  on_done=on_done)
