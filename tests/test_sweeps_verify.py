"""Monte-Carlo verification over a fit's covariance (and its alternatives); order selection on the executor."""

from __future__ import annotations

import json

import numpy as np
import pytest

import eapopt as ea
from eapopt._util.executor import SerialExecutor, make_executor, task_seed
from eapopt.cli import main
from eapopt.errors import SweepError, TuningError
from eapopt.identification.order_selection import default_grid, select_order
from eapopt.loop.stability_margins import margins
from eapopt.sweeps.montecarlo import QUANTILES, monte_carlo
from eapopt.tuning.robust import load_model_covariance, model_from_theta


@pytest.fixture(scope="module")
def short_data():
    """The shipped chirp record (its first 10 s alone excite one frequency: too little for order 3)."""
    return ea.load_data(ea.default_data_path("eap_chirp.csv"))


@pytest.fixture(scope="module")
def case(short_data, tmp_path_factory):
    """A model fitted from data (with its covariance) and a design tuned on that model."""
    folder = tmp_path_factory.mktemp("verify")
    res = ea.fit(short_data, "armax", (3, 3, 3, 0), n_random=0)
    extra = res.model_json_extra()
    ea.save_model(res.model, folder / "m-alternatives.json", extra=extra)  # as eapopt fit --out writes it
    ea.save_model(res.model, folder / "m.json", extra={k: v for k, v in extra.items() if k != "alternatives"})
    tuned = ea.tune(ea.load_problem(ea.default_problem_path("paper")), model=res.model, n_sobol=16, n_random=0)
    ea.save_design(tuned.design, folder / "d.json")
    return folder, res


@pytest.mark.slow
def test_draws_match_an_independent_recomputation(case):
    folder, _ = case
    res = monte_carlo(folder / "d.json", folder / "m.json", draws=60, chunk=25,
                      problem=ea.default_problem_path("paper"))
    (row,) = res.rows
    assert row.draws == 60 and row.not_built == 0 and res.scenarios == ("step-0.8mm",)
    # chunk 1 redrawn by hand: its seed is the task's key's, 25 draws from N(theta, covariance)
    mc = load_model_covariance(folder / "m.json")
    pid = ea.load_design(folder / "d.json")
    rng = np.random.default_rng(task_seed("verify/fitted model/1", 0))
    mine = [margins(model_from_theta(mc.model, mc.parameter_names,
                                             rng.multivariate_normal(mc.theta, mc.covariance)), pid)
            for _ in range(25)]
    s = res.samples["fitted model"]
    assert s["stable"][25:50].astype(bool).tolist() == [m.closed_loop_stable for m in mine]
    pm = [m.phase_margin_deg if m.closed_loop_stable else -np.inf for m in mine]  # unstable: no margin at all
    assert s["pm_deg"][25:50].tolist() == pm
    assert row.fraction_stable == pytest.approx(np.mean(s["stable"]))
    assert row.pm_deg[0] <= row.pm_deg[1] <= row.pm_deg[2] and len(row.pm_deg) == len(QUANTILES)
    assert row.fraction_settled <= row.fraction_stable and row.settling_s[0] <= row.settling_s[2]
    d = res.to_dict()["rows"][0]
    assert set(d["pm_deg"]) == {"q05", "q50", "q95"} and d["draws"] == 60


@pytest.mark.slow  # over 3 s on 2 cores (test_executor.py covers dask in the default run): CI runs it -m slow
def test_dask_cluster_equals_serial(case, dask_scheduler):
    folder, _ = case
    a = monte_carlo(folder / "d.json", folder / "m.json", draws=40, chunk=10)
    with make_executor(scheduler=dask_scheduler) as ex:
        b = monte_carlo(folder / "d.json", folder / "m.json", draws=40, chunk=10, executor=ex)
    for k in ("stable", "pm_deg", "ms"):
        assert np.array_equal(a.samples["fitted model"][k], b.samples["fitted model"][k], equal_nan=True)


def test_the_fits_own_alternatives_are_verified_too(case):
    """``eapopt fit --out`` writes the minima the data cannot rule out; each is a row (the model as fitted)."""
    folder, fitres = case
    res = monte_carlo(folder / "d.json", folder / "m-alternatives.json", draws=5, chunk=5)
    assert len(fitres.alternatives) >= 1
    assert [r.draws for r in res.rows] == [5] + [1] * len(fitres.alternatives)
    pid = ea.load_design(folder / "d.json")
    for row, alt in zip(res.rows[1:], fitres.alternatives):
        assert row.source.startswith("alternative") and alt.start in row.source
        assert row.fraction_stable == float(margins(alt.model, pid).closed_loop_stable)


