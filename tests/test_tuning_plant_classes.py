"""Tuning on plant classes beyond the lags: exact integrators (either sign, one or two, with
and without lags), open-loop unstable plants, and refusals that claim only what is proven;
the grouped tuning options and the paper reference ``eapopt tune`` prints.

The plants are ZOH-discretised transfer functions of our own, at several gains, signs and
sampling periods; every verdict is cross-checked on the exact simulation, margins or roots."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_tuning_structures import _problem, _zoh

from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.metrics import load_band_scale
from eapopt.loop.scenarios import check_holdable, steady_drive
from eapopt.loop.simulation import simulate
from eapopt.loop.stability_margins import margins
from eapopt.tuning import NLPSolverOptions, SearchOptions, VerificationOptions, make_tuning_problem, tune
from eapopt.tuning.options import split_options
from eapopt.tuning.reference import paper_reference
from eapopt.tuning.result import StructureResult
from eapopt.tuning.tuning_problem import feedback_sign

FAST = dict(n_sobol=64, n_random=2)


def _integrator(k, lags, Ts, name="integrator"):
    """``k / (s prod(tau s + 1))``."""
    den = [1.0, 0.0]
    for tau in lags:
        den = np.polymul(den, [tau, 1.0])
    return _zoh([k], list(den), Ts, name=name)


INTEGRATORS = [  # (gain, lags, Ts): either sign, with and without lags, several rates
    (1.0, (), 0.05),
    (-1.0, (0.5,), 0.02),
    (40.0, (0.05, 0.01), 0.005),
    (-3.0, (0.2,), 0.01),
]


# ------------------------------------------------------------------ steady state
@pytest.mark.parametrize("k, lags, Ts", INTEGRATORS)
def test_an_integrator_holds_every_level_with_zero_drive(k, lags, Ts):
    m = _integrator(k, lags, Ts)
    assert m.dc_gain() == math.copysign(math.inf, k) and m.integrators() == 1
    check_holdable(m, [-50.0, 0.0, 80.0], -0.1, 0.1, "levels")  # any level: u_ss = 0
    assert steady_drive(m.dc_gain(), 80.0, load=0.3) == -0.3  # a load needs its opposite
    with pytest.raises(InfeasibleError, match="rejecting the load 0.3 .* u = -0.3 "):
        check_holdable(m, [1.0], -0.1, 0.1, "scenario 'x'", load=0.3)
    # the drive that holds the level, checked on the open-loop plant: zero input keeps y constant
    y = m.simulate(np.r_[np.ones(5), np.zeros(2000)])
    assert np.ptp(y[-50:]) < 1e-9 * abs(y[-1]) and abs(y[-1]) > 0


def test_double_integrator_and_cancelled_unit_roots():
    m = _zoh([2.0], [1.0, 0.0, 0.0], 0.01)
    assert m.integrators() == 2 and m.dc_gain() == math.inf
    # 2/s^2 sampled: (1 - q^-1)^2 G at q = 1 is 2 Ts^2 (the ZOH double integrator)
    assert m.low_frequency_gain() == pytest.approx(2.0 * 0.01 ** 2, rel=1e-9)
    assert _integrator(2.0, (0.1,), 0.01).low_frequency_gain() == pytest.approx(2.0 * 0.01, rel=1e-9)
    lag = _zoh([1.0], [1.0, 1.0], 0.1)
    # the same lag written with a common factor (z - 1) above and below: G(1) is the lag's
    num, den = lag.tf_num_den()
    from eapopt.models.polynomial import PolynomialModel

    both = PolynomialModel("oe", 0.1, B=tuple(np.polymul(num[1:], [1.0, -1.0])), F=tuple(np.polymul(den, [1, -1])),
                           nk=1)
    assert both.integrators() == 0 and both.dc_gain() == pytest.approx(lag.dc_gain(), rel=1e-9)


def test_the_loop_rests_on_the_setpoint_of_an_integrator():
    """``start="setpoint"`` on an integrating plant: zero drive, the output stays on r0."""
    from eapopt.loop.pid import PID

    m = _integrator(2.0, (0.1,), 0.01)
    sim = simulate(m, PID(1.0, 0.5, 0.0, Ts=0.01, u_min=-1, u_max=1), np.full(300, 0.7), start="setpoint")
    np.testing.assert_allclose(sim.y, 0.7, atol=1e-12)
    np.testing.assert_allclose(sim.usat, 0.0, atol=1e-12)


def test_load_band_of_an_integrator_is_its_open_loop_drift_over_the_segment():
    m = _integrator(2.0, (0.1,), 0.01)
    n = 300
    drift = abs(0.25 * m.step_response(n)[-1])
    assert load_band_scale(m, 0.25, n) == pytest.approx(drift, rel=1e-12)
    assert drift == pytest.approx(0.25 * 2.0 * (n * 0.01 - 0.1), rel=0.02)  # k d (t - tau) of the ramp
    lag = _zoh([3.0], [1.0, 1.0], 0.1)
    assert load_band_scale(lag, 0.5, 10) == pytest.approx(1.5, rel=1e-9)  # |G(1) d| on a lag


# ------------------------------------------------------------------ the feedback sign
UNSTABLE = [([1.0], [0.1, 0.9, -1.0], 0.01), ([1.0], [0.1, 0.9, -1.0], 0.002), ([-2.0], [0.05, 0.95, -1.0], 0.005)]


@pytest.mark.parametrize("num, den, Ts", UNSTABLE)
def test_feedback_sign_of_an_unstable_plant_is_not_its_dc_gain(num, den, Ts):
    """``1/((s - 1)(0.1 s + 1))``: G(1) < 0 but N(1) > 0.  Every PI of the sign of N(1)'s
    opposite is unstable (roots of the closed loop, many gains); one of N(1)'s sign is stable."""
    m = _zoh(num, den, Ts)
    s = feedback_sign(m)
    assert math.copysign(1, m.dc_gain()) == -s
    pn, pd = m.tf_num_den()
    rng = np.random.default_rng(0)
    for sign, expect_some in ((-s, False), (s, True)):
        stable = 0
        for kp, ki in 10.0 ** rng.uniform(-2, 2, size=(300, 2)):
            kp, ki = sign * kp, sign * ki  # C = (kp (z - 1) + ki Ts) / (z - 1)
            chi = np.polyadd(np.polymul([1.0, -1.0], pd), np.polymul([kp, ki * Ts - kp], pn))
            stable += bool(np.max(np.abs(np.roots(chi))) < 1.0)
        assert (stable > 0) == expect_some


