"""The tuner page (HoloViz Panel): load a problem, slide along the trade-off, tune, download.

One :class:`TunerPage` per browser session.  The numbers are :class:`eapopt.app.session.DesignView`'s,
the figures :mod:`eapopt.app.figures`'; a bad problem or model file shows the command line's
one-line error (``eapopt: error: ...``) in place of the page's content.  Panel is imported on use.
"""

from __future__ import annotations

import asyncio
import html
import io
import math
import threading
from typing import Any, Callable, Mapping

from eapopt.app.figures import LoopFigures, ResponseFigure, TradeoffFigure
from eapopt.app.session import TunerCurve, build_curve, load_inputs, point_view, tuned_view
from eapopt.errors import EapoptError

__all__ = ["TunerPage", "error_text"]

_POLL_S = 0.3


def error_text(exc: BaseException) -> str:
    """The command line's one-line error for ``exc`` (``eapopt: error: ...``)."""
    return f"eapopt: error: {exc}"


def _log_html(lines) -> str:
    return '<div id="eapopt-log">' + "<br>".join(html.escape(t) for t in lines) + "</div>"


def _numbers_html(view) -> str:
    rows = "".join(f'<tr><th style="text-align:left;padding-right:1em">{html.escape(k)}</th>'
                   f'<td data-key="{html.escape(k)}">{html.escape(v)}</td></tr>' for k, v in view.numbers())
    failing = [text for ok, text in view.status_lines() if not ok]
    verdict = ("verified: every constraint holds" if view.verified else "NOT verified: " + (
        failing[0] + (f" (and {len(failing) - 1} more)" if len(failing) > 1 else "") if failing
        else "the closed loop is not stable"))
    color = "darkgreen" if view.verified else "firebrick"
    return (f'<div id="eapopt-design"><b>{html.escape(view.label)}</b>'
            f'<div id="eapopt-verdict" style="color:{color}">{verdict}</div>'
            f'<table id="eapopt-numbers">{rows}</table></div>')


def _checks_html(view) -> str:
    items = "".join(f'<li data-ok="{"yes" if ok else "no"}" style="color:{"darkgreen" if ok else "firebrick"}">'
                    f'{"ok" if ok else "FAILS"}: {html.escape(text)}</li>' for ok, text in view.status_lines())
    return f'<ul id="eapopt-checks" style="margin:0;padding-left:1.2em">{items}</ul>'


def _gains_html(view) -> str:
    d = view.design
    u, y = view.units
    lo, hi = d.absolute_limits
    op = (f" absolute (operating point u0 = {d.offsets[0]:g} {u}, y0 = {d.offsets[1]:g} {y})"
          if d.offsets != (0.0, 0.0) else "")
    return (f'<code id="eapopt-gains">Kp = {d.Kp:.6g}, Ki = {d.Ki:.6g}, Kd = {d.Kd:.6g}, Ka = {d.Ka:.6g}'
            f'{f", Tf = {d.Tf:.6g} s" if d.Tf else ""}; Ts = {d.Ts:g} s; drive [{lo:g}, {hi:g}] {u}{op}</code>')


