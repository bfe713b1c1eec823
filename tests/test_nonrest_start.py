"""Absolute records whose first input sample is not the level the plant rests at: truth recovery.

A plant at rest at ``(u_r, y_r)`` before the record; the record's first input is elsewhere: a
dithered drive (a slow heater, 60 s, 4 samples of delay, a square drive 50 +- 20 % with 2 % of
dither), a plant at rest at another input than the record's first level (second order, a negative
gain), and a record cut out of a longer log during a hold (a fast first-order plant with dither).
The operating point must be the plant's rest, and the fit (zero initial conditions) must reach the
noise variance with the true delay and gain.  A record cut mid-transient is at rest at no input: the
fit says so, and reaches the noise variance with its initial conditions estimated.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ident_study import other_case
from scipy.signal import cont2discrete

import eapopt as ea
from eapopt.identification.operating_point import estimate_operating_point, remove_operating_points


def _plant(num, den, Ts, dead):
    """The exact ZOH model of ``num/den e^{-dead Ts s}`` (OE, ``nk = dead + 1``)."""
    b, a, _ = cont2discrete((num, den), Ts, "zoh")
    return ea.PolynomialModel("oe", Ts, B=np.ravel(b)[1:], F=np.ravel(a), nk=dead + 1)


HEATER = dict(model=_plant([1.0], [60.0, 1.0], 1.0, 3), u_r=50.0, y_r=73.5, drive="square", sigma=0.05)
NEGATIVE = dict(model=_plant([-2.0], [100.0, 25.0, 1.0], 1.0, 2), u_r=30.0, y_r=101.3, drive="levels", sigma=0.05)
CUT = dict(model=_plant([0.5], [5.0, 1.0], 1.0, 1), u_r=40.0, y_r=10.0, drive="levels", sigma=0.02, cut=1234)
CASES = {"heater": HEATER, "negative": NEGATIVE, "cut": CUT}


def _record(model, u_r, y_r, drive, sigma, seed, n=3000, cut=0):
    """``n`` samples from sample ``cut`` of a log that starts with the plant at rest at ``(u_r, y_r)``, and the
    noise-free output over them."""
    rng = np.random.default_rng(seed)
    N = n + cut
    if drive == "square":
        u = u_r + 20.0 * np.sign(np.sin(2 * np.pi * np.arange(N) / 400)) + rng.normal(0.0, 2.0, N)
    else:
        u = np.repeat(rng.uniform(30.0, 70.0, N // 40 + 2), 40)[:N] + rng.normal(0.0, 1.0, N)
    clean = y_r + model.simulate(u - u_r)
    y = clean + rng.normal(0.0, sigma, N)
    return ea.IOData(t=np.arange(n) * model.Ts, u=u[cut:], y=y[cut:]), clean[cut:]


NON_REST = [("heater", 13), ("heater", 14), ("negative", 1), ("negative", 2), ("cut", 1), ("cut", 2)]


@pytest.mark.parametrize("key, seed", NON_REST)
def test_the_operating_point_is_the_rest_the_plant_starts_from(key, seed):
    case = CASES[key]
    m, sigma = case["model"], case["sigma"]
    d, clean = _record(**case, seed=seed)
    op = estimate_operating_point(d)
    assert op.how == "equilibrium"
    assert abs(d.u[0] - op.input) > 0.5  # the first sample is not the input the plant rests at
    # on the plant's line y = y_r + K (u - u_r) ...
    assert abs(op.output - (case["y_r"] + m.dc_gain() * (op.input - case["u_r"]))) <= 0.002 * np.ptp(d.y)
    # ... at the level the record starts from, to the noise of the samples before the delay
    assert abs(op.output - clean[: m.nk].mean()) <= 4 * sigma / math.sqrt(m.nk) + 0.002 * np.ptp(d.y)


@pytest.mark.parametrize("key, seed, structure", [(k, s, "oe") for k, s in NON_REST[::2]]
                         + [pytest.param(k, s, "oe", marks=pytest.mark.slow) for k, s in NON_REST[1::2]]
                         + [pytest.param(k, s, "armax", marks=pytest.mark.slow) for k, s in NON_REST[::2]])
def test_the_fit_of_a_record_that_does_not_start_at_rest_recovers_the_plant(key, seed, structure):
    case = CASES[key]
    m, sigma = case["model"], case["sigma"]
    d, _ = _record(**case, seed=seed)
    nb, nf = len(m.B), len(m.F) - 1
    orders = (nb, nf, "auto") if structure == "oe" else (nf, nb, nf, "auto")
    r = ea.fit(d, structure, orders)
    assert r.delay.nk == m.nk and r.model.nk == m.nk
    assert r.loss <= 1.15 * sigma**2  # the noise variance: no initial-state error left to explain
    assert r.model.dc_gain() == pytest.approx(m.dc_gain(), rel=0.01)
    np.testing.assert_allclose(np.sort(np.abs(r.model.poles())), np.sort(np.abs(m.poles())), atol=0.01)
    assert r.ok and r.residuals.passed
    assert not any("does not start at rest" in w for w in r.warnings)


@pytest.mark.slow  # about 8 s: the fit with its initial conditions estimated
@pytest.mark.parametrize("key, seed", [("negative", 1), ("negative", 3)])
def test_a_record_cut_mid_transient_is_said_not_to_start_at_rest_and_fits_with_its_initial_conditions(key, seed):
    """34 s into a level of a plant with 20 s and 5 s time constants: not at rest at any input."""
    case = CASES[key]
    m, sigma = case["model"], case["sigma"]
    d, _ = _record(**dict(case, cut=1234), seed=seed)
    orders = (len(m.B), len(m.F) - 1, "auto")
    zero = ea.fit(d, "oe", orders)
    assert not zero.residuals.passed
    hint = [w for w in zero.warnings if "does not start at rest" in w]
    assert len(hint) == 1 and "fit with initial estimate" in hint[0]
    free = ea.fit(d, "oe", orders, initial="estimate")
    assert free.model.nk == m.nk and free.loss <= 1.15 * sigma**2 and free.ok
    assert free.model.dc_gain() == pytest.approx(m.dc_gain(), rel=0.01)
    assert not any("does not start at rest" in w for w in free.warnings)


@pytest.mark.parametrize("seed", [1, 2])
def test_an_integrating_plant_has_no_rest_input_and_is_fitted_as_it_is(seed):
    """1/(s (0.05 s + 1)) under a zero-mean PRBS: the FIR model's step response does not settle."""
    d = other_case("integrating", seed).data
    op = estimate_operating_point(d)
    assert op.how == "first input" and op.input == d.u[0]
    assert "could not be estimated" in op.describe()
    out, ops = remove_operating_points([d], "auto")
    assert ops[0].how == "none" and out[0] is d


