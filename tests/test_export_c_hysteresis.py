"""The C export of a design that carries a hysteresis compensator, compiled and run against
:func:`eapopt.simulate` on Hammerstein plants (the compensated operator, a different one, with
and without direct feedthrough, every anti-windup scheme, one-sided and no limits)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from c_compiler import compile_c, need_cc, run_c

import eapopt as ea
from eapopt.cli import main
from eapopt.errors import DesignError
from eapopt.loop.simulation import plant_recursion
from eapopt.models.hysteresis import HammersteinModel, PIOperator
from eapopt.models.polynomial import PolynomialModel
from eapopt.report.c_export import export_c

TS = 0.01
OP = PIOperator((0.0, 0.6, 1.2, 1.8), (0.55, 0.2, 0.15, 0.1))
#: a plant hysteresis the compensator does not cancel (wider loops, other thresholds)
OTHER = PIOperator((0.0, 0.5, 1.1, 1.7, 2.4), (0.45, 0.2, 0.15, 0.12, 0.08))
B_DELAY = [0.0, 0.05, 0.03]
B_FEED = [0.02, 0.05, 0.03]
F = [1.0, -1.6, 0.68]
GAINS = dict(Kp=0.8, Ki=6.0, Kd=0.002, Ka=20.0, Ts=TS)

CASES = {
    "exact-delay": (OP, B_DELAY, dict(u_min=-1.2, u_max=1.5)),
    "exact-feedthrough": (OP, B_FEED, dict(u_min=-1.2, u_max=1.5)),
    "mismatch": (OTHER, B_DELAY, dict(u_min=-1.2, u_max=1.5)),
    "clamping": (OTHER, B_DELAY, dict(u_min=-1.2, u_max=1.5, antiwindup="clamping")),
    "none": (OP, B_FEED, dict(u_min=-1.2, u_max=1.5, antiwindup="none")),
    "one-sided": (OTHER, B_DELAY, dict(u_min=-0.9, antiwindup="clamping")),
    "unsaturated": (OP, B_DELAY, dict(Tf=0.02, b=0.8, c=0.5)),
}


def _case(key):
    plant_op, B, kw = CASES[key]
    hm = HammersteinModel(plant_op, PolynomialModel("oe", TS, B=B, F=F, units=("V", "mm")), (-3.0, 3.0))
    return hm, ea.PID(**GAINS, **kw, compensator=OP)


def _reference():
    t = np.arange(1500) * TS
    return 0.8 * np.sin(2 * np.pi * 0.3 * t) + 0.4 * np.sign(np.sin(2 * np.pi * 0.07 * t))


def _harness(prefix: str, hm: HammersteinModel) -> str:
    """main(): the Hammerstein plant (its PI operator, then G in transposed direct form II) in a
    closed loop through ``_step_feedthrough`` (mode c, prints y u usat) or ``_step`` (mode b, b0 = 0)."""
    plant = plant_recursion(hm.linear)
    lit = lambda v: "%.17g" % v  # noqa: E731
    arr = lambda vs: ", ".join(lit(v) for v in vs)  # noqa: E731
    R = f"{prefix}_real"
    op = hm.operator
    return f"""#include <stdio.h>
#include "{prefix}.h"

#define NZ {plant.order}
#define NP {op.n_plays}
static const double NUM[NZ + 1] = {{{arr(plant.num)}}};
static const double DEN[NZ + 1] = {{{arr(plant.den)}}};
static const double PR[NP] = {{{arr(op.thresholds)}}};
static const double PW[NP] = {{{arr(op.weights)}}};

static void plant_next(double *z, double u, double y)
{{
    int i;
    for (i = 0; i < NZ; i++)
        z[i] = NUM[i + 1] * u - DEN[i + 1] * y + (i + 1 < NZ ? z[i + 1] : 0.0);
}}

static double plant_pi(double *p, double u)
{{
    double g = 0.0, a, zi;
    int i;
    for (i = 0; i < NP; i++) {{
        a = u - PR[i];
        zi = p[i] < a ? a : p[i];
        a = u + PR[i];
        zi = a < zi ? a : zi;
        g += zi * PW[i];
        p[i] = zi;
    }}
    return g;
}}

