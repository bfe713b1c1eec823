"""Tuning that holds on any plant -- structures, reverse action, the minimal loop,
proven and unproven refusals, load disturbances and sensor noise.

The plants are small discretised transfer functions of our own (not the paper's), with short
scenarios so that every test stays fast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.noise import noise_h2_of, noise_tf_of
from eapopt.loop.pid import PID
from eapopt.loop.stability_margins import loop_margins, margins, minimal_num_den
from eapopt.models.polynomial import PolynomialModel, save_model
from eapopt.problem.problem_file import problem_from_dict
from eapopt.tuning import make_tuning_problem, tune
from eapopt.tuning.structures import eq4_derivative_unstable, nyquist_gain


def _zoh(num, den, Ts, delay=0, noise_std=None, name="plant"):
    import control as ct

    g = ct.c2d(ct.tf(num, den), Ts, "zoh")
    n = np.atleast_1d(np.squeeze(g.num[0][0])).astype(float)
    d = np.atleast_1d(np.squeeze(g.den[0][0])).astype(float)
    n, d = n / d[0], d / d[0]
    nv = math.nan if noise_std is None else noise_std ** 2
    return PolynomialModel("arx", Ts, A=tuple(d), B=tuple(n), nk=len(d) - len(n) + delay, noise_variance=nv,
                           name=name)


#: A second-order lag whose ZOH model has P(-1) < 0 (eq. (4)'s derivative destabilises it).
LAG2 = dict(num=[1.0], den=[0.01, 0.2, 1.0], Ts=0.02)


def _problem(tmp_path, model, *, u=(-3.0, 3.0), step=2.0, duration=3.0, pm=60.0, constraints=None, bounds=None,
             load=None, noise=None, name="p", tf=None):
    path = tmp_path / f"{name}.json"
    save_model(model, path)
    span = u[1] - u[0]
    kp = span / (0.01 * abs(step))
    b = {"Kp": [0.0, kp], "Ki": [0.0, kp / model.Ts], "Kd": [0.0, 10 * kp * model.Ts], "Ka": [0.0, 4 / model.Ts]}
    b.update(bounds or {})
    scen = [{"name": "step", "kind": "step", "size_mm": step, "duration_s": duration}]
    if load is not None:
        scen.append({"name": "load", "kind": "load", "load": load, "setpoint": step, "t_load_s": 0.1 * duration,
                     "duration_s": duration})
    plant = {"path": str(path)} | ({"noise_std": noise} if noise is not None else {})
    ctrl = {"Ts": model.Ts, "u_min": u[0], "u_max": u[1]} | ({} if tf is None else {"derivative_filter_s": tf})
    d = {"name": name, "plant": plant, "controller": ctrl,
         "constraints": {"pm_deg": pm} | dict(constraints or {}), "bounds": b,
         "tuning": {"objective": "settling", "scenarios": ["step"]}, "scenarios": scen}
    return problem_from_dict(d, where=name)


FAST = dict(n_sobol=64, n_random=2)


# ------------------------------------------------------------------ the minimal loop
def test_common_factors_on_the_unit_circle_are_cancelled_not_inside():
    num = np.polymul([1.0, 2.0], [1.0, 1.0])
    den = np.polymul([1.0, -0.5], [1.0, 1.0])
    n, d = minimal_num_den(num, den)
    np.testing.assert_allclose(n, [1.0, 2.0]) and np.testing.assert_allclose(d, [1.0, -0.5])
    inside = minimal_num_den(np.polymul([1.0, 2.0], [1.0, 0.5]), np.polymul([1.0, -0.3], [1.0, 0.5]))
    assert len(inside[1]) == 3  # a common factor inside the circle changes no verdict: kept
    near = minimal_num_den([1.0, 2.0], [1.0, 1.0000001])  # not a common factor
    assert len(near[1]) == 2


def test_eq4_with_kd_zero_written_over_z_plus_1_is_stable_on_the_minimal_loop():
    """A PI written in eq. (4)'s three-coefficient form keeps (z + 1)/(z + 1); the verdict is
    taken on the minimal loop (the non-minimal one has a closed-loop root exactly at -1)."""
    m = _zoh(**LAG2)

    class NonMinimal:
        Ts = m.Ts

        def tf_num_den(self):
            kp, ki = 1.0, 5.0
            return np.polymul([kp, ki * m.Ts - kp], [1.0, 1.0]), np.polymul([1.0, -1.0], [1.0, 1.0])

    mg = margins(m, NonMinimal())
    assert mg.closed_loop_stable and max(abs(p) for p in mg.closed_loop_poles) < 0.999
    num, den = np.polymul(NonMinimal().tf_num_den()[0], m.tf_num_den()[0]), \
        np.polymul(NonMinimal().tf_num_den()[1], m.tf_num_den()[1])
    assert not loop_margins(num, den, m.Ts).closed_loop_stable  # the same loop, not minimal


def test_noise_h2_norm_equals_the_impulse_response_sum_of_squares():
    from scipy.signal import lfilter

    m = _zoh(**LAG2)
    d = PID(2.0, 10.0, 0.0, Ts=m.Ts)
    top, char = noise_tf_of(m, d)
    top = np.r_[np.zeros(len(char) - len(top)), top]
    h = lfilter(top, char, np.r_[1.0, np.zeros(20000)])
    assert noise_h2_of(m, d) == pytest.approx(math.sqrt(np.sum(h ** 2)), rel=1e-9)
    assert noise_h2_of(m, PID(2000.0, 10.0, 0.0, Ts=m.Ts)) == math.inf  # unstable: no finite rms


# ------------------------------------------------------------------ structures
def test_pi_on_a_plant_with_negative_nyquist_gain(tmp_path):
    """P(-1) < 0: eq. (4)'s derivative is unstable for every Kd > 0 (proven), so `auto` on a
    problem that states eq. (4) (``derivative_filter_s = 0``) tunes the PI structure, which
    works; `--structure pid` is refused with the reason.  Without a stated filter, PIDF (the
    derived Tf range) fits too."""
    m = _zoh(**LAG2)
    assert nyquist_gain(m) < 0 and "P(-1)" in eq4_derivative_unstable([m])
    assert make_tuning_problem(_problem(tmp_path, m)).fitting == ("pi", "pidf")
    prob = _problem(tmp_path, m, tf=0.0)
    tp = make_tuning_problem(prob)
    assert tp.fitting == ("pi",)
    res = tune(prob, **FAST)
    assert res.success and res.structure == "pi" and res.design.Kd == 0.0
    assert margins(m, res.design).phase_margin_deg >= 60 - 1e-3
    with pytest.raises(InfeasibleError, match="P\\(-1\\) = .* <= 0") as ei:
        tune(prob, structure="pid")
    assert ei.value.proven and "\n" not in str(ei.value)
    for kd in (1e-4, 1e-2, 1.0):  # the proof, checked: no Kd > 0 is stable
        assert not margins(m, res.design.replace(Kd=kd)).closed_loop_stable


SMALL = dict(n_sobol=16, n_random=2, n_starts=1, max_solves=3)


def _lag3(tmp_path):
    m = _zoh([1.0], [1.0, 3.0, 3.0, 1.0], 0.1, name="lag3")
    return _problem(tmp_path, m, u=(-2.0, 2.0), step=1.5, duration=15.0, pm=50.0, bounds={"Tf": [0.0, 1.0]})


def test_superset_never_worse(tmp_path):
    """PI inside PID inside PIDF: each larger structure starts from the smaller one's
    optimum, so it ends at least as good, and auto returns the best of them (here the
    filtered derivative helps: strictly better than PI)."""
    prob = _lag3(tmp_path)
    auto = tune(prob, **SMALL)
    vals = [s.objective_value for s in auto.structures]
    assert [s.structure for s in auto.structures] == ["pi", "pid", "pidf"]
    assert all(b <= a + 1e-12 for a, b in zip(vals, vals[1:])) and vals[-1] < vals[0]
    assert auto.objective_value == min(vals) and auto.structure == "pidf"
    pi = tune(prob, structure="pi", **SMALL)
    assert pi.objective_value == vals[0] and pi.structure == "pi" and pi.design.Kd == 0.0


@pytest.mark.slow
def test_superset_never_worse_each_structure_alone(tmp_path):
    prob = _lag3(tmp_path)
    vals = {s: tune(prob, structure=s, **FAST).objective_value for s in ("pi", "pid", "pidf")}
    assert vals["pid"] <= vals["pi"] + 1e-12 and vals["pidf"] <= vals["pid"] + 1e-12


def test_reverse_acting_plant_is_tuned_with_negative_gains(tmp_path):
    m = _zoh([-2.0], [0.6, 2.3, 1.0], 0.02, name="reverse")
    prob = _problem(tmp_path, m, u=(-1.0, 1.0), step=1.6, duration=8.0, pm=55.0)
    res = tune(prob, **FAST)
    d = res.design
    assert res.success and d.Kp < 0 and d.Ki < 0 and (d.u_min, d.u_max) == (-1.0, 1.0)
    from eapopt.loop.simulation import simulate

    sim = simulate(m, d, np.full(400, 1.6))  # verified on the real plant, as reported
    assert sim.metrics().settling_time_s == pytest.approx(res.objective_value)
    assert margins(m, d).phase_margin_deg >= 55 - 1e-3


@pytest.mark.parametrize("structure, bounds, msg", [
    ("pi", {"Kd": (1e-3, 1e-2)}, "contradictory bounds: the PI structure has Kd = 0"),
    ("pidf", {"Tf": (0.0, 0.0)}, "the PIDF structure tunes the derivative filter Tf, but the problem fixes Tf = 0"),
    ("pid", {"Kd": (0.0, 0.0)}, "that is the PI structure"),
    ("pd", None, "unknown controller structure"),
])
def test_structures_the_problem_cannot_use_are_one_line_errors(tmp_path, structure, bounds, msg):
    prob = _problem(tmp_path, _zoh([1.0], [1.0, 1.0], 0.1))
    with pytest.raises(TuningError, match=msg) as ei:
        tune(prob, structure=structure, bounds=bounds)
    assert "\n" not in str(ei.value)


# ------------------------------------------------------------------ refusals
def test_refusal_proven_by_the_lp(tmp_path):
    """A scenario too short for the drive to move the output to the band at all: no input
    does it (the physical-limit LP is infeasible), so 'no design exists' is printed."""
    m = _zoh([2.0], [60.0, 1.0], 0.5, name="thermal")
    prob = _problem(tmp_path, m, u=(0.0, 10.0), step=15.0, duration=10.0)
    with pytest.raises(InfeasibleError, match="no design exists: no input within \\[0, 10\\]") as ei:
        tune(prob, **FAST)
    assert ei.value.proven


def test_refusal_not_proven_names_the_solves_and_the_relaxation(tmp_path):
    m = _zoh(**LAG2)
    prob = _problem(tmp_path, m, pm=89.0, bounds={"Kp": [0.0, 0.5], "Ki": [5.0, 30.0]}, tf=0.0)
    with pytest.raises(InfeasibleError) as ei:
        tune(prob, n_sobol=16, n_random=2, n_starts=1, max_solves=2)
    msg = str(ei.value)
    assert not ei.value.proven and "no design exists" not in msg
    assert msg.startswith("none found in ") and "NLP solves from" in msg and "\n" not in msg
    assert "phase margin:" in msg and "relaxing pm_deg <= " in msg
    # the relaxation it names admits the compromise
    pm = float(msg.split("relaxing pm_deg <= ")[1].split()[0])
    res = tune(prob, n_sobol=16, n_random=2, n_starts=1, max_solves=2, compromise=True)
    assert not res.success and min(c.margin for c in res.margins[0].gain_crossovers) >= pm - 1e-3 * pm


# ------------------------------------------------------------------ load disturbances
def test_load_tuning_against_a_brute_force_grid_on_two_gains(tmp_path):
    """iae-load over (Kp, Ki) with Kd = 0, Ka fixed, on a load step that saturates: the
    tuned value is no worse than the best point of a 15 x 15 grid (exact screening)."""
    m = _zoh([1.0], [1.0, 1.0], 0.1, delay=2, name="lag-dead")
    prob = _problem(tmp_path, m, u=(-0.25, 1.5), step=1.0, duration=15.0, pm=50.0, load=1.2)
    bounds = {"Kp": (0.05, 3.0), "Ki": (0.05, 3.0), "Kd": (0.0, 0.0), "Ka": (5.0, 5.0)}
    res = tune(prob, objective="iae-load", scenarios=["load"], bounds=bounds, **FAST)
    assert res.success and res.objective == "iae-load"
    tp = make_tuning_problem(prob, objective="iae-load", scenarios=["load"], bounds=bounds)
    from eapopt.tuning.screen import Screen

    sc = Screen(tp)
    best = min(v for kp in np.linspace(0.05, 3.0, 15) for ki in np.linspace(0.05, 3.0, 15)
               for ok, v in [sc.score({"Kp": kp, "Ki": ki, "Kd": 0.0, "Ka": 5.0})] if ok)
    assert res.objective_value <= best * (1 + 1e-3)
    # the reported value is the exact IAE after the load step, from simulate()
    from eapopt.loop.metrics import load_metrics
    from eapopt.loop.simulation import simulate

    s = tp.scenarios[0]
    sim = simulate(m, res.design, s.r, load=s.load, start="setpoint")
    lm = load_metrics(sim.t, sim.r, sim.y, k0=s.loads[0].k0, size=1.2, scale=abs(m.dc_gain() * 1.2))
    assert lm.iae == pytest.approx(res.objective_value, rel=1e-12)
    assert np.min(sim.usat) == pytest.approx(-0.25)  # the rejection saturates the drive


def test_settling_load_and_settling_together_are_the_worst_case(tmp_path):
    m = _zoh([1.0], [1.0, 1.0], 0.1, delay=2)
    prob = _problem(tmp_path, m, u=(-1.5, 1.5), step=1.0, duration=15.0, pm=50.0, load=0.4)
    res = tune(prob, objective={"settling": 1, "settling-load": 1}, scenarios=["step", "load"], **FAST)
    assert res.success
    per = [res.metrics[n]["settling_time_s"] for n in ("step", "load")]
    assert res.objective_value == pytest.approx(max(per))
    with pytest.raises(TuningError, match="is not measured by the objective settling"):
        make_tuning_problem(prob, objective="settling", scenarios=["load"])


def test_a_load_the_drive_cannot_reject_is_refused_with_the_drive_needed(tmp_path):
    m = _zoh([1.0], [1.0, 1.0], 0.1)
    prob = _problem(tmp_path, m, u=(-1.5, 1.5), step=1.0, duration=5.0, load=3.0)
    with pytest.raises(InfeasibleError, match="needs the steady drive u = -2") as ei:
        make_tuning_problem(prob, objective="iae-load", scenarios=["load"])
    assert ei.value.proven and "\n" not in str(ei.value)


# ------------------------------------------------------------------ noise
@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_noise_sets_a_default_drive_limit_that_the_design_meets(tmp_path):
    """The model's noise variance gives the noise (an output-error model's: white at the
    output); the default limit is 1 % of the drive range; the tuned design meets it (and it
    binds: the design tuned without it is noisier)."""
    arx = _zoh([1.0], [1.0, 3.0, 3.0, 1.0], 0.1, noise_std=0.01)
    m = PolynomialModel("oe", arx.Ts, B=arx.B, F=arx.A, nk=arx.nk, noise_variance=arx.noise_variance, name="lag3")
    prob = _problem(tmp_path, m, u=(-2.0, 2.0), step=1.5, duration=15.0, pm=50.0, bounds={"Tf": [0.0, 1.0]})
    tp = make_tuning_problem(prob)
    assert tp.noise_std == pytest.approx(0.01) and tp.constraints["drive_noise_rms"] == pytest.approx(0.04)
    res = tune(prob, structure="pidf", **SMALL)
    dn = res.noise["drive_noise_rms"]
    assert res.success and dn <= 0.04 * (1 + 1e-6)
    assert dn == pytest.approx(0.01 * noise_h2_of(m, res.design, "model"), rel=1e-12)
    free = tune(prob, structure="pidf", constraints={"drive_noise_rms": math.inf}, **SMALL)
    assert free.success and free.noise["drive_noise_rms"] > 0.04  # unlimited, the design is noisier
    assert not any(c["key"] == "drive_noise_rms" for c in free.checks)
    # the problem file's own noise level wins over the model's
    assert make_tuning_problem(_problem(tmp_path, m, noise=0.05, name="q")).noise_std == 0.05


def test_drive_noise_by_simulation_matches_the_h2_norm():
    """rms of u from white sensor noise in the linear loop = noise_std * ||KS||_2."""
    from eapopt.loop.simulation import simulate

    m = _zoh([1.0], [1.0, 3.0, 3.0, 1.0], 0.05)
    d = PID(1.0, 0.4, 0.5, Ts=m.Ts, Tf=0.1)
    n = np.random.default_rng(0).normal(0.0, 0.01, 200000)
    sim = simulate(m, d, np.zeros(n.size), noise=n)
    assert np.std(sim.u[1000:]) == pytest.approx(0.01 * noise_h2_of(m, d), rel=0.01)


@pytest.mark.parametrize("noise", [-1.0, math.nan, math.inf])
def test_bad_noise_levels(tmp_path, noise):
    prob = _problem(tmp_path, _zoh([1.0], [1.0, 1.0], 0.1))
    with pytest.raises(TuningError, match="sensor noise must be a finite number >= 0"):
        make_tuning_problem(prob, noise_std=noise)


def test_a_drive_noise_limit_without_a_noise_level_is_refused(tmp_path):
    prob = _problem(tmp_path, _zoh([1.0], [1.0, 1.0], 0.1))
    with pytest.raises(TuningError, match="drive_noise_rms needs the sensor noise"):
        make_tuning_problem(prob, constraints={"drive_noise_rms": 0.1})


@pytest.mark.parametrize("argv, msg", [
    (["--structure", "pidf"], "the PIDF structure tunes the derivative filter Tf"),
    (["--structure", "pi", "--bound", "Kd=0.001,0.01"], "contradictory bounds"),
    (["--noise", "-1"], "--noise must be a finite number >= 0"),
    (["--noise", "nan"], "--noise must be a finite number >= 0"),
    (["--constraint", "ms_max"], "is not KEY=NUMBER"),
])
def test_cli_bad_inputs_one_line_exit_2(argv, msg, capsys, tmp_path):
    from eapopt.cli import main

    out = tmp_path / "d.json"
    assert main(["tune", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1 and not out.exists()


# ------------------------------------------------------------------ the exact pattern search
def test_pattern_search_moves_on_the_exact_objective_and_stays_feasible(tmp_path):
    """From a feasible classical start, the pattern search ends at a design that is no worse,
    still meets every constraint, and whose value is what the exact simulation gives; the
    settling tie-breaker orders designs of one settling index by the last outside sample."""
    from eapopt.tuning.polish import pattern_search
    from eapopt.tuning.screen import Screen
    from eapopt.tuning.search import Candidate
    from eapopt.tuning.starts import classical_points

    m = _zoh([1.0], [1.0, 1.0], 0.1, delay=2)
    prob = _problem(tmp_path, m, u=(-1.5, 1.5), step=1.2, duration=15.0, pm=50.0)
    tp = make_tuning_problem(prob, structure="pi")
    sc = Screen(tp)
    start = next(g for _lab, g in classical_points(tp) if sc.score(g)[0] and np.isfinite(sc.score(g)[1]))
    c0 = Candidate(tp, tp.design(gains=start))
    pr = pattern_search(sc, start, max_iter=30)
    c1 = Candidate(tp, tp.design(gains=pr.gains))
    assert c0.feasible and c1.feasible and c1.value <= c0.value and pr.value == pytest.approx(c1.value)
    assert pr.score >= pr.value and pr.score < pr.value + tp.base.Ts  # value + a fraction of a sample
    G = np.array([[tp.clipped(g)[k] for k in ("Kp", "Ki", "Kd", "Ka", "Tf", "b", "c")] for g in (start, pr.gains)])
    plain, tied = sc.batch_values(G, short=False), sc.batch_values(G, short=False, tiebreak=True)
    np.testing.assert_array_equal(np.floor(tied / tp.base.Ts + 1e-9), np.round(plain / tp.base.Ts))


# ------------------------------------------------------------------ the structure in the problem file
def test_problem_file_structure_is_the_default_and_checked(tmp_path):
    """``[tuning] structure`` is tune's default (the argument wins); an unknown one is a
    one-line ProblemError naming the choices."""
    import dataclasses

    from eapopt.errors import ProblemError
    from eapopt.problem.problem_file import default_problem_path, load_problem

    prob = _lag3(tmp_path)
    assert prob.tuning.structure == "auto"
    pi_prob = dataclasses.replace(prob, tuning=dataclasses.replace(prob.tuning, structure="pi"))
    res = tune(pi_prob, **SMALL)
    assert res.structure == "pi" and res.design.Kd == 0.0 and [s.structure for s in res.structures] == ["pi"]
    assert tune(pi_prob, structure="pidf", **SMALL).structure == "pidf"
    text = default_problem_path("paper").read_text().replace("[tuning]", '[tuning]\nstructure = "pd"', 1)
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(ProblemError, match="structure") as ei:
        load_problem(tmp_path / "bad.toml")
    assert "pidf" in str(ei.value) and "\n" not in str(ei.value)


def test_cli_a_load_the_drive_cannot_reject_is_one_line_exit_2(capsys, tmp_path):
    """A problem file whose load step needs a steady drive outside the limits: one line, exit
    2, naming the drive needed; no design written."""
    from eapopt.cli import main
    from eapopt.problem.problem_file import default_problem_path

    text = default_problem_path("paper").read_text()
    text = text.replace('objective = "settling"', 'objective = "iae-load"', 1)
    text = text.replace('scenarios = ["step-0.8mm"]', 'scenarios = ["load"]', 1)
    text += '\n[[scenarios]]\nname = "load"\nkind = "load"\nload = 9.0\nsetpoint = 0.1\nduration_s = 5.0\n'
    (tmp_path / "load.toml").write_text(text)
    out = tmp_path / "d.json"
    assert main(["tune", "--problem", str(tmp_path / "load.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "rejecting the load 9 V" in err and "needs the steady drive u = " in err and "[-7, 7] V" in err
    assert err.count("\n") == 1 and not out.exists()



@pytest.mark.slow
def test_a_contained_structure_without_a_feasible_start_refines_one_start(tmp_path):
    """PM 89 deg on the lag: no screened PI start is feasible.  PI, contained in PID, refines
    only its least infeasible start (one start's solves at most), from the loosest envelope,
    and reports no verified design in the solves made; PIDF, the last structure, finds a
    verified one."""
    m = _zoh([1.0], [1.0, 3.0, 3.0, 1.0], 0.1, name="lag3")
    prob = _problem(tmp_path, m, u=(-2.0, 2.0), step=1.5, duration=15.0, pm=89.0, bounds={"Tf": [0.0, 1.0]})
    lines: list[str] = []
    res = tune(prob, n_sobol=16, n_random=2, n_starts=2, max_solves=2, progress=lines.append)
    by = {s.structure: s for s in res.structures}
    assert list(by) == ["pi", "pid", "pidf"] and res.success and res.structure == "pidf"
    at = next(i for i, ln in enumerate(lines) if ln.startswith("[pi] no screened start is feasible and the pid space "
                                                                 "contains"))
    # the one start looks for feasibility first: its first oracle asks for settling by the record's end
    n_max = make_tuning_problem(prob, structure="pi").scenarios[0].n - 1
    first_oracle = next(ln for ln in lines[at:] if "settling oracle K=" in ln)
    assert first_oracle.split("K=")[1].split()[0] == str(n_max)
    assert not by["pi"].feasible and 1 <= by["pi"].solves <= 2
    assert "(no verified design), " in by["pi"].line("settling")
    assert not any(ln.startswith("[pidf] no screened start is feasible") for ln in lines)


def test_contained_starts_keep_every_start_where_one_is_feasible_or_none_contains(tmp_path):
    from eapopt.tuning.screen import ScreenedPoint
    from eapopt.tuning.search import _contained_starts

    tp = make_tuning_problem(_lag3(tmp_path), structure="pi")
    bad = [ScreenedPoint(f"p{i}", {}, False, float(i)) for i in range(4)]
    assert _contained_starts(tp, bad, [2, 1, 0], "pid", None) == [2]
    assert _contained_starts(tp, bad, [2, 1, 0], "", None) == [2, 1, 0]
    good = bad[:3] + [ScreenedPoint("p3", {}, True, 3.0)]
    assert _contained_starts(tp, good, [3, 1, 0], "pid", None) == [3, 1, 0]


def test_a_cutting_plane_round_that_leaves_the_design_unmoved_is_the_last(tmp_path, monkeypatch):
    """The start violates the PM target, and the round's solves leave it where it was: a
    second round would track the same crossovers from the same design, so there is none."""
    from eapopt._util.casadi_backend import SolverInfo
    from eapopt.tuning import search as S
    from eapopt.tuning.nlp_store import SearchNLPs
    from eapopt.tuning.screen import FAST_GRID, Screen

    prob = _problem(tmp_path, _zoh([1.0], [1.0, 3.0, 3.0, 1.0], 0.1, name="lag3"), u=(-2.0, 2.0), step=1.5,
                    duration=15.0, pm=89.0)
    tp = make_tuning_problem(prob, structure="pi")
    screen = Screen(tp)
    c0 = S.Candidate(tp, tp.design(gains={"Kp": 1.0, "Ki": 0.3, "Ka": 1.0}), FAST_GRID, screen)
    assert any(c.key == "pm_deg" and not c.ok for c in c0.checks)
    rounds = []

    def unmoved(*args, **_kw):
        cur = args[2]
        rounds.append(cur)
        return cur, SolverInfo(False, "stub", "no better design", 0, 0.0), 1, ["stub"]

    monkeypatch.setattr(S, "_run", unmoved)
    search = {"max_solves": 8, "time_budget_s": math.inf, "nlp_solver": "slsqp", "nlp_max_iter": None}
    cur, record, _info = S._refine(tp, screen, c0, _screen_point(c0, tp), SearchNLPs(), search, 0.0, None)
    assert cur is c0 and len(rounds) == 1 and record.solves == 1


def _screen_point(cand, tp):
    from eapopt.tuning.screen import ScreenedPoint

    return ScreenedPoint("start", tp.values(cand.pid), cand.feasible, cand.value)


def test_a_smooth_objective_makes_no_more_solves_than_it_is_given(tmp_path):
    """``max_solves`` bounds a smooth objective's solves too (two smoothing levels, at most the
    budget left), so a grid-cut round cannot exceed the budget a result reports."""
    import math

    import numpy as np

    from eapopt._util.casadi_backend import SolverInfo
    from eapopt.tuning import search as S
    from eapopt.tuning.nlp import NLPSolution
    from eapopt.tuning.screen import FAST_GRID, Screen

    prob = _problem(tmp_path, _zoh([1.0], [1.0, 3.0, 3.0, 1.0], 0.1, name="lag3"), u=(-2.0, 2.0), step=1.5,
                    duration=15.0, pm=45.0)
    tp = make_tuning_problem(prob, structure="pi", objective="iae")
    screen = Screen(tp)
    c0 = S.Candidate(tp, tp.design(gains={"Kp": 1.0, "Ki": 0.3, "Ka": 1.0}), FAST_GRID, screen)
    calls = []

    class Stub:
        def solve(self, xs, **kw):
            calls.append(kw)
            return NLPSolution(np.asarray(xs), tp.gains(xs), 0.0, 0.0, SolverInfo(True, "stub", "", 1, 0.0),
                               np.zeros(1))

    for budget, made in ((1, 1), (2, 2), (8, 2)):
        calls.clear()
        _best, _info, ns, _sts = S._run(tp, Stub(), c0, screen, None, 0.0, math.inf, budget)
        assert len(calls) == ns == made
