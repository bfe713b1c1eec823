"""Matplotlib figures of closed-loop results.  Takes result objects, computes nothing.

Every function returns the ``matplotlib.figure.Figure`` and, given ``path``, also
saves it as PNG (atomically).  The Agg backend is used, so no display is needed.
"""

from __future__ import annotations

import os
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from eapopt._util.files import atomic_write  # noqa: E402
from eapopt.data.units import label as unit_label  # noqa: E402
from eapopt.loop.metrics import band_halfwidth  # noqa: E402

__all__ = ["save_figure", "plot_responses", "plot_bode", "plot_nyquist", "plot_metric_bars", "transient_end",
           "time_scale"]

_STYLES = ("-", "--", "-.", ":")


def save_figure(fig, path: str | os.PathLike, dpi: int = 130) -> None:
    """Save ``fig`` as PNG atomically and close it."""
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight"), suffix=".png")
    plt.close(fig)


def _finish(fig, ax, title: str, path):
    """Title the top axes, lay out, and save when a path is given."""
    if title:
        ax.set_title(title)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


#: A signal still moves while it is farther than this fraction of its span from its final value.
_ACTIVE_FRACTION = 0.01


#: The signals :func:`transient_end` looks at by default: reference, output, applied input.
_SIGNALS = ("r", "y", "usat")
#: A drive that still moves past this many times the output's window gets a panel of its own.
_SLOW_DRIVE_RATIO = 4.0


def transient_end(sims: Sequence, signals: Sequence[str] = _SIGNALS) -> float:
    """The time (s) after which none of ``signals`` of any simulation moves by more than 1 % of
    its span from its final value: where the transient ends.

    Parameters
    ----------
    sims : sequence of SimResult
        The simulations.
    signals : sequence of str, optional
        The ``SimResult`` fields looked at (default reference, output and applied input;
        ``("r", "y")``: where the output's transient ends).
    """
    end = 0.0
    for s in sims:
        t = np.asarray(s.t, float)
        k = 0
        for x in (getattr(s, name) for name in signals):
            x = np.asarray(x, float)
            if not np.all(np.isfinite(x)):
                return float(t[-1])
            span = float(np.ptp(x))
            if span > 0:
                moving = np.flatnonzero(np.abs(x - x[-1]) > _ACTIVE_FRACTION * span)
                k = max(k, int(moving[-1]) + 1 if moving.size else 0)
        end = max(end, float(t[min(k, t.size - 1)]))
    return end


def time_scale(span_s: float) -> tuple[float, str]:
    """(factor, unit) to show times over ``span_s`` seconds: s, ms or us."""
    if span_s < 2e-5:
        return 1e6, "us"
    if span_s < 2e-2:
        return 1e3, "ms"
    return 1.0, "s"


def _time_window(sims: Sequence, signals: Sequence[str] = _SIGNALS) -> tuple[float, float]:
    """(start, end) of the time axis: the record's start to a quarter past the transient's end
    of ``signals`` (and 10 samples), never past the record."""
    t = np.asarray(sims[0].t, float)
    t_end = max(float(np.asarray(s.t)[-1]) for s in sims)
    active = transient_end(sims, signals)
    ts = float(t[1] - t[0]) if t.size > 1 else 0.0
    return float(t[0]), min(t_end, t[0] + 1.25 * (active - t[0]) + 10 * ts)


def _drive_limits(ax, limits, sims, unit: str, u0: float = 0.0) -> None:
    """The drive limits as dotted lines where they are on the input axis' scale (within one span
    of the applied input), else named at the axis edge they lie beyond; ``u0`` shifts deviation
    limits to the absolute axis of a design with an operating point."""
    lo = u0 + min(float(np.min(s.usat)) for s in sims)
    hi = u0 + max(float(np.max(s.usat)) for s in sims)
    span = max(hi - lo, 1e-12 * max(abs(lo), abs(hi), 1.0))
    for v in limits:
        if not np.isfinite(v):
            continue
        v = u0 + v
        if lo - span <= v <= hi + span:
            ax.axhline(v, color="0.4", ls=":", lw=1.0)
            ax.annotate(f"limit {v:g}{' ' + unit if unit else ''}", (1.0, v), xycoords=("axes fraction", "data"),
                        xytext=(-4, 2), textcoords="offset points", ha="right", fontsize=7, color="0.3")
        else:
            top = v > hi
            ax.annotate(f"limit {v:g}{' ' + unit if unit else ''} {'above' if top else 'below'} the axis",
                        (1.0, 1.0 if top else 0.0), xycoords="axes fraction", xytext=(-4, -10 if top else 3),
                        textcoords="offset points", ha="right", fontsize=7, color="0.3")


