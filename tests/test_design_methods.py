"""The classical design methods on plants unlike the paper's: each works on a stable plant or
says in one sentence why it does not apply."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from plants import problem_for, thermal, voice_coil

import eapopt as ea
from eapopt.cli import main
from eapopt.designs.pole_cancellation import PI_ZERO
from eapopt.errors import DesignError


def _ct_loop(model, pid):
    num, den = pid.tf_num_den()
    pn, pd = model.tf_num_den()
    return ct.tf(num, den, model.Ts) * ct.tf(pn, pd, model.Ts)


def _ct_pm(model, pid) -> float:
    """The phase margin of python-control's loop, from its own frequency response: every sign change
    of |L| - 1 on a dense grid to Nyquist, refined by brentq.  (``ct.margin`` is not used: on the
    voice coil's 5 kHz loops its root finding of |L|^2 = 1 reports a crossover at 100 Hz where
    |L| = 1.92.)"""
    from scipy.optimize import brentq

    L = _ct_loop(model, pid)

    def gain(w):
        return float(abs(L(np.exp(1j * w * model.Ts)))) - 1.0

    w = np.geomspace(1e-6, 1 - 1e-9, 200_001) * math.pi / model.Ts
    g = np.abs(L(np.exp(1j * w * model.Ts))) - 1.0
    cross = [brentq(gain, w[i], w[i + 1], xtol=1e-13) for i in np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:]))]
    if not cross:
        return math.inf
    return min(180.0 - abs(math.degrees(np.angle(L(np.exp(1j * x * model.Ts))))) for x in cross)


def test_paper_method_cancels_a_resonant_pair_whole():
    model = voice_coil()
    res = ea.design_paper(model, pm_deg=60.0)
    pair = [p for p in model.poles() if abs(p.imag) > 1e-9]
    got = sorted([complex(res.pd1), complex(res.pd2)], key=lambda z: z.imag)
    want = sorted([complex(p) for p in pair], key=lambda z: z.imag)
    assert np.allclose(got, want, rtol=0, atol=1e-12)
    assert res.pid.Kp > 0 and res.pid.Ki > 0 and res.pid.Kd > 0
    assert res.margins.closed_loop_stable and res.margins.phase_margin_deg == pytest.approx(60.0, abs=1e-6)
    assert _ct_pm(model, res.pid) == pytest.approx(60.0, abs=1e-3)
    assert "neither both real nor a pair" in res.note and "\n" not in res.note
    # the resonance is cancelled: the loop's zeros at the pair are the plant's poles
    num, _ = res.pid.tf_num_den()
    assert np.min(np.abs(np.roots(num) - pair[0])) < 1e-9


def test_paper_method_on_a_one_pole_plant_with_dead_time_is_a_pi():
    model = thermal()
    res = ea.design_paper(model, pm_deg=50.0)
    assert res.pd2 == PI_ZERO and res.pid.Kd == 0.0
    (pole,) = model.poles()
    assert res.pd1 == pytest.approx(pole)
    assert res.pid.Ki == pytest.approx(res.pid.Kp * (1 - pole.real) / model.Ts, rel=1e-12)  # the lag cancelled
    assert _ct_pm(model, res.pid) == pytest.approx(50.0, abs=1e-3)
    assert res.note == f"cancelled {pole.real:.6g} alone, a PI (the plant has one pole)"
    assert res.uncancelled_poles == ()


def test_paper_method_refuses_in_one_sentence():
    fir = ea.PolynomialModel("oe", 0.01, B=(0.0, 0.5, 0.3), F=(1.0,), nk=0)
    with pytest.raises(DesignError) as ei:
        ea.design_paper(fir)
    msg = str(ei.value)
    assert "\n" not in msg and "has none" in msg and "pole" in msg
    with pytest.raises(DesignError, match="neither both real nor a complex-conjugate pair"):
        ea.design_paper(voice_coil(), cancel=[0.2846, 0.99 + 0.0997j])


def test_cli_cancel_takes_complex_poles(tmp_path, capsys):
    model = voice_coil()
    _, raw = problem_for(model, tmp_path, (-2.0, 2.0), 20.0)
    from eapopt.problem.template import problem_toml

    (tmp_path / "p.toml").write_text(problem_toml(raw, model))
    p = complex(max(model.poles(), key=lambda z: z.imag))
    text = f"{p.real:.4f}{p.imag:+.4f}j"  # as a user reads it off the poles: 0.9900+0.0997j
    out = tmp_path / "d.json"
    assert main(["design", "--method", "paper", "--problem", str(tmp_path / "p.toml"), "--cancel", text,
                 "--out", str(out)]) == 0
    cap = capsys.readouterr().out
    assert f"pd1 = {p.real:.4f}".rstrip("0") in cap and "PM = 60 deg" in cap
    d = ea.load_design(out)
    assert _ct_pm(model, d) == pytest.approx(60.0, abs=0.01)
    assert main(["design", "--method", "paper", "--problem", str(tmp_path / "p.toml"), "--cancel", "0.5+0.1j"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eapopt: error: cannot cancel 0.5+0.1j: the plant has no pole there") and err.count("\n") == 1


@pytest.mark.slow
@pytest.mark.parametrize("make", [thermal, voice_coil])
def test_convex_design_works_with_its_default_bounds(make):
    model = make()
    res = ea.convex_design(model, pm_deg=60.0)
    mg = ea.margins(model, res.design)
    assert mg.closed_loop_stable and mg.phase_margin_deg >= 60.0 - 1e-6
    assert mg.ms <= res.ms_max * 1.01 and res.ms_max > 1.0
    assert _ct_pm(model, res.design) >= 60.0 - 1e-3
    from eapopt.problem.bounds import default_bounds

    b = default_bounds(model).as_dict()
    assert res.bounds["Kp"] == b["Kp"] and all(getattr(res.design, k) <= res.bounds[k][1] * (1 + 1e-9)
                                               for k in ("Kp", "Ki", "Kd"))
    for k in res.on_bounds:  # a gain named on its bound is there
        assert getattr(res.design, k) == pytest.approx(res.bounds[k][1], rel=1e-6)
    if res.design.Kd == 0.0:
        assert math.isfinite(res.design.Ki) and ("a PI" in res.note or not res.note)
