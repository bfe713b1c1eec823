"""The search inside one decision space: screening, choice of starts, NLP refinement.

:func:`search_space` runs, for one :class:`~eapopt.tuning.tuning_problem.TuningProblem` (one
controller structure), the pipeline of ``docs/method.md`` (section 7): the starting
points are screened (:mod:`eapopt.tuning.screen`; for a settling time the first
:data:`FIRST_STAGE` alone first, and a start among them proven at the physical limit ends
the search, :func:`_first_stage`), then a second screen zoomed on the
fastest and on the feasible points (:func:`zoom_points`), on plants with light modes the
basin search of :mod:`eapopt.tuning.basin`; the best feasible start is put to the
optimality certificate (:func:`certify_optimal`), and the best starts, each moved by the
pattern search of :mod:`eapopt.tuning.polish` first (the starts race: a short probe each,
then only the leading one searched on), are refined by the NLP of
:mod:`eapopt.tuning.nlp` -- for ``settling`` a bisection on the settling index whose
oracle is the envelope NLP (from a pattern-search optimum, at its sharpest surrogate
first), otherwise one solve per smoothing level, and solved again where a solution fails
verification on a crossover or on an Ms/Mt/|KS| peak between grid points (:func:`grid_cuts`);
for a settling time the oracle is then
asked once from further screened starts, and the first it settles sooner from is refined too
(:func:`_probed`); the pattern search is restarted from the best design at the end.  Every
candidate is verified exactly (:class:`Candidate`); the work is bounded by counts (NLP
solves, pattern iterations, generations).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from eapopt._util.casadi_backend import SolverInfo
from eapopt.data.units import suffix
from eapopt.loop.pid import PID
from eapopt.loop.stability_margins import margins
from eapopt.tuning.constraints import verify_design
from eapopt.tuning.nlp import FreqConstraintSet, LoopNLP
from eapopt.tuning.nlp_store import SETTLING_NLPS, SearchNLPs
from eapopt.tuning.objectives import objective_value, per_scenario_values
from eapopt.tuning.polish import PatternResult, PatternSearch, pattern_search
from eapopt.tuning.result import StartResult
from eapopt.tuning.screen import FAST_GRID, Screen, ScreenedPoint, has_light_mode, screen_points, sobol_count
from eapopt.tuning.tuning_problem import TuningProblem

__all__ = ["Candidate", "SpaceResult", "search_space", "certify_optimal", "zoom_points", "BISECTION_RTOL", "ORACLE_MU"]

#: The settling bisection stops when its bracket is this narrow (relative to the upper end).
BISECTION_RTOL = 0.02
#: Smoothing of the saturation surrogate in the settling oracle, sharpened in turn, as
#: fractions of the drive range (0.05, 0.01, 0.002 V on a 14 V range).
ORACLE_MU = (3.5e-3, 7e-4, 1.5e-4)
#: The same for the smooth objectives (one solve smooth, one sharp).
SMOOTH_MU = (3.5e-3, 7e-5)


def _mu_scale(tp: TuningProblem) -> float:
    span = tp.base.u_max - tp.base.u_min
    return float(span) if math.isfinite(span) and span > 0 else 1.0


def say(progress, msg: str) -> None:
    """The tuning's progress line, for search and solve alike: to ``progress(msg)`` when it is a
    callable, else on stderr when ``progress`` is true."""
    if callable(progress):
        progress(msg)
    elif progress:
        print(f"eapopt tune: {msg}", file=sys.stderr, flush=True)


class Candidate:
    """A verified point: design, checks, exact objective."""

    def __init__(self, tp: TuningProblem, pid: PID, n_grid: int | None = None, screen: Screen | None = None):
        self.pid = pid
        self.n_grid = n_grid
        #: verified the way results are reported (default margins grid, ``simulate``)
        self.final = n_grid is None and screen is None
        if n_grid == FAST_GRID and getattr(screen, "tp", None) is tp and hasattr(screen, "verified"):
            self.pvs, self.checks = screen.verified(pid)
        else:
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


#: The peak frequency (Hz) of each grid constraint's verified quantity (``ConstraintCheck.key``), from a
#: :class:`~eapopt.tuning.constraints.PlantVerification`.
_PEAK_HZ = {"ms": lambda pv: pv.margins.ms_hz, "mt": lambda pv: pv.margins.mt_hz,
            "noise_gain": lambda pv: pv.noise_gain_hz}


#: Relative offsets of the grid points a cut adds around a peak (:func:`grid_cuts`): the peak
#: moves as the solve moves the gains, and a cluster holds it over a band.
CUT_OFFSETS = (0.0, -0.04, -0.02, -0.01, -0.005, 0.005, 0.01, 0.02, 0.04)


def violated_peaks(tp: TuningProblem, cand: "Candidate") -> list[float]:
    """The normalised frequencies (``w Ts``) of ``cand``'s verified peaks that exceed the limit of
    a grid constraint of the NLP (Ms, Mt, max ``|KS|``), on any plant."""
    names = [pv.plant for pv in cand.pvs]
    out = []
    for c in cand.checks:
        if c.ok or c.key not in _PEAK_HZ or c.plant not in names:
            continue
        f = _PEAK_HZ[c.key](cand.pvs[names.index(c.plant)])
        if math.isfinite(f) and f > 0:
            out.append(float(np.clip(2 * math.pi * f * tp.base.Ts, 1e-6, math.pi * (1 - 1e-6))))
    return list(dict.fromkeys(out))


def grid_cuts(tp: TuningProblem, cand: "Candidate") -> list[float]:
    """The grid points (``w Ts``) that cut off ``cand``: each of its :func:`violated_peaks` and the
    points :data:`CUT_OFFSETS` around it.

    The NLP holds these constraints on a frequency grid only; a sharp peak (a lightly damped
    resonance) that falls between two grid points can exceed its limit while every grid point
    meets it.  Added to the grid of the next solve (a cutting plane), the peak is held there."""
    return list(dict.fromkeys(float(np.clip(th * (1 + d), 1e-6, math.pi * (1 - 1e-6)))
                              for th in violated_peaks(tp, cand) for d in CUT_OFFSETS))


def _freq_set(tp: TuningProblem, pid: PID, screen: Screen | None = None, window_deg: float = 25.0,
              cuts: Sequence[float] = ()) -> FreqConstraintSet:
    """The crossovers (and grid frequencies) of ``pid`` the NLP tracks, the grid cut at ``cuts``
    (:func:`grid_cuts`); its margins on the search's grid from ``screen``'s memo when given (the
    start was verified there)."""
    fs = FreqConstraintSet()
    gm = tp.constraints.get("gm_db")
    extra_grid = []
    for ip, plant in enumerate(tp.plants):
        mg = screen.plant_margins(ip, pid) if screen is not None else margins(plant, pid, n_grid=FAST_GRID)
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
    extra_grid += list(cuts)
    if extra_grid:
        fs.grid = np.unique(np.r_[fs.grid, np.clip(extra_grid, 1e-6, math.pi * (1 - 1e-6))])
    return fs


def _horizons(tp: TuningProblem, K_ref: int) -> list[int]:
    out = []
    for sc in tp.scenarios:
        segs = sc.loads if sc.at_setpoint else sc.steps
        if len(segs) == 1:
            k0 = segs[0][0]
            # the envelope must hold well past K (half as long again, 250 samples more);
            # the verification checks the rest of the record
            out.append(int(min(sc.n, k0 + max(int(1.5 * K_ref) + 250, 500))))
        else:
            out.append(sc.n)
    return out


def _search(tp: TuningProblem, screen: Screen, scored, chosen: list[int], first: "Candidate", optimality: str,
            start_results: list, search: dict, t_all: float, progress) -> tuple["Candidate", SolverInfo]:
    """NLP refinement of the chosen starts (``start_results`` grows by one record per start
    refined); the best verified candidate, finally verified, and the last solve's info."""
    if optimality:  # nothing can beat the first start: record it, refine nothing
        say(progress, f"start 1 ({scored[chosen[0]].label}) is optimal: {optimality}")
        sp = scored[chosen[0]]
        start_results.append(StartResult(sp.label, sp.gains, first.value, first.feasible, tp.values(first.pid),
                                         first.value, first.feasible, 0, 0.0))
        return first, SolverInfo(True, "not needed", "the best start is certified optimal by the physical-limit LP",
                                 0, 0.0)
    # a settling NLP outlives the search: taken from the problem's store, given back at the end
    nlp_cache = SearchNLPs(SETTLING_NLPS.for_problem(tp) if tp.exact_settling else None)
    try:
        best, last_info, settled = _refined_starts(tp, screen, scored, chosen, first, search, t_all, progress,
                                                   nlp_cache, start_results)
    finally:  # also when a solve raises: the next search of the problem finds them
        nlp_cache.release()
    if best is None:
        return Candidate(tp, tp.design(gains=scored[chosen[0]].gains)), last_info
    if (best.feasible and search.get("pattern_iter") and not any(best is c for c in settled)
            and time.perf_counter() - t_all < search["time_budget_s"]):  # a restart from the best design
        say(progress, "  restart from the best design:")
        best = _polish(tp, screen, best, search, progress, step=RESTART_STEP, iters=search["pattern_iter"])
    if not best.final:  # the final verification: margins.py's default grid, simulate()
        best = Candidate(tp, best.pid)
    return best, last_info