def test_alternatives_are_drawn_from_too(case):
    folder, fitres = case
    d = json.loads((folder / "m.json").read_text())
    fixed = {k: d[k] for k in ("kind", "structure", "Ts", "nk", "A", "B", "C")}
    d["alternatives"] = [{"name": "fixed alternative", "model": fixed},
                         {"name": "drawn alternative", "model": fixed, "covariance": d["covariance"],
                          "parameter_names": d["parameter_names"]}]
    (folder / "alt.json").write_text(json.dumps(d))
    res = monte_carlo(folder / "d.json", folder / "alt.json", draws=20, chunk=20)
    assert [(r.source, r.draws) for r in res.rows] == [("fitted model", 20), ("fixed alternative", 1),
                                                       ("drawn alternative", 20)]
    nominal = margins(fitres.model, ea.load_design(folder / "d.json"))
    assert res.rows[1].fraction_stable == float(nominal.closed_loop_stable)
    # the same covariance and seed key prefix differ by the source label: other draws, same statistics' kind
    assert not np.array_equal(res.samples["fitted model"]["ms"], res.samples["drawn alternative"]["ms"],
                              equal_nan=True)
    # a FitResult works as the source too: the fit, then each of its alternatives as it is
    rows = monte_carlo(folder / "d.json", fitres, draws=5).rows
    assert [r.source for r in rows] == ["fitted model"] + [f"alternative {i} ({a.start})"
                                                           for i, a in enumerate(fitres.alternatives, 1)]


def test_bad_inputs(case, tmp_path, capsys):
    folder, _ = case
    with pytest.raises(SweepError, match="--draws must be a whole number >= 1, got 0"):
        monte_carlo(folder / "d.json", folder / "m.json", draws=0)
    with pytest.raises(TuningError, match="no parameter covariance"):
        monte_carlo(folder / "d.json", ea.default_problem_path("paper").parent / "models" / "paper-eq3.json", draws=5)
    assert main(["verify", str(folder / "d.json"), "--model", str(folder / "m.json"), "--draws", "-3"]) == 2
    assert main(["verify", str(folder / "d.json"), "--model", str(tmp_path / "none.json")]) == 2
    assert "no such model file" in capsys.readouterr().err


@pytest.mark.slow  # 2 s of CPU: CI runs it with -m slow
def test_cli_verify(case, tmp_path, capsys):
    folder, _ = case
    out = tmp_path / "mc.json"
    assert main(["verify", str(folder / "d.json"), "--model", str(folder / "m.json"), "--draws", "30",
                 "--workers", "1", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "Monte-Carlo verification of tuned: 30 plant draws" in cap.out and "stable %" in cap.out
    assert json.loads(out.read_text())["rows"][0]["draws"] == 30


def test_order_selection_on_the_executor_equals_serial(short_data):
    grid = default_grid(("arx",), max_order=2)
    a = select_order(short_data, grid=grid, progress=False, n_random=0)
    b = select_order(short_data, grid=grid, progress=False, n_random=0, executor=SerialExecutor())
    # the same rows in the same order; the numbers to rounding (a task runs with one BLAS thread, the
    # in-process fits with the library's threads: sums in another order on older BLAS builds)
    assert [(r.structure, r.orders) for r in a.rows] == [(r.structure, r.orders) for r in b.rows]
    assert a.best.orders == b.best.orders
    for ra, rb in zip(a.rows, b.rows):
        assert ra.loss == pytest.approx(rb.loss, rel=1e-9) and ra.bic == pytest.approx(rb.bic, rel=1e-9, abs=1e-9)
    bad = select_order(short_data, grid=[("arx", (2, 2, 0)), ("oe", (9, 9, 0))], progress=False, n_random=0,
                       executor=SerialExecutor(), max_iter=1)
    assert len(bad.rows) == 2


def test_the_number_of_plants_said_is_the_number_run(case, tmp_path, capsys):
    """A fit with alternatives: the covariance gives --draws plants, each alternative without a
    covariance one; the count printed before the run is the count the result holds."""
    folder, _ = case
    out = tmp_path / "mc.json"
    assert main(["verify", str(folder / "d.json"), "--model", str(folder / "m-alternatives.json"), "--draws", "7",
                 "--workers", "1", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    said = int(cap.err.split("eapopt verify: ")[1].split(" plant")[0])
    run = sum(r["draws"] for r in json.loads(out.read_text())["rows"])
    assert said == run and f"Monte-Carlo verification of tuned: {run} plant draws" in cap.out
    assert "7 draws from the covariance of fitted model" in cap.err
