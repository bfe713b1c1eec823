"""``fit``: a polynomial model from input/output data, in four named stages.

1. :func:`_estimate` - the local minima of the prediction-error criterion, one per start
   (a single least-squares solution for AR/ARX);
2. :func:`_rank` - the distinct minima, those the data cannot rule out, the one the physical
   principle chooses and the alternatives (:mod:`.selection`);
3. :func:`_statistics` - loss, noise variance, covariance, information criteria of the chosen one;
4. :func:`_diagnose` - validation fits, residual tests, identifiability, the data's own FRF,
   signals for plots; then the verdict (:func:`_verdict_flags`) and the warnings.

The module does not hold any estimator itself: the linear ones are in :mod:`.linear`, the
starting points in :mod:`.starts`, the NLP in :mod:`.problem`, :mod:`.pem` and :mod:`.solver`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import partial
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from eapopt._util.casadi_backend import SolverInfo
from eapopt._util.formatting import fmt
from eapopt._util.threads import one_blas_thread
from eapopt.data.iodata import ExperimentSet, IOData, as_experiments
from eapopt.errors import EapoptError, IdentificationError
from eapopt.identification.delay import DelayEstimate, confirm_final, resolve_auto_delay
from eapopt.identification.diagnostics import identifiability, no_identifiability
from eapopt.identification.excitation import Excitation, excited_band
from eapopt.identification.frf import EmpiricalFRF, empirical_frf
from eapopt.identification.linear import arx_ls
from eapopt.identification.operating_point import OperatingPoint, origin_hint, remove_operating_points
from eapopt.identification.options import FitOptions
from eapopt.identification.orders import named_orders, param_names, parse_orders, pulse_lengths
from eapopt.identification.pem_problem import PEMProblem, fit_pulses, safe_solve, solve_simulation_focus
from eapopt.identification.request import check_options, check_request
from eapopt.identification.residual_tests import ResidualAnalysis, residual_analysis
from eapopt.identification.result import Candidate, FitResult, FitSignals, Identifiability, ValidationFit
from eapopt.identification.selection import Ranking, rank_minima
from eapopt.identification.solver import GNResult, Gram
from eapopt.identification.starts import perturb, start_names, start_points
from eapopt.identification.validation import REST_START_SHARE, pooled_fit, rest_start_test, validation_fits

__all__ = ["fit", "information_criteria", "covariance", "random_restarts", "RANDOM_BUDGET"]


def fit(
    data: IOData | ExperimentSet | Iterable[IOData],
    structure: str | None = None,
    orders: Sequence[int] | Mapping[str, int] | None = None,
    *,
    validation: IOData | ExperimentSet | Iterable[IOData] | None = None,
    options: FitOptions | Mapping[str, Any] | None = None,
    hysteresis: int | str | None = None,
    **keywords: Any,
) -> FitResult:
    """Estimate a polynomial model by prediction-error minimisation.

    Parameters
    ----------
    data : IOData, ExperimentSet or iterable of IOData
        Estimation experiments (several are fitted jointly with shared parameters).
    structure : {"ar", "arx", "armax", "oe", "bj"}, optional
        The model structure. Default ``"armax"`` (``"oe"`` with ``hysteresis``).
    orders : tuple or dict
        In the structure's form (see :mod:`eapopt.identification.orders`): armax
        ``(na, nb, nc, nk)``, arx ``(na, nb, nk)``, oe ``(nb, nf, nk)``, bj
        ``(nb, nc, nd, nf, nk)``, ar ``(na,)``.  Default: ``DEFAULT_ORDERS``.  ``nk = "auto"``
        estimates the delay first (:func:`~.delay.estimate_delay`, an ARX sweep with the plant
        orders; the estimate is in :attr:`FitResult.delay`).
    validation : data, optional
        Validation experiments: simulation and ``horizon``-step fits are reported (a step
        test included, if given); they rank the local minima only with ``rank="validation"``.
    options : FitOptions or mapping, optional
        Every other option, in groups (:mod:`.options`): the criterion (``focus``, ``initial``,
        ``offsets``: ``auto`` removes the operating point of absolute data, :mod:`.operating_point`;
        ``bounds``, ``dc_gain_prior``), the starts (``strategies``, ``n_random``:
        ``"auto"`` gives :func:`random_restarts`, ``seed``), the solver (``max_iter``), the
        selection among the minima (``rank``: ``"principle"``, a stable, uncancelled,
        minimum-phase plant without modes outlasting the excited ones, then the lowest loss, or
        ``"validation"``; ``alpha``, the level of the likelihood-ratio test) and the
        diagnostics (``check_excitation``, ``horizon``, ``compute``, ``keep_signals``).
        A mapping holds flat keywords.  Default: :class:`FitOptions` ().
    hysteresis : int or "auto", optional
        Fit a Hammerstein model instead: that many Prandtl-Ishlinskii plays (``"auto"``: chosen)
        ahead of an OE model (:func:`~.hysteretic.fit_hammerstein`; ``orders`` then ``(nb, nf, nk)``
        or None to choose them; ``validation``, ``offsets``, ``max_iter`` and ``keep_signals``
        apply, the other options are those of the linear fits).  ``structure`` must be ``"oe"``
        or left out.
    **keywords
        Flat keywords of those fields (``max_iter=50``, ``seed=3``, ``focus="simulation"``;
        ``starts`` for ``strategies`` and ``diagnostics`` for ``compute``), replacing what
        ``options`` says.

    Returns
    -------
    FitResult

    Raises
    ------
    IdentificationError
        Bad orders or options, too few samples, nk too large, a non-exciting input, an unstable
        user start.  (A fit that hits the iteration limit is *returned* with
        ``solver.success = False`` and a message.)
    """
    opts = FitOptions.of(options, **keywords)
    cr, st, dg = opts.criterion, opts.starts, opts.diagnostics
    if hysteresis is not None:
        return _fit_hysteretic(data, structure, orders, validation, hysteresis, opts)
    structure = "armax" if structure is None else structure
    with one_blas_thread():  # small dense algebra: one thread is faster and its sums do not depend on the cores
        return _fit(data, structure, orders, validation, cr.focus, cr.initial, st.strategies, st.n_random, st.seed,
                    cr.bounds, cr.dc_gain_prior, cr.offsets, dg.horizon, opts.solver.max_iter, opts.selection.rank,
                    opts.selection.alpha, dg.check_excitation, dg.compute, dg.keep_signals)


def _fit_hysteretic(data, structure, orders, validation, hysteresis, opts: FitOptions) -> FitResult:
    from eapopt.identification.hysteretic import fit_hammerstein

    if structure not in (None, "oe"):
        raise IdentificationError(f"a Hammerstein fit (hysteresis=) has an OE linear part: give structure='oe' "
                                  f"or leave it out, not {structure!r}")
    cr, st, default = opts.criterion, opts.starts, FitOptions()
    linear_only = {"initial": cr.initial != default.criterion.initial,
                   "starts": st.strategies != default.starts.strategies,
                   "n_random": st.n_random != default.starts.n_random,
                   "bounds": cr.bounds is not None, "dc_gain_prior": cr.dc_gain_prior is not None,
                   "rank": opts.selection.rank != default.selection.rank}
    given = [k for k, v in linear_only.items() if v]
    if given:
        raise IdentificationError(f"{', '.join(given)} do(es) not apply to a Hammerstein fit (hysteresis=): its "
                                  "starts, ranking and initial conditions are its own (docs/hysteresis.md)")
    offsets = "none" if cr.offsets == "auto" else cr.offsets     # the plays act on the input as recorded
    return fit_hammerstein(data, hysteresis, orders, validation=validation, offsets=offsets,
                           max_iter=opts.solver.max_iter, keep_signals=opts.diagnostics.keep_signals)


def _fit(data, structure, orders, validation, focus, initial, starts, n_random, seed, bounds, dc_gain_prior,
         offsets, horizon, max_iter, rank, alpha, check_excitation, diagnostics, keep_signals) -> FitResult:
    """:func:`fit` on the options one by one: the four stages in order."""
    t_start = time.perf_counter()
    req = _request(data, structure, orders, validation, focus, initial, max_iter, bounds, dc_gain_prior,
                   offsets, check_excitation, diagnostics, dict(starts=starts, n_random=n_random, seed=seed,
                                                                 alpha=alpha))
    if rank not in ("principle", "validation"):
        raise IdentificationError(f"unknown rank {rank!r}; use 'principle' or 'validation'")
    if not 0 < float(alpha) < 1:
        raise IdentificationError(f"alpha must be in (0, 1), got {alpha}")
    cands = _estimate(req, starts, n_random, seed, max_iter)
    ranking = _rank(req, cands, rank, float(alpha))
    stats = _statistics(req.prob, ranking.chosen.res.p, diagnostics)
    f_exc = req.excitation.f_hi_hz
    diag = _diagnose(req, stats, horizon, f_exc, keep_signals) if diagnostics else _Diagnosis(
        (), (), residual_analysis([stats.e], None), no_identifiability(), ranking.chosen.fe, ())
    return _result(req, cands, ranking, stats, diag, t_start)


# ------------------------------------------------------------------ the request
@dataclass(frozen=True)
class _Request:
    """A validated fit request: the problem, and the data it is fitted and judged on."""

    structure: str
    orders: Mapping[str, int]  # all six
    focus: str
    initial: str
    exps: list  # estimation experiments, offsets removed
    vexps: list  # validation experiments, offsets removed
    offsets: tuple  # (u0, y0) removed from each estimation experiment
    operating_point: OperatingPoint  # the first estimation experiment's
    origin_hint: str  # offsets="none" on a record not about the origin: what that does
    prob: PEMProblem
    linear: bool  # solved by least squares: AR/ARX, prediction focus, no bounds, no prior
    excitation: Excitation  # what the estimation inputs excite
    check_excitation: bool
    delay: DelayEstimate | None  # the estimate behind nk = "auto"


def _request(data, structure, orders, validation, focus, initial, max_iter, bounds, dc_gain_prior, offsets,
             check_excitation, diagnostics, search=None) -> _Request:
    """Check everything before any work (one-line :class:`IdentificationError` otherwise)."""
    s = str(structure).lower()
    dc_prior = check_options(s, focus, initial, max_iter, dc_gain_prior)
    exps, ops = remove_operating_points(list(as_experiments(data)), offsets)
    sweep_fit = partial(_delay_fit, focus=focus, initial=initial, max_iter=max_iter, bounds=bounds,
                        dc_gain_prior=dc_gain_prior, check_excitation=check_excitation)
    full_fit = None if search is None else partial(sweep_fit, **search)
    orders, delay = resolve_auto_delay(s, orders, exps, sub_fit=sweep_fit, full_fit=full_fit)
    o = parse_orders(s, orders)
    vexps = []
    if validation is not None:
        vexps, _ = remove_operating_points(list(as_experiments(validation)), offsets)
        if any(abs(v.Ts - exps[0].Ts) > 1e-9 * exps[0].Ts for v in vexps):
            raise IdentificationError(
                f"validation data has Ts = {vexps[0].Ts:g} s, estimation data {exps[0].Ts:g} s")
    n_pe, n_pw = pulse_lengths(s, o, initial)
    n_theta = sum(o[k] for k in ("na", "nb", "nc", "nd", "nf")) - (o["nb"] if s == "ar" else 0)
    exc = excited_band(exps)
    check_request(s, o, exps, n_theta + (n_pe + n_pw) * len(exps), exc if check_excitation else None)
    prob = PEMProblem(s, o, exps, initial, dc_prior, bounds)
    linear = s in ("ar", "arx") and focus == "prediction" and bounds is None and dc_prior is None
    offs = tuple((op.input, op.output) for op in ops)
    hint = origin_hint(exps[0]) if offsets == "none" and s != "ar" and diagnostics else ""
    return _Request(s, o, focus, initial, exps, vexps, offs, ops[0], hint, prob, linear, exc, bool(check_excitation),
                    delay)


#: The starts of each fit of the delay sweep: the cheap ones of the multi-start (no nested fits).
DELAY_SWEEP_STARTS = ("hoarx", "sm")


def _delay_fit(exps, structure, orders, **kw):
    """One fit of the delay sweep (:func:`.delay.structure_sweep`): by default no random restarts, no
    diagnostics; the refits of :func:`.delay.refine_sweep` pass the full fit's ``starts``, ``n_random``,
    ``seed`` and ``alpha``."""
    kw = {"starts": DELAY_SWEEP_STARTS, "n_random": 0, **kw}
    return fit(exps, structure, orders, diagnostics=False, keep_signals=False, offsets="none", **kw)


# ------------------------------------------------------- stage 1: estimation
def _estimate(req: _Request, starts, n_random, seed, max_iter) -> list[tuple[str, GNResult]]:
    """The local minima ``(start name, solver result)``; raises if every start diverged."""
    if req.linear:
        cands = [("least squares", _least_squares(req.prob))]
    else:
        cands = _multistart(req.prob, req.focus, starts, n_random, seed, max_iter, req.check_excitation)
    if not cands or all(not np.isfinite(r.cost) for _, r in cands):
        raise IdentificationError(
            f"every start diverged for {req.structure} {tuple(named_orders(req.structure, req.orders).values())}: "
            f"the predictor is unstable from all initial guesses (check the data and orders)")
    return cands


def _least_squares(prob: PEMProblem) -> GNResult:
    """AR/ARX by linear least squares, as a one-iteration solver result."""
    t0 = time.perf_counter()
    o = prob.o
    th = arx_ls(prob.exps, o["na"], o["nb"] if prob.structure != "ar" else 0, o["nk"], prob.initial)
    p = prob.p_from_theta(th)
    if prob.spec.n_pulse:
        # pulses that zero the first residuals (the rows least squares dropped)
        p = fit_pulses(prob, p)
    e, J = prob.linearize(p)
    dt = time.perf_counter() - t0
    return GNResult(p, float(e @ e), float(e @ e), e.size, e, J, 1, 1, True, "converged",
                    "linear least squares", dt, False)


#: The work ``n_random="auto"`` spends on random restarts: N x parameters per restart, summed.
RANDOM_BUDGET = 150_000


def random_restarts(N: int, n_parameters: int) -> int:
    """More random restarts when they are cheap: ``RANDOM_BUDGET / (N n_p)``, between 2 and 8."""
    return int(min(8, max(2, RANDOM_BUDGET // max(N * n_parameters, 1))))


#: A record longer than this is searched on a part of it: every start is solved on
#: :data:`MULTISTART_PIECES` evenly spaced pieces of this many samples in all, and each distinct
#: minimum found there is then solved on the whole record (:func:`_multistart`).
MULTISTART_SAMPLES = 40_000
MULTISTART_PIECES = 4


def _multistart(prob: PEMProblem, focus, starts, n_random, seed, max_iter,
                check_excitation: bool) -> list[tuple[str, GNResult]]:
    """Gauss-Newton from every start, then from ``n_random`` perturbations of the best minimum.

    On records of more than :data:`MULTISTART_SAMPLES` samples the starts are built and solved on
    :func:`_pieces` of the record, and every distinct minimum reached there is solved again on the
    whole record (from the pieces' minimum, a few iterations): the starts cost what they cost on a
    record of that length, whatever the record's.
    """
    want_random = random_restarts(prob.N, prob.n_p) if n_random == "auto" else max(int(n_random), 0)
    if prob.N <= MULTISTART_SAMPLES:
        return _multistart_on(prob, focus, starts, want_random, seed, max_iter, check_excitation)
    try:  # a piece that cannot be fitted (an input constant there): the search on the whole record
        part = PEMProblem(prob.structure, prob.o, _pieces(prob.exps, MULTISTART_SAMPLES), prob.initial,
                          prob.dc_prior, prob.bounds)
        found = _multistart_on(part, focus, starts, want_random, seed, max_iter, check_excitation)
    except EapoptError:
        return _multistart_on(prob, focus, starts, want_random, seed, max_iter, check_excitation)
    runner = _runner(prob, focus, max_iter)
    polished: list[tuple[np.ndarray, GNResult | None]] = []
    cands = []
    for nm, r in found:
        th = np.asarray(r.p[: prob.n_theta])
        same = [res for t, res in polished if np.allclose(t, th, rtol=1e-9, atol=1e-12)]
        if same:
            res = same[0]
        else:
            res = safe_solve(runner, th)
            polished.append((th, res))
        if res is not None:
            cands.append((nm, res))
    return cands


def _pieces(exps: Sequence[IOData], n_samples: int) -> list[IOData]:
    """About ``n_samples`` samples of ``exps``: :data:`MULTISTART_PIECES` evenly spaced pieces of each
    experiment, in proportion to its length (each a record of its own, from rest)."""
    N = sum(d.n for d in exps)
    out = []
    for d in exps:
        m = min(d.n, max(int(n_samples * d.n / N) // MULTISTART_PIECES, 2))
        for a in sorted(set(np.linspace(0, d.n - m, MULTISTART_PIECES).astype(int))):
            out.append(d.replace(t=d.t[a: a + m], u=d.u[a: a + m], y=d.y[a: a + m], Ts=d.Ts,
                                 name=f"{d.name}[{a}:{a + m}]"))
    return out


def _runner(prob: PEMProblem, focus: str, max_iter: int):
    """The solve from one start: Gauss-Newton, or the two stages of ``focus="simulation"``."""
    if focus == "simulation" and prob.structure != "oe":
        return partial(solve_simulation_focus, prob, max_iter=max_iter)
    return partial(prob.solve, max_iter=max_iter)


def _multistart_on(prob: PEMProblem, focus, starts, want_random: int, seed, max_iter,
                   check_excitation: bool) -> list[tuple[str, GNResult]]:
    """:func:`_multistart` on the problem itself."""
    rng = np.random.default_rng(seed)
    # the "lower" and "armax" strategies fit a smaller problem with this very function
    pts = start_points(prob, start_names(prob.structure, starts), max_iter,
                       sub_fit=partial(fit, check_excitation=check_excitation, offsets="none"))
    runner = _runner(prob, focus, max_iter)
    cands = []
    for nm, th in pts:
        r = safe_solve(runner, th)
        if r is not None:
            cands.append((nm, r))
    good = [c for c in cands if np.isfinite(c[1].cost)]
    if good and want_random:
        best = min(good, key=lambda c: c[1].cost)
        for k in range(want_random):
            r = safe_solve(runner, perturb(prob, best[1].p[: prob.n_theta], rng))
            if r is not None:
                cands.append((f"random{k + 1}", r))
    return cands


# ---------------------------------------------------------- stage 2: ranking
def _rank(req: _Request, cands, rank: str, alpha: float) -> Ranking:
    """Distinct minima, the likelihood-ratio test, the principle (:func:`.selection.rank_minima`)."""
    prob = req.prob
    models = [prob.model(r.p[: prob.n_theta]) for _, r in cands]
    ex = req.excitation
    return rank_minima(cands, models, exps=req.exps, vexps=req.vexps, band=ex.supported_hz, n_parameters=prob.n_theta,
                       rank=rank, alpha=alpha, linear=req.linear)


# ------------------------------------------------------- stage 3: statistics
@dataclass(frozen=True)
class _Statistics:
    theta: np.ndarray
    e: np.ndarray
    J: np.ndarray
    loss: float
    noise_variance: float
    model: Any
    covariance: np.ndarray
    std_errors: np.ndarray
    n_parameters: int
    criteria: tuple[float, float, float, float]  # AIC, AICc, BIC, FPE


def _statistics(prob: PEMProblem, p: np.ndarray, with_covariance: bool) -> _Statistics:
    """Loss, noise variance (``sse / (N - d)``), covariance and criteria at the chosen point."""
    theta = np.array(p[: prob.n_theta])
    e, J = prob.linearize(p, factor=True)
    if isinstance(J, Gram):  # a long record: R has J's singular values and R'R = J'J
        J = J.R
    sse = float(e @ e)
    N, k = prob.N, prob.n_p
    loss = sse / N
    lam = sse / max(N - k, 1)
    model = prob.model(theta, lam, name=f"{prob.structure} fit")
    if with_covariance:
        Jc = J
        if prob.dc_prior is not None:
            _, Jr = prob.prior()(p)
            Jc = np.vstack([J, Jr])
        cov = covariance(Jc, lam, prob.n_theta)
    else:
        cov = np.full((prob.n_theta, prob.n_theta), np.nan)
    stds = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return _Statistics(theta, e, J, loss, lam, model, cov, stds, k, information_criteria(loss, N, k))


def covariance(J: np.ndarray, lam: float, n_theta: int) -> np.ndarray:
    """Asymptotic covariance of theta, ``lam (J'J)^-1`` (pseudo-inverse when singular).

    Symmetric positive semidefinite by construction: rounding in the inverse of an
    ill-conditioned ``J'J`` (Jacobian condition 1e8 and more on narrow-band data) can leave
    eigenvalues slightly below zero, which are set to zero.
    """
    H = J.T @ J
    try:
        Hi = np.linalg.inv(H)
        if not np.all(np.isfinite(Hi)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        Hi = np.linalg.pinv(H)
    cov = lam * Hi[:n_theta, :n_theta]
    cov = 0.5 * (cov + cov.T)
    if cov.size and np.all(np.isfinite(cov)):
        w, V = np.linalg.eigh(cov)
        if w.min() < 0:
            cov = (V * np.maximum(w, 0.0)) @ V.T
            cov = 0.5 * (cov + cov.T)
    return cov


def information_criteria(loss: float, N: int, k: int) -> tuple[float, float, float, float]:
    """(AIC, AICc, BIC, FPE) of a Gaussian likelihood with mean squared error ``loss``, k parameters."""
    ll = N * math.log(loss) if loss > 0 else -math.inf
    const = N * (math.log(2 * math.pi) + 1)
    aic = ll + 2 * k + const
    aicc = aic + (2 * k * (k + 1) / (N - k - 1) if N - k - 1 > 0 else math.inf)
    bic = ll + k * math.log(N) + const
    fpe = loss * (1 + k / N) / (1 - k / N) if N > k else math.inf
    return aic, aicc, bic, fpe


# ------------------------------------------------------ stage 4: diagnostics
@dataclass(frozen=True)
class _Diagnosis:
    estimation: tuple[ValidationFit, ...]
    validation: tuple[ValidationFit, ...]
    residuals: ResidualAnalysis
    identifiability: Identifiability
    fit_percent: float
    signals: tuple[FitSignals, ...]
    frf: EmpiricalFRF | None = None


def _diagnose(req: _Request, st: _Statistics, horizon: int, f_exc: float, keep_signals: bool) -> _Diagnosis:
    """Fits on every experiment, residual tests, identifiability, the data's own FRF, the signals for plots."""
    model, exps, vexps, s = st.model, req.exps, req.vexps, req.structure
    with np.errstate(all="ignore"):  # a diverging model is flagged by _verdict_flags, not by numpy
        est_fits = validation_fits(model, exps, horizon)
        val_fits = validation_fits(model, vexps, horizon)
    es = np.split(st.e, np.cumsum([d.n for d in exps])[:-1])
    ra = residual_analysis(es, None if s == "ar" else [d.u for d in exps])
    idf = identifiability(req.prob, st.theta, st.covariance, st.J, model, f_exc)
    with np.errstate(all="ignore"):
        fitp = pooled_fit([d.y for d in exps], [model.simulate(d.u) for d in exps]) if s != "ar" else math.nan
    frf = empirical_frf(exps, excitation=req.excitation) if s != "ar" else None
    sigs = []
    if keep_signals:
        for d, ek in zip(exps, es):
            sigs.append(FitSignals(d.name, "estimation", d.t, d.u, d.y, model.simulate(d.u), ek))
        for d in vexps:
            sigs.append(FitSignals(d.name, "validation", d.t, d.u, d.y, model.simulate(d.u),
                                   model.residuals(d.y, d.u)))
    return _Diagnosis(est_fits, val_fits, ra, idf, fitp, tuple(sigs), frf)


# ---------------------------------------------------------------- the result
def _integrating(m, idf: Identifiability) -> bool:
    """Every pole on or outside the unit circle is an integrator: real, within 1 % of z = 1 and within two
    standard deviations (delta method) of it."""
    poles = m.poles()
    std = np.asarray(idf.pole_std, float)
    if std.size != poles.size:
        return False
    out = np.abs(poles) >= 1 - 1e-9
    p, s = poles[out], std[out]
    return bool(np.all((np.abs(p.imag) < 1e-9) & (np.abs(p.real - 1) <= np.minimum(2 * s, 0.01))))


def _verdict_flags(req: _Request, st: _Statistics, diag: _Diagnosis) -> tuple[str, ...]:
    """Why the returned model must not be called "ok": unstable, diverging, or worse than its mean."""
    if req.structure == "ar":
        return ()
    m, out = st.model, []
    if not m.is_stable() and not _integrating(m, diag.identifiability):
        out.append(f"unstable plant (largest pole |p| = {float(np.max(np.abs(m.poles()))):.6g})")
    with np.errstate(all="ignore"):
        for d in list(req.exps) + list(req.vexps):
            ys = m.simulate(d.u)
            scale = max(float(np.max(np.abs(d.y))), 1e-300)
            if not np.all(np.isfinite(ys)) or float(np.max(np.abs(ys))) > 1e6 * scale:
                out.append(f"diverging simulation on {d.name or 'the data'} (|y_sim| reaches "
                           f"{float(np.nanmax(np.abs(ys))):.3g}, |y| {scale:.3g})")
                break
    # a record that does not start at rest is judged with its initial conditions estimated
    fits = [("estimation", diag.fit_percent)] + [(f.name or "validation", np.fmax(f.simulation_fit, f.initial_state_fit))
                                                 for f in diag.validation]
    neg = [(nm, v) for nm, v in fits if not (v >= 0)]
    if neg:
        out.append("negative simulation fit (" + ", ".join(f"{nm} {fmt(v, 5)} %" for nm, v in neg) + ")")
    return tuple(out)


def _moving_start_hints(req: _Request, model, diag: _Diagnosis) -> list[str]:
    """Residuals that fail with zero initial conditions on a record whose simulation error the initial
    conditions explain (:func:`.validation.rest_start_test`): the record does not start at rest."""
    if req.initial != "zero" or req.structure == "ar" or diag.residuals.passed:
        return []
    out = []
    for f in diag.estimation:
        stat, limit, share = rest_start_test(model, f)
        if stat > limit and share >= REST_START_SHARE:
            out.append(f"{f.name or 'the estimation data'} does not start at rest: its initial conditions explain "
                       f"{100 * share:.3g} % of the simulation error's sum of squares (chi2 = {stat:.4g} > "
                       f"{limit:.4g}); a record that starts mid-transient needs them estimated: fit with "
                       f"initial estimate")
    return out


def _result(req: _Request, cands, rank: Ranking, st: _Statistics, diag: _Diagnosis, t_start: float) -> FitResult:
    """The frozen :class:`FitResult`, with the warnings of every stage in order."""
    prob, s = req.prob, req.structure
    chosen = rank.chosen.res
    flags = _verdict_flags(req, st, diag)
    delay = confirm_final(req.delay, s, float(st.loss))
    warn = [f"the returned model is not trustworthy: {f}" for f in flags] + list(rank.warnings)
    if req.origin_hint:
        warn.append(req.origin_hint)
    warn += _moving_start_hints(req, st.model, diag)
    if req.operating_point.how == "integrating" and req.initial == "zero":
        warn.append("an integrating record (no equilibrium): the operating point is the input over which the "
                    "output does not drift, and the level the record starts at is an initial condition of the "
                    "integrator: fit with initial estimate (--initial estimate)")
    if s != "ar" and not st.model.is_stable() and not any(f.startswith("unstable") for f in flags):
        p = float(np.max(np.abs(st.model.poles())))
        warn.append(f"integrating plant: a pole at |p| = {p:.6g}, on the unit circle within two standard deviations")
    if delay is not None and not delay.determined:
        warn.append(f"the delay is not determined by the data: {delay.describe()}")
    ex = req.excitation
    if ex.narrow_band and s != "ar":
        warn.append(f"narrow-band input: it excites {ex.describe()}; the model is supported there and "
                    f"extrapolated above {ex.f_hi_hz:.4g} Hz")
    if not chosen.success:
        warn.append(f"the solver did not converge from the selected start ({chosen.message}); the best point "
                    f"is returned")
    canc = rank.chosen.check.cancellation
    if canc is not None:
        warn.append(f"the selected minimum has an exactly cancelled pole/zero pair ({rank.chosen.check.flags()[0]}): "
                    f"the data support one order less; fit that (or use select_order)")
    elif diag.identifiability.cancellations:
        warn.append(f"{len(diag.identifiability.cancellations)} near pole-zero cancellation(s) in G: coefficients "
                    f"are poorly identifiable individually; judge the model by its fits")
    solver_time = 0.0
    for _, r in cands:
        solver_time += r.time_s
    solver = SolverInfo(bool(chosen.success), chosen.status, chosen.message,
                        int(sum(r.iterations for _, r in cands)), solver_time)
    candidates = tuple(Candidate(c.name, float(c.loss), float(c.fe), float(c.vf), float(c.sf),
                                 int(c.res.iterations), bool(c.res.success), c.res.message, c.flags,
                                 np.asarray(c.res.p[: prob.n_theta]), c is rank.chosen, float(c.lr), c.kept,
                                 int(c.group)) for c in rank.scored)
    for a in (st.theta, st.covariance, st.std_errors):
        a.setflags(write=False)
    aic, aicc, bic, fpe = st.criteria
    op = req.operating_point
    model = st.model.replace(offsets=(op.input, op.output)) if op.removed else st.model
    return FitResult(
        model=model, structure=s, orders=named_orders(s, req.orders), theta=st.theta,
        parameter_names=param_names(prob.spec), covariance=st.covariance, std_errors=st.std_errors,
        loss=float(st.loss), noise_variance=float(st.noise_variance), n_samples=int(prob.N),
        n_parameters=int(st.n_parameters), aic=float(aic), aicc=float(aicc), bic=float(bic), fpe=float(fpe),
        fit_percent=float(diag.fit_percent), estimation=diag.estimation, validation=diag.validation,
        residuals=diag.residuals, identifiability=diag.identifiability, candidates=candidates,
        starts_disagree=rank.disagree, selection=rank.selection, focus=req.focus, initial=req.initial,
        offsets=req.offsets, solver=solver, warnings=tuple(warn), time_s=time.perf_counter() - t_start,
        signals=diag.signals, excitation=req.excitation, alternatives=rank.alternatives, flags=flags,
        agreement=rank.agreement, delay=delay, frf=diag.frf, operating_point=op,
    )
