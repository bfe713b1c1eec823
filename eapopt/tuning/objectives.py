"""Exact objective values from verified metrics (what every design is scored on).

Tracking scenarios (their steps measured by :class:`eapopt.loop.metrics.StepMetrics`):
``settling``: the 2 % (or ``band``) settling time of docs/glossary.md, the worst over the
steps of a scenario; ``overshoot``: the largest overshoot (%) of its steps;
``iae``/``ise``/``itae``: summed over its steps.  Load scenarios (their load steps measured
by :class:`eapopt.loop.metrics.LoadMetrics`): ``settling-load``: the worst settling time after a
load step, in the band ``band |G(1) d|``; ``iae-load``: the IAE after the load steps, summed.
``effort`` (``Ts sum |usat|`` over the record) measures both kinds.  An objective measures
only the scenarios of its kind; a weighted objective is ``sum_i w_i J_i`` over the ones that
measure the scenario.  Scenarios aggregate by the worst case or the sum; plants by the
worst case or the mean.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["scenario_value", "weighted_value", "objective_value", "per_scenario_values", "scenario_metrics",
           "measures"]

_LOAD = {"iae-load": "iae", "settling-load": "settling_time_s"}
_TRACKING = ("settling", "overshoot", "iae", "ise", "itae")


def measures(name: str, at_setpoint: bool) -> bool:
    """Whether objective ``name`` measures a load scenario (``at_setpoint``) or a tracking one."""
    if name == "effort":
        return True
    return (name in _LOAD) if at_setpoint else (name in _TRACKING)


def scenario_metrics(tp, js: int, t, r, y, usat=None, u=None) -> tuple:
    """The metrics of scenario ``js`` of ``tp`` for one response: a StepMetrics per step, or
    a LoadMetrics per load step (band scale ``|G(1) d|`` of the nominal plant).  The arrays
    may be the first ``len(y)`` samples of the scenario only (the screening's horizon)."""
    sc = tp.scenarios[js]
    return sc.metrics(t, r, y, usat=usat, u=u, band=tp.band, scales=tp.load_scales[js] if sc.at_setpoint else None)


def scenario_value(name: str, steps: Sequence, usat, Ts: float) -> float:
    """One objective on one scenario (exact).

    Parameters
    ----------
    name : str
        An objective of :data:`eapopt.tuning.tuning_problem.OBJECTIVES` that measures the scenario.
    steps : sequence of StepMetrics or LoadMetrics
        The scenario's steps (or load steps).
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
    if name == "settling-load":
        return max(m.settling_time_s for m in steps)
    if name == "iae-load":
        return float(sum(m.iae for m in steps))
    if name == "effort":
        if usat is not None:
            return Ts * float(np.sum(np.abs(usat)))
        return float(sum(m.effort for m in steps))
    raise KeyError(name)


def weighted_value(tp, steps: Sequence, usat=None, at_setpoint: bool = False) -> float:
    """The problem's (weighted) objective on one scenario: ``sum_i w_i J_i`` over the
    objectives that measure it (``at_setpoint``: a load scenario)."""
    v = 0.0
    for name, w in tp.weights.items():
        if measures(name, at_setpoint):
            v += w * scenario_value(name, steps, usat, tp.base.Ts)
    return v


def per_scenario_values(tp, pv) -> list[float]:
    """The (weighted) objective of each scenario on one plant's verification."""
    return [weighted_value(tp, steps, sim.usat, sc.at_setpoint)
            for sc, sim, steps in zip(tp.scenarios, pv.sims, pv.metrics)]


def objective_value(tp, pvs) -> float:
    """Aggregate over scenarios (worst/sum) and plants (worst/mean); inf if never settled."""
    per_plant = []
    for pv in pvs:
        if len(pv.sims) < len(pv.metrics):  # not simulated (an ill-posed algebraic loop)
            return float("inf")
        vals = per_scenario_values(tp, pv)
        per_plant.append(max(vals) if tp.aggregate == "worst" else float(sum(vals)))
    if tp.robust_aggregate == "worst":
        return float(max(per_plant))
    return float(np.mean(per_plant))
