"""The paper's pole-cancellation design: Table 2 reproduced from eq. (3), digits scored."""


import numpy as np
import pytest

import eapopt as ea
from eapopt.designs.pole_cancellation import cancellation_form, design_paper, pid_from_pole_cancellation
from eapopt.errors import DesignError
from eapopt.loop.pid import PID
from eapopt.loop.stability_margins import margins
from eapopt.study import paper_values as pv
from eapopt.study.paper_check import paper_check, render_markdown

T2 = pv.TABLE2


def test_table2_gains_from_kc_and_printed_poles_digits():
    Kp, Ki, Kd = pid_from_pole_cancellation(T2["kc"], T2["pd1"], T2["pd2"], pv.TS_S)
    # every printed digit of Kp (5) and Ki (7) reproduced; Kd is printed with one digit
    assert pv.matching_digits(T2["Kp"], Kp) == 5
    assert pv.matching_digits(T2["Ki"], Ki) == 7
    assert pv.matching_digits(T2["Kd"], Kd) == 1


def test_pd1_from_eq3_poles_but_not_pd2():
    d = design_paper(ea.paper_model(), kc=T2["kc"], pole_digits=4)
    assert d.pd1.real == T2["pd1"]
    assert d.pd2.real == pytest.approx(0.9276)  # the printed 0.9279 is not eq. (3)'s pole
    assert pv.matching_digits(T2["pd2"], d.pd2.real) == 3


def test_eq4_equals_eq5_on_the_unit_circle():
    kc, p1, p2 = 0.7, -0.9, 0.8
    Kp, Ki, Kd = pid_from_pole_cancellation(kc, p1, p2, 0.004)
    num, den = PID(Kp, Ki, Kd, Ts=0.004).tf_num_den()
    z = np.exp(1j * np.linspace(0.01, 3.1, 40))
    np.testing.assert_allclose(np.polyval(num, z) / np.polyval(den, z),
                               kc * (z - p1) * (z - p2) / (z**2 - 1), rtol=1e-12)
    kc2, q1, q2 = cancellation_form(PID(Kp, Ki, Kd, Ts=0.004))
    assert kc2 == pytest.approx(kc) and sorted([q1.real, q2.real]) == pytest.approx([p1, p2])


@pytest.mark.parametrize("pm", [50.0, 60.0, 70.0])
def test_pm_target_is_met_exactly(pm):
    d = design_paper(ea.paper_model(), pm_deg=pm)
    assert d.margins.phase_margin_deg == pytest.approx(pm, abs=1e-6)
    assert d.margins.crossover_hz == pytest.approx(d.design_crossover_hz, rel=1e-6)
    assert d.margins.closed_loop_stable


def test_crossover_target_and_kc_target_agree():
    m = ea.paper_model()
    d = design_paper(m, crossover_hz=0.171)
    assert d.margins.crossover_hz == pytest.approx(0.171, rel=1e-6)
    d2 = design_paper(m, kc=d.kc)
    assert d2.pid.Kp == pytest.approx(d.pid.Kp, rel=1e-12)


def test_no_target_gives_paper_kc():
    """The paper's kc cannot be reproduced from its stated targets (docs/paper-check.md)."""
    m = ea.paper_model()
    cz = (T2["pd1"], T2["pd2"])
    assert design_paper(m, pm_deg=60, cancel=cz).kc == pytest.approx(0.548, abs=1e-3)
    assert design_paper(m, crossover_hz=0.171, cancel=cz).kc == pytest.approx(0.6225, abs=1e-3)
    mg = margins(m, PID(T2["Kp"], T2["Ki"], T2["Kd"], Ts=pv.TS_S))
    assert mg.phase_margin_deg == pytest.approx(57.40, abs=0.01)
    assert mg.crossover_hz == pytest.approx(0.1786, abs=1e-4)


@pytest.mark.parametrize("kw, msg", [
    (dict(pm_deg=60, kc=1.0), "only one"),
    (dict(crossover_hz=125.0), "Nyquist"),
    (dict(crossover_hz=-1.0), "Nyquist"),
    (dict(cancel=(0.5, 0.9)), "no pole there"),
    (dict(cancel=(0.9276, -0.9583, 0.5)), "one or two poles"),
    (dict(cancel=(0.9276, 0.99 + 0.1j)), "neither both real nor a complex-conjugate pair"),
    (dict(pm_deg=200.0), "phase-margin target"),
    (dict(pm_deg=30.0), "no kc gives a 30 deg"),
    (dict(kc=-1.0), "positive"),
])
def test_bad_design_requests(kw, msg):
    with pytest.raises(DesignError, match=msg):
        design_paper(ea.paper_model(), **kw)


def test_unstable_plant_rejected():
    with pytest.raises(DesignError, match="stable plant"):
        design_paper(ea.paper_eq2_model())


def test_paper_check_renders_and_scores():
    chk = paper_check()
    text = render_markdown(chk)
    assert "| Table 2 | Ki from kc, pd1, pd2" in text
    ki = next(r for r in chk.rows if r.quantity.startswith("Ki from kc, pd1"))
    assert ki.digits == 7
    pm = next(r for r in chk.rows if r.quantity.startswith("phase margin of Table 2"))
    assert pm.computed == pytest.approx(57.397, abs=1e-3)


def test_committed_paper_check_is_current():
    """docs/paper-check.md is what `eapopt paper-check` writes now."""
    from pathlib import Path

    doc = Path(__file__).resolve().parents[1] / "docs" / "paper-check.md"
    assert doc.read_text(encoding="utf-8") == render_markdown(paper_check())


def test_matching_digits():
    assert pv.matching_digits(0.64894, 0.648939862) == 5
    # "60" is printed with one significant digit, and 57.4 rounds to 6e1 at one digit
    assert pv.matching_digits(60.0, 57.4) == 1
    assert pv.matching_digits(60.0, 54.9) == 0
    assert pv.matching_digits(3e-5, 2.66e-5) == 1
    assert pv.matching_digits(1.58, 5.86) == 0
