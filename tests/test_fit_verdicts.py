"""Verdicts beside failed residual tests, and order selection that ranks such rows last."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt.cli import main
from eapopt.identification.order_selection import OrderRow, _ranked, select_order

TS = 0.01


def _second_order(seed=0, n=1500, sigma=0.05):
    """An OE plant with two real poles (0.9, 0.6) and white output noise: a first-order fit cannot explain it."""
    rng = np.random.default_rng(seed)
    u = np.repeat(np.sign(rng.standard_normal(n // 5 + 1)), 5)[:n]
    y = lfilter([0, 0.2, 0.1], np.poly([0.9, 0.6]), u) + sigma * rng.standard_normal(n)
    return ea.IOData(t=np.arange(n) * TS, u=u, y=y, name=f"two-poles-{seed}")


def test_failed_residuals_are_not_ok_and_say_why():
    d = _second_order()
    low = ea.fit(d, "oe", (1, 1, 1), n_random=0)
    assert low.solver.success and not low.flags  # stable, converged, positive fit ...
    assert not low.residuals.passed and not low.ok  # ... but the residuals fail: not "ok"
    assert low.verdict.startswith("RESIDUALS FAIL: ") and "does not explain the data" in low.verdict
    assert "more order" in low.verdict and "not linear" in low.verdict
    assert f"verdict: {low.verdict}" in low.summary()
    js = low.model_json_extra()
    assert js["ok"] is False and js["verdict"] == low.verdict
    right = ea.fit(d, "oe", (2, 2, 1), n_random=0)
    assert right.residuals.passed and right.ok and right.verdict.startswith("ok (converged")


def test_quiet_line_names_the_residual_failure(tmp_path, capsys):
    p = tmp_path / "two.csv"
    ea.save_data(_second_order(1), p)
    out = tmp_path / "m.json"
    assert main(["fit", str(p), "--structure", "oe", "--orders", "1", "1", "1", "--random", "0", "--quiet",
                 "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[0]
    assert "residuals FAIL" in line and "RESIDUALS FAIL: " in line and not line.endswith(", ok")
    doc = json.loads(out.read_text())
    assert doc["ok"] is False and doc["verdict"].startswith("RESIDUALS FAIL")


def _row(orders, bic, passes, n_p):
    return OrderRow("oe", orders, n_p, 1.0, bic, bic, bic, 1.0, 90.0, math.nan, math.nan, passes, False, 0.0)


def test_rows_whose_residuals_fail_rank_below_passing_ones_whatever_their_bic():
    fail_low_bic = _row((2, 2, 2), -5000.0, False, 4)
    pass_high_bic = _row((3, 3, 2), -3438.0, True, 6)
    sel = _ranked([fail_low_bic, pass_high_bic], with_validation=False)
    assert sel.best is pass_high_bic and sel.rows == (pass_high_bic, fail_low_bic)
    assert "residual tests fail after those that pass" in sel.ranking
    only_failing = _ranked([fail_low_bic], with_validation=False)
    assert only_failing.best is fail_low_bic and "no row passes the residual tests" in only_failing.table()


def test_order_selection_prefers_the_order_that_explains_the_data():
    sel = select_order(_second_order(2), grid=[("oe", (1, 1, 1)), ("oe", (2, 2, 1))], progress=False, n_random=0)
    assert sel.best.orders == (2, 2, 1) and sel.best.residuals_pass
    assert [r.orders for r in sel.rows] == [(2, 2, 1), (1, 1, 1)] and not sel.rows[1].residuals_pass
    assert "no row passes" not in sel.table()


@pytest.mark.parametrize("structure, orders", [("armax", (3, 3, 3, 0))])
def test_paper_fit_still_ok(structure, orders):
    from eapopt.identification import default_data_path

    r = ea.fit(ea.load_data(default_data_path()), structure, orders)
    assert r.residuals.passed and r.ok and r.verdict.startswith("ok (converged")


def _integrating_record(seed=3, n=3000, level=0.3):
    """A 1 kHz position stage 25/(s (0.015 s + 1)) around zero mean drive, its record starting
    ``level`` away from the operating point the fit removes (an integrator rests anywhere)."""
    import control as ct

    rng = np.random.default_rng(seed)
    du = np.repeat(np.sign(rng.standard_normal(n // 8 + 1)), 8)[:n]
    du -= du.mean()
    g = ea.from_control(ct.tf([25.0], [0.015, 1.0, 0.0]), Ts=1e-3)
    y = g.simulate(du) + level + 0.02 * rng.standard_normal(n)
    y -= y.mean()
    return ea.IOData(t=np.arange(n) * 1e-3, u=du, y=y, name="stage")


def test_the_advice_of_failed_residuals_fits_the_structure_and_an_integrator():
    """An OE fit of an integrating stage from rest fails the whiteness test because the
    record's initial level stays in every residual: the verdict says to estimate the initial
    conditions, which makes the residuals pass; an ARMAX fit is not told to fit ARMAX."""
    d = _integrating_record()
    zero = ea.fit(d, "oe", (2, 2, 1), n_random=0, offsets="none")
    assert not zero.residuals.passed
    from eapopt.identification.result import residual_failure

    advice = residual_failure(zero.residuals, structure="oe", initial="zero", model=zero.model)
    assert "--initial estimate" in advice and "OE has no noise model" in advice
    # the verdict carries it unless the solver reports a stall first (older CasADi/numpy stop on this
    # ill-conditioned integrator at the same loss, to 12 digits, and say NOT CONVERGED)
    assert advice in zero.verdict or zero.verdict.startswith("NOT CONVERGED")
    est = ea.fit(d, "oe", (2, 2, 1), offsets="none", initial="estimate")
    assert est.residuals.passed and est.ok and est.loss < 0.1 * zero.loss
    low = ea.fit(_second_order(), "armax", (1, 1, 1, 1), n_random=0)
    assert not low.residuals.passed and "ARMAX/BJ" not in low.verdict and "more order" in low.verdict
    assert "--initial" not in low.verdict
