"""A derivative-free local search on the exact objective: batched pattern search.

The settling time is piecewise constant in the gains: a gradient method sees plateaus, and
the settling oracle (the NLP of :mod:`eapopt.tuning.nlp`) is a local solver that can stall on
a constraint or a smoothing artefact.  :func:`pattern_search` moves a design by the exact
objective itself, each iteration scoring a whole pattern of neighbours at once on the exact
CasADi simulation (:meth:`Screen.batch_values`):

* the neighbours multiply each free variable by ``exp(+-step)`` (coordinate moves), and
  every pair together (every combination, up to three variables: diagonal moves, along
  which a design slides on an active constraint or a ridge), and set each to its lower bound; a variable at 0 jumps to its
  floor (and to 10, 100 and 1000 times it); after a move, the same move once and twice again
  (Hooke and Jeeves' pattern move); and :data:`RANDOM_MOVES` random directions of the same
  length (seeded), for the cells of a rugged settling landscape that lie off these axes;
* a settling time is scored with the tie-breaker of ``batch_values(tiebreak=True)`` (the
  violation of the last sample outside the band), so that on a plateau the search moves
  towards settling one sample sooner;
* the batched necessary frequency conditions (:func:`frequency_prefilter`) drop the
  improving neighbours that certainly fail (put to them only: it costs more than the
  simulations of the others); of the rest, in order, the first that passes the exact
  margins (``margins.py``) is taken (at most :data:`MARGIN_CHECKS` are checked);
* the step grows by half after a move and halves otherwise; the search stops below
  :data:`MIN_STEP` or after ``max_iter`` iterations (a count: deterministic).

Every point it returns is re-verified by the caller like any other candidate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations, product
from typing import Mapping

import numpy as np

from eapopt.tuning.screen import Screen, frequency_prefilter
from eapopt.tuning.tuning_problem import VARIABLES

__all__ = ["PatternResult", "PatternSearch", "pattern_search", "MIN_STEP", "MARGIN_CHECKS"]

#: The search stops when its step (in the log of the gains) falls below this.
MIN_STEP = 0.01
#: Exact margin checks per iteration, at most (the improving neighbours, best first).
MARGIN_CHECKS = 3
#: A variable at 0 is also tried at its floor times 10 to these powers.
LIFT_DECADES = (1, 2, 3)
#: Random directions scored each iteration besides the pattern (seeded: deterministic).
RANDOM_MOVES = 16


@dataclass(frozen=True)
class PatternResult:
    """Where the pattern search ended: gains (every variable), exact value, tie-broken
    score, iterations and neighbours scored."""

    gains: dict
    value: float
    score: float
    iterations: int
    evaluations: int


def _moves(free: list[str]) -> list[dict[str, float]]:
    """Signed unit moves: every combination of every variable for three or fewer (a ridge
    along which several gains rise together can be followed), of up to two for more."""
    moves: list[dict[str, float]] = []
    for r in range(1, (len(free) if len(free) <= 3 else 2) + 1):
        for ks in combinations(free, r):
            for signs in product((1.0, -1.0), repeat=r):
                moves.append(dict(zip(ks, signs)))
    return moves


def _neighbours(tp, centre: Mapping[str, float], step: float, floors: Mapping[str, float],
                last: Mapping[str, float] | None = None, rng=None) -> list[dict]:
    free = list(tp.free)
    moves = _moves(free)
    if rng is not None:  # random directions: the rugged settling landscape has cells off the axes
        for d in rng.normal(size=(RANDOM_MOVES, len(free))):
            moves.append(dict(zip(free, d / max(float(np.max(np.abs(d))), 1e-300))))
    out = []
    for mult in (1.0, 2.0) if last else ():  # Hooke and Jeeves' pattern move: the last move, again
        out.append({k: (v * math.exp(mult * last[k]) if k in last and v > 0 else v) for k, v in centre.items()})
    for mv in moves:
        g = dict(centre)
        for k, sgn in mv.items():
            v = g[k]
            g[k] = v * math.exp(sgn * step) if v > 0 else (floors.get(k, 0.0) if sgn > 0.5 else v)
        out.append(g)
    for k in free:
        if centre[k] > tp.bounds[k][0]:  # the lower bound itself (e.g. Ka = 0, Kd = 0)
            out.append(dict(centre) | {k: tp.bounds[k][0]})
        elif centre[k] <= 0 < floors.get(k, 0.0):  # from 0: up from the floor by decades
            out += [dict(centre) | {k: floors[k] * 10.0 ** j} for j in LIFT_DECADES]
    clipped = []
    for g in out:
        for k in free:
            lo, hi = tp.bounds[k]
            g[k] = float(min(max(g[k], lo), hi))
        if any(g[k] != centre[k] for k in free):
            clipped.append(g)
    return clipped


def _scores(screen: Screen, rows: list[dict], short: bool, below: float | None = None,
            prefilter: bool = True) -> np.ndarray:
    """Scores of ``rows`` (inf where the frequency prefilter rejects one).

    With ``below``, only the rows scoring below it are put to the prefilter (it costs more
    per row than a simulation, and of a pattern only the improving neighbours are used);
    the others keep their simulated scores, all ``>= below``.  ``prefilter=False``: the rows
    have passed it already (the prefilter does not depend on the horizon)."""
    tp = screen.tp
    G = np.array([[g[k] for k in VARIABLES] for g in rows])
    out = np.asarray(screen.batch_values(G, short=short, tiebreak=tp.exact_settling), float).copy()
    if prefilter:
        ask = np.isfinite(out) if below is None else out < below
        if ask.any():
            idx = np.flatnonzero(ask)
            out[idx[~frequency_prefilter(tp, G[idx])]] = math.inf
    return out


class PatternSearch:
    """The pattern search of the module docstring from ``start``, run a number of iterations
    at a time (:meth:`advance`): several searches can be interleaved, and one that falls
    behind the others need not be finished.  :func:`pattern_search` runs one to its end.

    Parameters
    ----------
    screen : Screen
        The exact scoring of the decision space.
    start : mapping
        The starting gains (the missing ones at the problem's values).
    step : float
        The first step, in the log of the gains.
    floors : mapping, optional
        Where a variable at 0 jumps (default a thousandth of its upper bound).
    seed : int
        The seed of the random directions.

    Attributes
    ----------
    screen : Screen
        As given.
    centre : dict
        The best design so far (every variable).
    best : float
        Its score over the whole record (tie-broken for a settling time).
    step : float
        The current step.
    iterations : int
        Iterations run so far.
    evaluations : int
        Neighbours scored so far.
    """

    def __init__(self, screen: Screen, start: Mapping[str, float], *, step: float = 0.7,
                 floors: Mapping[str, float] | None = None, seed: int = 0):
        tp = screen.tp
        self.screen = screen
        self.centre = tp.clipped({k: float(start[k]) for k in start if k in VARIABLES})
        self._floors = {k: 1e-3 * tp.bounds[k][1] for k in tp.free} | {k: v for k, v in (floors or {}).items() if v > 0}
        self._short = tp.exact_settling  # a truncated sum would misrank a smooth objective
        ok = bool(frequency_prefilter(tp, np.array([[self.centre[k] for k in VARIABLES]]))[0])
        self._best_short, self.best = (float(_scores(screen, [self.centre], h, prefilter=False)[0]) if ok
                                       else math.inf for h in (self._short, False))
        self.step = step
        self.iterations = self.evaluations = 0
        self._last = None
        self._rng = np.random.default_rng(seed)

    @property
    def converged(self) -> bool:
        """Whether the step has fallen below :data:`MIN_STEP` (the search is over)."""
        return self.step < MIN_STEP

    def advance(self, n: int) -> "PatternSearch":
        """Run up to ``n`` more iterations (fewer when the step falls below :data:`MIN_STEP`)."""
        tp, screen = self.screen.tp, self.screen
        for _ in range(max(0, n)):
            if self.converged:
                break
            self.iterations += 1
            trials = _neighbours(tp, self.centre, self.step, self._floors, self._last, self._rng)
            vals = _scores(screen, trials, self._short, below=self._best_short - 1e-15)
            self.evaluations += len(trials)
            moved = False
            for n_checked, i in enumerate(np.argsort(vals, kind="stable")):
                if n_checked >= MARGIN_CHECKS or not vals[i] < self._best_short - 1e-15:
                    break
                full = float(_scores(screen, [trials[i]], False, prefilter=False)[0])
                if full < self.best - 1e-15 and screen.margins_ok(trials[i]):
                    self._last = {k: math.log(trials[i][k] / self.centre[k]) for k in tp.free
                                  if self.centre[k] > 0 and trials[i][k] > 0 and trials[i][k] != self.centre[k]}
                    self.centre, self.best, self._best_short, moved = trials[i], full, float(vals[i]), True
                    break
            self.step = min(1.5 * self.step, 1.0) if moved else 0.5 * self.step
            self._last = self._last if moved else None
        return self

    def result(self) -> PatternResult:
        """Where the search stands: the best design so far and its exact value."""
        _ok, value = self.screen.score(self.centre, check=False)
        return PatternResult(self.centre, float(value), self.best, self.iterations, self.evaluations)


def pattern_search(screen: Screen, start: Mapping[str, float], *, max_iter: int = 40, step: float = 0.7,
                   floors: Mapping[str, float] | None = None, seed: int = 0) -> PatternResult:
    """The pattern search of the module docstring from ``start`` (gains; the missing ones at
    the problem's values), run to its end: ``max_iter`` iterations or a step below
    :data:`MIN_STEP`.  ``floors``: where a variable at 0 jumps (default a thousandth of
    its upper bound).

    For a settling time the neighbours are scored over the screening horizon
    (:func:`eapopt.tuning.screen.screen_horizon`: a single-step scenario's first quarter); the one taken is scored
    over the whole record first, and must be better there too (a design can leave the band
    after the horizon).  A smooth objective is scored over the whole record."""
    return PatternSearch(screen, start, step=step, floors=floors, seed=seed).advance(max_iter).result()
