"""Identification of a Hammerstein model ``y = q^-nk B/F Gamma[u] + e`` with a Prandtl-Ishlinskii ``Gamma``.

The play outputs ``z_i = play_{r_i}[u]`` are functions of the input alone, so once the thresholds
``r_i`` are spread over the input range (:func:`~eapopt.models.hysteresis.spread_thresholds`) the
model is a structured multi-input output-error model ``y = q^-nk B/F sum_i w_i z_i + e``.  It is
fitted in three steps:

1. a Steiglitz-McBride iteration on the unstructured multi-input OE model (one ``B_i`` per play,
   a shared ``F``), linear least squares on prefiltered signals;
2. the rank-one factorisation ``B_i = w_i B`` of its coefficients (SVD), projected onto
   ``w >= 0``, and, as a second start, the linear model (``w = (1, 0, ...)``);
3. the bounded prediction-error NLP in ``(B, F, w_1..w_n)`` with ``w_0 = 1 - sum w_i`` (the scale
   is carried by ``G``: ``Gamma`` has final slope 1) by the Gauss-Newton/Levenberg-Marquardt
   solver of :mod:`.solver`, with box bounds ``w_i >= 0``, ``w_0 > 0`` and a stable ``F``.

``n_plays = "auto"`` (and OE orders when none are given) are chosen by the validation fit when
validation data are given, else by BIC.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np
from scipy.signal import lfilter

from eapopt._util.casadi_backend import SolverInfo
from eapopt._util.threads import one_blas_thread
from eapopt.data.iodata import ExperimentSet, IOData, as_experiments
from eapopt.errors import IdentificationError
from eapopt.identification.diagnostics import no_identifiability
from eapopt.identification.operating_point import remove_operating_points
from eapopt.identification.residual_tests import residual_analysis
from eapopt.identification.result import Candidate, FitResult, FitSignals, Identifiability, ValidationFit
from eapopt.identification.solver import GNResult, gauss_newton
from eapopt.identification.validation import free_response_fit, is_step_like, nrmse_fit, pooled_fit
from eapopt.models.hysteresis import HammersteinModel, PIOperator, play_outputs, spread_thresholds
from eapopt.models.polynomial import PolynomialModel

__all__ = ["HysteresisEstimate", "fit_hammerstein", "count_reversals", "N_PLAYS_GRID", "ORDER_GRID",
           "MIN_INITIAL_WEIGHT"]

#: The numbers of plays ``n_plays = "auto"`` tries.
N_PLAYS_GRID = (1, 2, 3, 4, 6, 8, 10, 12)
#: The OE orders ``(nb, nf, nk)`` tried when none are given.
ORDER_GRID = tuple((n, n, nk) for nk in (0, 1) for n in (1, 2, 3, 4))
#: ``w_0`` (the slope right after a reversal) is kept above this: the inverse needs ``w_0 > 0``.
MIN_INITIAL_WEIGHT = 1e-3
_REVERSAL_BAND = 0.05
_ALS_ROUNDS = 8  # a reversal counts when the input travels back by this fraction of its range


@dataclass(frozen=True)
class HysteresisEstimate:
    """The identified hysteresis of a :class:`~eapopt.identification.result.FitResult`.

    Attributes
    ----------
    n_plays : int
        The number of play operators.
    thresholds : tuple of float
        Their thresholds (input units).
    weights : tuple of float
        Their weights (sum 1).
    weight_std : tuple of float
        The weights' standard errors (``w_0``'s through the constraint ``sum w = 1``).
    ratio : float
        The hysteresis ratio: the widest gap between the branches of the major loop over its range.
    ratio_std : float
        Its standard error (delta method).
    input_range : tuple of float
        The estimation input's range.
    reversals : int
        The input's reversals (by more than 5 % of its range) in the estimation data.
    selection : str
        How the number of plays (and the orders) were chosen.
    tried : tuple of dict
        Every ``(n_plays, orders)`` tried: BIC, estimation and validation fits.
    """

    n_plays: int
    thresholds: tuple[float, ...]
    weights: tuple[float, ...]
    weight_std: tuple[float, ...]
    ratio: float
    ratio_std: float
    input_range: tuple[float, float]
    reversals: int
    selection: str
    tried: tuple[dict, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field."""
        return {"n_plays": self.n_plays, "thresholds": list(self.thresholds), "weights": list(self.weights),
                "weight_std": list(self.weight_std), "ratio": self.ratio, "ratio_std": self.ratio_std,
                "input_range": list(self.input_range), "reversals": self.reversals, "selection": self.selection,
                "tried": [dict(t) for t in self.tried]}

    def describe(self) -> str:
        """One line: the plays and the hysteresis ratio with its uncertainty."""
        return (f"Prandtl-Ishlinskii operator, {self.n_plays} plays ({self.selection}); hysteresis ratio "
                f"{100 * self.ratio:.3g} +- {100 * self.ratio_std:.2g} % of the range")


