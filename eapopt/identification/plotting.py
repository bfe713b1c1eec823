"""Matplotlib figures of an identification.  Takes result objects, computes nothing.

* :func:`plot_measured_vs_model` - measured output and model simulation (paper Fig. 6),
  from :attr:`FitResult.signals`;
* :func:`plot_io_fft` - FFT magnitudes of output and input (paper Fig. 5), from
  :class:`~eapopt.identification.frf.IOSpectrum`;
* :func:`plot_residual_correlations` - residual autocorrelation and input
  cross-correlation with the 99% bounds, from
  :class:`~eapopt.identification.residual_tests.ResidualAnalysis`;
* :func:`plot_bode_band` - Bode plot with a +-2 sigma band, from
  :class:`~eapopt.identification.frf.FrequencyBand`, overlaid with what the data show
  (:class:`~eapopt.identification.frf.EmpiricalFRF`: the Welch estimate, its 95 % band and its
  coherence) and the excited band shaded;
* :func:`plot_hysteresis_loops` - the identified hysteresis ``Gamma[u]`` against ``u`` (the minor
  loops of the estimation input and the major loop) and its inverse, of a Hammerstein fit;
* :func:`plot_drift` - each quantity of a drift report in each experiment, with error bars.

Each returns the Figure and, given ``path``, saves it as PNG atomically.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from eapopt._util.files import atomic_write  # noqa: E402
from eapopt.data.units import label  # noqa: E402

__all__ = ["plot_measured_vs_model", "plot_io_fft", "plot_residual_correlations", "plot_bode_band", "plot_drift",
           "plot_hysteresis_loops"]


def _done(fig, axes, path, close: bool, dpi: int = 130):
    """Grid the axes, lay out, save atomically when a path is given, close if asked."""
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    if path is not None:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight"),
                     suffix=".png")
        if close:
            plt.close(fig)
    return fig


def plot_measured_vs_model(result, *, path: str | os.PathLike | None = None, close: bool = True):
    """Measured output vs the model's simulated output for every stored experiment, and their difference."""
    sigs = [s for s in result.signals if s.y_sim is not None]
    n = max(len(sigs), 1)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.8 * n), squeeze=False)
    fits = {f.name: f.simulation_fit for f in tuple(result.estimation) + tuple(result.validation)}
    kind = (f"Hammerstein ({result.hysteresis.n_plays} plays) + {result.structure.upper()}"
            if getattr(result, "hysteresis", None) is not None else result.structure.upper())
    for ax, s in zip(axes[:, 0], sigs):
        ax.plot(s.t, s.y, color="0.45", lw=1.6, label="measured")
        ax.plot(s.t, s.y_sim, "C0", lw=0.9, label=f"{kind} model (simulated)")
        ax.plot(s.t, s.y - s.y_sim, "C3", lw=0.6, label="measured - model")
        f = fits.get(s.name)
        ax.set_title(f"{s.role}: {s.name}" + (f" - fit {f:.2f} %" if f is not None else ""))
        ax.set_ylabel(label("output y", result.model.output_unit))
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    return _done(fig, (), path, close)


def plot_io_fft(spectrum, *, f_max: float | None = None, path=None, close: bool = True):
    """FFT magnitude of the output (top) and the input (bottom), as the paper's Fig. 5.

    ``f_max`` (Hz) defaults to twice the top of the band the input excites
    (``spectrum.excited_hz``), at most Nyquist: the range where the data say something.
    """
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5))
    f = spectrum.f_hz
    if f_max is None:
        f_max = min(2.0 * spectrum.excited_hz[1], spectrum.nyquist_hz) or spectrum.nyquist_hz
    keep = f <= f_max
    u_unit, y_unit = spectrum.units
    a1.plot(f[keep], spectrum.Y[keep], "C0")
    a1.set_ylabel(label("|Y|", y_unit))
    a1.set_title(f"(a) FFT magnitude of the measured output{' - ' + spectrum.name if spectrum.name else ''}")
    a2.plot(f[keep], spectrum.U[keep], "C1")
    a2.set_ylabel(label("|U|", u_unit))
    a2.set_xlabel("frequency (Hz)")
    a2.set_title("(b) FFT magnitude of the input")
    return _done(fig, (a1, a2), path, close)


