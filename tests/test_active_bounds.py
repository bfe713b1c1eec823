"""Which gains a design reports "on a bound": relative to the bound's own value, not the range."""

from __future__ import annotations

import pytest

from eapopt.problem.problem_file import default_problem_path, load_problem
from eapopt.tuning import make_tuning_problem
from eapopt.tuning.tuning_problem import BOUND_RTOL, ZERO_BOUND_FRACTION


@pytest.fixture(scope="module")
def wide():
    """The paper problem with a Kp range of five decades and a Ki bound away from 0."""
    return make_tuning_problem(load_problem(default_problem_path("paper")),
                               bounds={"Kp": (0.0, 120000.0), "Ki": (2.0, 40.0), "Kd": (0.0, 0.05)})


def _sides(tp, **gains):
    return tp.active_bounds(tp.base.replace(**({"Kp": 1.0, "Ki": 10.0, "Kd": 0.01, "Ka": 50.0} | gains)))


def test_a_gain_decades_inside_a_wide_range_is_not_on_its_bound(wide):
    assert "Kp" not in _sides(wide, Kp=2.22)
    assert "Kp" not in _sides(wide, Kp=1e-3)


@pytest.mark.parametrize("kp", [0.0, 0.5 * ZERO_BOUND_FRACTION * 120000.0])
def test_a_gain_at_a_zero_bound_is_on_it(wide, kp):
    assert _sides(wide, Kp=kp)["Kp"] == "lower"
    assert "Kp" not in _sides(wide, Kp=2 * ZERO_BOUND_FRACTION * 120000.0 + kp)


def test_a_non_zero_bound_is_judged_against_its_own_value(wide):
    assert _sides(wide, Ki=2.0 * (1 + 0.5 * BOUND_RTOL))["Ki"] == "lower"
    assert "Ki" not in _sides(wide, Ki=2.0 * (1 + 2 * BOUND_RTOL))
    assert _sides(wide, Ki=40.0 * (1 - 0.5 * BOUND_RTOL))["Ki"] == "upper"
    assert "Ki" not in _sides(wide, Ki=40.0 * (1 - 2 * BOUND_RTOL))
    assert _sides(wide, Kp=120000.0 * (1 - 0.5 * BOUND_RTOL))["Kp"] == "upper"
    assert "Kp" not in _sides(wide, Kp=120000.0 * (1 - 2 * BOUND_RTOL))
