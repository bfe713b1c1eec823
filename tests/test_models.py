"""Polynomial models (eapopt.models.polynomial), and how the paper's eq. (2) relates to eq. (3)."""

from __future__ import annotations

import itertools
import json
import math

import control as ct
import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt.errors import EapoptError, ModelError
from eapopt.models.polynomial import STRUCTURES, PolynomialModel, load_model, model_from_dict, save_model, to_descending
from eapopt.study import paper_eq2_model, paper_model

TS = 0.004
RNG = np.random.default_rng(42)

MODELS = {
    "ar": PolynomialModel("ar", TS, A=[1.0, -0.6, 0.08], noise_variance=0.5),
    "arx": PolynomialModel("arx", TS, A=[1.0, -1.2, 0.35], B=[0.5, 0.2], nk=1, noise_variance=1e-4),
    "armax": PolynomialModel("armax", TS, A=[1.0, -1.5, 0.7], B=[0.3, -0.1], C=[1.0, 0.4, 0.1], nk=0),
    "oe": PolynomialModel("oe", 0.01, B=[0.0, 0.2, 0.1], F=[1.0, -0.8], nk=2),
    "bj": PolynomialModel("bj", TS, B=[1.0, 0.5], C=[1.0, -0.3], D=[1.0, -0.9], F=[1.0, -1.1, 0.3], nk=1),
}


def same_model(a: PolynomialModel, b: PolynomialModel) -> None:
    for f in ("structure", "Ts", "A", "B", "C", "D", "F", "nk", "name"):
        assert getattr(a, f) == getattr(b, f), f
    assert (math.isnan(a.noise_variance) and math.isnan(b.noise_variance)) or a.noise_variance == b.noise_variance


def model_error(call) -> str:
    with pytest.raises(ModelError) as ei:
        call()
    assert isinstance(ei.value, EapoptError) and "\n" not in str(ei.value)
    return str(ei.value)


# ------------------------------------------------------------ round trips
@pytest.mark.parametrize("name", list(MODELS))
def test_json_round_trip(tmp_path, name):
    m = MODELS[name].replace(name=f"the {name}")
    p = save_model(m, tmp_path / "m.json", extra={"loss": 1.5, "fit_percent": 90.0})
    d = json.loads(p.read_text())
    assert d["kind"] == "eapopt.model" and d["structure"] == name and d["loss"] == 1.5
    for poly in STRUCTURES[name]:
        assert d[poly] == list(getattr(m, poly))
    same_model(load_model(p), m)
    same_model(model_from_dict(json.loads(m.to_json())), m)


@pytest.mark.parametrize("name", ["arx", "armax", "oe", "bj"])
def test_python_control_round_trip(name):
    m = MODELS[name]
    G = m.to_tf()
    assert G.dt == m.Ts
    f = np.linspace(0.01, 0.49 / m.Ts, 50)
    np.testing.assert_allclose(G(np.exp(2j * np.pi * f * m.Ts)), m.frequency_response(f), rtol=1e-12)
    back = PolynomialModel.from_tf(G)
    lead = len(m.B) - len(np.trim_zeros(np.asarray(m.B), "f"))  # leading zeros of B are delay
    assert back.structure == "oe" and back.nk == m.nk + lead
    assert len(back.F) == len(np.trim_zeros(np.convolve(m.A, m.F), "b"))  # no padding zeros
    np.testing.assert_allclose(back.frequency_response(f), m.frequency_response(f), rtol=1e-12)
    for s in ("arx", "armax"):
        b2 = PolynomialModel.from_tf(G, structure=s)
        np.testing.assert_allclose(b2.frequency_response(f), m.frequency_response(f), rtol=1e-12)
    if name in ("armax", "bj"):
        H = m.noise_tf()
        num, den = m.noise_polynomials()
        z = np.exp(2j * np.pi * f * m.Ts)
        np.testing.assert_allclose(H(z), np.polyval(num[::-1], 1 / z) / np.polyval(den[::-1], 1 / z), rtol=1e-12)


