"""Every script in docs/examples runs and writes what it says."""

import re
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"


def _run(script, argv, monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(script)] + [str(a) for a in argv])
    runpy.run_path(str(script), run_name="__main__")


@pytest.mark.slow  # 2 s of CPU: CI runs it with -m slow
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
    # On the embedded chirp the data do not determine the model near Nyquist, where the paper's method
    # needs a pole to cancel; the fit chooses a minimum-phase model without one (docs/identification.md),
    # on which no kc reaches 60 deg: reported with its cause, no design written.
    assert "the data cannot separate" in out and "narrow-band input" in out
    assert "the paper's method does not give a usable design on this model" in out
    assert re.search(r"no kc gives a 60 deg phase margin|closed-loop unstable", out)
    assert not (tmp_path / "design.json").exists()


def test_tune_your_actuator(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _run(EXAMPLES / "tune_your_actuator.py", [], monkeypatch)
    import eapopt as ea

    d = ea.load_design(tmp_path / "tune-example" / "tuned.json")
    assert (d.Ts, d.u_min, d.u_max, d.method) == (0.004, -7.0, 7.0, "tuned")
    m = ea.simulate(ea.paper_model(), d, ea.step(0.8, duration=20)).metrics()
    assert m.settling_time_s == pytest.approx(1.552, abs=1e-3)  # at the physical limit (results/report.md)
    assert ea.margins(ea.paper_model(), d).phase_margin_deg >= 60 - 1e-6
    assert "paper design" in capsys.readouterr().out  # the comparison table was printed


@pytest.mark.slow
def test_hysteresis_strip(tmp_path, monkeypatch, capsys):
    _run(EXAMPLES / "hysteresis_strip.py", [tmp_path], monkeypatch)
    out = capsys.readouterr().out
    fits = [float(v) for v in re.findall(r"validation fit ([\d.]+) %", out)]
    assert fits and fits[0] >= 98.0
    alone, comp = (float(v) for v in re.findall(r"rms tracking error ([\d.]+) %", out))
    assert comp < alone
    assert (tmp_path / "hysteresis_loops.png").stat().st_size > 10_000
    assert isinstance(__import__("eapopt").load_model(tmp_path / "strip.json"), __import__("eapopt").HammersteinModel)
