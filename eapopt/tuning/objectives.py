"""Exact objective values from verified step metrics (what every design is scored on).

``settling``: the 2 % (or ``band``) settling time of docs/glossary.md, the worst over the
steps of a scenario; ``overshoot``: the largest overshoot (%) of its steps;
``iae``/``ise``/``itae``: summed over its steps; ``effort``: ``Ts sum |usat|`` over
the record.  Scenarios aggregate by the worst case or the sum; plants by the worst
case or the mean.  A weighted objective is ``sum_i w_i J_i`` per scenario.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..metrics import StepMetrics

__all__ = ["scenario_value", "weighted_value", "objective_value", "per_scenario_values"]


def scenario_value(name: str, steps: Sequence[StepMetrics], usat, Ts: float) -> float:
    """One objective on one scenario (exact).

    Parameters
    ----------
    name : str
        An objective of :data:`eapopt.tuning.problem.OBJECTIVES`.
    steps : sequence of StepMetrics
        The scenario's steps.
    usat : array_like or None
        The applied input over the whole record (effort covers it all); None: the
        steps' own efforts.
    Ts : float
        Sampling period (s) of ``usat``.
    """
    if name == "settling":
        return max(m.settling_time_s for m in steps)
    if name == "overshoot":
        return max(m.overshoot_pct for m in steps)
    if name in ("iae", "ise", "itae"):
        return float(sum(getattr(m, name) for m in steps))
    if name == "effort":
        if usat is not None:
            return Ts * float(np.sum(np.abs(usat)))
        return float(sum(m.effort_Vs for m in steps))
    raise KeyError(name)


def weighted_value(tp, steps: Sequence[StepMetrics], usat=None) -> float:
    """The problem's (weighted) objective on one scenario: ``sum_i w_i J_i``."""
    v = 0.0
    for name, w in tp.weights.items():
        v += w * scenario_value(name, steps, usat, tp.base.Ts)
    return v


def per_scenario_values(tp, pv) -> list[float]:
    """The (weighted) objective of each scenario on one plant's verification."""
    return [weighted_value(tp, steps, sim.usat) for sim, steps in zip(pv.sims, pv.metrics)]


def objective_value(tp, pvs) -> float:
    """Aggregate over scenarios (worst/sum) and plants (worst/mean); inf if never settled."""
    per_plant = []
    for pv in pvs:
        vals = per_scenario_values(tp, pv)
        per_plant.append(max(vals) if tp.aggregate == "worst" else float(sum(vals)))
    if tp.robust_aggregate == "worst":
        return float(max(per_plant))
    return float(np.mean(per_plant))
