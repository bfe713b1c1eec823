"""Operating points first-class: estimated by ``fit``, recorded with the model, stated absolute in problem
files, carried by designs, and built into the exported C, which regulates the absolute plant.

Plants: a thermal stage (heater 0-24 V, 1.5 degC/V, 22 degC ambient, 2 s dead time, Ts 0.5 s) and a
pressure stage unlike it (valve in % held at 30 % at rest, -0.8 kPa/% about 101.3 kPa, 0.3 s dead
time, Ts 0.1 s: a negative gain and a non-zero input offset).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from c_compiler import compile_c, need_cc, run_c
from dead_time_plant import plant_model, record

import eapopt as ea
from eapopt.cli import main
from eapopt.identification.operating_point import estimate_operating_point, remove_operating_points

THERMAL = dict(K=1.5, tau=25.0, dead=2.0, Ts=0.5, u_rest=0.0, y_rest=22.0, lo=0.0, hi=24.0, units=("V", "degC"),
               name="thermal")
PRESSURE = dict(K=-0.8, tau=4.0, dead=0.3, Ts=0.1, u_rest=30.0, y_rest=101.3, lo=0.0, hi=100.0, hold=1.5, rest=3.0,
                units=("%", "kPa"), name="pressure")
PLANTS = {"thermal": (THERMAL, 40.0), "pressure": (PRESSURE, 85.0)}  # (plant, absolute set-point)


def _true(p):
    return plant_model(p["K"], p["tau"], p["dead"], p["Ts"], p["units"])


# ---------------------------------------------------------------- estimation
@pytest.mark.parametrize("n, L", [(7500, 300), (1203, 300), (601, 150), (9, 2), (2, 1), (1, 1)])
def test_the_fir_normal_equations_are_the_regressions(n, L):
    """H and g equal X'X and X'y of the FIR regression with a constant (to rounding)."""
    from eapopt.identification.operating_point import _fir_normal_equations

    rng = np.random.default_rng(n)
    u, y = rng.standard_normal(n) + 0.5, rng.standard_normal(n)
    H, g = _fir_normal_equations(u, y, L)
    X = np.column_stack([np.r_[np.zeros(i), u[: n - i]][L:] for i in range(L)] + [np.ones(n - L)])
    np.testing.assert_allclose(H, X.T @ X, rtol=1e-12, atol=1e-12 * n)
    np.testing.assert_allclose(g, X.T @ y[L:], rtol=1e-12, atol=1e-12 * n)


@pytest.mark.parametrize("key", PLANTS)
@pytest.mark.parametrize("seed", [0, 3])
def test_a_record_that_starts_at_rest_gives_its_rest_level(key, seed):
    p = PLANTS[key][0]
    d = record(**p, seed=seed, sigma=0.1)
    op = estimate_operating_point(d)
    m = int(round(p["rest"] if "rest" in p else 20.0) / p["Ts"])
    assert op.how == "rest" and op.input == p["u_rest"]
    assert abs(op.output - p["y_rest"]) <= 4 * 0.1 / np.sqrt(m)  # the mean of m noisy samples at rest
    # the output at rest at zero input, on the plant's line y = y_rest + K (u - u_rest)
    assert op.at_zero == pytest.approx(p["y_rest"] - p["K"] * p["u_rest"], abs=0.02 * np.ptp(d.y))


@pytest.mark.parametrize("sigma", [0.1, 1.0])
def test_a_record_that_does_not_start_at_rest_gives_the_equilibrium_the_plant_rests_at(sigma):
    d = record(**dict(THERMAL, rest=0.0), seed=2, sigma=sigma)  # the plant was at rest at 0 V, the input starts elsewhere
    op = estimate_operating_point(d)
    nk = _true(THERMAL).nk  # the samples before the input can move the output
    assert op.how == "equilibrium" and d.u[0] > 5.0
    assert abs(op.output - THERMAL["y_rest"]) <= 4 * sigma / np.sqrt(nk)
    assert op.output == pytest.approx(op.at_zero + THERMAL["K"] * op.input, abs=0.02 * np.ptp(d.y))  # on the line


def test_data_about_the_origin_are_fitted_as_they_are():
    rng = np.random.default_rng(0)
    u = np.repeat(np.sign(rng.standard_normal(300)), 5)  # a binary input from +-1: u[0] != 0, about the origin
    y = ea.PolynomialModel("oe", 0.01, B=[0.3], F=[1, -0.7], nk=1).simulate(u) + 0.05 * rng.standard_normal(u.size)
    d = ea.IOData(t=np.arange(u.size) * 0.01, u=u, y=y)
    out, ops = remove_operating_points([d], "auto")
    assert ops[0].how == "none" and out[0] is d
    assert abs(estimate_operating_point(d).at_zero) < 0.02 * np.ptp(y)
    r = ea.fit(d, "oe", (1, 1, 1), n_random=0)
    assert r.model.offsets == (0.0, 0.0) and r.operating_point.how == "none"


# ------------------------------------------------------------------- the fit
@pytest.mark.parametrize("key", PLANTS)
def test_fit_of_absolute_data_estimates_and_records_the_operating_point(key, tmp_path, capsys):
    p = PLANTS[key][0]
    true = _true(p)
    path = tmp_path / f"{key}.csv"
    ea.save_data(record(**p, seed=1, sigma=0.05, n=1200), path)
    out = tmp_path / "m.json"
    assert main(["fit", str(path), "--structure", "oe", "--orders", "1", "1", str(true.nk), "--random", "0",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Operating point: u0 = " in text and "the record starts at rest there" in text
    assert "verdict: ok (converged" in text
    m = ea.load_model(out)
    assert m.dc_gain() == pytest.approx(p["K"], rel=0.01)
    assert m.offsets[0] == p["u_rest"] and m.offsets[1] == pytest.approx(p["y_rest"], abs=0.05)
    doc = json.loads(out.read_text())
    assert doc["offsets"] == {"input": m.offsets[0], "output": m.offsets[1]}
    assert doc["operating_point"]["how"] == "rest"


def test_without_the_operating_point_the_absolute_fit_is_wrong_and_said_to_be():
    d = record(**THERMAL, seed=1, sigma=0.05, n=1200)
    raw = ea.fit(d, "oe", (1, 1, 5), n_random=0, offsets="none")
    assert not raw.ok  # the ambient read as a response to the heater
    hint = [w for w in raw.warnings if "is not about the origin" in w]
    assert len(hint) == 1 and "fit with offsets auto" in hint[0]
    level = float(re.search(r"the output at rest at zero input is about ([-\d.]+) degC", hint[0]).group(1))
    assert level == pytest.approx(22.0, abs=0.2)
    good = ea.fit(d, "oe", (1, 1, 5), n_random=0)
    assert good.ok and good.model.dc_gain() == pytest.approx(1.5, rel=0.01)
    assert not any("not about the origin" in w for w in good.warnings)


# ------------------------------------------------------------- problem files
def _thermal_model():
    return _true(THERMAL).replace(offsets=(0.0, 22.0), noise_variance=0.01)


def test_problem_new_states_the_operating_point_and_absolute_levels(tmp_path, capsys):
    ea.save_model(_thermal_model(), tmp_path / "m.json")
    out = tmp_path / "p.toml"
    assert main(["problem", "new", "--model", str(tmp_path / "m.json"), "--drive", "0", "24", "--setpoint", "40",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    text = out.read_text()
    assert "[operating_point]" in text and "output = 22.0" in text and "setpoint = 40.0" in text
    assert "u_min = 0.0" in text and "u_max = 24.0" in text
    assert main(["problem", "new", "--model", str(tmp_path / "m.json"), "--drive", "0", "24", "--setpoint", "22"]) == 2
    assert main(["problem", "new", "--model", str(tmp_path / "m.json"), "--drive", "0", "24", "--setpoint", "80"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and "is the model's operating-point output" in err[0]
    assert "holding r = 80 degC needs u = 38.67 V" in err[1] and "limited to [0, 24] V" in err[1]  # 58 / 1.5 V
    prob = ea.load_problem(out)
    assert prob.operating_point == (0.0, 22.0)
    assert (prob.controller.u_min, prob.controller.u_max) == (0.0, 24.0)  # u0 = 0: the same as absolute
    sc = prob.scenarios[0].sample(prob.controller.Ts)
    assert np.allclose(sc.r, 18.0) and sc.name == "step-to-40degC"  # deviations: the step from the rest at y0


def test_problem_levels_are_absolute_and_held_as_deviations(tmp_path):
    m = _true(PRESSURE).replace(offsets=(30.0, 101.3))
    ea.save_model(m, tmp_path / "m.json")
    (tmp_path / "p.toml").write_text(
        'name = "p"\n[plant]\npath = "m.json"\n'
        '[controller]\nTs = 0.1\nu_min = 0.0\nu_max = 100.0\n[constraints]\npm_deg = 50.0\n'
        '[[scenarios]]\nname = "down"\nkind = "step"\nsetpoint = 85.0\nduration_s = 30.0\n'
        '[[scenarios]]\nname = "narrow"\nkind = "step"\nsize = -5.0\nduration_s = 30.0\nu_min = 10.0\nu_max = 90.0\n'
        '[[scenarios]]\nname = "load"\nkind = "load"\nload = 5.0\nsetpoint = 95.0\nduration_s = 30.0\n')
    prob = ea.load_problem(tmp_path / "p.toml")
    assert prob.operating_point == (30.0, 101.3)
    assert (prob.controller.u_min, prob.controller.u_max) == (-30.0, 70.0)
    assert prob.controller.absolute_limits == (0.0, 100.0)
    assert prob.scenario("down").sample(0.1).r[-1] == pytest.approx(85.0 - 101.3)
    narrow = prob.scenario("narrow")
    assert (narrow.u_min, narrow.u_max) == (-20.0, 60.0)
    assert prob.scenario("load").sample(0.1).r[0] == pytest.approx(95.0 - 101.3)
    (tmp_path / "bad.toml").write_text((tmp_path / "p.toml").read_text().replace("setpoint = 85.0", "setpoint = 85.0\nsize = 1.0"))
    assert main(["tune", "--problem", str(tmp_path / "bad.toml")]) == 2


# ------------------------------------------------------ the exported C, absolute
def _harness(prefix: str, true: ea.PolynomialModel, u_rest: float, y_rest: float) -> str:
    """C main(): the absolute plant ``y = y_rest + G (u - u_rest)`` (direct form, no feedthrough) run with the
    exported controller.  argv: set-point after the step, the drive the plant rests at before, samples."""
    num, den = (np.asarray(v, float) for v in true.plant_polynomials())
    lit = lambda v: "%.17g" % v  # noqa: E731
    nn, nd = len(num), len(den)
    return f"""#include <stdio.h>
