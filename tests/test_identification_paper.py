"""Identification on the paper's plant (the embedded, simulated rig data)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss
from scipy_pem import scipy_armax_pem
from test_identification import check_selection

import eapopt as ea
from eapopt.errors import DataError
from eapopt.identification import default_data_path, fit, nrmse_fit
from eapopt.study import paper_model


def _synthetic(seed, kind="chirp"):
    m = paper_model()
    t = np.arange(7500) * 0.004
    u = 7 * ss.chirp(t, 0.01, 30, 1.0) if kind == "chirp" else np.where(t >= 1, 3.0, 0.0)
    u = np.round(u / (20 / 2**16)) * (20 / 2**16)  # 16-bit D/A
    y = m.simulate(u) + 0.01 * np.random.default_rng(seed).standard_normal(t.size)
    return ea.IOData(t=t, u=u, y=np.round(y / 0.005) * 0.005, name=f"{kind}{seed}")


@pytest.fixture(scope="module")
def paper_data():
    try:
        est = ea.load_data(default_data_path("eap_chirp.csv"))
        val = [ea.load_data(default_data_path("eap_chirp_val.csv")),
               ea.load_data(default_data_path("eap_step_val.csv"))]
    except DataError:
        est, val = _synthetic(1), [_synthetic(2), _synthetic(3, "step")]
    return est, val


def _scipy_armax(d, th0, na=3, nb=3, nc=3, nk=0):
    """Independent PEM: scipy least_squares (LM) with lfilter residuals and analytic Jacobian."""
    return scipy_armax_pem(d.y, d.u, th0, na, nb, nc, nk, xtol=1e-12, ftol=1e-12, gtol=1e-12)


def test_paper_armax_at_or_below_scipy_from_truth(paper_data):
    est, val = paper_data
    m = paper_model()
    th_true = np.r_[m.A[1:], m.B, m.A[1:]]  # white output noise: C = A
    th_ref, loss_ref = _scipy_armax(est, th_true)
    ref = ea.PolynomialModel("armax", 0.004, A=np.r_[1, th_ref[:3]], B=th_ref[3:6], C=np.r_[1, th_ref[6:]], nk=0)
    ref_val = np.mean([nrmse_fit(v.y, ref.simulate(v.u)) for v in val])
    r = fit(est, "armax", (3, 3, 3, 0), validation=val)
    assert r.solver.success
    assert r.loss <= loss_ref * (1 + 1e-9), (r.loss, loss_ref)
    assert r.validation_fit >= ref_val - 1.0, (r.validation_fit, ref_val)
    assert r.model.nk == 0 and r.model.has_feedthrough
    # the plant's DC gain is well determined even though the coefficients are not
    assert r.model.dc_gain() == pytest.approx(m.dc_gain(), rel=0.01)
    assert r.residuals.passed
    # the starts disagree on this plant and it is reported: several minima the data cannot rule out
    assert len(r.candidates) >= 4 and r.starts_disagree and len(r.alternatives) >= 1
    assert any(any("non-minimum-phase zero" in f for f in c.flags) for c in r.candidates)
    # chosen by the principle (not by validation, which is opt-in): minimum phase, no outlasting mode
    chosen = check_selection(r)
    assert r.selection.startswith("lowest loss among the minima the data cannot rule out that are")
    # (its noise polynomial may have had roots reflected into the unit circle on the way: C is then
    # minimum phase, as the predictor needs; on the oldest numpy/scipy the sm start lands that way on a
    # minimum 5e-5 below lower(+0.9)'s, and is rightly chosen)
    assert not [f for f in chosen.flags if f != "noise roots reflected"] and np.all(np.abs(r.model.zeros()) < 1)
    assert chosen.validation_fit == pytest.approx(r.validation_fit, abs=1e-9)
    assert any(w.startswith("the data cannot separate") for w in r.warnings)
    # every alternative is inside the likelihood-ratio region and agrees with the selected model in band
    for a in r.alternatives:
        assert a.lr <= a.limit and a.in_band_rel_diff < 0.01
    # with rank="validation" the best validation fit among the same minima is chosen (opt-in)
    rv = fit(est, "armax", (3, 3, 3, 0), validation=val, rank="validation")
    assert rv.selection.endswith("(rank='validation')")
    assert rv.validation_fit == pytest.approx(max(c.validation_fit for c in rv.candidates if c.kept), abs=1e-9)


def test_paper_oe_by_the_principle(paper_data):
    est, val = paper_data
    r = fit(est, "oe", (3, 3, 0), validation=val)
    chosen = check_selection(r)
    assert not chosen.flags
    # step validation close to the noise-limited best
    step = [f for f in r.validation if f.step_like][0]
    assert step.simulation_fit > 95


def test_paper_noise_filter_minimum_phase(paper_data):
    est, _ = paper_data
    r = fit(est, "armax", (3, 3, 3, 0))
    assert np.all(np.abs(r.model.noise_zeros()) < 1)
