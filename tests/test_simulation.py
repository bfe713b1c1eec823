"""The closed-loop simulator against python-control and analytic facts."""

import control as ct
import numpy as np
import pytest

import eapopt as ea
from eapopt.errors import DesignError
from eapopt.loop.pid import PID
from eapopt.loop.simulation import simulate
from eapopt.models.polynomial import PolynomialModel

PAPER = dict(Kp=0.648939862745625, Ki=11.688168627187508, Kd=2.6620274508749972e-05, Ts=0.004)


def _linear(model, pid, r):
    T = ct.feedback(pid.to_tf() * model.to_tf(), 1)
    return ct.forced_response(T, U=r).outputs


@pytest.mark.parametrize("r_kind", ["step", "random"])
def test_unsaturated_equals_python_control(r_kind):
    m = ea.paper_model()
    pid = PID(**PAPER)
    n = 5000
    r = np.full(n, 0.8) if r_kind == "step" else np.random.default_rng(3).standard_normal(n).cumsum() * 1e-3
    s = simulate(m, pid, r)
    np.testing.assert_allclose(s.y, _linear(m, pid, r), atol=1e-10)
    # u from the controller's own transfer function applied to the error
    u = ct.forced_response(pid.to_tf(), U=r - s.y).outputs
    np.testing.assert_allclose(s.u, u, atol=1e-9)


def test_strictly_proper_plant_with_filter_equals_python_control():
    m = PolynomialModel("armax", 0.01, A=[1, -1.6, 0.7], B=[0.5, 0.3], C=[1], nk=1)
    pid = PID(0.8, 2.0, 0.01, Ts=0.01, Tf=0.02, b=1.0, c=1.0)
    r = np.r_[np.zeros(10), np.ones(400)]
    s = simulate(m, pid, r)
    np.testing.assert_allclose(s.y, _linear(m, pid, r), atol=1e-10)


def test_saturation_respected_and_steady_state_reached():
    m = ea.paper_model()
    pid = PID(**PAPER, Ka=50, u_min=-7, u_max=7)
    s = simulate(m, pid, np.full(10000, 0.8))
    assert np.all(np.abs(s.usat) <= 7 + 1e-12)
    assert s.saturated
    assert s.y[-1] == pytest.approx(0.8, abs=1e-6)
    assert s.usat[-1] == pytest.approx(0.8 / m.dc_gain(), rel=1e-5)  # 6.22 V


def test_anti_windup_reduces_overshoot_on_saturated_step():
    m = ea.paper_model()
    r = np.full(5000, 0.8)
    sat = simulate(m, PID(**PAPER, Ka=0, u_min=-7, u_max=7), r)
    aw = simulate(m, PID(**PAPER, Ka=50, u_min=-7, u_max=7), r)
    os_sat = 100 * (sat.y.max() - 0.8) / 0.8
    os_aw = 100 * (aw.y.max() - 0.8) / 0.8
    assert os_aw < 0.6 * os_sat


def test_delay_shifts_input():
    m = PolynomialModel("armax", 0.01, A=[1, -0.9], B=[0.1], nk=1)
    pid = PID(0.0, 0.0, 0.0, Ts=0.01)  # u = 0: y = 0 regardless of delay
    s = simulate(m, pid, np.ones(20), delay_samples=2)
    assert np.all(s.y == 0)
    # open-loop-like check: a pure proportional controller with a delay equals python-control
    pid = PID(0.5, 0.0, 0.0, Ts=0.01)
    s = simulate(m, pid, np.ones(200), delay_samples=2)
    z = ct.tf([1, 0], [1], 0.01)
    T = ct.feedback(pid.to_tf() * z**-2 * m.to_tf(), 1)
    np.testing.assert_allclose(s.y, ct.forced_response(T, U=np.ones(200)).outputs, atol=1e-12)


def test_noise_is_seen_only_by_controller_and_disturbance_is_in_y():
    m = ea.paper_model()
    pid = PID(**PAPER)
    n = 200
    noise = np.random.default_rng(1).normal(0, 0.01, n)
    s = simulate(m, pid, np.zeros(n), noise=noise)
    np.testing.assert_allclose(s.ym - s.y, noise, atol=1e-14)
    d = np.full(n, 0.1)
    s = simulate(m, pid, np.zeros(n), disturbance=d)
    np.testing.assert_allclose(s.ym, s.y, atol=1e-15)


def test_bad_inputs():
    m = ea.paper_model()
    with pytest.raises(DesignError, match="Ts mismatch"):
        simulate(m, PID(1, 1, 0, Ts=0.01), np.ones(10))
    with pytest.raises(DesignError, match="noise has"):
        simulate(m, PID(**PAPER), np.ones(10), noise=np.ones(3))
    with pytest.raises(DesignError, match="ill-posed"):
        simulate(m, PID(-100.0, 0, 0, Ts=0.004), np.ones(10))
    with pytest.raises(DesignError, match="NaN"):
        simulate(m, PID(**PAPER), np.array([0, np.nan, 1.0]))
