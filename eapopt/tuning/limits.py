"""The physical limit: the best settling time ANY input within the drive limits reaches.

For a scenario with reference ``r`` and steps ``(k0_j, k1_j, s_j)`` on the model
``y = G(q) u`` (from rest), the smallest settling index ``K`` such that the linear
program

    find u_0..u_{N-1}, y_0..y_{N-1}
    s.t.  u_min <= u_k <= u_max,
          sum_i den_i y_{k-i} = sum_i num_i u_{k-i}   (the plant, zero initial conditions),
          |y_k - r_k| <= band |s_j|   for k0_j + K <= k < k1_j, every step j,

is feasible.  The LP is built once per scenario and horizon (:class:`SettlingLP`: the
banded plant equality; ``K`` enters only through the simple bounds on ``y``) and solved
by HiGHS's interior-point method through :func:`scipy.optimize.linprog`, bounded by an
iteration count, not by time, so that the answers do not depend on the machine's load.
:func:`settling_possible` asks it at one ``K`` (the optimality certificate of
:func:`eapopt.tuning.tune`); :func:`physical_limit` bisects on ``K`` (feasibility is
monotone in ``K``).  No controller can beat it: it is a lower bound for every design's
settling time on that model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from eapopt.errors import InfeasibleError, TuningError

__all__ = ["PhysicalLimit", "SettlingLP", "physical_limit", "physical_limits", "settling_possible", "settling_lp",
           "segments_of"]

#: LP horizon cap for one-step scenarios in :func:`physical_limit` (samples): a shorter
#: horizon drops constraints, so the LP stays a valid lower bound.
LP_HORIZON = 2000


@dataclass(frozen=True)
class PhysicalLimit:
    """The physical limit of one scenario: settling time and index, the LP's input and
    output there, how many LPs the bisection solved and its wall time."""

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


def segments_of(sc, band: float, model=None) -> list[tuple[int, int, float]]:
    """``(k0, k_end, halfwidth)`` of the measured segments of a sampled scenario: its steps
    (``band |s|``) or, for a load scenario, its load steps (``band |G(1) d|`` on ``model``)."""
    if sc.at_setpoint:
        from eapopt.loop.metrics import load_band_scale

        return [(k0, k1, band * load_band_scale(model, d, k1 - k0)) for k0, k1, d in sc.loads]
    return [(k0, k1, band * abs(s)) for k0, k1, s in sc.steps]


class SettlingLP:
    """The settling LP of this module's docstring for one scenario on one model over its
    first ``N`` samples, built once: decision vector ``[y, u]``, the plant as the banded
    equality ``den(q) y = num(q) u`` (well conditioned), the settling index in the bounds.

    A load scenario (the loop at rest on ``r0`` when the load ``d`` steps in) is posed in
    deviations from that rest, ``y - r0`` and ``u - u_ss`` with ``u_ss = r0 / G(1)``
    (exact for the linear plant): ``den(q) (y - r0) = num(q) (u - u_ss + d)`` from zero
    initial conditions, ``u`` within the drive limits.  ``segments`` overrides the
    measured segments (``(k0, k_end, halfwidth)``, default :func:`segments_of`).
    """

    def __init__(self, model, sc, band: float, N: int, segments=None):
        import scipy.sparse as sp

        num, den = model.tf_num_den()
        num, den = num / den[0], den / den[0]
        self.N, self.band, self.name = int(N), float(band), sc.name
        self.r = np.asarray(sc.r[:N], float)
        segs = segments_of(sc, band, model) if segments is None else segments
        self.segments = [(k0, min(k1, self.N), h) for k0, k1, h in segs if k0 < self.N]
        self.A = sp.hstack([_banded(den, self.N), -_banded(num, self.N)], format="csr")
        self.b = np.zeros(self.N)
        self.u_min, self.u_max, self.y_offset, self.u_offset = sc.u_min, sc.u_max, 0.0, 0.0
        if getattr(sc, "at_setpoint", False):
            r0 = float(sc.r[0])
            u_ss = r0 / float(model.dc_gain())
            self.u_min, self.u_max, self.y_offset, self.u_offset = sc.u_min - u_ss, sc.u_max - u_ss, r0, u_ss
            self.r = self.r - r0
            self.b = _banded(num, self.N) @ np.asarray(sc.load[:N], float)

    def bounds(self, K: int) -> np.ndarray:
        """``(2N, 2)`` bounds of ``[y, u]``: the band on every segment from ``K`` samples after it."""
        N, r = self.N, self.r
        lo_y, hi_y = np.full(N, -np.inf), np.full(N, np.inf)
        for k0, k1, half in self.segments:
            seg = slice(min(k0 + int(K), k1), k1)
            lo_y[seg], hi_y[seg] = r[seg] - half, r[seg] + half
        return np.c_[np.r_[lo_y, np.full(N, self.u_min)], np.r_[hi_y, np.full(N, self.u_max)]]

    def solve(self, K: int, max_iter: int):
        """:func:`scipy.optimize.linprog` (HiGHS interior point, at most ``max_iter`` iterations)
        of the feasibility LP at settling index ``K``; its result (status 0 feasible,
        2 infeasible)."""
        from scipy.optimize import linprog

        N = self.N
        return linprog(np.zeros(2 * N), A_eq=self.A, b_eq=self.b, bounds=self.bounds(K), method="highs-ipm",
                       options={"maxiter": int(max_iter), "presolve": True})


def physical_limit(model, sc, band: float = 0.02, *, horizon: int | None = LP_HORIZON,
                   max_iter: int = 200) -> PhysicalLimit:
    """Bisection on the settling index of the LP above for one scenario (a sampled scenario,
    ``TuningProblem.scenarios``).

    ``horizon`` truncates a one-step scenario (fewer constraints: still a lower bound);
    ``max_iter`` bounds each LP's interior-point iterations.

    Raises
    ------
    InfeasibleError
        Not even the end of the shortest segment can be held within the band.
    TuningError
        An LP ended without a certificate of feasibility or infeasibility (a false
        "infeasible" would raise the answer above the true limit, which must stay a
        lower bound).
    """
    t0 = time.perf_counter()
    N = sc.n
    segs = segments_of(sc, band, model)
    if horizon is not None and len(segs) == 1:
        N = min(N, max(int(horizon), segs[0][0] + 2))
    lp = SettlingLP(model, sc, band, N, segs)
    found = {}

    def feasible(K: int) -> bool:
        res = lp.solve(K, max_iter)
        if res.status == 0:
            found[K] = res.x
            return True
        if res.status == 2:
            return False
        raise TuningError(f"scenario {sc.name!r}: the physical-limit LP at settling index {K} was not solved "
                          f"to a certificate (HiGHS status {res.status}: {res.message})")

    seg_len = min(k1 - k0 for k0, k1, _ in lp.segments)
    hi, lo, lps = seg_len - 1, -1, 1
    if not feasible(hi):
        u_unit = getattr(model, "units", ("", ""))[0]
        raise InfeasibleError(f"scenario {sc.name!r}: no input within [{sc.u_min:g}, {sc.u_max:g}]"
                              f"{' ' + u_unit if u_unit else ''} "
                              f"holds the output within the {band:g} band at the end of the segment")
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lps += 1
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    Ts = float(sc.t[1] - sc.t[0])
    x = found[hi]
    return PhysicalLimit(sc.name, hi * Ts, hi, np.array(x[N:]) + lp.u_offset, np.array(x[:N]) + lp.y_offset,
                         lps, time.perf_counter() - t0)


def settling_possible(model, sc, band: float, K: int, *, tail: int = 500,
                      max_iter: int = 50, segments=None) -> bool | None:
    """Can ANY input within the drive limits hold every step of ``sc`` within the band
    from ``K`` samples after it on?  The LP of this module's docstring at one ``K``.

    A one-step scenario is cut ``tail`` samples after ``k0 + K`` (fewer constraints, so an
    infeasible cut LP proves the full one infeasible).  20-100 ms, which
    :func:`eapopt.tuning.tune` spends to certify a start as optimal before it builds any
    NLP; bounded by an iteration count (12-16 are needed here), not by time.

    Returns
    -------
    bool or None
        False only on HiGHS's certificate of infeasibility (no design of any kind settles
        by ``K``); True when a feasible input was found; None when neither was reached
        within ``max_iter`` interior-point iterations.
    """
    return settling_lp(model, sc, band, K, tail=tail, max_iter=max_iter, segments=segments)[0]


def settling_lp(model, sc, band: float, K: int, *, tail: int = 500, max_iter: int = 50, segments=None
                ) -> tuple[bool | None, np.ndarray | None, np.ndarray | None]:
    """:func:`settling_possible`'s verdict, and when feasible an input and output that settle
    by ``K`` (physical units, over the cut horizon; None otherwise)."""
    if K < 0:
        return False, None, None
    N = sc.n
    segs = segments_of(sc, band, model) if segments is None else list(segments)
    if len(segs) == 1:
        N = min(N, segs[0][0] + int(K) + int(tail))
    lp = SettlingLP(model, sc, band, N, segs)
    res = lp.solve(K, max_iter)
    if res.status == 0:
        x = np.asarray(res.x, float)
        return True, x[N:] + lp.u_offset, x[:N] + lp.y_offset
    if res.status == 2:
        return False, None, None
    return None, None, None


def physical_limits(tp, plant_index: int = 0) -> dict[str, PhysicalLimit]:
    """:func:`physical_limit` of every scenario of a tuning problem on one plant."""
    return {sc.name: physical_limit(tp.plants[plant_index], sc, tp.band) for sc in tp.scenarios}
