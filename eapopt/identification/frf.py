"""Frequency-domain views of data and of a fit: input/output spectra, |G| with its uncertainty."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data import IOData
from .pem import PredictorSpec
from .result import FitResult

__all__ = ["IOSpectrum", "io_spectrum", "excited_band", "FrequencyBand", "frequency_response_band"]

#: Share of the input's energy (above DC) that :func:`excited_band` keeps.
EXCITED_ENERGY = 0.999


def excited_band(f_hz, U, energy: float = EXCITED_ENERGY) -> tuple[float, float]:
    """``(f_lo, f_hi)``: the band (Hz) that holds ``energy`` of the input's energy above DC.

    The edges are where the cumulative ``|U|^2`` crosses ``(1 - energy)/2`` and
    ``(1 + energy)/2`` of its total; the whole band up to Nyquist for an input without energy.
    """
    f = np.asarray(f_hz, float)
    p = np.asarray(U, float) ** 2
    keep = f > 0
    f, p = f[keep], p[keep]
    if f.size == 0:
        return 0.0, 0.0
    c = np.cumsum(p)
    if not c[-1] > 0:
        return float(f[0]), float(f[-1])
    c = c / c[-1]
    lo = float(f[min(np.searchsorted(c, (1 - energy) / 2), f.size - 1)])
    hi = float(f[min(np.searchsorted(c, (1 + energy) / 2), f.size - 1)])
    return lo, hi


@dataclass(frozen=True)
class IOSpectrum:
    """Single-sided FFT magnitudes of an experiment's input and output (Fig. 5), with the
    band the input excites (:func:`excited_band`) and the units of (u, y)."""

    name: str
    f_hz: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    units: tuple[str, str] = ("", "")

    @property
    def excited_hz(self) -> tuple[float, float]:
        """The band holding 99.9 % of the input's energy (Hz)."""
        return excited_band(self.f_hz, self.U)

    @property
    def nyquist_hz(self) -> float:
        return float(self.f_hz[-1]) if self.f_hz.size else 0.0

    def to_dict(self) -> dict:
        return {"name": self.name, "f_hz": self.f_hz.tolist(), "U": self.U.tolist(), "Y": self.Y.tolist(),
                "units": list(self.units), "excited_hz": list(self.excited_hz)}


def io_spectrum(data: IOData) -> IOSpectrum:
    """|FFT| of u and y (means removed), scaled by 2/N, for frequencies up to Nyquist."""
    n = data.n
    f = np.fft.rfftfreq(n, data.Ts)
    U = 2 * np.abs(np.fft.rfft(data.u - data.u.mean())) / n
    Y = 2 * np.abs(np.fft.rfft(data.y - data.y.mean())) / n
    return IOSpectrum(data.name, f, U, Y, tuple(data.units[1:]))


@dataclass(frozen=True)
class FrequencyBand:
    """Frequency response of G with a delta-method standard deviation of |G| and phase."""

    f_hz: np.ndarray
    mag: np.ndarray
    mag_std: np.ndarray
    phase_deg: np.ndarray
    phase_std_deg: np.ndarray
    gain_unit: str = ""

    def to_dict(self) -> dict:
        d = {k: np.asarray(getattr(self, k)).tolist() for k in ("f_hz", "mag", "mag_std", "phase_deg", "phase_std_deg")}
        d["gain_unit"] = self.gain_unit
        return d


def _lowest_excited_hz(result: FitResult) -> float:
    """The lowest frequency the estimation inputs excite (:func:`excited_band`), else 1/record."""
    los = []
    for s in result.signals:
        if s.role == "estimation" and s.u is not None and len(s.u) > 2:
            f = np.fft.rfftfreq(len(s.u), result.model.Ts)
            los.append(excited_band(f, np.abs(np.fft.rfft(np.asarray(s.u) - np.mean(s.u))))[0])
    lo = min((x for x in los if x > 0), default=0.0)
    return lo if lo > 0 else 1.0 / (max(result.n_samples, 2) * result.model.Ts)


def frequency_response_band(result: FitResult, f_hz=None) -> FrequencyBand:
    """|G|, phase and their 1-sigma uncertainty from the parameter covariance.

    ``f_hz`` defaults to 400 log-spaced frequencies from the lowest frequency the estimation
    data excite (:func:`excited_band`) up to Nyquist.
    """
    m = result.model
    if f_hz is None:
        f_hz = np.logspace(np.log10(_lowest_excited_hz(result)), np.log10(0.5 / m.Ts), 400)
    f = np.asarray(f_hz, float)
    G = m.frequency_response(f)
    spec = PredictorSpec(*(result.orders.get(k, 0) for k in ("na", "nb", "nc", "nd", "nf", "nk")))
    th = np.asarray(result.theta, float)
    h = 1e-7 * np.maximum(1.0, np.abs(th))
    dG = np.zeros((f.size, th.size), complex)
    for i in range(th.size):
        tp = th.copy()
        tp[i] += h[i]
        pol = spec.polys(tp)
        zinv = np.exp(-2j * np.pi * f * m.Ts)
        num = np.r_[np.zeros(m.nk), pol["B"]]
        den = np.convolve(pol["A"], pol["F"])
        Gp = np.polyval(num[::-1], zinv) / np.polyval(den[::-1], zinv)
        dG[:, i] = (Gp - G) / h[i]
    cov = np.asarray(result.covariance)
    mag = np.abs(G)
    gm = np.real(np.conj(G)[:, None] * dG) / np.maximum(mag[:, None], 1e-300)
    gp = np.imag(dG / G[:, None])
    ms = np.sqrt(np.maximum(np.einsum("fi,ij,fj->f", gm, cov, gm), 0))
    ps = np.sqrt(np.maximum(np.einsum("fi,ij,fj->f", gp, cov, gp), 0))
    return FrequencyBand(f, mag, ms, np.degrees(np.unwrap(np.angle(G))), np.degrees(ps), m.gain_unit)
