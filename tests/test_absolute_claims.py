"""Two actuators of one's own, end to end through the installed ``eapopt`` command, in absolute units;
every printed claim checked against a number computed without eapopt.

The stages (tests/own_stages.py): a thermal stage (heater 0..24 V, degC over a 22 degC ambient, 2 s of
dead time, Ts 0.5 s) and a voice-coil stage (+-2 A, um about a 35 um sensor rest reading, an 80 Hz
resonance, 5 kHz, one sample of computation delay), and other members of each class drawn with a
seed.  The chain is fit -> problem new (an absolute set-point) -> a load test added as a user edits
the file -> tune -> compare -> simulate -> design -> verify -> export; the checks:

* the fit's DC gain and operating point against the simulator's truth (python-control);
* every absolute level the tables print (from, set-point, u low, u high) and the step and load metrics
  against the exported C law (compiled, called through ctypes) run on the fitted model's absolute
  plant (a python-control state-space realisation);
* phase margin and Ms against python-control's margins and a dense frequency grid, the drive noise
  against the H2 norm of ``C/(1 + CP)`` from python-control's impulse response;
* the exported C on the true absolute plant: bumpless, within the absolute drive limits, settled at
  the absolute set-point.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import control as ct
import numpy as np
import own_stages as st
import pytest
from c_compiler import compile_c, need_cc

import eapopt as ea

EAPOPT = Path(sys.executable).with_name("eapopt")
BAND = 0.02


# ------------------------------------------------------------------ helpers
def cli(*args, cwd: Path) -> tuple[str, str]:
    """Run the installed ``eapopt``; (stdout, stderr) of a successful run."""
    env = dict(os.environ, MPLBACKEND="Agg")
    res = subprocess.run([str(EAPOPT), *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env,
                         timeout=600)
    assert res.returncode == 0, f"eapopt {' '.join(map(str, args))}: exit {res.returncode}\n{res.stderr}"
    assert "Traceback" not in res.stderr
    return res.stdout, res.stderr


def tables(text: str) -> list[list[dict]]:
    """Every aligned table of a command's output: a list of rows, each {header: cell}."""
    lines = text.splitlines()
    out = []
    for i, rule in enumerate(lines):
        if i == 0 or not re.fullmatch(r"-+(  -+)*", rule):
            continue
        starts = [m.start() for m in re.finditer(r"-+", rule)] + [None]
        head = _cut(lines[i - 1], starts)
        rows = []
        for ln in lines[i + 1:]:
            if len(ln) != len(rule):
                break
            rows.append(dict(zip(head, _cut(ln, starts))))
        out.append(rows)
    return out


def _cut(line: str, starts: list) -> list[str]:
    """The cells of a table line, cut at the columns' starts."""
    return [line[a:b].strip() for a, b in zip(starts, starts[1:])]


def close(printed: str | float, value: float, *, rel=6e-4, abs_=0.0) -> bool:
    """A printed 4-significant-digit number agrees with ``value``."""
    return math.isclose(float(printed), value, rel_tol=rel, abs_tol=abs_ + 1e-12)


class CLaw:
    """The exported C controller, compiled to a shared library and called through ctypes."""

    def __init__(self, folder: Path, prefix: str = "eapopt_pid"):
        lib = compile_c(folder / f"lib{prefix}.so", [folder / f"{prefix}.c"], shared=True)
        self.lib = ctypes.CDLL(str(lib))
        d = ctypes.c_double
        for name, args in (("init", []), ("start", [d, d, d]), ("step", [d, d])):
            f = getattr(self.lib, f"{prefix}_{name}")
            f.argtypes = [ctypes.c_void_p] + args
            f.restype = d if name == "step" else None
        self._p = prefix
        self.state = (ctypes.c_double * 8)()

    def init(self):
        getattr(self.lib, f"{self._p}_init")(self.state)

    def start(self, r, y, u):
        getattr(self.lib, f"{self._p}_start")(self.state, r, y, u)

    def step(self, r, y) -> float:
        return getattr(self.lib, f"{self._p}_step")(self.state, r, y)


def run_loop(law: CLaw, plant, y_now: float, r: float, n: int, load: float = 0.0):
    """(y, u): the absolute measurement and the absolute drive the law writes, sample by sample; ``load``
    (input units) is added to the drive at the plant's input from sample 0."""
    ys, us = np.empty(n), np.empty(n)
    y = y_now
    for k in range(n):
        u = law.step(r, y)
        ys[k], us[k] = y, u
        y = plant(u + load)
    return ys, us


