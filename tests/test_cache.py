"""Compiled CasADi functions are cached on disk in the cache folder."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from eapopt._util import cache as _cache
from eapopt._util.casadi_backend import c_compiler, ca, compiled

needs_cc = pytest.mark.skipif(c_compiler() is None, reason="no C compiler")


def test_cache_dir_honours_the_environment_variable(tmp_path, monkeypatch):
    monkeypatch.setenv("EAPOPT_CACHE_DIR", str(tmp_path / "c"))
    assert _cache.cache_dir() == tmp_path / "c" and (tmp_path / "c").is_dir()
    assert _cache.cache_dir("casadi") == tmp_path / "c" / "casadi"
    monkeypatch.setenv("EAPOPT_CACHE_DIR", "")
    assert _cache.cache_dir().name == "eapopt"  # platformdirs' user cache folder


@needs_cc
def test_compiled_function_is_built_once_keyed_by_its_serialisation(tmp_path, monkeypatch):
    monkeypatch.setenv("EAPOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    x = ca.SX.sym("x", 3)
    f = ca.Function("cube", [x], [ca.sumsqr(x) * x[0] ** 3])
    g = compiled(f)
    libs = sorted((tmp_path / "casadi").glob("cube-*.so"))
    assert len(libs) == 1 and [p.name for p in tmp_path.iterdir()] == ["casadi"]  # nothing in the cwd
    inode = libs[0].stat().st_ino  # a rebuild would rename a new file into place
    v = np.array([0.5, -2.0, 3.0])
    assert float(g(v)) == pytest.approx(float(f(v)), rel=1e-15)
    compiled(f)  # same function: loaded, not compiled
    assert libs[0].stat().st_ino == inode and len(list((tmp_path / "casadi").iterdir())) == 1
    h = ca.Function("cube", [x], [ca.sumsqr(x) * x[1]])  # same name, other expression: another key
    compiled(h)
    assert len(list((tmp_path / "casadi").glob("cube-*.so"))) == 2


@needs_cc
def test_a_new_process_loads_the_predictor_from_the_cache(tmp_path):
    code = ("import time; from eapopt.identification.pem import Predictor, PredictorSpec; "
            "p = Predictor(PredictorSpec(2, 2, 1, 0, 0, 1)); print(p.jit)")
    env = {"EAPOPT_CACHE_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"}
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert r.returncode == 0 and r.stdout.strip() == "True", r.stderr
    assert len(list((tmp_path / "casadi").glob("pem_blk-*.so"))) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["casadi"]


def test_prune_removes_the_stale_then_the_least_recently_used(tmp_path):
    now = 1_000_000_000.0
    for i, age_days in enumerate((40, 5, 3, 1)):
        p = tmp_path / f"f{i}.so"
        p.write_bytes(b"x" * 1000)
        t = now - age_days * 86400
        import os

        os.utime(p, (t, t))
    (tmp_path / "other.txt").write_bytes(b"y" * 5000)  # not a cache entry: never touched
    removed = _cache.prune(tmp_path, max_bytes=2500, now=now, keep=(tmp_path / "f1.so",))
    # f0 is older than 30 days; then the oldest used until <= 2500 bytes, f1 kept
    assert sorted(p.name for p in removed) == ["f0.so", "f2.so"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f1.so", "f3.so", "other.txt"]
    assert _cache.prune(tmp_path, max_bytes=1e9, now=now) == []


@needs_cc
def test_the_compiled_cache_stays_within_its_size_bound(tmp_path, monkeypatch):
    monkeypatch.setenv("EAPOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("EAPOPT_CACHE_MAX_MB", "0.001")  # 1 kB: room for no library but the newest
    x = ca.SX.sym("x", 2)
    for k in range(3):
        compiled(ca.Function("sq", [x], [ca.sumsqr(x) * (k + 1)]))
    libs = list((tmp_path / "casadi").glob("sq-*.so"))
    assert len(libs) == 1


@needs_cc
def test_compiled_as_is_found_by_its_key_without_building(tmp_path, monkeypatch):
    monkeypatch.setenv("EAPOPT_CACHE_DIR", str(tmp_path))
    from eapopt._util.casadi_backend import compiled_as

    x = ca.SX.sym("x", 2)
    builds = []

    def build(k):
        builds.append(k)
        return ca.Function("keyed", [x], [ca.sumsqr(x) * k])

    src = str(tmp_path / "builder.py")
    (tmp_path / "builder.py").write_text("# the builder's source\n")
    f = compiled_as("keyed", src, "k=2", lambda: build(2.0))
    g = compiled_as("keyed", src, "k=2", lambda: build(2.0))  # the same key: loaded, not built
    assert builds == [2.0]
    assert float(f(np.array([1.0, 2.0]))) == float(g(np.array([1.0, 2.0]))) == 10.0
    h = compiled_as("keyed", src, "k=3", lambda: build(3.0))  # another key: another library
    assert builds == [2.0, 3.0] and float(h(np.array([1.0, 2.0]))) == 15.0
    assert len(list((tmp_path / "casadi").glob("keyed-*.so"))) == 2
    from eapopt._util import casadi_backend

    monkeypatch.setattr(casadi_backend, "_SOURCE_DIGESTS", {})
    (tmp_path / "builder.py").write_text("# the builder changed\n")  # a new source: built again
    compiled_as("keyed", src, "k=2", lambda: build(2.0))
    assert builds == [2.0, 3.0, 2.0]
    compiled_as("keyed", str(tmp_path / "missing.py"), "k=2", lambda: build(4.0))  # unreadable: by serialisation
    assert builds[-1] == 4.0


@needs_cc
def test_compiled_group_builds_one_library_for_several_functions(tmp_path, monkeypatch):
    monkeypatch.setenv("EAPOPT_CACHE_DIR", str(tmp_path))
    from eapopt._util.casadi_backend import compiled_group

    x = ca.SX.sym("x")
    src = str(tmp_path / "builder.py")
    (tmp_path / "builder.py").write_text("# the builder\n")
    twice, cube = compiled_group("pair", ("twice", "cube"), src, "v1",
                                 lambda: (ca.Function("twice", [x], [2 * x]), ca.Function("cube", [x], [x ** 3])))
    assert float(twice(3.0)) == 6.0 and float(cube(3.0)) == 27.0
    assert [p.name.split("-")[0] for p in (tmp_path / "casadi").glob("*.so")] == ["pair"]
    with pytest.raises(ValueError, match="expected"):  # names that are not the built functions' names
        compiled_group("pair", ("cube", "twice"), src, "v2",
                       lambda: (ca.Function("twice", [x], [2 * x]), ca.Function("cube", [x], [x ** 3])))
