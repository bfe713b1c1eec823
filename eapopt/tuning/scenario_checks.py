"""The checks of a tuning problem's plants and scenarios, before anything is solved.

Used by :func:`eapopt.tuning.tuning_problem.make_tuning_problem`: each scenario is sampled at the
controller's Ts with its drive limits, must have something to measure and an objective that
measures it, must be simulable by every plant over its length, and reachable: every
reference level, and for a load scenario every load, needs a steady-state drive inside the
scenario's limits (:class:`InfeasibleError`, proven, naming the drive needed).
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.pid import PID
from eapopt.loop.scenarios import SampledScenario, as_scenario, check_holdable
from eapopt.models.polynomial import PolynomialModel

__all__ = ["MAX_SAMPLES", "MAX_GROWTH", "TRACKING_OBJECTIVES", "LOAD_OBJECTIVES", "plant_set", "tuning_scenarios"]

#: Longest scenario the unrolled NLP accepts (samples).
MAX_SAMPLES = 100_000
#: An unstable plant may grow by at most this factor over a scenario (a stabilising loop holds it
#: down; the factor bounds the open-loop growth the simulation and the NLP carry in double
#: precision, with four digits left of the sixteen).
MAX_GROWTH = 1e12
#: Poles within this distance of the unit circle are on it (they grow polynomially, not
#: exponentially).
UNIT_CIRCLE_TOL = 1e-6
#: Objectives that measure a tracking scenario, a load scenario (effort: either).
TRACKING_OBJECTIVES = ("settling", "overshoot", "iae", "ise", "itae")
LOAD_OBJECTIVES = ("iae-load", "settling-load")


def _sampled(sc, base: PID) -> SampledScenario:
    """A scenario (or a bare reference) at the controller's Ts, with the controller's
    drive limits where the scenario names none."""
    return as_scenario(sc).with_limits(base.u_min, base.u_max).sample(base.Ts)


def _check_simulable(model: PolynomialModel, sc: SampledScenario, label: str) -> None:
    """The scenario fits the unrolled NLP, and the plant's poles outside the unit circle grow
    by at most :data:`MAX_GROWTH` over it (poles on the circle, integrators among them, grow
    polynomially: always simulable)."""
    if sc.n > MAX_SAMPLES:
        raise TuningError(
            f"scenario {sc.name!r} is {sc.n} samples long; the tuning NLP unrolls at most {MAX_SAMPLES}"
        )
    poles = np.atleast_1d(model.poles())
    rho = float(np.max(np.abs(poles))) if poles.size else 0.0
    if rho > 1.0 + UNIT_CIRCLE_TOL:
        n_ok = math.log(MAX_GROWTH) / math.log(rho)
        if sc.n > n_ok:
            raise TuningError(
                f"scenario {sc.name!r} ({sc.n} samples) is longer than {label} can simulate stably: "
                f"its pole of modulus {rho:.6g} grows by more than {MAX_GROWTH:g} in {int(n_ok)} samples"
            )


def _check_reachable(model: PolynomialModel, sc: SampledScenario, label: str,
                     offsets: tuple[float, float] = (0.0, 0.0)) -> None:
    """Every level of a tracking scenario holdable within its drive limits
    (:func:`eapopt.loop.scenarios.check_holdable`); for a load scenario, every load rejectable at
    the set-point: the steady drive ``r0 / G(1) - d`` inside the limits (``-d`` for an
    integrating plant)."""
    if not sc.at_setpoint:
        levels = {float(sc.r[k0]) for k0, _, _ in sc.steps} | {float(sc.r[-1])}
        check_holdable(model, levels, sc.u_min, sc.u_max, f"scenario {sc.name!r} on {label}", offsets=offsets)
        return
    r0 = float(sc.r[0])
    for k0, _, _ in ((0, 0, 0.0),) + sc.loads:
        d = float(sc.load[k0])
        try:
            check_holdable(model, (r0,), sc.u_min, sc.u_max, f"scenario {sc.name!r} on {label}", load=d,
                           offsets=offsets)
        except InfeasibleError as exc:
            raise InfeasibleError(f"{exc}; no design exists: reduce the load or widen the drive") from None


def plant_set(problem, base: PID, model, plants, plant_names) -> tuple[tuple, tuple[str, ...]]:
    if plants:
        plant_list = tuple(plants)
        names = tuple(plant_names) if plant_names else tuple(f"plant {i}" for i in range(len(plant_list)))
    else:
        plant_list = (model if model is not None else problem.model,)
        names = ("nominal",)
    for p in plant_list:
        if abs(p.Ts - base.Ts) > 1e-9 * base.Ts:
            raise TuningError(f"model Ts = {p.Ts:g} s differs from the controller's Ts = {base.Ts:g} s")
    return plant_list, names


def _check_measured(sc: SampledScenario, weights: Mapping[str, float]) -> None:
    """Every tuning scenario has something to measure and an objective that measures it."""
    if sc.scenario.periodic:
        raise TuningError(f"scenario {sc.name!r} ({sc.kind}) is a periodic tracking test, measured by its "
                          "tracking rms: tune it with the objective tracking-rms (--objective tracking-rms), or "
                          "tune on step or load scenarios")
    kind_objs = LOAD_OBJECTIVES if sc.at_setpoint else TRACKING_OBJECTIVES
    if not (set(weights) & set(kind_objs + ("effort",))):
        other = "iae-load or settling-load" if sc.at_setpoint else "settling, iae, ise, itae or overshoot"
        raise TuningError(f"scenario {sc.name!r} ({sc.kind}) is not measured by the objective "
                          f"{', '.join(weights)}: add {other} (weights), or tune on other scenarios")
    if sc.at_setpoint and not sc.loads:
        raise TuningError(f"load scenario {sc.name!r} has no load step (its load is 0 throughout)")
    if not sc.at_setpoint and not sc.steps:
        raise TuningError(f"scenario {sc.name!r} has no step (its reference is 0 throughout): the "
                          f"{', '.join(weights)} objective needs a step to measure")


def _check_every_term_measures(data, weights: Mapping[str, float], problem) -> None:
    """Every weighted term of the objective measures at least one of the tuning's scenarios
    (a load term over step scenarios only would be dropped without a word)."""
    for key, w in weights.items():
        if not w:
            continue
        load = key in LOAD_OBJECTIVES
        if not load and key not in TRACKING_OBJECTIVES:
            continue
        if any(sc.at_setpoint == load for sc in data):
            continue
        kind = "load" if load else "tracking (step)"
        others = [s.name for s in getattr(problem, "scenarios", ()) if (getattr(s, "kind", "") == "load") == load
                  and not getattr(s, "periodic", False)]
        hint = (f"; the problem's {kind} scenarios: {', '.join(others)} (add them to [tuning] scenarios or "
                f"tune with --scenario NAME for each scenario)") if others else f"; add a {kind} scenario"
        raise TuningError(f"the objective term {key} measures {kind} scenarios, and none of the tuning's "
                          f"scenarios ({', '.join(sc.name for sc in data)}) is one{hint}")


def tuning_scenarios(problem, scenarios, base: PID, weights: Mapping[str, float], plant_list, names
                      ) -> tuple[SampledScenario, ...]:
    """The scenarios to tune on, sampled; each measured, simulable and reachable on every plant."""
    if scenarios is None:
        scen_objs = tuple(problem.tuning_scenarios) or tuple(problem.scenarios)
    else:
        scen_objs = tuple(problem.scenario(s) if isinstance(s, str) else s for s in scenarios)
    if not scen_objs:
        raise TuningError("the problem has no scenario to tune on")
    data = tuple(_sampled(s, base) for s in scen_objs)
    for sc in data:
        _check_measured(sc, weights)
        for p, nm in zip(plant_list, names):
            _check_simulable(p, sc, f"the model ({nm})")
            _check_reachable(p, sc, f"the model ({nm})", base.offsets)
    _check_every_term_measures(data, weights, problem)
    return data
