"""A loop that diverges partway through its horizon: refused in one line wherever a response is
printed or written, counted as a failure (inf metrics, never NaN) by the Monte-Carlo verification."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import eapopt as ea
from eapopt._util.double_range import MAX_COEFFICIENT
from eapopt.errors import DesignError, SimulationOverflowError
from eapopt.sweeps.montecarlo import monte_carlo
from eapopt.tuning.robust import ModelCovariance

#: y[k] = a y[k-1] + b u[k-1]; under u = Kp (r - y) the closed loop is y[k] = (a - b Kp) y[k-1] + b Kp r.
A1, B0, TS = 0.9, 0.1, 0.01


def _plant():
    return ea.PolynomialModel("oe", TS, B=(B0,), F=(1.0, -A1), nk=1, units=("V", "mm"))


def _first_overflow(kp: float, r: float, n: int) -> tuple[int, str]:
    """The first sample (and signal) beyond MAX_COEFFICIENT, from the closed form of the P loop."""
    pole = A1 - B0 * kp
    c = B0 * kp * r / (1.0 - pole)
    for k in range(n):
        y = c * (1.0 - pole ** k)  # y[0] = 0: the plant has a one-sample delay
        e = r - y
        u = kp * e
        for name, v in (("y", y), ("ym", y), ("u", u), ("usat", u), ("e", e)):
            if abs(v) > MAX_COEFFICIENT:
                return k, name
    raise AssertionError("no overflow within the horizon")


@pytest.mark.parametrize("kp", [30.0, -15.0])
def test_simulate_refuses_a_loop_that_overflows_partway(kp):
    pid = ea.PID(Kp=kp, Ki=0.0, Kd=0.0, Ts=TS)
    n = 2000
    k_exp, sig_exp = _first_overflow(kp, 1.0, n)
    with pytest.raises(SimulationOverflowError) as ei:
        ea.simulate(_plant(), pid, np.ones(n))
    exc = ei.value
    assert exc.sample == k_exp and exc.signal == sig_exp
    assert exc.t_s == pytest.approx(k_exp * TS)
    assert isinstance(exc, DesignError) and "\n" not in str(exc)
    assert f"sample {k_exp} of {n}" in str(exc)
    # the partial response is the closed form up to the overflow
    pole = A1 - B0 * kp
    kk = np.arange(k_exp)
    y_exact = B0 * kp / (1 - pole) * (1 - pole ** kk)
    np.testing.assert_allclose(exc.result.y[:k_exp], y_exact, rtol=1e-9, atol=1e-12)
    # a horizon that ends before the overflow is an ordinary (finite) response
    short = ea.simulate(_plant(), pid, np.ones(k_exp - 5))
    assert np.all(np.isfinite(short.u)) and np.max(np.abs(short.u)) > 1e140


def test_simulate_refuses_inputs_beyond_a_double():
    pid = ea.PID(Kp=0.5, Ki=1.0, Kd=0.0, Ts=TS)
    with pytest.raises(DesignError, match="reference reaches 1e"):
        ea.simulate(_plant(), pid, np.full(50, 1e200))
    with pytest.raises(DesignError, match="noise reaches"):
        ea.simulate(_plant(), pid, np.ones(50), noise=1e160)
    with pytest.raises(DesignError, match="load has NaN"):
        ea.simulate(_plant(), pid, np.ones(50), load=math.nan)


def test_evaluate_names_design_scenario_and_pole():
    pid = ea.PID(Kp=30.0, Ki=0.0, Kd=0.0, Ts=TS)
    with pytest.raises(SimulationOverflowError, match=r"on scenario 'long': the closed loop diverges .*modulus 2\.1"):
        ea.evaluate(_plant(), pid, [ea.step(1.0, duration=20.0, name="long")])


def test_verify_counts_unstable_draws_as_failures_with_inf_metrics():
    m = _plant()
    cov = ModelCovariance(m, np.array([-A1, B0]), np.diag([1e-8, 1e-8]), ("f1", "b0"))
    sc = ea.step(1.0, duration=20.0, name="long")
    bad = monte_carlo(ea.PID(Kp=30.0, Ki=0.0, Kd=0.0, Ts=TS), cov, draws=12, scenarios=[sc], chunk=6)
    (row,) = bad.rows
    assert row.fraction_stable == 0.0 and row.fraction_settled == 0.0
    assert row.pm_deg == (-math.inf,) * 3 and row.ms == (math.inf,) * 3 and row.settling_s == (math.inf,) * 3
    assert "nan" not in bad.table()
    good = monte_carlo(ea.PID(Kp=2.0, Ki=5.0, Kd=0.0, Ts=TS), cov, draws=12, scenarios=[sc], chunk=6)
    (row,) = good.rows
    assert row.fraction_stable == 1.0 and all(math.isfinite(v) for v in row.pm_deg + row.ms + row.settling_s)
    margins_only = monte_carlo(ea.PID(Kp=30.0, Ki=0.0, Kd=0.0, Ts=TS), cov, draws=4, chunk=4)
    assert "nan" not in margins_only.table() and "not measured" in margins_only.table()


# ---------------------------------------------------------------------------- real processes
def _eapopt(*args, cwd):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "eapopt.cli", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def unstable_case(tmp_path_factory):
    """lin.json: an unstable linear loop (no drive limits) on a stable plant; run.json: a stable linear loop
    on an unstable plant whose drive limits cannot hold it (the saturated loop runs away)."""
    d = tmp_path_factory.mktemp("ovf")
    ea.save_model(_plant(), d / "stable.json")
    ea.save_design(ea.PID(Kp=30.0, Ki=0.0, Kd=0.0, Ts=TS), d / "lin.json")
    runaway = ea.PolynomialModel("oe", TS, B=(0.01,), F=(1.0, -1.2), nk=1, units=("V", "mm"))
    ea.save_model(runaway, d / "m.json", extra={"parameter_names": ["f1", "b0"],
                                                "covariance": [[1e-8, 0.0], [0.0, 1e-10]]})
    ea.save_design(ea.PID(Kp=30.0, Ki=0.0, Kd=0.0, Ts=TS, u_min=-1.0, u_max=1.0), d / "run.json")
    r = _eapopt("problem", "new", "--model", "m.json", "--drive", "-1", "1", "--step", "0.04", "--duration", "30",
                "--out", "p.toml", cwd=d)
    assert r.returncode == 0, r.stderr
    return d


@pytest.mark.parametrize("argv", [
    ["simulate", "lin.json", "--model", "stable.json", "--step", "1", "--duration", "30"],
    ["simulate", "run.json", "--problem", "p.toml", "--plot", "figs"],
    ["compare", "run.json", "--problem", "p.toml", "--out", "cmp"],
    ["compare", "lin.json", "--model", "stable.json", "--out", "cmp"],
    ["rig", "open-loop", "--model", "m.json", "--duration", "100", "--out", "x.csv"],
])
def test_cli_refuses_a_diverging_response_in_one_line(unstable_case, argv):
    before = set(os.listdir(unstable_case))
    r = _eapopt(*argv, cwd=unstable_case)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(err) == 1 and err[0].startswith("eapopt: error: "), r.stderr
    assert "diverges" in err[0] or "leaves what a double carries" in err[0], err[0]
    assert "Traceback" not in r.stderr and "RuntimeWarning" not in r.stderr
    assert set(os.listdir(unstable_case)) == before


def test_cli_verify_counts_a_runaway_as_never_settled(unstable_case):
    r = _eapopt("verify", "run.json", "--model", "m.json", "--problem", "p.toml", "--draws", "8", "--workers", "1",
                "--out", "v.json", cwd=unstable_case)
    assert r.returncode == 0, r.stderr
    assert "nan" not in r.stdout.lower() and "inf / inf / inf" in r.stdout
    rows = json.loads((unstable_case / "v.json").read_text())["rows"]
    assert rows[0]["fraction_stable"] == 1.0 and rows[0]["fraction_settled"] == 0.0
    (unstable_case / "v.json").unlink()
