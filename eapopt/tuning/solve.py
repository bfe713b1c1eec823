"""``tune``: multi-start NLP tuning with exact verification.

Pipeline (see ``docs/method.md (section 7)``):

1. :func:`make_tuning_problem` checks the problem (bounds, band, reachability...).
2. Starting points (the paper design, a convex design if asked, random points in the
   bounds) are screened on the exact, CasADi-evaluated simulation and the exact margins.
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
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .._casadi import SolverInfo
from ..control import PID
from ..errors import InfeasibleError, TuningError
from ..metrics import multi_step_metrics, scenario_summary
from .constraints import verify_design, verify_margins
from .nlp import ExactSimulator, FreqConstraintSet, LoopNLP
from .objectives import objective_value, scenario_value
from .problem import GAINS, TuningProblem, make_tuning_problem
from .result import StartResult, TuneResult

__all__ = ["tune", "paper_start", "Candidate", "penalised_objective"]

#: Frequency grid of the margins while searching; the result is re-verified on the default grid.
FAST_GRID = 2000
PAPER_GAINS = {"Kp": 0.648939862745625, "Ki": 11.688168627187508, "Kd": 2.6620274508749972e-05, "Ka": 50.0}


def paper_start(tp: TuningProblem) -> dict[str, float]:
    """The paper's pole-cancellation design (Ka = 50) on the nominal plant, as gains."""
    try:
        from ..designs import design_paper

        d = design_paper(tp.model, pm_deg=float(tp.constraints["pm_deg"]), Ka=50.0)
        return {g: getattr(d.pid, g) for g in GAINS}
    except Exception:  # noqa: BLE001 - designs.py may refuse a model; fall back to the paper's gains
        return dict(PAPER_GAINS)


class Candidate:
    """A verified point: design, checks, exact objective."""

    def __init__(self, tp: TuningProblem, pid: PID, n_grid: int | None = None):
        self.pid = pid
        self.n_grid = n_grid
        self.pvs, self.checks = verify_design(tp, pid, n_grid)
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


def _freq_ok(tp, plant, pid, mg) -> bool:
    """Every frequency-domain constraint of ``tp`` on one plant (exact margins)."""
    c = tp.constraints
    if not mg.closed_loop_stable or mg.phase_margin_deg < c["pm_deg"]:
        return False
    if c.get("gm_db") is not None and any(x.margin < c["gm_db"] for x in mg.phase_crossovers):
        return False
    if c.get("ms_max") is not None and mg.ms > c["ms_max"]:
        return False
    if c.get("mt_max") is not None and mg.mt > c["mt_max"]:
        return False
    if c.get("delay_margin_samples") and mg.max_stable_delay_samples < c["delay_margin_samples"]:
        return False
    if c.get("noise_gain_max") is not None:
        from .constraints import noise_gain

        if noise_gain(plant, pid, n=1500)[0] > c["noise_gain_max"]:
            return False
    return True


def _freq_violation(tp, plant, pid, mg) -> float:
    """Sum of relative violations of the frequency-domain constraints (0 when all hold)."""
    c = tp.constraints
    v = 0.0
    if not mg.closed_loop_stable:
        v += 1.0 + max(abs(p) for p in mg.closed_loop_poles) - 1.0
    v += max(0.0, c["pm_deg"] - mg.phase_margin_deg) / c["pm_deg"]
    if c.get("gm_db") is not None:
        v += sum(max(0.0, c["gm_db"] - x.margin) / max(c["gm_db"], 1.0) for x in mg.phase_crossovers)
    if c.get("ms_max") is not None:
        v += max(0.0, mg.ms - c["ms_max"]) / c["ms_max"]
    if c.get("mt_max") is not None:
        v += max(0.0, mg.mt - c["mt_max"]) / c["mt_max"]
    if c.get("delay_margin_samples"):
        v += max(0.0, c["delay_margin_samples"] - mg.max_stable_delay_samples)
    if c.get("noise_gain_max") is not None:
        from .constraints import noise_gain

        v += max(0.0, noise_gain(plant, pid, n=1500)[0] - c["noise_gain_max"]) / c["noise_gain_max"]
    return float(v) if math.isfinite(v) else 1e6


