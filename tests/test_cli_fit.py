"""``eapopt fit`` through eapopt.cli.main."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt.cli import main


def _csv(tmp_path, name="d.csv", n=1500, seed=0, u=None):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal(n)) if u is None else u
    y = lfilter([0, 1, 0.5], [1, -1.5, 0.7], u) + lfilter([1, -1, 0.2], [1, -1.5, 0.7], 0.3 * rng.standard_normal(n))
    p = tmp_path / name
    ea.save_data(ea.IOData(t=np.arange(n) * 0.01, u=u, y=y), p)
    return p


def test_fit_writes_model_and_prints_summary(tmp_path, capsys):
    d = _csv(tmp_path)
    v = _csv(tmp_path, "v.csv", seed=1)
    out = tmp_path / "m.json"
    rc = main(["fit", str(d), "--orders", "2", "2", "2", "1", "--validate", str(v), "--out", str(out),
               "--plot", str(tmp_path / "figs")])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "ARMAX model" in cap.out and "+-" in cap.out and "Validation" in cap.out
    doc = json.loads(out.read_text())
    assert doc["kind"] == "eapopt.model" and doc["structure"] == "armax" and doc["nk"] == 1
    for key in ("A", "B", "C", "loss", "noise_variance", "fit_percent", "std_errors", "covariance"):
        assert key in doc
    assert set(doc["std_errors"]) == {"a1", "a2", "b0", "b1", "c1", "c2"}
    m = ea.load_model(out)
    assert m.structure == "armax"
    for f in ("fit_measured_vs_model.png", "fit_fft.png", "fit_residuals.png", "fit_bode.png"):
        assert (tmp_path / "figs" / f).stat().st_size > 1000


def test_fit_default_data(tmp_path, capsys):
    out = tmp_path / "paper.json"
    rc = main(["fit", "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err  # the embedded data is shipped (problems/data): never missing
    d = json.loads(out.read_text())
    assert d["structure"] == "armax" and d["Ts"] == 0.004 and len(d["A"]) == 4
    line = cap.out.strip().splitlines()[0]
    assert line.startswith("armax (3, 3, 3, 0): loss ") and "residuals" in line and line.endswith("ok (converged; stable and not diverging; residuals white and independent of the input)")


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--structure", "oe", "--orders", "3", "3", "3", "0"], "oe orders are (nb, nf, nk)"),
        (["--orders", "400", "400", "400", "0"], "need at least"),
        (["--orders", "60", "60", "60", "0"], "at most 150"),
        (["--structure", "arx", "--orders", "4000", "4000", "0"], "need at least"),
        (["--structure", "arx", "--orders", "1", "1", "5000"], "leaves no usable samples"),
        (["--max-iter", "1", "--starts", "arx", "--random", "0"], "did not converge"),
        (["--starts", "bogus"], "unknown start"),
    ],
)
def test_fit_bad_input_exit_2_no_file(tmp_path, capsys, args, msg):
    d = _csv(tmp_path, n=1500)
    out = tmp_path / "m.json"
    rc = main(["fit", str(d), "--out", str(out)] + args)
    cap = capsys.readouterr()
    assert rc == 2
    err = cap.err.strip().splitlines()
    assert err[-1].startswith("eapopt: error:") and msg in err[-1]
    assert "Traceback" not in cap.err
    assert not out.exists()


def test_fit_not_exciting_and_missing_file(tmp_path, capsys):
    n = 1500
    d = _csv(tmp_path, n=n, u=np.sin(2 * np.pi * np.arange(n) * 0.01))
    out = tmp_path / "m.json"
    assert main(["fit", str(d), "--orders", "2", "2", "2", "1", "--out", str(out)]) == 2
    assert "persistently exciting" in capsys.readouterr().err
    assert not out.exists()
    assert main(["fit", str(tmp_path / "nope.csv")]) == 2
    assert "no such data file" in capsys.readouterr().err


def test_fit_rank_validation_is_opt_in_and_said(tmp_path, capsys):
    d = _csv(tmp_path)
    v = _csv(tmp_path, "v.csv", seed=1)
    out = tmp_path / "m.json"
    assert main(["fit", str(d), "--orders", "2", "2", "2", "1", "--validate", str(v), "--rank", "validation",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "(best mean validation fit among the minima the data cannot rule out (rank='validation'))" in text
    doc = json.loads(out.read_text())
    assert doc["selection"].endswith("(rank='validation')") and doc["ok"] is True
    assert main(["fit", str(d), "--orders", "2", "2", "2", "1", "--validate", str(v), "--out", str(out)]) == 0
    capsys.readouterr()
    assert "rank='validation'" not in json.loads(out.read_text())["selection"]
