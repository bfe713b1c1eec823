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
    assert libs[0].stat().st_ino == inode and sorted(p.name for p in (tmp_path / "casadi").iterdir()) == [
        libs[0].name, libs[0].name + ".sha256"]  # the library and its checksum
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
    for name in ("f0.so.sha256", "f1.so.sha256", "f2.so.sha256"):  # a checksum goes with its library
        (tmp_path / name).write_text("0" * 64)
    removed = _cache.prune(tmp_path, max_bytes=2500, now=now, keep=(tmp_path / "f1.so",))
    # f0 is older than 30 days; then the oldest used until <= 2500 bytes, f1 kept
    assert sorted(p.name for p in removed) == ["f0.so", "f2.so"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f1.so", "f1.so.sha256", "f3.so", "other.txt"]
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
    assert [p.name for p in (tmp_path / "casadi").glob("sq-*.sha256")] == [libs[0].name + ".sha256"]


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


_SEVEN = ("import sys; from eapopt._util.casadi_backend import ca, compiled_as; x = ca.SX.sym('x'); "
          "f = compiled_as('seven', sys.argv[1], 'k', lambda: ca.Function('seven', [x], [7 * x * x])); "
          "print(float(f(2.0)))")


def _seven(cache, src) -> subprocess.CompletedProcess:
    import os

    env = dict(os.environ, EAPOPT_CACHE_DIR=str(cache))
    return subprocess.run([sys.executable, "-c", _SEVEN, str(src)], capture_output=True, text=True, env=env,
                          timeout=120)


@needs_cc
@pytest.mark.parametrize("damage", ["truncated", "overwritten"])
def test_a_damaged_library_in_the_cache_is_rebuilt_not_loaded(tmp_path, damage):
    """A library cut short (a full disk, a killed copy) or overwritten is found by its key like a good
    one; loading it would crash the process (SIGBUS on a truncated file), so it is built again."""
    import shutil

    src = tmp_path / "builder.py"
    src.write_text("# the builder\n")
    good, bad = tmp_path / "good", tmp_path / "bad"
    run = _seven(good, src)
    assert run.returncode == 0 and float(run.stdout) == 28.0, run.stderr
    (bad / "casadi").mkdir(parents=True)
    for p in (good / "casadi").iterdir():
        if p.is_file():
            shutil.copy(p, bad / "casadi" / p.name)
    (lib,) = (bad / "casadi").glob("seven-*.so")
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 2] if damage == "truncated" else data[:64] + b"\0" * (len(data) - 64))
    run = _seven(bad, src)
    assert run.returncode == 0 and float(run.stdout) == 28.0, (run.returncode, run.stderr[-300:])
    assert lib.read_bytes() == (good / "casadi" / lib.name).read_bytes() or len(lib.read_bytes()) > len(data) // 2
    run = _seven(bad, src)  # and the rebuilt library is loaded
    assert run.returncode == 0 and float(run.stdout) == 28.0


@needs_cc
def test_an_unusable_cache_folder_falls_back_to_the_function_in_memory(tmp_path, monkeypatch):
    """A cache folder that cannot be made (a file in its path) or written (a read-only disk) is
    the compiler failing: RuntimeError, on which the callers build the function in memory."""
    import scipy.signal

    from eapopt._util import casadi_backend, filtering

    (tmp_path / "a-file").write_text("")
    monkeypatch.setenv("EAPOPT_CACHE_DIR", str(tmp_path / "a-file" / "cache"))
    x = ca.SX.sym("x")
    src = str(tmp_path / "builder.py")
    (tmp_path / "builder.py").write_text("# the builder\n")
    with pytest.raises(RuntimeError, match="cache"):
        casadi_backend.compiled_as("twice", src, "k", lambda: ca.Function("twice", [x], [2 * x]))
    filtering._recursion.cache_clear()
    filtering._compiled_orders.cache_clear()
    try:
        a = [1.0, -1.2, 0.5, -0.1, 0.02, 0.001]
        w = np.random.default_rng(3).standard_normal(300)
        np.testing.assert_allclose(filtering.lfilter([0.5, 0.2], a, w), scipy.signal.lfilter([0.5, 0.2], a, w),
                                   rtol=1e-10, atol=1e-12)
        assert not filtering._recursion(filtering._order(len(a) - 1), True).compiled
    finally:
        filtering._recursion.cache_clear()
        filtering._compiled_orders.cache_clear()
    monkeypatch.setenv("EAPOPT_CACHE_DIR", str(tmp_path / "writable"))

    def read_only(*_args, **_kwargs):
        raise PermissionError(30, "Read-only file system")

    monkeypatch.setattr(casadi_backend.tempfile, "mkdtemp", read_only)
    with pytest.raises(RuntimeError, match="cache"):
        casadi_backend.compiled_as("twice", src, "k", lambda: ca.Function("twice", [x], [2 * x]))


@needs_cc
def test_the_key_holds_the_platform(tmp_path, monkeypatch):
    """A cache folder shared by machines of two architectures (a network home) holds one library
    for each: another machine's library is not loaded."""
    import platform

    monkeypatch.setenv("EAPOPT_CACHE_DIR", str(tmp_path))
    from eapopt._util.casadi_backend import compiled_as

    x = ca.SX.sym("x")
    builds = []

    def build():
        builds.append(1)
        return ca.Function("plat", [x], [3 * x])

    src = str(tmp_path / "builder.py")
    (tmp_path / "builder.py").write_text("# the builder\n")
    compiled_as("plat", src, "k", build)
    compiled_as("plat", src, "k", build)
    assert len(builds) == 1
    monkeypatch.setattr(platform, "machine", lambda: "another-architecture")
    compiled_as("plat", src, "k", build)
    assert len(builds) == 2
