"""Your own actuator end to end: any data file, units everywhere, your problem file,
python-control in and out, simulate/compare at the design's own limits.

The plant is docs/examples/own_actuator.py's: a 12 Hz resonant stage, 5 um/V, at 1 kHz, +-10 V.
"""

from __future__ import annotations

import json
import runpy
import warnings
from pathlib import Path

import control as ct
import numpy as np
import pytest
from scipy.io import savemat

import eapopt as ea
from eapopt.cli import main
from eapopt.errors import DataError, EapoptError, ModelError
from eapopt.problem.bounds import default_bounds

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "own_actuator.py"
STAGE = runpy.run_path(str(EXAMPLE))  # the example's functions, without running main()


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    """(folder, true model, estimation record, validation record) written as the lab would."""
    d = tmp_path_factory.mktemp("stage")
    model = STAGE["stage_model"]()
    est = STAGE["lab_record"](model)
    val = STAGE["lab_record"](model, 1.0, 40.0, 3.0, seed=2, name="lab-val")
    STAGE["write_lab_csv"](est, d / "lab.csv")
    STAGE["write_lab_csv"](val, d / "lab-val.csv")
    ea.save_model(model, d / "true.json")
    return d, model, est, val


def one_line(call, error=EapoptError) -> str:
    with pytest.raises(error) as ei:
        call()
    msg = str(ei.value)
    assert msg and "\n" not in msg
    return msg


# ----------------------------------------------------------------- data files
def test_lab_csv_columns_by_name_and_header_units(stage):
    d, model, est, _ = stage
    data = ea.load_data(d / "lab.csv", input="voltage", output="position")  # position finds position_um
    assert data.units == ("s", "", "um") and data.n == 8000 and data.Ts == pytest.approx(1e-3, rel=1e-12)
    np.testing.assert_allclose(data.y, est.y, rtol=1e-5, atol=1e-5)
    assert ea.load_data(d / "lab.csv", input="voltage", output="position_um", units="V,um").units == ("s", "V", "um")
    old = ea.load_data(d / "lab.csv", t_col="time_s", u_col="voltage", y_col="position_um", units=("V", "um"))
    assert old.n == data.n and old.units == ("s", "V", "um")  # the former keyword names


def test_fit_of_the_lab_csv_prints_um_per_v_and_labels_the_figures(stage, capsys):
    d, model, _, _ = stage
    out, figs = d / "fit.json", d / "figs"
    assert main(["fit", str(d / "lab.csv"), "--input", "voltage", "--output", "position_um", "--units", "V,um",
                 "--validate", str(d / "lab-val.csv"), "--structure", "oe", "--orders", "2", "2", "1",
                 "--random", "0", "--out", str(out), "--plot", str(figs)]) == 0
    text = capsys.readouterr().out
    assert "Units: input V, output um" in text
    dc = [ln for ln in text.splitlines() if "DC gain" in ln][0]
    assert dc.endswith("um/V") and float(dc.split()[2]) == pytest.approx(5.0, rel=1e-3)
    fitted = json.loads(out.read_text())
    assert fitted["units"] == {"input": "V", "output": "um"} and ea.load_model(out).units == ("V", "um")
    assert ea.load_model(out).dc_gain() == pytest.approx(model.dc_gain(), rel=1e-3)
    assert {p.name for p in figs.iterdir()} >= {"fit_bode.png", "fit_fft.png", "fit_measured_vs_model.png"}


