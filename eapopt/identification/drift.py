"""Drift between experiments: how a plant's gain, poles and hysteresis move from one record to the next.

Each experiment is fitted on its own (:func:`~eapopt.identification.fitting.fit`, the same structure,
orders and options for each); every fit gives its physical quantities with standard errors from its
parameter covariance (delta method):

* the DC gain of ``G`` (:attr:`~.result.Identifiability.dc_gain` and its standard error);
* the dominant modes of ``G``'s poles, through their continuous-time equivalents ``s = ln(p) / Ts``:
  for each complex pair (slowest first) the natural frequency ``|s| / 2 pi`` (Hz) and the damping
  ``-Re s / |s|``, for each real pole in ``(0, 1)`` (slowest first) the time constant ``-1 / s`` (s);
* for a Hammerstein fit, the hysteresis ratio in percent (:class:`~.hysteretic.HysteresisEstimate`).

Each later experiment is compared with the first (the reference): the change ``q_k - q_0`` with the
standard error ``sqrt(se_k^2 + se_0^2)`` (independent records), the factor ``q_k / q_0`` with its
own, and the z-statistic ``(q_k - q_0) / se``.  A change is significant when ``|z|`` exceeds the
two-sided normal quantile at the family-wise level ``alpha`` shared over every comparison
(Bonferroni), so a plant that did not drift is reported as such with probability ``1 - alpha`` or more.
The standard errors are the asymptotic ones of the fits (white residuals, the model structure right):
they cover the noise, not a structural bias.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist
from typing import Any, Iterable, Sequence

import numpy as np

from eapopt.errors import IdentificationError
from eapopt.identification.result import FitResult

__all__ = ["DriftQuantity", "DriftChange", "DriftReport", "parameter_drift", "fit_drift", "mode_quantities", "check_same_recording",
           "MAX_MODES", "POORLY_DETERMINED"]

#: How many complex pairs and how many real poles (each the slowest first) are compared.
MAX_MODES = 2
#: A standard error above this fraction of its value is flagged in :attr:`DriftReport.notes`.
POORLY_DETERMINED = 0.3


@dataclass(frozen=True)
class DriftQuantity:
    """One physical quantity of every fit.

    Attributes
    ----------
    key : str
        A stable identifier (``dc_gain``, ``pair1_fn_hz``, ``pair1_damping``, ``real1_tau_s``,
        ``hysteresis_ratio``, in percent of the range).
    label : str
        What it is, in words.
    unit : str
        Its unit (``""`` when dimensionless or not stated).
    values : tuple of float
        Its estimate in each fit (in the order of the experiments).
    std : tuple of float
        Their standard errors (delta method on each fit's covariance).
    """

    key: str
    label: str
    unit: str
    values: tuple[float, ...]
    std: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field."""
        return {"key": self.key, "label": self.label, "unit": self.unit, "values": list(self.values),
                "std": list(self.std)}


@dataclass(frozen=True)
class DriftChange:
    """The change of one quantity from the reference experiment to another.

    Attributes
    ----------
    key : str
        The quantity's :attr:`DriftQuantity.key`.
    experiment : int
        The index of the compared experiment (the reference is 0).
    change : float
        ``q_k - q_0``.
    change_std : float
        Its standard error ``sqrt(se_k^2 + se_0^2)``.
    factor : float
        ``q_k / q_0``.
    factor_std : float
        Its standard error (delta method).
    z : float
        ``change / change_std``.
    significant : bool
        ``|z|`` above :attr:`DriftReport.z_critical`.
    """

    key: str
    experiment: int
    change: float
    change_std: float
    factor: float
    factor_std: float
    z: float
    significant: bool

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field."""
        return {"key": self.key, "experiment": self.experiment, "change": self.change,
                "change_std": self.change_std, "factor": self.factor, "factor_std": self.factor_std,
                "z": self.z, "significant": self.significant}


@dataclass(frozen=True)
class DriftReport:
    """How the fitted quantities move between experiments (module docstring).

    Attributes
    ----------
    names : tuple of str
        The experiments' names (the first is the reference).
    quantities : tuple of DriftQuantity
        Every quantity all fits have.
    changes : tuple of DriftChange
        Each quantity's change from the reference to each other experiment.
    alpha : float
        The family-wise significance level.
    z_critical : float
        The ``|z|`` above which a change is significant (Bonferroni over :attr:`changes`).
    fits : tuple of FitResult
        The fits, in the order of the experiments.
    notes : tuple of str
        What could not be compared (modes some fits do not have), and why.
    """

    names: tuple[str, ...]
    quantities: tuple[DriftQuantity, ...]
    changes: tuple[DriftChange, ...]
    alpha: float
    z_critical: float
    fits: tuple[FitResult, ...]
    notes: tuple[str, ...] = ()

    @property
    def significant(self) -> tuple[DriftChange, ...]:
        """The significant changes."""
        return tuple(c for c in self.changes if c.significant)

    def quantity(self, key: str) -> DriftQuantity:
        """The quantity of ``key``.

        Parameters
        ----------
        key : str
            A :attr:`DriftQuantity.key`.
        """
        for q in self.quantities:
            if q.key == key:
                return q
        raise KeyError(f"no drift quantity {key!r} (have {', '.join(q.key for q in self.quantities)})")

    def change(self, key: str, experiment: int = 1) -> DriftChange:
        """The change of ``key`` from the reference to ``experiment``.

        Parameters
        ----------
        key : str
            A :attr:`DriftQuantity.key`.
        experiment : int
            The compared experiment's index (>= 1).
        """
        for c in self.changes:
            if c.key == key and c.experiment == experiment:
                return c
        raise KeyError(f"no change of {key!r} for experiment {experiment}")

    def verdict(self) -> str:
        """One line: which quantities changed significantly, or that none did."""
        sig = self.significant
        level = f"family-wise {100 * self.alpha:g} %, |z| > {self.z_critical:.3g}"
        if not sig:
            return f"no significant drift between the experiments ({level})"
        labels = {q.key: q.label for q in self.quantities}
        what = ", ".join(f"{labels[c.key]} ({self.names[c.experiment]})" for c in sig)
        return f"significant drift ({level}): {what}"

    def table(self, digits: int = 4) -> str:
        """The text table: each quantity in each experiment, its change from the reference, ``z``, the verdict.

        Parameters
        ----------
        digits : int
            Significant digits of the values.
        """
        def pm(v, s):
            return f"{v:.{digits}g} +- {s:.2g}"

        head = ["quantity"] + list(self.names) + ["change", "factor", "z", "verdict"]
        rows = []
        for q in self.quantities:
            label = f"{q.label} ({q.unit})" if q.unit else q.label
            for k in range(1, len(self.names)):
                c = self.change(q.key, k)
                first = [label] + [pm(v, s) for v, s in zip(q.values, q.std)] if k == 1 else \
                    [""] * (1 + len(self.names))
                rows.append(first + [f"{c.change:+.{digits}g} +- {c.change_std:.2g}" + (
                    f" ({self.names[k]})" if len(self.names) > 2 else ""),
                    pm(c.factor, c.factor_std), f"{c.z:+.3g}", "significant" if c.significant else "-"])
        widths = [max(len(str(r[i])) for r in [head] + rows) for i in range(len(head))]
        lines = ["  ".join(str(v).ljust(w) for v, w in zip(r, widths)).rstrip() for r in [head] + rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        out = ["Drift between the experiments (reference: " + self.names[0] + "; standard errors from each fit's "
               "covariance)", *lines]
        out += [f"note: {n}" for n in self.notes]
        out.append(self.verdict())
        return "\n".join(out)

    def to_dict(self) -> dict[str, Any]:
        """The drift report JSON (``kind = "eapopt.drift"``), without the fits."""
        return {"kind": "eapopt.drift", "names": list(self.names), "reference": self.names[0],
                "alpha": self.alpha, "z_critical": self.z_critical,
                "quantities": [q.to_dict() for q in self.quantities], "changes": [c.to_dict() for c in self.changes],
                "significant": [c.key for c in self.significant], "verdict": self.verdict(),
                "notes": list(self.notes)}


# ------------------------------------------------------------------ quantities of one fit
def _linear_part(fit: FitResult):
    m = fit.model
    return getattr(m, "linear", m)


def _polys(theta, names) -> tuple[np.ndarray, np.ndarray, list[int], list[int]]:
    """``(A, F, indices of a1.., indices of f1..)`` of ``G`` from the parameters named ``a1..`` and ``f1..``."""
    a = [i for i, n in enumerate(names) if n[0] == "a" and n[1:].isdigit()]
    f = [i for i, n in enumerate(names) if n[0] == "f" and n[1:].isdigit()]
    return (np.concatenate([[1.0], [theta[i] for i in a]]), np.concatenate([[1.0], [theta[i] for i in f]]), a, f)


def _denominator(theta, names) -> np.ndarray:
    """``A F``, the denominator of ``G``."""
    A, F, _, _ = _polys(theta, names)
    return np.convolve(A, F)


def _modes(den: np.ndarray, Ts: float) -> tuple[list[complex], list[float]]:
    """The complex poles of positive imaginary part (slowest natural frequency first) and the real poles in
    ``(0, 1)`` (slowest first)."""
    poles = np.roots(den) if den.size > 1 else np.zeros(0)
    pairs = [complex(p) for p in poles if p.imag > 1e-9 * max(1.0, abs(p))]
    reals = [float(p.real) for p in poles if abs(p.imag) <= 1e-9 * max(1.0, abs(p)) and 0 < p.real < 1]
    pairs.sort(key=lambda p: abs(np.log(p)) / Ts)
    reals.sort(reverse=True)
    return pairs, reals


def _pole_gradient(theta, names, p) -> np.ndarray:
    """``dp / d theta`` of a simple root ``p`` of ``A F``: ``-(d den / d theta)(p) / den'(p)`` (exact)."""
    A, F, a, f = _polys(theta, names)
    den = np.convolve(A, F)
    dden = np.polyval(np.polyder(den), p)
    grad = np.zeros(len(theta), complex)
    for idx, other, size in ((a, F, A.size), (f, A, F.size)):
        for j, i in enumerate(idx):
            e = np.zeros(size)
            e[j + 1] = 1.0
            grad[i] = -np.polyval(np.convolve(e, other), p) / dden
    return grad


def mode_quantities(fit: FitResult) -> dict[str, tuple[float, float]]:
    """The dominant modes of a fit's ``G`` with their delta-method standard errors.

    Parameters
    ----------
    fit : FitResult
        A fit with an input (not AR) and a parameter covariance.

    Returns
    -------
    dict
        ``key -> (value, std)`` for ``pair<i>_fn_hz`` (Hz), ``pair<i>_damping`` and
        ``real<i>_tau_s`` (s), at most :data:`MAX_MODES` pairs and real poles, the slowest first.
        The gradients are exact: that of the pole (implicit differentiation of ``A F``) through
        ``s = ln(p) / Ts``.
    """
    names = tuple(fit.parameter_names)
    theta = np.asarray(fit.theta, float)
    Ts = _linear_part(fit).Ts
    cov = np.asarray(fit.covariance, float)[: theta.size, : theta.size]
    pairs, reals = _modes(_denominator(theta, names), Ts)
    out = {}
    for i, p in enumerate(pairs[:MAX_MODES]):
        s = np.log(p) / Ts
        ds = _pole_gradient(theta, names, p) / (p * Ts)
        r = abs(s)
        dr = np.real(np.conj(s) * ds) / r
        g_fn = dr / (2 * math.pi)
        g_z = -np.real(ds) / r + s.real * dr / r ** 2
        out[f"pair{i + 1}_fn_hz"] = (float(r / (2 * math.pi)), _std(g_fn, cov))
        out[f"pair{i + 1}_damping"] = (float(-s.real / r), _std(g_z, cov))
    for i, p in enumerate(reals[:MAX_MODES]):
        s = math.log(p) / Ts
        ds = np.real(_pole_gradient(theta, names, p)) / (p * Ts)
        out[f"real{i + 1}_tau_s"] = (float(-1.0 / s), _std(ds / s ** 2, cov))
    return out


def _std(grad, cov) -> float:
    v = float(grad @ cov @ grad)
    return float(math.sqrt(max(v, 0.0))) if math.isfinite(v) else math.nan


def _labels(key: str) -> tuple[str, str]:
    if key.startswith("pair"):
        i, what = key[4:].split("_", 1)
        return ((f"pole pair {i}: natural frequency", "Hz") if what == "fn_hz" else
                (f"pole pair {i}: damping", ""))
    i = key[4:].split("_", 1)[0]
    return f"real pole {i}: time constant", "s"


def _fit_quantities(fit: FitResult) -> dict[str, tuple[str, str, float, float]]:
    """``key -> (label, unit, value, std)`` of one fit."""
    lin = _linear_part(fit)
    idf = fit.identifiability
    out = {"dc_gain": ("DC gain", lin.gain_unit, float(idf.dc_gain), float(idf.dc_gain_std))}
    for k, (v, s) in mode_quantities(fit).items():
        out[k] = (*_labels(k), v, s)
    h = fit.hysteresis
    if h is not None:
        out["hysteresis_ratio"] = ("hysteresis ratio", "% of the range", 100 * float(h.ratio), 100 * float(h.ratio_std))
    return out


def _z_critical(alpha: float, m: int) -> float:
    """The two-sided normal quantile at level ``alpha`` shared by ``m`` comparisons (Bonferroni)."""
    return float(NormalDist().inv_cdf(1.0 - alpha / (2 * max(m, 1))))


def parameter_drift(fits: Sequence[FitResult], names: Sequence[str] | None = None, *,
                    alpha: float = 0.05) -> DriftReport:
    """Compare the gain, dominant modes and hysteresis of fits made on different experiments.

    Parameters
    ----------
    fits : sequence of FitResult
        Two or more fits of the same plant (the same structure, units and ``Ts``); the first is
        the reference.
    names : sequence of str, optional
        The experiments' names (default: each fit's estimation record name, else ``"experiment k"``).
    alpha : float
        The family-wise significance level of the changes, in ``(0, 1)``.

    Returns
    -------
    DriftReport

    Raises
    ------
    IdentificationError
        Fewer than two fits, different ``Ts``, units or kinds of model (linear and Hammerstein),
        an AR model (no input, no gain), a bad ``alpha`` or names.
    """
    fits = tuple(fits)
    if len(fits) < 2:
        raise IdentificationError(f"a drift report compares two or more fits, got {len(fits)}")
    if not all(isinstance(f, FitResult) for f in fits):
        raise IdentificationError("parameter_drift takes FitResult objects (from ea.fit)")
    if not (isinstance(alpha, (int, float)) and 0 < alpha < 1):
        raise IdentificationError(f"alpha must lie strictly between 0 and 1, got {alpha!r}")
    names = _names(fits, names)
    _check_alike(fits, names)
    per = [_fit_quantities(f) for f in fits]
    keys = [k for k in per[0] if all(k in p for p in per)]
    notes = []
    for k in sorted({k for p in per for k in p} - set(keys)):
        have = [names[i] for i, p in enumerate(per) if k in p]
        notes.append(f"{_labels(k)[0] if k not in ('dc_gain', 'hysteresis_ratio') else k} is not compared: only "
                     f"{', '.join(have)} has it (different pole structures; fix the orders to compare)")
    quantities = tuple(DriftQuantity(k, per[0][k][0], per[0][k][1], tuple(p[k][2] for p in per),
                                     tuple(p[k][3] for p in per)) for k in keys)
    for q in quantities:
        loose = [n for n, v, sd in zip(names, q.values, q.std) if not sd < POORLY_DETERMINED * abs(v)]
        if loose:
            notes.append(f"{q.label} is poorly determined in {', '.join(loose)} (standard error above "
                         f"{100 * POORLY_DETERMINED:g} % of the value): its delta-method error is a rough linearisation")
    zc = _z_critical(alpha, len(keys) * (len(fits) - 1))
    changes = tuple(_change(q, j, zc) for q in quantities for j in range(1, len(fits)))
    return DriftReport(tuple(names), quantities, changes, float(alpha), zc, fits, tuple(notes))


def _change(q: DriftQuantity, j: int, zc: float) -> DriftChange:
    v0, s0, v, s = q.values[0], q.std[0], q.values[j], q.std[j]
    d, ds = v - v0, math.hypot(s, s0)
    fac = v / v0 if v0 != 0 else math.nan
    fs = math.hypot(s / v0, v * s0 / v0 ** 2) if v0 != 0 else math.nan
    z = d / ds if ds > 0 else (0.0 if d == 0 else math.copysign(math.inf, d))
    return DriftChange(q.key, j, float(d), float(ds), float(fac), float(fs), float(z),
                       bool(math.isfinite(ds) and abs(z) > zc))


def _names(fits, names) -> list[str]:
    if names is None:
        out = []
        for k, f in enumerate(fits):
            est = f.estimation[0].name if f.estimation else ""
            out.append(est or f"experiment {k + 1}")
        return out
    names = [str(n) for n in names]
    if len(names) != len(fits):
        raise IdentificationError(f"{len(names)} names for {len(fits)} fits")
    return names


def _check_alike(fits, names) -> None:
    """One-line errors for fits that cannot be compared."""
    ref, lin0 = fits[0], _linear_part(fits[0])
    for f, n in zip(fits, names):
        lin = _linear_part(f)
        if lin.structure == "ar":
            raise IdentificationError(f"{n}: an AR model has no input, so no gain or input hysteresis to compare")
        if abs(lin.Ts - lin0.Ts) > 1e-9 * lin0.Ts:
            raise IdentificationError(f"{n} has Ts = {lin.Ts:g} s and {names[0]} {lin0.Ts:g} s: record every "
                                      "experiment at the same sampling period")
        if tuple(lin.units) != tuple(lin0.units):
            raise IdentificationError(f"{n} has units {','.join(lin.units) or 'none'} and {names[0]} "
                                      f"{','.join(lin0.units) or 'none'}: give the same units (--units) for every "
                                      "experiment")
        if (f.hysteresis is None) != (ref.hysteresis is None):
            raise IdentificationError(f"{n} and {names[0]}: one fit is a Hammerstein model and the other linear")
        if lin.structure != lin0.structure:
            raise IdentificationError(f"{n} is {lin.structure} and {names[0]} {lin0.structure}: fit every "
                                      "experiment with the same structure")


def _as_list(data) -> list:
    from eapopt.data.iodata import IOData

    if isinstance(data, (IOData, str, Path)):
        raise IdentificationError("fit_drift takes a sequence of two or more data sets (one per experiment)")
    return list(data)


def fit_drift(datasets: Iterable[Any], *, names: Sequence[str] | None = None,
              validation: Sequence[Any] | None = None, alpha: float = 0.05, **fit_args: Any) -> DriftReport:
    """Fit each experiment with the same structure and options, then report the drift between them.

    Parameters
    ----------
    datasets : iterable of data
        Two or more experiments (each an :class:`~eapopt.data.iodata.IOData`, an
        :class:`~eapopt.data.iodata.ExperimentSet` or a list of records fitted jointly); the first
        is the reference.
    names : sequence of str, optional
        The experiments' names (default: the records' names).
    validation : sequence, optional
        One validation data set (or None) per experiment, in the same order.
    alpha : float
        The family-wise significance level.
    **fit_args
        Passed to :func:`~eapopt.identification.fitting.fit` for every experiment (``structure``,
        ``orders``, ``hysteresis``, options).  What the first fit chooses automatically (the orders,
        the number of plays) is then fixed for the others, so that the same model structure is compared.

    Returns
    -------
    DriftReport

    Raises
    ------
    IdentificationError
        As :func:`parameter_drift`, and for a validation list of the wrong length or data sets with
        different ``Ts`` or units (checked before any fit).
    """
    from eapopt.data.iodata import as_experiments
    from eapopt.identification.fitting import fit

    datasets = _as_list(datasets)
    if len(datasets) < 2:
        raise IdentificationError(f"a drift report compares two or more experiments, got {len(datasets)}")
    if validation is not None and len(validation) != len(datasets):
        raise IdentificationError(f"validation must give one data set (or None) per experiment: "
                                  f"{len(validation)} for {len(datasets)}")
    if fit_args.get("structure") == "ar":
        raise IdentificationError("a drift report compares gains and input hysteresis: an AR model has neither")
    check_same_recording([list(as_experiments(d))[0] for d in datasets], names)
    vals = list(validation) if validation is not None else [None] * len(datasets)
    first = fit(datasets[0], validation=vals[0], **fit_args)
    fixed = dict(fit_args)
    fixed["orders"] = tuple(first.orders.values())
    if first.hysteresis is not None:
        fixed["hysteresis"] = first.hysteresis.n_plays
    rest = [fit(d, validation=v, **fixed) for d, v in zip(datasets[1:], vals[1:])]
    return parameter_drift([first, *rest], names, alpha=alpha)


def check_same_recording(records: Sequence[Any], names: Sequence[str] | None = None) -> None:
    """One-line :class:`IdentificationError` when records differ in ``Ts`` or units.

    Parameters
    ----------
    records : sequence of IOData
        One record of each experiment.
    names : sequence of str, optional
        Their names for the message (default: the records' names).
    """
    names = list(names) if names is not None else [r.name or f"experiment {k + 1}" for k, r in enumerate(records)]
    r0 = records[0]
    for r, n in zip(records[1:], names[1:]):
        if abs(r.Ts - r0.Ts) > 1e-9 * r0.Ts:
            raise IdentificationError(f"{n} is sampled at Ts = {r.Ts:g} s and {names[0]} at {r0.Ts:g} s: a drift "
                                      "report compares experiments recorded at the same sampling period")
        if tuple(r.units[1:]) != tuple(r0.units[1:]):
            def u(x):
                return ",".join(v or "?" for v in x.units[1:])
            raise IdentificationError(f"{n} has units {u(r)} and {names[0]} {u(r0)}: a drift report compares "
                                      "experiments in the same units (give --units)")
