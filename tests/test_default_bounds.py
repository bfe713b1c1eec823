"""Default bounds follow what the loop can do (the crossover reach), and a bound the optimum
sits on is widened and re-tuned, or reported as the reason the result may not be the best."""

from __future__ import annotations

import dataclasses
import json
import math

import control as ct
import numpy as np
import pytest

import eapopt as ea
from eapopt.cli import main
from eapopt.errors import ProblemError
from eapopt.problem.bounds import (
    BOUND_LOOP_GAIN,
    BOUND_LOOP_GAIN_BARRIER,
    CROSSOVER_LAG_DEG,
    crossover_reach,
    default_bounds,
    plant_peak_gain,
)
from eapopt.problem.problem_file import default_problem_path, load_problem, problem_from_dict, tomllib
from eapopt.problem.template import problem_dict, problem_toml
from eapopt.tuning.widening import MAX_WIDENINGS, WIDEN_FACTOR


def resonant_stage(f_hz=80.0, zeta=0.03, gain=25.0, Ts=2e-4, delay=1):
    w = 2 * np.pi * f_hz
    m = ea.from_control(ct.tf([gain * w**2], [1, 2 * zeta * w, w**2]), Ts=Ts, units=("A", "um"))
    return dataclasses.replace(m, nk=m.nk + delay)


@pytest.mark.parametrize("Ts,d,sign", [(1e-3, 3, 1), (0.5, 0, 1), (2e-4, 6, -1)])
def test_reach_of_a_delayed_integrator_is_analytic(Ts, d, sign):
    """``G = sign Ts z^-d / (z - 1)``: lag ``90 + 360 f Ts (d + 1/2)`` deg, so the reach is
    ``(240 - 90) / (360 Ts (d + 1/2))`` and the gain there ``Ts / (2 sin(pi f Ts))``."""
    m = ea.PolynomialModel("oe", Ts, B=(sign * Ts,), F=(1.0, -1.0), nk=d + 1)
    f_x = (CROSSOVER_LAG_DEG - 90) / (360 * Ts * (d + 0.5))
    r = crossover_reach(m)
    assert r.f_hz == pytest.approx(min(f_x, 0.5 / Ts), rel=5e-3)
    assert r.gain == pytest.approx(Ts / (2 * math.sin(math.pi * r.f_hz * Ts)), rel=1e-9)
    b = default_bounds(m)
    loop_gain = BOUND_LOOP_GAIN_BARRIER if f_x < 0.5 / Ts else BOUND_LOOP_GAIN
    assert loop_gain / r.gain <= b.Kp[1] <= loop_gain / r.gain * 1.1  # rounded up to two digits
    assert b.Ki[1] == pytest.approx(b.Kp[1] / (10 * Ts), rel=0.1)


def test_resonant_stage_bounds_reach_past_the_resonance():
    """The old peak-gain rule capped Kp at 10 / (peak at resonance): a crossover below the
    resonance.  The reach of a 5 kHz stage with one sample of computation delay lies where
    mass line and delay leave 60 deg of lag (analytically 555 Hz), and Kp reaches it."""
    m = resonant_stage()
    r = crossover_reach(m)
    assert r.f_hz == pytest.approx(60 / (360 * 1.5 * 2e-4), rel=0.02)  # 180 deg + 1.5 samples of lag
    b = default_bounds(m, -2, 2)
    old_kp = 10 / plant_peak_gain(m)
    assert b.Kp[1] > 100 * old_kp
    assert b.Kp[1] * abs(m.frequency_response(r.f_hz)) >= BOUND_LOOP_GAIN_BARRIER  # a crossover at the reach
    assert old_kp * abs(m.frequency_response(300.0)) < 0.1  # the old bound: a loop gain of 0.05 at 300 Hz


def test_paper_plant_bounds_unchanged_and_paper_problems_not_widened():
    """The paper plant's reach is Nyquist (its lag stays below 240 deg), so its defaults are
    those of problems/paper.toml; the shipped problems state their bounds, so nothing is widened."""
    b = default_bounds(ea.paper_model(), -7, 7)
    assert b.as_dict() == {"Kp": (0.0, 16.0), "Ki": (0.0, 390.0), "Kd": (0.0, 0.063), "Ka": (0.0, 1000.0)}
    for name in ("paper", "paper-robust"):
        assert load_problem(name).tuning.widen_bounds == ()


def test_sign_does_not_change_the_bounds():
    m = resonant_stage()
    neg = m.replace(B=tuple(-np.asarray(m.B)))
    assert default_bounds(neg) == default_bounds(m)


