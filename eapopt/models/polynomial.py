"""Discrete-time polynomial models in the backward shift operator q^-1.

One class, :class:`PolynomialModel`, holds the general form

    A(q) y(t) = q^-nk B(q)/F(q) u(t) + C(q)/D(q) e(t),

with every polynomial in ascending powers of q^-1 (``A = [1, a1, ..., a_na]``,
``B = [b0, ..., b_{nb-1}]`` multiplying ``u(t - nk)``).  The named structures fix
which polynomials are free (the others are ``[1]``):

=========  ====================  ==========================================
structure  free polynomials      model
=========  ====================  ==========================================
``ar``     A                     A y = e
``arx``    A, B                  A y = q^-nk B u + e
``armax``  A, B, C               A y = q^-nk B u + C e
``oe``     B, F                  y = q^-nk B/F u + e
``bj``     B, C, D, F            y = q^-nk B/F u + C/D e
=========  ====================  ==========================================

The structure is always given by name, never guessed from how many polynomials
were passed.  The plant ("deterministic part") is ``G = q^-nk B / (A F)`` and the
noise model ``H = C / (A D)``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from eapopt._util.double_range import check_coefficients
from eapopt._util.files import atomic_write_json, json_safe, read_json_file
from eapopt._util.filtering import lfilter
from eapopt._util.formatting import fmt_complex
from eapopt.data.offsets import offsets_dict, operating_pair
from eapopt.data.units import ratio, suffix, units_dict, units_from
from eapopt.errors import DataError, ModelError

__all__ = [
    "STRUCTURES",
    "load_model_or_name",
    "PolynomialModel",
    "from_control",
    "as_model",
    "is_control_system",
    "load_model",
    "save_model",
    "model_from_dict",
    "to_descending",
]

#: Free polynomials of each structure.
STRUCTURES: Mapping[str, tuple[str, ...]] = {
    "ar": ("A",),
    "arx": ("A", "B"),
    "armax": ("A", "B", "C"),
    "oe": ("B", "F"),
    "bj": ("B", "C", "D", "F"),
}
_MONIC = ("A", "C", "D", "F")
_STABILITY_TOL = 1e-9


def _poly(x, name: str) -> tuple[float, ...]:
    try:
        a = np.atleast_1d(np.asarray(x, dtype=float)).reshape(-1)
    except (TypeError, ValueError):
        raise ModelError(f"polynomial {name} is not a list of numbers") from None
    if a.size == 0:
        raise ModelError(f"polynomial {name} is empty")
    if not np.all(np.isfinite(a)):
        raise ModelError(f"polynomial {name} has NaN/inf coefficients")
    check_coefficients(((f"{name}[{i}]", v) for i, v in enumerate(a)), ModelError, f"polynomial {name}")
    return tuple(float(v) for v in a)


#: A polynomial ``p`` of ``n`` coefficients has a root at z = 1 when
#: ``|p(1)| <= _UNIT_ROOT_ULPS * n * eps * sum |p_i|``: the rounding of summing the expanded
#: coefficients (a ZOH-discretised integrator's stay below 1e-16 sum |p_i|).  A cluster of ``k``
#: slow poles at a distance ``d`` from 1 has ``p(1) = d^k``, so a looser bound counts slow lags
#: sampled fast as integrators (``1/(s+1)^4`` at 1 ms has ``p(1) = 6e-14 sum |p_i|``).
_UNIT_ROOT_ULPS = 4.0


def _unit_root_tol(p: np.ndarray) -> float:
    return _UNIT_ROOT_ULPS * p.size * float(np.finfo(float).eps) * max(float(np.sum(np.abs(p))), 1e-300)


def _deflate_unit_root(p: np.ndarray) -> np.ndarray:
    """``p / (z - 1)``: coefficients in descending powers of z, or ``p / (1 - q^-1)`` in
    ascending powers of q^-1 (the same recursion; the remainder ``p(1)`` dropped)."""
    return np.cumsum(np.asarray(p, dtype=float))[:-1]


def _has_unit_root(p: np.ndarray) -> bool:
    return p.size > 1 and abs(float(np.sum(p))) <= _unit_root_tol(p)


def _unit_root_count(p: np.ndarray) -> int:
    """The multiplicity of the root z = 1 of ``p``."""
    k = 0
    while _has_unit_root(p):
        p, k = _deflate_unit_root(p), k + 1
    return k


def _strip_unit_roots(num, den) -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)`` with the factors ``(z - 1)`` common to both divided out."""
    num, den = np.trim_zeros(np.asarray(num, float), "f"), np.trim_zeros(np.asarray(den, float), "f")
    while _has_unit_root(num) and _has_unit_root(den):
        num, den = _deflate_unit_root(num), _deflate_unit_root(den)
    return num, den


