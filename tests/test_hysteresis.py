"""Prandtl-Ishlinskii hysteresis: the play and PI operators, the inverse, the Hammerstein model and its fit."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hysteresis_strip import TS, U_MAX, estimation_input, strip, validation_input
from scipy.signal import lfilter

import eapopt as ea
from eapopt.data.iodata import IOData
from eapopt.errors import EapoptError, IdentificationError, ModelError
from eapopt.identification.experiment import design_experiment
from eapopt.identification.hysteretic import count_reversals
from eapopt.identification.validation import nrmse_fit
from eapopt.models.hysteresis import (
    HammersteinModel,
    PIOperator,
    play,
    play_outputs,
    require_linear,
    spread_thresholds,
)
from eapopt.models.polynomial import PolynomialModel, load_model, model_from_dict, save_model

RNG = np.random.default_rng(7)


def one_line(exc_type, call) -> str:
    with pytest.raises(exc_type) as ei:
        call()
    assert isinstance(ei.value, EapoptError) and "\n" not in str(ei.value)
    return str(ei.value)


def random_input(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0, 0.3, n)) * np.hanning(n) * 2


# ------------------------------------------------------------------ the play operator
def test_play_on_a_rising_input_from_rest_lags_by_the_threshold():
    u = np.linspace(0, 5, 200)
    assert np.allclose(play(u, 1.5), np.maximum(u - 1.5, 0.0))


def test_play_of_threshold_zero_is_the_identity_and_its_output_stays_in_the_band():
    u = random_input()
    assert np.array_equal(play(u, 0.0), u)
    z = play(u, 0.8)
    assert np.all(np.abs(u - z) <= 0.8 + 1e-12)


def test_play_is_rate_independent():
    u = random_input(500, 3)
    fine = np.interp(np.arange(0, 499.5, 0.5), np.arange(500), u)  # same path, twice the samples
    assert np.allclose(play(fine, 0.7)[::2], play(u, 0.7), atol=1e-12)


def test_play_rejects_a_negative_threshold():
    one_line(ModelError, lambda: play([0, 1], -0.1))


# -------------------------------------------------------------------- the PI operator
def test_pi_slope_on_a_rising_input_is_the_partial_sum_of_the_weights():
    r = (0.0, 1.0, 2.5)
    w = (0.5, 0.3, 0.2)
    op = PIOperator(r, w)
    u = np.linspace(0, 6, 601)
    slope = np.diff(op.apply(u)) / np.diff(u)
    mid = 0.5 * (u[1:] + u[:-1])
    expected = np.select([mid < 1.0, mid < 2.5], [0.5, 0.8], 1.0)
    assert np.allclose(slope, expected, atol=1e-9)
    assert op.initial_slope == 0.5 and math.isclose(op.final_slope, 1.0)


def test_hysteresis_ratio_of_one_play_is_analytic():
    A, r, w0, w1 = 5.0, 1.2, 0.6, 0.4
    op = PIOperator((0.0, r), (w0, w1))
    expected = 2 * r * w1 / (2 * A * w0 + w1 * (2 * A - 2 * r))
    assert math.isclose(op.hysteresis_ratio(-A, A), expected, rel_tol=1e-3)
    assert PIOperator((0.0,), (1.0,)).hysteresis_ratio(-A, A) == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inverse_composed_with_the_operator_is_the_identity(seed):
    rng = np.random.default_rng(seed)
    op = PIOperator(spread_thresholds([-7, 7], 9), tuple(rng.uniform(0.02, 1.0, 9)))
    u = random_input(4000, seed) * 3
    inv = op.inverse()
    assert np.max(np.abs(inv.apply(op.apply(u)) - u)) < 1e-10
    assert np.max(np.abs(op.apply(inv.apply(u)) - u)) < 1e-10
    back = inv.inverse()
    assert np.allclose(back.thresholds, op.thresholds) and np.allclose(back.weights, op.weights)


def test_step_matches_apply():
    op = PIOperator((0.0, 0.5, 1.5), (0.7, 0.2, 0.1))
    u = random_input(300, 5)
    z, out = np.zeros(3), []
    for v in u:
        z, g = op.step(z, v)
        out.append(g)
    assert np.allclose(out, op.apply(u), atol=1e-13)
    assert np.allclose(play_outputs(u, op.thresholds)[:, 1], play(u, 0.5))


@pytest.mark.parametrize("r, w, what", [
    ((0.5, 1.0), (1.0, 0.1), "start at 0"),
    ((0.0, 1.0, 0.8), (1.0, 0.1, 0.1), "start at 0"),
    ((0.0, 1.0), (0.0, 0.5), "partial sum"),
    ((0.0, 1.0), (1.0,), "as many weights"),
    ((0.0, np.nan), (1.0, 0.1), "finite"),
])
def test_pi_operator_rejects_bad_parameters(r, w, what):
    assert what in one_line(ModelError, lambda: PIOperator(r, w))


# ------------------------------------------------------------------ the Hammerstein model
def small_model():
    op = PIOperator((0.0, 0.8, 1.6, 2.4), (0.6, 0.2, 0.12, 0.08))
    lin = PolynomialModel("oe", 0.01, B=[0.02, 0.01], F=[1.0, -1.5, 0.6], nk=1, units=("V", "um"))
    return HammersteinModel(op, lin, (-4.0, 4.0), name="strip")


def test_hammerstein_simulate_is_g_after_gamma():
    m = small_model()
    u = random_input(800, 2)
    expected = lfilter([0.0, 0.02, 0.01], [1.0, -1.5, 0.6], m.operator.apply(u))
    assert np.allclose(m.simulate(u), expected, atol=1e-14)
    assert math.isclose(m.dc_gain(), 0.03 / 0.1 * 1.0)


def test_hammerstein_json_round_trip(tmp_path):
    m = small_model()
    path = save_model(m, tmp_path / "hm.json", extra={"fit_percent": 99.0})
    back = load_model(path)
    assert isinstance(back, HammersteinModel)
    assert back.operator == m.operator and back.input_range == m.input_range and back.name == "strip"
    assert back.linear.B == m.linear.B and back.linear.F == m.linear.F and back.units == ("V", "um")
    d = json.loads(path.read_text())
    assert d["kind"] == "eapopt.model" and math.isclose(d["hysteresis"]["ratio"], m.hysteresis_ratio())
    u = random_input(500, 9)
    assert np.array_equal(back.simulate(u), m.simulate(u))


def test_hammerstein_refuses_a_transfer_function_and_linear_methods():
    m = small_model()
    assert "no transfer function" in one_line(ModelError, m.to_control)
    assert "pole-cancellation" in one_line(ModelError, lambda: require_linear(m, "the pole-cancellation design"))
    assert require_linear(m.linear, "x") is m.linear


@pytest.mark.parametrize("change, what", [
    ({"weights": "x"}, "lists of numbers"),
    ({"input_range": [1.0]}, "input_range"),
    ({"operator": "bouc-wen"}, "unknown hysteresis operator"),
])
def test_bad_hysteresis_json_is_one_line(change, what):
    d = small_model().to_dict()
    d["hysteresis"].update(change)
    assert what in one_line(ModelError, lambda: model_from_dict(d, where="hm.json"))


# ------------------------------------------------------------------------ experiment
def test_hysteresis_experiment_reverses_at_many_amplitudes_inside_the_limits():
    d = design_experiment((0.05, 3.0), 5.0, 40.0, TS, "hysteresis")
    assert np.max(np.abs(d.u)) <= 5.0 + 1e-12 and np.max(np.abs(d.u)) > 4.9
    assert count_reversals(d.u) >= 30 and d.details["reversals"] == count_reversals(d.u)
    peaks = np.abs(d.u[1:-1][(np.diff(np.sign(np.diff(d.u))) != 0)])
    assert np.ptp(peaks) > 0.6 * 5.0  # reversals from small to full amplitude


# ------------------------------------------------------------------------- identification
def in_class_strip(seed):
    """A strip whose hysteresis lies in the model class (the fit's own 6 thresholds)."""
    rng = np.random.default_rng(seed)
    r = spread_thresholds([-U_MAX, U_MAX], 6)
    w = np.concatenate([[0.55], rng.uniform(0.03, 0.15, 5)])
    op = PIOperator(r, tuple(w / w.sum()))
    lin = PolynomialModel("oe", TS, B=[0.0, 0.004, 0.003], F=[1.0, -1.75, 0.78], units=("V", "mm"))
    return HammersteinModel(op, lin, (-U_MAX, U_MAX))


@pytest.mark.parametrize("seed", [0, 1])
def test_fit_recovers_an_in_class_truth(seed):
    truth = in_class_strip(seed)
    u = estimation_input(24.0)
    y = truth.simulate(u)
    noise = 0.002 * np.std(y)
    rng = np.random.default_rng(100 + seed)
    est = IOData(np.arange(u.size) * TS, u, y + rng.normal(0, noise, u.size), units=("s", "V", "mm"))
    res = ea.fit(est, orders=(2, 2, 1), hysteresis=6)
    m = res.model
    w_true, w = np.asarray(truth.operator.weights), np.asarray(m.operator.weights)
    std = np.asarray(res.hysteresis.weight_std)
    assert np.all(np.abs(w - w_true) <= 5 * std + 1e-4)
    assert abs(res.hysteresis.ratio - truth.hysteresis_ratio()) <= 5 * res.hysteresis.ratio_std + 1e-4
    assert np.allclose(m.linear.F, truth.linear.F, atol=5e-3)
    assert math.isclose(m.dc_gain(), truth.dc_gain(), rel_tol=5e-3)
    uv = validation_input(seed + 3, 12.0)
    assert nrmse_fit(truth.simulate(uv), m.simulate(uv)) > 99.5
    # converged and trustworthy; at this signal-to-noise ratio (noise 0.2 % of the output) the whiteness test
    # sees the evenly spread thresholds' small bias, and the verdict says so rather than "ok"
    assert res.solver.success and not res.flags and res.structure == "oe" and res.orders == {"nb": 2, "nf": 2, "nk": 1}


@pytest.mark.slow
def test_fit_of_a_strip_of_the_class_beats_the_linear_fit():
    s = strip(11)
    est = s.record(estimation_input(), 1, "est")
    val = s.record(validation_input(12), 2, "val")
    res = ea.fit(est, orders=(3, 3, 0), hysteresis=10, validation=val)
    lin = ea.fit(est, structure="oe", orders=(3, 3, 0), validation=val)
    ceiling = nrmse_fit(val.y, s.model.simulate(val.u))
    assert res.validation_fit >= 98.0 and res.validation_fit > ceiling - 1.0
    assert res.validation_fit > lin.validation_fit + 5.0
    assert abs(res.hysteresis.ratio - s.model.hysteresis_ratio()) < 0.02


def test_fit_refuses_an_input_that_never_reverses():
    u = np.linspace(0, 5, 2000)
    d = IOData(np.arange(u.size) * TS, u, 0.1 * u)
    assert "never reverses" in one_line(IdentificationError, lambda: ea.fit(d, hysteresis=4))


@pytest.mark.parametrize("kw, what", [
    ({"hysteresis": 0}, "number of plays"),
    ({"hysteresis": "many"}, "number of plays"),
    ({"hysteresis": 3, "orders": (2, 2)}, "OE orders"),
    ({"hysteresis": 3, "structure": "armax"}, "OE linear part"),
    ({"hysteresis": 3, "bounds": {"b0": (0.0, 1.0)}}, "not apply"),
    ({"hysteresis": 3, "initial": "estimate", "rank": "validation"}, "initial, rank"),
])
def test_fit_options_are_checked_in_one_line(kw, what):
    u = estimation_input(20.0)
    d = IOData(np.arange(u.size) * TS, u, 0.1 * u)
    assert what in one_line(IdentificationError, lambda: ea.fit(d, **kw))


# ------------------------------------------------------------------ compensation in the loop
def loop_case():
    op = PIOperator((0.0, 0.6, 1.2, 1.8), (0.55, 0.2, 0.15, 0.1))
    lin = PolynomialModel("oe", 0.01, B=[0.0, 0.05, 0.03], F=[1.0, -1.6, 0.68], units=("V", "mm"))
    pid = ea.PID(Kp=0.8, Ki=6.0, Kd=0.0, Ka=20.0, Ts=0.01, u_min=-50.0, u_max=50.0)
    t = np.arange(1500) * 0.01
    ref = 0.8 * np.sin(2 * np.pi * 0.3 * t) + 0.4 * np.sign(np.sin(2 * np.pi * 0.07 * t))
    return HammersteinModel(op, lin, (-3.0, 3.0)), pid, ref


def test_exact_compensation_makes_the_loop_that_of_g_alone():
    hm, pid, ref = loop_case()
    comp = ea.simulate(hm, pid, ref, compensator=hm.operator)
    lin = ea.simulate(hm.linear, pid, ref)
    assert np.max(np.abs(comp.y - lin.y)) < 1e-9 and np.max(np.abs(comp.ym - lin.ym)) < 1e-9
    assert np.allclose(hm.operator.apply(comp.usat), lin.usat, atol=1e-9)  # the plant sees the PID's output
    unc = ea.simulate(hm, pid, ref)
    assert np.sqrt(np.mean((unc.y - lin.y) ** 2)) > 1e-3  # the hysteresis, uncompensated, does show


def test_hammerstein_plant_in_the_loop_is_g_after_gamma_of_the_drive():
    hm, pid, ref = loop_case()
    for comp in (None, hm.operator.inverse().inverse()):
        sim = ea.simulate(hm, pid.replace(u_min=-1.2, u_max=1.5), ref, compensator=comp)
        assert np.allclose(sim.y, hm.simulate(sim.usat), atol=1e-12)
        assert sim.usat.min() >= -1.2 - 1e-12 and sim.usat.max() <= 1.5 + 1e-12 and sim.saturated


def test_compensated_loop_refusals_are_one_line():
    hm, pid, ref = loop_case()
    assert "from rest" in one_line(ea.DesignError, lambda: ea.simulate(hm, pid, ref, start="setpoint"))
    fed = hm.replace(linear=hm.linear.replace(B=(0.02, 0.05, 0.03)))
    assert "direct feedthrough" in one_line(ea.DesignError, lambda: ea.simulate(fed, pid, ref))
    assert "PIOperator" in one_line(ea.DesignError, lambda: ea.simulate(hm.linear, pid, ref, compensator="x"))


# ------------------------------------------------------------------- periodic references
def test_sine_and_triangle_references():
    t, r = ea.sine(0.5, 2.0, 1.0, offset=0.1).sample(0.001)
    assert np.allclose(r, 0.1 + 0.5 * np.sin(2 * np.pi * 2.0 * t))
    t, r = ea.triangle(0.5, 2.0, 1.0).sample(0.001)
    assert r[0] == 0.0 and math.isclose(r[125], 0.5) and math.isclose(r[375], -0.5)
    assert np.allclose(np.abs(np.diff(r)), 0.5 * 4 * 2.0 * 0.001)  # slope 4 A f everywhere
    assert ea.sine(1.0, 1.0, 2.0).to_dict()["frequency_hz"] == 1.0
    assert "frequency_hz" in one_line(EapoptError, lambda: ea.sine(1.0, 0.0, 2.0))


def test_tracking_rms_leaves_the_first_period_out():
    t = np.arange(0, 3.0, 0.01)
    r = np.sin(2 * np.pi * t)
    y = np.where(t < 1.0, 0.0, r + 0.1 * np.sign(np.sin(2 * np.pi * 5 * t + 0.1)))
    assert math.isclose(ea.tracking_rms(t, r, y, 1.0), 0.1)
    assert "one period" in one_line(EapoptError, lambda: ea.tracking_rms(t, r, y, 5.0))
