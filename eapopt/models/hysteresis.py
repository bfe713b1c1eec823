"""Rate-independent hysteresis: the play operator, the Prandtl-Ishlinskii (PI) operator and its
closed-form inverse, and the Hammerstein model ``y = G(q) Gamma[u]`` built on them.

The play operator of threshold ``r >= 0`` is, sample by sample,

    z(k) = max(u(k) - r, min(u(k) + r, z(k-1))),

from ``z(-1) = 0`` (rest).  A PI operator is a weighted sum of plays,
``Gamma[u](k) = sum_i w_i z_i(k)``, with thresholds ``0 = r_0 < r_1 < ... < r_n``.  It is strictly
increasing on every monotone stretch of the input when every partial sum
``W_i = w_0 + ... + w_i`` is positive (``w_i >= 0`` with ``w_0 > 0`` is the usual case), and its
inverse is again a PI operator (Krasnosel'skii and Pokrovskii; Kuhnen 2003)::

    r'_i = sum_{j <= i} w_j (r_i - r_j),   w'_0 = 1 / w_0,   w'_i = -w_i / (W_i W_{i-1}),

with rest states mapped to rest states, so that ``Gamma^-1[Gamma[u]] = u`` exactly (to rounding)
from rest.  On a monotone input ``Gamma`` has slope ``W_i`` once the input has moved between
``2 r_i`` and ``2 r_{i+1}`` from its last reversal: ``w_0`` right after a reversal, ``W_n`` far
from one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from eapopt.errors import ModelError
from eapopt.models.polynomial import PolynomialModel, model_from_dict

__all__ = [
    "play",
    "play_outputs",
    "PIOperator",
    "HammersteinModel",
    "hammerstein_from_dict",
    "is_hammerstein",
    "require_linear",
    "spread_thresholds",
]


def play_outputs(u, thresholds, z0=None) -> np.ndarray:
    """The outputs of the play operators of ``thresholds`` for input ``u``, shape ``(len(u), n)``.

    Parameters
    ----------
    u : array_like
        The input, one value per sample.
    thresholds : array_like
        The thresholds ``r_i >= 0``.
    z0 : array_like, optional
        The states before the first sample (default zero: rest).
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    r = np.asarray(thresholds, dtype=float).reshape(-1)
    z = np.zeros(r.size) if z0 is None else np.array(z0, dtype=float).reshape(-1)
    out = np.empty((u.size, r.size))
    lo, hi = u[:, None] - r, u[:, None] + r
    for k in range(u.size):
        z = np.minimum(hi[k], np.maximum(lo[k], z))
        out[k] = z
    return out


def play(u, r: float, z0: float = 0.0) -> np.ndarray:
    """The play operator of threshold ``r`` applied to ``u`` from the state ``z0`` (default rest).

    Parameters
    ----------
    u : array_like
        The input.
    r : float
        The threshold (half the width of the play's band), ``r >= 0``.
    z0 : float
        The state before the first sample.
    """
    if not (math.isfinite(r) and r >= 0):
        raise ModelError(f"a play threshold must be a non-negative number, got {r!r}")
    return play_outputs(u, [r], [z0])[:, 0]


def spread_thresholds(u, n: int) -> tuple[float, ...]:
    """``n`` thresholds spread evenly over an input's range: ``r_i = i (max u - min u) / (2 n)``.

    The largest play (``r_{n-1}``) still moves on a full-range sweep, the first is the linear
    part (``r_0 = 0``).

    Parameters
    ----------
    u : array_like
        The input record (or any pair of values spanning the range).
    n : int
        The number of plays, ``n >= 1``.
    """
    n = int(n)
    if n < 1:
        raise ModelError(f"a PI operator needs at least one play, got {n}")
    u = np.asarray(u, dtype=float)
    span = float(np.max(u) - np.min(u))
    if not span > 0:
        raise ModelError("the input is constant: no range to spread hysteresis thresholds over")
    return tuple(float(i * span / (2 * n)) for i in range(n))