def penalised_objective(tp: TuningProblem):
    """The exact objective with an exact-constraint penalty, on scaled gains: the scipy
    baseline's objective (``100 + violation`` when a constraint fails)."""
    screen = _Screen(tp)

    def f(xs) -> float:
        pid = tp.design(xs)
        viol = 0.0
        for plant in tp.plants:
            try:
                mg = verify_margins(plant, pid, FAST_GRID)
            except Exception:  # noqa: BLE001
                return 1e6
            viol += _freq_violation(tp, plant, pid, mg)
        if viol > 0:
            return 100.0 + viol
        ok, val = screen.score(tp.gains(xs), check=False)
        return val if math.isfinite(val) else 50.0

    return f


def _sobol_log_points(tp: TuningProblem, n: int, seed: int) -> list[dict]:
    """``n`` scrambled-Sobol points, log-uniform over each free gain's bounds."""
    if n <= 0:
        return []
    from scipy.stats import qmc

    free = list(tp.free)
    lo = np.array([max(tp.bounds[g][0], 1e-4 * tp.bounds[g][1]) for g in free])
    hi = np.array([tp.bounds[g][1] for g in free])
    m = int(math.ceil(math.log2(max(n, 2))))
    X = qmc.Sobol(len(free), seed=seed).random_base2(m)[:n]
    out = []
    for x in X:
        g = {k: tp.bounds[k][0] for k in GAINS}
        g.update({k: float(np.exp(np.log(a) + (np.log(b) - np.log(a)) * xi)) for k, a, b, xi in zip(free, lo, hi, x)})
        out.append(g)
    return out


class _Screen:
    """Fast exact screening: CasADi exact simulation + margins.py (PM only, cheap grid)."""

    def __init__(self, tp: TuningProblem):
        self.tp = tp
        self.sim = ExactSimulator(tp)

    def margins_ok(self, gains: Mapping[str, float]) -> bool:
        """The frequency-domain constraints (PM at every crossover, ...) on every plant."""
        pid = self.tp.design(gains=gains)
        for plant in self.tp.plants:
            try:
                mg = verify_margins(plant, pid, FAST_GRID)
            except Exception:  # noqa: BLE001
                return False
            if not _freq_ok(self.tp, plant, pid, mg):
                return False
        return True

    def score(self, gains: Mapping[str, float], check: bool = True) -> tuple[bool, float]:
        tp = self.tp
        if check and not self.margins_ok(gains):
            return False, math.inf
        pid = tp.design(gains=gains)
        worst = []
        for ip, plant in enumerate(tp.plants):
            vals = []
            for js, sc in enumerate(tp.scenarios):
                Y = self.sim.simulate({g: getattr(pid, g) for g in GAINS}, ip, js)
                if not np.all(np.isfinite(Y)):
                    return False, math.inf
                ms = multi_step_metrics(sc.t, sc.r, Y[0], usat=Y[2], u=Y[1], band=tp.band)
                v = 0.0
                for name, w in tp.weights.items():
                    v += w * scenario_value(name, ms, Y[2], tp.base.Ts)
                vals.append(v)
            worst.append(max(vals) if tp.aggregate == "worst" else sum(vals))
        return True, float(max(worst) if tp.robust_aggregate == "worst" else np.mean(worst))


