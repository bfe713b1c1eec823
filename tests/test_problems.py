"""Problem files (eapopt.problem.problem_file, problems/*.toml)."""

from __future__ import annotations

import copy
import json
import sys

import numpy as np
import pytest

from eapopt.data.signals import Reference
from eapopt.errors import EapoptError, ProblemError
from eapopt.models.polynomial import PolynomialModel, save_model
from eapopt.problem.problem_file import (
    Problem,
    Scenario,
    default_bounds,
    default_problem_path,
    load_problem,
    problem_from_dict,
)
from eapopt.study import paper_eq2_model, paper_model

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

TS = 0.004


def paper_dict() -> dict:
    return tomllib.loads(default_problem_path("paper").read_text())


def error_of(d, **kw) -> str:
    with pytest.raises(ProblemError) as ei:
        problem_from_dict(d, where="p.toml", **kw)
    msg = str(ei.value)
    assert isinstance(ei.value, EapoptError)
    assert msg.startswith("p.toml: ") and "\n" not in msg
    return msg


# ------------------------------------------------------------ shipped files
def test_paper_problem():
    p = load_problem(default_problem_path())
    assert isinstance(p, Problem) and p.name == "paper"
    assert p.source == default_problem_path("paper")
    assert p.model == paper_model() and p.plant.model == "paper-eq3"
    c = p.controller
    assert (c.Ts, c.u_min, c.u_max, c.law, c.antiwindup, c.derivative_filter_s) == (
        0.004, -7.0, 7.0, "paper-eq4", "back-calculation", 0.0)
    assert p.design.pm_deg == 60.0 and p.design.crossover_hz == 0.171
    assert p.constraints.pm_deg == 60.0 and p.constraints.active() == {"pm_deg": 60.0}
    assert p.bounds.as_dict() == {"Kp": (0.0, 20.0), "Ki": (0.0, 500.0), "Kd": (0.0, 0.05), "Ka": (0.0, 1000.0)}
    assert p.tuning.objective == "settling" and p.tuning.scenarios == ("step-0.8mm",)
    assert p.tuning.band == 0.02 and p.tuning.aggregate == "worst"
    assert p.scenario_names == ("step-0.8mm", "step-50um", "back-and-forth")
    s08, s50, bf = p.scenarios
    assert isinstance(s08, Scenario) and isinstance(s08.reference, Reference)
    t, r = s08.reference.sample(TS)
    assert t.size == 5000 and np.all(r == 0.8) and (s08.u_min, s08.u_max) == (-7.0, 7.0)
    assert np.all(s50.reference.sample(TS)[1] == 0.05)
    tb, rb = bf.reference.sample(TS)
    assert (bf.u_min, bf.u_max) == (-3.0, 3.0) and bf.duration == 55.0
    assert rb[int(5 / TS) - 1] == 0 and rb[int(5 / TS)] == 0.8 and rb[int(15 / TS)] == -0.8
    assert rb[int(45 / TS)] == 0.8 and rb[-1] == 0.8
    assert p.tuning_scenarios == (s08,)
    json.dumps(p.to_dict())


def test_paper_robust_problem():
    p = load_problem(default_problem_path("paper-robust"))
    a = p.constraints.active()
    assert a["pm_deg"] == 60.0 and a["delay_margin_samples"] == 1
    assert 1.0 < a["ms_max"] <= 2.0 and a["noise_gain_max"] > 1 / paper_model().dc_gain()
    assert p.scenario_names == load_problem(default_problem_path()).scenario_names


def test_default_problem_path_errors():
    with pytest.raises(ProblemError, match="no problem named 'nope'"):
        default_problem_path("nope")
    assert default_problem_path("paper.toml") == default_problem_path("paper")


# ------------------------------------------------------------- variations
def test_eq2_plant_path_plant_and_file_scenario(tmp_path):
    d = paper_dict()
    d["plant"] = {"model": "paper-eq2"}
    assert problem_from_dict(d).model == paper_eq2_model()
    m = PolynomialModel("oe", TS, B=[0.1], F=[1.0, -0.9], noise_variance=0.5, name="mine")
    save_model(m, tmp_path / "m.json")
    (tmp_path / "ref.csv").write_text("# a reference\nt,r\n" + "".join(f"{k * TS:.3f},{0.1 * (k > 9)}\n" for k in range(50)))
    (tmp_path / "p.toml").write_text(
        default_problem_path().read_text()
        .replace('model = "paper-eq3"', 'path = "m.json"')
        .replace('kind = "step"\nsize = 0.05                     # mm (the plant\'s output unit)\nduration_s = 20.0',
                 'kind = "file"\npath = "ref.csv"')
    )
    p = load_problem(tmp_path / "p.toml")
    assert p.model == m and p.plant.path == (tmp_path / "m.json").resolve()
    s = p.scenario("step-50um")
    assert s.kind == "file" and s.duration == pytest.approx(50 * TS)
    assert s.reference.sample(TS)[1][10] == 0.1 and s.reference.sample(TS)[1][9] == 0.0
    json.dumps(p.to_dict())


