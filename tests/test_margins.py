"""Discrete-time loop margins (eapopt.loop.stability_margins) against python-control and closed forms."""

from __future__ import annotations

import json
import math
import warnings

import control as ct
import numpy as np
import pytest
from scipy.optimize import brentq

from eapopt.errors import DesignError, EapoptError, ModelError
from eapopt.loop.stability_margins import Crossover, Margins, loop_margins, margins

TWO_PI = 2 * math.pi
s = ct.tf("s")

# The paper's loop: eq. (3) plant and the pole-cancellation PID.
TS = 0.004
P_NUM, P_DEN = [0.02752, -0.05163, 0.0242, 0.0], [1.0, -0.9644, -0.9194, 0.8845]
KC, P1, P2 = 0.66225, -0.9583, 0.9279
C_NUM, C_DEN = list(KC * np.poly([P1, P2])), [1.0, 0.0, -1.0]
L_NUM, L_DEN = np.polymul(C_NUM, P_NUM), np.polymul(C_DEN, P_DEN)


class Stub:
    """Stand-in for the lead's model / PID classes: ``tf_num_den()`` and ``Ts``."""

    def __init__(self, num, den, Ts):
        self._nd, self.Ts = (list(num), list(den)), Ts

    def tf_num_den(self):
        return self._nd


def pc_margins(L, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ct.stability_margins(L, **kw)


def response(num, den, theta):
    z = np.exp(1j * np.asarray(theta))
    return np.polyval(num, z) / np.polyval(den, z)


def closed_loop_stable_with_delay(num, den, k):
    char = np.polyadd(np.polymul(den, np.r_[1.0, np.zeros(k)]), num)
    return bool(np.all(np.abs(np.roots(char)) < 1 - 1e-9))


# ---------------------------------------------------------------- (a) vs python-control
CROSS_CHECK = {
    "zoh 2/(s+1)^3": ct.sample_system(2 / (s + 1) ** 3, 0.1),
    "zoh 40/((s+1)(s+2)(s+3))": ct.sample_system(40 / ((s + 1) * (s + 2) * (s + 3)), 0.05),
    "zoh lightly damped": ct.sample_system(
        1.1 * 4 * np.pi**2 / (s**2 + 0.8 * np.pi * s + 4 * np.pi**2), 0.05
    ),
    "tustin PI-lead loop": ct.sample_system(
        5 * (s + 1) / (s + 10) / (s**2 + s + 1) * (s + 3) / s, 0.02, method="tustin"
    ),
    "z-domain 0.9/(z^3-1.2z^2+0.36z)": ct.tf([0.9], [1, -1.2, 0.36, 0], 1.0),
    "integrator 0.3/((z-1)(z-0.8))": ct.tf([0.3], np.polymul([1, -1], [1, -0.8]), 0.1),
}


@pytest.mark.parametrize("name", sorted(CROSS_CHECK))
def test_cross_check_python_control(name):
    L = CROSS_CHECK[name]
    gm, pm, sm, wpc, wgc, wms = pc_margins(L, method="frd" if "integrator" in name or "PI" in name else "best")
    m = margins(L)
    assert m.phase_margin_deg == pytest.approx(abs(pm), rel=1e-6)
    assert TWO_PI * m.crossover_hz == pytest.approx(wgc, rel=1e-6)
    if math.isinf(gm):
        assert m.gain_margin_db == math.inf and math.isnan(m.phase_crossover_hz)
    else:
        assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-6, abs=1e-9)
        assert TWO_PI * m.phase_crossover_hz == pytest.approx(wpc, rel=1e-6)
    assert 1 / m.ms == pytest.approx(sm, rel=1e-5)
    # all crossovers, not only the chosen one
    _, pms, _, wpcs, wgcs, _ = pc_margins(L, returnall=True)
    assert [TWO_PI * c.frequency_hz for c in m.gain_crossovers] == pytest.approx(sorted(wgcs), rel=1e-5)
    # python-control never counts Nyquist; eapopt does when L(-1) is negative (it is real there)
    fN = 0.5 / L.dt
    ours = [c for c in m.phase_crossovers if abs(c.frequency_hz - fN) > 1e-9 * fN]
    assert [TWO_PI * c.frequency_hz for c in ours] == pytest.approx(sorted(wpcs), rel=1e-5)
    for c in set(m.phase_crossovers) - set(ours):
        num, den = np.asarray(L.num[0][0], float), np.asarray(L.den[0][0], float)
        L_nyq = np.polyval(num, -1.0) / np.polyval(den, -1.0)
        assert L_nyq < 0 and c.margin == pytest.approx(-20 * math.log10(-L_nyq), rel=1e-9)


