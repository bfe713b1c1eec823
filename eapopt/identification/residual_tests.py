"""Residual analysis: whiteness of the prediction errors and independence from the input.

Two classical tests (Ljung, *System Identification*, 2nd ed., sec. 16.6):

* **autocorrelation** of the residuals ``r_e(tau) = R_e(tau)/R_e(0)`` for lags
  ``1..M``; per-lag 99% bounds ``+-z/sqrt(N)`` (``z = 2.576``) and the portmanteau
  statistic ``Q = N sum r_e(tau)^2 ~ chi2(M)`` for the verdict;
* **cross-correlation** with the input ``r_eu(tau) = R_eu(tau)/sqrt(R_e(0) R_u(0))``
  for lags ``-M..M`` (positive lag: ``u`` leads ``e``), per-lag 99% bounds
  ``+-z sqrt(P/N)`` with ``P = sum_k r_e(k) r_u(k)``, and for the verdict the
  quadratic statistic ``zeta = N r^T R_u^-1 r ~ chi2(M+1)`` over lags ``0..M``, which
  accounts for the correlation between lags that a slowly varying input (a chirp)
  creates.

A test *passes* when its statistic is below the 99% quantile.  The per-lag bounds
are reported for the plots; a single lag crossing them is not a rejection on its
own (with 25 lags about one in five white sequences crosses a 99% bound somewhere).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from eapopt._util.quantiles import chi2_quantile, normal_quantile

__all__ = ["ResidualAnalysis", "residual_analysis", "xcorr"]


def xcorr(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """``R_ab(tau) = (1/N) sum_t a(t) b(t - tau)`` for ``tau = -max_lag..max_lag``."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    N = a.size
    out = np.empty(2 * max_lag + 1)
    for i, tau in enumerate(range(-max_lag, max_lag + 1)):
        if tau >= 0:
            out[i] = a[tau:] @ b[: N - tau] / N
        else:
            out[i] = a[: N + tau] @ b[-tau:] / N
    return out


@dataclass(frozen=True)
class ResidualAnalysis:
    """Outcome of :func:`residual_analysis` (correlations normalised to 1 at lag 0).

    Attributes
    ----------
    n : int
        Number of residuals.
    max_lag : int
        Largest lag tested (M).
    confidence : float
        Level of the tests (0.99).
    lags : ndarray
        Lags 1..M of the autocorrelation.
    autocorr : ndarray
        Normalised residual autocorrelation at ``lags``.
    auto_bound : float
        The per-lag confidence bound ``z/sqrt(N)``.
    auto_stat, auto_threshold : float
        The portmanteau statistic Q and its chi-square quantile.
    auto_pass : bool
        Whiteness not rejected (Q below the quantile).
    cross_lags : ndarray
        Lags -M..M of the cross-correlation with the input.
    crosscorr : ndarray
        Normalised residual-input cross-correlation at ``cross_lags``.
    cross_bound : float
        The per-lag confidence bound.
    cross_stat, cross_threshold : float
        The quadratic statistic zeta and its chi-square quantile.
    cross_pass : bool
        Independence from the input not rejected.
    has_input : bool
        Whether an input was given (a time series has no cross test).
    """

    n: int
    max_lag: int
    confidence: float
    lags: np.ndarray
    autocorr: np.ndarray
    auto_bound: float
    auto_stat: float
    auto_threshold: float
    auto_pass: bool
    cross_lags: np.ndarray
    crosscorr: np.ndarray
    cross_bound: float
    cross_stat: float
    cross_threshold: float
    cross_pass: bool
    has_input: bool

    @property
    def passed(self) -> bool:
        return bool(self.auto_pass and (self.cross_pass or not self.has_input))

    @property
    def verdict(self) -> str:
        a = "white" if self.auto_pass else "NOT white"
        s = (f"residuals {a} (Q = {self.auto_stat:.3g}, 99% limit {self.auto_threshold:.3g}, "
             f"{int(np.sum(np.abs(self.autocorr) > self.auto_bound))}/{self.max_lag} lags outside bounds)")
        if self.has_input:
            c = "independent of the input" if self.cross_pass else "CORRELATED with the input"
            s += (f"; {c} (zeta = {self.cross_stat:.3g}, 99% limit {self.cross_threshold:.3g})")
        return ("PASS: " if self.passed else "FAIL: ") + s

    def to_dict(self) -> dict:
        d = asdict(self)
        d["passed"] = self.passed
        d["verdict"] = self.verdict
        return d


