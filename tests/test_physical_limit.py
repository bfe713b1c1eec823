"""The physical-limit LP on plants unlike the paper's: a fast resonant voice-coil stage
(5 kHz, um/A, +-2 A, 80 Hz, one sample of computation delay), a slow thermal stage with dead
time and a one-sided drive (degC/V), other units and scales.  Each verdict is cross-checked
against something independent of eapopt's LP: the time-optimal bang input of a monotone
plant (analytic), a dense HiGHS LP built from scipy's impulse response, an input-shaped
open-loop step, and scipy's own simulation of the LP's witness input."""

from __future__ import annotations

import dataclasses
import math
import warnings

import control as ct
import numpy as np
import pytest
import scipy.signal as ss
from scipy.optimize import linprog

import eapopt as ea
from eapopt.data.signals import step
from eapopt.errors import InfeasibleError
from eapopt.loop.scenarios import Scenario
from eapopt.tuning import limits
from eapopt.tuning.limits import SettlingLP, limit_report, physical_limit, settling_possible

BAND = 0.02


def resonant_stage(f_hz=80.0, zeta=0.03, gain=25.0, Ts=2e-4, delay=1, units=("A", "um")):
    """A voice-coil stage: gain * w^2 / (s^2 + 2 zeta w s + w^2), ZOH, ``delay`` samples of computation."""
    w = 2 * np.pi * f_hz
    m = ea.from_control(ct.tf([gain * w**2], [1, 2 * zeta * w, w**2]), Ts=Ts, units=units)
    return dataclasses.replace(m, nk=m.nk + delay)


def thermal_stage(gain=1.5, tau=60.0, Ts=0.5, dead=4, units=("V", "degC")):
    """A heater: gain / (tau s + 1), ZOH, ``dead`` samples of dead time."""
    m = ea.from_control(ct.tf([gain], [tau, 1.0]), Ts=Ts, units=units)
    return dataclasses.replace(m, nk=m.nk + dead)


def sampled_step(size, duration, Ts, lo, hi, name="step"):
    return Scenario(name, step(size, duration=duration, name=name), lo, hi).sample(Ts)


def settling_index(y, r, half) -> int:
    """The first sample after which ``|y - r| <= half`` for the rest of the record."""
    out = np.nonzero(np.abs(np.asarray(y) - r) > half)[0]
    return 0 if out.size == 0 else int(out[-1]) + 1


def impulse_response(model, n):
    """The plant's impulse response from scipy (independent of eapopt's simulation)."""
    num, den = model.tf_num_den()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ss.BadCoefficients)  # the leading zeros of a delayed numerator
        return np.squeeze(ss.dimpulse(ss.dlti(num, den, dt=model.Ts), n=n)[1][0])


def toeplitz_rows(model, N, K):
    """Rows ``K..N-1`` of the lower-triangular convolution matrix of the impulse response."""
    from scipy.linalg import toeplitz

    g = impulse_response(model, N)
    return toeplitz(g, np.r_[g[0], np.zeros(N - 1)])[K:]


def dense_lp_feasible(model, size, lo, hi, K, N) -> bool:
    """An independent HiGHS LP: inputs only, the output eliminated through scipy's impulse
    response, every band row ``|y_k - size| <= band |size|`` for ``K <= k < N`` as two rows."""
    T = toeplitz_rows(model, N, K)
    h = BAND * abs(size)
    A = np.r_[T, -T] / h
    b = np.r_[np.full(N - K, size + h), np.full(N - K, h - size)] / h
    res = linprog(np.zeros(N), A_ub=A, b_ub=b, bounds=[(lo, hi)] * N, method="highs-ds")
    assert res.status in (0, 2), res.message
    return res.status == 0


# ------------------------------------------------------------------ analytic
@pytest.mark.parametrize("gain,tau,Ts,dead,lo,hi,size,units", [
    (1.5, 60.0, 0.5, 4, 0.0, 24.0, 10.0, ("V", "degC")),      # heater, one-sided drive
    pytest.param(0.02, 8.0, 0.05, 12, 0.0, 100.0, 1.2, ("%", "bar"), marks=pytest.mark.slow),  # percent, long dead time
    (3e3, 2e-3, 4e-5, 1, -5.0, 5.0, 1e4, ("V", "nm")),        # fast, large numbers
    pytest.param(1.2, 0.2, 1e-4, 3, -10.0, 10.0, 10.0, ("V", "um"), marks=pytest.mark.slow),  # limit past 2000 samples
])
def test_monotone_plant_limit_is_the_bang_input(gain, tau, Ts, dead, lo, hi, size, units):
    """A plant with a positive impulse response reaches the band soonest with full drive
    (every output sample is largest under it) and can then hold any level it reached: the
    limit is the first sample at which the full-drive response enters the band."""
    m = thermal_stage(gain, tau, Ts, dead, units)
    n = min(int(8 * tau / Ts) + dead, 10_000)
    sc = sampled_step(size, n * Ts, Ts, lo, hi)
    bang = m.simulate(np.full(sc.n, hi))
    k_star = int(np.argmax(bang >= size * (1 - BAND)))
    pl = physical_limit(m, sc, BAND)
    assert pl.exact and pl.settling_index == k_star and pl.settling_time_s == pytest.approx(k_star * Ts)
    assert settling_possible(m, sc, BAND, k_star) is True
    assert settling_possible(m, sc, BAND, k_star - 1) is False


