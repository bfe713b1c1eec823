"""The physical limit: the best settling time ANY input within the drive limits reaches.

For a scenario with reference ``r`` and measured segments ``(k0_j, k1_j, h_j)`` (a step's
band ``band |s_j|``, a load step's ``band |G(1) d_j|``) on the model ``y = G(q) u`` (from
rest), the physical limit is the smallest settling index ``K`` at which some input within
the drive limits holds every segment within its band from ``K`` samples after its start.
At one ``K`` this is decided by the linear program (:class:`SettlingLP`)

    minimise t   over u_0..u_{N-1}, y_0..y_{N-1}, t
    s.t.  sum_i den_i y_{k-i} = sum_i num_i u_{k-i}      (the plant, zero initial conditions),
          u_min <= u_k <= u_max,
          |y_k - r_k| / h_j <= 1 + t   for k0_j + K <= k < k1_j, every segment j,

which is always feasible and bounded (``t >= -1``), so HiGHS never has to detect
infeasibility.  It is posed in scaled units (input: the drive's half range about its
centre; output: the largest band half-width; each plant row divided by its largest
coefficient), so that a kHz plant in um/A is as well conditioned as the paper's in mm/V.

No answer of the LP solver is taken on trust (:class:`LPVerdict`):

* **feasible** only when the LP's input, clipped into the drive limits and simulated
  exactly (:meth:`eapopt.models.polynomial.PolynomialModel.simulate`), holds every band:
  the simulated input is the witness;
* **infeasible** only when the LP's dual multipliers of the band rows prove it: with
  weights ``v`` (``sum |v| = 1``), every input in the drive limits has
  ``max_k |e_k| >= min_u sum_k v_k e_k(u)``, and that minimum over the box is evaluated
  exactly (the adjoint of the plant by time-reversed filtering); it must exceed 1;
* **unsolved** otherwise (an iteration limit, a solver error, a marginal case), with the
  reason.  HiGHS's dual simplex is tried first (with, then without presolve), then its
  interior-point method.

:func:`settling_possible` asks one ``K`` (the optimality certificate of
:func:`eapopt.tuning.tune`); :func:`physical_limit` bisects on ``K`` (feasibility is
monotone in ``K``), stepping around an unsolved LP, and reports a proven lower bound (and
the index a verified input reaches).  A truncated horizon drops constraints, so every
infeasibility proven on it holds for the whole scenario.  No controller can beat the
limit: it is a lower bound for every design's settling time on that model.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from eapopt.errors import InfeasibleError

__all__ = ["LPVerdict", "PhysicalLimit", "SettlingLP", "limit_report", "physical_limit", "physical_limits",
           "settling_possible", "settling_lp", "segments_of"]

#: LP horizon of one-step scenarios in :func:`physical_limit` (samples): a shorter horizon
#: drops constraints, so every proof stays valid; it is doubled (up to the scenario's) while
#: the limit found lies within :data:`LP_TAIL` samples of its end.
LP_HORIZON = 2000
#: Samples the band must be held after the limit on a cut horizon.
LP_TAIL = 500
#: How far the proven bound must clear the band (a fraction of its half-width) for a
#: witness or a dual bound to count: far above the rounding of the exact simulation.
PROOF_MARGIN = 1e-9
#: The most LPs one :func:`physical_limit` solves (bisection and steps around unsolved ones).
MAX_LPS = 48
#: The HiGHS solves tried in turn until one gives a proof: ``(method, presolve)``.  HiGHS's
#: presolve fails on some lightly damped non-minimum-phase plants, where the plain solve works.
ATTEMPTS = (("highs-ds", True), ("highs-ds", False), ("highs-ipm", False))


@dataclass(frozen=True)
class LPVerdict:
    """The verified answer of the settling LP at one settling index.

    Attributes
    ----------
    K : int
        The settling index asked (samples after each segment's start).
    status : {"feasible", "infeasible", "unsolved"}
        Proven by a simulated witness, proven by a checked dual bound, or neither.
    excess : float
        ``max_k |y_k - r_k| / h_k - 1`` of the witness (``<= 0``) when feasible; the
        proven lower bound of it over every admissible input (``> 0``) when infeasible;
        the LP's own value (or NaN) when unsolved.
    reason : str
        Why the LP is unsolved ("" otherwise).
    u, y : numpy.ndarray or None
        The witness input and its exact output (physical units, over the LP's horizon)
        when feasible.
    """

    K: int
    status: str
    excess: float
    reason: str = ""
    u: np.ndarray | None = None
    y: np.ndarray | None = None

    @property
    def feasible(self) -> bool | None:
        """True (witness), False (proven infeasible) or None (unsolved)."""
        return {"feasible": True, "infeasible": False}.get(self.status)


@dataclass(frozen=True)
class PhysicalLimit:
    """The physical limit of one scenario.

    Attributes
    ----------
    scenario : str
    settling_time_s : float
        Proven: no input within the drive limits settles sooner (``settling_index * Ts``).
    settling_index : int
        The largest settling index proven infeasible, plus one (0: nothing proven).
    reached_index : int or None
        The smallest index at which a verified input settles on the LP's horizon (None when
        none was found); equal to ``settling_index`` when the limit is exact.
    u, y : numpy.ndarray or None
        That input and its output (physical units, over the LP's horizon).
    lps : int
        LPs solved.
    time_s : float
        Wall time.
    note : str
        Why the limit is not exact (an LP that was not solved), "" when it is.
    Ts : float
        The sampling period (s).
    horizon : int
        The LP's horizon (samples; a one-step scenario is cut to :data:`LP_HORIZON`).
    """

    scenario: str
    settling_time_s: float
    settling_index: int
    u: np.ndarray | None
    y: np.ndarray | None
    lps: int
    time_s: float
    reached_index: int | None = None
    note: str = ""
    Ts: float = math.nan
    horizon: int = 0

    @property
    def exact(self) -> bool:
        """True when the proven lower bound is reached by a verified input."""
        return self.reached_index is not None and self.reached_index == self.settling_index

    @property
    def certified(self) -> bool:
        """True when some settling time is proven out of reach (``settling_index > 0``)."""
        return self.settling_index > 0

    @property
    def reached_time_s(self) -> float:
        """``reached_index * Ts`` (inf when no verified input was found)."""
        return math.inf if self.reached_index is None else self.reached_index * self.Ts

    def describe(self) -> str:
        """One line: the limit, or the interval and why, or "no certificate" and why."""
        from eapopt._util.formatting import fmt

        if self.exact:
            return f"{fmt(self.settling_time_s)} s (no input settles sooner; LP proven)"
        if not self.certified:
            return f"no certificate ({self.note})"
        reach = ("" if self.reached_index is None else
                 f"; a verified input settles by {fmt(self.reached_time_s)} s over the LP's {self.horizon} samples")
        return f"at least {fmt(self.settling_time_s)} s{reach} ({self.note})"

    def to_dict(self):
        return {"scenario": self.scenario, "settling_time_s": self.settling_time_s,
                "settling_index": self.settling_index, "reached_index": self.reached_index,
                "exact": self.exact, "note": self.note, "horizon": self.horizon, "lps": self.lps,
                "time_s": self.time_s}


def _banded(coeffs, N):
    import scipy.sparse as sp

    diags = [np.full(N - i, c) for i, c in enumerate(coeffs) if i < N]
    return sp.diags(diags, [-i for i in range(len(diags))], shape=(N, N), format="csr")


def segments_of(sc, band: float, model=None) -> list[tuple[int, int, float]]:
    """``(k0, k_end, halfwidth)`` of the measured segments of a sampled scenario: its steps
    (``band |s|``) or, for a load scenario, its load steps (``band |G(1) d|`` on ``model``)."""
    if sc.at_setpoint:
        from eapopt.loop.metrics import load_band_scale

        return [(k0, k1, band * load_band_scale(model, d, k1 - k0, band)) for k0, k1, d in sc.loads]
    return [(k0, k1, band * abs(s)) for k0, k1, s in sc.steps]


def _steady_input(model, r0: float) -> float:
    """The input holding ``r0`` at steady state: ``r0 / G(1)`` (0 for an integrating plant)."""
    g1 = float(model.dc_gain())
    return 0.0 if not math.isfinite(g1) or r0 == 0 else r0 / g1


class SettlingLP:
    """The settling LP of this module's docstring for one scenario on one model over its
    first ``N`` samples, built once (``K`` enters only through which band rows are kept).

    A load scenario (the loop at rest on ``r0`` when the load ``d`` steps in) is posed in
    deviations from that rest, ``y - r0`` and ``u - u_ss`` with ``u_ss = r0 / G(1)``
    (exact for the linear plant; 0 for an integrator): ``den(q) (y - r0) =
    num(q) (u - u_ss + d)`` from zero initial conditions, ``u`` within the drive limits.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    sc : SampledScenario
        The scenario (``TuningProblem.scenarios``).
    band : float
        The settling band (a fraction).
    N : int
        The horizon (samples).
    segments : list of (k0, k_end, halfwidth), optional
        The measured segments (default :func:`segments_of`).
    """

    def __init__(self, model, sc, band: float, N: int, segments=None):
        import scipy.sparse as sp

        self.model = model
        self.N, self.band, self.name, self.n_scenario = int(N), float(band), sc.name, int(sc.n)
        N = self.N
        self.r = np.asarray(sc.r[:N], float).copy()
        segs = segments_of(sc, band, model) if segments is None else segments
        self.segments = [(int(k0), min(int(k1), N), float(h)) for k0, k1, h in segs if k0 < N]
        self.d = np.zeros(N)
        self.u_min, self.u_max, self.y_offset, self.u_offset = float(sc.u_min), float(sc.u_max), 0.0, 0.0
        if getattr(sc, "at_setpoint", False):
            r0 = float(sc.r[0])
            u_ss = _steady_input(model, r0)
            self.u_min, self.u_max, self.y_offset, self.u_offset = self.u_min - u_ss, self.u_max - u_ss, r0, u_ss
            self.r = self.r - r0
            if sc.load is not None:
                self.d = np.asarray(sc.load[:N], float).copy()
        self.y_free = model.simulate(self.d) if np.any(self.d) else np.zeros(N)
        self.u_c, self.u_s = self._input_scale()
        halves = [h for _k0, _k1, h in self.segments if h > 0]
        self.y_s = max(halves) if halves else 1.0
        num, den = model.plant_polynomials()
        num, den = num / den[0], den / den[0]
        Den = _banded(den, N)
        Num = _banded(num, N) * (self.u_s / self.y_s)
        A = sp.hstack([Den, -Num, sp.csr_matrix((N, 1))], format="csr")
        b = (_banded(num, N) @ (np.full(N, self.u_c) + self.d)) / self.y_s
        scale = 1.0 / np.maximum(abs(A).max(axis=1).toarray().ravel(), 1e-300)
        self.A_eq = sp.diags(scale) @ A
        self.b_eq = scale * b

    def _input_scale(self) -> tuple[float, float]:
        """Centre and half range of the drive (deviation units); an unbounded side is scaled
        by the input a step needs at steady state."""
        lo, hi = self.u_min, self.u_max
        if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
            return 0.5 * (lo + hi), 0.5 * (hi - lo)
        g1 = abs(float(self.model.dc_gain()))
        need = max((abs(float(np.max(np.abs(self.r)))) / g1 if math.isfinite(g1) and g1 > 0 else 0.0), 1.0)
        c = lo + need if math.isfinite(lo) else (hi - need if math.isfinite(hi) else 0.0)
        return c, need

    def rows(self, K: int) -> np.ndarray:
        """The band rows at settling index ``K``: sample index and half-width, ``(m, 2)``."""
        ks, hs = [], []
        for k0, k1, h in self.segments:
            k = np.arange(min(k0 + int(K), k1), k1)
            ks.append(k)
            hs.append(np.full(k.size, h))
        if not ks:
            return np.zeros((0, 2))
        return np.c_[np.concatenate(ks), np.concatenate(hs)]

    def _lp(self, K: int, method: str, max_iter: int, presolve: bool = True):
        """HiGHS on the scaled LP at ``K``: ``(result, band rows)``."""
        import scipy.sparse as sp
        from scipy.optimize import linprog

        N = self.N
        rows = self.rows(K)
        k, h = rows[:, 0].astype(int), rows[:, 1]
        m = k.size
        coef = self.y_s / h
        E = sp.csr_matrix((coef, (np.arange(m), k)), shape=(m, 2 * N + 1))
        T = sp.csr_matrix((np.full(m, -1.0), (np.arange(m), np.full(m, 2 * N))), shape=(m, 2 * N + 1))
        A_ub = sp.vstack([E + T, -E + T], format="csr")
        b_ub = np.r_[1.0 + self.r[k] / h, 1.0 - self.r[k] / h]
        lo_u = (self.u_min - self.u_c) / self.u_s if math.isfinite(self.u_min) else None
        hi_u = (self.u_max - self.u_c) / self.u_s if math.isfinite(self.u_max) else None
        bounds = [(None, None)] * N + [(lo_u, hi_u)] * N + [(-1.0, None)]
        c = np.zeros(2 * N + 1)
        c[-1] = 1.0
        iters = int(max_iter) if method == "highs-ipm" else max(20_000, 20 * (N + m))
        opts = {"presolve": bool(presolve), "maxiter": iters}
        res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=self.A_eq, b_eq=self.b_eq, bounds=bounds, method=method,
                      options=opts)
        return res, rows

    def witness(self, u_dev: np.ndarray, rows: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """``(excess, u, y)`` of an input (deviation units), clipped into the drive limits and
        simulated exactly: ``excess = max |y_k - r_k| / h_k - 1`` over ``rows``."""
        u = np.clip(np.asarray(u_dev, float), self.u_min, self.u_max)
        y = self.model.simulate(u + self.d)
        k, h = rows[:, 0].astype(int), rows[:, 1]
        ex = float(np.max(np.abs(y[k] - self.r[k]) / h)) - 1.0 if k.size else -1.0
        return ex, u + self.u_offset, y + self.y_offset

    def dual_bound(self, v: np.ndarray, rows: np.ndarray) -> float:
        """The proven lower bound of ``max_k |e_k| - 1`` over every admissible input, from band
        weights ``v`` (one per row of ``rows``): ``min_u sum v_k e_k(u) / sum |v_k| - 1``,
        evaluated exactly (the adjoint of the plant by time-reversed filtering)."""
        k, h = rows[:, 0].astype(int), rows[:, 1]
        tot = float(np.sum(np.abs(v)))
        if not (tot > 0 and np.all(np.isfinite(v))):
            return -math.inf
        w = np.zeros(self.N)
        np.add.at(w, k, v / (tot * h))
        c = self.model.simulate(w[::-1])[::-1]
        if not np.all(np.isfinite(c)):
            return -math.inf
        lo, hi = self.u_min, self.u_max
        with np.errstate(invalid="ignore"):
            umin_term = np.where(c > 0, c * lo, np.where(c < 0, c * hi, 0.0))
        if not np.all(np.isfinite(umin_term)):
            return -math.inf  # an unbounded drive reaches any value along c
        const = float(np.dot(w, self.y_free - self.r))
        return float(np.sum(umin_term)) + const - 1.0

    def decide(self, K: int, max_iter: int = 200) -> LPVerdict:
        """The verified verdict at settling index ``K`` (:class:`LPVerdict`): the HiGHS
        solves of :data:`ATTEMPTS` in turn until one gives a proof."""
        if K < 0:
            return LPVerdict(int(K), "infeasible", math.inf)
        rows = self.rows(K)
        if rows.shape[0] == 0:
            ex, u, y = self.witness(np.full(self.N, self.u_c), rows)
            return LPVerdict(int(K), "feasible", ex, u=u, y=y)
        reasons = []
        for method, presolve in ATTEMPTS:
            v = self._verdict(K, rows, method, max_iter, presolve)
            if v.status != "unsolved":
                return v
            reasons.append(v.reason)
        return LPVerdict(int(K), "unsolved", v.excess, "; ".join(reasons))

    def _verdict(self, K: int, rows, method: str, max_iter: int, presolve: bool = True) -> LPVerdict:
        N = self.N
        try:
            res, rows = self._lp(K, method, max_iter, presolve)
        except (ValueError, MemoryError) as exc:
            return LPVerdict(int(K), "unsolved", math.nan, f"{method}: {exc}")
        name = ("interior point" if method == "highs-ipm" else "dual simplex") + ("" if presolve else ", no presolve")
        if res.x is None or res.status not in (0, 1):
            return LPVerdict(int(K), "unsolved", math.nan, f"HiGHS {name} status {res.status}: {res.message}")
        x = np.asarray(res.x, float)
        t = float(x[-1])
        u_dev = self.u_c + self.u_s * x[N:2 * N]
        ex, u, y = self.witness(u_dev, rows)
        if ex <= -PROOF_MARGIN:
            return LPVerdict(int(K), "feasible", ex, u=u, y=y)
        marg = getattr(getattr(res, "ineqlin", None), "marginals", None)
        if res.status == 0 and marg is not None and t > 0:
            m = rows.shape[0]
            mu = -np.asarray(marg, float)  # scipy's marginals of <= rows are <= 0
            bound = self.dual_bound(mu[:m] - mu[m:], rows)
            if bound >= PROOF_MARGIN:
                return LPVerdict(int(K), "infeasible", bound)
            why = f"its dual bound {bound:.3g} does not prove it"
        elif res.status == 1:
            why = f"iteration limit ({res.message})"
        else:
            why = f"marginal: the best input misses the band by {t:.3g} of its width"
        return LPVerdict(int(K), "unsolved", t, f"HiGHS {name} at settling index {K}: {why}")


def physical_limit(model, sc, band: float = 0.02, *, horizon: int | None = LP_HORIZON,
                   max_iter: int = 200) -> PhysicalLimit:
    """Bisection on the settling index of the LP above for one scenario (a sampled scenario,
    ``TuningProblem.scenarios``).

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    sc : SampledScenario
        The scenario.
    band : float
        The settling band (a fraction).
    horizon : int, optional
        Truncates a one-step scenario (fewer constraints: still a lower bound).
    max_iter : int
        The interior-point iterations of each LP.

    Returns
    -------
    PhysicalLimit
        Exact when the bisection closed; otherwise the proven lower bound, the verified
        reach and the reason (an LP that was not solved), never a guess.

    Raises
    ------
    InfeasibleError
        Proven: not even the end of the shortest segment can be held within the band.
    """
    t0 = time.perf_counter()
    segs = segments_of(sc, band, model)
    Ts = float(sc.t[1] - sc.t[0])
    if not segs:
        return PhysicalLimit(sc.name, 0.0, 0, None, None, 0, 0.0, None, "the scenario has no step to settle", Ts)
    cut = horizon is not None and len(segs) == 1
    N = min(sc.n, max(int(horizon), segs[0][0] + 2)) if cut else sc.n
    lo, lps = -1, 0
    while True:
        lp = SettlingLP(model, sc, band, N, segs)
        found = _bisect(lp, lo, max_iter, lps)
        lo, lps = found[0], found[-1]
        held = found[1] is not None and found[1] + LP_TAIL <= N - segs[0][0]
        if not cut or N >= sc.n or held or lps >= MAX_LPS or (found[1] is None and found[3]):
            break
        N = min(sc.n, 2 * N)  # the limit lies near the cut: a longer horizon (proofs so far stay valid)
    lo, hi, best, note, lps = found
    if hi is None and not note:
        note = f"stopped after {lps} LPs: no horizon up to {N} samples was solved"
    if hi is None:
        return PhysicalLimit(sc.name, (lo + 1) * Ts, lo + 1, None, None, lps, time.perf_counter() - t0, None,
                             note, Ts, N)
    return PhysicalLimit(sc.name, (lo + 1) * Ts, lo + 1, best.u, best.y, lps, time.perf_counter() - t0, hi, note,
                         Ts, N)


def _bisect(lp: SettlingLP, lo: int, max_iter: int, lps: int):
    """Bisection of :func:`physical_limit` on one LP, from a proven infeasible ``lo``:
    ``(lo, hi or None, the verdict at hi, note, LPs solved in all)``."""
    seg_len = min(k1 - k0 for k0, k1, _ in lp.segments)
    first = lp.decide(seg_len - 1, max_iter)
    lps += 1
    if first.status == "infeasible" and lp.N < lp.n_scenario:
        return seg_len - 1, None, None, "", lps  # not held by the end of a cut horizon: a longer one is needed
    if first.status == "infeasible":
        u_unit = getattr(lp.model, "units", ("", ""))[0]
        u0 = float(getattr(lp.model, "offsets", (0.0, 0.0))[0])  # the operating point: the limits as the user states them
        absolute = " absolute" if u0 else ""
        raise InfeasibleError(f"scenario {lp.name!r}: no input within [{lp.u_min + lp.u_offset + u0:g}, "
                              f"{lp.u_max + lp.u_offset + u0:g}]{' ' + u_unit if u_unit else ''}{absolute} holds the "
                              "output within "
                              f"the {lp.band:g} band at the end of the segment", proven=True)
    if first.status == "unsolved":
        return lo, None, None, f"the LP at the end of the segment was not solved: {first.reason}", lps
    hi, best, unsolved = seg_len - 1, first, {}
    while lps < MAX_LPS:
        todo = [k for k in range(lo + 1, hi) if k not in unsolved]
        if not todo:
            break
        K = todo[len(todo) // 2]
        v = lp.decide(K, max_iter)
        lps += 1
        if v.status == "feasible":
            hi, best = K, v
        elif v.status == "infeasible":
            lo = K
        else:
            unsolved[K] = v.reason
    note = ""
    if lo + 1 != hi:
        left = [k for k in unsolved if lo < k < hi]
        note = (f"{len(left)} LP(s) between were not solved, e.g. {unsolved[left[0]]}" if left
                else f"stopped after {lps} LPs")
    return lo, hi, best, note, lps


def settling_possible(model, sc, band: float, K: int, *, tail: int = 500,
                      max_iter: int = 200, segments=None) -> bool | None:
    """Can ANY input within the drive limits hold every step of ``sc`` within the band
    from ``K`` samples after it on?  The LP of this module's docstring at one ``K``.

    A one-step scenario is cut ``tail`` samples after ``k0 + K`` (fewer constraints, so an
    infeasible cut LP proves the full one infeasible).  :func:`eapopt.tuning.tune` spends
    it to certify a design as optimal; bounded by an iteration count, not by time.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    sc : SampledScenario
        The scenario.
    band : float
        The settling band (a fraction).
    K : int
        The settling index asked.
    tail : int
        Samples kept after ``k0 + K`` for a one-step scenario.
    max_iter : int
        Interior-point iterations of the LP.
    segments : list, optional
        The measured segments (default :func:`segments_of`).

    Returns
    -------
    bool or None
        False only when infeasibility is proven (a checked dual bound: no design of any
        kind settles by ``K``); True when a verified input settles by ``K``; None when
        neither was reached.
    """
    return settling_lp(model, sc, band, K, tail=tail, max_iter=max_iter, segments=segments)[0]


def settling_lp(model, sc, band: float, K: int, *, tail: int = 500, max_iter: int = 200, segments=None
                ) -> tuple[bool | None, np.ndarray | None, np.ndarray | None]:
    """:func:`settling_possible`'s verdict, and when feasible an input and output that settle
    by ``K`` (physical units, over the cut horizon; None otherwise).

    Parameters
    ----------
    model, sc, band, K, tail, max_iter, segments :
        As :func:`settling_possible`.
    """
    if K < 0:
        return False, None, None
    v = _cut_lp(model, sc, band, K, tail, segments).decide(K, max_iter)
    return v.feasible, v.u, v.y


def _cut_lp(model, sc, band: float, K: int, tail: int, segments) -> SettlingLP:
    N = sc.n
    segs = segments_of(sc, band, model) if segments is None else list(segments)
    if len(segs) == 1:
        N = min(N, segs[0][0] + int(K) + int(tail))
    return SettlingLP(model, sc, band, N, segs)


def physical_limits(tp, plant_index: int = 0) -> dict[str, PhysicalLimit]:
    """:func:`physical_limit` of every scenario of a tuning problem on one plant."""
    return {sc.name: physical_limit(tp.plants[plant_index], sc, tp.band) for sc in tp.scenarios}


def limit_report(model, scenarios, band: float) -> tuple[dict[str, float], dict[str, str]]:
    """The physical limits a result reports: ``(scenario -> proven seconds, scenario -> note)``.

    A scenario whose limit is exact has a value and no note; one whose bisection did not
    close has its proven lower bound and a note; one without any proof (or proven
    impossible) has only a note.  Never raises for an LP that was not solved.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    scenarios : sequence of SampledScenario
        The scenarios.
    band : float
        The settling band (a fraction).
    """
    values, notes = {}, {}
    for sc in scenarios:
        try:
            pl = physical_limit(model, sc, band)
        except InfeasibleError as exc:
            notes[sc.name] = str(exc)
            continue
        if pl.certified:
            values[sc.name] = pl.settling_time_s
        if not pl.exact:
            notes[sc.name] = pl.describe()
    return values, notes
