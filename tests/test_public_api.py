"""DESIGN.md's public-API block, line by line as written, and the file formats it fixes."""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_design_md_public_api_block(monkeypatch):
    monkeypatch.chdir(ROOT)  # the block uses repository-relative paths
    import eapopt as ea

    data = ea.load_data("problems/data/eap_chirp.csv")
    fit = ea.fit(data, structure="armax", orders=(3, 3, 3, 0))
    model = ea.paper_model()
    paper = ea.design_paper(model, pm_deg=60)
    prob = ea.load_problem("problems/paper.toml")
    tuned = ea.tune(prob, objective="settling")
    hand = ea.PID(Kp=0.65, Ki=11.7, Kd=3e-5, Ka=50, Ts=0.004, u_min=-7, u_max=7)
    sim = ea.simulate(model, tuned.design, ea.step(0.8, duration=20))
    table = ea.compare([paper, tuned.design, hand], model=model)
    mg = ea.margins(model, hand)

    assert isinstance(fit, ea.FitResult) and fit.model.structure == "armax"
    assert isinstance(sim, ea.SimResult) and isinstance(table, ea.Comparison) and isinstance(mg, ea.Margins)
    # the tuned design beats the paper's, verified on the exact simulation
    assert sim.metrics().settling_time_s < ea.simulate(model, paper, ea.step(0.8, duration=20)).metrics().settling_time_s
    assert tuned.verified and tuned.margins_nominal.phase_margin_deg >= 60 - 1e-6
    assert [r["design"] for r in table.rows] == ["paper design", "tuned", "hand"]


def test_design_json_has_the_fields_of_design_md(tmp_path):
    from eapopt.cli import main

    out = tmp_path / "d.json"
    assert main(["design", "--method", "paper", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    for k in ("kind", "method", "Ts", "Kp", "Ki", "Kd", "Ka", "u_min", "u_max", "law", "margins", "metrics", "solver"):
        assert k in d, k
    for k in ("phase_margin_deg", "crossover_hz", "gain_margin_db", "ms"):
        assert k in d["margins"], k
    for k in ("overshoot_pct", "settling_time_s", "rise_time_s", "peak_time_s", "effort_Vs", "peak_u_V"):
        assert k in d["metrics"]["step-0.8mm"], k
    assert set(d["solver"]) == {"success", "status", "message", "iterations", "time_s"}


def test_model_json_has_the_fields_of_design_md(tmp_path):
    from eapopt.cli import main

    out = tmp_path / "m.json"
    assert main(["fit", "--out", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    for k in ("kind", "structure", "Ts", "nk", "A", "B", "C", "loss", "noise_variance", "fit_percent",
              "std_errors", "covariance"):
        assert k in d, k
    n = len(d["std_errors"])
    assert len(d["covariance"]) == n and all(len(row) == n for row in d["covariance"])
