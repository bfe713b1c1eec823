"""One implementation of each scenario kind: a load test is the loop at rest on its set-point
with the load added at the plant input, wherever it is simulated (``evaluate``, ``compare``,
``simulate``, the tuning's verification), on plants unlike the paper's."""

from __future__ import annotations

import numpy as np
import pytest
from plants import problem_for, thermal, voice_coil

import eapopt as ea
from eapopt.cli import main
from eapopt.tuning.constraints import verify_design
from eapopt.tuning.tuning_problem import make_tuning_problem

SETPOINT, LOAD = 20.0, -10.0  # degC above ambient, % of heater drive


@pytest.fixture(scope="module")
def heater(tmp_path_factory):
    """(folder, problem, design): the thermal plant, 0-100 % drive, a step and a load test,
    and a PI by the SIMC rule (a design of the plant's own scale)."""
    d = tmp_path_factory.mktemp("heater")
    model = thermal()
    load = {"name": "load", "kind": "load", "load": LOAD, "setpoint": SETPOINT, "t_load_s": 50.0,
            "duration_s": 400.0}
    prob, raw = problem_for(model, d, (0.0, 100.0), 20.0)
    raw["scenarios"].append(load)
    prob, _ = problem_for(model, d, (0.0, 100.0), 20.0, scenarios=raw["scenarios"])
    pid = ea.PID(Kp=2.5, Ki=0.08, Kd=0.0, Ka=0.5, Ts=model.Ts, u_min=0.0, u_max=100.0, name="hand PI")
    ea.save_design(pid, d / "pi.json", units=model.units)
    toml = d / "heater.toml"
    from eapopt.problem.template import problem_toml

    toml.write_text(problem_toml(raw, model))  # the step scenario only: the load is appended below
    text = toml.read_text() + (
        '\n[[scenarios]]\nname = "load"\nkind = "load"\nload = -10.0\nsetpoint = 20.0\n'
        't_load_s = 50.0\nduration_s = 400.0\n')
    toml.write_text(text)
    return d, prob, pid


def test_a_load_test_starts_at_rest_on_its_set_point(heater):
    _, prob, pid = heater
    ev = ea.evaluate(prob.model, pid, prob.scenarios)
    s = ev.scenario("load")
    u_ss = SETPOINT / prob.model.dc_gain()
    k_load = int(round(50.0 / prob.model.Ts))
    assert s.at_setpoint and s.kind == "load"
    np.testing.assert_allclose(s.sim.y[:k_load], SETPOINT, rtol=1e-9)  # at rest before the load
    np.testing.assert_allclose(s.sim.usat[:k_load], u_ss, rtol=1e-9)
    # after the load the integrator restores the set-point and the drive makes up the load
    assert s.sim.y[-1] == pytest.approx(SETPOINT, abs=0.02 * abs(prob.model.dc_gain() * LOAD))
    assert s.sim.usat[-1] == pytest.approx(u_ss - LOAD, rel=1e-3)
    m = s.steps[0]
    assert isinstance(m, ea.loop.metrics.LoadMetrics) and m.size == LOAD
    assert m.scale == pytest.approx(abs(prob.model.dc_gain() * LOAD))
    # the dead time: nothing moves for nk samples after the load steps in
    assert np.all(s.sim.y[k_load:k_load + prob.model.nk] == pytest.approx(SETPOINT, rel=1e-12))
    assert m.peak_deviation > 0.1 * m.scale and np.isfinite(m.settling_time_s)
    hw = s.halfwidth()  # the band the figures shade: band |G(1) load| from the load on
    assert np.all(hw[:k_load] == 0.0) and np.allclose(hw[k_load:], 0.02 * abs(prob.model.dc_gain() * LOAD))