def to_descending(num_asc, den_asc, nk: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Turn ``q^-nk num(q^-1) / den(q^-1)`` into (num, den) in descending powers of z.

    Both returned arrays have the same length, so ``num[0]`` is the direct-feedthrough
    coefficient (zero when the transfer function is strictly proper).
    """
    num_asc = np.asarray(num_asc, dtype=float)
    den_asc = np.asarray(den_asc, dtype=float)
    n = max(len(num_asc) + nk, len(den_asc))
    num = np.zeros(n)
    den = np.zeros(n)
    num[nk : nk + len(num_asc)] = num_asc
    den[: len(den_asc)] = den_asc
    return num, den


def _roots_desc(p_asc) -> np.ndarray:
    """Roots in z of a polynomial given in ascending powers of z^-1."""
    p = np.trim_zeros(np.asarray(p_asc, dtype=float), "b")
    if p.size <= 1:
        return np.zeros(0, dtype=complex)
    return np.roots(p).astype(complex)


@dataclass(frozen=True)
class PolynomialModel:
    """A discrete-time polynomial model (see the module docstring for the form).

    Parameters
    ----------
    structure : {"ar", "arx", "armax", "oe", "bj"}
    Ts : float
        Sampling period (s).
    A, B, C, D, F : sequence of float
        Coefficients in ascending powers of q^-1; monic polynomials start with 1.
        Polynomials the structure does not use must be ``[1]`` (or omitted).
    nk : int
        Input delay in samples (0 means direct feedthrough through ``b0``).
    noise_variance : float
        Variance of the innovation ``e`` (nan if unknown).
    name : str
        A label.
    units : (str, str)
        Units of the input and the output, e.g. ``("V", "um")``: the plant's gain is in
        output per input unit.  ``""`` for a unit not stated (the default; see
        :mod:`eapopt.data.units`).  Written to the model JSON as ``"units": {"input": ...,
        "output": ...}``.
    offsets : (float, float)
        The operating point ``(u0, y0)`` the model is about, in absolute input and output units:
        the model describes the deviations, ``y - y0 = G (u - u0) + H e`` (``(0, 0)``: absolute
        data about the origin).  Written to the model JSON as ``"offsets": {"input": ...,
        "output": ...}``.
    """

    structure: str
    Ts: float
    A: tuple[float, ...] = (1.0,)
    B: tuple[float, ...] = (0.0,)
    C: tuple[float, ...] = (1.0,)
    D: tuple[float, ...] = (1.0,)
    F: tuple[float, ...] = (1.0,)
    nk: int = 0
    noise_variance: float = float("nan")
    name: str = ""
    units: tuple[str, str] = ("", "")
    offsets: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        s = str(self.structure).lower()
        if s not in STRUCTURES:
            raise ModelError(f"unknown model structure {self.structure!r}; use one of {', '.join(STRUCTURES)}")
        object.__setattr__(self, "structure", s)
        if not (isinstance(self.Ts, (int, float, np.floating)) and math.isfinite(self.Ts) and self.Ts > 0):
            raise ModelError(f"sampling period Ts must be a positive number, got {self.Ts!r}")
        object.__setattr__(self, "Ts", float(self.Ts))
        if int(self.nk) != self.nk or self.nk < 0:
            raise ModelError(f"input delay nk must be a non-negative integer, got {self.nk!r}")
        object.__setattr__(self, "nk", int(self.nk))
        free = STRUCTURES[s]
        for name in ("A", "B", "C", "D", "F"):
            p = _poly(getattr(self, name), name)
            if name in _MONIC and abs(p[0] - 1.0) > 1e-12:
                raise ModelError(f"polynomial {name} must be monic (start with 1), got {p[0]:g}")
            if name not in free and name != "B" and p != (1.0,):
                raise ModelError(f"a {s.upper()} model has no {name} polynomial (it must be [1])")
            object.__setattr__(self, name, p)
        if s == "ar" and any(self.B):
            raise ModelError("an AR model has no input: B must be [0]")
        object.__setattr__(self, "noise_variance", float(self.noise_variance))
        try:
            object.__setattr__(self, "units", units_from(self.units, "model"))
        except DataError as exc:
            raise ModelError(str(exc)) from None
        object.__setattr__(self, "offsets", operating_pair(self.offsets, "model offsets", ModelError))

    @property
    def input_unit(self) -> str:
        """Unit of the input ``u`` (``""``: not stated)."""
        return self.units[0]

    @property
    def output_unit(self) -> str:
        """Unit of the output ``y`` (``""``: not stated)."""
        return self.units[1]

    @property
    def gain_unit(self) -> str:
        """Unit of the plant's gain, output per input (``um/V``; ``""`` when a unit is not stated)."""
        return ratio(self.units[1], self.units[0])

    # ------------------------------------------------------------ orders
    @property
    def orders(self) -> dict[str, int]:
        """Orders in MATLAB's convention: na, nb (number of B coefficients), nc, nd, nf, nk."""
        return {
            "na": len(self.A) - 1,
            "nb": 0 if self.structure == "ar" else len(self.B),
            "nc": len(self.C) - 1,
            "nd": len(self.D) - 1,
            "nf": len(self.F) - 1,
            "nk": self.nk,
        }

    @property
    def has_feedthrough(self) -> bool:
        """True when u(t) acts on y(t) in the same sample (nk = 0 and b0 != 0)."""
        return self.nk == 0 and self.B[0] != 0.0

    def replace(self, **changes) -> "PolynomialModel":
        """A copy with some fields replaced (validated again)."""
        kw = {k: getattr(self, k) for k in self.__dataclass_fields__}
        kw.update(changes)
        return PolynomialModel(**kw)

    # ------------------------------------------------------ transfer functions
    def plant_polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) of G in ascending powers of q^-1, delay included in num."""
        num = np.concatenate([np.zeros(self.nk), self.B])
        den = np.convolve(self.A, self.F)
        return num, den

    def noise_polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) of H = C / (A D) in ascending powers of q^-1."""
        return np.asarray(self.C), np.convolve(self.A, self.D)

    def tf_num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) of the plant G(z) in descending powers of z (equal lengths)."""
        return to_descending(self.B, np.convolve(self.A, self.F), self.nk)

    def to_tf(self) -> "Any":
        """The plant G as a discrete ``control.TransferFunction`` (dt = Ts)."""
        import control as ct

        num, den = self.tf_num_den()
        return ct.tf(num, den, self.Ts)

    def to_control(self) -> "Any":
        """The plant G as a discrete python-control ``TransferFunction`` (dt = Ts): :meth:`to_tf`.

        The inverse of :func:`from_control`; ``model.noise_tf()`` gives the noise model H.
        """
        return self.to_tf()

    def noise_num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) of the noise model H = C/(A D) in descending powers of z (equal lengths)."""
        return to_descending(self.C, np.convolve(self.A, self.D), 0)

    def noise_tf(self) -> "Any":
        """The noise model H = C/(A D) as a discrete ``control.TransferFunction``."""
        import control as ct

        num, den = self.noise_num_den()
        return ct.tf(num, den, self.Ts)

    @classmethod
    def from_tf(cls, sys, structure: str = "oe", name: str = "") -> "PolynomialModel":
        """Build an OE (default) or ARX/ARMAX model with G = ``sys`` (discrete SISO).

        For ``arx``/``armax`` the denominator goes to A (C = 1); for ``oe`` to F.
        """
        import control as ct

        if not isinstance(sys, ct.TransferFunction):
            try:
                sys = ct.tf(sys)
            except Exception:
                raise ModelError(f"cannot convert a {type(sys).__name__} to a transfer function") from None
        if sys.dt is None or sys.dt is True or sys.dt == 0:
            raise ModelError("from_tf needs a discrete-time system with a numeric dt")
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ModelError("from_tf needs a SISO system")
        num = np.atleast_1d(np.squeeze(np.asarray(sys.num[0][0], dtype=float)))
        den = np.atleast_1d(np.squeeze(np.asarray(sys.den[0][0], dtype=float)))
        den = np.trim_zeros(den, "f")
        num = np.trim_zeros(num, "f")
        if num.size == 0:
            num = np.zeros(1)
        if len(num) > len(den):
            raise ModelError("the transfer function is not causal (numerator degree > denominator degree)")
        d0 = den[0]
        nk = len(den) - len(num)
        B = num / d0
        Adesc = np.trim_zeros(den / d0, "b")  # trailing zeros are poles at z = 0 from padding
        structure = structure.lower()
        if structure == "oe":
            return cls("oe", float(sys.dt), B=B, F=Adesc, nk=nk, name=name)
        if structure in ("arx", "armax"):
            return cls(structure, float(sys.dt), A=Adesc, B=B, nk=nk, name=name)
        raise ModelError(f"from_tf builds 'oe', 'arx' or 'armax' models, not {structure!r}")

    # ---------------------------------------------------- poles, zeros, gain
    def poles(self) -> np.ndarray:
        """Poles of G in z (roots of A F)."""
        return _roots_desc(np.convolve(self.A, self.F))

    def zeros(self) -> np.ndarray:
        """Finite non-zero-padded zeros of G in z (roots of B), excluding delay zeros."""
        return _roots_desc(self.B)

    def noise_zeros(self) -> np.ndarray:
        """Roots of C in z."""
        return _roots_desc(self.C)

    def noise_poles(self) -> np.ndarray:
        """Roots of A D in z."""
        return _roots_desc(np.convolve(self.A, self.D))

    def is_stable(self) -> bool:
        """True when every pole of G lies strictly inside the unit circle."""
        p = self.poles()
        return bool(np.all(np.abs(p) < 1 - _STABILITY_TOL)) if p.size else True

    def dc_gain(self) -> float:
        """G(1), in output units per input unit (+-inf for a pole at z = 1; factors
        ``(z - 1)`` common to numerator and denominator cancel)."""
        num, den = _strip_unit_roots(*self.plant_polynomials())
        d = float(np.sum(den))
        n = float(np.sum(num))
        if abs(d) <= _unit_root_tol(den):
            return math.copysign(math.inf, n) if n else math.nan
        return n / d

    def low_frequency_gain(self) -> float:
        """The DC gain of G with its integrators removed, ``lim (1 - z^-1)^m G`` at z = 1
        (m = :meth:`integrators`); the DC gain itself for a plant without one."""
        num, den = _strip_unit_roots(*self.plant_polynomials())
        for _ in range(self.integrators()):
            den = _deflate_unit_root(den)
        d = float(np.sum(den))
        return float(np.sum(num)) / d if d else math.nan

    def integrators(self) -> int:
        """The number of poles at z = 1 (integrators) that no zero at z = 1 cancels."""
        return self.unit_roots()[0]

    def differentiators(self) -> int:
        """The number of zeros at z = 1 (differentiators) that no pole at z = 1 cancels."""
        return self.unit_roots()[1]

    def unit_roots(self) -> tuple[int, int]:
        """``(integrators, differentiators)``: the poles and the zeros at z = 1 left once the
        ones common to both are cancelled (:meth:`integrators`, :meth:`differentiators`)."""
        num, den = _strip_unit_roots(*self.plant_polynomials())
        return _unit_root_count(den), _unit_root_count(num)

    def frequency_response(self, f_hz) -> np.ndarray:
        """Complex G(e^{j 2 pi f Ts}) at the frequencies ``f_hz`` (Hz)."""
        f = np.asarray(f_hz, dtype=float)
        zinv = np.exp(-2j * np.pi * f * self.Ts)
        num, den = self.plant_polynomials()
        return np.polyval(num[::-1], zinv) / np.polyval(den[::-1], zinv)

    # ---------------------------------------------------------- simulation
    def simulate(self, u, e=None) -> np.ndarray:
        """Output for input ``u`` (and innovation ``e``), from rest (zero initial state)."""
        u = np.asarray(u, dtype=float)
        num, den = self.plant_polynomials()
        y = lfilter(num, den, u)
        if e is not None:
            e = np.asarray(e, dtype=float)
            if e.shape != u.shape:
                raise ModelError(f"noise length {e.size} differs from input length {u.size}")
            cn, cd = self.noise_polynomials()
            y = y + lfilter(cn, cd, e)
        return y

    def step_response(self, n: int, amplitude: float = 1.0) -> np.ndarray:
        """Open-loop step response over ``n`` samples."""
        return self.simulate(np.full(int(n), float(amplitude)))

    def predict(self, y, u, horizon: int = 1) -> np.ndarray:
        """k-step-ahead prediction ``yhat(t | t - k)`` with zero initial conditions.

        ``yhat = W_k G u + (1 - W_k) y`` with ``W_k = Hbar_k / H``, where ``Hbar_k``
        is the first k terms of the impulse response of ``H``.  ``horizon=1`` is the
        one-step predictor of prediction-error methods; ``horizon=inf`` (or 0) gives
        the simulation ``G u``.
        """
        y = np.asarray(y, dtype=float)
        u = np.asarray(u, dtype=float)
        if y.shape != u.shape:
            raise ModelError(f"y and u lengths differ ({y.size} vs {u.size})")
        if horizon in (0, math.inf) or horizon is None:
            return self.simulate(u)
        k = int(horizon)
        if k < 1:
            raise ModelError(f"prediction horizon must be >= 1, got {horizon}")
        cn, hd = self.noise_polynomials()  # H = C / (A D)
        # Hbar_k: first k impulse-response coefficients of H.
        imp = np.zeros(k)
        imp[0] = 1.0
        hbar = lfilter(cn, hd, imp)
        # W_k = Hbar_k * A D / C, so 1 - W_k = (C - Hbar_k A D) / C.
        ad = np.asarray(hd)
        wnum = np.convolve(hbar, ad)
        one_minus = np.zeros(max(len(cn), len(wnum)))
        one_minus[: len(cn)] += cn
        one_minus[: len(wnum)] -= wnum
        gnum, gden = self.plant_polynomials()
        # W_k G u = Hbar_k A D q^-nk B / (C A F) u = Hbar_k D q^-nk B / (C F) u
        u_num = np.convolve(np.convolve(hbar, self.D), gnum)
        u_den = np.convolve(cn, self.F)
        return lfilter(u_num, u_den, u) + lfilter(one_minus, cn, y)

    def residuals(self, y, u) -> np.ndarray:
        """One-step prediction errors ``e = H^-1 (y - G u)`` from zero initial conditions."""
        y = np.asarray(y, dtype=float)
        return y - self.predict(y, u, 1)

    # --------------------------------------------------------------- JSON
    def to_dict(self) -> dict[str, Any]:
        """The model JSON (``docs/user-guide.md``, "File formats"): structure, Ts, nk, the polynomials it uses."""
        d: dict[str, Any] = {
            "kind": "eapopt.model",
            "structure": self.structure,
            "Ts": self.Ts,
            "nk": self.nk,
        }
        for p in ("A", "B", "C", "D", "F"):
            if p in STRUCTURES[self.structure] or p in ("A", "B"):
                d[p] = list(getattr(self, p))
        d["noise_variance"] = self.noise_variance
        d["name"] = self.name
        d["units"] = units_dict(*self.units)
        d["offsets"] = offsets_dict(self.offsets)
        d["poles"] = [[float(z.real), float(z.imag)] for z in self.poles()]
        d["zeros"] = [[float(z.real), float(z.imag)] for z in self.zeros()]
        d["dc_gain"] = self.dc_gain()
        return d

    def to_json(self) -> str:
        return json.dumps(json_safe(self.to_dict()), indent=2)

    def describe(self, digits: int = 7) -> str:
        """A human-readable summary: polynomials, poles/zeros, DC gain."""
        lines = [f"{self.structure.upper()} model (Ts = {self.Ts:g} s, nk = {self.nk})"]
        for p in ("A", "B", "C", "D", "F"):
            if p in STRUCTURES[self.structure]:
                c = ", ".join(f"{v:.{digits}g}" for v in getattr(self, p))
                lines.append(f"  {p} = [{c}]")
        lines.append("  poles: " + ", ".join(fmt_complex(z, digits) for z in self.poles()))
        lines.append("  zeros: " + (", ".join(fmt_complex(z, digits) for z in self.zeros()) or "none"))
        lines.append(f"  DC gain: {self.dc_gain():.{digits}g}{suffix(self.gain_unit)}")
        return "\n".join(lines)