#include <stdlib.h>
#include "{prefix}.h"

static const double NUM[{nn}] = {{{", ".join(lit(v) for v in num)}}};
static const double DEN[{nd}] = {{{", ".join(lit(v) for v in den)}}};

int main(int argc, char **argv)
{{
    {prefix}_state s;
    double du[{nn}], dy[{nd}], r1, u_now, y, y_start, g1 = 0.0, a1 = 0.0;
    int i, k, n;
    if (argc != 4) return 2;
    r1 = atof(argv[1]);
    u_now = atof(argv[2]);
    n = atoi(argv[3]);
    for (i = 0; i < {nn}; i++) g1 += NUM[i];
    for (i = 0; i < {nd}; i++) a1 += DEN[i];
    for (i = 0; i < {nn}; i++) du[i] = u_now - {lit(u_rest)};
    for (i = 0; i < {nd}; i++) dy[i] = g1 / a1 * (u_now - {lit(u_rest)});
    y = {lit(y_rest)} + dy[0];
    y_start = y;
    {prefix}_start(&s, y, y, u_now);  /* take over where the plant is, holding its level */
    for (k = 0; k < n; k++) {{
        double r = k < 10 ? y_start : r1, acc;
        u_now = (double){prefix}_step(&s, r, y);
        for (i = {nn} - 1; i > 0; i--) du[i] = du[i - 1];
        du[0] = u_now - {lit(u_rest)};
        acc = 0.0;
        for (i = 1; i < {nn}; i++) acc += NUM[i] * du[i - 1];
        for (i = 1; i < {nd}; i++) acc -= DEN[i] * dy[i - 1];
        for (i = {nd} - 1; i > 0; i--) dy[i] = dy[i - 1];
        dy[0] = acc;
        printf("%.17g %.17g\\n", y, u_now);
        y = {lit(y_rest)} + acc;
    }}
    return 0;
}}
"""


def _compiled(tmp_path, design: ea.PID, true, p) -> "Path":  # noqa: F821
    need_cc()
    code = ea.export_c(design, units=p["units"])
    code.write(tmp_path)
    (tmp_path / "harness.c").write_text(_harness(code.prefix, true, p["u_rest"], p["y_rest"]))
    return compile_c(tmp_path / "harness", [tmp_path / code.source_name, tmp_path / "harness.c"])


def _closed_loop(exe, setpoint: float, u_start: float, n: int) -> np.ndarray:
    return run_c(exe, [repr(setpoint), repr(u_start), str(n)])


def _check_regulates(out, p, setpoint, u_start, design):
    y, u = out[:, 0], out[:, 1]
    y_start = p["y_rest"] + p["K"] * (u_start - p["u_rest"])
    assert np.all(u[:10] == pytest.approx(u_start, abs=1e-9))  # bumpless: the drive held where the plant was
    lo, hi = design.absolute_limits
    assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)  # absolute drive within the absolute limits
    band = 0.02 * abs(setpoint - y_start)
    assert np.all(np.abs(y[-len(y) // 4:] - setpoint) <= band)  # settled at the absolute set-point
    assert np.all(np.abs(y[:10] - y_start) < 1e-9)


def _pi_design(p, m):
    """A slow, safe PI for the plant's deviations (IMC-like: Kp = 0.3 tau / (K (tau + dead)), Ti = tau)."""
    kp = 0.3 * p["tau"] / (p["K"] * (p["tau"] + p["dead"]))
    return ea.PID(Kp=kp, Ki=kp / p["tau"], Kd=0.0, Ka=1.0 / p["tau"], Ts=p["Ts"], u_min=p["lo"] - m.offsets[0],
                  u_max=p["hi"] - m.offsets[0], offsets=m.offsets)


