"""Integrating plants, exact and fitted: the settling band of a load step, the problem header,
the default step.

A fitted integrator has its pole a rounding away from z = 1, so its DC gain is finite but
huge; ``band |G(1) d|`` is then wider than anything the load can do within the scenario,
and every design (none at all included) would "settle" at once.  The band's reference is the
open loop's drift over the segment there, as for an exact integrator.
"""

import math

import control as ct
import numpy as np
import pytest

import eapopt as ea
from eapopt.loop.metrics import load_band_scale
from eapopt.loop.scenarios import Scenario

TS, K, TAU = 1e-3, 25.0, 0.015          # a position stage K / (s (tau s + 1)), mm/V, 1 kHz


def _stage(eps=0.0):
    """``K / ((s + eps)(tau s + 1))``: eps = 0 the exact integrator, eps > 0 a fitted one."""
    return ea.from_control(ct.tf([K], np.polymul([1.0, eps], [TAU, 1.0])), Ts=TS)


def _load(n, d=0.5, r0=2.0, k_load=50):
    load = np.zeros(n)
    load[k_load:] = d
    return Scenario("force", np.full(n, r0), -5.0, 5.0, kind="load", load=load)


@pytest.mark.parametrize("eps", [1e-4, 1e-2])
def test_fitted_integrator_band_is_the_open_loop_drift(eps):
    exact, near = _stage(), _stage(eps)
    assert exact.integrators() == 1 and near.integrators() == 0 and near.dc_gain() == pytest.approx(K / eps)
    n, d = 450, 0.5
    ramp = abs(d) * K * (n * TS - TAU)                 # the ramp k d (t - tau) of the open loop
    assert load_band_scale(exact, d, n) == pytest.approx(ramp, rel=0.01)
    assert load_band_scale(near, d, n, band=0.02) == pytest.approx(load_band_scale(exact, d, n), rel=5e-3)
    assert load_band_scale(near, d, n) == pytest.approx(abs(d) * K / eps)   # no band: |G(1) d| as before


def test_a_lag_keeps_its_steady_state_reference():
    lag = ea.from_control(ct.tf([3.0], [1.0, 1.0]), Ts=0.1)          # tau = 10 samples
    for n in (10, 200):
        assert load_band_scale(lag, 0.5, n, band=0.02) == pytest.approx(1.5, rel=1e-9)


def test_p_control_of_a_fitted_integrator_never_rejects_an_input_load():
    """P alone on an integrator leaves the error d / Kp: the load never settles, and the
    reported deviation is that error (analytic), not a band of 2e5 mm."""
    near = _stage(1e-4)
    Kp, d, n = 2.5, 0.5, 500
    pid = ea.PID(Kp=Kp, Ki=0.0, Kd=0.0, Ka=0.0, Ts=TS, u_min=-5.0, u_max=5.0)
    m = ea.evaluate(near, pid, [_load(n, d)]).scenarios[0].steps[0]
    assert m.steady_state_error == pytest.approx(-d / Kp, rel=0.02)
    assert m.peak_deviation >= 0.99 * d / Kp
    assert m.halfwidth == pytest.approx(0.02 * d * K * ((n - 50) * TS - TAU), rel=0.01)   # 0.108 mm
    assert math.isinf(m.settling_time_s)


def test_evaluate_measures_a_load_on_an_exact_integrator():
    """The same scale the tuning uses: the PI rejects the load, its settling time is finite."""
    exact = _stage()
    pid = ea.PID(Kp=2.5, Ki=30.0, Kd=0.0, Ka=50.0, Ts=TS, u_min=-5.0, u_max=5.0)
    m = ea.evaluate(exact, pid, [_load(500)]).scenarios[0].steps[0]
    assert m.scale == pytest.approx(load_band_scale(exact, 0.5, 450), rel=1e-12)
    assert abs(m.steady_state_error) < m.halfwidth and 0 < m.settling_time_s < 0.45


@pytest.mark.parametrize("eps", [0.0, 1e-6, 1e-4])
def test_problem_new_states_the_rate_an_integrating_stage_integrates_at(eps):
    """The header of ``problem new`` for an exact or a fitted integrator gives the rate it
    integrates at (K mm/(V s)), not a DC gain of 2.5e5 mm/V the loop never sees; a lag whose
    time constant the horizon covers keeps its DC gain."""
    from eapopt.problem.template import plant_gain_text

    m = _stage(eps)
    text = plant_gain_text(m, 0.5)
    rate = float(text.split("integrates its input at ")[1].split()[0].rstrip(","))
    assert rate == pytest.approx(K, rel=1e-3)
    assert ("a fitted integrator" in text) == (eps > 0)
    lag = ea.from_control(ct.tf([0.3], [0.05, 1.0]), Ts=4e-3)
    assert plant_gain_text(lag, 0.5) == f"DC gain {lag.dc_gain():.4g}"


