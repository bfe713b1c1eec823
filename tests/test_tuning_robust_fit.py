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


def test_model_file_carries_the_covariance_for_robust_tuning(fit, tmp_path):
    from eapopt.models.polynomial import save_model
    from eapopt.tuning.robust import fit_samples, load_model_covariance

    path = tmp_path / "m.json"
    save_model(fit.model, path, extra=fit.model_json_extra())
    mc = load_model_covariance(path)
    np.testing.assert_allclose(mc.theta, fit.theta, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(mc.covariance, fit.covariance)
    a, _ = fit_samples(mc, 5, seed=1)
    b, _ = fit_samples(fit, 5, seed=1)
    assert all(x.B == y.B and x.F == y.F for x, y in zip(a, b))  # same draws from file or FitResult


def test_model_file_without_covariance_is_a_clear_error(tmp_path):
    from eapopt.errors import TuningError
    from eapopt.models.polynomial import save_model
    from eapopt.tuning.robust import load_model_covariance

    path = tmp_path / "plain.json"
    save_model(ea.paper_model(), path)
    with pytest.raises(TuningError, match="no parameter covariance"):
        load_model_covariance(path)


def test_cli_robust_from_the_fitted_model_file(fit, tmp_path, capsys):
    from eapopt.cli import main
    from eapopt.models.polynomial import save_model

    path = tmp_path / "m.json"
    save_model(fit.model, path, extra=fit.model_json_extra())
    out = tmp_path / "d.json"
    rc = main(["tune", "--model", str(path), "--robust", "3", "--sobol", "64", "--out", str(out)])
    err = capsys.readouterr().err
    assert f"robust tuning over 3 plants from the fit in {path}: the nominal model" in err
    assert "draws from its parameter covariance" in err
    assert rc in (0, 1) and out.exists()
    import json

    d = json.loads(out.read_text())
    assert d["verified"] is (rc == 0)


@pytest.mark.parametrize("cov, msg", [("[[1e-6, 0], [0]]", "not a numeric matrix"), ('"abc"', "not a numeric matrix"),
                                      ("[[1e-8, 1], [1, 1e-8]]", "not positive semidefinite"),
                                      ("[[1e-8, 1e-9], [0, 1e-8]]", "not symmetric")])
def test_bad_covariance_in_a_model_file_is_one_line_exit_2(cov, msg, tmp_path, capsys):
    import json

    from eapopt.cli import main
    from eapopt.models.polynomial import save_model

    path = tmp_path / "m.json"
    save_model(ea.paper_model(), path)
    d = json.loads(path.read_text())
    d["parameter_names"] = ["b0", "b1"]
    d["covariance"] = json.loads(cov)
    path.write_text(json.dumps(d))
    out = tmp_path / "d.json"
    assert main(["tune", "--model", str(path), "--robust", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err and not out.exists()
