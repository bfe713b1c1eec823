"""Every command that takes a model, handed a Hammerstein model JSON: it works (simulate, compare, export of a
design carrying the compensator) or exits 2 with one line saying why its method does not apply."""

from __future__ import annotations

import numpy as np
import pytest
from cli_status import exit_code
from hysteresis_strip import strip

import eapopt as ea
from eapopt.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hm")
    hm = strip(3).model
    ea.save_model(hm, d / "hm.json")
    ea.save_model(hm.linear, d / "g.json")
    pid = ea.PID(4.0, 40.0, 0.0, 10.0, Ts=hm.Ts, u_min=-7.0, u_max=7.0, name="pi")
    ea.save_design(pid, d / "d.json")
    ea.save_design(pid.replace(compensator=hm.operator), d / "dc.json")
    assert main(["problem", "new", "--drive", "-7", "7", "--step", "0.3", "--model", str(d / "g.json"),
                 "--out", str(d / "g.toml")]) == 0
    (d / "hm.toml").write_text((d / "g.toml").read_text().replace("g.json", "hm.json"))
    (d / "data").mkdir()
    ea.save_data(strip(3).record(np.sin(np.linspace(0, 20, 2000)), 1, "rec"), d / "data" / "rec.csv")
    return d, hm


def _metric_rows(text: str) -> list[list[str]]:
    """The output columns of the step rows (step, overshoot, settling, rise, peak time; not the drive's)."""
    return [ln.split()[:7] for ln in text.splitlines() if ln.startswith("step-")]


def test_simulate_runs_the_loop_through_the_hysteresis(files, capsys):
    d, hm = files
    capsys.readouterr()
    assert main(["simulate", str(d / "dc.json"), "--model", str(d / "hm.json"), "--step", "0.3"]) == 0
    with_comp = capsys.readouterr().out
    assert main(["simulate", str(d / "d.json"), "--model", str(d / "g.json"), "--step", "0.3"]) == 0
    linear = capsys.readouterr().out
    assert _metric_rows(with_comp) == _metric_rows(linear)        # the model's inverse cancels its hysteresis
    assert "the compensated loop, exactly" in with_comp
    assert main(["simulate", str(d / "d.json"), "--model", str(d / "hm.json"), "--step", "0.3"]) == 0
    bare = capsys.readouterr().out
    assert "approximately (no compensator" in bare and _metric_rows(bare) != _metric_rows(linear)
    des = ea.load_design(d / "d.json")
    sim = ea.simulate(hm, des, ea.step(0.3, duration=_duration(hm)))
    m = ea.step_metrics(sim.t, sim.r, sim.y)
    row = _metric_rows(bare)[0]
    assert float(row[4]) == pytest.approx(m.settling_time_s, rel=1e-3)
    assert float(row[3]) == pytest.approx(m.overshoot_pct, rel=1e-3)


def _duration(hm) -> float:
    from eapopt.problem.template import step_duration

    return step_duration(hm.linear)


def test_compare_evaluates_designs_on_the_hammerstein_plant(files, capsys):
    d, hm = files
    capsys.readouterr()
    rc = main(["compare", str(d / "d.json"), str(d / "dc.json"), "--model", str(d / "hm.json"), "--problem",
               str(d / "g.toml")])
    out = capsys.readouterr().out
    assert rc == 0 and "d: approximately (no compensator" in out and "the compensated loop, exactly" in out
    cmp = ea.compare([ea.load_design(d / "d.json"), ea.load_design(d / "dc.json")], model=hm,
                     problem=ea.load_problem(d / "g.toml"))
    lin = ea.compare([ea.load_design(d / "d.json")], problem=ea.load_problem(d / "g.toml"))
    step = [k for k in cmp.rows[0] if "settling" in k][0]
    assert cmp.rows[1][step] == pytest.approx(lin.rows[0][step])   # compensated loop = the loop of G
    assert cmp.rows[0][step] != pytest.approx(lin.rows[0][step])


@pytest.mark.slow
def test_compare_writes_its_figures_for_a_hammerstein_plant(files, tmp_path):
    d, _ = files
    assert main(["compare", str(d / "d.json"), str(d / "dc.json"), "--model", str(d / "hm.json"), "--out",
                 str(tmp_path / "cmp")]) == 0
    assert (tmp_path / "cmp" / "compare.md").is_file() and (tmp_path / "cmp" / "compare-bode.png").is_file()


def test_export_emits_the_compensator_of_a_design(files, tmp_path):
    d, _ = files
    assert main(["export", str(d / "dc.json"), "--c", "--out", str(tmp_path)]) == 0
    assert "hysteresis" in (tmp_path / "eapopt_pid.c").read_text().lower()


@pytest.mark.parametrize("argv, what", [
    (["problem", "new", "--drive", "-7", "7", "--step", "0.3", "--model", "{hm}", "--out", "{tmp}/p.toml"],
     "problem new does not apply"),
    (["design", "--model", "{hm}", "--out", "{tmp}/x.json"], "pole-cancellation design"),
    (["design", "--method", "convex", "--model", "{hm}", "--out", "{tmp}/x.json"], "convex design"),
    (["verify", "{d}/dc.json", "--model", "{hm}", "--draws", "10", "--out", "{tmp}/v.json"], "covariance"),
    (["batch", "{d}/data", "--problem", "{d}/hm.toml", "--out", "{tmp}/b"], "must be linear"),
    (["simulate", "{d}/dc.json", "--problem", "{d}/hm.toml"], "must be linear"),
    (["export", "{hm}", "--c", "--out", "{tmp}/c"], "not an eapopt design"),
    (["compare", "{d}/d.json", "--model", "{hm}", "--robust", "5", "--family"], "--robust perturbs"),
    (["compare", "{d}/d.json", "--model", "{hm}", "--robust", "5"], "--robust perturbs"),
])
def test_commands_whose_method_needs_a_linear_plant_say_why_in_one_line(files, tmp_path, capsys, argv, what):
    d, _ = files
    argv = [a.format(hm=d / "hm.json", d=d, tmp=tmp_path) for a in argv]
    rc = exit_code(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("eapopt: error:") and len(err.splitlines()) == 1 and what in err, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("shape, what", [("ramp", "never reverses"), ("up-down", "reverses only once")])
def test_fit_hysteresis_refuses_an_input_without_reversals_saying_what_to_record(tmp_path, capsys, shape, what):
    n = 4000
    up = np.linspace(-5.0, 5.0, n)
    u = up if shape == "ramp" else np.concatenate([up[: n // 2], up[: n // 2][::-1]])
    rec = strip(1).record(u, 2, "sweep")
    ea.save_data(rec, tmp_path / "rec.csv")
    rc = exit_code(["fit", str(tmp_path / "rec.csv"), "--hysteresis", "4", "--plot", str(tmp_path / "figs"),
                    "--out", str(tmp_path / "m.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and what in err and "record reversals at several amplitudes" in err
    assert not (tmp_path / "m.json").exists() and not (tmp_path / "figs").exists()
