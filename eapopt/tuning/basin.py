"""A batched evolutionary search for the best basin around the known feasible designs.

On a lightly damped plant the designs that meet a phase margin form a thin set: every
resonance adds gain crossovers whose margins hold only in narrow ranges of the gains, and
the fastest basins (a derivative with the right filter, say) are a few in a thousand of a
box around a feasible design.  Neither a log-spaced screen nor a local search from one
design finds them reliably.  :func:`basin_search` runs a differential evolution
(:func:`evolve`: current-to-pbest/1, binomial crossover, seeded: deterministic) over the log
of the gains in a box around the given feasible designs, every generation scored as one batch:

* the population holds the given designs (up to half of it, best first) and points drawn
  uniformly in the box; each trial is pulled towards a member drawn from the best
  ``pbest_share`` of the population: the best alone (current-to-best/1) refines the leading
  basin, the best fifth (:data:`PBEST_SHARE`) keeps searching from the others -- a dense
  screen's best designs often lie in one basin, and a pull towards the best alone draws every
  trial into it;
* the necessary frequency conditions (:func:`eapopt.tuning.screen.frequency_prefilter`,
  with no phase tolerance: the interpolated margin at every grid crossover must hold) drop
  a trial first, then the exact objective over the whole record
  (:meth:`eapopt.tuning.screen.Screen.batch_values`, the settling tie-breaker included)
  ranks it; a trial replaces its parent when it scores no worse.  For a settling time a
  trial goes through neither when a prefix of the record (a power of two of samples past
  every parent's settling time, at most half the record) already shows it outside the band
  after its parent has settled: it cannot replace its parent, and the evolution is the same;
* the box spans a decade beyond the designs at both ends for each free variable; a
  variable one of them does not have (at 0: a filter or derivative the smaller structure did
  not tune; or a filter below a tenth of a sample, no filter) spans its floor to its upper
  bound whatever the others hold; and the box grows over the best design's tied set along
  each variable (:func:`_tied_box`), so that it does not depend on where a tie-break left a
  variable without effect;
* at the end the best distinct members are checked on the exact margins (``margins.py``);
  the ones that pass are returned as starts for the local stages.

Every design it returns is re-verified by the caller like any other start.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from eapopt.tuning.screen import Screen, frequency_prefilter
from eapopt.tuning.tuning_problem import VARIABLES

__all__ = ["basin_search", "evolve", "BASIN_GENERATIONS", "BASIN_POP_PER_DIM", "BASIN_WIDEN", "PBEST_SHARE"]

#: Generations of the evolution (a count: the search is deterministic).
BASIN_GENERATIONS = 30
#: Population per free variable.
BASIN_POP_PER_DIM = 8
#: The box spans this factor beyond the given designs at both ends.
BASIN_WIDEN = 10.0
#: Differential weight and crossover rate.
F_WEIGHT, CROSSOVER = 0.6, 0.9
#: Points of the sweep along each free variable that finds the best centre's tied set.
N_TIE_SWEEP = 16
#: Each trial is pulled towards a member drawn from this best fraction of the population
#: (current-to-pbest/1), not towards the single best one.
PBEST_SHARE = 0.2
#: Members checked on the exact margins at the end, at most, and returned, at most.
N_CHECKED, N_RETURNED = 8, 3


def _floor(tp, k: str, floors: Mapping[str, float]) -> float:
    fl, hi_b = floors.get(k, 0.0), tp.bounds[k][1]
    return max(fl if 0 < fl < hi_b else 1e-4 * hi_b, tp.bounds[k][0])


def _box(tp, centres: Sequence[Mapping[str, float]], floors: Mapping[str, float]) -> np.ndarray:
    """(n_free, 2) log bounds of the evolution around ``centres`` (module docstring)."""
    out = []
    for k in tp.free:
        lo_b, hi_b = tp.bounds[k]
        fl = _floor(tp, k, floors)
        on = [float(c[k]) for c in centres if c[k] >= fl or (k != "Tf" and c[k] > 0)]
        los, his = [], []
        if on:
            los.append(max(min(on) / BASIN_WIDEN, lo_b, 1e-300))
            his.append(min(max(on) * BASIN_WIDEN, hi_b))
        if len(on) < len(centres):  # a centre without the variable: its whole range is open
            los.append(fl)
            his.append(hi_b)
        lo, hi = min(los), max(his)
        out.append((math.log(lo), math.log(max(hi, lo))))
    return np.array(out)


def _tied_box(screen: Screen, centre: Mapping[str, float], box: np.ndarray, floors: Mapping[str, float]) -> np.ndarray:
    """``box`` grown in each free variable over the designs that, moved from ``centre`` along
    that variable alone (:data:`N_TIE_SWEEP` points log-spaced from its floor to its upper
    bound), score no worse than it: ``centre``'s tied set.  On a plateau of the settling time
    a variable without effect there (the back-calculation gain of a loop whose drive never
    saturates) stands at whatever value a tie-break left, and the box must not depend on it."""
    tp = screen.tp
    free = list(tp.free)
    if N_TIE_SWEEP < 2:
        return box
    c = tp.clipped(centre)
    z0 = np.array([math.log(c[k]) if c[k] > 0 else box[j, 0] for j, k in enumerate(free)])
    grids = [np.linspace(min(box[j, 0], math.log(_floor(tp, k, floors))), math.log(tp.bounds[k][1]), N_TIE_SWEEP)
             for j, k in enumerate(free)]
    Z = np.repeat(z0[None, :], len(free) * N_TIE_SWEEP, axis=0)
    for j, g in enumerate(grids):
        Z[j * N_TIE_SWEEP:(j + 1) * N_TIE_SWEEP, j] = g
    G = _rows(tp, c, Z)
    v0 = _scores(screen, np.array([[c[k] for k in VARIABLES]]), tiebreak=False)[0]
    if not math.isfinite(v0):
        return box
    vals = _scores(screen, G, tiebreak=False, bound=np.full(G.shape[0], v0))  # only ties with v0 count
    out = box.copy()
    for j in range(len(free)):
        tied = Z[j * N_TIE_SWEEP:(j + 1) * N_TIE_SWEEP, j][vals[j * N_TIE_SWEEP:(j + 1) * N_TIE_SWEEP] <= v0]
        if tied.size:
            out[j] = (min(out[j, 0], tied.min()), max(out[j, 1], tied.max()))
    return out


def _rows(tp, base: Mapping[str, float], Z: np.ndarray) -> np.ndarray:
    G = np.tile([float(base[k]) for k in VARIABLES], (Z.shape[0], 1))
    for j, k in enumerate(tp.free):
        G[:, VARIABLES.index(k)] = np.exp(Z[:, j])
    return G


def _scores(screen: Screen, G: np.ndarray, tiebreak: bool = True, bound: np.ndarray | None = None) -> np.ndarray:
    """The evolution's scores of the rows of ``G``: the exact value over the whole record, inf
    where the frequency prefilter rejects a row.  With ``bound`` (per row: the value a trial
    must not exceed to be accepted) a row that a prefix of the record proves to settle later
    than its bound (:func:`_prefix`, :meth:`~eapopt.tuning.screen.Screen.settling_lower_bounds`)
    keeps that lower bound as its score, neither prefiltered nor simulated whole.  So every row
    at or below its bound scores as without one, and every other row above its bound."""
    tp = screen.tp
    m = G.shape[0]
    ask = np.ones(m, bool)
    out = np.full(m, math.inf)
    if bound is not None:
        bound = np.asarray(bound, float)
        H = _prefix(tp, bound)
        if H:
            idx = np.flatnonzero(np.isfinite(bound))
            lb = screen.settling_lower_bounds(G[idx], H, tiebreak=tiebreak)
            above = lb > bound[idx]
            out[idx[above]] = lb[above]
            ask[idx[above]] = False
    idx = np.flatnonzero(ask)
    if idx.size:
        idx = idx[frequency_prefilter(tp, G[idx], pm_tol_deg=0.0)]
    if idx.size:
        out[idx] = screen.batch_values(G[idx], short=False, tiebreak=tiebreak and tp.exact_settling)
    return out


#: A prefix is simulated first when it is at most this share of every scenario's record.
PREFIX_SHARE = 0.5


def _prefix(tp, bound: np.ndarray) -> int:
    """The samples of the prefix that can show a trial to settle later than its finite
    ``bound``: the smallest power of two past every bound (and every segment's start), or 0
    when that is not short against the records (:data:`PREFIX_SHARE`) or the objective is not
    an exact settling time."""
    fin = bound[np.isfinite(bound)]
    if not tp.exact_settling or not fin.size:
        return 0
    k0 = max((seg[0] for js in range(len(tp.scenarios)) for seg in tp.segments(js)), default=0)
    H = 1 << int(math.ceil(math.log2(k0 + float(fin.max()) / tp.base.Ts + 2.0)))
    return H if H <= PREFIX_SHARE * min(sc.n for sc in tp.scenarios) else 0


def evolve(score, Z: np.ndarray, box: np.ndarray, generations: int, rng: np.random.Generator,
           pbest_share: float = PBEST_SHARE, bounded: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The differential evolution of the module docstring: current-to-pbest/1, binomial
    crossover, trials reflected into ``box``, a trial replacing its parent when it scores no
    worse.

    Each trial is pulled towards a member drawn from the best ``pbest_share`` of the
    population, not towards the single best one: when the best members start in one basin
    (the best designs of a dense screen), a pull towards the best alone draws the whole
    population into that basin within a few generations, and a faster basin elsewhere in the
    box, held by a worse member, is never searched from.

    Parameters
    ----------
    score : callable
        Values of a batch (rows of ``Z``'s shape; lower is better, inf: rejected).
    Z : ndarray, shape (n_pop, n)
        The initial population (at least four members).
    box : ndarray, shape (n, 2)
        Lower and upper bounds of each coordinate.
    generations : int
        Generations of the evolution.
    rng : numpy.random.Generator
        The source of every random choice.
    pbest_share : float
        The best fraction of the population the pull draws from (at least one member; one:
        current-to-best/1).
    bounded : bool
        Whether ``score`` takes the parents' values as a second argument (None for the
        initial population): a trial it proves worse than its parent may then score anything
        above the parent's value (it is not accepted either way), so that it need not be
        evaluated exactly.

    Returns
    -------
    Z : ndarray
        The final population.
    values : ndarray
        Its scores.
    """
    Z = np.array(Z, float)
    lo, hi = box[:, 0], box[:, 1]
    n_pop, n = Z.shape
    vals = np.array(score(Z, None) if bounded else score(Z), float)
    n_best = max(1, int(round(pbest_share * n_pop)))
    for _gen in range(int(generations)):
        b = (np.full(n_pop, np.argmin(vals)) if n_best == 1
             else np.argsort(vals, kind="stable")[rng.integers(0, n_best, n_pop)])
        r = np.array([rng.choice(n_pop - 1, 2, replace=False) for _i in range(n_pop)])
        r += r >= np.arange(n_pop)[:, None]  # two distinct members other than the trial's own
        V = Z + F_WEIGHT * (Z[b] - Z) + F_WEIGHT * (Z[r[:, 0]] - Z[r[:, 1]])
        mask = rng.random(Z.shape) < CROSSOVER
        mask[np.arange(n_pop), rng.integers(0, n, n_pop)] = True
        T = np.where(mask, V, Z)
        T = np.where(T < lo, lo + (lo - T) % (hi - lo + 1e-300), T)  # reflected into the box
        T = np.where(T > hi, hi - (T - hi) % (hi - lo + 1e-300), T)
        tv = np.asarray(score(T, vals) if bounded else score(T), float)
        better = tv <= vals
        Z[better], vals[better] = T[better], tv[better]
    return Z, vals


def basin_search(screen: Screen, centres: Sequence[Mapping[str, float]], floors: Mapping[str, float] | None = None,
                 *, generations: int = BASIN_GENERATIONS, seed: int = 0,
                 pbest_share: float = PBEST_SHARE) -> list[tuple[str, dict]]:
    """The evolution of the module docstring around ``centres`` (feasible designs, gains of
    every variable; the first is the base of the fixed variables).

    Parameters
    ----------
    screen : Screen
        The exact screen of the decision space.
    centres : sequence of dict
        Feasible designs, best first (at least one): as many as half the population
        (:data:`BASIN_POP_PER_DIM` per free variable) seed it and span the box; the rest are
        not used.
    floors : dict, optional
        Where a variable at 0 in every centre starts (default a ten-thousandth of its
        upper bound; the filter Tf: a tenth of the sampling period).
    generations : int
        Generations of the evolution.
    seed : int
        Seed of the initial population and of the evolution.
    pbest_share : float
        The best fraction of the population each trial is pulled towards (:func:`evolve`).

    Returns
    -------
    list of (label, gains)
        Up to :data:`N_RETURNED` members, best first, that meet the exact margins.
    """
    tp = screen.tp
    free = list(tp.free)
    if not centres or not free:
        return []
    fl = dict(floors or {})
    if "Tf" in free:
        fl["Tf"] = min(0.1 * tp.base.Ts, tp.bounds["Tf"][1])
    n_pop = max(BASIN_POP_PER_DIM * len(free), 6)
    centres = list(centres)[: n_pop // 2]
    box = _tied_box(screen, centres[0], _box(tp, centres, fl), fl)
    lo, hi = box[:, 0], box[:, 1]
    rng = np.random.default_rng(seed)
    Z = lo + (hi - lo) * rng.random((n_pop, len(free)))
    for i, c in enumerate(centres):
        Z[i] = np.clip([math.log(c[k]) if c[k] > 0 else lo[j] for j, k in enumerate(free)], lo, hi)
    base = dict(centres[0])
    Z, vals = evolve(lambda X, bound: _scores(screen, _rows(tp, base, X), bound=bound), Z, box, generations, rng,
                     pbest_share, bounded=True)
    out: list[tuple[str, dict]] = []
    G = _rows(tp, base, Z)
    seen: list[np.ndarray] = []
    for n, i in enumerate(np.argsort(vals)):
        if n >= N_CHECKED or len(out) >= N_RETURNED or not math.isfinite(vals[i]):
            break
        if any(np.max(np.abs(Z[i] - s)) < 0.3 for s in seen):
            continue
        seen.append(Z[i])
        g = dict(zip(VARIABLES, (float(v) for v in G[i])))
        if screen.margins_ok(g):
            out.append((f"basin {len(out) + 1}", g))
    return out
