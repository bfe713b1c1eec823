"""Robust plant sets drawn from an identified model's covariance (FitResult -> tuning)."""

import numpy as np
import pytest

import eapopt as ea
from eapopt.tuning.robust import plant_set


@pytest.fixture(scope="module")
def fit():
    data = ea.load_data(ea.default_data_path("eap_chirp.csv"))
    return ea.fit(data, "oe", (2, 2, 0))


def test_covariance_samples_spread_like_the_delta_method(fit):
    plants, names = plant_set(fit.model, 200, fit=fit, seed=3)
    assert plants[0] == fit.model and len(plants) == 200
    assert all(p.is_stable() for p in plants)
    g = np.array([p.dc_gain() for p in plants[1:]])
    # the delta-method std of the DC gain (FitResult) predicts the spread of the draws
    assert np.std(g) == pytest.approx(fit.identifiability.dc_gain_std, rel=0.3)
    assert np.mean(g) == pytest.approx(fit.model.dc_gain(), abs=3 * fit.identifiability.dc_gain_std)
