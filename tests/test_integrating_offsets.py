"""``offsets="auto"`` on integrating records: the input over which the output does not drift.

An integrating stage ``K / (s (tau s + 1))`` (ZOH) driven about a bias ``u_r`` (the input it rests
at) with its output logged with an offset: it has no equilibrium, so the operating point is the
input level the increments say is rest and the level the record starts at.  Two plants: a 1 kHz
stage driven symmetrically about its bias, and a 500 Hz stage whose drive is not centred on its
rest input (the output ramps; the record's mean input is not its rest).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

import eapopt as ea
from eapopt.identification.operating_point import estimate_operating_point

STAGE = dict(K=25.0, tau=0.015, Ts=1e-3, u_r=0.4, y_r=3.2, shift=0.0, sigma=0.02)
RAMPING = dict(K=4.0, tau=0.05, Ts=2e-3, u_r=-1.2, y_r=10.0, shift=0.06, sigma=0.01)


def _stage(K, tau, Ts):
    b, a, _ = cont2discrete(([K], [tau, 1.0, 0.0]), Ts, "zoh")
    return ea.PolynomialModel("oe", Ts, B=np.ravel(b)[1:], F=np.ravel(a), nk=1)


def _record(K, tau, Ts, u_r, y_r, shift, sigma, seed, n=8000, hold=8):
    """PRBS +-1 about ``u_r + shift`` from rest at ``(u_r, y_r)``, white sensor noise."""
    rng = np.random.default_rng(seed)
    du = np.repeat(np.sign(rng.standard_normal(n // hold + 1)), hold)[:n]
    du = du - du.mean() + shift
    y = y_r + _stage(K, tau, Ts).simulate(du) + sigma * rng.standard_normal(n)
    return ea.IOData(t=np.arange(n) * Ts, u=u_r + du, y=y)


@pytest.mark.parametrize("case", [STAGE, RAMPING], ids=["stage", "ramping"])
@pytest.mark.parametrize("seed", [1, 5])
def test_the_rest_input_of_an_integrating_record(case, seed):
    d = _record(**case, seed=seed)
    op = estimate_operating_point(d)
    assert op.how == "integrating"
    assert op.input == pytest.approx(case["u_r"], abs=1e-3 * np.ptp(d.u))
    assert op.output == pytest.approx(case["y_r"], abs=3 * case["sigma"])
    assert "does not drift" in op.describe(("V", "mm"))


@pytest.mark.slow
@pytest.mark.parametrize("case", [STAGE, RAMPING], ids=["stage", "ramping"])
def test_default_offsets_fit_the_integrating_stage(case):
    d, v = _record(**case, seed=3), _record(**case, seed=4)
    r = ea.fit(d, "oe", (2, 2, 1), validation=v, initial="estimate")
    assert r.operating_point.how == "integrating" and r.operating_point.removed
    poles = np.sort(np.abs(r.model.poles()))
    a = np.exp(-case["Ts"] / case["tau"])
    assert poles[1] == pytest.approx(1.0, abs=1e-4) and poles[0] == pytest.approx(a, abs=5e-3)
    assert r.validation[0].simulation_fit > 97.0
    assert case["sigma"] ** 2 * 0.95 < r.loss < case["sigma"] ** 2 * 1.15
    mean = ea.fit(d, "oe", (2, 2, 1), validation=v, initial="estimate", offsets="mean")
    assert mean.validation[0].simulation_fit < r.validation[0].simulation_fit
    zero = ea.fit(d, "oe", (2, 2, 1), diagnostics=False)
    assert any("fit with initial estimate" in w and "integrating record" in w for w in zero.warnings)


@pytest.mark.parametrize("num, den", [([5.0 * (2 * np.pi * 12) ** 2], [1.0, 2 * 0.05 * 2 * np.pi * 12, (2 * np.pi * 12) ** 2]),
                                      ([2.0], [2.0, 1.0])], ids=["resonance", "slow-lag"])
def test_stable_plants_whose_fir_does_not_settle_are_not_integrating(num, den):
    """A lightly damped 12 Hz resonance (its FIR rings past 300 taps) and a 2 s lag at 1 kHz."""
    b, a, _ = cont2discrete((num, den), 1e-3, "zoh")
    m = ea.PolynomialModel("oe", 1e-3, B=np.ravel(b)[1:], F=np.ravel(a), nk=1)
    rng = np.random.default_rng(2)
    u = 1.5 + np.repeat(np.sign(rng.standard_normal(1001)), 8)[:8000]
    y = 7.0 + m.simulate(u - 1.5) + 0.01 * rng.standard_normal(8000)
    op = estimate_operating_point(ea.IOData(t=np.arange(8000) * 1e-3, u=u, y=y))
    assert op.how != "integrating"