# ---------------------------------------------------------------- (b) python-control's own cases
# control/tests/margin_test.py, test_stability_margins_discrete (python-control 0.10.2):
# (num, den, dt, [gm, pm, sm, wpc, wgc, wms], rtol); sample() is ZOH.
PC_DISCRETE = [
    ([2], [1, 3, 2, 0], 1e-2, [2.955761, 32.398492, 0.429535, 1.403725, 0.749367, 0.923898], 1e-5),
    ([2], [1, 3, 3, 1], 0.1, [3.4927, 65.4212, 0.5763, 1.6283, 0.76625, 1.2019], 1e-4),
    (
        [1.1 * 4 * np.pi**2], [1, 2 * 0.2 * 2 * np.pi, 4 * np.pi**2], 0.05,
        [2.3842, 18.161, 0.26953, 11.712, 8.7478, 9.1504], 1e-4,
    ),
    (
        [5e4], [1.0, 101.0, 10101.0, 10100.0, 10000.0], 1e-3,
        [18.8766, 26.3564, 0.406841, 9.76358, 2.32933, 2.55986], 1e-5,
    ),
]


@pytest.mark.parametrize("num, den, dt, ref, rtol", PC_DISCRETE)
def test_python_control_discrete_cases(num, den, dt, ref, rtol):
    m = margins(ct.tf(num, den).sample(dt))
    ours = [
        10 ** (m.gain_margin_db / 20), m.phase_margin_deg, 1 / m.ms,
        TWO_PI * m.phase_crossover_hz, TWO_PI * m.crossover_hz, TWO_PI * m.ms_hz,
    ]
    np.testing.assert_allclose(ours, ref, rtol=rtol)


def test_python_control_discrete_phase_crossover():
    # test_phase_crossover_frequencies: omega [1.6235, 0], gains [-0.28598, 1.88889].
    # Only the negative-real-axis crossing is a phase crossover here; w = 0 has L = +1.89.
    L = ct.tf(np.array([3, 11, 3]) * 1e-4, [1.0, -2.7145, 2.4562, -0.7408], 0.1)
    (c,) = margins(L).phase_crossovers
    assert TWO_PI * c.frequency_hz == pytest.approx(1.6235, abs=1.5e-3)
    assert -(10 ** (-c.margin / 20)) == pytest.approx(-0.28598, abs=1.5e-3)
    assert c.phase_deg == pytest.approx(180.0, abs=1e-9) and c.unit == "dB"


# Continuous cases of margin_test.py.  The bilinear (Tustin) map gives
# L_d(exp(j w T)) = L_c(j (2/T) tan(w T / 2)) exactly, so every published gain, phase
# and sensitivity value applies unchanged to the discretised loop, at unwarped
# frequencies.  T = 1 s keeps the published band (2e-3 ... 7e8 rad/s) inside our grid.
T_TUSTIN = 1.0
CONT_SYSTEMS = {
    "typem1": s / (s + 1),
    "type0": 1 / (s + 1) ** 3,
    "type1": (s + 0.1) / s / (s + 1),
    "type2": (s + 0.1) / s**2 / (s + 1),
    "type3": (s + 0.1) * (s + 0.1) / s**3 / (s + 1),
    "example21": 0.002 * (s + 0.02) * (s + 0.05) * (s + 5) * (s + 10)
    / ((s - 0.0005) * (s + 0.0001) * (s + 0.01) * (s + 0.2) * (s + 1) * (s + 100) ** 2),
    "tsys1": ct.tf([1, 2], [1, 2, 3]),
    "tsys2": ct.tf([1], [1, 2, 3, 4]),
    "tsys3": ct.tf(ct.ss([[1.0, 4.0], [3.0, 2.0]], [[1.0], [-4.0]], [[1.0, 0.0]], [[0.0]])),
    "tsys4": (8.75 * (4 * s**2 + 0.4 * s + 1)) / ((100 * s + 1) * (s**2 + 0.22 * s + 1))
    / (s**2 / 10.0**2 + 2 * 0.04 * s / 10.0 + 1),
    "tsys5": 1 / (1 + s),
    "tsys6": 3 * (10 + s) / (2 + s),
    "tsys7": 0.01 * (10 - s) / (2 + s) / (1 + s),
}