def plot_responses(sims: Sequence, labels: Sequence[str] | None = None, *, title: str = "",
                   limits: tuple[float, float] | None = None, band: float | None = None, path=None,
                   halfwidth=None):
    """Output (top) and applied input (below it) of several simulations (paper Fig. 8).

    The time axis ends a quarter past the end of the transient (:func:`transient_end`), in s,
    ms or us as its length needs; drive limits are drawn where they are on the input's scale
    and named at the edge otherwise.  When the drive still moves long after the output has
    settled (more than :data:`_SLOW_DRIVE_RATIO` times the output's window: a slow creep the
    loop compensates), the two panels show the output's transient and a third panel the
    applied input over the whole of its movement, the first panels' window shaded.

    Parameters
    ----------
    sims : sequence of SimResult
        The axes carry the units of the first one's plant (``SimResult.units``).
    labels : sequence of str, optional
        Names for the legend (default: each design's label).
    title : str
        The figure's title.
    limits : (float, float), optional
        Drive limits to mark on the input axes.
    band : float, optional
        Settling band (fraction of each step) to shade around the reference.
    path : str or path-like, optional
        Save the PNG here (atomically).
    halfwidth : array_like, optional
        The band's half-width per sample (:func:`eapopt.loop.metrics.halfwidths` of the
        scenario's metrics: a load test's band is ``band |G(1) d|``); default ``band`` times
        each step of the reference.

    A design with an operating point (``PID.offsets``, the first simulation's) is drawn in absolute
    units: ``y0 + y``, ``y0 + r`` and ``u0 + usat``, the axes saying so.
    """
    labels = list(labels) if labels is not None else [s.design.label for s in sims]
    t0, t_all = _time_window(sims)
    _, t_out = _time_window(sims, ("r", "y"))
    output_moves = any(np.ptp(np.asarray(s.y, float)) > 0 for s in sims)
    slow_drive = output_moves and t_all - t0 > _SLOW_DRIVE_RATIO * (t_out - t0)
    t1 = t_out if slow_drive else t_all
    k, t_unit = time_scale(t1 - t0)
    u0, y0 = getattr(sims[0].design, "offsets", (0.0, 0.0))
    if slow_drive:
        fig = plt.figure(figsize=(8, 8.4))
        ax1 = fig.add_subplot(3, 1, 1)
        ax2 = fig.add_subplot(3, 1, 2, sharex=ax1)
        ax3 = fig.add_subplot(3, 1, 3)
    else:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.2), sharex=True)
    t_ref = np.asarray(sims[0].t) * k
    if band is not None:
        tol = band_halfwidth(sims[0].r, band) if halfwidth is None else np.asarray(halfwidth, float)
        ax1.fill_between(t_ref, y0 + sims[0].r - tol, y0 + sims[0].r + tol, where=tol > 0, color="0.85",
                         lw=0, label=f"settling band ({100 * band:g} %)")
    ax1.plot(t_ref, y0 + sims[0].r, color="0.6", lw=1.0, label="reference")
    for i, (s, lab) in enumerate(zip(sims, labels)):
        ls = _STYLES[i % len(_STYLES)]
        ax1.plot(np.asarray(s.t) * k, y0 + s.y, ls, lw=1.4, label=lab)
        ax2.plot(np.asarray(s.t) * k, u0 + s.usat, ls, lw=1.2, label=lab)
    u_unit, y_unit = sims[0].units
    if limits is not None:
        _drive_limits(ax2, limits, sims, u_unit, u0)
    ax2.set_xlim(t0 * k, t1 * k)
    absolute = (u0, y0) != (0.0, 0.0)
    u_label = unit_label("applied input usat, absolute" if absolute else "applied input usat", u_unit)
    ax1.set_ylabel(unit_label("output y, absolute" if absolute else "output y", y_unit))
    ax2.set_ylabel(u_label)
    ax2.set_xlabel(f"time ({t_unit})")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    if slow_drive:
        ax1.tick_params(labelbottom=False)
        _whole_drive(ax3, sims, (t0, t1, t_all), u0, u_label, limits)
    return _finish(fig, ax1, title, path)


