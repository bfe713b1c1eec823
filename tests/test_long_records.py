"""Long records: the Jacobian linearised chunk by chunk, and the starts searched on pieces of the record,
give the fit of the whole record at once (checked on short records with small chunk and piece sizes)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
import eapopt.identification.fitting as fitting
import eapopt.identification.pem_problem as pem_problem
from eapopt.identification import fit
from eapopt.identification.orders import parse_orders
from eapopt.identification.pem_problem import PEMProblem
from eapopt.identification.solver import Gram


def _record(n, seed, structure="oe"):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal(n))
    e = 0.1 * rng.standard_normal(n)
    if structure == "oe":
        y = lfilter([0.0, 0.5, 0.3], [1.0, -1.5, 0.7], u) + e
    else:  # armax(2, 2, 1, 1)
        y = lfilter([0.0, 0.5, 0.3], [1.0, -1.5, 0.7], u) + lfilter([1.0, -0.4], [1.0, -1.5, 0.7], e)
    return ea.IOData(t=np.arange(n) * 0.01, u=u, y=y, name=f"r{seed}")


@pytest.mark.parametrize("structure,orders,initial", [("oe", (2, 2, 1), "zero"), ("armax", (2, 2, 1, 1), "estimate"),
                                                      ("bj", (2, 1, 1, 2, 1), "estimate")])
def test_chunked_linearisation_is_the_whole_jacobians(monkeypatch, structure, orders, initial):
    exps = [_record(900, 1, "armax"), _record(700, 2, "armax")]
    o = parse_orders(structure, orders)
    prob = PEMProblem(structure, o, exps, initial)
    p = np.r_[0.1 * np.arange(1, prob.n_theta + 1) / prob.n_theta, 0.05 * np.ones(prob.n_p - prob.n_theta)]
    p = prob.project(p)[0]
    e, J = prob.evaluate(p)
    monkeypatch.setattr(pem_problem, "CHUNK_SAMPLES", 256)
    e2, G = prob.linearize(p, factor=True)
    assert isinstance(G, Gram)
    np.testing.assert_allclose(e2, e, rtol=0, atol=1e-13)
    scale = np.max(np.abs(J.T @ J))
    np.testing.assert_allclose(G.JtJ, J.T @ J, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(G.Jte, J.T @ e, rtol=0, atol=1e-12 * np.max(np.abs(J.T @ e)))
    np.testing.assert_allclose(G.R.T @ G.R, J.T @ J, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(np.linalg.svd(G.R, compute_uv=False), np.linalg.svd(J, compute_uv=False), rtol=1e-9)


def test_a_chunked_fit_is_the_whole_fit(monkeypatch):
    data = _record(3000, 3, "armax")
    opts = dict(starts=("arx", "hoarx"), n_random=0)
    ref = fit(data, "armax", (2, 2, 1, 1), **opts)
    monkeypatch.setattr(pem_problem, "CHUNK_SAMPLES", 500)
    got = fit(data, "armax", (2, 2, 1, 1), **opts)
    np.testing.assert_allclose(got.theta, ref.theta, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got.covariance, ref.covariance, rtol=1e-7, atol=1e-14)
    assert got.identifiability.jacobian_condition == pytest.approx(ref.identifiability.jacobian_condition, rel=1e-7)
    assert got.loss == pytest.approx(ref.loss, rel=1e-12) and got.solver.success


@pytest.mark.parametrize("seed", [4, 5])
def test_starts_on_pieces_reach_the_whole_records_minimum(monkeypatch, seed):
    data = [_record(5000, seed), _record(3000, seed + 10)]
    ref = fit(data, "oe", (2, 2, 1))
    monkeypatch.setattr(fitting, "MULTISTART_SAMPLES", 2000)
    got = fit(data, "oe", (2, 2, 1))
    assert [c.start for c in got.candidates] == [c.start for c in ref.candidates]
    np.testing.assert_allclose(got.theta, ref.theta, rtol=1e-8, atol=1e-12)
    assert got.loss == pytest.approx(ref.loss, rel=1e-12) and got.ok == ref.ok
    np.testing.assert_allclose(got.model.F, [1.0, -1.5, 0.7], atol=0.02)


def test_pieces_are_evenly_spaced_and_proportional():
    exps = [_record(9000, 1), _record(3000, 2)]
    pieces = fitting._pieces(exps, 2400)
    assert [p.n for p in pieces] == [450] * 4 + [150] * 4
    assert pieces[0].t[0] == 0 and pieces[3].t[-1] == exps[0].t[-1] and pieces[4].name.startswith("r2[0:")
    np.testing.assert_array_equal(pieces[1].y, exps[0].y[2850:3300])


def test_a_record_whose_pieces_cannot_be_fitted_is_searched_whole(monkeypatch):
    """A step test: the input is constant on most pieces; the starts are then searched on the whole record."""
    rng = np.random.default_rng(8)
    u = np.r_[np.zeros(3000), np.ones(500), np.zeros(500), -np.ones(500), np.zeros(3500)] + 0.0
    y = lfilter([0.0, 0.5, 0.3], [1.0, -1.5, 0.7], u) + 0.01 * rng.standard_normal(u.size)
    data = ea.IOData(t=np.arange(u.size) * 0.01, u=u, y=y)
    opts = dict(starts=("arx", "lower"), n_random=0, check_excitation=False)
    ref = fit(data, "oe", (2, 2, 1), **opts)
    monkeypatch.setattr(fitting, "MULTISTART_SAMPLES", 1200)
    got = fit(data, "oe", (2, 2, 1), **opts)
    np.testing.assert_allclose(got.theta, ref.theta, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("n,offset", [(7, 0.0), (1200, 0.0), (5000, 20.0)])
def test_the_equilibriums_normal_equations_are_those_of_the_fir_regressor(n, offset):
    """The operating point's FIR normal equations from lagged products equal ``X'X`` and ``X'y`` of the
    regressor itself, about the origin and on absolute data (a held input with a level)."""
    from eapopt.identification.operating_point import FIR_SAMPLES, _fir_normal_equations

    rng = np.random.default_rng(n)
    u = offset + np.repeat(np.sign(rng.standard_normal(n // 5 + 1)), 5)[:n]
    y = lfilter([0.0, 0.5, 0.3], [1.0, -1.5, 0.7], u) + 0.1 * rng.standard_normal(n) + 3.0
    L = max(1, min(FIR_SAMPLES, n // 4))
    X = np.column_stack([u[L - i: n - i] for i in range(L)] + [np.ones(n - L)])
    H, g = _fir_normal_equations(u, y, L)
    np.testing.assert_allclose(H, X.T @ X, rtol=0, atol=1e-13 * np.max(np.abs(X.T @ X)))
    np.testing.assert_allclose(g, X.T @ y[L:], rtol=0, atol=1e-13 * np.max(np.abs(X.T @ y[L:])))


def test_a_solve_from_its_own_minimum_stops_at_the_first_rejected_step():
    """At a minimum to working precision the step's predicted decrease is below the cost's rounding: the
    search ends there, converged, at the same point, instead of raising the damping to its limit."""
    data = _record(20_000, 6)
    prob = PEMProblem("oe", parse_orders("oe", (2, 2, 1)), [data], "zero")
    first = prob.solve(np.array([0.4, 0.2, -1.4, 0.6]), 200)
    again = prob.solve(first.p, 200)
    assert first.success and again.success and again.status == "converged"
    assert again.n_evals <= 3 and again.iterations <= 1
    np.testing.assert_allclose(again.p, first.p, rtol=1e-12, atol=0)
    assert again.cost <= first.cost
    np.testing.assert_allclose(first.p, [0.5, 0.3, -1.5, 0.7], atol=0.01)
