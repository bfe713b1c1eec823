"""The wheel, installed non-editable, works outside the checkout.

Builds a wheel from a copy of the sources, installs it without dependencies into a fresh
venv whose only other path is the test venv's site-packages (for casadi, numpy, ...; the
editable eapopt of the checkout is *not* importable there: its ``.pth`` hook is not read),
and runs ``eapopt fit --quiet``, ``eapopt tune``, ``eapopt design --method paper`` and
``eapopt reproduce --quick --out <tmp>`` from an empty temporary folder.  Each must exit 0,
use the shipped data and problem files, and write nothing into the current folder.

Marked ``wheel`` (about a minute and a half): ``.ci/run`` runs it (``pytest -m wheel``), the
default ``pytest`` run does not.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

pytestmark = pytest.mark.wheel

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, env, timeout=900):
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd}: exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(eapopt executable, python, environment) of a venv holding only the built wheel."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("eapopt", "problems"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = base / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(src)], base, os.environ)
    wheel = next(dist.glob("eapopt-*.whl"))
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], base, os.environ)
    py = venv / "bin" / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     base, os.environ).stdout.strip())
    # the dependencies of the test venv, as a plain path (no .pth processing: no editable eapopt)
    (site / "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([str(py), "-m", "pip", "install", "--no-deps", "-q", str(wheel)], base, os.environ)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    env["MPLBACKEND"] = "Agg"
    env["EAPOPT_CACHE_DIR"] = str(base / "cache")
    return venv / "bin" / "eapopt", py, env


def test_the_installed_package_is_the_wheel_not_the_checkout(installed, tmp_path):
    _, py, env = installed
    r = _run([str(py), "-c", "import eapopt, eapopt._util.resources as r; print(eapopt.__file__); "
              "print(r.shipped_folder()); print(r.problem_names(), r.data_names(), r.model_names())"], tmp_path, env)
    out = r.stdout.splitlines()
    assert str(ROOT) not in out[0] and "site-packages" in out[0]
    assert out[1].endswith(os.path.join("eapopt", "problem_files")) and str(ROOT) not in out[1]
    assert "['paper', 'paper-robust']" in out[2] and "eap_chirp.csv" in out[2] and "paper-eq3" in out[2]


@pytest.mark.parametrize("args, needle", [
    (["fit", "--quiet"], "armax (3, 3, 3, 0): loss"),
    (["design", "--method", "paper"], "paper design (pole cancellation)"),
    (["tune", "--starts", "1", "--random", "2", "--sobol", "32"], "tuned"),
])
def test_commands_run_from_an_empty_folder_and_write_nothing_there(installed, tmp_path, args, needle):
    exe, _, env = installed
    r = _run([str(exe), *args], tmp_path, env)
    assert needle in r.stdout
    assert list(tmp_path.iterdir()) == []  # no JIT artefacts, no stray files


def test_reproduce_writes_only_the_folder_asked_for(installed, tmp_path):
    exe, _, env = installed
    _run([str(exe), "reproduce", "--quick", "--out", "res"], tmp_path, env, timeout=1800)
    assert [p.name for p in tmp_path.iterdir()] == ["res"]
    names = {p.name for p in (tmp_path / "res").iterdir()}
    assert {"report.md", "compare.md", "fig06-fit.png", "model-armax-3330.json"} <= names
    assert not any(n.startswith(("jit_tmp", "tmp_casadi")) for n in names)