@pytest.mark.parametrize("key", PLANTS)
@pytest.mark.parametrize("start", ["rest", "running"])
def test_exported_c_takes_absolute_signals_and_starts_bumplessly(key, start, tmp_path):
    p, setpoint = PLANTS[key]
    true = _true(p)
    m = true.replace(offsets=(p["u_rest"], p["y_rest"]))
    design = _pi_design(p, m)
    exe = _compiled(tmp_path, design, true, p)
    u_start = p["u_rest"] if start == "rest" else p["u_rest"] + 0.25 * (p["hi"] - p["u_rest"])
    n = int(round(20 * (p["tau"] + p["dead"]) / p["Ts"]))
    out = _closed_loop(exe, setpoint, u_start, n)
    _check_regulates(out, p, setpoint, u_start, design)
    h = (tmp_path / "eapopt_pid.h").read_text()
    assert f"#define EAPOPT_PID_Y0 ({p['y_rest']!r})" in h and "eapopt_pid_start" in h


@pytest.mark.slow
@pytest.mark.parametrize("key", PLANTS)
def test_absolute_data_to_c_that_regulates_the_absolute_plant(key, tmp_path, capsys):
    """fit -> problem new -> tune -> export C, all from absolute data; the C runs the absolute plant."""
    p, setpoint = PLANTS[key]
    true = _true(p)
    ea.save_data(record(**p, seed=4, sigma=0.05), tmp_path / "lab.csv")
    model, prob, design = tmp_path / "m.json", tmp_path / "p.toml", tmp_path / "d.json"
    assert main(["fit", str(tmp_path / "lab.csv"), "--structure", "oe", "--orders", "1", "1", "0", "--nk", "auto",
                 "--random", "0", "--out", str(model)]) == 0
    assert main(["problem", "new", "--model", str(model), "--drive", str(p["lo"]), str(p["hi"]),
                 "--setpoint", str(setpoint), "--out", str(prob)]) == 0
    assert main(["tune", "--problem", str(prob), "--out", str(design)]) == 0
    capsys.readouterr()
    pid = ea.load_design(design)
    # the problem file keeps the shortest digits that read back within 1e-12 (problem/template.py)
    assert pid.offsets == pytest.approx(ea.load_model(model).offsets, rel=1e-12) and pid.absolute_limits == pytest.approx((p["lo"], p["hi"]))
    assert main(["export", str(design), "--c", "--out", str(tmp_path / "c")]) == 0
    exe = _compiled(tmp_path / "c", pid, true, p)
    out = _closed_loop(exe, setpoint, p["u_rest"], int(round(20 * (p["tau"] + p["dead"]) / p["Ts"])))
    _check_regulates(out, p, setpoint, p["u_rest"], pid)


