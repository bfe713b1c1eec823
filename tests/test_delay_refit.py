"""``nk = "auto"``: a delay is "determined" only on the minima the full fit reaches.

The sweep's cheap fits (two starts, no random restarts) stop in worse local minima than the full
fit on an integrating stage ``K / (s (tau s + 1))`` (ZOH, white sensor noise, an offset and a
biased drive): taken from them, the verdict called a wrong delay "determined".  Checked here
against explicit fits at every delay of the sweep, with the same options.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

import eapopt as ea

TS, K, TAU = 1e-3, 25.0, 0.015
OPTIONS = dict(offsets="mean", initial="estimate")


def _stage(dead: int) -> ea.PolynomialModel:
    """The exact ZOH model of ``K / (s (tau s + 1))`` with ``dead`` samples of delay (``nk = dead + 1``)."""
    b, a, _ = cont2discrete(([K], [TAU, 1.0, 0.0]), TS, "zoh")
    return ea.PolynomialModel("oe", TS, B=np.ravel(b)[1:], F=np.ravel(a), nk=dead + 1)


def _record(dead: int, seed: int, n=8000, sigma=0.02, hold=8) -> ea.IOData:
    """A PRBS record of +-1 V about a 0.4 V bias, the output logged with a 3.2 mm offset."""
    rng = np.random.default_rng(seed)
    du = np.repeat(np.sign(rng.standard_normal(n // hold + 1)), hold)[:n]
    du -= du.mean()
    y = 3.2 + _stage(dead).simulate(du) + sigma * rng.standard_normal(n)
    return ea.IOData(t=np.arange(n) * TS, u=0.4 + du, y=y)


def _explicit_losses(d, nks):
    return {k: ea.fit(d, "oe", (2, 2, k), diagnostics=False, **OPTIONS).loss for k in nks}


@pytest.mark.slow
@pytest.mark.parametrize("dead, seed", [(0, 1), (1, 7), (2, 7)])
def test_the_true_delay_is_determined_on_the_full_fits(dead, seed):
    """Each case was "determined" at a wrong delay (0, 0, 0) before the refits."""
    d = _record(dead, seed)
    r = ea.fit(d, "oe", (2, 2, "auto"), diagnostics=False, **OPTIONS)
    est = r.delay
    assert est.nk == dead + 1 and r.model.nk == dead + 1 and est.determined
    assert est.refit == tuple(range(est.max_nk + 1))
    full = _explicit_losses(d, range(est.max_nk + 1))
    assert r.loss == pytest.approx(full[dead + 1], rel=1e-9)
    for k, v in full.items():
        assert est.losses[k] == pytest.approx(v, rel=1e-9)  # the verdict's losses are the full fits'
        if k != est.nk:
            assert d.n * math.log(v / r.loss) > est.limit  # every other delay rejected by its full fit
    assert "every delay refitted with the full fit's starts" in est.describe()


@pytest.mark.slow
@pytest.mark.parametrize("dead", [0, 2])
def test_a_verdict_no_full_fit_contradicts(dead):
    """Seed 11: the full fits at two delays come within the test's limit: "not determined", the smallest
    delay no full fit rejects (was "determined" at 3 and 2, beaten by the full fits at nk = 0 and 4)."""
    d = _record(dead, 11)
    r = ea.fit(d, "oe", (2, 2, "auto"), diagnostics=False, **OPTIONS)
    est = r.delay
    full = _explicit_losses(d, range(est.max_nk + 1))
    best = min(full.values())
    plausible = [k for k, v in full.items() if d.n * math.log(v / best) <= est.limit]
    assert est.determined == (len(plausible) == 1)
    assert not est.determined and est.nk == min(plausible) and est.plausible == tuple(plausible)
    assert any("the delay is not determined" in w for w in r.warnings)