def test_the_default_step_of_a_fitted_integrator_is_not_sized_by_its_dc_gain(capsys, tmp_path):
    """``simulate`` without a step on a fitted integrator: a unit step (as on an exact one),
    not half of G(1) u_max = 6e7 mm; a lag keeps the step its drive holds."""
    from eapopt.cli import main
    from eapopt.problem.template import default_step

    near, exact = _stage(1e-6), _stage()
    assert near.dc_gain() > 1e7 and default_step(near, -5.0, 5.0)[0] == 1.0 == default_step(exact, -5.0, 5.0)[0]
    assert "integrates over any horizon" in default_step(near, -5.0, 5.0)[1]
    lag = ea.from_control(ct.tf([0.3], [0.05, 1.0]), Ts=4e-3)
    assert default_step(lag, 0.0, 5.0)[0] == pytest.approx(0.75)
    ea.save_model(near, tmp_path / "near.json")
    ea.save_design(ea.PID(Kp=2.0, Ki=10.0, Kd=0.0, Ka=10.0, Ts=TS, u_min=-5.0, u_max=5.0), tmp_path / "d.json")
    assert main(["simulate", str(tmp_path / "d.json"), "--model", str(tmp_path / "near.json")]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.startswith("step-")]
    assert rows and rows[0][0] == "step-1"


def test_simulate_and_compare_run_a_load_test_on_an_exact_integrator(tmp_path, capsys):
    """The CLI path of the same: ``simulate`` and ``compare`` with a load scenario on an exact
    integrator (they ended 'the load band of an integrating plant needs the plant ...')."""
    from eapopt.cli import main
    from eapopt.problem.template import problem_dict, problem_toml

    m = _stage()
    ea.save_model(m, tmp_path / "stage.json")
    raw = problem_dict(m, {"path": "stage.json"}, (-5.0, 5.0), 2.0)
    toml = tmp_path / "stage.toml"
    toml.write_text(problem_toml(raw, m) + '\n[[scenarios]]\nname = "force"\nkind = "load"\nsetpoint = 2.0\n'
                    'load = 0.5\nt_load_s = 0.05\nduration_s = 0.5\n')
    pid = ea.PID(Kp=2.5, Ki=30.0, Kd=0.0, Ka=50.0, Ts=TS, u_min=-5.0, u_max=5.0)
    ea.save_design(pid, tmp_path / "pi.json")
    assert main(["simulate", str(tmp_path / "pi.json"), "--problem", str(toml), "--scenario", "force"]) == 0
    row = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.startswith("force ")][0]
    ev = ea.evaluate(m, pid, ea.load_problem(toml).scenarios).scenario("force")
    assert float(row[3]) == pytest.approx(ev.steps[0].peak_deviation, rel=1e-3)
    assert float(row[4]) == pytest.approx(ev.steps[0].settling_time_s, rel=1e-3) and ev.steps[0].settling_time_s > 0
    assert main(["compare", str(tmp_path / "pi.json"), "--problem", str(toml)]) == 0
    assert "load peak deviation" in capsys.readouterr().out


def test_robust_takes_the_fit_a_problem_names_as_its_plant(tmp_path, capsys):
    """``compare``/``tune --robust N --problem P.toml`` whose ``[plant] path`` is a fit written by
    ``eapopt fit``: the draws come from that fit's covariance, as with ``--model`` (they came
    from the EAP hydration family, which refuses an OE or BJ plant)."""
    from scipy.signal import lfilter

    from eapopt.cli import main
    from eapopt.problem.template import problem_dict, problem_toml

    rng = np.random.default_rng(5)
    n = 1000
    u = np.repeat(np.sign(rng.standard_normal(n // 4 + 1)), 4)[:n]
    y = lfilter([0, 0.3, 0.1], np.poly([0.9, 0.7]), u) + 0.02 * rng.standard_normal(n)
    res = ea.fit(ea.IOData(t=np.arange(n) * 0.01, u=u, y=y, name="lab"), "oe", (2, 2, 1), n_random=0)
    path = tmp_path / "fit.json"
    ea.save_model(res.model, path, extra=res.model_json_extra())
    toml = tmp_path / "p.toml"
    toml.write_text(problem_toml(problem_dict(res.model, {"path": "fit.json"}, (-3.0, 3.0), 1.0), res.model))
    ea.save_design(ea.PID(Kp=0.5, Ki=2.0, Kd=0.0, Ka=5.0, Ts=0.01, u_min=-3.0, u_max=3.0), tmp_path / "d.json")
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "d.json"), "--problem", str(toml), "--robust", "4"]) == 0
    assert f"robust columns over 4 plants from the fit in {path}: the nominal model" in capsys.readouterr().err