def test_optional_tables_get_defaults():
    d = paper_dict()
    for k in ("design", "bounds", "tuning", "description"):
        del d[k]
    d["scenarios"][2].pop("duration_s")
    d["scenarios"][2]["n_steps"] = 6
    p = problem_from_dict(d)
    assert p.design.pm_deg == 60.0 and p.design.crossover_hz is None
    # no [bounds]: scaled to the plant (peak gain 0.644 mm/V at Nyquist, Ts = 4 ms), the paper's magnitudes
    assert p.bounds == default_bounds(p.model, -7.0, 7.0)
    assert p.bounds.as_dict() == {"Kp": (0.0, 16.0), "Ki": (0.0, 390.0), "Kd": (0.0, 0.063), "Ka": (0.0, 1000.0)}
    assert p.tuning.scenarios == p.scenario_names and p.tuning.objective == "settling"
    assert p.scenario("back-and-forth").duration == 65.0
    assert p.controller.antiwindup == "back-calculation"


def test_objective_weights_and_sum_aggregate():
    d = paper_dict()
    d["tuning"].update(objective={"settling": 1.0, "effort": 0.1}, aggregate="sum",
                       scenarios=["step-0.8mm", "step-50um"])
    t = problem_from_dict(d).tuning
    assert t.objective == "weighted" and dict(t.weights) == {"settling": 1.0, "effort": 0.1}
    assert t.aggregate == "sum" and t.scenarios == ("step-0.8mm", "step-50um")


def test_scenario_limits_default_to_the_controller():
    d = paper_dict()
    d["controller"].update(u_min=-5.0, u_max=5.0)
    for s in d["scenarios"]:
        s.pop("u_min"), s.pop("u_max")
    assert all((s.u_min, s.u_max) == (-5.0, 5.0) for s in problem_from_dict(d).scenarios)


# ------------------------------------------------------------------ errors
def mutate(fn):
    d = paper_dict()
    fn(d)
    return d


