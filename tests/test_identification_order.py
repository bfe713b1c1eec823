"""Order selection."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt.errors import DataError, IdentificationError
from eapopt.identification.order_selection import default_grid, select_order


def _data(seed, n=1500):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal(n))
    y = lfilter([0, 1, 0.5], [1, -1.5, 0.7], u) + lfilter([1, -1, 0.2], [1, -1.5, 0.7], 0.3 * rng.standard_normal(n))
    return ea.IOData(t=np.arange(n) * 0.01, u=u, y=y, name=f"s{seed}")


def test_order_sweep_finds_true_order_with_progress(capsys):
    grid = [("armax", (1, 1, 1, 1)), ("armax", (2, 2, 2, 1)), ("armax", (3, 3, 3, 1)), ("arx", (2, 2, 1)),
            ("oe", (400, 400, 0))]
    sel = select_order(_data(0), validation=_data(1), grid=grid, n_random=0)
    err = capsys.readouterr().err
    assert "[1/5] armax (1, 1, 1, 1)" in err and "[5/5]" in err
    assert sel.best.structure == "armax" and sel.best.orders[:3] in ((2, 2, 2), (3, 3, 3))
    assert sel.by_criterion["bic"].orders == (2, 2, 2, 1)
    bad = [r for r in sel.rows if r.error]
    assert len(bad) == 1 and "need at least" in bad[0].error
    assert "ranked by mean validation" in sel.table()
    assert sel.to_dict()["best"]["structure"] == "armax"


def test_default_grid_forms():
    g = default_grid(("armax", "oe", "bj", "ar"), max_order=2, nk=(0,))
    assert ("armax", (2, 2, 2, 0)) in g and ("oe", (1, 1, 0)) in g and ("bj", (2, 1, 1, 2, 0)) in g
    assert ("ar", (1,)) in g
    with pytest.raises(IdentificationError, match=r"oe orders are \(nb, nf, nk\) \(3 numbers\); got 4"):
        select_order(_data(0), grid=[("oe", (1, 1, 1, 1))])


@pytest.mark.slow
def test_paper_order_selection():
    from eapopt.identification import default_data_path

    try:
        d = ea.load_data(default_data_path())
        v = [ea.load_data(default_data_path("eap_chirp_val.csv")), ea.load_data(default_data_path("eap_step_val.csv"))]
    except DataError:
        pytest.skip("embedded data missing")
    sel = select_order(d, validation=v, grid=default_grid(("armax",), max_order=4, nk=(0, 1)), progress=False)
    best = sel.best
    # the 3rd-order ARMAX with nk = 0 is within 0.5 point of the best validation fit
    third = [r for r in sel.rows if r.orders == (3, 3, 3, 0)][0]
    assert third.validation_fit >= best.validation_fit - 0.5
    # with direct feedthrough (nk = 0) better than with a delay at the same order
    assert third.validation_fit > [r for r in sel.rows if r.orders == (3, 3, 3, 1)][0].validation_fit - 0.05


@pytest.mark.parametrize("offsets", ["mean", "initial", "none"])
def test_the_sweep_removes_the_operating_point_the_options_name(offsets):
    """Each row is the fit ``fit`` gives with the same options: the sweep removes the
    operating point ``offsets`` names (here a 0.4 V drive bias and a 3.2 mm sensor offset on a
    record that starts moving), not the default's."""
    rng = np.random.default_rng(7)
    n = 1500
    du = np.repeat(np.sign(rng.standard_normal(n // 10)), 10)
    y = 3.2 + lfilter([0, 0.2], [1, -0.9], du) + 0.01 * rng.standard_normal(n)
    data = ea.IOData(t=np.arange(n) * 0.01, u=0.4 + du, y=y, name="biased")
    opts = ea.FitOptions.of(offsets=offsets, n_random=0)
    sel = select_order(data, grid=[("oe", (1, 1, 1))], options=opts, progress=False)
    direct = ea.fit(data, "oe", (1, 1, 1), options=opts)
    assert sel.rows[0].loss == pytest.approx(direct.loss, rel=1e-9)
    assert sel.rows[0].fit_percent == pytest.approx(direct.fit_percent, rel=1e-9)
    auto = ea.fit(data, "oe", (1, 1, 1), options=ea.FitOptions.of(n_random=0))
    assert abs(auto.loss - direct.loss) > 1e-3 * direct.loss   # the options matter on this record


def test_a_sweep_whose_every_row_is_flagged_says_so(tmp_path, capsys):
    """Every row fitted but flagged (a validation record the model cannot follow): the error
    says that, and what to check, instead of "no order could be fitted"; no model written."""
    from eapopt.cli import main

    est, val = _data(0), _data(1)
    ea.save_data(est, tmp_path / "est.csv")
    ea.save_data(ea.IOData(t=val.t, u=val.u, y=-val.y, name="flipped"), tmp_path / "val.csv")
    out = tmp_path / "m.json"
    rc = main(["fit", str(tmp_path / "est.csv"), "--structure", "oe", "--select-order", "2", "--max-nk", "1",
               "--validate", str(tmp_path / "val.csv"), "--random", "0", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2 and not out.exists()
    assert err.startswith("eapopt: error: every order of the sweep fitted, and each of the 4 is flagged")
    assert "negative simulation fit" in err and "--offsets" in err