def test_feedback_sign_of_stable_plants_and_integrators_is_the_dc_gain_sign():
    for num, den, Ts in (([2.0], [1.0, 1.0], 0.1), ([-1.0], [0.3, 1.3, 1.0], 0.05)):
        m = _zoh(num, den, Ts)
        assert feedback_sign(m) == math.copysign(1, m.dc_gain())
    for k, lags, Ts in INTEGRATORS:
        assert feedback_sign(_integrator(k, lags, Ts)) == math.copysign(1, k)


def test_a_plant_set_needing_both_signs_is_refused_proven(tmp_path):
    a, b = _zoh([1.0], [1.0, 1.0], 0.05), _zoh([-1.0], [1.0, 1.0], 0.05)
    prob = _problem(tmp_path, a, u=(-2, 2), step=0.5, duration=5.0)
    with pytest.raises(InfeasibleError, match="both signs") as ei:
        make_tuning_problem(prob, plants=[a, b], plant_names=["a", "b"])
    assert ei.value.proven


# ------------------------------------------------------------------ tuning
@pytest.mark.slow  # 2-3.5 s of CPU each: CI runs them with -m slow
@pytest.mark.parametrize("k, lags, Ts", [INTEGRATORS[1], INTEGRATORS[2]])
def test_integrators_are_tuned_and_verified(tmp_path, k, lags, Ts):
    m = _integrator(k, lags, Ts)
    prob = _problem(tmp_path, m, u=(-1.0, 1.0), step=1.0, duration=400 * Ts, pm=45.0, load=0.2)
    res = tune(prob, **FAST)
    assert res.success and math.isfinite(res.objective_value)
    d = res.design
    assert math.copysign(1, d.Kp + d.Ki) == math.copysign(1, k)
    sim = simulate(m, d, np.full(400, 1.0))  # the claimed settling time, on the simulator
    err = np.abs(sim.y - 1.0)
    k_s = int(round(res.objective_value / Ts))
    assert np.all(err[k_s:] <= 0.02 + 1e-9) and err[k_s - 1] > 0.02 - 1e-9
    assert margins(m, d).phase_margin_deg >= 45.0 - 1e-3
    # the load scenario on the integrator: tuned on iae-load, at rest on the set-point, verified
    load = tune(prob, objective="iae-load", scenarios=["load"], **FAST)
    assert load.success and load.metrics["load"]["settling_time_s"] < math.inf


