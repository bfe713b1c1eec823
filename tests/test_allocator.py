"""glibc's large-block thresholds during a task, where the environment fixed them (dask's nanny)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading

import pytest

from eapopt._util import allocator as _allocator
from eapopt._util.allocator import fixed_trim_threshold, task_allocator
from eapopt._util.executor import Task, make_executor

glibc_only = pytest.mark.skipif(_allocator._glibc() is None, reason="glibc's mallopt is Linux/glibc only")


def test_fixed_trim_threshold_is_read_from_the_environment():
    assert fixed_trim_threshold({"MALLOC_TRIM_THRESHOLD_": "65536"}) == 65536
    assert fixed_trim_threshold({}) is None
    assert fixed_trim_threshold({"MALLOC_TRIM_THRESHOLD_": "lots"}) is None
    assert fixed_trim_threshold({"MALLOC_TRIM_THRESHOLD_": "-1"}) is None
    assert fixed_trim_threshold({"MALLOC_TRIM_THRESHOLD_": str(2 ** 40)}) == 2 ** 31 - 1


class _Recorder:
    def __init__(self):
        self.calls = []

    def mallopt(self, param, value):
        self.calls.append(("mallopt", param, value))
        return 1

    def malloc_trim(self, pad):
        self.calls.append(("trim", pad))
        return 1


def test_raised_by_the_first_task_and_restored_by_the_last(monkeypatch):
    rec = _Recorder()
    monkeypatch.setattr(_allocator, "_glibc", lambda: rec)
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")
    inside = threading.Event()
    release = threading.Event()

    def other_task():
        with task_allocator():
            inside.set()
            release.wait(10)

    t = threading.Thread(target=other_task)
    t.start()
    inside.wait(10)
    with task_allocator():  # a second task while the first runs: nothing changes
        assert rec.calls == [("mallopt", -3, 32 << 20), ("mallopt", -1, 64 << 20)]
    assert len(rec.calls) == 2
    release.set()
    t.join(10)
    assert rec.calls[2:] == [("mallopt", -3, 128 << 10), ("mallopt", -1, 65536), ("trim", 0)]


def test_nothing_is_touched_when_the_environment_fixes_nothing(monkeypatch):
    rec = _Recorder()
    monkeypatch.setattr(_allocator, "_glibc", lambda: rec)
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    with task_allocator():
        pass
    assert rec.calls == []


@glibc_only
def test_large_arrays_stop_faulting_inside_a_task():
    # the nanny's setting, in a fresh process (glibc reads it at start-up): a 1 MiB array freed and
    # allocated again is a new mapping each time (256 page faults), unless the task raised the threshold
    script = textwrap.dedent("""
        import resource, numpy as np
        from eapopt._util.allocator import task_allocator
        def faults(n=300):
            r0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            for _ in range(n):
                a = np.ones(1 << 17)
                del a
            return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0
        before = faults()
        with task_allocator():
            inside = faults()
        print(before, inside, faults())
    """)
    env = dict(os.environ, MALLOC_TRIM_THRESHOLD_="65536")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60, check=True)
    before, inside, after = map(int, out.stdout.split())
    assert before > 300 * 200  # every array faulted in again
    assert inside < before / 20
    assert after > before / 2  # the environment's setting is back after the task


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_dask_workers_fix_the_trim_threshold(dask_scheduler):
    # the premise of task_allocator: dask's nanny starts its workers with the variable set
    with make_executor(scheduler=dask_scheduler) as ex:
        out = ex.map([Task("env", os.getenv, {"key": "MALLOC_TRIM_THRESHOLD_"})])
    assert out[0].ok and fixed_trim_threshold({"MALLOC_TRIM_THRESHOLD_": out[0].value}) is not None
