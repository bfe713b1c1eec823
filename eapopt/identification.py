"""Identification: polynomial models from input/output data -> :class:`FitResult`.

``fit(data, structure, orders)`` estimates an AR, ARX, ARMAX, OE or BJ model.  AR and
ARX are linear least squares; ARMAX, OE and BJ minimise the prediction-error
criterion ``(1/N) sum e(t)^2`` posed as a CasADi NLP and solved by a Gauss-Newton
SQP (:mod:`eapopt.pem`) from several starting points, because that criterion has
several local minima on lightly damped, slowly sampled plants such as the paper's.

Orders are given in MATLAB's per-structure form (never guessed from the length):

=========  ===========================  =========================
structure  tuple                        model
=========  ===========================  =========================
``ar``     ``(na,)``                    A y = e
``arx``    ``(na, nb, nk)``             A y = q^-nk B u + e
``armax``  ``(na, nb, nc, nk)``         A y = q^-nk B u + C e
``oe``     ``(nb, nf, nk)``             y = q^-nk B/F u + e
``bj``     ``(nb, nc, nd, nf, nk)``     y = q^-nk B/F u + C/D e
=========  ===========================  =========================

``nb`` counts B coefficients (``B = [b0, ..., b_{nb-1}]`` multiplies ``u(t-nk)``);
``nk = 0`` is direct feedthrough.  A dict with exactly these keys is accepted too.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from scipy.signal import lfilter

from ._casadi import SolverInfo
from .data import ExperimentSet, IOData, as_experiments
from .errors import DataError, IdentificationError
from .models import STRUCTURES, PolynomialModel
from .pem import PredictorSpec, gauss_newton, get_predictor, reflect_poly, stable_poly
from .residual_tests import ResidualAnalysis, residual_analysis

__all__ = [
    "ORDER_FORMS",
    "DEFAULT_ORDERS",
    "START_STRATEGIES",
    "parse_orders",
    "default_data_path",
    "fit",
    "FitResult",
    "Candidate",
    "ValidationFit",
    "Identifiability",
    "arx_regressors",
    "arx_ls",
    "nrmse_fit",
    "compare_model",
    "persistent_excitation_order",
    "io_spectrum",
    "IOSpectrum",
    "frequency_response_band",
    "FrequencyBand",
]

#: Meaning of the orders tuple for each structure (MATLAB's convention).
ORDER_FORMS: Mapping[str, tuple[str, ...]] = {
    "ar": ("na",),
    "arx": ("na", "nb", "nk"),
    "armax": ("na", "nb", "nc", "nk"),
    "oe": ("nb", "nf", "nk"),
    "bj": ("nb", "nc", "nd", "nf", "nk"),
}
#: Orders used when none are given (the paper's 3rd-order model, nk = 0).
DEFAULT_ORDERS: Mapping[str, tuple[int, ...]] = {
    "ar": (3,),
    "arx": (3, 3, 0),
    "armax": (3, 3, 3, 0),
    "oe": (3, 3, 0),
    "bj": (3, 2, 2, 3, 0),
}
#: Named starting strategies of the PEM multi-start (see docs/identification.md).
START_STRATEGIES = ("arx", "iv", "hoarx", "lower", "armax", "random")
#: The default set, chosen by the multi-start study in docs/identification.md.
DEFAULT_STARTS: Mapping[str, tuple[str, ...]] = {
    "armax": ("arx", "iv", "hoarx", "lower"),
    "oe": ("arx", "iv", "hoarx", "lower", "armax"),
    "bj": ("arx", "iv", "hoarx", "lower", "armax"),
}
_PARAM_LETTERS = {"A": "a", "B": "b", "C": "c", "D": "d", "F": "f"}
_Z99 = 2.5758293035489


# ------------------------------------------------------------------ orders
def parse_orders(structure: str, orders: Sequence[int] | Mapping[str, int] | None) -> dict[str, int]:
    """Validate ``orders`` against the named structure -> dict na, nb, nc, nd, nf, nk.

    Raises
    ------
    IdentificationError
        Unknown structure, wrong tuple length or keys (naming the expected form),
        negative or non-integer orders, ``nb < 1`` for structures with an input.
    """
    s = str(structure).lower()
    if s not in ORDER_FORMS:
        raise IdentificationError(f"unknown model structure {structure!r}; use one of {', '.join(ORDER_FORMS)}")
    form = ORDER_FORMS[s]
    expect = f"{s} orders are ({', '.join(form)})"
    if orders is None:
        orders = DEFAULT_ORDERS[s]
    if isinstance(orders, Mapping):
        keys = set(orders)
        if keys != set(form):
            missing = [k for k in form if k not in keys]
            extra = sorted(keys - set(form))
            what = []
            if missing:
                what.append("missing " + ", ".join(missing))
            if extra:
                what.append("unexpected " + ", ".join(extra))
            raise IdentificationError(f"{expect}; got a dict with {'; '.join(what)}")
        vals = [orders[k] for k in form]
    else:
        try:
            vals = list(orders)
        except TypeError:
            raise IdentificationError(f"{expect}; got {orders!r}") from None
        if len(vals) != len(form):
            raise IdentificationError(f"{expect} ({len(form)} numbers); got {len(vals)}: {tuple(vals)}")
    out = {"na": 0, "nb": 0, "nc": 0, "nd": 0, "nf": 0, "nk": 0}
    for k, v in zip(form, vals):
        try:
            iv = int(v)
        except (TypeError, ValueError):
            raise IdentificationError(f"{expect}; {k}={v!r} is not an integer") from None
        if iv != v or iv < 0:
            raise IdentificationError(f"{expect}; {k}={v!r} must be a non-negative integer")
        out[k] = iv
    if s != "ar" and out["nb"] < 1:
        raise IdentificationError(f"{expect}; nb must be >= 1 (number of B coefficients), got {out['nb']}")
    if s == "ar" and out["na"] < 1:
        raise IdentificationError(f"{expect}; na must be >= 1, got {out['na']}")
    if s in ("oe", "bj") and out["nf"] < 0:
        raise IdentificationError(f"{expect}")
    return out


def _named_orders(structure: str, o: Mapping[str, int]) -> dict[str, int]:
    return {k: int(o[k]) for k in ORDER_FORMS[structure]}


def _param_names(spec: PredictorSpec) -> tuple[str, ...]:
    names = []
    for P, n in (("A", spec.na), ("B", spec.nb), ("C", spec.nc), ("D", spec.nd), ("F", spec.nf)):
        first = 0 if P == "B" else 1
        names += [f"{_PARAM_LETTERS[P]}{i}" for i in range(first, first + n)]
    return tuple(names)


def _pulse_lengths(structure: str, o: Mapping[str, int], initial: str) -> tuple[int, int]:
    if initial == "zero":
        return 0, 0
    uh = o["nk"] + o["nb"] - 1 if o["nb"] else 0
    if structure in ("oe", "bj"):
        return max(o["nc"], o["nd"]), max(o["nf"], uh)
    return max(o["na"], uh, o["nc"], o["nd"]), 0


# -------------------------------------------------------------- data paths
def default_data_path(name: str = "eap_chirp.csv") -> Path:
    """Path of an embedded data set under ``problems/data`` of the repository.

    Raises
    ------
    DataError
        When the file does not exist (the embedded data has not been generated).
    """
    import eapopt

    p = Path(eapopt.__file__).resolve().parents[1] / "problems" / "data" / name
    if not p.is_file():
        raise DataError(
            f"embedded data set {name!r} not found at {p}; pass a data file explicitly "
            f"(eapopt fit DATA) or generate it with the rig"
        )
    return p


# ------------------------------------------------------------ small tools
def nrmse_fit(y, yhat) -> float:
    """MATLAB ``compare`` fit: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` in percent."""
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    den = np.linalg.norm(y - y.mean())
    if den == 0:
        return math.nan
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def _pooled_fit(ys, yhats) -> float:
    num = sum(float(np.sum((y - h) ** 2)) for y, h in zip(ys, yhats))
    den = sum(float(np.sum((y - y.mean()) ** 2)) for y in ys)
    return float(100.0 * (1.0 - math.sqrt(num / den))) if den > 0 else math.nan


def persistent_excitation_order(u, max_order: int, tol: float = 1e-9) -> int:
    """Largest n <= max_order for which ``u`` is persistently exciting of order n.

    ``u`` is PE of order n when ``u(t)`` cannot be predicted exactly from
    ``u(t-1), ..., u(t-n+1)``: the relative residual of that least-squares
    prediction (computed by QR) must exceed ``tol``.  A constant is PE of order 1,
    one sinusoid of order 2.
    """
    u = np.asarray(u, float)
    N = u.size
    nu = np.linalg.norm(u)
    if nu == 0:
        return 0
    for k in range(1, max_order):
        if N - k < 2 * k + 2:
            return k
        X = np.column_stack([u[k - j:N - j] for j in range(1, k + 1)])
        b = u[k:]
        Q, _ = np.linalg.qr(X)
        r = b - Q @ (Q.T @ b)
        if np.linalg.norm(r) <= tol * max(np.linalg.norm(b), 1e-300):
            return k
    return max_order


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


def compare_model(model: PolynomialModel, data: IOData, horizon: int | None = None) -> tuple[float, np.ndarray]:
    """(fit %, model output) of ``model`` on ``data``: simulation (horizon None) or k-step."""
    yhat = model.simulate(data.u) if horizon is None else model.predict(data.y, data.u, int(horizon))
    return nrmse_fit(data.y, yhat), yhat


def _is_step_like(u) -> bool:
    u = np.asarray(u, float)
    if u.size < 3 or np.ptp(u) == 0:
        return False
    changes = np.count_nonzero(np.abs(np.diff(u)) > 1e-9 * max(np.ptp(u), 1e-300))
    return changes <= max(3, 0.01 * u.size)


# ------------------------------------------------------------ result types
@dataclass(frozen=True)
class ValidationFit:
    """Fit of a model on one experiment (estimation or validation)."""

    name: str
    n: int
    simulation_fit: float
    prediction_fit: float
    horizon: int
    step_like: bool

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Candidate:
    """One local minimum reached from one start."""

    start: str
    loss: float
    fit_percent: float
    validation_fit: float  # mean simulation fit over validation experiments (nan if none)
    step_fit: float  # mean simulation fit over step-like validation experiments (nan if none)
    iterations: int
    success: bool
    message: str
    flags: tuple[str, ...]
    theta: np.ndarray
    selected: bool = False

    def to_dict(self) -> dict:
        d = asdict(self)
        d["theta"] = [float(v) for v in self.theta]
        d["flags"] = list(self.flags)
        return d


@dataclass(frozen=True)
class Identifiability:
    """Conditioning and derived-quantity uncertainty (delta method)."""

    jacobian_condition: float  # of J with unit-norm columns (scale free)
    jacobian_condition_raw: float
    cancellations: tuple[dict, ...]  # near pole-zero cancellations of G
    dc_gain: float
    dc_gain_std: float
    poles: np.ndarray
    pole_std: np.ndarray  # std of |pole|
    zeros: np.ndarray
    lightly_damped: tuple[dict, ...]

    def to_dict(self) -> dict:
        return {
            "jacobian_condition": self.jacobian_condition,
            "jacobian_condition_raw": self.jacobian_condition_raw,
            "cancellations": [dict(c) for c in self.cancellations],
            "dc_gain": self.dc_gain,
            "dc_gain_std": self.dc_gain_std,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "pole_abs_std": [float(s) for s in self.pole_std],
            "zeros": [[float(z.real), float(z.imag)] for z in self.zeros],
            "lightly_damped": [dict(c) for c in self.lightly_damped],
        }


@dataclass(frozen=True)
class FitSignals:
    """Measured and model signals of one experiment (for plots)."""

    name: str
    role: str  # "estimation" or "validation"
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_sim: np.ndarray
    residuals: np.ndarray


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit`.  ``loss`` is the mean squared one-step prediction error.

    ``theta`` follows ``parameter_names`` (a1.., b0.., c1.., d1.., f1..); ``covariance``
    and ``std_errors`` are asymptotic (``noise_variance * (J'J)^-1``).
    """

    model: PolynomialModel
    structure: str
    orders: dict
    theta: np.ndarray
    parameter_names: tuple[str, ...]
    covariance: np.ndarray
    std_errors: np.ndarray
    loss: float
    noise_variance: float
    n_samples: int
    n_parameters: int
    aic: float
    aicc: float
    bic: float
    fpe: float
    fit_percent: float
    estimation: tuple[ValidationFit, ...]
    validation: tuple[ValidationFit, ...]
    residuals: ResidualAnalysis
    identifiability: Identifiability
    candidates: tuple[Candidate, ...]
    starts_disagree: bool
    selection: str
    focus: str
    initial: str
    offsets: tuple[tuple[float, float], ...]
    solver: SolverInfo
    warnings: tuple[str, ...]
    time_s: float
    signals: tuple[FitSignals, ...] = field(default=(), repr=False)

    # ----------------------------------------------------------- accessors
    @property
    def success(self) -> bool:
        return self.solver.success

    @property
    def validation_fit(self) -> float:
        """Mean simulation fit over the validation experiments (nan if none)."""
        v = [f.simulation_fit for f in self.validation]
        return float(np.mean(v)) if v else math.nan

    def std_error(self, name: str) -> float:
        return float(self.std_errors[self.parameter_names.index(name)])

    def parameters(self) -> dict[str, tuple[float, float]]:
        """``{name: (estimate, std error)}``."""
        return {n: (float(v), float(s)) for n, v, s in zip(self.parameter_names, self.theta, self.std_errors)}

    # ------------------------------------------------------------- output
    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.to_dict(),
            "structure": self.structure,
            "orders": dict(self.orders),
            "parameter_names": list(self.parameter_names),
            "theta": [float(v) for v in self.theta],
            "covariance": np.asarray(self.covariance).tolist(),
            "std_errors": {n: float(s) for n, s in zip(self.parameter_names, self.std_errors)},
            "loss": self.loss,
            "noise_variance": self.noise_variance,
            "n_samples": self.n_samples,
            "n_parameters": self.n_parameters,
            "aic": self.aic,
            "aicc": self.aicc,
            "bic": self.bic,
            "fpe": self.fpe,
            "fit_percent": self.fit_percent,
            "estimation": [f.to_dict() for f in self.estimation],
            "validation": [f.to_dict() for f in self.validation],
            "residuals": self.residuals.to_dict(),
            "identifiability": self.identifiability.to_dict(),
            "candidates": [c.to_dict() for c in self.candidates],
            "starts_disagree": self.starts_disagree,
            "selection": self.selection,
            "focus": self.focus,
            "initial": self.initial,
            "offsets": [list(o) for o in self.offsets],
            "solver": self.solver.to_dict(),
            "warnings": list(self.warnings),
            "time_s": self.time_s,
        }

    def model_json_extra(self) -> dict[str, Any]:
        """The result fields written next to the model in ``eapopt fit --out``."""
        d = self.to_dict()
        keep = ("orders", "parameter_names", "loss", "noise_variance", "fit_percent", "std_errors",
                "covariance", "aic", "aicc", "bic", "fpe", "n_samples", "focus", "initial", "offsets",
                "validation", "starts_disagree", "selection", "solver", "warnings")
        out = {k: d[k] for k in keep}
        out["residuals"] = {"passed": self.residuals.passed, "verdict": self.residuals.verdict}
        out["identifiability"] = d["identifiability"]
        out["candidates"] = [{k: c[k] for k in ("start", "loss", "fit_percent", "validation_fit", "step_fit",
                                                 "success", "flags", "selected")} for c in d["candidates"]]
        return out

    def summary(self, digits: int = 6) -> str:
        """Human-readable summary (what ``eapopt fit`` prints)."""
        m = self.model
        o = ", ".join(f"{k}={v}" for k, v in self.orders.items())
        lines = [f"{self.structure.upper()} model ({o}), Ts = {m.Ts:g} s, {self.n_samples} samples, "
                 f"focus = {self.focus}, initial = {self.initial}"]
        lines.append("Polynomials (ascending powers of q^-1):")
        for P in ("A", "B", "C", "D", "F"):
            if P in STRUCTURES[self.structure]:
                lines.append(f"  {P} = [" + ", ".join(f"{v:.{digits + 1}g}" for v in getattr(m, P)) + "]")
        lines.append("Parameters (estimate +- std error):")
        for n, v, s in zip(self.parameter_names, self.theta, self.std_errors):
            rel = abs(s / v) * 100 if v != 0 else math.inf
            lines.append(f"  {n:>4s} = {v: .{digits + 1}g} +- {s:.{digits - 3}g}   ({rel:.3g} %)")
        idf = self.identifiability
        lines.append("Pole/zero/gain form of G:")
        lines.append("  poles: " + ", ".join(f"{_fc(p, digits)} (|p| +- {s:.2g})" for p, s in zip(idf.poles, idf.pole_std)))
        lines.append("  zeros: " + (", ".join(_fc(z, digits) for z in idf.zeros) or "none")
                     + (f"  (+ {m.nk} delay)" if m.nk else ""))
        lines.append(f"  DC gain: {idf.dc_gain:.{digits}g} +- {idf.dc_gain_std:.3g} mm/V")
        if idf.cancellations:
            lines.append("  near pole-zero cancellations: " + "; ".join(
                f"pole {_fc(complex(*c['pole']), 4)} ~ zero {_fc(complex(*c['zero']), 4)} (|dz| = {c['distance']:.2g})"
                for c in idf.cancellations))
        if idf.lightly_damped:
            lines.append("  lightly damped poles: " + "; ".join(
                f"{c['f_hz']:.3g} Hz, zeta = {c['damping']:.2g}" for c in idf.lightly_damped))
        lines.append(f"  Jacobian condition number (normalised columns): {idf.jacobian_condition:.3g}")
        lines.append(f"Loss (mean squared one-step prediction error): {self.loss:.{digits}g}; "
                     f"noise variance {self.noise_variance:.{digits}g}")
        lines.append(f"AIC {self.aic:.{digits}g}  AICc {self.aicc:.{digits}g}  BIC {self.bic:.{digits}g}  "
                     f"FPE {self.fpe:.{digits}g}")
        lines.append(f"Fit (simulation, estimation data): {self.fit_percent:.3f} %")
        for f in self.validation:
            lines.append(f"Validation {f.name or '?'} ({f.n} samples{', step' if f.step_like else ''}): "
                         f"simulation fit {f.simulation_fit:.3f} %, {f.horizon}-step prediction fit "
                         f"{f.prediction_fit:.3f} %")
        lines.append("Residual analysis: " + self.residuals.verdict)
        sel = [c for c in self.candidates if c.selected]
        lines.append(f"Starts: {len(self.candidates)} tried ({', '.join(c.start for c in self.candidates)}); "
                     f"selected {sel[0].start if sel else '?'} ({self.selection})"
                     + ("; STARTS DISAGREE (several distinct minima)" if self.starts_disagree else "; starts agree"))
        if len(self.candidates) > 1:
            for c in self.candidates:
                vf = "" if math.isnan(c.validation_fit) else f", val fit {c.validation_fit:.2f} %"
                sf = "" if math.isnan(c.step_fit) else f", step fit {c.step_fit:.2f} %"
                fl = f" [{', '.join(c.flags)}]" if c.flags else ""
                lines.append(f"  {'*' if c.selected else ' '} {c.start:<10s} loss {c.loss:.9g}, fit "
                             f"{c.fit_percent:.2f} %{vf}{sf}{fl}")
        for w in self.warnings:
            lines.append("Warning: " + w)
        lines.append(f"Solver: {'success' if self.solver.success else 'FAILED'} ({self.solver.message}), "
                     f"{self.solver.iterations} iterations; total time {self.time_s:.3f} s")
        return "\n".join(lines)


def _fc(z: complex, digits: int) -> str:
    z = complex(z)
    if abs(z.imag) < 1e-12:
        return f"{z.real:.{digits}g}"
    return f"{z.real:.{digits}g}{z.imag:+.{digits}g}j"


# ------------------------------------------------------------ preprocessing
def _preprocess(exps: Sequence[IOData], offsets: str) -> tuple[list[IOData], list[tuple[float, float]]]:
    out, offs = [], []
    for d in exps:
        if offsets in ("none", None, False):
            out.append(d)
            offs.append((0.0, 0.0))
        elif offsets in ("mean", "initial"):
            u0, y0 = (d.u.mean(), d.y.mean()) if offsets == "mean" else (d.u[0], d.y[0])
            out.append(d.replace(u=d.u - u0, y=d.y - y0))
            offs.append((float(u0), float(y0)))
        else:
            raise IdentificationError(f"unknown offsets option {offsets!r}; use 'none', 'mean' or 'initial'")
    return out, offs


# ------------------------------------------------------------ the problem
class _Problem:
    """The PEM problem of one structure/orders on a set of experiments."""

    def __init__(self, structure, o, exps, initial, dc_prior=None, bounds=None):
        self.structure = structure
        self.o = o
        self.exps = exps
        self.initial = initial
        n_pe, n_pw = _pulse_lengths(structure, o, initial)
        self.spec = PredictorSpec(o["na"], o["nb"] if structure != "ar" else 0, o["nc"], o["nd"], o["nf"],
                                  o["nk"], n_pe, n_pw)
        self.pred = get_predictor(self.spec)
        sp = self.spec
        self.n_theta = sp.n_theta
        self.n_p = sp.n_theta + sp.n_pulse * len(exps)
        self.N = sum(d.n for d in exps)
        self.dc_prior = dc_prior
        self.lam0 = None
        self.lower = self.upper = None
        if bounds:
            names = _param_names(sp)
            lo = -np.inf * np.ones(self.n_p)
            hi = np.inf * np.ones(self.n_p)
            for k, (a, b) in bounds.items():
                if k not in names:
                    raise IdentificationError(f"bounds: unknown parameter {k!r}; parameters are {', '.join(names)}")
                lo[names.index(k)] = -np.inf if a is None else float(a)
                hi[names.index(k)] = np.inf if b is None else float(b)
                if lo[names.index(k)] > hi[names.index(k)]:
                    raise IdentificationError(f"bounds for {k}: lower {a} > upper {b}")
            self.lower, self.upper = lo, hi

    def p_from_theta(self, theta):
        return np.r_[np.asarray(theta, float), np.zeros(self.n_p - self.n_theta)]

    def evaluate(self, p):
        sp = self.spec
        es, Js = [], []
        th = p[: sp.n_theta]
        for k, d in enumerate(self.exps):
            pk = np.r_[th, p[sp.n_theta + k * sp.n_pulse: sp.n_theta + (k + 1) * sp.n_pulse]]
            e, J = self.pred.run(d.y, d.u, pk)
            if sp.n_pulse and len(self.exps) > 1:
                Jf = np.zeros((d.n, self.n_p))
                Jf[:, : sp.n_theta] = J[:, : sp.n_theta]
                c0 = sp.n_theta + k * sp.n_pulse
                Jf[:, c0: c0 + sp.n_pulse] = J[:, sp.n_theta:]
                J = Jf
            es.append(e)
            Js.append(J)
        if len(es) == 1:
            return es[0], Js[0]
        return np.concatenate(es), np.vstack(Js)

    def project(self, p):
        """Admissible point: C, D reflected inside the unit circle; None if F unstable."""
        if not np.all(np.isfinite(p)):
            return None, False
        if self.lower is not None:
            p = np.clip(p, self.lower, self.upper)
        sp = self.spec
        pol = sp.polys(p[: sp.n_theta])
        if sp.nf and not stable_poly(pol["F"], 1e-9):
            return None, False
        refl = False
        q = p.copy()
        sl = sp.slices()
        for P in ("C", "D"):
            n = getattr(sp, "n" + P.lower())
            if n and not stable_poly(pol[P], 1e-6):
                q[sl[P]] = reflect_poly(pol[P], 1.0 - 1e-6)[1:]
                refl = True
        return q, refl

    def dc_gain_and_grad(self, theta):
        sp = self.spec
        pol = sp.polys(theta)
        sa, sb, sf = pol["A"].sum(), pol["B"].sum(), pol["F"].sum()
        g = sb / (sa * sf)
        grad = np.zeros(sp.n_theta)
        sl = sp.slices()
        grad[sl["A"]] = -g / sa
        grad[sl["B"]] = 1.0 / (sa * sf)
        grad[sl["F"]] = -g / sf
        return g, grad

    def prior(self):
        if self.dc_prior is None:
            return None
        g0, sig = self.dc_prior

        def pr(p):
            g, grad = self.dc_gain_and_grad(p[: self.n_theta])
            w = math.sqrt(self.lam0) / sig
            Jr = np.zeros((1, self.n_p))
            Jr[0, : self.n_theta] = w * grad
            return np.array([w * (g - g0)]), Jr

        return pr

    def model(self, theta, noise_variance=math.nan, name=""):
        pol = self.spec.polys(theta)
        s = self.structure
        kw = {P: pol[P] for P in STRUCTURES[s]}
        if s == "ar":
            kw["B"] = (0.0,)
        return PolynomialModel(s, self.exps[0].Ts, nk=self.o["nk"] if s != "ar" else 0,
                               noise_variance=noise_variance, name=name, **kw)

    def solve(self, theta0, max_iter, free=None):
        p0 = self.p_from_theta(theta0) if len(theta0) == self.n_theta else np.asarray(theta0, float)
        if self.dc_prior is not None and self.lam0 is None:
            e, _ = self.evaluate(self.project(p0)[0] if self.project(p0)[0] is not None else p0)
            self.lam0 = max(float(e @ e) / self.N, 1e-300)
        return gauss_newton(self.evaluate, p0, project=self.project, free=free, lower=self.lower,
                            upper=self.upper, prior=self.prior(), max_iter=max_iter)


# ------------------------------------------------------------ starting points
def _stabilize(p: np.ndarray) -> np.ndarray:
    return reflect_poly(p, 0.999) if not stable_poly(p, 1e-3) else np.asarray(p, float)


def _ho_order(N: int, n: int) -> int:
    return int(min(max(20, 4 * n), max(n + 1, N // 50)))


def _iv_estimate(exps, na, nb, nk, A0, B0, iterations=2):
    """Instrumental variables with instruments simulated from the current model."""
    A, B = np.asarray(A0, float), np.asarray(B0, float)
    for _ in range(iterations):
        A = _stabilize(A)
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


def _hr_armax(exps, na, nb, nc, nk):
    """Hannan-Rissanen: high-order ARX residuals as the e(t-i) regressors."""
    N = sum(d.n for d in exps)
    nh = _ho_order(N, na + nb + nc)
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
    return A, B, _stabilize(C), (Ah, Bh)


def _reduce_plant(exps, nb, nf, nk, Ah, Bh):
    """Reduce a high-order plant Bh/Ah to (B, F) by equation error on its noise-free output."""
    sims = [IOData(t=d.t, u=d.u, y=lfilter(np.r_[np.zeros(nk), Bh], _stabilize(Ah), d.u), Ts=d.Ts) for d in exps]
    th = arx_ls(sims, nf, nb, nk)
    return th[nf:], _stabilize(np.r_[1.0, th[:nf]])


def _hr_arma(vs, nc, nd):
    """ARMA(nd, nc) for the noise v: D v = C e, by Hannan-Rissanen."""
    if nc == 0 and nd == 0:
        return np.ones(1), np.ones(1)
    N = sum(v.size for v in vs)
    nh = _ho_order(N, nc + nd)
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
    return _stabilize(C), _stabilize(D)


def _start_points(prob: _Problem, names: Sequence, rng, n_random: int, fit_kw) -> list[tuple[str, np.ndarray]]:
    s, o, exps = prob.structure, prob.o, prob.exps
    sp = prob.spec
    na, nb, nc, nd, nf, nk = (o[k] for k in ("na", "nb", "nc", "nd", "nf", "nk"))
    npl = nf if s in ("oe", "bj") else na
    out: list[tuple[str, np.ndarray]] = []
    cache: dict[str, Any] = {}

    def arx():
        if "arx" not in cache:
            th = arx_ls(exps, npl, nb, nk)
            cache["arx"] = (np.r_[1.0, th[:npl]], th[npl:])
        return cache["arx"]

    def theta_from_plant(A, B, C=(1.0,), D=(1.0,)):
        if s in ("oe", "bj"):
            return sp.theta_from(B=B, F=_stabilize(A), C=C, D=D)
        return sp.theta_from(A=A, B=B, C=C, D=D)

    def noise_for(A, B):
        """C (and D) for BJ from the plant's output error."""
        if s != "bj":
            return (1.0,), (1.0,)
        vs = [d.y - lfilter(np.r_[np.zeros(nk), B], _stabilize(A), d.u) for d in exps]
        return _hr_arma(vs, nc, nd)

    for nm in names:
        if isinstance(nm, PolynomialModel):
            out.append((nm.name or "user model", _theta_from_model(prob, nm)))
            continue
        if isinstance(nm, (np.ndarray, list, tuple)) and not isinstance(nm, str):
            th = np.asarray(nm, float)
            if th.shape != (prob.n_theta,):
                raise IdentificationError(
                    f"initial theta has {th.size} values; {s} with these orders has {prob.n_theta} "
                    f"({', '.join(_param_names(sp))})")
            _check_user_start(prob, th, "initial theta")
            out.append(("user theta", th))
            continue
        if nm == "arx":
            A, B = arx()
            C, D = noise_for(A, B)
            out.append(("arx", theta_from_plant(A, B, C, D)))
        elif nm == "iv":
            A0, B0 = arx()
            A, B = _iv_estimate(exps, npl, nb, nk, A0, B0)
            C, D = noise_for(A, B)
            out.append(("iv", theta_from_plant(A, B, C, D)))
        elif nm == "hoarx":
            if s == "armax":
                A, B, C, _ = _hr_armax(exps, na, nb, nc, nk)
                out.append(("hoarx", sp.theta_from(A=A, B=B, C=C)))
            else:
                N = sum(d.n for d in exps)
                nh = _ho_order(N, nb + nf)
                th = arx_ls(exps, nh, nh, nk)
                B, F = _reduce_plant(exps, nb, nf, nk, np.r_[1.0, th[:nh]], th[nh:])
                C, D = noise_for(F, B)
                out.append(("hoarx", sp.theta_from(B=B, F=F, C=C, D=D)))
        elif nm == "armax":
            if s not in ("oe", "bj"):
                continue
            # continuation: the plant of an ARMAX(nf, nb, nf, nk) fit
            r = fit(exps, "armax", (nf, nb, nf, nk), starts=DEFAULT_STARTS["armax"], n_random=0,
                    initial="zero", focus="prediction", diagnostics=False, max_iter=fit_kw.get("max_iter", 200))
            A, B = np.asarray(r.model.A), np.asarray(r.model.B)
            C, D = noise_for(A, B)
            out.append(("armax", theta_from_plant(A, B, C, D)))
        elif nm == "lower":
            th = _lower_order_start(prob, fit_kw.get("max_iter", 200))
            if th is not None:
                out.append(("lower", th))
        elif nm == "random":
            continue  # added after the deterministic starts have run
        else:
            raise IdentificationError(f"unknown start {nm!r}; use {', '.join(START_STRATEGIES)}, a model or a theta")
    return out


def _lower_order_start(prob: _Problem, max_iter: int, p0: float = -0.9):
    """Continuation in the order: fit one order lower, then add a pole and a zero at p0.

    The extra pole/zero pair starts exactly cancelled (the predictor is unchanged) and
    the optimiser moves it; this reaches minima whose extra pole stays physical
    where the ARX/IV starts fall into lightly damped, cancelled high-frequency pairs.
    """
    s, o = prob.structure, prob.o
    f = np.array([1.0, -p0])
    if s == "armax" and o["na"] >= 2 and o["nb"] >= 2:
        lo = (o["na"] - 1, o["nb"] - 1, max(o["nc"] - 1, 0), o["nk"])
        r = fit(prob.exps, s, lo, starts=("arx", "iv", "hoarx"), n_random=0, diagnostics=False, max_iter=max_iter,
                check_excitation=False)
        C = np.convolve(r.model.C, f) if o["nc"] >= 1 else np.ones(1)
        return prob.spec.theta_from(A=np.convolve(r.model.A, f), B=np.convolve(r.model.B, f), C=C)
    if s in ("oe", "bj") and o["nf"] >= 2 and o["nb"] >= 2:
        if s == "oe":
            lo = (o["nb"] - 1, o["nf"] - 1, o["nk"])
        else:
            lo = (o["nb"] - 1, o["nc"], o["nd"], o["nf"] - 1, o["nk"])
        r = fit(prob.exps, s, lo, starts=("arx", "iv", "hoarx"), n_random=0, diagnostics=False, max_iter=max_iter,
                check_excitation=False)
        return prob.spec.theta_from(B=np.convolve(r.model.B, f), F=np.convolve(r.model.F, f), C=r.model.C,
                                    D=r.model.D)
    return None


def _perturb(prob: _Problem, theta: np.ndarray, rng, sigma=0.1) -> np.ndarray:
    """Random start: roots of every polynomial moved by ~sigma (stable ones kept stable)."""
    sp = prob.spec
    pol = sp.polys(theta)
    new = {}
    for P in ("A", "C", "D", "F"):
        p = pol[P]
        if p.size <= 1:
            new[P] = p
            continue
        r = np.roots(p).astype(complex)
        # perturb conjugate pairs consistently: perturb upper-half/real roots, mirror
        out = []
        used = np.zeros(r.size, bool)
        for i, z in enumerate(r):
            if used[i]:
                continue
            used[i] = True
            fac = np.exp(sigma * rng.standard_normal()) * np.exp(1j * sigma * rng.standard_normal())
            z2 = z * fac if abs(z.imag) > 1e-12 else complex(z.real * np.exp(sigma * rng.standard_normal()))
            if P != "A" or abs(z) < 1:
                if abs(z2) >= 0.999:
                    z2 = z2 / abs(z2) * 0.999
            out.append(z2)
            if abs(z.imag) > 1e-12:
                j = np.argmin(np.abs(r - np.conj(z)) + used * 1e9)
                used[j] = True
                out.append(np.conj(z2))
        new[P] = np.real(np.poly(out))
    B = pol["B"] * (1 + sigma * rng.standard_normal(pol["B"].size))
    return sp.theta_from(A=new["A"], B=B, C=new["C"], D=new["D"], F=new["F"])


def _theta_from_model(prob: _Problem, m: PolynomialModel) -> np.ndarray:
    if m.structure != prob.structure:
        raise IdentificationError(f"initial model is {m.structure.upper()}, the fit is {prob.structure.upper()}")
    mo = m.orders
    o = prob.o
    for k in ORDER_FORMS[prob.structure]:
        if k == "nk":
            if mo["nk"] != o["nk"]:
                raise IdentificationError(f"initial model has nk={mo['nk']}, the fit has nk={o['nk']}")
        elif mo[k] != o[k]:
            raise IdentificationError(f"initial model has {k}={mo[k]}, the fit has {k}={o[k]}")
    th = prob.spec.theta_from(A=m.A, B=m.B, C=m.C, D=m.D, F=m.F)
    _check_user_start(prob, th, "initial model")
    return th


def _check_user_start(prob: _Problem, th: np.ndarray, what: str) -> None:
    pol = prob.spec.polys(th)
    for P in ("C", "D", "F"):
        p = pol[P]
        if p.size > 1:
            r = np.max(np.abs(np.roots(p)))
            if r >= 1.0:
                raise IdentificationError(
                    f"{what} is unstable: {P} has a root at |z| = {r:.4g} >= 1, so the predictor "
                    f"filter 1/{P} diverges; give a start with {P} stable (roots inside the unit circle)")


# ------------------------------------------------------------ diagnostics
def _identifiability(prob: _Problem, theta, cov, J, model: PolynomialModel, f_max_exc: float) -> Identifiability:
    sp = prob.spec
    nth = sp.n_theta
    Jt = J[:, :nth] if J.shape[1] >= nth else J
    cn = np.linalg.norm(Jt, axis=0)
    cn[cn == 0] = 1.0
    try:
        sv = np.linalg.svd(Jt / cn, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
        svr = np.linalg.svd(Jt, compute_uv=False)
        cond_raw = float(svr[0] / svr[-1]) if svr[-1] > 0 else math.inf
    except np.linalg.LinAlgError:
        cond = cond_raw = math.nan
    # DC gain (delta method)
    if prob.structure == "ar":
        g, gstd = math.nan, math.nan
    else:
        g, grad = prob.dc_gain_and_grad(theta)
        gstd = float(math.sqrt(max(grad @ cov @ grad, 0.0)))
    poles = model.poles()
    zeros = model.zeros()
    # pole sensitivities: den = A*F, dp = -(d den/d theta)(p) / den'(p) in z
    pol = sp.polys(theta)
    den = np.convolve(pol["A"], pol["F"])
    n = den.size - 1
    pstd = []
    sl = sp.slices()
    for p in poles:
        zinv = 1.0 / p if p != 0 else 0.0
        # den(z) = sum den_k z^{n-k}; d/dz
        dden = sum(den[k] * (n - k) * p ** (n - k - 1) for k in range(n))
        grad = np.zeros(nth, complex)
        # d den_k / d a_i = F_{k-i};  d den_k / d f_i = A_{k-i}
        for P, other in (("A", pol["F"]), ("F", pol["A"])):
            s_ = sl[P]
            for j, idx in enumerate(range(s_.start, s_.stop)):
                i = j + 1
                dd = sum(other[k - i] * p ** (n - k) for k in range(i, min(n, i + other.size - 1) + 1))
                grad[idx] = -dd / dden if dden != 0 else np.nan
        # |p| sensitivity
        ga = np.real(np.conj(p) * grad) / abs(p) if abs(p) > 0 else np.real(grad)
        pstd.append(float(math.sqrt(max(ga @ cov @ ga, 0.0))) if np.all(np.isfinite(ga)) else math.nan)
    canc = []
    for p in poles:
        for z in zeros:
            dist = abs(p - z)
            if abs(p) > 0.3 and dist < 0.02 * max(1.0, abs(p)):
                canc.append({"pole": [float(p.real), float(p.imag)], "zero": [float(z.real), float(z.imag)],
                             "distance": float(dist), "f_hz": _freq(p, model.Ts), "damping": _damp(p)})
    light = []
    for p in poles:
        if abs(p.imag) > 1e-9 and p.imag > 0:
            zeta = _damp(p)
            f = _freq(p, model.Ts)
            if zeta < 0.2 and f > f_max_exc:
                light.append({"pole": [float(p.real), float(p.imag)], "f_hz": f, "damping": zeta})
    return Identifiability(cond, cond_raw, tuple(canc), float(g), gstd, poles, np.asarray(pstd), zeros,
                           tuple(light))


def _freq(p, Ts) -> float:
    """Oscillation frequency (Hz) of a discrete pole: |arg p| / (2 pi Ts)."""
    return float(abs(np.angle(complex(p))) / (2 * np.pi * Ts))


def _damp(p) -> float:
    if p == 0:
        return 1.0
    s = np.log(complex(p))
    return float(-s.real / abs(s)) if abs(s) > 0 else 1.0


def _excited_band(exps) -> float:
    """Frequency (Hz) below which 99.9% of the input power lies."""
    fmax = 0.0
    for d in exps:
        U = np.abs(np.fft.rfft(d.u - d.u.mean())) ** 2
        f = np.fft.rfftfreq(d.n, d.Ts)
        c = np.cumsum(U)
        if c[-1] > 0:
            fmax = max(fmax, float(f[np.searchsorted(c, 0.999 * c[-1])]))
    return fmax


def _validation_fits(model, exps, horizon) -> list[ValidationFit]:
    out = []
    for d in exps:
        fs, _ = compare_model(model, d)
        fp, _ = compare_model(model, d, horizon)
        out.append(ValidationFit(d.name, d.n, fs, fp, int(horizon), _is_step_like(d.u)))
    return out


#: Largest number of parameters of an iterative (CasADi) PEM problem; ARX/AR have no limit.
MAX_PEM_PARAMETERS = 150


def _check_request(structure, o, exps, n_params, initial, check_excitation):
    N = sum(d.n for d in exps)
    nk = o["nk"]
    lag = max(o["na"], o["nk"] + o["nb"] - 1 if o["nb"] else 0, o["nc"], o["nd"], o["nf"])
    for d in exps:
        if nk >= d.n - 1:
            raise IdentificationError(
                f"{d.name or 'data'}: delay nk={nk} leaves no usable samples of the {d.n}-sample record")
    need = max(2 * n_params, n_params + 10) + lag
    if N < need:
        raise IdentificationError(
            f"{structure} orders {tuple(_named_orders(structure, o).values())} have {n_params} parameters "
            f"(lag {lag}) and need at least {need} samples; the data has {N}")
    if structure not in ("ar", "arx") and n_params > MAX_PEM_PARAMETERS:
        raise IdentificationError(
            f"{structure} orders {tuple(_named_orders(structure, o).values())} have {n_params} parameters; "
            f"a PEM fit takes at most {MAX_PEM_PARAMETERS} (fit a high-order ARX by least squares instead)")
    if structure == "ar":
        return
    for d in exps:
        if np.ptp(d.u) <= 1e-12 * max(1.0, float(np.max(np.abs(d.u)))):
            raise IdentificationError(f"{d.name or 'data'}: input u is constant ({d.u[0]:g}); it excites nothing")
    if check_excitation:
        need_pe = o["nb"] + o["na"] + o["nf"]
        pe = max(persistent_excitation_order(d.u - d.u.mean() if False else d.u, need_pe) for d in exps)
        if pe < need_pe:
            raise IdentificationError(
                f"input is not persistently exciting of order {need_pe}, which {structure} "
                f"{tuple(_named_orders(structure, o).values())} needs (it is of order {pe} only, "
                f"e.g. {pe // 2} sinusoid(s)); use a richer input (chirp, PRBS, multisine) or lower orders")


# ------------------------------------------------------------------ fit
def fit(
    data: IOData | ExperimentSet | Iterable[IOData],
    structure: str = "armax",
    orders: Sequence[int] | Mapping[str, int] | None = None,
    *,
    validation: IOData | ExperimentSet | Iterable[IOData] | None = None,
    focus: str = "prediction",
    initial: str = "zero",
    starts: Sequence[Any] | str = "auto",
    n_random: int = 2,
    seed: int = 0,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    dc_gain_prior: tuple[float, float] | None = None,
    offsets: str = "none",
    horizon: int = 10,
    max_iter: int = 200,
    loss_tol: float = 0.01,
    check_excitation: bool = True,
    diagnostics: bool = True,
    keep_signals: bool = True,
) -> FitResult:
    """Estimate a polynomial model by prediction-error minimisation.

    Parameters
    ----------
    data : IOData, ExperimentSet or iterable of IOData
        Estimation experiments (several are fitted jointly with shared parameters).
    structure : {"ar", "arx", "armax", "oe", "bj"}
    orders : tuple or dict
        In the structure's form (see the module docstring): armax ``(na, nb, nc, nk)``,
        arx ``(na, nb, nk)``, oe ``(nb, nf, nk)``, bj ``(nb, nc, nd, nf, nk)``,
        ar ``(na,)``.  Default: :data:`DEFAULT_ORDERS`.
    validation : data, optional
        Validation experiments: simulation and ``horizon``-step fits are reported and
        used to rank the local minima (a step test included, if given).
    focus : {"prediction", "simulation"}
        ``prediction`` minimises the one-step prediction error.  ``simulation``
        first fits the plant G by the output error ``y - G u`` (noise model fixed to
        1), then the noise model (C, D) with G fixed.
    initial : {"zero", "estimate"}
        Initial conditions: rest before the record, or estimated (free pulses).
    starts : "auto" or sequence
        Starting strategies (:data:`START_STRATEGIES`), PolynomialModel instances or
        theta vectors; ``"auto"`` uses :data:`DEFAULT_STARTS`.  ``n_random`` random
        perturbations of the best minimum are added (``seed``).
    bounds : dict, optional
        ``{parameter name: (lower, upper)}`` box bounds (None for unbounded).
    dc_gain_prior : (g0, std), optional
        Gaussian prior on the DC gain G(1) (mm/V), added to the criterion.
    offsets : {"none", "mean", "initial"}
        Offsets removed from u and y of every experiment before fitting.
    horizon : int
        k of the k-step prediction fit.
    loss_tol : float
        Candidates within this relative loss of the best are ranked by validation fit.
    check_excitation : bool
        Refuse inputs not persistently exciting of the needed order.

    Raises
    ------
    IdentificationError
        Bad orders, too few samples, nk too large, a non-exciting input, an unstable
        user start.  (A fit that hits the iteration limit is *returned* with
        ``solver.success = False`` and a message.)
    """
    t_start = time.perf_counter()
    s = str(structure).lower()
    o = parse_orders(s, orders)
    if focus not in ("prediction", "simulation"):
        raise IdentificationError(f"unknown focus {focus!r}; use 'prediction' or 'simulation'")
    if initial not in ("zero", "estimate"):
        raise IdentificationError(f"unknown initial {initial!r}; use 'zero' or 'estimate'")
    if int(max_iter) < 1:
        raise IdentificationError(f"max_iter must be >= 1, got {max_iter}")
    if dc_gain_prior is not None:
        try:
            g0, gs = (float(v) for v in dc_gain_prior)
        except (TypeError, ValueError):
            raise IdentificationError("dc_gain_prior must be (gain, std)") from None
        if not (gs > 0 and math.isfinite(g0)):
            raise IdentificationError(f"dc_gain_prior std must be positive, got {gs}")
        dc_gain_prior = (g0, gs)
        if s == "ar":
            raise IdentificationError("an AR model has no input: a DC-gain prior does not apply")
    raw = list(as_experiments(data))
    exps, offs = _preprocess(raw, offsets)
    vexps = []
    if validation is not None:
        vexps, _ = _preprocess(list(as_experiments(validation)), offsets)
        if any(abs(v.Ts - exps[0].Ts) > 1e-9 * exps[0].Ts for v in vexps):
            raise IdentificationError(
                f"validation data has Ts = {vexps[0].Ts:g} s, estimation data {exps[0].Ts:g} s")
    n_pe, n_pw = _pulse_lengths(s, o, initial)
    n_theta = sum(o[k] for k in ("na", "nb", "nc", "nd", "nf")) - (o["nb"] if s == "ar" else 0)
    _check_request(s, o, exps, n_theta + (n_pe + n_pw) * len(exps), initial, check_excitation)
    prob = _Problem(s, o, exps, initial, dc_gain_prior, bounds)
    warn: list[str] = []
    N = prob.N

    # ---------------------------------------------------- estimation
    cands: list[tuple[str, Any, np.ndarray]] = []  # (start, GNResult, p)
    lin = s in ("ar", "arx") and focus == "prediction" and bounds is None and dc_gain_prior is None
    solver_time = 0.0
    if lin:
        t0 = time.perf_counter()
        th = arx_ls(exps, o["na"], o["nb"] if s != "ar" else 0, o["nk"], initial)
        p = prob.p_from_theta(th)
        if prob.spec.n_pulse:
            # pulses that zero the first residuals (the rows least squares dropped)
            p = _fit_pulses(prob, p)
        e, J = prob.evaluate(p)
        dt = time.perf_counter() - t0
        from .pem import GNResult

        res = GNResult(p, float(e @ e), float(e @ e), e.size, e, J, 1, 1, True, "converged",
                       "linear least squares", dt, False)
        cands.append(("least squares", res, p))
        solver_time += dt
    else:
        rng = np.random.default_rng(seed)
        names = DEFAULT_STARTS.get(s, ("arx",)) if (isinstance(starts, str) and starts == "auto") else (
            (starts,) if isinstance(starts, (str, PolynomialModel)) else tuple(starts))
        if isinstance(starts, np.ndarray):
            names = (starts,)
        want_random = max(int(n_random), 0)
        if s in ("ar", "arx"):
            names = tuple(n for n in names if not (isinstance(n, str) and n in ("armax",))) or ("arx",)
        pts = _start_points(prob, names, rng, n_random, {"max_iter": max_iter})
        if focus == "simulation" and s != "oe":
            runner = lambda th: _solve_simulation_focus(prob, th, max_iter)  # noqa: E731
        else:
            runner = lambda th: prob.solve(th, max_iter)  # noqa: E731
        for nm, th in pts:
            r = _safe_solve(runner, th)
            if r is not None:
                cands.append((nm, r, r.p))
                solver_time += r.time_s
        good = [c for c in cands if np.isfinite(c[1].cost)]
        if good and want_random:
            best = min(good, key=lambda c: c[1].cost)
            for k in range(want_random):
                th = _perturb(prob, best[2][: prob.n_theta], rng)
                r = _safe_solve(runner, th)
                if r is not None:
                    cands.append((f"random{k + 1}", r, r.p))
                    solver_time += r.time_s
    if not cands or all(not np.isfinite(c[1].cost) for c in cands):
        raise IdentificationError(
            f"every start diverged for {s} {tuple(_named_orders(s, o).values())}: the predictor is unstable "
            f"from all initial guesses (check the data and orders)")

    # ---------------------------------------------------- ranking
    f_exc = _excited_band(exps)
    infos = []
    for nm, r, p in cands:
        th = p[: prob.n_theta]
        sse = r.sse
        m = prob.model(th)
        flags = []
        if not r.success:
            flags.append("not converged")
        if r.reflected:
            flags.append("noise roots reflected")
        if s not in ("ar",) and not m.is_stable():
            flags.append("unstable plant")
        fe = _pooled_fit([d.y for d in exps], [m.simulate(d.u) for d in exps]) if s != "ar" else math.nan
        vf = sfit = math.nan
        if vexps and s != "ar":
            vfs = [nrmse_fit(d.y, m.simulate(d.u)) for d in vexps]
            vf = float(np.mean(vfs))
            st = [f for f, d in zip(vfs, vexps) if _is_step_like(d.u)]
            sfit = float(np.mean(st)) if st else math.nan
        idf_c = _quick_cancellations(m, f_exc)
        flags += idf_c
        infos.append(dict(name=nm, res=r, p=p, loss=sse / N, fe=fe, vf=vf, sf=sfit, flags=tuple(flags)))
    finite = [i for i in infos if np.isfinite(i["loss"])]
    best_loss = min(i["loss"] for i in finite)
    admissible = [i for i in finite if i["loss"] <= best_loss * (1 + loss_tol) and "unstable plant" not in i["flags"]]
    if not admissible:
        admissible = finite
    if vexps and s != "ar":
        top = max(i["vf"] for i in admissible)
        chosen = min((i for i in admissible if i["vf"] >= top - 0.05), key=lambda i: i["loss"])
        selection = f"best validation fit among minima within {loss_tol:.0%} of the lowest loss"
    else:
        clean = [i for i in admissible if not any(f.startswith("lightly damped") for f in i["flags"])]
        pool = clean or admissible
        chosen = min(pool, key=lambda i: i["loss"])
        selection = ("lowest loss" if chosen["loss"] == best_loss else
                     f"lowest loss without flagged cancellations (within {loss_tol:.0%} of the lowest)")
    disagree = False
    if len(admissible) > 1:
        fes = [i["fe"] for i in admissible]
        vfs = [i["vf"] for i in admissible if np.isfinite(i["vf"])]
        spread = (max(fes) - min(fes)) if all(np.isfinite(fes)) else 0.0
        vspread = (max(vfs) - min(vfs)) if vfs else 0.0
        disagree = bool(spread > 0.5 or vspread > 0.5)
    if chosen["loss"] > best_loss * (1 + 1e-9):
        warn.append(f"selected minimum ({chosen['name']}) has a loss {100 * (chosen['loss'] / best_loss - 1):.3g}% "
                    f"above the lowest one, chosen for its validation fit/flags")
    cand_objs = tuple(Candidate(i["name"], float(i["loss"]), float(i["fe"]), float(i["vf"]), float(i["sf"]),
                                int(i["res"].iterations), bool(i["res"].success), i["res"].message, i["flags"],
                                np.asarray(i["p"][: prob.n_theta]), i is chosen) for i in infos)
    r = chosen["res"]
    p = chosen["p"]
    theta = np.array(p[: prob.n_theta])
    e, J = prob.evaluate(p)
    sse = float(e @ e)
    d_all = prob.n_p
    loss = sse / N
    lam = sse / max(N - d_all, 1)
    model = prob.model(theta, lam, name=f"{s} fit")
    if not diagnostics:
        cov = np.full((prob.n_theta, prob.n_theta), np.nan)
    else:
        Jc = J
        if prob.dc_prior is not None:
            _, Jr = prob.prior()(p)
            Jc = np.vstack([J, Jr])
        cov = _covariance(Jc, lam, prob.n_theta)
    stds = np.sqrt(np.maximum(np.diag(cov), 0.0))
    k = d_all
    ll = N * math.log(loss) if loss > 0 else -math.inf
    const = N * (math.log(2 * math.pi) + 1)
    aic = ll + 2 * k + const
    aicc = aic + (2 * k * (k + 1) / (N - k - 1) if N - k - 1 > 0 else math.inf)
    bic = ll + k * math.log(N) + const
    fpe = loss * (1 + k / N) / (1 - k / N) if N > k else math.inf
    success = bool(r.success)
    message = r.message
    status = r.status
    if not success:
        warn.append(f"the solver did not converge from the selected start ({message}); the best point is returned")
    if diagnostics:
        est_fits = tuple(_validation_fits(model, exps, horizon)) if s != "ar" else tuple(
            ValidationFit(d.name, d.n, math.nan, nrmse_fit(d.y, model.predict(d.y, d.u, horizon)), horizon, False)
            for d in exps)
        val_fits = tuple(_validation_fits(model, vexps, horizon)) if s != "ar" else tuple(
            ValidationFit(d.name, d.n, math.nan, nrmse_fit(d.y, model.predict(d.y, d.u, horizon)), horizon, False)
            for d in vexps)
        es = np.split(e, np.cumsum([d.n for d in exps])[:-1])
        ra = residual_analysis(es, None if s == "ar" else [d.u for d in exps])
        idf = _identifiability(prob, theta, cov, J, model, f_exc)
        fitp = _pooled_fit([d.y for d in exps], [model.simulate(d.u) for d in exps]) if s != "ar" else math.nan
        sigs = []
        if keep_signals:
            for d, ek in zip(exps, es):
                sigs.append(FitSignals(d.name, "estimation", d.t, d.u, d.y, model.simulate(d.u), ek))
            for d in vexps:
                sigs.append(FitSignals(d.name, "validation", d.t, d.u, d.y, model.simulate(d.u),
                                       model.residuals(d.y, d.u)))
    else:
        est_fits = val_fits = ()
        ra = residual_analysis([e], None)
        idf = Identifiability(math.nan, math.nan, (), math.nan, math.nan, np.zeros(0), np.zeros(0), np.zeros(0), ())
        fitp = chosen["fe"]
        sigs = []
    if idf.cancellations:
        warn.append(f"{len(idf.cancellations)} near pole-zero cancellation(s) in G: coefficients are poorly "
                    f"identifiable individually; judge the model by its fits")
    solver = SolverInfo(success, status, message, int(sum(c[1].iterations for c in cands)), solver_time)
    for a in (theta, cov, stds):
        a.setflags(write=False)
    return FitResult(
        model=model, structure=s, orders=_named_orders(s, o), theta=theta, parameter_names=_param_names(prob.spec),
        covariance=cov, std_errors=stds, loss=float(loss), noise_variance=float(lam), n_samples=int(N),
        n_parameters=int(k), aic=float(aic), aicc=float(aicc), bic=float(bic), fpe=float(fpe),
        fit_percent=float(fitp), estimation=est_fits, validation=val_fits, residuals=ra, identifiability=idf,
        candidates=cand_objs, starts_disagree=disagree, selection=selection, focus=focus, initial=initial,
        offsets=tuple(offs), solver=solver, warnings=tuple(warn), time_s=time.perf_counter() - t_start,
        signals=tuple(sigs),
    )


def _quick_cancellations(m: PolynomialModel, f_exc: float) -> list[str]:
    """Ranking flags: lightly damped poles far above the excited band (they ring on a step)."""
    flags = []
    if m.structure == "ar":
        return flags
    for p in m.poles():
        if p.imag > 1e-9 and _damp(p) < 0.2 and _freq(p, m.Ts) > 3 * f_exc:
            flags.append(f"lightly damped pole at {_freq(p, m.Ts):.3g} Hz (zeta {_damp(p):.2g})")
    return flags


def _covariance(J: np.ndarray, lam: float, n_theta: int) -> np.ndarray:
    H = J.T @ J
    try:
        Hi = np.linalg.inv(H)
        if not np.all(np.isfinite(Hi)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        Hi = np.linalg.pinv(H)
    cov = lam * Hi[:n_theta, :n_theta]
    return 0.5 * (cov + cov.T)


def _safe_solve(runner, th):
    try:
        r = runner(th)
    except ValueError:
        return None
    except (np.linalg.LinAlgError, FloatingPointError):
        return None
    return r


def _fit_pulses(prob: _Problem, p: np.ndarray) -> np.ndarray:
    """Linear least squares for the initial-condition pulses with theta fixed."""
    e, J = prob.evaluate(p)
    cols = np.arange(prob.n_theta, prob.n_p)
    dp = np.linalg.lstsq(J[:, cols], -e, rcond=None)[0]
    q = p.copy()
    q[cols] += dp
    return q


def _solve_simulation_focus(prob: _Problem, th0, max_iter):
    """Focus 'simulation': the plant by output error, then the noise model with G fixed."""
    s, o = prob.structure, prob.o
    sp = prob.spec
    # stage 1: an OE problem on the same data, plant (B, F) = (B, A) for arx/armax
    if s in ("arx", "armax"):
        oe = _Problem("oe", {**o, "nf": o["na"], "na": 0, "nc": 0, "nd": 0}, prob.exps, prob.initial,
                      prob.dc_prior, None)
        pol = sp.polys(th0)
        th_oe = oe.spec.theta_from(B=pol["B"], F=_stabilize(pol["A"]))
        r1 = oe.solve(th_oe, max_iter)
        pol1 = oe.spec.polys(r1.p[: oe.n_theta])
        th1 = sp.theta_from(A=pol1["F"], B=pol1["B"], C=pol["C"])
    else:  # bj: C = D = 1 during stage 1
        pol = sp.polys(th0)
        oe = _Problem("oe", {**o, "nc": 0, "nd": 0}, prob.exps, prob.initial, prob.dc_prior, None)
        r1 = oe.solve(oe.spec.theta_from(B=pol["B"], F=pol["F"]), max_iter)
        pol1 = oe.spec.polys(r1.p[: oe.n_theta])
        th1 = sp.theta_from(B=pol1["B"], F=pol1["F"], C=pol["C"], D=pol["D"])
    free = np.zeros(prob.n_p, bool)
    sl = sp.slices()
    free[sl["C"]] = True
    free[sl["D"]] = True
    free[sp.n_theta:] = True
    if not free.any() or s == "arx":
        e, J = prob.evaluate(prob.p_from_theta(th1))
        from .pem import GNResult

        return GNResult(prob.p_from_theta(th1), float(e @ e), float(e @ e), e.size, e, J, r1.iterations,
                        r1.n_evals, r1.success, r1.status, r1.message, r1.time_s, False)
    r2 = gauss_newton(prob.evaluate, prob.p_from_theta(th1), project=prob.project, free=free,
                      max_iter=max_iter)
    from .pem import GNResult

    return GNResult(r2.p, r2.cost, r2.sse, r2.n_res, r2.e, r2.J, r1.iterations + r2.iterations,
                    r1.n_evals + r2.n_evals, r1.success and r2.success, r2.status if r1.success else r1.status,
                    r2.message if r1.success else r1.message, r1.time_s + r2.time_s, r2.reflected)


# ------------------------------------------------------------ for plots
@dataclass(frozen=True)
class IOSpectrum:
    """Single-sided FFT magnitudes of an experiment's input and output (Fig. 5)."""

    name: str
    f_hz: np.ndarray
    U: np.ndarray
    Y: np.ndarray


def io_spectrum(data: IOData) -> IOSpectrum:
    """|FFT| of u and y (means removed), scaled by 2/N, for frequencies up to Nyquist."""
    n = data.n
    f = np.fft.rfftfreq(n, data.Ts)
    U = 2 * np.abs(np.fft.rfft(data.u - data.u.mean())) / n
    Y = 2 * np.abs(np.fft.rfft(data.y - data.y.mean())) / n
    return IOSpectrum(data.name, f, U, Y)


@dataclass(frozen=True)
class FrequencyBand:
    """Frequency response of G with a delta-method standard deviation of |G| and phase."""

    f_hz: np.ndarray
    mag: np.ndarray
    mag_std: np.ndarray
    phase_deg: np.ndarray
    phase_std_deg: np.ndarray


def frequency_response_band(result: FitResult, f_hz=None) -> FrequencyBand:
    """|G|, phase and their 1-sigma uncertainty from the parameter covariance."""
    m = result.model
    if f_hz is None:
        f_hz = np.logspace(-3, np.log10(0.5 / m.Ts), 400)
    f = np.asarray(f_hz, float)
    G = m.frequency_response(f)
    spec = PredictorSpec(*(result.orders.get(k, 0) for k in ("na", "nb", "nc", "nd", "nf", "nk")))
    th = np.asarray(result.theta, float)
    h = 1e-7 * np.maximum(1.0, np.abs(th))
    dG = np.zeros((f.size, th.size), complex)
    for i in range(th.size):
        tp = th.copy()
        tp[i] += h[i]
        pol = spec.polys(tp)
        zinv = np.exp(-2j * np.pi * f * m.Ts)
        num = np.r_[np.zeros(m.nk), pol["B"]]
        den = np.convolve(pol["A"], pol["F"])
        Gp = np.polyval(num[::-1], zinv) / np.polyval(den[::-1], zinv)
        dG[:, i] = (Gp - G) / h[i]
    cov = np.asarray(result.covariance)
    mag = np.abs(G)
    gm = np.real(np.conj(G)[:, None] * dG) / np.maximum(mag[:, None], 1e-300)
    gp = np.imag(dG / G[:, None])
    ms = np.sqrt(np.maximum(np.einsum("fi,ij,fj->f", gm, cov, gm), 0))
    ps = np.sqrt(np.maximum(np.einsum("fi,ij,fj->f", gp, cov, gp), 0))
    return FrequencyBand(f, mag, ms, np.degrees(np.unwrap(np.angle(G))), np.degrees(ps))
