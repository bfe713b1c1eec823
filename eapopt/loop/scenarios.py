"""Scenarios: the closed-loop tests a design is judged on.  One type, :class:`Scenario`.

A scenario is a named reference with the drive limits it runs at (and the kind of test
it is).  Problem files build them (:mod:`eapopt.problem.problem_file`), :func:`eapopt.evaluate`
and :func:`eapopt.report.comparison` simulate them, the tuning samples them.  Its sampled form
at a sampling period, :class:`SampledScenario` (time, reference samples and the step
segments of :func:`eapopt.loop.metrics.step_segments`), is derived by one function,
:meth:`Scenario.sample`.

Drive limits have no default: a scenario that names none runs at the limits of the
design (or, in the tuning, of the problem's controller), and a design without limits
runs unsaturated.

Kinds (:data:`SCENARIO_KINDS`) say how the test was written: a reference to track
(``step``, ``back-and-forth``, ``file``: a reference read from a CSV; ``sine`` and ``triangle``:
periodic scanning references, measured by the tracking rms), or ``load``: an
input load disturbance to reject, the loop at rest on a constant set-point when the load
steps in (``load`` holds the disturbance, added to the applied input at the plant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from eapopt.data.signals import PERIODIC_KINDS
from eapopt.errors import DesignError
from eapopt.loop.metrics import StepSegment, step_segments

__all__ = ["SCENARIO_KINDS", "TRACKING_KINDS", "PERIODIC_SCENARIO_KINDS", "Scenario", "SampledScenario",
           "as_scenario"]

#: Kinds of scenario: references to track, and ``load`` (input load disturbance rejection).
SCENARIO_KINDS = ("step", "back-and-forth", "file", "load", "sine", "triangle")
#: The periodic tracking kinds, measured by the rms error after the first period (no step metrics).
PERIODIC_SCENARIO_KINDS = PERIODIC_KINDS
#: The kinds that track their reference (steps measured by the step metrics, periodic ones by
#: the tracking rms).
TRACKING_KINDS = ("step", "back-and-forth", "file") + PERIODIC_SCENARIO_KINDS


def _limit(v, what: str, name: str) -> float | None:
    if v is None:
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise DesignError(f"scenario {name!r}: {what} must be a number, got {v!r}") from None
    if math.isnan(v):
        raise DesignError(f"scenario {name!r}: {what} is NaN")
    return v


@dataclass(frozen=True)
class Scenario:
    """A closed-loop test: a named reference and the drive limits to apply.

    Attributes
    ----------
    name : str
    reference : Reference or array_like
        A :class:`eapopt.data.signals.Reference` (sampled at the design's period) or samples.
    u_min, u_max : float or None
        Drive limits (input units); None: the design's (or the problem controller's).
    kind : str
        One of :data:`SCENARIO_KINDS`.
    spec : tuple of (key, value)
        The parameters the scenario was written with (a problem file's keys).
    load : Reference or array_like, optional
        Kind ``load`` only: the input load disturbance (input units), added to the applied
        input at the plant; the reference is then the constant set-point the loop rests on.
    """

    name: str
    reference: Any
    u_min: float | None = None
    u_max: float | None = None
    kind: str = "step"
    spec: tuple[tuple[str, Any], ...] = ()
    load: Any = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise DesignError(f"a scenario name must be a string, got {type(self.name).__name__}")
        if self.kind not in SCENARIO_KINDS:
            raise DesignError(f"scenario {self.name!r}: unknown kind {self.kind!r}; use one of "
                              f"{', '.join(SCENARIO_KINDS)}")
        lo = _limit(self.u_min, "u_min", self.name)
        hi = _limit(self.u_max, "u_max", self.name)
        if lo is not None and hi is not None and not lo < hi:
            raise DesignError(f"scenario {self.name!r}: u_min ({lo:g}) must be below u_max ({hi:g})")
        if (self.kind == "load") != (self.load is not None):
            raise DesignError(f"scenario {self.name!r}: a load disturbance belongs to (and only to) kind 'load'")
        if self.periodic and getattr(self.reference, "kind", None) != self.kind:
            raise DesignError(f"scenario {self.name!r}: a {self.kind} scenario needs a {self.kind} reference "
                              f"(eapopt.{self.kind})")
        object.__setattr__(self, "u_min", lo)
        object.__setattr__(self, "u_max", hi)

    @property
    def periodic(self) -> bool:
        """True for a periodic tracking scenario (``sine``, ``triangle``)."""
        return self.kind in PERIODIC_SCENARIO_KINDS

    @property
    def period_s(self) -> float:
        """The reference's period (s), of a periodic scenario."""
        if not self.periodic:
            raise DesignError(f"scenario {self.name!r} ({self.kind}) has no period")
        return 1.0 / self.reference.frequency_hz

    @property
    def duration(self) -> float:
        """Length of the reference (s); only a :class:`~eapopt.data.signals.Reference` has one."""
        if not hasattr(self.reference, "duration"):
            raise DesignError(f"scenario {self.name!r}: a reference given as samples has no duration "
                              "without a sampling period (use sample(Ts))")
        return self.reference.duration

    def limits(self, u_min: float, u_max: float) -> tuple[float, float]:
        """The scenario's drive limits, the given ones where the scenario names none."""
        return (u_min if self.u_min is None else self.u_min, u_max if self.u_max is None else self.u_max)

    def with_limits(self, u_min: float, u_max: float) -> "Scenario":
        """This scenario with the given limits where it names none (:meth:`limits`)."""
        lo, hi = self.limits(u_min, u_max)
        return self if (lo, hi) == (self.u_min, self.u_max) else replace(self, u_min=lo, u_max=hi)

    def sample(self, Ts: float) -> "SampledScenario":
        """The scenario sampled at ``Ts``: time, reference and step segments (read-only)."""
        from eapopt.loop.simulation import sample_reference

        t, r, ref_name = sample_reference(self.reference, Ts)
        t = np.array(t, dtype=float)
        r = np.array(r, dtype=float)
        d = np.zeros_like(r)
        if self.kind == "load":
            d = np.array(sample_reference(self.load, Ts)[1], dtype=float)
            if d.size != r.size:
                raise DesignError(f"scenario {self.name!r}: the load has {d.size} samples, the set-point {r.size}")
            if np.any(r != r[0]):
                raise DesignError(f"scenario {self.name!r}: a load scenario rests on a constant set-point")
        for a in (t, r, d):
            a.setflags(write=False)
        sc = self if self.name else replace(self, name=ref_name)
        if self.kind == "load":
            return SampledScenario(sc, float(Ts), t, r, (), d, step_segments(d))
        if self.periodic:
            return SampledScenario(sc, float(Ts), t, r, (), d, ())
        return SampledScenario(sc, float(Ts), t, r, step_segments(r), d, ())

    def to_dict(self) -> dict[str, Any]:
        d = {"name": self.name, "kind": self.kind, "u_min": self.u_min, "u_max": self.u_max}
        d.update({k: (str(v) if hasattr(v, "__fspath__") else v) for k, v in self.spec})
        return d

    @property
    def tracking(self) -> bool:
        """True when the scenario tracks its reference (not a load scenario)."""
        return self.kind in TRACKING_KINDS


@dataclass(frozen=True)
class SampledScenario:
    """A :class:`Scenario` sampled at ``Ts`` (built by :meth:`Scenario.sample` only).

    Attributes
    ----------
    scenario : Scenario
    Ts : float
    t, r : numpy.ndarray
        Time (s) and reference samples (read-only).
    steps : tuple of StepSegment
        :func:`eapopt.loop.metrics.step_segments` of ``r`` (none for a load scenario).
    load : numpy.ndarray
        The input load disturbance (zeros but for a load scenario).
    loads : tuple of StepSegment
        :func:`eapopt.loop.metrics.step_segments` of ``load`` (the load steps).
    """

    scenario: Scenario
    Ts: float
    t: np.ndarray
    r: np.ndarray
    steps: tuple[StepSegment, ...]
    load: np.ndarray | None = None
    loads: tuple[StepSegment, ...] = ()

    @property
    def at_setpoint(self) -> bool:
        """True for a load scenario: the loop starts at rest on the set-point ``r[0]``."""
        return self.scenario.kind == "load"

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def kind(self) -> str:
        return self.scenario.kind

    @property
    def u_min(self) -> float:
        """The scenario's lower drive limit (-inf when it names none)."""
        return -math.inf if self.scenario.u_min is None else self.scenario.u_min

    @property
    def u_max(self) -> float:
        """The scenario's upper drive limit (inf when it names none)."""
        return math.inf if self.scenario.u_max is None else self.scenario.u_max

    @property
    def n(self) -> int:
        return int(self.r.size)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "n": self.n, "u_min": self.u_min, "u_max": self.u_max,
                "steps": [list(s) for s in self.steps], "loads": [list(s) for s in self.loads]}


