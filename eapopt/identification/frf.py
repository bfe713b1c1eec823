"""Frequency-domain views of data and of a fit: input/output spectra, |G| with its uncertainty,
and the non-parametric frequency response the data themselves show (:func:`empirical_frf`).

:func:`empirical_frf` is the Welch H1 estimate ``G = P_uy / P_uu`` (Welch estimates as scipy.signal ``csd`` and
``welch``, Hann windows with 50 % overlap, the cross and auto spectra summed over the
experiments) with the coherence ``gamma^2 = |P_uy|^2 / (P_uu P_yy)``.  Its random error is the
normalised error of Bendat and Piersol (*Random Data*, 4th ed., eqs. 9.52 and 9.90): the
standard deviation of ``|G|`` relative to ``|G|`` and of the phase (rad) are both
``eps = sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d))``, ``n_d`` the number of averaged segments;
the band ``|G| (1 +- z eps)`` with ``z = 1.96`` is the 95 % band of each frequency (a normal
approximation).  The segment length is a power of two giving at least 20 frequencies inside the
excited band and at least 1/16 of the record, but at most a quarter of it (seven averages).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eapopt._util.quantiles import normal_quantile
from eapopt._util.spectra import cross_spectral_density
from eapopt.data.iodata import IOData
from eapopt.identification.excitation import Excitation, excited_band, power_band
from eapopt.identification.pem import PredictorSpec
from eapopt.identification.result import FitResult

__all__ = ["IOSpectrum", "io_spectrum", "FrequencyBand", "frequency_response_band", "EmpiricalFRF", "empirical_frf"]

#: Share of the input's power (above DC) that the figures' frequency range keeps.
PLOT_POWER_FRACTION = 0.999


@dataclass(frozen=True)
class IOSpectrum:
    """Single-sided FFT magnitudes of an experiment's input and output (Fig. 5), with the
    band the input excites (:func:`.excitation.power_band`) and the units of (u, y)."""

    name: str
    f_hz: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    units: tuple[str, str] = ("", "")

    @property
    def excited_hz(self) -> tuple[float, float]:
        """The band holding 99.9 % of the input's power (Hz; :data:`PLOT_POWER_FRACTION`)."""
        return power_band(self.f_hz, np.asarray(self.U) ** 2, PLOT_POWER_FRACTION)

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
    """The lowest frequency the estimation inputs excite (:func:`.excitation.power_band`), else 1/record."""
    los = []
    for s in result.signals:
        if s.role == "estimation" and s.u is not None and len(s.u) > 2:
            f = np.fft.rfftfreq(len(s.u), result.model.Ts)
            u = np.asarray(s.u, float)
            los.append(power_band(f, np.abs(np.fft.rfft(u - u.mean())) ** 2, PLOT_POWER_FRACTION)[0])
    lo = min((x for x in los if x > 0), default=0.0)
    return lo if lo > 0 else 1.0 / (max(result.n_samples, 2) * result.model.Ts)