def count_reversals(u, band: float = _REVERSAL_BAND) -> int:
    """Reversals of ``u`` by more than ``band`` times its range (a play of that width filters noise).

    Parameters
    ----------
    u : array_like
        The input.
    band : float
        The fraction of the range the input must travel back for a reversal to count.
    """
    u = np.asarray(u, dtype=float)
    span = float(np.ptp(u)) if u.size else 0.0
    if not span > 0:
        return 0
    z = play_outputs(u, [0.5 * band * span])[:, 0]
    dz = np.diff(z)
    s = np.sign(dz[dz != 0])
    return int(np.count_nonzero(np.diff(s) != 0))


# ------------------------------------------------------------------ the problem
class _Problem:
    """The structured multi-input OE problem on a set of experiments, for fixed thresholds."""

    def __init__(self, exps: Sequence[IOData], thresholds: Sequence[float], nb: int, nf: int, nk: int):
        self.exps, self.r = list(exps), np.asarray(thresholds, float)
        self.nb, self.nf, self.nk, self.n = int(nb), int(nf), int(nk), len(thresholds)
        self.Z = [play_outputs(d.u, self.r) for d in self.exps]
        self.y = np.concatenate([d.y for d in self.exps])
        self.n_p = self.nb + self.nf + self.n - 1

    def split(self, p):
        p = np.asarray(p, float)
        b, f, wr = p[: self.nb], p[self.nb: self.nb + self.nf], p[self.nb + self.nf:]
        return b, np.concatenate([[1.0], f]), np.concatenate([[1.0 - wr.sum()], wr])

    def theta(self, b, F, w) -> np.ndarray:
        return np.concatenate([b, F[1:], w[1:]])

    def simulate_parts(self, p):
        b, F, w = self.split(p)
        num = np.concatenate([np.zeros(self.nk), b])
        return [lfilter(num, F, Z @ w) for Z in self.Z], (b, F, w, num)

    def evaluate(self, p) -> tuple[np.ndarray, np.ndarray]:
        b, F, w = self.split(p)
        num = np.concatenate([np.zeros(self.nk), b])
        es, Js = [], []
        for Z, d in zip(self.Z, self.exps):
            v = Z @ w
            x = lfilter([1.0], F, v)
            ys = lfilter(num, [1.0], x)
            J = np.empty((d.n, self.n_p))
            for j in range(self.nb):
                J[:, j] = -_shift(x, self.nk + j)
            xs = lfilter([1.0], F, ys)
            for j in range(self.nf):
                J[:, self.nb + j] = _shift(xs, j + 1)
            if self.n > 1:
                J[:, self.nb + self.nf:] = -lfilter(num, F, Z[:, 1:] - Z[:, :1], axis=0)
            es.append(d.y - ys)
            Js.append(J)
        return np.concatenate(es), np.vstack(Js)

    def project(self, p):
        _, F, w = self.split(p)
        if w[0] < MIN_INITIAL_WEIGHT or (self.nf and np.max(np.abs(np.roots(F))) >= 1 - 1e-9):
            return None, False
        return p, False

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(self.n_p, -np.inf)
        lo[self.nb + self.nf:] = 0.0
        return lo, np.full(self.n_p, np.inf)

    def model(self, p, lam: float, units, Ts: float, input_range) -> HammersteinModel:
        b, F, w = self.split(p)
        lin = PolynomialModel("oe", Ts, B=b, F=F, nk=self.nk, noise_variance=lam, name="oe part", units=units)
        return HammersteinModel(PIOperator(tuple(self.r), tuple(w)), lin, input_range, name="hammerstein fit")

    # ----------------------------------------------------------------- starts
    def starts(self) -> list[tuple[str, np.ndarray]]:
        """Alternating least squares from the Steiglitz-McBride estimate's ``F`` and rank-one factor, and
        the linear model (``w = (1, 0, ...)``) with its own Steiglitz-McBride ``F`` and ``B``."""
        out = []
        F, beta = _steiglitz_mcbride([Z for Z in self.Z], self.exps, self.nb, self.nf, self.nk)
        U, s, Vt = np.linalg.svd(beta, full_matrices=False)
        w = U[:, 0] * np.sign(U[:, 0].sum() or 1.0)
        w = np.maximum(w, 0.0)
        if w.sum() > 0:
            w = self._feasible(w / w.sum())
            b = self._refit_b(F, w)
            for _ in range(_ALS_ROUNDS):
                w = self._refit_w(F, b)
                b = self._refit_b(F, w)
            out.append(("rank-one", self.theta(b, F, w)))
        w_lin = np.zeros(self.n)
        w_lin[0] = 1.0
        F1, beta1 = _steiglitz_mcbride([Z[:, :1] for Z in self.Z], self.exps, self.nb, self.nf, self.nk)
        out.append(("linear", self.theta(beta1[0], F1, w_lin)))
        return out

    @staticmethod
    def _feasible(w: np.ndarray) -> np.ndarray:
        w = w.copy()
        w[0] = max(w[0], 10 * MIN_INITIAL_WEIGHT)
        return w / w.sum()

    def _refit_b(self, F, w) -> np.ndarray:
        """B by least squares with F and w fixed (the OE model is linear in B then)."""
        cols, ys = [], []
        for Z, d in zip(self.Z, self.exps):
            x = lfilter([1.0], F, Z @ w)
            cols.append(np.column_stack([_shift(x, self.nk + j) for j in range(self.nb)]))
            ys.append(d.y)
        return _lsq(np.vstack(cols), np.concatenate(ys))

    def _refit_w(self, F, b) -> np.ndarray:
        """The weights by non-negative least squares with F and B fixed, scaled to sum 1."""
        from scipy.optimize import nnls

        num = np.concatenate([np.zeros(self.nk), b])
        X = np.vstack([lfilter(num, F, Z, axis=0) for Z in self.Z])
        L = _cholesky(X.T @ X)
        w, _ = nnls(L.T, np.linalg.solve(L, X.T @ self.y))
        return self._feasible(w) if w.sum() > 0 else np.eye(1, self.n)[0]


