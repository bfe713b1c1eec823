"""Periodic tracking scenarios (``kind = "sine"`` / ``"triangle"``): read from problem files,
evaluated by the tracking rms after the first period, reported by evaluate, compare and simulate."""

from __future__ import annotations

import math

import numpy as np
import pytest

import eapopt as ea
from eapopt.cli import main
from eapopt.errors import DesignError, ProblemError
from eapopt.loop.scenarios import Scenario
from eapopt.models.polynomial import PolynomialModel

HEAD = """name = "scan"
[plant]
model = "paper-eq3"
[controller]
Ts = 0.004
u_min = -7.0
u_max = 7.0
[constraints]
pm_deg = 45.0
[[scenarios]]
name = "step"
kind = "step"
size = 0.5
duration_s = 10.0
"""
SCAN = """[[scenarios]]
name = "scan"
kind = "{kind}"
{keys}
"""


def _problem(tmp_path, kind="sine", keys="amplitude = 0.4\nfrequency_hz = 0.2\nduration_s = 15.0\noffset = 0.1"):
    p = tmp_path / "scan.toml"
    p.write_text(HEAD + SCAN.format(kind=kind, keys=keys))
    return p


def _static(g=0.5, Ts=0.01):
    """y = g u: under a P controller Kp the error is r / (1 + g Kp) exactly (the algebraic loop)."""
    return PolynomialModel("oe", Ts, B=[g], F=[1.0], units=("V", "mm"))


@pytest.mark.parametrize("kind", ["sine", "triangle"])
def test_problem_file_reads_periodic_scenarios(tmp_path, kind):
    prob = ea.load_problem(_problem(tmp_path, kind))
    sc = {s.name: s for s in prob.scenarios}["scan"]
    assert sc.kind == kind and sc.periodic and math.isclose(sc.period_s, 5.0)
    assert dict(sc.spec) == {"amplitude": 0.4, "frequency_hz": 0.2, "duration_s": 15.0, "offset": 0.1}
    r = sc.sample(0.004).r
    assert abs(float(np.max(r)) - 0.5) < 1e-3 and abs(float(np.min(r)) + 0.3) < 1e-3  # offset +- amplitude
    assert sc.sample(0.004).steps == ()


@pytest.mark.parametrize("kind, rms", [("sine", lambda a, off: math.sqrt(a * a / 2 + off * off)),
                                       ("triangle", lambda a, off: math.sqrt(a * a / 3 + off * off))])
@pytest.mark.parametrize("g, kp, a, off", [(0.5, 2.0, 0.3, 0.1), (2.0, 0.7, 1.5, -0.4)])
def test_tracking_rms_of_a_static_plant_is_analytic(kind, rms, g, kp, a, off):
    ref = (ea.sine if kind == "sine" else ea.triangle)(a, 0.5, 6.0, offset=off)
    ev = ea.evaluate(_static(g), ea.PID(kp, 0.0, 0.0, Ts=0.01), [Scenario("scan", ref, kind=kind)])
    res = ev.scenarios[0]
    expected = rms(a, off) / (1.0 + g * kp)
    assert math.isclose(res.tracking_rms, expected, rel_tol=2e-4 if kind == "triangle" else 1e-9)
    assert math.isclose(res.tracking_rms, ea.tracking_rms(res.sim.t, res.sim.r, res.sim.y, 2.0), rel_tol=1e-12)
    s = res.summary()
    assert s["peak_u"] == pytest.approx(float(np.max(np.abs(res.sim.usat))))
    assert s["effort"] == pytest.approx(0.01 * float(np.sum(np.abs(res.sim.usat))))
    assert ev.to_dict()["metrics"]["scan"]["tracking_rms"] == res.tracking_rms
    with pytest.raises(DesignError, match="no step metrics"):
        _ = res.first


def test_a_reference_given_alone_is_a_periodic_scenario():
    ev = ea.evaluate(_static(), ea.PID(2.0, 0.0, 0.0, Ts=0.01), [ea.sine(0.3, 0.5, 6.0)])
    assert math.isclose(ev.scenarios[0].tracking_rms, 0.3 / math.sqrt(2) / 2.0, rel_tol=1e-9)
    step = ea.evaluate(_static(), ea.PID(2.0, 1.0, 0.0, Ts=0.01), [ea.step(0.3, duration=3.0)]).scenarios[0]
    with pytest.raises(DesignError, match="step scenario"):
        _ = step.tracking_rms


def test_a_faster_loop_tracks_better_and_compare_shows_the_column(tmp_path):
    prob = ea.load_problem(_problem(tmp_path))
    slow = ea.design_paper(ea.paper_model(), crossover_hz=0.1)
    fast = ea.design_paper(ea.paper_model(), crossover_hz=0.5)
    cmp = ea.compare([slow, fast], model=ea.paper_model(), scenarios=prob.scenarios)
    rms = [r["tracking_rms"] for r in cmp.rows if r["scenario"] == "scan"]
    assert rms[1] < rms[0] < 0.4
    assert all(math.isnan(r["tracking_rms"]) for r in cmp.rows if r["scenario"] == "step")
    assert "tracking rms (mm)" in cmp.to_text()
    only_steps = ea.compare([slow], model=ea.paper_model(), scenarios=prob.scenarios[:1])
    assert "tracking rms" not in only_steps.to_text()


def test_cli_simulate_and_tune(tmp_path, capsys):
    p = _problem(tmp_path, "triangle")
    d = tmp_path / "d.json"
    ea.save_design(ea.design_paper(ea.paper_model(), pm_deg=60).design, d)
    assert main(["simulate", str(d), "--problem", str(p), "--scenario", "scan"]) == 0
    out = capsys.readouterr().out
    assert "tracking rms after the first period (mm)" in out
    ev = ea.evaluate(ea.paper_model(), ea.load_design(d), [s for s in ea.load_problem(p).scenarios if s.name == "scan"])
    assert f"{ev.scenarios[0].tracking_rms:.4g}" in out
    assert main(["tune", "--problem", str(p), "--scenario", "scan"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("eapopt: error:") and "periodic tracking test" in err and "\n" not in err


@pytest.mark.parametrize("keys, what", [
    ("amplitude = 0.4\nfrequency_hz = 0.2", "missing required key 'duration_s'"),
    ("amplitude = -0.4\nfrequency_hz = 0.2\nduration_s = 15.0", "amplitude must be positive"),
    ("amplitude = 0.4\nfrequency_hz = 0.0\nduration_s = 15.0", "frequency_hz must be positive"),
    ("amplitude = 0.4\nfrequency_hz = 200.0\nduration_s = 15.0", "Nyquist"),
    ("amplitude = 0.4\nfrequency_hz = 0.2\nduration_s = 5.0", "longer than one period"),
    ("amplitude = 0.4\nfrequency_hz = 0.2\nduration_s = 15.0\nsize = 1.0", "unknown key 'size'"),
    ("amplitude = 0.4\nfrequency_hz = 0.2\nduration_s = 15.0\noffset = 'x'", "offset must be a number"),
])
def test_bad_periodic_scenarios_are_one_line(tmp_path, keys, what):
    with pytest.raises(ProblemError, match=what) as exc:
        ea.load_problem(_problem(tmp_path, "sine", keys))
    assert "\n" not in str(exc.value)


def test_a_periodic_scenario_needs_its_reference():
    with pytest.raises(DesignError, match="needs a sine reference"):
        Scenario("s", ea.step(0.3, duration=3.0), kind="sine")