def test_a_step_the_drive_cannot_hold_is_proven_impossible():
    m = thermal_stage()
    sc = sampled_step(40.0, 600.0, 0.5, 0.0, 24.0)  # 24 V holds 36 degC at most
    with pytest.raises(InfeasibleError) as ei:
        physical_limit(m, sc, BAND)
    assert ei.value.proven and "no input within [0, 24] V" in str(ei.value)


# ------------------------------------------------------------------ fast resonant stage
@pytest.mark.parametrize("f_hz,Ts,gain,delay", [
    (80.0, 2e-4, 25.0, 1),
    pytest.param(200.0, 5e-5, 0.4, 2, marks=pytest.mark.slow),
    pytest.param(30.0, 1e-3, 800.0, 0, marks=pytest.mark.slow)])
def test_resonant_stage_limit_agrees_with_an_independent_lp_and_input_shaping(f_hz, Ts, gain, delay):
    """The limit brackets exactly as a dense HiGHS LP on scipy's impulse response says;
    the LP's own input, simulated by scipy, settles by the limit; a zero-vibration
    input-shaped step (open loop) is no faster."""
    m = resonant_stage(f_hz, 0.03, gain, Ts, delay)
    size = 0.8 * gain  # the steady input is 0.8 of the 2 A range
    dur = 16 / f_hz
    sc = sampled_step(size, dur, Ts, -2.0, 2.0)
    pl = physical_limit(m, sc, BAND)
    k = pl.settling_index
    assert pl.exact and k > delay
    N = min(sc.n, k + 300)
    assert dense_lp_feasible(m, size, -2.0, 2.0, k, N) and not dense_lp_feasible(m, size, -2.0, 2.0, k - 1, N)
    y_w = np.convolve(impulse_response(m, pl.u.size), pl.u)[:pl.u.size]
    assert np.all(np.abs(pl.u) <= 2.0) and settling_index(y_w, size, BAND * size) <= k
    zeta = 0.03
    kz = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    half_period = int(round(0.5 / (f_hz * math.sqrt(1 - zeta**2)) / Ts))
    u = np.full(sc.n, size / m.dc_gain() / (1 + kz))
    u[half_period:] = size / m.dc_gain()
    shaped = settling_index(m.simulate(u), size, BAND * size)
    assert k <= shaped < sc.n


@pytest.mark.parametrize("u_scale,y_scale,units", [
    (1.0, 1e-6, ("A", "m")),
    pytest.param(1e3, 1e3, ("mA", "nm"), marks=pytest.mark.slow),
    pytest.param(1e-3, 1e4, ("kA", "Angstrom"), marks=pytest.mark.slow)])
def test_the_limit_does_not_depend_on_units(u_scale, y_scale, units):
    """The same stage in other units (gains from 1e-6 to 1e7 per unit): the same index."""
    m = resonant_stage()
    sc = sampled_step(20.0, 0.1, 2e-4, -2.0, 2.0)
    m2 = m.replace(B=tuple(np.asarray(m.B) * y_scale / u_scale), units=units)
    sc2 = sampled_step(20.0 * y_scale, 0.1, 2e-4, -2.0 * u_scale, 2.0 * u_scale)
    a, b = physical_limit(m, sc, BAND), physical_limit(m2, sc2, BAND)
    assert a.exact and b.exact and a.settling_index == b.settling_index


def test_load_scenario_limit_in_deviations_from_the_rest():
    """A load step on the heater at rest on a set-point: an input sequence that knows the
    load cancels it (limit 0, the witness is ``u_ss - d`` after it); a load the drive cannot
    hold at steady state is proven impossible."""
    m = thermal_stage()
    Ts, n, r0 = 0.5, 1200, 10.0
    u_ss = r0 / m.dc_gain()

    def load_scenario(d):
        load = np.r_[np.zeros(200), np.full(n - 200, d)]
        return Scenario("load", np.full(n, r0), 0.0, 24.0, kind="load", load=load).sample(Ts)

    pl = physical_limit(m, load_scenario(-4.0), BAND)
    assert pl.exact and pl.settling_index == 0
    y = r0 + m.simulate(pl.u - u_ss + load_scenario(-4.0).load[:pl.u.size])
    np.testing.assert_allclose(y[200:], r0, atol=BAND * abs(m.dc_gain() * 4.0))
    with pytest.raises(InfeasibleError):
        physical_limit(m, load_scenario(-(24.0 - u_ss) - 1.0), BAND)  # needs 1 V above the drive's top


