"""The numerical helpers that replace scipy.signal and scipy.stats on the fit path, against them."""

import math

import numpy as np
import pytest
import scipy.signal as ss
import scipy.stats as st

from eapopt._util.filtering import LONG_RECORD, lfilter
from eapopt._util.quantiles import chi2_quantile, normal_quantile
from eapopt._util.spectra import cosine_window, cross_spectral_density

_POLES20 = 0.9 * np.exp(1j * np.linspace(0.1, 3.0, 10))
_ORDER20 = np.poly(np.r_[_POLES20, _POLES20.conj()]).real  # above the first function's order 16

FILTERS = [
    ([1.0], [1.0, -1.5, 0.7]),
    ([0.0, 0.5, 0.3], [1.0, -1.5, 0.7]),
    ([2.0, 1.0], [2.0]),
    ([1.0, 0.2, 0.1, 0.3], [1.0, -2.5, 2.1, -0.59]),
    ([0.0, 0.0, 1.0], [1.0, 0.5, 0.0, 0.0]),
    ([0.3, -0.1], [2.0, -1.0]),  # a[0] != 1
    ([1.0], [1.0, -1.001]),  # unstable: the recursion, not a truncated response
    ([1.0, 0.5], np.poly(0.97 * np.exp(1j * np.linspace(0.2, 2.8, 3))).real),  # order 3 after a real part
    ([0.5, 0.2], _ORDER20),
]


