"""Plant sets for robust tuning.

* :func:`fit_samples`: an identified model, then the *alternatives* of its fit (the other
  minima the data cannot rule out, ``FitResult.alternatives``: stable ones only), then models
  drawn from the parameter covariance (a FitResult with ``.model``, ``.theta``,
  ``.covariance`` and parameter names such as ``a1``, ``b0``, ``c2``, ``f1``); unstable draws
  are rejected.  A design robust over this set holds on every model the data cannot rule out.
* :func:`measured_family`: models fitted on experiments made at different times (linear or
  Hammerstein), as measured members instead of a guessed family; the set tuned over is their
  linear parts (:mod:`eapopt.tuning.model_set` runs the nonlinear loops).
* :func:`hydration_family`: the named family ``"hydration"``: the plant's DC gain and
  its slow time constant scaled, and the damping of its pole nearest z = -1 changed,
  as the EAP strip's hydration drifts (gain x[0.9, 1.25], time constant x[0.8, 1.25],
  modulus of the negative real pole x[0.98, 1.01]); corners first, then random
  members.  Poles on the unit circle (integrators) stay there, the gain of an integrating
  plant is its gain with the integrators removed, and a member is refused only when it
  has more poles on or outside the circle than the nominal plant.  The gain range keeps the paper's 0.8 mm step reachable at 7 V.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from eapopt.errors import TuningError
from eapopt.models.polynomial import PolynomialModel

__all__ = ["plant_set", "measured_family", "fit_samples", "hydration_family", "FAMILIES", "ModelCovariance", "load_model_covariance",
           "model_covariance_from_dict", "model_from_theta", "alternative_plants"]

FAMILIES = ("hydration",)


def _rebuild(model: PolynomialModel, poles, gain_factor: float, name: str) -> PolynomialModel:
    poly = np.real(np.poly(poles))
    A = tuple(float(v) for v in poly)
    # keep the numerator's shape; scale so that the DC gain is gain_factor x nominal
    B = np.asarray(model.B, float)
    g0 = model.low_frequency_gain()  # the DC gain (of the integrated lags, for an integrating plant)
    m = PolynomialModel(model.structure, model.Ts, A=A, B=tuple(B), C=model.C if model.structure in
                        ("armax", "bj") else (1.0,), D=model.D, F=model.F if model.structure in ("oe", "bj") else (1.0,),
                        nk=model.nk, name=name, units=model.units) if model.structure in ("arx", "armax") else None
    if m is None:
        raise TuningError(f"the hydration family needs an ARX/ARMAX-form plant, got {model.structure}")
    k = gain_factor * g0 / m.low_frequency_gain()
    return m.replace(B=tuple(float(v) for v in B * k))


#: A pole this close to the unit circle is on it (an integrator: the family keeps it there).
_ON_CIRCLE = 1e-9


def _n_outside(model: PolynomialModel) -> int:
    """Poles on or outside the unit circle (integrators included)."""
    return int(np.sum(np.abs(np.asarray(model.poles(), complex)) >= 1.0 - _ON_CIRCLE))


def hydration_family(model: PolynomialModel, n: int, seed: int = 0,
                     gain=(0.9, 1.25), tau=(0.8, 1.25), damping=(0.98, 1.01)):
    """``n`` members (the nominal first) and their names."""
    if n < 1:
        raise TuningError(f"a plant set needs at least 1 member, got {n}")
    poles = np.asarray(model.poles(), complex)
    inside = [i for i, p in enumerate(poles) if abs(p) < 1.0 - _ON_CIRCLE]  # integrators stay at z = 1
    real_pos = [i for i in inside if abs(poles[i].imag) < 1e-12 and poles[i].real > 0]
    slow = max(real_pos, key=lambda i: poles[i].real) if real_pos else None
    neg = min(inside, key=lambda i: abs(poles[i] + 1)) if inside else None
    corners = [(1.0, 1.0, 1.0), (gain[0], tau[1], damping[1]), (gain[1], tau[0], damping[0]),
               (gain[0], tau[0], damping[0]), (gain[1], tau[1], damping[1]),
               (gain[0], 1.0, 1.0), (gain[1], 1.0, 1.0), (1.0, tau[0], 1.0), (1.0, tau[1], 1.0)]
    rng = np.random.default_rng(seed)
    while len(corners) < n:
        corners.append((rng.uniform(*gain), rng.uniform(*tau), rng.uniform(*damping)))
    out, names = [], []
    for (g, c, d) in corners[:n]:
        p = poles.copy()
        if slow is not None:
            p[slow] = poles[slow] ** (1.0 / c)
        if neg is not None and neg != slow:
            p[neg] = poles[neg] * d
            if abs(poles[neg].imag) > 1e-12:  # move the conjugate partner with it
                partner = int(np.argmin(np.abs(poles - poles[neg].conjugate())))
                p[partner] = poles[partner] * d
        nm = "nominal" if (g, c, d) == (1.0, 1.0, 1.0) else f"gain x{g:.3g}, tau x{c:.3g}, damping x{d:.3g}"
        member = _rebuild(model, p, g, nm)
        if _n_outside(member) > _n_outside(model):
            raise TuningError(f"the hydration family member '{nm}' is unstable where the nominal plant is not (pole "
                              f"modulus {max(abs(z) for z in member.poles()):.4g}); narrow the damping range")
        out.append(member)
        names.append(nm)
    return tuple(out), tuple(names)


_NAME = re.compile(r"^([abcdf])_?(\d+)$", re.IGNORECASE)


@dataclass(frozen=True)
class ModelCovariance:
    """What :func:`fit_samples` needs of a fit: the model, its parameters and covariance, and the
    alternative minima (a :class:`eapopt.identification.FitResult` has them too)."""

    model: PolynomialModel
    theta: np.ndarray
    covariance: np.ndarray
    parameter_names: tuple[str, ...]
    alternatives: tuple = ()  # objects with .model (and .start), as FitResult.alternatives


def load_model_covariance(path) -> ModelCovariance:
    """The model and parameter covariance stored by ``eapopt fit --out`` in a model JSON.

    Raises
    ------
    TuningError
        The file has no covariance (a hand-written model, or a named one), or its
        parameter names, covariance and model do not agree.
    """
    from eapopt._util.files import read_json_file

    d, p = read_json_file(path, TuningError, "model")
    return model_covariance_from_dict(d, where=str(p))


def model_covariance_from_dict(d, *, where: str = "model") -> ModelCovariance:
    """:func:`load_model_covariance` of a parsed model JSON (or one entry of its ``alternatives``)."""
    from eapopt.models.hysteresis import is_hammerstein
    from eapopt.models.polynomial import model_from_dict, stored_covariance

    model = model_from_dict(d, where=where)
    if is_hammerstein(model):
        raise TuningError(f"{where}: a Hammerstein model (hysteresis ahead of G): drawing plants from its covariance "
                          "covers linear models only")
    stored = stored_covariance(d, where=where, error=TuningError)
    if stored is None:
        raise TuningError(f"{where}: no parameter covariance in this model file (write one with `eapopt fit --out`) "
                          "- robust tuning from a fit needs it")
    names, cov = stored
    theta = []
    for nm in names:
        m = _NAME.match(str(nm))
        if not m:
            raise TuningError(f"{where}: cannot map parameter name {nm!r} to a polynomial coefficient")
        poly = getattr(model, m.group(1).upper())
        i = int(m.group(2))
        theta.append(float(poly[i]) if i < len(poly) else 0.0)
    return ModelCovariance(model, np.asarray(theta), cov, tuple(str(n) for n in names),
                           _alternatives(d, where))


@dataclass(frozen=True)
class _StoredAlternative:
    start: str
    model: PolynomialModel


def _alternatives(d: dict, where: str) -> tuple:
    """The ``alternatives`` of a model JSON written by ``eapopt fit --out`` (their models)."""
    from eapopt.models.polynomial import model_from_dict

    out = []
    for i, a in enumerate(d.get("alternatives") or ()):
        if not isinstance(a, dict) or not isinstance(a.get("model"), dict):
            raise TuningError(f"{where}: alternative {i + 1} has no model")
        out.append(_StoredAlternative(str(a.get("start", f"alternative {i + 1}")),
                                      model_from_dict(a["model"], where=f"{where} alternative {i + 1}")))
    return tuple(out)


def alternative_plants(fit) -> tuple[tuple[PolynomialModel, ...], tuple[str, ...]]:
    """The stable alternatives of a fit (or of a stored model file) and their names."""
    out, names = [], []
    for a in getattr(fit, "alternatives", ()) or ():
        m = a.model
        if m.is_stable():
            out.append(m.replace(name=f"alternative ({a.start})"))
            names.append(f"alternative ({a.start})")
    return tuple(out), tuple(names)


def _check_covariance(cov: np.ndarray, where: str) -> None:
    """A covariance must be symmetric positive semidefinite (to rounding): the model files' own check."""
    from eapopt.models.polynomial import stored_covariance

    stored_covariance({"parameter_names": [str(i) for i in range(len(cov))], "covariance": cov}, where=where,
                      error=TuningError)