def _refined_starts(tp: TuningProblem, screen: Screen, scored, chosen, first: Candidate, search: dict, t_all: float,
                    progress, nlp_cache: SearchNLPs, start_results: list
                    ) -> tuple[Candidate | None, SolverInfo, list[Candidate]]:
    """The chosen starts polished and refined, best first, then the settling oracle's probes of
    the starts left over (:func:`_probed`): (the best verified candidate or None, the last
    solve's info, the candidates a pattern search from :data:`RESTART_STEP` left unchanged)."""
    best: Candidate | None = None
    last_info = SolverInfo(False, "not run", "no NLP solved", 0, 0.0)
    settled: list[Candidate] = []  # candidates a pattern search from RESTART_STEP left unchanged (held: an
    # id would be given again to a candidate made after one is freed)
    moved = False  # whether an NLP has improved on its start
    for rank, i, c0, resume in _polished_starts(tp, screen, scored, chosen, first, search, progress):
        sp = scored[i]
        c0, worth = _worth_refining(c0, resume, best, moved, progress, f"start {rank + 1}/{len(chosen)} ({sp.label})")
        if not worth:
            continue
        if time.perf_counter() - t_all >= search["time_budget_s"]:
            if c0.better_than(best):  # the pattern search's design, verified, though no NLP refines it
                best = c0
            break
        # a start the pattern search has run from is near a local optimum of the exact
        # objective: its oracle solves start at the sharpest surrogate (see _oracle)
        sharp = c0.feasible and bool(search.get("pattern_iter"))
        cur, record, info = _refine(tp, screen, c0, sp, nlp_cache, search, t_all, progress, sharp)
        if cur is not c0 and cur.better_than(c0):  # the NLP moved it: search around its optimum too
            moved = True
            polished = _polish(tp, screen, cur, search, progress, step=RESTART_STEP)
            if polished is cur:  # the restart below would repeat this search exactly
                settled.append(cur)
            cur = polished
            record = replace(record, final=tp.values(cur.pid), objective=cur.value, feasible=cur.feasible)
        last_info = info or last_info
        start_results.append(record)
        if cur.better_than(best):
            best = cur
    if best is not None:
        best, last_info = _probed(tp, screen, scored, chosen, best, nlp_cache, start_results, search, t_all, progress,
                                  last_info)
    return best, last_info, settled


#: Further feasible screened starts the settling oracle is asked once (:func:`_probed`), at
#: most, and the misses in a row (no verified design sooner than the best, or no built NLP to
#: ask) that end the probes.
PROBE_STARTS = 8
PROBE_MISSES = 2


