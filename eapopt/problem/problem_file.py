"""Problem files: the plant, controller, design targets, constraints and scenarios of a case.

A problem is a TOML file (``problems/paper.toml`` is the paper's case; ``eapopt problem new``
writes one for any plant) read by :func:`load_problem` into a frozen :class:`Problem`.
Everything is validated when the file is loaded: an unknown key anywhere, a wrong type, a
missing required field, ``u_min >= u_max``, a negative duration, an unknown scenario kind or
a tuning scenario that does not exist each raise :class:`~eapopt.errors.ProblemError` with a
one-line message naming the file, the table and the key (and, where there is one, the fix).

The schema, every section and key with its type, unit and default, is ``docs/problem-file.md``::

    name*, description
    [plant]*        model = "<shipped model name>"  or  path = "model.json" (relative to the file);
                    noise_std = sensor noise, 1 sigma, output unit, white (default: the
                    square root of the model's noise_variance when it has one, the std of
                    its innovation e, entering as H e through the model's noise model)
    [operating_point] input, output: the plant's operating point (u0, y0) in absolute units
                    (default: the model's ``offsets``); every drive limit and set-point of the
                    file is absolute, and the problem holds their deviations from it
    [controller]*   Ts*, u_min*, u_max*, law, antiwindup, derivative_filter_s
    [design]        pm_deg, crossover_hz, Ka
    [constraints]*  pm_deg*, gm_db, ms_max, mt_max, noise_gain_max, delay_margin_samples,
                    overshoot_max_pct, peak_u_max (or peak_u_max_V), drive_noise_rms (input
                    unit; default a fraction of the drive range when the noise is known,
                    inf = no limit; docs/method.md)
    [bounds]        Kp, Ki, Kd, Ka, Tf, b, c = [lo, hi]  (gains missing: :func:`default_bounds`;
                    Tf and derivative_filter_s both missing: the PIDF structure tunes Tf in
                    :attr:`Problem.filter_range`, derived from the plant; either stated, even
                    as 0, fixes the filter unless Tf is a range)
    [tuning]        objective, band, scenarios, aggregate, structure = "auto" | "pi" | "pid" | "pidf"
    [[scenarios]]*  name*, kind* = "step" | "back-and-forth" | "file" | "load", u_min, u_max, and
                    step:            size* (output unit; old files: size_mm) or setpoint* (the absolute
                                     level after the step, from the operating point's output),
                                     duration_s*, t_step_s = 0
                    back-and-forth:  amplitude* (old: amplitude_mm), period_s*, n_steps*,
                                     t_first_s = 0, duration_s = t_first_s + n_steps period_s
                    load:            load* (input unit), duration_s*, t_load_s = 0, setpoint = the
                                     operating point's output (absolute): the loop at rest on the set-point,
                                     an input load step at t_load_s
                    file:            path* (CSV with columns t, r; relative to the TOML file)
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from eapopt._util.resources import model_file, model_names, problem_file, problem_names
from eapopt.errors import ModelError, ProblemError
from eapopt.loop.scenarios import SCENARIO_KINDS, Scenario
from eapopt.models.hysteresis import is_hammerstein
from eapopt.models.polynomial import PolynomialModel, load_model
from eapopt.problem.bounds import GAINS, OPTIONAL_BOUNDS, Bounds, default_bounds, supported_band_hz
from eapopt.problem.bounds import derived_filter_range as _derived_filter_range
from eapopt.problem.checks import Checker as _Checker
from eapopt.problem.checks import scenario_table as _scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Problem",
    "PlantSpec",
    "ControllerSpec",
    "DesignTargets",
    "Constraints",
    "Bounds",
    "Tuning",
    "Scenario",
    "load_problem",
    "problem_from_dict",
    "default_problem_path",
    "OBJECTIVES",
    "SCENARIO_KINDS",
    "GAINS",
    "OPTIONAL_BOUNDS",
    "default_bounds",
    "DRIVE_NOISE_FRACTION",
]

#: Tuning objectives (also the keys of a weight table).
OBJECTIVES = ("settling", "overshoot", "iae", "ise", "itae", "effort", "iae-load", "settling-load")
#: Controller structures, smallest first (eapopt.tuning.structures); ``[tuning] structure``
#: takes one of them or ``auto``.
CONTROLLER_STRUCTURES = ("pi", "pid", "pidf")
AGGREGATES = ("worst", "sum")
LAWS = ("paper-eq4",)
ANTIWINDUP = ("back-calculation", "none", "clamping")
# ----------------------------------------------------------------- values
@dataclass(frozen=True)
class PlantSpec:
    """Where the plant comes from: a named model or a model JSON path."""

    model: str | None = None
    path: Path | None = None
    #: Sensor noise (1 sigma, output units) given in the file; None: the model's.
    noise_std: float | None = None

    def to_dict(self) -> dict[str, Any]:
        d = {"model": self.model} if self.model else {"path": str(self.path)}
        return d | ({"noise_std": self.noise_std} if self.noise_std is not None else {})


@dataclass(frozen=True)
class ControllerSpec:
    """The controller law and its fixed parameters."""

    Ts: float
    u_min: float
    u_max: float
    law: str = "paper-eq4"
    antiwindup: str = "back-calculation"
    derivative_filter_s: float = 0.0
    #: The operating point (u0, y0); ``u_min``, ``u_max`` are deviations from u0.
    offsets: tuple[float, float] = (0.0, 0.0)
    #: True when the file states ``derivative_filter_s`` (even 0: "no filter, do not tune one");
    #: False when it leaves it out (the law then uses 0, and the PIDF structure a derived range).
    derivative_filter_stated: bool = False

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @property
    def absolute_limits(self) -> tuple[float, float]:
        """The drive limits as the file states them (absolute input units)."""
        return (self.offsets[0] + self.u_min, self.offsets[0] + self.u_max)

    def pid_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`eapopt.loop.pid.PID` fixed by this spec."""
        return {"Ts": self.Ts, "u_min": self.u_min, "u_max": self.u_max, "law": self.law,
                "antiwindup": self.antiwindup, "Tf": self.derivative_filter_s, "offsets": self.offsets}