def _cholesky(H: np.ndarray) -> np.ndarray:
    """The Cholesky factor of a Gram matrix, with a relative ridge of 1e-12 so that collinear plays factor."""
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    Hs = H / np.outer(d, d) + 1e-12 * np.eye(H.shape[0])
    return np.linalg.cholesky(Hs) * d[:, None]


def _lsq(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares by the normal equations (the regressors are few; a tall QR costs far more)."""
    L = _cholesky(X.T @ X)
    return np.linalg.solve(L.T, np.linalg.solve(L, X.T @ y))


def _shift(x: np.ndarray, k: int) -> np.ndarray:
    """``q^-k x`` from rest."""
    if k == 0:
        return x
    out = np.zeros_like(x)
    out[k:] = x[:-k]
    return out


def _stable(F: np.ndarray) -> np.ndarray:
    """``F`` with its roots outside the unit circle reflected inside (and kept just inside it)."""
    if F.size <= 1:
        return F
    roots = np.roots(F)
    big = np.abs(roots) >= 0.999
    if not big.any():
        return F
    roots[big] = 0.999 * roots[big] / np.abs(roots[big])
    return np.real(np.poly(roots))


def _steiglitz_mcbride(Zs, exps, nb, nf, nk, iterations: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """``(F, beta)``: the multi-input OE ``y = sum_i q^-nk B_i/F z_i`` by Steiglitz-McBride; ``beta[i]`` is ``B_i``."""
    n_in = Zs[0].shape[1]
    F = np.ones(1 + nf) if nf == 0 else np.concatenate([[1.0], np.zeros(nf)])
    beta = np.zeros((n_in, nb))
    for _ in range(iterations):
        rows, ys = [], []
        for Z, d in zip(Zs, exps):
            yf = lfilter([1.0], F, d.y)
            Zf = lfilter([1.0], F, Z, axis=0)
            cols = [-_shift(yf, j + 1) for j in range(nf)]
            cols += [_shift(Zf[:, i], nk + j) for i in range(n_in) for j in range(nb)]
            rows.append(np.column_stack(cols))
            ys.append(yf)
        theta = _lsq(np.vstack(rows), np.concatenate(ys))
        F = _stable(np.concatenate([[1.0], theta[:nf]]))
        beta = theta[nf:].reshape(n_in, nb)
    return F, beta


# ------------------------------------------------------------------- one fit
@dataclass(frozen=True)
class _Fit:
    """One ``(n_plays, orders)``: its start, scored, and (once polished) the solver's result."""

    prob: _Problem
    start: str
    p: np.ndarray
    sse: float
    bic: float
    fit_percent: float
    validation_fit: float
    res: GNResult | None = None
    cands: tuple[tuple[str, GNResult], ...] = ()


def _scored(prob: _Problem, vexps, name: str, p, res: GNResult | None = None, cands=()) -> _Fit:
    """Simulation fits and BIC of the point ``p`` of ``prob``."""
    ys, _ = prob.simulate_parts(p)
    y = [d.y for d in prob.exps]
    sse = float(sum(np.sum((a - b) ** 2) for a, b in zip(y, ys)))
    N = prob.y.size
    bic = N * math.log(max(sse / N, 1e-300)) + prob.n_p * math.log(N)
    fitp = pooled_fit(y, ys)
    vf = math.nan
    if vexps:
        vys, _ = _Problem(vexps, prob.r, prob.nb, prob.nf, prob.nk).simulate_parts(p)
        vf = float(np.mean([nrmse_fit(d.y, v) for d, v in zip(vexps, vys)]))
    return _Fit(prob, name, np.asarray(p, float), sse, bic, fitp, vf, res, tuple(cands))


def _start(exps, vexps, n_plays: int, orders, input_range) -> _Fit | None:
    """The best admissible start of ``(n_plays, orders)`` (:meth:`_Problem.starts`), scored; None if none is."""
    nb, nf, nk = orders
    prob = _Problem(exps, spread_thresholds(input_range, n_plays), nb, nf, nk)
    fits = []
    with np.errstate(all="ignore"):
        for name, p0 in prob.starts():
            if prob.project(p0)[0] is not None:
                f = _scored(prob, vexps, name, p0)
                if np.isfinite(f.sse):
                    fits.append(f)
    return min(fits, key=lambda f: f.sse) if fits else None


def _polish(f: _Fit, vexps, max_iter: int) -> _Fit:
    """The prediction-error minimum from the start ``f`` (the linear start too if it is not the same)."""
    prob = f.prob
    lo, hi = prob.bounds()
    cands = []
    starts = [(f.start, f.p)] + [(nm, p0) for nm, p0 in prob.starts() if nm != f.start and f.start != "rank-one"]
    for name, p0 in starts:
        if prob.project(p0)[0] is None:
            continue
        try:
            cands.append((name, gauss_newton(prob.evaluate, p0, project=prob.project, lower=lo, upper=hi,
                                             max_iter=max_iter, ftol=_FTOL)))
        except (ValueError, np.linalg.LinAlgError):
            continue
    cands = [c for c in cands if np.isfinite(c[1].cost)]
    if not cands:
        raise IdentificationError(f"every start diverged for the Hammerstein OE {(prob.nb, prob.nf, prob.nk)} with "
                                  f"{prob.n} plays (check the data and orders)")
    name, res = min(cands, key=lambda c: c[1].cost)
    return _scored(prob, vexps, name, res.p, res, cands)


_FTOL = 1e-9  # relative cost decrease at which Gauss-Newton stops (the fits agree to 1e-6 points)
#: How many of the best-scored starts are polished when the number of plays is chosen.
N_POLISHED = 2


def _score(f: _Fit) -> float:
    """Lower is better: minus the validation fit when there is one, else BIC."""
    return -f.validation_fit if math.isfinite(f.validation_fit) else f.bic


# --------------------------------------------------------------- the request
def _check(exps, vexps, n_plays, orders) -> int:
    """One-line errors before any work; returns the reversals counted on the estimation inputs."""
    if n_plays != "auto":
        if isinstance(n_plays, bool) or not isinstance(n_plays, (int, np.integer)) or n_plays < 1:
            raise IdentificationError(f"hysteresis must be a number of plays >= 1 or 'auto', got {n_plays!r}")
    if orders is not None:
        o = tuple(orders)
        if len(o) != 3 or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in o) or \
                o[0] < 1 or o[1] < 0 or o[2] < 0:
            raise IdentificationError(f"a Hammerstein fit takes OE orders (nb >= 1, nf >= 0, nk >= 0), got {orders!r}")
    for d in list(exps) + list(vexps):
        if abs(d.Ts - exps[0].Ts) > 1e-9 * exps[0].Ts:
            raise IdentificationError(f"the experiments have different Ts ({d.Ts:g} s and {exps[0].Ts:g} s)")
    rev = sum(count_reversals(d.u) for d in exps)
    if rev < 2:
        what = ("never reverses inside its range (a ramp, step or monotone record)" if rev == 0 else
                "reverses only once inside its range (by more than 5 % of it)")
        raise IdentificationError(
            f"the input {what}: hysteresis cannot be identified from it; record reversals at several amplitudes "
            "(eapopt experiment --kind hysteresis)")
    n_max = max(N_PLAYS_GRID) if n_plays == "auto" else int(n_plays)
    n_theta = n_max + 2 * 4
    if sum(d.n for d in exps) < 10 * n_theta:
        raise IdentificationError(f"too few samples ({sum(d.n for d in exps)}) for a Hammerstein fit with "
                                  f"{n_max} plays: record at least {10 * n_theta}")
    return rev


