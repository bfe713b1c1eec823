"""Grid cuts in the NLP refinement: a solution rejected only because its Ms peak (between
two points of the NLP's frequency grid) exceeds the limit adds grid points at the peak, and
the start is solved again (eapopt.tuning.search.grid_cuts)."""

from __future__ import annotations

import math
import time

import control as ct
import numpy as np
import pytest

from eapopt.loop.stability_margins import margins
from eapopt.models.polynomial import PolynomialModel, save_model
from eapopt.problem.problem_file import problem_from_dict
from eapopt.tuning import make_tuning_problem
from eapopt.tuning.nlp_store import SearchNLPs


def _lag_resonance(tmp_path, gain: float, f_hz: float, zeta: float, Ts: float):
    """``gain w^2 / ((s + 1)(s^2 + 2 zeta w s + w^2))`` (a lag with a light resonance above
    crossover) by zero-order hold, with an Ms limit, a delay margin and a sensor noise (the
    default drive-noise limit applies), tuned for the IAE after a load step."""
    w = 2 * math.pi * f_hz
    gd = ct.c2d(ct.tf([gain * w * w], np.polymul([1.0, 1.0], [1.0, 2 * zeta * w, w * w])), Ts, "zoh")
    den = np.atleast_1d(np.squeeze(gd.den[0][0])).astype(float)
    num = np.atleast_1d(np.squeeze(gd.num[0][0])).astype(float) / den[0]
    den = den / den[0]
    m = PolynomialModel("arx", Ts, A=tuple(den), B=tuple(num), nk=len(den) - len(num), noise_variance=1e-6,
                        name="lag-resonance")
    path = tmp_path / "lag-resonance.json"
    save_model(m, path)
    kp = 4.0 / (0.01 * 1.5)
    d = {"name": "lag-resonance", "plant": {"path": str(path), "noise_std": 1e-3}, "controller": {"Ts": Ts, "u_min": -2.0, "u_max": 2.0},
         "constraints": {"pm_deg": 50.0, "ms_max": 1.7, "delay_margin_samples": 1},
         "bounds": {"Kp": [0.0, kp / gain], "Ki": [0.0, kp / gain / Ts], "Kd": [0.0, 10.0 * kp / gain * Ts],
                    "Ka": [0.0, 4.0 / Ts]},
         "tuning": {"objective": "iae-load", "scenarios": ["load"]},
         "scenarios": [{"name": "load", "kind": "load", "load": 0.5, "setpoint": 1.5, "t_load_s": 1.2,
                        "duration_s": 12.0}]}
    return problem_from_dict(d, where="lag-resonance")


#: (plant gain, resonance Hz, damping ratio, Ts) of two plants of the class, and the PI design
#: ``tune(structure="pi")`` ends at on each (a start of the PIDF refinement whose Ms is at its limit).
CASES = [((2.0, 3.1831, 0.1, 0.01), {"Kp": 0.8076, "Ki": 3.4215, "Ka": 0.1889}),
         ((1.0, 5.0, 0.08, 0.005), {"Kp": 2.0463, "Ki": 9.7865, "Ka": 39.545})]

SEARCH = {"time_budget_s": math.inf, "max_solves": 16, "nlp_solver": "slsqp", "nlp_max_iter": None}


def _pi_start(tp, screen, gains):
    from eapopt.tuning.screen import FAST_GRID
    from eapopt.tuning.search import Candidate

    return Candidate(tp, tp.design(gains=gains | {"Kd": 0.0, "Tf": 0.0}), FAST_GRID, screen)


def test_grid_cuts_cluster_at_the_verified_ms_peak(tmp_path):
    """An infeasible design's cuts are at its Ms peak (a dense evaluation of |S| on the unit
    circle finds the same frequency), with the cluster around it; a feasible design has none."""
    from eapopt.tuning.search import CUT_OFFSETS, Candidate, grid_cuts

    (case, gains) = CASES[0]
    tp = make_tuning_problem(_lag_resonance(tmp_path, *case), structure="pidf")
    ok = Candidate(tp, tp.design(gains=gains | {"Kd": 0.0, "Tf": 0.0}))
    assert ok.feasible and grid_cuts(tp, ok) == []
    hot = Candidate(tp, tp.design(gains=gains | {"Kp": 1.3 * gains["Kp"], "Kd": 0.0, "Tf": 0.0}))
    assert any(c.key == "ms" and not c.ok for c in hot.checks)
    cuts = grid_cuts(tp, hot)
    assert len(cuts) == len(CUT_OFFSETS)
    th = np.linspace(1e-4, math.pi - 1e-4, 200001)
    z = np.exp(1j * th)
    nc, dc = hot.pid.tf_num_den()
    nump, denp = tp.plants[0].tf_num_den()
    L = np.polyval(nc, z) * np.polyval(nump, z) / (np.polyval(dc, z) * np.polyval(denp, z))
    th_peak = th[np.argmax(np.abs(1.0 / (1.0 + L)))]
    assert cuts[0] == pytest.approx(th_peak, rel=2e-3)
    assert margins(tp.plants[0], hot.pid).ms > 1.7
    assert sorted(cuts) == pytest.approx(sorted(cuts[0] * (1 + d) for d in CUT_OFFSETS))


@pytest.mark.parametrize("case,gains", [CASES[0], pytest.param(*CASES[1], marks=pytest.mark.slow)])
def test_pidf_refinement_passes_an_ms_peak_between_grid_points(tmp_path, case, gains):
    """From the PI optimum, the PIDF NLP's solution violates Ms between grid points; with the
    cut the refinement ends at a verified PIDF design at least 2 % better (without cuts it
    stays at the start)."""
    from eapopt.tuning.screen import Screen
    from eapopt.tuning.search import Candidate, _refine

    tp = make_tuning_problem(_lag_resonance(tmp_path, *case), structure="pidf")
    screen = Screen(tp)
    c0 = _pi_start(tp, screen, gains)
    assert c0.feasible
    assert margins(tp.plants[0], c0.pid).ms == pytest.approx(1.7, rel=1e-2)  # the start is on the Ms limit

    class Start:
        label, gains = "pi optimum", {}

    cur, record, _info = _refine(tp, screen, c0, Start, SearchNLPs(), SEARCH, time.perf_counter(), False)
    final = Candidate(tp, cur.pid)
    assert final.feasible
    assert final.value < 0.98 * c0.value
    assert cur.pid.Kd > 0 and cur.pid.Tf > 0
    assert margins(tp.plants[0], cur.pid).ms <= 1.7 * (1 + 1e-6)