def test_figure_labels_and_ranges_come_from_the_data(stage):
    from eapopt.identification import frequency_response_band, io_spectrum
    from eapopt.identification import plotting as pf

    d, _, est, _ = stage
    data = est.replace(units=("s", "V", "um"))
    res = ea.fit(data, "oe", (2, 2, 1), n_random=0)
    spec = io_spectrum(data)
    lo, hi = spec.excited_hz
    assert 0 < lo < 1.0 and 55.0 < hi < 70.0  # the 0.5 -> 60 Hz chirp (its spectrum spills a little past 60)
    fig = pf.plot_io_fft(spec)
    a1, a2 = fig.axes
    assert a1.get_ylabel() == "|Y| (um)" and a2.get_ylabel() == "|U| (V)"
    assert a1.get_xlim()[1] >= 100.0  # the 12 Hz resonance and the whole excited band are shown
    band = frequency_response_band(res)
    assert band.gain_unit == "um/V" and band.f_hz[0] == pytest.approx(lo) and band.f_hz[-1] == pytest.approx(500.0)
    fig = pf.plot_bode_band(band)
    assert fig.axes[0].get_ylabel() == "|G| (um/V)"
    fig = pf.plot_measured_vs_model(res)
    assert fig.axes[0].get_ylabel() == "output y (um)"
    import matplotlib.pyplot as plt

    plt.close("all")


def test_two_column_file_with_ts(stage, capsys):
    d, _, est, _ = stage
    p = d / "uy.csv"
    p.write_text("u,y\n" + "".join(f"{u:.8g},{y:.8g}\n" for u, y in zip(est.u, est.y)))
    data = ea.load_data(p, ts=1e-3)
    assert data.n == 8000 and data.Ts == 1e-3 and data.t[-1] == pytest.approx(7.999)
    assert main(["fit", str(p), "--ts", "0.001", "--structure", "oe", "--orders", "2", "2", "1", "--random", "0",
                 "--quiet"]) == 0
    assert "oe (2, 2, 1): loss" in capsys.readouterr().out
    msg = one_line(lambda: ea.load_data(p), DataError)
    assert "no time column (the file has: u, y)" in msg and "--time none --ts S" in msg
    assert main(["fit", str(p), "--time", "none"]) == 2
    assert "--ts" in one_line(lambda: ea.load_data(p, t_col=None), DataError)  # was a bare TypeError
    assert ea.load_data(p, t_col=None, ts=0.5).duration == pytest.approx(4000.0)


def test_mat_and_npz_with_other_names(stage):
    d, _, est, _ = stage
    savemat(d / "run.mat", {"Vin": est.u, "Xout_um": est.y, "Ts": 1e-3, "label": "run 7"})
    m = ea.load_data(d / "run.mat", input="Vin", output="Xout")
    assert m.n == 8000 and m.Ts == 1e-3 and m.units == ("s", "", "um")  # Ts from the file's scalar
    np.savez(d / "run.npz", time=est.t, drive=est.u, pos=est.y)
    z = ea.load_data(d / "run.npz", input="drive", output="pos", units=("V", "um"))
    assert z.Ts == pytest.approx(1e-3) and z.units == ("s", "V", "um")
    back = ea.load_data(ea.save_data(z, d / "back.npz"))  # u_V, y_um keys: the units come back
    assert back.units == ("s", "V", "um") and ea.load_data(ea.save_data(z, d / "back.csv")).units == z.units


def test_a_time_column_printed_to_ten_digits_is_uniform(tmp_path):
    n, fs = 131_072, 610.0
    t = np.arange(n) / fs
    p = tmp_path / "long.csv"
    p.write_text("t,u,y\n" + "".join(f"{a:.10g},{np.sin(a):.6g},{np.cos(a):.6g}\n" for a in t))
    data = ea.load_data(p)
    assert data.n == n and data.Ts == pytest.approx(1 / fs, rel=1e-9)
    assert ea.load_data(p, ts=1 / fs).Ts == pytest.approx(1 / fs)
    q = tmp_path / "gap.csv"
    q.write_text("t,u,y\n" + "".join(f"{a:.10g},1,2\n" for k, a in enumerate(t[:2000]) if k != 700))
    assert "time is not uniform" in one_line(lambda: ea.load_data(q), DataError)