def test_band_the_data_support_caps_the_reach():
    m = resonant_stage(delay=0)
    assert crossover_reach(m).f_hz > 1000
    r = crossover_reach(m, band_hz=300.0)
    assert r.f_hz == pytest.approx(300.0, rel=1e-6) and r.f_top_hz == 300.0
    assert default_bounds(m, band_hz=300.0).Kp[1] < default_bounds(m).Kp[1]


def test_bounds_are_decimal_numbers():
    m = ea.PolynomialModel("oe", 0.01, B=(0.7142857,), F=(1.0, -0.3))
    text = problem_toml(problem_dict(m, {"path": "m.json"}, (-1.0, 1.0), 0.5), m)
    lines = [ln for ln in text.splitlines() if ln.startswith(("Kp", "Ki", "Kd", "Ka", "Tf"))]
    assert lines and all("0000000" not in ln and "9999999" not in ln for ln in lines)
    assert "drive_noise_rms" in text  # listed with the optional constraints


def paper_dict() -> dict:
    d = tomllib.loads(default_problem_path("paper").read_text())
    d["plant"] = {"model": "paper-eq3"}
    return d


def test_widen_bounds_defaults_to_the_defaulted_gains():
    d = paper_dict()
    d["bounds"] = {"Kp": [0.0, 2.0], "Ka": [0.0, 50.0]}
    p = problem_from_dict(d)
    assert p.tuning.widen_bounds == ("Ki", "Kd")
    d["tuning"]["widen_bounds"] = True
    assert problem_from_dict(d).tuning.widen_bounds == ("Kp", "Ki", "Kd")
    d["tuning"]["widen_bounds"] = ["Kd"]
    assert problem_from_dict(d).tuning.widen_bounds == ("Kd",)
    d["tuning"]["widen_bounds"] = ["Ka"]
    with pytest.raises(ProblemError, match="widen_bounds must be true, false or a list of Kp, Ki, Kd"):
        problem_from_dict(d)


def test_problem_new_allows_widening_and_reads_back(tmp_path):
    m = resonant_stage()
    ea.save_model(m, tmp_path / "vcm.json")
    out = tmp_path / "vcm.toml"
    assert main(["problem", "new", "--model", str(tmp_path / "vcm.json"), "--drive", "-2", "2", "--step", "20",
                 "--out", str(out)]) == 0
    p = load_problem(out)
    assert p.tuning.widen_bounds == ("Kp", "Ki", "Kd") and p.bounds.Kp == default_bounds(m, -2, 2).Kp


def test_problem_new_takes_the_band_the_fit_supports(tmp_path):
    m = resonant_stage(delay=0)
    ea.save_model(m, tmp_path / "m.json", extra={"excitation": {"f_lo_hz": 1.0, "f_hi_hz": 250.0,
                                                                "nyquist_hz": 2500.0}})
    assert main(["problem", "new", "--model", str(tmp_path / "m.json"), "--drive", "-2", "2", "--step", "20",
                 "--out", str(tmp_path / "m.toml")]) == 0
    assert load_problem(tmp_path / "m.toml").bounds.Kp == default_bounds(m, band_hz=250.0).Kp
    assert json.loads((tmp_path / "m.json").read_text())["excitation"]["f_hi_hz"] == 250.0


@pytest.fixture(scope="module")
def capped():
    """paper.toml with Ki capped at 3 V/(mm s) (a PI's optimum there is near 30)."""
    d = paper_dict()
    d["bounds"]["Ki"] = [0.0, 3.0]
    return d


FAST = dict(structure="pi", n_sobol=16, n_random=0, max_solves=2)


@pytest.fixture(scope="module")
def stated(capped):
    return ea.tune(problem_from_dict(capped), **FAST)


def test_a_stated_bound_is_reported_as_the_reason(stated):
    assert stated.success and stated.active_bounds.get("Ki") == "upper" and stated.widenings == ()
    assert stated.limiting_bounds == ("Ki (upper; a stated bound: widen it in [bounds] or set [tuning] widen_bounds)",)
    assert "NOT NECESSARILY THE BEST REACHABLE" in stated.summary()


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_a_widenable_bound_is_widened_and_the_design_improves(capped, stated):
    """Widened 10x, the PI reaches the physical limit (1.552 s, certified): the widening
    stops there and no bound is reported as limiting."""
    capped = dict(capped, tuning=dict(capped["tuning"], widen_bounds=["Ki"]))
    res = ea.tune(problem_from_dict(capped), **FAST)
    assert res.success and len(res.widenings) == 1 and res.widenings[0].kept
    assert res.widenings[0].after["Ki"] == (0.0, pytest.approx(3.0 * WIDEN_FACTOR))
    assert res.objective_value < 0.5 * stated.objective_value
    assert res.optimality and res.limiting_bounds == ()
    assert res.widenings[0].objective_before == stated.objective_value
    assert "bounds widened: Ki <= 3 -> 30" in res.summary()
    assert len(res.widenings) <= MAX_WIDENINGS


