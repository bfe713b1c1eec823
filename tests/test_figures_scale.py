"""Figures at the plant's scale: the time axis fitted to the transient, drive limits on scale
(or named at the edge), the margins listed without overlap, the Ms circles, the Bode axis near
the loop's band, log axes for values spanning decades."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest
from plants import thermal, voice_coil

import eapopt as ea
from eapopt.report.comparison import bode_band, loop_figures
from eapopt.report.plotting import plot_responses, transient_end
from eapopt.sweeps.plotting import spans_decades

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def stage():
    model = voice_coil()
    pid = ea.design_paper(model, pm_deg=60.0, u_min=-2.0, u_max=2.0).pid
    return model, pid


def test_a_millisecond_transient_gets_a_millisecond_axis(stage):
    model, pid = stage
    sim = ea.simulate(model, pid, ea.step(1.0, duration=0.4))  # 2000 samples, the transient a few ms
    end = transient_end([sim])
    k = int(round(end / model.Ts))
    tail = slice(k, None)
    assert np.max(np.abs(sim.y[tail] - sim.y[-1])) <= 0.01 * np.ptp(sim.y) + 1e-15
    assert np.max(np.abs(sim.y[k - 1] - sim.y[-1])) > 0.01 * np.ptp(sim.y) or np.max(
        np.abs(sim.usat[k - 1] - sim.usat[-1])) > 0.01 * np.ptp(sim.usat)
    assert end < 0.03
    fig = plot_responses([sim], limits=(-2.0, 2.0))
    ax = fig.axes[1]
    lo, hi = ax.get_xlim()
    assert ax.get_xlabel() == "time (ms)" and lo == 0.0
    assert hi == pytest.approx(1e3 * (1.25 * end + 10 * model.Ts), rel=1e-9)
    y0, y1 = ax.get_ylim()
    assert y0 <= -2.0 and y1 >= 2.0  # the limits are on the input's scale: drawn


def test_limits_far_off_the_input_are_named_not_drawn(stage):
    model, pid = stage
    sim = ea.simulate(model, pid.replace(u_min=-200.0, u_max=200.0), ea.step(0.01, duration=0.05))
    fig = plot_responses([sim], limits=(-200.0, 200.0))
    ax = fig.axes[1]
    assert ax.get_ylim()[1] < 10.0  # the small input is not squashed by a far limit
    texts = [t.get_text() for t in ax.texts]
    assert "limit 200 A above the axis" in texts and "limit -200 A below the axis" in texts


def test_a_slow_plant_keeps_seconds_and_ends_after_its_transient():
    model = thermal()
    pid = ea.design_paper(model, pm_deg=60.0, u_min=0.0, u_max=100.0).pid
    sim = ea.simulate(model, pid, ea.step(20.0, duration=600.0))
    fig = plot_responses([sim], limits=(0.0, 100.0))
    ax = fig.axes[1]
    assert ax.get_xlabel() == "time (s)"
    assert 40.0 < ax.get_xlim()[1] < 300.0
    assert {"limit 0 %", "limit 100 %"} <= {t.get_text() for t in ax.texts}


def test_bode_axis_and_margins_text(stage, tmp_path):
    model, pid = stage
    mg = ea.margins(model, pid)
    f_lo, f_hi = bode_band(model, [mg])
    slowest = min(abs(np.log(p)) / (2 * math.pi * model.Ts) for p in model.poles())
    low = min([c.frequency_hz for c in mg.gain_crossovers + mg.phase_crossovers] + [slowest])
    assert f_lo == pytest.approx(low / 30.0) and f_hi == pytest.approx(0.999 * 0.5 / model.Ts)
    assert f_lo > 1e-3 * 0.5 / model.Ts  # not five decades below Nyquist
    paths = loop_figures(model, [pid], [mg], tmp_path, "t", ms_max=1.8)
    assert [p.name for p in paths] == ["t-bode.png", "t-nyquist.png"] and all(p.stat().st_size > 0 for p in paths)


def test_bode_lists_every_margin_once_and_nyquist_draws_the_ms_circles(stage):
    from eapopt.report.plotting import plot_bode, plot_nyquist

    model, pid = stage
    other = pid.replace(Kp=0.5 * pid.Kp, Ki=0.5 * pid.Ki, Kd=0.5 * pid.Kd, name="half gain")
    mgs = [ea.margins(model, d) for d in (pid, other)]
    f = np.logspace(0, math.log10(0.499 / model.Ts), 800)
    z = np.exp(2j * np.pi * f * model.Ts)
    loops = []
    for d in (pid, other):
        num, den = d.tf_num_den()
        loops.append(np.polyval(num, z) / np.polyval(den, z) * model.frequency_response(f))
    fig = plot_bode(loops, ["paper", "half gain"], mgs, f_hz=f)
    lines = [t for t in fig.texts]
    assert len(lines) == 2 and len({round(t.get_position()[1], 6) for t in lines}) == 2
    for t, m in zip(lines, mgs):
        for c in m.gain_crossovers:
            assert f"{c.margin:.1f}° @ {c.frequency_hz:.3g} Hz" in t.get_text()
    assert not fig.axes[1].texts  # nothing written over the curves
    fig = plot_nyquist(loops, ["paper", "half gain"], mgs, ms_max=1.8)
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert f"paper: Ms {mgs[0].ms:.3g} circle" in labels and "Ms limit 1.8: |1 + L| = 1/1.8" in labels


def test_log_axes_for_values_spanning_decades():
    assert spans_decades([1.4e-3, 0.065, 0.02]) and not spans_decades([1.2, 1.5, 2.0])
    assert not spans_decades([0.0, 10.0, 1000.0]) and not spans_decades([math.inf, 1.0])


def test_tradeoff_figure_takes_a_log_axis_for_decades():
    from eapopt.sweeps.plotting import plot_tradeoff
    from eapopt.sweeps.tradeoff_curve import TradeoffPoint, TradeoffResult, Vary

    vals = (1.2, 1.4, 1.6, 1.8, 2.0)
    for objs, scale in (((0.065, 0.02, 0.006, 0.0021, 0.0014), "log"), ((4.6, 4.4, 4.3, 4.25, 4.2), "linear")):
        pts = tuple(TradeoffPoint(v, True, o, v, 50.0, v) for v, o in zip(vals, objs))
        fig = plot_tradeoff(TradeoffResult("p", Vary("ms", "ms_max", vals), "settling", pts, None, "serial", 1.0))
        assert fig.axes[0].get_yscale() == scale and fig.axes[0].get_xscale() == "linear"


def _creeping_strip() -> ea.PolynomialModel:
    """0.3 mm/V: 80 % through a 50 ms lag, 20 % through a 5 s creep, Ts = 4 ms."""
    import control as ct

    g = 0.3 * (ct.tf([0.8], [0.05, 1.0]) + ct.tf([0.2], [5.0, 1.0]))
    return ea.PolynomialModel.from_tf(ct.sample_system(g, 0.004, "zoh"), name="strip").replace(units=("V", "mm"))


def test_a_drive_that_creeps_back_gets_its_own_panel_and_the_output_its_transient():
    """The loop compensates the slow creep: the output settles in a tenth of a second, the drive
    moves for seconds.  The output's panels end a quarter past the output's transient; a third
    panel shows the drive until it settles."""
    model = _creeping_strip()
    pid = ea.PID(Kp=16.77, Ki=407.2, Kd=0.0, Ka=24.28, Ts=0.004, u_min=0.0, u_max=5.0)
    sim = ea.simulate(model, pid, ea.step(1.0, duration=20.0))
    m = ea.step_metrics(sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u)
    out_end, all_end = transient_end([sim], ("r", "y")), transient_end([sim])
    assert out_end < 0.5 and all_end > 5.0 and m.settling_time_s <= out_end
    fig = plot_responses([sim], limits=(0.0, 5.0), band=0.02)
    assert len(fig.axes) == 3
    top, drive, whole = fig.axes
    assert top.get_xlim() == drive.get_xlim() == pytest.approx((0.0, 1.25 * out_end + 10 * 0.004), rel=1e-9)
    assert whole.get_xlim() == pytest.approx((0.0, min(20.0, 1.25 * all_end + 10 * 0.004)), rel=1e-9)
    assert whole.get_lines()[0].get_ydata()[-1] == pytest.approx(sim.usat[-1])


def test_a_drive_that_settles_with_the_output_keeps_two_panels(stage):
    model, pid = stage
    sim = ea.simulate(model, pid, ea.step(1.0, duration=0.4))
    assert len(plot_responses([sim], limits=(-2.0, 2.0)).axes) == 2