@pytest.mark.parametrize("kw, needles", [
    (dict(input="volts"), ["no column 'volts' for the input", "the file has: time_s, voltage, position_um"]),
    (dict(input="voltage", output="voltage"), ["'voltage' is named for both the input and the output"]),
    (dict(input="voltage", output="position", time="position_um"), ["named for both the time and the output"]),
    (dict(input="voltage", output="position", ts=0.002), ["Ts=0.002 s disagrees with the time column"]),
    (dict(input="voltage", output="position", time="none"), ["no time column", "--ts"]),
    (dict(input="voltage", output="position", units="V um"), ["--units 'V um' is not U,Y"]),
    (dict(input="voltage", output="position", units="V,"), ["is not U,Y"]),
])
def test_bad_data_options_are_one_line_errors(stage, kw, needles):
    d = stage[0]
    msg = one_line(lambda: ea.load_data(d / "lab.csv", **kw), DataError)
    for n in needles:
        assert n in msg, msg


def test_fit_cli_bad_inputs_exit_2_and_write_nothing(stage, tmp_path, capsys):
    d = stage[0]
    base = ["fit", str(d / "lab.csv"), "--input", "voltage", "--output", "position", "--out", str(tmp_path / "m.json")]
    for extra in (["--units", "V/um"], ["--range", "5"], ["--range", "3:1"], ["--split", "1.5"], ["--ts", "0.01"],
                  ["--time", "nope"]):
        assert main(base + extra) == 2, extra
    err = capsys.readouterr().err
    assert err.count("eapopt: error:") == 6 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_detrend_range_and_split(stage, capsys):
    d = stage[0]
    assert main(["fit", str(d / "lab.csv"), "--input", "voltage", "--output", "position", "--units", "V,um",
                 "--range", "1:7", "--split", "0.5", "--detrend", "linear", "--structure", "oe", "--orders", "2", "2",
                 "1", "--random", "0"]) == 0
    text = capsys.readouterr().out
    assert "3000 samples" in text and "Validation lab[val] (3000 samples)" in text


def test_a_split_half_is_validated_with_its_initial_conditions_estimated(stage):
    """The second half of a split starts mid-motion: simulated from rest, even the true 12 Hz stage
    fits it poorly; with the initial conditions estimated (MATLAB compare's default) it fits to the
    noise, and the validation line says both."""
    from eapopt.identification.validation import compare_model, free_response_fit

    _, model, est, _ = stage
    first, second = est.split(0.37)  # a cut in the middle of a transient
    assert free_response_fit(model, first)[0] == pytest.approx(compare_model(model, first)[0], abs=0.05)
    rest, x0 = compare_model(model, second)[0], free_response_fit(model, second)[0]
    at_rest = compare_model(model, first)[0]  # the first part starts at rest: only the noise is left
    assert x0 > rest + 1.0 and x0 == pytest.approx(at_rest, abs=1.0)
    r = ea.fit(first, "oe", (2, 2, 1), validation=[second], n_random=0)
    v = r.validation[0]
    assert v.initial_state_fit == pytest.approx(free_response_fit(r.model, second)[0])
    assert "with its initial conditions estimated" in r.summary()
    assert "negative simulation fit" not in " ".join(r.warnings)


def test_temperature_units_in_column_names_are_read():
    """A thermal actuator's log (``power_W``, ``temp_degC``): both units come from the header."""
    from eapopt.data.units import split_unit

    assert split_unit("temp_degC") == ("temp", "degC") and split_unit("T [°C]") == ("T", "°C")
    assert split_unit("power_W") == ("power", "W") and split_unit("dc_gain") == ("dc_gain", "")


