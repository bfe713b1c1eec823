"""The tuning problem: decision variables, bounds, scaling, scenarios, plants, checks.

:func:`make_tuning_problem` turns a :class:`eapopt.problem.problem_file.Problem` (plus the
overrides of ``eapopt tune``) into a frozen :class:`TuningProblem` and checks,
*before* anything is solved, everything that can be checked:

* the objective is known and the problem has what it needs (a step to settle on);
* bounds are ordered (``lo <= hi``) and finite; the band lies in (0, 1);
* each scenario can be simulated stably over its length by the model(s);
* each scenario is reachable at all: every reference level needs the steady-state
  input ``r / G(1)`` (0 on an integrating plant) inside the scenario's drive limits
  (:class:`InfeasibleError`);
* the sign of the gains is the one a stable loop can have (:func:`feedback_sign`);
* zero steady-state error needs integral action: ``Ki`` must be allowed above 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from eapopt._util.numeric_range import NumberRange, checked_number
from eapopt.designs.back_calculation import design_ka
from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.metrics import load_band_scale
from eapopt.loop.pid import PID
from eapopt.loop.scenarios import SampledScenario
from eapopt.models.polynomial import PolynomialModel
from eapopt.problem.problem_file import DRIVE_NOISE_FRACTION
from eapopt.problem.problem_file import OBJECTIVES as _PROBLEM_OBJECTIVES
from eapopt.tuning.scenario_checks import plant_set, tuning_scenarios
from eapopt.tuning.structures import STRUCTURES, fitting_structures, structure_bounds

__all__ = ["GAINS", "VARIABLES", "BOUND_RTOL", "ZERO_BOUND_FRACTION", "OBJECTIVES", "STRUCTURES",
           "DRIVE_NOISE_FRACTION", "TuningProblem", "make_tuning_problem", "problem_constraints",
           "problem_noise_source", "feedback_sign"]

#: The PID + anti-windup gains.
GAINS = ("Kp", "Ki", "Kd", "Ka")
#: Every possible decision variable, in this order: the gains, the derivative filter time
#: constant Tf (s) and the set-point weights b, c.  A variable with lo == hi is fixed.
VARIABLES = GAINS + ("Tf", "b", "c")
#: Objective names (``weighted`` = a dict of weights over the smooth ones); one list with
#: the problem files' (:data:`eapopt.problem.problem_file.OBJECTIVES`).
OBJECTIVES = _PROBLEM_OBJECTIVES
#: The objectives solved exactly by the settling bisection (alone or together: the worst
#: settling time over every scenario, each measured by its own kind's definition).
SETTLING_OBJECTIVES = ("settling", "settling-load")
AGGREGATES = ("worst", "sum")
#: A value within this fraction of a non-zero bound's own magnitude is on that bound.
BOUND_RTOL = 1e-4
#: A value within this fraction of the range of a bound at 0 is on it: the threshold below
#: which the NLP's scaling (:meth:`eapopt.tuning.nlp.LoopNLP._scaling`) takes a start to be at 0.
ZERO_BOUND_FRACTION = 1e-9


def _bound_tolerance(bound: float, span: float, rtol: float) -> float:
    """How near ``bound`` a value is on it (:meth:`TuningProblem.active_bounds`)."""
    return rtol * abs(bound) if bound != 0 else ZERO_BOUND_FRACTION * span


@dataclass(frozen=True)
class TuningProblem:
    """Everything the solvers need; built by :func:`make_tuning_problem`.

    Attributes
    ----------
    plants : tuple of PolynomialModel
        The nominal plant first; more for robust tuning.
    scenarios : tuple of SampledScenario
        The scenarios sampled at the controller's Ts, with their drive limits (the
        problem controller's where a scenario names none).
    base : PID
        Law, anti-windup scheme, Ts, drive limits and the fixed gains.
    bounds : dict name -> (lo, hi)
        Bounds of every variable of :data:`VARIABLES` (``lo == hi`` fixes it; ``Tf``,
        ``b``, ``c`` are fixed at the controller's values unless bounded).
    forced : dict name -> reason
        Gains fixed by a constraint (e.g. ``Kd = 0`` by a delay margin with eq. (4)).
    objective : str
        A name of :data:`OBJECTIVES` or ``"weighted"``.
    weights : dict
    band : float
    aggregate : str
        Over scenarios: ``"worst"`` or ``"sum"``.
    robust_aggregate : str
        Over plants: ``"worst"`` or ``"mean"``.
    constraints : dict
        ``pm_deg`` and the optional ones (None = not imposed).
    name : str
    filter_range : (float, float) or None
        The range of ``Tf`` (s) the PIDF structure tunes because the problem states no
        derivative filter (:attr:`eapopt.problem.problem_file.Problem.filter_range`), or None.
    """

    plants: tuple[PolynomialModel, ...]
    plant_names: tuple[str, ...]
    scenarios: tuple[SampledScenario, ...]
    base: PID
    bounds: Mapping[str, tuple[float, float]]
    forced: Mapping[str, str]
    objective: str
    weights: Mapping[str, float]
    band: float
    aggregate: str
    robust_aggregate: str
    constraints: Mapping[str, Any]
    name: str = "problem"
    #: The controller's own Tf, b, c (the values they keep when not tuned).
    option_defaults: Mapping[str, float] = field(default_factory=lambda: {"Tf": 0.0, "b": 1.0, "c": 1.0})
    #: The back-calculation gain the problem's ``[design] Ka`` gives the classical starts
    #: (None: :meth:`start_ka` derives one from the start's gains).
    design_ka: float | None = None
    #: Sensor noise (1 sigma, output units) or None when unknown.
    noise_std: float | None = None
    #: What ``noise_std`` is the std of (:data:`eapopt.loop.noise.NOISE_SOURCES`): ``"sensor"``,
    #: white output noise the user gave; ``"model"``, the model's innovation ``e`` entering as
    #: ``H e`` (each plant's own noise model ``H``).
    noise_source: str = "sensor"
    #: +1, or -1 for a reverse-acting plant set (a stable loop needs negative gains,
    #: :func:`feedback_sign`; the sign of the DC gain for a stable plant): the problem is then
    #: stated for the mirrored plants ``-P`` with mirrored drive limits, where the gains are
    #: positive; :meth:`real_design` maps a design back (``Kp, Ki, Kd`` negated).
    direction: int = 1
    #: The controller structure these bounds describe (:data:`STRUCTURES`), or "" when the
    #: bounds are the problem's own.
    structure: str = ""
    #: The structures the problem's own bounds and constraints admit, smallest first.
    fitting: tuple[str, ...] = ()
    #: The range of ``Tf`` (s) the PIDF structure tunes because the problem states no filter
    #: (:attr:`eapopt.problem.problem_file.Problem.filter_range`), or None.
    filter_range: tuple[float, float] | None = None

    #: Per scenario, the settling band's reference of each load step: ``|G(1) d|`` on the
    #: nominal plant (:func:`eapopt.loop.metrics.load_band_scale`); () for a tracking scenario.
    load_scales: tuple[tuple[float, ...], ...] = ()

    # ------------------------------------------------------------ objectives
    @property
    def exact_settling(self) -> bool:
        """True when the objective is solved by the settling bisection (``settling`` and/or
        ``settling-load``)."""
        return set(self.weights) <= set(SETTLING_OBJECTIVES)

    def segments(self, js: int) -> list[tuple[int, int, float]]:
        """``(k0, k_end, halfwidth)`` of every measured segment of scenario ``js``: its steps
        (``band |s|``) or its load steps (``band |G(1) d|``)."""
        sc = self.scenarios[js]
        if sc.loads:
            return [(k0, k1, self.band * sk) for (k0, k1, _d), sk in zip(sc.loads, self.load_scales[js])]
        return [(k0, k1, self.band * abs(s)) for k0, k1, s in sc.steps]

    # ------------------------------------------------------------ variables
    def start_ka(self, Kp: float, Ki: float) -> float:
        """Back-calculation gain for a start whose design method gives none.

        The problem's ``[design] Ka`` when it names one; otherwise ``Ki / Kp``, i.e. a
        tracking time equal to the integral time ``Ti = Kp / Ki`` (Astrom & Hagglund's
        rule of thumb, docs/method.md); clipped into the Ka bounds
        (:func:`eapopt.designs.back_calculation.design_ka`, as ``eapopt design``).
        """
        return design_ka(Kp, Ki, self.design_ka, self.bounds["Ka"])

    @property
    def free(self) -> tuple[str, ...]:
        """Variables that are decision variables (``lo < hi``), in :data:`VARIABLES` order."""
        return tuple(g for g in VARIABLES if self.bounds[g][1] > self.bounds[g][0])

    @property
    def model(self) -> PolynomialModel:
        return self.plants[0]

    def lo_hi(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([self.bounds[g][0] for g in self.free])
        hi = np.array([self.bounds[g][1] for g in self.free])
        return lo, hi

    def scale(self, pid: PID) -> np.ndarray:
        """Scaled decision vector in [0, 1] of a design (clipped to the bounds)."""
        lo, hi = self.lo_hi()
        v = np.array([getattr(pid, g) for g in self.free])
        return np.clip((v - lo) / (hi - lo), 0.0, 1.0)

    def gains(self, xs) -> dict[str, float]:
        """Every variable of :data:`VARIABLES` from a scaled vector (fixed ones at their value)."""
        lo, hi = self.lo_hi()
        v = lo + (hi - lo) * np.asarray(xs, dtype=float).reshape(-1)
        out = {g: float(self.bounds[g][0]) for g in VARIABLES}
        out.update({g: float(x) for g, x in zip(self.free, v)})
        return out

    def values(self, pid: PID) -> dict[str, float]:
        """The four gains of ``pid`` and any free ``Tf``, ``b``, ``c`` (what a report lists)."""
        return {k: float(getattr(pid, k)) for k in VARIABLES if k in GAINS or k in self.free}

    def complete(self, values: Mapping[str, float]) -> dict[str, float]:
        """Every variable of :data:`VARIABLES`: ``values``, the rest at the base design's
        gains and the controller's Tf, b, c (not clipped)."""
        default = {k: getattr(self.base, k) for k in GAINS} | dict(self.option_defaults)
        return {k: float(values[k]) if k in values else float(default[k]) for k in VARIABLES}

    def clipped(self, values: Mapping[str, float]) -> dict[str, float]:
        """Every variable of :data:`VARIABLES`: ``values`` completed (:meth:`complete`) and
        clipped into the bounds (the gains :meth:`design` would build a PID of)."""
        return {k: float(min(max(v, self.bounds[k][0]), self.bounds[k][1])) for k, v in self.complete(values).items()}

    def design(self, xs=None, *, gains: Mapping[str, float] | None = None, method: str = "tuned",
               name: str = "") -> PID:
        """The :class:`PID` of a scaled vector (or of explicit values; missing ones stay
        at the base design's, clipped to their bounds)."""
        return self.base.replace(**self.clipped(self.gains(xs) if gains is None else gains), method=method, name=name)

    def active_bounds(self, pid: PID, rtol: float = BOUND_RTOL) -> dict[str, str]:
        """Which gains (and free Tf, b, c) sit on a bound: name -> "lower" / "upper" / "fixed".

        A value is on a bound within ``rtol`` of the bound's own magnitude; on a bound at 0,
        within :data:`ZERO_BOUND_FRACTION` of the range (where the NLP's scaling, too, takes
        a variable to be at 0).  A gain a decade or more inside a wide range is not on it.

        Parameters
        ----------
        pid : PID
            The design, in the problem's (forward-acting) sign.
        rtol : float, optional
            The relative tolerance on a non-zero bound.
        """
        out = {}
        for g in VARIABLES:
            lo, hi = self.bounds[g]
            if g not in GAINS and hi == lo:
                continue  # Tf, b, c fixed by the controller: not a decision, not reported
            if hi == lo:
                out[g] = "fixed" + (f" ({self.forced[g]})" if g in self.forced else "")
                continue
            v = float(getattr(pid, g))
            if v <= lo + _bound_tolerance(lo, hi - lo, rtol):
                out[g] = "lower"
            elif v >= hi - _bound_tolerance(hi, hi - lo, rtol):
                out[g] = "upper"
        return out

    def real_design(self, pid: PID) -> PID:
        """The design for the real plant: ``pid`` itself, or for a reverse-acting plant the
        mirrored design (``Kp, Ki, Kd`` negated, the real drive limits)."""
        if self.direction == 1:
            return pid
        return pid.replace(Kp=-pid.Kp, Ki=-pid.Ki, Kd=-pid.Kd, u_min=-pid.u_max, u_max=-pid.u_min)

    def real(self) -> "TuningProblem":
        """The problem on the real plants and drive limits (itself unless reverse-acting)."""
        if self.direction == 1:
            return self
        return replace(self, plants=tuple(_mirrored(p) for p in self.plants),
                       scenarios=tuple(_mirrored_scenario(sc) for sc in self.scenarios),
                       base=self.real_design(self.base), direction=1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "structure": self.structure,
            "direction": self.direction,
            "noise_std": self.noise_std,
            "noise_source": self.noise_source,
            "objective": self.objective,
            "weights": dict(self.weights),
            "band": self.band,
            "aggregate": self.aggregate,
            "robust_aggregate": self.robust_aggregate,
            "plants": list(self.plant_names),
            "scenarios": [s.to_dict() for s in self.scenarios],
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "forced": dict(self.forced),
            "constraints": dict(self.constraints),
            "filter_range": None if self.filter_range is None else list(self.filter_range),
        }


# ------------------------------------------------------------------ checks
def _weight_dict(objective: Mapping) -> dict[str, float]:
    """The positive weights of a weight table, checked."""
    w = {}
    for k, v in objective.items():
        if k not in OBJECTIVES:
            raise TuningError(f"unknown objective {k!r} in the weights; use {', '.join(OBJECTIVES)}")
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise TuningError(f"objective weight {k} must be a number, got {v!r}") from None
        v = checked_number(v, f"objective weight {k}", TuningError, NumberRange(0.0))
        if v > 0:
            w[k] = v
    return w


def _weights(objective) -> tuple[str, dict[str, float]]:
    if isinstance(objective, str):
        if objective not in OBJECTIVES:
            raise TuningError(f"unknown objective {objective!r}; use one of {', '.join(OBJECTIVES)}")
        return objective, {objective: 1.0}
    if isinstance(objective, Mapping):
        w = _weight_dict(objective)
        if not w:
            raise TuningError("the objective weights are all zero")
        if len(w) == 1:
            (k,) = w
            return k, {k: 1.0}
        if set(w) <= set(SETTLING_OBJECTIVES):  # the worst settling time over every scenario
            if len(set(w.values())) > 1:
                raise TuningError("settling and settling-load together are the worst settling time over every "
                                  "scenario: give them equal weights")
            return "settling", {k: 1.0 for k in w}
        if set(w) & set(SETTLING_OBJECTIVES):
            raise TuningError("the settling objectives are solved exactly (bisection) and cannot be "
                              "mixed into a weighted sum; use them alone (or settling with settling-load)")
        return "weighted", w
    raise TuningError(f"objective must be a name or a dict of weights, got {type(objective).__name__}")


def _checked_band(band) -> float:
    try:
        band = float(band)
    except (TypeError, ValueError):
        raise TuningError(f"band must be a number, got {band!r}") from None
    return checked_number(band, "band (a fraction of the step)", TuningError, NumberRange(0.0, 1.0, True, True))


def _check_aggregates(objective: str, aggregate: str, robust_aggregate: str) -> None:
    if aggregate not in AGGREGATES:
        raise TuningError(f"unknown aggregate {aggregate!r}; use worst or sum")
    if robust_aggregate not in ("worst", "mean"):
        raise TuningError(f"unknown robust aggregate {robust_aggregate!r}; use worst or mean")
    if objective in SETTLING_OBJECTIVES and aggregate != "worst":
        raise TuningError("the settling objective aggregates scenarios by the worst case; use aggregate = \"worst\"")


def _checked_constraints(given: Mapping[str, Any], overrides, pm_deg) -> dict[str, Any]:
    """The problem's constraints with the overrides applied; the PM target checked."""
    cons = dict(given)
    for k, v in (overrides or {}).items():
        k = "peak_u_max" if k == "peak_u_max_V" else k  # its former name
        if k not in cons:
            raise TuningError(f"unknown constraint {k!r} (known: {', '.join(cons)})")
        cons[k] = v
    if pm_deg is not None:
        cons["pm_deg"] = pm_deg
    pm = cons.get("pm_deg")
    try:
        pm = float(pm)
    except (TypeError, ValueError):
        raise TuningError(f"phase-margin target must be a number, got {pm!r}") from None
    if not (0.0 < pm < 180.0):
        raise TuningError(f"phase-margin target must lie in (0, 180) deg, got {pm:g}")
    cons["pm_deg"] = pm
    return cons


def _checked_bounds(given: Mapping[str, Sequence[float]], overrides, at_controller: Mapping[str, float]
                    ) -> dict[str, tuple[float, float]]:
    """Bounds of every variable: the problem's, the overrides, Tf/b/c fixed at the controller's."""
    b = {g: tuple(float(x) for x in given[g]) if g in given else (at_controller[g],) * 2 for g in VARIABLES}
    for k, v in (overrides or {}).items():
        if k not in VARIABLES:
            raise TuningError(f"unknown variable {k!r} in the bounds (known: {', '.join(VARIABLES)})")
        try:
            lo, hi = (float(x) for x in v)
        except (TypeError, ValueError):
            raise TuningError(f"bounds of {k} must be a pair (lo, hi), got {v!r}") from None
        b[k] = (lo, hi)
    for k, (lo, hi) in b.items():
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise TuningError(f"bounds of {k} must be finite, got [{lo:g}, {hi:g}]")
        if lo > hi:
            raise TuningError(f"contradictory bounds: {k} lower bound {lo:g} exceeds upper bound {hi:g}")
        if lo < 0:
            raise TuningError(f"bounds of {k} must be non-negative, got [{lo:g}, {hi:g}]")
    return b


def _forced_gains(b: dict[str, tuple[float, float]], cons: Mapping[str, Any]) -> dict[str, str]:
    """Gains a constraint fixes (``b`` updated in place): ``Kd = 0`` for a delay margin with
    eq. (4)'s unfiltered derivative; the bounds must allow integral action."""
    forced: dict[str, str] = {}
    dm = cons.get("delay_margin_samples")
    if dm and b["Tf"][1] == 0.0 and b["Kd"] != (0.0, 0.0):
        # eq. (4)'s derivative has its pole at z = -1: |C(-1)| = inf, and one sample of
        # delay then destabilises the loop for every Kd > 0.
        if b["Kd"][0] > 0:
            raise InfeasibleError(
                f"delay margin of {dm} sample(s) is unreachable: eq. (4)'s derivative pole at z = -1 "
                f"makes any Kd > 0 unstable with delay, and the bounds force Kd >= {b['Kd'][0]:g}"
            )
        b["Kd"] = (0.0, 0.0)
        forced["Kd"] = "delay margin with eq. (4)'s derivative pole at z = -1"
    if b["Ki"][1] <= 0.0:
        raise InfeasibleError("zero steady-state error needs integral action, but the bounds fix Ki = 0")
    return forced


def _checked_noise(v) -> float | None:
    """A sensor-noise level: None, or a finite number >= 0 (0 means no noise: None)."""
    if v is None:
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise TuningError(f"the sensor noise must be a number (1 sigma, output units), got {v!r}") from None
    x = checked_number(x, "the sensor noise", TuningError, NumberRange(0.0))
    return x if x > 0 else None


def _noise_limit(cons: dict[str, Any], noise: float | None, base: PID) -> dict[str, Any]:
    """``drive_noise_rms``: None (not given) becomes :data:`DRIVE_NOISE_FRACTION` of the drive
    range when the noise is known; inf means no limit; a limit without a noise level is refused."""
    v = cons.get("drive_noise_rms")
    if v is not None:
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise TuningError(f"constraint drive_noise_rms must be a number, got {v!r}") from None
        if v != math.inf:
            v = checked_number(v, "constraint drive_noise_rms (inf for no limit)", TuningError,
                               NumberRange(0.0, low_open=True))
    span = base.u_max - base.u_min
    if v is None and noise is not None and math.isfinite(span):
        v = DRIVE_NOISE_FRACTION * span
    if v is not None and not math.isfinite(v):
        v = None
    if v is not None and noise is None:
        raise TuningError("constraint drive_noise_rms needs the sensor noise: give [plant] noise_std in the "
                          "problem file (or --noise), or a model with a noise variance")
    return cons | {"drive_noise_rms": v}


def problem_noise_source(problem, noise_std: float | None = None) -> str:
    """What the noise level of ``problem`` is the std of (:data:`eapopt.loop.noise.NOISE_SOURCES`):
    ``"sensor"`` for a level the user gave (``noise_std``, ``[plant] noise_std``), ``"model"``
    for the model's innovation std (``Problem.noise_std``'s fallback).

    Parameters
    ----------
    problem : Problem
        A loaded problem file.
    noise_std : float, optional
        A sensor-noise level given beside the problem (``--noise``).
    """
    if noise_std is not None:
        return "sensor"
    plant = getattr(problem, "plant", None)
    return "sensor" if getattr(plant, "noise_std", None) is not None else "model"


def problem_constraints(problem, *, pm_deg: float | None = None, noise_std: float | None = None
                        ) -> tuple[dict[str, Any], float | None]:
    """The constraints a design of ``problem`` is verified against, as the tuning imposes them,
    and the sensor noise they assume: ``[constraints]`` with the default drive-noise limit
    (:data:`DRIVE_NOISE_FRACTION` of the problem's drive range when the noise is known).

    Parameters
    ----------
    problem : Problem
        A loaded problem file.
    pm_deg : float, optional
        Replaces ``[constraints] pm_deg``.
    noise_std : float, optional
        Sensor noise (1 sigma, output units); default the problem's (``Problem.noise_std``).

    Returns
    -------
    (dict, float or None)
        The constraints (None: not imposed) and the sensor noise (None: unknown).

    Raises
    ------
    TuningError
        A bad PM target or noise level, a drive-noise limit without a noise level.
    """
    cons = _checked_constraints(problem.constraints.to_dict(), None, pm_deg)
    noise = _checked_noise(getattr(problem, "noise_std", None) if noise_std is None else noise_std)
    c = problem.controller
    base = PID(Kp=0.0, Ki=0.0, Kd=0.0, Ts=c.Ts, u_min=c.u_min, u_max=c.u_max)
    return _noise_limit(cons, noise, base), noise


def _mirrored(model: PolynomialModel) -> PolynomialModel:
    """``-P``: the plant with its numerator negated."""
    return model.replace(B=tuple(-v for v in model.B))


def _mirrored_scenario(sc: SampledScenario) -> SampledScenario:
    """The scenario for the mirrored plant: drive limits ``[-u_max, -u_min]``, load ``-d``."""
    s = sc.scenario
    lo = None if s.u_max is None else -s.u_max
    hi = None if s.u_min is None else -s.u_min
    load = -sc.load
    load.setflags(write=False)
    loads = tuple(type(seg)(seg.k0, seg.k_end, -seg.size) for seg in sc.loads)
    return replace(sc, scenario=replace(s, u_min=lo, u_max=hi), load=load, loads=loads)


def feedback_sign(plant: PolynomialModel) -> int:
    """The sign the integral gain must have for the loop to be stable: ``sign(N(1))``.

    With ``P = N/D`` (``D`` monic) and a controller with integral action,
    ``C = N_C/((z - 1) D_f)``, the closed-loop polynomial ``chi = (z - 1) D_f D + N_C N`` has
    ``chi(1) = N_C(1) N(1)``, and ``N_C(1) = Ki Ts D_f(1)`` with ``D_f(1) > 0`` (eq. (4)'s
    ``z + 1``, or a filter pole inside the circle).  A Schur-stable polynomial with a positive
    leading coefficient (the algebraic loop's well-posedness) has ``chi(1) > 0``, so every
    stable loop has ``Ki N(1) > 0``: the Nyquist criterion at zero frequency, whatever the
    plant's unstable poles.  For a stable plant ``D(1) > 0`` and this is the sign of the DC
    gain; for an open-loop unstable plant it may not be (``1/((s - 1)(0.1 s + 1))``: G(1) < 0,
    N(1) > 0); for an integrator (``D(1) = 0``) it is the sign of its gain.

    Parameters
    ----------
    plant : PolynomialModel
        The plant.

    Returns
    -------
    int
        +1 or -1.
    """
    num, den = plant.tf_num_den()
    n1 = float(np.sum(num)) * math.copysign(1.0, float(den[0]))
    if abs(n1) > 1e-12 * float(np.sum(np.abs(num))):
        return 1 if n1 > 0 else -1
    g = float(plant.dc_gain())  # a zero at z = 1 (cancelled by a pole there, or G(1) = 0)
    return -1 if g < 0 else 1


def _direction(plants, names) -> int:
    """+1 when a stable loop needs positive gains on every plant, -1 when negative ones
    (:func:`feedback_sign`); a set that needs both signs has no stable design (proven)."""
    signs = {nm: feedback_sign(p) for p, nm in zip(plants, names)}
    if len(set(signs.values())) > 1:
        neg = [nm for nm, v in signs.items() if v < 0]
        raise InfeasibleError(
            f"the plant set needs integral gains of both signs (N(1) < 0 on {', '.join(neg)}, > 0 on the others): "
            "a stable loop with integral action needs Ki N(1) > 0 on every plant, so no one design stabilises "
            "them all (proven)", proven=True)
    return int(next(iter(signs.values())))


def make_tuning_problem(
    problem,
    *,
    objective=None,
    band: float | None = None,
    pm_deg: float | None = None,
    model: PolynomialModel | None = None,
    plants: Sequence[PolynomialModel] | None = None,
    plant_names: Sequence[str] | None = None,
    scenarios: Sequence | None = None,
    bounds: Mapping[str, Sequence[float]] | None = None,
    constraints: Mapping[str, Any] | None = None,
    aggregate: str | None = None,
    robust_aggregate: str = "worst",
    structure: str | None = None,
    noise_std: float | None = None,
) -> TuningProblem:
    """Build and check a :class:`TuningProblem` from a :class:`eapopt.problem.problem_file.Problem`.

    Parameters
    ----------
    problem : Problem
        The problem file's contents (``load_problem``).
    objective : str or dict, optional
        Overrides ``problem.tuning`` (a name of :data:`OBJECTIVES` or weights).
    band : float, optional
        Settling band (fraction of the step), in (0, 1).
    pm_deg : float, optional
        Phase-margin target (overrides ``[constraints] pm_deg``).
    model : PolynomialModel, optional
        Replaces the problem's plant.
    plants, plant_names : optional
        A plant set for robust tuning (the nominal model first).
    scenarios : sequence of scenario names or scenario objects, optional
    bounds : dict name -> (lo, hi), optional
        Overrides some of the problem's bounds.  For a reverse-acting plant (one a stable
        loop needs negative gains on, :func:`feedback_sign`) the bounds of Kp, Ki, Kd bound
        their magnitudes (the gains are negative).
    constraints : dict, optional
        Overrides some constraints (``None`` values remove one; ``drive_noise_rms = inf``
        removes the default drive-noise limit).
    aggregate : {"worst", "sum"}, optional
        Over scenarios.
    robust_aggregate : {"worst", "mean"}
        Over plants.
    structure : {"pi", "pid", "pidf"}, optional
        Restrict the bounds to a controller structure (:mod:`eapopt.tuning.structures`);
        default: the problem's bounds as they are.
    noise_std : float, optional
        Sensor noise (1 sigma, output units); default the problem's (``Problem.noise_std``).

    Raises
    ------
    TuningError
        Unknown objective, contradictory bounds, bad band, too long a scenario, a
        problem without what the objective needs, a bad noise level.
    InfeasibleError
        A scenario the drive limits cannot hold in steady state; no integral action.
    """
    tun = problem.tuning
    if objective is None:
        objective = tun.objective if tun.objective != "weighted" else dict(tun.weights)
    objective, weights = _weights(objective)
    band = _checked_band(tun.band if band is None else band)
    aggregate = tun.aggregate if aggregate is None else aggregate
    _check_aggregates(objective, aggregate, robust_aggregate)
    cons = _checked_constraints(problem.constraints.to_dict(), constraints, pm_deg)
    noise = _checked_noise(getattr(problem, "noise_std", None) if noise_std is None else noise_std)
    source = problem_noise_source(problem, noise_std)
    fixed = problem.controller.pid_kwargs()
    at_controller = {"Tf": float(fixed["Tf"]), "b": 1.0, "c": 1.0}  # fixed unless bounded
    b = _checked_bounds(problem.bounds.as_dict(), bounds, at_controller)
    kw = {k: v for k, v in fixed.items() if k not in ("Tf", "b", "c")}
    base = PID(Kp=0.0, Ki=0.0, Kd=0.0, Ka=0.0, Tf=at_controller["Tf"], method="tuned", **kw)
    plant_list, names = plant_set(problem, base, model, plants, plant_names)
    data = tuning_scenarios(problem, scenarios, base, weights, plant_list, names)
    scales = tuple(tuple(load_band_scale(plant_list[0], d, k1 - k0, band) for k0, k1, d in sc.loads) for sc in data)
    direction = _direction(plant_list, names)
    if direction < 0:  # state the problem for -P, where the gains are positive
        plant_list = tuple(_mirrored(p) for p in plant_list)
        data = tuple(_mirrored_scenario(sc) for sc in data)
    tf_range = None if "Tf" in (bounds or {}) else getattr(problem, "filter_range", None)
    fitting = fitting_structures(b, at_controller["Tf"], cons, plant_list, tf_range)
    if structure is not None:
        b = structure_bounds(structure, b, at_controller["Tf"], cons, plant_list, tf_range)
    base = PID(Kp=b["Kp"][0], Ki=b["Ki"][0], Kd=b["Kd"][0], Ka=b["Ka"][0], Tf=b["Tf"][0], b=b["b"][0],
               c=b["c"][0], method="tuned", **kw)
    forced = _forced_gains(b, cons)
    cons = _noise_limit(cons, noise, base)
    if direction < 0:
        base = base.replace(u_min=-base.u_max, u_max=-base.u_min)
    return TuningProblem(
        plants=plant_list, plant_names=names, scenarios=data, base=base, bounds=b, forced=forced,
        objective=objective, weights=weights, band=band, aggregate=aggregate,
        robust_aggregate=robust_aggregate, constraints=cons, name=getattr(problem, "name", "problem"),
        option_defaults=at_controller, design_ka=problem.design.Ka, noise_std=noise, noise_source=source,
        direction=direction,
        structure=structure or "", fitting=fitting, load_scales=scales, filter_range=tf_range,
    )