def fit_samples(fit, n: int, seed: int = 0):
    """``n`` models: the fit's own model, its stable alternatives, then draws from N(theta, covariance)."""
    if int(n) < 1:
        raise TuningError(f"a plant set needs at least 1 member, got {n}")
    model = fit.model
    alts, alt_names = alternative_plants(fit)
    if n > 1 and alts:
        alts, alt_names = alts[: int(n) - 1], alt_names[: int(n) - 1]
    else:
        alts, alt_names = (), ()
    theta = np.asarray(fit.theta, float).ravel()
    cov = np.asarray(fit.covariance, float)
    names = list(getattr(fit, "parameter_names", None) or getattr(fit, "names", None) or [])
    if len(names) != theta.size or cov.shape != (theta.size, theta.size):
        raise TuningError("the fit's theta, covariance and parameter names do not match in size")
    _check_covariance(cov, "the fit")
    rng = np.random.default_rng(seed)
    out, labels = [model, *alts], ["nominal", *alt_names]
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        th = rng.multivariate_normal(theta, cov)
        try:
            cand = model_from_theta(model, names, th, name=f"sample {len(out) - len(alts)}")
        except TuningError:
            raise
        except Exception:  # noqa: BLE001
            continue
        if cand.is_stable():
            out.append(cand)
            labels.append(f"sample {len(out) - 1 - len(alts)}")
    if len(out) < n:
        raise TuningError(f"only {len(out)} of {n} covariance samples give a stable plant")
    return tuple(out), tuple(labels)


