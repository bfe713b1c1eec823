"""The eq. (4) law, its transfer function and its variants."""

import math

import control as ct
import numpy as np
import pytest

from eapopt.errors import DesignError
from eapopt.loop.pid import PID, ControllerState, law_coefficients, load_design, pid_step, save_design

TS = 0.004


def test_tf_is_eq4_exactly():
    Kp, Ki, Kd = 0.64894, 11.68817, 3e-5
    num, den = PID(Kp, Ki, Kd, Ts=TS).tf_num_den()
    # eq. (4) as printed in the paper
    expect = [Kp + 2 * Kd / TS, Ki * TS - 4 * Kd / TS, -Kp + Ki * TS + 2 * Kd / TS]
    np.testing.assert_allclose(num, expect, rtol=1e-14)
    np.testing.assert_allclose(den, [1.0, 0.0, -1.0], atol=1e-15)


def test_tf_matches_sum_of_terms_with_filter():
    pid = PID(1.3, 7.0, 0.02, Ts=TS, Tf=0.01)
    z = ct.tf([1, 0], [1], TS)
    alpha = (2 * 0.01 - TS) / (2 * 0.01 + TS)
    C = 1.3 + 7.0 * TS / (z - 1) + 2 * 0.02 / (2 * 0.01 + TS) * (z - 1) / (z - alpha)
    w = np.linspace(0.1, 700, 50)
    np.testing.assert_allclose(pid.to_tf()(np.exp(1j * w * TS)), C(np.exp(1j * w * TS)), rtol=1e-12)


def test_filter_tends_to_eq4():
    a = law_coefficients(PID(1, 1, 1e-3, Ts=TS, Tf=0.0))
    assert a.alpha == -1.0 and a.beta == pytest.approx(2e-3 / TS)


def test_step_matches_difference_equation_without_feedthrough():
    """With b0 = 0 and no saturation the step is eq. (4)'s recursion sample by sample."""
    pid = PID(0.7, 9.0, 2e-4, Ka=0.0, Ts=TS)
    co = law_coefficients(pid)
    rng = np.random.default_rng(0)
    e = rng.standard_normal(50)
    st = ControllerState(0.0, 0.0, 0.0)
    I = D = e_prev = 0.0
    for k in range(50):
        u, usat, ym, st = pid_step(co, st, e[k], 0.0, 0.0, -math.inf, math.inf)
        D = -D + 2 * pid.Kd / TS * (e[k] - e_prev)
        u_ref = pid.Kp * e[k] + I + D
        I += TS * pid.Ki * e[k]
        e_prev = e[k]
        assert u == pytest.approx(u_ref, rel=1e-12, abs=1e-12)


def test_algebraic_loop_solution_is_consistent():
    """u = Kp e + I + D with e = r - (yf + b0 usat) holds exactly, saturated or not."""
    pid = PID(2.0, 5.0, 1e-3, Ka=30.0, Ts=TS, u_min=-1.0, u_max=1.0)
    co = law_coefficients(pid)
    st = ControllerState(0.3, -0.1, 0.05)
    for r in (0.0, 0.2, 3.0, -4.0):
        u, usat, ym, new = pid_step(co, st, r, 0.1, 0.5, -1.0, 1.0)
        e = r - ym
        d_new = co.alpha * st.deriv + co.beta * (r - ym - st.ed_prev)
        assert u == pytest.approx(co.kp * e + st.integ + d_new, abs=1e-13)
        assert usat == pytest.approx(min(max(u, -1.0), 1.0), abs=1e-13)
        assert ym == pytest.approx(0.1 + 0.5 * usat, abs=1e-15)
        assert new.integ == pytest.approx(st.integ + TS * (5.0 * e + 30.0 * (usat - u)), abs=1e-13)


def test_clamping_stops_integration_when_pushing_further():
    pid = PID(1.0, 10.0, 0.0, Ts=TS, u_min=-1, u_max=1, antiwindup="clamping")
    co = law_coefficients(pid)
    _, _, _, new = pid_step(co, ControllerState(0.0, 0, 0), 5.0, 0.0, 0.0, -1, 1, "clamping")
    assert new.integ == 0.0  # saturated high and e > 0
    _, _, _, new = pid_step(co, ControllerState(0.0, 0, 0), 0.5, 0.0, 0.0, -1, 1, "clamping")
    assert new.integ == pytest.approx(TS * 10 * 0.5)


@pytest.mark.parametrize("kw, msg", [
    (dict(u_min=1, u_max=1), "u_min"),
    (dict(Ts=0), "Ts"),
    (dict(antiwindup="magic"), "anti-windup"),
    (dict(law="pid2"), "control law"),
    (dict(Ka=-1), "Ka"),
    (dict(Tf=-0.1), "Tf"),
])
def test_bad_pid(kw, msg):
    base = dict(Kp=1.0, Ki=1.0, Kd=0.0, Ts=TS)
    base.update(kw)
    with pytest.raises(DesignError, match=msg):
        PID(**base)


def test_design_json_round_trip(tmp_path):
    pid = PID(0.5, 9.0, 2e-5, Ka=50, Ts=TS, u_min=-7, u_max=7, method="paper", name="x")
    p = save_design(pid, tmp_path / "d.json", margins={"phase_margin_deg": 60.0})
    assert load_design(p) == pid


def test_design_json_bad(tmp_path):
    f = tmp_path / "bad.json"
    f.write_text('{"kind": "eapopt.design", "Ts": 0.004, "Kp": 1, "Ki": 1}')
    with pytest.raises(DesignError, match="missing field"):
        load_design(f)
    f.write_text('{"kind": "eapopt.design", "Ts": 0.004, "Kp": 1, "Ki": 1, "Kd": 0, "Kx": 3}')
    with pytest.raises(DesignError, match="unknown field"):
        load_design(f)
    f.write_text('{"kind": "eapopt.model"}')
    with pytest.raises(DesignError, match="not an eapopt design"):
        load_design(f)
