"""The executor: the same outcomes, in task order, from every backend; failures reported, not raised."""

from __future__ import annotations

import io
import sys

import pytest

from eapopt._util.executor import (
    SCHEDULER_ENV,
    DaskExecutor,
    ProcessExecutor,
    Progress,
    SerialExecutor,
    Task,
    make_executor,
    task_seed,
)
from eapopt.errors import EapoptError, ExecutorError


def _tasks(n=5):
    # task_seed itself is the task function: module level, deterministic, and it fails on a bad key
    return [Task(f"k{i}", task_seed, {"key": f"k{i}", "seed": 7}) for i in range(n)] + [
        Task("bad", task_seed, {"key": None})]


def test_task_seed_is_the_key_s_and_independent_of_the_process():
    assert task_seed("a") == task_seed("a")
    assert task_seed("a") != task_seed("b")
    assert task_seed("a", 1) != task_seed("a", 0)
    assert 0 <= task_seed("x") < 2 ** 32
    # the value is fixed (SeedSequence of the sweep seed and SHA-256 words): it must not drift
    assert task_seed("tradeoff/paper/ms_max=1.2") == task_seed("tradeoff/paper/ms_max=1.2", 0)


def test_serial_outcomes_in_order_with_the_failure_reported():
    out = SerialExecutor().map(_tasks())
    assert [o.key for o in out] == ["k0", "k1", "k2", "k3", "k4", "bad"]
    assert [o.value for o in out[:5]] == [task_seed(f"k{i}", 7) for i in range(5)]
    assert not out[-1].ok and out[-1].value is None
    assert out[-1].error.startswith("AttributeError: ") and "\n" not in out[-1].error
    assert all(o.ok for o in out[:5]) and out[0].peak_rss_mb > 10


def test_local_processes_equal_serial():
    serial = SerialExecutor().map(_tasks())
    with ProcessExecutor(2) as ex:
        par = ex.map(_tasks())
        again = ex.map(_tasks(2))  # the pool is kept between maps
    assert [(o.key, o.ok, o.value, o.error) for o in par] == [(o.key, o.ok, o.value, o.error) for o in serial]
    assert [o.value for o in again] == [o.value for o in serial[:2]] + [None]
    assert len({o.worker for o in par}) >= 1 and all(":" in o.worker for o in par)


def test_local_processes_report_a_task_that_cannot_be_sent():
    with ProcessExecutor(2) as ex:
        out = ex.map([Task("lambda", lambda: 1), Task("ok", task_seed, {"key": "a"})])
    assert not out[0].ok and "the task cannot be sent to a worker process (Can't pickle local object" in out[0].error
    assert out[1].ok and out[1].value == task_seed("a")


def test_local_workers_get_one_blas_thread():
    import os

    with ProcessExecutor(2) as ex:
        out = ex.map([Task(f"k{i}", os.getenv, {"key": "OPENBLAS_NUM_THREADS"}) for i in range(2)])
    assert [o.value for o in out] == [os.environ.get("OPENBLAS_NUM_THREADS", "1")] * 2


def test_dask_cluster_equals_serial(dask_scheduler):
    serial = SerialExecutor().map(_tasks())
    seen = []
    with make_executor(scheduler=dask_scheduler) as ex:
        assert isinstance(ex, DaskExecutor) and ex.workers == 2
        out = ex.map(_tasks(), on_done=lambda i, o: seen.append((i, o.key)))
    assert [(o.key, o.ok, o.value, o.error) for o in out] == [(o.key, o.ok, o.value, o.error) for o in serial]
    assert sorted(seen) == [(i, t.key) for i, t in enumerate(_tasks())]


def test_make_executor_choices(monkeypatch):
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    assert isinstance(make_executor(1), SerialExecutor)
    ex = make_executor(3)
    assert isinstance(ex, ProcessExecutor) and ex.workers == 3
    assert isinstance(make_executor(default=1), SerialExecutor)
    for bad in (0, -2, 1.5):
        with pytest.raises(ExecutorError, match="--workers must be a whole number >= 1"):
            make_executor(bad)
    with pytest.raises(ExecutorError, match="not both"):
        make_executor(2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(ExecutorError, match="--scheduler is empty"):
        make_executor(scheduler=" ")


def test_unreachable_scheduler_is_one_line_after_a_bounded_wait():
    pytest.importorskip("distributed")
    import time

    t0 = time.monotonic()
    with pytest.raises(ExecutorError, match=r"no dask scheduler answers at tcp://127\.0\.0\.1:9 \(waited 1 s") as e:
        make_executor(environ={SCHEDULER_ENV: "tcp://127.0.0.1:9"}, timeout_s=1.0)
    assert "\n" not in str(e.value) and time.monotonic() - t0 < 30


def test_without_dask_the_scheduler_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(EapoptError, match=r"pip install 'eapopt\[distributed\]'"):
        make_executor(scheduler="tcp://127.0.0.1:8786")
    local = make_executor(2)                                    # local processes still work, and agree
    assert isinstance(local, ProcessExecutor)
    got = {o.key: (o.ok, o.value) for o in local.map(_tasks(3))}
    want = {o.key: (o.ok, o.value) for o in SerialExecutor().map(_tasks(3))}
    assert got == want and got["k0"] == (True, task_seed("k0", 7)) and got["bad"][0] is False


def test_progress_lines():
    buf = io.StringIO()
    p = Progress(3, "eapopt test", stream=buf, min_interval_s=0.0)
    for o in SerialExecutor().map(_tasks(2)):
        p.update(o)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("eapopt test: 1/3 done, ") and "ETA" in lines[0]
    assert lines[-1].startswith("eapopt test: 3/3 done, 1 failed, ") and lines[-1].endswith("ETA 0 s")
