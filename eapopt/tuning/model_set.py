"""One design for a set of measured models, linear or Hammerstein, over the nonlinear loop.

:func:`tune_models` tunes one PID + anti-windup for models fitted at different times (a strip
before and after drift) or for one Hammerstein model (a Prandtl-Ishlinskii operator ahead of
``G``, :mod:`eapopt.models.hysteresis`):

1. **The NLP on the compensated linear part.**  With the inverse hysteresis
   ``Gamma_c^-1`` between the PID and the drive (:mod:`eapopt.loop.compensation`), a member whose
   hysteresis is ``Gamma_c`` is, seen from the PID, exactly its linear part ``G`` with a fixed
   clip at :meth:`~eapopt.loop.compensation.HysteresisCompensator.fixed_limits` (the values
   ``Gamma_c`` takes at the drive limits).  :func:`eapopt.tuning.tune` tunes over the set of
   linear parts (the robust-tuning plant set of :mod:`eapopt.tuning.robust`: the worst member is
   the objective, every constraint holds on each) with those limits; without the compensator,
   with the drive limits themselves (the hysteresis left in the loop).
2. **The exact nonlinear loop.**  Each member is simulated in the loop it really makes
   (:func:`eapopt.loop.simulation.simulate`: the PID law, the inverse, the limits on the real
   drive and anti-windup on what it delivers, the member's own hysteresis, ``G``), and scored by
   the same objective (:mod:`eapopt.tuning.objectives`; ``tracking-rms``:
   :func:`eapopt.loop.metrics.tracking_rms`).  Where that value differs from the NLP's (another
   member's hysteresis, no compensator, a periodic objective), the exact pattern search of
   :mod:`eapopt.tuning.polish` moves the design on the nonlinear objective, each move checked on
   the margins of the compensated linear parts.
3. **The choice.**  With a Hammerstein member, the design is tuned with and without the
   compensator and the better in the nonlinear loop is kept; both are reported
   (:class:`ModelSetReport`).  With several Hammerstein members the compensator inverts the
   operator (of one member) that gives the smallest worst-case objective in the nonlinear loop.

``tracking-rms`` (the rms error after the first period of a ``sine`` or ``triangle`` scenario)
is measured on the exact loop only: the NLP of step 1 tunes the problem's step scenarios by its
objective, and step 2 minimises the tracking rms from there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

import numpy as np

from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.compensation import HysteresisCompensator
from eapopt.loop.metrics import scenario_summary, tracking_rms, tracking_summary
from eapopt.loop.scenarios import as_scenario
from eapopt.models.hysteresis import HammersteinModel, PIOperator, is_hammerstein
from eapopt.models.polynomial import PolynomialModel
from eapopt.tuning.robust import measured_family
from eapopt.tuning.tuning_problem import VARIABLES

__all__ = ["TRACKING_RMS", "MemberNumbers", "VariantResult", "ModelSetReport", "is_model_set", "tune_models",
           "compensated_ratio"]

#: The objective measured on periodic (sine, triangle) scenarios.
TRACKING_RMS = "tracking-rms"
#: The checks of a response (verified in the nonlinear loop; the others on the compensated linear parts).
_RESPONSE_KEYS = ("steady_state_error", "overshoot_pct", "peak_u", "bounded")
#: A nonlinear value this much (relative) from the NLP's moves the optimum: the pattern search runs.
MOVES_OPTIMUM = 0.005


def is_model_set(model: Any) -> bool:
    """True for a Hammerstein model or a sequence of models (what :func:`tune_models` takes).

    Parameters
    ----------
    model : object
        What a caller passed as ``model``.
    """
    return is_hammerstein(model) or (isinstance(model, (list, tuple)) and len(model) > 0
                                     and all(isinstance(m, (PolynomialModel, HammersteinModel)) for m in model))


def compensated_ratio(plant_op: PIOperator | None, comp_op: PIOperator | None, v_min: float, v_max: float) -> float:
    """The hysteresis ratio left when ``comp_op``'s inverse drives a plant of hysteresis ``plant_op``.

    The major loop of ``Gamma_p[Gamma_c^-1[v]]`` over ``[v_min, v_max]`` (a settling cycle, then
    one measured): its widest gap between branches over its range (0 when ``comp_op`` is
    ``plant_op``; the plant's own ratio without a compensator).

    Parameters
    ----------
    plant_op, comp_op : PIOperator or None
        The plant's hysteresis (None: none) and the compensated one (None: no compensator).
    v_min, v_max : float
        The range of the PID output the loop is drawn over.
    """
    n = 400
    up = np.linspace(v_min, v_max, n)
    cycle = np.concatenate([up, up[::-1]])
    v = np.concatenate([np.linspace(0.0, v_min, n), cycle, cycle])
    u = v if comp_op is None else comp_op.inverse().apply(v)
    g = u if plant_op is None else plant_op.apply(u)
    g = g[-2 * n:]
    width = float(np.max(np.abs(g[:n] - g[n:][::-1])))
    span = float(np.max(g) - np.min(g))
    return width / span if span > 0 else math.nan


@dataclass(frozen=True)
class MemberNumbers:
    """One member's numbers for one design.

    Attributes
    ----------
    name : str
        The member's name.
    kind : str
        ``"hammerstein"`` or ``"linear"``.
    hysteresis_ratio : float
        Its own hysteresis ratio (0 for a linear member).
    compensated_ratio : float
        The ratio left in its loop (:func:`compensated_ratio`).
    objective_value : float
        The objective in the exact nonlinear loop.
    nlp_value : float
        The objective the NLP predicted on the compensated linear part (nan: not one of its
        objectives, e.g. ``tracking-rms``).
    metrics : dict
        Scenario -> summary in the exact nonlinear loop (step metrics, or ``tracking_rms``).
    margins : dict
        Phase margin (deg), crossover (Hz), gain margin (dB) and Ms of the compensated linear part.
    """

    name: str
    kind: str
    hysteresis_ratio: float
    compensated_ratio: float
    objective_value: float
    nlp_value: float
    metrics: Mapping[str, Any]
    margins: Mapping[str, float]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "hysteresis_ratio": self.hysteresis_ratio,
                "compensated_ratio": self.compensated_ratio, "objective_value": self.objective_value,
                "nlp_value": self.nlp_value, "metrics": dict(self.metrics), "margins": dict(self.margins)}


@dataclass(frozen=True)
class VariantResult:
    """The design tuned with or without the compensator.

    Attributes
    ----------
    compensator : bool
        The inverse hysteresis is between the PID and the drive.
    inverse_of : str
        The member whose operator the compensator inverts ("" without one).
    inverse_reason : str
        Why that one (the worst-case objective with each candidate inverse).
    success : bool
        The NLP's design verified on the compensated linear parts and finite in the nonlinear loop.
    design : PID or None
        The design (None when the NLP found none).
    nlp_value : float
        The NLP's worst-case objective on the compensated linear parts.
    value : float
        The worst-case objective over the members in the exact nonlinear loop.
    polished : bool
        The pattern search on the nonlinear objective moved the design.
    members : tuple of MemberNumbers
        Each member's numbers.
    message : str
        Why it failed, or the NLP's verdict.
    """

    compensator: bool
    inverse_of: str
    inverse_reason: str
    success: bool
    design: Any
    nlp_value: float
    value: float
    polished: bool
    members: tuple
    message: str

    @property
    def label(self) -> str:
        """``with the compensator (inverse of ...)`` or ``without compensator``."""
        return f"with the compensator (inverse of {self.inverse_of})" if self.compensator else "without compensator"

    def to_dict(self) -> dict[str, Any]:
        return {"compensator": self.compensator, "inverse_of": self.inverse_of, "inverse_reason": self.inverse_reason,
                "success": self.success, "design": None if self.design is None else self.design.to_dict(),
                "nlp_value": self.nlp_value, "value": self.value, "polished": self.polished,
                "members": [m.to_dict() for m in self.members], "message": self.message}


@dataclass(frozen=True)
class ModelSetReport:
    """What :func:`tune_models` tuned and where each number comes from.

    Attributes
    ----------
    objective : str
        The objective (worst over the members).
    nlp_objective : str
        The objective the NLP of the compensated linear parts minimised.
    members : tuple of str
        The members' names.
    variants : tuple of VariantResult
        With and without the compensator (only without when no member has hysteresis).
    chosen : int
        The index of the variant returned.
    loops : str
        Which loop each number comes from.
    """

    objective: str
    nlp_objective: str
    members: tuple
    variants: tuple
    chosen: int

    @property
    def loops(self) -> str:
        """Which loop each number comes from."""
        return ("objective values and metrics: the exact nonlinear loop of each member (its hysteresis, the "
                "inverse, the limits on the real drive); margins and the NLP values: the compensated linear part "
                "G of each member")

    @property
    def chosen_variant(self) -> VariantResult:
        """The variant returned."""
        return self.variants[self.chosen]

    def lines(self, unit: str = "") -> list[str]:
        """The report's text lines (each variant, each member).

        Parameters
        ----------
        unit : str
            The output unit (the objective's unit, except for settling times in s).
        """
        from eapopt._util.formatting import fmt

        u = f" {unit}" if unit and self.objective != "settling" else (" s" if self.objective == "settling" else "")
        out = [f"  models: {', '.join(self.members)} (objective {self.objective}: the worst over them)",
               f"  numbers: {self.loops}"]
        for i, v in enumerate(self.variants):
            tag = "CHOSEN" if i == self.chosen else "other"
            head = (f"  [{tag}] {v.label}: worst {fmt(v.value)}{u} in the nonlinear loop"
                    + (f" (the NLP's design on the linear parts: {fmt(v.nlp_value)})" if math.isfinite(v.nlp_value) else "")
                    + ("; moved by the pattern search on the nonlinear loop" if v.polished else ""))
            out.append(head if v.success else f"  [{tag}] {v.label}: no design ({v.message})")
            if v.inverse_reason:
                out.append(f"      inverse: {v.inverse_reason}")
            for m in v.members:
                mg = m.margins
                out.append(f"      {m.name} ({m.kind}, hysteresis {100 * m.hysteresis_ratio:.3g} % -> "
                           f"{100 * m.compensated_ratio:.3g} % in the loop): {self.objective} {fmt(m.objective_value)}"
                           f"{u}; PM {fmt(mg.get('phase_margin_deg'))} deg, GM {fmt(mg.get('gain_margin_db'))} dB, "
                           f"Ms {fmt(mg.get('ms'))}")
        return out

    def html(self) -> str:
        """The members' table of every variant as HTML."""
        from eapopt._util.formatting import html_table

        rows = [(v.label + (" (chosen)" if i == self.chosen else ""), m.name, m.kind, 100 * m.hysteresis_ratio,
                 100 * m.compensated_ratio, m.objective_value, m.nlp_value, m.margins.get("phase_margin_deg"),
                 m.margins.get("ms"))
                for i, v in enumerate(self.variants) for m in v.members]
        return html_table(rows, ("design", "model", "kind", "hysteresis %", "in the loop %",
                                 f"{self.objective} (nonlinear loop)", "NLP (linear part)", "PM (deg)", "Ms"),
                          "models (" + self.loops + ")")

    def to_dict(self) -> dict[str, Any]:
        return {"objective": self.objective, "nlp_objective": self.nlp_objective, "members": list(self.members),
                "variants": [v.to_dict() for v in self.variants], "chosen": self.chosen, "loops": self.loops}


# ------------------------------------------------------------------ the members and scenarios
def _split_scenarios(problem, scenarios, periodic_objective: bool):
    """(scenarios the NLP tunes, scenarios the objective measures): the same unless ``tracking-rms``."""
    if scenarios is None:
        chosen = tuple(problem.tuning_scenarios) or tuple(problem.scenarios)
    else:
        chosen = tuple(problem.scenario(s) if isinstance(s, str) else as_scenario(s) for s in scenarios)
    periodic = tuple(s for s in chosen if s.periodic)
    steps = tuple(s for s in chosen if not s.periodic)
    if not periodic_objective:
        if periodic:
            raise TuningError(f"scenario {periodic[0].name!r} ({periodic[0].kind}) is a periodic tracking test, "
                              f"measured by its tracking rms: tune it with the objective {TRACKING_RMS}")
        return steps, steps
    if not periodic:
        raise TuningError(f"the objective {TRACKING_RMS} measures a sine or triangle scenario: name one with "
                          "scenarios (--scenario)")
    if not steps:
        steps = tuple(s for s in (tuple(problem.tuning_scenarios) or tuple(problem.scenarios)) if not s.periodic)
    if not steps:
        raise TuningError(f"the objective {TRACKING_RMS} starts from the NLP over the problem's step scenarios, and "
                          "the problem has none: add a step scenario")
    return steps, periodic


def _mapped(sc, lo: float, hi: float, vlo: float, vhi: float):
    """A scenario with its own drive limits mapped to the PID-output limits of the compensated loop."""
    def one(x):
        if x is None:
            return None
        return vhi if x == hi else vlo if x == lo else x
    return replace(sc, u_min=one(sc.u_min), u_max=one(sc.u_max)) if (sc.u_min, sc.u_max) != (None, None) else sc


# ------------------------------------------------------------------ the exact nonlinear loop
class _Loop:
    """The exact nonlinear loops of a design on every member (the objective's scenarios)."""

    def __init__(self, problem, members, scenarios, tp):
        self.members, self.tp = members, tp
        ctrl = problem.controller
        self.lo, self.hi = ctrl.u_min, ctrl.u_max
        self.sampled = tuple(as_scenario(s).with_limits(ctrl.u_min, ctrl.u_max).sample(ctrl.Ts) for s in scenarios)
        self.periodic = any(sc.scenario.periodic for sc in self.sampled)
        self.objective_name = TRACKING_RMS if self.periodic else tp.objective
        self.robust_aggregate, self.aggregate = tp.robust_aggregate, tp.aggregate

    def design(self, pid, comp: PIOperator | None):
        """The real design of a gain set of ``tp``: the drive limits and the compensator."""
        return self.tp.real_design(pid).replace(u_min=self.lo, u_max=self.hi, compensator=comp)

    def member_values(self, design, names=None) -> tuple[list[float], list[dict], list]:
        """Each member's objective, its metrics per scenario and the response checks
        (:func:`eapopt.tuning.constraints.response_checks`: zero steady-state error, overshoot
        and peak-input limits) in the exact nonlinear loop."""
        from eapopt.tuning.constraints import response_checks
        from eapopt.tuning.objectives import weighted_value

        vals, mets, checks = [], [], []
        for i, m in enumerate(self.members):
            per, met = [], {}
            nm = names[i] if names else str(i)
            for sc in self.sampled:
                try:
                    with np.errstate(all="ignore"):  # a diverging candidate scores inf, without warnings
                        sim = sc.simulate(m, design)
                except Exception:  # noqa: BLE001 - an ill-posed loop scores inf
                    per.append(math.inf)
                    continue
                if not np.all(np.isfinite(sim.y)):
                    per.append(math.inf)
                    continue
                if sc.scenario.periodic:
                    period = sc.scenario.period_s
                    met[sc.name] = tracking_summary(sim.t, sim.r, sim.y, period, usat=sim.usat, u=sim.u)
                    per.append(tracking_rms(sim.t, sim.r, sim.y, period))
                    checks += response_checks(self.tp.constraints, self.tp.band, nm, sc.name, False, sim.usat, ())
                    continue
                ms = sc.metrics(sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u, band=self.tp.band)
                met[sc.name] = scenario_summary(ms)
                got = response_checks(self.tp.constraints, self.tp.band, nm, sc.name, False, sim.usat, ms)
                checks += got
                settled = all(c.ok for c in got if c.key == "steady_state_error")
                per.append(float(weighted_value(self.tp, ms, sim.usat, False)) if settled else math.inf)
            vals.append(max(per) if self.aggregate == "worst" else float(sum(per)))
            mets.append(met)
        return vals, mets, checks

    def value(self, design) -> float:
        vals = self.member_values(design)[0]
        return float(max(vals) if self.robust_aggregate == "worst" else np.mean(vals))


class _NonlinearScreen:
    """The :mod:`eapopt.tuning.polish` screen on the exact nonlinear loop (margins on the linear parts)."""

    def __init__(self, loop: _Loop, comp: PIOperator | None):
        from eapopt.tuning.screen import Screen

        self.tp, self.loop, self.comp = loop.tp, loop, comp
        self._linear = Screen.__new__(Screen)  # margins_ok only: no simulator is built
        self._linear.tp = loop.tp

    def _value(self, gains: Mapping[str, float]) -> float:
        return self.loop.value(self.loop.design(self.tp.design(gains=gains), self.comp))

    def batch_values(self, G, short: bool = True, tiebreak: bool = False) -> np.ndarray:
        del short, tiebreak  # the nonlinear loop is always scored whole
        return np.array([self._value(dict(zip(VARIABLES, row))) for row in np.atleast_2d(G)])

    def margins_ok(self, gains: Mapping[str, float]) -> bool:
        return self._linear.margins_ok(gains)

    def score(self, gains: Mapping[str, float], check: bool = True) -> tuple[bool, float]:
        if check and not self.margins_ok(gains):
            return False, math.inf
        return True, self._value(gains)


# ------------------------------------------------------------------ tuning
def tune_models(problem, models, objective=None, *, names: Sequence[str] | None = None, scenarios=None,
                polish_iter: int = 4, widen_bounds: bool | None = None, **options: Any):
    """Tune one design for a set of models (linear or Hammerstein) over the exact nonlinear loop.

    The pipeline is the module docstring's; :func:`eapopt.tuning.tune` with a Hammerstein
    ``model`` or a sequence of models comes here.

    Parameters
    ----------
    problem : Problem
        The problem (its controller, bounds, constraints and scenarios; its plant is replaced).
    models : HammersteinModel or sequence of models
        The members: one Hammerstein model, or models fitted at different times.
    objective : str or dict, optional
        An objective of :func:`eapopt.tuning.tune`, or ``"tracking-rms"`` (a sine or triangle
        scenario); default the problem's.
    names : sequence of str, optional
        The members' names (default their ``name``, else ``model 1``, ...).
    scenarios : sequence, optional
        Scenario names or objects (default the problem's tuning scenarios).
    polish_iter : int
        Iterations of the pattern search on the nonlinear loop (0: none).
    widen_bounds : bool, optional
        As :func:`eapopt.tuning.tune` (applied to the NLP on the linear parts).
    **options
        Everything else :func:`eapopt.tuning.tune` takes (bounds, constraints, pm_deg, band,
        structure, search options...), but not ``plants``, ``robust`` or ``fit``.

    Returns
    -------
    TuneResult
        The chosen design; ``objective_value``, ``metrics`` and ``metrics_by_plant`` from the
        exact nonlinear loop, ``margins`` and ``checks`` from the compensated linear parts, and
        ``model_set`` (:class:`ModelSetReport`) with both variants and every member.

    Raises
    ------
    TuningError
        A bad model set, scenario or option.
    InfeasibleError
        No variant gives a verified design.
    """
    for bad in ("plants", "robust", "fit", "model"):
        if options.get(bad) is not None:
            raise TuningError(f"a model set is its own plant set: {bad} does not apply to it")
        options.pop(bad, None)
    if int(polish_iter) < 0:
        raise TuningError(f"polish_iter must be >= 0, got {polish_iter}")
    members, linear, names = measured_family(models, names)
    objective = problem.tuning.objective if objective is None else objective
    periodic = objective == TRACKING_RMS
    nlp_objective = problem.tuning.objective if periodic else objective
    if periodic and nlp_objective == TRACKING_RMS:
        nlp_objective = "settling"
    nlp_scen, meas_scen = _split_scenarios(problem, scenarios, periodic)
    ops = [m.operator for m in members if is_hammerstein(m)]
    variants = []
    errors = []
    for comp_on in ((True, False) if ops else (False,)):
        try:
            variants.append(_variant(problem, members, names, comp_on, ops, nlp_objective, objective, nlp_scen,
                                     meas_scen, int(polish_iter), widen_bounds, options))
        except InfeasibleError as exc:
            errors.append(exc)
            msg = str(exc)
            if comp_on:
                lo, hi, _ = HysteresisCompensator(ops[0]).fixed_limits(problem.controller.u_min, problem.controller.u_max)
                msg = (f"through the compensator the PID output is limited to [{lo:.5g}, {hi:.5g}] (what the "
                       f"hysteresis delivers at the drive limits): {msg}")
            variants.append(VariantResult(comp_on, "", "", False, None, math.nan, math.inf, False, (), msg))
    ok = [i for i, v in enumerate(variants) if v.success]
    compromise = bool(options.get("compromise")) or bool(getattr(options.get("verification"), "compromise", False))
    if not ok and compromise:  # the best compromise, reported as failed (TuneResult.success is False)
        ok = [i for i, v in enumerate(variants) if v.design is not None and hasattr(v, "_parts")]
    if not ok:
        if len(variants) == 1 and errors:
            raise errors[0]
        proven = len(errors) == len(variants) and all(getattr(e, "proven", False) for e in errors)
        why = [f"{'with the compensator' if v.compensator else 'without compensator'}: {v.message}" for v in variants]
        raise InfeasibleError("no verified design: " + "; ".join(why), proven=proven)
    chosen = min(ok, key=lambda i: variants[i].value)
    report = ModelSetReport(objective if isinstance(objective, str) else "weighted", str(nlp_objective),
                            names, tuple(variants), chosen)
    return _result(variants[chosen], report)


def _variant(problem, members, names, comp_on: bool, ops, nlp_objective, objective, nlp_scen, meas_scen,
             polish_iter: int, widen_bounds, options) -> VariantResult:
    """Tune, verify and polish one variant (with or without the compensator)."""
    from eapopt.tuning import tune
    from eapopt.tuning.polish import pattern_search
    from eapopt.tuning.search import Candidate
    from eapopt.tuning.tuning_problem import make_tuning_problem

    ctrl = problem.controller
    linear = tuple(m.linear if is_hammerstein(m) else m for m in members)
    comp = ops[0] if comp_on else None
    vlo, vhi = (HysteresisCompensator(comp).fixed_limits(ctrl.u_min, ctrl.u_max)[:2] if comp_on
                else (ctrl.u_min, ctrl.u_max))
    prob_v = replace(problem, controller=replace(ctrl, u_min=vlo, u_max=vhi))
    nlp_sc = tuple(_mapped(s, ctrl.u_min, ctrl.u_max, vlo, vhi) for s in nlp_scen)
    res = tune(prob_v, nlp_objective, plants=linear, plant_names=names, scenarios=nlp_sc,
               widen_bounds=widen_bounds, **options)
    keys = ("band", "pm_deg", "constraints", "aggregate", "noise_std")
    spec = {k: options[k] for k in keys if options.get(k) is not None}
    spec["robust_aggregate"] = options.get("robust_aggregate") or "worst"
    spec["bounds"] = {k: tuple(v) for k, v in res.problem.get("bounds", {}).items()}
    tp = make_tuning_problem(prob_v, objective=nlp_objective, plants=linear, plant_names=names, scenarios=nlp_sc,
                             structure=res.structure or None, **spec)
    loop = _Loop(problem, members, meas_scen, tp)
    pid_tp = tp.design(gains={k: float(getattr(res.design, k)) for k in VARIABLES})
    reason = ""
    if comp_on and len({(o.thresholds, o.weights) for o in ops}) > 1:
        comp, reason = _choose_inverse(loop, pid_tp, members, names)
    value = loop.value(loop.design(pid_tp, comp))
    same = objective == nlp_objective
    nlp_value = float(res.objective_value) if same else math.nan
    polished = False
    moved = not (same and math.isfinite(value)) or abs(value - nlp_value) > MOVES_OPTIMUM * max(abs(nlp_value), 1e-12)
    if polish_iter and moved:
        pr = pattern_search(_NonlinearScreen(loop, comp), tp.values(pid_tp), max_iter=polish_iter, seed=0)
        if pr.value < value * (1 - 1e-9):
            pid_tp, value, polished = tp.design(gains=pr.gains), float(pr.value), True
    if polished and reason:  # the polish moved the gains with one inverse fixed: another may now do better
        comp_p, reason_p = _choose_inverse(loop, pid_tp, members, names, "the polished design")
        if comp_p != comp:
            comp, reason = comp_p, reason_p
            value = loop.value(loop.design(pid_tp, comp))
    design = loop.design(pid_tp, comp).replace(method="tuned", name="tuned")
    lin_check = Candidate(tp.real(), tp.real_design(pid_tp))
    members_out = _numbers(loop, design, tp, lin_check, members, names, comp, vlo, vhi, same)
    inv_of = names[next(i for i, m in enumerate(members) if is_hammerstein(m) and m.operator == comp)] if comp else ""
    if comp_on and not reason:
        reason = (f"the operator of {inv_of}, the only hysteresis in the set" if len(ops) == 1 else
                  f"the operator of {inv_of} (every Hammerstein member has the same)")
    checks = tuple(c for c in lin_check.checks if c.key not in _RESPONSE_KEYS) + tuple(
        loop.member_values(design, names)[2])
    failed = [c for c in checks if not c.ok]
    success = not failed and math.isfinite(value)
    msg = ("verified: margins on the compensated linear parts, responses in the exact nonlinear loop" if success else
           "FAILED verification: " + "; ".join(c.describe() for c in failed[:3]) if failed else
           "the nonlinear loop does not settle (or is ill-posed) on some member")
    out = VariantResult(comp_on, inv_of, reason, success, design, nlp_value, value, polished, members_out, msg)
    object.__setattr__(out, "_parts", (res, lin_check, checks, tp.active_bounds(pid_tp)))
    return out


def _choose_inverse(loop: _Loop, pid_tp, members, names, which: str = "the NLP's design") -> tuple[PIOperator, str]:
    """The member operator whose inverse gives the smallest worst-case objective, and why."""
    cands = []
    for m, nm in zip(members, names):
        if is_hammerstein(m) and all(m.operator != c[1] for c in cands):
            cands.append((nm, m.operator, loop.value(loop.design(pid_tp, m.operator))))
    best = min(cands, key=lambda c: c[2])
    others = ", ".join(f"{v:.4g} with the inverse of {nm}" for nm, _o, v in cands if nm != best[0])
    return best[1], (f"the operator of {best[0]}: worst-case {loop.objective_name} {best[2]:.4g} in the nonlinear "
                     f"loop with {which} (against {others})")


def _numbers(loop: _Loop, design, tp, cand, members, names, comp, vlo, vhi, same: bool) -> tuple:
    """Every member's numbers for ``design``: nonlinear loop, linear part (margins and objective)."""
    from eapopt.tuning.objectives import per_scenario_values

    vals, mets, _checks = loop.member_values(design, names)
    out = []
    for m, nm, v, met, pv in zip(members, names, vals, mets, cand.pvs):
        mg = pv.margins
        mgd = {"phase_margin_deg": mg.phase_margin_deg, "crossover_hz": mg.crossover_hz,
               "gain_margin_db": mg.gain_margin_db, "ms": mg.ms}
        lin_v = math.nan
        if same and len(pv.sims) == len(pv.metrics):
            per = per_scenario_values(tp.real(), pv)
            lin_v = float(max(per) if tp.aggregate == "worst" else sum(per))
        op = m.operator if is_hammerstein(m) else None
        own = m.hysteresis_ratio() if op is not None else 0.0
        span = (vlo, vhi) if math.isfinite(vlo) and math.isfinite(vhi) else (
            m.input_range if op is not None else (-1.0, 1.0))
        left = compensated_ratio(op, comp, *span) if (op is not None or comp is not None) else 0.0
        out.append(MemberNumbers(nm, "hammerstein" if op is not None else "linear", float(own), float(left),
                                 float(v), lin_v, met, mgd))
    return tuple(out)


def _result(v: VariantResult, report: ModelSetReport):
    """The TuneResult of the chosen variant: nonlinear-loop values, linear-part margins and checks."""
    res, cand, checks, active = v._parts
    metrics_by_plant = {m.name: {k: d for k, d in m.metrics.items() if "settling_time_s" in d} for m in v.members}
    spread = {}
    first = next(iter(metrics_by_plant[v.members[0].name]), None)
    if len(v.members) > 1 and first is not None:
        for key in ("settling_time_s", "overshoot_pct"):
            vals = [metrics_by_plant[m.name][first][key] for m in v.members]
            spread[key] = (float(min(vals)), float(max(vals)))
        pms = [pv.margins.phase_margin_deg for pv in cand.pvs]
        spread["phase_margin_deg"] = (float(min(pms)), float(max(pms)))
    msg = (f"{v.message}; in the exact nonlinear loop {report.objective} = {v.value:.4g} (the worst over "
           f"{len(v.members)} model(s), {v.label})")
    design = v.design if v.success else v.design.replace(method="tuning-failed", name="tuning failed")
    return replace(res, design=design, success=v.success, objective=report.objective, objective_value=v.value,
                   margins=tuple(pv.margins for pv in cand.pvs), metrics=metrics_by_plant[v.members[0].name],
                   metrics_by_plant=metrics_by_plant, checks=tuple(c.to_dict() for c in checks),
                   active_bounds=active, spread=spread, message=msg, optimality="", physical_limit={}, physical_limit_notes={}, model_set=report)
