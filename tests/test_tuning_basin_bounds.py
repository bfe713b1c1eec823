"""The basin search's bounded scoring: the lower bounds of the settling time from a prefix of
the record (:meth:`eapopt.tuning.screen.Screen.settling_lower_bounds`), the scores that use them
(``basin._scores`` with a bound) and the evolution that passes its parents' values
(:func:`eapopt.tuning.basin.evolve` ``bounded``): each checked against the unbounded path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_tuning_structures import _problem, _zoh

from eapopt.tuning import basin, make_tuning_problem
from eapopt.tuning.screen import Screen
from eapopt.tuning.tuning_problem import VARIABLES

RESONANCES = [  # (f0 Hz, zeta, gain, Ts): a light mode, the sign and the rate varied
    (150.0, 0.05, 1.0, 1e-4),
    (60.0, 0.03, -2.0, 2e-4),
]


def _tp(tmp_path, case):
    f0, zeta, gain, Ts = case
    w = 2 * math.pi * f0
    m = _zoh([gain * w * w], [1.0, 2 * zeta * w, w * w], Ts, name="mode")
    prob = _problem(tmp_path, m, u=(-2.0, 2.0), step=0.5, duration=1000 * Ts, pm=45.0,
                    bounds={"Tf": [0.0, 20 * Ts]})
    return make_tuning_problem(prob, structure="pidf")


def _designs(tp, n, seed):
    """``n`` designs log-uniform over the free variables' upper three decades (a few settle)."""
    rng = np.random.default_rng(seed)
    G = np.tile([tp.bounds[k][0] for k in VARIABLES], (n, 1))
    for k in tp.free:
        hi = tp.bounds[k][1]
        G[:, VARIABLES.index(k)] = np.sign(hi) * abs(hi) * 10.0 ** rng.uniform(-4.0, 0.0, n)
    return G


def _around(tp, screen, n, seed):
    """The best design of :func:`_designs` that passes the prefilter and settles, then ``n``
    designs around it (each free variable by a factor of up to 3 either way)."""
    G = _designs(tp, 300, seed)
    v = basin._scores(screen, G)
    centre = G[int(np.argmin(v))]
    assert math.isfinite(v.min())
    rng = np.random.default_rng(seed + 1)
    out = np.tile(centre, (n, 1))
    for k in tp.free:
        j = VARIABLES.index(k)
        out[:, j] = np.minimum(centre[j] * 3.0 ** rng.uniform(-1.0, 1.0, n), tp.bounds[k][1])
    return out


@pytest.mark.parametrize("case", RESONANCES)
def test_prefix_bounds_never_exceed_the_values_and_are_the_settling_time_over_the_whole_record(tmp_path, case):
    """Over any prefix the bound is at most the exact value (each with or without the
    tie-breaker), grows with the prefix, and over the whole record is the value of every
    design that settles (with the tie-breaker: within its rounding allowance)."""
    tp = _tp(tmp_path, case)
    screen = Screen(tp)
    G = _designs(tp, 300, 1)
    exact = screen.batch_values(G, short=False, tiebreak=False)
    fine = screen.batch_values(G, short=False, tiebreak=True)
    assert 5 <= np.isfinite(exact).sum() < len(G)
    n = tp.scenarios[0].n
    prev = np.zeros(len(G))
    for H in (8, 32, 128, n):
        lb = screen.settling_lower_bounds(G, H)
        lb_fine = screen.settling_lower_bounds(G, H, tiebreak=True)
        assert np.all(lb <= exact) and np.all(lb <= lb_fine) and np.all(lb_fine <= fine)
        assert np.all(lb >= prev)
        prev = lb
    settled = np.isfinite(exact)
    np.testing.assert_array_equal(prev[settled], exact[settled])
    np.testing.assert_allclose(lb_fine[settled], fine[settled], rtol=0, atol=1e-8 * tp.base.Ts)
    assert np.any(lb_fine[settled] > exact[settled])  # the tie-breaker's part is bounded too
    short = screen.settling_lower_bounds(G, 32)
    assert np.any(short[settled] > 0) and np.any(short[settled] < exact[settled])


@pytest.mark.parametrize("case", RESONANCES)
def test_bounded_scores_agree_with_the_unbounded_ones_at_or_below_the_bound(tmp_path, case):
    """With a bound per row, every row scoring at or below it scores exactly as without one
    (prefiltered: inf where the frequency conditions fail), and every other row scores above
    it; the prefix is used and rejects rows before their whole simulation."""
    tp = _tp(tmp_path, case)
    G = _around(tp, Screen(tp), 200, 2)
    ref = basin._scores(Screen(tp), G)
    fin = ref[np.isfinite(ref)]
    assert fin.size >= 5
    bound = np.where(np.arange(len(G)) % 3 == 0, math.inf, float(np.median(fin)))
    assert 0 < basin._prefix(tp, bound) < tp.scenarios[0].n
    screen = Screen(tp)
    got = basin._scores(screen, G, bound=bound)
    low = (ref <= bound) | (got <= bound)
    np.testing.assert_array_equal(got[low], ref[low])
    assert np.all(got[~low] > bound[~low])
    simulated = {key[2] for key in screen._values}
    assert any(tuple(row) not in simulated for row in G.tolist())  # some rows never simulated whole


def test_a_bounded_evolution_is_the_unbounded_one():
    """:func:`basin.evolve` with ``bounded``: a score that returns anything above the parent's
    value for the trials it proves worse gives the same population and values as the exact
    score."""
    def rastrigin(X):
        return 10 * X.shape[1] + np.sum(X * X - 10 * np.cos(2 * np.pi * X), axis=1)

    def bounded(X, parents):
        v = rastrigin(X)
        return v if parents is None else np.where(v > parents, v + 1e3, v)

    box = np.array([[-5.0, 5.0]] * 3)
    Z0 = np.random.default_rng(4).uniform(-5, 5, (24, 3))
    Z1, v1 = basin.evolve(rastrigin, Z0, box, 20, np.random.default_rng(5))
    Z2, v2 = basin.evolve(bounded, Z0, box, 20, np.random.default_rng(5), bounded=True)
    np.testing.assert_array_equal(Z1, Z2)
    np.testing.assert_array_equal(v1, v2)
    assert v1.mean() < 0.5 * rastrigin(Z0).mean()  # the population moved


def test_the_basin_search_is_the_one_with_unbounded_scores(tmp_path, monkeypatch):
    """The basin search with the bounded scores returns what it returns when every trial is
    scored exactly."""
    tp = _tp(tmp_path, RESONANCES[0])
    screen = Screen(tp)
    G = _around(tp, screen, 100, 3)
    v = basin._scores(screen, G)
    centres = [dict(zip(VARIABLES, G[i])) for i in np.argsort(v)[:3] if math.isfinite(v[i])]
    centres = [g for g in centres if screen.margins_ok(g)]
    assert centres
    got = basin.basin_search(Screen(tp), centres, generations=8)
    exact = basin._scores
    monkeypatch.setattr(basin, "_scores", lambda s, X, tiebreak=True, **_bound: exact(s, X, tiebreak))
    assert got and got == basin.basin_search(Screen(tp), centres, generations=8)