# ------------------------------------------------------------------ proofs are checked
def test_dual_bound_is_a_valid_lower_bound_and_proves_nothing_at_a_feasible_index():
    m = resonant_stage()
    sc = sampled_step(20.0, 0.1, 2e-4, -2.0, 2.0)
    pl = physical_limit(m, sc, BAND)
    lp = SettlingLP(m, sc, BAND, 400)
    rng = np.random.default_rng(1)
    rows = lp.rows(pl.settling_index)
    for _ in range(20):  # any weights: a feasible index is never proven infeasible
        assert lp.dual_bound(rng.normal(size=rows.shape[0]), rows) <= 0
    v = lp.decide(pl.settling_index - 1)
    assert v.status == "infeasible" and v.excess > 0
    # the proven excess is below the true min-max excess (an independent dense LP over u and t)
    K, N = pl.settling_index - 1, 400
    T = toeplitz_rows(m, N, K) / (BAND * 20)
    e0 = np.full(N - K, 1 / BAND)
    A = np.block([[T, -np.ones((N - K, 1))], [-T, -np.ones((N - K, 1))]])
    res = linprog(np.r_[np.zeros(N), 1.0], A_ub=A, b_ub=np.r_[1 + e0, 1 - e0], bounds=[(-2, 2)] * N + [(-1, None)],
                  method="highs-ds")
    assert res.status == 0 and v.excess <= res.fun + 1e-9 and v.excess == pytest.approx(res.fun, rel=1e-4)


@pytest.fixture
def _unsolved(monkeypatch):
    """HiGHS returns a solve error on every LP."""
    class Failed:
        status, message, x = 4, "Solve error (simulated)", None

    monkeypatch.setattr(SettlingLP, "_lp", lambda self, K, *_args: (Failed(), self.rows(K)))


@pytest.mark.usefixtures("_unsolved")
def test_an_unsolved_lp_is_no_certificate_never_a_crash():
    m = resonant_stage()
    sc = sampled_step(20.0, 0.1, 2e-4, -2.0, 2.0)
    pl = physical_limit(m, sc, BAND)
    assert not pl.certified and not pl.exact and pl.describe().startswith("no certificate (")
    assert "status 4" in pl.describe()
    assert settling_possible(m, sc, BAND, 30) is None
    values, notes = limit_report(m, [sc], BAND)
    assert values == {} and notes["step"].startswith("no certificate")


def test_a_gap_left_by_unsolved_lps_is_reported_as_bounds(monkeypatch):
    m = thermal_stage()
    sc = sampled_step(10.0, 300.0, 0.5, 0.0, 24.0)
    exact = physical_limit(m, sc, BAND)
    real = SettlingLP._lp

    class Failed:
        status, message, x = 1, "Iteration limit reached (simulated)", None

    def flaky(self, K, method, max_iter, presolve=True):
        return (Failed(), self.rows(K)) if abs(K - exact.settling_index) <= 2 else real(self, K, method, max_iter, presolve)

    monkeypatch.setattr(SettlingLP, "_lp", flaky)
    pl = physical_limit(m, sc, BAND)
    assert pl.certified and not pl.exact
    assert pl.settling_index <= exact.settling_index <= pl.reached_index  # a true bracket
    assert pl.describe().startswith("at least ") and "not solved" in pl.describe()


@pytest.mark.usefixtures("_unsolved")
def test_tune_keeps_its_verified_design_when_the_limit_lp_fails():
    """tune --limit with an LP that does not solve: the design stays, the limit says why
    there is no certificate, and no OPTIMAL claim is made."""
    res = ea.tune("paper", structure="pi", n_sobol=8, n_random=0, max_solves=1, with_limit=True)
    assert res.success and res.optimality == ""
    assert res.physical_limit == {}
    assert set(res.physical_limit_notes) == {sc["name"] for sc in res.problem["scenarios"]}
    assert all(n.startswith("no certificate") for n in res.physical_limit_notes.values())
    text = res.summary()
    assert "no certificate" in text and "OPTIMAL" not in text and "inf" not in text.split("physical limit")[1]


@pytest.mark.usefixtures("_unsolved")
def test_tradeoff_limit_without_certificate_is_a_note_not_inf():
    from eapopt.sweeps.tradeoff_curve import _physical_limit
    from eapopt.tuning.tuning_problem import make_tuning_problem

    value, note = _physical_limit(make_tuning_problem(ea.load_problem("paper")))
    assert value is None and "no certificate" in note


def test_max_lps_bounds_the_bisection():
    assert limits.MAX_LPS >= 2 * math.ceil(math.log2(limits.LP_HORIZON))