def test_from_tf_bad_inputs():
    assert "discrete-time" in model_error(lambda: PolynomialModel.from_tf(ct.tf([1], [1, 1])))
    assert "not causal" in model_error(lambda: PolynomialModel.from_tf(ct.tf([1, 0, 0], [1, 0.5], 0.1)))
    assert "SISO" in model_error(lambda: PolynomialModel.from_tf(ct.tf([[[1], [1]]], [[[1, 0.5], [1, 0.2]]], 0.1)))
    assert "builds 'oe'" in model_error(lambda: PolynomialModel.from_tf(ct.tf([1], [1, 0.5], 0.1), structure="bj"))
    assert "cannot convert" in model_error(lambda: PolynomialModel.from_tf("G"))


# -------------------------------------------------------------- simulation
@pytest.mark.parametrize("name", ["arx", "armax", "oe", "bj"])
def test_simulate_matches_lfilter_and_forced_response(name):
    m = MODELS[name]
    u = RNG.normal(size=400)
    y = m.simulate(u)
    num, den = m.plant_polynomials()
    np.testing.assert_allclose(y, lfilter(num, den, u), rtol=0, atol=1e-12)
    t = np.arange(u.size) * m.Ts
    fr = ct.forced_response(m.to_tf(), T=t, U=u)
    np.testing.assert_allclose(y, np.squeeze(fr.outputs), rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(y))))
    assert np.all(y[: m.nk] == 0)  # delay: no response before nk samples


def test_simulate_with_noise_adds_h_e():
    m = MODELS["bj"]
    u, e = RNG.normal(size=300), RNG.normal(size=300)
    cn, cd = m.noise_polynomials()
    np.testing.assert_allclose(m.simulate(u, e), m.simulate(u) + lfilter(cn, cd, e), atol=1e-12)
    assert "noise length 10 differs" in model_error(lambda: m.simulate(u, e[:10]))


def test_paper_model_steps_at_k0_through_b0():
    m = paper_model()
    y = m.step_response(5, amplitude=2.0)
    assert y[0] == pytest.approx(2 * 0.02752)
    assert m.has_feedthrough and not MODELS["arx"].has_feedthrough


# -------------------------------------------------------------- prediction
@pytest.mark.parametrize("name", ["armax", "bj", "arx", "oe"])
def test_one_step_predictor_recovers_the_innovations(name):
    m = MODELS[name]
    u, e = RNG.normal(size=500), 0.1 * RNG.normal(size=500)
    y = m.simulate(u, e)
    np.testing.assert_allclose(m.residuals(y, u), e, rtol=0, atol=1e-10)
    np.testing.assert_allclose(m.predict(y, u, 1), y - e, atol=1e-10)


def brute_force_k_step(m: PolynomialModel, u, e, k):
    """yhat(t|t-k) = G u(t) + sum_{i >= k} h_i e(t - i), h = impulse response of H."""
    n = u.size
    cn, cd = m.noise_polynomials()
    imp = np.zeros(n)
    imp[0] = 1.0
    h = lfilter(cn, cd, imp)
    out = m.simulate(u).copy()
    for t in range(n):
        for i in range(k, t + 1):
            out[t] += h[i] * e[t - i]
    return out


@pytest.mark.parametrize("name, k", [("armax", 2), ("armax", 5), ("bj", 3), ("arx", 4), ("ar", 2)])
def test_k_step_prediction_matches_brute_force(name, k):
    m = MODELS[name]
    n = 150
    u = RNG.normal(size=n) if name != "ar" else np.zeros(n)
    e = 0.2 * RNG.normal(size=n)
    y = m.simulate(u, e)
    np.testing.assert_allclose(m.predict(y, u, k), brute_force_k_step(m, u, e, k), rtol=0, atol=1e-10)


def test_infinite_horizon_is_simulation_and_bad_horizons():
    m = MODELS["armax"]
    u = RNG.normal(size=50)
    y = m.simulate(u, RNG.normal(size=50))
    np.testing.assert_array_equal(m.predict(y, u, math.inf), m.simulate(u))
    np.testing.assert_array_equal(m.predict(y, u, 0), m.simulate(u))
    assert "horizon must be >= 1" in model_error(lambda: m.predict(y, u, -2))
    assert "lengths differ" in model_error(lambda: m.predict(y[:10], u, 1))


