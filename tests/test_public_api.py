"""The design document's public-API block, line by line as written, and the file formats it fixes."""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_design_md_public_api_block(monkeypatch):
    monkeypatch.chdir(ROOT)  # the block uses repository-relative paths
    import eapopt as ea

    data = ea.load_data("problems/data/eap_chirp.csv")
    fit = ea.fit(data, structure="armax", orders=(3, 3, 3, 0))
    model = ea.paper_model()
    paper = ea.design_paper(model, pm_deg=60)
    prob = ea.load_problem("problems/paper.toml")
    tuned = ea.tune(prob, objective="settling")
    hand = ea.PID(Kp=0.65, Ki=11.7, Kd=3e-5, Ka=50, Ts=0.004, u_min=-7, u_max=7)
    sim = ea.simulate(model, tuned.design, ea.step(0.8, duration=20))
    table = ea.compare([paper, tuned.design, hand], model=model)
    mg = ea.margins(model, hand)

    assert isinstance(fit, ea.FitResult) and fit.model.structure == "armax"
    assert isinstance(sim, ea.SimResult) and isinstance(table, ea.Comparison) and isinstance(mg, ea.Margins)
    # the tuned design beats the paper's, verified on the exact simulation
    assert sim.metrics().settling_time_s < ea.simulate(model, paper, ea.step(0.8, duration=20)).metrics().settling_time_s
    assert tuned.verified and tuned.margins_nominal.phase_margin_deg >= 60 - 1e-6
    assert [r["design"] for r in table.rows] == ["paper design", "tuned", "hand"]