# ------------------------------------------------------------- python-control
def test_python_control_in_and_out():
    w = 2 * np.pi * 12.0
    gc = ct.tf([5 * w**2], [1.0, 2 * 0.05 * w, w**2])
    with pytest.warns(UserWarning, match="discretised with zoh at Ts = 0.001 s"):
        m = ea.from_control(gc, Ts=1e-3, note=True)
    ref = ct.sample_system(gc, 1e-3, method="zoh")
    f = np.array([0.1, 12.0, 100.0])
    np.testing.assert_allclose(m.frequency_response(f), ct.frequency_response(ref, 2 * np.pi * f).complex.ravel(),
                               rtol=1e-9)
    np.testing.assert_allclose(ea.from_control(ct.ss(ref)).frequency_response(f), m.frequency_response(f),
                               rtol=1e-7)
    tus = ea.from_control(gc, Ts=1e-3, method="tustin")
    assert tus.dc_gain() == pytest.approx(5.0) and not np.allclose(tus.frequency_response(f), m.frequency_response(f))
    back = m.to_control()
    assert back.dt == 1e-3 and ct.dcgain(back) == pytest.approx(5.0)
    pid = ea.PID(Kp=0.005, Ki=1.0, Kd=1e-5, Ka=10, Ts=1e-3, u_min=-10, u_max=10)
    z = np.exp(2j * np.pi * 3.0 * 1e-3)
    c = pid.Kp + pid.Ki * pid.Ts / (z - 1) + 2 * pid.Kd / pid.Ts * (z - 1) / (z + 1)  # eq. (4)
    assert complex(pid.to_control()(z)) == pytest.approx(c, rel=1e-12)
    filt = pid.replace(Tf=0.002)
    a = (2 * filt.Tf - filt.Ts) / (2 * filt.Tf + filt.Ts)
    cf = filt.Kp + filt.Ki * filt.Ts / (z - 1) + 2 * filt.Kd / (2 * filt.Tf + filt.Ts) * (z - 1) / (z - a)
    assert complex(filt.to_control()(z)) == pytest.approx(cf, rel=1e-12)