# --------------------------------------------------- poles, zeros, DC gain
def test_poles_zeros_dc_gain_against_known_values_and_control():
    A = np.convolve([1, -0.5], [1, -0.2])
    m = PolynomialModel("arx", TS, A=A, B=[1.0, -0.3], nk=1)
    assert sorted(m.poles().real) == pytest.approx([0.2, 0.5])
    assert m.zeros().real == pytest.approx([0.3])
    assert m.dc_gain() == pytest.approx(0.7 / (0.5 * 0.8))
    G = m.to_tf()
    assert m.dc_gain() == pytest.approx(float(np.real(ct.dcgain(G))))
    assert sorted(np.abs(G.poles())) == pytest.approx(sorted(np.abs(m.poles())))
    assert m.is_stable()
    assert not PolynomialModel("arx", TS, A=[1, -1.2], B=[1]).is_stable()
    assert PolynomialModel("arx", TS, A=[1, -1.0], B=[1]).dc_gain() == math.inf
    assert m.orders == {"na": 2, "nb": 2, "nc": 0, "nd": 0, "nf": 0, "nk": 1}
    mb = MODELS["bj"]
    assert sorted(mb.noise_zeros().real) == pytest.approx([0.3])
    assert sorted(mb.noise_poles().real) == pytest.approx([0.9])
    assert "DC gain" in mb.describe()


def test_to_descending_pads_delay():
    num, den = to_descending([0.5, 0.2], [1, -0.9], nk=2)
    np.testing.assert_array_equal(num, [0, 0, 0.5, 0.2])
    np.testing.assert_array_equal(den, [1, -0.9, 0, 0])


# ------------------------------------------------------------- bad inputs
@pytest.mark.parametrize("kw, needle", [
    (dict(structure="nlarx"), "unknown model structure 'nlarx'"),
    (dict(Ts=0.0), "sampling period Ts must be a positive number"),
    (dict(Ts=float("nan")), "sampling period"),
    (dict(nk=-1), "nk must be a non-negative integer"),
    (dict(nk=1.5), "nk must be a non-negative integer"),
    (dict(A=[2.0, 0.5]), "A must be monic"),
    (dict(C=[0.5]), "C must be monic"),
    (dict(A=[]), "A is empty"),
    (dict(B=[1.0, np.nan]), "NaN/inf"),
    (dict(B="abc"), "not a list of numbers"),
    (dict(D=[1.0, 0.5]), "has no D polynomial"),
])
def test_bad_models(kw, needle):
    args = dict(structure="armax", Ts=TS, A=[1.0, -0.5], B=[1.0], C=[1.0])
    args.update(kw)
    assert needle in model_error(lambda: PolynomialModel(**args))


def test_bad_model_files(tmp_path):
    assert "an AR model has no input" in model_error(lambda: PolynomialModel("ar", TS, A=[1, 0.5], B=[1.0]))
    assert "no such model file" in model_error(lambda: load_model(tmp_path / "none.json"))
    (tmp_path / "a.json").write_text("{not json")
    assert "not valid JSON" in model_error(lambda: load_model(tmp_path / "a.json"))
    (tmp_path / "b.json").write_text(json.dumps({"kind": "eapopt.design"}))
    assert "not an eapopt model file" in model_error(lambda: load_model(tmp_path / "b.json"))
    (tmp_path / "c.json").write_text(json.dumps({"kind": "eapopt.model", "structure": "arx"}))
    assert "missing field 'Ts'" in model_error(lambda: load_model(tmp_path / "c.json"))
    (tmp_path / "d.json").write_text(json.dumps({"kind": "eapopt.model", "structure": "arx", "Ts": 0.1,
                                                 "A": [1, 0.5], "B": [1], "F": [1, 0.3]}))
    msg = model_error(lambda: load_model(tmp_path / "d.json"))
    assert str(tmp_path / "d.json") in msg and "no F polynomial" in msg
    assert "must be a JSON object" in model_error(lambda: model_from_dict([1, 2]))