@dataclass(frozen=True)
class DesignTargets:
    """The targets of a classical design (``design_paper``) and the Ka it carries (None: not given)."""

    pm_deg: float
    crossover_hz: float | None = None
    Ka: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


#: Default limit of the rms drive from sensor noise, as a fraction of the drive range
#: ``u_max - u_min`` (docs/method.md, "Noise"): 1 % keeps the noise-driven input two orders
#: of magnitude inside the range, so that a design at the limit neither chatters nor
#: saturates on noise (3 sigma = 3 % of the range).  It applies whenever the sensor noise
#: is known and ``drive_noise_rms`` is not given.
DRIVE_NOISE_FRACTION = 0.01


@dataclass(frozen=True)
class Constraints:
    """Tuning constraints; None means "not imposed"."""

    pm_deg: float
    gm_db: float | None = None
    ms_max: float | None = None
    mt_max: float | None = None
    noise_gain_max: float | None = None
    delay_margin_samples: int | None = None
    overshoot_max_pct: float | None = None
    peak_u_max: float | None = None
    #: rms drive from the output noise (input units); None: the default limit, inf: none.
    drive_noise_rms: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def active(self) -> dict[str, Any]:
        """Only the constraints that are imposed."""
        return {k: v for k, v in self.__dict__.items() if v is not None}