_ALLOWED_MODEL_KEYS = {
    "kind", "structure", "Ts", "nk", "A", "B", "C", "D", "F", "noise_variance", "name", "units", "offsets",
}


def model_from_dict(d: Mapping[str, Any], *, where: str = "model") -> Any:
    """Build a model from the model JSON (``docs/user-guide.md``, "File formats"); extra result keys are ignored.

    A JSON with a ``hysteresis`` object is a Hammerstein model
    (:class:`eapopt.models.hysteresis.HammersteinModel`); every other one a :class:`PolynomialModel`.
    """
    if not isinstance(d, Mapping):
        raise ModelError(f"{where}: a model must be a JSON object")
    if d.get("kind") != "eapopt.model":
        raise ModelError(f"{where}: not an eapopt model file (kind={d.get('kind')!r})")
    for key in ("structure", "Ts"):
        if key not in d:
            raise ModelError(f"{where}: missing field {key!r}")
    if "hysteresis" in d:
        from eapopt.models.hysteresis import hammerstein_from_dict

        return hammerstein_from_dict(d, where=where)
    kw = {k: d[k] for k in _ALLOWED_MODEL_KEYS if k in d and k != "kind"}
    if "noise_variance" in kw:
        kw["noise_variance"] = float(kw["noise_variance"])
    try:
        return PolynomialModel(**kw)
    except ModelError as exc:
        raise ModelError(f"{where}: {exc}") from None
    except TypeError as exc:
        raise ModelError(f"{where}: {exc}") from None