class TunerPage:
    """The page of one browser session.

    Parameters
    ----------
    curve : TunerCurve or None
        The curve to open on (None: the page opens on the load form, with ``error`` shown).
    problem_arg, model_arg : str or None
        What the load form starts with (``--problem``, ``--model``).
    vary : str, optional
        The curve's ``--vary`` for problems loaded from the page (default: each problem's own).
    error : str, optional
        An error to show at once.
    tune_options : dict, optional
        More keyword arguments of every :func:`eapopt.tune` (the curve's and the Tune button's).
    """

    def __init__(self, curve: TunerCurve | None, *, problem_arg: str | None = None, model_arg: str | None = None,
                 vary: str | None = None, error: str | None = None,
                 tune_options: Mapping[str, Any] | None = None):
        import panel as pn

        self.curve = curve
        self._doc = pn.state.curdoc  # the session's document: figures change under its lock
        self.vary = vary
        self.tune_options = dict(tune_options or {})
        self.view = None
        self._views: dict[int, Any] = {}
        self.problem_in = pn.widgets.TextInput(name="problem file (or a shipped name)", value=problem_arg or "paper",
                                               width=300, css_classes=["eapopt-problem"])
        self.model_in = pn.widgets.TextInput(name="model file (optional: replaces the plant)", value=model_arg or "",
                                             width=300, css_classes=["eapopt-model"])
        self.load_btn = pn.widgets.Button(name="Load", button_type="primary", width=90, align="end")
        self.error = pn.pane.Alert("", alert_type="danger", visible=False, css_classes=["eapopt-error"],
                                   sizing_mode="stretch_width")
        self.progress = pn.indicators.Progress(active=False, visible=False, width=300)
        self.log = pn.pane.HTML("", css_classes=["eapopt-log"], sizing_mode="stretch_width")
        self.title = pn.pane.HTML("")
        self.slider = pn.widgets.DiscreteSlider(name="limit", options={"-": 0}, width=480)
        self.tune_btn = pn.widgets.Button(name="Run verified tune at this limit", button_type="success", width=260)
        self.json_dl = pn.widgets.FileDownload(callback=self._json_file, filename="design.json",
                                               label="Download design JSON", button_type="light", width=230)
        self.h_dl = pn.widgets.FileDownload(callback=self._c_header, filename="eapopt_pid.h",
                                            label="Download C header", button_type="light", width=180)
        self.c_dl = pn.widgets.FileDownload(callback=self._c_source, filename="eapopt_pid.c",
                                            label="Download C source", button_type="light", width=180)
        self.numbers = pn.pane.HTML("")
        self.gains = pn.pane.HTML("")
        self.checks = pn.pane.HTML("")
        self.trade = TradeoffFigure()
        self.loops = LoopFigures()
        self.responses = [ResponseFigure(i) for i in range(self._n_responses())]
        self.response_col = pn.Column(*[pn.pane.Bokeh(r.layout) for r in self.responses])
        self.load_btn.on_click(self._on_load)
        self.tune_btn.on_click(self._on_tune)
        self.slider.param.watch(self._on_slide, "value")
        self.content = pn.Row(
            pn.Column(pn.pane.Bokeh(self.trade.fig), self.slider, self.gains, self.numbers, self.checks,
                      pn.Row(self.tune_btn, self.progress), self.log, pn.Row(self.json_dl, self.h_dl, self.c_dl),
                      width=560),
            self.response_col,
            pn.Column(pn.pane.Bokeh(self.loops.mag), pn.pane.Bokeh(self.loops.phase),
                      pn.pane.Bokeh(self.loops.nyquist)),
        )
        self.layout = pn.Column(self.title, pn.Row(self.problem_in, self.model_in, self.load_btn), self.error,
                                self.content)
        if curve is not None:
            self._show_curve(curve)
        else:
            self.content.visible = False
        if error:
            self._fail(error)

    # ------------------------------------------------------------------ display
    def _n_responses(self) -> int:
        return 1 if self.curve is None else max(1, len(self.curve.problem.tuning.scenarios))

    def _fail(self, text: str) -> None:
        self.error.object = f'<div id="eapopt-error">{html.escape(text)}</div>'
        self.error.visible = True

    def _show_curve(self, curve: TunerCurve) -> None:
        import panel as pn

        self.curve = curve
        self._views = {}
        n = max(1, len(curve.problem.tuning.scenarios))
        if n != len(self.responses):
            self.responses = [ResponseFigure(i) for i in range(n)]
            self.response_col.objects = [pn.pane.Bokeh(r.layout) for r in self.responses]
        p = curve.problem
        self.title.object = (f"<h2 style='margin:0'>eapopt tuner: {html.escape(p.name)}</h2>"
                             f"<div>{html.escape(p.description)}</div>")
        self.trade.update(curve)
        v = curve.vary
        pts = curve.result.points
        opts = {f"{pts[i].value:g}": i for i in curve.verified}
        unit = f" ({v.unit})" if v.unit else ""
        self.slider.name = f"{v.label} limit, {v.key}{unit}: slide from robust (left) to fast (right)"
        best = curve.result.best()
        start = next(i for i in curve.verified if pts[i] is best) if best is not None else curve.verified[-1]
        keys = sorted(opts, key=lambda k: pts[opts[k]].value)
        self.slider.param.update(options={k: opts[k] for k in keys}, value=start)
        self.content.visible = True
        self._show_point(start)

    def _show_point(self, index: int) -> None:
        view = self._views.get(index)
        if view is None:
            view = self._views[index] = point_view(self.curve, index)
        pt = self.curve.result.points[index]
        self.trade.choose(pt.value, pt.objective_value)
        self._show_view(view)

    def _show_view(self, view) -> None:
        self.view = view
        self.numbers.object = _numbers_html(view)
        self.gains.object = _gains_html(view)
        self.checks.object = _checks_html(view)
        for fig, sim in zip(self.responses, view.verification.sims):
            fig.update(sim, view.band)
        self.loops.update(view)
        stem = f"{self.curve.problem.name}-{self.curve.vary.key}-{view.limit:g}"
        self.json_dl.filename = f"{stem}.json"

    # ----------------------------------------------------------------- downloads
    def _json_file(self):
        return io.StringIO(self.view.design_json()) if self.view is not None else io.StringIO("")

    def _c_header(self):
        return io.StringIO(self.view.c_code().header) if self.view is not None else io.StringIO("")

    def _c_source(self):
        return io.StringIO(self.view.c_code().source) if self.view is not None else io.StringIO("")

    def _locked(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` under the document's lock (after an ``await``, Bokeh models may not change outside it)."""
        if self._doc is not None and self._doc.session_context is not None:
            self._doc.add_next_tick_callback(fn)
        else:
            fn()

    # ------------------------------------------------------------------ actions
    def _on_slide(self, event) -> None:
        if self.curve is not None and event.new is not None:
            self._show_point(int(event.new))

    async def _background(self, work: Callable[[Callable[[str], None]], Any], busy_text: str):
        """Run ``work(say)`` in a thread while the page shows its progress lines; its result, or None
        after showing its eapopt error."""
        lines: list[str] = []
        lock = threading.Lock()

        def say(msg: str) -> None:
            with lock:
                lines.append(msg)

        self.error.visible = False
        for b in (self.load_btn, self.tune_btn):
            b.disabled = True
        self.progress.visible = self.progress.active = True
        self.log.object = _log_html([busy_text])
        fut = asyncio.get_running_loop().run_in_executor(None, work, say)
        try:
            while not fut.done():
                await asyncio.sleep(_POLL_S)
                with lock:
                    tail = lines[-6:]
                self.log.object = _log_html([busy_text, *tail])
            return fut.result()
        except EapoptError as exc:
            self._fail(error_text(exc))
            return None
        finally:
            for b in (self.load_btn, self.tune_btn):
                b.disabled = False
            self.progress.visible = self.progress.active = False
            with lock:
                tail = lines[-6:]
            self.log.object = _log_html(tail)

    async def _on_load(self, _event) -> None:
        problem, model = self.problem_in.value.strip() or None, self.model_in.value.strip() or None

        def work(say):
            return build_curve(load_inputs(problem, model), self.vary, progress=say, tune_options=self.tune_options)

        curve = await self._background(work, f"loading {problem or 'paper'}{f' with {model}' if model else ''} ...")
        if curve is not None:
            self._locked(lambda: self._show_curve(curve))

    async def _on_tune(self, _event) -> None:
        if self.curve is None or self.slider.value is None:
            return
        limit = self.curve.result.points[int(self.slider.value)].value
        key = self.curve.vary.key
        out = await self._background(
            lambda say: tuned_view(self.curve, limit, progress=say, tune_options=self.tune_options),
            f"eapopt tune --constraint {key}={limit:g} (verified) ...")
        if out is not None:
            res, view = out

            def show() -> None:
                self.trade.choose(limit, res.objective_value if math.isfinite(res.objective_value) else math.nan)
                self._show_view(view)
                self.log.object = _log_html([res.summary_line()])

            self._locked(show)