CASES = [
    # unknown keys anywhere, naming key and table
    (lambda d: d.update(colour="red"), ["unknown key 'colour'", "top level"]),
    (lambda d: d["plant"].update(order=3), ["unknown key 'order'", "[plant]"]),
    (lambda d: d["controller"].update(Kp=1.0), ["unknown key 'Kp'", "[controller]"]),
    (lambda d: d["design"].update(gm_db=6.0), ["unknown key 'gm_db'", "[design]"]),
    (lambda d: d["constraints"].update(pm=60.0), ["unknown key 'pm'", "[constraints]"]),
    (lambda d: d["bounds"].update(Td=[0, 1]), ["unknown key 'Td'", "[bounds]"]),
    (lambda d: d["bounds"].update(Tf=[0.02, 0.01]), ["[bounds] Tf lower bound 0.02 exceeds upper bound 0.01"]),
    (lambda d: d["bounds"].update(b=[-0.5, 1]), ["[bounds] b lower bound", "negative"]),
    (lambda d: d["tuning"].update(solver="ipopt"), ["unknown key 'solver'", "[tuning]"]),
    (lambda d: d["scenarios"][0].update(amplitude_mm=1.0), ["unknown key 'amplitude_mm'", "'step-0.8mm'"]),
    (lambda d: d["tuning"].update(objective={"speed": 1.0}), ["unknown key 'speed'", "objective"]),
    # wrong types
    (lambda d: d["controller"].update(Ts="4 ms"), ["[controller] Ts must be a number", "str"]),
    (lambda d: d["controller"].update(u_max=True), ["[controller] u_max must be a number"]),
    (lambda d: d.update(name=3), ["name must be a string"]),
    (lambda d: d["constraints"].update(delay_margin_samples=1.5), ["delay_margin_samples must be an integer"]),
    (lambda d: d["bounds"].update(Kp=[0.0]), ["[bounds] Kp must be a pair"]),
    (lambda d: d["bounds"].update(Kp="wide"), ["[bounds] Kp must be a pair"]),
    (lambda d: d["tuning"].update(scenarios="step-0.8mm"), ["scenarios must be a list"]),
    (lambda d: d.update(plant="paper-eq3"), ["[plant] must be a table"]),
    (lambda d: d.update(scenarios={"name": "x"}), ["array of tables"]),
    (lambda d: d["scenarios"][0].update(size="0.8"), ["size must be a number"]),
    (lambda d: d["scenarios"][0].update(size_mm=0.8), ["gives size twice", "size_mm is its former name"]),
    # missing required fields
    (lambda d: d.pop("name"), ["missing required key 'name'", "top level"]),
    (lambda d: d.pop("constraints"), ["missing required key 'constraints'"]),
    (lambda d: d["controller"].pop("Ts"), ["missing required key 'Ts'", "[controller]"]),
    (lambda d: d["constraints"].pop("pm_deg"), ["missing required key 'pm_deg'", "[constraints]"]),
    (lambda d: d["scenarios"][0].pop("size"), ["missing required key 'size'", "'step-0.8mm'"]),
    (lambda d: d["scenarios"][0].pop("duration_s"), ["missing required key 'duration_s'", "'step-0.8mm'"]),
    (lambda d: d["scenarios"][2].pop("amplitude"), ["missing required key 'amplitude'", "'back-and-forth'"]),
    (lambda d: d["constraints"].update(peak_u_max=5.0, peak_u_max_V=5.0), ["peak_u_max twice"]),
    (lambda d: d["scenarios"][0].pop("kind"), ["missing required key 'kind'"]),
    (lambda d: d["scenarios"][1].pop("name"), ["missing required key 'name'", "#2"]),
    (lambda d: d.update(scenarios=[]), ["no [[scenarios]]"]),
    (lambda d: d.update(plant={}), ["exactly one of"]),
    (lambda d: d.update(plant={"model": "paper-eq3", "path": "m.json"}), ["exactly one of"]),
    # bad values
    (lambda d: d["controller"].update(u_min=7.0, u_max=-7.0), ["u_min (7) must be below u_max (-7)", "[controller]"]),
    (lambda d: d["controller"].update(u_min=2.0, u_max=2.0), ["must be below u_max"]),
    (lambda d: d["scenarios"][2].update(u_min=3.0), ["'back-and-forth' u_min (3) must be below u_max (3)"]),
    (lambda d: d["scenarios"][0].update(duration_s=-20.0), ["duration_s must be positive"]),
    (lambda d: d["scenarios"][2].update(period_s=-1.0), ["period_s must be positive"]),
    (lambda d: d["scenarios"][0].update(t_step_s=-1.0), ["t_step_s must be non-negative"]),
    (lambda d: d["scenarios"][0].update(t_step_s=30.0), ["t_step_s (30) must be before the end"]),
    (lambda d: d["scenarios"][2].update(n_steps=8), ["is not before duration_s"]),
    (lambda d: d["scenarios"][0].update(size=0.0), ["size must be non-zero"]),
    (lambda d: d["controller"].update(Ts=0.0), ["Ts must be positive"]),
    (lambda d: d["controller"].update(Ts=0.002), ["differs from the plant model's Ts",
                                                   "set [controller] Ts = 0.004 in this file"]),
    (lambda d: d["plant"].update(model="m.json"), ["names a shipped model", "use path = 'm.json'"]),
    (lambda d: d.update(plant={"path": "missing.json"}), ["no such model file", "relative to the problem file"]),
    (lambda d: d["constraints"].update(ms_max=0.5), ["ms_max must be >= 1"]),
    (lambda d: d["constraints"].update(pm_deg=200.0), ["pm_deg must be below 180"]),
    (lambda d: d["bounds"].update(Ki=[10.0, 1.0]), ["[bounds] Ki lower bound 10 exceeds upper bound 1"]),
    (lambda d: d["bounds"].update(Kp=[-1.0, 1.0]), ["negative"]),
    (lambda d: d["tuning"].update(band=1.5), ["band must lie in (0, 1)"]),
    (lambda d: d["tuning"].update(objective={"settling": 0.0}), ["all zero"]),
    # unknown names
    (lambda d: d["scenarios"][0].update(kind="ramp"), ["unknown scenario kind 'ramp'", "step, back-and-forth, file"]),
    (lambda d: d["plant"].update(model="paper-eq9"), ["unknown model 'paper-eq9'", "paper-eq3"]),
    (lambda d: d["controller"].update(law="pid-ideal"), ["unknown law 'pid-ideal'"]),
    (lambda d: d["controller"].update(antiwindup="magic"), ["unknown antiwindup 'magic'"]),
    (lambda d: d["tuning"].update(objective="speed"), ["unknown objective 'speed'"]),
    (lambda d: d["tuning"].update(aggregate="mean"), ["unknown aggregate 'mean'"]),
    (lambda d: d["tuning"].update(scenarios=["step-1mm"]), ["'step-1mm', which is not a scenario"]),
    (lambda d: d["scenarios"][1].update(name="step-0.8mm"), ["used twice: step-0.8mm"]),
]