# ------------------------------------------------------ designs, figures, reports
def test_design_json_carries_the_operating_point(tmp_path):
    pid = ea.PID(Kp=1.0, Ki=0.1, Kd=0.0, Ts=0.1, u_min=-30.0, u_max=70.0, offsets=(30.0, 101.3))
    assert pid.absolute_limits == (0.0, 100.0)
    ea.save_design(pid, tmp_path / "d.json")
    doc = json.loads((tmp_path / "d.json").read_text())
    assert doc["offsets"] == {"input": 30.0, "output": 101.3} and doc["format"] == 2
    assert (doc["u_min"], doc["u_max"]) == (0.0, 100.0)  # absolute, as the problem file states them
    assert ea.load_design(tmp_path / "d.json") == pid
    old = {k: v for k, v in doc.items() if k != "format"}  # format 1: the limits were the deviations
    (tmp_path / "old.json").write_text(json.dumps({**old, "u_min": -30.0, "u_max": 70.0, "drive_limits": [0.0, 100.0]}))
    assert ea.load_design(tmp_path / "old.json") == pid
    (tmp_path / "new.json").write_text(json.dumps({**doc, "format": 3}))
    with pytest.raises(ea.DesignError, match="design format 3 is newer than this eapopt reads"):
        ea.load_design(tmp_path / "new.json")
    with pytest.raises(ea.DesignError, match="design offsets must be finite"):
        ea.PID(Kp=1.0, Ki=0.1, Kd=0.0, Ts=0.1, offsets=(float("nan"), 0.0))