@pytest.mark.parametrize("num, den, Ts", [UNSTABLE[0], pytest.param(*UNSTABLE[1], marks=pytest.mark.slow)])
def test_an_open_loop_unstable_plant_is_tuned_with_the_stabilising_sign(tmp_path, num, den, Ts):
    m = _zoh(num, den, Ts)
    prob = _problem(tmp_path, m, u=(-5.0, 5.0), step=1.0, duration=2.0, pm=40.0)
    res = tune(prob, **FAST)
    assert res.success and res.design.Kp > 0 and res.design.Ki >= 0
    mg = margins(m, res.design)
    assert mg.closed_loop_stable and mg.phase_margin_deg >= 40 - 1e-3
    assert res.objective_value < 1.0


def test_an_unstable_plant_the_bounds_cannot_stabilise_is_refused_unproven_with_the_reason(tmp_path):
    """Kp <= 0.5 cannot stabilise ``1/((s - 1)(0.1 s + 1))`` (it needs Kp > 1): "none found",
    the search named, the unstable pole named, no claim that nothing exists."""
    m = _zoh([1.0], [0.1, 0.9, -1.0], 0.01)
    prob = _problem(tmp_path, m, u=(-5.0, 5.0), step=1.0, duration=2.0, pm=40.0,
                    bounds={"Kp": [0.0, 0.5], "Ki": [0.0, 5.0], "Kd": [0.0, 0.0]})
    with pytest.raises(InfeasibleError) as ei:
        tune(prob, **FAST)
    msg = str(ei.value)
    assert not ei.value.proven and msg.startswith("none found in ")
    assert "open-loop unstable" in msg and "1.01005" in msg and "Kp in [0, 0.5]" in msg
    assert "no constraint relaxation admits" not in msg and "\n" not in msg


# ------------------------------------------------------------------ options and the paper reference
def test_options_are_checked_and_keywords_are_their_fields(tmp_path):
    with pytest.raises(TuningError, match="n_starts must be a whole number >= 1"):
        SearchOptions(n_starts=0)
    with pytest.raises(TuningError, match="unknown NLP solver"):
        NLPSolverOptions(nlp_solver="newton")
    with pytest.raises(TuningError, match="compromise must be True or False"):
        VerificationOptions(compromise="yes")
    with pytest.raises(TuningError, match="unknown tuning option.*n_sobl"):
        split_options(n_sobl=3)
    so, sv, vo = split_options(SearchOptions(n_sobol=8, seed=3), None, None, seed=5, nlp_max_iter=9, with_limit=True)
    assert (so.n_sobol, so.seed, sv.nlp_max_iter, vo.with_limit) == (8, 5, 9, True)
    m = _zoh([1.0], [1.0, 1.0], 0.05)
    prob = _problem(tmp_path, m, u=(-2, 2), step=1.0, duration=4.0)
    a = tune(prob, search=SearchOptions(**FAST))
    b = tune(prob, **FAST)
    assert a.objective_value == b.objective_value and a.design == b.design
    with pytest.raises(TuningError, match="unknown tuning option"):
        tune(prob, n_sobl=3)