@dataclass(frozen=True)
class Tuning:
    """What the tuner minimises.

    ``objective`` is one name of :data:`OBJECTIVES`; ``weights`` maps objective names to
    weights (``{objective: 1.0}`` for a single name).
    """

    objective: str = "settling"
    weights: tuple[tuple[str, float], ...] = (("settling", 1.0),)
    band: float = 0.02
    scenarios: tuple[str, ...] = ()
    aggregate: str = "worst"
    structure: str = "auto"
    #: The gains whose upper bound the tuner widens when the optimum sits on it
    #: (:mod:`eapopt.tuning.widening`): by default those [bounds] leaves to the defaults.
    widen_bounds: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"objective": self.objective, "weights": dict(self.weights), "band": self.band,
                "scenarios": list(self.scenarios), "aggregate": self.aggregate, "structure": self.structure,
                "widen_bounds": list(self.widen_bounds)}


@dataclass(frozen=True)
class Problem:
    """A loaded and validated problem file.

    Attributes
    ----------
    name : str
        The problem's name (``[problem] name``, else the file's stem).
    description : str
        Its free-text description.
    plant : PlantSpec
        Where the plant comes from (a model file, a shipped model name) and its units.
    model : PolynomialModel
        The nominal plant model, loaded.
    controller : ControllerSpec
        Law, sampling period, drive limits, anti-windup and fixed controller values.
    design : DesignTargets
        The classical design's targets (``[design]``: phase margin, Ka).
    constraints : Constraints
        The tuning constraints (``[constraints]``).
    bounds : Bounds
        The tuning variables' ranges (``[bounds]``, or the defaults from the model).
    tuning : Tuning
        The objective, structure, band and search settings (``[tuning]``).
    scenarios : tuple of Scenario
        The closed-loop tests (``[[scenarios]]``).
    source : Path or None
        The file it was read from (``None`` when built in memory).
    filter_range : (float, float) or None
        The derivative filter's range ``Tf`` (s) the PIDF structure tunes when the file states
        no filter (neither ``[bounds] Tf`` nor ``[controller] derivative_filter_s``):
        :func:`eapopt.problem.bounds.derived_filter_range` of the plant; None when the file
        states one (an explicit ``Tf = [0, 0]`` or ``derivative_filter_s`` fixes the filter,
        and the PIDF structure is not tried unless ``[bounds] Tf`` gives a range).
    """

    name: str
    description: str
    plant: PlantSpec
    model: PolynomialModel
    controller: ControllerSpec
    design: DesignTargets
    constraints: Constraints
    bounds: Bounds
    tuning: Tuning
    scenarios: tuple[Scenario, ...]
    source: Path | None = None
    filter_range: tuple[float, float] | None = None

    def scenario(self, name: str) -> Scenario:
        """The scenario called ``name`` (ProblemError if there is none)."""
        for s in self.scenarios:
            if s.name == name:
                return s
        raise ProblemError(
            f"{self.source or self.name}: no scenario {name!r} (has: {', '.join(s.name for s in self.scenarios)})"
        )

    @property
    def noise_std(self) -> float | None:
        """The noise level (1 sigma, output units): ``[plant] noise_std`` (white sensor noise),
        else the square root of the model's ``noise_variance`` when that is known and positive
        (its innovation std: the noise is then ``H e``, see
        :func:`eapopt.tuning.tuning_problem.problem_noise_source`), else None."""
        if self.plant.noise_std is not None:
            return self.plant.noise_std
        v = self.model.noise_variance
        return math.sqrt(v) if math.isfinite(v) and v > 0 else None

    @property
    def operating_point(self) -> tuple[float, float]:
        """``(u0, y0)``: the absolute levels the problem's deviations are measured from."""
        return self.controller.offsets

    @property
    def scenario_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.scenarios)

    @property
    def tuning_scenarios(self) -> tuple[Scenario, ...]:
        """The scenarios the tuning objective covers."""
        return tuple(self.scenario(n) for n in self.tuning.scenarios)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "source": str(self.source) if self.source else None,
            "plant": self.plant.to_dict(),
            "model": self.model.to_dict(),
            "operating_point": {"input": self.operating_point[0], "output": self.operating_point[1]},
            "controller": self.controller.to_dict(),
            "design": self.design.to_dict(),
            "constraints": self.constraints.to_dict(),
            "bounds": self.bounds.to_dict(),
            "tuning": self.tuning.to_dict(),
            "scenarios": [s.to_dict() for s in self.scenarios],
            "filter_range": None if self.filter_range is None else list(self.filter_range),
        }


