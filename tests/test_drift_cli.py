"""``eapopt fit A.csv B.csv ...``: the drift report through eapopt.cli.main, its files and its refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_status import exit_code
from hysteresis_strip import estimation_input, strip, validation_input

import eapopt as ea
from eapopt.cli import main


@pytest.fixture(scope="module")
def strip_states(tmp_path_factory):
    d = tmp_path_factory.mktemp("states")
    u, uv = estimation_input(24.0), validation_input(3, 12.0)
    for tag, drifted in (("wet", False), ("dry", True)):
        s = strip(5, drifted)
        ea.save_data(s.record(u, 21 + drifted, tag), d / f"{tag}.csv")
        ea.save_data(s.record(uv, 31 + drifted, tag + "-val"), d / f"{tag}-val.csv")
    return d


def test_several_files_print_the_drift_table_and_write_models_and_report(strip_states, capsys):
    d = strip_states
    rc = main(["fit", str(d / "wet.csv"), str(d / "dry.csv"), "--hysteresis", "6", "--orders", "3", "3", "1",
               "--validate", str(d / "wet-val.csv"), "--validate", str(d / "dry-val.csv"),
               "--out", str(d / "models")])
    out = capsys.readouterr().out
    assert rc == 0
    assert out.splitlines()[0].startswith("wet: hammerstein oe (3, 3, 1) with 6 plays")
    assert "Drift between the experiments (reference: wet" in out and "significant drift" in out
    doc = json.loads((d / "models" / "drift.json").read_text())
    assert doc["kind"] == "eapopt.drift" and doc["models"] == ["wet.json", "dry.json"]
    assert {"dc_gain", "pair1_fn_hz", "hysteresis_ratio"} <= set(doc["significant"])
    ratio = next(c for c in doc["changes"] if c["key"] == "hysteresis_ratio")
    truth = strip(5, True).model.hysteresis_ratio() / strip(5).model.hysteresis_ratio()
    assert abs(ratio["factor"] - truth) < 3.5 * ratio["factor_std"]
    for tag in ("wet", "dry"):
        m = ea.load_model(d / "models" / f"{tag}.json")
        assert isinstance(m, ea.HammersteinModel)
        val = ea.load_data(d / f"{tag}-val.csv")
        assert ea.identification.nrmse_fit(val.y, m.simulate(val.u)) > 95.0


@pytest.mark.slow
def test_several_files_write_the_drift_figure_and_each_fit_s(strip_states):
    d = strip_states
    rc = main(["fit", str(d / "wet.csv"), str(d / "dry.csv"), "--hysteresis", "3", "--orders", "3", "3", "1",
               "--plot", str(d / "figs"), "--quiet"])
    assert rc == 0
    for name in ("drift_parameters.png", "fit_wet_hysteresis_loops.png", "fit_dry_measured_vs_model.png"):
        assert (d / "figs" / name).stat().st_size > 10_000


def test_quiet_prints_the_verdict_line_only(strip_states, capsys):
    d = strip_states
    rc = main(["fit", str(d / "wet.csv"), str(d / "dry.csv"), "--hysteresis", "3", "--orders", "3", "3", "1",
               "--quiet"])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(out) == 1 and out[0].startswith("significant drift")


def test_a_linear_plant_without_drift_through_the_cli(tmp_path, capsys):
    m = ea.PolynomialModel("arx", 0.01, A=[1, -1.3, 0.6], B=[0.4, 0.25], units=("V", "um"))
    u = np.random.default_rng(7).choice([-1.0, 1.0], 1500)
    for k in range(3):
        y = m.simulate(u, np.random.default_rng(70 + k).normal(0, 0.05, u.size))
        ea.save_data(ea.IOData(np.arange(u.size) * 0.01, u, y, units=("s", "V", "um")), tmp_path / f"run{k}.csv")
    rc = main(["fit", *(str(tmp_path / f"run{k}.csv") for k in range(3)), "--structure", "arx", "--orders", "2", "2",
               "0", "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert rc == 0 and "no significant drift" in out
    doc = json.loads((tmp_path / "o" / "drift.json").read_text())
    assert doc["significant"] == [] and len(doc["changes"]) == 2 * len(doc["quantities"])
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["drift.json", "run0.json", "run1.json", "run2.json"]


def _write(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(f"{v:.10g}" for v in r) for r in rows) + "\n")


@pytest.mark.parametrize("kind, what", [
    ("ts", "same sampling period"),
    ("units", "same units"),
    ("columns", "column"),
    ("validate", "one --validate per file"),
    ("select", "--select-order does not apply"),
    ("out-file", "--out is a folder"),
])
def test_files_that_cannot_be_compared_exit_2_in_one_line(strip_states, tmp_path, capsys, kind, what):
    d = strip_states
    a = ea.load_data(d / "wet.csv")
    b = tmp_path / "other.csv"
    extra = []
    if kind == "ts":
        _write(b, "t_s,u_V,y_mm", zip(np.arange(a.n) * 0.008, a.u, a.y))
    elif kind == "units":
        _write(b, "t_s,u_V,y_um", zip(a.t, a.u, 1000 * a.y))
    elif kind == "columns":
        _write(b, "t,voltage,position", zip(a.t, a.u, a.y))
    else:
        ea.save_data(a, b)
        extra = {"validate": ["--validate", str(d / "wet-val.csv")], "select": ["--select-order", "3"],
                 "out-file": []}[kind]
    out = tmp_path / ("models.json" if kind == "out-file" else "models")
    rc = exit_code(["fit", str(d / "wet.csv"), str(b), "--hysteresis", "3", "--orders", "3", "3", "1",
                    "--out", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("eapopt: error:") and len(err.splitlines()) == 1 and what in err, err
    assert not out.exists()


@pytest.mark.slow
def test_the_drift_example_recovers_its_strip_s_drift(tmp_path, monkeypatch, capsys):
    import runpy
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "docs" / "examples" / "drift_strip.py"
    monkeypatch.setattr(sys, "argv", [str(script), str(tmp_path)])
    runpy.run_path(str(script), run_name="__main__")
    doc = json.loads((tmp_path / "drift.json").read_text())
    assert set(doc["significant"]) == {"dc_gain", "pair1_fn_hz", "real1_tau_s", "hysteresis_ratio"}
    gain = next(c for c in doc["changes"] if c["key"] == "dc_gain")
    assert abs(gain["factor"] - 0.75) < 3.5 * gain["factor_std"]
    assert (tmp_path / "drift_parameters.png").stat().st_size > 10_000
    assert "Drift between the experiments" in capsys.readouterr().out