def test_paper_reference_is_the_pole_cancellation_design_verified():
    from eapopt.designs.pole_cancellation import design_paper
    from eapopt.problem.problem_file import load_problem

    prob = load_problem("paper")
    ref = paper_reference(prob)
    d = design_paper(prob.model, pm_deg=60.0).pid
    assert ref.design.Kp == pytest.approx(d.Kp, rel=1e-12) and ref.design.Ki == pytest.approx(d.Ki, rel=1e-12)
    assert ref.verification.margins.phase_margin_deg == pytest.approx(60.0, abs=1e-6)
    sc = ref.problem.scenarios[0]
    sim = simulate(prob.model, ref.design.replace(u_min=sc.u_min, u_max=sc.u_max), sc.r)
    np.testing.assert_allclose(ref.verification.sims[0].y, sim.y, rtol=0, atol=1e-12)


def test_structure_line_says_what_the_choice_costs():
    pi = StructureResult("pi", 4.75, True, {}, 3, 100)
    assert "+1.15, +31.9 % against the chosen" in pi.line("settling", 3.6)
    assert "against" not in pi.line("settling", 4.75) and "against" not in pi.line("settling")


# ------------------------------------------------------------------ against a global search (slow)
def _flexure(f1, f2, zeta, residue, gain, Ts):
    """``gain (w1^2/(s^2 + 2 zeta w1 s + w1^2) - residue w2^2/(s^2 + 2 zeta w2 s + w2^2))``: two
    light modes of opposite residues, a real zero in the right half-plane when
    ``residue w2^2 > w1^2``."""
    w1, w2 = 2 * math.pi * f1, 2 * math.pi * f2
    m1, m2 = [1.0, 2 * zeta * w1, w1 ** 2], [1.0, 2 * zeta * w2, w2 ** 2]
    num = gain * np.polysub(np.polymul([w1 ** 2], m2), np.polymul([residue * w2 ** 2], m1))
    return _zoh(list(num), list(np.polymul(m1, m2)), Ts, name="flexure")


GLOBAL = [  # (model, drive, step, duration, pm)
    (lambda: _flexure(5.0, 23.0, 0.02, 0.2, 1.0, 0.004), (-2.0, 2.0), 1.0, 8.0, 45.0),
    (lambda: _flexure(4.0, 19.0, 0.03, 0.3, -2.0, 0.005), (-1.0, 1.0), -1.0, 8.0, 40.0),
    (lambda: _zoh([2.0], [0.05, 0.95, -1.0], 0.005), (-4.0, 4.0), 1.0, 2.0, 40.0),
]


@pytest.mark.slow
@pytest.mark.parametrize("case", range(len(GLOBAL)))
def test_pi_tuning_is_within_one_percent_of_differential_evolution(tmp_path, case):
    """Lightly damped non-collocated flexures (a zero outside the unit circle) and an unstable
    plant: the PI structure's tuned settling time against scipy's differential evolution on the
    same exact objective (log-scaled gains, the constraints as a penalty), verified alike."""
    from scipy.optimize import differential_evolution

    from eapopt.tuning.screen import penalised_objective
    from eapopt.tuning.search import Candidate

    make, u, step, duration, pm = GLOBAL[case]
    m = make()
    prob = _problem(tmp_path, m, u=u, step=step, duration=duration, pm=pm)
    res = tune(prob, structure="pi")
    assert res.success
    tp = make_tuning_problem(prob, structure="pi")
    lo, hi = tp.lo_hi()
    a = np.maximum(lo, 1e-6 * hi)

    def to_xs(z):
        v = a * (hi / a) ** np.asarray(z)
        return np.clip((v - lo) / (hi - lo), 0.0, 1.0)

    f = penalised_objective(tp, bounded=True, tol_scale=0.5)
    de = differential_evolution(lambda z: f(to_xs(z)), [(0.0, 1.0)] * len(tp.free), seed=1, popsize=15,
                                maxiter=150, tol=0.0, atol=-1.0, polish=False)
    c = Candidate(tp.real(), tp.real_design(tp.design(to_xs(de.x))))
    assert c.feasible
    assert res.objective_value <= c.value * 1.01 + 1e-12


