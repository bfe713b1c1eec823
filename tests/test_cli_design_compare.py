"""The design / simulate / compare / paper-check commands: outputs and bad inputs."""

import json

import pytest

from eapopt.cli import main


def _err(capsys):
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert "Traceback" not in cap.err
    return lines[-1] if lines else ""


def test_design_writes_json_with_margins_and_metrics(tmp_path):
    out = tmp_path / "d.json"
    assert main(["design", "--method", "paper", "--pm", "60", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["kind"] == "eapopt.design" and d["law"] == "paper-eq4" and d["Ka"] == 50.0
    assert d["margins"]["phase_margin_deg"] == pytest.approx(60.0, abs=1e-6)
    assert set(d["metrics"]) == {"step-0.8mm", "step-50um", "back-and-forth"}
    assert d["metrics"]["step-0.8mm"]["settling_time_s"] == pytest.approx(4.616, abs=1e-9)


@pytest.mark.parametrize("args, msg", [
    (["--pm", "95"], "main crossover"),
    (["--crossover-hz", "50"], "main crossover"),
    (["--crossover-hz", "200"], "Nyquist"),
    (["--pm", "30"], "no kc gives"),
    (["--cancel", "0.5", "0.9"], "no pole there"),
    (["--model", "paper-eq2"], "stable plant"),
    (["--saturation", "-1"], "saturation"),
])
def test_design_bad_inputs(tmp_path, capsys, args, msg):
    out = tmp_path / "d.json"
    assert main(["design", "--out", str(out)] + args) == 2
    line = _err(capsys)
    assert line.startswith("eapopt: error:") and msg in line
    assert not out.exists()


def test_read_only_output_is_one_line_error(tmp_path, capsys):
    target = tmp_path / "afile"
    target.write_text("x")
    assert main(["design", "--out", str(target / "d.json")]) == 2
    assert "is a file, not a folder" in _err(capsys)


@pytest.mark.slow  # 2.5 s of CPU: CI runs it with -m slow
def test_compare_and_simulate(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    main(["design", "--pm", "60", "--out", str(a)])
    main(["design", "--pm", "70", "--out", str(b)])
    capsys.readouterr()
    out = tmp_path / "cmp"
    assert main(["compare", str(a), str(b), "--scenario", "step-0.8mm", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "a " in text and "b " in text  # duplicate design names replaced by file names
    assert (out / "compare.csv").read_text().count("\n") == 3
    assert main(["simulate", str(a), "--step", "0.05", "--plot", str(tmp_path / "figs")]) == 0
    assert (tmp_path / "figs" / "bode.png").is_file()


def test_compare_different_ts_and_unknown_scenario(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    main(["design", "--out", str(a)])
    d = json.loads(a.read_text())
    d["Ts"] = 0.01
    b.write_text(json.dumps(d))
    capsys.readouterr()
    out = tmp_path / "cmp"
    assert main(["compare", str(a), str(b), "--out", str(out)]) == 2
    assert "different sampling periods" in _err(capsys)
    assert not out.exists()  # nothing created for a failed run
    assert main(["compare", str(a), "--scenario", "nope", "--out", str(out)]) == 2
    assert "unknown scenario" in _err(capsys)
    assert main(["simulate", str(b), "--plot", str(tmp_path / "figs")]) == 2
    assert "Ts mismatch" in _err(capsys)
    assert not (tmp_path / "figs").exists()


def test_simulate_unstable_model_says_so(tmp_path, capsys):
    a = tmp_path / "a.json"
    main(["design", "--out", str(a)])
    capsys.readouterr()
    assert main(["simulate", str(a), "--model", "paper-eq2", "--scenario", "step-0.8mm"]) == 2
    line = _err(capsys)
    assert "diverges" in line and "model itself is unstable" in line


def test_usage_error_is_one_line(capsys):
    with pytest.raises(SystemExit) as ex:
        main(["design", "--method", "magic"])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eapopt: error:")


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for cmd in ("fit", "design", "simulate", "tune", "compare", "rig", "reproduce", "export", "paper-check",
                "tradeoff", "batch", "verify"):
        assert cmd in out


def test_compare_robust_columns(tmp_path, capsys):
    a = tmp_path / "a.json"
    main(["design", "--out", str(a)])
    capsys.readouterr()
    assert main(["compare", str(a), "--scenario", "step-0.8mm", "--robust", "4", "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "over 4 perturbed plants" in out
    md = (tmp_path / "c" / "compare.md").read_text()
    assert "Over 4 perturbed plants (min / median / max)" in md
    assert main(["compare", str(a), "--robust", "1"]) == 2


def test_compare_takes_its_plant_and_scenarios_from_the_caller_or_a_problem():
    import math

    import eapopt as ea
    from eapopt.errors import DesignError
    from eapopt.loop.stability_margins import margins

    prob = ea.load_problem(ea.default_problem_path("paper"))
    pid = ea.PID(Kp=0.65, Ki=11.7, Kd=3e-5, Ka=50, Ts=prob.model.Ts, u_min=-7, u_max=7, name="hand")
    with pytest.raises(DesignError, match="needs the plant"):
        ea.compare([pid])
    by_problem = ea.compare([pid], problem=prob)
    assert [r["scenario"] for r in by_problem.rows] == list(prob.scenario_names)
    by_caller = ea.compare([pid], model=prob.model, scenarios=prob.scenarios)
    assert by_caller.rows == by_problem.rows
    # no scenario at all: one row of margins per design, no step metrics (nothing is assumed)
    bare = ea.compare([pid, pid.replace(name="again")], model=prob.model)
    assert [r["design"] for r in bare.rows] == ["hand", "again"]
    row = bare.rows[0]
    assert math.isnan(row["settling_time_s"]) and row["scenario"] == ""
    assert row["phase_margin_deg"] == margins(prob.model, pid).phase_margin_deg


def test_scenarios_without_limits_run_at_the_designs():
    """A Scenario that names no drive limits is simulated at the design's (evaluate); one
    that names them overrides the design's."""
    import eapopt as ea

    m = ea.paper_model()
    pid = ea.PID(Kp=0.65, Ki=11.7, Kd=3e-5, Ka=50, Ts=m.Ts, u_min=-2.0, u_max=2.0)
    ref = ea.step(0.8, duration=5.0, name="s")
    free, named = ea.Scenario("s", ref), ea.Scenario("s", ref, -1.5, 1.5)
    ev = ea.evaluate(m, pid, [free, named])
    assert ev.scenarios[0].sim.design.u_max == 2.0 and ev.scenarios[0].first.peak_u == 2.0
    assert ev.scenarios[1].sim.design.u_max == 1.5 and ev.scenarios[1].first.peak_u == 1.5
    unsat = ea.evaluate(m, pid.unsaturated(), [free]).scenarios[0]
    assert unsat.first.peak_u > 2.0 and unsat.first.time_saturated_s == 0.0
