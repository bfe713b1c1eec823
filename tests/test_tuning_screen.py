"""The fast paths of tuning: buffered CasADi calls, batched exact screening, the batched
frequency prefilter, the optimality certificate; each checked against the slow exact path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eapopt._util.casadi_backend import BufferedFunction, ca
from eapopt.loop.metrics import settling_indices, step_metrics
from eapopt.loop.pid import PID, controller_polynomials, law_coefficients
from eapopt.loop.simulation import simulate
from eapopt.loop.stability_margins import margins
from eapopt.problem.problem_file import default_problem_path, load_problem
from eapopt.study import paper_model
from eapopt.tuning import make_tuning_problem, physical_limit, tune
from eapopt.tuning.limits import settling_possible
from eapopt.tuning.nlp import P_LAYOUT
from eapopt.tuning.screen import (
    FAST_GRID,
    SOBOL_BASE_DIM,
    SOBOL_MAX_FACTOR,
    Screen,
    frequency_prefilter,
    screen_horizon,
    screen_points,
    sobol_count,
    sobol_log_points,
)
from eapopt.tuning.solve import Candidate, certify_optimal, paper_start
from eapopt.tuning.starts import starting_points
from eapopt.tuning.tuning_problem import VARIABLES


@pytest.fixture(scope="module")
def tp():
    return make_tuning_problem(load_problem(default_problem_path("paper")), objective="settling")


@pytest.fixture(scope="module")
def tp_robust():
    return make_tuning_problem(load_problem(default_problem_path("paper-robust")), objective="settling")


def test_buffered_function_equals_dm_call_dense_and_sparse():
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2, 2)
    f = ca.Function("f", [x, y], [ca.sum1(x) * y, ca.jacobian(ca.vertcat(x[0] ** 2, x[1] * x[2], 0), x)])
    X, Y = np.array([1.0, -2.0, 3.5]), np.array([[1.0, 2.0], [3.0, 4.0]])
    got = BufferedFunction(f)(X, Y)
    for a, b in zip(got, f(X, Y)):
        np.testing.assert_array_equal(a, np.array(b))
    assert got[1].shape == (3, 3) and got[1][2].tolist() == [0.0, 0.0, 0.0]


def test_buffered_function_rows_equal_one_call_per_row():
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2, 2)
    f = ca.Function("f", [x, y], [ca.vertcat(ca.horzcat(x[0] * y[0, 0], x[1] - y[1, 0], ca.sin(x[2])),
                                              ca.horzcat(x[0] * x[1], y[0, 1] / x[2], x[1] * y[1, 1]))])
    P = np.random.default_rng(2).normal(size=(5, 3))
    Y = np.array([[1.0, 2.0], [3.0, 4.0]])
    bf = BufferedFunction(f)
    out = bf.rows(P, Y, out=np.full((5, 2, 3), np.nan))
    for k, p in enumerate(P):
        np.testing.assert_array_equal(out[k], np.array(f(p, Y)))
    sparse = ca.Function("s", [x, y], [ca.jacobian(ca.vertcat(x[0] ** 2, x[1] * x[2], 0), x)])
    got = BufferedFunction(sparse).rows(P, Y, out=np.zeros((5, 3, 3)))
    for k, p in enumerate(P):
        np.testing.assert_array_equal(got[k], np.array(sparse(p, Y)))


def test_buffered_function_refuses_sparse_input():
    x = ca.SX.sym("x", ca.Sparsity.lower(2))
    with pytest.raises(ValueError, match="sparse"):
        BufferedFunction(ca.Function("g", [x], [ca.sum1(ca.sum2(x))]))


def test_exact_simulator_single_and_batch_equal_simulate(tp):
    screen = Screen(tp)
    rng = np.random.default_rng(3)
    G = np.c_[rng.uniform(0.3, 15, 5), rng.uniform(3, 400, 5), rng.uniform(0, 1e-3, 5), rng.uniform(1, 500, 5),
              rng.uniform(0, 0.01, 5), rng.uniform(0.2, 1, 5), rng.uniform(0, 1, 5)]   # Tf, b, c too
    batch = screen.sim.simulate_batch(G, 0, 0, horizon=1200)
    sc = tp.scenarios[0]
    for k, g in enumerate(G):
        d = PID(*g[:4], Ts=tp.base.Ts, Tf=g[4], b=g[5], c=g[6], u_min=sc.u_min, u_max=sc.u_max)
        ref = simulate(tp.plants[0], d, sc.r)
        one = screen.sim.simulate(dict(zip(VARIABLES, g)), 0, 0)
        for row, sig in zip(one, (ref.y, ref.u, ref.usat, ref.integrator)):
            np.testing.assert_allclose(row, sig, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch[k], one[:, :1200], rtol=0, atol=1e-12)


def test_batch_with_fixed_variables_built_in_equals_the_general_loop():
    tp = make_tuning_problem(load_problem(default_problem_path("paper-robust")), objective="settling",
                             structure="pi")  # Kd, Tf, b, c fixed: built into the short-horizon function
    sim = Screen(tp).sim
    assert {P_LAYOUT[i] for i, _v in sim._fixed} == {"mu", "Kd", "Tf", "b", "c"}
    rng = np.random.default_rng(5)
    G = np.array([[tp.clipped({"Kp": kp, "Ki": ki, "Ka": ka})[k] for k in VARIABLES]
                  for kp, ki, ka in zip(rng.uniform(0.1, 20, 6), rng.uniform(0.5, 500, 6), rng.uniform(0, 1000, 6))])
    H = 900
    batch = sim.simulate_batch(G, 0, 0, horizon=H)
    assert ("short", 0, 0, H) in sim._batch
    for k, g in enumerate(G):  # the same operations on the same numbers: equal to the last bit
        np.testing.assert_array_equal(batch[k], sim.simulate(dict(zip(VARIABLES, g)), 0, 0)[:, :H])
    G[0, VARIABLES.index("Kd")] = 1e-4  # a row off the fixed values: the general loop
    other = sim.simulate_batch(G[:1], 0, 0, horizon=H - 1)
    assert ("short", 0, 0, H - 1) not in sim._batch
    np.testing.assert_array_equal(other[0], sim.simulate(dict(zip(VARIABLES, G[0])), 0, 0)[:, :H - 1])


def test_screen_remembers_values_and_margins(tp):
    screen = Screen(tp)
    G = np.array([[tp.clipped({"Kp": 0.65, "Ki": 11.7, "Ka": 50.0})[k] for k in VARIABLES]] * 2)
    first = screen.batch_values(G, short=True)
    assert first[0] == first[1] and len(screen._values) == 1
    np.testing.assert_array_equal(screen.batch_values(G[:1], short=True), first[:1])
    assert screen.batch_values(G[:1], short=False)[0] >= first[0] and len(screen._values) == 2
    g = dict(zip(VARIABLES, G[0]))
    Y = screen._sims[0, 0, Screen.design_key(g)]  # the whole-record row, as scoring and verifying it simulate it
    np.testing.assert_array_equal(Y, screen.sim.simulate(g, 0, 0))
    assert screen._simulate(g, 0, 0) is Y and not Y.flags.writeable
    assert screen.margins_ok(g) == screen._margins_ok(tp.design(gains=g)) and len(screen._margins) == 1
    pid = tp.design(gains=g)  # the margins are keyed by the linear loop: those above serve its verification
    assert set(screen._plant_margins) == {(0, Screen.loop_key(pid))}
    pvs, _checks = screen.verified(pid)
    assert len(screen._plant_margins) == 1 and pvs[0].margins is screen._plant_margins[0, Screen.loop_key(pid)]


def test_screen_shares_margins_between_designs_that_differ_off_the_linear_loop(tp):
    """The anti-windup gain acts only in saturation: a design that differs in it alone has the
    same C(z), and its margins (those margins.py computes for it) come from the memo."""
    screen = Screen(tp)
    g = tp.clipped({"Kp": 0.65, "Ki": 11.7, "Ka": 50.0})
    other = dict(g) | {"Ka": 3.0}
    assert screen.margins_ok(g) == screen.margins_ok(other)
    assert len(screen._margins) == 2 and len(screen._loop_margins_ok) == 1 and len(screen._plant_margins) == 1
    pid, pid2 = tp.design(gains=g), tp.design(gains=other)
    assert pid2.Ka != pid.Ka and Screen.loop_key(pid) == Screen.loop_key(pid2)
    assert repr(screen.plant_margins(0, pid2)) == repr(margins(tp.plants[0], pid2, n_grid=FAST_GRID))
    moved = tp.design(gains=dict(g) | {"Ki": 11.8})  # a gain of C(z): a loop of its own
    assert Screen.loop_key(moved) != Screen.loop_key(pid)
    screen.plant_margins(0, moved)
    assert len(screen._plant_margins) == 2


def test_settling_indices_match_the_scalar_definition():
    rng = np.random.default_rng(0)
    E = rng.normal(0, 1, (40, 60)) * np.exp(-np.arange(60) / 12.0)
    E[3] = 0.0                      # never outside: settled at 0
    E[4, -1] = 5.0                  # outside at the end: never settled
    idx = settling_indices(E, 0.05)
    t = np.arange(60) * 0.004
    for e, k in zip(E, idx):
        m = step_metrics(t, np.ones(60), 1.0 - e, k0=0, band=0.05)
        assert (k < 0 and math.isinf(m.settling_time_s)) or m.settling_time_s == pytest.approx(k * 0.004)
    assert idx[3] == 0 and idx[4] == -1


@pytest.mark.parametrize("kd, tf", [(0.0, 0.0), (2e-5, 0.0), (1e-3, 0.01)])
def test_batched_controller_polynomials_give_the_pid_frequency_response(kd, tf):
    pid = PID(0.8, 12.0, kd, Ka=50, Ts=0.004, Tf=tf, u_min=-7, u_max=7)
    num, den = controller_polynomials(law_coefficients(pid, Kp=np.array([pid.Kp]), Ki=np.array([pid.Ki]),
                                                       Kd=np.array([kd])))
    z = np.exp(1j * np.linspace(0.01, 3.1, 50))
    n1, d1 = pid.tf_num_den()
    np.testing.assert_allclose(np.polyval(num[0], z) / np.polyval(den[0], z),
                               np.polyval(n1, z) / np.polyval(d1, z), rtol=1e-12)


@pytest.mark.parametrize("which", ["tp", "tp_robust"])
def test_frequency_prefilter_never_rejects_an_exactly_feasible_point(which, request):
    tp = request.getfixturevalue(which)
    screen = Screen(tp)
    pts = sobol_log_points(tp, 256, seed=5)
    G = np.array([[g[k] for k in VARIABLES] for g in pts])
    keep = frequency_prefilter(tp, G)
    exact = np.array([screen.margins_ok(g) for g in pts])
    assert exact.any() and not keep.all()     # both outcomes occur on this sample
    assert not np.any(exact & ~keep)         # necessary: exact feasibility implies a pass


def test_frequency_prefilter_verdict_of_a_row_does_not_depend_on_its_batch(tp_robust):
    """The grid's tests run only on the rows that pass the polynomial ones: a row's verdict is
    the same alone as among rows that fail them (unstable, ill-posed) or pass them."""
    tp = tp_robust
    pts = sobol_log_points(tp, 64, seed=7)
    G = np.array([[g[k] for k in VARIABLES] for g in pts])
    batch = frequency_prefilter(tp, G)
    alone = np.array([frequency_prefilter(tp, G[i:i + 1])[0] for i in range(len(G))])
    np.testing.assert_array_equal(batch, alone)
    unstable = np.array([[tp.clipped({"Kp": 20.0, "Ki": 500.0, "Ka": 0.0})[k] for k in VARIABLES]])
    assert not frequency_prefilter(tp, unstable)[0] and not frequency_prefilter(tp, np.vstack([unstable] * 3)).any()
    assert batch.any() and not batch.all()


def test_screen_values_are_the_exact_objective(tp):
    screen = Screen(tp)
    pts = sobol_log_points(tp, 32, seed=1)
    G = np.array([[g[k] for k in VARIABLES] for g in pts])
    full = screen.batch_values(G, short=False)
    short = screen.batch_values(G, short=True)
    H = screen_horizon(tp.scenarios[0])
    assert np.isfinite(short).any() and np.isinf(short).any()
    for g, v, s in zip(pts, full, short):
        assert screen.score(g, check=False)[1] == v
        if math.isfinite(s):
            assert s <= v       # settled within the short horizon: a lower bound
        else:                   # outside the band at its end: settles later, if ever
            assert v >= (H - tp.scenarios[0].steps[0][0]) * tp.base.Ts


def test_screened_points_record_exact_values_of_the_checked(tp):
    screen = Screen(tp)
    pts = [("paper", paper_start(tp))]
    pts += [(f"s{i}", g) for i, g in enumerate(sobol_log_points(tp, 64, seed=0))]
    out = screen_points(screen, pts, 2)
    checked = [p for p in out if p.feasible]
    assert checked[0].label == "paper" and len(checked) >= 3
    for p in checked:
        assert screen.margins_ok(p.gains)
        assert p.value == screen.score(p.gains, check=False)[1]


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_settling_possible_brackets_the_physical_limit(tp):
    lim = physical_limit(tp.model, tp.scenarios[0], tp.band)
    k = lim.settling_index
    assert settling_possible(tp.model, tp.scenarios[0], tp.band, k - 1) is False
    assert settling_possible(tp.model, tp.scenarios[0], tp.band, k) is True


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_paper_problem_tuned_to_its_certified_physical_limit():
    res = tune(load_problem(default_problem_path("paper")), objective="settling", with_limit=True)
    assert res.success and res.optimality and "infeasible" in res.optimality
    assert res.objective_value == pytest.approx(res.physical_limit["step-0.8mm"], abs=1e-12)
    assert "OPTIMAL" in res.summary() and res.to_dict()["optimality"] == res.optimality


def test_no_certificate_when_the_constraints_keep_the_design_from_the_limit(tp_robust):
    screen = Screen(tp_robust)
    c = Candidate(tp_robust, tp_robust.design(gains={"Kp": 1.56, "Ki": 6.2, "Kd": 0.0, "Ka": 1000.0}), None, screen)
    assert c.feasible and c.value > 3.0
    assert certify_optimal(tp_robust, c) == ""


def test_nlp_path_improves_on_its_start_and_is_verified_exactly():
    """No Sobol, random or classical start and no pattern search (it alone reaches the
    optimum from the paper design): the NLP starts from the paper design, and its
    smooth-saturation optimum is what the exact simulation verifies."""
    prob = load_problem(default_problem_path("paper"))
    res = tune(prob, objective="settling", n_sobol=0, n_random=0, classical_starts=False, pattern_iter=0)
    assert res.success and sum(s.solves for s in res.starts) > 0
    run = [s for s in res.starts if s.solves and s.label == "paper"]  # the paper start, in each structure
    assert run and all(s.objective < s.start_objective for s in run)
    sim = simulate(paper_model(), res.design, np.full(5000, 0.8))
    m = step_metrics(sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u)
    assert m.settling_time_s == res.objective_value
    assert all(c["ok"] for c in res.checks)


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_sluggish_design_cannot_rank_first_on_overshoot():
    """A design that never reaches the reference has no overshoot; the screen scores it inf
    (verification would reject it), and the NLP from a zero-overshoot start is not scaled by 0."""
    tp_o = make_tuning_problem(load_problem(default_problem_path("paper")), objective="overshoot")
    screen = Screen(tp_o)
    slow = {"Kp": 0.01, "Ki": 0.02, "Kd": 0.0, "Ka": 1.0}
    G = np.array([[tp_o.design(gains=slow).__getattribute__(k) for k in VARIABLES]])
    assert math.isinf(screen.batch_values(G, short=False)[0])
    res = tune(load_problem(default_problem_path("paper")), "overshoot", n_sobol=64)
    assert res.success and res.objective_value <= 0.01  # % of the step (a local optimum at 0.004 %)
    assert res.solve_statuses() and all(k == "SLSQP exit 0" for k in res.solve_statuses())


def test_certificate_lp_is_not_solved_again_at_a_later_index(tp, monkeypatch):
    """Once the physical-limit LP has found an input that settles by an index (no certificate),
    a design settling later is not put to the LP again; one settling sooner is."""
    import eapopt.tuning.limits as limits
    from eapopt.tuning import search

    search._SETTLES_BY.clear()
    calls = []
    real = limits.settling_possible

    def counting(*a, **k):
        calls.append((a[3], k["tail"]))
        return real(*a, **k)

    monkeypatch.setattr(limits, "settling_possible", counting)
    g = paper_start(tp)
    slow = Candidate(tp, tp.design(gains=g))
    slower = Candidate(tp, tp.design(gains=dict(g, Kp=0.8 * g["Kp"], Ki=0.8 * g["Ki"])))
    assert slow.feasible and slower.feasible and slower.value > slow.value > 1.552
    # the short cut is feasible (no proof): the long one is solved, feasible too
    k = slow.settling_index(tp) - 1
    assert certify_optimal(tp, slow) == "" and calls == [(k, t) for t in search.CERTIFY_TAILS]
    assert certify_optimal(tp, slower) == "" and len(calls) == 2
    assert certify_optimal(tp, slow) == "" and len(calls) == 2
    search._SETTLES_BY.clear()
    assert certify_optimal(tp, slower) == "" and len(calls) == 4


def test_the_certificate_from_the_short_cut_alone(tp, monkeypatch):
    """At the physical limit the LP cut shortest is infeasible already: the longer cut is not
    solved, and the certificate is the one the long cut gives."""
    import eapopt.tuning.limits as limits
    from eapopt.tuning import search

    res = tune(load_problem(default_problem_path("paper")), objective="settling")
    best = Candidate(tp, res.design)
    long_verdict = limits.settling_possible(tp.plants[0], tp.scenarios[0], tp.band, best.settling_index(tp) - 1,
                                            tail=search.CERTIFY_TAILS[-1], segments=tp.segments(0))
    calls = []
    real = limits.settling_possible

    def counting(*a, **k):
        calls.append(k["tail"])
        return real(*a, **k)

    monkeypatch.setattr(limits, "settling_possible", counting)
    search._SETTLES_BY.clear()
    assert long_verdict is False and "proven infeasible" in certify_optimal(tp, best)
    assert calls == [search.CERTIFY_TAILS[0]]


def test_a_screened_design_witnesses_that_an_input_settles(tp_robust, monkeypatch):
    """The fastest screened design (whatever its margins) is an input that settles: the index
    kept is its settling index on the nominal plant (``simulate`` and ``step_metrics``), the
    physical-limit LP agrees that an input settles by it, and a design settling later is not
    put to the LP (the paper design meets paper.toml's constraints, not paper-robust's)."""
    import eapopt.tuning.limits as limits
    from eapopt.tuning import search

    tp = tp_robust
    screen = Screen(tp)
    g = paper_start(tp)
    fast = dict(g, Kp=20.0, Ki=500.0, Ka=50.0)  # paper.toml's certified optimum: Ms > 1.4
    slow = Candidate(tp, tp.design(gains=g))
    scored = screen_points(screen, [("paper", g), ("fast", fast)], 1)
    assert slow.feasible and not Candidate(tp, tp.design(gains=fast)).feasible
    search._SETTLES_BY.clear()
    search._record_witnesses(tp, screen, scored)
    (k_w,) = search._SETTLES_BY.values()
    sc = tp.scenarios[0]
    res = simulate(tp.plants[0], tp.design(gains=fast), sc.r)
    (k0, k1, _half), = tp.segments(0)
    m = step_metrics(sc.t, sc.r, res.y, k0=k0, k_end=k1, band=tp.band)
    assert k_w == round(m.settling_time_s / tp.base.Ts) and k_w < slow.settling_index(tp) - 1
    assert settling_possible(tp.model, sc, tp.band, k_w) is True
    calls = []
    monkeypatch.setattr(limits, "settling_possible", lambda *a, **_k: calls.append(a) or None)
    assert certify_optimal(tp, slow) == "" and calls == []
    search._SETTLES_BY.clear()
    assert certify_optimal(tp, slow) == "" and len(calls) == len(search.CERTIFY_TAILS)  # no proof: every cut


@pytest.mark.slow
def test_a_first_stage_start_at_the_physical_limit_ends_the_search(monkeypatch):
    """On paper.toml the best of the first points screened settles at the physical limit: the
    search ends there, proven, with the design, value and certificate of the whole search."""
    from eapopt.tuning import search

    problem = load_problem(default_problem_path("paper"))
    staged = tune(problem, objective="settling", structure="pi")
    n_first = search.FIRST_STAGE
    monkeypatch.setattr(search, "FIRST_STAGE", 10 ** 6)  # every point screened, as before the stage
    whole = tune(problem, objective="settling", structure="pi")
    assert staged.success and staged.optimality and staged.optimality == whole.optimality
    assert staged.objective_value == whole.objective_value == pytest.approx(1.552)
    assert staged.structures[-1].screened == n_first < whole.structures[-1].screened
    lim = physical_limit(paper_model(), make_tuning_problem(problem, objective="settling").scenarios[0], 0.02)
    assert staged.objective_value == pytest.approx(lim.settling_time_s)


def test_a_settling_nlp_started_at_other_crossovers_solves_as_a_fresh_build(tp):
    """The crossover frequencies enter a settling NLP as starting values only: the NLP built
    for one start, started at another's crossovers, gives the fresh build's solution."""
    from eapopt.tuning.nlp import FreqConstraintSet, LoopNLP

    assert not LoopNLP.uses_grid(tp)  # paper.toml: the PM only, no grid rows
    g = paper_start(tp)
    fs = [FreqConstraintSet(gain=[(0, th)]) for th in (0.004, 0.006)]
    assert fs[0].structure_key(False) == fs[1].structure_key(False) and fs[0].key() != fs[1].key()
    first, fresh = (LoopNLP(tp, f, mode="settling", horizons=[900]) for f in fs)
    shared = first.started_at(fs[1])
    np.testing.assert_array_equal(shared.th_x0, fresh.th_x0)
    assert shared.fgj is first.fgj and first.th_x0[0] == pytest.approx(0.004 / math.pi)
    x0 = tp.scale(tp.design(gains=g))
    a, b = (n.solve(x0, K=500, mu=0.01, max_iter=15) for n in (shared, fresh))
    np.testing.assert_array_equal(a.xs, b.xs)
    assert a.info.status == b.info.status
    own = first.solve(x0, K=500, mu=0.01, max_iter=15)  # from its own crossover: another local solution
    assert not np.allclose(own.xs, a.xs, atol=1e-3)


@pytest.mark.parametrize("n", [16, 64, 256, 1000])
def test_sobol_count_keeps_the_points_per_axis_beyond_four_variables(n):
    for d in range(1, SOBOL_BASE_DIM + 1):
        assert sobol_count(n, d) == n
    for d in range(SOBOL_BASE_DIM + 1, 9):
        m, dense = sobol_count(n, d), n ** (d / SOBOL_BASE_DIM)  # n ** (1 / 4) points per axis
        assert m <= SOBOL_MAX_FACTOR * n
        assert m == SOBOL_MAX_FACTOR * n or dense - 1e-6 <= m < dense + 1
        assert m >= sobol_count(n, d - 1)
    assert sobol_count(0, 6) == 0


def test_a_filtered_structure_screens_more_sobol_points():
    prob = load_problem(default_problem_path("paper"))
    Ts = prob.controller.Ts
    n_sobol = {}
    for s in ("pid", "pidf"):
        tp = make_tuning_problem(prob, objective="settling", structure=s,
                                 bounds=None if s == "pid" else {"Tf": (0.0, 10 * Ts)})
        pts, _ = starting_points(tp, None, 0, 64, False, 0)
        sob = [g for lab, g in pts if lab.startswith("sobol")]
        n_sobol[s] = len(sob)
        assert len({tuple(g[k] for k in tp.free) for g in sob}) == len(sob)
        for g in sob:
            assert all(tp.bounds[k][0] <= g[k] <= tp.bounds[k][1] for k in tp.free)
    assert n_sobol == {"pid": 64, "pidf": sobol_count(64, 5)} and sobol_count(64, 5) > 64


def test_a_grown_screen_checks_the_margins_on_as_many_of_its_points(monkeypatch):
    """The feasible points the screen confirms (``screen_points``' ``n_feasible``) grow with the
    screen: twice ``n_starts`` for up to four free variables, that times the growth beyond."""
    from eapopt.tuning import search as search_mod

    prob = load_problem(default_problem_path("paper"))
    Ts = prob.controller.Ts
    asked = {}

    class Stop(Exception):
        pass

    def record(screen, _points, n_feasible):
        asked[screen.tp.structure] = n_feasible
        raise Stop

    monkeypatch.setattr(search_mod, "screen_points", record)
    for s in ("pid", "pidf"):
        tp = make_tuning_problem(prob, objective="settling", structure=s,
                                 bounds=None if s == "pid" else {"Tf": (0.0, 10 * Ts)})
        with pytest.raises(Stop):
            search_mod.search_space(tp, [("a", tp.clipped({}))], {"n_starts": 3, "n_zoom": 256}, 0.0, False)
    assert asked == {"pid": 6, "pidf": 6 * sobol_count(256, 5) // 256} and asked["pidf"] == 24


def test_a_design_is_simulated_and_its_margins_computed_once_for_its_check_score_and_verification(
        tp_robust, monkeypatch):
    import eapopt.tuning.screen as screen_module
    from eapopt.tuning.constraints import verify_design
    from eapopt.tuning.screen import FAST_GRID, TRAJECTORY_MEMO_SIZE

    tp = tp_robust
    screen = Screen(tp)
    g = tp.clipped({"Kp": 0.65, "Ki": 11.7, "Ka": 50.0})
    pid = tp.design(gains=g)
    ref_pvs, ref_checks = verify_design(tp, pid, FAST_GRID, Screen(tp).sim_result)  # another screen: no memo shared
    calls = {"margins": 0, "simulate": 0}
    real_margins, real_simulate = screen_module.margins, screen.sim.simulate

    def counted_margins(*a, **k):
        calls["margins"] += 1
        return real_margins(*a, **k)

    def counted_simulate(*a, **k):
        calls["simulate"] += 1
        return real_simulate(*a, **k)

    monkeypatch.setattr(screen_module, "margins", counted_margins)
    monkeypatch.setattr(screen.sim, "simulate", counted_simulate)
    ok = screen.margins_ok(g)
    value = screen.score(g, check=False)[1]
    cands = [Candidate(tp, tp.design(gains=g), FAST_GRID, screen) for _ in range(2)]
    assert calls == {"margins": len(tp.plants), "simulate": len(tp.plants) * len(tp.scenarios)}
    assert cands[0].checks == ref_checks == cands[1].checks and cands[0].value == value
    assert ok == all(c.ok for c in ref_checks if c.key not in ("steady_state_error", "overshoot_pct", "peak_u"))
    for got, ref in zip(cands[0].pvs, ref_pvs):
        assert repr(got.margins) == repr(ref.margins)  # nan where a loop has no phase crossover
        for a, b in zip(got.sims, ref.sims):
            np.testing.assert_array_equal(a.y, b.y)
            np.testing.assert_array_equal(a.usat, b.usat)
    for k in range(TRAJECTORY_MEMO_SIZE + 3):  # the trajectories kept are bounded
        screen.score(tp.clipped({"Kp": 0.65 + 0.01 * k, "Ki": 11.7, "Ka": 50.0}), check=False)
    assert len(screen._sims) <= TRAJECTORY_MEMO_SIZE + 1