@pytest.mark.parametrize("b,a", FILTERS)
def test_lfilter_matches_scipy(b, a):
    x = np.random.default_rng(3).standard_normal(3000)
    ref = ss.lfilter(b, a, x)
    np.testing.assert_allclose(lfilter(b, a, x), ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


@pytest.mark.parametrize("n", [1, 999, 1000, 1001, 2500])
def test_lfilter_across_block_boundaries(n):
    x = np.random.default_rng(6).standard_normal(n)
    ref = ss.lfilter([0.2, 0.1], [1.0, -1.8, 0.85], x)
    np.testing.assert_allclose(lfilter([0.2, 0.1], [1.0, -1.8, 0.85], x), ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


def test_lfilter_recursion_is_the_banded_solve_to_the_bit():
    """Up to order 16 the recursion subtracts the terms in the order of LAPACK's banded solve, so the result
    is ``dtbtrs``'s exactly; interpreted (no compiler) and compiled functions agree to the bit."""
    from scipy.linalg.lapack import dtbtrs

    from eapopt._util import filtering

    x = np.random.default_rng(7).standard_normal(2500)
    for a in ([1.0, -1.5, 0.7], [1.0, -2.5, 2.1, -0.59], np.r_[1.0, 0.05 * np.arange(1, 12)]):
        a = np.asarray(a, float)
        band = np.repeat(a[:, None], x.size, axis=1)
        ref, info = dtbtrs(band, x.copy()[:, None], uplo="L")
        assert info == 0
        np.testing.assert_array_equal(lfilter([1.0], a, x), ref[:, 0])
        n = a.size - 1
        np.testing.assert_array_equal(filtering._recursion(n, False)(a[1:], x[:, None])[:, 0], ref[:, 0])


def test_lfilter_honours_eapopt_jit(monkeypatch):
    from eapopt._util import filtering

    monkeypatch.setenv("EAPOPT_JIT", "0")
    rec = filtering._Recursion(4, True)
    assert not rec.compiled
    x = np.random.default_rng(9).standard_normal((1200, 1))
    np.testing.assert_array_equal(rec(np.array([-1.5, 0.7]), x), filtering._recursion(4, True)(np.array([-1.5, 0.7]), x))


def test_lfilter_overflow_gives_inf_as_the_recursion_does():
    """A missing coefficient of the shared function multiplies the overflowed output by zero (nan): the output
    is then recomputed at its own order, as scipy has it."""
    x = np.full(3000, 1e300)
    ref = ss.lfilter([1.0], [1.0, -2.5], x)
    y = lfilter([1.0], [1.0, -2.5], x)
    assert np.isinf(y).any() and not np.isnan(y).any()
    np.testing.assert_array_equal(y, ref)


def test_lfilter_axis_and_long_records():
    rng = np.random.default_rng(4)
    X = rng.standard_normal((400, 3))
    np.testing.assert_allclose(lfilter([1.0, 0.5], [1.0, -0.9], X, axis=0), ss.lfilter([1.0, 0.5], [1.0, -0.9], X, axis=0),
                               atol=1e-12)
    np.testing.assert_allclose(lfilter([1.0], [1.0, -0.9], X.T, axis=1), ss.lfilter([1.0], [1.0, -0.9], X.T, axis=1),
                               atol=1e-12)
    x = rng.standard_normal(LONG_RECORD)
    np.testing.assert_allclose(lfilter([0.0, 0.5, 0.3], [1.0, -1.5, 0.7], x),
                               ss.lfilter([0.0, 0.5, 0.3], [1.0, -1.5, 0.7], x), atol=1e-11)
    with pytest.raises(ValueError, match="a\\[0\\]"):
        lfilter([1.0], [0.0, 1.0], x[:10])
    X = rng.standard_normal((1500, 4))  # several columns, each from rest
    np.testing.assert_allclose(lfilter([1.0], [1.0, -1.2, 0.5], X, axis=0),
                               ss.lfilter([1.0], [1.0, -1.2, 0.5], X, axis=0), atol=1e-12)


def test_normal_equations_solve_matches_scipy_and_falls_back_when_singular():
    from scipy.linalg import cho_solve, cholesky

    from eapopt.identification.linear import _solve_normal

    rng = np.random.default_rng(8)
    Phi = rng.standard_normal((400, 12)) @ np.diag(np.logspace(0, 3, 12))
    R, r = Phi.T @ Phi, Phi.T @ rng.standard_normal(400)
    np.testing.assert_allclose(_solve_normal(R, r), cho_solve((cholesky(R, lower=True), True), r), rtol=1e-12)
    S = np.ones((3, 3))  # rank one: the minimum-norm solution
    np.testing.assert_allclose(_solve_normal(S, np.full(3, 3.0)), np.ones(3), rtol=1e-12)


@pytest.mark.parametrize("n", [255, 256, 1000])
@pytest.mark.parametrize("name", ["hann", "blackmanharris"])
def test_cosine_window_is_scipys_periodic_window(name, n):
    np.testing.assert_allclose(cosine_window(name, n), ss.get_window(name, n), atol=1e-14)


@pytest.mark.parametrize("m", [511, 512, 2048])
def test_welch_estimates_match_scipy(m):
    rng = np.random.default_rng(5)
    x = rng.standard_normal(7500) + 3.0
    y = np.convolve(x, [1.0, 0.5, 0.2])[:7500] + 0.1 * rng.standard_normal(7500)
    kw = dict(fs=250.0, window="hann", nperseg=m, noverlap=m // 2, detrend="constant")
    f, pxx = ss.welch(x, **kw)
    _, pxy = ss.csd(x, y, **kw)
    f2, qxx = cross_spectral_density(x, x, 250.0, m, m // 2)
    _, qxy = cross_spectral_density(x, y, 250.0, m, m // 2)
    np.testing.assert_array_equal(f, f2)
    np.testing.assert_allclose(qxx.real, pxx, rtol=1e-12, atol=1e-14 * pxx.max())
    np.testing.assert_allclose(qxy, pxy, rtol=1e-12, atol=1e-14 * np.abs(pxy).max())


@pytest.mark.parametrize("q", [1e-100, 1e-10, 0.001, 0.01, 0.3, 0.5, 0.95, 0.99, 0.99999, 1 - 1e-10])
@pytest.mark.parametrize("dof", [0.1, 1, 2, 9, 25.5, 300, 5000, 1e5])
def test_quantiles_match_scipy_stats(q, dof):
    assert chi2_quantile(q, dof) == pytest.approx(st.chi2.ppf(q, dof), rel=1e-12)
    assert normal_quantile(q) == pytest.approx(st.norm.ppf(q), rel=1e-13, abs=1e-15)


@pytest.mark.parametrize("bad", [(0.0, 3), (1.0, 3), (1e-200, 3), (0.5, 0), (0.5, -1), (0.5, float("inf"))])
def test_quantiles_refuse_outside_their_domain(bad):
    with pytest.raises(ValueError):
        chi2_quantile(*bad)


def _rosenbrock(x):
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))


@pytest.mark.parametrize("box, start", [
    ([(-2.0, 2.0)] * 4, [-1.2, 1.0, -0.5, 0.3]),          # interior minimum at (1, 1, 1, 1)
    ([(-2.0, 0.5), (-2.0, 2.0), (-2.0, 2.0)], [0.0, 0.0, 0.0]),  # the first bound active
])
def test_minimize_in_box_matches_scipy_lbfgsb(box, start):
    from scipy.optimize import minimize

    from eapopt._util.box_minimize import minimize_in_box

    ours = minimize_in_box(_rosenbrock, start, box, max_iter=500, tol=1e-8)
    ref = minimize(_rosenbrock, start, method="L-BFGS-B", bounds=box, options={"maxiter": 5000, "ftol": 1e-15, "gtol": 1e-12})
    assert ours.converged
    assert ours.fun <= ref.fun + 1e-8
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-3)
    lo, hi = np.array(box).T
    assert np.all(ours.x >= lo) and np.all(ours.x <= hi)


def test_minimize_in_box_never_returns_worse_than_its_start():
    from eapopt._util.box_minimize import minimize_in_box

    def nasty(x):
        return math.inf if x[0] > 0.1 else float((x[0] - 1.0) ** 2)

    res = minimize_in_box(nasty, [0.0], [(-1.0, 1.0)])
    assert res.fun <= 1.0 and res.x[0] <= 0.1 and math.isfinite(res.fun)
