"""The Bokeh figures of the tuner: each built once, then fed new data by ``update_*``.

The data come from a :class:`eapopt.app.session.DesignView` or a
:class:`eapopt.app.session.TunerCurve`; this module computes nothing but the drawing
coordinates (dB, degrees, circles).  Every data source carries a ``name`` so that a browser
test finds it (``Bokeh.documents[0].get_model_by_name(...)``).  Bokeh is imported on use.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LoopFigures", "ResponseFigure", "TradeoffFigure"]

_NYQUIST_RADIUS = 3.0


def _finite(x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return np.where(np.isfinite(a), a, np.nan)


class TradeoffFigure:
    """The verified objective against the limit, the physical limit, the paper's design, the chosen point."""

    def __init__(self, width: int = 520, height: int = 330):
        from bokeh.models import ColumnDataSource, HoverTool, Span
        from bokeh.plotting import figure

        self.points = ColumnDataSource({"x": [], "y": []}, name="tradeoff-points")
        self.refused = ColumnDataSource({"x": [], "y": []}, name="tradeoff-refused")
        self.mark = ColumnDataSource({"x": [], "y": [], "label": []}, name="tradeoff-reference")
        self.chosen = ColumnDataSource({"x": [], "y": []}, name="tradeoff-chosen")
        self.fig = figure(width=width, height=height, title="trade-off", tools="pan,wheel_zoom,box_zoom,reset,save")
        self.fig.line("x", "y", source=self.points, line_width=2, legend_label="tuned (verified)")
        self.fig.scatter("x", "y", source=self.points, size=8)
        self.fig.scatter("x", "y", source=self.refused, marker="x", size=12, color="firebrick",
                         legend_label="no design (refused)")
        self.fig.scatter("x", "y", source=self.mark, marker="star", size=18, color="darkorange",
                         legend_label="paper design")
        self.fig.scatter("x", "y", source=self.chosen, size=16, fill_alpha=0.0, line_width=3, color="black",
                         legend_label="chosen")
        self.limit = Span(location=0.0, dimension="width", line_dash="dashed", line_color="black", visible=False,
                          name="tradeoff-physical-limit")
        self.fig.add_layout(self.limit)
        self.fig.add_tools(HoverTool(tooltips=[("limit", "@x{0.0000}"), ("objective", "@y{0.0000}")]))
        self.fig.legend.location = "top_right"
        self.fig.legend.label_text_font_size = "8pt"

    def update(self, curve) -> None:
        """Draw ``curve`` (a :class:`~eapopt.app.session.TunerCurve`)."""
        res = curve.result
        v = res.vary
        ok = [p for p in res.points if p.verified and math.isfinite(p.objective_value)]
        self.points.data = {"x": [p.value for p in ok], "y": [p.objective_value for p in ok]}
        bad = [p for p in res.points if not p.verified]
        ymin = min((p.objective_value for p in ok), default=1.0)
        self.refused.data = {"x": [p.value for p in bad], "y": [ymin] * len(bad)}
        m = curve.reference
        self.mark.data = ({"x": [m[1]], "y": [m[2]], "label": [m[0]]}
                          if m and math.isfinite(m[1]) and math.isfinite(m[2]) else {"x": [], "y": [], "label": []})
        lim = res.physical_limit_s
        self.limit.visible = lim is not None and math.isfinite(lim)
        self.limit.location = float(lim) if self.limit.visible else 0.0
        unit = f" ({v.unit})" if v.unit else ""
        self.fig.xaxis.axis_label = f"{v.label} limit ({v.key}){unit}"
        self.fig.yaxis.axis_label = "settling time (s)" if res.objective == "settling" else res.objective
        self.fig.title.text = (f"{res.problem}: {res.objective} vs {v.label} limit"
                               + (f" (dashed: physical limit {lim:.4g} s)" if self.limit.visible else ""))

    def choose(self, x: float, y: float) -> None:
        """Ring the chosen point."""
        self.chosen.data = {"x": [x], "y": [y]}