def tustin_margins(name, K=1.0):
    m = margins(ct.sample_system(CONT_SYSTEMS[name] * K, T_TUSTIN, method="tustin"))
    unwarp = lambda hz: 2 / T_TUSTIN * math.tan(math.pi * hz * T_TUSTIN)  # Hz -> rad/s
    return m, unwarp



# test_zmore_margin: margin(sys*K) = (gm, pm, wpc, wgc); python-control's pm sign
# differs from ours at crossovers with positive phase, so |pm| is compared.
INF, NAN = math.inf, math.nan
ZMORE = [
    ("typem1", 2.0, 1.5e-3, (INF, -120.0007, NAN, 0.5774)),
    ("type0", 0.8, 1.5e-3, (10.0014, INF, 1.7322, NAN)),
    ("type0", 2.0, 1e-2, (4.000, 67.6058, 1.7322, 0.7663)),
    ("type1", 1.0, 1e-4, (INF, 144.9032, NAN, 0.3162)),
    ("type2", 1.0, 1e-4, (INF, 44.4594, NAN, 0.7907)),
    ("type3", 1.0, 1.5e-3, (0.0626, 37.1748, 0.1119, 0.7951)),
    ("example21", 1.0, 1e-2, (0.0100, -14.5640, 0, 0.0022)),
    ("example21", 1000.0, 1e-2, (0.1793, 22.5215, 0.0243, 0.0630)),
    ("example21", 5000.0, 1.5e-3, (4.5596, 21.2101, 0.4385, 0.1868)),
]


def assert_close_or_both(actual, desired, atol):
    if math.isinf(desired) or math.isnan(desired):
        assert (math.isinf(actual) and math.isinf(desired)) or (math.isnan(actual) and math.isnan(desired))
    else:
        assert actual == pytest.approx(desired, abs=atol)


@pytest.mark.parametrize("name, K, atol, ref", ZMORE)
def test_python_control_zmore_cases_via_tustin(name, K, atol, ref):
    m, unwarp = tustin_margins(name, K)
    gm, pm, wpc, wgc = ref
    ours_gm = 10 ** (m.gain_margin_db / 20) if math.isfinite(m.gain_margin_db) else INF
    assert_close_or_both(ours_gm, gm, atol)
    assert_close_or_both(m.phase_margin_deg, abs(pm), atol)
    assert_close_or_both(unwarp(m.phase_crossover_hz) if m.phase_crossovers else NAN, wpc, atol)
    assert_close_or_both(unwarp(m.crossover_hz) if m.gain_crossovers else NAN, wgc, atol)