def load_model(path: str | os.PathLike) -> Any:
    """Read a model JSON file (as written by ``eapopt fit --out``): a :class:`PolynomialModel`, or a
    Hammerstein model when the file has a ``hysteresis`` object.  A covariance in the file must agree
    with its parameter names (:func:`stored_covariance`), so that every command accepts or refuses the
    same file.

    Parameters
    ----------
    path : str or path-like
        The model JSON file.

    Returns
    -------
    PolynomialModel or HammersteinModel

    Raises
    ------
    ModelError
        Missing file, invalid JSON or a field that is not a model's.
    """
    d, p = read_json_file(path, ModelError, "model")
    model = model_from_dict(d, where=str(p))
    if isinstance(d, Mapping) and d.get("covariance") is not None:
        stored_covariance(d, where=str(p))
    return model


def stored_covariance(d: Mapping[str, Any], *, where: str = "model",
                      error: type[Exception] = ModelError) -> tuple[tuple[str, ...], Any] | None:
    """The (parameter names, covariance matrix) of a model JSON, checked; None when it has none.

    Parameters
    ----------
    d : mapping
        The parsed model JSON.
    where : str
        The file, for the messages.
    error : exception type
        What to raise (:class:`ModelError` when a model is read, ``TuningError`` for robust tuning).

    Raises
    ------
    error
        A covariance that is not a finite, symmetric, positive semidefinite n x n matrix for the
        file's n parameter names.
    """
    import numpy as np

    names, cov = d.get("parameter_names"), d.get("covariance")
    if not names or cov is None:
        return None
    try:
        cov = np.asarray(cov, float)
    except (TypeError, ValueError):
        raise error(f"{where}: the covariance is not a numeric matrix") from None
    n = len(names)
    if cov.shape != (n, n) or not np.all(np.isfinite(cov)):
        raise error(f"{where}: the covariance is not a finite {n} x {n} matrix")
    scale = max(float(np.max(np.abs(cov))), 1e-300)
    if not np.allclose(cov, cov.T, rtol=1e-8, atol=1e-12 * scale):
        raise error(f"{where}: the covariance is not symmetric")
    if float(np.min(np.linalg.eigvalsh(0.5 * (cov + cov.T)))) < -1e-9 * scale:
        raise error(f"{where}: the covariance is not positive semidefinite")
    return tuple(str(x) for x in names), cov


