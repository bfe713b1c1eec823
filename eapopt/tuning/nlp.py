"""The tuning NLPs in CasADi (single shooting over the saturated closed loop).

One sample of the loop is :func:`eapopt.loop.simulation.loop_step` (the controller law of
:func:`eapopt.loop.pid.pid_step`, algebraic loop solved exactly), evaluated on CasADi
symbols with a smooth saturation (:class:`eapopt._util.casadi_backend.SmoothOps`, parameter
``mu``); it is turned into a ``Function`` of the gains, ``mu`` and the plant's
coefficients (built once per drive range and law), unrolled over the scenario by ``mapaccum``:
expanded to SX once per scenario length for the exact simulations, evaluated directly on the
NLP's SX expressions for the NLPs (:func:`trajectory_expressions`).  See ``docs/method.md (section 7)`` for the NLPs as posed.

Decision vector ``w = [x (scaled gains in [0, 1]), gamma, epigraph variables,
crossover frequencies]``.  Constraints:

* settling envelope (settling oracle): ``(e_k / (band |s_j|))^2 <= gamma`` for the
  samples ``k >= k0_j + K`` of every step ``j`` (``K`` enters only through the
  constraint bounds, so one solver serves every ``K`` of the bisection);
* phase margin at each tracked gain crossover ``theta_c`` (a decision variable):
  ``log|N_L|^2 - log|D_L|^2 = 0`` and ``cos angle L(theta_c) >= -cos(PM)``;
* gain margin at tracked phase crossovers, ``Ms``/``Mt``/``|KS|`` on a frequency
  grid, delay margin, overshoot and peak-input limits on the trajectory.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Sequence

import numpy as np

from eapopt._util.casadi_backend import (
    BufferedFunction,
    CasadiOps,
    SmoothOps,
    SolverInfo,
    ca,
    ipopt_options,
    solve_nlp,
    unit_circle_polyval,
)
from eapopt.loop.noise import noise_shaping_of
from eapopt.loop.pid import ControllerState, controller_coefficients, law_coefficients
from eapopt.loop.simulation import PlantRecursion, loop_step, plant_recursion, steady_state
from eapopt.tuning.tuning_problem import VARIABLES, ZERO_BOUND_FRACTION, TuningProblem

__all__ = ["trajectory_function", "trajectory_expressions", "ExactSimulator", "FreqConstraintSet", "LoopNLP", "NLPSolution",
           "default_grid"]


# ------------------------------------------------------------------ trajectories
#: Layout of the parameter vector ``p`` of :func:`trajectory_function`.
P_LAYOUT = ("Kp", "Ki", "Kd", "Ka", "mu", "Tf", "b", "c")


def p_vector(values, mu: float = 0.0) -> np.ndarray:
    """``p`` of :func:`trajectory_function` from a dict of every variable of :data:`VARIABLES`."""
    return np.array([mu if k == "mu" else values[k] for k in P_LAYOUT], float)


@lru_cache(maxsize=32)
def _step_function(order: int, Ts: float, antiwindup: str, u_min: float, u_max: float,
                   exact: bool) -> tuple["ca.Function", Any]:
    """One sample of the loop, ``loop(x, [r; d], p, plant) -> (x_next, [y; u; usat; integ])``
    (its common subexpressions merged), and the zero-gain design whose law it uses."""
    from eapopt.loop.pid import PID

    base = PID(Kp=0.0, Ki=0.0, Kd=0.0, Ka=0.0, Ts=Ts, antiwindup=antiwindup)
    p = ca.SX.sym("p", len(P_LAYOUT))
    pc = ca.SX.sym("plant", 2 * (order + 1))
    x = ca.SX.sym("x", 3 + order)
    r = ca.SX.sym("r")
    ld = ca.SX.sym("d")
    pl = PlantRecursion(tuple(pc[i] for i in range(order + 1)),
                        tuple([1.0] + [pc[order + 1 + i] for i in range(1, order + 1)]))
    co = law_coefficients(base, Kp=p[0], Ki=p[1], Kd=p[2], Ka=p[3], Tf=p[5], b=p[6], c=p[7])
    ops = CasadiOps if exact else SmoothOps(p[4])
    (y, _ym, u, usat, integ), ctrl, z = loop_step(
        pl, co, ControllerState(x[0], x[1], x[2]), [x[3 + i] for i in range(order)], r,
        float(u_min), float(u_max), antiwindup, ops=ops, load=ld)
    xn = ca.vertcat(ctrl.integ, ctrl.deriv, ctrl.ed_prev, *z)
    return ca.Function("loop", [x, ca.vertcat(r, ld), p, pc], [xn, ca.vertcat(y, u, usat, integ)], {"cse": True}), base


def _unrolled(order: int, n: int, Ts: float, antiwindup: str, u_min: float, u_max: float, exact: bool,
              at_setpoint: bool, fixed: tuple, p, plant, signals):
    """``Y`` (4 x n) of the loop unrolled over ``n`` samples from ``p`` and ``plant`` (symbols or
    constants of one kind, MX or SX) and ``signals`` (``[r; d]``, 2 x n: symbols or numbers), the
    entries of ``p`` named in ``fixed`` taken as constants."""
    F, base = _step_function(order, Ts, antiwindup, float(u_min), float(u_max), exact)
    consts = dict(fixed)
    pe = ca.vertcat(*[float(consts[i]) if i in consts else p[i] for i in range(len(P_LAYOUT))])
    x0 = ca.DM.zeros(3 + order)
    if at_setpoint:  # the loop at rest on r[0]: the one steady-state formula of simulation.py
        plm = PlantRecursion(tuple(plant[i] for i in range(order + 1)),
                             tuple([1.0] + [plant[order + 1 + i] for i in range(1, order + 1)]))
        com = law_coefficients(base, Kp=pe[0], Ki=pe[1], Kd=pe[2], Ka=pe[3], Tf=pe[5], b=pe[6], c=pe[7])
        c0, z0, _u = steady_state(plm, com, signals[0, 0])
        x0 = ca.vertcat(c0.integ, c0.deriv, c0.ed_prev, *z0)
    _, Y = F.mapaccum("loop_n", int(n))(x0, signals, pe, plant)
    return Y


@lru_cache(maxsize=64)
def trajectory_function(order: int, n: int, Ts: float, antiwindup: str,
                        u_min: float, u_max: float, exact: bool, at_setpoint: bool = False,
                        fixed: tuple = (), signals: tuple | None = None) -> "ca.Function":
    """``traj(p, plant, r, d) -> Y`` with ``p = [Kp, Ki, Kd, Ka, mu, Tf, b, c]``,
    ``plant = [num; den]`` (descending, ``order + 1`` each), ``r`` and the input load ``d``
    1 x n; ``Y`` is 4 x n: rows y, u, usat and the integrator state used at each sample.

    ``exact=True`` uses the exact clip (``mu`` ignored): the fast exact simulator.  The
    derivative filter ``Tf`` and the set-point weights ``b``, ``c`` (they shape the
    reference path only) are parameters, so that the NLP may tune them.  ``at_setpoint``
    starts the loop at rest on ``r[0]`` (:func:`eapopt.loop.simulation.steady_state`, a load
    scenario) instead of from rest.

    ``fixed`` (pairs of an index into :data:`P_LAYOUT` and a value) and ``signals`` (the
    tuples ``(r, d)``) build those in as constants: ``traj(p, plant) -> Y`` with ``signals``,
    the entries of ``p`` named in ``fixed`` ignored.  The operations on the constants are
    folded when the function is built, so it evaluates the same numbers with fewer of them
    (a screen's batches; the fixed gains of a PI structure, the step of its scenario).
    The one-sample step is built with its common subexpressions merged (CasADi's ``cse``):
    an operation it repeats on the same operands is evaluated once, the same numbers.
    """
    pm = ca.MX.sym("p", len(P_LAYOUT))
    pcm = ca.MX.sym("plant", 2 * (order + 1))
    if signals is None:
        rm, dm = ca.MX.sym("r", 1, int(n)), ca.MX.sym("d", 1, int(n))
    else:
        rm, dm = (ca.DM(np.asarray(v, float).reshape(1, -1)) for v in signals)
    Y = _unrolled(order, n, Ts, antiwindup, u_min, u_max, exact, at_setpoint, fixed, pm, pcm, ca.vertcat(rm, dm))
    return ca.Function("traj", [pm, pcm] + ([rm, dm] if signals is None else []), [Y]).expand()


def trajectory_expressions(order: int, n: int, Ts: float, antiwindup: str, u_min: float, u_max: float,
                           at_setpoint: bool, fixed: tuple, signals: tuple, p, plant: np.ndarray):
    """``trajectory_function(order, n, ..., exact=False, fixed=fixed, signals=signals)(p, plant)``
    for SX expressions ``p`` and the plant's coefficients ``plant``: the smooth loop's rows
    y, u, usat, integ (4 x n) as expressions of ``p``, built directly (the one-sample function
    mapped over the samples and evaluated on the expressions: the same operations on the same
    constants as the expanded function evaluated on them, without building it)."""
    sig = ca.DM(np.vstack([np.asarray(v, float) for v in signals]))
    return _unrolled(order, n, Ts, antiwindup, u_min, u_max, False, at_setpoint, fixed, p,
                     ca.SX(ca.DM(np.asarray(plant, float))), sig)


def plant_vector(plant_model) -> tuple[int, np.ndarray]:
    pr = plant_recursion(plant_model)
    return pr.order, np.r_[np.asarray(pr.num, float), np.asarray(pr.den, float)]


class ExactSimulator:
    """Exact saturated closed loop, CasADi-evaluated (same law, exact clip): fast
    simulations for the multi-start screening, the checks during the search and the
    scipy baseline.  The numbers agree with :func:`eapopt.loop.simulation.simulate` to
    rounding (tested); the reported result is always re-verified with ``simulate``.

    ``simulate`` runs one design; ``simulate_batch`` many (one buffered evaluation
    each), optionally over the first ``horizon`` samples only.
    """

    def __init__(self, tp: TuningProblem):
        self.tp = tp
        self._f = {}
        self._batch = {}
        for i, pl in enumerate(tp.plants):
            order, vec = plant_vector(pl)
            for j, sc in enumerate(tp.scenarios):
                self._f[i, j] = (order, vec, sc)

    def _function(self, i: int, j: int, n: int) -> BufferedFunction:
        key = (i, j, n)
        if key not in self._batch:
            order, _vec, sc = self._f[i, j]
            tp = self.tp
            self._batch[key] = BufferedFunction(trajectory_function(
                order, n, tp.base.Ts, tp.base.antiwindup, sc.u_min, sc.u_max, True, sc.at_setpoint))
        return self._batch[key]

    def simulate(self, gains: dict, i: int, j: int) -> np.ndarray:
        """Rows y, u, usat, integrator of design ``gains`` (a dict over :data:`VARIABLES`;
        missing ones completed by :meth:`TuningProblem.complete`) on plant ``i``, scenario ``j``."""
        _order, vec, sc = self._f[i, j]
        return self._function(i, j, sc.n)(p_vector(self.tp.complete(gains)), vec, sc.r.reshape(1, -1),
                                          sc.load.reshape(1, -1))[0]

    def _short_function(self, i: int, j: int, n: int) -> BufferedFunction:
        """:func:`trajectory_function` over ``n`` samples with the fixed variables of the
        problem, the exact loop's ``mu`` and scenario ``j``'s signals built in."""
        key = ("short", i, j, n)
        if key not in self._batch:
            order, _vec, sc = self._f[i, j]
            tp = self.tp
            self._batch[key] = BufferedFunction(trajectory_function(
                order, n, tp.base.Ts, tp.base.antiwindup, sc.u_min, sc.u_max, True, sc.at_setpoint,
                fixed=self._fixed, signals=(tuple(sc.r[:n]), tuple(sc.load[:n]))))
        return self._batch[key]

    @property
    def _fixed(self) -> tuple:
        """``(index into P_LAYOUT, value)`` of ``mu`` (0: the exact clip) and of every variable
        whose bounds fix it."""
        b = self.tp.bounds
        return tuple((P_LAYOUT.index(k), 0.0 if k == "mu" else float(b[k][0])) for k in P_LAYOUT
                     if k == "mu" or b[k][0] == b[k][1])

    def simulate_batch(self, G: np.ndarray, i: int, j: int, horizon: int | None = None) -> np.ndarray:
        """``G`` (m x 7: the :data:`VARIABLES` in order) -> (m, 4, horizon) rows y, u, usat, integrator.

        One buffered evaluation per row: as fast as ``Function.map`` without the cost of
        building the mapped function.  Over a horizon shorter than the scenario, rows at the
        problem's fixed values run a function with those and the signals built in
        (``trajectory_function(fixed=..., signals=...)``: the same numbers, fewer operations)."""
        _order, vec, sc = self._f[i, j]
        n = sc.n if horizon is None else int(min(horizon, sc.n))
        G = np.atleast_2d(np.asarray(G, float))
        out = np.empty((G.shape[0], 4, n))
        fixed = [(VARIABLES.index(P_LAYOUT[ix]), v) for ix, v in self._fixed if P_LAYOUT[ix] != "mu"]
        P = np.zeros((G.shape[0], len(P_LAYOUT)))  # p_vector of every row (mu = 0)
        for ix, k in enumerate(P_LAYOUT):
            if k != "mu":
                P[:, ix] = G[:, VARIABLES.index(k)]
        if n < sc.n and all(np.all(G[:, col] == v) for col, v in fixed):
            return self._short_function(i, j, n).rows(P, vec, out=out)
        return self._function(i, j, n).rows(P, vec, sc.r[:n].reshape(1, -1), sc.load[:n].reshape(1, -1), out=out)


def _drive_scale(tp: TuningProblem) -> float:
    """A scale of the input (for the smoothing of ``|u|``): the drive range, or 1 without one."""
    span = tp.base.u_max - tp.base.u_min
    return float(span) if math.isfinite(span) and span > 0 else 1.0


# ------------------------------------------------------------------ frequency response
def _cmul(a, b):
    return (a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0])


def _cabs2(a):
    return a[0] * a[0] + a[1] * a[1]


def controller_polys(tp: TuningProblem, g: dict):
    """Numerator and denominator of C(z) (descending) in the variables (symbols or numbers);
    minimal (first order) when Kd = 0 is fixed."""
    co = law_coefficients(tp.base, Kp=g["Kp"], Ki=g["Ki"], Kd=g["Kd"], Ka=g["Ka"], Tf=g["Tf"])
    return controller_coefficients(co, minimal=tp.bounds["Kd"] == (0.0, 0.0))


def loop_parts(tp: TuningProblem, plant, g: dict, theta):
    """(N_L, D_L, N_C D_P) at exp(j theta) as (re, im) pairs: L = N_L / D_L."""
    nc, dc = controller_polys(tp, g)
    npl, dpl = plant.tf_num_den()
    Nc = unit_circle_polyval(nc, theta)
    Dc = unit_circle_polyval(dc, theta)
    Np = unit_circle_polyval([float(v) for v in npl], theta)
    Dp = unit_circle_polyval([float(v) for v in dpl], theta)
    return _cmul(Nc, Np), _cmul(Dc, Dp), _cmul(Nc, Dp)


def default_grid(n: int = 300) -> np.ndarray:
    """Normalised frequencies theta = w Ts for the grid constraints (dense at both ends)."""
    return np.unique(np.r_[np.geomspace(1e-5, math.pi * (1 - 1e-5), n),
                           math.pi - np.geomspace(1e-5, 0.3, n // 3)])


#: The NLP's grid constraints (Ms, Mt, |KS|, the drive-noise quadrature) aim this fraction
#: below their limits: the grid misses the exact peak by a little, and a solution that
#: misses its limit by 0.02 % fails verification like one that misses it by 20 %.
GRID_MARGIN = 2e-3


def noise_quadrature_grid(grid) -> np.ndarray:
    """The grid of the drive-noise quadrature: ``grid`` with 0, pi and 1,024 uniform points
    (the trapezoidal rule on a uniform grid converges fast for a smooth periodic integrand)."""
    return np.unique(np.r_[0.0, np.asarray(grid, float), np.linspace(0.0, math.pi, 1025), math.pi])


@dataclass
class FreqConstraintSet:
    """Which crossovers each plant tracks (theta0 = starting normalised frequency)."""

    gain: list = field(default_factory=list)  # (plant index, theta0)
    phase: list = field(default_factory=list)  # (plant index, theta0)
    grid: np.ndarray = field(default_factory=default_grid)

    def key(self):
        return (tuple((i, round(t, 6)) for i, t in self.gain), tuple((i, round(t, 6)) for i, t in self.phase))

    def structure_key(self, with_grid: bool) -> tuple:
        """What the NLP's expressions depend on: the plant of each tracked crossover and, when
        ``with_grid``, the grid (the crossovers' frequencies are only the solves' starting values)."""
        return (tuple(i for i, _t in self.gain), tuple(i for i, _t in self.phase),
                np.asarray(self.grid, float).tobytes() if with_grid else None)


@dataclass(frozen=True)
class NLPSolution:
    xs: np.ndarray
    gains: dict
    gamma: float
    f: float
    info: SolverInfo
    w: np.ndarray


# ------------------------------------------------------------------ the NLP
class _Rows:
    """The NLP's constraint rows with their bounds, and its extra decision variables, in order."""

    def __init__(self):
        self.rows, self.lbg, self.ubg = [], [], []
        self.w, self.w_lb, self.w_ub, self.w_x0 = [], [], [], []

    def add(self, expr, lb: float, ub: float, n: int = 1) -> None:
        """A block of ``n`` rows ``lb <= expr <= ub``."""
        self.rows.append(expr)
        self.lbg += [lb] * n
        self.ubg += [ub] * n

    def var(self, name: str, lb: float, ub: float, x0: float):
        """A new scalar decision variable with its bounds and starting value."""
        v = ca.SX.sym(name)
        self.w.append(v)
        self.w_lb.append(lb)
        self.w_ub.append(ub)
        self.w_x0.append(x0)
        return v


class LoopNLP:
    """One CasADi/IPOPT NLP over the (smooth) saturated loop of ``tp``.

    ``mode="settling"``: minimise gamma subject to the envelope constraints from
    sample ``K`` on (``solve(K=...)``).  Otherwise minimise the (weighted, aggregated)
    smooth objective, normalised by ``f_scale``.
    """

    def __init__(self, tp: TuningProblem, freq: FreqConstraintSet, *, mode: str,
                 horizons: Sequence[int] | None = None, f_scale: float = 1.0,
                 hessian: str = "exact", max_iter: int = 200, eps_abs: float = 1e-3,
                 load_eps: float | None = None):
        self.tp, self.freq, self.mode = tp, freq, mode
        self.load_eps = load_eps
        t0 = time.perf_counter()
        nf = len(tp.free)
        lo, hi = tp.lo_hi()
        xs = ca.SX.sym("x", nf)
        gam = ca.SX.sym("gamma")
        # parameters: the smoothing mu, then each free variable's centre and scale (set per
        # solve from the start: variable = centre + scale x, so that x is O(1) whatever the
        # bounds' magnitudes; see solve())
        pp = ca.SX.sym("p", 1 + 2 * nf)
        mu = pp[0]
        g = {k: float(tp.bounds[k][0]) for k in VARIABLES}
        for i, k in enumerate(tp.free):
            g[k] = pp[1 + i] + pp[1 + nf + i] * xs[i]
        self.lo, self.hi = lo, hi
        pvec = ca.vertcat(*[mu if k == "mu" else g[k] for k in P_LAYOUT])
        self.horizons = list(horizons) if horizons is not None else [sc.n for sc in tp.scenarios]
        self.env_rows = []  # (row index, offset k - k0) of the envelope rows
        R = _Rows()
        costs = [[self._scenario_rows(R, ip, js, plant, pvec, gam, eps_abs) for js in range(len(tp.scenarios))]
                 for ip, plant in enumerate(tp.plants)]  # per plant, per scenario: cost expressions
        th_w, th_x0 = self._frequency_rows(R, g)
        f = gam if mode == "settling" else self._objective(R, costs, f_scale)

        self.nx, self.n_extra, self.n_th = nf, len(R.w), len(th_w)
        w = ca.vertcat(xs, gam, *R.w, *th_w)
        gexpr = ca.vertcat(*[ca.vec(rw) for rw in R.rows]) if R.rows else ca.SX(0, 1)
        self.lbg0, self.ubg0 = np.array(R.lbg, float), np.array(R.ubg, float)
        self.lbw = np.r_[np.zeros(nf), (0.0 if mode == "settling" else -math.inf), R.w_lb,
                         np.full(len(th_w), 1e-7)]
        self.ubw = np.r_[np.ones(nf), math.inf, R.w_ub, np.full(len(th_w), 1 - 1e-7)]
        self.extra_x0 = np.asarray(R.w_x0, float)
        self.th_x0 = np.asarray(th_x0, float)
        self._nlp = {"x": w, "f": f, "g": gexpr, "p": pp}
        self._max_iter, self._hessian = max_iter, hessian
        self._solvers: dict[int, Any] = {}
        # SLSQP path: value, constraints and first derivatives in one SX function,
        # evaluated on numpy buffers (no DM conversion of the Jacobian).
        self.fgj = BufferedFunction(ca.Function("fgj", [w, pp], [f, gexpr, ca.gradient(f, w), ca.jacobian(gexpr, w)]))
        self._last: list = [None, None]  # the last point fgj was evaluated at, and its values
        self.build_s = time.perf_counter() - t0
        self.n_rows = len(R.lbg)

    # ---- the trajectory: envelope or smooth cost, overshoot and peak-input limits
    def _scenario_rows(self, R: "_Rows", ip: int, js: int, plant, pvec, gam, eps_abs: float):
        """Rows of scenario ``js`` on plant ``ip`` (the smooth loop unrolled over its horizon);
        returns its cost expression (0 in settling mode)."""
        tp, cons = self.tp, self.tp.constraints
        sc, N, Ts = tp.scenarios[js], int(self.horizons[js]), tp.base.Ts
        order, vec = plant_vector(plant)
        # the fixed variables and the signals built in: a smaller loop to inline, the same expressions
        fixed = tuple((P_LAYOUT.index(k), float(tp.bounds[k][0])) for k in P_LAYOUT if k != "mu" and k not in tp.free)
        Y = trajectory_expressions(order, N, Ts, tp.base.antiwindup, sc.u_min, sc.u_max, sc.at_setpoint, fixed,
                                   (tuple(sc.r[:N]), tuple(sc.load[:N])), pvec, vec)
        y, usat = Y[0, :].T, Y[2, :].T
        e = sc.r[:N] - y
        cost = 0
        sizes = [d for _k0, _k1, d in sc.loads] if sc.at_setpoint else [s for _k0, _k1, s in sc.steps]
        for (k0, k1, half), size in zip(tp.segments(js), sizes):
            if k0 >= N:
                continue
            k1 = min(k1, N)
            if self.mode == "settling":
                start = len(R.lbg)
                R.add((e[k0:k1] / half) ** 2 - gam, -math.inf, math.inf, k1 - k0)
                self.env_rows += [(start + i, i) for i in range(k1 - k0)]
            elif sc.at_setpoint:
                cost = self._load_cost(cost, e[k0:k1], half / tp.band, eps_abs)
            else:
                y0 = 0.0 if k0 == 0 else y[k0 - 1]
                ov = 100.0 * (math.copysign(1.0, size) * (y[k0:k1] - y0) / abs(size) - 1.0)  # overshoot %
                cost = self._step_cost(R, cost, e[k0:k1], ov, size, f"{ip}_{js}_{k0}", eps_abs)
            if cons.get("overshoot_max_pct") is not None and not sc.at_setpoint:
                y0 = 0.0 if k0 == 0 else y[k0 - 1]
                ov = 100.0 * (math.copysign(1.0, size) * (y[k0:k1] - y0) / abs(size) - 1.0)
                R.add(ov, -math.inf, float(cons["overshoot_max_pct"]), k1 - k0)
        if self.mode != "settling" and "effort" in tp.weights:
            epsu = 1e-3 * _drive_scale(tp)
            cost = cost + tp.weights["effort"] * Ts * ca.sum1(ca.sqrt(usat * usat + epsu ** 2) - epsu)
        if cons.get("peak_u_max") is not None:
            R.add(usat * usat, -math.inf, float(cons["peak_u_max"]) ** 2, N)
        return cost

    def _load_cost(self, cost, seg, scale: float, eps_abs: float):
        """``cost`` plus the weighted ``iae-load`` of one load step (error ``seg``), ``|e|``
        smoothed at ``load_eps`` (the caller's: a thousandth of the start's peak deviation),
        else at ``1e-6 |G(1) d|`` (a good loop keeps the deviation orders of magnitude below
        the open-loop ``|G(1) d|``, so the tracking scenarios' 1e-3 of the scale is too coarse)."""
        w = self.tp.weights.get("iae-load")
        if not w:
            return cost
        epsv = self.load_eps if self.load_eps else 1e-3 * eps_abs * scale
        return cost + w * self.tp.base.Ts * ca.sum1(ca.sqrt(seg * seg + epsv * epsv) - epsv)

    def _step_cost(self, R: "_Rows", cost, seg, ov, s: float, tag: str, eps_abs: float):
        """``cost`` plus the weighted smooth objectives of one step (error ``seg``); an
        overshoot objective is an epigraph variable above ``ov``."""
        tp = self.tp
        Ts = tp.base.Ts
        tk = Ts * np.arange(seg.numel())
        epsv = eps_abs * abs(s)
        ae = ca.sqrt(seg * seg + epsv * epsv) - epsv
        for name, wgt in tp.weights.items():
            if name == "overshoot":
                t_ov = R.var(f"ov_{tag}", 0.0, math.inf, 10.0)
                R.add(ov - t_ov, -math.inf, 0.0, seg.numel())
                cost = cost + wgt * t_ov  # summed over steps; max is exact for 1 step
            elif name == "iae":
                cost = cost + wgt * Ts * ca.sum1(ae)
            elif name == "ise":
                cost = cost + wgt * Ts * ca.sum1(seg * seg)
            elif name == "itae":
                cost = cost + wgt * Ts * ca.sum1(tk * ae)
        return cost

    # ---- frequency-domain constraints
    def _frequency_rows(self, R: "_Rows", g: dict) -> tuple[list, list]:
        """PM (and delay) at the tracked gain crossovers, GM at the tracked phase crossovers,
        |L(-1)| for a delay margin and Ms / Mt / |KS| on the grid; returns the crossover
        frequency variables and their starting values."""
        tp, freq, cons = self.tp, self.freq, self.tp.constraints
        pm = math.radians(float(cons["pm_deg"]) + 0.01)
        dm = cons.get("delay_margin_samples")
        th_w, th_x0 = [], []
        for (ip, th0) in freq.gain:
            v = ca.SX.sym(f"wc_{ip}_{len(th_w)}")
            th = math.pi * v
            NL, DL, _ = loop_parts(tp, tp.plants[ip], g, th)
            nl2, dl2 = _cabs2(NL), _cabs2(DL)
            R.add(ca.log(nl2) - ca.log(dl2), 0.0, 0.0)
            cr = NL[0] * DL[0] + NL[1] * DL[1]
            ci = NL[1] * DL[0] - NL[0] * DL[1]
            R.add(cr / ca.sqrt(nl2 * dl2) + math.cos(pm), 0.0, math.inf)
            if dm:
                R.add(ca.atan2(ci, cr) + math.pi - 1.001 * dm * th, 0.0, math.inf)
            th_w.append(v)
            th_x0.append(th0 / math.pi)
        gm = cons.get("gm_db")
        for (ip, th0) in freq.phase:
            v = ca.SX.sym(f"wp_{ip}_{len(th_w)}")
            NL, DL, _ = loop_parts(tp, tp.plants[ip], g, math.pi * v)
            nl2, dl2 = _cabs2(NL), _cabs2(DL)
            R.add((NL[1] * DL[0] - NL[0] * DL[1]) / ca.sqrt(nl2 * dl2), 0.0, 0.0)
            R.add(nl2 / dl2, -math.inf, 10 ** (-float(gm) / 10.0))
            th_w.append(v)
            th_x0.append(th0 / math.pi)
        grid = np.asarray(freq.grid, float)
        for plant in tp.plants:
            self._plant_rows(R, plant, g)
            if dm:
                NL, DL, _ = loop_parts(tp, plant, g, math.pi)
                R.add(_cabs2(NL) - 0.995 ** 2 * _cabs2(DL), -math.inf, 0.0)
            lims = [(k, cons.get(k)) for k in ("ms_max", "mt_max", "noise_gain_max") if cons.get(k) is not None]
            if not lims:
                continue
            NL, DL, NcDp = loop_parts(tp, plant, g, ca.DM(grid))
            ch2 = _cabs2((NL[0] + DL[0], NL[1] + DL[1]))
            for k, val in lims:
                top = {"ms_max": DL, "mt_max": NL, "noise_gain_max": NcDp}[k]
                # a grid maximum falls short of the true peak: aim GRID_MARGIN below the limit
                R.add(_cabs2(top) / ch2, -math.inf, (float(val) * (1.0 - GRID_MARGIN)) ** 2, grid.size)
        return th_w, th_x0

    def _plant_rows(self, R: "_Rows", plant, g: dict) -> None:
        """A well-posed algebraic loop (``1 + (Kp + beta) b0 >= 1e-3``, when ``b0 < 0`` can
        break it) and the drive noise: ``noise_std^2 ||K S H||_2^2 <= limit^2`` (``H`` of the
        problem's noise source, :func:`eapopt.loop.noise.noise_shaping_of`) with the H2 norm by
        the trapezoidal rule on a quadrature grid (verified exactly afterwards)."""
        tp, cons = self.tp, self.tp.constraints
        b0 = float(plant_recursion(plant).b0)
        if b0 < 0:
            co = law_coefficients(tp.base, Kp=g["Kp"], Ki=g["Ki"], Kd=g["Kd"], Ka=g["Ka"], Tf=g["Tf"])
            R.add(1.0 + (co.kp + co.beta) * b0, 1e-3, math.inf)
        if cons.get("drive_noise_rms") is None:
            return
        th = noise_quadrature_grid(self.freq.grid)
        NL, DL, _ = loop_parts(tp, plant, g, ca.DM(th))
        Nc = unit_circle_polyval(controller_polys(tp, g)[0], ca.DM(th))
        wn, wd = noise_shaping_of(plant, plant.tf_num_den()[1], tp.noise_source)
        z = np.exp(1j * th)
        w2 = np.abs(np.polyval(wn, z) / np.polyval(wd, z)) ** 2
        ks2 = _cabs2(Nc) * ca.DM(w2) / _cabs2((NL[0] + DL[0], NL[1] + DL[1]))
        w = np.zeros(th.size)
        dth = np.diff(th)
        w[:-1] += 0.5 * dth
        w[1:] += 0.5 * dth
        h2 = ca.dot(ca.DM(w / math.pi), ks2)
        R.add(h2, -math.inf, (float(cons["drive_noise_rms"]) * (1.0 - GRID_MARGIN) / tp.noise_std) ** 2)

    # ---- objective
    def _objective(self, R: "_Rows", costs, f_scale: float):
        """The smooth objective aggregated over scenarios (worst: an epigraph variable per
        plant) and plants (worst: one more)."""
        tp = self.tp
        per_plant = []
        for ip, pc in enumerate(costs):
            if tp.aggregate == "worst" and len(pc) > 1:
                tau = R.var(f"tau_{ip}", -math.inf, math.inf, 1.0)
                for c in pc:
                    R.add(c / f_scale - tau, -math.inf, 0.0)
                per_plant.append(tau)
            else:
                per_plant.append(sum(pc) / f_scale)
        if tp.robust_aggregate == "worst" and len(per_plant) > 1:
            T = R.var("T", -math.inf, math.inf, 1.0)
            for c in per_plant:
                R.add(c - T, -math.inf, 0.0)
            return T
        return sum(per_plant) / len(per_plant)

    @staticmethod
    def uses_grid(tp: TuningProblem) -> bool:
        """Whether the NLP of ``tp`` has rows on the frequency grid (Ms, Mt, ``|KS|``, the
        drive noise): otherwise :attr:`FreqConstraintSet.grid` does not enter it."""
        return any(tp.constraints.get(k) is not None for k in ("ms_max", "mt_max", "noise_gain_max", "drive_noise_rms"))

    def started_at(self, freq: FreqConstraintSet) -> "LoopNLP":
        """The same NLP with its crossover frequencies started at ``freq``'s (which must have
        the same :meth:`FreqConstraintSet.structure_key`): a copy sharing the built functions."""
        out = copy.copy(self)
        out.freq = freq
        out.th_x0 = np.array([t / math.pi for _i, t in list(freq.gain) + list(freq.phase)], float)
        return out

    @property
    def solver(self):
        """The IPOPT solver of the same NLP (built on first use)."""
        return self.ipopt(self._max_iter)

    def ipopt(self, max_iter: int):
        """The IPOPT solver of this NLP with an iteration limit (built once per limit)."""
        if max_iter not in self._solvers:
            opts = ipopt_options(max_iter=int(max_iter), tol=1e-8, hessian=self._hessian)
            self._solvers[max_iter] = ca.nlpsol("tune", "ipopt", self._nlp, opts)
        return self._solvers[max_iter]

    def bounds_for(self, K: int | None):
        lbg, ubg = self.lbg0.copy(), self.ubg0.copy()
        if self.mode == "settling" and K is not None:
            idx = np.array([r for r, off in self.env_rows if off >= K], dtype=int)
            if idx.size:
                ubg[idx] = 0.0
        return lbg, ubg

    def _scaling(self, xs0) -> tuple[np.ndarray, np.ndarray]:
        """(centre, scale) of the free variables for a solve from ``xs0``: the start's values,
        and their magnitudes (a hundredth of the range for a variable that starts at 0), so
        that the NLP's variables are O(1) even when the bounds span decades around them."""
        theta0 = self.lo + (self.hi - self.lo) * np.clip(np.asarray(xs0, float), 0.0, 1.0)
        span = self.hi - self.lo
        scale = np.where(np.abs(theta0) > ZERO_BOUND_FRACTION * span, np.abs(theta0), 1e-2 * span)
        return theta0, np.maximum(scale, 1e-300)

    def solve(self, xs0, *, K: int | None = None, mu: float = 1e-3, method: str = "slsqp",
              max_iter: int | None = None, ftol: float = 1e-9) -> NLPSolution:
        """Solve from ``xs0`` (scaled to [0, 1] by the bounds, as :meth:`TuningProblem.scale`);
        ``K`` = settling index of the envelope."""
        lbg, ubg = self.bounds_for(K)
        nf = self.nx
        c, sc = self._scaling(xs0)
        pp = np.r_[mu, c, sc]
        lbw, ubw = self.lbw.copy(), self.ubw.copy()
        lbw[:nf], ubw[:nf] = (self.lo - c) / sc, (self.hi - c) / sc
        w0 = np.clip(np.r_[np.zeros(nf), 1.0, self.extra_x0, self.th_x0], lbw, ubw)
        if self.mode == "settling":
            # a feasible gamma: the current largest envelope value
            g0 = self._at(w0, pp)[1].ravel()
            idx = np.flatnonzero(np.isfinite(ubg) & (ubg == 0.0))
            sel = np.intersect1d(idx, [r for r, _ in self.env_rows])
            w0[nf] = float(np.max(g0[sel] + 1.0)) * 1.01 if sel.size else 1.0
        max_iter = max_iter or self._max_iter
        if method == "ipopt":
            sol, info = solve_nlp(self.ipopt(max_iter), x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg, p=pp)
            w = np.asarray(sol["x"], float).ravel()
            fval = float(sol["f"])
        elif self.mode == "settling" and K is not None:
            w, fval, info = self._slsqp_envelope(w0, lbg, ubg, pp, (lbw, ubw), max_iter, ftol)
        else:
            w, fval, info = self._slsqp(w0, lbg, ubg, pp, (lbw, ubw), max_iter, ftol)
        xs = np.clip((c + sc * w[:nf] - self.lo) / (self.hi - self.lo), 0.0, 1.0)
        return NLPSolution(xs=xs, gains=self.tp.gains(xs), gamma=float(w[nf]), f=fval, info=info, w=w)

    def _at(self, w, pp) -> list[np.ndarray]:
        """``fgj(w, pp)``, the last point's values remembered: a solve evaluates again where it
        started (the feasible gamma, then SLSQP's first step) and where the last one ended."""
        key = (np.asarray(w, float).tobytes(), np.asarray(pp, float).tobytes())
        if self._last[0] != key:
            self._last[:] = [key, self.fgj(w, pp)]
        return self._last[1]

    def _envelope_rows(self, g, ubg, gamma: float, extra=None) -> np.ndarray:
        """The envelope rows SLSQP sees: those near the largest value at the current point
        (at least a tenth of it), the local maxima in time, the first 10 after ``K`` and every
        10th; the others are checked after the solve (:meth:`_slsqp_envelope`)."""
        rows = np.array([r for r, _ in self.env_rows], int)
        offs = np.array([o for _, o in self.env_rows], int)
        on = np.isfinite(ubg[rows])
        rows, offs = rows[on], offs[on]
        if rows.size == 0:
            return rows
        v = g[rows] + gamma  # (e / halfwidth)^2
        peak = np.zeros(v.size, bool)
        peak[1:-1] = (v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:])
        first = offs - offs.min() < 10
        keep = (v >= 0.1 * max(float(np.max(v)), 1e-300)) | peak | first | (offs % 10 == 0)
        if extra is not None:
            keep |= np.isin(rows, extra)
        return rows[keep]

    def _slsqp_envelope(self, w0, lbg, ubg, pp, wb, max_iter, ftol):
        """SLSQP on the settling oracle with the envelope rows screened (:meth:`_envelope_rows`):
        after the solve, every envelope row is checked at the solution; the violated ones (and
        their neighbours) are added and the solve continues from there, at most twice."""
        env = np.array([r for r, _ in self.env_rows], int)
        g0 = self._at(w0, pp)[1].ravel()
        keep = self._envelope_rows(g0, ubg, float(w0[self.nx]))
        w, info, fval = w0, None, math.inf
        for _round in range(3):
            ub = ubg.copy()
            drop = np.setdiff1d(env, keep)
            ub[drop] = math.inf
            w, fval, info = self._slsqp(w, lbg, ub, pp, wb, max_iter, ftol)
            g = self._at(w, pp)[1].ravel()
            bad = drop[(np.isfinite(ubg[drop])) & (g[drop] > 1e-9 * max(1.0, abs(float(w[self.nx]))))]
            if bad.size == 0:
                break
            keep = np.union1d(keep, np.clip(np.r_[bad - 1, bad, bad + 1], env.min(), env.max()))
        return w, fval, info

    def _slsqp(self, w0, lbg, ubg, pp, wb, max_iter, ftol):
        from scipy.optimize import minimize

        eq = np.flatnonzero(lbg == ubg)
        up = np.flatnonzero(np.isfinite(ubg) & (lbg != ubg))
        lo = np.flatnonzero(np.isfinite(lbg) & (lbg != ubg))
        cache = {}

        def ev(w):
            key = w.tobytes()
            if key not in cache:
                cache.clear()
                f, g, df, jg = self._at(w, pp)
                cache[key] = (float(f[0, 0]), g.ravel(), df.ravel(), jg)
            return cache[key]

        def cin(w):
            _, g, _, _ = ev(w)
            return np.r_[ubg[up] - g[up], g[lo] - lbg[lo]]

        def jin(w):
            _, _, _, J = ev(w)
            return np.vstack([-J[up], J[lo]])

        cons = [{"type": "ineq", "fun": cin, "jac": jin}]
        if eq.size:
            cons.append({"type": "eq", "fun": lambda w: ev(w)[1][eq] - lbg[eq],
                         "jac": lambda w: ev(w)[3][eq]})
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):
            res = minimize(lambda w: ev(w)[0], w0, jac=lambda w: ev(w)[2], method="SLSQP",
                           bounds=list(zip(*wb)), constraints=cons,
                           options={"maxiter": int(max_iter), "ftol": ftol})
        dt = time.perf_counter() - t0
        w = np.clip(np.asarray(res.x, float), *wb)
        info = SolverInfo(bool(res.success), f"SLSQP exit {res.status}", str(res.message),
                          int(res.nit), dt)
        return w, float(res.fun), info
