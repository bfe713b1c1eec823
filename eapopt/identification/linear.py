"""Linear estimators: ARX least squares, instrumental variables, Hannan-Rissanen.

ARX and AR models are fitted by these directly; for ARMAX, OE and BJ they give the
starting points of the prediction-error NLP (:mod:`.starts`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.signal import lfilter

from ..data import IOData
from .pem import reflect_poly, stable_poly

__all__ = ["arx_regressors", "arx_ls", "stabilize", "high_order", "iv_estimate", "hr_armax", "reduce_plant",
           "hr_arma"]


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
    """Least-squares ARX (AR when ``nb = 0``) estimate over several experiments."""
    Ps, ts = [], []
    for d in experiments:
        P, t = arx_regressors(d.y, d.u, na, nb, nk, initial)
        Ps.append(P)
        ts.append(t)
    Phi = np.vstack(Ps)
    tgt = np.concatenate(ts)
    theta, *_ = np.linalg.lstsq(Phi, tgt, rcond=None)
    return theta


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
    th2 = np.linalg.lstsq(np.vstack(Ps), np.concatenate(ts), rcond=None)[0]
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
    ah = np.r_[1.0, np.linalg.lstsq(np.vstack(Ps), np.concatenate(ts), rcond=None)[0]]
    Ps, ts = [], []
    for v in vs:
        ehat = lfilter(ah, [1.0], v)
        cols = [-np.r_[np.zeros(i), v[: v.size - i]] for i in range(1, nd + 1)]
        cols += [np.r_[np.zeros(i), ehat[: v.size - i]] for i in range(1, nc + 1)]
        Ps.append(np.column_stack(cols))
        ts.append(v)
    th = np.linalg.lstsq(np.vstack(Ps), np.concatenate(ts), rcond=None)[0]
    D, C = np.r_[1.0, th[:nd]], np.r_[1.0, th[nd:]]
    return stabilize(C), stabilize(D)