def residual_analysis(
    e_list: Sequence[np.ndarray],
    u_list: Sequence[np.ndarray] | None = None,
    *,
    max_lag: int = 25,
    confidence: float = 0.99,
    skip: int = 0,
) -> ResidualAnalysis:
    """Whiteness and input-independence tests of residuals (several experiments pooled).

    Parameters
    ----------
    e_list, u_list : sequences of arrays
        Residuals and inputs per experiment (``u_list`` None for time series).
    max_lag : int
        Largest lag M.
    confidence : float
        Level of the bounds and tests (0.99).
    skip : int
        Initial samples of each experiment left out (predictor transient).
    """
    es = [np.asarray(e, float)[skip:] for e in e_list]
    us = None if u_list is None else [np.asarray(u, float)[skip:] for u in u_list]
    N = int(sum(e.size for e in es))
    M = int(max(1, min(max_lag, N // 4)))
    z = normal_quantile(0.5 + confidence / 2)
    Re = np.zeros(2 * M + 1)
    for e in es:
        Re += xcorr(e, e, M) * e.size
    Re /= N
    re = Re[M + 1:] / Re[M] if Re[M] > 0 else np.zeros(M)
    Q = float(N * np.sum(re ** 2))
    q_thr = chi2_quantile(confidence, M)
    lags = np.arange(1, M + 1)
    if us is not None and any(np.ptp(u) > 0 for u in us):
        Reu = np.zeros(2 * M + 1)
        Ru = np.zeros(2 * M + 1)
        for e, u in zip(es, us):
            uc = u - u.mean()
            Reu += xcorr(e, uc, M) * e.size
            Ru += xcorr(uc, uc, M) * e.size
        Reu /= N
        Ru /= N
        norm = np.sqrt(max(Re[M], 1e-300) * max(Ru[M], 1e-300))
        reu = Reu / norm
        ru = Ru / max(Ru[M], 1e-300)
        ref = Re / max(Re[M], 1e-300)
        P = float(np.sum(ref * ru))
        cb = z * np.sqrt(max(P, 1e-12) / N)
        # quadratic test over lags 0..M (e(t) against u(t-tau))
        r = reu[M:]
        idx = np.abs(np.subtract.outer(np.arange(M + 1), np.arange(M + 1)))
        Rmat = ru[M + idx]
        w, V = np.linalg.eigh(Rmat)
        keep = w > 1e-10 * w.max()
        dof = int(keep.sum())
        proj = V[:, keep].T @ r
        zeta = float(N * np.sum(proj ** 2 / w[keep]))
        c_thr = chi2_quantile(confidence, dof)
        c_pass = zeta < c_thr
        has_u = True
    else:
        reu = np.zeros(2 * M + 1)
        cb = z / np.sqrt(N)
        zeta, c_thr, c_pass, has_u = 0.0, 0.0, True, False
    out = ResidualAnalysis(
        n=N, max_lag=M, confidence=confidence, lags=lags, autocorr=re, auto_bound=z / np.sqrt(N),
        auto_stat=Q, auto_threshold=q_thr, auto_pass=bool(Q < q_thr),
        cross_lags=np.arange(-M, M + 1), crosscorr=reu, cross_bound=float(cb),
        cross_stat=zeta, cross_threshold=c_thr, cross_pass=bool(c_pass), has_input=has_u,
    )
    for a in (out.lags, out.autocorr, out.cross_lags, out.crosscorr):
        a.setflags(write=False)
    return out
