"""The settling oracle asked from further screened starts (``search._probed``): a start far
behind the best by its own settling time may lie in a faster basin, which one oracle solve
at the best index minus one finds.

The plant is a draw of the dead-time class (``tests/benchmarks/plant_classes.py``): a lag
with 28 samples of dead time, reverse-acting, with a one-sided drive.  The best design the
probes start from kicks the drive onto its limits (a short derivative filter); the faster
basin keeps the drive off them (a long filter)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest

from eapopt.loop.simulation import simulate
from eapopt.loop.stability_margins import margins
from eapopt.tuning import make_tuning_problem
from eapopt.tuning import search as S
from eapopt.tuning.nlp_store import SearchNLPs
from eapopt.tuning.screen import FAST_GRID, Screen, ScreenedPoint, screen_points

BENCH = Path(__file__).resolve().parent / "benchmarks"
sys.path.insert(0, str(BENCH))

import battery  # noqa: E402
import plant_classes  # noqa: E402

SEARCH = dict(n_starts=2, time_budget_s=1e9, max_solves=8, nlp_solver="slsqp", nlp_max_iter=None, pattern_iter=24,
              seed=0, floors=None)
#: A design that kicks the drive onto its limits (derivative filter Tf = 0.31 s, a third of Ts):
#: the local optimum the NLP reaches from the fastest screened starts of this draw.
KICK = {"Kp": 0.98769, "Ki": 0.057244, "Kd": 4.1493, "Ka": 0.0, "Tf": 0.31227}


def _setup():
    from eapopt.tuning.starts import classical_points

    cp = next(c for c in plant_classes.draws() if c.name == "dead-28-2")
    tp = make_tuning_problem(battery.problem(cp.plant), objective="settling", scenarios=["step"], structure="pidf")
    screen = Screen(tp)
    best = S.Candidate(tp, tp.design(gains=KICK), FAST_GRID, screen)
    assert best.feasible
    scored = [ScreenedPoint("kick", dict(KICK), True, best.value)]
    scored += screen_points(screen, classical_points(tp), 64)
    return cp, tp, screen, best, scored


def _settling_index(y, r, band):
    out = np.flatnonzero(np.abs(y - r) > band * abs(r))
    return int(out[-1]) + 1 if out.size else 0


@pytest.mark.slow
def test_the_oracle_from_a_start_far_behind_finds_the_faster_basin():
    cp, tp, screen, best, scored = _setup()
    cache = SearchNLPs()
    S._loop_nlp(tp, best, best, best.settling_index(tp), cache, None)
    records: list = []
    behind = [p.value for p in scored[1:] if p.feasible]
    assert behind and min(behind) > best.value  # every further start settles later than the kick by itself
    out, _info = S._probed(tp, screen, scored, [0], best, cache, records, SEARCH, time.perf_counter(), None, None)
    assert out.feasible and out.settling_index(tp) < best.settling_index(tp)
    assert records and records[-1].objective == out.value and records[-1].solves >= 2
    # checked again on the exact simulation and margins, on the real (reverse-acting) plant
    p, m = cp.plant, cp.plant.model()
    real = tp.real_design(out.pid)
    n = int(round(p.duration / p.Ts))
    sim = simulate(m, real, np.full(n, p.step))
    assert _settling_index(sim.y, p.step, tp.band) == out.settling_index(tp)
    assert np.all(sim.usat >= p.u_min - 1e-12) and np.all(sim.usat <= p.u_max + 1e-12)
    mg = margins(m, real)
    assert mg.closed_loop_stable and mg.phase_margin_deg >= p.pm_deg - 1e-3
    # the kick saturates the drive, the faster design does not
    kick = simulate(m, tp.real_design(best.pid), np.full(n, p.step))
    assert np.any(kick.usat >= p.u_max - 1e-12) and not np.any(sim.usat >= p.u_max - 1e-12)


def test_a_probed_design_is_refined_on_the_nlp_built_without_building_another():
    _cp, tp, screen, best, scored = _setup()
    assert S.LoopNLP.uses_grid(tp)  # the grid enters the NLP: another design's grid is another NLP
    cache = SearchNLPs()
    S._loop_nlp(tp, best, best, best.settling_index(tp), cache, None)
    built = next(iter(cache.values()))
    want = S._freq_set(tp, best.pid).structure_key(False)[:2]
    others = [S.Candidate(tp, tp.design(gains=p.gains), FAST_GRID, screen) for p in scored[1:] if p.feasible]
    # a verified design tracking the same crossovers' plants, whose own NLP would have another grid
    c0 = next(c for c in others if c.feasible and S._freq_set(tp, c.pid).structure_key(False)[:2] == want
              and not np.array_equal(S._freq_set(tp, c.pid).grid, built.freq.grid))
    assert S._probe_nlp(tp, c0.pid, c0.settling_index(tp), cache) is not None
    cur, record, _info = S._refine(tp, screen, c0, scored[1], cache, SEARCH, time.perf_counter(), None, True,
                                   probed=True)
    assert len(cache) == 1 and record.solves >= 1 and record.objective == cur.value
    assert cur.feasible and cur.value <= c0.value
    # not a probe's design: its first round builds the NLP of its own grid
    S._refine(tp, screen, c0, scored[1], cache, dict(SEARCH, max_solves=1), time.perf_counter(), None, True)
    assert len(cache) == 2


def test_a_probe_needs_a_built_nlp_and_misses_in_a_row_end_the_probes(monkeypatch):
    _cp, tp, screen, best, scored = _setup()
    examined = []
    freq_set = S._freq_set
    monkeypatch.setattr(S, "_freq_set", lambda tp, pid, *a: examined.append(pid) or freq_set(tp, pid, *a))
    records: list = []
    out, _info = S._probed(tp, screen, scored, [0], best, {}, records, SEARCH, time.perf_counter(), None, None)
    assert sum(p.feasible for p in scored[1:]) > S.PROBE_MISSES
    # no NLP built: each start is passed over, a miss, and the misses end it; nothing solved
    assert out is best and records == [] and len(examined) == S.PROBE_MISSES


def test_a_search_that_raises_gives_the_nlps_it_took_back_to_the_store(monkeypatch):
    """A solve that raises (CasADi failing to evaluate, an interrupt) ends the search, not the
    NLPs a first tune built: they are back in the store for the next search of the problem."""
    from eapopt.tuning.nlp_store import SETTLING_NLPS

    _cp, tp, screen, best, scored = _setup()
    SETTLING_NLPS.clear()
    SETTLING_NLPS.for_problem(tp)["kept"] = "an NLP a first tune built"
    monkeypatch.setattr(S, "_polished_starts", lambda *_a, **_k: iter([(0, 0, best, None)]))
    monkeypatch.setattr(S, "_worth_refining", lambda c0, *_a: (c0, True))

    def refine(_tp, _screen, _c0, _sp, nlp_cache, *_a, **_k):
        assert nlp_cache.get_or_take("kept") is not None and len(SETTLING_NLPS) == 0  # taken out
        raise RuntimeError("CasADi function failed to evaluate")

    monkeypatch.setattr(S, "_refine", refine)
    with pytest.raises(RuntimeError, match="failed to evaluate"):
        S._search(tp, screen, scored, [0], best, "", [], SEARCH, time.perf_counter(), None)
    assert SETTLING_NLPS.for_problem(tp).pop("kept") == "an NLP a first tune built"
    SETTLING_NLPS.clear()


def test_a_probe_solves_on_a_built_nlp_with_longer_horizons():
    """The refinement builds its NLP for the start's settling index, the probes ask one sample
    before the best index reached: on a long record (no horizon at the record's end) the built
    NLP's horizons are longer than the probe's, and it holds the envelope from K on, a valid
    oracle: the probe solves on it rather than passing the start over."""
    from types import SimpleNamespace

    from eapopt.problem.problem_file import default_problem_path, load_problem

    tp = make_tuning_problem(load_problem(default_problem_path("paper-robust")), objective="settling")
    fs = S._freq_set(tp, tp.base)
    fkey = fs.structure_key(S.LoopNLP.uses_grid(tp))

    class Built(SimpleNamespace):
        def started_at(self, f):
            return Built(**(vars(self) | {"freq": f}))

    k_start, k_best = 420, 388
    long_h, short_h = S._horizons(tp, k_start), S._horizons(tp, k_best)
    assert all(a > b for a, b in zip(long_h, short_h)) and max(long_h) < max(sc.n for sc in tp.scenarios)
    cache = {(fkey, tuple(long_h), ()): Built(freq=fs, name="long"),
             (fkey, tuple(S._horizons(tp, 600)), ()): Built(freq=fs, name="longer")}
    got = S._probe_nlp(tp, tp.base, k_best, cache)
    assert got is not None and got.name == "long"  # the shortest that holds the probe's horizons
    assert S._probe_nlp(tp, tp.base, 600 + 50, {(fkey, tuple(long_h), ()): Built(freq=fs)}) is None  # too short