def test_evaluate_compare_and_the_tunings_verification_agree(heater):
    _, prob, pid = heater
    ev = ea.evaluate(prob.model, pid, prob.scenarios).scenario("load")
    tp = make_tuning_problem(prob, objective="iae-load", scenarios=["load"])
    (pv,), _ = verify_design(tp, pid)
    np.testing.assert_allclose(pv.sims[0].y, ev.sim.y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pv.sims[0].usat, ev.sim.usat, rtol=1e-12, atol=1e-12)
    assert pv.metrics[0][0].settling_time_s == ev.steps[0].settling_time_s
    assert pv.metrics[0][0].iae == pytest.approx(ev.steps[0].iae, rel=1e-12)
    cmp = ea.compare([pid], problem=prob)
    row = [r for r in cmp.rows if r["scenario"] == "load"][0]
    assert row["settling_time_s"] == ev.steps[0].settling_time_s
    assert row["peak_u"] == pytest.approx(float(np.max(np.abs(ev.sim.usat))))
    assert cmp.evaluations[0].scenario("load").sim.y[0] == pytest.approx(SETPOINT)


@pytest.mark.slow  # 2 s of CPU: CI runs it with -m slow
def test_the_cli_simulates_the_load_test_from_the_set_point(heater, capsys):
    d, prob, pid = heater
    ev = ea.evaluate(prob.model, pid, prob.scenarios).scenario("load")
    assert main(["simulate", str(d / "pi.json"), "--problem", str(d / "heater.toml"), "--scenario", "load"]) == 0
    out = capsys.readouterr().out
    assert "load steps (the loop at rest on its set-point" in out
    row = [ln for ln in out.splitlines() if ln.startswith("load ") and "steps" not in ln][0].split()
    assert float(row[2]) == LOAD and float(row[3]) == pytest.approx(ev.steps[0].peak_deviation, rel=1e-3)
    assert float(row[4]) == pytest.approx(ev.steps[0].settling_time_s, rel=1e-3)
    assert main(["compare", str(d / "pi.json"), "--problem", str(d / "heater.toml"), "--out", str(d / "cmp")]) == 0
    capsys.readouterr()
    rows = (d / "cmp" / "compare.csv").read_text().splitlines()
    head = rows[0].split(",")
    load_row = dict(zip(head, [r for r in rows if ",load," in r][0].split(",")))
    assert float(load_row["settling_time_s"]) == pytest.approx(ev.steps[0].settling_time_s, rel=1e-12)


def test_the_tuned_load_response_is_the_one_evaluate_gives(heater):
    """``tune`` on the load test of the heater: the metrics it reports are the ones ``evaluate``
    measures of its design (the tuning's own simulation is the same function)."""
    _, prob, _ = heater
    res = ea.tune(prob, objective="iae-load", scenarios=["load"], n_random=0, n_sobol=32, n_starts=1,
                  max_solves=2)
    ev = ea.evaluate(prob.model, res.design, prob.scenarios).scenario("load")
    reported = res.design_json()["metrics"]["load"]
    assert reported["iae"] == pytest.approx(ev.summary()["iae"], rel=1e-9)
    assert reported["settling_time_s"] == pytest.approx(ev.summary()["settling_time_s"], rel=1e-9)
    assert ev.sim.y[0] == pytest.approx(SETPOINT) and ev.sim.usat[0] == pytest.approx(SETPOINT / prob.model.dc_gain())


def test_a_fast_resonant_stage_is_load_tested_the_same_way_everywhere(tmp_path):
    model = voice_coil()
    load = {"name": "load", "kind": "load", "load": 0.2, "setpoint": 10.0, "t_load_s": 0.01,
            "duration_s": 0.1}
    prob, raw = problem_for(model, tmp_path, (-2.0, 2.0), 20.0)
    prob, _ = problem_for(model, tmp_path, (-2.0, 2.0), 20.0, scenarios=raw["scenarios"] + [load])
    pid = ea.PID(Kp=0.03, Ki=10.0, Kd=1e-4, Ka=100.0, Tf=1e-4, Ts=model.Ts, u_min=-2.0, u_max=2.0)
    assert ea.margins(model, pid).closed_loop_stable
    ev = ea.evaluate(model, pid, prob.scenarios).scenario("load")
    tp = make_tuning_problem(prob, objective="iae-load", scenarios=["load"])
    (pv,), _ = verify_design(tp, pid)
    np.testing.assert_allclose(pv.sims[0].y, ev.sim.y, rtol=1e-12, atol=1e-12)
    assert ev.sim.y[0] == pytest.approx(10.0) and ev.sim.usat[0] == pytest.approx(10.0 / model.dc_gain())
    k = int(round(0.01 / model.Ts))
    assert np.ptp(ev.sim.y[:k]) < 1e-9 and np.max(np.abs(ev.sim.y[k:] - 10.0)) > 1e-3


