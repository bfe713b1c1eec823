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
from eapopt.tuning.basin import _box, _tied_box, basin_search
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


def test_a_centre_without_a_filter_opens_the_filter_range_of_the_basin_box(tmp_path):
    """A centre with no filter (Tf = 0, or below a tenth of a sample: Tustin's pole within 0.2
    of z = -1) leaves the filter's whole range to the evolution, whatever the other centres
    hold; a variable every centre has spans a decade beyond them."""
    tp, _ = _pidf_tp(tmp_path, FLEXURES[0])
    Ts, hi = tp.base.Ts, tp.bounds["Tf"][1]
    fl = {"Tf": 0.1 * Ts}
    filtered = dict(Kp=0.01, Ki=1.0, Kd=0.0005, Ka=1.0, Tf=0.5 * Ts)
    tf_row = tp.free.index("Tf")
    alone = np.exp(_box(tp, [filtered], fl)[tf_row])
    np.testing.assert_allclose(alone, [0.05 * Ts, 5 * Ts])
    for none in (0.0, 0.01 * Ts):
        box = np.exp(_box(tp, [filtered, dict(filtered, Tf=none, Ka=3.0)], fl))
        np.testing.assert_allclose(box[tf_row], [0.05 * Ts, hi])
        np.testing.assert_allclose(box[tp.free.index("Ka")], [0.1, 30.0])


def test_the_tied_set_of_the_best_centre_spans_the_basin_box(tmp_path):
    """With a drive that never saturates, the back-calculation gain Ka has no effect: every
    Ka ties with the centre's (checked on the exact simulation), so the box spans Ka's whole
    range, from any tie-break; the gains that do act keep the box around the centres."""
    m = _two_mode(*FLEXURES[0])
    prob = _problem(tmp_path, m, u=(-1e3, 1e3), step=1.0, duration=6.0, pm=45.0, bounds={"Tf": [0.0, 20 * m.Ts]})
    tp = make_tuning_problem(prob, structure="pidf")
    screen = Screen(tp)
    fl = {"Tf": 0.1 * m.Ts}
    ka_hi = tp.bounds["Ka"][1]
    values = [Candidate(tp, tp.design(gains=dict(Kp=0.01, Ki=1.0, Kd=0.0005, Ka=ka, Tf=0.0))).value
              for ka in (1e-3, 1.0, ka_hi)]
    assert values[0] == values[1] == values[2] and math.isfinite(values[0])
    rows = {}
    for ka in (1e-3, 1.0):
        centre = dict(Kp=0.01, Ki=1.0, Kd=0.0005, Ka=ka, Tf=0.0, b=1.0, c=1.0)
        box = _box(tp, [centre], fl)
        tied = _tied_box(screen, centre, box, fl)
        j = tp.free.index("Ka")
        assert box[j, 1] < math.log(ka_hi) - 1.0 and tied[j, 1] == pytest.approx(math.log(ka_hi))
        kp = tp.free.index("Kp")
        assert tied[kp, 1] < math.log(tp.bounds["Kp"][1]) - 1.0  # Kp acts: no tie across its range
        rows[ka] = tied[j, 1]
    assert rows[1e-3] == rows[1.0]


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


@pytest.mark.slow
def test_the_basin_starts_hold_both_populations_members(tmp_path):
    """The basin stage's starts: the members of the evolution pulled towards its best member
    from the best four feasible designs, and those of the one pulled towards the best fifth
    from every feasible design (each distinct design once), every one verified on the exact
    margins."""
    from eapopt.tuning.basin import PBEST_SHARE
    from eapopt.tuning.screen import ScreenedPoint
    from eapopt.tuning.search import BASIN_CENTRES, _basin_points

    tp, _ = _pidf_tp(tmp_path, FLEXURES[0])
    screen = Screen(tp)
    designs = [dict(Kp=0.01 * fp, Ki=1.0 * fi, Kd=0.0005, Ka=0.0, Tf=0.0, b=1.0, c=1.0)
               for fp in (0.8, 1.0, 1.25) for fi in (0.8, 1.0, 1.25)]
    scored = []
    for i, g in enumerate(designs):
        ok, v = screen.score(g, check=True)
        scored.append(ScreenedPoint(f"d{i}", g, bool(ok and math.isfinite(v)), float(v)))
    feas = sorted((p for p in scored if p.feasible), key=lambda p: p.value)
    assert len(feas) > BASIN_CENTRES
    got = [g for _lab, g in ((p.label, p.gains) for p in _basin_points(screen, scored, {}))]
    first = [g for _lab, g in basin_search(screen, [p.gains for p in feas[:BASIN_CENTRES]], pbest_share=0.0)]
    second = [g for _lab, g in basin_search(screen, [p.gains for p in feas], pbest_share=PBEST_SHARE)]
    assert first and second and any(g not in first for g in second)
    for g in first + second:
        assert g in got
    assert len(got) == len({tuple(sorted(g.items())) for g in first + second})
    assert all(screen.margins_ok(g) for g in got)