def test_simulate_margins_design_and_tune_accept_python_control_systems():
    w = 2 * np.pi * 12.0
    gc = ct.tf([5 * w**2], [1.0, 2 * 0.1 * w, w**2])
    gd = ct.sample_system(gc, 1e-3)
    pid = ea.PID(Kp=0.005, Ki=1.0, Kd=0.0, Ka=10, Ts=1e-3, u_min=-10, u_max=10)
    ref = ea.step(20.0, duration=2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sd = ea.simulate(gd, pid, ref)  # discrete: no note
        md = ea.margins(gd, pid)
    with pytest.warns(UserWarning, match="zoh"):
        sc = ea.simulate(gc, pid, ref)
    np.testing.assert_allclose(sc.y, sd.y, rtol=1e-9, atol=1e-9)
    m_poly = ea.from_control(gd)
    assert md.phase_margin_deg == pytest.approx(ea.margins(m_poly, pid).phase_margin_deg, rel=1e-9)
    with pytest.warns(UserWarning, match="zoh"):
        assert ea.margins(gc, pid).closed_loop_stable
    with pytest.raises(ea.DesignError):  # a plant whose ZOH zero sits near z = -1: the method fails, says so
        ea.design_paper(gd, pm_deg=60)
    assert "needs Ts=" in one_line(lambda: ea.design_paper(gc, pm_deg=60), ModelError)
    mimo = ct.tf([[[1.0]], [[2.0]]], [[[1.0, 0.5]], [[1.0, 0.2]]], 1e-3)
    msg = one_line(lambda: ea.simulate(mimo, pid, ref), ModelError)
    assert "1 inputs and 2 outputs" in msg and "SISO" in msg
    assert "dt = 0.001 s but Ts = 0.002 s" in one_line(lambda: ea.from_control(gd, Ts=0.002), ModelError)
    prob = ea.load_problem(ea.default_problem_path())
    assert "dt" not in str(prob.model)  # (a python-control system for tune is converted at the problem's Ts)
    from eapopt.models.polynomial import as_model

    assert as_model(ea.paper_model().to_control()).dc_gain() == pytest.approx(ea.paper_model().dc_gain())


# ------------------------------------------------------- your own problem file
@pytest.mark.slow  # 2.5 s of CPU: CI runs it with -m slow
def test_problem_new_round_trips_and_tunes(stage, tmp_path):
    d = stage[0]
    out = tmp_path / "mine.toml"
    assert main(["problem", "new", "--model", str(d / "true.json"), "--drive", "-10", "10", "--step", "20",
                 "--delay-margin", "1", "--duration", "1.5", "--out", str(out)]) == 0
    text = out.read_text()
    assert "size = 20.0" in text and "# V/um" in text and "Ts = 0.001" in text and "u_min = -10.0" in text
    p = ea.load_problem(out)
    true = ea.load_model(d / "true.json")
    assert (p.model.B, p.model.F, p.model.units) == (true.B, true.F, ("V", "um")) and p.controller.Ts == 1e-3
    assert (p.controller.u_min, p.controller.u_max) == (-10.0, 10.0)
    assert p.scenario_names == ("step-20um",) and p.scenario("step-20um").duration == 1.5
    assert p.constraints.delay_margin_samples == 1 and p.constraints.pm_deg == 60.0
    assert p.bounds.as_dict() == default_bounds(true, -10.0, 10.0).as_dict() | {"Tf": (0.0, 0.01)}  # Tf to 10 Ts
    assert p.bounds.Kp[1] > 100 * 0.2  # past the 12 Hz resonance, not 10 / (50 um/V peak)
    res = ea.tune(p, n_sobol=32, n_random=2, n_starts=1)
    assert res.success and res.metrics["step-20um"]["settling_time_s"] < 1.0
    assert res.margins[0].phase_margin_deg >= 60.0 - 1e-3 and res.margins[0].max_stable_delay_samples >= 1
    assert "V/um" in res.summary() and "effort (V s)" in res.summary()


@pytest.mark.parametrize("args, needle", [
    (["--drive", "10", "-10", "--step", "1"], "needs LO < HI"),
    (["--drive", "-10", "10", "--step", "80"], "needs u = 16 V at steady state (DC gain 5 um/V)"),
    (["--drive", "-10", "10", "--step", "0"], "non-zero"),
])
def test_problem_new_refuses_what_cannot_work(stage, tmp_path, capsys, args, needle):
    out = tmp_path / "bad.toml"
    assert main(["problem", "new", "--model", str(stage[0] / "true.json"), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not out.exists()


def test_tune_quick_run_and_old_problem_keys(stage, tmp_path, capsys):
    d = stage[0]
    out = tmp_path / "tuned.json"
    assert main(["tune", "--model", str(d / "true.json"), "--drive", "-10", "10", "--step", "20", "--duration", "1.5",
                 "--sobol", "32", "--random", "2", "--starts", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "step-20um" in text and "V/um" in text and "paper" not in text.split("TUNED")[1].split("\n")[0]
    dj = json.loads(out.read_text())
    assert dj["units"]["input"] == "V" and dj["units"]["metrics"]["effort"] == "V s"
    assert dj["units"]["metrics"]["peak_u"] == "V" and dj["u_min"] == -10.0
    assert main(["tune", "--drive", "-10", "10", "--step", "2"]) == 2  # a quick run needs --model
    old = (ea.default_problem_path().read_text().replace("size = 0.8 ", "size_mm = 0.8 ")
           .replace("amplitude = 0.8 ", "amplitude_mm = 0.8 "))
    (tmp_path / "old.toml").write_text(old)
    p = ea.load_problem(tmp_path / "old.toml")
    assert p.scenario("step-0.8mm").spec == (("size", 0.8), ("duration_s", 20.0), ("t_step_s", 0.0))


# ------------------------------------------- simulate / compare honour the design
@pytest.fixture(scope="module")
def stage_design(tmp_path_factory):
    d = tmp_path_factory.mktemp("designs")
    pid = ea.PID(Kp=0.005, Ki=0.7, Kd=0.0, Ka=20, Ts=1e-3, u_min=-10, u_max=10, method="hand", name="stage PI")
    ea.save_design(pid, d / "pi.json", units=("V", "um"))
    return d / "pi.json", pid


def test_simulate_uses_the_designs_limits_and_a_step_sized_for_the_model(stage, stage_design, capsys):
    path, pid = stage_design
    assert main(["simulate", str(path), "--model", str(stage[0] / "true.json")]) == 0
    cap = capsys.readouterr()
    assert "a 25 um step" in cap.err and "each design at its own drive limits" in cap.err  # half of 5 um/V x 10 V
    assert "peak |u| (V)" in cap.out and "step (um)" in cap.out and "V/um" in cap.out
    assert main(["simulate", str(path), "--model", str(stage[0] / "true.json"), "--step", "48"]) == 0
    row = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("step-48um")][0].split()
    assert 9.6 <= float(row[8]) <= 10.0 and float(row[4]) < 5.0  # holds 9.6 V: the design's +-10 V, not +-7 V


def test_compare_without_a_problem_uses_each_designs_limits(stage, stage_design, tmp_path, capsys):
    path, pid = stage_design
    other = pid.replace(u_min=-5.0, u_max=5.0, name="stage PI +-5 V")
    ea.save_design(other, tmp_path / "pi5.json", units=("V", "um"))
    assert main(["compare", str(path), str(tmp_path / "pi5.json"), "--model", str(stage[0] / "true.json"),
                 "--out", str(tmp_path / "cmp")]) == 0
    cap = capsys.readouterr()
    assert "a 13 um step" in cap.err  # half of what +-5 V holds (12.5, two digits)
    rows = list(__import__("csv").DictReader((tmp_path / "cmp" / "compare.csv").open()))
    peaks = {r["design"]: float(r["peak_u"]) for r in rows}
    assert peaks["stage PI"] <= 10.0 and peaks["stage PI +-5 V"] <= 5.0 + 1e-12
    assert all(float(r["settling_time_s"]) < 3.0 for r in rows)  # not inf: the step fits the plant
    assert "peak abs(u) (V)" in (tmp_path / "cmp" / "compare.md").read_text()


def test_compare_robust_from_the_covariance_of_an_oe_model(stage, stage_design, tmp_path, capsys):
    d = stage[0]
    path, _ = stage_design
    assert main(["fit", str(d / "lab.csv"), "--input", "voltage", "--output", "position", "--units", "V,um",
                 "--structure", "oe", "--orders", "2", "2", "1", "--random", "0", "--quiet",
                 "--out", str(tmp_path / "oe.json")]) == 0
    assert main(["compare", str(path), "--model", str(tmp_path / "oe.json"), "--robust", "4"]) == 0
    cap = capsys.readouterr()
    assert "draws from its parameter covariance" in cap.err and "over 4 perturbed plants" in cap.out


def test_getting_started_python_block_runs(stage, monkeypatch, capsys):
    import re

    doc = (Path(__file__).resolve().parents[1] / "docs" / "getting-started.md").read_text(encoding="utf-8")
    code = re.search(r"### From Python, and python-control\n\n```python\n(.*?)```", doc, re.S).group(1)
    folder = stage[0]
    (folder / "stage").mkdir(exist_ok=True)
    for name in ("lab.csv",):
        (folder / "stage" / name).write_bytes((folder / name).read_bytes())
    monkeypatch.chdir(folder)
    exec(compile(code, "getting-started.md", "exec"), {})
    settling, pm = (float(v) for v in capsys.readouterr().out.split())
    assert 0.5 < settling < 2.0 and pm > 60.0


def test_design_for_another_plant_takes_nothing_from_the_paper_problem(stage, capsys):
    assert main(["design", "--method", "paper", "--model", str(stage[0] / "true.json")]) == 2
    err = capsys.readouterr().err
    assert "not the shipped problem's plant" in err and "no drive limit or Ka from problems/paper.toml" in err
    assert "closed-loop unstable" in err  # the method, applied to this plant, says why it fails