def _probed(tp: TuningProblem, screen: Screen, scored, chosen, best: Candidate, nlp_cache: dict, start_results: list,
            search: dict, t_all: float, progress, info: SolverInfo) -> tuple[Candidate, SolverInfo]:
    """The best design after the settling oracle has been asked, at one sample before the
    best verified design's settling index, from further feasible screened starts (diverse,
    best first; up to :data:`PROBE_STARTS`, :data:`PROBE_MISSES` misses in a row end it, and
    the first that settles sooner than the best is refined like a chosen start).

    A start's own settling time says little of where the NLP from it ends: the settling time
    is piecewise constant, a step wherever an oscillation peak of the tail leaves the band,
    and starts far behind the best may lie in a faster basin (a long dead time with a one-sided
    drive: a filtered derivative that keeps the drive off its limits settles sooner than the
    designs that kick it onto them, which the fastest starts are).  The oracle's answer at the
    best index is the test that matters: one smooth solve of an NLP already built (a start
    whose crossovers no built NLP tracks is passed over, a miss), at most ``max_solves`` in all."""
    if not (tp.exact_settling and best.feasible and search.get("max_solves")):
        return best, info
    k_best = best.settling_index(tp)
    order = sorted(range(len(scored)), key=lambda i: scored[i].value)
    pool = [i for i in order if scored[i].feasible and math.isfinite(scored[i].value) and i not in chosen]
    picks = [i for i in _diverse(list(chosen) + pool, scored, tp, len(chosen) + PROBE_STARTS) if i not in chosen]
    misses, asked = 0, []
    for i in picks[:min(PROBE_STARTS, search["max_solves"])]:
        if k_best <= 1 or misses >= PROBE_MISSES or time.perf_counter() - t_all >= search["time_budget_s"]:
            break
        t_s, sp = time.perf_counter(), scored[i]
        pid0 = tp.design(gains=sp.gains)
        nlp = _probe_nlp(tp, pid0, k_best, nlp_cache, screen)
        if nlp is None:  # a build would cost more than the probe: passed over, a miss
            misses += 1
            continue
        s = nlp.solve(tp.scale(pid0), K=k_best - 1, mu=ORACLE_MU[0] * _mu_scale(tp),
                      max_iter=search.get("nlp_max_iter") or 30, method=search["nlp_solver"])
        info = s.info
        _ok, quick = screen.score(tp.gains(s.xs), check=False)
        c = Candidate(tp, tp.design(s.xs), FAST_GRID, screen) if quick < best.value else None
        asked.append(f"{quick:.4g}" + ("" if c is None or c.feasible else " (fails verification)"))
        if c is None or not c.feasible:
            misses += 1
            c_sp = Candidate(tp, pid0, FAST_GRID, screen)  # the start as verified (the screen's memo)
            start_results.append(StartResult(sp.label, sp.gains, c_sp.value, c_sp.feasible, tp.values(pid0), c_sp.value,
                                             c_sp.feasible, 1, time.perf_counter() - t_s, (s.info.status,)))
            continue
        say(progress, f"  settling oracle at K={k_best - 1} from start {sp.label}: {sp.value:.4g} -> "
                       f"{c.value:.4g}; refined")
        cur, record, new_info = _refine(tp, screen, c, sp, nlp_cache, search, t_all, progress, True, probed=True)
        info = new_info or info
        cur = _polish(tp, screen, cur, search, progress, step=RESTART_STEP)
        start_results.append(replace(record, start_objective=sp.value, final=tp.values(cur.pid), objective=cur.value,
                                     feasible=cur.feasible, solves=record.solves + 1,
                                     time_s=time.perf_counter() - t_s, statuses=(s.info.status,) + record.statuses))
        if cur.better_than(best):
            best = cur
        return best, info
    if asked:
        say(progress, f"  settling oracle at K={k_best - 1} from {len(asked)} further starts: exact "
                       + ", ".join(asked) + ": none verified sooner")
    elif misses:
        say(progress, f"  settling oracle at K={k_best - 1}: {misses} further starts passed over (no built NLP "
                       "tracks their crossovers)")
    return best, info


def _probe_nlp(tp: TuningProblem, pid: PID, K_ref: int, nlp_cache: dict, screen: Screen | None = None) -> LoopNLP | None:
    """The NLP of a probe from ``pid`` (:func:`_probed`): a built one with the same crossovers'
    plants and horizons at least those of ``K_ref`` (an NLP over longer horizons holds the
    envelope from ``K`` to a later sample: a valid oracle at a smaller ``K``; the shortest such
    is taken), on its own frequency grid (the probe's design is verified exactly, so the grid of
    another design's Ms, Mt and noise rows serves); None when none is built.  The crossovers are
    those of ``screen``'s margins of ``pid`` when given (its memo: a screened start's are known)."""
    fs = _freq_set(tp, pid, screen if getattr(screen, "tp", None) is tp else None)
    need = _horizons(tp, min(K_ref, max(sc.n for sc in tp.scenarios)))
    want = fs.structure_key(False)[:2]
    fits = [(sum(hz), i, nlp) for i, ((fkey, hz, _cuts), nlp) in enumerate(nlp_cache.items())
            if fkey[:2] == want and all(h >= w for h, w in zip(hz, need))]
    if not fits:
        return None
    nlp = min(fits, key=lambda t: t[:2])[2]
    return nlp.started_at(replace(fs, grid=nlp.freq.grid))


def _worth_refining(c0: Candidate, resume, best: Candidate | None, moved: bool, progress,
                    label: str) -> tuple[Candidate, bool]:
    """(the start to refine, whether to refine it) for a start ``c0`` whose pattern search
    ran (``resume`` None) or was stopped after the probe (``resume()`` finishes it).

    A start whose exact objective is not below the best verified design's is not refined: a
    local NLP from there would have to overtake that design from behind.  But when no NLP
    has improved on its start yet (``moved`` false: a solver failure, say), a stopped start
    is finished and refined even when it only ties with the best design.  A stopped start
    that is refined is finished first."""
    if best is None or not best.feasible or c0.value < best.value:
        return (c0 if resume is None else resume()), True
    if resume is not None and not moved:
        c0 = resume()
        if c0.value <= best.value:
            say(progress, f"{label} refined: no NLP has improved on a start yet")
            return c0, True
    say(progress, f"{label} not refined: objective {c0.value:.4g} >= best verified {best.value:.4g}")
    return c0, False


def _polished_starts(tp: TuningProblem, screen: Screen, scored, chosen, first: Candidate, search: dict, progress):
    """(rank, index, candidate, resume) of the chosen starts, each feasible one moved by the
    pattern search first, best first (an infeasible start only where no start is feasible).

    The searches race: each runs :data:`PROBE_ITER` iterations, then only those within
    :data:`PROBE_GAP` of the leading one run on to ``pattern_iter``; the candidate of one
    stopped after the probe is where the probe ended, and its ``resume()`` finishes its
    search (the candidate from there); ``resume`` is None for the others."""
    starts = []
    any_feasible = any(x.feasible for x in scored)
    for rank, i in enumerate(chosen):
        sp = scored[i]
        c0 = first if rank == 0 else Candidate(tp, tp.design(gains=sp.gains), FAST_GRID, screen)
        if not c0.feasible and not sp.feasible and any_feasible:
            continue  # feasible starts exist: spend the budget on them
        say(progress, f"start {rank + 1}/{len(chosen)} ({sp.label}): objective {c0.value:.4g}, "
                       f"{'feasible' if c0.feasible else 'infeasible'}")
        starts.append((rank, i, c0))
    iters = search.get("pattern_iter") or 0
    runs = {rank: PatternSearch(screen, tp.values(c0.pid), floors=search.get("floors"), seed=search.get("seed", 0))
            .advance(min(PROBE_ITER, iters)) for rank, _i, c0 in starts if c0.feasible and iters}
    stopped = set()
    if runs:
        lead = min(ps.best for ps in runs.values())
        for rank, ps in sorted(runs.items(), key=lambda t: t[1].best):
            if ps.best <= lead + PROBE_GAP * abs(lead):
                ps.advance(iters - ps.iterations)
            else:
                stopped.add(rank)
                say(progress, f"  start {rank + 1}: pattern search stopped after {ps.iterations} iterations at "
                               f"{ps.best:.4g}, more than {100 * PROBE_GAP:g} % behind the leading start's {lead:.4g}")

    def polished(rank, c0):
        return _polished(tp, screen, c0, runs[rank].result(), progress, f"start {rank + 1}: ") if rank in runs else c0

    def resume(rank, c0):
        def finish():
            ps = runs[rank]
            ps.advance(iters - ps.iterations)
            return polished(rank, c0)
        return finish

    out = [(rank, i, polished(rank, c0), resume(rank, c0) if rank in stopped else None) for rank, i, c0 in starts]
    return sorted(out, key=lambda t: (not t[2].feasible, t[2].violation if not t[2].feasible else t[2].value))


