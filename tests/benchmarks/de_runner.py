"""The differential-evolution (DE) reference of the tuning benchmarks: one runner for all of them.

DE is scipy.optimize.differential_evolution over the log of each gain's range (a linear box
of gains spanning decades leaves DE's uniform population almost all infeasible), on the
exact objective of eapopt's verification with an exact-constraint penalty
(:func:`eapopt.tuning.screen.penalised_objective`: feasible designs first, the constraints'
tolerances scaled by ``tol_scale``), tol 0 and atol -1 so that it runs every generation;
its optimum is verified like eapopt's result (``simulate`` and ``margins`` on the real plant).

On an open-loop unstable plant the designs that stabilise the loop are a thin set that DE's
uniform initial population misses altogether (every member infeasible, and the penalty
gives no direction); with ``settings["init"] == "stabilising"`` the initial population is
drawn from scrambled-Sobol points of DE's box that pass the necessary stability and margin
conditions (:func:`eapopt.tuning.screen.frequency_prefilter`, a test of the problem's
constraints, not a search), topped up with uniform points.
"""

from __future__ import annotations

import math
import time

import numpy as np


def log_map(tp, floor: float):
    """DE's coordinates (each free variable's log over [max(lo, floor hi), hi], or its linear
    range where lo > 0 already spans less than a decade) -> eapopt's scaled vector."""
    lo, hi = tp.lo_hi()
    a = np.maximum(lo, floor * hi)
    use_log = (a > 0) & (hi / np.maximum(a, 1e-300) > 10.0)

    def to_xs(z):
        z = np.asarray(z, float)
        v = np.where(use_log, a * (hi / np.where(a > 0, a, 1.0)) ** z, lo + (hi - lo) * z)
        return np.clip((v - lo) / (hi - lo), 0.0, 1.0)

    return to_xs


def stabilising_population(tp, to_xs, size: int, seed: int, n_draw: int = 1 << 14) -> tuple[np.ndarray, int]:
    """``size`` points of DE's unit box: those of ``n_draw`` scrambled-Sobol points that pass
    :func:`eapopt.tuning.screen.frequency_prefilter` first, then uniform ones; and how many passed."""
    from scipy.stats import qmc

    from eapopt.tuning.screen import frequency_prefilter
    from eapopt.tuning.tuning_problem import VARIABLES

    n = len(tp.free)
    Z = qmc.Sobol(n, scramble=True, seed=seed).random(n_draw)
    G = np.array([[tp.gains(to_xs(z))[k] for k in VARIABLES] for z in Z])
    good = Z[frequency_prefilter(tp, G)][:size]
    rest = np.random.default_rng(seed).random((max(size - len(good), 0), n))
    return np.vstack([good, rest]), len(good)


def de_optimum(tp, seed: int, settings: dict) -> dict:
    """One DE run on tuning problem ``tp`` -> its record.

    Parameters
    ----------
    tp : TuningProblem
        The problem (its structure already chosen).
    seed : int
        DE's seed.
    settings : dict
        ``popsize``, ``maxiter``, ``polish``, ``log_floor``, ``tol_scale`` (the DE_SETTINGS of a benchmark),
        optionally ``init`` (``"stabilising"``: the module docstring).

    Returns
    -------
    dict
        ``value`` (inf unless verified), ``feasible``, ``gains``, ``wall_s``, ``cpu_s``, ``nfev``,
        ``generations``, ``n_init_stabilising`` (the initial members that passed the conditions).
    """
    from scipy.optimize import differential_evolution

    from eapopt.tuning.screen import penalised_objective
    from eapopt.tuning.search import Candidate

    t0, c0 = time.perf_counter(), time.process_time()
    f = penalised_objective(tp, bounded=True, tol_scale=settings["tol_scale"])
    to_xs = log_map(tp, settings["log_floor"])
    n = len(tp.free)
    init, n_good = stabilising_population(tp, to_xs, settings["popsize"] * n, seed) \
        if settings.get("init") == "stabilising" else ("latinhypercube", None)
    res = differential_evolution(lambda z: f(to_xs(z)), [(0.0, 1.0)] * n, seed=seed, init=init,
                                 popsize=settings["popsize"], maxiter=settings["maxiter"], tol=0.0, atol=-1.0,
                                 polish=settings["polish"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    c = Candidate(tp.real(), tp.real_design(tp.design(to_xs(res.x))))
    return {"value": c.value if c.feasible else math.inf, "feasible": c.feasible,
            "gains": {k: getattr(c.pid, k) for k in ("Kp", "Ki", "Kd", "Ka", "Tf")}, "wall_s": wall, "cpu_s": cpu,
            "nfev": int(res.nfev), "generations": int(res.nit)} | (
                {} if n_good is None else {"n_init_stabilising": n_good})