def test_design_json_has_the_fields_of_design_md(tmp_path):
    import eapopt as ea
    from eapopt.cli import main

    out = tmp_path / "d.json"
    assert main(["design", "--method", "paper", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    for k in ("kind", "method", "Ts", "Kp", "Ki", "Kd", "Ka", "u_min", "u_max", "law", "margins", "metrics", "solver"):
        assert k in d, k
    for k in ("phase_margin_deg", "crossover_hz", "gain_margin_db", "ms"):
        assert k in d["margins"], k
    for k in ("overshoot_pct", "settling_time_s", "rise_time_s", "peak_time_s", "effort", "peak_u"):
        assert k in d["metrics"]["step-0.8mm"], k
    # the values are the library's: margins of the design on eq. (3), metrics of its exact simulation
    design = ea.load_design(out)
    mg = ea.margins(ea.paper_model(), design)
    assert d["margins"]["phase_margin_deg"] == pytest.approx(mg.phase_margin_deg, abs=1e-9)
    assert d["margins"]["ms"] == pytest.approx(mg.ms, rel=1e-12)
    prob = ea.load_problem("paper")
    step = next(sc for sc in prob.scenarios if sc.name == "step-0.8mm")
    m = ea.simulate(ea.paper_model(), design, step.reference).metrics()
    assert d["metrics"]["step-0.8mm"]["settling_time_s"] == pytest.approx(m.settling_time_s, abs=1e-12)
    assert d["metrics"]["step-0.8mm"]["overshoot_pct"] == pytest.approx(m.overshoot_pct, rel=1e-9)
    assert set(d["solver"]) == {"success", "status", "message", "iterations", "time_s"}


def test_model_json_has_the_fields_of_design_md(tmp_path):
    from eapopt.cli import main

    out = tmp_path / "m.json"
    assert main(["fit", "--out", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    for k in ("kind", "structure", "Ts", "nk", "A", "B", "C", "loss", "noise_variance", "fit_percent",
              "std_errors", "covariance"):
        assert k in d, k
    n = len(d["std_errors"])
    assert len(d["covariance"]) == n and all(len(row) == n for row in d["covariance"])


def test_no_paper_defaults_in_the_general_api():
    """Ts, drive limits, Ka and the plant come from the caller; the paper's live in eapopt.study."""
    import math

    import eapopt as ea
    from eapopt.study import PAPER_KA, PAPER_LIMITS, paper_design, paper_rig

    with pytest.raises(TypeError, match="Ts"):
        ea.PID(Kp=1.0, Ki=1.0, Kd=0.0)  # no sampling period by default
    with pytest.raises(TypeError):
        ea.PID(1.0, 1.0, 0.0, 0.0, 0.004)  # Ts is keyword-only: never taken for another field
    d = ea.design_paper(ea.paper_model(), pm_deg=60)
    assert (d.pid.u_min, d.pid.u_max, d.pid.Ka) == (-math.inf, math.inf, 0.0) and not d.pid.saturates
    p = paper_design()
    assert (p.pid.u_min, p.pid.u_max, p.pid.Ka) == (*PAPER_LIMITS, PAPER_KA) == (-7.0, 7.0, 50.0)
    assert (p.pid.Kp, p.pid.Ki, p.pid.Kd) == (d.pid.Kp, d.pid.Ki, d.pid.Kd)  # the limits do not change the design
    with pytest.raises(TypeError):
        ea.Rig(ea.paper_model())  # the drive limit is the actuator's
    assert (paper_rig().u_min, paper_rig().u_max, paper_rig().dac_bits) == (-7.0, 7.0, 16)


def test_cli_design_takes_limits_and_ka_from_the_problem(tmp_path, capsys):
    from eapopt.cli import main
    from eapopt.problem.problem_file import default_problem_path

    text = default_problem_path("paper").read_text()
    text = text.replace("u_min = -7.0                   # V", "u_min = -5.0                   # V", 1)
    text = text.replace("u_max = 7.0\n", "u_max = 5.0\n", 1).replace("Ka = 50.0 ", "Ka = 20.0 ", 1)
    (tmp_path / "p.toml").write_text(text)
    out = tmp_path / "d.json"
    assert main(["design", "--problem", str(tmp_path / "p.toml"), "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert (d["u_min"], d["u_max"], d["Ka"]) == (-5.0, 5.0, 20.0)
    assert d["margins"]["phase_margin_deg"] == pytest.approx(60.0, abs=1e-6)
    assert main(["design", "--problem", str(tmp_path / "p.toml"), "--saturation", "3", "--ka", "10",
                 "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert (d["u_min"], d["u_max"], d["Ka"]) == (-3.0, 3.0, 10.0)
    # simulate --step uses the design's own limits (here +-3 V), not a literal +-7 V
    capsys.readouterr()
    assert main(["simulate", str(out), "--step", "0.8"]) == 0
    row = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("step-0.8mm")][0].split()
    assert float(row[8]) == pytest.approx(3.0)  # peak |u| (V)


def _packages():
    import importlib
    import pkgutil

    import eapopt

    yield eapopt
    for info in pkgutil.walk_packages(eapopt.__path__, "eapopt."):
        if info.ispkg:
            yield importlib.import_module(info.name)


def test_import_of_every_module_gives_a_module_and_no_name_hides_one():
    """``import eapopt.<a>.<b> as m`` binds a module; a package's public name is never also one of
    its submodules (``eapopt.margins`` is the function, ``eapopt.loop.stability_margins`` the module)."""
    import importlib
    import pkgutil
    import types

    import eapopt

    for pkg in _packages():
        subs = {info.name for info in pkgutil.iter_modules(pkg.__path__)}
        public = set(getattr(pkg, "__all__", ()))
        assert not public & subs, f"{pkg.__name__}: {sorted(public & subs)} name both a submodule and a public object"
        for sub in subs:
            mod = importlib.import_module(f"{pkg.__name__}.{sub}")
            assert isinstance(mod, types.ModuleType)
            assert getattr(pkg, sub) is mod  # the attribute the import system binds is the module
        for name in public:
            assert not isinstance(getattr(pkg, name), types.ModuleType), f"{pkg.__name__}.{name}"
    import eapopt.loop.stability_margins as sm

    assert sm.margins is eapopt.margins and callable(sm.loop_margins)
    assert sorted(dir(eapopt)) == sorted(set(eapopt.__all__) | set(eapopt._SUBPACKAGES))
    assert not {"sys", "types", "importlib"} & set(dir(eapopt))


def test_patching_a_module_function_reaches_its_callers(monkeypatch):
    """A module attribute patched by its dotted name is what the library calls (no proxy in the way)."""
    import eapopt as ea

    calls = []
    real = ea.margins

    def spy(*a, **kw):
        calls.append(a)
        return real(*a, **kw)

    monkeypatch.setattr("eapopt.loop.evaluation.margins", spy)
    hand = ea.PID(Kp=0.65, Ki=11.7, Kd=3e-5, Ka=50, Ts=0.004, u_min=-7, u_max=7)
    ea.evaluate(ea.paper_model(), hand)
    assert len(calls) == 1


def test_no_public_name_is_exported_by_two_modules():
    """The flat namespace maps each name to one module: a second class of the same name would hide the first."""
    from collections import Counter

    import eapopt

    counts = Counter(n for names in eapopt._PUBLIC.values() for n in names)
    assert [n for n, k in counts.items() if k > 1] == []
