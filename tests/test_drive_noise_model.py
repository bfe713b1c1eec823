"""The drive noise of a model's own noise ``H e``: ``sigma_e ||K S H||_2`` for OE, ARX, ARMAX
and BJ models (``H = 1, 1/A, C/A, C/D``), against a long seeded simulation of the loop and a
frequency-domain quadrature; a user's sensor-noise level stays white."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from eapopt.errors import DesignError
from eapopt.loop.noise import noise_h2_of, noise_shaping_of
from eapopt.loop.pid import PID
from eapopt.loop.simulation import simulate
from eapopt.models.polynomial import PolynomialModel, save_model
from eapopt.problem.problem_file import problem_from_dict
from eapopt.tuning import make_tuning_problem
from eapopt.tuning.constraints import verify_design
from eapopt.tuning.screen import PREFILTER_NOISE_FACTOR, frequency_prefilter

TS = 0.002
#: A lightly damped second-order plant (poles 0.9 +- 0.3j), one sample of delay.
A2, B2 = (1.0, -1.8, 0.9), (0.05, 0.03)

MODELS = {
    "oe": PolynomialModel("oe", TS, B=B2, F=A2, nk=1, noise_variance=1e-4),
    "arx": PolynomialModel("arx", TS, A=(1.0, -0.6), B=(0.2,), nk=1, noise_variance=1e-4),
    "armax": PolynomialModel("armax", TS, A=A2, B=B2, C=(1.0, -0.4, 0.2), nk=1, noise_variance=1e-4),
    "bj": PolynomialModel("bj", TS, B=B2, F=A2, C=(1.0, 0.3), D=(1.0, -0.95), nk=1, noise_variance=1e-4),
    # an integrating ARMAX plant: H = C/A has the pole at z = 1 that S cancels
    "armax-integrator": PolynomialModel("armax", TS, A=(1.0, -1.5, 0.5), B=(0.02,), C=(1.0, -0.5), nk=1,
                                        noise_variance=1e-4),
}
DESIGN = PID(0.8, 20.0, 0.004, Ts=TS, Tf=0.004)


def _quadrature_h2(m, d, n=2 ** 16):
    """sqrt(mean |C H / (1 + C G)|^2) over [0, pi] from the polynomials (midpoint rule)."""
    th = (np.arange(n) + 0.5) * math.pi / n
    zi = np.exp(-1j * th)
    pv = np.polynomial.polynomial.polyval
    G = zi ** m.nk * pv(zi, m.B) / (pv(zi, m.A) * pv(zi, m.F))
    H = pv(zi, m.C) / (pv(zi, m.A) * pv(zi, m.D))
    nc, dc = d.tf_num_den()
    z = 1.0 / zi
    C = np.polyval(nc, z) / np.polyval(dc, z)
    return math.sqrt(np.mean(np.abs(C * H / (1.0 + C * G)) ** 2))


@pytest.mark.parametrize("name", [n if n == "bj" else pytest.param(n, marks=pytest.mark.slow) for n in sorted(MODELS)])
def test_model_noise_h2_matches_a_quadrature_and_a_long_simulation(name):  # a 200,000-sample simulation each
    m = MODELS[name]
    h2 = noise_h2_of(m, DESIGN, "model")
    assert math.isfinite(h2) and h2 > 0
    assert h2 == pytest.approx(_quadrature_h2(m, DESIGN), rel=1e-6)
    # the noise the data carry, H e, at the output of the saturation-free loop (eapopt's law)
    e = np.random.default_rng(7).normal(0.0, 0.01, 200_000)
    v = lfilter(m.C, np.convolve(m.A, m.D), e)
    sim = simulate(m, DESIGN, np.zeros(e.size), noise=v)
    assert np.std(sim.u[5000:]) == pytest.approx(0.01 * h2, rel=0.03)


def test_output_error_noise_is_white_and_coloured_noise_is_not():
    oe, bj = MODELS["oe"], MODELS["bj"]
    assert noise_h2_of(oe, DESIGN, "model") == pytest.approx(noise_h2_of(oe, DESIGN), rel=1e-12)
    # the BJ noise 1/(1 - 0.95 q^-1) is low-pass: far more output noise, a different drive noise
    assert abs(noise_h2_of(bj, DESIGN, "model") / noise_h2_of(bj, DESIGN) - 1.0) > 0.1


def test_the_integrator_of_an_armax_noise_model_cancels():
    m = MODELS["armax-integrator"]
    wn, wd = noise_shaping_of(m, m.tf_num_den()[1], "model")
    assert np.all(np.abs(np.roots(wd)) < 1.0)  # no pole on the unit circle is left
    with pytest.raises(DesignError, match="noise source"):
        noise_shaping_of(m, m.tf_num_den()[1], "colour")


def _problem(tmp_path, model, noise=None):
    path = tmp_path / "m.json"
    save_model(model, path)
    plant = {"path": str(path)} | ({"noise_std": noise} if noise is not None else {})
    d = {"name": "p", "plant": plant, "controller": {"Ts": TS, "u_min": -5.0, "u_max": 5.0},
         "constraints": {"pm_deg": 30.0}, "bounds": {"Kp": [0.0, 5.0], "Ki": [0.0, 100.0], "Kd": [0.0, 0.02],
                                                     "Ka": [0.0, 100.0], "Tf": [0.004, 0.004]},
         "tuning": {"objective": "settling", "scenarios": ["step"]},
         "scenarios": [{"name": "step", "kind": "step", "size_mm": 1.0, "duration_s": 0.4}]}
    return problem_from_dict(d, where="p")


def test_the_verified_drive_noise_uses_the_models_noise_unless_a_sensor_level_is_given(tmp_path):
    m = MODELS["bj"]
    prob = _problem(tmp_path, m)
    tp = make_tuning_problem(prob)
    assert tp.noise_source == "model" and tp.noise_std == pytest.approx(0.01)
    pv = verify_design(tp, DESIGN.replace(u_min=-5.0, u_max=5.0))[0][0]
    assert pv.drive_noise_rms == pytest.approx(0.01 * _quadrature_h2(m, DESIGN), rel=1e-6)
    # a sensor-noise level the user gives is white measurement noise
    for tq in (make_tuning_problem(prob, noise_std=0.02), make_tuning_problem(_problem(tmp_path, m, noise=0.02))):
        assert tq.noise_source == "sensor"
        pq = verify_design(tq, DESIGN.replace(u_min=-5.0, u_max=5.0))[0][0]
        assert pq.drive_noise_rms == pytest.approx(0.02 * noise_h2_of(m, DESIGN), rel=1e-12)


@pytest.mark.parametrize("name", ["bj", "armax-integrator"])
def test_the_screen_prefilter_takes_the_same_drive_noise(tmp_path, name):
    """The prefilter's quadrature rejects a design only above PREFILTER_NOISE_FACTOR x the limit,
    on the same ``sigma_e ||K S H||_2``: a limit a little over and a little under that line."""
    m = MODELS[name]
    exact = 0.01 * noise_h2_of(m, DESIGN, "model")
    row = np.array([[DESIGN.Kp, DESIGN.Ki, DESIGN.Kd, 0.0, DESIGN.Tf, 1.0, 1.0]])
    for factor, kept in ((0.98, False), (1.02, True)):
        tp = make_tuning_problem(_problem(tmp_path, m), constraints={"drive_noise_rms": factor * exact / PREFILTER_NOISE_FACTOR})
        assert bool(frequency_prefilter(tp, row)[0]) is kept


@pytest.mark.slow  # a few seconds of tuning on 2 cores
def test_the_tuned_design_meets_a_binding_limit_on_the_models_drive_noise(tmp_path):
    """The NLP's quadrature row and the exact verification share ``sigma_e ||K S H||_2``: under
    a limit that binds (the unlimited design is noisier), the verified design meets it."""
    from eapopt.tuning import tune

    m = MODELS["bj"]
    prob = _problem(tmp_path, m)
    opts = dict(structure="pi", n_sobol=16, n_random=2, n_starts=1, max_solves=4)
    free = tune(prob, constraints={"drive_noise_rms": math.inf}, **opts)
    assert free.success and free.noise["noise_source"] == "model"
    limit = 0.9 * free.noise["drive_noise_rms"]
    res = tune(prob, constraints={"drive_noise_rms": limit}, **opts)
    assert res.success
    dn = res.noise["drive_noise_rms"]
    assert dn == pytest.approx(0.01 * _quadrature_h2(m, res.design), rel=1e-6) and dn <= limit * (1 + 1e-6)
    assert "from the model's noise H e, sigma_e = 0.01" in "\n".join(res.summary_tail())


def test_a_noise_pole_outside_the_circle_has_the_same_spectrum_reflected():
    """A covariance draw may put a root of D outside the circle: |H| on the circle, the noise
    spectrum and the drive rms are those of the reflected pole (the quadrature's), not inf."""
    m = MODELS["bj"].replace(D=(1.0, -1.05))
    h2 = noise_h2_of(m, DESIGN, "model")
    assert math.isfinite(h2) and h2 == pytest.approx(_quadrature_h2(m, DESIGN), rel=1e-6)
    assert noise_h2_of(MODELS["bj"].replace(D=(1.0, -1.0)), DESIGN, "model") == math.inf


def test_the_prefilter_shapes_each_plants_drive_noise_by_its_own_noise_model(tmp_path):
    """With several plants, a row passes the prefilter exactly when it passes it on each plant alone
    (each plant's drive noise through its own H, not another plant's)."""
    import dataclasses

    a, b = MODELS["bj"], MODELS["armax"]
    limit = 0.01 * min(noise_h2_of(a, DESIGN, "model"), noise_h2_of(b, DESIGN, "model"))
    tp = make_tuning_problem(_problem(tmp_path, a), constraints={"drive_noise_rms": limit})
    rng = np.random.default_rng(3)
    scale = rng.uniform(0.3, 3.0, (400, 3))
    rows = np.column_stack([DESIGN.Kp * scale[:, 0], DESIGN.Ki * scale[:, 1], DESIGN.Kd * scale[:, 2],
                            np.zeros(400), np.full(400, DESIGN.Tf), np.ones(400), np.ones(400)])
    alone = [frequency_prefilter(dataclasses.replace(tp, plants=(m,)), rows) for m in (a, b)]
    assert alone[0].any() and alone[1].any() and (alone[0] != alone[1]).any()  # the test can tell them apart
    for pair in ((a, b), (b, a)):
        both = frequency_prefilter(dataclasses.replace(tp, plants=pair), rows)
        np.testing.assert_array_equal(both, alone[0] & alone[1])


def test_the_h2_norm_falls_back_to_the_impulse_response_when_the_lyapunov_solve_is_singular(monkeypatch):
    """A loop whose Lyapunov system is singular in rounding (poles close together near z = 1) gets the same
    norm from its impulse response: the fallback against the Lyapunov value on an ordinary loop."""
    import scipy.linalg

    exact = noise_h2_of(MODELS["bj"], DESIGN, "model")

    def singular(a, q):
        raise np.linalg.LinAlgError(f"A singular matrix detected ({a.shape}, {q.shape})")

    monkeypatch.setattr(scipy.linalg, "solve_discrete_lyapunov", singular)
    assert noise_h2_of(MODELS["bj"], DESIGN, "model") == pytest.approx(exact, rel=1e-7)