def fit_hammerstein(
    data: IOData | ExperimentSet | Iterable[IOData],
    n_plays: int | str = "auto",
    orders: Sequence[int] | None = None,
    *,
    validation: IOData | ExperimentSet | Iterable[IOData] | None = None,
    offsets: str = "none",
    max_iter: int = 200,
    keep_signals: bool = True,
) -> FitResult:
    """Fit a Hammerstein model (Prandtl-Ishlinskii operator ahead of an OE model) by prediction error.

    Parameters
    ----------
    data : IOData, ExperimentSet or iterable of IOData
        Estimation experiments (fitted jointly, each from rest).  Their input must reverse
        (by more than 5 % of its range) at least twice.
    n_plays : int or "auto"
        The number of play operators, thresholds spread evenly over the input range; ``"auto"``
        tries :data:`N_PLAYS_GRID`.
    orders : (nb, nf, nk), optional
        The OE orders of ``G``; default: chosen from :data:`ORDER_GRID` (with 6 plays), then
        ``n_plays`` at those orders.
    validation : data, optional
        Validation experiments: their simulation fits are reported, and they choose
        ``n_plays``/orders when those are ``"auto"``/not given (BIC otherwise).
    offsets : {"none", "mean", "initial"}
        Offsets removed from u and y first.
    max_iter : int
        Iteration limit of each Gauss-Newton run.
    keep_signals : bool
        Keep the measured and simulated signals for plots.

    Returns
    -------
    FitResult
        ``model`` is a :class:`~eapopt.models.hysteresis.HammersteinModel`, ``hysteresis`` a
        :class:`HysteresisEstimate`; ``theta`` is ``(b0.., f1.., w1..)``.

    Raises
    ------
    IdentificationError
        An input that never reverses, bad orders or number of plays, too few samples.
    """
    with one_blas_thread():  # small dense products: BLAS threads only contend for the cores
        return _fit_hammerstein(data, n_plays, orders, validation, offsets, max_iter, keep_signals)


