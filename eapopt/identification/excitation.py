"""What an input excites: its spectral lines, its persistent-excitation order and its band.

A signal is persistently exciting (PE) of order ``n`` when its spectrum is non-zero at ``n``
or more points of the two-sided frequency axis (Ljung, *System Identification*, 2nd ed.,
sec. 13.2): a constant is PE of order 1, one sinusoid of order 2, ``k`` sinusoids of order
``2k`` (``2k + 1`` with an offset), and a swept sine, a PRBS or noise of every order a record
can show.  The test here counts those points on the record's own spectrum, so it does not
depend on the signal's scale or on how finely it is sampled (a time-domain rank test
mistakes a smooth, oversampled sweep for a deficient input):

1. the periodogram of the mean-removed input with a 4-term Blackman-Harris window (side
   lobes 92 dB down, so a sinusoid leaks into its main lobe only);
2. bins whose power exceeds ``floor`` (default 1e-8, i.e. 80 dB below the largest bin) are
   *significant*; a run of adjacent significant bins ``w`` wide holds ``max(1, w - 11)``
   independent frequencies (a pure sinusoid fills one main lobe, at most 12 bins at the floor);
3. the order is twice the number of independent non-zero frequencies (a line at Nyquist
   counts once), plus one when the mean is significant (``mean^2 > floor * rms^2``, the
   mean weighted by the window, so that a record of non-integer periods has none).

The *excited band* is where the input's power is: the frequencies below which 0.5 % and
99.5 % of the mean-removed input's power lie (plain periodogram, so every part of the record
counts alike; 99 % of the power is inside the band).  A model is supported by the data in that
band and extrapolated outside it; an input whose band ends below a tenth of the Nyquist
frequency is reported as narrow-band.  A band that reaches past half the Nyquist frequency
supports the model up to Nyquist (:func:`supported_band`): 99 % of a white input's power always
ends a little below Nyquist, yet it excites every frequency.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from eapopt._util.spectra import cosine_window

__all__ = ["Excitation", "input_excitation", "persistent_excitation_order", "excited_band", "supported_band",
           "power_band",
           "NARROW_BAND_FRACTION"]

#: An input whose excited band ends below this fraction of the Nyquist frequency is narrow-band.
NARROW_BAND_FRACTION = 0.1
_MAIN_LOBE_BINS = 12  # width of the Blackman-Harris main lobe 80 dB down (at most, measured), in bins
_POWER_FRACTIONS = (5e-3, 1 - 5e-3)


@dataclass(frozen=True)
class Excitation:
    """The spectral content of one or several inputs.

    Attributes
    ----------
    pe_order : int
        Persistent-excitation order (number of two-sided spectral points; see the module).
    n_frequencies : int
        Independent non-zero frequencies found.
    f_lo_hz, f_hi_hz : float
        The excited band: 0.5 % and 99.5 % of the input's power lie below these.
    nyquist_hz : float
    narrow_band : bool
        ``f_hi_hz < NARROW_BAND_FRACTION * nyquist_hz``.
    """

    pe_order: int
    n_frequencies: int
    f_lo_hz: float
    f_hi_hz: float
    nyquist_hz: float
    narrow_band: bool

    @property
    def band_hz(self) -> tuple[float, float]:
        return (self.f_lo_hz, self.f_hi_hz)

    @property
    def supported_hz(self) -> tuple[float, float]:
        """The band where a fitted model is supported (:func:`supported_band`)."""
        return supported_band(self.f_lo_hz, self.f_hi_hz, self.nyquist_hz)

    def describe(self) -> str:
        """``"0.0333-1.03 Hz (0.82 % of the band to Nyquist, 125 Hz)"``."""
        frac = 100.0 * self.f_hi_hz / self.nyquist_hz if self.nyquist_hz > 0 else float("nan")
        return (f"{self.f_lo_hz:.4g}-{self.f_hi_hz:.4g} Hz ({frac:.3g} % of the band to Nyquist, "
                f"{self.nyquist_hz:.4g} Hz)")

    def to_dict(self) -> dict:
        return {"pe_order": self.pe_order, "n_frequencies": self.n_frequencies, "f_lo_hz": self.f_lo_hz,
                "f_hi_hz": self.f_hi_hz, "nyquist_hz": self.nyquist_hz, "narrow_band": self.narrow_band}


def _window(n: int) -> np.ndarray:
    return cosine_window("blackmanharris", n)


def _weighted_mean(u: np.ndarray, w: np.ndarray) -> float:
    """The mean of ``u`` as the window sees it (what leaks into the bins next to DC)."""
    return float(np.sum(u * w) / np.sum(w))


def _periodogram(u: np.ndarray) -> np.ndarray:
    """Blackman-Harris periodogram of ``u`` less its window-weighted mean (one-sided, bins 0..N/2)."""
    w = _window(u.size)
    return np.abs(np.fft.rfft((u - _weighted_mean(u, w)) * w)) ** 2


def _count_frequencies(P: np.ndarray, floor: float) -> tuple[int, bool]:
    """(independent non-zero frequencies, whether one of them is the Nyquist line)."""
    top = float(P.max()) if P.size else 0.0
    if top <= 0:
        return 0, False
    sig = P > floor * top
    sig[0] = False  # the mean is counted apart
    edges = np.diff(np.r_[0, sig.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)  # runs [start, end)
    if starts.size == 0:
        return 0, False
    n = int(np.sum(np.maximum(1, (ends - starts) - (_MAIN_LOBE_BINS - 1))))
    return n, bool(ends[-1] == sig.size)


def power_band(f_hz, power, fraction: float = 1 - 2 * _POWER_FRACTIONS[0]) -> tuple[float, float]:
    """``(f_lo, f_hi)``: the band (Hz) holding ``fraction`` of a spectrum's power above DC.

    The edges are where the cumulative power crosses ``(1 - fraction)/2`` and ``(1 + fraction)/2``
    of its total; ``(0, 0)`` for a spectrum without power above DC.
    """
    f = np.asarray(f_hz, float).reshape(-1)
    P = np.asarray(power, float).reshape(-1)
    keep = f > 0
    f, P = f[keep], P[keep]
    c = np.cumsum(P)
    if c.size == 0 or not c[-1] > 0:
        return 0.0, 0.0
    tail = (1.0 - fraction) / 2.0
    lo = f[min(int(np.searchsorted(c, tail * c[-1])), c.size - 1)]
    hi = f[min(int(np.searchsorted(c, (1.0 - tail) * c[-1])), c.size - 1)]
    return float(lo), float(hi)


def _band(u: np.ndarray, Ts: float) -> tuple[float, float]:
    return power_band(np.fft.rfftfreq(u.size, Ts), np.abs(np.fft.rfft(u - u.mean())) ** 2)


def _one(u, Ts: float, floor: float) -> tuple[int, int, float, float]:
    u = np.asarray(u, float).reshape(-1)
    if u.size < 2:
        return (1 if u.size and u[0] != 0 else 0), 0, 0.0, 0.0
    P = _periodogram(u)
    n, at_nyq = _count_frequencies(P, floor)
    rms = float(np.sqrt(np.mean(u ** 2)))
    has_mean = rms > 0 and _weighted_mean(u, _window(u.size)) ** 2 > floor * rms ** 2
    order = 2 * n - (1 if at_nyq else 0) + (1 if has_mean else 0)
    lo, hi = _band(u, Ts)
    return order, n, lo, hi


def supported_band(f_lo: float, f_hi: float, nyquist: float) -> tuple[float, float]:
    """``(f_lo, f_hi)``, or ``(f_lo, nyquist)`` when the excited band reaches past half the Nyquist frequency."""
    return (float(f_lo), float(nyquist) if f_hi >= 0.5 * nyquist else float(f_hi))


def input_excitation(inputs: Sequence, Ts: float, floor: float = 1e-8) -> Excitation:
    """The :class:`Excitation` of one input (an array) or of several (a sequence of arrays).

    With several experiments the order is the largest of one experiment's (a conservative
    count: the experiments' spectra are not merged) and the band spans all of them.
    """
    arrs = [inputs] if isinstance(inputs, np.ndarray) and np.ndim(inputs) == 1 else list(inputs)
    parts = [_one(u, Ts, floor) for u in arrs]
    order = max(p[0] for p in parts)
    nfreq = max(p[1] for p in parts)
    lows = [p[2] for p in parts if p[3] > 0]
    lo = min(lows) if lows else 0.0
    hi = max(p[3] for p in parts)
    nyq = 0.5 / Ts
    return Excitation(int(order), int(nfreq), lo, hi, nyq, bool(0 < hi < NARROW_BAND_FRACTION * nyq))


def persistent_excitation_order(u, max_order: int, floor: float = 1e-8) -> int:
    """Persistent-excitation order of ``u``, capped at ``max_order`` (the module's spectral count).

    A constant is of order 1, one sinusoid of order 2, ``k`` sinusoids of order ``2k`` (+1
    with an offset); a chirp, a PRBS or noise reach the cap.  ``u = 0`` is of order 0.
    """
    u = np.asarray(u, float).reshape(-1)
    if not np.any(u):
        return 0
    return int(min(_one(u, 1.0, floor)[0], max_order))


def excited_band(exps) -> Excitation:
    """The :class:`Excitation` of the inputs of a set of experiments (one ``Ts``)."""
    exps = list(exps)
    return input_excitation([d.u for d in exps], exps[0].Ts)
