"""An independent ARMAX prediction-error fit with scipy, the reference of tests and benchmarks.

``scipy.optimize.least_squares`` (Levenberg-Marquardt) on the one-step prediction errors
``e = (A y - q^-nk B u) / C`` computed with ``lfilter``, with the analytic Jacobian
(the regressors filtered by 1/C).  Nothing of eapopt's PEM is used.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter


def scipy_armax_pem(y, u, th0, na: int, nb: int, nc: int, nk: int, **ls_options):
    """Fit ARMAX from ``th0 = (a1.., b0.., c1..)``; return (theta, mean squared residual)."""
    y = np.asarray(y, float)
    u = np.asarray(u, float)
    N = y.size

    def parts(th):
        return np.r_[1, th[:na]], np.r_[np.zeros(nk), th[na:na + nb]], np.r_[1, th[na + nb:]]

    def res(th):
        A, B, C = parts(th)
        with np.errstate(over="ignore", invalid="ignore"):  # an LM trial step may make C unstable
            return lfilter(A, C, y) - lfilter(B, C, u)

    def jac(th):
        A, B, C = parts(th)
        e = res(th)
        yf, uf, ef = lfilter([1], C, y), lfilter([1], C, u), lfilter([1], C, e)

        def sh(x, k):
            return np.r_[np.zeros(k), x[: N - k]]

        cols = [sh(yf, i) for i in range(1, na + 1)] + [-sh(uf, nk + i) for i in range(nb)]
        cols += [-sh(ef, i) for i in range(1, nc + 1)]
        return np.column_stack(cols)

    r = least_squares(res, np.asarray(th0, float), jac=jac, method="lm", **ls_options)
    return r.x, float(np.mean(r.fun ** 2))


def scipy_oe_pem(y, u, th0, nb: int, nf: int, nk: int, **ls_options):
    """Fit OE ``y = q^-nk B/F u + e`` from ``th0 = (b0.., f1..)``; return (theta, mean squared residual).

    The residual is ``y - w`` with ``w = q^-nk B/F u``; its Jacobian columns are ``-q^-(nk+i) u / F``
    and ``q^-i w / F``.
    """
    y = np.asarray(y, float)
    u = np.asarray(u, float)
    N = y.size

    def parts(th):
        return np.r_[np.zeros(nk), th[:nb]], np.r_[1, th[nb:nb + nf]]

    def sim(th):
        B, F = parts(th)
        with np.errstate(over="ignore", invalid="ignore"):
            return lfilter(B, F, u)

    def res(th):
        return y - sim(th)

    def jac(th):
        _, F = parts(th)
        uf, wf = lfilter([1], F, u), lfilter([1], F, sim(th))

        def sh(x, k):
            return np.r_[np.zeros(k), x[: N - k]]

        return np.column_stack([-sh(uf, nk + i) for i in range(nb)] + [sh(wf, i) for i in range(1, nf + 1)])

    r = least_squares(res, np.asarray(th0, float), jac=jac, method="lm", **ls_options)
    return r.x, float(np.mean(r.fun ** 2))