_TOP = ("name", "description", "plant", "operating_point", "controller", "design", "constraints", "bounds", "tuning", "scenarios")
_PLANT = ("model", "path", "noise_std")
_CONTROLLER = ("law", "antiwindup", "Ts", "u_min", "u_max", "derivative_filter_s")
_DESIGN = ("pm_deg", "crossover_hz", "Ka")
_CONSTRAINTS = ("pm_deg", "gm_db", "ms_max", "mt_max", "noise_gain_max", "delay_margin_samples",
                "overshoot_max_pct", "peak_u_max", "peak_u_max_V", "drive_noise_rms")
_TUNING = ("objective", "band", "scenarios", "aggregate", "structure", "widen_bounds")
#: The gains ``[tuning] widen_bounds`` may name (their upper bounds are widened).
WIDENABLE = ("Kp", "Ki", "Kd")
def _plant(c: _Checker, d: Any, base: Path | None) -> tuple[PlantSpec, PolynomialModel]:
    d = c.table(d, "[plant]")
    c.keys(d, "[plant]", _PLANT)
    if ("model" in d) == ("path" in d):
        c.fail("[plant] needs exactly one of 'model' (a name) or 'path' (a model JSON file)")
    noise = c.number(d, "noise_std", "[plant]", None, nonneg=True)
    if noise is not None and not math.isfinite(noise):
        c.fail(f"[plant] noise_std must be finite, got {noise:g}")
    if "model" in d:
        v = d["model"]
        if isinstance(v, str) and v not in model_names() and (v.endswith(".json") or "/" in v or os.sep in v):
            c.fail(f"[plant] model = {v!r} names a shipped model ({', '.join(model_names())}); "
                   f"for a model file use path = {v!r}")
        name = c.string(d, "model", "[plant]", choices=tuple(model_names()))
        return PlantSpec(model=name, noise_std=noise), load_model(model_file(name))
    rel = Path(c.string(d, "path", "[plant]"))
    p = rel if rel.is_absolute() or base is None else base / rel
    if not p.is_file():
        c.fail(f"[plant] path = {str(rel)!r}: no such model file {str(p)!r} (a path is relative to the problem "
               "file's folder; write one with eapopt fit --out)")
    try:
        model = load_model(p)
    except ModelError as exc:
        c.fail(f"[plant] path: {exc}")
        raise  # unreachable
    if is_hammerstein(model):
        c.fail(f"[plant] path = {str(rel)!r} is a Hammerstein model (a hysteresis operator ahead of G): a problem's "
               "plant must be linear (its margins and designs need G's transfer function)")
    return PlantSpec(path=p, noise_std=noise), model


def _operating_point(c: _Checker, d: Any, model: PolynomialModel) -> tuple[float, float]:
    """``[operating_point]`` input, output (absolute); the model's offsets where not given."""
    if d is None:
        return model.offsets
    t = "[operating_point]"
    d = c.table(d, t)
    c.keys(d, t, ("input", "output"))
    u0 = c.number(d, "input", t, model.offsets[0])
    y0 = c.number(d, "output", t, model.offsets[1])
    if not (math.isfinite(u0) and math.isfinite(y0)):
        c.fail(f"{t} input and output must be finite, got {u0:g}, {y0:g}")
    return (u0, y0)


def _controller(c: _Checker, d: Any, op: tuple[float, float]) -> ControllerSpec:
    t = "[controller]"
    d = c.table(d, t)
    c.keys(d, t, _CONTROLLER, required=("Ts", "u_min", "u_max"))
    lo, hi = c.number(d, "u_min", t), c.number(d, "u_max", t)
    c.limits(lo, hi, t)
    return ControllerSpec(
        Ts=c.number(d, "Ts", t, positive=True),
        u_min=lo - op[0],
        u_max=hi - op[0],
        law=c.string(d, "law", t, "paper-eq4", choices=LAWS),
        antiwindup=c.string(d, "antiwindup", t, "back-calculation", choices=ANTIWINDUP),
        derivative_filter_s=c.number(d, "derivative_filter_s", t, 0.0, nonneg=True),
        offsets=op,
        derivative_filter_stated="derivative_filter_s" in d,
    )