def load_model_or_name(value: str | os.PathLike) -> PolynomialModel:
    """A shipped model by name (the files of ``problems/models/``: ``paper-eq3``, ``paper-eq2``,
    the names a problem file's ``[plant] model`` accepts) or a model JSON file.

    Parameters
    ----------
    value : str or path
        The name or the path (a name wins over a file of that name).

    Raises
    ------
    ModelError
        No such file, or not a valid model file.
    """
    from eapopt._util.resources import model_file, model_names

    if str(value) in model_names():
        return load_model(model_file(str(value)))
    return load_model(value)


def save_model(model: PolynomialModel, path: str | os.PathLike, extra: Mapping[str, Any] | None = None) -> Path:
    """Write the model JSON atomically; ``extra`` adds result fields (loss, fit %...).

    Parameters
    ----------
    model : PolynomialModel
        The model to write.
    path : str or path-like
        The JSON file.
    extra : mapping, optional
        More top-level fields (JSON-serialisable), written after the model's own.

    Returns
    -------
    Path
        The file written.
    """
    d = model.to_dict()
    if extra:
        d.update(extra)
    return atomic_write_json(path, d)


# ------------------------------------------------------------ python-control
#: Discretisation methods of ``control.sample_system`` (python-control's names).
DISCRETISATION_METHODS = ("zoh", "foh", "tustin", "bilinear", "euler", "backward_diff", "impulse", "matched")


