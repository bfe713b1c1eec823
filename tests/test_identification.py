"""Identification: orders, least squares, PEM truth recovery, residual tests, bad input."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt._util.files import json_safe
from eapopt.errors import DataError, IdentificationError
from eapopt.identification import FitResult, arx_ls, arx_regressors, fit, parse_orders, persistent_excitation_order
from eapopt.identification.pem import reflect_poly, stable_poly
from eapopt.models.polynomial import PolynomialModel

TS = 0.01


def _data(A, B, C=(1.0,), D=(1.0,), F=(1.0,), nk=1, n=2000, seed=0, sigma=0.3, name="sim"):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal(n))  # random binary input
    e = sigma * rng.standard_normal(n)
    num = np.r_[np.zeros(nk), B]
    y = lfilter(num, np.convolve(A, F), u) + lfilter(C, np.convolve(A, D), e)
    t = np.arange(n) * TS
    return ea.IOData(t=t, u=u, y=y, name=f"{name}{seed}")


ARMAX2 = dict(A=[1, -1.5, 0.7], B=[1.0, 0.5], C=[1, -1.0, 0.2], nk=1)


# ------------------------------------------------------------------ orders
def test_orders_forms_and_errors():
    assert parse_orders("armax", (3, 3, 3, 0)) == dict(na=3, nb=3, nc=3, nd=0, nf=0, nk=0)
    assert parse_orders("oe", {"nb": 2, "nf": 2, "nk": 1})["nf"] == 2
    assert parse_orders("bj", (2, 1, 1, 2, 1))["nd"] == 1
    with pytest.raises(IdentificationError, match=r"oe orders are \(nb, nf, nk\)"):
        parse_orders("oe", (3, 3, 3, 0))  # an ARMAX tuple is not guessed
    with pytest.raises(IdentificationError, match="armax orders are"):
        parse_orders("armax", {"na": 1, "nb": 1})
    with pytest.raises(IdentificationError, match="non-negative"):
        parse_orders("arx", (2, -1, 0))
    with pytest.raises(IdentificationError, match="nb must be >= 1"):
        parse_orders("arx", (2, 0, 0))
    with pytest.raises(IdentificationError, match="unknown model structure"):
        parse_orders("narx", (1, 1, 1))


def test_stability_helpers():
    assert stable_poly([1, -1.5, 0.7]) and not stable_poly([1, -2.5, 1.2])
    r = reflect_poly([1, -2.5, 1.0])  # roots 2 and 0.5
    assert stable_poly(r)
    assert np.allclose(sorted(np.abs(np.roots(r))), [0.5, 0.5], atol=1e-3)


# ------------------------------------------------------------- least squares
@pytest.mark.parametrize("initial", ["zero", "estimate"])
def test_arx_equals_lstsq(initial):
    d = _data(**ARMAX2, seed=3)
    na, nb, nk = 2, 2, 1
    # independent regression matrix
    y, u, N = d.y, d.u, d.n
    rows = range(N) if initial == "zero" else range(max(na, nk + nb - 1), N)
    yp = lambda k: y[k] if k >= 0 else 0.0  # noqa: E731
    up = lambda k: u[k] if k >= 0 else 0.0  # noqa: E731
    Phi = np.array([[-yp(t - 1), -yp(t - 2), up(t - 1), up(t - 2)] for t in rows])
    ref = np.linalg.lstsq(Phi, y[list(rows)], rcond=None)[0]
    P, tgt = arx_regressors(y, u, na, nb, nk, initial)
    assert np.allclose(P, Phi) and np.allclose(tgt, y[list(rows)])
    assert np.allclose(arx_ls([d], na, nb, nk, initial), ref, rtol=1e-12, atol=1e-12)
    r = fit(d, "arx", (na, nb, nk), initial=initial)
    assert np.allclose(r.theta, ref, rtol=1e-10, atol=1e-12)
    assert r.solver.success and r.n_parameters == 4 + (0 if initial == "zero" else 2)
    if initial == "zero":
        assert math.isclose(r.loss, np.mean((y - Phi @ ref) ** 2), rel_tol=1e-10)


def test_ar_fit():
    rng = np.random.default_rng(1)
    e = rng.standard_normal(3000)
    y = lfilter([1], [1, -0.8, 0.3], e)
    d = ea.IOData(t=np.arange(3000) * 0.1, u=np.zeros(3000), y=y)
    r = fit(d, "ar", (2,))
    assert np.all(np.abs(r.theta - [-0.8, 0.3]) < 3 * r.std_errors + 1e-12)


# ------------------------------------------------------------ truth recovery
def _within(r, truth, k=3.0):
    z = np.abs(r.theta - truth) / r.std_errors
    return bool(np.all(z < k)), z


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_armax_truth_recovery(seed):
    d = _data(**ARMAX2, seed=seed)
    r = fit(d, "armax", (2, 2, 2, 1))
    ok, z = _within(r, np.r_[-1.5, 0.7, 1.0, 0.5, -1.0, 0.2])
    assert ok, z
    assert r.solver.success and r.residuals.passed
    assert stable_poly(r.model.C)


@pytest.mark.parametrize("seed", [0, 1])
def test_oe_truth_recovery(seed):
    d = _data(A=[1], B=[1.0, 0.5], F=[1, -1.5, 0.7], nk=1, seed=seed, sigma=0.5)
    r = fit(d, "oe", (2, 2, 1))
    ok, z = _within(r, np.r_[1.0, 0.5, -1.5, 0.7])
    assert ok, z
    assert stable_poly(r.model.F)


@pytest.mark.parametrize("seed", [0, 1])
def test_bj_truth_recovery(seed):
    d = _data(A=[1], B=[1.0, 0.5], F=[1, -1.5, 0.7], C=[1, 0.5], D=[1, -0.8], nk=1, seed=seed, n=3000)
    r = fit(d, "bj", (2, 1, 1, 2, 1))
    ok, z = _within(r, np.r_[1.0, 0.5, 0.5, -0.8, -1.5, 0.7])
    assert ok, z
    assert r.parameter_names == ("b0", "b1", "c1", "d1", "f1", "f2")


def test_direct_feedthrough_nk0():
    d = _data(A=[1, -1.2, 0.5], B=[0.8, -0.3], C=[1, 0.4], nk=0, seed=4)
    r = fit(d, "armax", (2, 2, 1, 0))
    assert r.model.nk == 0 and r.model.has_feedthrough
    ok, z = _within(r, np.r_[-1.2, 0.5, 0.8, -0.3, 0.4])
    assert ok, z


def _mc_spread_over_std_error(seeds, n):
    """Monte-Carlo std of theta over seeds divided by the mean asymptotic std error."""
    ths, sds = [], []
    for seed in seeds:
        r = fit(_data(**ARMAX2, seed=seed, n=n), "armax", (2, 2, 2, 1), n_random=0, starts=("arx",))
        ths.append(r.theta)
        sds.append(r.std_errors)
    return np.std(ths, axis=0, ddof=1) / np.mean(sds, axis=0)


def test_covariance_vs_monte_carlo_small():
    """Asymptotic std errors vs the spread over seeds (fast variant: 12 seeds)."""
    ratio = _mc_spread_over_std_error(range(100, 112), n=1500)
    assert abs(np.mean(ratio) - 1) < 0.3, ratio


@pytest.mark.slow
def test_covariance_vs_monte_carlo():
    ratio = _mc_spread_over_std_error(range(1000, 1080), n=2000)
    assert np.all(np.abs(ratio - 1) < 0.3), ratio


# ------------------------------------------------------------- options
def test_initial_estimate_and_joint_experiments():
    d1 = _data(**ARMAX2, seed=7, n=800)
    d2 = _data(**ARMAX2, seed=8, n=800)
    rz = fit([d1, d2], "armax", (2, 2, 2, 1))
    re = fit([d1, d2], "armax", (2, 2, 2, 1), initial="estimate")
    assert re.n_samples == 1600 and re.n_parameters == rz.n_parameters + 2 * 2
    assert re.loss <= rz.loss * (1 + 1e-9)
    ok, z = _within(re, np.r_[-1.5, 0.7, 1.0, 0.5, -1.0, 0.2])
    assert ok, z


def test_offsets_and_focus_simulation():
    d = _data(**ARMAX2, seed=9)
    shifted = d.replace(u=d.u + 2.0, y=d.y + 5.0)
    r = fit(shifted, "armax", (2, 2, 2, 1), offsets="mean")
    assert r.offsets[0][0] == pytest.approx(2.0 + d.u.mean())
    rs = fit(d, "armax", (2, 2, 2, 1), focus="simulation")
    rp = fit(d, "armax", (2, 2, 2, 1))
    assert rs.focus == "simulation"
    assert rs.fit_percent >= rp.fit_percent - 1e-6  # output-error weighting fits the simulation best
    assert rs.loss >= rp.loss * (1 - 1e-9)


def test_bounds_and_dc_gain_prior():
    d = _data(**ARMAX2, seed=10, n=1500)
    rb = fit(d, "armax", (2, 2, 2, 1), bounds={"b0": (None, 0.9)})
    assert rb.theta[rb.parameter_names.index("b0")] <= 0.9 + 1e-12
    free = fit(d, "armax", (2, 2, 2, 1))
    g_free = free.model.dc_gain()
    rp = fit(d, "armax", (2, 2, 2, 1), dc_gain_prior=(g_free * 1.2, 1e-4 * abs(g_free)))
    assert abs(rp.model.dc_gain() - 1.2 * g_free) < 0.05 * abs(g_free)
    with pytest.raises(IdentificationError, match="unknown parameter"):
        fit(d, "armax", (2, 2, 2, 1), bounds={"zz": (0, 1)})


def test_result_is_frozen_serialisable_and_summarised():
    d = _data(**ARMAX2, seed=11)
    v = _data(**ARMAX2, seed=12, n=1000, name="val")
    r = fit(d, "armax", (2, 2, 2, 1), validation=v)
    assert isinstance(r, FitResult)
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'loss'"):
        r.loss = 0.0  # frozen
    with pytest.raises(ValueError, match="read-only"):
        r.theta[0] = 1.0  # read-only
    s = json.dumps(json_safe(r.to_dict()))
    assert "std_errors" in s and "candidates" in s
    back = json.loads(s)
    assert back["loss"] == r.loss and back["theta"] == [float(v) for v in r.theta]
    assert list(back["std_errors"]) == list(r.parameter_names) == ["a1", "a2", "b0", "b1", "c1", "c2"]
    assert back["std_errors"]["b0"] == r.std_error("b0") > 0
    assert [c["start"] for c in back["candidates"]] == [c.start for c in r.candidates]
    text = r.summary()
    # coefficients with at least 6 significant digits
    a1 = r.theta[0]
    assert f"{a1:.6g}" in text  # 6 significant digits
    assert "DC gain" in text and "Residual analysis" in text and "Validation val12" in text
    assert r.validation[0].simulation_fit > 50
    assert r.identifiability.dc_gain == pytest.approx(r.model.dc_gain())
    assert np.isfinite(r.identifiability.dc_gain_std) and r.identifiability.dc_gain_std > 0
    assert len(r.identifiability.pole_std) == 2
    assert r.aic < r.bic and r.fpe > r.loss


# ------------------------------------------------------------- residual tests
def test_residual_tests_reject_wrong_order():
    d = _data(**ARMAX2, seed=13, n=3000)
    good = fit(d, "armax", (2, 2, 2, 1))
    bad = fit(d, "arx", (1, 1, 1))
    assert good.residuals.passed
    assert not bad.residuals.passed
    assert not bad.residuals.auto_pass
    assert "FAIL" in bad.residuals.verdict


def check_selection(r):
    """The selected candidate is the returned fit; one chosen above the lowest loss is said so."""
    sel = [c for c in r.candidates if c.selected]
    assert len(sel) == 1
    assert sel[0].loss == pytest.approx(r.loss, rel=1e-12)
    assert np.array_equal(sel[0].theta, r.theta)
    lowest = min(c.loss for c in r.candidates)
    said = [w for w in r.warnings if w.startswith("selected minimum")]
    if r.loss > lowest * (1 + 1e-9):
        assert len(said) == 1 and f"selected minimum ({sel[0].start}) has a loss" in said[0]
        assert f"{100 * (r.loss / lowest - 1):.3g} % above the lowest" in said[0]
    else:
        assert said == []
    return sel[0]


def test_multistart_reports_candidates():
    d = _data(**ARMAX2, seed=14)
    r = fit(d, "armax", (2, 2, 2, 1))
    assert len(r.candidates) >= 4
    # the default ARMAX starts, then the random perturbations of the best minimum
    # (2000 samples x 6 parameters: cheap, so random_restarts gives 8 random restarts)
    assert [c.start for c in r.candidates] == ["hoarx", "lower(+0.9)", "lower(-0.9)", "regarx", "sm"] + [
        f"random{k}" for k in range(1, 9)]
    assert sum(c.selected for c in r.candidates) == 1
    assert isinstance(r.starts_disagree, bool)
    # a well-posed problem: every start reaches the same minimum, the lowest loss is selected
    assert r.starts_disagree is False and r.selection == "lowest loss" and r.warnings == ()
    assert r.agreement == "all 13 starts reached one minimum (losses agree to 1e-07)"
    assert r.alternatives == () and r.ok and r.flags == ()
    assert all(c.minimum == 0 and c.kept and c.lr < 1e-6 for c in r.candidates)
    assert "Alternatives: none" in r.summary() and "verdict: ok" in r.summary()
    losses = [c.loss for c in r.candidates]
    assert max(losses) <= min(losses) * (1 + 1e-9)
    assert r.loss == pytest.approx(min(losses), rel=1e-12)
    check_selection(r)


# ------------------------------------------------------------- bad input
def test_too_few_samples():
    d = _data(**ARMAX2, seed=0, n=25)
    with pytest.raises(IdentificationError, match="need at least .* samples"):
        fit(d, "armax", (4, 4, 4, 1))


def test_nk_too_large():
    d = _data(**ARMAX2, seed=0, n=200)
    with pytest.raises(IdentificationError, match="nk=500 leaves no usable samples"):
        fit(d, "arx", (1, 1, 500))


def test_not_persistently_exciting():
    n = 2000
    t = np.arange(n) * TS
    u = np.sin(2 * np.pi * 1.0 * t)
    y = lfilter([0, 1, 0.5], [1, -1.5, 0.7], u) + 0.01 * np.random.default_rng(0).standard_normal(n)
    d = ea.IOData(t=t, u=u, y=y)
    assert persistent_excitation_order(u, 6) == 2
    with pytest.raises(IdentificationError, match="persistently exciting of order 4"):
        fit(d, "armax", (2, 2, 2, 1))
    with pytest.raises(IdentificationError, match="constant"):
        fit(d.replace(u=np.ones(n)), "arx", (1, 1, 1))


def test_iteration_limit_returns_best_point():
    d = _data(**ARMAX2, seed=15)
    r = fit(d, "armax", (2, 2, 2, 1), max_iter=1, n_random=0, starts=("arx",))
    assert r.solver.success is False
    assert "iteration limit" in r.solver.message
    assert np.all(np.isfinite(r.theta)) and np.isfinite(r.loss)
    assert any("did not converge" in w for w in r.warnings)


def test_unstable_initial_guess():
    d = _data(**ARMAX2, seed=16)
    bad = PolynomialModel("armax", TS, A=[1, -1.5, 0.7], B=[1, 0.5], C=[1, -2.5, 1.0], nk=1)
    with pytest.raises(IdentificationError, match="unstable: C has a root"):
        fit(d, "armax", (2, 2, 2, 1), starts=(bad,))
    wrong = PolynomialModel("oe", TS, B=[1, 0.5], F=[1, -1.5, 0.7], nk=1)
    with pytest.raises(IdentificationError, match="initial model is OE"):
        fit(d, "armax", (2, 2, 2, 1), starts=(wrong,))
    with pytest.raises(IdentificationError, match="initial theta has 3 values"):
        fit(d, "armax", (2, 2, 2, 1), starts=(np.zeros(3),))


def test_bad_options():
    d = _data(**ARMAX2, seed=17, n=500)
    for kw, msg in ((dict(focus="x"), "unknown focus"), (dict(initial="x"), "unknown initial"),
                    (dict(offsets="x"), "unknown offsets"), (dict(max_iter=0), "max_iter"),
                    (dict(starts=("nope",)), "unknown start")):
        with pytest.raises(IdentificationError, match=msg):
            fit(d, "armax", (2, 2, 2, 1), **kw)


def test_default_data_path_missing():
    from eapopt.identification import default_data_path

    with pytest.raises(DataError, match="not found"):
        default_data_path("no_such_file.csv")