def test_python_control_zmore_returnall_via_tustin():
    # test_zmore_stability_margins, example21, K = 1, rtol = atol = 1e-3
    m, unwarp = tustin_margins("example21")
    gms = [10 ** (c.margin / 20) for c in m.phase_crossovers]
    np.testing.assert_allclose(gms, [0.01, 179.2931, 2.2798e4, 1.5946e7, 7.2477e8], rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose([unwarp(c.frequency_hz) for c in m.phase_crossovers],
                               [0, 0.0243, 0.4385, 6.8640, 84.9323], rtol=1e-3, atol=1e-3)
    (gc,) = m.gain_crossovers
    assert gc.margin == pytest.approx(14.5640, abs=1e-3) and gc.phase_deg > 0  # pc: -14.5640
    assert unwarp(gc.frequency_hz) == pytest.approx(0.0022, abs=1e-3)
    assert 1 / m.ms == pytest.approx(0.2496, abs=1e-3)
    assert unwarp(m.ms_hz) == pytest.approx(0.0022, abs=1e-3)
    # the factored continuous L puts the second one at 179.40613 (python-control: 179.2931)
    assert gms[1] == pytest.approx(179.40613, rel=1e-6)


# test_stability_margins fixture: (gm, pm, sm, wpc, wgc, wms) and returnall lists.  sm
# there is a stationary minimum of |1 + L|; where none exists python-control gives inf,
# while our 1/Ms is the minimum over all frequencies (|1 + L(inf)|), so those are skipped.
TSYS = [
    ("tsys1", (INF, INF, INF, NAN, NAN, NAN), ([], [], [])),
    ("tsys2", (2.0, INF, 0.4170, 1.7321, NAN, 1.6620), ([2.0], [], [1.7321])),
    ("tsys3", (INF, 147.0743, INF, NAN, 2.5483, NAN), ([], [147.0743], [])),
    (
        "tsys4", (2.2716, 97.5941, 0.5591, 10.0053, 0.0850, 9.9918),
        ([2.2716], [97.5941, -157.7844, 134.7359], [10.0053]),
    ),
    ("tsys5", (INF, INF, INF, NAN, NAN, NAN), ([], [], [])),
    ("tsys6", (INF, INF, INF, NAN, NAN, NAN), ([], [], [])),
    ("tsys7", (300.0, INF, 0.9917, 5.6569, NAN, 2.3171), ([300.0], [], [5.6569])),
]


@pytest.mark.parametrize("name, ref, refall", TSYS)
def test_python_control_tsys_cases_via_tustin(name, ref, refall):
    m, unwarp = tustin_margins(name)
    gm, pm, sm, wpc, wgc, wms = ref
    atol = 1.5e-2
    ours_gm = 10 ** (m.gain_margin_db / 20) if math.isfinite(m.gain_margin_db) else INF
    assert_close_or_both(ours_gm, gm, atol)
    assert_close_or_both(m.phase_margin_deg, abs(pm), atol)
    assert_close_or_both(unwarp(m.phase_crossover_hz) if m.phase_crossovers else NAN, wpc, atol)
    assert_close_or_both(unwarp(m.crossover_hz) if m.gain_crossovers else NAN, wgc, atol)
    if math.isfinite(sm):
        assert 1 / m.ms == pytest.approx(sm, abs=atol)
        assert unwarp(m.ms_hz) == pytest.approx(wms, abs=atol)
    else:
        assert 1 / m.ms >= 1 - 1e-9  # no dip towards -1 anywhere
    gms, pms, wpcs = refall
    np.testing.assert_allclose([10 ** (c.margin / 20) for c in m.phase_crossovers], gms, atol=atol)
    np.testing.assert_allclose([c.margin for c in m.gain_crossovers], np.abs(pms), atol=atol)
    np.testing.assert_allclose([unwarp(c.frequency_hz) for c in m.phase_crossovers], wpcs, atol=atol)


# ---------------------------------------------------------------- (c) the paper's loop
def test_paper_loop():
    m = margins(Stub(P_NUM, P_DEN, TS), Stub(C_NUM, C_DEN, TS))
    assert m.phase_margin_deg == pytest.approx(57.397, abs=1e-3)
    assert TWO_PI * m.crossover_hz == pytest.approx(1.12206, rel=1e-5)
    # both gain crossovers; the second is 0.68 Hz below Nyquist (125 Hz), made by the
    # derivative pole at z = -1 (|L| -> inf), with the phase at +89.46 deg
    low, high = m.gain_crossovers
    assert low.frequency_hz == pytest.approx(0.178581, rel=1e-5)
    assert low.phase_deg == pytest.approx(-122.603, abs=1e-3)
    assert high.frequency_hz == pytest.approx(124.318, abs=1e-3)
    assert 124 < high.frequency_hz < 125
    assert high.phase_deg == pytest.approx(89.4616, abs=1e-3)
    assert high.margin == pytest.approx(90.5384, abs=1e-3)
    for c in m.gain_crossovers:
        assert abs(response(L_NUM, L_DEN, TWO_PI * c.frequency_hz * TS)) == pytest.approx(1, abs=1e-9)
    # no phase crossover at all: GM infinite
    assert m.phase_crossovers == () and m.gain_margin_db == math.inf
    assert m.ms == pytest.approx(1.283353, rel=1e-6)
    assert m.ms_hz == pytest.approx(0.27104, rel=1e-4)
    assert m.closed_loop_stable
    # delay margin: set by the near-Nyquist crossover, (89.46 + 180) deg / 781.1 rad/s
    assert m.delay_margin_s == pytest.approx(math.radians(269.4616) / (TWO_PI * 124.3179), rel=1e-5)
    assert m.delay_margin_samples == pytest.approx(1.5052, abs=1e-4)
    # ... but |L(-1)| = inf, so whole samples behave differently: one sample destabilises
    assert m.max_stable_delay_samples == 0.0
    assert not closed_loop_stable_with_delay(L_NUM, L_DEN, 1)
    assert closed_loop_stable_with_delay(L_NUM, L_DEN, 2)  # and two do not (alternates)


def test_paper_loop_against_python_control():
    L = ct.tf(C_NUM, C_DEN, TS) * ct.tf(P_NUM, P_DEN, TS)
    m = margins(L)
    _, pm_frd, sm_frd, _, wgc_frd, _ = pc_margins(L, method="frd")
    assert m.phase_margin_deg == pytest.approx(pm_frd, rel=1e-8)
    assert TWO_PI * m.crossover_hz == pytest.approx(wgc_frd, rel=1e-8)
    assert 1 / m.ms == pytest.approx(sm_frd, rel=1e-8)
    # default ('poly') method: PM to 1e-6, crossover only to 2e-6 (|L| = -2.6e-5 dB there)
    gm, pm, _, wpc, wgc, _ = pc_margins(L)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert TWO_PI * m.crossover_hz == pytest.approx(wgc, rel=5e-6)
    # and it reports a phase crossover at w = 0, the integrator pole (L(1) = inf): GM = 5e-7
    assert wpc == 0.0 and gm < 1e-5
    _, pms, _, _, wgcs, _ = pc_margins(L, returnall=True)
    assert [c.margin for c in m.gain_crossovers] == pytest.approx(np.abs(pms), rel=1e-6)
    assert [TWO_PI * c.frequency_hz for c in m.gain_crossovers] == pytest.approx(wgcs, rel=1e-5)


# ---------------------------------------------------------------- (d) positive phase
@pytest.mark.parametrize("c", [0.75, 1.0, 3.0])
def test_crossover_with_positive_phase(c):
    # L = c (z - 1)/z: |L| = 2c sin(theta/2), angle = (pi - theta)/2 > 0
    Ts = 0.01
    m = loop_margins([c, -c], [1.0, 0.0], Ts)
    theta_c = 2 * math.asin(1 / (2 * c))
    (gc,) = m.gain_crossovers
    assert gc.frequency_hz == pytest.approx(theta_c / (TWO_PI * Ts), rel=1e-12)
    assert gc.phase_deg == pytest.approx(90 - math.degrees(theta_c) / 2, rel=1e-12)
    assert m.phase_margin_deg == pytest.approx(90 + math.degrees(theta_c) / 2, rel=1e-12)
    _, pm_pc, *_ = pc_margins(ct.tf([c, -c], [1, 0], Ts))
    assert pm_pc == pytest.approx(-m.phase_margin_deg, rel=1e-9)  # python-control's sign
    # the delay that brings L to -1 is the lag (phase + 180), not the PM
    lag = math.radians(270 - math.degrees(theta_c) / 2)
    assert m.delay_margin_s == pytest.approx(lag / (theta_c / Ts), rel=1e-12)
    assert m.closed_loop_stable and m.gain_margin_db == math.inf


# ---------------------------------------------------------------- (e) delay margin
# A loop with |L(-1)| < 1: integrator, lag and gain.
DL_TS = 0.01
DL_NUM = [20 * DL_TS * 0.1]
DL_DEN = np.polymul([1.0, -1.0], [1.0, -0.9])


def test_delay_lowers_the_phase_margin_exactly():
    m0 = loop_margins(DL_NUM, DL_DEN, DL_TS)
    wc = TWO_PI * m0.crossover_hz
    assert abs(response(DL_NUM, DL_DEN, math.pi)) < 1
    assert m0.delay_margin_samples > 4
    for k in range(1, 5):  # up to the delay margin, where the PM would wrap past 0
        mk = loop_margins(DL_NUM, np.polymul(DL_DEN, np.r_[1.0, np.zeros(k)]), DL_TS)
        assert mk.crossover_hz == pytest.approx(m0.crossover_hz, rel=1e-10)
        assert m0.phase_margin_deg - mk.phase_margin_deg == pytest.approx(
            math.degrees(k * DL_TS * wc), abs=1e-8
        )
        assert mk.delay_margin_samples == pytest.approx(m0.delay_margin_samples - k, abs=1e-8)


def test_stability_flips_past_the_delay_margin():
    m = loop_margins(DL_NUM, DL_DEN, DL_TS)
    dm = m.delay_margin_samples
    assert 2 < dm < 20 and dm != math.floor(dm)
    assert m.delay_margin_s == pytest.approx(math.radians(m.phase_margin_deg) / (TWO_PI * m.crossover_hz))
    for k in range(math.floor(dm) + 1):
        assert closed_loop_stable_with_delay(DL_NUM, DL_DEN, k), k
    assert not closed_loop_stable_with_delay(DL_NUM, DL_DEN, math.floor(dm) + 1)
    assert m.max_stable_delay_samples == math.floor(dm)


def test_delay_margin_when_nyquist_gain_exceeds_one():
    # L = 2: no gain crossover (crossover-based margin inf), yet 1 + 2 z^-1 is unstable
    m = loop_margins([2.0], [1.0], 0.1)
    assert m.gain_crossovers == () and m.delay_margin_s == math.inf and m.closed_loop_stable
    assert m.max_stable_delay_samples == 0.0
    # L = (z - 1)/z: crossover-based margin exactly 4 samples; one sample destabilises
    m = loop_margins([1.0, -1.0], [1.0, 0.0], 0.1)
    assert m.delay_margin_samples == pytest.approx(4.0, rel=1e-12)
    assert m.max_stable_delay_samples == 0.0
    assert not closed_loop_stable_with_delay([1.0, -1.0], [1.0, 0.0], 1)


def test_unstable_loop_has_no_delay_margin():
    m = loop_margins([0.9], [1, -1.2, 0.36, 0], 1.0)
    assert not m.closed_loop_stable
    assert m.delay_margin_s == 0.0 and m.max_stable_delay_samples == -1.0


# ---------------------------------------------------------------- (f) closed-loop poles
@pytest.mark.parametrize("name", sorted(CROSS_CHECK) + ["paper"])
def test_closed_loop_poles_match_independent_roots(name):
    L = ct.tf(L_NUM, L_DEN, TS) if name == "paper" else CROSS_CHECK[name]
    m = margins(L)
    ref = ct.feedback(L, 1).poles()
    assert sorted(m.closed_loop_poles, key=lambda p: (p.real, p.imag)) == pytest.approx(
        sorted(ref, key=lambda p: (p.real, p.imag)), abs=1e-6
    )
    assert m.closed_loop_stable == bool(np.all(np.abs(ref) < 1))


def test_stability_changes_with_gain_at_the_gain_margin():
    L = CROSS_CHECK["zoh 2/(s+1)^3"]
    gm = 10 ** (margins(L).gain_margin_db / 20)
    assert margins(L * (0.99 * gm)).closed_loop_stable
    assert not margins(L * (1.01 * gm)).closed_loop_stable


# ---------------------------------------------------------------- (g) Ms and Mt
@pytest.mark.parametrize("num, den, Ts", [
    (L_NUM, L_DEN, TS),
    (*(lambda L: (L.num[0][0], L.den[0][0]))(CROSS_CHECK["zoh lightly damped"]), 0.05),
    ([0.5], [1.0, 0.0], 1.0),  # max |S| = 2 at Nyquist itself
])
def test_ms_mt_against_dense_grid(num, den, Ts):
    m = loop_margins(num, den, Ts)
    theta = np.linspace(0, math.pi, 2_000_001)
    L = response(num, den, theta)
    with np.errstate(all="ignore"):
        S, T = np.abs(1 / (1 + L)), np.abs(L / (1 + L))
    S, T = S[np.isfinite(S)], T[np.isfinite(T)]
    assert S.max() * (1 - 1e-12) <= m.ms <= S.max() * (1 + 1e-6)
    assert T.max() * (1 - 1e-12) <= m.mt <= T.max() * (1 + 1e-6)
    k = int(np.argmax(np.abs(1 / (1 + L))))
    assert m.ms_hz == pytest.approx(theta[k] / (TWO_PI * Ts), abs=2 * math.pi / 2e6 / (TWO_PI * Ts))


# ---------------------------------------------------------------- interfaces and errors
def test_to_dict_is_json():
    m = loop_margins(L_NUM, L_DEN, TS)
    d = m.to_dict()
    text = json.dumps(d)
    assert json.loads(text)["phase_margin_deg"] == pytest.approx(m.phase_margin_deg)
    assert d["gain_margin_db"] == math.inf and isinstance(d["closed_loop_stable"], bool)
    assert len(d["closed_loop_poles"]) == 5 and len(d["closed_loop_poles"][0]) == 2
    assert d["gain_crossovers"][0]["unit"] == "deg"
    assert set(d) == set(Margins.__dataclass_fields__)
    assert set(d["gain_crossovers"][0]) == set(Crossover.__dataclass_fields__)


def test_margins_rejects_different_sample_times():
    with pytest.raises(DesignError, match="differ"):
        margins(Stub(P_NUM, P_DEN, TS), Stub(C_NUM, C_DEN, 0.005))
    margins(Stub(P_NUM, P_DEN, TS), Stub(C_NUM, C_DEN, TS * (1 + 1e-12)))


@pytest.mark.parametrize("args, kw, match", [
    (([1.0, 0.0, 0.0], [1.0, 0.5], 0.1), {}, "improper"),
    (([1.0], [0.0, 0.0], 0.1), {}, "denominator is zero"),
    (([np.nan], [1.0, 0.5], 0.1), {}, "NaN"),
    (([1.0], [], 0.1), {}, "empty"),
    (([1.0], [1.0, 0.5], 0.0), {}, "Ts"),
    (([1.0], [1.0, 0.5], -1.0), {}, "Ts"),
    (([-1.0, 0.0], [1.0, 0.5], 0.1), {}, "ill-posed"),
    (([1.0], [1.0, 0.5], 0.1), {"n_grid": 10}, "n_grid"),
])
def test_loop_margins_bad_input(args, kw, match):
    with pytest.raises(EapoptError, match=match) as info:
        loop_margins(*args, **kw)
    assert "\n" not in str(info.value)


def test_margins_of_a_loop_given_whole_rejects_non_discrete_or_mimo():
    with pytest.raises(ModelError, match="discrete"):
        margins(ct.tf([1], [1, 1]))
    with pytest.raises(ModelError, match="discrete"):
        margins(ct.tf([1], [1, 0.5], True))
    with pytest.raises(ModelError, match="SISO"):
        margins(ct.tf([[[1], [1]]], [[[1, 0.5], [1, 0.2]]], 0.1))
    with pytest.raises(ModelError, match="python-control system"):
        margins(([1], [1, 0.5]))


def test_nyquist_is_a_phase_crossover_when_L_is_negative_there():
    """A PI on eq. (3) has L(-1) < 0 and finite: the gain margin is set at Nyquist (review finding)."""
    import eapopt as ea

    m = ea.paper_model()
    pid = ea.PID(Kp=0.05, Ki=450.0, Kd=0.0, Ts=0.004)
    mg = ea.margins(m, pid)
    num = np.polymul(pid.tf_num_den()[0], m.tf_num_den()[0])
    den = np.polymul(pid.tf_num_den()[1], m.tf_num_den()[1])
    L_nyq = np.polyval(num, -1.0) / np.polyval(den, -1.0)
    assert L_nyq < 0
    assert mg.gain_margin_db == pytest.approx(-20 * np.log10(-L_nyq), abs=1e-9)
    assert mg.phase_crossovers[-1].frequency_hz == pytest.approx(125.0)
    # the margin is real: the loop gain times 1.9 is unstable, times 1.7 stable
    k = 10 ** (mg.gain_margin_db / 20)
    assert 1.7 < k < 1.9
    for g, stable in ((1.7, True), (1.9, False)):
        poles = np.roots(np.polyadd(den, g * num))
        assert (np.max(np.abs(poles)) < 1) == stable


def test_noise_gain_of_against_a_dense_grid_and_the_peak_routine():
    """max |C/(1 + C P)| of the paper's loop: noise_gain_of (grid + refinement) is at least
    the maximum over a 2e6-point grid of [0, pi] and equals, to 1e-10, the maximum of a
    1e6-point grid around its peak; peak_gain on the margins' polynomials gives Ms."""
    from eapopt.loop.noise import noise_gain_of
    from eapopt.loop.stability_margins import loop_num_den, peak_gain

    P, C = Stub(P_NUM, P_DEN, TS), Stub(C_NUM, C_DEN, TS)

    def ks_of(th):
        z = np.exp(1j * th)
        with np.errstate(divide="ignore", invalid="ignore"):
            Cz = np.polyval(C_NUM, z) / np.polyval(C_DEN, z)
            v = np.abs(Cz / (1 + Cz * np.polyval(P_NUM, z) / np.polyval(P_DEN, z)))
        return v[np.isfinite(v)]

    ks, hz = noise_gain_of(P, C)
    th_peak = 2 * math.pi * hz * TS
    assert ks >= ks_of(np.linspace(0.0, math.pi, 2_000_001)).max()
    near = ks_of(np.linspace(max(th_peak - 1e-4, 0.0), min(th_peak + 1e-4, math.pi), 1_000_001))
    assert ks == pytest.approx(near.max(), rel=1e-10)
    num, den = loop_num_den(P, C)
    m = loop_margins(num, den, TS)
    th = np.linspace(0.0, math.pi, 200_001)
    ms, ms_hz = peak_gain(den, np.polyadd(den, num), th, TS)
    assert ms == pytest.approx(m.ms, rel=1e-9) and ms_hz == pytest.approx(m.ms_hz, rel=1e-6)


def test_loop_margins_of_takes_results_and_design_files(tmp_path):
    """A result with .design (or .pid) and a design JSON path are controllers too (control.as_pid)."""
    import eapopt as ea
    from eapopt.loop.pid import PID, save_design

    m = ea.paper_model()
    pid = PID(Kp=0.65, Ki=11.7, Kd=3e-5, Ka=50, Ts=m.Ts, u_min=-7, u_max=7)
    ref = margins(m, pid)
    path = save_design(pid, tmp_path / "d.json")

    class WithPid:
        def __init__(self, p):
            self.pid = p

    for c in (path, str(path), WithPid(pid)):
        assert margins(m, c).phase_margin_deg == ref.phase_margin_deg
    assert ea.margins is margins  # the API block's name
    with pytest.raises(DesignError, match="expected a PID design"):
        margins(m, 3.0)


def _split_triple_zero_loop(d: float, p0: float = 0.9999):
    """A loop whose gain spans more than double precision resolves: a pole at ``p0`` near z = 1
    (the largest |L| at low frequency) and a triple zero at z = -1 (a discretised relative degree
    of three) that rounding has split into a cluster of radius ``d`` (one real zero outside the
    unit circle, a complex pair inside: the shape python-control's Tustin map gives)."""
    a = 1.2
    cluster = [-1 - d, -1 + d * complex(math.cos(a), math.sin(a)), -1 + d * complex(math.cos(a), -math.sin(a))]
    num = -1e-3 * np.real(np.poly(cluster + [0.3]))
    den = np.real(np.poly([p0, 0.9, -0.97 + 0.05j, -0.97 - 0.05j, 0.2]))
    theta = np.geomspace(1e-7, math.pi, 200001)
    peak = float(np.max(np.abs(np.polyval(num, np.exp(1j * theta)) / np.polyval(den, np.exp(1j * theta)))))
    return num, den, peak


def test_no_phase_crossover_where_the_loop_gain_is_numerically_zero():
    # d = 2e-4: Im(L) changes sign at 0.49998 Hz where |L| = -244 dB, 16 rounding errors of the
    # loop's largest gain: its phase there is noise, not a crossover (it was reported)
    num, den, peak = _split_triple_zero_loop(2e-4)
    m = loop_margins(num, den, 1.0)
    eps = np.finfo(float).eps
    assert all(10 ** (c.gain_db / 20) > 1000 * eps * peak for c in m.phase_crossovers)
    assert not [c for c in m.phase_crossovers if c.frequency_hz > 0.499]
    # the resolved crossover of the same loop stays, to the digit of a dense-grid bisection
    (c,) = [c for c in m.phase_crossovers if c.frequency_hz > 0]  # (and w = 0, where L(1) < 0)
    x = brentq(lambda th: np.imag(np.polyval(num, np.exp(1j * th)) / np.polyval(den, np.exp(1j * th))),
               2 * math.pi * 0.49, 2 * math.pi * 0.4915)
    assert c.frequency_hz == pytest.approx(x / (2 * math.pi), rel=1e-12)
    assert c.gain_db == pytest.approx(-95.3574, abs=1e-3)


def test_a_tiny_but_resolved_gain_is_still_a_phase_crossover():
    # d = 1e-3: the same sign change at |L| = -202 dB is 1,900 rounding errors of the loop's
    # largest gain, above the guard: it is reported (the loop's gain is not numerically zero there)
    num, den, peak = _split_triple_zero_loop(1e-3)
    near = [c for c in loop_margins(num, den, 1.0).phase_crossovers if 0.499 < c.frequency_hz < 0.5]
    assert len(near) == 1 and near[0].gain_db == pytest.approx(-202.259, abs=1e-2)
    assert 10 ** (near[0].gain_db / 20) / (np.finfo(float).eps * peak) > 1000