def model_from_theta(model: PolynomialModel, names, theta, *, name: str = "") -> PolynomialModel:
    """``model`` with the coefficients named ``names`` (``a1``, ``b0``, ...) set to ``theta``.

    Raises
    ------
    TuningError
        A name that is no polynomial coefficient; ModelError (or ValueError) from the model
        when the coefficients make no valid model.
    """
    polys = {k: list(getattr(model, k)) for k in "ABCDF"}
    for nm, v in zip(names, theta):
        m = _NAME.match(str(nm))
        if not m:
            raise TuningError(f"cannot map parameter name {nm!r} to a polynomial coefficient")
        P, i = m.group(1).upper(), int(m.group(2))
        while len(polys[P]) <= i:
            polys[P].append(0.0)
        polys[P][i] = float(v)
    return model.replace(**{k: tuple(v) for k, v in polys.items()}, name=name)


def plant_set(model: PolynomialModel, n: int, *, fit=None, family: str = "hydration", seed: int = 0):
    """A plant set of ``n`` members: from ``fit``'s covariance, or the named family.

    Parameters
    ----------
    model : PolynomialModel
        The nominal plant (the set's first member).
    n : int
        Number of members (>= 1, the nominal included).
    fit : FitResult or ModelCovariance, optional
        Draw the members from its parameter covariance.
    family : str
        Without ``fit``: the named family of variations (``"hydration"``: gain and speed of the
        strip's hydration state).
    seed : int
        Seed of the draws.

    Returns
    -------
    tuple of PolynomialModel
    """
    if fit is not None:
        return fit_samples(fit, n, seed)
    if family not in FAMILIES:
        raise TuningError(f"unknown plant family {family!r}; use one of {', '.join(FAMILIES)}")
    return hydration_family(model, n, seed)


def measured_family(models, names=None) -> tuple[tuple, tuple, tuple[str, ...]]:
    """``(members, linear parts, names)`` of a set of measured models (a Hammerstein model alone, or a sequence).

    Parameters
    ----------
    models : model or sequence of models
        PolynomialModel or HammersteinModel members.
    names : sequence of str, optional
        Their names (default each model's ``name``, else ``model 1``, ...; repeated names are numbered).
    """
    from eapopt.models.hysteresis import HammersteinModel, is_hammerstein

    ms = (models,) if isinstance(models, (PolynomialModel, HammersteinModel)) else tuple(models)
    if not ms:
        raise TuningError("a model set needs at least one model")
    for i, m in enumerate(ms):
        if not isinstance(m, (PolynomialModel, HammersteinModel)):
            raise TuningError(f"model {i + 1} of the set is a {type(m).__name__}, not a model")
    names = tuple(str(n) for n in (names if names is not None else
                                   [m.name or f"model {i + 1}" for i, m in enumerate(ms)]))
    if len(names) != len(ms):
        raise TuningError(f"{len(names)} names for {len(ms)} models")
    if len(set(names)) < len(names):
        names = tuple(f"{n} ({i + 1})" for i, n in enumerate(names))
    linear = tuple(m.linear if is_hammerstein(m) else m for m in ms)
    for m, nm in zip(linear, names):
        if abs(m.Ts - linear[0].Ts) > 1e-9 * linear[0].Ts:
            raise TuningError(f"model {nm!r} has Ts = {m.Ts:g} s, the first model {linear[0].Ts:g} s: one design "
                              "needs models at one sampling period")
    return ms, linear, names
