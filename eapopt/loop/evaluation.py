"""Verify a design on a model: loop margins plus exact simulation and metrics per scenario.

This is what every design is judged on (the paper design, tuned designs, hand
designs alike): :func:`evaluate` returns an :class:`Evaluation` whose numbers come
from :mod:`eapopt.loop.stability_margins`, :func:`eapopt.loop.simulation.simulate` and
:mod:`eapopt.loop.metrics` only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from eapopt.errors import DesignError, SimulationOverflowError
from eapopt.loop.metrics import (
    LoadMetrics,
    StepMetrics,
    halfwidths,
    load_band_scale,
    scenario_summary,
    tracking_summary,
)
from eapopt.loop.pid import PID, as_pid
from eapopt.loop.scenarios import as_scenario
from eapopt.loop.simulation import SimResult, check_compatible
from eapopt.loop.stability_margins import Margins, margins
from eapopt.models.hysteresis import is_hammerstein
from eapopt.models.polynomial import PolynomialModel, as_model

__all__ = ["ScenarioResult", "Evaluation", "evaluate", "design_json_sections", "margins_section"]


@dataclass(frozen=True)
class ScenarioResult:
    """One scenario of an evaluation: the simulation and the metrics of every step.

    Attributes
    ----------
    name : str
        The scenario's name.
    sim : SimResult
        Its closed-loop response.
    steps : tuple of StepMetrics or LoadMetrics
        The metrics of each reference step (tracking) or each load step (kind ``load``).
    kind : str
        The scenario's kind (:data:`eapopt.loop.scenarios.SCENARIO_KINDS`).
    tracking : dict or None
        A periodic (sine, triangle) scenario's metrics (:func:`eapopt.loop.metrics.tracking_summary`:
        ``tracking_rms`` after the first period, in output units, and the input metrics); None for
        a step or load scenario.
    """

    name: str
    sim: SimResult
    steps: tuple[StepMetrics | LoadMetrics, ...]
    kind: str = "step"
    tracking: dict | None = None

    @property
    def at_setpoint(self) -> bool:
        """True for a load scenario (its steps are load steps, measured as LoadMetrics)."""
        return self.kind == "load"

    @property
    def first(self) -> StepMetrics:
        """Metrics of the first step (the only one for a step scenario)."""
        if not self.steps:
            raise DesignError(f"scenario {self.name!r} is a periodic tracking test: it has no step metrics "
                              "(see its tracking_rms)")
        return self.steps[0]

    def halfwidth(self) -> np.ndarray:
        """The settling band's half-width per sample (:func:`eapopt.loop.metrics.halfwidths`)."""
        return halfwidths(len(self.sim.t), self.steps)

    @property
    def tracking_rms(self) -> float:
        """The rms tracking error after the first period (output units), of a periodic scenario."""
        if self.tracking is None:
            raise DesignError(f"scenario {self.name!r} is a step scenario: its tracking_rms is not measured "
                              "(use a sine or triangle scenario)")
        return self.tracking["tracking_rms"]

    def summary(self) -> dict[str, float]:
        """The design-JSON metrics (docs/user-guide.md, "File formats") for this scenario
        (:func:`eapopt.loop.metrics.scenario_summary`, or the tracking metrics of a periodic one)."""
        return dict(self.tracking) if self.tracking is not None else scenario_summary(self.steps)


@dataclass(frozen=True)
class Evaluation:
    """Margins and scenario results of one design on one model.

    Attributes
    ----------
    design : PID
        The design evaluated.
    margins : Margins
        Its loop margins on the model.
    scenarios : tuple of ScenarioResult
        One exact simulation with its metrics per scenario, in the order given.
    band : float
        The settling band used for the metrics (fraction of the step).
    units : (str, str)
        The plant's input and output units (``""``: not stated).
    """

    design: PID
    margins: Margins
    scenarios: tuple[ScenarioResult, ...]
    band: float = 0.02
    units: tuple[str, str] = ("", "")

    def scenario(self, name: str) -> ScenarioResult:
        for s in self.scenarios:
            if s.name == name:
                return s
        raise DesignError(f"no scenario named {name!r} (have: {', '.join(s.name for s in self.scenarios)})")

    def to_dict(self) -> dict[str, Any]:
        return {
            "design": self.design.to_dict(),
            "margins": self.margins.to_dict(),
            "metrics": {s.name: s.summary() for s in self.scenarios},
            "band": self.band,
            "units": list(self.units),
        }


