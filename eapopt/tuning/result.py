"""Tuning results (frozen, with ``to_dict``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from eapopt._util.casadi_backend import SolverInfo
from eapopt.data.units import gains_text, label, ratio, suffix, times
from eapopt.loop.pid import PID
from eapopt.loop.stability_margins import Margins

__all__ = ["StartResult", "StructureResult", "TuneResult"]


def _f(v):
    try:
        v = float(v)
    except (TypeError, ValueError):
        return v
    return v


@dataclass(frozen=True)
class StartResult:
    """One start of the multi-start: where it began and what it reached (verified)."""

    label: str
    start: Mapping[str, float]
    start_objective: float
    start_feasible: bool
    final: Mapping[str, float]
    objective: float
    feasible: bool
    solves: int
    time_s: float
    statuses: tuple[str, ...] = ()  # the solver's status of every NLP solve from this start

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "start": dict(self.start), "start_objective": _f(self.start_objective),
                "start_feasible": self.start_feasible, "final": dict(self.final),
                "objective": _f(self.objective), "feasible": self.feasible, "solves": self.solves,
                "time_s": self.time_s, "statuses": list(self.statuses)}


@dataclass(frozen=True)
class StructureResult:
    """The best verified design of one controller structure (one stage of the ladder)."""

    structure: str
    objective_value: float
    feasible: bool
    design: Mapping[str, float]
    solves: int
    screened: int
    optimality: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"structure": self.structure, "objective_value": _f(self.objective_value), "feasible": self.feasible,
                "design": dict(self.design), "solves": self.solves, "screened": self.screened,
                "optimality": self.optimality}

    def cost(self, best: float) -> tuple[float, float]:
        """What choosing this structure costs against the chosen one's value ``best``: the
        objective's difference and that difference in % of ``best`` (nan without a verified
        design here, or when ``best`` is not a positive finite value)."""
        if not (self.feasible and math.isfinite(self.objective_value) and math.isfinite(best) and best > 0):
            return (math.nan, math.nan)
        d = float(self.objective_value) - float(best)
        return (d, 100.0 * d / best)

    def line(self, objective: str, best: float | None = None) -> str:
        """One line; with ``best`` (the chosen structure's value), what this structure costs against it."""
        tail = " (certified optimal)" if self.optimality else ""
        cost = ""
        d, pct = self.cost(best) if best is not None else (math.nan, math.nan)
        if d != 0 and math.isfinite(d):
            cost = f" ({d:+.4g}, {pct:+.1f} % against the chosen)"
        tf = f", Tf = {self.design['Tf']:.4g} s" if "Tf" in self.design and self.feasible else ""
        return (f"{self.structure}: {objective} = {self.objective_value:.4g}{cost}"
                f"{'' if self.feasible else ' (no verified design)'}{tail}{tf}, {self.solves} NLP solves")


@dataclass(frozen=True)
class TuneResult:
    """What :func:`eapopt.tune` returns.

    Attributes
    ----------
    design : PID
        The tuned design (``method="tuned"``) when ``success``; otherwise the best
        point found, labelled ``method="tuning-failed"`` (never "tuned").
    success : bool
        Every constraint verified on the exact simulation and ``margins.py``.
    objective : str
    objective_value : float
        Exact (verified) value: for ``settling`` the worst settling time (s).
    margins : tuple of Margins
        Verified margins on each plant (nominal first).
    metrics : dict
        Scenario -> summary of the first step, on the nominal plant (design JSON).
    metrics_by_plant : dict
        Plant -> scenario -> summary (robust tuning).
    checks : tuple of dict
        Every verified constraint (value, limit, slack, ok).
    active_bounds : dict
        Gains on a bound (``lower``/``upper``/``fixed``).
    active_constraints : tuple of str
        Verified constraints within 1 % of their limit.
    starts : tuple of StartResult
    solver : SolverInfo
        Status of the last NLP solve; ``time_s`` is the whole tuning's wall time.
    physical_limit : dict
        Scenario -> proven physical limit (s): no input within the drive limits settles
        sooner (:func:`eapopt.tuning.limits.physical_limit`); only scenarios with a proof.
    physical_limit_notes : dict
        Scenario -> why its limit is not exact or has no certificate (an LP that was not
        solved, or no input holds the band at all); absent when the limit is exact.
    spread : dict
        Robust tuning: metric -> (min, max) over the plant set.
    message : str
    optimality : str
        Non-empty when the design is proven optimal: why no design can do better (the
        physical-limit LP); see :func:`eapopt.tuning.search.certify_optimal`.
    structure : str
        The controller structure of the design (``pi``, ``pid``, ``pidf``).
    structures : tuple of StructureResult
        The best design of each structure tuned (``structure="auto"``: every one that fits).
    noise : dict
        On the nominal plant: ``noise_std`` (the noise level used, or None), ``noise_source``
        (``"sensor"``: white sensor noise the user gave; ``"model"``: the model's innovation std,
        the noise entering as ``H e``), ``drive_noise_rms`` (rms drive from it: ``noise_std *
        ks_h2``), ``ks_h2`` (the H2 norm of ``K S H``; ``H = 1`` for sensor noise), ``ks_max``
        (max |KS|) and ``ks_max_hz``.
    budget : dict
        ``nlp_solves`` spent and ``max_nlp_solves`` allowed (the deterministic budget).
    problem : dict
        What was tuned: the problem's name, objective, band, constraints and bounds as used.
    units : (str, str)
        The plant's input and output units (``""``: not stated).
    widenings : tuple of Widening
        The automatic widenings of upper gain bounds the optimum sat on, and what each
        re-tuning gave (:mod:`eapopt.tuning.widening`).
    limiting_bounds : tuple of str
        Upper bounds the final optimum sits on, each with why it was not widened (further):
        the reason the result may not be the best reachable.
    structures_skipped : dict
        Structure -> why it was not tuned (``structure="auto"``: the bounds or the plant rule it
        out, e.g. PIDF while ``Tf`` has no range).
    model_set : ModelSetReport or None
        A Hammerstein model or a set of models (:mod:`eapopt.tuning.model_set`): the designs with
        and without the compensator, each member's numbers, and which loop each comes from
        (then ``objective_value`` and the metrics are the exact nonlinear loop's, the margins
        and checks the compensated linear parts'); None otherwise.
    """

    design: PID
    success: bool
    objective: str
    objective_value: float
    margins: tuple
    metrics: Mapping[str, Any]
    metrics_by_plant: Mapping[str, Any]
    checks: tuple
    active_bounds: Mapping[str, str]
    active_constraints: tuple
    starts: tuple
    solver: SolverInfo
    physical_limit: Mapping[str, float] = field(default_factory=dict)
    physical_limit_notes: Mapping[str, str] = field(default_factory=dict)
    spread: Mapping[str, Any] = field(default_factory=dict)
    message: str = ""
    problem: Mapping[str, Any] = field(default_factory=dict)
    optimality: str = ""
    structure: str = ""
    structures: tuple = ()
    noise: Mapping[str, Any] = field(default_factory=dict)
    budget: Mapping[str, int] = field(default_factory=dict)
    units: tuple[str, str] = ("", "")
    widenings: tuple = ()
    limiting_bounds: tuple[str, ...] = ()
    structures_skipped: Mapping[str, str] = field(default_factory=dict)
    model_set: Any = None

    @property
    def margins_nominal(self) -> Margins:
        return self.margins[0]

    def tuned_options(self) -> dict[str, float]:
        """The derivative filter and set-point weights that were decision variables, as tuned."""
        from eapopt.tuning.structures import FIXED_TF_STRUCTURES

        bounds = self.problem.get("bounds", {})  # the reported space: the largest structure's
        fixed = ("Tf",) if self.structure in FIXED_TF_STRUCTURES else ()
        return {k: float(getattr(self.design, k)) for k in ("Tf", "b", "c")
                if k in bounds and bounds[k][1] > bounds[k][0] and k not in fixed}

    def options_line(self) -> str:
        """The tuned derivative filter / set-point weights as one indented line ("" if none)."""
        opts = self.tuned_options()
        if not opts:
            return ""
        return "  " + "   ".join(f"{k} = {v:.6g}{' s' if k == 'Tf' else ''}" for k, v in opts.items()) + "   (tuned)"

    def structure_costs(self) -> dict[str, dict[str, float]]:
        """Structure -> its verified ``objective_value`` and what choosing it costs against the
        chosen design (``cost``, the objective's difference, and ``cost_pct``; nan where that
        structure or the tuning has no verified design)."""
        best = self.objective_value if self.success else math.nan
        out = {}
        for s in self.structures:
            d, pct = s.cost(best)
            out[s.structure] = {"objective_value": _f(s.objective_value), "cost": d, "cost_pct": pct}
        return out

    def failed_checks(self) -> list:
        return [c for c in self.checks if not c["ok"]]

    @property
    def verified(self) -> bool:
        """True when every constraint held on the exact simulation and margins (same as ``success``)."""
        return self.success

    def design_json(self) -> dict[str, Any]:
        """The ``margins``/``metrics``/``solver`` sections of the design JSON (docs/user-guide.md, "File formats")."""
        from eapopt.loop.evaluation import margins_section

        return {"margins": margins_section(self.margins[0]), "metrics": dict(self.metrics),
                "solver": self.solver_record()}

    def design_record(self) -> dict[str, Any]:
        """The whole design JSON of the tuned design, as ``eapopt tune --out`` writes it
        (:func:`eapopt.loop.pid.design_record` with the objective, the verdict, the active
        bounds and the constraints tuned under)."""
        from eapopt.loop.pid import design_record

        sec = self.design_json()
        return design_record(self.design, margins=sec["margins"], metrics=sec["metrics"], solver=sec["solver"],
                             extra={"objective": self.objective, "verified": self.success,
                                    "bounds_active": dict(self.active_bounds),
                                    "constraints": dict(self.problem.get("constraints", {}))},
                             units=self.units)

    def solve_statuses(self) -> dict[str, int]:
        """How many NLP solves ended with each solver status, over every start."""
        from collections import Counter

        return dict(Counter(st for s in self.starts for st in s.statuses))

    def solver_record(self) -> dict[str, Any]:
        """The tuning as one solver record: success = verified; the last NLP's status in the message."""
        s = self.solver
        n = sum(st.solves for st in self.starts)
        return {"success": self.success,
                "status": "verified" if self.success else "failed verification",
                "message": f"{n} NLP solves from {len(self.starts)} start(s); last NLP: {s.status} ({s.message})",
                "iterations": n, "time_s": s.time_s}

    def summary_line(self) -> str:
        """One line: status, objective value, verified PM."""
        mg = self.margins[0]
        return (f"{'verified' if self.success else 'FAILED'}: {self.objective} = {self.objective_value:.4g}, "
                f"PM {mg.phase_margin_deg:.2f} deg (all crossovers), {self.solver.time_s:.2f} s")

    def summary_head(self) -> list[str]:
        """The summary's first lines: status, gains (and tuned options), active bounds and constraints."""
        d = self.design
        st = f", {self.structure.upper()}" if self.structure else ""
        out = [f"{'TUNED' if self.success else 'FAILED'} ({self.objective}{st}): {self.message}",
               f"  {gains_text(d, self.units)}"]
        if self.tuned_options():
            out.append(self.options_line())
        if self.active_bounds:
            out.append("  on a bound: " + ", ".join(f"{k} ({v})" for k, v in self.active_bounds.items()))
        out += [f"  bounds widened: {w.describe()}" for w in self.widenings]
        if self.limiting_bounds:
            out.append("  NOT NECESSARILY THE BEST REACHABLE: the optimum sits on "
                       + "; ".join(self.limiting_bounds))
        if self.active_constraints:
            out.append("  active constraints: " + "; ".join(self.active_constraints))
        return out

    def summary_tail(self) -> list[str]:
        """The summary's last lines: optimality, physical limits, spread, solver and solve statuses."""
        from eapopt._util.formatting import fmt

        out = [f"  OPTIMAL: {self.optimality}"] if self.optimality else []
        if self.noise:
            n = self.noise
            u, y = self.units
            ks = suffix(ratio(u, y))
            model = n.get("noise_source") == "model"
            drive = ("drive noise unknown (no sensor noise level)" if n.get("noise_std") is None else
                     f"drive noise {fmt(n['drive_noise_rms'])}{suffix(u)} rms from the model's noise H e, "
                     f"sigma_e = {fmt(n['noise_std'])}{suffix(y)}" if model else
                     f"drive noise {fmt(n['drive_noise_rms'])}{suffix(u)} rms from white sensor noise "
                     f"{fmt(n['noise_std'])}{suffix(y)}")
            h2 = "||K S H||_2" if model else "||KS||_2"
            out.append(f"  noise: {drive}; {h2} = {fmt(n['ks_h2'])}{ks}, max |KS| = {fmt(n['ks_max'])}{ks} "
                       f"at {fmt(n['ks_max_hz'])} Hz")
        if len(self.structures) > 1:
            chosen = self.objective_value if self.success else None
            out.append("  structures: " + "; ".join(s.line(self.objective, chosen)
                                                   for s in self.structures))
        fr = self.problem.get("filter_range")
        if fr is not None and any(s.structure == "pidf" for s in self.structures):
            out.append(f"  PIDF's filter range Tf in [{fmt(fr[0])}, {fmt(fr[1])}] s: derived from Ts and the "
                       "crossover reach (the problem states no filter; derivative_filter_s = 0 or Tf = [0, 0] keeps "
                       "eq. (4) and tries no PIDF)")
        out += [f"  not tuned: {k} ({why})" for k, why in self.structures_skipped.items()]
        out += [f"  physical limit ({k}): {fmt(v)} s (no input settles sooner; LP proven)"
                for k, v in self.physical_limit.items() if k not in self.physical_limit_notes]
        out += [f"  physical limit ({k}): {note}" for k, note in self.physical_limit_notes.items()]
        if self.spread:
            out.append("  spread over the plant set: "
                       + "; ".join(f"{k} [{fmt(a)}, {fmt(b)}]" for k, (a, b) in self.spread.items()))
        s = self.solver
        budget = (f" of at most {self.budget['max_nlp_solves']}" if self.budget else "")
        out.append(f"  solver: {s.status} ({s.iterations} it, last solve); total {s.time_s:.2f} s; "
                   f"{len(self.starts)} NLP start(s), {sum(st.solves for st in self.starts)} NLP solves{budget}")
        if self.solve_statuses():
            out.append("  NLP solves: " + ", ".join(f"{n} x {k}" for k, n in self.solve_statuses().items()))
        if self.model_set is not None:
            out += self.model_set.lines(self.units[1])
        return out

    def summary(self) -> str:
        """Gains, what limits them, verified margins and metrics, solver status."""
        from eapopt._util.formatting import fmt, table

        mg = self.margins[0]
        xs = ", ".join(f"{c.margin:.2f} deg @ {c.frequency_hz:.4g} Hz" for c in mg.gain_crossovers)
        rows = [(name, m["overshoot_pct"], m["settling_time_s"], m["rise_time_s"], m["effort"], m["peak_u"])
                for name, m in self.metrics.items()]
        return "\n".join(self.summary_head() + [
            f"  PM = {fmt(mg.phase_margin_deg)} deg (crossovers: {xs}); GM = {fmt(mg.gain_margin_db)} dB; "
            f"Ms = {fmt(mg.ms)}; whole-sample delay tolerated = {fmt(mg.max_stable_delay_samples)}",
            *self._operating_point(),
            table(rows, ("scenario", "overshoot %", "settling (s)", "rise (s)", *self._drive_heads())),
        ] + self.summary_tail())

    def _drive_heads(self) -> tuple[str, str]:
        """The effort and peak-drive headers: of ``u - u0`` for a design with an operating point."""
        u = self.units[0]
        dev = self.design.offsets != (0.0, 0.0)
        return (label("effort of u-u0" if dev else "effort", times(u, "s")), label("peak |u-u0|" if dev else "peak |u|", u))

    def _operating_point(self) -> list[str]:
        """The line stating a design's operating point and absolute drive limits ([] about the origin)."""
        if self.design.offsets == (0.0, 0.0):
            return []
        from eapopt.data.units import suffix

        (u0, y0), (lo, hi) = self.design.offsets, self.design.absolute_limits
        u, y = self.units
        return [f"  operating point: u0 = {u0:.6g}{suffix(u)}, y0 = {y0:.6g}{suffix(y)}, drive [{lo:.6g}, {hi:.6g}]"
                f"{suffix(u)} absolute; the metrics below are of the deviations (eapopt tune prints the levels "
                "absolute)"]

    def _repr_html_(self) -> str:
        """The summary as HTML (a notebook's rich output): verdict, gains, margins, metrics, checks."""
        from eapopt._util.formatting import html_block, html_table

        mg = self.margins[0]
        margins = html_table([(mg.phase_margin_deg, mg.crossover_hz, mg.gain_margin_db, mg.ms,
                               mg.max_stable_delay_samples)],
                             ("PM (deg)", "crossover (Hz)", "GM (dB)", "Ms", "delay tolerated (samples)"),
                             "verified margins (nominal plant)")
        rows = [(name, m["overshoot_pct"], m["settling_time_s"], m["rise_time_s"], m["effort"], m["peak_u"])
                for name, m in self.metrics.items()]
        metrics = html_table(rows, ("scenario", "overshoot %", "settling (s)", "rise (s)", *self._drive_heads()),
                             "verified responses")
        checks = html_table([(c["key"], c["plant"], c["value"], f"{c['sense']} {c['limit']:.4g}",
                              "ok" if c["ok"] else "FAILS") for c in self.checks],
                            ("constraint", "plant", "value", "needs", "status"), "constraints")
        tables = [margins, metrics, checks] + ([self.model_set.html()] if self.model_set is not None else [])
        return html_block(self.summary_line(), self.summary_head()[1:] + self._operating_point(), tables)

    def to_dict(self) -> dict[str, Any]:
        return {
            "design": self.design.to_dict(),
            "success": self.success,
            "objective": self.objective,
            "objective_value": _f(self.objective_value),
            "margins": [m.to_dict() for m in self.margins],
            "metrics": dict(self.metrics),
            "metrics_by_plant": dict(self.metrics_by_plant),
            "checks": list(self.checks),
            "active_bounds": dict(self.active_bounds),
            "active_constraints": list(self.active_constraints),
            "starts": [s.to_dict() for s in self.starts],
            "solver": self.solver.to_dict(),
            "physical_limit": dict(self.physical_limit),
            "physical_limit_notes": dict(self.physical_limit_notes),
            "spread": {k: list(v) for k, v in self.spread.items()},
            "message": self.message,
            "problem": dict(self.problem),
            "optimality": self.optimality,
            "structure": self.structure,
            "structures": [s.to_dict() for s in self.structures],
            "structure_costs": self.structure_costs(),
            "noise": dict(self.noise),
            "budget": dict(self.budget),
            "widenings": [w.to_dict() for w in self.widenings],
            "limiting_bounds": list(self.limiting_bounds),
            "structures_skipped": dict(self.structures_skipped),
            "model_set": None if self.model_set is None else self.model_set.to_dict(),
        }