@pytest.mark.slow  # 2 s of CPU: CI runs it with -m slow
def test_cli_quick_problem_on_a_reverse_integrator(tmp_path, capsys):
    """``eapopt tune --model M --drive -1 1 --step 1`` on ``-1/(s (0.5 s + 1))`` (refused before as
    "DC gain -inf: no input holds a constant output"): tuned, verified, negative gains."""
    import json

    from eapopt.cli import main
    from eapopt.loop.pid import load_design
    from eapopt.models.polynomial import save_model

    m = _integrator(-1.0, (0.5,), 0.02)
    save_model(m, tmp_path / "m.json")
    out = tmp_path / "d.json"
    assert main(["tune", "--model", str(tmp_path / "m.json"), "--drive", "-1", "1", "--step", "1",
                 "--sobol", "32", "--random", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("TUNED")
    rec = json.loads(out.read_text())
    d = load_design(out)
    assert rec["verified"] and d.Kp < 0 and d.Ki <= 0
    (met,) = rec["metrics"].values()
    assert 0 < met["settling_time_s"] < 10.0
    assert margins(m, d).closed_loop_stable


# ------------------------------------------------------------------ robust tuning of integrators
@pytest.mark.parametrize("k, lags, Ts", INTEGRATORS)
def test_hydration_family_of_an_integrator_keeps_its_integrator_and_scales_its_gain(k, lags, Ts):
    """Each member keeps the pole at z = 1 (one integrator), has the documented multiple of
    the nominal's gain with the integrator removed, and its lag (when it has one) moved."""
    from eapopt.tuning.robust import plant_set

    m = _integrator(k, lags, Ts)
    members, names = plant_set(m, 5)
    assert names[0] == "nominal" and members[0].integrators() == 1
    for p, nm in zip(members, names):
        assert p.integrators() == 1
        assert np.max(np.abs(p.poles())) == pytest.approx(1.0, abs=1e-9)
        g = 1.0 if nm == "nominal" else float(nm.split(",")[0].split("x")[1])
        assert p.low_frequency_gain() == pytest.approx(g * m.low_frequency_gain(), rel=1e-9)
    if lags:
        assert len({round(float(np.min(np.abs(p.poles()))), 9) for p in members}) > 1


@pytest.mark.slow
def test_robust_tuning_of_an_integrator_holds_on_every_member(tmp_path):
    """``-1/(s (0.5 s + 1))`` tuned over a family of three: the worst settling time over the
    members is the objective, and every member's exact simulation settles and keeps the PM."""
    m = _integrator(-1.0, (0.5,), 0.02)
    prob = _problem(tmp_path, m, u=(-1.0, 1.0), step=1.0, duration=10.0, pm=45.0)
    res = tune(prob, robust=3, **FAST)
    assert res.success and len(res.margins) == 3
    assert all(mg.closed_loop_stable and mg.phase_margin_deg >= 45.0 - 0.5 for mg in res.margins)
    worst = max(v["step"]["settling_time_s"] for v in res.metrics_by_plant.values())
    assert res.objective_value == pytest.approx(worst)