@dataclass(frozen=True)
class PIOperator:
    """A Prandtl-Ishlinskii operator ``Gamma[u] = sum_i w_i play_{r_i}[u]`` (module docstring).

    Parameters
    ----------
    thresholds : sequence of float
        ``0 = r_0 < r_1 < ... < r_n``, in input units.
    weights : sequence of float
        ``w_0, ..., w_n``; every partial sum ``w_0 + ... + w_i`` must be positive.

    Attributes
    ----------
    thresholds : tuple of float
        The thresholds.
    weights : tuple of float
        The weights.
    """

    thresholds: tuple[float, ...]
    weights: tuple[float, ...]

    def __post_init__(self) -> None:
        try:
            r = np.asarray(self.thresholds, dtype=float).reshape(-1)
            w = np.asarray(self.weights, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ModelError("PI operator thresholds and weights must be lists of numbers") from None
        if r.size == 0 or r.size != w.size:
            raise ModelError(f"a PI operator needs as many weights as thresholds (got {w.size} and {r.size}, "
                             "at least one)")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(w))):
            raise ModelError("PI operator thresholds and weights must be finite")
        if r[0] != 0.0 or np.any(np.diff(r) <= 0):
            raise ModelError("PI operator thresholds must start at 0 and increase strictly "
                             f"(got {', '.join(f'{v:g}' for v in r)})")
        if np.any(np.cumsum(w) <= 0):
            raise ModelError("every partial sum of the PI weights must be positive (w_0 > 0 and w_i >= 0 is "
                             "the usual case): the operator is not invertible otherwise")
        object.__setattr__(self, "thresholds", tuple(float(v) for v in r))
        object.__setattr__(self, "weights", tuple(float(v) for v in w))

    @property
    def n_plays(self) -> int:
        """The number of play operators."""
        return len(self.thresholds)

    @property
    def initial_slope(self) -> float:
        """The slope right after a reversal, ``w_0``."""
        return self.weights[0]

    @property
    def final_slope(self) -> float:
        """The slope far from the last reversal, ``w_0 + ... + w_n``."""
        return float(np.sum(self.weights))

    def play_outputs(self, u, z0=None) -> np.ndarray:
        """The outputs of every play for ``u``, shape ``(len(u), n_plays)`` (:func:`play_outputs`).

        Parameters
        ----------
        u : array_like
            The input.
        z0 : array_like, optional
            The play states before the first sample (default rest).
        """
        return play_outputs(u, self.thresholds, z0)

    def apply(self, u, z0=None) -> np.ndarray:
        """``Gamma[u]`` from the play states ``z0`` (default rest).

        Parameters
        ----------
        u : array_like
            The input.
        z0 : array_like, optional
            The play states before the first sample.
        """
        return self.play_outputs(u, z0) @ np.asarray(self.weights)

    def step(self, z, u) -> tuple[np.ndarray, float]:
        """One sample: ``(new play states, Gamma)`` for input ``u`` from the states ``z``.

        Parameters
        ----------
        z : array_like
            The play states after the previous sample.
        u : float
            This sample's input.

        Notes
        -----
        ``Gamma`` is summed in play order, one multiply-add at a time, so that the exported C
        (:mod:`eapopt.report.c_export`) gives the same double.
        """
        r = np.asarray(self.thresholds)
        zn = np.minimum(u + r, np.maximum(u - r, np.asarray(z, dtype=float)))
        g = 0.0
        for zi, wi in zip(zn.tolist(), self.weights):
            g += zi * wi
        return zn, g

    def inverse(self) -> "PIOperator":
        """The inverse operator in closed form (module docstring): ``inverse().apply(apply(u)) == u``."""
        r = np.asarray(self.thresholds)
        w = np.asarray(self.weights)
        W = np.cumsum(w)
        r_inv = np.array([np.sum(w[: i + 1] * (r[i] - r[: i + 1])) for i in range(r.size)])
        w_inv = np.empty_like(w)
        w_inv[0] = 1.0 / w[0]
        w_inv[1:] = -w[1:] / (W[1:] * W[:-1])
        return PIOperator(tuple(r_inv), tuple(w_inv))

    def loop(self, u_min: float, u_max: float, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
        """The major loop ``(u, Gamma[u])`` over ``[u_min, u_max]``: one full cycle after a settling one.

        Parameters
        ----------
        u_min, u_max : float
            The input range.
        n : int
            Samples per branch.
        """
        if not (math.isfinite(u_min) and math.isfinite(u_max) and u_max > u_min):
            raise ModelError(f"a hysteresis loop needs u_min < u_max, got {u_min:g} and {u_max:g}")
        up = np.linspace(u_min, u_max, n)
        cycle = np.concatenate([up, up[::-1]])
        u = np.concatenate([np.linspace(0.0, u_min, n), cycle, cycle])
        g = self.apply(u)
        return u[-2 * n:], g[-2 * n:]

    def hysteresis_ratio(self, u_min: float, u_max: float) -> float:
        """The widest gap between the loop's branches over the range of ``Gamma`` on the major loop.

        Parameters
        ----------
        u_min, u_max : float
            The input range the loop is drawn over.
        """
        u, g = self.loop(u_min, u_max)
        n = u.size // 2
        width = float(np.max(np.abs(g[:n] - g[n:][::-1])))
        span = float(np.max(g) - np.min(g))
        return width / span if span > 0 else math.nan

    def to_dict(self) -> dict[str, Any]:
        """``{"operator": "prandtl-ishlinskii", "thresholds": [...], "weights": [...]}``."""
        return {"operator": "prandtl-ishlinskii", "thresholds": list(self.thresholds),
                "weights": list(self.weights)}


@dataclass(frozen=True)
class HammersteinModel:
    """``y = G(q) Gamma[u] + noise``: a PI operator ahead of a linear polynomial model.

    The scale between the two parts is fixed by ``Gamma``'s final slope (1 for a fitted model),
    so ``G``'s gain is the actuator's gain far from a reversal.

    Parameters
    ----------
    operator : PIOperator
        The input nonlinearity ``Gamma``.
    linear : PolynomialModel
        The linear part ``G`` (any structure with an input); it holds ``Ts``, the units and the
        noise model.
    input_range : (float, float)
        The input range the model was identified on (the hysteresis ratio is measured over it).
    name : str
        A label.

    Attributes
    ----------
    operator : PIOperator
        The input nonlinearity.
    linear : PolynomialModel
        The linear part.
    input_range : tuple of float
        The identified input range.
    name : str
        The label.
    """

    operator: PIOperator
    linear: PolynomialModel
    input_range: tuple[float, float]
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.operator, PIOperator):
            raise ModelError("a Hammerstein model's operator must be a PIOperator")
        if not isinstance(self.linear, PolynomialModel):
            raise ModelError("a Hammerstein model's linear part must be a PolynomialModel")
        if self.linear.structure == "ar":
            raise ModelError("a Hammerstein model's linear part needs an input (not an AR model)")
        lo, hi = (float(v) for v in self.input_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
            raise ModelError(f"a Hammerstein model's input range must be finite with low < high, got {lo:g}, {hi:g}")
        object.__setattr__(self, "input_range", (lo, hi))

    structure = property(lambda self: self.linear.structure, doc="The linear part's structure.")
    Ts = property(lambda self: self.linear.Ts, doc="The sampling period (s).")
    nk = property(lambda self: self.linear.nk, doc="The linear part's input delay (samples).")
    units = property(lambda self: self.linear.units, doc="Units of the input and the output.")
    input_unit = property(lambda self: self.linear.input_unit, doc="Unit of the input.")
    output_unit = property(lambda self: self.linear.output_unit, doc="Unit of the output.")
    noise_variance = property(lambda self: self.linear.noise_variance, doc="Innovation variance.")

    def simulate(self, u, e=None) -> np.ndarray:
        """The output for input ``u`` (plus the noise model driven by ``e``) from rest.

        Parameters
        ----------
        u : array_like
            The input.
        e : array_like, optional
            The innovation sequence (same length as ``u``).
        """
        return self.linear.simulate(self.operator.apply(u), e)

    def hysteresis_ratio(self) -> float:
        """The operator's hysteresis ratio (loop width over range) on the identified input range."""
        return self.operator.hysteresis_ratio(*self.input_range)

    def dc_gain(self) -> float:
        """``G(1)``: the output per input unit far from a reversal (``Gamma``'s final slope included)."""
        return self.linear.dc_gain() * self.operator.final_slope

    def is_stable(self) -> bool:
        """True when the linear part is stable."""
        return self.linear.is_stable()

    def to_control(self) -> Any:
        """Refused: a hysteresis operator has no transfer function (``model.linear.to_control()`` has G)."""
        raise ModelError("a Hammerstein model has no transfer function (its input passes a hysteresis operator); "
                         "use model.linear.to_control() for its linear part G")

    to_tf = to_control

    def replace(self, **changes: Any) -> "HammersteinModel":
        """A copy with some fields replaced (validated again).

        Parameters
        ----------
        **changes
            New values of ``operator``, ``linear``, ``input_range`` or ``name``.
        """
        kw = {k: getattr(self, k) for k in self.__dataclass_fields__}
        kw.update(changes)
        return HammersteinModel(**kw)

    def to_dict(self) -> dict[str, Any]:
        """The model JSON: the linear part's fields plus a ``hysteresis`` object."""
        d = self.linear.to_dict()
        d["name"] = self.name or self.linear.name
        h = self.operator.to_dict()
        h["input_range"] = list(self.input_range)
        h["ratio"] = self.hysteresis_ratio()
        d["hysteresis"] = h
        d["dc_gain"] = self.dc_gain()
        return d

    def describe(self, digits: int = 5) -> str:
        """A human-readable summary: the operator, its hysteresis ratio, then the linear part."""
        lo, hi = self.input_range
        w = ", ".join(f"{v:.{digits}g}" for v in self.operator.weights)
        r = ", ".join(f"{v:.{digits}g}" for v in self.operator.thresholds)
        lines = [f"Hammerstein model: Prandtl-Ishlinskii operator ({self.operator.n_plays} plays) ahead of G",
                 f"  thresholds r = [{r}]", f"  weights    w = [{w}]",
                 f"  hysteresis ratio {100 * self.hysteresis_ratio():.{digits}g} % on the input range "
                 f"[{lo:.{digits}g}, {hi:.{digits}g}]",
                 "  G: " + self.linear.describe(digits + 2).replace("\n", "\n  ")]
        return "\n".join(lines)


def is_hammerstein(model: Any) -> bool:
    """True for a :class:`HammersteinModel`."""
    return isinstance(model, HammersteinModel)


def require_linear(model: Any, what: str) -> Any:
    """``model`` itself when it is linear; a one-line :class:`ModelError` naming ``what`` otherwise.

    Parameters
    ----------
    model : PolynomialModel or HammersteinModel
        The model a method was handed.
    what : str
        The method, as the message names it (``"the pole-cancellation design"``).
    """
    if is_hammerstein(model):
        raise ModelError(f"{what} needs a linear model, and this one has a hysteresis operator ahead of G "
                         f"(a Hammerstein model): {what} does not apply to it")
    return model


def hammerstein_from_dict(d: Mapping[str, Any], *, where: str = "model") -> HammersteinModel:
    """Build a :class:`HammersteinModel` from the model JSON (the linear fields plus ``hysteresis``).

    Parameters
    ----------
    d : mapping
        The parsed model JSON.
    where : str
        The file or place the dict came from, for messages.
    """
    h = d.get("hysteresis")
    if not isinstance(h, Mapping):
        raise ModelError(f"{where}: 'hysteresis' must be an object with thresholds and weights")
    if h.get("operator", "prandtl-ishlinskii") != "prandtl-ishlinskii":
        raise ModelError(f"{where}: unknown hysteresis operator {h.get('operator')!r} (use 'prandtl-ishlinskii')")
    for key in ("thresholds", "weights", "input_range"):
        if key not in h:
            raise ModelError(f"{where}: hysteresis has no {key!r}")
    lin = {k: v for k, v in d.items() if k != "hysteresis"}
    try:
        rng = tuple(float(v) for v in h["input_range"])
        if len(rng) != 2:
            raise ModelError("input_range must be [low, high]")
        return HammersteinModel(PIOperator(h["thresholds"], h["weights"]), model_from_dict(lin, where=where),
                                rng, str(d.get("name", "")))
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise ModelError(msg if msg.startswith(where) else f"{where}: hysteresis: {msg}") from None
