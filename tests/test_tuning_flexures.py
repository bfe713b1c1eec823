"""Tuning on lightly damped, non-collocated plants (two modes of opposite residues: a zero
outside the unit circle): the prefilter's grid at light modes, the basin search, and the
tuned settling time against stored differential-evolution references (slow).

The plants are ZOH-discretised two-mode transfer functions of our own (mode frequencies,
damping, gain and sign, sampling period all varied); every verdict is cross-checked on the
exact margins (``margins.py``) and the exact simulation."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from test_tuning_structures import _problem, _zoh

from eapopt.loop.stability_margins import margins
from eapopt.tuning import make_tuning_problem, tune
from eapopt.tuning.basin import basin_search
from eapopt.tuning.screen import Screen, frequency_prefilter, has_light_mode
from eapopt.tuning.search import Candidate
from eapopt.tuning.tuning_problem import VARIABLES

BENCH = Path(__file__).resolve().parent / "benchmarks"


def _two_mode(f1, f2, zeta, residue, gain, Ts):
    """``gain (w1^2/(s^2 + 2 zeta w1 s + w1^2) - residue w2^2/(s^2 + 2 zeta w2 s + w2^2))``."""
    w1, w2 = 2 * math.pi * f1, 2 * math.pi * f2
    m1, m2 = [1.0, 2 * zeta * w1, w1 ** 2], [1.0, 2 * zeta * w2, w2 ** 2]
    num = gain * np.polysub(np.polymul([w1 ** 2], m2), np.polymul([residue * w2 ** 2], m1))
    return _zoh(list(num), list(np.polymul(m1, m2)), Ts, name="two-mode")


FLEXURES = [  # (f1, f2, zeta, residue, gain, Ts): the modes, sign and rate varied
    (4.0, 21.0, 0.02, 0.2, 1.0, 0.004),
    (7.0, 33.0, 0.015, 0.15, -0.8, 0.002),
]


def _pidf_tp(tmp_path, case, step=1.0):
    m = _two_mode(*case)
    prob = _problem(tmp_path, m, u=(-2.0, 2.0), step=step, duration=6.0, pm=45.0,
                    bounds={"Tf": [0.0, 20 * m.Ts]})
    return make_tuning_problem(prob, structure="pidf"), prob


@pytest.mark.parametrize("case", FLEXURES)
def test_the_plants_are_non_minimum_phase_with_light_modes(tmp_path, case):
    tp, _ = _pidf_tp(tmp_path, case)
    m = tp.model
    assert np.max(np.abs(np.roots(m.B))) > 1.0
    assert has_light_mode(tp)
    lag = make_tuning_problem(_problem(tmp_path, _zoh([1.0], [0.5, 1.0], 0.01), name="lag"), structure="pi")
    assert not has_light_mode(lag)


@pytest.mark.parametrize("case", FLEXURES)
def test_prefilter_without_tolerance_agrees_with_exact_margins_near_the_modes(tmp_path, case):
    """Random PIDF designs around the modes: every design the exact margins accept passes the
    prefilter at its documented tolerance, and the prefilter at no tolerance rejects the
    designs whose exact phase margin is short by more than 1 deg at a crossover."""
    tp, _ = _pidf_tp(tmp_path, case)
    rng = np.random.default_rng(3)
    Ts = tp.base.Ts
    G = np.array([[10 ** rng.uniform(-3, -1.5), 10 ** rng.uniform(-0.5, 1), 10 ** rng.uniform(-3.5, -1.5), 0.0,
                   Ts * 10 ** rng.uniform(-1, 1.3), 1.0, 1.0] for _ in range(60)])
    loose, strict = frequency_prefilter(tp, G), frequency_prefilter(tp, G, pm_tol_deg=0.0)
    assert np.all(loose >= strict)
    n_short = 0
    for row, ok_loose, ok_strict in zip(G, loose, strict):
        pid = tp.design(gains=dict(zip(VARIABLES, row)))
        mg = margins(tp.plants[0], pid)
        if not mg.closed_loop_stable:
            assert not ok_loose
            continue
        if mg.phase_margin_deg >= 45.0:
            assert ok_loose
        elif mg.phase_margin_deg < 44.0:
            n_short += 1
            assert not ok_strict
    assert n_short >= 5  # the check had designs to reject


def test_basin_search_finds_a_faster_verified_design_than_its_centre(tmp_path):
    """From the PID optimum's neighbourhood (a slow integral-dominated design, no filter),
    the basin search of the PIDF space returns designs that meet the exact margins and settle
    sooner than the centre, deterministically."""
    tp, _ = _pidf_tp(tmp_path, FLEXURES[0])
    screen = Screen(tp)
    centre = dict(Kp=0.01, Ki=1.0, Kd=0.0005, Ka=0.0, Tf=0.0, b=1.0, c=1.0)
    c0 = Candidate(tp, tp.design(gains=centre))
    assert c0.feasible
    found = basin_search(screen, [centre], {"Kd": 1e-4}, generations=20, seed=0)
    assert found and found == basin_search(screen, [centre], {"Kd": 1e-4}, generations=20, seed=0)
    best = Candidate(tp, tp.design(gains=found[0][1]))
    assert best.feasible
    assert best.value < 0.8 * c0.value
    assert found[0][1]["Tf"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["flex-3-17", "flex-6-31-rev", "flex-2.5-11", "flex-8-40", "flexure"])
def test_flexure_class_within_one_percent_of_differential_evolution(plant):
    """The class of :mod:`flexure_class` against its stored DE references (scipy DE over the
    PIDF space on the exact objective, verified on ``simulate`` and ``margins.py``; computed by
    ``bench_tune_flexure.py``): eapopt's verified settling time within 1 %."""
    sys.path.insert(0, str(BENCH))
    import bench_tune_flexure

    stored = json.loads((BENCH / "flexure_de.json").read_text())
    name, prob, raw = next(t for t in bench_tune_flexure.problems() if t[0] == plant)
    entry = stored.get(name, {})
    if entry.get("fingerprint") != bench_tune_flexure._fingerprint(raw) or not entry.get("runs"):
        pytest.skip(f"no DE reference stored for {name} (run bench_tune_flexure.py --de-only)")
    de_best = min(r["value"] for r in entry["runs"] if r["feasible"])
    res = tune(prob, objective="settling", scenarios=["step"])
    assert res.success
    assert res.objective_value <= 1.01 * de_best + 1e-12
