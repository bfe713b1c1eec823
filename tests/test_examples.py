"""Every script in docs/examples runs and writes what it says."""

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"


def _run(script, argv, monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(script)] + [str(a) for a in argv])
    runpy.run_path(str(script), run_name="__main__")


def test_compare_with_paper(tmp_path, monkeypatch, capsys):
    _run(EXAMPLES / "compare_with_paper.py", [tmp_path], monkeypatch)
    assert (tmp_path / "compare.md").is_file()
    assert (tmp_path / "compare-response-step-0.8mm.png").stat().st_size > 10_000
    assert "my PI" in capsys.readouterr().out


def test_fit_your_data(tmp_path, monkeypatch, capsys):
    _run(EXAMPLES / "fit_your_data.py", [EXAMPLES.parents[1] / "problems" / "data" / "eap_chirp.csv", tmp_path],
         monkeypatch)
    import eapopt as ea

    m = ea.load_model(tmp_path / "model.json")
    assert m.structure == "armax" and m.orders["na"] == 3
    out = capsys.readouterr().out
    if "does not give a usable design" in out:  # reported with its cause, and no design written
        assert "closed-loop unstable" in out and not (tmp_path / "design.json").exists()
    else:
        assert ea.load_design(tmp_path / "design.json").method == "paper"


def test_tune_your_actuator(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _run(EXAMPLES / "tune_your_actuator.py", [], monkeypatch)
    assert (tmp_path / "tune-example" / "tuned.json").is_file()