def _freq_set(tp: TuningProblem, pid: PID, window_deg: float = 25.0) -> FreqConstraintSet:
    fs = FreqConstraintSet()
    gm = tp.constraints.get("gm_db")
    extra_grid = []
    for ip, plant in enumerate(tp.plants):
        mg = verify_margins(plant, pid, FAST_GRID)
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
    max_solves: int = 6,
    compromise: bool = False,
    with_limit: bool = False,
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
        Overrides of the problem (see :func:`make_tuning_problem`).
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
        verification complete after it) and the most NLP solves from each start (the
        default bound; the continuation steps of the settling oracle count).
    compromise : bool
        When no verified feasible design is found, return the best compromise
        (``success=False``) instead of raising :class:`InfeasibleError`.
    with_limit : bool
        Also compute the physical limit of every scenario (LPs; not in the budget).
    progress : bool
        Progress lines on stderr.

    Returns
    -------
    TuneResult
    """
    t_all = time.perf_counter()
    if not hasattr(problem, "tuning"):
        from ..problems import load_problem

        problem = load_problem(problem)
    if robust:
        from .robust import plant_set

        plants, plant_names = plant_set(model if model is not None else problem.model, int(robust),
                                        fit=fit, seed=seed)
    tp = make_tuning_problem(problem, objective=objective, band=band, pm_deg=pm_deg, model=model,
                             plants=plants, plant_names=plant_names, scenarios=scenarios, bounds=bounds,
                             constraints=constraints, aggregate=aggregate, robust_aggregate=robust_aggregate)
    if time_budget_s is None:  # results must not depend on the machine's load: count solves only
        time_budget_s = math.inf
    rng = np.random.default_rng(seed)
    screen = _Screen(tp)
    cand_starts: list[tuple[str, dict]] = [("paper", paper_start(tp))]
    if convex_start:
        try:
            from .convex import convex_design

            cd = convex_design(tp.model, pm_deg=float(tp.constraints["pm_deg"]), Ka=50.0,
                               u_min=tp.base.u_min, u_max=tp.base.u_max)
            cand_starts.append(("convex", {g: getattr(cd.design, g) for g in GAINS}))
        except Exception as exc:  # noqa: BLE001
            _say(progress, f"convex start skipped ({exc})")
    for i, s in enumerate(starts or ()):
        cand_starts.append((f"given {i + 1}", dict(s)))
    ps = cand_starts[0][1]
    for i in range(n_random):
        if i % 2 == 0:  # uniform in the bounds
            cand_starts.append((f"random {i + 1}", tp.gains(rng.random(len(tp.free)))))
        else:  # log-normal around the paper design (Ka log-uniform over its range)
            g = {k: ps[k] * math.exp(rng.normal(0.0, 1.0)) for k in ("Kp", "Ki", "Kd")}
            lo_a, hi_a = tp.bounds["Ka"]
            g["Ka"] = math.exp(rng.uniform(math.log(max(lo_a, 1.0)), math.log(max(hi_a, 1.0) + 1e-12)))
            cand_starts.append((f"random {i + 1}", g))
    for i, g in enumerate(_sobol_log_points(tp, n_sobol, seed)):
        cand_starts.append((f"sobol {i + 1}", g))
    # Screening: every point by exact simulation (cheap), then margins (dearer) in order of
    # the simulated objective until enough feasible starts are known; the paper design is
    # always checked.  Points whose margins were not checked count as not feasible.
    pts = []
    for label, g in cand_starts:
        g = {k: float(np.clip(g.get(k, tp.bounds[k][0]), *tp.bounds[k])) for k in GAINS}
        finite, val = screen.score(g, check=False)
        pts.append((label, g, finite, val))
    scored = [(label, g, False, val) for label, g, _, val in pts]
    n_ok = 0
    for i in [0] + sorted(range(1, len(pts)), key=lambda j: pts[j][3]):
        label, g, finite, val = pts[i]
        if i and (not finite or n_ok >= max(1, n_starts)):
            break
        ok = finite and screen.margins_ok(g)
        scored[i] = (label, g, ok, val if ok else (val if finite else math.inf))
        n_ok += ok and i != 0
    _say(progress, f"screened {len(scored)} starts in {time.perf_counter() - t_all:.2f} s; "
                   f"{sum(s[2] for s in scored)} meet the PM target")
    order = sorted(range(len(scored)), key=lambda i: (not scored[i][2], scored[i][3]))
    # always keep the paper design among the NLP starts
    chosen = [i for i in order[: max(1, n_starts)]]
    if 0 not in chosen:
        chosen[-1] = 0
    best: Candidate | None = None
    start_results = []
    last_info = SolverInfo(False, "not run", "no NLP solved", 0, 0.0)
    t_nlp = time.perf_counter()
    n_solves = 0
    nlp_cache: dict = {}
    for rank, i in enumerate(chosen):
        label, g, ok, val = scored[i]
        t_s = time.perf_counter()
        c0 = Candidate(tp, tp.design(gains=g), FAST_GRID)
        cur = c0
        solves = 0
        remaining = time_budget_s - (time.perf_counter() - t_all)
        if remaining <= 0:
            break
        if not c0.feasible and not ok and any(x[2] for x in scored):
            continue  # feasible starts exist: spend the budget on them
        _say(progress, f"start {rank + 1}/{len(chosen)} ({label}): objective {c0.value:.4g}, "
                       f"{'feasible' if c0.feasible else 'infeasible'}")
        for _round in range(3):  # cutting-plane rounds on the crossovers
            fs = _freq_set(tp, cur.pid)
            K_ref = cur.settling_index(tp) if tp.objective == "settling" else 1250
            K_ref = min(K_ref, max(sc.n for sc in tp.scenarios))
            key = (fs.key(), tuple(_horizons(tp, K_ref)))
            nlp = nlp_cache.get(key)
            if nlp is None:
                nlp = LoopNLP(tp, fs, mode="settling" if tp.objective == "settling" else "objective",
                              horizons=_horizons(tp, K_ref),
                              f_scale=max(abs(c0.value), 1e-9) if math.isfinite(c0.value) else 1.0,
                              max_iter=60)
                nlp_cache[key] = nlp
                _say(progress, f"  NLP built ({nlp.n_rows} constraints) in {nlp.build_s:.2f} s")
            new, info, ns = _run(tp, nlp, cur, progress, t_all, time_budget_s, max_solves - solves)
            n_solves += ns
            solves += ns
            last_info = info
            violated_pm = any((not c.ok) and c.name == "phase margin (deg)" for c in new.checks)
            cur = new if new.better_than(cur) else cur
            if not violated_pm or time.perf_counter() - t_all > time_budget_s:
                break
        start_results.append(StartResult(label, g, c0.value, c0.feasible,
                                         {k: getattr(cur.pid, k) for k in GAINS}, cur.value, cur.feasible,
                                         solves, time.perf_counter() - t_s))
        if cur.better_than(best):
            best = cur
    if best is None:
        best = Candidate(tp, tp.design(gains=scored[order[0]][1]))
    else:  # the final verification, on margins.py's default grid
        best = Candidate(tp, best.pid)
    elapsed = time.perf_counter() - t_all
    solver = SolverInfo(last_info.success, last_info.status, last_info.message, last_info.iterations, elapsed)
    return _result(tp, best, start_results, solver, compromise, with_limit, progress)


def _run(tp, nlp: LoopNLP, cur: Candidate, progress, t0, budget, max_solves):
    """Settling: bisection on K.  Others: one solve.  Returns (best verified, info, solves)."""
    best = cur
    info = SolverInfo(False, "not run", "", 0, 0.0)
    solves = 0
    if tp.objective != "settling":
        for mu in (0.05, 1e-3):
            s = nlp.solve(best.pid and tp.scale(best.pid), mu=mu, max_iter=80)
            solves += 1
            info = s.info
            c = Candidate(tp, tp.design(s.xs), FAST_GRID)
            _say(progress, f"  NLP mu={mu:g}: {s.info.message} ({s.info.iterations} it, "
                           f"{s.info.time_s:.2f} s) -> verified {c.value:.5g}"
                           f"{'' if c.feasible else ' (fails verification)'}")
            if c.better_than(best):
                best = c
        return best, info, solves
    hi = best.settling_index(tp) if best.feasible else None
    lo = 0
    K = (hi - 1) if hi is not None else max(sc.n for sc in tp.scenarios) // 4
    while solves < max_solves and time.perf_counter() - t0 < budget:
        # continuation towards the exact clip: a point that meets the envelope on the smooth
        # loop but not on the exact one is re-solved, warm, with a sharper surrogate
        x0 = tp.scale(best.pid)
        for mu in ORACLE_MU:
            s = nlp.solve(x0, K=K, mu=mu, max_iter=30)
            solves += 1
            info = s.info
            c = Candidate(tp, tp.design(s.xs), FAST_GRID)
            k_c = c.settling_index(tp)
            _say(progress, f"  settling oracle K={K} ({K * tp.base.Ts:.3f} s, mu={mu:g} V): {s.info.message} -> "
                           f"verified {c.value:.4f} s{'' if c.feasible else ' (fails verification)'}")
            if c.better_than(best):
                best = c
            if (c.feasible and k_c <= K) or not s.info.success:
                break
            x0 = s.xs
        if c.feasible and k_c <= K:
            hi = min(k_c, hi) if hi is not None else k_c
        else:
            lo = K
        if hi is None:
            K = min(2 * K, max(sc.n for sc in tp.scenarios) - 1)
            continue
        if hi - lo <= max(1, int(0.02 * hi)):
            break
        if lo == 0:  # descent until the first failure, then bisection
            K = max(1, hi - max(1, hi // 40))
        else:
            K = (lo + hi) // 2
    return best, info, solves


#: Smoothing of the saturation surrogate in the settling oracle, sharpened in turn (V).
ORACLE_MU = (0.05, 0.01, 0.002)


def _result(tp, best: Candidate, starts, solver, compromise, with_limit, progress) -> TuneResult:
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
                   if c.ok and c.name not in ("steady-state error (mm)", "closed-loop stability")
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
        spread=spread, message=msg, problem=tp.to_dict(),
    )