def plot_residual_correlations(ra, *, path=None, close: bool = True):
    """Residual autocorrelation (top) and residual-input cross-correlation (bottom)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5))
    a1.stem(ra.lags, ra.autocorr, basefmt=" ")
    a1.axhline(ra.auto_bound, color="r", ls="--", lw=0.8)
    a1.axhline(-ra.auto_bound, color="r", ls="--", lw=0.8)
    a1.set_title(f"residual autocorrelation ({ra.confidence:.0%} bounds) - "
                 f"{'white' if ra.auto_pass else 'NOT white'}")
    a1.set_xlabel("lag (samples)")
    if ra.has_input:
        a2.stem(ra.cross_lags, ra.crosscorr, basefmt=" ")
        a2.axhline(ra.cross_bound, color="r", ls="--", lw=0.8)
        a2.axhline(-ra.cross_bound, color="r", ls="--", lw=0.8)
        a2.set_title(f"cross-correlation residuals/input - "
                     f"{'independent' if ra.cross_pass else 'CORRELATED'}")
    else:
        a2.text(0.5, 0.5, "no input (time series)", ha="center", va="center", transform=a2.transAxes)
    a2.set_xlabel("lag (samples, u leads e for positive lags)")
    return _done(fig, (a1, a2), path, close)


def plot_bode_band(band, *, n_sigma: float = 2.0, frf=None, path=None, close: bool = True):
    """Bode magnitude/phase of G with a +-n_sigma band from the parameter covariance.

    With ``frf`` (:class:`~eapopt.identification.frf.EmpiricalFRF`, e.g. ``FitResult.frf``) the data's
    own estimate is drawn over it with its 95 % band, the excited band is shaded, and a third
    panel shows the coherence: where the model is supported and where it is extrapolated.
    """
    rows = 3 if frf is not None else 2
    fig, axes = plt.subplots(rows, 1, figsize=(8, 7.5 if frf is not None else 6), sharex=True,
                             gridspec_kw={"height_ratios": [3, 2, 1.2][:rows]})
    a1, a2 = axes[0], axes[1]
    f = band.f_hz
    mag = band.mag
    lo = np.maximum(mag - n_sigma * band.mag_std, mag * 1e-6)
    hi = mag + n_sigma * band.mag_std
    a1.loglog(f, mag, "C0", label="|G| (model)")
    a1.fill_between(f, lo, hi, color="C0", alpha=0.25, label=f"+-{n_sigma:g} sigma (parameter covariance)")
    a1.set_ylabel(label("|G|", band.gain_unit))
    top = np.max(hi[np.isfinite(hi)])
    a2.semilogx(f, band.phase_deg, "C0")
    a2.fill_between(f, band.phase_deg - n_sigma * band.phase_std_deg, band.phase_deg + n_sigma * band.phase_std_deg,
                    color="C0", alpha=0.25)
    if frf is not None:
        top = max(top, _overlay_frf(axes, frf, f))
    # a band whose lower edge reaches zero (|G| - n sigma < 0) would stretch the log axis
    a1.set_ylim(np.min(mag) / 10.0, top * 2.0)
    a1.set_xlim(f[0], f[-1])
    a1.legend(loc="best", fontsize=8)
    a2.set_ylabel("phase (deg)")
    axes[-1].set_xlabel("frequency (Hz)")
    for a in axes:
        a.grid(True, which="both", alpha=0.3)
    return _done(fig, (), path, close)


def _overlay_frf(axes, frf, f_model, min_coherence: float = 0.5) -> float:
    """Draw the data's estimate, its 95 % band and coherence; shade the excited band; the top |G| drawn.

    Frequencies where the coherence is below ``min_coherence`` carry mostly noise: drawn faint,
    without their band, and left out of the axis limits.
    """
    lo_b, hi_b = frf.band_hz
    keep = frf.f_hz >= f_model[0]
    fe, mag, coh = frf.f_hz[keep], frf.mag[keep], frf.coherence[keep]
    m_lo, m_hi = (x[keep] for x in frf.mag_bounds())
    good = coh >= min_coherence
    a1, a2 = axes[0], axes[1]
    a1.loglog(fe[~good], mag[~good], ".", color="0.75", ms=2, label=f"data, coherence < {min_coherence:g}")
    a1.loglog(fe[good], mag[good], ".", color="C3", ms=4, label="data (Welch H1)")
    band = np.where(good, m_hi, np.nan)
    a1.fill_between(fe, np.where(good, np.maximum(m_lo, mag * 1e-3), np.nan), band, color="C3", alpha=0.2,
                    label=f"{frf.level:.0%} band of the data")
    ph = frf.phase_deg[keep]
    ph = ph + 360.0 * np.round((np.interp(fe, f_model, _model_phase(axes[1])) - ph) / 360.0)
    a2.semilogx(fe[~good], ph[~good], ".", color="0.75", ms=2)
    a2.semilogx(fe[good], ph[good], ".", color="C3", ms=4)
    axes[2].semilogx(fe, coh, "C3", lw=1)
    axes[2].axhline(min_coherence, color="0.5", ls=":", lw=0.8)
    axes[2].set_ylabel("coherence")
    axes[2].set_ylim(0, 1.05)
    for a in axes:
        a.axvspan(max(lo_b, f_model[0]), hi_b, color="gold", alpha=0.15, lw=0,
                  label="excited band (99 % of the input power)" if a is a1 else None)
    a1.set_title(f"supported {lo_b:.3g}-{hi_b:.3g} Hz; above it the model is extrapolated", fontsize=9)
    finite = band[np.isfinite(band)]
    return float(np.max(finite)) if finite.size else 0.0


def _model_phase(ax) -> np.ndarray:
    """The model's phase curve (the first line of the phase axes), to unwrap the data's onto it."""
    return np.asarray(ax.get_lines()[0].get_ydata(), float)


def plot_hysteresis_loops(result, *, path: str | os.PathLike | None = None, close: bool = True):
    """``Gamma[u]`` against ``u`` on the estimation input and on the major loop, and the inverse operator."""
    m = result.model
    op = m.operator
    lo, hi = m.input_range
    unit = m.input_unit
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    for s in result.signals:
        if s.role == "estimation":
            a1.plot(s.u, op.apply(s.u), color="0.65", lw=0.5)
    u, g = op.loop(lo, hi)
    a1.plot(u, g, "C0", lw=1.6, label="major loop")
    a1.plot([lo, hi], [lo, hi], "k:", lw=0.8, label="no hysteresis")
    h = result.hysteresis
    ratio = f"{100 * h.ratio:.3g} +- {100 * h.ratio_std:.2g} %" if h is not None else f"{100 * m.hysteresis_ratio():.3g} %"
    a1.set_title(f"identified hysteresis ({op.n_plays} plays): ratio {ratio}")
    a1.set_xlabel(label("input u", unit))
    a1.set_ylabel(label("Gamma[u]", unit))
    a1.legend(loc="upper left", fontsize=8)
    inv = op.inverse()
    gu, gi = inv.loop(float(np.min(g)), float(np.max(g)))
    a2.plot(gu, gi, "C1", lw=1.6, label="inverse (compensator)")
    a2.plot(gu, op.apply(gi), "C2--", lw=1.0, label="Gamma[inverse[v]] = v")
    a2.set_title("closed-form inverse")
    a2.set_xlabel(label("desired Gamma v", unit))
    a2.set_ylabel(label("drive u", unit))
    a2.legend(loc="upper left", fontsize=8)
    return _done(fig, (a1, a2), path, close)


def plot_drift(report, *, n_sigma: float = 2.0, path: str | os.PathLike | None = None, close: bool = True):
    """Each quantity of a :class:`~eapopt.identification.drift.DriftReport` in each experiment, with
    ``n_sigma`` standard-error bars; the title gives the change from the reference and its z."""
    qs = report.quantities
    n = max(len(qs), 1)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.9 * rows), squeeze=False)
    x = np.arange(len(report.names))
    for ax, q in zip(axes.flat, qs):
        ax.errorbar(x, q.values, yerr=n_sigma * np.asarray(q.std), fmt="o", color="C0", capsize=4)
        ax.set_xticks(x)
        ax.set_xlim(-0.5, len(x) - 0.5)
        ax.set_xticklabels(report.names, fontsize=8)
        ax.set_ylabel(label(q.label.split(": ")[-1], q.unit) if q.unit else q.label.split(": ")[-1], fontsize=8)
        last = report.change(q.key, len(report.names) - 1)
        mark = "significant" if last.significant else "not significant"
        ax.set_title(f"{q.label}\nx{last.factor:.3g} +- {last.factor_std:.2g}, z = {last.z:+.3g} ({mark})",
                     fontsize=8, color="C3" if last.significant else "k")
    for ax in list(axes.flat)[len(qs):]:
        ax.set_visible(False)
    fig.suptitle(f"drift from {report.names[0]} (bars: +-{n_sigma:g} standard errors)", fontsize=9)
    return _done(fig, [a for a in axes.flat if a.get_visible()], path, close)
