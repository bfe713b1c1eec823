"""A real dask cluster on localhost for the tests and the benchmark: one ``dask scheduler``
and N ``dask worker`` processes (one process, one thread each), started as subprocesses
with an OS-chosen port (``--port 0``, read back from ``--scheduler-file``), stopped at the end.

Start-up and shutdown are bounded (``timeout_s``); the processes are ended by their pids.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def _dask_cli() -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe)] if exe.exists() else [shutil.which("dask") or "dask"]


def _stop(procs, timeout_s: float) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for p in reversed(procs):
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


@contextlib.contextmanager
def local_dask_cluster(n_workers: int = 2, timeout_s: float = 90.0, env: dict | None = None):
    """Yield the scheduler address (``tcp://127.0.0.1:PORT``) of a running cluster of ``n_workers``."""
    with dask_cluster_processes(n_workers, timeout_s, env) as cluster:
        yield cluster.address


class Cluster:
    """A running local cluster: its scheduler's ``address`` and the ``processes`` (scheduler first)."""

    def __init__(self, address: str, processes: list):
        self.address, self.processes = address, processes

    @property
    def scheduler(self):
        return self.processes[0]


@contextlib.contextmanager
def dask_cluster_processes(n_workers: int = 2, timeout_s: float = 90.0, env: dict | None = None):
    """Yield a :class:`Cluster` of a scheduler and ``n_workers`` workers (for tests that kill one of them)."""
    from distributed import Client

    tmp = Path(tempfile.mkdtemp(prefix="eapopt-dask-"))
    sched_file = tmp / "scheduler.json"
    penv = dict(os.environ, **(env or {}))
    penv.setdefault("MPLBACKEND", "Agg")
    # the workers import the test's own tasks from the checkout, as the client does
    root = str(Path(__file__).resolve().parents[1])
    penv["PYTHONPATH"] = os.pathsep.join([root] + ([penv["PYTHONPATH"]] if penv.get("PYTHONPATH") else []))
    logs = open(tmp / "cluster.log", "wb")
    procs = []
    try:
        procs.append(subprocess.Popen(_dask_cli() + ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                                     "--no-dashboard", "--scheduler-file", str(sched_file)],
                                      stdout=logs, stderr=subprocess.STDOUT, env=penv, cwd=tmp))
        deadline = time.monotonic() + timeout_s
        while not sched_file.exists():
            if procs[0].poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"dask scheduler did not start: {(tmp / 'cluster.log').read_text()[-2000:]}")
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written whole, but give the writer a moment
        address = json.loads(sched_file.read_text())["address"]
        for i in range(n_workers):
            procs.append(subprocess.Popen(_dask_cli() + ["worker", address, "--nworkers", "1", "--nthreads", "1",
                                                         "--no-dashboard", "--name", f"w{i}",
                                                         "--local-directory", str(tmp / f"w{i}")],
                                          stdout=logs, stderr=subprocess.STDOUT, env=penv, cwd=tmp))
        with Client(address, timeout=f"{timeout_s}s", set_as_default=False) as c:
            c.wait_for_workers(n_workers, timeout=max(1.0, deadline - time.monotonic()))
        yield Cluster(address, procs)
    finally:
        _stop(procs, 20.0)
        logs.close()
        shutil.rmtree(tmp, ignore_errors=True)
