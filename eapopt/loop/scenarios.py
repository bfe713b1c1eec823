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
    def start(self) -> str:
        """How the loop starts (:func:`eapopt.loop.simulation.simulate`'s ``start``): ``"setpoint"``
        for a load scenario (at rest on ``r[0]``), ``"rest"`` for a tracking one."""
        return "setpoint" if self.at_setpoint else "rest"

    def simulate(self, model, design, *, use_limits: bool = True, **kwargs):
        """The closed-loop response of ``design`` on ``model`` to this scenario.

        The one simulation of a scenario, whatever asks for it (evaluation, comparison,
        tuning): the reference ``r``, the input load ``load`` and the start of its kind
        (:attr:`start`), run by :func:`eapopt.loop.simulation.simulate`.

        Parameters
        ----------
        model : PolynomialModel
            The plant.
        design : PID
            The controller; its drive limits apply where the scenario names none.
        use_limits : bool
            Run at the scenario's own drive limits (where it names them); False: at the design's.
        **kwargs
            Passed to :func:`eapopt.loop.simulation.simulate` (``noise``, ``disturbance``,
            ``delay_samples``).

        Returns
        -------
        SimResult
        """
        from eapopt.loop.simulation import simulate

        if use_limits:
            lo, hi = self.scenario.limits(design.u_min, design.u_max)
            if (lo, hi) != (design.u_min, design.u_max):
                design = design.replace(u_min=lo, u_max=hi)
        return simulate(model, design, self.r, load=self.load, start=self.start, name=self.name, **kwargs)

    def metrics(self, t, r, y, usat=None, u=None, *, band: float = 0.02, scales=None, dc_gain=None) -> tuple:
        """The metrics of one response to this scenario: a StepMetrics per step (tracking), or a
        LoadMetrics per load step (band ``band |G(1) d|``).

        The arrays may be the first ``len(y)`` samples of the scenario only (a shorter horizon);
        the load steps that start inside it are measured.

        Parameters
        ----------
        t, r, y : array_like
            Time (s), reference and output of the response.
        usat, u : array_like, optional
            Applied and computed input (for the effort and saturation metrics).
        band : float
            Settling band (fraction of the step, or of ``|G(1) d|`` for a load step).
        scales : sequence of float, optional
            Load scenario: the band reference of each load step (:func:`eapopt.loop.metrics.load_band_scale`).
        dc_gain : float, optional
            Load scenario without ``scales``: the plant's DC gain ``G(1)`` they are computed from.

        Raises
        ------
        DesignError
            A load scenario with neither ``scales`` nor ``dc_gain``.
        """
        from eapopt.loop.metrics import load_band_scale, load_metrics, multi_step_metrics

        if not self.at_setpoint:
            return multi_step_metrics(t, r, y, usat=usat, u=u, band=band)
        if scales is None:
            if dc_gain is None:
                raise DesignError(f"load scenario {self.name!r}: its metrics need the band scales or the DC gain")
            scales = [load_band_scale(dc_gain, d) for _k0, _k1, d in self.loads]
        n = len(y)
        return tuple(load_metrics(t, r, y, k0=k0, k_end=min(k1, n), size=d, scale=scale, usat=usat, u=u, band=band)
                     for (k0, k1, d), scale in zip(self.loads, scales) if k0 < n)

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


def check_holdable(model, levels, u_min: float, u_max: float, what: str, load: float = 0.0,
                   offsets: tuple[float, float] = (0.0, 0.0)) -> None:
    """Raise :class:`~eapopt.errors.InfeasibleError` if the drive cannot hold a level at steady state.

    Holding a constant output ``r`` against a constant input load ``d`` needs the input
    ``u_ss = r / G(1) - d`` (``G(1)`` the plant's DC gain; :func:`steady_drive`); a level whose
    ``u_ss`` lies outside ``[u_min, u_max]`` can never be reached, whatever the controller.  An
    integrating plant (a pole at z = 1) holds every level with ``u_ss = -d``.  The message says
    the steady-state input needed, in the plant's units.

    Parameters
    ----------
    model : PolynomialModel
    levels : iterable of float
        The constant levels of the reference (output unit).
    u_min, u_max : float
        The drive limits (input unit).
    what : str
        What is checked, for the message (``"scenario 'step-1'"``, ``"--step 80"``).
    load : float
        A constant input load at the plant's input (input unit).
    offsets : (float, float)
        The operating point ``(u0, y0)`` the levels and limits are deviations from; the message
        states the absolute values.
    """
    from eapopt.data.units import suffix
    from eapopt.errors import InfeasibleError

    g = float(model.dc_gain())
    u_unit, y_unit = model.units
    u0, y0 = offsets
    for lev in sorted(set(float(v) for v in levels)):
        u_ss = steady_drive(g, lev, load, what)
        if not (u_min - 1e-12 <= u_ss <= u_max + 1e-12):
            held = (f"rejecting the load {load:g}{suffix(u_unit)} at r = {y0 + lev:g}{suffix(y_unit)} needs the steady "
                    "drive" if load else f"holding r = {y0 + lev:g}{suffix(y_unit)} needs")
            raise InfeasibleError(
                f"{what} is infeasible: {held} u = {u0 + u_ss:.4g}{suffix(u_unit)} "
                f"at steady state (DC gain {g:.4g}{suffix(model.gain_unit)}) but the drive is limited to "
                f"[{u0 + u_min:g}, {u0 + u_max:g}]{suffix(u_unit)}")


def steady_drive(dc_gain: float, level: float, load: float = 0.0, what: str = "the level") -> float:
    """The constant input that holds the output ``level`` against the input load ``load``:
    ``level / G(1) - load`` (``-load`` for an integrating plant, ``G(1) = +-inf``).

    Parameters
    ----------
    dc_gain : float
        The plant's DC gain ``G(1)`` (output per input unit; +-inf for an integrator).
    level : float
        The output to hold (output unit).
    load : float
        The constant input load (input unit).
    what : str
        What is checked, for the message.

    Raises
    ------
    InfeasibleError
        ``G(1) = 0`` (a zero at z = 1, or undefined) and ``level != 0``: no input holds it.
    """
    from eapopt.errors import InfeasibleError

    g = float(dc_gain)
    if level == 0.0:
        return -float(load)
    if math.isnan(g) or g == 0.0:
        raise InfeasibleError(f"{what}: the plant's DC gain is {g:g}: no input holds a constant output {level:g}")
    return float(level) / g - float(load)
