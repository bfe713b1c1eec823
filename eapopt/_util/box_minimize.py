"""A small bound-constrained quasi-Newton minimiser for smooth functions of a few variables.

The empirical-Bayes hyperparameters of the regularised ARX start (four of them) are the only
minimisation a default fit does outside its own Gauss-Newton solver; ``scipy.optimize`` would
cost a third of a second to import for it, more than the minimisation itself.  This is projected
BFGS with central-difference gradients and an Armijo backtracking search along the projected
path (Bertsekas, *Nonlinear Programming*, 2nd ed., 2.3): enough for a handful of smooth,
well-scaled variables in a box, and no more is claimed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

__all__ = ["BoxMinimum", "minimize_in_box"]


@dataclass(frozen=True)
class BoxMinimum:
    """The result of :func:`minimize_in_box`.

    Attributes
    ----------
    x : numpy.ndarray
        The best point found, inside the box.
    fun : float
        ``f(x)``.
    iterations : int
        Quasi-Newton iterations taken.
    converged : bool
        True when the projected gradient or the step fell below the tolerance.
    """

    x: np.ndarray
    fun: float
    iterations: int
    converged: bool


def _gradient(f, x, fx, lo, hi, h):
    g = np.empty_like(x)
    for i in range(x.size):
        step = h * max(1.0, abs(x[i]))
        up, down = x.copy(), x.copy()
        up[i] = min(x[i] + step, hi[i])
        down[i] = max(x[i] - step, lo[i])
        f_up = f(up) if up[i] > x[i] else fx
        f_down = f(down) if down[i] < x[i] else fx
        g[i] = (f_up - f_down) / max(up[i] - down[i], 1e-300)
    return g


def minimize_in_box(f: Callable[[np.ndarray], float], x0: Sequence[float],
                    bounds: Sequence[tuple[float, float]], max_iter: int = 60,
                    tol: float = 1e-8) -> BoxMinimum:
    """Minimise a smooth ``f`` over the box ``lo <= x <= hi`` from ``x0``.

    Parameters
    ----------
    f : callable
        ``f(x) -> float``; non-finite values are treated as +inf (the step is shortened).
    x0 : sequence of float
        Start, projected into the box.
    bounds : sequence of (float, float)
        ``(lo, hi)`` per variable.
    max_iter : int, optional
        Iteration limit.
    tol : float, optional
        Stop when the projected gradient's largest entry or the step is below ``tol`` (relative to
        ``max(1, |f|)`` and ``max(1, |x|)``).

    Returns
    -------
    BoxMinimum
        The best point seen (never worse than the projected start).
    """
    lo = np.array([b[0] for b in bounds], float)
    hi = np.array([b[1] for b in bounds], float)
    x = np.clip(np.asarray(x0, float), lo, hi)

    def value(z):
        v = float(f(z))
        return v if math.isfinite(v) else math.inf

    fx = value(x)
    h_fd = 1e-6
    g = _gradient(value, x, fx, lo, hi, h_fd)
    H = np.eye(x.size)  # inverse-Hessian approximation
    converged = False
    iterations = 0
    free_before = None
    while iterations < int(max_iter):
        iterations += 1
        pg = x - np.clip(x - g, lo, hi)
        if np.max(np.abs(pg)) <= tol * max(1.0, abs(fx)):
            converged = True
            break
        free = ~(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))
        if free_before is not None and np.any(free != free_before):
            H = np.eye(x.size)  # the active set changed: the curvature pairs mix the two faces
        free_before = free
        d = np.zeros_like(x)
        Hf = H[np.ix_(free, free)]
        d[free] = -Hf @ g[free]
        if g @ d >= 0:  # not a descent direction: restart from steepest descent
            H = np.eye(x.size)
            d = np.where(free, -g, 0.0)
        t = 1.0
        accepted = False
        for _ in range(40):
            x_new = np.clip(x + t * d, lo, hi)
            f_new = value(x_new)
            if f_new <= fx + 1e-4 * float(g @ (x_new - x)):
                accepted = True
                break
            t *= 0.5
        if not accepted:
            converged = True  # no decrease along the projected path: a minimum to working precision
            break
        s = x_new - x
        g_new = _gradient(value, x_new, f_new, lo, hi, h_fd)
        yv = np.where(free, g_new - g, 0.0)  # curvature of the free face only
        small_step = np.max(np.abs(s)) <= tol * max(1.0, float(np.max(np.abs(x))))
        x, fx, g = x_new, f_new, g_new
        if small_step:
            converged = True
            break
        sy = float(s @ yv)
        if sy > 1e-12 * float(np.linalg.norm(s) * np.linalg.norm(yv)):
            rho = 1.0 / sy
            V = np.eye(x.size) - rho * np.outer(s, yv)
            H = V @ H @ V.T + rho * np.outer(s, s)
    return BoxMinimum(x, fx, iterations, converged)