def as_scenario(obj) -> Scenario:
    """A :class:`Scenario` as given, or one without limits around a reference (or samples).

    Raises
    ------
    DesignError
        ``obj`` is neither a scenario nor a reference.
    """
    if isinstance(obj, Scenario):
        return obj
    if hasattr(obj, "sample") and hasattr(obj, "name"):  # an eapopt.data.signals.Reference
        kind = obj.kind if getattr(obj, "kind", None) in PERIODIC_SCENARIO_KINDS else "step"
        return Scenario(obj.name, obj, kind=kind)
    try:
        np.asarray(obj, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"expected a Scenario, a Reference or reference samples, got a {type(obj).__name__}") \
            from None
    return Scenario("reference", obj)


def check_holdable(model, levels, u_min: float, u_max: float, what: str) -> None:
    """Raise :class:`~eapopt.errors.InfeasibleError` if the drive cannot hold a level at steady state.

    Holding a constant output ``r`` needs the input ``u_ss = r / G(1)`` (``G(1)`` the plant's DC
    gain); a level whose ``u_ss`` lies outside ``[u_min, u_max]`` can never be reached, whatever
    the controller.  The message says the steady-state input needed, in the plant's units.

    Parameters
    ----------
    model : PolynomialModel
    levels : iterable of float
        The constant levels of the reference (output unit).
    what : str
        What is checked, for the message (``"scenario 'step-1'"``, ``"--step 80"``).
    """
    from eapopt.data.units import suffix
    from eapopt.errors import InfeasibleError

    g = float(model.dc_gain())
    u_unit, y_unit = model.units
    if not math.isfinite(g) or g == 0.0:
        raise InfeasibleError(f"{what}: the plant's DC gain is {g:g}: no input holds a constant output")
    for lev in sorted(set(float(v) for v in levels)):
        u_ss = lev / g
        if not (u_min - 1e-12 <= u_ss <= u_max + 1e-12):
            raise InfeasibleError(
                f"{what} is infeasible: holding r = {lev:g}{suffix(y_unit)} needs u = {u_ss:.4g}{suffix(u_unit)} "
                f"at steady state (DC gain {g:.4g}{suffix(model.gain_unit)}) but the drive is limited to "
                f"[{u_min:g}, {u_max:g}]{suffix(u_unit)}")
