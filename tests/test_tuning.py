"""Tests of eapopt.tuning: verified tuning, exactness, infeasibility, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.metrics import step_metrics
from eapopt.loop.pid import PID, load_design, save_design
from eapopt.loop.simulation import simulate
from eapopt.loop.stability_margins import loop_margins, loop_num_den, margins
from eapopt.problem.problem_file import default_problem_path, load_problem
from eapopt.study import paper_eq2_model, paper_model
from eapopt.tuning import make_tuning_problem, physical_limit, tune
from eapopt.tuning.starts import classical_points

PAPER = PID(Kp=0.648939862745625, Ki=11.688168627187508, Kd=2.6620274508749972e-05, Ka=50,
            Ts=0.004, u_min=-7, u_max=7)


@pytest.fixture(scope="module")
def problem():
    return load_problem(default_problem_path("paper"))


@pytest.fixture(scope="module")
def tuned(problem):
    return tune(problem, objective="settling")


def _exact(design, size=0.8):
    sim = simulate(paper_model(), design, np.full(5000, size))
    return step_metrics(sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u)


def test_tuned_settles_faster_than_paper_with_verified_pm(tuned):
    assert tuned.success and tuned.design.method == "tuned"
    paper = _exact(PAPER).settling_time_s
    mine = _exact(tuned.design).settling_time_s
    assert mine < paper
    assert mine == pytest.approx(tuned.objective_value)
    num, den = loop_num_den(paper_model(), tuned.design)
    mg = loop_margins(num, den, 0.004)
    assert mg.closed_loop_stable
    assert all(c.margin >= 60.0 - 1e-3 for c in mg.gain_crossovers)  # every crossover counts
    assert mg.phase_margin_deg == pytest.approx(tuned.margins[0].phase_margin_deg)


def test_smooth_saturation_optimum_verified_by_exact_simulation(tuned):
    m = _exact(tuned.design)
    rep = tuned.metrics["step-0.8mm"]
    assert rep["settling_time_s"] == m.settling_time_s
    assert rep["overshoot_pct"] == pytest.approx(m.overshoot_pct, rel=1e-12)
    assert all(c["ok"] for c in tuned.checks)


def test_result_reports_bounds_and_serialises(tuned, tmp_path):
    d = json.loads(json.dumps(tuned.to_dict(), default=float))
    assert d["design"]["method"] == "tuned"
    for k in ("Kp", "Ki", "Kd", "Ka"):
        assert d["design"][k] == getattr(tuned.design, k)
    assert d["objective_value"] == tuned.objective_value
    assert [c["key"] for c in d["checks"]] == [c["key"] for c in tuned.checks]
    assert set(tuned.active_bounds) <= {"Kp", "Ki", "Kd", "Ka"}
    assert tuned.starts and tuned.solver.time_s > 0
    # the design JSON round trip keeps every gain to the bit
    path = save_design(tuned.design, tmp_path / "t.json")
    assert load_design(path) == tuned.design


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_physical_limit_is_a_lower_bound(problem, tuned):
    tp = make_tuning_problem(problem)
    lim = physical_limit(tp.model, tp.scenarios[0], tp.band)
    assert lim.settling_time_s <= tuned.objective_value + 1e-12
    assert np.all(lim.u <= 7 + 1e-6) and np.all(lim.u >= -7 - 1e-6)
    # the LP's input, simulated open loop, settles where it says
    y = paper_model().simulate(lim.u)
    k = lim.settling_index
    assert np.all(np.abs(y[k:] - 0.8) <= 0.02 * 0.8 + 1e-6)


@pytest.mark.slow  # 2 s of CPU (a tune and a 15 x 15 grid): CI runs it with -m slow
def test_nlp_agrees_with_brute_force_grid_on_two_gains(problem):
    """ISE on the 50 um step (never saturates) over (Kp, Ki), Kd = 0, Ka = 50 fixed."""
    bounds = {"Kp": (0.2, 3.0), "Ki": (2.0, 40.0), "Kd": (0.0, 0.0), "Ka": (50.0, 50.0)}
    res = tune(problem, objective="ise", scenarios=["step-50um"], bounds=bounds, n_random=4)
    assert res.success
    tp = make_tuning_problem(problem, objective="ise", scenarios=["step-50um"], bounds=bounds)
    from eapopt.tuning.screen import Screen

    sc = Screen(tp)
    best = math.inf
    for kp in np.linspace(0.2, 3.0, 15):
        for ki in np.linspace(2.0, 40.0, 15):
            ok, v = sc.score({"Kp": kp, "Ki": ki, "Kd": 0.0, "Ka": 50.0})
            if ok:
                best = min(best, v)
    assert res.objective_value <= best * (1 + 1e-3)


@pytest.mark.parametrize("kw, msg", [
    ({"objective": "fastest"}, "unknown objective"),
    ({"bounds": {"Kp": (3.0, 1.0)}}, "contradictory bounds"),
    ({"band": 0.0}, "band"),
    ({"band": -0.02}, "band"),
    ({"model": paper_eq2_model()}, "simulate stably"),
])
def test_bad_inputs(problem, kw, msg):
    with pytest.raises(TuningError, match=msg) as ei:
        make_tuning_problem(problem, **kw)
    assert "\n" not in str(ei.value)


def test_infeasible_reference_found_before_solving(problem):
    with pytest.raises(InfeasibleError, match="back-and-forth.*infeasible") as ei:
        make_tuning_problem(problem, scenarios=["back-and-forth"])
    assert "needs u" in str(ei.value) and "\n" not in str(ei.value)


def test_missing_step_is_reported(problem):
    from eapopt.loop.scenarios import Scenario

    flat = Scenario("flat", np.zeros(100), -7, 7)
    with pytest.raises(TuningError, match="no step"):
        make_tuning_problem(problem, scenarios=[flat])


@pytest.mark.slow
def test_unreachable_pm_reported_as_infeasible(problem):
    with pytest.raises(InfeasibleError, match="phase margin"):
        tune(problem, pm_deg=89.0, bounds={"Kp": (0.0, 0.5), "Ki": (5.0, 30.0), "Kd": (0.0, 1e-4)},
             n_random=4, n_starts=1)
    res = tune(problem, pm_deg=89.0, bounds={"Kp": (0.0, 0.5), "Ki": (5.0, 30.0), "Kd": (0.0, 1e-4)},
               n_random=4, n_starts=1, compromise=True)
    assert not res.success and res.design.method == "tuning-failed"


def test_delay_margin_forces_kd_zero():
    prob = load_problem(default_problem_path("paper-robust"))
    tp = make_tuning_problem(prob)
    assert tp.bounds["Kd"] == (0.0, 0.0) and "Kd" in tp.forced


def test_cli_bad_objective_exit_2_no_file(tmp_path, capsys):
    from eapopt.cli import main

    out = tmp_path / "d.json"
    assert main(["tune", "--objective", "fastest", "--out", str(out)]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert "eapopt: error:" in err and "unknown objective" in err


def test_cli_band_zero_exit_2(tmp_path):
    from eapopt.cli import main

    out = tmp_path / "d.json"
    assert main(["tune", "--band", "0", "--out", str(out)]) == 2
    assert not out.exists()


def test_cli_writes_verified_design(tmp_path):
    from eapopt.cli import main
    from eapopt.loop.pid import load_design

    out = tmp_path / "d.json"
    assert main(["tune", "--objective", "settling", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["method"] == "tuned" and d["verified"] is True
    assert d["margins"]["phase_margin_deg"] >= 60 - 1e-3
    load_design(out)


@pytest.mark.slow
def test_robust_tuning_meets_pm_on_every_plant(problem):
    res = tune(problem, objective="settling", robust=3)
    assert res.success and len(res.margins) == 3
    from eapopt.tuning.robust import plant_set

    plants, _ = plant_set(paper_model(), 3)
    for p in plants:
        mg = margins(p, res.design)
        assert mg.closed_loop_stable and mg.phase_margin_deg >= 60 - 1e-3


@pytest.mark.slow  # 2.5 s of CPU: CI runs it with -m slow
def test_paper_robust_problem_verified():
    prob = load_problem(default_problem_path("paper-robust"))
    res = tune(prob)
    assert res.success
    mg = margins(paper_model(), res.design)
    assert mg.max_stable_delay_samples >= 1 and mg.ms <= 1.4 + 1e-6
    # the verified settling time is the exact simulation's, and it is the documented optimum (3.29 s)
    assert res.objective_value == pytest.approx(3.29, abs=0.02)
    assert _exact(res.design).settling_time_s <= res.objective_value + 1e-12


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_convex_design_meets_pm():
    from eapopt.tuning.convex import convex_design

    r = convex_design(paper_model(), pm_deg=60, bounds={"Kp": (0, 20), "Ki": (0, 500), "Kd": (0, 0.05)})
    assert r.margins.closed_loop_stable and r.margins.phase_margin_deg >= 60


def test_exact_casadi_simulator_equals_simulate_with_setpoint_weights():
    """The NLP's trajectory (exact clip) is the simulator's, set-point weights included."""
    import numpy as np

    import eapopt as ea
    from eapopt.tuning.nlp import plant_vector, trajectory_function

    m = ea.paper_model()
    pid = ea.PID(0.9, 14.0, 2e-5, Ka=60.0, Ts=0.004, u_min=-7, u_max=7, b=0.7, c=0.3)
    r = np.full(2000, 0.8)
    order, vec = plant_vector(m)
    f = trajectory_function(order, r.size, pid.Ts, pid.antiwindup, -7.0, 7.0, True)
    p = np.array([pid.Kp, pid.Ki, pid.Kd, pid.Ka, 0.0, pid.Tf, pid.b, pid.c])
    Y = np.asarray(f(p, vec, r.reshape(1, -1), np.zeros((1, r.size))))
    sim = ea.simulate(m, pid, r)
    np.testing.assert_allclose(Y[0], sim.y, atol=1e-12)
    np.testing.assert_allclose(Y[2], sim.usat, atol=1e-12)
    # a load scenario: at rest on the set-point, an input load step at sample 500
    r = np.full(5000, 0.8)
    load = np.where(np.arange(r.size) >= 500, 1.5, 0.0)
    g = trajectory_function(order, r.size, pid.Ts, pid.antiwindup, -7.0, 7.0, True, True)
    Y = np.asarray(g(p, vec, r.reshape(1, -1), load.reshape(1, -1)))
    sim = ea.simulate(m, pid, r, load=load, start="setpoint")
    assert sim.y[0] == pytest.approx(0.8, abs=1e-12) and sim.y[499] == pytest.approx(0.8, abs=1e-12)
    assert np.max(np.abs(sim.y[500:] - 0.8)) > 0.05  # the load moves the output away, then it is rejected
    assert abs(sim.y[-1] - 0.8) < 1e-3 and sim.usat[-1] == pytest.approx(0.8 / m.dc_gain() - 1.5, abs=1e-3)
    np.testing.assert_allclose(Y[0], sim.y, atol=1e-12)
    np.testing.assert_allclose(Y[2], sim.usat, atol=1e-12)


@pytest.mark.slow
def test_filter_and_setpoint_weights_as_decision_variables():
    """Tf free on paper-robust: at least as good as with Tf fixed (the fixed-Tf subspace is
    screened too); b, c free on paper.toml: the tuned weights are what the exact simulation
    with those weights verifies."""
    prob = load_problem(default_problem_path("paper-robust"))
    fixed = tune(prob)
    free = tune(prob, bounds={"Tf": (0.0, 0.02)})
    # Tf is reported as tuned only where the chosen structure tunes it (PIDF); PI and PID fix it
    assert free.success and ("Tf" in free.tuned_options()) == (free.structure == "pidf")
    assert free.objective_value <= fixed.objective_value + 1e-12
    mg = margins(paper_model(), free.design)
    assert mg.max_stable_delay_samples >= 1 and mg.ms <= 1.4 + 1e-6
    if free.structure != "pidf":
        assert "Tf" not in free.options_line()

    res = tune(load_problem(default_problem_path("paper")), bounds={"b": (0.0, 1.0), "c": (0.0, 1.0)},
               n_sobol=64)
    assert res.success and set(res.tuned_options()) == {"b", "c"}
    d = res.design
    sim = simulate(paper_model(), d, np.full(5000, 0.8))
    m = step_metrics(sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u)
    assert m.settling_time_s == res.objective_value
    assert "(tuned)" in res.summary()


def test_problem_file_bounds_on_the_filter(tmp_path):
    base = default_problem_path("paper-robust").read_text()
    assert "Kd" in make_tuning_problem(load_problem(default_problem_path("paper-robust"))).forced
    path = tmp_path / "p.toml"
    path.write_text(base.replace("[bounds]", "[bounds]\nTf = [0.0, 0.01]", 1))
    tp = make_tuning_problem(load_problem(path))
    assert "Tf" in tp.free and tp.bounds["Tf"] == (0.0, 0.01)
    assert "Kd" not in tp.forced and "Kd" in tp.free  # a filter can make Kd > 0 meet a delay margin


def test_cli_bad_bound_exit_2_no_file(tmp_path, capsys):
    from eapopt.cli import main

    out = tmp_path / "d.json"
    for bad in ("Tf=0.02", "Tf=a,b", "Td=0,1", "Tf=0.03,0.01", "b=-1,1"):
        assert main(["tune", "--bound", bad, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("eapopt: error:") and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("bounds, where", [({"b": (0.0, 0.9)}, "call"), ({"Tf": (0.004, 0.02)}, "call"),
                                           ({"Tf": (0.004, 0.02)}, "file")])
@pytest.mark.slow
def test_tuned_options_stay_inside_their_bounds_wherever_the_bounds_are_written(bounds, where, tmp_path):
    """The fixed-option subspace is fixed at the controller's value clipped into the bounds
    (it used to return b = 1 for b in [0, 0.9], Tf = 0 for Tf in [0.004, 0.02])."""
    prob = load_problem(default_problem_path("paper-robust"))
    if where == "file":
        (k, (lo, hi)), = bounds.items()
        path = tmp_path / "p.toml"
        path.write_text(default_problem_path("paper-robust").read_text().replace(
            "[bounds]", f"[bounds]\n{k} = [{lo}, {hi}]", 1))
        prob, bounds = load_problem(path), None
    res = tune(prob, bounds=bounds, seed=1, n_sobol=64, compromise=True)
    box = res.problem["bounds"]
    for k in ("Kp", "Ki", "Kd", "Ka", "Tf", "b", "c"):
        lo, hi = box[k]
        assert lo - 1e-12 <= getattr(res.design, k) <= hi + 1e-12, k
    assert res.success


def test_robust_needs_a_plant(problem, tmp_path, capsys):
    from eapopt.cli import main

    with pytest.raises(TuningError, match="whole number >= 1"):
        tune(problem, robust=0)
    out = tmp_path / "d.json"
    assert main(["tune", "--robust", "-2", "--out", str(out)]) == 2
    assert "--robust must be a whole number >= 1" in capsys.readouterr().err and not out.exists()


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_ipopt_failures_are_reported_with_ipopt_status_and_the_best_verified_point_kept():
    """IPOPT stopped after 2 iterations per solve: its status is reported for every solve,
    and the result is still a verified design no worse than its start."""
    prob = load_problem(default_problem_path("paper-robust"))
    res = tune(prob, nlp_solver="ipopt", nlp_max_iter=2, n_sobol=64, max_solves=2)
    st = res.solve_statuses()
    assert st.get("Maximum_Iterations_Exceeded", 0) >= 1 and set(st) <= {
        "Maximum_Iterations_Exceeded", "Solve_Succeeded", "Solved_To_Acceptable_Level",
        "Infeasible_Problem_Detected", "Restoration_Failed", "Search_Direction_Becomes_Too_Small"}
    assert "Maximum_Iterations_Exceeded" in res.summary()
    assert res.success and all(c["ok"] for c in res.checks)
    run = [s for s in res.starts if s.solves]
    assert run and all(s.objective <= s.start_objective for s in run)
    assert res.to_dict()["starts"][0]["statuses"]


@pytest.mark.parametrize("kw, msg", [({"nlp_solver": "knitro"}, "unknown NLP solver"),
                                     ({"nlp_max_iter": 0}, "iteration limit")])
def test_bad_solver_options(problem, kw, msg):
    with pytest.raises(TuningError, match=msg):
        tune(problem, **kw)


@pytest.mark.slow
def test_robust_family_with_no_feasible_screened_start_still_tunes():
    """paper-robust over 5 hydration plants: no screened start meets every constraint on
    every plant; refining the least infeasible ones finds a verified design."""
    res = tune(load_problem(default_problem_path("paper-robust")), robust=5)
    assert res.success and len(res.margins) == 5
    for mg in res.margins:
        assert mg.closed_loop_stable and mg.phase_margin_deg >= 60 - 1e-3
        assert mg.ms <= 1.4 + 1e-6 and mg.max_stable_delay_samples >= 1


@pytest.mark.parametrize("argv, msg", [
    (["--robust", "3", "--nlp-max-iter", "0"], "--nlp-max-iter must be a whole number >= 1"),
    (["--robust", "0"], "--robust must be a whole number >= 1"),
    (["--bound", "Tf=1"], "is not NAME=LO,HI"),
    (["--bound", "Kp=5,1"], "contradictory bounds"),
])
def test_cli_bad_tuning_options_one_line_nothing_created(argv, msg, tmp_path, capsys):
    from eapopt.cli import main

    out, plot = tmp_path / "d.json", tmp_path / "figs"
    assert main(["tune", *argv, "--out", str(out), "--plot", str(plot)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("eapopt: error:") and msg in err
    assert not out.exists() and not plot.exists()


@pytest.mark.parametrize("kw", [{"nlp_max_iter": "abc"}, {"nlp_max_iter": 2.5}, {"nlp_max_iter": True},
                                {"robust": float("nan")}, {"robust": "3"}])
def test_api_counts_must_be_whole_numbers(problem, kw):
    with pytest.raises(TuningError, match="whole number"):
        tune(problem, **kw)


@pytest.mark.slow
def test_cli_convex_start_is_screened(tmp_path, capsys):
    from eapopt.cli import main

    out = tmp_path / "d.json"
    assert main(["tune", "--convex-start", "--sobol", "16", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["verified"] is True
    err = capsys.readouterr().err
    # paper + convex + 6 random + 16 Sobol points, and the classical starts of the PI structure
    n_classical = len(classical_points(make_tuning_problem(load_problem(default_problem_path("paper")),
                                                           structure="pi")))
    n = 24 + n_classical  # all screened, or the first stage (which the convex start leads) proven optimal
    assert "convex start skipped" not in err
    assert f"screened {n} starts" in err or f"screened the first 64 of {n} starts" in err


@pytest.mark.parametrize("argv", [["--starts", "0"], ["--sobol", "-5"], ["--random", "-1"]])
def test_cli_negative_multistart_counts_exit_2(argv, tmp_path, capsys):
    from eapopt.cli import main

    out = tmp_path / "d.json"
    assert main(["tune", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "whole number" in err and err.count("\n") == 1 and not out.exists()


def test_constraint_checks_are_keyed_and_described_to_4_digits(tuned):
    from eapopt.tuning.constraints import CONSTRAINT_KEYS, ConstraintCheck

    c = ConstraintCheck("stable", "nominal", 1.0023456, 1.0, "<", False)
    assert c.describe() == "closed-loop stability: max |pole| 1.002 (needs < 1; 0.002346 outside the unit circle)"
    # enough digits to read the verdict: a pole of modulus 1.00001 does not print as "1"
    c = ConstraintCheck("stable", "nominal", 1.0000123, 1.0, "<", False)
    assert c.describe() == "closed-loop stability: max |pole| 1.00001 (needs < 1; 1.23e-05 outside the unit circle)"
    c = ConstraintCheck("stable", "nominal", 0.99999987, 1.0, "<", True)
    assert c.describe() == "closed-loop stability: max |pole| 0.9999999 (needs < 1)"
    c = ConstraintCheck("ms", "nominal", 1.4000004, 1.4, "<=", False, "2.1 Hz")
    assert c.describe() == "Ms: 1.4000004 (needs <= 1.4) [2.1 Hz]"
    c = ConstraintCheck("pm_deg", "plant 2", 59.87654, 60.0, ">=", False, "crossover 0.1713 Hz")
    assert c.describe() == "phase margin: 59.88 deg (needs >= 60 deg) on plant 2 [crossover 0.1713 Hz]"
    assert c.name == "phase margin" and c.to_dict()["key"] == "pm_deg" and c.slack == pytest.approx(-0.12346)
    # paper.toml imposes the PM only: stability, PM at both crossovers, zero steady-state error
    assert [ch["key"] for ch in tuned.checks] == ["stable", "pm_deg", "pm_deg", "steady_state_error"]
    assert {ch["key"] for ch in tuned.checks} <= set(CONSTRAINT_KEYS)


def test_no_paper_start_when_the_method_does_not_apply(problem, capsys):
    """At PM 30 deg no kc of the pole-cancellation design reaches the target on eq. (3): the
    paper start is absent (and said so), no other gains stand in for it, and the other
    starts still tune a verified design."""
    from eapopt.tuning.solve import paper_start

    assert paper_start(make_tuning_problem(problem, pm_deg=30.0)) is None
    res = tune(problem, pm_deg=30.0, n_sobol=32, progress=True)
    err = capsys.readouterr().err
    assert "no paper start: the pole-cancellation design does not apply" in err
    n_classical = len(classical_points(make_tuning_problem(problem, pm_deg=30.0, structure="pi")))
    # the classical, 6 random and 32 Sobol points, no paper (all screened, or the first stage's proven best)
    assert f"screened {38 + n_classical} starts" in err or f"of {38 + n_classical} starts" in err
    assert res.success and all(s.label != "paper" for s in res.starts)
    assert all(c.margin >= 30.0 - 1e-3 for c in res.margins[0].gain_crossovers)


def test_a_check_passed_within_the_tolerance_says_so():
    """A verified check whose printed value lies past its limit (inside the verification
    tolerance) says by how much, so that "verified" beside "Ms: 1.0010004 (needs <= 1.001)" is
    not a contradiction; a clear pass and a failure read as before."""
    from eapopt.tuning.constraints import REL_TOL, _check

    c = _check("ms", "nominal", 1.001 * (1 + 0.4 * REL_TOL), 1.001, "<=", "14.61 Hz")
    assert c.ok and c.describe() == ("Ms: 1.0010004 (needs <= 1.001; past it by 4.004e-07, within the "
                                     "verification tolerance) [14.61 Hz]")
    c = _check("pm_deg", "nominal", 60.0 - 1e-5, 60.0, ">=")
    assert c.ok and "past it by 1e-05 deg, within the verification tolerance" in c.describe()
    assert _check("ms", "nominal", 1.0009, 1.001, "<=").describe() == "Ms: 1.0009 (needs <= 1.001)"
    bad = _check("ms", "nominal", 1.002, 1.001, "<=")
    assert not bad.ok and bad.describe() == "Ms: 1.002 (needs <= 1.001)"


def test_active_constraints_are_those_on_their_limit_relative_to_it():
    """"active" is within 1 % of the limit itself: a drive noise of 0.0236 V against 0.03 V (21 %
    below) is not active (it was, for any limit below 1: 0.01 absolute); the phase margin's 0.6 deg
    at 60 deg is unchanged."""
    from eapopt.tuning.constraints import _check

    assert not _check("drive_noise_rms", "nominal", 0.02358, 0.03, "<=").active()
    assert _check("drive_noise_rms", "nominal", 0.0299, 0.03, "<=").active()
    assert _check("pm_deg", "nominal", 60.11, 60.0, ">=").active()
    assert not _check("pm_deg", "nominal", 61.0, 60.0, ">=").active()
    assert not _check("ms", "nominal", 1.6, 1.4, "<=").active()        # failing: not "active"
    assert _check("ms", "nominal", 1.0196, 1.02, "<=").active()
