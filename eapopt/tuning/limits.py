"""The physical limit: the best settling time ANY input within the drive limits reaches.

For a scenario with reference ``r`` and steps ``(k0_j, k1_j, s_j)`` on the model
``y = G(q) u`` (from rest), the smallest settling index ``K`` such that the linear
program

    find u_0..u_{N-1}
    s.t.  u_min <= u_k <= u_max,
          x_{k+1} = A x_k + B u_k,  y_k = C x_k + D u_k,  x_0 = 0,
          |y_k - r_k| <= band |s_j|   for k0_j + K <= k < k1_j, every step j,

is feasible; found by bisection on ``K`` (feasibility is monotone in ``K``), each LP
solved with cvxpy (HiGHS, or CLARABEL).  No controller can beat it: it is a lower
bound for every design's settling time on that model.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleError, TuningError

__all__ = ["PhysicalLimit", "physical_limit", "physical_limits", "settling_possible"]


@dataclass(frozen=True)
class PhysicalLimit:
    scenario: str
    settling_time_s: float
    settling_index: int
    u: np.ndarray
    y: np.ndarray
    lps: int
    time_s: float

    def to_dict(self):
        return {"scenario": self.scenario, "settling_time_s": self.settling_time_s,
                "settling_index": self.settling_index, "lps": self.lps, "time_s": self.time_s}


def _banded(coeffs, N):
    import scipy.sparse as sp

    diags = [np.full(N - i, c) for i, c in enumerate(coeffs) if i < N]
    return sp.diags(diags, [-i for i in range(len(diags))], shape=(N, N), format="csr")


#: LP horizon cap for one-step scenarios (samples): a shorter horizon drops constraints,
#: so the LP stays a valid lower bound.
LP_HORIZON = 2000


def physical_limit(model, sc, band: float = 0.02, *, solver: str | None = None,
                   horizon: int | None = LP_HORIZON) -> PhysicalLimit:
    """Bisection on the settling index of the LP above for one scenario (``ScenarioData``).

    The plant enters as its difference equation ``sum_i den_i y_{k-i} = sum_i num_i u_{k-i}``
    (zero initial conditions; banded, well conditioned).  ``horizon`` truncates a one-step
    scenario (fewer constraints: still a lower bound).
    """
    import cvxpy as cp

    t0 = time.perf_counter()
    num, den = model.tf_num_den()
    num, den = num / den[0], den / den[0]
    N = sc.n
    if horizon is not None and len(sc.steps) == 1:
        N = min(N, max(int(horizon), sc.steps[0][0] + 2))
    r = np.asarray(sc.r[:N], float)
    u = cp.Variable(N)
    y = cp.Variable(N)
    mask = cp.Parameter(N, nonneg=True)
    tol = np.zeros(N)
    steps = [(k0, min(k1, N), s) for k0, k1, s in sc.steps if k0 < N]
    for k0, k1, s in steps:
        tol[k0:k1] = band * abs(s)
    cons = [_banded(den, N) @ y == _banded(num, N) @ u, u >= sc.u_min, u <= sc.u_max,
            cp.multiply(mask, cp.abs(y - r)) <= tol]
    prob = cp.Problem(cp.Minimize(0), cons)
    solvers = [solver] if solver else [s for s in ("CLARABEL", "HIGHS", "SCS") if s in cp.installed_solvers()]

    def feasible(K: int):
        """True / False only on a solver's certificate; anything else is an error, not "infeasible".

        A false "infeasible" would raise the bisection's answer above the true limit, and
        the limit must stay a lower bound.
        """
        m = np.zeros(N)
        for k0, k1, _ in steps:
            m[min(k0 + K, k1):k1] = 1.0
        mask.value = m
        statuses = []
        for sv in solvers:
            try:
                prob.solve(solver=sv)
            except (cp.error.SolverError, ValueError) as exc:
                statuses.append(f"{sv}: {type(exc).__name__}")
                continue
            statuses.append(f"{sv}: {prob.status}")
            if prob.status in ("optimal", "optimal_inaccurate"):
                return True
            if prob.status == "infeasible":
                return False
        raise TuningError(f"scenario {sc.name!r}: the physical-limit LP at settling index {K} was not solved "
                          f"to a certificate ({'; '.join(statuses) or 'no LP solver installed'})")

    lps = 0
    seg_len = min(k1 - k0 for k0, k1, _ in steps)
    hi = seg_len - 1
    lps += 1
    if not feasible(hi):
        raise InfeasibleError(f"scenario {sc.name!r}: no input within [{sc.u_min:g}, {sc.u_max:g}] V "
                              f"holds the output within the {band:g} band at the end of the segment")
    best_u, best_y = np.array(u.value), np.asarray(y.value)
    lo = -1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lps += 1
        if feasible(mid):
            hi, best_u, best_y = mid, np.array(u.value), np.asarray(y.value)
        else:
            lo = mid
    Ts = float(sc.t[1] - sc.t[0])
    return PhysicalLimit(sc.name, hi * Ts, hi, best_u, best_y, lps, time.perf_counter() - t0)


def settling_possible(model, sc, band: float, K: int, *, tail: int = 500,
                      max_iter: int = 50) -> bool | None:
    """Can ANY input within the drive limits hold every step of ``sc`` within the band
    from ``K`` samples after it on?  The LP of this module's docstring at one ``K``.

    A one-step scenario is cut ``tail`` samples after ``k0 + K`` (fewer constraints, so an
    infeasible cut LP proves the full one infeasible).  Solved with HiGHS's interior
    point method through ``scipy.optimize.linprog`` (the outputs bounded by the band are
    simple bounds; the plant is the banded equality of :func:`physical_limit`): no cvxpy
    import, 20-100 ms, which :func:`eapopt.tuning.tune` spends to certify a start as
    optimal before it builds any NLP.  Bounded by an iteration count (12-16 are needed
    here), not by time, so that the answer does not depend on the machine's load.

    Returns
    -------
    bool or None
        False only on HiGHS's certificate of infeasibility (no design of any kind settles
        by ``K``); True when a feasible input was found; None when neither was reached
        within ``max_iter`` interior-point iterations.
    """
    import scipy.sparse as sp
    from scipy.optimize import linprog

    if K < 0:
        return False
    num, den = model.tf_num_den()
    num, den = num / den[0], den / den[0]
    N = sc.n
    if len(sc.steps) == 1:
        N = min(N, sc.steps[0][0] + int(K) + int(tail))
    r = np.asarray(sc.r[:N], float)
    lo_y, hi_y = np.full(N, -np.inf), np.full(N, np.inf)
    for k0, k1, s in sc.steps:
        k1 = min(k1, N)
        seg = slice(min(k0 + int(K), k1), k1)
        lo_y[seg], hi_y[seg] = r[seg] - band * abs(s), r[seg] + band * abs(s)
    A = sp.hstack([_banded(den, N), -_banded(num, N)], format="csr")
    bounds = np.c_[np.r_[lo_y, np.full(N, sc.u_min)], np.r_[hi_y, np.full(N, sc.u_max)]]
    res = linprog(np.zeros(2 * N), A_eq=A, b_eq=np.zeros(N), bounds=bounds, method="highs-ipm",
                  options={"maxiter": int(max_iter), "presolve": True})
    if res.status == 0:
        return True
    if res.status == 2:
        return False
    return None


def physical_limits(tp, plant_index: int = 0) -> dict[str, PhysicalLimit]:
    """:func:`physical_limit` of every scenario of a tuning problem on one plant."""
    return {sc.name: physical_limit(tp.plants[plant_index], sc, tp.band) for sc in tp.scenarios}