def test_response_figure_of_a_design_with_an_operating_point_is_absolute():
    import matplotlib

    matplotlib.use("Agg")
    from eapopt.report.plotting import plot_responses

    m = _thermal_model()
    pid = _pi_design(THERMAL, m)
    sim = ea.simulate(m, pid, ea.step(18.0, duration=200.0))
    fig = plot_responses([sim], limits=(pid.u_min, pid.u_max))
    ax1, ax2 = fig.axes[:2]
    assert "absolute" in ax1.get_ylabel() and "degC" in ax1.get_ylabel() and "absolute" in ax2.get_ylabel()
    y_line = [ln for ln in ax1.get_lines() if ln.get_label() == pid.label][0]
    np.testing.assert_allclose(y_line.get_ydata(), 22.0 + sim.y)
    assert ax1.get_ylim()[0] > 15.0  # the axis shows 22 .. 40 degC, not 0 .. 18


def test_simulate_and_compare_state_the_operating_point(tmp_path, capsys):
    m = _thermal_model()
    ea.save_model(m, tmp_path / "m.json")
    ea.save_design(_pi_design(THERMAL, m), tmp_path / "d.json")
    assert main(["simulate", str(tmp_path / "d.json"), "--model", str(tmp_path / "m.json"), "--step", "18"]) == 0
    text = capsys.readouterr().out
    assert "operating point: u0 = 0 V, y0 = 22 degC, drive [0, 24] V absolute" in text
    assert "from (degC abs)  set-point (degC abs)  u low (V abs)  u high (V abs)" in text and "peak |u|" not in text
    cells = text.splitlines()[-1].split()
    assert (float(cells[2]), float(cells[3])) == (22.0, 40.0)  # from rest at the ambient to 22 + 18 degC
    other = ea.PID(Kp=1.0, Ki=0.05, Kd=0.0, Ts=0.5, u_min=0.0, u_max=24.0)  # made for a plant about the origin
    ea.save_design(other.replace(name="origin"), tmp_path / "o.json")
    assert main(["compare", str(tmp_path / "d.json"), str(tmp_path / "o.json"), "--model", str(tmp_path / "m.json")]) == 0
    out = capsys.readouterr().out
    assert "operating point u0 = 0 V, y0 = 22 degC (hand)" in out
    assert "note: origin was designed for the operating point (0.0, 0.0), the model's is (0.0, 22.0)" in out


def test_an_unreachable_absolute_setpoint_is_refused_in_absolute_units(tmp_path):
    m = _true(PRESSURE).replace(offsets=(30.0, 101.3))
    ea.save_model(m, tmp_path / "m.json")
    (tmp_path / "p.toml").write_text(
        'name = "p"\n[plant]\npath = "m.json"\n[controller]\nTs = 0.1\nu_min = 0.0\nu_max = 100.0\n'
        '[constraints]\npm_deg = 50.0\n[[scenarios]]\nname = "low"\nkind = "step"\nsetpoint = 40.0\nduration_s = 30.0\n')
    with pytest.raises(ea.InfeasibleError) as ei:
        ea.tune(ea.load_problem(tmp_path / "p.toml"))
    msg = str(ei.value)  # 40 kPa needs 30 + 61.3 / 0.8 = 106.6 % of a 0-100 % valve
    assert "holding r = 40 kPa needs u = 106.6 %" in msg and "limited to [0, 100] %" in msg