@dataclass(frozen=True)
class EmpiricalFRF:
    """The frequency response the data show (Welch H1), with its coherence and 95 % band.

    Attributes
    ----------
    f_hz : numpy.ndarray
        Frequencies (0 excluded).
    G : numpy.ndarray
        Complex estimate ``P_uy / P_uu``.
    coherence : numpy.ndarray
        ``gamma^2`` in [0, 1].
    rel_error : numpy.ndarray
        ``eps``: 1-sigma error of ``|G|`` relative to ``|G|`` and of the phase in rad.
    n_segments : int
        Segments averaged (all experiments).
    nperseg : int
    band_hz : (float, float)
        The excited band of the inputs (:mod:`.excitation`).
    level : float
        Confidence level of :meth:`mag_bounds` (0.95).
    """

    f_hz: np.ndarray
    G: np.ndarray
    coherence: np.ndarray
    rel_error: np.ndarray
    n_segments: int
    nperseg: int
    band_hz: tuple[float, float]
    level: float = 0.95

    @property
    def mag(self) -> np.ndarray:
        return np.abs(self.G)

    @property
    def phase_deg(self) -> np.ndarray:
        return np.degrees(np.unwrap(np.angle(self.G)))

    def mag_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The ``level`` band of ``|G|``: ``|G| (1 -+ z eps)`` (the lower edge kept above 0)."""
        z = normal_quantile(0.5 + self.level / 2)
        m = self.mag
        return np.maximum(m * (1 - z * self.rel_error), 0.0), m * (1 + z * self.rel_error)

    def in_band(self) -> np.ndarray:
        """Frequencies inside the excited band."""
        lo, hi = self.band_hz
        return (self.f_hz >= lo) & (self.f_hz <= hi)

    def to_dict(self) -> dict:
        lo, hi = self.mag_bounds()
        return {"f_hz": self.f_hz.tolist(), "mag": self.mag.tolist(), "phase_deg": self.phase_deg.tolist(),
                "coherence": self.coherence.tolist(), "rel_error": self.rel_error.tolist(), "mag_lo": lo.tolist(),
                "mag_hi": hi.tolist(), "n_segments": self.n_segments, "nperseg": self.nperseg,
                "band_hz": list(self.band_hz), "level": self.level}


def _segment_length(N: int, fs: float, band: tuple[float, float]) -> int:
    """A power of two: at least 20 Welch frequencies inside the excited band and at least N/16
    (the Hann window's leakage biases a resonance), but at most N/4 (seven averages at least:
    the coherence of fewer is meaningless)."""
    width = max(band[1] - band[0], fs / N)
    want = max(20.0 * fs / width, N / 16.0, 64.0)
    top = max(2 ** int(math.floor(math.log2(max(N / 4.0, 1.0)))), 8)
    return int(min(2 ** int(math.ceil(math.log2(want))), top, N))


def empirical_frf(data, nperseg: int | None = None, excitation: Excitation | None = None) -> EmpiricalFRF:
    """The Welch H1 frequency response of one or several experiments (the module docstring).

    Parameters
    ----------
    data : IOData, ExperimentSet or iterable of IOData
        Experiments of one sampling period (offsets matter only at f = 0, which is left out).
    nperseg : int, optional
        Welch segment length (default: about 20 frequencies in the excited band).
    excitation : Excitation, optional
        :func:`~.excitation.excited_band` of these experiments, when the caller has it already.
    """
    from eapopt.data.iodata import as_experiments

    exps = list(as_experiments(data))
    Ts = exps[0].Ts
    fs = 1.0 / Ts
    ex = excited_band(exps) if excitation is None else excitation
    n = nperseg or _segment_length(min(d.n for d in exps), fs, ex.band_hz)
    Puu = Pyy = Puy = 0.0
    nseg = 0
    for d in exps:
        m = min(n, d.n)
        f, puu = cross_spectral_density(d.u, d.u, fs, m, m // 2)
        _, pyy = cross_spectral_density(d.y, d.y, fs, m, m // 2)
        _, puy = cross_spectral_density(d.u, d.y, fs, m, m // 2)
        puu, pyy = puu.real, pyy.real
        k = 1 + max(d.n - m, 0) // (m - m // 2)
        Puu, Pyy, Puy = Puu + k * puu, Pyy + k * pyy, Puy + k * puy
        nseg += k
    keep = f > 0
    with np.errstate(all="ignore"):
        G = Puy[keep] / Puu[keep]
        coh = np.clip(np.abs(Puy[keep]) ** 2 / (Puu[keep] * Pyy[keep]), 0.0, 1.0)
        eps = np.sqrt(1.0 - coh) / (np.sqrt(coh) * math.sqrt(2.0 * nseg))
    coh = np.nan_to_num(coh, nan=0.0)
    eps = np.where(np.isfinite(eps), eps, np.inf)
    return EmpiricalFRF(f[keep], G, coh, eps, int(nseg), int(n), ex.band_hz)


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
