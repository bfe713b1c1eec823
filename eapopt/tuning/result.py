"""Tuning results (frozen, with ``to_dict``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from .._casadi import SolverInfo
from ..control import PID
from ..margins import Margins

__all__ = ["StartResult", "TuneResult"]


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

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "start": dict(self.start), "start_objective": _f(self.start_objective),
                "start_feasible": self.start_feasible, "final": dict(self.final),
                "objective": _f(self.objective), "feasible": self.feasible, "solves": self.solves,
                "time_s": self.time_s}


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
        Scenario -> best settling time any input within the drive limits reaches (s).
    spread : dict
        Robust tuning: metric -> (min, max) over the plant set.
    message : str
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
    spread: Mapping[str, Any] = field(default_factory=dict)
    message: str = ""
    problem: Mapping[str, Any] = field(default_factory=dict)

    @property
    def margins_nominal(self) -> Margins:
        return self.margins[0]

    def failed_checks(self) -> list:
        return [c for c in self.checks if not c["ok"]]

    def design_json(self) -> dict[str, Any]:
        """The ``margins``/``metrics``/``solver`` sections of the design JSON of DESIGN.md."""
        mg = self.margins[0]
        return {
            "margins": {
                "phase_margin_deg": mg.phase_margin_deg,
                "crossover_hz": mg.crossover_hz,
                "gain_margin_db": mg.gain_margin_db,
                "ms": mg.ms,
                "mt": mg.mt,
                "delay_margin_samples": mg.delay_margin_samples,
                "max_stable_delay_samples": mg.max_stable_delay_samples,
                "closed_loop_stable": mg.closed_loop_stable,
                "gain_crossovers": [c.to_dict() for c in mg.gain_crossovers],
            },
            "metrics": dict(self.metrics),
            "solver": self.solver.to_dict(),
        }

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
            "spread": {k: list(v) for k, v in self.spread.items()},
            "message": self.message,
            "problem": dict(self.problem),
        }