@pytest.mark.parametrize("fn, needles", CASES, ids=[str(i) for i in range(len(CASES))])
def test_every_bad_problem_is_a_one_line_problem_error(fn, needles):
    msg = error_of(mutate(fn))
    for n in needles:
        assert n in msg, msg


def test_paths_that_do_not_work(tmp_path):
    d = paper_dict()
    d["plant"] = {"path": "absent.json"}
    assert "no such model file" in error_of(d, base=tmp_path)
    d = paper_dict()
    d["scenarios"][0] = {"name": "f", "kind": "file", "path": "absent.csv"}
    assert "no such file" in error_of(d, base=tmp_path)
    (tmp_path / "r.csv").write_text("t,x\n0,1\n0.004,1\n")
    d["scenarios"][0]["path"] = "r.csv"
    assert "missing column(s) r" in error_of(d, base=tmp_path)
    (tmp_path / "r.csv").write_text("t,r\n0,1\n0.01,1\n0.02,1\n")
    assert "differs from [controller] Ts" in error_of(d, base=tmp_path)
    (tmp_path / "r.csv").write_text("t,r\n0,1\n0.004,1\n0.004,1\n")
    assert "not increasing" in error_of(d, base=tmp_path)


def test_a_shipped_problem_by_its_bare_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the checkout: the installed package's problems
    assert load_problem("paper-robust").to_dict() == load_problem(default_problem_path("paper-robust")).to_dict()
    assert load_problem("paper.toml").name == load_problem(default_problem_path()).name
    with pytest.raises(ProblemError, match=r"^nope: no such problem file \(nor a shipped problem: .*paper-robust"):
        load_problem("nope")
    own = tmp_path / "paper.toml"  # a file of that name in the current folder wins
    own.write_text(default_problem_path().read_text().replace('name = "paper"', 'name = "mine"', 1))
    assert load_problem("paper.toml").name == "mine"


def test_file_level_errors(tmp_path):
    with pytest.raises(ProblemError, match="no such problem file"):
        load_problem(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[plant\nmodel = 1\n')
    with pytest.raises(ProblemError) as ei:
        load_problem(bad)
    assert "invalid TOML" in str(ei.value) and "\n" not in str(ei.value)
    typo = tmp_path / "typo.toml"
    typo.write_text(default_problem_path().read_text().replace("pm_deg = 60.0", "pm_degs = 60.0", 1))
    with pytest.raises(ProblemError) as ei:
        load_problem(typo)
    assert str(ei.value).startswith(str(typo)) and "unknown key 'pm_degs' in [design]" in str(ei.value)


def test_problem_is_frozen_and_inputs_not_mutated():
    d = paper_dict()
    before = copy.deepcopy(d)
    p = problem_from_dict(d)
    assert d == before
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        p.name = "other"  # type: ignore[misc]


# ------------------------------------------------------------ the one Scenario type
def test_scenario_sampled_form_and_limits():
    from eapopt.errors import DesignError
    from eapopt.loop.metrics import step_segments
    from eapopt.loop.scenarios import Scenario as S
    from eapopt.loop.scenarios import as_scenario

    p = load_problem(default_problem_path())
    bf = p.scenario("back-and-forth")
    assert S is Scenario  # problems re-exports the one type
    s = bf.sample(TS)
    assert s.scenario is bf and (s.name, s.u_min, s.u_max, s.kind) == ("back-and-forth", -3.0, 3.0, "back-and-forth")
    np.testing.assert_array_equal(s.r, bf.reference.sample(TS)[1])
    assert s.steps == step_segments(s.r) and s.n == int(round(55.0 / TS)) and not s.r.flags.writeable
    bare = as_scenario(np.r_[np.zeros(3), np.ones(7)])
    assert (bare.u_min, bare.u_max) == (None, None) and bare.limits(-2.0, 2.0) == (-2.0, 2.0)
    assert bare.with_limits(-2.0, 2.0).u_max == 2.0 and S("x", bare.reference, None, 5.0).limits(-2, 2) == (-2, 5.0)
    for bad, msg in ((dict(u_min=1.0, u_max=1.0), "must be below"), (dict(kind="ramp"), "unknown kind"),
                     (dict(u_min="x"), "must be a number")):
        with pytest.raises(DesignError, match=msg):
            S("x", bare.reference, **bad)
