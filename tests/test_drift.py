"""Drift reports (``ea.fit_drift``/``ea.parameter_drift``): truth recovery on a strip before and after drift,
no drift reported on a plant that did not drift, the delta method against a Monte Carlo over the covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hysteresis_strip import TS, estimation_input, strip

import eapopt as ea
from eapopt.identification.drift import _denominator, _modes, mode_quantities
from eapopt.models.hysteresis import PIOperator


def _modes_of(model):
    """The truth's (natural frequency Hz, damping, creep time constant s) from its discrete poles."""
    p = model.linear.poles()
    pair = [q for q in p if q.imag > 1e-9][0]
    s = np.log(pair) / model.Ts
    creep = max(q.real for q in p if abs(q.imag) < 1e-9 and 0 < q.real < 1)
    return abs(s) / (2 * math.pi), -s.real / abs(s), -model.Ts / math.log(creep)


@pytest.fixture(scope="module")
def strip_drift():
    a, b = strip(2), strip(2, drifted=True)
    u = estimation_input(24.0)
    rep = ea.fit_drift([a.record(u, 11, "wet"), b.record(u, 12, "dry")], hysteresis=6, orders=(3, 3, 1))
    return a.model, b.model, rep


def test_strip_drift_recovers_the_truth_within_its_uncertainty(strip_drift):
    a, b, rep = strip_drift
    fa, za, ta = _modes_of(a)
    fb, zb, tb = _modes_of(b)
    truth = {"dc_gain": b.dc_gain() / a.dc_gain(), "pair1_fn_hz": fb / fa, "real1_tau_s": tb / ta,
             "hysteresis_ratio": b.hysteresis_ratio() / a.hysteresis_ratio(), "pair1_damping": zb / za}
    assert truth["dc_gain"] == pytest.approx(0.75, rel=1e-6) and truth["hysteresis_ratio"] == pytest.approx(1.3, 1e-6)
    for key, t in truth.items():
        c = rep.change(key)
        assert abs(c.factor - t) < 3.5 * c.factor_std, (key, c.factor, c.factor_std, t)
    sig = {c.key for c in rep.significant}
    assert {"dc_gain", "pair1_fn_hz", "hysteresis_ratio"} <= sig
    assert "pair1_damping" not in sig                      # the damping did not drift
    assert rep.verdict().startswith("significant drift") and "DC gain (dry)" in rep.verdict()
    assert rep.names == ("wet", "dry")
    assert rep.quantity("hysteresis_ratio").values[0] == pytest.approx(100 * rep.fits[0].hysteresis.ratio)


def test_drift_z_and_verdict_follow_the_numbers(strip_drift):
    rep = strip_drift[2]
    assert rep.z_critical == pytest.approx(
        float(__import__("scipy.stats", fromlist=["norm"]).norm.isf(rep.alpha / (2 * len(rep.changes)))))
    for c in rep.changes:
        q = rep.quantity(c.key)
        assert c.change == pytest.approx(q.values[1] - q.values[0])
        assert c.change_std == pytest.approx(math.hypot(*q.std))
        assert c.z == pytest.approx(c.change / c.change_std)
        assert c.significant == (abs(c.z) > rep.z_critical)
    lines = rep.table().splitlines()
    assert lines[-1] == rep.verdict()
    for c in rep.changes:
        row = next(ln for ln in lines if ln.startswith(rep.quantity(c.key).label))
        assert row.rstrip().endswith("significant" if c.significant else "-")
    d = rep.to_dict()
    assert d["kind"] == "eapopt.drift" and d["significant"] == [c.key for c in rep.significant]


def _nearest(pairs, reals, pairs0, reals0):
    """Each nominal pole's nearest among a draw's."""
    return ([min(pairs, key=lambda q: abs(q - p)) for p in pairs0], [min(reals, key=lambda q: abs(q - p)) for p in reals0])


def _draws(fit, n, seed):
    rng = np.random.default_rng(seed)
    th = np.asarray(fit.theta)
    return rng.multivariate_normal(th, np.asarray(fit.covariance)[: th.size, : th.size], size=n)


def test_delta_method_matches_a_monte_carlo_over_the_covariance(strip_drift):
    fit = strip_drift[2].fits[1]
    names, Ts = fit.parameter_names, fit.model.Ts
    q = mode_quantities(fit)
    pairs0, reals0 = _modes(_denominator(np.asarray(fit.theta), names), Ts)
    vals = {k: [] for k in ("fn", "zeta", "tau", "gain")}
    assert q["real1_tau_s"][1] < 0.1 * q["real1_tau_s"][0]          # small enough for a linearisation
    for th in _draws(fit, 1500, 3):
        pr, rr = _nearest(*_modes(_denominator(th, names), Ts), pairs0[:1], reals0[:1])
        s = np.log(pr[0]) / Ts
        vals["fn"].append(abs(s) / (2 * math.pi))
        vals["zeta"].append(-s.real / abs(s))
        vals["tau"].append(-Ts / math.log(rr[0]))
        nb = fit.orders["nb"]
        vals["gain"].append(th[:nb].sum() / (1 + th[nb: nb + fit.orders["nf"]].sum()))
    for key, mc in (("pair1_fn_hz", "fn"), ("pair1_damping", "zeta"), ("real1_tau_s", "tau")):
        assert np.std(vals[mc], ddof=1) == pytest.approx(q[key][1], rel=0.15), key
    assert np.std(vals["gain"], ddof=1) == pytest.approx(fit.identifiability.dc_gain_std, rel=0.15)
    h = fit.hysteresis
    ratios = []
    for th in _draws(fit, 150, 4):
        w = th[fit.orders["nb"] + fit.orders["nf"]:]
        ratios.append(PIOperator(h.thresholds, (1 - w.sum(), *w)).hysteresis_ratio(*h.input_range))
    assert np.std(ratios, ddof=1) == pytest.approx(h.ratio_std, rel=0.25)