class ResponseFigure:
    """One scenario: output and reference over the settling band; the drive, before and after saturation, and its limits."""

    def __init__(self, index: int, width: int = 560, height: int = 220):
        from bokeh.models import ColumnDataSource, Span
        from bokeh.plotting import figure

        self.y = ColumnDataSource({"t": [], "y": [], "r": [], "lo": [], "hi": []}, name=f"response-y-{index}")
        self.u = ColumnDataSource({"t": [], "u": [], "usat": []}, name=f"response-u-{index}")
        self.top = figure(width=width, height=height, title="response", tools="pan,wheel_zoom,box_zoom,reset,save")
        self.top.varea("t", "lo", "hi", source=self.y, fill_alpha=0.15, fill_color="green", legend_label="band")
        self.top.line("t", "r", source=self.y, line_dash="dashed", color="gray", legend_label="reference")
        self.top.line("t", "y", source=self.y, line_width=2, legend_label="output")
        self.bottom = figure(width=width, height=int(height * 0.8), x_range=self.top.x_range,
                             tools="pan,wheel_zoom,box_zoom,reset,save")
        self.bottom.line("t", "u", source=self.u, color="lightgray", legend_label="u (before saturation)")
        self.bottom.line("t", "usat", source=self.u, line_width=2, color="darkred", legend_label="drive (applied)")
        self.lo = Span(location=0.0, dimension="width", line_dash="dotted", line_color="black")
        self.hi = Span(location=0.0, dimension="width", line_dash="dotted", line_color="black")
        self.bottom.add_layout(self.lo)
        self.bottom.add_layout(self.hi)
        for f in (self.top, self.bottom):
            f.legend.label_text_font_size = "8pt"
            f.legend.location = "bottom_right"
        self.bottom.xaxis.axis_label = "time (s)"

    def update(self, sim, band: float) -> None:
        """Draw the simulation ``sim`` with the settling ``band`` (a fraction of each step) about the reference."""
        from eapopt.loop.metrics import band_halfwidth

        u, y = sim.units
        r = np.asarray(sim.r, dtype=float)
        half = band_halfwidth(r, band) if np.ptp(r) > 0 else np.zeros_like(r)
        self.y.data = {"t": sim.t, "y": _finite(sim.y), "r": r, "lo": r - half, "hi": r + half}
        lim = float(np.max(np.abs(sim.usat))) * 4 + 1.0
        self.u.data = {"t": sim.t, "u": np.clip(_finite(sim.u), -lim, lim), "usat": _finite(sim.usat)}
        d = sim.design
        for span, v in ((self.lo, d.u_min), (self.hi, d.u_max)):
            span.visible = math.isfinite(v)
            span.location = float(v) if span.visible else 0.0
        self.top.title.text = f"{sim.name}: saturated response (drive limits [{d.u_min:g}, {d.u_max:g}] {u})"
        self.top.yaxis.axis_label = f"output ({y})" if y else "output"
        self.bottom.yaxis.axis_label = f"drive ({u})" if u else "drive"

    @property
    def layout(self):
        from bokeh.layouts import column

        return column(self.top, self.bottom)