# ------------------------------------------------- eq. (2) versus eq. (3)
EQ3_POLES = (-0.9583, 0.9276, 0.9951)  # table 2 prints pd1 = -0.9583, pd2 = 0.9279 (cancelled)


def test_eq3_as_printed():
    m3 = paper_model()
    assert m3.is_stable()
    assert sorted(m3.poles().real) == pytest.approx(EQ3_POLES, abs=1e-4)
    assert np.all(np.abs(m3.poles().imag) < 1e-12)
    assert sorted(m3.zeros().real) == pytest.approx([0.9142, 0.9619], abs=1e-4)
    assert m3.dc_gain() == pytest.approx(0.09 / 0.7, rel=1e-9)  # = 0.1286 mm/V
    # table 2's cancelled poles are eq. (3)'s, so the design was done on eq. (3)
    assert min(abs(m3.poles() - (-0.9583))) < 1e-4 and min(abs(m3.poles() - 0.9279)) < 1e-3


def test_eq3_dc_gain_is_ill_conditioned_by_its_printed_digits():
    # numerator and denominator sums are 9e-5 and 7e-4: rounding each printed coefficient by
    # half a unit of its last digit moves the DC gain anywhere in [0.035, 0.27] mm/V.
    num = np.array([0.02752, -0.05163, 0.0242])
    den = np.array([1, -0.9644, -0.9194, 0.8845])
    hn, hd = np.array([5e-6, 5e-6, 5e-5]), np.array([0, 5e-5, 5e-5, 5e-5])
    lo = (num.sum() - hn.sum()) / (den.sum() + hd.sum())
    hi = (num.sum() + hn.sum()) / (den.sum() - hd.sum())
    assert lo == pytest.approx(0.0353, abs=1e-4) and hi == pytest.approx(0.2727, abs=1e-4)


def test_eq2_as_printed_is_unstable_and_not_eq3():
    m2, m3 = paper_eq2_model(), paper_model()
    p = m2.poles()
    assert not m2.is_stable()
    assert max(abs(p)) == pytest.approx(2.4275, abs=1e-4)
    assert sorted(p.real) == pytest.approx([-0.3917, -0.0408, 2.4275], abs=1e-4)
    assert sorted(m2.zeros().real) == pytest.approx([-0.3776, 2.2070], abs=1e-4)
    assert m2.dc_gain() == pytest.approx(0.0164, abs=1e-4)
    assert m3.dc_gain() == pytest.approx(0.1286, abs=1e-4)
    # its noise model is non-minimum phase: 1/C, the one-step predictor, would diverge
    assert max(abs(m2.noise_zeros())) == pytest.approx(1.0689, abs=1e-4)
    # B/A of eq. (2) is not eq. (3): different numerator, denominator and response
    assert not np.allclose(m2.B, m3.B, rtol=0.05) and not np.allclose(m2.A, m3.A, rtol=0.05)
    f = np.logspace(-2, 0, 20)
    g2, g3 = np.abs(m2.frequency_response(f)), np.abs(m3.frequency_response(f))
    assert np.ptp(g2) / g2[0] < 0.001  # eq. (2) is flat over the chirp's band (2.43 ~ its zero 2.21)
    assert g3[0] / g3[-1] > 4  # eq. (3) rolls off, as figure 5's FFT does


def test_eq2_and_eq3_share_no_a_c_cancellation():
    m2 = paper_eq2_model()
    d = np.abs(m2.poles()[:, None] - m2.noise_zeros()[None, :])
    assert d.min() > 0.2  # A and C have no common root: nothing cancels to a lower order
    # ...and eq. (3)'s denominator is not a factor of A2 C2 either
    AC = np.convolve(m2.A, m2.C)
    _, rem = np.polydiv(AC, paper_model().A)
    assert np.max(np.abs(rem)) > 0.1


def sign_variants():
    A2, B2 = np.array(paper_eq2_model().A), np.array(paper_eq2_model().B)
    for sa in itertools.product((1, -1), repeat=3):
        for sb in itertools.product((1, -1), repeat=2):
            yield sa, sb, PolynomialModel("armax", TS, A=np.r_[1, A2[1:] * sa], B=np.r_[B2[0], B2[1:] * sb])