@pytest.mark.slow
def test_voice_coil_end_to_end_with_default_bounds_and_the_old_capped_ones(tmp_path, capsys):
    """problem new -> tune --limit on the voice coil: the default bounds let the design cross
    over far above the resonance, within 2x of the proven physical limit; the old peak-gain
    bounds (stated) are reported as limiting, and widened they are re-tuned to a better design."""
    m = resonant_stage()
    ea.save_model(m, tmp_path / "vcm.json")
    toml = tmp_path / "vcm.toml"
    assert main(["problem", "new", "--model", str(tmp_path / "vcm.json"), "--drive", "-2", "2", "--step", "20",
                 "--pm", "45", "--out", str(toml)]) == 0
    capsys.readouterr()
    assert main(["tune", "--problem", str(toml), "--limit"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "physical limit (step-20um)" in ln)
    assert "LP proven" in line
    limit = float(line.split(":")[1].split()[0])
    res_line = next(ln for ln in out.splitlines() if ln.startswith("tuned ") and "step-20um" in ln)
    settle = float(res_line.split()[3])
    assert limit <= settle <= 2.5 * limit and settle < 0.01
    d = tomllib.loads(toml.read_text())
    kp_old = 10 / plant_peak_gain(m)
    d["bounds"].update(Kp=[0.0, kp_old], Ki=[0.0, kp_old / (10 * m.Ts)], Kd=[0.0, kp_old * m.Ts])
    d["plant"]["path"] = str(tmp_path / "vcm.json")
    d["tuning"]["widen_bounds"] = False
    capped = ea.tune(problem_from_dict(d))
    assert capped.success and capped.limiting_bounds and capped.objective_value > 10 * settle
    d["tuning"]["widen_bounds"] = True
    widened = ea.tune(problem_from_dict(d))
    assert widened.widenings and widened.widenings[0].kept
    assert widened.objective_value < 0.5 * capped.objective_value


def _analytic_reach(n, a, Ts, integrators=0):
    """Where ``n atan(w / a)`` deg, ``90`` per integrator and the half sample of the ZOH reach
    :data:`CROSSOVER_LAG_DEG` (Hz); None when they never do below Nyquist."""
    from scipy.optimize import brentq

    def lag(w):
        return n * math.degrees(math.atan(w / a)) + 90.0 * integrators + math.degrees(w * Ts / 2)

    w_nyq = math.pi / Ts
    if lag(w_nyq * (1 - 1e-9)) < CROSSOVER_LAG_DEG:
        return None
    return brentq(lambda w: lag(w) - CROSSOVER_LAG_DEG, 1e-12, w_nyq) / (2 * math.pi)


@pytest.mark.parametrize("k,a,n,Ts,integrators", [
    (1.0, 1.0, 3, 1e-3, 0),     # slow lag sampled fast: 5.67 rad/s, not the 6.88 a 1e-5 f_N anchor gives
    (4.0, 2.0, 4, 2e-3, 0),
    (1.0, 0.02, 3, 1e-3, 0),    # 172 deg of lag at 1e-5 f_N already
    (-3.0, 1.0, 3, 1e-3, 0),    # reverse acting: the sign is no lag
    (-0.5, 5.0, 5, 1e-3, 0),
    (2.0, 1.0, 2, 1e-3, 1),     # an integrator is 90 deg of lag
    (-2.0, 0.5, 2, 5e-4, 1),
    (1.0, 2.0, 1, 1e-3, 2),     # a double integrator: its computed poles lie 5e-7 from z = 1
    (1.0, 1.0, 3, 1e-3, 1),     # an integrator beside a slow cluster (1e-3 from z = 1)
])
def test_reach_is_measured_from_the_phase_at_dc(k, a, n, Ts, integrators):
    """``k / (s^m (s + a)^n)`` (ZOH): the lag from DC is ``n atan(w / a) + 90 m`` deg plus half a
    sample, so the reach is where that is 240 deg, whatever the sign of ``k`` and however slow the
    plant is against the sample rate."""
    den = np.polymul([1.0] + [0.0] * integrators, np.poly([-a] * n))
    m = ea.from_control(ct.tf([k * a**n], den), Ts=Ts)
    f_x = _analytic_reach(n, a, Ts, integrators)
    r = crossover_reach(m)
    assert r.f_hz == pytest.approx(f_x, rel=5e-3)
    assert r.gain == pytest.approx(abs(m.frequency_response(r.f_hz)), rel=1e-9)
    lag_deg = -math.degrees(np.angle(m.frequency_response(r.f_hz) / np.sign(k) * (1j) ** integrators))
    assert (lag_deg + 90 * integrators) % 360 == pytest.approx(CROSSOVER_LAG_DEG, abs=1.5)
