"""Faults with real processes: a dask scheduler killed mid-sweep, SIGTERM/SIGHUP on a sweep with
worker processes, two sweeps on one output folder.  Each runs the installed ``eapopt`` as a
subprocess, so the signals, the exit statuses and the processes left behind are the real ones."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import eapopt as ea

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dask_cluster import dask_available, dask_cluster_processes  # noqa: E402

pytestmark = pytest.mark.slow

FAST_TUNE = ["--sobol", "16", "--random", "0"]


def _eapopt(*argv, **kw) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("eapopt")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "eapopt.cli"]
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.Popen(cmd + [str(a) for a in argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, **kw)


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int(next(x for x in (d / "status").read_text().splitlines() if x.startswith("PPid:")).split()[1])
        except (OSError, StopIteration, ValueError):
            continue
        kids.setdefault(ppid, []).append(int(d.name))
    out, todo = set(), [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = next(x for x in Path(f"/proc/{pid}/status").read_text().splitlines() if x.startswith("State:"))
    except (OSError, StopIteration):
        return False
    return "zombie" not in state


def _wait_for(cond, timeout_s: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the run ended before {what}: {proc.communicate()[1][-2000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def _records(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("*.json") if not p.name.startswith("."))


@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_signal_ends_a_sweep_as_ctrl_c_does(sig, status, tmp_path):
    out = tmp_path / "to"
    p = _eapopt("tradeoff", "--vary", "ms=1.2:2.0:40", *FAST_TUNE, "--no-limit", "--workers", "2", "--out", out)
    try:
        _wait_for(lambda: len(_records(out / "points")) >= 1, 600, "the first point's record", p)
        kids = _children(p.pid)
        assert len(kids) >= 2  # the two pool workers (and the resource tracker)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == status, err[-2000:]
    assert err.strip().splitlines()[-1] == f"eapopt: interrupted by {signal.Signals(sig).name}"
    assert "Traceback" not in err
    _wait_for(lambda: not any(_alive(k) for k in kids), 10, "the workers to end")
    recs = _records(out / "points")
    assert recs and all(json.loads(r.read_text())["record"]["value"] > 0 for r in recs)  # whole, readable
    assert not list((out / "points").glob(".*"))  # no temporary file left
    assert not (out / "tradeoff.csv").exists()  # no summary that looks complete
    assert not (out / ".eapopt.lock").exists()  # the folder is free again


def test_a_second_sweep_on_one_folder_is_refused_and_a_dead_one_s_lock_taken_over(tmp_path):
    from eapopt._util.folder_lock import FolderLock

    data = tmp_path / "units"
    data.mkdir()
    for i in range(3):
        shutil.copy(ea.default_data_path(), data / f"u{i}.csv")
    out = tmp_path / "fleet"
    first = _eapopt("batch", data, "--out", out, "--workers", "1", "--structure", "oe", "--orders", "2", "2", "0",
                    *FAST_TUNE)
    try:
        _wait_for(lambda: (out / ".eapopt.lock").exists(), 300, "the first run's lock", first)
        second = _eapopt("batch", data, "--out", out, "--workers", "1")
        _, err = second.communicate(timeout=300)
        assert second.returncode == 2
        assert err.strip().splitlines() == [err.strip()]  # one line
        assert f"in use by another eapopt run (PID {first.pid}" in err
        first.send_signal(signal.SIGKILL)  # dies holding the lock
        first.wait(timeout=30)
    finally:
        if first.poll() is None:
            first.kill()
    assert (out / ".eapopt.lock").exists()
    with FolderLock(out):  # stale: taken over
        assert json.loads((out / ".eapopt.lock").read_text())["pid"] == os.getpid()


@pytest.fixture()
def cluster():
    if not dask_available():
        if os.environ.get("EAPOPT_REQUIRE_DASK") == "1":
            pytest.fail("EAPOPT_REQUIRE_DASK=1 but dask.distributed is not installed")
        pytest.skip("dask.distributed not installed")
    with dask_cluster_processes(2) as c:  # its own cluster: the test kills the scheduler
        yield c


def _model_with_covariance(tmp_path) -> Path:
    import numpy as np

    d = json.loads((ea.default_problem_path("paper").parent / "models" / "paper-eq3.json").read_text())
    d["parameter_names"] = ["a1", "a2", "a3", "b0"]
    d["covariance"] = (1e-10 * np.eye(4)).tolist()
    m = tmp_path / "m.json"
    m.write_text(json.dumps(d))
    return m


def test_a_lost_scheduler_is_one_line_exit_2_with_what_was_kept(cluster, tmp_path):
    design = tmp_path / "d.json"
    made = _eapopt("design", "--out", design)
    made.communicate(timeout=300)
    assert made.returncode == 0
    out = tmp_path / "v.json"
    p = _eapopt("verify", design, "--model", _model_with_covariance(tmp_path), "--draws", "4000", "--chunk", "5",
                "--scheduler", cluster.address, "--out", out)
    lines: list[str] = []
    try:
        import threading

        def read():
            for line in p.stderr:
                lines.append(line)

        t = threading.Thread(target=read, daemon=True)
        t.start()
        _wait_for(lambda: any(re.search(r": [1-9]\d*/800 done", x) for x in lines), 600, "the first chunks", p)
        cluster.scheduler.kill()
        t0 = time.monotonic()
        p.wait(timeout=120)
        t.join(10)
    finally:
        if p.poll() is None:
            p.kill()
    err = "".join(lines)
    assert p.returncode == 2, err[-2000:]
    assert time.monotonic() - t0 < 60
    last = err.strip().splitlines()[-1]
    m = re.fullmatch(rf"eapopt: error: lost the dask scheduler at {re.escape(cluster.address)} after (\d+) of 800 "
                     r"chunks of draws; rerun it \(with --out DIR a rerun with --resume keeps the finished ones\)", last)
    assert m, last
    assert "Traceback" not in err and "CancelledError" not in err and " - ERROR - " not in err
    assert not out.exists()  # no result that looks complete


def test_a_lost_scheduler_in_a_resumable_sweep_says_the_finished_points_are_kept(cluster, tmp_path):
    out = tmp_path / "to"
    p = _eapopt("tradeoff", "--problem", "paper-robust", "--vary", "ms=1.2:2.0:12", *FAST_TUNE, "--no-limit",
                "--scheduler", cluster.address, "--out", out)
    try:
        _wait_for(lambda: len(_records(out / "points")) >= 1, 600, "the first point", p)
        cluster.scheduler.kill()
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 2, err[-2000:]
    last = err.strip().splitlines()[-1]
    m = re.fullmatch(rf"eapopt: error: lost the dask scheduler at {re.escape(cluster.address)} after (\d+) of 12 "
                     r"points; the (\d+) finished are kept; rerun with --resume", last)
    assert m and m.group(1) == m.group(2), last
    assert int(m.group(1)) == len(_records(out / "points")) >= 1
    assert "Traceback" not in err and "CancelledError" not in err
    assert not any((out / f"tradeoff.{x}").exists() for x in ("csv", "json", "md", "png"))
