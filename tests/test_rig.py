"""The virtual test rig (eapopt.loop.rig), the paper's rig (eapopt.study.paper_rig) and ``eapopt rig``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from eapopt.cli import main
from eapopt.data import signals as sg
from eapopt.data.iodata import IOData, load_data
from eapopt.errors import EapoptError
from eapopt.loop.rig import Rig, RigError, quantise
from eapopt.models.polynomial import PolynomialModel, save_model
from eapopt.study import paper_model, paper_rig

TS = 0.004
DAC_LSB = 20.0 / 2**16
ADC_LSB_MM = 20.0 / 2**16  # at 1 V/mm
IDEAL = dict(sensor_std_mm=0.0, sensor_resolution_mm=None, adc_bits=None, dac_bits=None)
PAPER_CHIRP = (0.01, 1.0, 30.0, TS, 7.0)  # Section 3.1: 0.01 -> 1 Hz over 30 s, 7 V


def paper_pid(**kw):
    from eapopt.loop.pid import PID

    d = dict(Kp=0.64894, Ki=11.68817, Kd=3e-5, Ka=50.0, Ts=TS, u_min=-7.0, u_max=7.0, method="paper")
    d.update(kw)
    return PID(**d)


# ------------------------------------------------------------ the chain
def test_paper_rig_is_the_papers_setup():
    rig = paper_rig()
    assert rig.Ts == TS and rig.model == paper_model()
    assert rig.sensor_std_mm == 0.010 and rig.sensor_resolution_mm == 0.005
    assert rig.sensor_V_per_mm == 1.0 and rig.adc_bits == rig.dac_bits == 16
    assert (rig.u_min, rig.u_max) == (-7.0, 7.0)
    assert rig.dac_lsb_V == pytest.approx(DAC_LSB) and rig.adc_lsb_V == pytest.approx(DAC_LSB)
    assert json.loads(json.dumps(rig.to_dict()))["sensor_std_mm"] == 0.010


def test_paper_rig_chain_behaves_as_its_parts_say():
    """What the rig does to a signal: D/A codes and the drive limit, sensor noise, resolution, A/D."""
    rig = paper_rig()
    n = 20000
    u = np.linspace(-9.0, 9.0, n)                       # beyond the +-7 V drive limit on purpose
    tr = rig.trace_open_loop(u, seed=3)
    codes = tr.u_applied / rig.dac_lsb_V
    np.testing.assert_allclose(codes, np.round(codes), rtol=0, atol=1e-9)       # whole D/A codes
    assert tr.u_applied.min() >= -7.0 and tr.u_applied.max() <= 7.0
    assert np.max(np.abs(tr.u_applied - np.clip(u, -7, 7))) <= rig.dac_lsb_V + 1e-12      # the nearest code inside
    np.testing.assert_allclose(tr.y_true, paper_model().simulate(tr.u_applied), rtol=0, atol=1e-12)
    noise = tr.y_sensor - tr.y_true
    assert noise.std() == pytest.approx(0.010, rel=0.03) and abs(noise.mean()) < 4 * 0.010 / math.sqrt(n)
    # resolution 5 um then a 16-bit A/D: every measurement within half a step of the sensor's value
    assert np.max(np.abs(tr.y_measured - tr.y_sensor)) <= 0.005 / 2 + rig.adc_lsb_V + 1e-12
    levels = tr.y_measured / 0.005
    assert np.mean(np.abs(levels - np.round(levels)) < 0.3) > 0.99


def test_general_rig_needs_plant_and_limits_and_is_ideal_otherwise():
    m = PolynomialModel("oe", 0.001, B=[0.0, 0.1], F=[1.0, -0.9], nk=1)
    with pytest.raises(TypeError):
        Rig(m)  # no drive limit by default: it is the actuator's
    with pytest.raises(TypeError):
        Rig(u_min=-10.0, u_max=10.0)  # no plant by default
    rig = Rig(m, u_min=-10.0, u_max=10.0)
    assert (rig.sensor_std_mm, rig.sensor_resolution_mm, rig.adc_bits, rig.dac_bits) == (0.0, None, None, None)
    u = np.linspace(-12.0, 12.0, 200)
    tr = rig.trace_open_loop(u)
    np.testing.assert_array_equal(tr.u_applied, np.clip(u, -10.0, 10.0))  # the drive limit, nothing else
    np.testing.assert_array_equal(tr.y_measured, tr.y_true)
    assert tr.saturated.sum() == np.count_nonzero(np.abs(u) > 10.0)
    # an ideal D/A converter puts no range on the drive limit
    assert Rig(m, u_min=-12.0, u_max=12.0).u_max == 12.0


def test_noise_statistics_on_20k_samples():
    rig = paper_rig(seed=7)
    tr = rig.trace_open_loop(np.zeros(20_000))
    assert np.all(tr.y_true == 0)
    n = tr.y_sensor - tr.y_true
    assert np.std(n) == pytest.approx(0.010, rel=0.03)
    assert abs(np.mean(n)) < 4 * 0.010 / math.sqrt(n.size)
    # Quantisation adds q^2/12 with q = 5 um: total 10.1 um rms.
    e = tr.y_measured - tr.y_true
    assert np.std(e) == pytest.approx(math.sqrt(0.010**2 + 0.005**2 / 12), rel=0.03)
    # White: lag-1 autocorrelation near zero.
    assert abs(np.corrcoef(n[1:], n[:-1])[0, 1]) < 4 / math.sqrt(n.size)


def test_measurements_are_on_the_5um_grid_and_on_adc_levels():
    _, u = sg.chirp(*PAPER_CHIRP)
    tr = paper_rig(seed=1).trace_open_loop(u)
    y = tr.y_measured
    codes = y / ADC_LSB_MM
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-6)  # every value an A/D level
    # ...the level nearest to a multiple of 5 um (5 um is 16.384 LSB, so not exactly on it)
    grid = quantise(y, 0.005)
    assert np.max(np.abs(y - grid)) <= 0.5 * ADC_LSB_MM + 1e-12
    assert np.unique(np.round(grid / 0.005)).size == np.unique(codes.round()).size
    # Without the A/D converter every value is a multiple of 5 um exactly.
    y2 = paper_rig(seed=1, adc_bits=None).trace_open_loop(u).y_measured
    k = y2 / 0.005
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert np.max(np.abs(y2 - tr.y_sensor)) <= 0.0025 + 1e-12


def test_dac_levels_and_drive_saturation():
    _, u = sg.chirp(*PAPER_CHIRP[:4], amplitude=9.0)
    tr = paper_rig().trace_open_loop(u)
    ua = tr.u_applied
    codes = ua / DAC_LSB
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-9)
    assert ua.max() <= 7.0 and ua.min() >= -7.0
    assert ua.max() > 7.0 - DAC_LSB and ua.min() < -7.0 + DAC_LSB
    inside = np.abs(u) < 6.9
    assert np.max(np.abs(ua[inside] - u[inside])) <= 0.5 * DAC_LSB + 1e-12
    assert tr.saturated.any() and not tr.saturated[inside].any()
    # a narrower drive limit is honoured too
    ua3 = paper_rig(u_min=-3.0, u_max=3.0).apply_drive(u)
    assert ua3.max() <= 3.0 and ua3.max() > 3.0 - DAC_LSB


def test_plant_is_model_simulate_of_the_applied_input():
    _, u = sg.prbs(8, TS, amplitude=3.0, clock_samples=10)
    rig = paper_rig(seed=3)
    tr = rig.trace_open_loop(u)
    np.testing.assert_allclose(tr.y_true, paper_model().simulate(tr.u_applied), rtol=0, atol=1e-14)
    ideal = paper_rig(**IDEAL).run_open_loop(u)
    np.testing.assert_allclose(ideal.y, paper_model().simulate(u), atol=1e-14)
    np.testing.assert_array_equal(ideal.u, u)


def test_open_loop_returns_iodata_with_applied_u_and_measured_y():
    _, u = sg.chirp(*PAPER_CHIRP)
    rig = paper_rig(seed=5)
    d = rig.run_open_loop(u, name="chirp")
    tr = rig.trace_open_loop(u, name="chirp")
    assert isinstance(d, IOData) and d.name == "chirp" and d.Ts == pytest.approx(TS)
    np.testing.assert_array_equal(d.u, tr.u_applied)
    np.testing.assert_array_equal(d.y, tr.y_measured)
    np.testing.assert_allclose(d.t, np.arange(u.size) * TS)


def test_determinism_by_seed():
    _, u = sg.chirp(*PAPER_CHIRP)
    a = paper_rig(seed=11).run_open_loop(u)
    b = paper_rig(seed=11).run_open_loop(u)
    c = paper_rig(seed=12).run_open_loop(u)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.array_equal(a.y, c.y)
    np.testing.assert_array_equal(paper_rig(seed=11).run_open_loop(u, seed=12).y, c.y)
    assert not np.array_equal(paper_rig(seed=None).run_open_loop(u).y, paper_rig(seed=None).run_open_loop(u).y)


def test_other_models_run_through_the_rig():
    m = PolynomialModel("oe", 0.01, B=[0.0, 0.1], F=[1.0, -0.9], nk=1)
    d = paper_rig(m, **IDEAL).run_open_loop(np.ones(50))
    assert d.Ts == pytest.approx(0.01)
    np.testing.assert_allclose(d.y, m.simulate(np.ones(50)))


@pytest.mark.parametrize("kw", [
    dict(u_min=3.0, u_max=-3.0), dict(u_min=-12.0), dict(adc_bits=0), dict(dac_bits=2.5),
    dict(sensor_std_mm=-0.01), dict(sensor_resolution_mm=0.0), dict(sensor_V_per_mm=0.0),
    dict(adc_range_V=(1.0, 10.0)), dict(seed=-1), dict(model="eq3"),
])
def test_bad_rig_configurations(kw):
    with pytest.raises(RigError) as ei:
        paper_rig(**kw)
    assert isinstance(ei.value, EapoptError) and "\n" not in str(ei.value)


def test_bad_open_loop_inputs():
    rig = paper_rig()
    with pytest.raises(RigError, match="NaN/inf value at sample 2"):
        rig.run_open_loop([0.0, 1.0, np.nan])
    with pytest.raises(RigError, match="at least 2 samples"):
        rig.run_open_loop([1.0])


# ----------------------------------------------------------- closed loop
def test_closed_loop_ideal_rig_equals_simulate():
    from eapopt.loop.simulation import simulate

    ref = sg.step(0.8, duration=5.0)
    run = paper_rig(**IDEAL).run_closed_loop(paper_pid(), ref)
    sim = simulate(paper_model(), paper_pid(), ref)
    np.testing.assert_allclose(run.sim.y, sim.y, rtol=0, atol=1e-13)
    np.testing.assert_allclose(run.y_measured, sim.y, atol=1e-13)


def test_closed_loop_noise_reaches_the_controller_and_quantisation_the_record():
    ref = sg.step(0.05, duration=4.0)
    rig = paper_rig(seed=21)
    run = rig.run_closed_loop(paper_pid(), ref)
    n = rig.sensor_noise(ref.n_samples(TS), 21)
    np.testing.assert_allclose(run.sim.ym - run.sim.y, n, atol=1e-13)
    np.testing.assert_allclose(run.y_measured, rig.quantise_measurement(run.sim.ym), atol=0)
    codes = run.y_measured / ADC_LSB_MM
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-6)
    d = run.to_iodata()
    np.testing.assert_array_equal(d.u, run.sim.usat)
    again = paper_rig(seed=21).run_closed_loop(paper_pid(), ref)
    np.testing.assert_array_equal(again.y_measured, run.y_measured)


def test_closed_loop_limits_are_the_scenarios_within_the_drive():
    ref = sg.back_and_forth(0.8, 10.0, 5.0, n_steps=2, duration=25.0)
    run = paper_rig(**IDEAL).run_closed_loop(paper_pid(), ref, u_min=-3.0, u_max=3.0)
    assert run.sim.usat.max() == pytest.approx(3.0) and run.sim.usat.min() == pytest.approx(-3.0)
    wide = paper_rig(**IDEAL).run_closed_loop(paper_pid(u_min=-9.0, u_max=9.0), sg.step(0.8, duration=2.0))
    assert wide.sim.design.u_max == 7.0 and wide.sim.usat.max() <= 7.0
    with pytest.raises(RigError):
        paper_rig().run_closed_loop(paper_pid(Ts=0.002), sg.step(0.8, duration=2.0))


# ------------------------------------------------------------------- CLI
def test_cli_open_loop_writes_simulated_data(tmp_path):
    out = tmp_path / "d.csv"
    assert main(["rig", "open-loop", "--seed", "4", "--out", str(out)]) == 0
    text = out.read_text()
    assert "SIMULATED" in text.splitlines()[0] and "seed 4" in text
    d = load_data(out)
    assert d.n == 7500 and d.Ts == pytest.approx(TS)
    assert np.max(np.abs(d.u)) <= 7.0
    for sig in ("prbs", "multisine", "steps"):
        o = tmp_path / f"{sig}.npz"
        assert main(["rig", "open-loop", "--signal", sig, "--duration", "10", "--out", str(o)]) == 0
        assert load_data(o).n == 2500


def test_cli_open_loop_with_a_model_file(tmp_path):
    m = PolynomialModel("arx", TS, A=[1.0, -0.5], B=[0.2], name="toy")
    save_model(m, tmp_path / "m.json")
    out = tmp_path / "d.csv"
    assert main(["rig", "open-loop", "--model", str(tmp_path / "m.json"), "--duration", "2", "--out", str(out)]) == 0
    assert load_data(out).n == 500


@pytest.mark.parametrize("args, needle", [
    (["--f1", "200"], "Nyquist"),
    (["--duration", "-1"], "duration"),
    (["--model", "nope.json"], "no such model file"),
    (["--out", "x.xlsx"], "unknown output format"),
])
def test_cli_open_loop_bad_inputs_exit_2_and_write_nothing(tmp_path, capsys, args, needle):
    out = tmp_path / "d.csv"
    argv = ["rig", "open-loop", *args]
    if "--out" not in args:
        argv += ["--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eapopt: error:") and needle in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_closed_loop(tmp_path, capsys):
    from eapopt.loop.pid import save_design

    dj = tmp_path / "paper.json"
    save_design(paper_pid(), dj)
    out = tmp_path / "sim.csv"
    assert main(["rig", "closed-loop", str(dj), "--scenario", "step-50um", "--seed", "2", "--out", str(out)]) == 0
    d = load_data(out)
    assert d.n == 5000
    header = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")][0]
    assert header.split(",")[:4] == ["t", "r", "u", "y"]
    bad = tmp_path / "bad.csv"
    capsys.readouterr()
    assert main(["rig", "closed-loop", str(dj), "--scenario", "nope", "--out", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "no scenario 'nope'" in err and err.count("\n") == 1
    assert not bad.exists()
    assert main(["rig", "closed-loop", str(tmp_path / "missing.json"), "--out", str(bad)]) == 2
    assert not bad.exists()


def test_cli_rig_usage_errors_exit_2():
    with pytest.raises(SystemExit) as ei:
        main(["rig", "open-loop", "--signal", "noise", "--out", "x.csv"])
    assert ei.value.code == 2
    with pytest.raises(SystemExit) as ei:
        main(["rig", "open-loop"])  # --out is required
    assert ei.value.code == 2
