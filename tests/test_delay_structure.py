"""``nk = "auto"`` decided on the fitted structure's own sweep, not on ARX's alone."""

from __future__ import annotations

import pytest
from dead_time_plant import record

import eapopt as ea
from eapopt.cli import main
from eapopt.identification.delay import estimate_delay

TRUE_NK = 5  # 2 s of dead time at Ts = 0.5 s, and the zero-order hold's sample


@pytest.fixture(scope="module")
def noisy_thermal():
    """Output noise of 1 degC on a slow stage: ARX's least squares are biased, and its delay is wrong."""
    d = record(sigma=1.0, seed=2)
    return d.replace(u=d.u - d.u[0], y=d.y - d.y[:40].mean())


def test_arx_alone_gets_this_delay_wrong(noisy_thermal):
    arx = estimate_delay(noisy_thermal, na=1, nb=1)
    assert arx.nk != TRUE_NK and arx.determined  # "determined" and wrong: the case the structure sweep must correct


@pytest.mark.slow
def test_oe_sweep_determines_the_true_delay_and_says_arx_is_not_confirmed(noisy_thermal, tmp_path, capsys):
    arx = estimate_delay(noisy_thermal, na=1, nb=1)
    r = ea.fit(noisy_thermal, "oe", (1, 1, "auto"), n_random=0, offsets="none")
    est = r.delay
    assert est.structure == "oe" and est.nk == TRUE_NK and r.model.nk == TRUE_NK
    assert est.determined and all(v > est.limit for k, v in enumerate(est.lr) if k != TRUE_NK)
    assert est.arx_nk == arx.nk and not est.confirmed
    text = est.describe()
    assert f"ARX(1, 1, nk) sweep chose {arx.nk}, not confirmed by the OE fits" in text and "determined" in text
    # the sweep losses are those of the full fits (refine_sweep)
    for k in (TRUE_NK - 1, TRUE_NK + 1):
        full = ea.fit(noisy_thermal, "oe", (1, 1, k), n_random=0, offsets="none")
        assert est.losses[k] == pytest.approx(full.loss, rel=1e-6)
    assert r.to_dict()["delay"]["confirmed"] is False
    p = tmp_path / "thermal.csv"
    ea.save_data(noisy_thermal, p)
    assert main(["fit", str(p), "--structure", "oe", "--orders", "1", "1", "0", "--nk", "auto", "--random", "0",
                 "--offsets", "none"]) == 0
    out = capsys.readouterr().out
    assert f"Delay (nk = auto): nk = {TRUE_NK} (OE sweep" in out and "not confirmed" in out


def test_arx_fit_keeps_the_arx_sweep(noisy_thermal):
    r = ea.fit(noisy_thermal, "arx", (1, 1, "auto"), offsets="none")
    assert r.delay.structure == "arx" and r.delay.arx_nk is None and r.delay.confirmed
    assert r.delay.nk == estimate_delay(noisy_thermal, na=1, nb=1).nk
