"""Step metrics against analytic responses (eapopt.loop.metrics)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from eapopt.errors import DataError, EapoptError
from eapopt.loop.metrics import StepMetrics, multi_step_metrics, step_instants, step_metrics

TS = 0.004


def first_order(n, a, s, Ts=TS):
    """y[k] = s (1 - a^k): a discrete first-order step from rest, no feedthrough."""
    k = np.arange(n)
    return k * Ts, np.full(n, s), s * (1.0 - a**k)


def settle_index(a, band):
    """Smallest k with a^k <= band."""
    return math.ceil(math.log(band) / math.log(a))


# ---------------------------------------------------------------- first order
@pytest.mark.parametrize("a, band", [(0.97, 0.02), (0.9, 0.02), (0.995, 0.05), (0.8, 0.1)])
def test_first_order_settling_is_sample_exact(a, band):
    t, r, y = first_order(3000, a, 0.8)
    m = step_metrics(t, r, y, band=band)  # constant r: a step from rest at k0 = 0
    assert m.k0 == 0 and m.y0 == 0.0 and m.step == 0.8
    assert m.settling_time_s == pytest.approx(settle_index(a, band) * TS, abs=1e-12)
    assert m.settling_time_5pct_s == pytest.approx(settle_index(a, 0.05) * TS, abs=1e-12)
    assert m.band == band
    assert m.overshoot_pct == 0.0


def test_first_order_rise_peak_and_final_error():
    a, s, n = 0.97, 0.8, 600
    t, r, y = first_order(n, a, s)
    m = step_metrics(t, r, y)

    def cross(level):  # linear interpolation between the bracketing samples
        k = math.ceil(math.log(1 - level) / math.log(a))
        x0, x1 = 1 - a ** (k - 1), 1 - a**k
        return ((k - 1) + (level - x0) / (x1 - x0)) * TS

    assert m.rise_time_s == pytest.approx(cross(0.9) - cross(0.1), rel=1e-12)
    assert m.peak_time_s == pytest.approx((n - 1) * TS)  # monotone: peak at the end
    assert m.peak_value == pytest.approx(y[-1])
    assert m.steady_state_error == pytest.approx(s * a ** (n - 1), rel=1e-9)


def test_iae_ise_itae_of_a_geometric_error():
    a, s, n = 0.95, 0.8, 2000
    t, r, y = first_order(n, a, s)
    m = step_metrics(t, r, y)
    q = a ** np.arange(n)
    assert m.iae == pytest.approx(TS * s * (1 - a**n) / (1 - a), rel=1e-12)
    assert m.ise == pytest.approx(TS * s**2 * (1 - a ** (2 * n)) / (1 - a**2), rel=1e-12)
    # sum k a^k = a (1 - (n) a^(n-1) + (n-1) a^n) / (1-a)^2
    sum_k = a * (1 - n * a ** (n - 1) + (n - 1) * a**n) / (1 - a) ** 2
    assert m.itae == pytest.approx(TS**2 * s * sum_k, rel=1e-10)
    assert m.itae == pytest.approx(TS * np.sum(t * s * q), rel=1e-12)


def test_negative_step():
    a, s = 0.97, -0.5
    t, r, y = first_order(600, a, s)
    y = y.copy()
    y[100] = s * 1.1  # a single sample 10 % beyond the target
    m = step_metrics(t, r, y)
    assert m.step == s
    assert m.overshoot_pct == pytest.approx(10.0, rel=1e-12)
    assert m.peak_time_s == pytest.approx(100 * TS)
    assert m.peak_value == pytest.approx(-0.55)
    assert m.settling_time_s == pytest.approx(settle_index(a, 0.02) * TS, abs=1e-12)
    assert m.steady_state_error == pytest.approx(s * a**599, rel=1e-9)
    assert m.steady_state_error < 0  # y is still above the (negative) target: r - y < 0


# ---------------------------------------------------------------- second order
ZETA, WN = 0.3, 10.0


def second_order(t):
    wd = WN * math.sqrt(1 - ZETA**2)
    return 1 - np.exp(-ZETA * WN * t) * (np.cos(wd * t) + ZETA / math.sqrt(1 - ZETA**2) * np.sin(wd * t))


def test_second_order_overshoot_peak_rise():
    Ts = 1e-4
    t = np.arange(0, 5, Ts)
    y = second_order(t)
    m = step_metrics(t, np.ones_like(t), y)
    mp = math.exp(-math.pi * ZETA / math.sqrt(1 - ZETA**2))
    wd = WN * math.sqrt(1 - ZETA**2)
    assert m.overshoot_pct == pytest.approx(100 * mp, rel=1e-3)
    assert abs(m.peak_time_s - math.pi / wd) <= Ts
    assert m.peak_value == pytest.approx(1 + mp, rel=1e-6)
    f = lambda level: brentq(lambda x: float(second_order(np.array([x]))[0]) - level, 0, math.pi / wd)
    assert m.rise_time_s == pytest.approx(f(0.9) - f(0.1), abs=1e-7)


def test_second_order_settling_against_envelope_crossing():
    Ts = 1e-4
    t = np.arange(0, 5, Ts)
    y = second_order(t)
    m = step_metrics(t, np.ones_like(t), y)
    # last sample outside the band, found independently by a loop
    outside = [k for k in range(len(t)) if abs(1 - y[k]) > 0.02]
    assert m.settling_time_s == pytest.approx(t[outside[-1] + 1], abs=1e-12)
    # and the textbook estimate 4/(zeta wn) is in the same region
    assert 0.7 * 4 / (ZETA * WN) < m.settling_time_s < 1.2 * 4 / (ZETA * WN)


# ---------------------------------------------------------------- step at k0 > 0
def test_step_after_start_with_direct_feedthrough():
    n, k0, a, b0 = 1500, 50, 0.96, 0.25
    r = np.where(np.arange(n) < k0, 0.3, 1.0)
    j = np.arange(n) - k0
    y = np.where(j < 0, 0.3, 0.3 + 0.7 * (1 - (1 - b0) * a ** np.maximum(j, 0)))
    t = np.arange(n) * TS + 1.0
    m = step_metrics(t, r, y)
    assert m.k0 == k0 and m.t0 == pytest.approx(t[k0])
    assert y[k0] != m.y0
    assert m.y0 == pytest.approx(0.3) and m.step == pytest.approx(0.7)
    js = math.ceil(math.log(0.02 / (1 - b0)) / math.log(a))
    assert m.settling_time_s == pytest.approx(js * TS, abs=1e-9)
    # 10 % is passed at k0 itself (x = b0 = 0.25); 90 % by interpolation
    k9 = math.ceil(math.log(0.1 / (1 - b0)) / math.log(a))
    x = lambda jj: 1 - (1 - b0) * a**jj
    t90 = ((k9 - 1) + (0.9 - x(k9 - 1)) / (x(k9) - x(k9 - 1))) * TS
    assert m.rise_time_s == pytest.approx(t90, rel=1e-9)
    e = 0.7 * (1 - b0) * a ** np.arange(n - k0)
    assert m.iae == pytest.approx(TS * e.sum(), rel=1e-9)
    assert m.itae == pytest.approx(TS * np.sum(np.arange(n - k0) * TS * e), rel=1e-9)


def test_explicit_segment_and_inputs():
    n = 400
    t, r, y = first_order(n, 0.9, 1.0)
    u = np.linspace(10.0, -2.0, n)
    usat = np.clip(u, -7.0, 7.0)
    m = step_metrics(t, r, y, usat, u, k0=0, k_end=200)
    seg = slice(0, 200)
    assert m.effort == pytest.approx(TS * np.abs(usat[seg]).sum())
    assert m.peak_u == 7.0
    assert m.time_saturated_s == pytest.approx(TS * np.count_nonzero(u[seg] > 7.0))
    assert m.time_saturated_s > 0
    assert m.steady_state_error == pytest.approx(0.9**199)
    bare = step_metrics(t, r, y)
    assert math.isnan(bare.effort) and math.isnan(bare.peak_u) and bare.time_saturated_s == 0.0
    assert step_metrics(t, r, y, usat).time_saturated_s == 0.0


def test_never_settles_never_rises():
    t, r, y = first_order(50, 0.99, 1.0)  # reaches only 40 %
    m = step_metrics(t, r, y)
    assert m.settling_time_s == math.inf and m.rise_time_s == math.inf
    d = m.to_dict()
    assert d["settling_time_s"] == float("inf") and isinstance(d["k0"], int)
    assert all(type(v) is float for k, v in d.items() if k != "k0")
    json.dumps(d)
    assert set(d) == set(StepMetrics.__dataclass_fields__)


# ---------------------------------------------------------------- several steps
def same(m1, m2):
    """Field-wise equality with nan == nan."""
    d1, d2 = m1.to_dict(), m2.to_dict()
    return d1.keys() == d2.keys() and all(
        d1[k] == d2[k] or (math.isnan(d1[k]) and math.isnan(d2[k])) for k in d1
    )


def back_and_forth(n=900, a=0.97):
    """y[k] = a y[k-1] + (1-a) r[k]: feedthrough 1-a, error (r - y0) a^(j+1)."""
    r = np.zeros(n)
    r[10:300], r[300:600], r[600:] = 1.0, 0.0, 1.0
    y = np.zeros(n)
    prev = 0.0
    for k in range(n):
        prev = a * prev + (1 - a) * r[k]
        y[k] = prev
    return np.arange(n) * TS, r, y


def test_step_instants():
    _, r, _ = back_and_forth()
    assert list(step_instants(r)) == [10, 300, 600]
    assert list(step_instants([0.8, 0.8, 0.0, 0.0])) == [2]  # not the step from rest
    assert step_instants(np.zeros(5)).size == 0


def test_multi_step_back_and_forth():
    a, band = 0.97, 0.02
    t, r, y = back_and_forth(a=a)
    ms = multi_step_metrics(t, r, y)
    assert [m.k0 for m in ms] == [10, 300, 600]
    assert [m.step for m in ms] == [1.0, -1.0, 1.0]
    for m, (k0, k1) in zip(ms, [(10, 300), (300, 600), (600, 900)]):
        assert m.y0 == y[k0 - 1]
        dev = abs(r[k0] - m.y0)
        j = max(0, math.ceil(math.log(band * abs(m.step) / dev) / math.log(a)) - 1)
        assert m.settling_time_s == pytest.approx(j * TS, abs=1e-12)
        assert m.steady_state_error == pytest.approx(r[k1 - 1] - y[k1 - 1])
        assert same(m, step_metrics(t, r, y, k0=k0, k_end=k1))
    assert same(ms[0], step_metrics(t, r, y))  # defaults: first step, ends at the next one
    assert ms[1].overshoot_pct == 0.0


def test_leading_step_from_rest():
    t, r, y = first_order(600, 0.95, 0.8)
    r = r.copy()
    r[300:] = 0.2
    ms = multi_step_metrics(t, r, y)
    assert [m.k0 for m in ms] == [0, 300]
    assert ms[0].y0 == 0.0 and ms[0].step == 0.8
    assert ms[1].y0 == y[299] and ms[1].step == pytest.approx(-0.6)
    assert ms[1].overshoot_pct == 0.0  # y never goes down
    # step_metrics' default k0 is the first change of r, not the step from rest
    assert same(step_metrics(t, r, y), ms[1])
    assert same(step_metrics(t, r, y, k0=0), ms[0])


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(y=np.zeros(9)), "different lengths"),
        (dict(usat=np.zeros(9)), "different lengths"),
        (dict(t=[0.0], r=[1.0], y=[0.0]), "at least 2"),
        (dict(r=np.zeros(10)), "no step"),
        (dict(k0=5), "zero step"),
        (dict(k0=0, k_end=11), "segment"),
        (dict(k0=4, k_end=4), "segment"),
        (dict(y=np.r_[np.zeros(9), np.nan]), "NaN/inf"),
        (dict(u=np.r_[np.inf, np.zeros(9)], usat=np.zeros(10)), "NaN/inf"),
        (dict(t=np.zeros(10)), "not increasing"),
        (dict(band=0.0), "band"),
        (dict(band=1.0), "band"),
        (dict(band=-0.1), "band"),
    ],
)
def test_bad_input(kwargs, match):
    args = dict(t=np.arange(10) * TS, r=np.ones(10), y=np.linspace(0, 1, 10))
    args.update(kwargs)
    with pytest.raises(EapoptError, match=match) as info:
        step_metrics(**args)
    assert "\n" not in str(info.value)


def test_bad_input_multi():
    t = np.arange(10) * TS
    with pytest.raises(DataError, match="no step"):
        multi_step_metrics(t, np.zeros(10), np.zeros(10))
    with pytest.raises(EapoptError, match="band"):
        multi_step_metrics(t, np.ones(10), np.zeros(10), band=2.0)
    with pytest.raises(DataError, match="different lengths"):
        multi_step_metrics(t, np.ones(10), np.zeros(11))


def test_scenario_summary_worst_step_and_totals():
    from eapopt.loop.metrics import scenario_summary

    t = np.arange(400) * 0.01
    r = np.where(t < 2.0, 1.0, -1.0)
    y = np.where(t < 2.0, 1.0 - np.exp(-5 * t), -1.0 + 2.0 * np.exp(-3 * (t - 2.0)))
    steps = multi_step_metrics(t, r, y, usat=r, u=r)
    s = scenario_summary(steps)
    assert s["settling_time_s"] == max(m.settling_time_s for m in steps)
    assert s["effort"] == pytest.approx(sum(m.effort for m in steps))
    assert s["effort"] == pytest.approx(0.01 * np.sum(np.abs(r)))  # totals cover the whole record
    single = scenario_summary(steps[:1])
    assert single["rise_time_s"] == steps[0].rise_time_s


def test_plotted_settling_band_is_the_metrics_band():
    """The shaded band of plot_responses is band * |step| on each step's segment, as in
    step_metrics (here: a back-and-forth reference starting away from 0)."""
    from eapopt.loop.metrics import band_halfwidth as _band_halfwidth

    r = np.r_[np.full(10, 0.5), np.full(10, -0.3), np.full(5, -0.3), np.full(10, 0.2)]
    tol = _band_halfwidth(r, 0.02)
    np.testing.assert_allclose(tol[:10], 0.02 * 0.5)
    np.testing.assert_allclose(tol[10:25], 0.02 * 0.8)
    np.testing.assert_allclose(tol[25:], 0.02 * 0.5)
    assert np.all(_band_halfwidth(np.r_[np.zeros(5), np.ones(5)], 0.05)[:5] == 0)


def test_step_segments_are_the_metrics_segments():
    from eapopt.loop.metrics import StepSegment, step_segments

    _, r, y = back_and_forth()
    segs = step_segments(r)
    assert segs == (StepSegment(10, 300, 1.0), StepSegment(300, 600, -1.0), StepSegment(600, 900, 1.0))
    for seg, m in zip(segs, multi_step_metrics(np.arange(r.size) * TS, r, y)):
        assert (m.k0, m.step, m.y0) == (seg.k0, seg.size, seg.y0(y))
    assert step_segments([0.5, 0.5, -0.3]) == (StepSegment(0, 2, 0.5), StepSegment(2, 3, -0.8))
    assert step_segments(np.zeros(4)) == ()
    k0, k_end, size = segs[1]  # unpacks as a tuple
    assert (k0, k_end, size) == (300, 600, -1.0)


def test_design_files_with_the_former_metric_keys_read_the_same(tmp_path):
    """Metric keys name no unit (``effort``, ``peak_u``); a file with the former ``effort_Vs``,
    ``peak_u_V`` reads with the same meaning, and a file giving both keeps today's."""
    import json

    import eapopt as ea

    pid = ea.PID(Kp=1.0, Ki=2.0, Kd=0.0, Ts=0.5, u_min=0.0, u_max=100.0)
    old = {"step": {"effort_Vs": 12.5, "peak_u_V": 100.0, "settling_time_s": 40.0}}
    ea.save_design(pid, tmp_path / "old.json", metrics=old, units=("%", "degC"))
    assert ea.design_metrics_of(tmp_path / "old.json") == {
        "step": {"effort": 12.5, "peak_u": 100.0, "settling_time_s": 40.0}}
    both = {"step": {"effort_Vs": 1.0, "effort": 2.0}}
    ea.save_design(pid, tmp_path / "both.json", metrics=both)
    assert ea.design_metrics_of(tmp_path / "both.json") == {"step": {"effort": 2.0}}
    new = json.loads(ea.save_design(pid, tmp_path / "new.json", metrics={"step": {"effort": 1.0}},
                                    units=("%", "degC")).read_text())
    assert new["units"]["metrics"]["effort"] == "% s" and new["units"]["metrics"]["peak_u"] == "%"
    assert ea.load_design(tmp_path / "old.json") == pid