def _fit_hammerstein(data, n_plays, orders, validation, offsets, max_iter, keep_signals) -> FitResult:
    t0 = time.perf_counter()
    exps, ops = remove_operating_points(list(as_experiments(data)), offsets)
    offs = [(op.input, op.output) for op in ops]
    vexps = [] if validation is None else remove_operating_points(list(as_experiments(validation)), offsets)[0]
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
        raise IdentificationError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    rev = _check(exps, vexps, n_plays, orders)
    u_all = np.concatenate([d.u for d in exps])
    rng = (float(u_all.min()), float(u_all.max()))
    tried: list[_Fit] = []
    if orders is None:
        n0 = 6 if n_plays == "auto" else int(n_plays)
        tried += [f for o in ORDER_GRID if (f := _start(exps, vexps, n0, o, rng)) is not None]
        if not tried:
            raise IdentificationError("no start of any OE order was admissible (check the data)")
        top = min(tried, key=_score).prob
        chosen_orders = (top.nb, top.nf, top.nk)
    else:
        chosen_orders = tuple(int(v) for v in orders)
    grid = N_PLAYS_GRID if n_plays == "auto" else (int(n_plays),)
    pool = [f for n in grid if (f := _start(exps, vexps, n, chosen_orders, rng)) is not None]
    if not pool:
        raise IdentificationError(f"no admissible start for the Hammerstein OE {chosen_orders} (check the data)")
    polished = [_polish(f, vexps, max_iter) for f in sorted(pool, key=_score)[:N_POLISHED]]
    best = min(polished, key=_score)
    tried += pool + polished
    by = "validation fit" if vexps else "BIC"
    what = []
    if orders is None:
        what.append(f"orders from {len(ORDER_GRID)} by {by}")
    what.append(f"{best.prob.n} plays from {len(grid)} by {by}" if n_plays == "auto" else "plays given")
    return _result(best, exps, vexps, rev, rng, tuple(offs), "; ".join(what), tried, keep_signals, t0)