def settling_time(y, r, half, Ts) -> float:
    """The time after which ``|y - r| <= half`` to the end (the first sample of that stretch)."""
    out = np.nonzero(np.abs(np.asarray(y) - r) > half)[0]
    if out.size and out[-1] == len(y) - 1:
        return math.inf
    return 0.0 if out.size == 0 else (int(out[-1]) + 1) * Ts


def controller_tf(d: dict):
    """C(z) of a design JSON's gains by the law's formula (python-control)."""
    Ts, Kp, Ki, Kd, Tf = (float(d[k]) for k in ("Ts", "Kp", "Ki", "Kd", "Tf"))
    z = ct.tf([1.0, 0.0], [1.0], Ts)
    c = Kp + Ki * Ts / (z - 1)
    if Kd:
        alpha, beta = (2 * Tf - Ts) / (2 * Tf + Ts), 2 * Kd / (2 * Tf + Ts)
        c = c + beta * (z - 1) / (z - alpha)
    return ct.minreal(c, verbose=False)


def loop_checks(design: dict, g, Ts: float) -> dict:
    """PM (deg, the smallest over the gain crossovers), the delay margin (samples) and ||KS||_2 from
    python-control; GM (dB) and Ms from python-control's frequency response on a dense grid.

    The GM is read where the grid's L crosses the negative real axis (linear interpolation between
    grid points, and the Nyquist frequency when L is negative real there): on the fast voice-coil
    loops ``ct.stability_margins`` also reports phase crossovers where the phase is near -100 deg
    (roots of its polynomial method that are not crossings), and its GM with them.
    """
    C = controller_tf(design)
    L = C * g
    _, pm, _, _, wgc, _ = ct.stability_margins(L)
    w = np.concatenate([np.logspace(-6, 0, 200_000) * math.pi / Ts, [math.pi / Ts]])
    Lw = np.squeeze(L(np.exp(1j * w * Ts)))
    ms = float(np.max(1.0 / np.abs(1.0 + Lw)))
    im = Lw.imag
    cross = np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (Lw.real[:-1] < 0))[0]
    at = [abs(Lw[i] + (Lw[i + 1] - Lw[i]) * im[i] / (im[i] - im[i + 1])) for i in cross]
    if Lw[-1].real < 0 and abs(im[-1]) <= 1e-9 * abs(Lw[-1]):
        at.append(abs(Lw[-1]))
    gm = 1.0 / max(at) if at else math.inf
    ks = ct.feedback(C, g)
    n = 200_000 if Ts < 1e-2 else 20_000
    _, h = ct.impulse_response(ks, T=np.arange(n) * Ts)
    h = np.squeeze(h) * Ts  # python-control's discrete impulse is a unit pulse over Ts
    return {"pm": float(pm), "ms": ms, "ks_h2": float(np.sqrt(np.sum(h ** 2))),
            "gm_db": 20 * math.log10(gm) if math.isfinite(gm) else math.inf,
            "delay_samples": math.radians(pm) / wgc / Ts,  # the crossover's phase margin as a delay
            "crossovers": int(np.count_nonzero(np.diff(np.sign(np.abs(Lw) - 1.0))))}


# ---------------------------------------------------------------- the chain
STAGES = [("thermal", None), ("vcm", None), ("thermal", 11), ("vcm", 5)]


def _setpoint(p) -> float:
    """An absolute set-point the drive can hold: 60 % (thermal) / 30 % (voice coil) of the reach."""
    frac = 0.6 if p["kind"] == "thermal" else 0.3
    return round(p["y_rest"] + frac * p["K"] * (p["hi"] - p["u_rest"]), 1)


def _load(p) -> float:
    return round(-0.1 * (p["hi"] - p["lo"]) if p["kind"] == "thermal" else 0.1 * p["hi"], 3)


def _fit_args(p) -> list[str]:
    if p["kind"] == "thermal":
        return ["--structure", "oe", "--orders", "1", "1", "0", "--nk", "auto"]
    return ["--structure", "oe", "--orders", "2", "2", str(1 + p["delay"])]


