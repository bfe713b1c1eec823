"""``structure = "auto"`` with the derivative filter a problem does not state.

A problem that states neither ``[bounds] Tf`` nor ``[controller] derivative_filter_s`` gets
PIDF with the derived range ``[0, max(10 Ts, 1 / (2 pi f_x))]``; one that states either
(even ``Tf = 0``) keeps its fixed filter and tries no PIDF.  The plants are small
discretised transfer functions of our own, with short scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eapopt.errors import TuningError
from eapopt.loop.simulation import simulate
from eapopt.loop.stability_margins import margins
from eapopt.models.polynomial import PolynomialModel, save_model
from eapopt.problem.bounds import crossover_reach, derived_filter_range
from eapopt.problem.problem_file import default_problem_path, load_problem, problem_from_dict
from eapopt.tuning import make_tuning_problem, tune


def _zoh(num, den, Ts, name="plant", delay=0):
    import control as ct

    g = ct.c2d(ct.tf(num, den), Ts, "zoh")
    n = np.atleast_1d(np.squeeze(g.num[0][0])).astype(float)
    d = np.atleast_1d(np.squeeze(g.den[0][0])).astype(float)
    n, d = n / d[0], d / d[0]
    return PolynomialModel("arx", Ts, A=tuple(d), B=tuple(n), nk=len(d) - len(n) + delay, name=name)


def _dict(tmp_path, model, *, u, step, duration, pm, tf=None, tf_bounds=None, name="p"):
    path = tmp_path / f"{name}.json"
    save_model(model, path)
    kp = (u[1] - u[0]) / (0.01 * abs(step))
    b = {"Kp": [0.0, kp], "Ki": [0.0, kp / model.Ts], "Kd": [0.0, 10 * kp * model.Ts], "Ka": [0.0, 4 / model.Ts]}
    if tf_bounds is not None:
        b["Tf"] = list(tf_bounds)
    ctrl = {"Ts": model.Ts, "u_min": u[0], "u_max": u[1]} | ({} if tf is None else {"derivative_filter_s": tf})
    return {"name": name, "plant": {"path": str(path)}, "controller": ctrl, "constraints": {"pm_deg": pm},
            "bounds": b, "tuning": {"objective": "settling", "scenarios": ["step"]},
            "scenarios": [{"name": "step", "kind": "step", "size": step, "duration_s": duration}]}


def _problem(tmp_path, model, **kw):
    return problem_from_dict(_dict(tmp_path, model, **kw), where=kw.get("name", "p"))


#: Plants of several classes, gains, signs and sampling periods (class, plant, problem).
PLANTS = {
    "lag3": (([1.0], [1.0, 3.0, 3.0, 1.0], 0.1), dict(u=(-2.0, 2.0), step=1.5, duration=15.0, pm=50.0)),
    "reverse-lag3": (([-2.0], [0.125, 0.75, 1.5, 1.0], 0.02), dict(u=(-1.0, 1.0), step=1.6, duration=8.0, pm=50.0)),
    "resonance": (([3.0 * (2 * math.pi * 8) ** 2], [1.0, 2 * 0.1 * 2 * math.pi * 8, (2 * math.pi * 8) ** 2], 0.005),
                  dict(u=(-4.0, 4.0), step=2.0, duration=1.5, pm=45.0)),
}
SMALL = dict(n_sobol=16, n_random=2, n_starts=1, max_solves=3)


# ------------------------------------------------------------------ the derived range
def test_derived_range_on_a_long_dead_time_is_the_crossover_reach():
    """1/(s + 1) with 2 s of dead time at Ts = 10 ms: the lag atan(w) + w (2 s + Ts/2) (the
    hold's half sample) passes 240 deg at w = 1.586 rad/s, far below Nyquist; 1 / w = 0.63 s
    rounds up to 0.64 s, well above 10 Ts = 0.1 s."""
    from scipy.optimize import brentq

    m = _zoh([1.0], [1.0, 1.0], 0.01, delay=200)
    w = brentq(lambda w: math.atan(w) + w * (2.0 + 0.005) - math.radians(240.0), 0.1, 10.0)
    assert 2 * math.pi * crossover_reach(m).f_hz == pytest.approx(w, rel=5e-3)
    assert derived_filter_range(m) == (0.0, 0.64)


def test_derived_range_is_ten_samples_when_the_reach_is_high():
    """1/(s + 1) at Ts = 0.1 s: the lag never passes 240 deg below Nyquist (f_x = f_N), and
    1 / (2 pi f_N) = Ts / pi < 10 Ts."""
    m = _zoh([1.0], [1.0, 1.0], 0.1)
    assert crossover_reach(m).f_hz == pytest.approx(5.0, rel=1e-6)
    assert derived_filter_range(m) == (0.0, 1.0)


def test_which_files_get_the_derived_range(tmp_path):
    """Absent filter -> the derived range; an explicit Tf = 0 (bound or fixed value), a fixed
    Tf, or a Tf range of the file's own -> none derived."""
    m = _zoh(*PLANTS["lag3"][0])
    kw = PLANTS["lag3"][1]
    absent = _problem(tmp_path, m, **kw)
    assert absent.filter_range == derived_filter_range(m) == (0.0, 1.0)
    assert not absent.controller.derivative_filter_stated and absent.bounds.Tf is None
    for stated in (dict(tf=0.0), dict(tf=0.05), dict(tf_bounds=(0.0, 0.0)), dict(tf_bounds=(0.0, 0.3)),
                   dict(tf=0.0, tf_bounds=(0.0, 0.3))):
        assert _problem(tmp_path, m, **kw, **stated).filter_range is None, stated
    assert make_tuning_problem(absent).fitting == ("pi", "pid", "pidf")
    assert make_tuning_problem(absent, structure="pidf").bounds["Tf"] == (0.0, 1.0)
    assert make_tuning_problem(absent, structure="pid").bounds["Tf"] == (0.0, 0.0)  # eq. (4) inside PIDF
    assert make_tuning_problem(_problem(tmp_path, m, **kw, tf=0.0)).fitting == ("pi", "pid")
    fixed = make_tuning_problem(_problem(tmp_path, m, **kw, tf=0.05), structure="pid")
    assert fixed.bounds["Tf"] == (0.05, 0.05)
    assert make_tuning_problem(_problem(tmp_path, m, **kw, tf_bounds=(0.0, 0.3)), structure="pidf"
                               ).bounds["Tf"] == (0.0, 0.3)
    assert make_tuning_problem(absent, bounds={"Tf": (0.0, 0.0)}).fitting == ("pi", "pid")  # an override states it


def test_shipped_problems_state_their_filter_and_keep_their_structures():
    for name in ("paper", "paper-robust"):
        prob = load_problem(default_problem_path(name))
        assert prob.controller.derivative_filter_stated and prob.filter_range is None
        assert "pidf" not in make_tuning_problem(prob).fitting


# ------------------------------------------------------------------ an explicit Tf = 0 never tries PIDF
@pytest.mark.parametrize("stated", [dict(tf=0.0), dict(tf_bounds=(0.0, 0.0))])
def test_an_explicit_tf_zero_never_tries_pidf(tmp_path, stated):
    m = _zoh(*PLANTS["lag3"][0])
    prob = _problem(tmp_path, m, **PLANTS["lag3"][1], **stated)
    res = tune(prob, **SMALL)
    assert [s.structure for s in res.structures] == ["pi", "pid"] and res.structure in ("pi", "pid")
    assert res.design.Tf == 0.0 and "pidf" in res.structures_skipped
    assert "fixes Tf = 0" in res.structures_skipped["pidf"]
    assert "PIDF's filter range" not in res.summary()
    with pytest.raises(TuningError, match="the PIDF structure tunes the derivative filter Tf") as ei:
        tune(prob, structure="pidf", **SMALL)
    assert "\n" not in str(ei.value)


def test_cli_pidf_on_a_file_stating_tf_zero_is_one_line_exit_2(tmp_path, capsys):
    from eapopt.cli import main

    m = _zoh(*PLANTS["lag3"][0])
    save_model(m, tmp_path / "lag3.json")
    path = tmp_path / "stated.toml"
    path.write_text('name = "stated"\n[plant]\npath = "lag3.json"\n'
                    '[controller]\nTs = 0.1\nu_min = -2.0\nu_max = 2.0\nderivative_filter_s = 0.0\n'
                    '[constraints]\npm_deg = 50.0\n'
                    '[[scenarios]]\nname = "step"\nkind = "step"\nsize = 1.5\nduration_s = 15.0\n')
    out = tmp_path / "d.json"
    assert main(["tune", "--problem", str(path), "--structure", "pidf", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eapopt: error: ") and err.count("\n") == 1 and "fixes Tf = 0" in err
    assert not out.exists()


# ------------------------------------------------------------------ auto against each structure alone
def _tuned(tmp_path, key):
    (num, den, Ts), kw = PLANTS[key]
    m = _zoh(num, den, Ts, name=key)
    prob = _problem(tmp_path, m, **kw, name=key)
    return m, kw, prob, tune(prob, **SMALL)


def _check_costs(auto, prob):
    """The reported costs (TuneResult.structure_costs, to_dict, the summary) follow the values."""
    costs = auto.structure_costs()
    assert [s.structure for s in auto.structures] == list(costs)
    for s in auto.structures:
        c = costs[s.structure]
        assert c["objective_value"] == s.objective_value
        if s.feasible:
            assert c["cost"] == pytest.approx(s.objective_value - auto.objective_value, abs=1e-12)
            assert c["cost_pct"] == pytest.approx(100 * c["cost"] / auto.objective_value, abs=1e-9)
            assert c["cost"] >= -1e-12  # the chosen structure is the best one tuned
    assert costs[auto.structure]["cost"] == 0.0
    assert auto.to_dict()["structure_costs"] == costs
    text = auto.summary()
    assert len(auto.structures) > 1 or auto.structures[0].optimality  # only a certified optimum ends the ladder
    line = next((t for t in text.splitlines() if t.startswith("  structures: ")), "")
    for s in auto.structures:
        c = costs[s.structure]
        if c["cost"] > 0:
            assert f"settling = {s.objective_value:.4g} ({c['cost']:+.4g}, {c['cost_pct']:+.1f} % against the chosen)" \
                in line
    if any(s.structure == "pidf" for s in auto.structures):
        assert f"Tf in [0, {prob.filter_range[1]:g}] s: derived" in text


def test_the_derived_range_lets_pidf_win_and_the_costs_follow_the_numbers(tmp_path):
    """A third-order lag: with the derived filter range PIDF beats PI and PID (as a stated
    range does), auto returns it, verified by the exact simulation, and reports what PI and
    PID would cost."""
    m, kw, prob, auto = _tuned(tmp_path, "lag3")
    assert auto.success and auto.structure == "pidf"
    assert [s.structure for s in auto.structures] == ["pi", "pid", "pidf"]
    assert auto.objective_value < auto.structures[0].objective_value
    lo, hi = prob.filter_range
    assert lo <= auto.design.Tf <= hi and auto.design.Tf > 0
    sim = simulate(m, auto.design, np.full(round(kw["duration"] / m.Ts), kw["step"]))
    assert sim.metrics().settling_time_s == pytest.approx(auto.objective_value)
    _check_costs(auto, prob)


@pytest.mark.slow
@pytest.mark.parametrize("key", ["lag3", "reverse-lag3", "resonance"])
def test_auto_with_the_derived_range_is_never_worse_than_each_structure_alone(tmp_path, key):
    """Plants of three classes (gain 1, -2 and 3; Ts 0.1 s, 20 ms and 5 ms): auto is within
    1 % of the best of PI, PID and PIDF tuned one by one, and verified."""
    m, kw, prob, auto = _tuned(tmp_path, key)
    fitting = make_tuning_problem(prob).fitting
    assert "pidf" in fitting
    alone = {s: tune(prob, structure=s, **SMALL) for s in fitting}
    best = min(r.objective_value for r in alone.values() if r.success)
    assert auto.success and auto.objective_value <= best * 1.01
    sim = simulate(m, auto.design, np.full(round(kw["duration"] / m.Ts), kw["step"]))
    assert sim.metrics().settling_time_s == pytest.approx(auto.objective_value)
    assert margins(m, auto.design).phase_margin_deg >= kw["pm"] - 1e-3
    assert math.copysign(1.0, auto.design.Ki) == math.copysign(1.0, float(np.sum(m.B)))
    if auto.structure == "pidf":
        assert prob.filter_range[0] <= auto.design.Tf <= prob.filter_range[1]
    _check_costs(auto, prob)
