"""One "paper design": ``eapopt design --method paper`` and ``eapopt tune``'s paper row take the
same Ka (the problem's ``[design] Ka``, else ``Ki / Kp``), so they print the same responses."""

from __future__ import annotations

import pytest
from plants import problem_for, thermal, voice_coil

import eapopt as ea
from eapopt.cli import main
from eapopt.designs.back_calculation import design_ka
from eapopt.problem.problem_file import load_problem
from eapopt.problem.template import problem_toml
from eapopt.tuning.reference import paper_reference


def _write(model, tmp_path, drive, step, ka=None):
    _, raw = problem_for(model, tmp_path, drive, step)
    lines = problem_toml(raw, model).splitlines()
    if ka is not None:
        at = next(i for i, ln in enumerate(lines) if ln.startswith("[design]"))
        lines.insert(at + 1, f"Ka = {ka!r}")
    path = tmp_path / "p.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("make, drive, step", [(voice_coil, (-2.0, 2.0), 20.0), (thermal, (0.0, 100.0), 20.0)])
def test_design_and_the_tune_paper_row_are_one_design(make, drive, step, tmp_path, capsys):
    model = make()
    path = _write(model, tmp_path, drive, step)
    out = tmp_path / "d.json"
    assert main(["design", "--method", "paper", "--problem", str(path), "--out", str(out)]) == 0
    assert "Ka from Ki/Kp (a tracking time equal to the integral time" in capsys.readouterr().out
    d = ea.load_design(out)
    lo, hi = load_problem(path).bounds.Ka
    assert d.Ka == pytest.approx(min(max(d.Ki / d.Kp, lo), hi), rel=1e-12) and d.Ka > 0
    ref = paper_reference(load_problem(path))
    for g in ("Kp", "Ki", "Kd", "Ka"):
        assert getattr(ref.design, g) == pytest.approx(getattr(d, g), rel=1e-9)
    sim_d = ea.simulate(model, d, ea.step(step, duration=ref.verification.sims[0].t[-1] + model.Ts))
    sim_r = ref.verification.sims[0]
    assert sim_d.y[:sim_r.y.size] == pytest.approx(sim_r.y, rel=1e-9, abs=1e-12 * abs(step))


def test_a_named_ka_wins_in_both(tmp_path, capsys):
    model = voice_coil()
    path = _write(model, tmp_path, (-2.0, 2.0), 20.0, ka=7.5)
    out = tmp_path / "d.json"
    assert main(["design", "--method", "paper", "--problem", str(path), "--out", str(out)]) == 0
    assert ea.load_design(out).Ka == 7.5 == paper_reference(load_problem(path)).design.Ka
    assert "Ka from Ki/Kp" not in capsys.readouterr().out
    assert main(["design", "--method", "paper", "--problem", str(path), "--ka", "3", "--out", str(out)]) == 0
    assert ea.load_design(out).Ka == 3.0


def test_design_ka_rule():
    assert design_ka(2.0, 30.0) == 15.0
    assert design_ka(-2.0, -30.0) == 15.0  # a reverse-acting design's gains
    assert design_ka(2.0, 0.0) == 0.0 and design_ka(2.0, 0.0, bounds=(1.0, 5.0)) == 1.0
    assert design_ka(2.0, 30.0, bounds=(0.0, 10.0)) == 10.0
    assert design_ka(2.0, 30.0, named=50.0, bounds=(0.0, 40.0)) == 40.0