int main(int argc, char **argv)
{{
    {prefix}_state s;
    double z[NZ], p[NP], r, y, g;
    {R} u = 0, ym, usat;
    int i;
    char mode = argc > 1 ? argv[1][0] : 'c';
    {prefix}_init(&s);
    for (i = 0; i < NZ; i++) z[i] = 0.0;
    for (i = 0; i < NP; i++) p[i] = 0.0;
    while (scanf("%lf", &r) == 1) {{
        if (mode == 'c')
            usat = {prefix}_step_feedthrough(&s, ({R})r, ({R})z[0], ({R})NUM[0], &u, &ym);
        else
            usat = {prefix}_step(&s, ({R})r, ({R})z[0]);
        g = plant_pi(p, (double)usat);
        y = z[0] + NUM[0] * g;
        plant_next(z, g, y);
        printf("%.17g %.17g %.17g\\n", y, (double)u, (double)usat);
    }}
    return 0;
}}
"""


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    need_cc()
    root = tmp_path_factory.mktemp("cexport-hyst")

    def _build(key: str, precision: str = "double", prefix: str = "strip") -> Path:
        hm, pid = _case(key)
        d = root / f"{key}-{precision}"
        export_c(pid, precision=precision, prefix=prefix).write(d)
        (d / "harness.c").write_text(_harness(prefix, hm))
        return compile_c(d / "harness", [d / f"{prefix}.c", d / "harness.c"])

    return _build


def _run(exe: Path, mode: str, r) -> np.ndarray:
    return run_c(exe, [mode], r)


@pytest.mark.parametrize("key", sorted(CASES))
def test_double_is_bit_identical_to_the_compensated_simulation(build, key):
    hm, pid = _case(key)
    r = _reference()
    sim = ea.simulate(hm, pid, r)
    out = _run(build(key), "c", r)
    assert out.shape == (r.size, 3)
    for j, name in enumerate(("y", "u", "usat")):
        assert np.array_equal(out[:, j], getattr(sim, name)), f"{key}: {name} differs"
    if pid.saturates:
        assert sim.saturated
    if plant_recursion(hm.linear).b0 == 0.0:
        board = _run(build(key), "b", r)
        assert np.array_equal(board[:, 0], sim.y) and np.array_equal(board[:, 2], sim.usat)


def test_the_design_compensator_is_what_the_simulation_applies():
    hm, pid = _case("exact-delay")
    r = _reference()
    with_own = ea.simulate(hm, pid, r)
    explicit = ea.simulate(hm, pid.replace(compensator=None), r, compensator=OP)
    bare = ea.simulate(hm, pid.replace(compensator=None), r)
    assert np.array_equal(with_own.y, explicit.y)
    assert np.max(np.abs(bare.y - with_own.y)) > 1e-3
    lin = ea.simulate(hm.linear, pid.replace(compensator=None, u_min=-np.inf, u_max=np.inf), r)
    free = ea.simulate(hm, pid.replace(u_min=-np.inf, u_max=np.inf), r)
    assert np.max(np.abs(free.y - lin.y)) < 1e-9  # exact compensation: the loop of G alone


def test_float_build_follows_the_double_simulation(build):
    hm, pid = _case("mismatch")
    r = _reference()
    sim = ea.simulate(hm, pid, r)
    out = _run(build("mismatch", "float"), "c", r)
    assert np.max(np.abs(out[:, 0] - sim.y)) <= 1e-4 * np.max(np.abs(r))
    assert np.max(np.abs(out[:, 2] - sim.usat)) <= 1e-3 * max(abs(pid.u_min), pid.u_max)


def test_design_json_round_trip_and_cli_export(tmp_path, capsys):
    _, pid = _case("exact-feedthrough")
    path = tmp_path / "d.json"
    ea.save_design(pid, path)
    d = json.loads(path.read_text())
    assert d["compensator"] == {"operator": "prandtl-ishlinskii", "thresholds": list(OP.thresholds),
                                "weights": list(OP.weights)}
    assert ea.load_design(path) == pid
    assert "compensator" not in pid.replace(compensator=None).to_dict()
    assert main(["export", str(path), "--c", "--prefix", "strip", "--out", str(tmp_path / "fw")]) == 0
    text = (tmp_path / "fw" / "strip.c").read_text()
    assert "strip_inv_w[STRIP_N_PLAYS]" in text and "#define STRIP_N_PLAYS 4" in (tmp_path / "fw" / "strip.h").read_text()
    assert "4 plays" in capsys.readouterr().out


@pytest.mark.parametrize("comp, what", [
    ([1, 2], "must be an object"),
    ({"thresholds": [0.0, 1.0], "weights": [1.0]}, "as many weights"),
    ({"thresholds": [0.0], "weights": [1.0], "gain": 2}, "unknown: gain"),
    ({"operator": "bouc-wen", "thresholds": [0.0], "weights": [1.0]}, "unknown compensator operator"),
    ({"thresholds": [0.0, 1.0], "weights": [-1.0, 0.5]}, "partial sum"),
])
def test_bad_compensator_in_a_design_file_is_one_line(tmp_path, capsys, comp, what):
    d = ea.PID(**GAINS).to_dict()
    d["compensator"] = comp
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(DesignError, match=what):
        ea.load_design(path)
    assert main(["export", str(path), "--c", "--out", str(tmp_path / "fw")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("eapopt: error:") and "\n" not in err and what in err
    assert not (tmp_path / "fw").exists()


def test_a_compensator_must_be_a_pi_operator():
    with pytest.raises(DesignError, match="PIOperator"):
        ea.PID(**GAINS, compensator={"thresholds": [0.0]})