def _linear_records(seed, n=1500):
    m = ea.PolynomialModel("arx", 0.01, A=[1, -1.3, 0.6], B=[0.4, 0.25], units=("V", "um"))
    u = np.random.default_rng(seed).choice([-1.0, 1.0], n)
    out = []
    for k in range(2):
        e = np.random.default_rng(1000 * seed + k).normal(0, 0.05, n)
        out.append(ea.IOData(np.arange(n) * 0.01, u, m.simulate(u, e), name=f"day{k + 1}", units=("s", "V", "um")))
    return m, out


def test_a_linear_plant_that_did_not_drift_reports_no_significant_change():
    m, recs = _linear_records(5)
    rep = ea.fit_drift(recs, structure="arx", orders=(2, 2, 0))
    assert [q.key for q in rep.quantities] == ["dc_gain", "pair1_fn_hz", "pair1_damping"]
    assert rep.quantity("dc_gain").values[0] == pytest.approx(m.dc_gain(), abs=4 * rep.quantity("dc_gain").std[0])
    assert rep.significant == () and rep.verdict().startswith("no significant drift")
    assert all(math.isfinite(c.z) for c in rep.changes)
    assert rep.quantity("dc_gain").unit == "um/V"


def test_parameter_drift_of_fits_made_elsewhere():
    _, recs = _linear_records(6)
    fits = [ea.fit(d, "arx", (2, 2, 0)) for d in recs]
    rep = ea.parameter_drift(fits, alpha=0.01)
    assert rep.names == ("day1", "day2") and rep.alpha == 0.01 and rep.fits == tuple(fits)


@pytest.mark.parametrize("change, what", [
    ({"Ts": 0.02}, "same sampling period"),
    ({"units": ("s", "V", "mm")}, "same units"),
])
def test_records_that_cannot_be_compared_are_refused_in_one_line(change, what):
    _, (a, b) = _linear_records(1, 400)
    if "Ts" in change:
        b = ea.IOData(np.arange(b.n) * change["Ts"], b.u, b.y, units=b.units, name=b.name)
    else:
        b = ea.IOData(b.t, b.u, b.y, units=change["units"], name=b.name)
    with pytest.raises(ea.IdentificationError, match=what) as exc:
        ea.fit_drift([a, b], structure="arx", orders=(2, 2, 0))
    assert "\n" not in str(exc.value)


def test_bad_drift_requests_raise_typed_errors(strip_drift):
    _, recs = _linear_records(2, 400)
    with pytest.raises(ea.IdentificationError, match="two or more"):
        ea.fit_drift(recs[:1], structure="arx", orders=(2, 2, 0))
    with pytest.raises(ea.IdentificationError, match="sequence"):
        ea.fit_drift(recs[0], structure="arx", orders=(2, 2, 0))
    with pytest.raises(ea.IdentificationError, match="AR model has neither"):
        ea.fit_drift(recs, structure="ar", orders=(2,))
    with pytest.raises(ea.IdentificationError, match="one data set"):
        ea.fit_drift(recs, validation=[None], structure="arx", orders=(2, 2, 0))
    lin = ea.fit(recs[0], "arx", (2, 2, 0))
    with pytest.raises(ea.IdentificationError, match="alpha"):
        ea.parameter_drift([lin, lin], alpha=1.5)
    with pytest.raises(ea.IdentificationError, match="Ts"):
        ea.parameter_drift([strip_drift[2].fits[0], lin])
    rec = strip(2).record(estimation_input(20.0), 3, "short")
    assert rec.Ts == TS
    with pytest.raises(ea.IdentificationError, match="Hammerstein model and the other linear"):
        ea.parameter_drift([strip_drift[2].fits[0], ea.fit(rec, "arx", (3, 3, 1))])


def test_mode_errors_of_a_linear_fit_match_a_monte_carlo_over_its_covariance():
    _, recs = _linear_records(8)
    fit = ea.fit(recs[0], "arx", (2, 2, 0))
    names, Ts = fit.parameter_names, fit.model.Ts
    q = mode_quantities(fit)
    pairs0, _ = _modes(_denominator(np.asarray(fit.theta), names), Ts)
    fn, zeta = [], []
    for th in _draws(fit, 2000, 5):
        s = np.log(_nearest(_modes(_denominator(th, names), Ts)[0], [], pairs0[:1], [])[0][0]) / Ts
        fn.append(abs(s) / (2 * math.pi))
        zeta.append(-s.real / abs(s))
    assert np.std(fn, ddof=1) == pytest.approx(q["pair1_fn_hz"][1], rel=0.1)
    assert np.std(zeta, ddof=1) == pytest.approx(q["pair1_damping"][1], rel=0.1)
