"""The bad-input classes on the commands for actuators with hysteresis (``fit --hysteresis``,
``experiment --kind hysteresis``) and on ``eapopt app``'s arguments, in real processes: one line,
exit 2, nothing written, before any work."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time

import pytest

import eapopt as ea
from eapopt.errors import EapoptError


@pytest.fixture()
def folder(tmp_path):
    shutil.copy(ea.default_data_path(), tmp_path / "g.csv")
    lines = (tmp_path / "g.csv").read_text().splitlines()
    big = [ln if ln.startswith("#") or ln[:1].isalpha() else
           ",".join([ln.split(",")[0]] + [repr(float(v) * 1e300) for v in ln.split(",")[1:]]) for ln in lines]
    (tmp_path / "big.csv").write_text("\n".join(big) + "\n")
    (tmp_path / "link.csv").symlink_to(tmp_path / "g.csv")
    return tmp_path


CASES = [
    (["fit", "g.csv", "--hysteresis", "auto", "--out", "g.csv"], "would destroy the input"),
    (["fit", "g.csv", "--hysteresis", "3", "--orders", "2", "2", "1", "--out", "link.csv"], "symbolic link"),
    (["fit", "g.csv", "--hysteresis", "auto", "--plot", "figs", "--out", "missing/m.json"], "does not exist"),
    (["fit", "big.csv", "--hysteresis", "auto", "--out", "m.json"], "overflows a double"),
    (["fit", "g.csv", "--hysteresis", "0", "--out", "m.json"], "--hysteresis"),
    (["experiment", "--kind", "hysteresis", "--band", "0.05", "1", "--amplitude", "7", "--duration", "1e9",
      "--ts", "0.004", "--out", "h.csv"], "of memory"),
    (["experiment", "--kind", "hysteresis", "--band", "0.05", "1", "--amplitude", "1e200", "--duration", "60",
      "--ts", "0.004", "--out", "h.csv"], "--amplitude must be"),
    (["experiment", "--kind", "hysteresis", "--band", "0.05", "1", "--amplitude", "7", "--duration", "60",
      "--ts", "nan", "--out", "h.csv"], "--ts must be"),
    (["app", "--port", "0", "--no-browser"], "--port must be"),
    (["app", "--port", "70000", "--no-browser"], "--port must be"),
]


@pytest.mark.parametrize("argv, needle", CASES, ids=[" ".join(c[0][:3]) + f" [{i}]" for i, c in enumerate(CASES)])
def test_one_line_exit_2_nothing_written(folder, argv, needle):
    before = {p: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "eapopt.cli", *argv], cwd=folder, capture_output=True, text=True,
                       timeout=120, env=dict(os.environ, MPLBACKEND="Agg"))
    dt = time.perf_counter() - t0
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and err[0].startswith("eapopt: error: "), r.stderr
    assert needle in err[0], err[0]
    assert dt < 15.0  # interpreter and imports included; the refusal itself comes before any fit
    assert {p: p.read_bytes() for p in folder.iterdir() if p.is_file()} == before
    assert sorted(p.name for p in folder.iterdir()) == ["big.csv", "g.csv", "link.csv"]


def test_app_port_in_use_is_refused_before_the_curve():
    from eapopt.app.server import check_port

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        t0 = time.perf_counter()
        with pytest.raises(EapoptError, match=f"--port {busy}: cannot serve on 127.0.0.1:{busy}"):
            check_port(busy)
        assert time.perf_counter() - t0 < 1.0
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    assert check_port(free) == free
    for bad in (0, 65536, -1, 5006.5, True):
        with pytest.raises(EapoptError, match="--port must be a whole number in \\[1, 65535\\]"):
            check_port(bad)