@pytest.mark.slow
@pytest.mark.parametrize("kind, seed", STAGES, ids=[f"{k}-{s or 'nominal'}" for k, s in STAGES])
def test_own_actuator_end_to_end_in_absolute_units(kind, seed, tmp_path):
    need_cc()
    p = st.draw(kind, seed)
    g_true = st.discrete_tf(p)
    ea.save_data(st.lab_record(p, seed=1 + (seed or 0)), tmp_path / "lab.csv")
    u_unit, y_unit = p["units"]

    # fit: the operating point estimated and recorded, the gain right, "ok" only beside passing residuals
    out, _ = cli("fit", "lab.csv", *_fit_args(p), "--random", "0", "--out", "m.json", cwd=tmp_path)
    model = ea.load_model(tmp_path / "m.json")
    mj = json.loads((tmp_path / "m.json").read_text())
    dc_true = float(ct.dcgain(g_true))
    assert model.dc_gain() == pytest.approx(dc_true, rel=0.02)
    assert model.offsets[0] == p["u_rest"] and model.offsets[1] == pytest.approx(p["y_rest"], abs=5 * p["sigma"])
    line = [ln for ln in out.splitlines() if ln.startswith("Operating point:")][0]
    assert f"y0 = {model.offsets[1]:.6g} {y_unit}" in line and "estimated" in line
    assert ("verdict: ok" in out) == ("Residual analysis: PASS" in out)
    g_fit = st.model_tf(model)
    u0, y0 = model.offsets

    # problem new with an absolute set-point; a load test added as a user edits the file
    target, load = _setpoint(p), _load(p)
    cli("problem", "new", "--model", "m.json", "--drive", p["lo"], p["hi"], "--setpoint", target, "--out", "p.toml",
        cwd=tmp_path)
    text = (tmp_path / "p.toml").read_text()
    assert f"setpoint = {target!r}" in text and f"u_min = {float(p['lo'])!r}" in text
    step_name = re.search(r'name = "(step-[^"]+)"', text).group(1)
    dur = float(re.search(r"duration_s = ([\d.e+-]+)", text).group(1))
    (tmp_path / "p.toml").write_text(text + f'\n[[scenarios]]\nname = "load"\nkind = "load"\nsetpoint = {target}\n'
                                            f"load = {load}\nduration_s = {dur}\n")

    # tune: the printed absolute levels and metrics
    out, _ = cli("tune", "--problem", "p.toml", "--out", "d.json", cwd=tmp_path)
    dj = json.loads((tmp_path / "d.json").read_text())
    assert dj["format"] == 2 and (dj["u_min"], dj["u_max"]) == (p["lo"], p["hi"])  # absolute limits
    assert dj["offsets"]["input"] == u0 and dj["offsets"]["output"] == pytest.approx(y0, rel=1e-12, abs=1e-12)
    assert f"y0 = {y0:.6g} {y_unit}, drive [{p['lo']:g}, {p['hi']:g}] {u_unit} absolute" in out
    for lo_s, hi_s in re.findall(r"no input within \[([^,]+), ([^\]]+)\]", out):  # a certificate's limits
        assert (float(lo_s), float(hi_s)) == pytest.approx((p["lo"], p["hi"]))
    tuned = [r for t in tables(out) for r in t if r.get("design") == "tuned" and r["scenario"] == step_name][0]

    # the exported C, run on the fitted model's absolute plant from rest: every printed step number
    cli("export", "d.json", "--c", "--out", "c", cwd=tmp_path)
    law = CLaw(tmp_path / "c")
    n = int(round(dur / p["Ts"]))
    plant, y_start = st.plant_from_tf(g_fit, u0, y0)
    law.init()
    y, u = run_loop(law, plant, y_start, target, n)
    step = target - y0
    half = BAND * abs(step)
    ts = settling_time(y, target, half, p["Ts"])
    over = 100 * max(0.0, float(np.max(np.sign(step) * (y - y0))) - abs(step)) / abs(step)
    assert close(tuned[f"from ({y_unit} abs)"], y0) and close(tuned[f"set-point ({y_unit} abs)"], target)
    assert close(tuned[f"u low ({u_unit} abs)"], float(np.min(u)), abs_=1e-9 * p["hi"])
    assert close(tuned[f"u high ({u_unit} abs)"], float(np.max(u)), abs_=1e-9 * p["hi"])
    assert close(tuned["settling 2% (s)"], ts) and close(tuned["overshoot %"], over, abs_=1e-3)
    assert p["lo"] <= np.min(u) and np.max(u) <= p["hi"]

    # compare: the same levels, the margins, the drive noise, "verified" against the problem's PM
    out, err = cli("compare", "d.json", "--problem", "p.toml", cwd=tmp_path)
    rows = {r["scenario"]: r for r in tables(out)[0]}
    lc = loop_checks(dj, g_fit, p["Ts"])
    row = rows[step_name]
    assert close(row["PM (deg)"], lc["pm"], rel=2e-3) and close(row["Ms"], lc["ms"], rel=2e-3)
    assert row["GM (dB)"] == "inf" if lc["gm_db"] == math.inf else close(row["GM (dB)"], lc["gm_db"], rel=2e-3)
    if lc["crossovers"] == 1:  # then the delay margin is that crossover's phase margin over its frequency
        assert close(row["delay margin (samples)"], lc["delay_samples"], rel=2e-3)
    noise = math.sqrt(model.noise_variance)
    assert close(row[f"drive noise ({u_unit} rms)"], noise * lc["ks_h2"], rel=5e-3)
    assert row["verified"] == ("yes" if lc["pm"] >= 60.0 - 0.01 and lc["ms"] > 0 else "no")
    assert close(row[f"u high ({u_unit} abs)"], float(np.max(u)), abs_=1e-9 * p["hi"])
    assert "PM >= 60 deg" in err and "note:" not in out  # the design is for the model's operating point

    # the load test, from rest on the set-point, in simulate's table and against the C law
    out, _ = cli("simulate", "d.json", "--problem", "p.toml", cwd=tmp_path)
    lrow = [r for t in tables(out) for r in t if r.get("scenario") == "load"][0]
    u_eq = u0 + step / float(ct.dcgain(g_fit))
    plant, y_eq = st.plant_from_tf(g_fit, u0, y0, u_start=u_eq)
    law.start(target, y_eq, u_eq)
    yl, ul = run_loop(law, plant, y_eq, target, n, load=load)
    scale = abs(float(ct.dcgain(g_fit)) * load)
    assert close(lrow[f"set-point ({y_unit} abs)"], target)
    assert close(lrow[f"peak deviation ({y_unit})"], float(np.max(np.abs(target - yl))), rel=1e-3)
    assert close(lrow["settling 0.02 (s)"], settling_time(yl, target, BAND * scale, p["Ts"]))
    assert close(lrow[f"u low ({u_unit} abs)"], float(np.min(ul)), abs_=1e-9 * p["hi"])
    assert close(lrow[f"u high ({u_unit} abs)"], float(np.max(ul)), abs_=1e-9 * p["hi"])

    # the exported C on the TRUE absolute plant: bumpless from rest, regulated at the absolute set-point
    plant, y_start = st.plant_from_tf(g_true, p["u_rest"], p["y_rest"])
    law.start(y_start, y_start, p["u_rest"])
    held, _ = run_loop(law, plant, y_start, y_start, 5)
    assert np.allclose(held, y_start, atol=1e-9)
    law.init()
    y, u = run_loop(law, plant, y_start, target, 3 * n)
    assert p["lo"] <= np.min(u) and np.max(u) <= p["hi"]
    assert np.all(np.abs(y[-n // 4:] - target) <= 2 * BAND * abs(target - p["y_rest"]))

    # design --method paper: works, or says why in one line; its PM is python-control's
    res = subprocess.run([str(EAPOPT), "design", "--method", "paper", "--problem", "p.toml", "--out", "paper.json"],
                         capture_output=True, text=True, cwd=tmp_path, env=dict(os.environ, MPLBACKEND="Agg"))
    if res.returncode == 0:
        pj = json.loads((tmp_path / "paper.json").read_text())
        pm = float(re.search(r"PM = ([\d.]+) deg", res.stdout).group(1))
        assert pm == pytest.approx(loop_checks(pj, g_fit, p["Ts"])["pm"], abs=0.05)
        assert f"y0 = {y0:.6g} {y_unit}" in res.stdout and (pj["u_min"], pj["u_max"]) == (p["lo"], p["hi"])
    else:
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and res.stderr.startswith("eapopt: error:")

    # verify: the draws it says it ran are the draws in its table
    out, err = cli("verify", "d.json", "--model", "m.json", "--problem", "p.toml", "--draws", "20", "--workers", "1",
                   cwd=tmp_path)
    vrows = tables(out)[0]
    said = int(re.search(r"(\d+) plant draws", out).group(1))
    assert said == sum(int(r["draws"]) for r in vrows)
    assert all(float(r["stable %"]) <= 100.0 for r in vrows)
    assert mj["operating_point"]["how"] == "rest"


# -------------------------------------------------------------- fast variant
def test_tables_print_absolute_levels_that_the_c_law_reproduces(tmp_path, capsys):
    """A hand PI on the true voice-coil model with an operating point: simulate's and compare's absolute
    columns agree with the exported C law run on the absolute plant (no fit, no tuning: fast)."""
    need_cc()
    from eapopt.cli import main

    p = dict(st.draw("vcm"), u_rest=0.5, lo=-1.5, hi=2.5)  # a coil biased at 0.5 A: u0 != 0
    g = st.discrete_tf(p)
    m = ea.PolynomialModel.from_tf(g, name="vcm").replace(units=p["units"], offsets=(p["u_rest"], p["y_rest"]))
    ea.save_model(m, tmp_path / "m.json")
    pid = ea.PID(Kp=0.002, Ki=4.0, Kd=0.0, Ka=50.0, Ts=p["Ts"], u_min=p["lo"] - p["u_rest"],
                 u_max=p["hi"] - p["u_rest"], offsets=m.offsets, name="hand")
    ea.save_design(pid, tmp_path / "d.json", units=p["units"])
    assert json.loads((tmp_path / "d.json").read_text())["u_min"] == p["lo"]  # absolute in the file
    size = 30.0
    assert main(["simulate", str(tmp_path / "d.json"), "--model", str(tmp_path / "m.json"), "--step", str(size),
                 "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert f"drive [{p['lo']:g}, {p['hi']:g}] A absolute" in out and "peak |u|" not in out
    row = tables(out)[0][0]
    assert main(["export", str(tmp_path / "d.json"), "--c", "--out", str(tmp_path / "c")]) == 0
    said = capsys.readouterr().out
    assert f"drive limits [{p['lo']:g}, {p['hi']:g}] A absolute" in said and "u = eapopt_pid_step" in said
    law = CLaw(tmp_path / "c")
    law.init()
    plant, y_start = st.plant_from_tf(g, p["u_rest"], p["y_rest"])
    y, u = run_loop(law, plant, y_start, p["y_rest"] + size, int(round(0.2 / p["Ts"])))
    assert close(row["from (um abs)"], p["y_rest"]) and close(row["set-point (um abs)"], p["y_rest"] + size)
    assert close(row["u low (A abs)"], float(np.min(u))) and close(row["u high (A abs)"], float(np.max(u)))
    assert float(np.max(u)) == pytest.approx(p["hi"])  # the 30 um step saturates the biased coil at 2.5 A
    assert close(row["settling 0.02 (s)"], settling_time(y, p["y_rest"] + size, BAND * size, p["Ts"]))
    assert main(["compare", str(tmp_path / "d.json"), "--model", str(tmp_path / "m.json")]) == 0
    cmp = capsys.readouterr().out
    assert "u high (A abs)" in cmp and "effort (A s, of u-u0)" in cmp and "peak abs(u)" not in cmp
    from eapopt.loop.scenarios import Scenario

    api = ea.compare([pid], model=m, scenarios=[Scenario("up", ea.step(size, duration=0.2))])
    html = api._repr_html_()
    first = html.split("<tbody>")[1].split("</tr>")[0]
    assert html.split("<tbody>")[0].count("<th>") == first.count("<td>") == len(api.columns())
    assert api.rows[0]["u_high_abs"] == pytest.approx(float(np.max(u)))  # the API's row: the same absolute level


@pytest.mark.parametrize("gain, dead", [(-0.8, 3), (-2.5, 1)])
def test_paper_design_on_a_negative_gain_plant_meets_its_margin(gain, dead):
    """A valve that lowers the pressure (negative gain, dead time): the pole-cancellation design is made
    on -P and negated; python-control confirms its phase margin and a stable loop."""
    Ts = 0.1
    g = ct.sample_system(ct.tf([gain], [4.0, 1.0]), Ts, "zoh") * ct.tf([1.0], [1.0] + [0.0] * dead, Ts)
    m = ea.PolynomialModel.from_tf(g).replace(units=("%", "kPa"))
    res = ea.design_paper(m, pm_deg=55.0)
    assert res.pid.Kp < 0 and res.pid.Ki < 0 and "DC gain is negative" in res.note
    L = ct.tf(*res.pid.tf_num_den(), Ts) * g
    _, pm, *_ = ct.stability_margins(L)
    assert pm == pytest.approx(55.0, abs=0.05)
    assert np.all(np.abs(ct.poles(ct.feedback(L, 1))) < 1.0)
