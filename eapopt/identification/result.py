"""Result types of :func:`~eapopt.identification.fit`: :class:`FitResult` and its parts."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from eapopt._util.casadi_backend import SolverInfo
from eapopt._util.formatting import fmt
from eapopt.data.units import suffix
from eapopt.identification.excitation import Excitation
from eapopt.identification.residual_tests import ResidualAnalysis
from eapopt.identification.selection import Alternative
from eapopt.models.polynomial import STRUCTURES, PolynomialModel

__all__ = ["ValidationFit", "Candidate", "Identifiability", "FitSignals", "FitResult", "fit_verdict",
           "residual_failure"]


@dataclass(frozen=True)
class ValidationFit:
    """Fit of a model on one experiment (estimation or validation)."""

    name: str
    n: int
    simulation_fit: float
    prediction_fit: float
    horizon: int
    step_like: bool
    initial_state_fit: float = math.nan  # simulation fit with the initial conditions estimated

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
    lr: float = 0.0  # N ln(loss / lowest loss), the likelihood-ratio statistic
    kept: bool = True  # not ruled out by the data (lr within the chi-square bound)
    minimum: int = 0  # index of the first candidate that reached the same minimum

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

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit`.  ``loss`` is the mean squared one-step prediction error.

    ``theta`` follows ``parameter_names`` (a1.., b0.., c1.., d1.., f1..); ``covariance``
    and ``std_errors`` are asymptotic (``noise_variance * (J'J)^-1``).

    Attributes
    ----------
    model : PolynomialModel
        The estimated model (with its covariance, units and offsets).
    structure : str
        ``ar``, ``arx``, ``armax``, ``oe`` or ``bj``.
    orders : dict
        The orders by name (``na``, ``nb``, ``nc``, ``nd``, ``nf``, ``nk``).
    theta : ndarray
        The estimate, in the order of ``parameter_names``.
    parameter_names : tuple of str
        ``a1..``, ``b0..``, ``c1..``, ``d1..``, ``f1..``.
    covariance, std_errors : ndarray
        Asymptotic covariance of ``theta`` and the standard errors (its diagonal's roots).
    loss : float
        Mean squared one-step prediction error on the estimation data.
    noise_variance : float
        Unbiased innovation variance, ``N loss / (N - n_parameters)``.
    n_samples, n_parameters : int
        Samples used in the loss and parameters estimated.
    aic, aicc, bic, fpe : float
        Akaike (and its small-sample correction), Bayesian criteria and the final prediction
        error, as MATLAB's ``aic``/``fpe`` define them.
    fit_percent : float
        Simulation fit on the estimation data, ``100 (1 - |y - y_sim| / |y - mean y|)``.
    estimation, validation : tuple of ValidationFit
        Prediction and simulation fits per estimation and per validation experiment.
    residuals : ResidualAnalysis
        Whiteness and input-independence tests of the prediction errors.
    identifiability : Identifiability
        Conditioning of the problem and the uncertainty of derived quantities (poles, DC gain).
    candidates : tuple of Candidate
        The local minimum each start reached, best first.
    starts_disagree : bool
        Starts ended at minima of different loss (the label of ``agreement`` says how).
    selection : str
        Why this minimum was chosen among the candidates (the principle used).
    focus : str
        ``prediction`` or ``simulation``: the criterion minimised.
    initial : str
        How the initial conditions were handled (``zero`` or ``estimate``).
    offsets : tuple of (float, float)
        Input and output levels removed from each experiment before fitting.
    solver : SolverInfo
        The selected minimum's solver status, iterations and time.
    warnings : tuple of str
        Every warning of the fit, one line each.
    time_s : float
        Wall time of the fit (s).
    signals : tuple of FitSignals
        Measured and model signals per experiment (for plots; empty with ``keep_signals=False``).
    excitation : Excitation or None
        What the input excites: persistent-excitation order, excited and supported band.
    alternatives : tuple of Alternative
        Other minima the data cannot rule out (a likelihood-ratio test at ``alpha``).
    flags : tuple of str
        Reasons the model is not trustworthy (unstable, diverging simulation, fit below the
        mean); empty when ``ok``.
    agreement : str
        How the starts' minima relate, in words (for the summary).
    delay : DelayEstimate or None
        The delay estimate when ``nk = "auto"``.
    frf : EmpiricalFRF or None
        The data's own frequency response (for the Bode overlay).
    hysteresis : HysteresisEstimate or None
        A Hammerstein fit's operator estimate: plays, weights and the hysteresis ratio with its
        uncertainty (``None`` for a linear fit).
    operating_point : OperatingPoint or None
        The operating point removed from the first estimation record (``offsets="auto"``: only
        when the record is not about the origin).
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
    excitation: Excitation | None = None
    alternatives: tuple[Alternative, ...] = ()
    flags: tuple[str, ...] = ()
    agreement: str = ""
    delay: Any = None  # DelayEstimate when nk = "auto"
    frf: Any = field(default=None, repr=False)  # EmpiricalFRF: what the data show (frf.py imports this module)
    hysteresis: Any = None  # HysteresisEstimate of a Hammerstein fit (hysteretic.py imports this module)
    operating_point: Any = None  # OperatingPoint removed from the first estimation record

    # ----------------------------------------------------------- accessors
    @property
    def success(self) -> bool:
        return self.solver.success

    @property
    def ok(self) -> bool:
        """Converged, the model is stable, does not diverge, fits better than its mean, and its
        residuals pass the whiteness and input-independence tests."""
        return bool(self.solver.success and not self.flags and self.residuals.passed)

    @property
    def verdict(self) -> str:
        """One line: ``ok``, or what is wrong and what it means (:func:`fit_verdict`)."""
        return fit_verdict(self.solver.success, self.flags, self.residuals, structure=self.structure,
                           initial=self.initial, model=self.model)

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
            "operating_point": None if self.operating_point is None else self.operating_point.to_dict(),
            "solver": self.solver.to_dict(),
            "warnings": list(self.warnings),
            "time_s": self.time_s,
            "excitation": None if self.excitation is None else self.excitation.to_dict(),
            "alternatives": [a.to_dict() for a in self.alternatives],
            "flags": list(self.flags),
            "ok": self.ok,
            "verdict": self.verdict,
            "agreement": self.agreement,
            "delay": None if self.delay is None else self.delay.to_dict(),
            "frf": None if self.frf is None else self.frf.to_dict(),
            "hysteresis": None if self.hysteresis is None else self.hysteresis.to_dict(),
        }

    def model_json_extra(self) -> dict[str, Any]:
        """The result fields written next to the model in ``eapopt fit --out``."""
        d = self.to_dict()
        keep = ("orders", "parameter_names", "loss", "noise_variance", "fit_percent", "std_errors",
                "covariance", "aic", "aicc", "bic", "fpe", "n_samples", "focus", "initial", "operating_point",
                "validation", "starts_disagree", "selection", "solver", "warnings", "excitation", "alternatives",
                "flags", "ok", "verdict", "agreement")
        out = {k: d[k] for k in keep}
        out["experiment_offsets"] = d["offsets"]
        out["residuals"] = {"passed": self.residuals.passed, "verdict": self.residuals.verdict}
        out["identifiability"] = d["identifiability"]
        if self.hysteresis is not None:
            out["hysteresis_estimate"] = d["hysteresis"]
        out["candidates"] = [{k: c[k] for k in ("start", "loss", "fit_percent", "validation_fit", "step_fit",
                                                 "success", "flags", "selected", "lr", "kept", "minimum")}
                             for c in d["candidates"]]
        return out

    def summary(self, digits: int = 6) -> str:
        """Human-readable summary (what ``eapopt fit`` prints)."""
        m = self.model
        o = ", ".join(f"{k}={v}" for k, v in self.orders.items())
        lines = [f"{self.structure.upper()} model ({o}), Ts = {m.Ts:g} s, {self.n_samples} samples, "
                 f"focus = {self.focus}, initial = {self.initial}"]
        u_unit, y_unit = m.units
        if u_unit and y_unit:
            lines.append(f"Units: input {u_unit}, output {y_unit}")
        else:
            known = f"input {u_unit or 'not stated'}, output {y_unit or 'not stated'}" if u_unit or y_unit else "not stated"
            lines.append(f"Units: {known} (give --units U,Y, or header suffixes such as voltage_V, position_um)")
        if self.operating_point is not None and self.operating_point.removed:
            lines.append("Operating point: " + self.operating_point.describe(m.units))
        if self.hysteresis is not None:
            h = self.hysteresis
            lines.append("Input hysteresis: " + h.describe())
            lines.append("  thresholds r = [" + ", ".join(f"{v:.4g}" for v in h.thresholds) + "]")
            lines.append("  weights    w = [" + ", ".join(f"{v:.4g} +- {s:.2g}" for v, s in zip(h.weights, h.weight_std))
                         + "]")
        lin = getattr(m, "linear", m)
        lines.append(("Linear part G, p" if lin is not m else "P") + "olynomials (ascending powers of q^-1):")
        for P in ("A", "B", "C", "D", "F"):
            if P in STRUCTURES[self.structure]:
                lines.append(f"  {P} = [" + ", ".join(f"{v:.{digits}g}" for v in getattr(lin, P)) + "]")
        lines.append("Parameters (estimate +- std error):")
        for n, v, s in zip(self.parameter_names, self.theta, self.std_errors):
            rel = abs(s / v) * 100 if v != 0 else math.inf
            lines.append(f"  {n:>4s} = {v: .{digits}g} +- {s:.{digits - 3}g}   ({rel:.3g} %)")
        idf = self.identifiability
        lines.append("Pole/zero/gain form of G:")
        lines.append("  poles: " + ", ".join(f"{_fc(p, digits)}" + ("" if math.isnan(s) else f" (|p| +- {s:.2g})")
                                             for p, s in zip(idf.poles, idf.pole_std)))
        lines.append("  zeros: " + (", ".join(_fc(z, digits) for z in idf.zeros) or "none")
                     + (f"  (+ {m.nk} delay)" if m.nk else ""))
        lines.append(f"  DC gain: {idf.dc_gain:.{digits}g} +- {idf.dc_gain_std:.3g}{suffix(lin.gain_unit)}")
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
        if self.delay is not None:
            lines.append("Delay (nk = auto): " + self.delay.describe())
        lines += self._summary_fits()
        lines += self._summary_starts()
        for w in self.warnings:
            lines.append("Warning: " + w)
        verdict = self.verdict
        lines.append(f"Solver: {'success' if self.solver.success else 'FAILED'} ({self.solver.message}), "
                     f"{self.solver.iterations} iterations; total time {self.time_s:.3f} s; verdict: {verdict}")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        """The fit as HTML (a notebook's rich output): verdict, parameters with their errors, fits."""
        import html

        from eapopt._util.formatting import html_block, html_table

        o = ", ".join(f"{k}={v}" for k, v in self.orders.items())
        verdict = html.escape(self.verdict)
        params = html_table([(n, v, s, abs(s / v) * 100 if v != 0 else math.inf)
                             for n, v, s in zip(self.parameter_names, self.theta, self.std_errors)],
                            ("parameter", "estimate", "std error", "relative (%)"), "parameters")
        stats = html_table([(self.fit_percent, self.loss, self.noise_variance, self.aic, self.bic, self.n_samples)],
                           ("fit (%)", "loss", "noise variance", "AIC", "BIC", "samples"), "fit")
        title = f"{self.structure.upper()} model ({o}), Ts = {self.model.Ts:g} s: {verdict}"
        return html_block(title, self._summary_fits() + [f"Warning: {w}" for w in self.warnings], [params, stats])

    def _summary_fits(self) -> list[str]:
        """Fit, supported band and validation lines (percentages to 5 significant digits)."""
        lines = [f"Fit (simulation, estimation data): {_pct(self.fit_percent)}"]
        if self.excitation is not None and self.structure != "ar":
            ex = self.excitation
            lines.append(f"Supported band: {ex.f_lo_hz:.4g}-{ex.f_hi_hz:.4g} Hz (99 % of the input power); "
                         f"above {ex.f_hi_hz:.4g} Hz the model is extrapolated")
        for f in self.validation:
            lines.append(f"Validation {f.name or '?'} ({f.n} samples{', step' if f.step_like else ''}): "
                         f"simulation fit {_pct(f.simulation_fit)}, {f.horizon}-step prediction fit "
                         f"{_pct(f.prediction_fit)}" + _initial_state_note(f))
        lines.append("Residual analysis: " + self.residuals.verdict)
        return lines

    def _summary_starts(self) -> list[str]:
        """The starts, their minima (judged by their losses), the selection and the alternatives."""
        sel = [c for c in self.candidates if c.selected]
        lines = [f"Starts: {len(self.candidates)} tried ({', '.join(c.start for c in self.candidates)}); "
                 f"{self.agreement or ('starts disagree' if self.starts_disagree else 'starts agree')}",
                 f"Selected: {sel[0].start if sel else '?'} ({self.selection})"]
        if len(self.candidates) > 1:
            for c in self.candidates:
                vf = "" if math.isnan(c.validation_fit) else f", val fit {_pct(c.validation_fit)}"
                sf = "" if math.isnan(c.step_fit) else f", step fit {_pct(c.step_fit)}"
                fl = f" [{'; '.join(c.flags)}]" if c.flags else ""
                same = "" if c.minimum == self.candidates.index(c) else f" (= {self.candidates[c.minimum].start})"
                lines.append(f"  {'*' if c.selected else ' '} {c.start:<10s} loss {c.loss:.6g}{same}, LR {fmt(c.lr, 4)}, "
                             f"fit {_pct(c.fit_percent)}{vf}{sf}{fl}")
        if self.alternatives:
            lines.append(f"Alternatives (minima the data cannot rule out): {len(self.alternatives)}")
            lines += ["  " + a.describe() for a in self.alternatives]
        elif len(self.candidates) > 1:
            lines.append("Alternatives: none (every other minimum is ruled out by the data or the same minimum)")
        return lines


def fit_verdict(success: bool, flags: tuple[str, ...], residuals: ResidualAnalysis, *, structure: str = "",
                initial: str = "", model=None) -> str:
    """The verdict on a fit: ``"ok"`` or what is wrong and what it means.

    Parameters
    ----------
    success : bool
        The solver converged.
    flags : tuple of str
        The model's hard flags (unstable, diverging, a negative fit).
    residuals : ResidualAnalysis
        The residual tests of the fit.
    structure, initial : str
        The fit's structure and initial conditions (they make the advice of failed residual
        tests specific; :func:`residual_failure`).
    model : PolynomialModel, optional
        The fitted model (the same).

    Returns
    -------
    str
        ``NOT CONVERGED``, ``NOT TRUSTWORTHY (...)`` or ``RESIDUALS FAIL: ...`` with the reason,
        else ``ok (...)`` with the checks that passed.
    """
    if not success:
        return "NOT CONVERGED (the best point is not a minimum; raise --max-iter or change the starts)"
    if flags:
        return "NOT TRUSTWORTHY (" + "; ".join(flags) + ")"
    if not residuals.passed:
        return "RESIDUALS FAIL: " + residual_failure(residuals, structure=structure, initial=initial, model=model)
    tests = "residuals white and independent of the input" if residuals.has_input else "residuals white"
    return f"ok (converged; stable and not diverging; {tests})"


#: A real pole this close to z = 1 carries an unknown initial level through a record fitted
#: from rest (:func:`residual_failure`).
INTEGRATING_POLE_GAP = 1e-3

_NOISE_ADVICE = {"oe": "OE has no noise model: fit ARMAX or BJ", "arx": "the noise model needs ARMAX or BJ, or more order",
                 "armax": "the noise model needs more order (nc)", "bj": "the noise model needs more order (nc, nd)"}


def residual_failure(residuals: ResidualAnalysis, *, structure: str = "", initial: str = "", model=None) -> str:
    """What failed residual tests mean, in one sentence (empty when they pass).

    Parameters
    ----------
    residuals : ResidualAnalysis
        The residual tests of a fit.
    structure : str
        The fitted structure: the advice names what it lacks (OE: a noise model; ARMAX, BJ:
        noise order); empty: the general advice.
    initial : str
        The fit's initial conditions: with ``"zero"``, an output-error model (OE, BJ) whose
        plant has a real pole within :data:`INTEGRATING_POLE_GAP` of z = 1 is told to estimate
        them first (an integrator carries the record's unknown initial level through every
        sample, a constant residual no noise model removes).
    model : PolynomialModel, optional
        The fitted model (its poles).

    Returns
    -------
    str
    """
    if residuals.passed:
        return ""
    if residuals.has_input and not residuals.cross_pass:
        return ("the residuals are correlated with the input, so the model does not explain the data: "
                "the plant needs more order or another delay (nk), or the actuator is not linear")
    s = str(structure).lower()
    first = ""
    if model is not None and initial == "zero" and s in ("oe", "bj"):
        import numpy as np

        p = np.asarray(getattr(model, "linear", model).poles())  # a Hammerstein model's poles are its linear part's
        near = p[(np.abs(p.imag) < 1e-9) & (np.abs(p.real - 1) < INTEGRATING_POLE_GAP)].real
        if near.size:
            first = (f"the plant integrates (a pole at z = {float(near.max()):.9g}) from an unknown initial level: "
                     f"refit with --initial estimate (initial='estimate') first; else ")
    noise = _NOISE_ADVICE.get(s, "the noise model needs more order (or ARMAX/BJ)")
    return ("the residuals are not white, so the model does not explain the data: " + first + noise
            + ", the plant more order or another delay, or the actuator is not linear")


def _pct(v: float) -> str:
    """A percentage to 5 significant digits (a diverging fit prints as -1.3e+29 %, not 30 digits)."""
    return f"{fmt(float(v), 5)} %"


def _initial_state_note(f: ValidationFit) -> str:
    """The fit with estimated initial conditions, when the record does not start at rest (it differs by
    more than a point from the fit from rest)."""
    if not (abs(f.initial_state_fit - f.simulation_fit) > 1.0):
        return ""
    return f"; {_pct(f.initial_state_fit)} with its initial conditions estimated (the record does not start at rest)"


def _fc(z: complex, digits: int) -> str:
    z = complex(z)
    if abs(z.imag) < 1e-12:
        return f"{z.real:.{digits}g}"
    return f"{z.real:.{digits}g}{z.imag:+.{digits}g}j"