def test_no_sign_flip_of_eq2_gives_eq3_but_one_comes_close_in_shape():
    m3 = paper_model()
    f = np.logspace(-2, 0, 40)  # the chirp's band, 0.01 .. 1 Hz
    G3 = m3.frequency_response(f)
    scores = []
    for sa, sb, m in sign_variants():
        G = m.frequency_response(f)
        scores.append((float(np.max(np.abs(np.log(G / G3)))), sa, sb, m))
    scores.sort(key=lambda s: s[0])
    # none matches eq. (3): the best is still a factor e^1.19 = 3.3 off somewhere in the band
    assert scores[0][0] > 1.0
    best_err, sa, sb, best = scores[0]
    assert (sa, sb) == ((1, -1, 1), (1, -1))  # a2 = +1.034, b2 = +0.017
    assert best.is_stable()
    # the only stable denominators are this one and its mirror z -> -z (all signs flipped,
    # poles at -0.995: a Nyquist-frequency oscillation, not a plant)
    stable = {sa for _, sa, _, v in scores if v.is_stable()}
    assert stable == {(1, -1, 1), (-1, -1, -1)}
    # ...it shares eq. (3)'s slow pole to 4 digits and its phase: within 2 deg up to the
    # paper's crossover (0.171 Hz), within 5 deg up to 0.5 Hz,
    assert min(abs(best.poles() - 0.99506)) < 1e-4
    for f_max, tol in ((0.171, 2.0), (0.5, 5.0)):
        fb = f[f <= f_max]
        dphi = np.degrees(np.angle(best.frequency_response(fb) / m3.frequency_response(fb)))
        assert np.max(np.abs(dphi)) < tol
    # ...but its gain is 3.2-3.3 times eq. (3)'s, and its other poles and zeros differ.
    ratio = np.abs(best.frequency_response(f) / G3)
    assert 3.1 < ratio.min() and ratio.max() < 3.4
    assert best.dc_gain() == pytest.approx(0.4211, abs=1e-4)
    assert sorted(best.poles().real) == pytest.approx([0.0407, 0.9592, 0.9951], abs=1e-4)


@pytest.mark.parametrize("n,Ts", [(4, 1e-3), (3, 1e-4)])
def test_a_slow_lag_sampled_fast_is_no_integrator(n, Ts):
    """``1 / (s + 1)^n`` by ZOH: no pole at z = 1 (the nearest is ``exp(-Ts)``), DC gain 1 (to the
    round-off of ``A(1) = (1 - exp(-Ts))^n = 1e-12``)."""
    m = ea.from_control(ct.tf([1.0], np.poly([-1.0] * n)), Ts=Ts)
    assert np.min(np.abs(m.poles() - 1.0)) > 0.5 * Ts
    assert m.integrators() == 0
    assert m.dc_gain() == pytest.approx(1.0, rel=1e-2)


@pytest.mark.parametrize("m,n,Ts", [(1, 3, 1e-4), (1, 3, 1e-3), (2, 1, 1e-3), (3, 0, 1e-3), (2, 2, 1e-3)])
def test_integrators_beside_slow_lags_are_counted_once_each(m, n, Ts):
    """``1 / (s^m (s + 1)^n)`` by ZOH: ``m`` integrators however close the lag's poles sit to
    z = 1; ``s / (s + 1)`` has one differentiator and ``s^2/(s (s+1)^2)`` one net."""
    m_ = ea.from_control(ct.tf([1.0], np.polymul(np.r_[1.0, np.zeros(m)], np.poly([-1.0] * n))), Ts=Ts)
    assert m_.integrators() == m and m_.differentiators() == 0
    assert math.isinf(m_.dc_gain())
    d = ea.from_control(ct.tf([1.0, 0.0], [1.0, 1.0]), Ts=Ts)
    assert d.integrators() == 0 and d.differentiators() == 1 and d.dc_gain() == pytest.approx(0.0, abs=1e-12)
    assert m_.unit_roots() == (m, 0) and d.unit_roots() == (0, 1)
