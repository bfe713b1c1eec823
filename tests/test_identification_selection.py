"""Honest verdicts, the choice among minima, exact cancellations, delays and order selection."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt.cli import main
from eapopt.errors import IdentificationError
from eapopt.identification import fit
from eapopt.identification.delay import estimate_delay
from eapopt.identification.order_selection import default_grid, select_order
from eapopt.identification.selection import indistinguishable_threshold

TS = 0.01


def _binary(seed, n):
    return np.sign(np.random.default_rng(seed).standard_normal(n))


def _delayed(seed=0, n=2000, nk=2, sigma=0.3):
    """ARMAX(2, 2, 2) with a delay of nk samples, binary input."""
    rng = np.random.default_rng(seed)
    u = _binary(seed, n)
    y = lfilter(np.r_[np.zeros(nk), 1.0, 0.5], [1, -1.5, 0.7], u)
    y = y + lfilter([1, -1, 0.2], [1, -1.5, 0.7], sigma * rng.standard_normal(n))
    return ea.IOData(t=np.arange(n) * TS, u=u, y=y, name=f"delay{nk}-{seed}")


# ------------------------------------------------------------------- the delay
@pytest.mark.slow
def test_delay_of_two_samples_found_by_nk_auto_and_by_order_selection(tmp_path, capsys):
    d = _delayed()
    est = estimate_delay(d)
    assert est.nk == 2 and est.determined and est.plausible == (2,)
    assert all(v > est.limit for k, v in enumerate(est.lr) if k != 2)
    assert est.limit == pytest.approx(3.841, abs=1e-3)  # chi2(1), 95 %
    r = fit(d, "armax", (2, 2, 2, "auto"), n_random=0)
    assert r.orders == {"na": 2, "nb": 2, "nc": 2, "nk": 2} and r.model.nk == 2
    assert r.delay is not None and "determined" in r.summary()
    # the CLI
    p = tmp_path / "d.csv"
    ea.save_data(d, p)
    assert main(["fit", str(p), "--orders", "2", "2", "2", "0", "--nk", "auto", "--quiet", "--random", "0"]) == 0
    assert capsys.readouterr().out.startswith("armax (2, 2, 2, 2): loss ")
    # order selection sweeps nk = 0..3 by default and finds 2
    grid = default_grid(("armax",), max_order=2)
    assert {o[-1] for _, o in grid} == {0, 1, 2, 3}
    sel = select_order(d, grid=grid, progress=False, n_random=0)
    assert sel.best.orders == (2, 2, 2, 2)


def test_delay_bad_input(tmp_path, capsys):
    d = _delayed(n=200)
    with pytest.raises(IdentificationError, match="leaves too little of the 200-sample record"):
        estimate_delay(d, max_nk=190)
    with pytest.raises(IdentificationError, match="constant"):
        estimate_delay(d.replace(u=np.ones(200)))
    p = tmp_path / "d.csv"
    ea.save_data(d, p)
    assert main(["fit", str(p), "--orders", "2", "2", "2", "0", "--nk", "-1"]) == 2
    assert "--nk must be >= 0" in capsys.readouterr().err


def test_smooth_input_leaves_the_delay_undetermined():
    t = np.arange(3000) * 0.004
    u = 7 * np.sin(2 * np.pi * (0.01 * t + 0.5 * 0.99 * t**2 / 12.0))  # a slow chirp, 250 Hz sampling
    y = lfilter([0.0275, -0.0516, 0.0242], [1, -0.9644, -0.9194, 0.8845], u)
    y = y + 1e-3 * np.random.default_rng(1).standard_normal(t.size)
    est = estimate_delay(ea.IOData(t=t, u=u, y=y), na=3, nb=3)
    assert not est.determined and len(est.plausible) > 1 and est.nk == min(est.plausible)


# ------------------------------------------------------------ honest verdicts
def test_unstable_diverging_model_is_never_ok():
    n = 600
    u = _binary(2, n)
    y = lfilter([0, 1.0, 0.5], [1, -1.5, 0.7], u) + 0.05 * np.random.default_rng(2).standard_normal(n)
    d = ea.IOData(t=np.arange(n) * TS, u=u, y=y, name="stable")
    bad = ea.PolynomialModel("armax", TS, A=[1, -2.6, 1.69], B=[1.0, 0.5], C=[1, 0.1], nk=1)  # poles 1.3, 1.3
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy warning reaches the user
        # A held at the unstable start by bounds: the returned plant is unstable and diverges
        r = fit(d, "armax", (2, 2, 1, 1), starts=(bad,), n_random=0, bounds={"a1": (-2.6, -2.6), "a2": (1.69, 1.69)})
    assert not r.ok
    assert any(f.startswith("unstable plant (largest pole") for f in r.flags)
    assert any(f.startswith("diverging simulation") for f in r.flags)
    assert any(f.startswith("negative simulation fit") for f in r.flags)
    assert r.to_dict()["ok"] is False and r.to_dict()["flags"] == list(r.flags)
    assert any(w.startswith("the returned model is not trustworthy") for w in r.warnings)
    text = r.summary()
    assert "verdict: NOT TRUSTWORTHY" in text
    assert "e+" in text.split("Fit (simulation, estimation data): ")[1].split("\n")[0]  # 5 digits, not 30


def test_quiet_cli_prints_warning_not_ok(tmp_path, capsys):
    n = 400
    rng = np.random.default_rng(4)
    u = _binary(4, n)
    # an unstable process: its ARX model is unstable too (fitted honestly, never called "ok")
    y = lfilter([0, 1.0], [1, -1.02], u + 0.1 * rng.standard_normal(n))
    p = tmp_path / "walk.csv"
    ea.save_data(ea.IOData(t=np.arange(n) * TS, u=u, y=y), p)
    out = tmp_path / "m.json"
    rc = main(["fit", str(p), "--structure", "arx", "--orders", "1", "1", "1", "--quiet", "--out", str(out)])
    line = capsys.readouterr().out.strip().splitlines()[0]
    assert rc == 0 and "NOT TRUSTWORTHY (unstable plant" in line and not line.endswith("ok")
    doc = json.loads(out.read_text())
    assert doc["ok"] is False and doc["flags"]


# --------------------------------------------------------- exact cancellations
def test_exact_cancellation_is_flagged_and_the_lower_order_wins():
    """The issue's case: BJ(3,1,1,3,0) on the paper's chirp keeps the continuation's cancelled pair at
    -0.9 (|dz| ~ 1e-13): said, and order selection prefers BJ(2,1,1,2,0), which fits identically."""
    from eapopt.identification import default_data_path

    d = ea.load_data(default_data_path("eap_chirp.csv"))
    r = fit(d, "bj", (3, 1, 1, 3, 0), starts=("lower",), n_random=0)
    sel = [c for c in r.candidates if c.selected][0]
    assert any(f.startswith("exactly cancelled pair") for f in sel.flags), sel.flags
    assert any("the data support one order less" in w for w in r.warnings)
    grid = [("bj", (2, 1, 1, 2, 0)), ("bj", (3, 1, 1, 3, 0))]
    os_ = select_order(d, grid=grid, progress=False, starts=("lower",), n_random=0)
    assert os_.best.orders == (2, 1, 1, 2, 0)
    row3 = [row for row in os_.rows if row.orders == (3, 1, 1, 3, 0)][0]
    assert any("exactly cancelled" in f for f in row3.flags) and not row3.trustworthy
    assert "FLAGGED" in os_.table()


def test_order_selection_prefers_fewer_parameters_on_ties():
    d = _delayed(seed=3, nk=1)
    grid = [("armax", (2, 2, 2, 1)), ("armax", (3, 3, 3, 1)), ("armax", (4, 4, 4, 1))]
    sel = select_order(d, grid=grid, progress=False, n_random=0)
    assert sel.best.orders == (2, 2, 2, 1)
    assert "fewest parameters win" in sel.ranking
    assert all(row.trustworthy for row in sel.rows)


def test_likelihood_ratio_threshold():
    assert indistinguishable_threshold(9) == pytest.approx(16.919, abs=1e-3)  # chi2(9) 95 %
    assert indistinguishable_threshold(1, alpha=0.01) == pytest.approx(6.635, abs=1e-3)