def _constraints(c: _Checker, d: Any) -> Constraints:
    t = "[constraints]"
    d = c.table(d, t)
    c.keys(d, t, _CONSTRAINTS, required=("pm_deg",))
    pm = c.number(d, "pm_deg", t, positive=True)
    if pm >= 180:
        c.fail(f"{t} pm_deg must be below 180, got {pm:g}")
    ms = c.number(d, "ms_max", t, None, positive=True)
    if ms is not None and ms < 1:
        c.fail(f"{t} ms_max must be >= 1 (|S| = 1 is always reached at high frequency), got {ms:g}")
    return Constraints(
        pm_deg=pm,
        gm_db=c.number(d, "gm_db", t, None, nonneg=True),
        ms_max=ms,
        mt_max=c.number(d, "mt_max", t, None, positive=True),
        noise_gain_max=c.number(d, "noise_gain_max", t, None, positive=True),
        delay_margin_samples=c.integer(d, "delay_margin_samples", t, None, minimum=0),
        overshoot_max_pct=c.number(d, "overshoot_max_pct", t, None, nonneg=True),
        peak_u_max=_peak_u(c, d, t),
        drive_noise_rms=_drive_noise(c, d, t),
    )


def _peak_u(c: _Checker, d, t: str) -> float | None:
    """``peak_u_max`` (input unit), or its former name ``peak_u_max_V``; not both."""
    if "peak_u_max" in d and "peak_u_max_V" in d:
        c.fail(f"{t} gives peak_u_max twice (peak_u_max_V is its former name): keep peak_u_max")
    key = "peak_u_max_V" if "peak_u_max_V" in d else "peak_u_max"
    return c.number(d, key, t, None, positive=True)


def _drive_noise(c: _Checker, d, t: str) -> float | None:
    """``drive_noise_rms``: a positive number, or inf for no limit (absent: the default)."""
    v = c.number(d, "drive_noise_rms", t, None)
    if v is not None and not v > 0:
        c.fail(f"{t} drive_noise_rms must be positive (inf for no limit), got {v:g}")
    return v


def _design(c: _Checker, d: Any, constraints: Constraints) -> DesignTargets:
    t = "[design]"
    if d is None:
        return DesignTargets(pm_deg=constraints.pm_deg)
    d = c.table(d, t)
    c.keys(d, t, _DESIGN)
    pm = c.number(d, "pm_deg", t, constraints.pm_deg, positive=True)
    if pm >= 180:
        c.fail(f"{t} pm_deg must be below 180, got {pm:g}")
    return DesignTargets(pm_deg=pm, crossover_hz=c.number(d, "crossover_hz", t, None, positive=True),
                         Ka=c.number(d, "Ka", t, None, nonneg=True))