@pytest.mark.parametrize("k", [1, 16, 300])
def test_the_leading_taps_standard_errors_are_those_of_the_inverse(k):
    from eapopt.identification.operating_point import _fir

    d, _ = _record(**HEATER, seed=3)
    fir = _fir(d)
    full = np.sqrt(fir.s2 * np.diag(np.linalg.inv(fir.H))[:k])
    np.testing.assert_allclose(fir.leading_tap_se(k), full, rtol=1e-10)


@pytest.mark.parametrize("pre,sigma", [(20, 0.0), (50, 0.002), (50, 0.01)])
def test_a_step_test_from_rest_keeps_its_rest_point_when_the_fir_model_cannot_separate_level_and_gain(pre, sigma):
    """A step test whose input is constant after the step (every FIR row ``t >= L`` sees the same input):
    tap 0 and the constant term are one column, so the FIR model has no equilibrium line; the flat stretch
    before the step is the operating point, and the fit from it recovers the gain, with no rest hint."""
    n, pole, b, off = 1000, 0.95, 0.5, 3.0
    u = np.r_[np.zeros(pre), np.ones(n - pre)]
    x = np.zeros(n)
    for k in range(1, n):
        x[k] = pole * x[k - 1] + b * u[k - 1]
    y = x + off + sigma * np.random.default_rng(pre).standard_normal(n)
    d = ea.IOData(t=0.01 * np.arange(n), u=u, y=y, Ts=0.01)
    op = estimate_operating_point(d)
    assert op.how == "rest" and op.output == pytest.approx(off, abs=4 * sigma / math.sqrt(pre) + 1e-12)
    for offsets in ("auto", "estimate"):
        r = ea.fit(d, "oe", {"nb": 1, "nf": 1, "nk": 1}, offsets=offsets)
        assert float(r.model.dc_gain()) == pytest.approx(b / (1 - pole), rel=1e-2)
        assert not any("start at rest" in w for w in r.warnings)


def test_a_singular_fir_model_is_detected_and_a_sine_record_keeps_its_level():
    """The FIR model's level and gain are determined on these inputs exactly when its regressor matrix has
    full rank (steps early, late, in the middle; sines; noise), and on a slow chirp whose single taps are
    not (the paper's record: no point removed, as before); a pure sine record from rest at its mean
    (started at a crest: its first input is not that level) gets the means and fits the truth."""
    from eapopt.identification.operating_point import FIR_SAMPLES, _fir

    n = 1200
    k = np.arange(n)
    L = min(FIR_SAMPLES, n // 4)
    rng = np.random.default_rng(2)
    for u in (np.r_[np.zeros(50), np.ones(n - 50)], np.r_[np.zeros(400), np.ones(n - 400)],
              np.r_[np.zeros(n - 60), np.ones(60)], np.sin(k / 7.0), np.sin(k / 7.0) + 0.01 * rng.standard_normal(n),
              rng.standard_normal(n)):
        X = np.column_stack([np.column_stack([u[L - i: n - i] for i in range(L)]), np.ones(n - L)])
        full = np.linalg.matrix_rank(X) == L + 1
        assert _fir(ea.IOData(t=k * 1.0, u=u, y=np.cos(k / 5.0), Ts=1.0)).identifiable is bool(full)
    paper = ea.load_data(ea.default_data_path())
    assert _fir(paper).identifiable and estimate_operating_point(paper).how != "means"
    u = 2 + np.cos(2 * np.pi * np.arange(3000) / 120)
    x = np.zeros(u.size)
    for t in range(1, u.size):
        x[t] = 0.9 * x[t - 1] + 0.5 * u[t - 1]
    x += 10.0 * 0.9 ** np.arange(u.size)  # the free response from rest at u = 2 (x = 10) before the record
    d = ea.IOData(t=np.arange(u.size) * 1.0, u=u, y=x + 10 + 0.01 * np.random.default_rng(5).standard_normal(u.size),
                  Ts=1.0)
    assert estimate_operating_point(d).how == "means"
    r = ea.fit(d, "oe", {"nb": 1, "nf": 1, "nk": 1})
    assert float(r.model.dc_gain()) == pytest.approx(5.0, rel=1e-2) and r.fit_percent > 99