def _result(best: _Fit, exps, vexps, rev, rng, offs, selection, tried, keep_signals, t0) -> FitResult:
    prob, res = best.prob, best.res
    N, k = prob.y.size, prob.n_p
    it = int(sum(r.iterations for f in tried for _, r in f.cands))
    st = float(sum(r.time_s for f in tried for _, r in f.cands))
    sse = res.sse
    loss, lam = sse / N, sse / max(N - k, 1)
    Ts = exps[0].Ts
    model = prob.model(res.p, lam, exps[0].units[1:], Ts, rng)
    from eapopt.identification.fitting import covariance, information_criteria

    cov = covariance(res.J, lam, k)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    est = _fits(model, exps)
    val = _fits(model, vexps)
    es = np.split(res.e, np.cumsum([d.n for d in exps])[:-1])
    ra = residual_analysis(es, [d.u for d in exps])
    hyst = _hysteresis(prob, res.p, cov, rng, rev, selection, tried)
    idf = _identifiability(prob, res.p, cov, res.J, model)
    names = tuple([f"b{j}" for j in range(prob.nb)] + [f"f{j + 1}" for j in range(prob.nf)]
                  + [f"w{i}" for i in range(1, prob.n)])
    flags = _flags(model, est, val)
    warn = [f"the returned model is not trustworthy: {f}" for f in flags]
    if not res.success:
        warn.append(f"the solver did not converge ({res.message}); the best point is returned")
    w = np.asarray(model.operator.weights)
    if w[0] <= 1.01 * MIN_INITIAL_WEIGHT:
        warn.append("w0 (the slope right after a reversal) is at its lower bound: the inverse compensator "
                    "has a very high gain at reversals; try fewer plays")
    sigs = []
    if keep_signals:
        for d, ek in zip(exps, es):
            sigs.append(FitSignals(d.name, "estimation", d.t, d.u, d.y, model.simulate(d.u), ek))
        for d in vexps:
            ys = model.simulate(d.u)
            sigs.append(FitSignals(d.name, "validation", d.t, d.u, d.y, ys, d.y - ys))
    cfit = [_scored(prob, vexps, nm, r.p) for nm, r in best.cands]
    cands = tuple(Candidate(nm, r.sse / N, cf.fit_percent, cf.validation_fit, math.nan, int(r.iterations), bool(r.success),
                            r.message, (), np.asarray(r.p), r is res, float(N * math.log(max(r.sse, 1e-300) /
                                                                                           max(sse, 1e-300))),
                            True, i) for i, ((nm, r), cf) in enumerate(zip(best.cands, cfit)))
    aic, aicc, bic, fpe = information_criteria(loss, N, k)
    for a in (res.p, cov, std):
        a.setflags(write=False)
    return FitResult(
        model=model, structure="oe", orders={"nb": prob.nb, "nf": prob.nf, "nk": prob.nk},
        theta=np.asarray(res.p), parameter_names=names, covariance=cov, std_errors=std, loss=float(loss),
        noise_variance=float(lam), n_samples=int(N), n_parameters=int(k), aic=float(aic), aicc=float(aicc),
        bic=float(bic), fpe=float(fpe), fit_percent=float(best.fit_percent), estimation=est, validation=val,
        residuals=ra, identifiability=idf, candidates=cands, starts_disagree=False,
        selection=selection, focus="simulation", initial="zero", offsets=offs,
        solver=SolverInfo(bool(res.success), res.status, res.message, it, st), warnings=tuple(warn),
        time_s=time.perf_counter() - t0, signals=tuple(sigs), flags=flags,
        agreement=f"best of {len(best.cands)} start(s): {', '.join(nm for nm, _ in best.cands)}", hysteresis=hyst)


