"""``compare`` with a problem verifies the problem's constraints (its PM, Ms, the drive-noise
limit it applies by default), not a PM default; its table has a drive-noise column."""

from __future__ import annotations

import math

import numpy as np
import pytest
from plants import problem_for, thermal, voice_coil
from scipy import signal

import eapopt as ea
from eapopt.cli import main


def _pi(kp, ki, model, lo=0.0, hi=100.0):
    return ea.PID(Kp=kp, Ki=ki, Kd=0.0, Ka=0.5, Ts=model.Ts, u_min=lo, u_max=hi, name=f"PI {kp:g}")


def _drive_noise(model, pid, noise_std):
    """rms of the drive from white sensor noise: the impulse response of K S = C/(1 + C P)."""
    nc, dc = pid.tf_num_den()
    npl, dpl = model.tf_num_den()
    num = np.polymul(nc, dpl)
    den = np.polyadd(np.polymul(dc, dpl), np.polymul(nc, npl))
    n = max(len(num), len(den))
    num, den = np.pad(num, (n - len(num), 0)), np.pad(den, (n - len(den), 0))
    _, (h,) = signal.dimpulse((num, den, model.Ts), n=20000)
    return noise_std * math.sqrt(float(np.sum(h ** 2)))


@pytest.fixture(scope="module")
def heater(tmp_path_factory):
    d = tmp_path_factory.mktemp("heater")
    model = thermal()
    prob, _ = problem_for(model, d, (0.0, 100.0), 20.0, plant={"noise_std": 0.1},
                          constraints={"pm_deg": 70.0, "ms_max": 1.6})
    return d, model, prob


def test_the_problems_pm_not_sixty_decides(heater):
    _, model, prob = heater
    pid = _pi(10.0, 0.2, model)
    mg = ea.margins(model, pid)
    assert 60.0 < mg.phase_margin_deg < 70.0  # passes a 60-deg default, fails the problem's 70
    cmp = ea.compare([pid], problem=prob)
    assert [r["verified"] for r in cmp.rows] == [False]
    assert any(c.key == "pm_deg" and not c.ok and c.limit == 70.0 for c in cmp.checks[0])
    assert ea.compare([pid], model=model, scenarios=prob.scenarios).rows[0]["verified"] is True  # PM 60, no noise
    relaxed = ea.compare([pid], problem=prob, pm_min=60.0)  # an explicit PM replaces the problem's
    assert not any(c.key == "pm_deg" and not c.ok for c in relaxed.checks[0])


def test_the_default_drive_noise_limit_is_verified_and_tabled(heater):
    _, model, prob = heater
    slow, fast = _pi(2.5, 0.08, model), _pi(10.0, 0.2, model)
    cmp = ea.compare([slow, fast], problem=prob, pm_min=60.0)
    limit = 0.01 * 100.0  # 1 % of the drive range, the tuning's default
    assert cmp.constraints["drive_noise_rms"] == pytest.approx(limit)
    dn = {r["design"]: r["drive_noise_rms"] for r in cmp.rows}
    for pid in (slow, fast):
        assert dn[pid.label] == pytest.approx(_drive_noise(model, pid, 0.1), rel=1e-6)
    assert dn[slow.label] < limit < dn[fast.label]
    verdict = {r["design"]: r["verified"] for r in cmp.rows}
    assert verdict == {slow.label: True, fast.label: False}
    (line,) = cmp.failures()
    assert line.startswith(f"{fast.label} not verified: drive noise") and "(needs <= 1 %)" in line
    assert "drive noise (% rms)" in cmp.to_text()


def test_the_cli_verifies_against_the_problem(heater, tmp_path, capsys):
    d, model, _ = heater
    from eapopt.problem.template import problem_dict, problem_toml

    ea.save_model(model, tmp_path / "thermal.json")
    raw = problem_dict(model, {"path": "thermal.json"}, (0.0, 100.0), 20.0)
    raw["constraints"].update(pm_deg=70.0, ms_max=1.6)
    text = problem_toml(raw, model).replace("[controller]", "noise_std = 0.1\n\n[controller]", 1)
    (tmp_path / "p.toml").write_text(text)
    pid = _pi(10.0, 0.2, model)
    ea.save_design(pid, tmp_path / "pi.json", units=model.units)
    assert main(["compare", str(tmp_path / "pi.json"), "--problem", str(tmp_path / "p.toml")]) == 0
    cap = capsys.readouterr()
    assert "PM >= 70 deg at every gain crossover, Ms <= 1.6, drive noise <= 1 % rms" in cap.err
    assert "not verified: phase margin" in cap.out and "drive noise" in cap.out
    row = [ln for ln in cap.out.splitlines() if ln.startswith("PI 10")][0]
    assert row.split()[-1] == "no"


def test_a_resonant_stage_in_amperes(tmp_path):
    model = voice_coil()
    prob, _ = problem_for(model, tmp_path, (-2.0, 2.0), 20.0, plant={"noise_std": 0.01},
                          constraints={"pm_deg": 45.0})
    pid = ea.PID(Kp=0.03, Ki=10.0, Kd=1e-4, Ka=100.0, Tf=1e-4, Ts=model.Ts, u_min=-2.0, u_max=2.0)
    assert ea.margins(model, pid).closed_loop_stable
    cmp = ea.compare([pid], problem=prob)
    r = cmp.rows[0]
    assert r["drive_noise_rms"] == pytest.approx(_drive_noise(model, pid, 0.01), rel=1e-6)
    assert cmp.constraints["drive_noise_rms"] == pytest.approx(0.04)  # 1 % of the 4 A range
    ok = r["drive_noise_rms"] <= 0.04 and r["phase_margin_deg"] >= 45.0 and r["settling_time_s"] < math.inf
    assert r["verified"] is ok
    assert "drive noise (A rms)" in cmp.to_text()
