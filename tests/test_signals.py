"""Reference profiles and excitation signals (eapopt.data.signals)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from eapopt.data.signals import (
    Reference,
    SignalError,
    back_and_forth,
    chirp,
    chirp_frequency,
    crest_factor,
    multisine,
    prbs,
    step,
    steps,
)
from eapopt.errors import EapoptError

TS = 0.004
#: The paper's chirp (Section 3.1) and back-and-forth sequence (Section 5.3, six changes).
PAPER_CHIRP = dict(f0=0.01, f1=1.0, duration=30.0, Ts=TS, amplitude=7.0)
PAPER_BF = dict(amplitude=0.8, period=10.0, t_first=5.0, n_steps=6)


def one_line_error(exc_info) -> str:
    msg = str(exc_info.value)
    assert isinstance(exc_info.value, EapoptError)
    assert msg and "\n" not in msg
    return msg


# ----------------------------------------------------------------- chirp
def test_chirp_of_the_papers_experiment():
    t, u = chirp(**PAPER_CHIRP)
    assert t.size == u.size == 7500  # 30 s at 250 Hz
    np.testing.assert_allclose(t, np.arange(7500) * 0.004, rtol=0, atol=1e-12)
    assert u[0] == 0.0
    assert np.max(np.abs(u)) <= 7.0
    assert np.max(np.abs(u)) > 6.99
    # the published linear sweep, sample for sample: scipy's chirp (a cosine) shifted by -90 deg is the sine
    from scipy.signal import chirp as scipy_chirp

    np.testing.assert_allclose(u, 7.0 * scipy_chirp(t, f0=0.01, t1=30.0, f1=1.0, method="linear", phi=-90),
                               rtol=0, atol=1e-9)


def test_chirp_offset_and_other_bands_follow_the_formula():
    t, u = chirp(f0=2.0, f1=40.0, duration=1.5, Ts=1e-3, amplitude=0.3, offset=1.2)
    assert t.size == 1500
    phase = 2 * np.pi * (2.0 * t + (40.0 - 2.0) * t**2 / (2 * 1.5))
    np.testing.assert_allclose(u, 1.2 + 0.3 * np.sin(phase), rtol=0, atol=1e-12)


def zero_crossings(t, u):
    """Linearly interpolated instants where u changes sign."""
    s = np.signbit(u)
    k = np.flatnonzero(s[1:] != s[:-1])
    k = k[u[k] != 0]
    return t[k] - u[k] * (t[k + 1] - t[k]) / (u[k + 1] - u[k])


@pytest.mark.parametrize("f0, f1, T, Ts", [(0.01, 1.0, 30.0, 0.004), (0.02, 1.2, 30.0, 0.004),
                                           (0.5, 10.0, 8.0, 0.001), (0.0, 2.0, 10.0, 0.002)])
def test_chirp_frequency_law_from_zero_crossings(f0, f1, T, Ts):
    t, u = chirp(f0, f1, T, Ts, amplitude=2.0)
    tz = zero_crossings(t, u)
    assert tz.size > 10
    # Consecutive zero crossings are half a period apart; for a linear sweep the mean
    # frequency over the half period is exactly the instantaneous frequency at its middle.
    f_meas = 0.5 / np.diff(tz)
    f_law = chirp_frequency(0.5 * (tz[1:] + tz[:-1]), f0, f1, T)
    np.testing.assert_allclose(f_meas, f_law, rtol=2e-3)
    # Every crossing sits where the phase is a multiple of pi.
    m = 2 * (f0 * tz + 0.5 * (f1 - f0) * tz**2 / T)
    np.testing.assert_allclose(m, np.round(m), atol=2e-3)


def test_chirp_phase_follows_the_integral_of_the_frequency_law():
    # Demodulate with the phase the law implies, 2 pi * integral of f0 + (f1 - f0) t / T:
    # u e^{-j phi} = A/(2j) - A e^{-2j phi}/(2j); window means remove the second term.
    # A wrong law (e.g. f1 reached at T/2, or a phase scaled by 2) makes the mean rotate.
    f0, f1, T, Ts = 3.0, 13.0, 10.0, 0.001
    t, u = chirp(f0, f1, T, Ts, amplitude=1.0)
    phi = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) * t**2 / T)
    w = (u * np.exp(-1j * phi)).reshape(10, -1).mean(axis=1)  # 1 s windows
    np.testing.assert_allclose(w, -0.5j, atol=0.03)
    wrong = 2 * np.pi * (f0 * t + (f1 - f0) * t**2 / T)
    w_wrong = (u * np.exp(-1j * wrong)).reshape(10, -1).mean(axis=1)
    assert np.max(np.abs(w_wrong + 0.5j)) > 0.3


def test_no_paper_defaults_ts_is_required_and_amplitude_is_one():
    for call in (lambda: chirp(0.01, 1.0, 30.0), lambda: prbs(10), lambda: multisine([0.1], 10.0),
                 lambda: steps([1.0], 1.0), lambda: back_and_forth(0.8, 10.0)):
        with pytest.raises(TypeError):
            call()
    assert np.max(np.abs(chirp(0.01, 1.0, 30.0, TS)[1])) == pytest.approx(1.0, abs=1e-6)
    assert set(np.unique(prbs(6, TS)[1])) == {-1.0, 1.0}
    assert np.max(np.abs(multisine([0.1, 0.2], 10.0, TS)[1])) == pytest.approx(1.0)


def test_chirp_spectrum_is_flat_over_the_band():
    t, u = chirp(**PAPER_CHIRP)
    U = np.abs(np.fft.rfft(u))
    f = np.fft.rfftfreq(u.size, TS)
    inband = (f > 0.1) & (f < 0.9)
    outband = f > 2.0
    assert U[outband].max() < 0.05 * np.median(U[inband])
    assert U[inband].max() / U[inband].min() < 3.0


@pytest.mark.parametrize("kw, needle", [
    (dict(f0=1.0, f1=1.0), "must exceed f0"),
    (dict(f0=2.0, f1=1.0), "must exceed f0"),
    (dict(duration=0.0), "duration"),
    (dict(duration=-3.0), "duration"),
    (dict(f1=125.0), "Nyquist"),
    (dict(f1=300.0), "Nyquist"),
    (dict(Ts=0.0), "Ts"),
    (dict(amplitude=-1.0), "amplitude"),
    (dict(f0=-0.1), "f0"),
    (dict(f1=float("nan")), "finite"),
    (dict(duration=0.001), "shorter than one sample"),
])
def test_chirp_bad_inputs(kw, needle):
    with pytest.raises(SignalError) as ei:
        chirp(**{**PAPER_CHIRP, **kw})
    assert needle in one_line_error(ei)


# ------------------------------------------------------------------ PRBS
def minimal_period(x: np.ndarray) -> int:
    n = x.size
    for p in range(1, n):
        if np.array_equal(x[p:], x[:-p]):
            return p
    return n


@pytest.mark.parametrize("n_bits", [3, 4, 5, 6, 7, 8, 9, 10, 11, 12])
def test_prbs_is_maximum_length(n_bits):
    N = 2**n_bits - 1
    _, u = prbs(n_bits, TS, amplitude=1.0, length=3 * N)
    assert set(np.unique(u)) == {-1.0, 1.0}
    assert minimal_period(u) == N
    one = u[:N]
    assert np.sum(one > 0) == (N + 1) // 2  # one more +1 than -1
    # Circular autocorrelation of an m-sequence: N at lag 0, -1 at every other lag.
    r = np.real(np.fft.ifft(np.abs(np.fft.fft(one)) ** 2))
    assert r[0] == pytest.approx(N)
    np.testing.assert_allclose(r[1:], -1.0, atol=1e-9)


def test_prbs_clock_amplitude_offset_and_length():
    t, u = prbs(6, TS, amplitude=3.0, clock_samples=5, offset=0.5)
    assert u.size == 63 * 5 and t.size == u.size
    assert set(np.round(np.unique(u), 12)) == {-2.5, 3.5}
    bits = u.reshape(63, 5)
    assert np.all(bits == bits[:, :1])  # each bit held 5 samples
    _, v = prbs(6, TS, clock_samples=5, length=101)
    assert v.size == 101


def test_prbs_seed_is_a_cyclic_shift_and_deterministic():
    _, a = prbs(9, TS, seed=1)
    _, a2 = prbs(9, TS, seed=1)
    _, b = prbs(9, TS, seed=2)
    np.testing.assert_array_equal(a, a2)
    assert not np.array_equal(a, b)
    shifts = [k for k in range(a.size) if np.array_equal(np.roll(a, k), b)]
    assert len(shifts) == 1


@pytest.mark.parametrize("kw", [dict(n_bits=1), dict(n_bits=40), dict(n_bits=3.5), dict(clock_samples=0),
                                dict(amplitude=0.0), dict(length=0), dict(Ts=-1.0)])
def test_prbs_bad_inputs(kw):
    with pytest.raises(SignalError) as ei:
        prbs(**{"n_bits": 10, "Ts": TS, **kw})
    one_line_error(ei)


# ------------------------------------------------------------- multisine
def test_multisine_spectrum_peak_and_crest_factor():
    T = 20.0
    freqs = np.arange(1, 21) * (1.0 / T) * 2  # 0.1 .. 2 Hz, harmonics of 1/T
    t, u = multisine(freqs, T, TS, amplitude=5.0)
    assert t.size == 5000
    assert np.max(np.abs(u)) == pytest.approx(5.0)
    U = np.abs(np.fft.rfft(u)) / u.size
    f = np.fft.rfftfreq(u.size, TS)
    idx = np.round(freqs * T).astype(int)
    np.testing.assert_allclose(f[idx], freqs)
    lines = U[idx]
    np.testing.assert_allclose(lines, lines[0], rtol=1e-9)  # equal amplitudes
    others = np.delete(U, idx)
    assert others.max() < 1e-9 * lines[0]  # periodic record: no leakage
    cf_s = crest_factor(u)
    _, uz = multisine(freqs, T, TS, phases="zero")
    assert crest_factor(uz) == pytest.approx(math.sqrt(2 * freqs.size), rel=1e-6)
    assert cf_s < 2.0 < crest_factor(uz)


def test_multisine_random_phases_are_seeded():
    f = [0.1, 0.3, 0.7]
    _, a = multisine(f, 10.0, TS, seed=4, phases="random")
    _, b = multisine(f, 10.0, TS, seed=4, phases="random")
    _, c = multisine(f, 10.0, TS, seed=5, phases="random")
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.parametrize("freqs, kw, needle", [
    ([], {}, "at least one"),
    ([0.0, 1.0], {}, "positive"),
    ([1.0, 1.0], {}, "distinct"),
    ([1.0, 200.0], {}, "Nyquist"),
    ([1.0], dict(duration=0.0), "duration"),
    ([1.0], dict(phases="golden"), "phases"),
])
def test_multisine_bad_inputs(freqs, kw, needle):
    args = dict(duration=10.0, Ts=TS)
    args.update(kw)
    with pytest.raises(SignalError) as ei:
        multisine(freqs, **args)
    assert needle in one_line_error(ei)


# ------------------------------------------------------------------ steps
def test_steps_staircase():
    t, u = steps([0.0, 3.0, -3.0], [1.0, 2.0, 0.5], TS)
    assert u.size == 250 + 500 + 125
    assert np.all(u[:250] == 0) and np.all(u[250:750] == 3) and np.all(u[750:] == -3)
    np.testing.assert_allclose(np.diff(t), TS)
    _, v = steps([1.0, 2.0], 1.0, TS)
    assert v.size == 500


@pytest.mark.parametrize("args", [([], 1.0), ([1.0], 0.0), ([1.0, 2.0], [1.0]), ([np.nan], 1.0)])
def test_steps_bad_inputs(args):
    with pytest.raises(SignalError) as ei:
        steps(*args, TS)
    one_line_error(ei)


def test_crest_factor_of_constant_is_an_error():
    with pytest.raises(SignalError):
        crest_factor(np.ones(10))


# ------------------------------------------------------------- references
def test_step_from_rest_at_k0_zero():
    ref = step(0.8)
    t, r = ref.sample(TS)
    assert t.size == 5000 and ref.duration == 20.0
    assert np.all(r == 0.8)
    assert ref.t0 == 0.0 and ref.name == "step-0.8"  # unit-neutral: the unit is the plant's
    with pytest.raises(dataclasses.FrozenInstanceError):
        ref.duration = 3.0  # type: ignore[misc]


def test_step_later_and_from_an_offset():
    ref = step(0.05, duration=10.0, t_step=2.0, initial=0.1, name="micro")
    t, r = ref.sample(TS)
    k = int(round(2.0 / TS))
    assert np.all(r[:k] == 0.1) and np.all(r[k:] == pytest.approx(0.15))
    assert ref.t0 == 0.0  # departs from rest (0) at once because initial != 0
    assert step(0.05, duration=10.0, t_step=2.0).t0 == 2.0


def test_back_and_forth_is_the_papers_sequence():
    ref = back_and_forth(**PAPER_BF)
    assert ref.duration == 65.0
    t, r = ref.sample(TS)
    assert t.size == 16250
    expect = {0.0: 0.0, 4.996: 0.0, 5.0: 0.8, 14.996: 0.8, 15.0: -0.8, 25.0: 0.8, 35.0: -0.8,
              45.0: 0.8, 55.0: -0.8, 64.996: -0.8}
    for tt, lv in expect.items():
        assert r[int(round(tt / TS))] == pytest.approx(lv), tt
    assert np.count_nonzero(np.diff(r)) == 6
    assert ref.t0 == 5.0
    five = back_and_forth(**{**PAPER_BF, "n_steps": 5}, duration=55.0)
    assert five.sample(TS)[1][-1] == pytest.approx(0.8)
    # other sampling periods see the same instants
    t2, r2 = ref.sample(0.01)
    assert r2[499] == 0.0 and r2[500] == 0.8


def test_reference_from_array_round_trip_and_resampling():
    r = np.r_[np.zeros(10), np.ones(20)]
    ref = Reference.from_array(r, 0.01, "mine")
    t, rr = ref.sample(0.01)
    np.testing.assert_array_equal(rr, r)
    assert ref.duration == pytest.approx(0.3) and ref.t0 == pytest.approx(0.1)
    t5, r5 = ref.sample(0.005)  # zero-order hold
    assert r5.size == 60 and r5[19] == 0 and r5[20] == 1
    assert ref.to_dict()["n"] == 30


@pytest.mark.parametrize("call", [
    lambda: step(0.8, duration=0.0),
    lambda: step(0.8, duration=-1.0),
    lambda: step(0.8, duration=5.0, t_step=5.0),
    lambda: step(float("inf")),
    lambda: back_and_forth(**{**PAPER_BF, "period": 0.0}),
    lambda: back_and_forth(**{**PAPER_BF, "n_steps": 0}),
    lambda: back_and_forth(**PAPER_BF, duration=50.0),
    lambda: Reference.from_array([], 0.01, "x"),
    lambda: Reference.from_array([1.0, np.nan], 0.01, "x"),
    lambda: Reference.from_array([1.0], 0.0, "x"),
    lambda: step(0.8).sample(0.0),
    lambda: step(0.8, duration=0.001).sample(0.004),
])
def test_reference_bad_inputs(call):
    with pytest.raises(SignalError) as ei:
        call()
    one_line_error(ei)