def evaluate(
    model: PolynomialModel,
    design: PID,
    scenarios: Iterable | None = None,
    *,
    band: float = 0.02,
    use_scenario_limits: bool = True,
    load_gain: float | None = None,
) -> Evaluation:
    """Margins of the linear loop and exact saturated simulations of ``design``.

    Parameters
    ----------
    model : PolynomialModel or HammersteinModel
        The plant.  A Hammerstein model's loop is simulated through its hysteresis (and the
        design's compensator); its margins are those of ``C G``, its linear part's loop, which is
        the compensated loop when the compensator is the model's own operator.
    design : PID, or anything :func:`eapopt.loop.pid.as_pid` accepts
    scenarios : iterable of Scenario (or references), optional
        The tests to simulate, e.g. a problem's ``scenarios``; none: margins only.
    band : float
        Settling band of the step metrics.
    use_scenario_limits : bool
        Simulate each scenario with its own drive limits (as the problem files
        say, e.g. +-3 V for the back-and-forth sequence) instead of the design's;
        a scenario that names none runs at the design's.
    load_gain : PolynomialModel or float, optional
        The plant whose :func:`eapopt.loop.metrics.load_band_scale` is the settling band's
        reference of a load step ``d`` (default ``model``; a perturbed plant is measured
        against its nominal), or its DC gain ``G(1)`` (then ``|G(1) d|``).

    Notes
    -----
    Each scenario is simulated and measured as its kind says (:meth:`SampledScenario.simulate`,
    :meth:`SampledScenario.metrics`): a tracking scenario from rest, a load scenario at rest
    on its set-point with the load added at the plant input.
    """
    design = as_pid(design)
    model = as_model(model, design.Ts)
    check_compatible(model, design)
    scen = tuple(as_scenario(s) for s in (scenarios or ()))
    m = margins(model.linear if is_hammerstein(model) else model, design)
    results = []
    for sc in scen:
        sampled = sc.sample(design.Ts)
        try:
            sim = sampled.simulate(model, design, use_limits=use_scenario_limits)
        except SimulationOverflowError as exc:
            why = "" if m.closed_loop_stable else (
                f" (closed-loop pole of modulus {max(abs(p) for p in m.closed_loop_poles):.6g}"
                + ("; the model itself is unstable" if not model.is_stable() else "") + ")")
            raise SimulationOverflowError(
                f"{design.label} on scenario {sc.name!r}: the closed loop diverges ({exc.signal} overflows at t = "
                f"{exc.t_s:.4g} s){why}", signal=exc.signal, sample=exc.sample, t_s=exc.t_s, result=exc.result
            ) from None
        if sc.periodic:
            tracking = tracking_summary(sim.t, sim.r, sim.y, sc.period_s, usat=sim.usat, u=sim.u)
            results.append(ScenarioResult(sampled.name, sim, (), sampled.kind, tracking=tracking))
            continue
        ref = model if load_gain is None else load_gain
        scales = [load_band_scale(ref, d, k1 - k0, band) for k0, k1, d in sampled.loads]
        steps = sampled.metrics(sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u, band=band, scales=scales)
        results.append(ScenarioResult(sampled.name, sim, steps, sampled.kind))
    return Evaluation(design, m, tuple(results), band, model.units)


def margins_section(mg: Margins) -> dict[str, Any]:
    """The ``margins`` section of the design JSON (docs/user-guide.md, "File formats")."""
    return {
        "phase_margin_deg": mg.phase_margin_deg,
        "crossover_hz": mg.crossover_hz,
        "gain_margin_db": mg.gain_margin_db,
        "ms": mg.ms,
        "mt": mg.mt,
        "delay_margin_samples": mg.delay_margin_samples,
        "max_stable_delay_samples": mg.max_stable_delay_samples,
        "closed_loop_stable": mg.closed_loop_stable,
        "gain_crossovers": [c.to_dict() for c in mg.gain_crossovers],
    }


def design_json_sections(ev: Evaluation) -> dict[str, Any]:
    """The ``margins`` and ``metrics`` sections of the design JSON (docs/user-guide.md, "File
    formats") and the plant's ``units`` (input, output): the keyword arguments of
    :func:`eapopt.loop.pid.save_design`."""
    return {"margins": margins_section(ev.margins), "metrics": {s.name: s.summary() for s in ev.scenarios},
            "units": ev.units}