@pytest.mark.parametrize("make, drive, size", [(thermal, (0.0, 100.0), 20.0), (voice_coil, (-2.0, 2.0), 20.0)])
def test_problem_new_writes_numbers_to_the_digits_they_need(make, drive, size):
    import re

    import tomllib

    from eapopt.problem.template import problem_dict, problem_toml

    model = make()
    raw = problem_dict(model, {"path": "m.json"}, drive, size)
    text = problem_toml(raw, model)
    body = "\n".join(ln.split("#")[0] for ln in text.splitlines())
    for lit in re.findall(r"(?<![\w.])-?\d+\.\d+(?:e[-+]?\d+)?|(?<![\w.])-?\d+e[-+]?\d+", body):
        mantissa = lit.lstrip("-").split("e")[0].replace(".", "").strip("0")
        assert len(mantissa) <= 12, lit
    back = tomllib.loads(text)
    for key, (lo, hi) in raw["bounds"].items():
        assert back["bounds"][key] == pytest.approx([lo, hi], rel=1e-12, abs=0.0)
    assert back["controller"]["Ts"] == pytest.approx(model.Ts, rel=1e-12)
    note = [ln for ln in text.splitlines() if ln.startswith("# drive_noise_rms applies by default")]
    assert note and f"{0.01 * (drive[1] - drive[0]):.4g} {model.units[0]} rms" in note[0]
    assert "drive_noise_rms" in [ln for ln in text.splitlines() if ln.startswith("# Optional constraints")][0]


def test_tradeoff_refuses_a_problem_its_objective_cannot_measure_before_any_point(heater, monkeypatch):
    """A load test under the settling objective is refused once, up front, not by every point."""
    import eapopt.sweeps.tradeoff_curve as tc
    from eapopt.errors import TuningError

    _, prob, _ = heater
    bad = prob.__class__(**{**prob.__dict__, "tuning": prob.tuning.__class__(
        **{**prob.tuning.__dict__, "scenarios": ("load",)})})

    def never(*_a, **_k):
        raise AssertionError("a point was tuned")

    monkeypatch.setattr(tc, "_tune_point", never)
    with pytest.raises(TuningError, match="not measured by the objective settling"):
        tc.tradeoff(bad, "ms=1.2:2.0:3")


