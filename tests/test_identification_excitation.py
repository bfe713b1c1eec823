"""The excitation check: spectral persistent-excitation order, excited band, narrow-band warning."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt.data import signals as sg
from eapopt.errors import IdentificationError
from eapopt.identification import fit, input_excitation, persistent_excitation_order

TS = 0.004


def _paper_like(u, seed=0, sigma=1e-3):
    """A 3rd-order plant with direct feedthrough (eq. (3)'s coefficients), white output noise."""
    y = lfilter([0.02752, -0.05163, 0.0242], [1, -0.9644, -0.9194, 0.8845], u)
    y = y + sigma * np.random.default_rng(seed).standard_normal(u.size)
    return ea.IOData(t=np.arange(u.size) * TS, u=u, y=y, name="paper-like")


@pytest.mark.parametrize("freqs, order", [((1.0,), 2), ((1.0, 2.3), 4), ((0.37, 1.91, 5.5), 6)])
def test_k_sinusoids_are_of_order_2k(freqs, order):
    t = np.arange(7500) * TS
    u = sum(np.sin(2 * np.pi * f * t + 0.3 * k) for k, f in enumerate(freqs))
    assert input_excitation(u, TS).pe_order == order  # non-integer periods: no spurious mean or line
    assert input_excitation(u + 1.5, TS).pe_order == order + 1  # an offset is one more
    assert persistent_excitation_order(u, 1) == 1  # capped
    assert persistent_excitation_order(np.full(50, 2.0), 10) == 1
    assert persistent_excitation_order(np.zeros(50), 10) == 0


def test_clean_chirp_is_rich_and_scale_free():
    _, u = sg.chirp(0.01, 1.0, 30.0, TS, 7.0)
    ex = input_excitation(u, TS)
    assert ex.pe_order > 40  # a sweep: every order the record can show
    assert input_excitation(1e-6 * u, TS).pe_order == ex.pe_order  # the scale does not matter
    q = 20 / 2**16
    assert input_excitation(np.round(u / q) * q, TS).pe_order == ex.pe_order  # nor a 16-bit D/A
    assert ex.band_hz == pytest.approx((1 / 30, 1.2), abs=0.05)
    assert ex.narrow_band and ex.nyquist_hz == 125


def test_noise_free_chirp_accepted_with_narrow_band_warning():
    """The paper's input as described (no converter quantisation) is fitted, not refused."""
    _, u = sg.chirp(0.01, 1.0, 30.0, TS, 7.0)
    r = fit(_paper_like(u), "armax", (3, 3, 3, 0), n_random=0)
    assert r.solver.success
    w = [x for x in r.warnings if x.startswith("narrow-band input")]
    assert len(w) == 1 and "0.03333-1.2 Hz" in w[0] and "extrapolated above 1.2 Hz" in w[0]
    assert "Supported band: 0.03333-1.2 Hz" in r.summary()
    assert r.excitation.to_dict()["narrow_band"] is True


def test_two_sinusoids_refused_for_order_6_and_flag_reaches_inner_fits():
    t = np.arange(7500) * TS
    u = 3 * np.sin(2 * np.pi * 0.5 * t) + 2 * np.sin(2 * np.pi * 1.3 * t + 1.0)
    d = _paper_like(u)
    with pytest.raises(IdentificationError, match=r"not persistently exciting of order 6.*2 distinct frequencies"):
        fit(d, "armax", (3, 3, 3, 0))
    with pytest.raises(IdentificationError, match="order 6"):
        fit(d, "oe", (3, 3, 0))
    # switched off, every inner fit (the ARMAX continuation start of OE included) runs
    r = fit(d, "oe", (3, 3, 0), check_excitation=False, n_random=0)
    assert np.isfinite(r.loss)
    # order 4 is what two sinusoids support (ARMAX(2, 2, 2, 0) needs na + nb = 4)
    assert np.isfinite(fit(d, "armax", (2, 2, 2, 0), n_random=0).loss)


def test_broadband_input_no_warning():
    rng = np.random.default_rng(3)
    u = np.sign(rng.standard_normal(3000))
    r = fit(_paper_like(u), "arx", (3, 3, 0))
    assert not any("narrow-band" in w for w in r.warnings)
    assert not r.excitation.narrow_band and r.excitation.f_hi_hz > 100


def test_noise_free_data_fit_exactly_without_a_linear_algebra_error():
    """Simulated, noise-free records (a user's first test of the tool): the regularised ARX start's
    residual variance is rounding only; the fit still runs and recovers the plant to rounding."""
    import eapopt as ea

    rng = np.random.default_rng(0)
    u = rng.standard_normal(2000)
    truth = ea.PolynomialModel("oe", 0.01, B=[0.1], F=[1, -0.9], nk=1)
    d = ea.IOData(t=np.arange(2000) * 0.01, u=u, y=truth.simulate(u), units=("s", "W", ""))
    r = ea.fit(d, "oe", (1, 1, 1))
    np.testing.assert_allclose(r.model.F, truth.F, atol=1e-9)
    np.testing.assert_allclose(r.model.B, truth.B, atol=1e-9)
    assert "Units: input W, output not stated" in r.summary()


def test_experiment_offset_shifts_the_input_to_a_one_sided_drive(tmp_path, capsys):
    """``--offset 2.5`` for a 0..5 V drive: the same excitation about 2.5 V (u - 2.5 is the input
    written without it, sample for sample), inside [2.5 - A, 2.5 + A], and the summary says so."""
    from eapopt.cli import main
    from eapopt.identification.experiment import load_input

    args = ["experiment", "--band", "0.05", "20", "--amplitude", "2.4", "--duration", "20", "--ts", "0.004"]
    assert main([*args, "--out", str(tmp_path / "zero.csv")]) == 0
    assert main([*args, "--offset", "2.5", "--out", str(tmp_path / "one.csv")]) == 0
    out = capsys.readouterr().out
    t0, u0 = load_input(tmp_path / "zero.csv")
    t1, u1 = load_input(tmp_path / "one.csv")
    np.testing.assert_array_equal(t0, t1)
    np.testing.assert_allclose(u1 - 2.5, u0, atol=1e-9)
    assert 0.0 <= u1.min() and u1.max() <= 5.0 and abs(np.mean(u1) - 2.5) < 0.05
    assert f"about u0 = 2.5: u within [{u1.min():.6g}, {u1.max():.6g}]" in out
