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
from typing import Any, Mapping, Sequence

import numpy as np

from eapopt._util.casadi_backend import SolverInfo
from eapopt.data.units import suffix
from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.metrics import scenario_summary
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


def _count(what: str, v, low: int = 1) -> int | None:
    """A whole number >= ``low`` (or None), else a TuningError naming ``what``."""
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
        raise TuningError(f"{what} must be a whole number >= {low}, got {v!r}")
    return int(v)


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
    n_random: int = 6,
    n_sobol: int = 256,
    n_starts: int = 2,
    starts: Sequence[Mapping[str, float]] | None = None,
    classical_starts: bool = True,
    convex_start: bool = False,
    seed: int = 0,
    time_budget_s: float | None = None,
    max_solves: int = 8,
    pattern_iter: int = 24,
    compromise: bool = False,
    with_limit: bool = False,
    nlp_solver: str = "slsqp",
    nlp_max_iter: int | None = None,
    progress=False,
) -> TuneResult:
    """Tune a PI/PID/PIDF + anti-windup by NLP over the saturated loop; verify exactly.

    Parameters
    ----------
    problem : Problem or path
        A :class:`eapopt.problem.problem_file.Problem` or the path of a problem TOML.
    objective : str or dict, optional
        ``settling`` (exact), ``overshoot``, ``iae``, ``ise``, ``itae``, ``effort`` or
        a dict of weights over the smooth ones; default the problem's.
    structure : {"auto", "pi", "pid", "pidf"}, optional
        The controller structure (:mod:`eapopt.tuning.structures`; default the problem's
        ``[tuning] structure``, ``auto`` when it names none).  ``auto``
        tunes every structure the bounds admit, smallest first, each started from the
        previous one's optimum, and returns the best verified one (the others are in
        ``TuneResult.structures``); a named structure tunes the fitting smaller ones first
        in the same way, so a larger structure never ends worse.
    band, pm_deg, model, scenarios, bounds, constraints, aggregate, noise_std :
        Overrides of the problem (see :func:`make_tuning_problem`).  ``model`` may be a
        SISO python-control system (a continuous one is discretised with ZOH at the
        problem's Ts, with a one-line ``UserWarning``).
    robust : int, optional
        Tune over a plant set of this many members: samples of ``fit``'s covariance
        when ``fit`` is given, else the named family of :mod:`eapopt.tuning.robust`.
    fit : FitResult or ModelCovariance, optional
        The identification result whose parameter covariance ``robust`` samples.
    plants, plant_names : optional
        An explicit plant set (nominal first).
    robust_aggregate : {"worst", "mean"}
        How the objective combines the plant set's members.
    n_random, n_sobol, n_starts, starts, classical_starts, convex_start, seed :
        Multi-start: random points screened (around the paper design and uniform),
        scrambled-Sobol points screened in the log of the gain box, how many of the best
        starts the NLP runs from (besides the previous structure's optimum and the paper
        design), extra starting gains, whether to screen the classical starts (SIMC, AMIGO,
        loop shaping at a crossover: :mod:`eapopt.tuning.starts`), whether to add the
        convex design.
    time_budget_s, max_solves, pattern_iter :
        An optional wall-time cap (default none: the result does not depend on the
        machine's load), the most NLP solves from each start (8) and the most iterations of
        each exact pattern search (24 before the NLP, a quarter of it after;
        :mod:`eapopt.tuning.polish`; 0: none).  The budget of the whole tuning is ``max_solves`` x the starts refined per
        structure x the structures (``TuneResult.budget``); every continuation step of the
        settling oracle counts.
    compromise : bool
        When no verified feasible design is found, return the best compromise
        (``success=False``) instead of raising :class:`InfeasibleError`.
    with_limit : bool
        Also compute the physical limit of every scenario (LPs; not in the budget).
    nlp_solver : {"slsqp", "ipopt"}
        Solver of every NLP (SLSQP with CasADi's exact first derivatives, or IPOPT).
    nlp_max_iter : int, optional
        Iteration limit of each solve (default 30 per settling oracle, 80 otherwise).
    progress : bool or callable
        Progress lines: on stderr when true; a callable is handed each line instead (a
        browser page shows them).
    widen_bounds : bool, optional
        Widen an upper gain bound the optimum sits on and re-tune (:mod:`eapopt.tuning.widening`:
        10x, at most twice): None (default) for the gains the problem's ``[tuning]
        widen_bounds`` names (those its [bounds] leaves to the defaults), True for Kp, Ki, Kd,
        False for none; a gain given in ``bounds`` is never widened.

    Returns
    -------
    TuneResult

    Raises
    ------
    InfeasibleError
        No verified design: ``proven`` when no design can exist (analytic checks, the LP
        certificate), otherwise "none found in N NLP solves" with the best compromise.
    """
    # Long because of its signature and numpydoc; the body is the pipeline's stages in order.
    t_all = time.perf_counter()
    if not hasattr(problem, "tuning"):
        from eapopt.problem.problem_file import load_problem

        problem = load_problem(problem)
    if model is not None:  # a python-control system: converted, a continuous one discretised at the problem's Ts
        from eapopt.models.polynomial import as_model

        model = as_model(model, problem.controller.Ts)
    if nlp_solver not in ("slsqp", "ipopt"):
        raise TuningError(f"unknown NLP solver {nlp_solver!r}; use slsqp or ipopt")
    nlp_max_iter = _count("the NLP iteration limit", nlp_max_iter)
    robust = _count("robust tuning's plant set", robust)
    n_starts, max_solves = _count("n_starts", n_starts), _count("max_solves", max_solves)
    pattern_iter = _count("pattern_iter", pattern_iter, low=0)
    n_random, n_sobol = _count("n_random", n_random, low=0), _count("n_sobol", n_sobol, low=0)
    if robust:
        from eapopt.tuning.robust import plant_set

        plants, plant_names = plant_set(model if model is not None else problem.model, int(robust),
                                        fit=fit, seed=seed)
    spec = dict(objective=objective, band=band, pm_deg=pm_deg, model=model, plants=plants,
                plant_names=plant_names, scenarios=scenarios, constraints=constraints,
                aggregate=aggregate, robust_aggregate=robust_aggregate, noise_std=noise_std)
    tp0 = make_tuning_problem(problem, bounds=bounds, **spec)
    ladder = _ladder(problem.tuning.structure if structure is None else structure, tp0)
    stages = [(s, make_tuning_problem(problem, bounds=_stage_bounds(bounds, tp0, False), structure=s, **spec))
              for s in ladder]
    if time_budget_s is None:  # results must not depend on the machine's load: count solves only
        time_budget_s = math.inf
    search = dict(n_starts=n_starts, time_budget_s=time_budget_s, max_solves=max_solves, nlp_solver=nlp_solver,
                  nlp_max_iter=nlp_max_iter, pattern_iter=pattern_iter, n_zoom=n_sobol, seed=seed)
    pts = dict(starts=starts, n_random=n_random, n_sobol=n_sobol, convex_start=convex_start, seed=seed,
               classical=classical_starts)
    best_tp, best, optimality, results, records = _run_ladder(problem, stages, bounds, spec, tp0, search, pts,
                                                              t_all, progress)
    # the space reported: the largest structure with the set-point weights as the caller bounds them
    top_tp = make_tuning_problem(problem, bounds=bounds, structure=ladder[-1], **spec)
    max_total = len(results) * (n_starts + 2) * max_solves
    solver = SolverInfo(best.feasible, "verified" if best.feasible else "not verified",
                        f"{sum(r.solves for r in results)} NLP solves over {len(results)} structure(s)",
                        sum(r.solves for r in results), time.perf_counter() - t_all)
    return _result(top_tp, best, records, results, solver, compromise, with_limit, max_total, optimality,
                   best_tp.structure)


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
        sr: SpaceResult = search_space(tp, points, search | {"floors": floors}, t_all, progress)
        records += sr.starts
        results.append(StructureResult(label, sr.best.value, sr.best.feasible, tp0.values(tp.real_design(sr.best.pid)),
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
            return (f"no input within [{sc.u_min:g}, {sc.u_max:g}]{suffix(tp.model.units[0])} holds scenario "
                    f"{sc.name!r} within the {100 * tp.band:g} % band even at the end of its steps (the "
                    f"physical-limit LP is infeasible)")
    return ""


def _refusal(tp: TuningProblem, best: Candidate, solves: int, screened: int) -> InfeasibleError:
    """The InfeasibleError for a search without a verified design: proven, or "none found"."""
    proof = _proof(tp.real())
    if proof:
        return InfeasibleError(f"no design exists: {proof}; lengthen the scenario or widen the drive limits",
                               proven=True)
    failed = [c for c in best.checks if not c.ok]
    what = failed[0].describe() if failed else f"objective {best.value:.4g}"
    more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
    relax = _relaxation(failed)
    hint = (f"; relaxing {relax} admits it" if relax else
            "; no constraint relaxation admits it: widen the bounds, lengthen the scenario or allow more solves")
    return InfeasibleError(f"none found in {solves} NLP solves from {screened} screened starts: the best compromise "
                           f"violates {what}{more}{hint}", proven=False)


def _noise_report(tp: TuningProblem, pv) -> dict[str, Any]:
    return {"noise_std": tp.noise_std, "drive_noise_rms": float(pv.drive_noise_rms), "ks_h2": float(pv.ks_h2),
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
        raise _refusal(tp, best, n_solves, sum(s.screened for s in structures))
    pid = best.pid.replace(method="tuned" if ok else "tuning-failed", name="tuned" if ok else "tuning failed")
    metrics_by_plant = {pv.plant: {sc.name: scenario_summary(ms) for sc, ms in zip(real_tp.scenarios, pv.metrics)}
                        for pv in best.pvs}
    active = tuple(c.describe() for c in best.checks
                   if c.ok and c.key not in ("steady_state_error", "stable")
                   and math.isfinite(c.value) and abs(c.slack) <= 0.01 * max(1.0, abs(c.limit)))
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