def _whole_drive(ax, sims: Sequence, window: tuple[float, float, float], u0: float, u_label: str,
                 limits) -> None:
    """The applied input over the whole of its movement, the output's window ``window[:2]``
    shaded (:func:`plot_responses` when the drive moves long after the output settles)."""
    t0, t1, t_all = window
    k, t_unit = time_scale(t_all - t0)
    for i, s in enumerate(sims):
        ax.plot(np.asarray(s.t) * k, u0 + s.usat, _STYLES[i % len(_STYLES)], lw=1.2)
    if limits is not None:
        _drive_limits(ax, limits, sims, sims[0].units[0], u0)
    ax.axvspan(t0 * k, t1 * k, color="0.85", lw=0)
    ax.set_xlim(t0 * k, t_all * k)
    ax.set_ylabel(u_label)
    ax.set_xlabel(f"time ({t_unit})")
    ax.set_title("applied input until it settles; shaded: the window above (the output moves < 1 % after it)",
                 fontsize=9)
    ax.grid(alpha=0.3)


def _margins_text(lab: str, m) -> str:
    """One line per loop: every gain crossover's PM and every phase crossover's GM."""
    pm = ", ".join(f"{c.margin:.1f}° @ {c.frequency_hz:.3g} Hz" for c in m.gain_crossovers) or "no gain crossover"
    gm = ", ".join(f"{c.margin:.1f} dB @ {c.frequency_hz:.3g} Hz" for c in m.phase_crossovers)
    return f"{lab}: PM {pm}" + (f"; GM {gm}" if gm else "")