#: Iterations of every chosen start's pattern search before the starts are compared.
PROBE_ITER = 6
#: After the probe, a start's pattern search runs on only when its score is within this
#: fraction of the leading start's: the others would have to overtake it from behind (if
#: no NLP improves on the leader, they are finished and refined after all: ``_worth_refining``).
PROBE_GAP = 0.01

#: First step of the pattern search restarted from the best design of a space (in the log of
#: the gains): on a rugged settling landscape a search that has shrunk its step below the
#: width of a narrow basin nearby finds it when restarted with a step a little wider.
RESTART_STEP = 0.2


def _polish(tp: TuningProblem, screen: Screen, cand: Candidate, search: dict, progress, step: float = 0.7,
            iters: int | None = None) -> Candidate:
    """The pattern search of :mod:`eapopt.tuning.polish` from a feasible candidate (first
    step ``step`` in the log of the gains; ``iters`` iterations, by default ``pattern_iter``
    from a start and a quarter of it after the NLP); the better of the two, verified as the
    search verifies."""
    if not cand.feasible or not search.get("pattern_iter"):
        return cand
    if iters is None:
        iters = search["pattern_iter"] if step >= 0.5 else max(1, search["pattern_iter"] // 4)
    pr = pattern_search(screen, tp.values(cand.pid), max_iter=iters, step=step, floors=search.get("floors"),
                        seed=search.get("seed", 0))
    return _polished(tp, screen, cand, pr, progress)


def _polished(tp: TuningProblem, screen: Screen, cand: Candidate, pr: PatternResult, progress,
              label: str = "") -> Candidate:
    """The better of ``cand`` and where a pattern search from it ended, verified as the search verifies."""
    if not pr.value < cand.value:
        say(progress, f"  {label}pattern search: no better design in {pr.iterations} iterations "
                       f"({pr.evaluations} scored)")
        return cand
    new = Candidate(tp, tp.design(gains=pr.gains), FAST_GRID, screen)
    say(progress, f"  {label}pattern search: {cand.value:.4g} -> {new.value:.4g} in {pr.iterations} iterations "
                   f"({pr.evaluations} scored){'' if new.feasible else ' (fails verification)'}")
    return new if new.better_than(cand) else cand


#: Feasible starts closer than this (root-sum-square of the free variables' log ratios) to
#: a better one already chosen are not chosen: they would lead the local searches to the
#: same place.
MIN_START_DISTANCE = 0.5


def _diverse(feasible: list[int], scored, tp: TuningProblem, n: int) -> list[int]:
    """Up to ``n`` of ``feasible`` (indices, best first), each at least
    :data:`MIN_START_DISTANCE` from the ones chosen before it."""
    def logs(i):  # Ka left out: starts that differ only in it mostly end in the same place
        g = scored[i].gains
        return np.array([math.log(max(g[k], 1e-300)) for k in tp.free if k != "Ka"])

    out: list[int] = []
    for i in feasible:
        if len(out) >= n:
            break
        if all(np.sqrt(np.sum((logs(i) - logs(j)) ** 2)) >= MIN_START_DISTANCE for j in out):
            out.append(i)
    return out


def _choose_starts(tp: TuningProblem, screen: Screen, scored, n_starts: int, progress) -> list[int]:
    """Indices of the starts to refine: the best ``n_starts`` screened ones and the first
    point (the paper design when it applies); when none is feasible, the least infeasible of the fastest few."""
    order = sorted(range(len(scored)), key=lambda i: (not scored[i].feasible, scored[i].value))
    chosen = _diverse([i for i in order if scored[i].feasible], scored, tp, max(1, n_starts)) or order[:1]
    if not any(p.feasible for p in scored):
        # the fastest infeasible point is usually far from feasibility
        pool = list(dict.fromkeys([0] + [i for i in order if math.isfinite(scored[i].value)][: 4 * max(1, n_starts)]))
        viol = {i: Candidate(tp, tp.design(gains=scored[i].gains), FAST_GRID, screen).violation for i in pool}
        chosen = sorted(pool, key=lambda i: (viol[i], scored[i].value))[: max(1, n_starts)]
        say(progress, "no screened start meets the constraints; refining the least infeasible: "
                       + ", ".join(f"{scored[i].label} (violation {viol[i]:.3g})" for i in chosen))
    if 0 not in chosen:
        chosen.append(0)
    return chosen


#: Rounds of one start's refinement, at most: a round after one whose best solution violates the
#: phase margin (the crossovers tracked again) or a grid constraint between grid points
#: (:func:`grid_cuts`).
REFINE_ROUNDS = 3


def _refine(tp: TuningProblem, screen: Screen, c0: Candidate, sp, nlp_cache: dict, search: dict, t_all: float,
            progress, sharp: bool = False, probed: bool = False):
    """NLP refinement of one start, with cutting-plane rounds on the crossovers and on the grid
    (:func:`grid_cuts`; ``sharp``: the settling oracle starts at its sharpest surrogate,
    :func:`_oracle`; ``probed``: the start is a probe's design, verified exactly, so its rounds
    before any grid cut solve on a built NLP tracking the same crossovers' plants, started at
    the design's crossovers, on that NLP's grid, as the probe did, :func:`_probe_nlp`; a round
    after a grid cut, or with no such NLP built, builds one as :func:`_loop_nlp` does).

    Returns (best verified candidate, its StartResult, the last solve's SolverInfo or None)."""
    t_s = time.perf_counter()
    cur, solves, statuses, info = c0, 0, [], None
    cuts: list[float] = []
    for _round in range(REFINE_ROUNDS):
        K_ref = cur.settling_index(tp) if tp.exact_settling else 1250
        nlp = (_probe_nlp(tp, cur.pid, K_ref, nlp_cache, screen) if probed and not cuts and tp.exact_settling else None) \
            or _loop_nlp(tp, cur, c0, K_ref, nlp_cache, progress, cuts, screen if getattr(screen, "tp", None) is tp else None)
        rejected: list[Candidate] = []
        new, info, ns, sts = _run(tp, nlp, cur, screen, progress, t_all, search["time_budget_s"],
                                  search["max_solves"] - solves, search["nlp_solver"], search["nlp_max_iter"], sharp,
                                  rejected, loosest=search.get("loosest_first", False))
        statuses += sts
        solves += ns
        violated_pm = any((not c.ok) and c.key == "pm_deg" for c in new.checks)
        # the peaks of the solutions better than the best design that a grid constraint rejects (a
        # grid row at such a peak is a valid cut whatever else the solution fails)
        peaks = [r for r in rejected if r.value < min(new.value, cur.value) and violated_peaks(tp, r)]
        new_cuts = list(dict.fromkeys(t for r in peaks for t in grid_cuts(tp, r) if t not in cuts))
        cuts += new_cuts
        moved = new.better_than(cur)
        cur = new if moved else cur
        # unmoved and with no new cut, the next round would rebuild the same crossovers and grid
        # and repeat these solves exactly
        if not ((violated_pm and moved) or new_cuts) or time.perf_counter() - t_all > search["time_budget_s"] \
                or solves >= search["max_solves"] or _round == REFINE_ROUNDS - 1:
            break
        if new_cuts:
            hz = sorted({f"{t / (2 * math.pi * tp.base.Ts):.4g}" for r in peaks for t in violated_peaks(tp, r)})
            say(progress, f"  grid cut at {', '.join(hz)} Hz: a verified peak above its limit between grid points")
    record = StartResult(sp.label, sp.gains, c0.value, c0.feasible, tp.values(cur.pid), cur.value, cur.feasible,
                         solves, time.perf_counter() - t_s, tuple(statuses))
    return cur, record, info


def _loop_nlp(tp: TuningProblem, cur: Candidate, c0: Candidate, K_ref: int, nlp_cache: SearchNLPs, progress,
              cuts: Sequence[float] = (), screen: Screen | None = None) -> LoopNLP:
    """The NLP of a refinement now at ``cur`` (its crossovers; horizons for settling index
    ``K_ref``; a smooth objective scaled by the start ``c0``'s value; the grid cut at ``cuts``,
    :func:`grid_cuts`), from ``nlp_cache`` when built."""
    fs = _freq_set(tp, cur.pid, screen, cuts=cuts)
    K_ref = min(K_ref, max(sc.n for sc in tp.scenarios))
    # a settling NLP's expressions depend on the crossovers' plants, not on where they start:
    # one build serves every start with the same ones (a smooth one is scaled by its start)
    fkey = fs.structure_key(LoopNLP.uses_grid(tp)) if tp.exact_settling else fs.key()
    key = (fkey, tuple(_horizons(tp, K_ref)), tuple(round(t, 9) for t in cuts))
    nlp = nlp_cache.get_or_take(key)
    if nlp is not None and tp.exact_settling:
        return nlp.started_at(fs)
    if nlp is None:
        nlp = LoopNLP(tp, fs, mode="settling" if tp.exact_settling else "objective",
                      horizons=_horizons(tp, K_ref),
                      # normalise by the start's value; an objective at 0 (e.g. no
                      # overshoot) would make the scaled NLP degenerate: use 1 then
                      f_scale=abs(c0.value) if math.isfinite(c0.value) and abs(c0.value) > 1e-6 else 1.0,
                      max_iter=60, load_eps=_load_eps(c0))
        nlp_cache[key] = nlp
        say(progress, f"  NLP built ({nlp.n_rows} constraints) in {nlp.build_s:.2f} s")
    return nlp


def _load_eps(cand: Candidate) -> float | None:
    """A thousandth of the smallest peak deviation after a load step of ``cand`` (the
    smoothing of ``|e|`` in the iae-load NLP), or None without a load scenario."""
    peaks = [m.peak_deviation for pv in cand.pvs for ms in pv.metrics for m in ms if hasattr(m, "peak_deviation")]
    peaks = [p for p in peaks if math.isfinite(p) and p > 0]
    return 1e-3 * min(peaks) if peaks else None


#: The smallest settling index at which the physical-limit LP, or a screened design
#: (:func:`_record_witnesses`), found an input that settles, per plant, scenario and band: an input that can settle by that index can settle by a
#: later one, so the LP is not solved again there.  (The LPs are cut a fixed number of
#: samples after their index, so this is not a theorem about the cut LPs; skipping one can
#: only cost a certificate, never produce a false one: a certificate needs a proven
#: infeasible LP.)
_SETTLES_BY: dict = {}


def _settles_by_key(tp: TuningProblem, js: int) -> tuple:
    """The key of :data:`_SETTLES_BY` for scenario ``js`` on the nominal plant."""
    plant, sc = tp.plants[0], tp.scenarios[js]
    return (plant.A, plant.B, plant.nk, repr(sc.scenario), sc.Ts, tp.band, repr(tp.segments(js)))


#: Screened designs, fastest first, whose closed-loop input is tried as a witness.
WITNESS_POINTS = 8


def _record_witnesses(tp: TuningProblem, screen: Screen, scored) -> None:
    """Enter in :data:`_SETTLES_BY` the settling index, on the nominal plant over the whole
    record, of the :data:`WITNESS_POINTS` fastest screened designs (whatever their margins).

    A design's saturated input lies within the drive limits, and the plant driven by it
    settles when the loop does: it is an input of the physical-limit LP's kind that settles by
    that index, so the LP need not be solved at that index or later (it could only find
    such an input).  A certificate needs an infeasible LP, which no design can contradict:
    this removes only LPs that could not certify."""
    from eapopt.loop.metrics import settling_indices

    if not tp.exact_settling:
        return
    fast = sorted((p for p in scored if math.isfinite(p.value)), key=lambda p: p.value)[:WITNESS_POINTS]
    for js, sc in enumerate(tp.scenarios):
        key, segs = _settles_by_key(tp, js), tp.segments(js)
        for p in fast:
            y = screen._simulate(p.gains, 0, js)[0]
            if not np.all(np.isfinite(y)):
                continue
            idx = [int(settling_indices(sc.r[k0:k1] - y[k0:k1], half)[0]) for k0, k1, half in segs]
            if idx and min(idx) >= 0:
                _SETTLES_BY[key] = min(_SETTLES_BY.get(key, 10 ** 12), max(idx))
    while len(_SETTLES_BY) > 256:
        _SETTLES_BY.pop(next(iter(_SETTLES_BY)))


#: The cuts of the certificate's LP (samples kept after the settling index), tried in turn
#: until one is proven infeasible: a shorter cut has fewer constraints, so its infeasibility is
#: a proof for every longer one, and it is solved several times faster.
CERTIFY_TAILS = (50, 500)


def _certifiable(tp: TuningProblem) -> bool:
    """Whether a settling time can be certified: the worst over the scenarios and the plants (the
    physical-limit LP bounds one scenario on the nominal plant)."""
    return not ((len(tp.scenarios) > 1 and tp.aggregate != "worst")
                or (len(tp.plants) > 1 and tp.robust_aggregate != "worst"))


def certify_optimal(tp: TuningProblem, cand: Candidate) -> str:
    """Why no design can beat ``cand`` (a sentence), or "" when that is not proven.

    For the settling objective, with worst-case aggregation: if no input sequence at all
    (the LP of :func:`eapopt.tuning.limits.settling_possible`, on the nominal plant) holds
    the scenario that sets ``cand``'s value within the band one sample sooner, no
    controller can settle sooner, and ``cand`` is optimal.
    """
    if not tp.exact_settling or not cand.feasible or not math.isfinite(cand.value) or not _certifiable(tp):
        return ""
    from eapopt.tuning.limits import settling_possible

    per_sc = per_scenario_values(tp, cand.pvs[0])
    if max(per_sc) < cand.value - 1e-12:
        return ""  # the worst case is on another plant: the nominal LP says nothing about it
    js = int(np.argmax(per_sc))
    sc = tp.scenarios[js]
    k = cand.settling_index(tp)
    plant, segs = tp.plants[0], tp.segments(js)
    key = _settles_by_key(tp, js)
    if k - 1 >= _SETTLES_BY.get(key, 10 ** 12):
        return ""  # an input is known to settle by an earlier index: it settles by k - 1 too
    # the LP cut CERTIFY_TAILS[0] samples after k - 1 first: fewer rows, and infeasible it proves
    # the longer one infeasible too; only the last (the longest) cut's other verdicts are used
    for tail in CERTIFY_TAILS:
        verdict = settling_possible(plant, sc, tp.band, k - 1, tail=tail, segments=segs)
        if verdict is False:
            break
    if verdict:
        _SETTLES_BY[key] = min(_SETTLES_BY.get(key, 10 ** 12), k - 1)
        if len(_SETTLES_BY) > 256:
            _SETTLES_BY.pop(next(iter(_SETTLES_BY)))
    if verdict is not False:
        return ""
    lo, hi = (sc.u_min, sc.u_max) if tp.direction == 1 else (-sc.u_max, -sc.u_min)
    u0 = float(tp.plants[0].offsets[0])  # the operating point: the limits as the problem file states them
    u_unit = tp.plants[0].units[0]
    return (f"no input within [{lo + u0:g}, {hi + u0:g}]{suffix(u_unit)}{' absolute' if u0 else ''} settles "
            f"{sc.name!r} on the nominal plant "
            f"before {cand.value:.4g} s (the physical-limit LP at {(k - 1) * tp.base.Ts:.4g} s is proven infeasible)")


def _run(tp, nlp: LoopNLP, cur: Candidate, screen: Screen, progress, t0, budget, max_solves,
         method: str = "slsqp", max_iter: int | None = None, sharp: bool = False, rejected: list | None = None,
         loosest: bool = False):
    """Settling: bisection on K.  Others: one solve.  Every solution verified and found
    infeasible is appended to ``rejected`` (when given).

    ``sharp`` (a start the pattern search has moved): each oracle solves with the sharpest
    surrogate only, from the best verified design; if that fails at the first ``K``, the
    oracle at that ``K`` is rerun with the whole continuation, and so are the later ones.
    ``loosest`` (the one start of a contained structure without a feasible screened start,
    :func:`_contained_starts`): from an infeasible start the first ``K`` is the record's last
    sample, the loosest envelope (feasibility first), instead of a quarter of the record.
    Returns (best verified, last info, solves, every solve's status)."""
    if not tp.exact_settling:
        return _run_smooth(tp, nlp, cur, screen, progress, method, max_iter, rejected, max_solves)
    best = cur
    info = SolverInfo(False, "not run", "", 0, 0.0)
    solves = 0
    statuses: list[str] = []
    n_max = max(sc.n for sc in tp.scenarios) - 1
    hi = best.settling_index(tp) if best.feasible else None
    if hi is not None and hi <= 0:
        return best, info, solves, statuses  # settled at the step itself: nothing to gain
    lo, step = 0, 0
    K = min(hi - 1, n_max) if hi is not None else (n_max if loosest else n_max // 4)
    levels = ORACLE_MU[-1:] if sharp and best.feasible else ORACLE_MU
    first = True
    while solves < max_solves and time.perf_counter() - t0 < budget:
        best, c, k_c, infos = _oracle(tp, nlp, best, screen, K, max_solves - solves, method, max_iter, progress,
                                      levels, rejected)
        if first and len(levels) < len(ORACLE_MU) and not (c is not None and c.feasible and k_c <= K) \
                and solves + len(infos) < max_solves:
            levels = ORACLE_MU  # the sharp surrogate alone did not settle by the first K: continuation
            more = _oracle(tp, nlp, best, screen, K, max_solves - solves - len(infos), method, max_iter, progress,
                           levels, rejected)
            best, c, k_c, infos = more[0], more[1], more[2], infos + more[3]
        first = False
        solves += len(infos)
        statuses += [i.status for i in infos]
        info = infos[-1]
        lo, hi = _bracket(tp, best, c, k_c, K, lo, hi)
        K, step = _next_K(lo, hi, K, n_max, c, k_c, step)
        if K is None:
            break
    return best, info, solves, statuses


def _run_smooth(tp, nlp: LoopNLP, best: Candidate, screen: Screen, progress, method: str, max_iter,
                rejected: list | None = None, max_solves: int = len(SMOOTH_MU)):
    """A smooth objective: one solve with a smooth saturation, one with a sharper one, each
    from the best verified point so far (the infeasible solutions appended to ``rejected``), at
    most ``max_solves`` (at least one)."""
    info = SolverInfo(False, "not run", "", 0, 0.0)
    statuses: list[str] = []
    for mu in [m * _mu_scale(tp) for m in SMOOTH_MU][:max(1, int(max_solves))]:
        s = nlp.solve(tp.scale(best.pid), mu=mu, max_iter=max_iter or 80, method=method)
        info = s.info
        statuses.append(info.status)
        c = Candidate(tp, tp.design(s.xs), FAST_GRID, screen)
        say(progress, f"  NLP mu={mu:g}: {s.info.message} ({s.info.iterations} it, "
                       f"{s.info.time_s:.2f} s) -> verified {c.value:.5g}"
                       f"{'' if c.feasible else ' (fails verification)'}")
        if not c.feasible and rejected is not None:
            rejected.append(c)
        if c.better_than(best):
            best = c
    return best, info, len(statuses), statuses


def _oracle(tp, nlp: LoopNLP, best: Candidate, screen: Screen, K: int, max_solves: int, method: str, max_iter,
            progress, levels=ORACLE_MU, rejected: list | None = None):
    """The settling oracle at ``K``: continuation towards the exact clip over the smoothing
    ``levels`` (a point that meets the envelope on the smooth loop but not on the exact one
    is re-solved, warm, with a sharper surrogate) until a verified point settles by ``K``,
    a solve fails, or ``max_solves`` (>= 1) solves; the candidates checked and found
    infeasible are appended to ``rejected``.  Returns (best verified, the last candidate
    checked or None, its settling index, the SolverInfo of every solve)."""
    x0 = tp.scale(best.pid)
    c, k_c, infos = None, math.inf, []
    for mu in (m * _mu_scale(tp) for m in levels):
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
            if not c.feasible and rejected is not None:
                rejected.append(c)
            if c.better_than(best):
                best = c
        say(progress, f"  settling oracle K={K} ({K * tp.base.Ts:.3f} s, mu={mu:g}): {s.info.message} -> "
                       f"exact {quick:.4f} s {note}")
        if (c is not None and c.feasible and k_c <= K) or not s.info.success or s.gamma > 1.0 + 1e-6:
            break  # settled by K; or the solve failed, or its smooth loop does not meet the envelope either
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


def _next_K(lo: int, hi: int | None, K: int, n_max: int, c, k_c, step: int) -> tuple[int | None, int]:
    """The next settling index to ask the oracle about (None to stop), and the descent step.

    Until the first failure the oracle descends from the best verified index ``hi`` by a
    step that starts at ``hi / 40`` and doubles after each success; then it bisects."""
    if hi is None:
        if (c is not None and not c.feasible and k_c <= K) or K >= n_max:
            return None, step  # settled but infeasible (a later K cannot help; the cutting planes may), or no K left
        return min(2 * K, n_max), step
    if hi - lo <= max(1, int(BISECTION_RTOL * hi)):
        return None, step
    if lo == 0:  # descent until the first failure, then bisection
        step = max(1, hi // 40) if step == 0 else 2 * step
        return max(1, hi - step), step
    return (lo + hi) // 2, step




#: How many of the first screen's best points (finite value, necessary frequency
#: conditions met) span the box of the second screen, and by what factor it is widened.
ZOOM_POINTS = 16
ZOOM_WIDEN = 3.0
#: The share of the second screen's points drawn around the feasible ones (exact margins
#: checked) when at least two are known; the rest go to the box of the fastest points.
ZOOM_FEASIBLE_SHARE = 0.5
#: The widening of the box around the feasible points (a decade at both ends).
ZOOM_FEASIBLE_WIDEN = 10.0


def _zoom_box(tp: TuningProblem, ranked, floors, widen: float = ZOOM_WIDEN) -> list[tuple[float, float] | None]:
    """Each free variable's log range over ``ranked`` (widened by ``widen`` at both
    ends, within the bounds); a variable at 0 in all of them spans its floor to its upper
    bound (a filter or derivative the points did not use may still pay), or stays at 0
    without a floor."""
    box = []
    for k in tp.free:
        vals = np.array([p.gains[k] for p in ranked])
        pos = vals[vals > 0]
        lo_b, hi_b = tp.bounds[k]
        if pos.size == 0:
            fl = (floors or {}).get(k, 0.0)
            box.append((math.log(fl), math.log(hi_b)) if 0 < fl < hi_b else None)
            continue
        lo = max(float(pos.min()) / widen, lo_b, 1e-300)
        hi = max(min(float(pos.max()) * widen, hi_b), lo)
        box.append((math.log(lo), math.log(hi)))
    return box


def _box_points(tp: TuningProblem, box, centre: dict, n: int, seed: int, label: str) -> list[tuple[str, dict]]:
    from scipy.stats import qmc

    if n <= 0:
        return []
    X = qmc.Sobol(len(tp.free), seed=seed).random_base2(int(math.ceil(math.log2(max(n, 2)))))[:n]
    out = []
    for j, x in enumerate(X):
        g = dict(centre)
        for k, b, xi in zip(tp.free, box, x):
            g[k] = 0.0 if b is None else float(math.exp(b[0] + (b[1] - b[0]) * xi))
        out.append((f"{label} {j + 1}", g))
    return out


def zoom_points(tp: TuningProblem, scored, n: int, seed: int, floors=None) -> list[tuple[str, dict]]:
    """``n`` scrambled-Sobol points log-uniform over the box of the :data:`ZOOM_POINTS` best
    screened points (:func:`_zoom_box`) and, when a screened point is known feasible,
    :data:`ZOOM_FEASIBLE_SHARE` of them over the box of the best feasible ones (widened by
    :data:`ZOOM_FEASIBLE_WIDEN`).
    The first screen spreads its points over decades; the second concentrates them where the
    settling times are short, which is where narrow basins are found, and around the designs
    known to meet the constraints: on a lightly damped plant the fastest screened points
    mostly fail the margins, and the feasible region is a thin set of its own.
    ``floors``: where a variable at 0 in every ranked point starts (:func:`_zoom_box`)."""
    ranked = sorted((p for p in scored if math.isfinite(p.value) and p.prefilter), key=lambda p: p.value)[:ZOOM_POINTS]
    feas = sorted((p for p in scored if p.feasible and math.isfinite(p.value)), key=lambda p: p.value)[:ZOOM_POINTS]
    if n <= 0 or (len(ranked) < 2 and not feas):
        return []
    n_f = (int(round(ZOOM_FEASIBLE_SHARE * n)) if len(ranked) >= 2 else n) if feas else 0
    out = _box_points(tp, _zoom_box(tp, ranked, floors), ranked[0].gains, n - n_f, seed + 1, "zoom") \
        if len(ranked) >= 2 else []
    if n_f:
        out += _box_points(tp, _zoom_box(tp, feas, floors, ZOOM_FEASIBLE_WIDEN), feas[0].gains, n_f, seed + 2, "zoom-feasible")
    return out


#: The basin search's first population is centred on this many of the best feasible designs.
BASIN_CENTRES = 4


def _basin_points(screen: Screen, scored, search: dict) -> list[ScreenedPoint]:
    """The designs :func:`eapopt.tuning.basin.basin_search` finds from the feasible screened
    ones (exact margins checked), scored over the whole record: two populations, one centred
    on the :data:`BASIN_CENTRES` best with every trial pulled towards the best member (it
    refines the leading basin), one seeded with every feasible design, best first, up to half
    of it, with the trials pulled towards the best fifth (a dense screen's best designs lie in
    one basin; the others hold the rest, and this population keeps searching from them)."""
    from eapopt.tuning.basin import PBEST_SHARE, basin_search

    feas = sorted((p for p in scored if p.feasible and math.isfinite(p.value)), key=lambda p: p.value)
    if not feas:
        return []
    gains = [p.gains for p in feas]
    found, seen = [], set()
    for centres, share in ((gains[:BASIN_CENTRES], 0.0), (gains, PBEST_SHARE)):
        for _label, g in basin_search(screen, centres, search.get("floors"), seed=search.get("seed", 0),
                                      pbest_share=share):
            key = screen.design_key(g)
            if key not in seen:
                seen.add(key)
                found.append((f"basin {len(found) + 1}", g))
    out = []
    for label, g in found:
        _ok, v = screen.score(g, check=False)
        out.append(ScreenedPoint(label, g, math.isfinite(v), float(v)))
    return out


def _contained_starts(tp: TuningProblem, scored, chosen: list[int], container: str, progress) -> list[int]:
    """The starts to refine in a space that the next stage's space ``container`` contains
    ("" when none follows): when no screened start is feasible, only the least infeasible
    one (``chosen[0]``), whose NLP then looks for feasibility first (``loosest`` in :func:`_run`).

    There the NLP must first find the feasible region from outside it, and the larger space,
    screened again with its own starts, holds every design this one could reach; each further
    infeasible start would cost a full bisection of solves for a design the larger stage
    can match.  The stage still reports what it found: no verified design in the solves made."""
    if not container or len(chosen) <= 1 or any(p.feasible for p in scored):
        return chosen
    say(progress, f"[{tp.structure or 'bounds'}] no screened start is feasible and the {container} space contains "
                   f"this one: only the least infeasible start is refined, not the other {len(chosen) - 1}")
    return chosen[:1]


@dataclass(frozen=True)
class SpaceResult:
    """What :func:`search_space` found in one decision space."""

    best: Candidate
    starts: tuple
    optimality: str
    solves: int
    screened: int
    info: SolverInfo


#: The points screened first (the paper, given and classical starts lead the list): when the
#: best of them is proven optimal, the rest are not screened.
FIRST_STAGE = 64


def _witnessed_sooner(tp: TuningProblem, value: float) -> bool:
    """Whether an input is known (:data:`_SETTLES_BY`) to settle every scenario one sample
    before ``value``: then no design settling at ``value`` can be certified optimal."""
    if not math.isfinite(value):
        return True
    k = int(round(value / tp.base.Ts))
    return all(k - 1 >= _SETTLES_BY.get(_settles_by_key(tp, js), 10 ** 12) for js in range(len(tp.scenarios)))


def _first_stage(tp: TuningProblem, screen: Screen, points, n_starts: int, t_all: float, progress) -> SpaceResult | None:
    """The search over the first :data:`FIRST_STAGE` points alone, when its best feasible start
    is certified optimal (:func:`certify_optimal`) and passes the final verification: no point
    screened later, nor any refinement, could settle sooner.  None otherwise (the whole search runs)."""
    if not tp.exact_settling or len(points) <= FIRST_STAGE or not _certifiable(tp):
        return None
    scored = screen_points(screen, points[:FIRST_STAGE], 1)  # its best feasible start is all it needs
    if not any(p.feasible for p in scored):
        return None
    chosen = _choose_starts(tp, screen, scored, n_starts, progress)
    _record_witnesses(tp, screen, scored)
    if _witnessed_sooner(tp, scored[chosen[0]].value):
        return None
    first = Candidate(tp, tp.design(gains=scored[chosen[0]].gains), FAST_GRID, screen)
    optimality = certify_optimal(tp, first)
    final = Candidate(tp, first.pid) if optimality else None
    if final is None or not final.feasible or final.value > first.value:
        return None
    first = final
    say(progress, f"[{tp.structure or 'bounds'}] screened the first {len(scored)} of {len(points)} starts in "
                   f"{time.perf_counter() - t_all:.2f} s; {sum(p.feasible for p in scored)} checked feasible; "
                   f"the best is proven optimal: the others are not screened")
    records: list = []
    best, info = _search(tp, screen, scored, chosen, first, optimality, records, {}, t_all, progress)
    return SpaceResult(best, tuple(records), optimality, 0, len(scored), info)


def search_space(tp: TuningProblem, points, search: dict, t_all: float, progress) -> SpaceResult:
    """Screen ``points`` (labelled gains), certify or refine the best, verified.

    ``search`` holds ``n_starts``, ``max_solves`` (per start), ``time_budget_s``,
    ``nlp_solver`` and ``nlp_max_iter``, and optionally ``contained``: the structure of the
    next stage when its space contains this one (:func:`_contained_starts`).  For a settling time the first
    :data:`FIRST_STAGE` points are screened alone first (:func:`_first_stage`): a start
    there that attains the physical limit ends the search, proven optimal.
    """
    screen = Screen(tp)
    n_starts = search["n_starts"]
    early = _first_stage(tp, screen, points, n_starts, t_all, progress)
    if early is not None:
        return early
    n_zoom = sobol_count(search.get("n_zoom", 0), len(tp.free))
    # more feasible ones than refined, a choice; as many per screened point in a larger screen
    n_check = 2 * n_starts * max(1, round(n_zoom / max(1, search.get("n_zoom", 0))))
    scored = screen_points(screen, points, n_check)
    chosen = _choose_starts(tp, screen, scored, n_starts, progress)
    first = Candidate(tp, tp.design(gains=scored[chosen[0]].gains), FAST_GRID, screen)
    _record_witnesses(tp, screen, scored)
    optimality = certify_optimal(tp, first)
    zoom = [] if optimality else zoom_points(tp, scored, n_zoom, search.get("seed", 0), search.get("floors"))
    if zoom:  # a second, concentrated screen where the first found its best points
        scored = scored + screen_points(screen, zoom, n_check)
        chosen = _choose_starts(tp, screen, scored, n_starts, progress)
        first = Candidate(tp, tp.design(gains=scored[chosen[0]].gains), FAST_GRID, screen)
        _record_witnesses(tp, screen, scored)
        optimality = certify_optimal(tp, first)
    basin = [] if optimality or not has_light_mode(tp) else _basin_points(screen, scored, search)
    if basin:
        scored = scored + basin
        chosen = _choose_starts(tp, screen, scored, n_starts, progress)
        first = Candidate(tp, tp.design(gains=scored[chosen[0]].gains), FAST_GRID, screen)
        optimality = certify_optimal(tp, first)
        say(progress, f"[{tp.structure or 'bounds'}] light plant modes: the basin search found "
                       + ", ".join(f"{p.value:.4g}" for p in basin))
    say(progress, f"[{tp.structure or 'bounds'}] screened {len(scored)} starts in {time.perf_counter() - t_all:.2f} s; "
                   f"{sum(p.feasible for p in scored)} checked feasible")
    if optimality:  # the final verification now: if it failed, the search would go on
        first = Candidate(tp, first.pid)
        optimality = optimality if first.feasible else ""
    n_chosen = len(chosen)
    chosen = _contained_starts(tp, scored, chosen, search.get("contained", ""), progress)
    if len(chosen) < n_chosen:  # the one start looks for feasibility first: the loosest envelope
        search = search | {"loosest_first": True}
    records: list = []
    best, info = _search(tp, screen, scored, chosen, first, optimality, records, search, t_all, progress)
    if not optimality and best.feasible and best.value < first.value:
        optimality = certify_optimal(tp, best)
    elif optimality and not (best.feasible and best.value <= first.value):
        optimality = ""
    return SpaceResult(best, tuple(records), optimality, sum(r.solves for r in records), len(scored), info)
