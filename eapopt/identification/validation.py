"""How well a model reproduces data: MATLAB's ``compare`` fit, per experiment and pooled."""

from __future__ import annotations

import math

import numpy as np

from eapopt._util.quantiles import chi2_quantile
from eapopt.data.iodata import IOData
from eapopt.identification.result import ValidationFit
from eapopt.models.polynomial import PolynomialModel

__all__ = ["nrmse_fit", "pooled_fit", "compare_model", "free_response_fit", "is_step_like", "validation_fits",
           "rest_start_test", "REST_START_LEVEL", "REST_START_SHARE"]

#: The level of :func:`rest_start_test`.
REST_START_LEVEL = 0.999
#: The least share of the simulation error's sum of squares the initial conditions must explain for a
#: failed fit to be put down to a start that is not at rest.
REST_START_SHARE = 0.2


def nrmse_fit(y, yhat) -> float:
    """MATLAB ``compare`` fit: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` in percent."""
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    den = np.linalg.norm(y - y.mean())
    if den == 0:
        return math.nan
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def pooled_fit(ys, yhats) -> float:
    """:func:`nrmse_fit` over several experiments at once (sums of squares pooled)."""
    num = sum(float(np.sum((y - h) ** 2)) for y, h in zip(ys, yhats))
    den = sum(float(np.sum((y - y.mean()) ** 2)) for y in ys)
    return float(100.0 * (1.0 - math.sqrt(num / den))) if den > 0 else math.nan


def compare_model(model: PolynomialModel, data: IOData, horizon: int | None = None) -> tuple[float, np.ndarray]:
    """(fit %, model output) of ``model`` on ``data``: simulation (horizon None) or k-step."""
    yhat = model.simulate(data.u) if horizon is None else model.predict(data.y, data.u, int(horizon))
    return nrmse_fit(data.y, yhat), yhat


def free_response_fit(model: PolynomialModel, data: IOData, y_rest: np.ndarray | None = None
                      ) -> tuple[float, np.ndarray]:
    """(fit %, model output) of the simulation with its initial conditions estimated (MATLAB
    ``compare``'s default), for a record that does not start at rest (a split's second half).

    Whatever the state at t = 0, the simulated output is ``G u + r / Den``, with ``Den`` the
    plant's denominator and ``r`` a pulse of ``m = max(deg Den, deg num)`` samples; the ``m``
    free responses ``q^-k / Den`` (k < m) are fitted to ``y - G u`` by linear least squares.
    ``y_rest``: the simulation from rest ``G u``, when the caller has it already.
    """
    from eapopt._util.filtering import lfilter

    num, den = model.plant_polynomials()
    y0 = model.simulate(data.u) if y_rest is None else np.asarray(y_rest, float)
    m = min(max(len(den), len(num)) - 1, data.n)
    if m <= 0:
        return nrmse_fit(data.y, y0), y0
    pulses = np.zeros((data.n, m))
    pulses[np.arange(m), np.arange(m)] = 1.0
    basis = lfilter([1.0], den, pulses, axis=0)
    with np.errstate(all="ignore"):
        coef, *_ = np.linalg.lstsq(basis, data.y - y0, rcond=None)
        yhat = y0 + basis @ coef
    if not np.all(np.isfinite(yhat)):
        return math.nan, yhat
    return nrmse_fit(data.y, yhat), yhat


def rest_start_test(model: PolynomialModel, fit: ValidationFit) -> tuple[float, float, float]:
    """Does the record start at rest?  What estimating its initial conditions gains, and its limit.

    With ``m`` free responses (:func:`free_response_fit`) fitted to the simulation error of ``n``
    samples, ``(n - m) (SSE_rest / SSE_free - 1)`` is chi-squared with ``m`` degrees of freedom when
    the record starts at rest and the error is white; its limit is the :data:`REST_START_LEVEL`
    quantile.  The sums of squares come from the two fits (``1 - fit/100`` is the error's norm over
    the output's spread).

    Parameters
    ----------
    model : PolynomialModel
        The fitted model.
    fit : ValidationFit
        Its fits on the record (``simulation_fit`` from rest, ``initial_state_fit`` with the initial
        conditions estimated).

    Returns
    -------
    (statistic, limit, share) : tuple of float
        ``share`` the fraction of the simulation error's sum of squares the initial conditions
        explain; nan throughout when either fit is missing or perfect.
    """
    num, den = model.plant_polynomials()
    m = min(max(len(den), len(num)) - 1, fit.n)
    rest, free = 1.0 - fit.simulation_fit / 100.0, 1.0 - fit.initial_state_fit / 100.0
    if not (m > 0 and fit.n > m and rest > 0.0 and free > 0.0 and math.isfinite(rest) and math.isfinite(free)):
        return math.nan, math.nan, math.nan
    ratio = (free / rest) ** 2
    return (fit.n - m) * (1.0 / ratio - 1.0), chi2_quantile(REST_START_LEVEL, m), 1.0 - ratio


def is_step_like(u) -> bool:
    """True for a piecewise-constant input with few changes (a step test)."""
    u = np.asarray(u, float)
    if u.size < 3 or np.ptp(u) == 0:
        return False
    changes = np.count_nonzero(np.abs(np.diff(u)) > 1e-9 * max(np.ptp(u), 1e-300))
    return changes <= max(3, 0.01 * u.size)


def validation_fits(model: PolynomialModel, exps, horizon: int) -> tuple[ValidationFit, ...]:
    """Simulation and ``horizon``-step prediction fits of ``model`` on every experiment.

    An AR model (no input) has no simulation fit (nan) and no step-like experiment.
    """
    if model.structure == "ar":
        return tuple(ValidationFit(d.name, d.n, math.nan, nrmse_fit(d.y, model.predict(d.y, d.u, horizon)),
                                   horizon, False) for d in exps)
    out = []
    for d in exps:
        fs, y_rest = compare_model(model, d)
        fp, _ = compare_model(model, d, horizon)
        fx, _ = free_response_fit(model, d, y_rest)
        out.append(ValidationFit(d.name, d.n, fs, fp, int(horizon), is_step_like(d.u), fx))
    return tuple(out)
