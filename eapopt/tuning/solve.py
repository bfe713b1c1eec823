"""``tune``: multi-start NLP tuning with exact verification.

Pipeline (see ``docs/method.md (section 7)``):

1. :func:`make_tuning_problem` checks the problem (bounds, band, reachability...).
2. Starting points (the paper design when its method applies to the plant, a convex
   design if asked, random and Sobol points in the bounds) are screened on the exact, CasADi-evaluated simulation and the exact margins.
3. From the best starts, the NLP of :mod:`eapopt.tuning.nlp`: for ``settling`` a
   bisection on the settling index ``K`` whose oracle is the envelope NLP; otherwise
   one solve of the smooth objective.  Crossovers are tracked as decision variables;
   a crossover found violated at verification is added and the NLP solved again.
4. Every candidate is verified with ``margins.py`` and ``simulate``; only verified
   points are kept.  A result that fails verification is reported as failed.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

import numpy as np

from .._casadi import SolverInfo
from ..control import PID
from ..errors import InfeasibleError, TuningError
from ..margins import loop_margins_of
from ..metrics import scenario_summary
from .constraints import verify_design
from .nlp import FreqConstraintSet, LoopNLP
from .objectives import objective_value, per_scenario_values
from .problem import GAINS, TuningProblem, make_tuning_problem
from .result import StartResult, TuneResult
from .screen import FAST_GRID, Screen, penalised_objective, screen_points, sobol_log_points

__all__ = ["tune", "paper_start", "Candidate", "penalised_objective"]

def _paper_start(tp: TuningProblem) -> tuple[dict[str, float] | None, str]:
    """(gains, "") of the pole-cancellation design on the nominal plant, or (None, why not)."""
    from ..designs import design_paper

    try:
        d = design_paper(tp.model, pm_deg=float(tp.constraints["pm_deg"]))
    except (ValueError, ArithmeticError) as exc:  # DesignError and ModelError are ValueErrors
        return None, str(exc)
    gains = {g: getattr(d.pid, g) for g in GAINS}
    gains["Ka"] = tp.start_ka(gains["Kp"], gains["Ki"])
    return gains, ""


def paper_start(tp: TuningProblem) -> dict[str, float] | None:
    """The paper's pole-cancellation design (:func:`eapopt.designs.design_paper` at the
    problem's PM, Ka = :meth:`TuningProblem.start_ka`) on the nominal plant, as gains; None when the
    method does not apply to the plant."""
    return _paper_start(tp)[0]


class Candidate:
    """A verified point: design, checks, exact objective."""

    def __init__(self, tp: TuningProblem, pid: PID, n_grid: int | None = None, screen: Screen | None = None):
        self.pid = pid
        self.n_grid = n_grid
        #: verified the way results are reported (default margins grid, ``simulate``)
        self.final = n_grid is None and screen is None
        self.pvs, self.checks = verify_design(tp, pid, n_grid, None if screen is None else screen.sim_result)
        self.feasible = all(c.ok for c in self.checks)
        self.value = objective_value(tp, self.pvs)
        self.violation = sum(max(0.0, -c.slack) / max(1.0, abs(c.limit)) for c in self.checks if not c.ok)

    def better_than(self, other: "Candidate | None") -> bool:
        if other is None:
            return True
        if self.feasible != other.feasible:
            return self.feasible
        if not self.feasible:
            return self.violation < other.violation
        return self.value < other.value - 1e-12

    def settling_index(self, tp: TuningProblem) -> int:
        return int(round(self.value / tp.base.Ts)) if math.isfinite(self.value) else 10 ** 9


def _freq_set(tp: TuningProblem, pid: PID, window_deg: float = 25.0) -> FreqConstraintSet:
    fs = FreqConstraintSet()
    gm = tp.constraints.get("gm_db")
    extra_grid = []
    for ip, plant in enumerate(tp.plants):
        mg = loop_margins_of(plant, pid, n_grid=FAST_GRID)
        for c in mg.gain_crossovers:
            if c.margin < tp.constraints["pm_deg"] + window_deg:
                fs.gain.append((ip, 2 * math.pi * c.frequency_hz * tp.base.Ts))
        if gm is not None:
            for c in mg.phase_crossovers:
                if c.margin < gm + 6.0:
                    fs.phase.append((ip, 2 * math.pi * c.frequency_hz * tp.base.Ts))
        for f in (mg.ms_hz, mg.mt_hz):
            if math.isfinite(f) and f > 0:
                extra_grid.append(2 * math.pi * f * tp.base.Ts)
    if extra_grid:
        fs.grid = np.unique(np.r_[fs.grid, np.clip(extra_grid, 1e-6, math.pi * (1 - 1e-6))])
    return fs


def _horizons(tp: TuningProblem, K_ref: int) -> list[int]:
    out = []
    for sc in tp.scenarios:
        if len(sc.steps) == 1:
            k0 = sc.steps[0][0]
            # the envelope must hold well past K (half as long again, 250 samples more);
            # the verification checks the rest of the record
            out.append(int(min(sc.n, k0 + max(int(1.5 * K_ref) + 250, 500))))
        else:
            out.append(sc.n)
    return out


def _say(progress, msg: str) -> None:
    if progress:
        print(f"eapopt tune: {msg}", file=sys.stderr, flush=True)


def tune(
    problem,
    objective=None,
    *,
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
    n_random: int = 6,
    n_sobol: int = 256,
    n_starts: int = 2,
    starts: Sequence[Mapping[str, float]] | None = None,
    convex_start: bool = False,
    seed: int = 0,
    time_budget_s: float | None = None,
    max_solves: int = 8,
    compromise: bool = False,
    with_limit: bool = False,
    nlp_solver: str = "slsqp",
    nlp_max_iter: int | None = None,
    progress: bool = False,
) -> TuneResult:
    """Tune PID + anti-windup gains by NLP over the saturated loop; verify exactly.

    Parameters
    ----------
    problem : Problem or path
        A :class:`eapopt.problems.Problem` or the path of a problem TOML.
    objective : str or dict, optional
        ``settling`` (exact), ``overshoot``, ``iae``, ``ise``, ``itae``, ``effort`` or
        a dict of weights over the smooth ones; default the problem's.
    band, pm_deg, model, scenarios, bounds, constraints, aggregate :
        Overrides of the problem (see :func:`make_tuning_problem`).  ``model`` may be a
        SISO python-control system (a continuous one is discretised with ZOH at the
        problem's Ts, with a one-line ``UserWarning``).
    robust : int, optional
        Tune over a plant set of this many members: samples of ``fit``'s covariance
        when ``fit`` is given, else the named family of :mod:`eapopt.tuning.robust`.
    plants, plant_names : optional
        An explicit plant set (nominal first).
    n_random, n_sobol, n_starts, starts, convex_start, seed :
        Multi-start: random points screened (around the paper design and uniform),
        scrambled-Sobol points screened in the log of the gain box (they find narrow
        basins such as high-Ka / low-Ki designs that local search from the paper design
        misses), how many of the best starts the NLP runs from, extra starting gains,
        whether to add the convex design.
    time_budget_s, max_solves :
        An optional wall-time budget of the whole tuning (default: none, so that the
        result is the same on a loaded machine; the NLP solve under way and the final
        verification complete after it) and the most NLP solves from each start (8 by
        default; every continuation step of the settling oracle counts as a solve).
    compromise : bool
        When no verified feasible design is found, return the best compromise
        (``success=False``) instead of raising :class:`InfeasibleError`.
    with_limit : bool
        Also compute the physical limit of every scenario (LPs; not in the budget).
    nlp_solver : {"slsqp", "ipopt"}
        Solver of every NLP: scipy's SLSQP with CasADi's exact first derivatives (default:
        few variables, thousands of dense rows) or IPOPT through ``ca.nlpsol`` (exact
        Hessian; about 8x slower here).  Either way each solution is verified exactly and a
        failed solve (its status is kept in ``TuneResult.starts``) only loses that candidate.
    nlp_max_iter : int, optional
        Iteration limit of each solve (default 30 per settling oracle, 80 otherwise).
    progress : bool
        Progress lines on stderr.

    Returns
    -------
    TuneResult
    """
    # Long because of its signature and numpydoc; the body is the pipeline's stages in order.
    t_all = time.perf_counter()
    if not hasattr(problem, "tuning"):
        from ..problems import load_problem

        problem = load_problem(problem)
    if model is not None:  # a python-control system: converted, a continuous one discretised at the problem's Ts
        from ..models import as_model

        model = as_model(model, problem.controller.Ts)
    if nlp_solver not in ("slsqp", "ipopt"):
        raise TuningError(f"unknown NLP solver {nlp_solver!r}; use slsqp or ipopt")
    nlp_max_iter = _count("the NLP iteration limit", nlp_max_iter)
    robust = _count("robust tuning's plant set", robust)
    n_starts, max_solves = _count("n_starts", n_starts), _count("max_solves", max_solves)
    n_random, n_sobol = _count("n_random", n_random, low=0), _count("n_sobol", n_sobol, low=0)
    if robust:
        from .robust import plant_set

        plants, plant_names = plant_set(model if model is not None else problem.model, int(robust),
                                        fit=fit, seed=seed)
    # everything that defines the problem, as tune() takes it (for the fixed-option search)
    spec = dict(objective=objective, band=band, pm_deg=pm_deg, model=model, plants=plants,
                plant_names=plant_names, scenarios=scenarios, bounds=bounds, constraints=constraints,
                aggregate=aggregate, robust_aggregate=robust_aggregate)
    tp = make_tuning_problem(problem, **spec)
    if time_budget_s is None:  # results must not depend on the machine's load: count solves only
        time_budget_s = math.inf
    search = dict(n_random=n_random, n_sobol=n_sobol, n_starts=n_starts, starts=starts, convex_start=convex_start,
                  seed=seed, time_budget_s=time_budget_s, max_solves=max_solves, nlp_solver=nlp_solver,
                  nlp_max_iter=nlp_max_iter)
    screen = Screen(tp)
    points = _starting_points(tp, starts, n_random, n_sobol, convex_start, seed, progress)
    sub = _fixed_option_search(problem, tp, spec, search, progress)
    # Screening (eapopt.tuning.screen): every point by the exact simulation, batched; exact
    # margins in order of score for the points that pass the batched necessary conditions.
    scored = screen_points(screen, points, n_starts)
    _say(progress, f"screened {len(scored)} starts in {time.perf_counter() - t_all:.2f} s; "
                   f"{sum(p.feasible for p in scored)} checked feasible")
    chosen = _choose_starts(tp, screen, scored, n_starts, progress)
    start_results = list(sub.starts)
    if sub.optimality:  # nothing can beat the fixed-option result: the larger search is moot
        solver = SolverInfo(True, "not needed", "the fixed-option result is certified optimal", 0,
                            time.perf_counter() - t_all)
        return _result(tp, sub.best, start_results, solver, compromise, with_limit, sub.optimality)

    first = Candidate(tp, tp.design(gains=scored[chosen[0]].gains), FAST_GRID, screen)
    optimality = certify_optimal(tp, first)
    if optimality:  # the final verification now: if it failed, the search would go on
        first = Candidate(tp, first.pid)
        optimality = optimality if first.feasible else ""
    best, last_info = _search(tp, screen, scored, chosen, first, optimality, start_results, search, t_all,
                              progress)
    if sub.best is not None and sub.best.better_than(best):  # the fixed-option result joins at the end
        best = sub.best
    elapsed = time.perf_counter() - t_all
    solver = SolverInfo(last_info.success, last_info.status, last_info.message, last_info.iterations, elapsed)
    return _result(tp, best, start_results, solver, compromise, with_limit,
                   optimality if best.feasible and best.value <= first.value else "")


def _search(tp: TuningProblem, screen: Screen, scored, chosen: list[int], first: "Candidate", optimality: str,
            start_results: list, search: dict, t_all: float, progress) -> tuple["Candidate", SolverInfo]:
    """NLP refinement of the chosen starts (``start_results`` grows by one record per start
    refined); the best verified candidate, finally verified, and the last solve's info."""
    if optimality:  # nothing can beat the first start: record it, refine nothing
        _say(progress, f"start 1 ({scored[chosen[0]].label}) is optimal: {optimality}")
        sp = scored[chosen[0]]
        start_results.append(StartResult(sp.label, sp.gains, first.value, first.feasible, tp.values(first.pid),
                                         first.value, first.feasible, 0, 0.0))
        return first, SolverInfo(True, "not needed", "the best start is certified optimal by the physical-limit LP",
                                 0, 0.0)
    best: Candidate | None = None
    last_info = SolverInfo(False, "not run", "no NLP solved", 0, 0.0)
    nlp_cache: dict = {}
    for rank, i in enumerate(chosen):
        sp = scored[i]
        if best is not None and best.feasible and not sp.value < best.value:
            # the screened value is the start's exact objective (inf when it has not settled
            # within the screening horizon): a local search from here would have to beat the
            # best verified design from behind; spend nothing on it
            _say(progress, f"start {rank + 1}/{len(chosen)} ({sp.label}) not refined: screened objective "
                           f"{sp.value:.4g} >= best verified {best.value:.4g}")
            continue
        if time.perf_counter() - t_all >= search["time_budget_s"]:
            break
        c0 = first if rank == 0 else Candidate(tp, tp.design(gains=sp.gains), FAST_GRID, screen)
        if not c0.feasible and not sp.feasible and any(x.feasible for x in scored):
            continue  # feasible starts exist: spend the budget on them
        _say(progress, f"start {rank + 1}/{len(chosen)} ({sp.label}): objective {c0.value:.4g}, "
                       f"{'feasible' if c0.feasible else 'infeasible'}")
        cur, record, info = _refine(tp, screen, c0, sp, nlp_cache, search, t_all, progress)
        last_info = info or last_info
        start_results.append(record)
        if cur.better_than(best):
            best = cur
    if best is None:
        return Candidate(tp, tp.design(gains=scored[chosen[0]].gains)), last_info
    if not best.final:  # the final verification: margins.py's default grid, simulate()
        best = Candidate(tp, best.pid)
    return best, last_info


def _log_centre(tp: TuningProblem) -> dict[str, float]:
    """The log-midpoint of each gain's bounds (a lower bound of 0 taken as 1e-4 of the upper)."""
    out = {}
    for k in GAINS:
        lo, hi = tp.bounds[k]
        out[k] = math.sqrt(max(lo, 1e-4 * hi) * hi)
    return out


def _starting_points(tp: TuningProblem, starts, n_random: int, n_sobol: int, convex_start: bool, seed: int,
                     progress) -> list[tuple[str, dict]]:
    """The multi-start's points, labelled: the paper design first (when its method applies
    to the plant), then the convex design (if asked), the given gains, ``n_random`` random
    points (half uniform in the bounds, half log-normal around the paper design, or around
    the log-midpoint of the bounds without it) and ``n_sobol`` log-space Sobol points."""
    rng = np.random.default_rng(seed)
    points: list[tuple[str, dict]] = []
    paper, why = _paper_start(tp)
    if paper is None:
        _say(progress, f"no paper start: the pole-cancellation design does not apply to this plant ({why})")
    else:
        points.append(("paper", paper))
    if convex_start:
        try:
            from .convex import convex_design

            cd = convex_design(tp.model, pm_deg=float(tp.constraints["pm_deg"]),
                               u_min=tp.base.u_min, u_max=tp.base.u_max)
            gains = {g: getattr(cd.design, g) for g in GAINS}
            gains["Ka"] = tp.start_ka(gains["Kp"], gains["Ki"])
            points.append(("convex", gains))
        except Exception as exc:  # noqa: BLE001 - a start we cannot build is only a start lost
            _say(progress, f"convex start skipped ({exc})")
    for i, s in enumerate(starts or ()):
        points.append((f"given {i + 1}", dict(s)))
    ps = paper if paper is not None else _log_centre(tp)
    for i in range(n_random):
        if i % 2 == 0:  # uniform in the bounds
            points.append((f"random {i + 1}", tp.gains(rng.random(len(tp.free)))))
        else:  # log-normal around the paper design (Ka log-uniform over its range)
            g = {k: ps[k] * math.exp(rng.normal(0.0, 1.0)) for k in ("Kp", "Ki", "Kd")}
            lo_a, hi_a = tp.bounds["Ka"]
            g["Ka"] = math.exp(rng.uniform(math.log(max(lo_a, 1.0)), math.log(max(hi_a, 1.0) + 1e-12)))
            points.append((f"random {i + 1}", g))
    for i, g in enumerate(sobol_log_points(tp, n_sobol, seed)):
        points.append((f"sobol {i + 1}", g))
    if not points:
        raise TuningError("no starting point: the paper design does not apply to this plant and no random, "
                          "Sobol, given or convex start was asked for")
    return points


@dataclass(frozen=True)
class _FixedOptionResult:
    best: Candidate | None = None
    starts: tuple = ()
    optimality: str = ""


def _fixed_option_search(problem, tp: TuningProblem, spec: dict, search: dict, progress) -> _FixedOptionResult:
    """With Tf, b or c free: the whole tuning with them fixed at the controller's values
    (clipped into their bounds; with its own forced gains, e.g. Kd = 0 for a delay margin
    without filter), verified on ``tp``.  Its result competes with the larger search, so
    freeing a variable never ends worse than keeping it fixed."""
    options = [k for k in tp.free if k not in GAINS]
    if not options:
        return _FixedOptionResult()
    sub_bounds = {k: v for k, v in (spec["bounds"] or {}).items() if k in GAINS}
    sub_bounds.update({k: (float(np.clip(tp.option_defaults[k], *tp.bounds[k])),) * 2 for k in options})
    fixed = ", ".join(options) + " fixed"
    _say(progress, f"first with {fixed} at {', '.join(f'{k} = {sub_bounds[k][0]:g}' for k in options)}")
    try:
        sub = tune(problem, **(spec | {"bounds": sub_bounds, "robust": None, "fit": None}), **search,
                   compromise=True, progress=progress)
    except (TuningError, InfeasibleError) as exc:
        _say(progress, f"with {fixed}: {exc}")
        return _FixedOptionResult()
    best = Candidate(tp, tp.design(gains=tp.values(sub.design)))  # verified on this problem
    _say(progress, f"with {fixed}: {sub.summary_line()}; now with {', '.join(options)} free")
    return _FixedOptionResult(best, tuple(replace(st, label=f"{st.label} ({fixed})") for st in sub.starts),
                              sub.optimality if best.feasible else "")


def _choose_starts(tp: TuningProblem, screen: Screen, scored, n_starts: int, progress) -> list[int]:
    """Indices of the starts to refine: the best ``n_starts`` screened ones and the first
    point (the paper design when it applies); when none is feasible, the least infeasible of the fastest few."""
    order = sorted(range(len(scored)), key=lambda i: (not scored[i].feasible, scored[i].value))
    chosen = list(order[: max(1, n_starts)])
    if not any(p.feasible for p in scored):
        # the fastest infeasible point is usually far from feasibility
        pool = list(dict.fromkeys([0] + [i for i in order if math.isfinite(scored[i].value)][: 4 * max(1, n_starts)]))
        viol = {i: Candidate(tp, tp.design(gains=scored[i].gains), FAST_GRID, screen).violation for i in pool}
        chosen = sorted(pool, key=lambda i: (viol[i], scored[i].value))[: max(1, n_starts)]
        _say(progress, "no screened start meets the constraints; refining the least infeasible: "
                       + ", ".join(f"{scored[i].label} (violation {viol[i]:.3g})" for i in chosen))
    if 0 not in chosen:
        chosen.append(0)
    return chosen


def _refine(tp: TuningProblem, screen: Screen, c0: Candidate, sp, nlp_cache: dict, search: dict, t_all: float,
            progress):
    """NLP refinement of one start, with cutting-plane rounds on the crossovers.

    Returns (best verified candidate, its StartResult, the last solve's SolverInfo or None)."""
    t_s = time.perf_counter()
    cur, solves, statuses, info = c0, 0, [], None
    for _round in range(3):
        fs = _freq_set(tp, cur.pid)
        K_ref = cur.settling_index(tp) if tp.objective == "settling" else 1250
        K_ref = min(K_ref, max(sc.n for sc in tp.scenarios))
        key = (fs.key(), tuple(_horizons(tp, K_ref)))
        nlp = nlp_cache.get(key)
        if nlp is None:
            nlp = LoopNLP(tp, fs, mode="settling" if tp.objective == "settling" else "objective",
                          horizons=_horizons(tp, K_ref),
                          # normalise by the start's value; an objective at 0 (e.g. no
                          # overshoot) would make the scaled NLP degenerate: use 1 then
                          f_scale=abs(c0.value) if math.isfinite(c0.value) and abs(c0.value) > 1e-6 else 1.0,
                          max_iter=60)
            nlp_cache[key] = nlp
            _say(progress, f"  NLP built ({nlp.n_rows} constraints) in {nlp.build_s:.2f} s")
        new, info, ns, sts = _run(tp, nlp, cur, screen, progress, t_all, search["time_budget_s"],
                                  search["max_solves"] - solves, search["nlp_solver"], search["nlp_max_iter"])
        statuses += sts
        solves += ns
        violated_pm = any((not c.ok) and c.key == "pm_deg" for c in new.checks)
        cur = new if new.better_than(cur) else cur
        if not violated_pm or time.perf_counter() - t_all > search["time_budget_s"]:
            break
    record = StartResult(sp.label, sp.gains, c0.value, c0.feasible, tp.values(cur.pid), cur.value, cur.feasible,
                         solves, time.perf_counter() - t_s, tuple(statuses))
    return cur, record, info


def _count(what: str, v, low: int = 1) -> int | None:
    """A whole number >= ``low`` (or None), else a TuningError naming ``what``."""
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
        raise TuningError(f"{what} must be a whole number >= {low}, got {v!r}")
    return int(v)


def certify_optimal(tp: TuningProblem, cand: Candidate) -> str:
    """Why no design can beat ``cand`` (a sentence), or "" when that is not proven.

    For the settling objective, with worst-case aggregation: if no input sequence at all
    (the LP of :func:`eapopt.tuning.limits.settling_possible`, on the nominal plant) holds
    the scenario that sets ``cand``'s value within the band one sample sooner, no
    controller can settle sooner, and ``cand`` is optimal.
    """
    if tp.objective != "settling" or not cand.feasible or not math.isfinite(cand.value):
        return ""
    if (len(tp.scenarios) > 1 and tp.aggregate != "worst") or (len(tp.plants) > 1 and tp.robust_aggregate != "worst"):
        return ""
    from .limits import settling_possible

    per_sc = per_scenario_values(tp, cand.pvs[0])
    if max(per_sc) < cand.value - 1e-12:
        return ""  # the worst case is on another plant: the nominal LP says nothing about it
    js = int(np.argmax(per_sc))
    sc = tp.scenarios[js]
    k = cand.settling_index(tp)
    if settling_possible(tp.plants[0], sc, tp.band, k - 1) is not False:
        return ""
    u_unit = tp.plants[0].units[0]
    return (f"no input within [{sc.u_min:g}, {sc.u_max:g}]{' ' + u_unit if u_unit else ''} settles {sc.name!r} "
            "on the nominal plant "
            f"before {cand.value:.4g} s (the physical-limit LP at {(k - 1) * tp.base.Ts:.4g} s is infeasible)")


def _run(tp, nlp: LoopNLP, cur: Candidate, screen: Screen, progress, t0, budget, max_solves,
         method: str = "slsqp", max_iter: int | None = None):
    """Settling: bisection on K.  Others: one solve.
    Returns (best verified, last info, solves, every solve's status)."""
    if tp.objective != "settling":
        return _run_smooth(tp, nlp, cur, screen, progress, method, max_iter)
    best = cur
    info = SolverInfo(False, "not run", "", 0, 0.0)
    solves = 0
    statuses: list[str] = []
    n_max = max(sc.n for sc in tp.scenarios) - 1
    hi = best.settling_index(tp) if best.feasible else None
    if hi is not None and hi <= 0:
        return best, info, solves, statuses  # settled at the step itself: nothing to gain
    lo = 0
    K = min(hi - 1, n_max) if hi is not None else n_max // 4
    while solves < max_solves and time.perf_counter() - t0 < budget:
        best, c, k_c, infos = _oracle(tp, nlp, best, screen, K, max_solves - solves, method, max_iter, progress)
        solves += len(infos)
        statuses += [i.status for i in infos]
        info = infos[-1]
        lo, hi = _bracket(tp, best, c, k_c, K, lo, hi)
        K = _next_K(lo, hi, K, n_max, c, k_c)
        if K is None:
            break
    return best, info, solves, statuses


def _run_smooth(tp, nlp: LoopNLP, best: Candidate, screen: Screen, progress, method: str, max_iter):
    """A smooth objective: one solve with a smooth saturation, one with a sharper one, each
    from the best verified point so far."""
    info = SolverInfo(False, "not run", "", 0, 0.0)
    statuses: list[str] = []
    for mu in (0.05, 1e-3):
        s = nlp.solve(tp.scale(best.pid), mu=mu, max_iter=max_iter or 80, method=method)
        info = s.info
        statuses.append(info.status)
        c = Candidate(tp, tp.design(s.xs), FAST_GRID, screen)
        _say(progress, f"  NLP mu={mu:g}: {s.info.message} ({s.info.iterations} it, "
                       f"{s.info.time_s:.2f} s) -> verified {c.value:.5g}"
                       f"{'' if c.feasible else ' (fails verification)'}")
        if c.better_than(best):
            best = c
    return best, info, len(statuses), statuses


def _oracle(tp, nlp: LoopNLP, best: Candidate, screen: Screen, K: int, max_solves: int, method: str, max_iter,
            progress):
    """The settling oracle at ``K``: continuation towards the exact clip (a point that meets
    the envelope on the smooth loop but not on the exact one is re-solved, warm, with a
    sharper surrogate) until a verified point settles by ``K``, a solve fails, or
    ``max_solves`` (>= 1) solves.  Returns (best verified, the last candidate checked or
    None, its settling index, the SolverInfo of every solve)."""
    x0 = tp.scale(best.pid)
    c, k_c, infos = None, math.inf, []
    for mu in ORACLE_MU:
        if len(infos) >= max_solves:
            break
        s = nlp.solve(x0, K=K, mu=mu, max_iter=max_iter or 30, method=method)
        infos.append(s.info)
        _ok, quick = screen.score(tp.gains(s.xs), check=False)  # exact objective, no margins
        if best.feasible and quick >= best.value and not quick <= K * tp.base.Ts:
            # neither better than the best nor settled by K: its margins cannot matter
            c, k_c, note = None, math.inf, "(not better: margins not checked)"
        else:
            c = Candidate(tp, tp.design(s.xs), FAST_GRID, screen)
            k_c = c.settling_index(tp)
            failed = [x for x in c.checks if not x.ok]
            note = "" if c.feasible else f"(fails verification: {failed[0].describe()}" + (
                f" and {len(failed) - 1} more)" if len(failed) > 1 else ")")
            if c.better_than(best):
                best = c
        _say(progress, f"  settling oracle K={K} ({K * tp.base.Ts:.3f} s, mu={mu:g}): {s.info.message} -> "
                       f"exact {quick:.4f} s {note}")
        if (c is not None and c.feasible and k_c <= K) or not s.info.success:
            break
        x0 = s.xs
    return best, c, k_c, infos


def _bracket(tp, best: Candidate, c, k_c, K: int, lo: int, hi: int | None) -> tuple[int, int | None]:
    """The settling bisection's bracket after the oracle at ``K``."""
    if c is not None and c.feasible and k_c <= K:
        hi = min(k_c, hi) if hi is not None else k_c
    else:
        lo = K
    if best.feasible:  # the upper bracket is the best verified design, wherever it came from
        hi = best.settling_index(tp) if hi is None else min(hi, best.settling_index(tp))
    return lo, hi


def _next_K(lo: int, hi: int | None, K: int, n_max: int, c, k_c) -> int | None:
    """The next settling index to ask the oracle about, or None to stop."""
    if hi is None:
        if (c is not None and not c.feasible and k_c <= K) or K >= n_max:
            return None  # settled but infeasible (a later K cannot help; the cutting planes may), or no K left
        return min(2 * K, n_max)
    if hi - lo <= max(1, int(BISECTION_RTOL * hi)):
        return None
    if lo == 0:  # descent until the first failure, then bisection
        return max(1, hi - max(1, hi // 40))
    return (lo + hi) // 2


#: The settling bisection stops when its bracket is this narrow (relative to the upper end).
BISECTION_RTOL = 0.02
#: Smoothing of the saturation surrogate in the settling oracle, sharpened in turn (input unit).
ORACLE_MU = (0.05, 0.01, 0.002)


def _result(tp, best: Candidate, starts, solver, compromise, with_limit, optimality="") -> TuneResult:
    ok = best.feasible and math.isfinite(best.value)
    failed = [c for c in best.checks if not c.ok]
    if not ok and not compromise:
        worst = failed[0] if failed else None
        what = worst.describe() if worst else f"objective {best.value}"
        raise InfeasibleError(
            f"no design within the bounds meets the constraints; best compromise violates {what}"
            + (f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""))
    pid = best.pid.replace(method="tuned" if ok else "tuning-failed", name="tuned" if ok else "tuning failed")
    metrics_by_plant = {pv.plant: {sc.name: scenario_summary(ms) for sc, ms in zip(tp.scenarios, pv.metrics)}
                        for pv in best.pvs}
    active = tuple(c.describe() for c in best.checks
                   if c.ok and c.key not in ("steady_state_error", "stable")
                   and math.isfinite(c.value) and abs(c.slack) <= 0.01 * max(1.0, abs(c.limit)))
    spread = {}
    if len(best.pvs) > 1:
        for key in ("settling_time_s", "overshoot_pct"):
            vals = [metrics_by_plant[pv.plant][tp.scenarios[0].name][key] for pv in best.pvs]
            spread[key] = (float(min(vals)), float(max(vals)))
        pms = [pv.margins.phase_margin_deg for pv in best.pvs]
        spread["phase_margin_deg"] = (float(min(pms)), float(max(pms)))
    limits = {}
    if with_limit:
        from .limits import physical_limit

        for sc in tp.scenarios:
            try:
                limits[sc.name] = physical_limit(tp.model, sc, tp.band).settling_time_s
            except InfeasibleError:
                limits[sc.name] = math.inf
    msg = "verified: every constraint holds" if ok else "FAILED verification: " + "; ".join(
        c.describe() for c in failed[:3])
    return TuneResult(
        design=pid, success=ok, objective=tp.objective, objective_value=best.value,
        margins=tuple(pv.margins for pv in best.pvs),
        metrics=metrics_by_plant[tp.plant_names[0]], metrics_by_plant=metrics_by_plant,
        checks=tuple(c.to_dict() for c in best.checks), active_bounds=tp.active_bounds(pid),
        active_constraints=active, starts=tuple(starts), solver=solver, physical_limit=limits,
        spread=spread, message=msg, problem=tp.to_dict(), optimality=optimality if ok else "",
        units=tp.model.units,
    )