def plot_bode(loops: Sequence, labels: Sequence[str], margins: Sequence, *, f_hz=None, path=None, title=""):
    """Bode plot of loop transfer functions with the gain and phase crossovers marked.

    The margins are listed in a box under the phase axes (one line per loop, every crossover),
    not written at the points, where they would overlap.

    Parameters
    ----------
    loops : sequence of complex arrays
        ``L(f)`` evaluated on ``f_hz``.
    labels : sequence of str
        One name per loop.
    margins : sequence of Margins
        One per loop.
    f_hz : array_like
        The frequencies (Hz).
    path : str or path-like, optional
        Save the PNG here (atomically).
    title : str
        The figure's title.
    """
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.6 + 0.22 * len(loops)), sharex=True)
    lines = []
    for i, (L, lab, m) in enumerate(zip(loops, labels, margins)):
        ls = _STYLES[i % len(_STYLES)]
        line, = ax1.semilogx(f_hz, 20 * np.log10(np.abs(L)), ls, label=lab)
        ax2.semilogx(f_hz, np.degrees(np.angle(L)), ls, color=line.get_color())
        for c in m.gain_crossovers:
            ax1.plot(c.frequency_hz, 0.0, "o", color=line.get_color(), ms=5)
            ax2.plot(c.frequency_hz, c.phase_deg, "o", color=line.get_color(), ms=5)
        for c in m.phase_crossovers:
            if np.isfinite(c.margin):
                ax1.plot([c.frequency_hz] * 2, [0.0, -c.margin], "-", color=line.get_color(), lw=1.0)
                ax1.plot(c.frequency_hz, -c.margin, "s", color=line.get_color(), ms=4)
        lines.append((_margins_text(lab, m), line.get_color()))
    ax1.axhline(0, color="0.5", lw=0.8)
    for v in (-180, 180):
        ax2.axhline(v, color="0.5", lw=0.8, ls=":")
    ax1.set_ylabel("|L| (dB)")
    ax2.set_ylabel("angle L (deg)")
    ax2.set_xlabel("frequency (Hz)")
    ax2.set_xlim(float(np.min(f_hz)), float(np.max(f_hz)))
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3, which="both")
    ax2.grid(alpha=0.3, which="both")
    fig = _finish(fig, ax1, title, None)
    bottom = 0.04 + 0.035 * len(lines)
    fig.subplots_adjust(bottom=0.08 + bottom)
    for j, (text, color) in enumerate(lines):
        fig.text(0.02, bottom - 0.035 * j - 0.01, text, fontsize=7.5, color=color, va="top")
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_nyquist(loops: Sequence, labels: Sequence[str], margins: Sequence, *, path=None, title="", radius=3.0,
                 ms_max: float | None = None):
    """Nyquist plot near -1 with the unit circle, each loop's Ms circle and its crossovers.

    Parameters
    ----------
    loops : sequence of complex arrays
        ``L`` on a frequency grid.
    labels : sequence of str
        One name per loop.
    margins : sequence of Margins
        One per loop: the circle ``|1 + L| = 1/Ms`` it touches is drawn dotted.
    path : str or path-like, optional
        Save the PNG here (atomically).
    title : str
        The figure's title.
    radius : float
        Half-width of the view around the origin.
    ms_max : float, optional
        A constraint's Ms limit: its circle (dashed black) is the region the loop must avoid.
    """
    fig, ax = plt.subplots(figsize=(6.2, 6.2))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="0.7", lw=0.8, label="unit circle")
    if ms_max is not None and np.isfinite(ms_max):
        ax.plot(-1 + np.cos(th) / ms_max, np.sin(th) / ms_max, "--", color="k", lw=1.0,
                label=f"Ms limit {ms_max:g}: |1 + L| = 1/{ms_max:g}")
    for i, (L, lab, m) in enumerate(zip(loops, labels, margins)):
        ls = _STYLES[i % len(_STYLES)]
        Lc = np.where(np.abs(L) > 50 * radius, np.nan, L)
        line, = ax.plot(Lc.real, Lc.imag, ls, label=lab)
        if np.isfinite(m.ms) and m.ms > 0:
            ax.plot(-1 + np.cos(th) / m.ms, np.sin(th) / m.ms, ":", color=line.get_color(), lw=1.0,
                    label=f"{lab}: Ms {m.ms:.3g} circle")
        for c in m.gain_crossovers:
            z = np.exp(1j * np.radians(c.phase_deg))
            ax.plot(z.real, z.imag, "o", color=line.get_color(), ms=5)
    ax.plot([-1], [0], "k+", ms=12)
    ax.set_xlim(-radius, radius * 0.6)
    ax.set_ylim(-radius, radius * 0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return _finish(fig, ax, title, path)


def plot_metric_bars(names: Sequence[str], metrics: dict[str, Sequence[float]], *, path=None, title=""):
    """Bars per metric (one panel each), one colour per design, named in one legend."""
    keys = list(metrics)
    ncol = 2 if len(keys) > 2 else len(keys)
    nrow = int(np.ceil(len(keys) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.8 * nrow + 0.4 * len(names)), squeeze=False)
    colors = [f"C{i}" for i in range(len(names))]
    for ax, k in zip(axes.flat, keys):
        vals = np.asarray(metrics[k], dtype=float)
        shown = np.where(np.isfinite(vals), vals, np.nan)
        bars = ax.bar(range(len(names)), shown, color=colors)
        for j, v in enumerate(vals):
            ax.text(j, 0 if not np.isfinite(v) else v, "inf" if np.isinf(v) else f"{v:.3g}",
                    ha="center", va="bottom", fontsize=7)
        ax.set_xticks([])
        ax.set_title(k, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    for ax in list(axes.flat)[len(keys):]:
        ax.set_visible(False)
    fig.legend(bars, names, loc="lower center", ncol=min(3, len(names)), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.06 + 0.03 * int(np.ceil(len(names) / 3)), 1, 1))
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_io_record(t, u, y, *, units: tuple[str, str] = ("", ""), title: str = "", path=None):
    """An experiment as the paper's Fig. 4: (a) output, (b) input, against time (``units``: of u, y)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.6), sharex=True)
    ax1.plot(t, y, lw=0.8, color="C0")
    ax2.plot(t, u, lw=0.8, color="C1")
    ax1.set_ylabel(unit_label("(a) output y", units[1]))
    ax2.set_ylabel(unit_label("(b) input u", units[0]))
    ax2.set_xlabel("time (s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    return _finish(fig, ax1, title, path)


def plot_measured_run(t, r, y_measured, y_true, usat, *, units: tuple[str, str] = ("", ""),
                      recorded: str = "recorded", title: str = "", path=None):
    """A closed-loop rig run as the paper's Figs. 13-14: recorded output and applied input.

    ``units`` are those of (u, y); ``recorded`` labels the recorded trace (what the sensor chain did).
    """
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.6), sharex=True)
    ax1.plot(t, y_measured, lw=0.6, color="0.55", label=recorded)
    ax1.plot(t, y_true, lw=1.4, color="C0", label="output")
    ax1.plot(t, r, lw=1.0, color="k", ls="--", label="reference")
    ax2.plot(t, usat, lw=0.7, color="C1")
    ax1.set_ylabel(unit_label("output y", units[1]))
    ax2.set_ylabel(unit_label("applied input usat", units[0]))
    ax2.set_xlabel("time (s)")
    ax1.legend(fontsize=8, loc="lower right")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    return _finish(fig, ax1, title, path)


def plot_spectrum(f_hz, magnitude, *, marks_hz: Sequence[float] = (), ylabel: str = "|FFT|", title: str = "",
                  path=None):
    """A one-sided FFT magnitude (the paper's Fig. 15), with vertical marks."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.semilogy(f_hz, magnitude, lw=0.9)
    for f in marks_hz:
        ax.axvline(f, color="C3", ls=":", lw=1.0)
        ax.annotate(f"{f:g} Hz", (f, ax.get_ylim()[1]), xytext=(3, -12), textcoords="offset points",
                    color="C3", fontsize=8)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    return _finish(fig, ax, title, path)
