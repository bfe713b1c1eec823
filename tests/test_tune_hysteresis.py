"""Tuning over the nonlinear loop: a Hammerstein model, a set of models fitted at different times,
with and without the compensator, and the tracking-rms objective (eapopt.tuning.model_set)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_status import exit_code
from hysteresis_strip import U_MAX, strip

import eapopt as ea
from eapopt.cli import main
from eapopt.loop.compensation import HysteresisCompensator
from eapopt.tuning.model_set import compensated_ratio

FAST = dict(n_sobol=8, n_random=2, n_starts=1, max_solves=3)

PROBLEM = '''
name = "strip"
[plant]
path = "lin.json"
[controller]
Ts = 0.004
u_min = -7.0
u_max = 7.0
[constraints]
pm_deg = 50.0
[bounds]
Kp = [0.0, 100.0]
Ki = [0.0, 2000.0]
Kd = [0.0, 0.5]
Ka = [0.0, 1000.0]
[tuning]
objective = "settling"
scenarios = ["step"]
[[scenarios]]
name = "step"
kind = "step"
size = 0.3
duration_s = 2.0
[[scenarios]]
name = "sine"
kind = "sine"
amplitude = 0.2
frequency_hz = 1.0
duration_s = 2.0
'''


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hyst_tune")
    a, b = strip(7).model, strip(7, drifted=True).model
    ea.save_model(a, d / "a.json")
    ea.save_model(b, d / "b.json")
    ea.save_model(a.linear, d / "lin.json")
    (d / "p.toml").write_text(PROBLEM)
    return d, a, b


@pytest.fixture(scope="module")
def one(files):
    d, a, _ = files
    return ea.tune(ea.load_problem(d / "p.toml"), model=a, **FAST)


@pytest.fixture(scope="module")
def pair(files):
    d, a, b = files
    return ea.tune(ea.load_problem(d / "p.toml"), model=[a, b], plant_names=["wet", "dry"], polish_iter=1, **FAST)


def _settling(model, design, size=0.3, duration=2.0):
    sim = ea.simulate(model, design, ea.step(size, duration=duration))
    return max(m.settling_time_s for m in ea.loop.metrics.multi_step_metrics(sim.t, sim.r, sim.y, band=0.02))


@pytest.mark.parametrize("seed", [0, 5])
def test_the_compensated_loop_is_the_linear_part_with_fixed_limits(seed):
    s = strip(seed)
    comp = HysteresisCompensator(s.model.operator)
    lo, hi, exact = comp.fixed_limits(-U_MAX, U_MAX)
    w, r = np.array(s.model.operator.weights), np.array(s.model.operator.thresholds)
    assert exact and math.isclose(hi, float(np.sum(w * (U_MAX - r))), rel_tol=1e-12) and math.isclose(lo, -hi)
    pid = ea.PID(Kp=3.0, Ki=60.0, Kd=0.0, Ka=20.0, Ts=0.004, u_min=-U_MAX, u_max=U_MAX)
    ref = ea.step(1.4 * s.model.dc_gain() * U_MAX, duration=2.0)  # beyond reach: the loop saturates
    nl = ea.simulate(s.model, pid, ref, compensator=s.model.operator)
    lin = ea.simulate(s.model.linear, pid.replace(u_min=lo, u_max=hi), ref)
    assert np.max(nl.usat) == pytest.approx(U_MAX) and np.max(np.abs(nl.y - lin.y)) < 1e-9
    # a play wider than the drive limit: no fixed clip, the bounds are the worst case
    wide = HysteresisCompensator(ea.PIOperator((0.0, 1.0, 9.0), (0.5, 0.3, 0.2)))
    lo2, hi2, exact2 = wide.fixed_limits(-U_MAX, U_MAX)
    assert not exact2 and hi2 == pytest.approx(0.5 * 7 + 0.3 * 6 + 0.2 * (7 - 9))


def test_compensated_ratio_is_zero_for_the_own_inverse_and_the_ratio_without():
    op = strip(2).model.operator
    assert compensated_ratio(op, op, -5.0, 5.0) < 1e-9
    assert compensated_ratio(op, None, -7.0, 7.0) == pytest.approx(op.hysteresis_ratio(-7.0, 7.0), rel=1e-9)


@pytest.mark.slow
def test_a_hammerstein_model_is_tuned_with_and_without_the_compensator(files, one):
    _, a, _ = files
    rep = one.model_set
    assert [v.compensator for v in rep.variants] == [True, False]
    on = rep.variants[0]
    # its own inverse makes the loop exactly the NLP's: the same settling time, no polish needed
    assert on.success and not on.polished and on.value == pytest.approx(on.nlp_value, rel=1e-9)
    assert on.members[0].compensated_ratio < 1e-9 < on.members[0].hysteresis_ratio
    best = min((v for v in rep.variants if v.success), key=lambda v: v.value)
    assert rep.chosen_variant is best and one.objective_value == best.value
    # the reported value is the exact nonlinear loop's
    assert one.objective_value == pytest.approx(_settling(a, one.design), rel=1e-12)
    assert (one.design.compensator is not None) == rep.chosen_variant.compensator
    assert one.design.u_min == -U_MAX and one.design.u_max == U_MAX


@pytest.mark.slow
def test_one_design_for_two_models_reports_each_and_the_worst(files, pair):
    _, a, b = files
    rep = pair.model_set
    assert rep.members == ("wet", "dry")
    v = rep.chosen_variant
    per = {m.name: m.objective_value for m in v.members}
    assert pair.objective_value == max(per.values())
    for model, name in ((a, "wet"), (b, "dry")):
        assert per[name] == pytest.approx(_settling(model, pair.design), rel=1e-12)
        assert math.isfinite(v.members[[m.name for m in v.members].index(name)].margins["phase_margin_deg"])
    assert {c["plant"] for c in pair.checks} == {"wet", "dry"}
    if v.compensator:
        assert v.inverse_of in ("wet", "dry") and "worst-case" in v.inverse_reason
        other = b.operator if v.inverse_of == "wet" else a.operator
        worse = max(_settling(m, pair.design.replace(compensator=other)) for m in (a, b))
        assert v.value <= worse + 1e-12
    text = pair.summary()
    assert "wet (hammerstein" in text and "dry (hammerstein" in text and "exact nonlinear loop" in text
    d = pair.to_dict()["model_set"]
    assert [m["name"] for m in d["variants"][rep.chosen]["members"]] == ["wet", "dry"]
    assert "dry" in pair._repr_html_()


@pytest.mark.slow
def test_tracking_rms_objective_is_the_metric_of_the_exact_loop(files):
    d, a, _ = files
    res = ea.tune(ea.load_problem(d / "p.toml"), "tracking-rms", model=a.linear, scenarios=["sine"],
                  polish_iter=2, **FAST)
    assert res.objective == "tracking-rms" and res.model_set.variants[0].compensator is False
    sim = ea.simulate(a.linear, res.design, ea.sine(0.2, 1.0, 2.0))
    assert res.objective_value == pytest.approx(ea.tracking_rms(sim.t, sim.r, sim.y, 1.0), rel=1e-12)
    v = res.model_set.chosen_variant
    assert v.members[0].metrics["sine"]["tracking_rms"] == res.objective_value


def test_tracking_rms_needs_a_periodic_scenario_and_a_periodic_one_needs_it(files):
    d, a, _ = files
    prob = ea.load_problem(d / "p.toml")
    with pytest.raises(ea.TuningError, match="sine or triangle"):
        ea.tune(prob, "tracking-rms", model=a, scenarios=["step"])
    with pytest.raises(ea.TuningError, match="tracking-rms"):
        ea.tune(prob, "settling", model=a, scenarios=["sine"])
    with pytest.raises(ea.TuningError, match="own plant set"):
        ea.tune(prob, model=[a, a], robust=3)


@pytest.mark.slow
def test_cli_two_models_write_a_design_that_exports(files, tmp_path, capsys):
    d, a, b = files
    out = tmp_path / "d.json"
    rc = main(["tune", "--problem", str(d / "p.toml"), "--model", str(d / "a.json"), "--model", str(d / "b.json"),
               "--sobol", "8", "--random", "2", "--starts", "1", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc in (0, 1) and "b (hammerstein" in text and "a (hammerstein" in text and "[CHOSEN]" in text
    doc = json.loads(out.read_text())
    assert doc["kind"] == "eapopt.design"
    design = ea.load_design(out)
    assert main(["export", str(out), "--c", "--out", str(tmp_path / "c")]) == 0
    assert (design.compensator is not None) == ("compensator" in doc)


@pytest.mark.parametrize("extra, what", [
    (["--robust", "3"], "--robust does not apply"),
    (["--objective", "tracking-rms", "--scenario", "step"], "sine or triangle"),
    (["--scenario", "sine"], "tracking-rms"),
])
def test_cli_bad_model_set_runs_exit_2_in_one_line(files, capsys, extra, what, tmp_path):
    d, _, _ = files
    out = tmp_path / "d.json"
    rc = exit_code(["tune", "--problem", str(d / "p.toml"), "--model", str(d / "a.json"), "--model",
                    str(d / "b.json"), "--out", str(out), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err[-1].startswith("eapopt: error:") and what in err[-1] and not out.exists()


def test_a_model_set_needs_models_at_one_sampling_period(files):
    from eapopt.tuning.robust import measured_family

    _, a, b = files
    members, linear, names = measured_family([a, b.linear])
    assert linear == (a.linear, b.linear) and names == (a.name, b.linear.name or "model 2")
    assert measured_family([a, a])[2] == (f"{a.name} (1)", f"{a.name} (2)")
    with pytest.raises(ea.TuningError, match="one sampling period"):
        measured_family([a, b.linear.replace(Ts=0.01)])
    with pytest.raises(ea.TuningError, match="not a model"):
        measured_family([a, "b.json"])
