"""What the browser tuner shows, computed by the library: the curve, and each design's view.

Nothing here draws or imports panel.  :func:`load_inputs` reads a problem and a model the way
the command line does (the same errors), :func:`build_curve` runs :func:`eapopt.tradeoff`
along one limit, and :func:`design_view` verifies one design under that limit
(:func:`eapopt.tuning.constraints.verify_design`, :func:`eapopt.compare`), so every number
the page prints is one the CLI prints for the same design.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from eapopt._util.formatting import fmt
from eapopt.data.units import suffix
from eapopt.errors import SweepError
from eapopt.loop.pid import PID, design_from_dict
from eapopt.problem.problem_file import Problem
from eapopt.report.comparison import Comparison
from eapopt.sweeps.tradeoff_curve import TradeoffResult, Vary

__all__ = ["CURVE_POINTS", "NOISE_GAIN_SPAN", "TunerCurve", "DesignView", "load_inputs", "default_vary",
           "build_curve", "design_view", "point_view", "tuned_view"]

#: Points of the default curve.
CURVE_POINTS = 6
#: The default curve's noise-gain limits run from the unconstrained design's max|KS| down to
#: this fraction of it (log-spaced): from the fastest loop to a quiet, slower one.
NOISE_GAIN_SPAN = 0.2


def load_inputs(problem: str | None = None, model: str | None = None) -> Problem:
    """The problem (a file or a shipped name; default ``paper``) with its plant replaced by ``model``.

    Parameters
    ----------
    problem : str, optional
        A problem TOML, or a shipped problem's name, as ``--problem`` takes.
    model : str, optional
        A model JSON, or a shipped model's name, as ``--model`` takes.

    Raises
    ------
    ProblemError, ModelError
        The one-line errors of the command line for a bad file.
    """
    from eapopt.models.polynomial import load_model_or_name
    from eapopt.problem.problem_file import default_problem_path, load_problem

    prob = load_problem(problem or default_problem_path("paper"))
    if model:
        from eapopt.loop.simulation import check_compatible

        m = load_model_or_name(model)
        check_compatible(m, PID(Kp=0.0, Ki=0.0, Kd=0.0, Ka=0.0, Ts=prob.controller.Ts))
        prob = dataclasses.replace(prob, model=m)
    return prob


def default_vary(problem: Problem, n: int = CURVE_POINTS) -> str:
    """The default curve: the noise gain max|KS| from the unconstrained tuning's down to
    :data:`NOISE_GAIN_SPAN` of it, ``n`` log-spaced limits (response time against noise and
    robustness, as a PID tuner's slider).

    Parameters
    ----------
    problem : Problem
        The loaded problem.
    n : int
        Number of points.
    """
    from eapopt.tuning import tune

    fastest = tune(problem, constraints={"noise_gain_max": None}, progress=False)
    top = float(fastest.noise["ks_max"])
    if not (math.isfinite(top) and top > 0):
        raise SweepError(f"the unconstrained design's noise gain is {top:g}: give the curve with --vary")
    vals = np.geomspace(top * NOISE_GAIN_SPAN, top, n)
    return "noise-gain=" + ",".join(f"{v:.4g}" for v in vals)


@dataclass(frozen=True)
class TunerCurve:
    """The trade-off curve the page opens on.

    Attributes
    ----------
    problem : Problem
        The loaded problem (its plant replaced by ``--model`` when given).
    result : TradeoffResult
        One verified tuning per limit (:func:`eapopt.tradeoff`).
    reference : (str, float, float) or None
        The paper's design on the curve (label, value of the varied quantity, objective),
        when the plant is the paper's.
    reference_design : PID or None
        That design.
    """

    problem: Problem
    result: TradeoffResult
    reference: tuple[str, float, float] | None = None
    reference_design: PID | None = None

    @property
    def vary(self) -> Vary:
        return self.result.vary

    @property
    def verified(self) -> tuple[int, ...]:
        """Indices of the points with a verified design (the slider's stops)."""
        return tuple(i for i, p in enumerate(self.result.points) if p.verified)


def build_curve(problem: Problem, vary: str | None = None, *, progress: Callable[[str], None] | None = None,
                tune_options: Mapping[str, Any] | None = None) -> TunerCurve:
    """Tune once per limit of ``vary`` (default :func:`default_vary`) and mark the paper's design.

    Parameters
    ----------
    problem : Problem
        The loaded problem.
    vary : str, optional
        As ``eapopt tradeoff --vary`` (``"ms=1.2:2.0:5"``).
    progress : callable, optional
        Called with one line per stage.
    tune_options : dict, optional
        More keyword arguments of each :func:`eapopt.tune` (as ``tradeoff``'s).

    Raises
    ------
    SweepError
        A bad ``vary``, or a curve without any verified point.
    """
    from eapopt.study.design import paper_design
    from eapopt.study.tradeoffs import is_paper_plant, paper_mark
    from eapopt.sweeps import parse_vary, tradeoff

    say = progress or (lambda _m: None)
    if vary is None:
        say("tuning without a noise-gain limit (the fastest design) to place the curve")
        vary = default_vary(problem)
    v = parse_vary(vary, problem)
    say(f"tuning {len(v.values)} points of {v.key}: {', '.join(f'{x:g}' for x in v.values)}")
    res = tradeoff(problem, v, tune_options=tune_options, progress=False)
    if not any(p.verified for p in res.points):
        raise SweepError(f"no point of the curve has a verified design ({res.points[0].note})")
    mark = paper_mark(problem, v)
    ref = None
    if is_paper_plant(problem.model):
        ref = paper_design(problem.model, u_min=problem.controller.u_min, u_max=problem.controller.u_max).pid
    say(res.summary())
    return TunerCurve(problem, res, mark, ref)


@dataclass(frozen=True)
class DesignView:
    """One design under the curve's limit: verified, simulated, compared, exported.

    Attributes
    ----------
    label : str
        What the design is ("tuned at noise_gain_max = 12", "paper design").
    design : PID
        The design.
    limit : float
        The value of the varied limit it is checked against.
    checks : tuple of ConstraintCheck
        Every constraint of the problem with that limit, verified exactly.
    verification : PlantVerification
        Margins, simulations (every scenario the problem tunes on, loads included) and the
        noise numbers on the nominal plant.
    comparison : Comparison
        :func:`eapopt.compare` of the design on the problem's scenarios (the table
        ``eapopt compare`` prints).
    f_hz : numpy.ndarray
        Frequencies of ``loop`` (Hz).
    loop : numpy.ndarray
        The loop ``L = C P`` there.
    record : dict
        The design JSON (what ``eapopt tune --out`` or ``eapopt tradeoff --out-design`` writes).
    units : (str, str)
        The plant's input and output units.
    band : float
        The settling band (fraction of the step).
    """

    label: str
    design: PID
    limit: float
    checks: tuple
    verification: Any
    comparison: Comparison
    f_hz: np.ndarray
    loop: np.ndarray
    record: Mapping[str, Any]
    units: tuple[str, str]
    band: float

    @property
    def verified(self) -> bool:
        """Every constraint held."""
        return all(c.ok for c in self.checks)

    def numbers(self) -> list[tuple[str, str]]:
        """(name, value with unit) of the verified numbers, formatted as the CLI prints them."""
        mg = self.verification.margins
        u, y = self.units
        row = self.tuning_row()
        dn = self.verification.drive_noise_rms
        return [
            ("PM", f"{fmt(mg.phase_margin_deg)} deg @ {fmt(mg.crossover_hz)} Hz"),
            ("GM", f"{fmt(mg.gain_margin_db)} dB"),
            ("Ms", fmt(mg.ms)),
            ("delay tolerated", f"{fmt(mg.max_stable_delay_samples)} samples"),
            (f"settling {100 * self.band:g}% ({row['scenario']})", f"{fmt(row['settling_time_s'])} s"),
            (f"overshoot ({row['scenario']})", f"{fmt(row['overshoot_pct'])} %"),
            ("noise gain max|KS|", f"{fmt(self.verification.noise_gain)}{suffix(u + '/' + y if u and y else '')}"),
            ("drive noise", f"{fmt(dn)}{suffix(u)} rms" if math.isfinite(dn) else "unknown (no sensor noise level)"),
        ]

    def tuning_row(self) -> dict:
        """The comparison's row of the first scenario the problem tunes on."""
        first = self.verification.sims[0].name if self.verification.sims else ""
        return next((r for r in self.comparison.rows if r["scenario"] == first), self.comparison.rows[0])

    def status_lines(self) -> list[tuple[bool, str]]:
        """(ok, text) of every constraint check (:meth:`ConstraintCheck.describe`)."""
        return [(bool(c.ok), c.describe()) for c in self.checks]

    def design_json(self) -> str:
        """The design file's text (as ``eapopt tune --out`` writes it)."""
        from eapopt._util.files import json_text

        return json_text(dict(self.record))

    def c_code(self):
        """The C99 export of the design file (:func:`eapopt.export_c`: what ``eapopt export --c`` writes from
        :meth:`design_json`)."""
        from eapopt.data.units import units_from
        from eapopt.report.c_export import export_c

        units = units_from(self.record.get("units"), self.label)  # as eapopt export reads the file's
        return export_c(design_from_dict(self.record, where=self.label), units=units)


def design_view(curve: TunerCurve, design: PID, limit: float, label: str, record: Mapping[str, Any]) -> DesignView:
    """Verify ``design`` under the curve's limit set to ``limit`` and compare it on the problem.

    Parameters
    ----------
    curve : TunerCurve
        The curve (its problem and varied key).
    design : PID
        The design.
    limit : float
        The varied limit's value.
    label : str
        What to call it.
    record : dict
        Its design JSON.
    """
    from eapopt.report.comparison import compare, loop_frequency_response
    from eapopt.sweeps.tradeoff_curve import _integer_key
    from eapopt.tuning.constraints import verify_design
    from eapopt.tuning.tuning_problem import make_tuning_problem

    prob = curve.problem
    value = int(limit) if _integer_key(prob, curve.vary.key) else float(limit)
    tp = make_tuning_problem(prob, constraints={curve.vary.key: value}).real()
    pvs, checks = verify_design(tp, design)
    design = design.replace(name=label)
    cmp = compare([design], problem=prob, band=tp.band, pm_min=prob.constraints.pm_deg)
    f, loops = loop_frequency_response(tp.model, [design])
    return DesignView(label, design, float(limit), checks, pvs[0], cmp, f, loops[0], dict(record),
                      tuple(tp.model.units), tp.band)


def point_view(curve: TunerCurve, index: int) -> DesignView:
    """The view of the curve's point ``index`` (its design JSON as ``eapopt tradeoff --out-design``)."""
    pt = curve.result.points[index]
    if pt.design_file is None:
        raise SweepError(f"the point {curve.vary.key} = {pt.value:g} has no design ({pt.note})")
    pid = design_from_dict(pt.design_file, where=f"point {curve.vary.key} = {pt.value:g}")
    record = dict(pt.design_file, tradeoff={curve.vary.key: pt.value})
    return design_view(curve, pid, pt.value, f"tuned at {curve.vary.key} = {pt.value:g}", record)


def tuned_view(curve: TunerCurve, limit: float, *, progress: Callable[[str], None] | None = None,
               tune_options: Mapping[str, Any] | None = None):
    """Run the verified :func:`eapopt.tune` with the varied limit at ``limit``; (TuneResult, DesignView).

    Parameters
    ----------
    curve : TunerCurve
        The curve (its problem and varied key).
    limit : float
        The limit's value (what ``eapopt tune --constraint KEY=VALUE`` sets).
    progress : callable, optional
        Handed every progress line of the tuning.
    tune_options : dict, optional
        More keyword arguments of :func:`eapopt.tune`.

    Raises
    ------
    TuningError, InfeasibleError
        As :func:`eapopt.tune`.
    """
    from eapopt.sweeps.tradeoff_curve import _integer_key
    from eapopt.tuning import tune

    value = int(limit) if _integer_key(curve.problem, curve.vary.key) else float(limit)
    res = tune(curve.problem, constraints={curve.vary.key: value}, progress=progress or False,
               **dict(tune_options or {}))
    label = f"{'tuned' if res.success else 'FAILED'} (Tune) at {curve.vary.key} = {value:g}"
    return res, design_view(curve, res.design, value, label, res.design_record())
