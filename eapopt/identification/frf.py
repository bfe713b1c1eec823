"""Frequency-domain views of data and of a fit: input/output spectra, |G| with its uncertainty."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data import IOData
from .pem import PredictorSpec
from .result import FitResult

__all__ = ["IOSpectrum", "io_spectrum", "FrequencyBand", "frequency_response_band"]


@dataclass(frozen=True)
class IOSpectrum:
    """Single-sided FFT magnitudes of an experiment's input and output (Fig. 5)."""

    name: str
    f_hz: np.ndarray
    U: np.ndarray
    Y: np.ndarray

    def to_dict(self) -> dict:
        return {"name": self.name, "f_hz": self.f_hz.tolist(), "U": self.U.tolist(), "Y": self.Y.tolist()}


def io_spectrum(data: IOData) -> IOSpectrum:
    """|FFT| of u and y (means removed), scaled by 2/N, for frequencies up to Nyquist."""
    n = data.n
    f = np.fft.rfftfreq(n, data.Ts)
    U = 2 * np.abs(np.fft.rfft(data.u - data.u.mean())) / n
    Y = 2 * np.abs(np.fft.rfft(data.y - data.y.mean())) / n
    return IOSpectrum(data.name, f, U, Y)


@dataclass(frozen=True)
class FrequencyBand:
    """Frequency response of G with a delta-method standard deviation of |G| and phase."""

    f_hz: np.ndarray
    mag: np.ndarray
    mag_std: np.ndarray
    phase_deg: np.ndarray
    phase_std_deg: np.ndarray

    def to_dict(self) -> dict:
        return {k: np.asarray(getattr(self, k)).tolist()
                for k in ("f_hz", "mag", "mag_std", "phase_deg", "phase_std_deg")}


def frequency_response_band(result: FitResult, f_hz=None) -> FrequencyBand:
    """|G|, phase and their 1-sigma uncertainty from the parameter covariance."""
    m = result.model
    if f_hz is None:
        f_hz = np.logspace(-3, np.log10(0.5 / m.Ts), 400)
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
    return FrequencyBand(f, mag, ms, np.degrees(np.unwrap(np.angle(G))), np.degrees(ps))