def test_every_term_of_a_weighted_objective_must_measure_a_tuning_scenario(heater, capsys):
    """``settling=1,settling-load=1`` over the step alone would tune the step and drop the
    load term: refused in one line naming the load scenario to add, nothing written; with the
    load scenario named the tuning problem measures both kinds."""
    from eapopt.errors import TuningError

    d, prob, _ = heater
    out = d / "both.json"
    step = [s.name for s in prob.scenarios if s.kind == "step"][0]
    for objective in ("settling=1,settling-load=1", "iae-load=1,iae=1"):
        rc = main(["tune", "--problem", str(d / "heater.toml"), "--objective", objective, "--scenario", step,
                   "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and not out.exists()
        assert err.count("\n") == 0 and err.startswith("eapopt: error: the objective term ")
        assert "load scenarios" in err and ": load (add them" in err and "Traceback" not in err
    with pytest.raises(TuningError, match="measures tracking"):
        make_tuning_problem(prob, objective={"settling": 1.0, "settling-load": 1.0}, scenarios=["load"])
    tp = make_tuning_problem(prob, objective={"settling": 1.0, "settling-load": 1.0}, scenarios=[step, "load"])
    assert sorted(sc.at_setpoint for sc in tp.scenarios) == [False, True]


def test_compare_reports_the_peak_deviation_of_a_load_test(heater):
    """The load test's headline number is in the comparison table (text and CSV), equal to
    ``evaluate``'s; a comparison without a load scenario has no such column."""
    d, prob, pid = heater
    ev = ea.evaluate(prob.model, pid, prob.scenarios).scenario("load")
    cmp = ea.compare([pid], problem=prob)
    row = [r for r in cmp.rows if r["scenario"] == "load"][0]
    assert row["peak_deviation"] == pytest.approx(ev.steps[0].peak_deviation, rel=1e-12)
    assert 1.0 < row["peak_deviation"] < abs(LOAD) * prob.model.dc_gain()
    assert "load peak deviation" in cmp.to_text()
    cmp.write(d / "cmp-load")
    head, *rows = (d / "cmp-load" / "compare.csv").read_text().splitlines()
    csv_row = dict(zip(head.split(","), [r for r in rows if ",load," in r][0].split(",")))
    assert float(csv_row["peak_deviation"]) == pytest.approx(row["peak_deviation"], rel=1e-9)
    steps_only = ea.compare([pid], model=prob.model, scenarios=[s for s in prob.scenarios if s.kind == "step"])
    assert "peak_deviation" not in [k for k, _, _ in steps_only.columns()]


def test_design_and_its_json_report_the_load_tests_peak_deviation(heater, capsys):
    """``design`` prints the load test's peak deviation beside the step columns, and the design
    JSON's metrics carry it (output units), equal to ``evaluate``'s; a step scenario has none."""
    d, prob, pid = heater
    out = d / "paper-load.json"
    assert main(["design", "--method", "paper", "--problem", str(d / "heater.toml"), "--ka", "0.5",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    design = ea.load_design(out)
    ev = ea.evaluate(prob.model, design, prob.scenarios).scenario("load")
    head = [ln for ln in text.splitlines() if ln.startswith("scenario ")][0]
    assert "load peak deviation (degC)" in head
    row = [ln for ln in text.splitlines() if ln.startswith("load ")][0].split()
    assert float(row[4]) == pytest.approx(ev.steps[0].peak_deviation, rel=1e-3)
    import json

    metrics = json.loads(out.read_text())["metrics"]
    assert metrics["load"]["peak_deviation"] == pytest.approx(ev.steps[0].peak_deviation, rel=1e-12)
    assert "peak_deviation" not in [k for k in metrics if k != "load"] and all(
        "peak_deviation" not in v for k, v in metrics.items() if k != "load")
    assert json.loads(out.read_text())["units"]["metrics"]["peak_deviation"] == "degC"


@pytest.mark.parametrize("tau, Ts, expect", [
    (5.0, 4e-3, "10,000 samples, the most: 10 open-loop time constants would be 50 s"),
    (0.1, 0.01, "500 samples, the least: 10 open-loop time constants would be 1 s"),
    (0.1, 1e-3, "10 open-loop time constants of 0.1 s"),
])
def test_problem_new_says_how_the_horizon_was_chosen(tau, Ts, expect):
    """The comment beside ``duration_s`` is what happened: ten open-loop time constants, or the
    sample cap that overrode them (a 5 s creep pole at 4 ms: 40 s written, not 50 s), or the
    value given."""
    import control as ct

    from eapopt.problem.template import duration_note, problem_dict, problem_toml, step_duration

    m = ea.from_control(ct.tf([0.3], [tau, 1.0]), Ts=Ts)
    d = step_duration(m)
    assert duration_note(m, d) == f"s: horizon ({expect})"
    text = problem_toml(problem_dict(m, {"path": "m.json"}, (0.0, 5.0), 1.0), m)
    line = [ln for ln in text.splitlines() if ln.startswith("duration_s")][0]
    assert line.endswith(f"# s: horizon ({expect})") and float(line.split("=")[1].split("#")[0]) == d
    given = problem_toml(problem_dict(m, {"path": "m.json"}, (0.0, 5.0), 1.0, duration=3.0 * d), m)
    assert "# s: horizon (as given by --duration)" in given
