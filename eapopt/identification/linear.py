"""Linear estimators: ARX least squares, instrumental variables, Hannan-Rissanen,
kernel-regularised ARX and Steiglitz-McBride.

ARX and AR models are fitted by these directly; for ARMAX, OE and BJ they give the
starting points of the prediction-error NLP (:mod:`.starts`).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from eapopt._util.box_minimize import minimize_in_box
from eapopt._util.filtering import lfilter
from eapopt.data.iodata import IOData
from eapopt.identification.pem import reflect_poly, stable_poly

__all__ = ["arx_regressors", "arx_ls", "stabilize", "high_order", "iv_estimate", "hr_armax", "reduce_plant",
           "hr_arma", "regularized_arx", "steiglitz_mcbride", "tc_kernel"]


def arx_regressors(y, u, na: int, nb: int, nk: int, initial: str = "zero") -> tuple[np.ndarray, np.ndarray]:
    """Regression matrix and target of ``y(t) = phi(t)' theta + e(t)`` for ARX/AR.

    ``phi(t) = [-y(t-1) ... -y(t-na), u(t-nk) ... u(t-nk-nb+1)]``; theta is
    ``[a1..a_na, b0..b_{nb-1}]``.  With ``initial="zero"`` every sample is a row and
    the past before the record is zero; with ``"estimate"`` the first
    ``max(na, nk+nb-1)`` rows are dropped (equivalent to free initial conditions).
    """
    y = np.asarray(y, float)
    u = np.asarray(u, float)
    N = y.size
    cols = []
    for i in range(1, na + 1):
        cols.append(-np.r_[np.zeros(i), y[: N - i]])
    for i in range(nb):
        s = nk + i
        cols.append(np.r_[np.zeros(s), u[: N - s]] if s else u.copy())
    Phi = np.column_stack(cols) if cols else np.zeros((N, 0))
    if initial == "estimate":
        L = max(na, nk + nb - 1 if nb else 0)
        return Phi[L:], y[L:]
    return Phi, y


def arx_ls(experiments: Sequence[IOData], na: int, nb: int, nk: int, initial: str = "zero") -> np.ndarray:
    """Least-squares ARX (AR when ``nb = 0``) estimate over several experiments (normal equations)."""
    R, r = 0.0, 0.0
    for d in experiments:
        P, t = arx_regressors(d.y, d.u, na, nb, nk, initial)
        R = R + P.T @ P
        r = r + P.T @ t
    return _solve_normal(np.asarray(R, float), np.asarray(r, float))


def stabilize(p: np.ndarray) -> np.ndarray:
    """``p`` with its roots reflected inside radius 0.999 when it is not stable by a margin of 1e-3."""
    return reflect_poly(p, 0.999) if not stable_poly(p, 1e-3) else np.asarray(p, float)


def high_order(N: int, n: int) -> int:
    """Order of the high-order ARX of Hannan-Rissanen for ``n`` parameters and ``N`` samples."""
    return int(min(max(20, 4 * n), max(n + 1, N // 50)))


def iv_estimate(exps, na, nb, nk, A0, B0, iterations=2):
    """Instrumental variables with instruments simulated from the current model."""
    A, B = np.asarray(A0, float), np.asarray(B0, float)
    for _ in range(iterations):
        A = stabilize(A)
        Zs, Ps, ts = [], [], []
        for d in exps:
            x = lfilter(np.r_[np.zeros(nk), B], A, d.u)
            Z, _ = arx_regressors(x, d.u, na, nb, nk)
            P, t = arx_regressors(d.y, d.u, na, nb, nk)
            Zs.append(Z)
            Ps.append(P)
            ts.append(t)
        Z, P, t = np.vstack(Zs), np.vstack(Ps), np.concatenate(ts)
        try:
            th = np.linalg.solve(Z.T @ P, Z.T @ t)
        except np.linalg.LinAlgError:
            th = np.linalg.lstsq(Z.T @ P, Z.T @ t, rcond=None)[0]
        A, B = np.r_[1.0, th[:na]], th[na:]
    return A, B


def hr_armax(exps, na, nb, nc, nk):
    """Hannan-Rissanen: high-order ARX residuals as the e(t-i) regressors."""
    N = sum(d.n for d in exps)
    nh = high_order(N, na + nb + nc)
    th = arx_ls(exps, nh, nh, nk)
    Ah, Bh = np.r_[1.0, th[:nh]], th[nh:]
    Ps, ts = [], []
    for d in exps:
        ehat = lfilter(Ah, [1.0], d.y) - lfilter(np.r_[np.zeros(nk), Bh], [1.0], d.u)
        P, t = arx_regressors(d.y, d.u, na, nb, nk)
        E = np.column_stack([np.r_[np.zeros(i), ehat[: d.n - i]] for i in range(1, nc + 1)]) if nc else np.zeros((d.n, 0))
        Ps.append(np.hstack([P, E]))
        ts.append(t)
    Phi = np.vstack(Ps)
    th2 = _solve_normal(Phi.T @ Phi, Phi.T @ np.concatenate(ts))
    A, B, C = np.r_[1.0, th2[:na]], th2[na:na + nb], np.r_[1.0, th2[na + nb:]]
    return A, B, stabilize(C)


def reduce_plant(exps, nb, nf, nk, Ah, Bh):
    """Reduce a high-order plant Bh/Ah to (B, F) by equation error on its noise-free output."""
    sims = [IOData(t=d.t, u=d.u, y=lfilter(np.r_[np.zeros(nk), Bh], stabilize(Ah), d.u), Ts=d.Ts) for d in exps]
    th = arx_ls(sims, nf, nb, nk)
    return th[nf:], stabilize(np.r_[1.0, th[:nf]])


def hr_arma(vs, nc, nd):
    """ARMA(nd, nc) for the noise v: D v = C e, by Hannan-Rissanen."""
    if nc == 0 and nd == 0:
        return np.ones(1), np.ones(1)
    N = sum(v.size for v in vs)
    nh = high_order(N, nc + nd)
    Ps, ts = [], []
    for v in vs:
        P, t = arx_regressors(v, np.zeros_like(v), nh, 0, 0)
        Ps.append(P)
        ts.append(t)
    Phi = np.vstack(Ps)
    ah = np.r_[1.0, _solve_normal(Phi.T @ Phi, Phi.T @ np.concatenate(ts))]
    Ps, ts = [], []
    for v in vs:
        ehat = lfilter(ah, [1.0], v)
        cols = [-np.r_[np.zeros(i), v[: v.size - i]] for i in range(1, nd + 1)]
        cols += [np.r_[np.zeros(i), ehat[: v.size - i]] for i in range(1, nc + 1)]
        Ps.append(np.column_stack(cols))
        ts.append(v)
    Phi = np.vstack(Ps)
    th = _solve_normal(Phi.T @ Phi, Phi.T @ np.concatenate(ts))
    D, C = np.r_[1.0, th[:nd]], np.r_[1.0, th[nd:]]
    return stabilize(C), stabilize(D)


# ----------------------------------------------------- kernel-regularised ARX
def tc_kernel(n: int, c: float, lam: float) -> np.ndarray:
    """The tuned/correlated (TC) kernel ``K_ij = c lam^max(i, j)``, i, j = 1..n (Chen, Ohlsson, Ljung 2012)."""
    k = np.arange(1, n + 1)
    return c * lam ** np.maximum.outer(k, k)


def _stacked_regression(exps, na: int, nb: int, nk: int):
    """(R = Phi'Phi, r = Phi'y, y'y, N) of the ARX regression over every experiment."""
    R, r, yy, N = 0.0, 0.0, 0.0, 0
    for d in exps:
        P, t = arx_regressors(d.y, d.u, na, nb, nk)
        R = R + P.T @ P
        r = r + P.T @ t
        yy += float(t @ t)
        N += t.size
    return np.asarray(R), np.asarray(r), yy, N


def regularized_arx(exps: Sequence[IOData], n: int, nk: int) -> tuple[np.ndarray, np.ndarray]:
    """ARX(n, n, nk) with a TC-kernel prior on A's and B's coefficients: ``(A, B)``.

    The prior ``theta ~ N(0, blockdiag(K_A, K_B))`` (:func:`tc_kernel`, one (c, lam) per
    polynomial) makes the estimate of a high order well posed: it is the posterior mean
    ``(sigma^2 K^-1 + Phi'Phi)^-1 Phi'y``.  The four hyperparameters maximise the marginal
    likelihood of y (empirical Bayes, as MATLAB's ``arxRegul``); sigma^2 is the least-squares
    residual variance.  Chen, Ohlsson and Ljung, *On the estimation of transfer functions,
    regularizations and Gaussian processes - revisited*, Automatica 48 (2012).
    """
    R, r, yy, N = _stacked_regression(exps, n, n, nk)
    m = 2 * n
    th_ls = _solve_normal(R, r)
    # sigma^2 floored at rounding level relative to y's power: on noise-free data the residual is
    # rounding only, and R / sigma^2 would overflow the posterior's Cholesky factor
    s2 = max((yy - 2 * th_ls @ r + th_ls @ R @ th_ls) / max(N - m, 1), 1e-12 * yy / max(N, 1), 1e-300)

    def kernel(h):
        lam_a, lam_b = (0.5 + 0.499 / (1 + math.exp(-min(max(v, -50.0), 50.0))) for v in (h[1], h[3]))
        K = np.zeros((m, m))
        K[:n, :n] = tc_kernel(n, math.exp(min(h[0], 700.0)), lam_a)
        K[n:, n:] = tc_kernel(n, math.exp(min(h[2], 700.0)), lam_b)
        return K

    def posterior(h):
        """(L, M chol, x): K = L L', M = I + L'RL/s2, x = the posterior mean."""
        L = np.linalg.cholesky(kernel(h) + 1e-12 * np.eye(m))
        Mc = np.linalg.cholesky(np.eye(m) + L.T @ R @ L / s2)
        z = np.linalg.solve(Mc.T, np.linalg.solve(Mc, L.T @ r / s2))
        return Mc, L @ z

    def nll(h):
        try:
            with np.errstate(all="ignore"):
                Mc, x = posterior(h)
                v = (yy - r @ x) / s2 + 2.0 * float(np.sum(np.log(np.diag(Mc))))
        except (np.linalg.LinAlgError, ValueError):
            return 1e300
        # -2 log p(y) up to constants: (y'y - r'x)/s2 + log det(I + L'RL/s2)
        return float(v) if math.isfinite(v) else 1e300

    scale_a = max(float(np.mean(th_ls[:n] ** 2)), 1e-300)
    scale_b = max(float(np.mean(th_ls[n:] ** 2)), 1e-300)
    h0 = np.array([math.log(scale_a), 0.0, math.log(scale_b), 0.0])
    box = [(h0[0] - 30, h0[0] + 30), (-12.0, 12.0), (h0[2] - 30, h0[2] + 30), (-12.0, 12.0)]
    res = minimize_in_box(nll, h0, box, max_iter=60)
    h = res.x if np.isfinite(res.fun) and res.fun <= nll(h0) else h0
    try:
        _, x = posterior(h)
    except np.linalg.LinAlgError:  # a prior too weak to matter: the least-squares estimate is the mean
        x = th_ls
    return np.r_[1.0, x[:n]], x[n:]


def steiglitz_mcbride(exps: Sequence[IOData], nb: int, nf: int, nk: int, F0=None,
                      iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Output-error plant ``(B, F)`` by Steiglitz-McBride: ARX least squares on data prefiltered by 1/F.

    Each iteration filters u and y by the previous ``1/F`` (stabilised) and solves the
    equation-error problem; at a fixed point the equation error is the output error.  The
    iteration need not converge (on narrow-band data it wanders), so the iterate with the
    smallest output error ``sum (y - B/F u)^2`` is returned; it stops early when F changes by
    less than 1e-10.
    """
    F = np.ones(1) if F0 is None else np.asarray(F0, float)
    best, best_err = None, math.inf
    num_shift = np.zeros(nk)
    for _ in range(int(iterations)):
        Fs = stabilize(F)
        R, r = 0.0, 0.0
        for d in exps:
            P, t = arx_regressors(lfilter([1.0], Fs, d.y), lfilter([1.0], Fs, d.u), nf, nb, nk)
            R = R + P.T @ P
            r = r + P.T @ t
        th = _solve_normal(np.asarray(R), np.asarray(r))
        Fn, B = np.r_[1.0, th[:nf]], th[nf:]
        Fst = stabilize(Fn)
        with np.errstate(all="ignore"):
            err = sum(float(np.sum((d.y - lfilter(np.r_[num_shift, B], Fst, d.u)) ** 2)) for d in exps)
        if math.isfinite(err) and err < best_err:
            best, best_err = (B.copy(), Fst), err
        done = Fn.size == F.size and np.max(np.abs(Fn - F)) < 1e-10
        F = Fn
        if done:
            break
    return best if best is not None else (B, stabilize(F))


def _solve_normal(R: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``R x = r`` for a Gram matrix ``R = Phi'Phi``: Cholesky of the Jacobi-scaled matrix.

    About 50x faster than an SVD of ``Phi`` for the high-order ARX of the starts; a singular
    (not positive definite) ``R`` falls back to the minimum-norm least-squares solution.  The
    two triangular systems are solved by ``numpy.linalg.solve`` (``scipy.linalg`` costs a
    quarter of a second to import, and these matrices have a few dozen columns).
    """
    if R.size == 0:
        return np.zeros(0)
    d = np.sqrt(np.maximum(np.diag(R), 1e-300))
    Rs = R / np.outer(d, d)
    try:
        L = np.linalg.cholesky(Rs)
        return np.linalg.solve(L.T, np.linalg.solve(L, r / d)) / d
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(Rs, r / d, rcond=None)[0] / d
