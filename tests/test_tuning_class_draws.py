"""Tuning on seeded draws of five plant classes (``tests/benchmarks/plant_classes.py``: exact
integrators, open-loop unstable plants, piezo stages, long dead time with a one-sided drive,
EAP-like creep), each written as a user would (eq. (4), back-calculation, drive limits the step
saturates, a PM constraint).

Fast tests tune one draw per class and check what the class is about on
the exact simulation and ``margins.py`` (independently of the tuner's own verification): the
sign of the loop, the drive range, the claimed settling time, the phase margin.  Slow tests
compare every draw with its stored differential-evolution reference (``bench_tune_classes.py``)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from eapopt.errors import InfeasibleError
from eapopt.loop.simulation import simulate
from eapopt.loop.stability_margins import margins
from eapopt.tuning import tune
from eapopt.tuning.tuning_problem import feedback_sign

BENCH = Path(__file__).resolve().parent / "benchmarks"
sys.path.insert(0, str(BENCH))

import battery  # noqa: E402
import plant_classes  # noqa: E402


def _draw(name):
    return next(cp for cp in plant_classes.draws() if cp.name == name)


def _tuned_and_checked(cp):
    """Tune draw ``cp``, then check on the exact simulation and margins: the
    claimed settling time, the PM, the drive inside its limits; returns (model, result, simulation)."""
    p = cp.plant
    m = p.model()
    res = tune(battery.problem(p), objective="settling", scenarios=["step"], structure=cp.structure)
    assert res.success, res
    n = int(round(p.duration / p.Ts))
    sim = simulate(m, res.design, np.full(n, p.step))
    err = np.abs(sim.y - p.step)
    k_s = int(round(res.objective_value / p.Ts))
    assert 0 < k_s < n
    assert np.all(err[k_s:] <= 0.02 * abs(p.step) + 1e-9) and err[k_s - 1] > 0.02 * abs(p.step) - 1e-9
    mg = margins(m, res.design)
    assert mg.closed_loop_stable and mg.phase_margin_deg >= p.pm_deg - 1e-3
    assert np.all(sim.usat >= p.u_min - 1e-12) and np.all(sim.usat <= p.u_max + 1e-12)
    return m, res, sim


def test_the_draws_span_signs_and_rates_within_each_class():
    by_class = {}
    for cp in plant_classes.draws():
        by_class.setdefault(cp.cls, []).append(cp.plant)
    assert set(by_class) == set(plant_classes.CLASSES)
    for plants in by_class.values():
        assert {math.copysign(1, p.num[0]) for p in plants} == {-1.0, 1.0}
        assert len({p.Ts for p in plants}) == len(plants)
    assert plant_classes.draws() == plant_classes.draws()  # seeded


def test_an_integrator_draw_is_tuned_with_its_gain_sign_and_holds_the_level_with_no_drive():
    cp = _draw("int1-2")  # reverse-acting
    m, res, sim = _tuned_and_checked(cp)
    assert m.integrators() == 1 and feedback_sign(m) == -1
    d = res.design
    assert d.Kp <= 0 and d.Ki < 0
    assert abs(sim.usat[-1]) < 1e-3 * cp.plant.u_max  # an integrator rests on the level with zero drive


def test_an_unstable_draw_is_tuned_with_the_loop_sign_not_the_dc_gain_sign():
    cp = _draw("unst-1")  # g / ((s - a)(t s + 1)), g > 0: DC gain < 0, stabilised by positive gains
    m, res, _sim = _tuned_and_checked(cp)
    assert not m.is_stable() and m.dc_gain() < 0 and feedback_sign(m) == 1
    assert res.design.Kp > 0 and res.design.Ki > 0


def test_a_piezo_draw_tuned_as_pi_is_a_verified_pi():
    cp = _draw("piezo-pi-3")
    assert cp.structure == "pi" and cp.plant.Ts <= 100e-6
    _m, res, _sim = _tuned_and_checked(cp)
    assert res.design.Kd == 0 and res.structure == "pi"


@pytest.mark.slow
def test_a_dead_time_draw_with_a_one_sided_drive_steps_down_on_a_reverse_plant():
    cp = _draw("dead-28-2")
    p = cp.plant
    assert p.u_min == 0 and p.step < 0 < p.u_max and p.delay >= 8
    _m, res, sim = _tuned_and_checked(cp)
    assert res.design.Ki < 0
    # nothing moves before the dead time (ZOH one sample, plus the delay)
    assert np.all(sim.y[: p.delay + 1] == 0) and sim.y[p.delay + 1] != 0


def test_a_creep_draw_settles_before_its_creep_time_constant():
    cp = _draw("creep-3")
    _m, res, sim = _tuned_and_checked(cp)
    t2 = max(-1 / r for r in np.roots(cp.plant.den).real)
    assert res.objective_value < t2  # the integral action takes out the creep, the step does not wait for it
    assert abs(sim.y[-1] - cp.plant.step) <= 0.02 * abs(cp.plant.step)


#: Draws where eapopt is known to miss DE's design by more than 1 % (docs/benchmarks.md, "Plant classes").
KNOWN_MISSES: dict[str, str] = {}


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(cp.name, marks=pytest.mark.xfail(reason=KNOWN_MISSES[cp.name], strict=True))
                                  if cp.name in KNOWN_MISSES else cp.name for cp in plant_classes.draws()])
def test_class_draw_within_one_percent_of_differential_evolution(name):
    """Every draw against its stored DE reference (scipy DE on the exact objective, verified on
    ``simulate`` and ``margins.py``; computed by ``bench_tune_classes.py``): eapopt's verified
    settling time within 1 %."""
    import bench_tune_classes as bench

    stored = json.loads(bench.DE_JSON.read_text()) if bench.DE_JSON.exists() else {}
    cp, prob, raw = next(t for t in bench.problems() if t[0].name == name)
    entry = stored.get(name, {})
    if entry.get("fingerprint") != bench._fingerprint(raw, cp.cls) or not entry.get("runs"):
        pytest.skip(f"no DE reference stored for {name} (run bench_tune_classes.py --de-only)")
    de_best = min((r["value"] for r in entry["runs"] if r["feasible"]), default=math.inf)
    if not math.isfinite(de_best):  # DE verified no design: eapopt's, if any, verifies; a refusal claims no proof
        try:
            res = tune(prob, objective="settling", scenarios=["step"], structure=cp.structure)
        except InfeasibleError as exc:
            assert not exc.proven and str(exc).startswith("none found in ")
            return
        assert res.success and bench.recheck(prob, cp, res.design)
        return
    res = tune(prob, objective="settling", scenarios=["step"], structure=cp.structure)
    assert res.success and bench.recheck(prob, cp, res.design)
    assert res.objective_value <= 1.01 * de_best + 1e-12


def test_a_long_step_on_an_unstable_draw_is_accepted_up_to_the_stated_growth():
    """A stabilising loop holds an unstable plant down: a step over which the open-loop pole
    grows by 1e9 is a tuning problem; one over which it grows by more than 1e12 is refused."""
    import dataclasses

    from eapopt.errors import TuningError
    from eapopt.tuning import make_tuning_problem
    from eapopt.tuning.scenario_checks import MAX_GROWTH

    p = _draw("unst-1").plant
    rho = float(np.max(np.abs(p.model().poles())))
    n_max = math.log(MAX_GROWTH) / math.log(rho)
    long = dataclasses.replace(p, duration=0.75 * n_max * p.Ts)
    assert rho ** (long.duration / p.Ts) > 1e9
    make_tuning_problem(battery.problem(long), scenarios=["step"])
    with pytest.raises(TuningError, match="longer than the model .* can simulate stably"):
        make_tuning_problem(battery.problem(dataclasses.replace(p, duration=1.05 * n_max * p.Ts)), scenarios=["step"])


def test_a_double_integrator_gets_loop_shaping_starts_with_the_larger_leads_at_slow_crossovers():
    """On ``g / (s^2 (t1 s + 1)(t2 s + 1))`` the small derivative leads admit only fast crossovers,
    where a saturating step winds up; the larger leads give starts below them, and those meet
    the phase margin on ``margins.py``."""
    from eapopt.tuning import make_tuning_problem
    from eapopt.tuning.starts import TD_RATIOS, TD_RATIOS_LEAD, classical_points

    cp = _draw("int2-3")
    tp = make_tuning_problem(battery.problem(cp.plant), scenarios=["step"], structure="pidf")
    assert tp.model.integrators() == 2
    pts = classical_points(tp)

    def hz(label):
        return float(label.split(" at ")[1].split(" Hz")[0])

    small = [hz(lab) for lab, _g in pts if any(f"Td wc={r:g}" in lab for r in TD_RATIOS)]
    lead = [(lab, g) for lab, g in pts if any(f"Td wc={r:g}" in lab for r in TD_RATIOS_LEAD)]
    assert small and lead and max(hz(lab) for lab, _g in lead) < min(small)
    pm = [margins(tp.plants[0], tp.design(gains=g)).phase_margin_deg for _lab, g in lead[:: max(1, len(lead) // 10)]]
    assert sum(p >= cp.plant.pm_deg - 1e-3 for p in pm) >= len(pm) // 2
