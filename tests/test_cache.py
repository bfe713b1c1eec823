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
    mtime = libs[0].stat().st_mtime_ns
    v = np.array([0.5, -2.0, 3.0])
    assert float(g(v)) == pytest.approx(float(f(v)), rel=1e-15)
    compiled(f)  # same function: loaded, not compiled
    assert libs[0].stat().st_mtime_ns == mtime and len(list((tmp_path / "casadi").iterdir())) == 1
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
