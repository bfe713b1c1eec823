"""The pattern search run in pieces, the race of the chosen starts, and the settling oracle
started at its sharpest surrogate from a pattern-search optimum (with the continuation as
its fallback).

The plant is a first-order lag with two samples of dead time, of our own, with a short
scenario so that the tests stay fast."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from eapopt._util.casadi_backend import SolverInfo
from eapopt.models.polynomial import PolynomialModel, save_model
from eapopt.problem.problem_file import problem_from_dict
from eapopt.tuning import make_tuning_problem


def _tp(tmp_path):
    a = math.exp(-0.1)  # 1/(s + 1) by zero-order hold at Ts = 0.1 s, then two samples of dead time
    m = PolynomialModel("arx", 0.1, A=(1.0, -a), B=(1.0 - a,), nk=3, name="lag")
    path = tmp_path / "lag.json"
    save_model(m, path)
    d = {"name": "lag", "plant": {"path": str(path)}, "controller": {"Ts": 0.1, "u_min": -1.5, "u_max": 1.5},
         "constraints": {"pm_deg": 50.0},
         "bounds": {"Kp": [0.0, 250.0], "Ki": [0.0, 2500.0], "Kd": [0.0, 250.0], "Ka": [0.0, 40.0]},
         "tuning": {"objective": "settling", "scenarios": ["step"]},
         "scenarios": [{"name": "step", "kind": "step", "size": 1.2, "duration_s": 10.0}]}
    return make_tuning_problem(problem_from_dict(d, where="lag"), structure="pi")


def _feasible_starts(tp, screen, n):
    """``n`` starts that meet the constraints and settle: a classical design, then the same
    with its gains scaled down (sluggish starts, far from the optimum)."""
    from eapopt.tuning.starts import classical_points

    g0 = next(g for _lab, g in classical_points(tp) if screen.score(g)[0] and math.isfinite(screen.score(g)[1]))
    out = []
    for f in (1.0, 0.6, 0.35, 0.2):
        g = dict(g0) | {"Kp": f * g0["Kp"], "Ki": f * g0["Ki"]}
        ok, v = screen.score(g)
        if ok and math.isfinite(v):
            out.append(g)
    assert len(out) >= n
    return out[:n]


def test_pattern_search_in_pieces_is_the_same_search(tmp_path):
    """Advancing a search 3 iterations and then the rest gives exactly the search run at once
    (same design, value, iterations and neighbours scored); it stops when its step falls
    below MIN_STEP."""
    from eapopt.tuning.polish import MIN_STEP, PatternSearch, pattern_search
    from eapopt.tuning.screen import Screen

    tp = _tp(tmp_path)
    sc = Screen(tp)
    start = _feasible_starts(tp, sc, 3)[-1]  # a sluggish start: the search has work to do
    whole = pattern_search(sc, start, max_iter=12)
    ps = PatternSearch(sc, start).advance(3)
    assert ps.iterations == 3 and not ps.converged
    pieces = ps.advance(9).result()
    assert pieces == whole and whole.value < sc.score(start)[1]
    assert whole.iterations == 12 or ps.converged and ps.step < MIN_STEP


def test_the_race_searches_on_only_from_the_leading_start(tmp_path, monkeypatch):
    """Of three feasible starts, each is searched PROBE_ITER iterations; those more than
    PROBE_GAP behind the leader keep their probe's design, the leader (and any start within
    PROBE_GAP of it) gets the whole pattern_iter search -- the same as pattern_search run alone."""
    from eapopt.tuning import search as S
    from eapopt.tuning.polish import PatternSearch, pattern_search
    from eapopt.tuning.screen import FAST_GRID, Screen, ScreenedPoint
    from eapopt.tuning.search import PROBE_GAP, Candidate, _polished_starts

    PROBE_ITER = 2
    monkeypatch.setattr(S, "PROBE_ITER", PROBE_ITER)  # a short probe: the starts are still apart after it
    tp = _tp(tmp_path)
    sc = Screen(tp)
    starts = _feasible_starts(tp, sc, 3)
    scored = [ScreenedPoint(f"s{j}", g, True, sc.score(g)[1]) for j, g in enumerate(starts)]
    first = Candidate(tp, tp.design(gains=starts[0]), FAST_GRID, sc)
    search = {"pattern_iter": 8, "seed": 0}
    out = _polished_starts(tp, sc, scored, [0, 1, 2], first, search, None)
    assert sorted(r for r, _i, _c, _res in out) == [0, 1, 2]
    probes = [PatternSearch(sc, tp.values(tp.design(gains=g))).advance(PROBE_ITER) for g in starts]
    lead = min(p.best for p in probes)
    behind = [p.best > lead + PROBE_GAP * abs(lead) for p in probes]
    assert any(behind) and not all(behind)
    whole = {}
    for rank, _i, cand, resume in out:
        g0 = tp.values(tp.design(gains=starts[rank]))
        whole[rank] = pattern_search(sc, g0, max_iter=8)
        expect = probes[rank].result() if behind[rank] else whole[rank]
        c0 = Candidate(tp, tp.design(gains=starts[rank]), FAST_GRID, sc)
        want = expect.gains if expect.value < c0.value else g0
        got = tp.values(cand.pid)
        assert all(got[k] == pytest.approx(want[k], rel=1e-12) for k in tp.free)
        assert (resume is not None) == behind[rank]
    values = [c.value for _r, _i, c, _res in out]
    assert values == sorted(values)  # best first
    for rank, _i, _cand, resume in out:  # a stopped search, resumed, ends where the whole search does
        if resume is not None:
            got, want = tp.values(resume().pid), whole[rank].gains
            assert all(got[k] == pytest.approx(want[k], rel=1e-12) for k in tp.free)


def test_which_starts_are_refined():
    """A start not below the best verified design is not refined, unless it was stopped after
    the probe and no NLP has improved on a start yet: then it is finished and refined when it
    ties or beats; a stopped start that is refined is finished first."""
    from types import SimpleNamespace as NS

    from eapopt.tuning.search import _worth_refining

    best = NS(value=1.0, feasible=True)
    finished = NS(value=1.0, feasible=True)
    calls = []

    def resume():
        calls.append(1)
        return finished

    probe = NS(value=1.2, feasible=True)
    assert _worth_refining(probe, None, best, False, None, "s") == (probe, False)
    assert _worth_refining(probe, resume, best, True, None, "s") == (probe, False) and not calls
    assert _worth_refining(probe, resume, best, False, None, "s") == (finished, True) and calls == [1]
    finished.value = 1.1
    assert _worth_refining(probe, resume, best, False, None, "s") == (finished, False)
    assert _worth_refining(probe, resume, None, True, None, "s") == (finished, True)  # nothing to beat yet
    assert _worth_refining(NS(value=0.9, feasible=True), None, best, True, None, "s")[1]


class _StubNLP:
    """An oracle NLP that returns its start unchanged, succeeding on the smooth loop: no
    design it gives settles sooner, so every oracle runs its levels through."""

    def __init__(self):
        self.calls = []

    def solve(self, x0, K=None, mu=None, max_iter=None, method=None):
        self.calls.append((K, mu, max_iter, method))

        class S:
            xs = np.asarray(x0, float)
            info = SolverInfo(True, "ok", "stub", 1, 0.0)
            gamma = 1.0

        return S()


@pytest.mark.parametrize("sharp", [False, True])
def test_the_sharp_oracle_falls_back_to_the_continuation_at_the_first_K(tmp_path, sharp):
    """From a feasible design the oracle asks for one sample sooner; with ``sharp`` it solves at
    the sharpest surrogate first and, when that does not settle by K, reruns the whole
    continuation at the same K; without, the continuation alone.  Nothing better is found,
    so the best design is the start and the bisection stops."""
    from eapopt.tuning.screen import FAST_GRID, Screen
    from eapopt.tuning.search import ORACLE_MU, Candidate, _mu_scale, _run

    tp = _tp(tmp_path)
    sc = Screen(tp)
    c0 = Candidate(tp, tp.design(gains=_feasible_starts(tp, sc, 1)[0]), FAST_GRID, sc)
    assert c0.feasible
    nlp = _StubNLP()
    best, _info, solves, _st = _run(tp, nlp, c0, sc, None, time.perf_counter(), math.inf, 8, sharp=sharp)
    levels = [m * _mu_scale(tp) for m in ORACLE_MU]
    assert [mu for _K, mu, _n, _m in nlp.calls] == ([levels[-1]] + levels if sharp else levels)
    assert {K for K, _mu, _n, _m in nlp.calls} == {c0.settling_index(tp) - 1}  # all at the first K
    assert solves == len(nlp.calls) and best is c0


def test_the_prefilter_only_on_improving_neighbours_keeps_every_improving_score(tmp_path):
    """A pattern's scores with the frequency prefilter put only to the rows below a threshold:
    below it, the same as prefiltering every row first (inf where the prefilter rejects one);
    at or above it, whatever they are, never below it.  So the search takes the same moves."""
    from eapopt.tuning.polish import _neighbours, _scores
    from eapopt.tuning.screen import Screen, frequency_prefilter
    from eapopt.tuning.tuning_problem import VARIABLES

    tp = _tp(tmp_path)
    screen = Screen(tp)
    centre = _feasible_starts(tp, screen, 1)[0]
    rows = _neighbours(tp, tp.clipped(centre), 1.5, {k: 1e-3 * tp.bounds[k][1] for k in tp.free},
                       rng=np.random.default_rng(0))
    G = np.array([[g[k] for k in VARIABLES] for g in rows])
    keep = frequency_prefilter(tp, G)
    ref = np.where(keep, screen.batch_values(G, short=True, tiebreak=True), math.inf)
    assert 0 < keep.sum() < keep.size  # the step is wide enough for the prefilter to reject some
    sim = screen.batch_values(G, short=True, tiebreak=True)
    below = float(np.median(ref[np.isfinite(ref)]))
    assert np.any(~keep & (sim < below))  # a rejected row would otherwise have passed for improving
    got = _scores(screen, rows, True, below=below)
    low = ref < below
    assert low.any() and np.array_equal(got[low], ref[low])
    assert np.all(got[~low] >= below)
    assert np.array_equal(_scores(screen, rows, True), ref)  # without a threshold: every finite row filtered


def test_a_spent_time_budget_keeps_what_the_pattern_searches_found(tmp_path):
    """With the wall-time budget spent when the race is over, no NLP runs; the design returned
    is still the best verified one the race found (the first start's pattern-search optimum,
    well below the sluggish start itself), not the start as screened."""
    from eapopt.tuning.screen import FAST_GRID, Screen, ScreenedPoint
    from eapopt.tuning.search import Candidate, _polished_starts, _search

    tp = _tp(tmp_path)
    sc = Screen(tp)
    starts = _feasible_starts(tp, sc, 3)[::-1]  # the most sluggish first
    scored = [ScreenedPoint(f"s{j}", g, True, sc.score(g)[1]) for j, g in enumerate(starts)]
    first = Candidate(tp, tp.design(gains=starts[0]), FAST_GRID, sc)
    search = {"pattern_iter": 8, "seed": 0, "time_budget_s": 1e-9, "max_solves": 4, "nlp_solver": "ipopt",
              "nlp_max_iter": 50}
    race = _polished_starts(tp, sc, scored, [0, 1, 2], first, search, None)
    found = min(c.value for _r, _i, c, _res in race if c.feasible)
    assert found < first.value
    records = []
    best, _info = _search(tp, sc, scored, [0, 1, 2], first, "", records, search, time.perf_counter(), None)
    assert best.feasible and records == []  # no NLP ran
    assert best.value <= found + 1e-12


def test_the_restart_is_skipped_only_for_a_design_it_would_repeat(monkeypatch):
    """The restart from the best design is skipped when that design is one a pattern search from
    the restart's step has already left unchanged; it is told by the object, not by ``id``, which
    Python gives again to an object made after one is freed (here every object shares one id, as a
    freed candidate's and a later one's do)."""
    from dataclasses import dataclass
    from types import SimpleNamespace as NS

    from eapopt.tuning import search as S

    class Cand:
        def __init__(self, value):
            self.value, self.feasible, self.violation, self.final, self.pid = value, True, 0.0, True, value

        def better_than(self, other):
            return other is None or self.value < other.value - 1e-12

    @dataclass(frozen=True)
    class Record:
        final: object = None
        objective: float = math.nan
        feasible: bool = False

    a, b = Cand(3.0), Cand(2.9)
    a2, b2, b3 = Cand(2.95), Cand(2.5), Cand(2.4)  # a2: its search leaves it; b2's search finds b3
    refined = {id(a): a2, id(b): b2}
    polished = {id(a2): a2, id(b2): b3}
    restarts = []

    def polish(_tp, _screen, cand, _search, _progress, step=0.7, iters=None):
        del step
        if iters is not None:
            restarts.append(cand.value)
            return cand
        return polished[id(cand)]

    monkeypatch.setattr(S, "_polished_starts", lambda *_args: [(0, 0, a, None), (1, 1, b, None)])
    monkeypatch.setattr(S, "_refine", lambda _tp, _screen, c0, *_args: (refined[id(c0)], Record(), None))
    monkeypatch.setattr(S, "_polish", polish)
    search = {"pattern_iter": 8, "time_budget_s": math.inf}
    tp = NS(values=lambda pid: {"Kp": pid}, exact_settling=False)  # no oracle probes (a settling time has them)
    scored = [NS(label="s0"), NS(label="s1")]
    monkeypatch.setattr(S, "id", lambda _obj: 0, raising=False)  # every candidate at one address
    best, _info = S._search(tp, None, scored, [0, 1], a, "", [], search, time.perf_counter(), None)
    assert best is b3 and restarts == [2.4]  # b3 was never searched from the restart's step
