"""The tuning battery (``tests/benchmarks/battery.py``) against its stored differential-evolution
references (``bench_tune_battery.py``, ``battery_de.json``).

Fast tests check what makes a stored reference stand for a problem: it must cover every
structure ``structure="auto"`` searches, in the space that structure has today (PIDF with the
``Tf`` range derived from the plant where the problem states no filter), so a reference
computed over a smaller space is never compared silently.  The slow test tunes every battery
problem and compares it with its reference."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import pytest

from eapopt.tuning import tune
from eapopt.tuning.search import Candidate

BENCH = Path(__file__).resolve().parent / "benchmarks"
sys.path.insert(0, str(BENCH))

import battery  # noqa: E402
import bench_tune_battery as bench  # noqa: E402


def _plant(name):
    return next(p for p in battery.PLANTS if p.name == name)


def _run(structure, seed, space, value, feasible=True):
    return {"structure": structure, "seed": seed, "space": space, "value": value, "feasible": feasible}


def test_pidf_is_searched_with_the_derived_filter_range_and_its_space_is_not_the_stated_ranges():
    plant = _plant("resonance")
    assert not plant.tf_bounds
    prob = battery.problem(plant)
    spaces = bench.searched_spaces(prob, "settling", "step")
    assert "pidf" in spaces and set(spaces) == set(bench._tp(prob, "settling", "step").fitting)
    assert tuple(spaces["pidf"].bounds["Tf"]) == tuple(prob.filter_range) and prob.filter_range[1] > 0
    assert spaces["pi"].bounds["Kd"] == (0.0, 0.0)

    stated = battery.problem(dataclasses.replace(plant, tf_bounds=True))  # Tf in [0, 20 Ts]: another box
    other = bench.searched_spaces(stated, "settling", "step")["pidf"]
    assert tuple(other.bounds["Tf"]) != tuple(spaces["pidf"].bounds["Tf"])
    fp = {s: bench.space_fingerprint(tp, 1) for s, tp in spaces.items()}
    assert len(set(fp.values())) == len(fp)
    assert bench.space_fingerprint(other, 1) != fp["pidf"]
    assert bench.space_fingerprint(spaces["pidf"], 2) == fp["pidf"]  # the seed is not part of the space
    assert bench.space_fingerprint(spaces["pidf"], bench.DOUBLED_SEED) != fp["pidf"]  # doubled generations are

    runs = [_run("pi", 1, fp["pi"], 1.0), _run("pidf", 1, bench.space_fingerprint(other, 1), 0.5),
            _run("pidf", 2, fp["pidf"], 0.6), {"structure": "pi", "seed": 2, "value": 1.0, "feasible": True}]
    kept = bench.current_runs(runs, spaces)
    assert [(r["structure"], r["seed"]) for r in kept] == [("pi", 1), ("pidf", 2)]


def test_converged_needs_both_seeds_of_every_structure_and_a_doubled_run_where_they_disagree():
    sts = ("pi", "pidf")
    agree = [_run("pi", 1, "", 2.0), _run("pi", 2, "", 2.0), _run("pidf", 1, "", 1.0), _run("pidf", 2, "", 1.004)]
    assert bench.converged(agree, sts) == (True, "seeds agree")
    assert bench.converged(agree[:3], sts) == (None, "seeds missing")
    differ = agree[:3] + [_run("pidf", 2, "", 1.02)]
    assert bench.converged(differ, sts) == (None, "seeds differ, doubled run missing")
    assert bench.doubled_structure(differ) == "pidf"
    assert bench.converged(differ + [_run("pidf", 3, "", 0.998)], sts) == (True, "doubled run no better")
    assert bench.converged(differ + [_run("pidf", 3, "", 0.99)], sts) == (False, "doubled run improved")
    assert bench.converged(differ, sts, limit=1.0) == (True, "at the physical limit")
    assert bench.converged(agree[:3], sts, limit=0.9)[0] is None
    none = [_run(s, k, "", math.inf, False) for s in sts for k in (1, 2)]
    assert bench.converged(none, sts) == (False, "no verified design")


#: Battery problems where eapopt is known to miss DE's design by more than 1 % (docs/method.md).
KNOWN_MISSES: dict[str, str] = {}
NAMES = [f"{p.name}/{label}" for p in battery.PLANTS for label, *_ in battery.OBJECTIVES] + ["paper-robust/settling"]


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(reason=KNOWN_MISSES[n], strict=True))
                                  if n in KNOWN_MISSES else n for n in NAMES])
def test_battery_problem_within_one_percent_of_differential_evolution(name):
    """Every battery problem whose stored DE reference covers every structure ``auto`` searches
    (PIDF included, in its derived ``Tf`` range) against that reference: eapopt's design
    verified again on the real plant, its value within 1 % of DE's best."""
    stored = json.loads(bench.DE_JSON.read_text()) if bench.DE_JSON.exists() else {}
    assert NAMES == [n for n, *_ in bench.problems()]
    name, prob, obj, sc, raw = next(t for t in bench._problems() if t[0] == name)
    entry = stored.get(name, {})
    if entry.get("fingerprint") != bench.fingerprint(raw, obj, sc):
        pytest.skip(f"no DE reference stored for {name} (run bench_tune_battery.py --de-only)")
    spaces = bench.searched_spaces(prob, obj, sc)
    runs = bench.current_runs(entry["runs"], spaces)
    missing = [s for s in spaces if not any(r["structure"] == s for r in runs)]
    if missing:
        pytest.skip(f"the DE reference of {name} has no run over {', '.join(missing)} (run bench_tune_battery.py "
                    "--de-only)")
    de_best = min((r["value"] for r in runs if r["feasible"]), default=math.inf)
    res = tune(prob, objective=obj, scenarios=None if sc is None else [sc])
    real = spaces[res.structure].real()
    assert res.success and Candidate(real, res.design).feasible
    assert res.objective_value <= 1.01 * de_best + 1e-12


@pytest.mark.slow  # about 3 s: every benchmark problem built
def test_every_stored_de_reference_is_of_the_problem_as_written_now():
    """The stored DE references are keyed by a fingerprint of each problem as written: a change in how
    the benchmarks write their problems that leaves the problems the same must keep the fingerprints (else
    every reference test would skip, not fail)."""
    import bench_tune_classes
    import bench_tune_flexure

    stored = json.loads(bench.DE_JSON.read_text())
    assert all(stored[n]["fingerprint"] == bench.fingerprint(raw, o, sc) for n, _, o, sc, raw in bench._problems()
               if n in stored)
    assert sum(n in stored for n, *_ in bench._problems()) >= 27
    classes = json.loads((BENCH / "classes_de.json").read_text())
    assert all(classes[cp.name]["fingerprint"] == bench_tune_classes._fingerprint(raw, cp.cls)
               for cp, _, raw in bench_tune_classes.problems())
    flex = json.loads((BENCH / "flexure_de.json").read_text())
    assert all(flex[r[0]]["fingerprint"] == bench_tune_flexure._fingerprint(r[-1]) for r in bench_tune_flexure.problems())