class LoopFigures:
    """Bode (gain and phase of L, gain crossovers and PM marked) and Nyquist (unit and Ms circles)."""

    def __init__(self, width: int = 420, height: int = 200):
        from bokeh.models import ColumnDataSource, LabelSet, Span
        from bokeh.plotting import figure

        self.bode = ColumnDataSource({"f": [], "mag": [], "phase": []}, name="bode")
        self.cross = ColumnDataSource({"f": [], "zero": [], "phase": [], "text": []}, name="bode-crossovers")
        self.nyq = ColumnDataSource({"re": [], "im": []}, name="nyquist")
        self.ms_circle = ColumnDataSource({"re": [], "im": []}, name="nyquist-ms-circle")
        self.mag = figure(width=width, height=height, x_axis_type="log", title="Bode of L = C P",
                          tools="pan,wheel_zoom,box_zoom,reset,save")
        self.mag.line("f", "mag", source=self.bode, line_width=2)
        self.mag.scatter("f", "zero", source=self.cross, size=7, color="black")
        self.mag.add_layout(Span(location=0.0, dimension="width", line_color="gray"))
        self.mag.yaxis.axis_label = "|L| (dB)"
        self.phase = figure(width=width, height=height, x_axis_type="log", x_range=self.mag.x_range,
                            tools="pan,wheel_zoom,box_zoom,reset,save")
        self.phase.line("f", "phase", source=self.bode, line_width=2)
        self.phase.scatter("f", "phase", source=self.cross, size=7, color="black")
        self.phase.add_layout(LabelSet(x="f", y="phase", text="text", source=self.cross, x_offset=5, y_offset=5,
                                       text_font_size="8pt"))
        for v in (-180, 180):
            self.phase.add_layout(Span(location=v, dimension="width", line_dash="dotted", line_color="gray"))
        self.phase.yaxis.axis_label = "angle L (deg)"
        self.phase.xaxis.axis_label = "frequency (Hz)"
        r = _NYQUIST_RADIUS
        self.nyquist = figure(width=width, height=width, title="Nyquist of L (dotted: 1/Ms circle about -1)",
                              x_range=(-r, r), y_range=(-r, r), match_aspect=True,
                              tools="pan,wheel_zoom,box_zoom,reset,save")
        th = np.linspace(0.0, 2 * np.pi, 361)
        self.nyquist.line(np.cos(th), np.sin(th), color="lightgray", legend_label="unit circle")
        self.nyquist.line("re", "im", source=self.nyq, line_width=2, legend_label="L")
        self.nyquist.line("re", "im", source=self.ms_circle, line_dash="dotted", color="black",
                          legend_label="Ms circle")
        self.nyquist.scatter([-1.0], [0.0], marker="x", size=12, color="firebrick")
        self.nyquist.legend.label_text_font_size = "8pt"
        self.nyquist.xaxis.axis_label = "Re L"
        self.nyquist.yaxis.axis_label = "Im L"

    def update(self, view) -> None:
        """Draw the loop of a :class:`~eapopt.app.session.DesignView`."""
        L, mg = view.loop, view.verification.margins
        with np.errstate(divide="ignore"):
            self.bode.data = {"f": view.f_hz, "mag": 20 * np.log10(np.abs(L)), "phase": np.degrees(np.angle(L))}
        xs = mg.gain_crossovers
        self.cross.data = {"f": [c.frequency_hz for c in xs], "zero": [0.0] * len(xs),
                           "phase": [c.phase_deg for c in xs],
                           "text": [f"PM {c.margin:.1f} deg @ {c.frequency_hz:.3g} Hz" for c in xs]}
        gm = "" if not math.isfinite(mg.gain_margin_db) else f", GM {mg.gain_margin_db:.3g} dB"
        self.mag.title.text = f"Bode of L = C P (PM {mg.phase_margin_deg:.4g} deg{gm})"
        keep = np.abs(L) <= 50 * _NYQUIST_RADIUS
        self.nyq.data = {"re": np.where(keep, L.real, np.nan), "im": np.where(keep, L.imag, np.nan)}
        th = np.linspace(0.0, 2 * np.pi, 361)
        rad = 1.0 / mg.ms if math.isfinite(mg.ms) and mg.ms > 0 else 0.0
        self.ms_circle.data = {"re": -1.0 + rad * np.cos(th), "im": rad * np.sin(th)}
        self.nyquist.title.text = f"Nyquist of L (dotted: 1/Ms circle about -1, Ms {mg.ms:.4g})"