def is_control_system(obj: Any) -> bool:
    """True for a python-control ``TransferFunction`` or ``StateSpace`` (without importing control)."""
    return type(obj).__module__.split(".")[0] == "control" and hasattr(obj, "ninputs") and hasattr(obj, "dt")


def from_control(sys: Any, Ts: float | None = None, method: str = "zoh", *, structure: str = "oe",
                 units: tuple[str, str] = ("", ""), name: str = "", note: bool = False) -> PolynomialModel:
    """A :class:`PolynomialModel` from a SISO python-control ``TransferFunction`` or ``StateSpace``.

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        Discrete (``dt`` a number, or ``True`` with ``Ts`` given) or continuous (``dt = 0``).
    Ts : float, optional
        Sampling period (s).  Required for a continuous system, which is discretised with
        ``control.sample_system(sys, Ts, method)``; checked against a discrete one's ``dt``.
    method : str
        Discretisation method of ``control.sample_system`` (``"zoh"``, the default, for a
        plant driven through a D/A converter; ``"tustin"``, ``"foh"``, ``"matched"``, ...).
    structure : {"oe", "arx", "armax"}
        Where the denominator goes (:meth:`PolynomialModel.from_tf`): F for ``oe`` (the
        default: a plant without a noise model), A for ``arx``/``armax``.
    units : (str, str)
        Units of the input and output (python-control systems carry none).
    note : bool
        Warn (``UserWarning``, one line) when a continuous system is discretised: the
        functions that accept python-control systems directly (``simulate``, ``margins``,
        ``design_paper``, ``tune``) say so.
    name : str
        A label for the model (``PolynomialModel.name``).

    Raises
    ------
    ModelError
        Not a python-control system, several inputs or outputs, a continuous system
        without ``Ts``, a ``Ts`` that contradicts a discrete ``dt``, an unknown method.
    """
    import control as ct

    if not is_control_system(sys):
        raise ModelError(f"from_control needs a python-control TransferFunction or StateSpace, got {type(sys).__name__}")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ModelError(f"the python-control system has {sys.ninputs} inputs and {sys.noutputs} outputs; eapopt's "
                         "plants are SISO: pick one channel (e.g. sys[0, 0])")
    if Ts is not None and not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
        raise ModelError(f"Ts must be a positive number of seconds, got {Ts!r}")
    dt = sys.dt
    if dt is None or dt == 0:  # continuous (None: python-control's unspecified time base, treated as continuous)
        if Ts is None:
            raise ModelError("a continuous-time system needs Ts= (the sampling period to discretise it at)")
        if method not in DISCRETISATION_METHODS:
            raise ModelError(f"unknown discretisation method {method!r}; use one of {', '.join(DISCRETISATION_METHODS)}")
        sys = ct.sample_system(sys, float(Ts), method=method)
        if note:
            import warnings

            warnings.warn(f"eapopt: the continuous-time plant was discretised with {method} at Ts = {Ts:g} s "
                          "(eapopt.from_control(sys, Ts=..., method=...) chooses another method)", UserWarning,
                          stacklevel=4)
    elif dt is True:
        if Ts is None:
            raise ModelError("the discrete-time system has no sampling period (dt=True): give Ts=")
        sys = ct.tf(ct.tf(sys).num[0][0], ct.tf(sys).den[0][0], float(Ts))
    elif Ts is not None and abs(float(dt) - float(Ts)) > 1e-9 * float(Ts):
        raise ModelError(f"the discrete-time system has dt = {float(dt):g} s but Ts = {float(Ts):g} s was given")
    tf = sys if isinstance(sys, ct.TransferFunction) else ct.tf(sys)
    m = PolynomialModel.from_tf(tf, structure=structure, name=name)
    return m.replace(units=tuple(units))


def as_model(plant: Any, Ts: float | None = None, method: str = "zoh") -> Any:
    """``plant`` itself, or a python-control system as a :class:`PolynomialModel`
    (:func:`from_control`, with a one-line warning when a continuous one is discretised at ``Ts``)."""
    if is_control_system(plant):
        return from_control(plant, Ts, method, note=True)
    return plant
