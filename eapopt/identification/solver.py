"""The Gauss-Newton SQP with Levenberg-Marquardt damping that solves the prediction-error NLP.

:func:`gauss_newton` minimises ``sum e(p)^2`` for any ``evaluate(p) -> (e, J)`` (the predictor of
:mod:`.pem`, stacked over experiments by :class:`~.problem.PEMProblem`), with an admissibility
projection (reflected C/D roots, rejected unstable F), a mask of free parameters, box bounds
solved exactly in the step subproblem and optional prior residual rows.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["GNResult", "Gram", "gauss_newton"]


@dataclass(frozen=True)
class Gram:
    """What the solver needs of a Jacobian ``J`` that is not kept whole: ``J'J`` and ``J'e``.

    An ``evaluate(p)`` may return ``(e, Gram(...))`` in place of ``(e, J)`` (a long record's
    Jacobian, accumulated chunk by chunk).

    Attributes
    ----------
    JtJ : numpy.ndarray
        ``J'J`` (n_p, n_p).
    Jte : numpy.ndarray
        ``J'e`` (n_p,).
    R : numpy.ndarray or None
        An upper-triangular ``R`` with ``R'R = J'J`` (J's singular values), when asked for.
    """

    JtJ: np.ndarray
    Jte: np.ndarray
    R: np.ndarray | None = None


@dataclass(frozen=True)
class GNResult:
    """One solve: the point, its cost and residuals, the Jacobian (or its :class:`Gram`), the verdict."""

    p: np.ndarray
    cost: float  # sum of squared residuals (prediction errors + priors)
    sse: float  # sum of squared prediction errors only
    n_res: int
    e: np.ndarray
    J: np.ndarray | Gram
    iterations: int
    n_evals: int
    success: bool
    status: str
    message: str
    time_s: float
    reflected: bool


def gauss_newton(
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    p0: np.ndarray,
    *,
    project: Callable[[np.ndarray], tuple[np.ndarray | None, bool]] | None = None,
    free: np.ndarray | None = None,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    prior: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
    max_iter: int = 200,
    ftol: float = 1e-11,
    gtol: float = 1e-12,
    xtol: float = 1e-12,
) -> GNResult:
    """Gauss-Newton SQP with Levenberg-Marquardt damping for ``min sum e(p)^2``.

    ``evaluate(p) -> (e, J)`` (or ``(e, Gram)``); ``project(p) -> (p', reflected)`` maps a trial point to
    an admissible one (reflecting C/D roots) or returns ``None`` to reject it (F
    unstable); ``free`` masks the parameters that move; ``lower``/``upper`` are box
    bounds (the step subproblem is then a bounded least-squares problem);
    ``prior(p) -> (r, Jr)`` adds residual rows (a DC-gain prior).

    Stops on a relative cost decrease below ``ftol``, a scaled gradient below
    ``gtol`` or a step below ``xtol``; ``success=False`` with the best point on the
    iteration limit or when no descent step exists.
    """
    t0 = time.perf_counter()
    p = np.array(p0, dtype=float)
    free = np.ones(p.size, bool) if free is None else np.asarray(free, bool)
    reflected = False
    if project is not None:
        pp, reflected = project(p)
        if pp is None:
            raise ValueError("the initial point is not admissible (unstable predictor)")
        p = pp
    lm = _LevenbergMarquardt(evaluate, prior, project, np.flatnonzero(free), lower, upper, ftol, xtol)
    lm.start(p, reflected)
    if not np.isfinite(lm.cost):
        return lm.result(0, False, "diverged", "the predictor diverges at the initial point", t0)
    status, message, success = "max_iter", f"iteration limit ({max_iter}) reached", False
    it = 0
    for it in range(1, max_iter + 1):
        H, g, dg, scale = lm.normal_equations()
        if np.max(np.abs(g) / scale) <= gtol * max(math.sqrt(lm.cost), 1e-300):
            status, message, success = "converged", "gradient below tolerance", True
            it -= 1
            break
        accepted, converged = lm.step(H, g, dg, scale)
        if not accepted:
            status, message, success = _no_descent(g, scale, lm.cost, gtol)
            break
        if converged:
            status, message, success = "converged", "relative cost decrease below tolerance", True
            break
    return lm.result(it, success, status, message, t0)


class _LevenbergMarquardt:
    """The iterate, its residuals and the damping (mu, nu) of one :func:`gauss_newton` run."""

    def __init__(self, evaluate, prior, project, idx, lower, upper, ftol, xtol):
        self.evaluate, self.prior, self.project = evaluate, prior, project
        self.idx, self.lower, self.upper = idx, lower, upper
        self.ftol, self.xtol = ftol, xtol
        self.mu, self.nu = 1e-4, 2.0
        self.n_evals = 0

    def _eval(self, p):
        """(e, J, prior rows or None, cost): the prediction errors, the Jacobian (or its :class:`Gram`),
        the prior's ``(r, Jr)`` and the cost with them."""
        self.n_evals += 1
        e, J = self.evaluate(p)
        cost = float(e @ e)
        rows = None
        if self.prior is not None:
            rows = self.prior(p)
            cost += float(rows[0] @ rows[0])
        return e, J, rows, cost

    def start(self, p, reflected: bool) -> None:
        self.p, self.reflected = p, reflected
        self.e, self.J, self.rows, self.cost = self._eval(p)

    def normal_equations(self):
        """Gauss-Newton Hessian and gradient in the free parameters, their diagonal scaling."""
        idx, J = self.idx, self.J
        full = idx.size == (J.JtJ.shape[0] if isinstance(J, Gram) else J.shape[1])
        if isinstance(J, Gram):
            H = J.JtJ.copy() if full else J.JtJ[np.ix_(idx, idx)]
            g = J.Jte.copy() if full else J.Jte[idx]
        else:
            Jf = J if full else J[:, idx]
            H, g = Jf.T @ Jf, Jf.T @ self.e
        if self.rows is not None:
            r, Jr = self.rows
            Jrf = Jr if full else Jr[:, idx]
            H, g = H + Jrf.T @ Jrf, g + Jrf.T @ r
        dg = np.diag(H).copy()
        dg[dg <= 0] = 1.0
        return H, g, dg, np.sqrt(dg)

    def step(self, H, g, dg, scale) -> tuple[bool, bool]:
        """Raise the damping until a trial point lowers the cost; ``(accepted, converged)``.

        A rejected step whose predicted decrease is below the cost's rounding (``eps cost``) ends
        the search: more damping only predicts less, so no trial can lower the cost by more than
        the rounding of its own sum (a minimum to working precision).
        """
        while True:
            try:
                dfree = self._damped_step(H, g, dg)
            except np.linalg.LinAlgError:
                self.mu *= 10.0
                if self.mu > 1e20:
                    return False, False
                continue
            trial, refl, cost, ev = self._trial(dfree)
            if np.isfinite(cost) and cost < self.cost:
                return True, self._accept(trial, refl, cost, ev, dfree, H, g, scale)
            if np.isfinite(cost) and self.lower is None and self.upper is None and \
                    _predicted_decrease(H, g, dfree) <= _EPS * self.cost:
                return False, False
            self.mu *= self.nu
            self.nu *= 2.0
            if self.mu > 1e16:
                return False, False

    def _damped_step(self, H, g, dg):
        """The step of the free parameters for the current damping (box-bounded when bounds are given)."""
        Hm = H + self.mu * np.diag(dg)
        idx = self.idx
        if self.lower is None and self.upper is None:
            L = np.linalg.cholesky(Hm)
            return -np.linalg.solve(L.T, np.linalg.solve(L, g))
        return _bounded_step(Hm, g, self.p[idx], None if self.lower is None else self.lower[idx],
                             None if self.upper is None else self.upper[idx])

    def _trial(self, dfree):
        """(point, reflected, cost, residuals) of the trial step; cost inf when it is rejected."""
        trial = self.p.copy()
        trial[self.idx] += dfree
        refl = False
        if self.project is not None:
            trial, refl = self.project(trial)
        if trial is None:
            return None, refl, math.inf, None
        ev = self._eval(trial)
        return trial, refl, ev[3], ev

    def _accept(self, trial, refl, cost, ev, dfree, H, g, scale) -> bool:
        """Move to the trial point, adapt the damping (gain ratio); True when converged."""
        pred = _predicted_decrease(H, g, dfree)
        rho = (self.cost - cost) / max(2 * pred, 1e-300) if pred > 0 else 1.0
        self.mu *= max(1.0 / 3.0, 1 - (2 * rho - 1) ** 3)
        self.nu = 2.0
        step_small = np.linalg.norm(dfree * scale) <= self.xtol * (np.linalg.norm(self.p[self.idx] * scale)
                                                                   + self.xtol)
        rel = (self.cost - cost) / self.cost
        self.p, self.cost = trial, cost
        self.e, self.J, self.rows, _ = ev
        self.reflected |= refl
        return bool(rel < self.ftol or step_small)

    def result(self, iterations: int, success: bool, status: str, message: str, t0: float) -> GNResult:
        return GNResult(self.p, self.cost, float(self.e @ self.e), self.e.size, self.e, self.J, iterations,
                        self.n_evals, success, status, message, time.perf_counter() - t0, self.reflected)


#: The rounding unit of the cost (a sum of squares in double precision).
_EPS = float(np.finfo(float).eps)


def _predicted_decrease(H, g, d) -> float:
    """The decrease ``-(g'd + d'Hd/2)`` of the Gauss-Newton model that a step ``d`` predicts."""
    return float(-(g @ d) - 0.5 * d @ (H @ d))


def _no_descent(g, scale, cost: float, gtol: float) -> tuple[str, str, bool]:
    """Verdict when no step lowers the cost.

    A minimum to working precision if the scaled gradient is small (sqrt of the
    gradient tolerance), otherwise stalled (e.g. every trial rejected by the stability
    projection), which is not success.
    """
    gs = float(np.max(np.abs(g) / scale)) if g.size else 0.0
    if gs <= math.sqrt(gtol) * max(math.sqrt(cost), 1e-300):
        return "converged", "no further decrease possible (minimum to working precision)", True
    return ("stalled", f"no step decreases the cost but the scaled gradient is {gs:.3g} (every trial rejected)",
            False)


def _bounded_step(Hm, g, p, lo, hi):
    """Solve min 0.5 d'Hm d + g'd  s.t. lo <= p + d <= hi (small dense box QP).

    Parameters held by equal bounds (``lo == hi``) do not move; the others solve the box QP
    (bounded least squares on the Cholesky factor, scipy ``lsq_linear``).
    """
    from scipy.optimize import lsq_linear

    lb = -np.inf * np.ones_like(p) if lo is None else lo - p
    ub = np.inf * np.ones_like(p) if hi is None else hi - p
    lb = np.minimum(lb, 0.0)
    ub = np.maximum(ub, 0.0)
    move = ub > lb
    d = np.zeros_like(p)
    if not move.any():
        return d
    L = np.linalg.cholesky(Hm[np.ix_(move, move)])
    b = -np.linalg.solve(L, g[move])
    res = lsq_linear(L.T, b, bounds=(lb[move], ub[move]), method="bvls", lsq_solver="exact")
    d[move] = res.x
    return d