def _bounds(c: _Checker, d: Any, model: PolynomialModel, ctrl: ControllerSpec, band_hz: float | None = None
            ) -> Bounds:
    t = "[bounds]"
    try:
        scaled = default_bounds(model, ctrl.u_min, ctrl.u_max, band_hz=band_hz).as_dict()
    except ProblemError as exc:
        c.fail(f"{t}: {exc}")
    if d is None:
        return Bounds(**scaled)
    d = c.table(d, t)
    c.keys(d, t, GAINS + OPTIONAL_BOUNDS)
    out = {}
    for k, default in [(k, scaled[k]) for k in GAINS] + [(k, None) for k in OPTIONAL_BOUNDS]:
        if k not in d:
            out[k] = default
            continue
        v = d[k]
        if not (isinstance(v, list) and len(v) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            c.fail(f"{t} {k} must be a pair [lo, hi] of numbers, got {v!r}")
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            c.fail(f"{t} {k} bounds must be finite, got {v!r}")
        if lo > hi:
            c.fail(f"{t} {k} lower bound {lo:g} exceeds upper bound {hi:g}")
        if lo < 0:
            c.fail(f"{t} {k} lower bound {lo:g} is negative (gains, Tf and weights are non-negative)")
        out[k] = (lo, hi)
    return Bounds(**out)


def _objective(c: _Checker, obj: Any, t: str) -> tuple[str, tuple[tuple[str, float], ...]]:
    """``[tuning] objective``: a name, or a table of non-negative weights -> (objective, weights)."""
    if isinstance(obj, str):
        if obj not in OBJECTIVES:
            c.fail(f"unknown objective {obj!r} in {t}; use one of {', '.join(OBJECTIVES)} or a table of weights")
        return obj, ((obj, 1.0),)
    if not isinstance(obj, Mapping):
        c.fail(f"{t} objective must be a name or a table of weights, got {type(obj).__name__}")
    if not obj:
        c.fail(f"{t} objective table is empty")
    ws = []
    for k, w in obj.items():
        if k not in OBJECTIVES:
            c.fail(f"unknown key {k!r} in {t} objective (allowed: {', '.join(OBJECTIVES)})")
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (w >= 0 and math.isfinite(w)):
            c.fail(f"{t} objective weight {k} must be a non-negative number, got {w!r}")
        ws.append((k, float(w)))
    if not any(w > 0 for _, w in ws):
        c.fail(f"{t} objective weights are all zero")
    return "weighted", tuple(ws)


def _tuning_scenarios(c: _Checker, scen: Any, names: tuple[str, ...], t: str) -> tuple[str, ...]:
    """``[tuning] scenarios``: a non-empty list of distinct scenario names."""
    if not (isinstance(scen, list) and all(isinstance(s, str) for s in scen)):
        c.fail(f"{t} scenarios must be a list of scenario names, got {scen!r}")
    if not scen:
        c.fail(f"{t} scenarios is empty")
    for s in scen:
        if s not in names:
            c.fail(f"{t} scenarios names {s!r}, which is not a scenario (has: {', '.join(names)})")
    if len(set(scen)) != len(scen):
        c.fail(f"{t} scenarios lists a scenario twice")
    return tuple(scen)


def _widen(c: _Checker, d, t: str, default: tuple[str, ...]) -> tuple[str, ...]:
    """``[tuning] widen_bounds``: true (Kp, Ki, Kd), false (none) or a list of those gains."""
    v = d.get("widen_bounds", default)
    if isinstance(v, bool):
        return WIDENABLE if v else ()
    if isinstance(v, (list, tuple)) and all(isinstance(x, str) and x in WIDENABLE for x in v):
        return tuple(g for g in WIDENABLE if g in v)
    c.fail(f"{t} widen_bounds must be true, false or a list of {', '.join(WIDENABLE)}, got {v!r}")


def _tuning(c: _Checker, d: Any, names: tuple[str, ...], widen: tuple[str, ...] = ()) -> Tuning:
    t = "[tuning]"
    if d is None:
        return Tuning(scenarios=names, widen_bounds=widen)
    d = c.table(d, t)
    c.keys(d, t, _TUNING)
    objective, weights = _objective(c, d.get("objective", "settling"), t)
    band = c.number(d, "band", t, 0.02, positive=True)
    if band >= 1:
        c.fail(f"{t} band must lie in (0, 1) (a fraction of the step), got {band:g}")
    scen = _tuning_scenarios(c, d.get("scenarios", list(names)), names, t)
    return Tuning(objective=objective, weights=weights, band=band, scenarios=scen,
                  aggregate=c.string(d, "aggregate", t, "worst", choices=AGGREGATES),
                  structure=c.string(d, "structure", t, "auto", choices=("auto",) + CONTROLLER_STRUCTURES),
                  widen_bounds=_widen(c, d, t, widen))


def problem_from_dict(d: Mapping[str, Any], *, where: str = "problem", base: Path | None = None,
                      source: Path | None = None) -> Problem:
    """Validate a parsed problem (the TOML's dict) and build the :class:`Problem`.

    ``base`` is the folder that relative paths are resolved against.
    """
    c = _Checker(where)
    if not isinstance(d, Mapping):
        c.fail("a problem must be a table")
    c.keys(d, "the top level", _TOP, required=("name", "plant", "controller", "constraints", "scenarios"))
    name = c.string(d, "name", "the top level")
    description = c.string(d, "description", "the top level", "")
    plant, model = _plant(c, d["plant"], base)
    ctrl = _controller(c, d["controller"], _operating_point(c, d.get("operating_point"), model))
    if abs(model.Ts - ctrl.Ts) > 1e-9 * ctrl.Ts:
        c.fail(f"[controller] Ts = {ctrl.Ts:g} s differs from the plant model's Ts = {model.Ts:g} s: set "
               f"[controller] Ts = {model.Ts:g} in this file (the controller runs at the model's rate), "
               f"or fit the model at {ctrl.Ts:g} s")
    constraints = _constraints(c, d["constraints"])
    design = _design(c, d.get("design"), constraints)
    band = supported_band_hz(plant.path) if plant.path is not None else None
    bounds = _bounds(c, d.get("bounds"), model, ctrl, band)
    scen_list = d["scenarios"]
    if not isinstance(scen_list, list):
        c.fail("scenarios must be an array of tables ([[scenarios]])")
    if not scen_list:
        c.fail("no [[scenarios]] given")
    scenarios = tuple(_scenario(c, i, s, ctrl, base) for i, s in enumerate(scen_list))
    names = tuple(s.name for s in scenarios)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        c.fail(f"scenario name(s) used twice: {', '.join(dup)}")
    given = d.get("bounds") if isinstance(d.get("bounds"), Mapping) else {}
    tuning = _tuning(c, d.get("tuning"), names, tuple(g for g in WIDENABLE if g not in given))
    stated = bounds.Tf is not None or ctrl.derivative_filter_stated
    return Problem(name=name, description=description, plant=plant, model=model, controller=ctrl,
                   design=design, constraints=constraints, bounds=bounds, tuning=tuning,
                   scenarios=scenarios, source=source,
                   filter_range=None if stated else _derived_filter_range(model, band))


def load_problem(path: str | os.PathLike) -> Problem:
    """Read and validate a problem file (TOML).

    ``path`` is a file, or the bare name of a problem shipped with eapopt (``"paper"``,
    ``"paper-robust"``: what ``problems/`` of the checkout holds, installed with the package);
    a file of that name in the current folder wins.

    Parameters
    ----------
    path : str or path
        A problem TOML, or a shipped problem's bare name.

    Raises
    ------
    ProblemError
        Missing file, TOML syntax errors and every schema violation (one line each).

    Returns
    -------
    Problem
    """
    p = Path(path)
    if not p.is_file():
        if str(path) != p.name or p.suffix not in ("", ".toml"):  # a path, not a bare name
            raise ProblemError(f"{p}: no such problem file")
        try:
            p = problem_file(p.name)
        except ProblemError:
            raise ProblemError(f"{p}: no such problem file (nor a shipped problem: "
                               f"{', '.join(problem_names())})") from None
    try:
        d = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ProblemError(f"{p}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{p}: invalid TOML ({exc})") from None
    return problem_from_dict(d, where=str(p), base=p.resolve().parent, source=p)


def default_problem_path(name: str = "paper") -> Path:
    """``problems/<name>.toml`` as shipped with eapopt (ProblemError if there is none).

    Parameters
    ----------
    name : str
        The shipped problem's name (``"paper"``, ``"paper-robust"``).

    Returns
    -------
    Path
    """
    return problem_file(name)