def _fits(model: HammersteinModel, exps) -> tuple[ValidationFit, ...]:
    """Simulation fits (the OE predictor is the simulation, so the k-step fit equals it)."""
    out = []
    for d in exps:
        ys = model.simulate(d.u)
        fs = nrmse_fit(d.y, ys)
        v = model.operator.apply(d.u)
        fx, _ = free_response_fit(model.linear, d.replace(u=v), ys)
        out.append(ValidationFit(d.name, d.n, fs, fs, 1, is_step_like(d.u), fx))
    return tuple(out)


def _flags(model: HammersteinModel, est, val) -> tuple[str, ...]:
    out = []
    if not model.is_stable():
        out.append(f"unstable linear part (largest pole |p| = {float(np.max(np.abs(model.linear.poles()))):.6g})")
    neg = [(f.name or role, f.simulation_fit) for role, fs in (("estimation", est), ("validation", val)) for f in fs
           if not f.simulation_fit >= 0]
    if neg:
        out.append("negative simulation fit (" + ", ".join(f"{n} {v:.5g} %" for n, v in neg) + ")")
    return tuple(out)


def _hysteresis(prob: _Problem, p, cov, rng, rev, selection, tried) -> HysteresisEstimate:
    """The weights with their standard errors and the hysteresis ratio with its (delta-method) one."""
    _, _, w = prob.split(p)
    iw = slice(prob.nb + prob.nf, prob.n_p)
    cw = cov[iw, iw]
    var = np.concatenate([[float(np.sum(cw))], np.diag(cw)]) if prob.n > 1 else np.zeros(1)
    op = PIOperator(tuple(prob.r), tuple(w))
    ratio = op.hysteresis_ratio(*rng)
    grad = np.zeros(prob.n - 1)
    for i in range(prob.n - 1):
        h = 1e-6
        w2 = w.copy()
        w2[i + 1] += h
        w2[0] -= h
        grad[i] = (PIOperator(tuple(prob.r), tuple(w2)).hysteresis_ratio(*rng) - ratio) / h
    rstd = float(math.sqrt(max(grad @ cw @ grad, 0.0))) if prob.n > 1 else 0.0
    rows = tuple({"n_plays": f.prob.n, "orders": [f.prob.nb, f.prob.nf, f.prob.nk], "bic": f.bic,
                  "fit_percent": f.fit_percent, "validation_fit": f.validation_fit,
                  "polished": f.res is not None} for f in tried)
    return HysteresisEstimate(prob.n, tuple(prob.r), tuple(float(v) for v in w),
                              tuple(float(v) for v in np.sqrt(np.maximum(var, 0))), float(ratio), rstd,
                              rng, int(rev), selection, rows)


def _identifiability(prob: _Problem, p, cov, J, model: HammersteinModel) -> Identifiability:
    """Conditioning of the Jacobian and the DC gain of G with its delta-method standard error."""
    if not np.all(np.isfinite(J)) or J.size == 0:
        return no_identifiability()
    Jn = J / np.maximum(np.linalg.norm(J, axis=0), 1e-300)
    sv = np.linalg.svd(Jn, compute_uv=False)
    svr = np.linalg.svd(J, compute_uv=False)
    b, F, _ = prob.split(p)
    g = float(np.sum(b) / np.sum(F))
    grad = np.zeros(prob.n_p)
    grad[: prob.nb] = 1.0 / np.sum(F)
    grad[prob.nb: prob.nb + prob.nf] = -np.sum(b) / np.sum(F) ** 2
    gstd = float(math.sqrt(max(grad @ cov @ grad, 0.0)))
    poles = model.linear.poles()
    return Identifiability(float(sv[0] / max(sv[-1], 1e-300)), float(svr[0] / max(svr[-1], 1e-300)), (), g, gstd,
                           poles, np.full(poles.size, math.nan), model.linear.zeros(), ())
