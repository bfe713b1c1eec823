"""The data's own frequency response (Welch H1 with coherence) against the true one."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt.identification import fit
from eapopt.identification.frf import empirical_frf

TS = 0.01
TRUE = ea.PolynomialModel("arx", TS, A=[1, -1.5, 0.7], B=[1.0, 0.5], nk=1)


def _data(seed, n=4000):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal(n))
    y = TRUE.simulate(u) + lfilter([1, -1, 0.2], [1, -1.5, 0.7], 0.3 * rng.standard_normal(n))
    return ea.IOData(t=np.arange(n) * TS, u=u, y=y, name=f"b{seed}")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_frf_covers_the_true_response(seed):
    """The true |G| lies inside the 95 % band at (about) 95 % of the excited frequencies; the phase too."""
    frf = empirical_frf(_data(seed))
    ib = frf.in_band()
    assert ib.sum() >= 20 and frf.n_segments >= 7
    G0 = TRUE.frequency_response(frf.f_hz)
    lo, hi = frf.mag_bounds()
    inside = (np.abs(G0) >= lo) & (np.abs(G0) <= hi)
    assert inside[ib].mean() >= 0.85, inside[ib].mean()
    phase_ok = np.abs(np.angle(G0 / frf.G)) <= 1.96 * frf.rel_error
    assert phase_ok[ib].mean() >= 0.85
    assert np.all((frf.coherence >= 0) & (frf.coherence <= 1))
    # the band narrows with the coherence: eps = sqrt(1 - g2) / (|g| sqrt(2 n_d))
    g2 = frf.coherence[ib]
    assert np.allclose(frf.rel_error[ib], np.sqrt(1 - g2) / np.sqrt(g2 * 2 * frf.n_segments))


def test_fit_carries_the_frf_and_several_experiments_average():
    d1, d2 = _data(5, 2000), _data(6, 2000)
    r = fit([d1, d2], "armax", (2, 2, 2, 1), n_random=0)
    assert r.frf is not None and r.frf.n_segments == 2 * empirical_frf(d1).n_segments
    assert r.to_dict()["frf"]["level"] == 0.95
    # where the coherence is high, the data and the model agree within the data's band
    good = r.frf.in_band() & (r.frf.coherence > 0.9)
    Gm = r.model.frequency_response(r.frf.f_hz[good])
    lo, hi = r.frf.mag_bounds()
    assert np.mean((np.abs(Gm) >= lo[good]) & (np.abs(Gm) <= hi[good])) >= 0.85
