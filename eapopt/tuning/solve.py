"""``tune``: the structure ladder, multi-start NLP tuning in each space, exact verification.

Pipeline (see ``docs/method.md``, section 7):

1. :func:`make_tuning_problem` checks the problem (bounds, band, reachability, noise...);
   a reverse-acting plant is tuned as its mirror image (positive gains).
2. The controller structures to tune (``structure``: ``pi``, ``pid``, ``pidf`` or ``auto``)
   form a ladder of nested decision spaces (:mod:`eapopt.tuning.structures`), smallest
   first; with free set-point weights, a last stage frees them in the best structure.
3. In each space (:func:`eapopt.tuning.search.search_space`) the starting points -- the
   previous stage's optimum first, the classical designs on the model, random and Sobol
   points (:mod:`eapopt.tuning.starts`) -- are screened on the exact simulation and exact
   margins, the best is put to the LP certificate, and the best starts are refined by NLP.
   A larger structure therefore never ends worse than a smaller one.
4. The best verified design over the stages is verified once more on the real plants
   (``simulate`` and ``margins.py``).  Without one, the refusal says whether no design can
   exist (proven: an LP certificate) or none was found in the budget of NLP solves, with
   the best compromise and the relaxation that would admit it.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, Mapping, Sequence

import numpy as np

from eapopt._util.casadi_backend import SolverInfo
from eapopt.data.units import suffix
from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.metrics import scenario_summary
from eapopt.tuning.options import NLPSolverOptions, SearchOptions, VerificationOptions, split_options
from eapopt.tuning.result import StructureResult, TuneResult
from eapopt.tuning.screen import penalised_objective
from eapopt.tuning.search import Candidate, SpaceResult, certify_optimal, say, search_space
from eapopt.tuning.starts import paper_start, starting_points
from eapopt.tuning.structures import STRUCTURE_CHOICES, STRUCTURES
from eapopt.tuning.tuning_problem import TuningProblem, make_tuning_problem
from eapopt.tuning.widening import widens_bounds

__all__ = ["tune", "paper_start", "Candidate", "certify_optimal", "penalised_objective"]

#: Which constraint a failed check relaxes (check key -> constraint key of ``[constraints]``).
RELAXES = {"pm_deg": "pm_deg", "gm_db": "gm_db", "ms": "ms_max", "mt": "mt_max", "noise_gain": "noise_gain_max",
           "drive_noise_rms": "drive_noise_rms", "delay_margin_samples": "delay_margin_samples",
           "overshoot_pct": "overshoot_max_pct", "peak_u": "peak_u_max"}


def _ladder(structure: str, tp0: TuningProblem) -> tuple[str, ...]:
    """The structures to tune, smallest first: every fitting one up to ``structure``."""
    if structure not in STRUCTURE_CHOICES:
        raise TuningError(f"unknown controller structure {structure!r}; use one of {', '.join(STRUCTURE_CHOICES)}")
    if structure == "auto":
        if not tp0.fitting:
            raise TuningError("no controller structure fits the bounds (the PI structure needs Kd = 0 allowed)")
        return tp0.fitting
    top = STRUCTURES.index(structure)
    return tuple(s for s in tp0.fitting if STRUCTURES.index(s) < top) + (structure,)


def _stage_bounds(spec_bounds, tp0: TuningProblem, free_weights: bool) -> dict:
    """The caller's bounds with the set-point weights fixed at the controller's values
    (clipped into their bounds) unless ``free_weights``."""
    out = dict(spec_bounds or {})
    if not free_weights:
        for k in ("b", "c"):
            if k in tp0.free:
                out[k] = (float(np.clip(tp0.option_defaults[k], *tp0.bounds[k])),) * 2
    return out


@widens_bounds
def tune(
    problem,
    objective=None,
    *,
    structure: str | None = None,
    band: float | None = None,
    pm_deg: float | None = None,
    model=None,
    plants: Sequence | None = None,
    plant_names: Sequence[str] | None = None,
    robust: int | None = None,
    fit=None,
    scenarios: Sequence | None = None,
    bounds: Mapping[str, Sequence[float]] | None = None,
    constraints: Mapping[str, Any] | None = None,
    aggregate: str | None = None,
    robust_aggregate: str = "worst",
    noise_std: float | None = None,
    search: SearchOptions | None = None,
    solver: NLPSolverOptions | None = None,
    verification: VerificationOptions | None = None,
    widen_bounds: bool | None = None,
    progress=False,
    **options: Any,
) -> TuneResult:
    """Tune a PI/PID/PIDF + anti-windup by NLP over the saturated loop; verify exactly.

    Parameters
    ----------
    problem : Problem or path
        A :class:`eapopt.problem.problem_file.Problem` or the path of a problem TOML.
    objective : str or dict, optional
        ``settling`` (exact), ``overshoot``, ``iae``, ``ise``, ``itae``, ``effort`` or
        a dict of weights over the smooth ones; ``tracking-rms`` (the rms error after the first
        period of a sine or triangle scenario, :mod:`eapopt.tuning.model_set`); default the problem's.
    structure : {"auto", "pi", "pid", "pidf"}, optional
        The controller structure (:mod:`eapopt.tuning.structures`; default the problem's
        ``[tuning] structure``, ``auto`` when it names none).  ``auto``
        tunes every structure the bounds admit, smallest first, each started from the
        previous one's optimum, and returns the best verified one (the others are in
        ``TuneResult.structures``, with what the choice costs); a named structure tunes the
        fitting smaller ones first in the same way, so a larger structure never ends worse.
    band : float, optional
        Settling band, a fraction of the step (default the problem's).
    pm_deg : float, optional
        Phase-margin target (overrides ``[constraints] pm_deg``).
    model : PolynomialModel, HammersteinModel, sequence of models or python-control system, optional
        Replaces the problem's plant (a continuous system is discretised with ZOH at the
        problem's Ts, with a one-line ``UserWarning``).  A Hammerstein model, or a sequence of
        models fitted at different times, is tuned over the exact nonlinear loop by
        :func:`eapopt.tuning.model_set.tune_models` (with and without the hysteresis
        compensator; ``TuneResult.model_set`` reports both and every member).
    plants, plant_names : optional
        An explicit plant set (nominal first) and its names (with a set of models as ``model``:
        the models' names).
    robust : int, optional
        Tune over a plant set of this many members: samples of ``fit``'s covariance
        when ``fit`` is given, else the named family of :mod:`eapopt.tuning.robust`.
    fit : FitResult or ModelCovariance, optional
        The identification result whose parameter covariance ``robust`` samples.
    plants, plant_names : optional
        An explicit plant set (nominal first).
    scenarios : sequence, optional
        Scenario names (or scenario objects) to tune on (default the problem's tuning scenarios).
    bounds : dict name -> (lo, hi), optional
        Overrides of the decision variables' bounds (``Tf``, ``b``, ``c`` make those tuned).
    constraints : dict, optional
        Overrides of the problem's constraints.
    aggregate : {"worst", "sum"}, optional
        Over scenarios (default the problem's).
    robust_aggregate : {"worst", "mean"}
        Over plants.
    noise_std : float, optional
        Sensor noise (1 sigma, output units); default the problem's.
    search : SearchOptions, optional
        The multi-start (:class:`eapopt.tuning.options.SearchOptions`: random, Sobol and
        classical starts, how many the NLP refines, the solve budget, the seed).  The
        budget of the whole tuning is ``max_solves`` x the starts refined per structure x
        the structures (``TuneResult.budget``).
    solver : NLPSolverOptions, optional
        The NLP solver and its iteration limit (:class:`eapopt.tuning.options.NLPSolverOptions`).
    verification : VerificationOptions, optional
        Return the best compromise instead of raising, and/or compute the physical limits
        (:class:`eapopt.tuning.options.VerificationOptions`).
    progress : bool or callable
        Progress lines: on stderr when true; a callable is handed each line instead (a
        browser page shows them).
    widen_bounds : bool, optional
        Widen an upper gain bound the optimum sits on and re-tune (:mod:`eapopt.tuning.widening`:
        10x, at most twice): None (default) for the gains the problem's ``[tuning]
        widen_bounds`` names (those its [bounds] leaves to the defaults), True for Kp, Ki, Kd,
        False for none; a gain given in ``bounds`` is never widened.
    **options
        Any field of the three option classes by name (``n_sobol=64``, ``max_solves=4``,
        ``compromise=True``...): it replaces that field of ``search``, ``solver`` or
        ``verification`` (:func:`eapopt.tuning.options.split_options`).

    Returns
    -------
    TuneResult

    Raises
    ------
    TuningError
        A bad problem or option (unknown option names included).
    InfeasibleError
        No verified design: ``proven`` when no design can exist (analytic checks, the LP
        certificate), otherwise "none found in N NLP solves" with the best compromise and
        what was searched.
    """
    # Long because of its signature and numpydoc; the body is the pipeline's stages in order.
    t_all = time.perf_counter()
    if not hasattr(problem, "tuning"):
        from eapopt.problem.problem_file import load_problem

        problem = load_problem(problem)
    from eapopt.tuning.model_set import TRACKING_RMS, is_model_set

    if is_model_set(model) or objective == TRACKING_RMS:  # the exact nonlinear loop (eapopt.tuning.model_set)
        from eapopt.tuning.model_set import tune_models

        return tune_models(problem, problem.model if model is None else model, objective, scenarios=scenarios,
                           widen_bounds=widen_bounds, structure=structure, band=band, pm_deg=pm_deg,
                           plants=plants, names=plant_names, robust=robust, fit=fit, bounds=bounds,
                           constraints=constraints, aggregate=aggregate, robust_aggregate=robust_aggregate,
                           noise_std=noise_std, search=search, solver=solver, verification=verification,
                           progress=progress, **options)
    if model is not None:  # a python-control system: converted, a continuous one discretised at the problem's Ts
        from eapopt.models.polynomial import as_model

        model = as_model(model, problem.controller.Ts)
    del widen_bounds  # applied around this function by @widens_bounds (eapopt.tuning.widening)
    so, sv, vo = split_options(search, solver, verification, **options)
    if robust is not None and (isinstance(robust, bool) or not isinstance(robust, (int, np.integer)) or robust < 1):
        raise TuningError(f"robust tuning's plant set must be a whole number >= 1, got {robust!r}")
    if robust:
        from eapopt.tuning.robust import plant_set

        plants, plant_names = plant_set(model if model is not None else problem.model, int(robust),
                                        fit=fit, seed=so.seed)
    spec = dict(objective=objective, band=band, pm_deg=pm_deg, model=model, plants=plants,
                plant_names=plant_names, scenarios=scenarios, constraints=constraints,
                aggregate=aggregate, robust_aggregate=robust_aggregate, noise_std=noise_std)
    tp0 = make_tuning_problem(problem, bounds=bounds, **spec)
    ladder = _ladder(problem.tuning.structure if structure is None else structure, tp0)
    stages = [(s, make_tuning_problem(problem, bounds=_stage_bounds(bounds, tp0, False), structure=s, **spec))
              for s in ladder]
    search_kw = dict(n_starts=so.n_starts, time_budget_s=so.wall_budget_s, max_solves=so.max_solves,
                     nlp_solver=sv.nlp_solver, nlp_max_iter=sv.nlp_max_iter, pattern_iter=so.pattern_iter,
                     n_zoom=so.n_sobol, seed=so.seed)
    pts = dict(starts=so.starts, n_random=so.n_random, n_sobol=so.n_sobol, convex_start=so.convex_start,
               seed=so.seed, classical=so.classical_starts)
    best_tp, best, optimality, results, records = _run_ladder(problem, stages, bounds, spec, tp0, search_kw, pts,
                                                              t_all, progress)
    # the space reported: the largest structure with the set-point weights as the caller bounds them
    top_tp = make_tuning_problem(problem, bounds=bounds, structure=ladder[-1], **spec)
    # per structure: the chosen starts and the first point, the oracle probes, one probed start refined
    max_total = len(results) * (so.n_starts + 3) * so.max_solves
    info = SolverInfo(best.feasible, "verified" if best.feasible else "not verified",
                      f"{sum(r.solves for r in results)} NLP solves over {len(results)} structure(s)",
                      sum(r.solves for r in results), time.perf_counter() - t_all)
    res = _result(top_tp, best, records, results, info, vo.compromise, vo.with_limit, max_total, optimality,
                  best_tp.structure)
    asked = problem.tuning.structure if structure is None else structure
    return replace(res, structures_skipped=_skipped(tp0, ladder, STRUCTURES[-1] if asked == "auto" else asked))


def _skipped(tp0: TuningProblem, ladder, top: str) -> dict[str, str]:
    """Each structure up to ``top`` that was not tuned, and why (the refusal of its bounds)."""
    from eapopt.tuning.structures import structure_bounds

    out = {}
    for s in STRUCTURES[:STRUCTURES.index(top) + 1]:
        if s in ladder:
            continue
        try:
            structure_bounds(s, tp0.bounds, tp0.option_defaults["Tf"], tp0.constraints, tp0.plants, tp0.filter_range)
        except TuningError as exc:
            out[s] = str(exc)
    return out


def _run_ladder(problem, stages, bounds, spec, tp0, search, pts, t_all, progress):
    """Each stage of the ladder from the previous best; then, with free set-point weights,
    the best structure with them free.  Returns (tp of the best, best candidate, the
    best stage's optimality, the StructureResults, every StartResult)."""
    best: Candidate | None = None
    best_tp, best_stage = stages[0][1], stages[0][0]
    results, records = [], []
    certified = ""
    free_weights = any(k in tp0.free for k in ("b", "c"))
    todo = list(stages)
    while todo:
        label, tp = todo.pop(0)
        if certified:
            say(progress, f"[{label}] not tuned: the {best_stage} result is certified optimal ({certified})")
            break
        extra = [] if best is None or not best.feasible else [
            {"label": f"{best_stage} optimum", **{k: v for k, v in tp0.values(best.pid).items()}}]
        points, floors = starting_points(tp, list(pts["starts"] or ()) + extra, pts["n_random"], pts["n_sobol"],
                                         pts["convex_start"], pts["seed"], pts["classical"],
                                         say=(lambda m: say(progress, m)))
        if extra:  # the previous optimum goes first: the screen always checks the first point
            points = _previous_first(points, extra[0]["label"])
        container = todo[0][0] if todo else ""  # the ladder's next structure contains this one
        sr: SpaceResult = search_space(tp, points, search | {"floors": floors, "contained": container}, t_all,
                                       progress)
        records += sr.starts
        results.append(StructureResult(label, sr.best.value, sr.best.feasible, tp.values(tp.real_design(sr.best.pid)),
                                       sr.solves, sr.screened, sr.optimality))
        say(progress, f"[{label}] {results[-1].line(tp.objective)}")
        if best is None or sr.best.better_than(best):
            best, best_tp, best_stage, certified = sr.best, tp, label, sr.optimality
        if not todo and free_weights and label != "weights":
            wb = dict(bounds or {}) | {k: v for k, v in tp0.bounds.items() if k in ("b", "c")}
            todo.append(("weights", make_tuning_problem(problem, bounds=wb, structure=best_stage, **spec)))
            free_weights = False
    return best_tp, best, certified, results, records


def _previous_first(points, label: str):
    """``points`` with the one labelled ``label`` moved to the front."""
    i = next(j for j, (lab, _g) in enumerate(points) if lab == label)
    return [points[i]] + points[:i] + points[i + 1:]


def _relaxation(failed) -> str:
    """What to relax so that the best compromise meets every constraint ("" if no relaxation can)."""
    need: dict[str, float] = {}
    for c in failed:
        key = RELAXES.get(c.key)
        if key is None:
            return ""
        v = float(c.value)
        need[key] = min(need.get(key, v), v) if c.sense == ">=" else max(need.get(key, v), v)
    parts = [f"{k} {'<=' if RELAXES_SENSE[k] == '>=' else '>='} {v:.4g}" for k, v in need.items()]
    return " and ".join(parts)


#: The sense of each relaxable constraint (a failed ">=" check is relaxed downwards).
RELAXES_SENSE = {"pm_deg": ">=", "gm_db": ">=", "delay_margin_samples": ">=", "ms_max": "<=", "mt_max": "<=",
                 "noise_gain_max": "<=", "drive_noise_rms": "<=", "overshoot_max_pct": "<=", "peak_u_max": "<="}


def _proof(tp: TuningProblem) -> str:
    """An LP certificate that no design settles some scenario at all ("" when there is none):
    no input within the drive limits holds every step in the band even at its last sample."""
    from eapopt.tuning.limits import settling_possible

    for js, sc in enumerate(tp.scenarios):
        segs = tp.segments(js)
        last = min(k1 - k0 for k0, k1, _ in segs) - 1
        if settling_possible(tp.model, sc, tp.band, last, tail=1, segments=segs) is False:
            u0 = float(tp.model.offsets[0])  # the operating point: the limits as the problem file states them
            lo, hi = (sc.u_min, sc.u_max) if tp.direction == 1 else (-sc.u_max, -sc.u_min)
            return (f"no input within [{lo + u0:g}, {hi + u0:g}]{suffix(tp.model.units[0])}"
                    f"{' absolute' if u0 else ''} holds scenario "
                    f"{sc.name!r} within the {100 * tp.band:g} % band even at the end of its steps (the "
                    f"physical-limit LP is infeasible)")
    return ""


def _searched(tp: TuningProblem, structures) -> str:
    """What the search covered: the structures and the free variables' bounds."""
    names = ", ".join(dict.fromkeys(st.structure for st in structures)) or tp.structure or "the problem's"
    box = ", ".join(f"{k} in [{lo:.3g}, {hi:.3g}]" for k, (lo, hi) in tp.bounds.items() if hi > lo)
    return f"structure(s) {names}; {box}" if box else f"structure(s) {names}"


def _unstable_note(tp: TuningProblem, failed) -> str:
    """The real reason behind a failed stability check on an open-loop unstable plant ("" otherwise)."""
    if not any(c.key == "stable" for c in failed):
        return ""
    for p, nm in zip(tp.plants, tp.plant_names):
        poles = np.atleast_1d(p.poles())
        out = poles[np.abs(poles) > 1.0 + 1e-9]
        if out.size:
            return (f"; {nm} is open-loop unstable ({out.size} pole(s) outside the unit circle, largest |z| = "
                    f"{float(np.max(np.abs(out))):.6g}): the gains searched (sign of N(1), the only one a stable loop "
                    "with integral action can have) stabilise none of the screened points")
    return ""


def _refusal(tp: TuningProblem, best: Candidate, solves: int, screened: int, structures=()) -> InfeasibleError:
    """The InfeasibleError for a search without a verified design: proven (an LP certificate),
    or "none found" with what was searched (a claim that no design exists needs a proof)."""
    proof = _proof(tp.real())
    if proof:
        return InfeasibleError(f"no design exists: {proof}; lengthen the scenario or widen the drive limits",
                               proven=True)
    failed = [c for c in best.checks if not c.ok]
    what = failed[0].describe() if failed else f"objective {best.value:.4g}"
    more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
    relax = _relaxation(failed)
    hint = (f"; relaxing {relax} admits it" if relax else
            "; not proven impossible: widen the bounds, lengthen the scenario or allow more solves")
    return InfeasibleError(f"none found in {solves} NLP solves from {screened} screened starts "
                           f"({_searched(tp, structures)}): the best compromise violates {what}{more}"
                           f"{_unstable_note(tp.real(), failed)}{hint}", proven=False)


def _noise_report(tp: TuningProblem, pv) -> dict[str, Any]:
    return {"noise_std": tp.noise_std, "noise_source": tp.noise_source, "drive_noise_rms": float(pv.drive_noise_rms), "ks_h2": float(pv.ks_h2),
            "ks_max": float(pv.noise_gain), "ks_max_hz": float(pv.noise_gain_hz)}


def _result(tp, best: Candidate, starts, structures, solver, compromise, with_limit, max_total,
            optimality: str, structure: str) -> TuneResult:
    """The TuneResult of ``best`` (found in structure ``structure``; ``tp`` is the largest
    space tuned, which contains it), verified again on the real plants, or the refusal."""
    # Long: the result has many parts, each one line or two.
    real_tp = tp.real()
    active_bounds = tp.active_bounds(best.pid)
    if tp.direction != 1 or not best.final:  # the final verification: real plants, margins.py, simulate()
        best = Candidate(real_tp, tp.real_design(best.pid))
    ok = best.feasible and math.isfinite(best.value)
    failed = [c for c in best.checks if not c.ok]
    n_solves = sum(s.solves for s in structures)
    if not ok and not compromise:
        raise _refusal(tp, best, n_solves, sum(s.screened for s in structures), structures)
    pid = best.pid.replace(method="tuned" if ok else "tuning-failed", name="tuned" if ok else "tuning failed")
    metrics_by_plant = {pv.plant: {sc.name: scenario_summary(ms) for sc, ms in zip(real_tp.scenarios, pv.metrics)}
                        for pv in best.pvs}
    active = tuple(c.describe() for c in best.checks if c.key not in ("steady_state_error", "stable") and c.active())
    spread = {}
    if len(best.pvs) > 1:
        for key in ("settling_time_s", "overshoot_pct"):
            vals = [metrics_by_plant[pv.plant][real_tp.scenarios[0].name][key] for pv in best.pvs]
            spread[key] = (float(min(vals)), float(max(vals)))
        pms = [pv.margins.phase_margin_deg for pv in best.pvs]
        spread["phase_margin_deg"] = (float(min(pms)), float(max(pms)))
    limits, limit_notes = {}, {}
    if with_limit:  # an LP that is not solved is a note ("no certificate"), never a lost design
        from eapopt.tuning.limits import limit_report

        limits, limit_notes = limit_report(real_tp.model, real_tp.scenarios, real_tp.band)
    relax = _relaxation(failed) if failed else ""
    msg = "verified: every constraint holds" if ok else "FAILED verification: " + "; ".join(
        c.describe() for c in failed[:3]) + (f" (relaxing {relax} admits it)" if relax else "")
    return TuneResult(
        design=pid, success=ok, objective=tp.objective, objective_value=best.value,
        margins=tuple(pv.margins for pv in best.pvs),
        metrics=metrics_by_plant[tp.plant_names[0]], metrics_by_plant=metrics_by_plant,
        checks=tuple(c.to_dict() for c in best.checks), active_bounds=active_bounds,
        active_constraints=active, starts=tuple(starts), solver=solver, physical_limit=limits,
        physical_limit_notes=limit_notes,
        spread=spread, message=msg, problem=tp.to_dict(), optimality=optimality if ok else "",
        structure=structure, structures=tuple(structures),
        noise=_noise_report(tp, best.pvs[0]), budget={"nlp_solves": n_solves, "max_nlp_solves": max_total},
        units=tp.model.units,
    )

