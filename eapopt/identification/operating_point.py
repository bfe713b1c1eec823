"""The operating point of absolute data: the input and output levels a linear model is about.

Measured records are absolute (a heater in V from 0, a temperature in degC over a 22 degC ambient);
a polynomial model describes deviations, ``y - y0 = G(q) (u - u0) + H(q) e``.  As MATLAB's
``InputOffset``/``OutputOffset`` (and ``getTrend``), ``fit`` removes an operating point
``(u0, y0)`` from every record before fitting and records it with the model.

:func:`estimate_operating_point` takes ``(u0, y0)`` the input the plant rests at when the record
starts and the output at rest there (with zero initial conditions the fit starts the model at rest
at that point, so it must be where the plant really is):

* ``rest``: the record starts at rest (its input holds ``u[0]`` for at least
  :data:`MIN_REST_SAMPLES` samples, and the output shows no trend over that stretch: the slope of
  its least-squares line is within :data:`REST_T` standard errors of zero, and its mean agrees with
  the equilibrium below within :data:`REST_AGREEMENT` of the output's range: a plant that was at
  rest at another input before the record is not at rest): ``u0 = u[0]`` and ``y0`` the mean
  output over that stretch;
* ``equilibrium``: otherwise (a dithered or noisy drive, a record cut out of a longer log, a plant
  at rest at another input before the record), a point on the equilibrium line ``y = c + G(1) u``
  of an FIR model with a constant term fitted to the record by least squares (:data:`FIR_SAMPLES`
  long): the input ``u0`` the plant rests at before the record, by least squares on the
  samples before the input can have moved the output (up to the FIR model's first significant
  tap, :data:`TAP_T`; the output there is the start's level), and ``y0 = c + G(1) u0``
  (``first input``: at ``u0 = u[0]`` when that input cannot be estimated: an FIR model whose step
  response does not settle within it, :data:`SETTLED_TAIL`, as an integrating plant's; no
  significant tap; an estimate beyond the input's range by more than that range; or no level at
  zero input).  A record that starts mid-transient is not at rest at any input: fit it with
  ``initial="estimate"``;
* ``means``: the mean input and the FIR model's output at rest there (where the data determine
  it, else the mean output), when the data do not determine the FIR model's level and gain (a step test
  whose input settles before the FIR's first row, or an input of few frequencies such as a sine:
  the level and the taps are not separately determined, :data:`RANK_RTOL`) and the record does not
  start at rest (then ``rest``, with no agreement test);
* ``integrating``: a record whose FIR step response does not settle (:data:`SETTLED_TAIL`) while
  that of an FIR model of its output's increments does (its last quarter's sum within that share
  of its gain or :data:`TAP_T` standard errors of zero), and whose FIR impulse response tends to
  the increments' gain (its last quarter's mean tap within a factor 5 of it: a lightly damped
  resonance rings about zero instead) is of an integrating plant (a slow stable
  plant's increments do not settle either), which has no equilibrium: it is at rest only at the input over which its
  output does not drift.  An FIR model with a constant term of the output's *increments*,
  ``y(t) - y(t-1) = c + sum h_i u(t-i)``, gives that input, ``u0 = -c / sum h`` (the increments'
  level at zero input, over their gain), when that gain exceeds :data:`TAP_T` standard errors;
  then ``y0`` (the integrator's level when the record starts) and a correction of ``u0`` (the
  slope of a ramp) by least squares on the output less that model's response from rest at ``u0``,
  ``y = y0 + P (u - u0)`` (``P`` the increments' model summed).  Its initial
  conditions are best estimated (``initial="estimate"``): the level the record starts at is one
  of them.

``offsets="auto"`` (the default of ``fit``) applies the estimate only when the record is not about
the origin, that is when the output at rest at zero input (the FIR model's constant ``c``) exceeds
:data:`MATERIAL_FRACTION` of the record's output range (for an integrating record: when its rest
input exceeds that fraction of the input's range, or its starting level that of the output's): a record about the origin (a symmetric
input from +1, a chirp from 0 V) is fitted as it is, and so is a record whose estimate lies
beyond its output range by more than that range (a drifting, integrating plant has no
equilibrium).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np

from eapopt.data.iodata import IOData
from eapopt.data.units import suffix
from eapopt.errors import IdentificationError
from eapopt.identification.linear import arx_ls

__all__ = ["OperatingPoint", "estimate_operating_point", "remove_operating_points", "origin_hint", "OFFSET_OPTIONS",
           "MIN_REST_SAMPLES", "MATERIAL_FRACTION", "REST_T",
           "REST_AGREEMENT", "MIN_EXPLAINED", "TAP_T", "SETTLED_TAIL"]

#: The ``offsets`` options of ``fit``.
OFFSET_OPTIONS = ("auto", "estimate", "none", "mean", "initial")
#: Leading samples of constant input that make a record "start at rest".
MIN_REST_SAMPLES = 10
#: The t statistic of the output's slope below which the starting stretch is at rest.
REST_T = 4.0
#: The share of the output's variance the FIR model must explain for its level at zero input to count.
MIN_EXPLAINED = 0.2
#: How far (a fraction of the output's range) the rest level may lie from the equilibrium estimate.
REST_AGREEMENT = 0.1
#: A tap of the FIR model is significant when it exceeds this many standard errors.
TAP_T = 3.0
#: The largest share of the FIR model's gain its last quarter of taps may carry for a rest input to be
#: estimated (its step response settles within the FIR: an integrating or slower plant has no rest there).
SETTLED_TAIL = 0.05
#: An offset is material when it exceeds this fraction of the record's range.
MATERIAL_FRACTION = 0.02


@dataclass(frozen=True)
class OperatingPoint:
    """The levels ``(u0, y0)`` removed from one record before fitting.

    Attributes
    ----------
    input, output : float
        ``u0`` and ``y0`` (the data's units).
    how : str
        ``"none"`` (nothing removed), ``"rest"``, ``"equilibrium"`` (estimated: at the input the plant
        rests at before the record), ``"first input"`` (the equilibrium at ``u[0]``: the rest input
        could not be estimated), ``"integrating"`` (the input over which the output does not drift,
        and the level the record starts at), ``"means"`` (the mean input and the output at rest there: the
        data do not determine the FIR model's level and gain), ``"mean"`` or ``"initial"`` (as asked).
    at_zero : float
        The estimated output at rest at zero input (nan when not estimated, when the FIR model
        explains less than :data:`MIN_EXPLAINED` of the output's variance, or when an ARX(2, 2, 1)
        model of the record has a pole on or outside the unit circle: a drifting plant has no rest).
    """

    input: float
    output: float
    how: str
    at_zero: float = math.nan

    @property
    def removed(self) -> bool:
        """True when a non-zero offset was removed."""
        return self.input != 0.0 or self.output != 0.0

    def describe(self, units: tuple[str, str] = ("", "")) -> str:
        """One line: the levels and where they come from."""
        if not self.removed:
            return "none (the record lies about the origin: fitted as it is)"
        why = {"rest": "estimated: the record starts at rest there",
               "equilibrium": ("estimated: the steady state of an FIR model with a constant term at the input the "
                               "plant rests at when the record starts"),
               "first input": ("estimated: the steady state of an FIR model with a constant term at the first input "
                               "(the input the plant rests at could not be estimated)"),
               "integrating": ("estimated: an integrating record, at rest only at the input over which its output "
                               "does not drift, and its level when the record starts"),
               "means": ("the mean input and the output at rest there: the input does not let an FIR model "
                         "separate the level from the gain (a step that settles early, a sine)"),
               "mean": "the records' means", "initial": "the first samples"}[self.how]
        return (f"u0 = {self.input:.6g}{suffix(units[0])}, y0 = {self.output:.6g}{suffix(units[1])} ({why}); "
                f"the model is of the deviations y - y0 = G (u - u0)")

    def to_dict(self) -> dict:
        return {"input": self.input, "output": self.output, "how": self.how, "at_zero": self.at_zero}


def _rest_samples(u: np.ndarray) -> int:
    """How many leading samples hold the input at ``u[0]``."""
    tol = 1e-9 * max(1.0, float(np.max(np.abs(u))))
    moved = np.nonzero(np.abs(u - u[0]) > tol)[0]
    return int(moved[0]) if moved.size else int(u.size)


def _flat(y: np.ndarray) -> bool:
    """No trend in ``y``: the least-squares slope is within ``REST_T`` standard errors of zero."""
    k = np.arange(y.size, dtype=float) - (y.size - 1) / 2.0
    slope = float(k @ (y - y.mean()) / (k @ k))
    res = y - y.mean() - slope * k
    se = math.sqrt(float(res @ res) / max(y.size - 2, 1) / float(k @ k))
    return abs(slope) <= REST_T * se if se > 0 else slope == 0.0


#: Longest FIR of the equilibrium estimate, in samples (at most a quarter of the record).
FIR_SAMPLES = 300


def _drifting(d: IOData) -> bool:
    """An ARX(2, 2, 1) least-squares model of the record's deviations from its means has a pole on or outside
    the unit circle."""
    th = arx_ls([d.replace(u=d.u - d.u.mean(), y=d.y - d.y.mean())], 2, 2, 1)
    return bool(np.max(np.abs(np.roots(np.r_[1.0, th[:2]]))) >= 1.0)


def _lagged_products(a: np.ndarray, b: np.ndarray, L: int) -> np.ndarray:
    """``r_k = sum_m a(m) b(m - k)`` over the whole records, ``k = 0 .. L-1`` (one FFT correlation)."""
    m = a.size + L - 1  # no wrap-around up to lag L - 1
    nfft = 1 << (m - 1).bit_length()
    return np.fft.irfft(np.fft.rfft(a, nfft) * np.conj(np.fft.rfft(b, nfft)), nfft)[:L]


def _fir_normal_equations(u: np.ndarray, y: np.ndarray, L: int) -> tuple[np.ndarray, np.ndarray]:
    """The normal equations ``(H, g)`` of ``y(t) = sum_{i<L} g_i u(t-i) + c`` over ``t = L .. n-1``.

    The regressors are lagged copies of one signal: ``H_ij = sum_t u(t-i) u(t-j)`` is the whole
    record's lagged product ``r_|i-j|`` (an FFT correlation, O(n log n)) less the rows ``t < L``
    it adds with zeros before the record and the rows ``t >= n`` after it (two L x L products),
    and ``g`` likewise; the last row and column belong to the constant term.
    """
    n = u.size
    r = _lagged_products(u, u, L)
    lag = np.abs(np.arange(L)[:, None] - np.arange(L)[None, :])
    head = np.zeros((L, L))  # head[t, j] = u(t - j), t < L
    tail = np.zeros((L - 1, L))  # tail[t - n, j] = u(t - j), n <= t < n + L - 1
    for j in range(L):
        head[j:, j] = u[: L - j]
        tail[:j, j] = u[n - j:]
    H = np.empty((L + 1, L + 1))
    H[:L, :L] = r[lag] - head.T @ head - tail.T @ tail
    Cu = np.concatenate([[0.0], np.cumsum(u)])
    i = np.arange(L)
    H[i, L] = H[L, i] = Cu[n - i] - Cu[L - i]
    H[L, L] = n - L
    g = np.empty(L + 1)
    g[:L] = _lagged_products(y, u, L) - head.T @ y[:L]
    g[L] = float(np.sum(y[L:]))
    return H, g


@dataclass(frozen=True)
class _FIR:
    """An FIR model with a constant term fitted by least squares, and what its taps' errors need."""

    c: float  # the constant: the output at rest at zero input
    g: np.ndarray  # the taps
    r2: float  # the share of the output's variance it explains
    H: np.ndarray  # the normal equations' matrix (taps, then the constant)
    s2: float  # the residuals' variance
    identifiable: bool = True  # the level c and the gain G(1) determined by the data
    estimable: object = None  # the _Estimability of H

    @cached_property
    def _reversed_cholesky(self) -> np.ndarray | None:
        try:
            return np.linalg.cholesky(self.H[::-1, ::-1])
        except np.linalg.LinAlgError:
            return None

    def leading_tap_se(self, k: int) -> np.ndarray:
        """The standard errors of taps ``0 .. k-1`` (white residuals): ``sqrt(s2 (H^-1)_ii)``.

        With the order reversed, ``H = R R'`` (R lower triangular), the last ``k`` rows and columns
        of ``R^-1`` are the inverse of ``R``'s last ``k x k`` block, so the leading taps cost one
        Cholesky factor and a ``k x k`` inverse.
        """
        R = self._reversed_cholesky
        if R is None:
            return np.full(k, math.inf)
        n = R.shape[0]
        block = np.linalg.inv(R[n - k:, n - k:])
        return np.sqrt(self.s2 * np.sum(block**2, axis=0))[::-1]


def _fir(d: IOData, check: bool = True) -> _FIR:
    """An FIR model with a constant term, ``y = c + sum g_i u(t-i)`` (least squares over ``t >= L``: unbiased
    whatever the noise, for an input independent of it); ``check``: whether the data determine its level
    and gain (:func:`_level_and_gain_determined`; else assumed)."""
    L = int(max(1, min(FIR_SAMPLES, d.n // 4)))
    u, y = np.asarray(d.u, float), np.asarray(d.y, float)
    H, g = _fir_normal_equations(u, y, L)
    est, identifiable = None, True
    if check and not _full_rank(H):
        est = _Estimability(H)
        identifiable = _level_and_gain_determined(est, L)
    try:
        th = np.linalg.solve(H, g)
    except np.linalg.LinAlgError:
        th = np.full(L + 1, np.nan)
    if not identifiable or not np.all(np.isfinite(th)):  # the minimum-norm solution: its estimable combinations
        th = np.linalg.lstsq(H, g, rcond=RANK_RTOL)[0]
    res = y[L:] - np.convolve(u, th[:L])[L: d.n] - th[-1]
    tot = float(np.sum((y[L:] - y[L:].mean()) ** 2))
    r2 = 1.0 - float(res @ res) / tot if tot > 0 else 0.0
    return _FIR(float(th[-1]), th[:L], r2, H, float(res @ res) / max(res.size - L - 1, 1), identifiable, est)


#: The eigenvalue, relative to the largest, of the FIR model's equilibrated normal equations below
#: which a direction of its parameters counts as undetermined by the data: an exact dependence (a
#: constant regressor's, a sine's) lies at 1e-20 .. 1e-19, while a slow chirp's poorly determined
#: single taps lie far above (1.5e-12 on the paper's record).
RANK_RTOL = 1e-15


def _equilibrated(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(D^-1 H D^-1, D)``, ``D`` the square roots of ``H``'s diagonal (a zero one taken as 1)."""
    scale = np.sqrt(np.diag(H))
    scale = np.where(scale > 0, scale, 1.0)
    return H / scale[:, None] / scale[None, :], scale


def _full_rank(H: np.ndarray) -> bool:
    """Every direction of the FIR model's parameters determined (no zero regressor, and the smallest
    eigenvalue of the equilibrated normal equations above :data:`RANK_RTOL` of the largest): the common
    case, without eigenvectors."""
    if not np.all(np.diag(H) > 0):
        return False
    ev = np.linalg.eigvalsh(_equilibrated(H)[0])
    return bool(ev[0] > RANK_RTOL * ev[-1])


class _Estimability:
    """Which linear combinations ``a' theta`` of the FIR model's parameters (taps, then the level) the
    data determine: those with no component in the near-null space of the normal equations."""

    def __init__(self, H: np.ndarray):
        Hn, self.scale = _equilibrated(H)
        ev, V = np.linalg.eigh(Hn)
        self.null = V[:, ev <= RANK_RTOL * max(float(ev[-1]), 0.0)]

    def __call__(self, a: np.ndarray) -> bool:
        b = np.asarray(a, float) / self.scale  # a' theta = b' (scale theta)
        return bool(np.linalg.norm(self.null.T @ b) <= 1e-6 * np.linalg.norm(b))


def _level_and_gain_determined(est: _Estimability, L: int) -> bool:
    """Whether the data determine the FIR model's level ``c`` and its gain ``G(1)``, the two numbers of its
    equilibrium line (not so when a regressor is the constant's own column, a step test whose input settles
    before sample ``L``, or when the input holds few frequencies, a sine: a period's lagged copies sum to a
    constant); its single taps may be poorly determined (a slow chirp) without harm to the line."""
    return est(np.r_[np.zeros(L), 1.0]) and est(np.r_[np.ones(L), 0.0])


def _rest_input(d: IOData, fir: _FIR) -> float | None:
    """The input the plant rests at before the record, by least squares on the record's first samples.

    With the past input held at ``u_r``, the FIR model's output at ``t`` is
    ``c + sum_{i <= t} g_i u(t-i) + u_r sum_{i > t} g_i``: one linear regressor, the part of the step
    response still to come.  The rows are the samples before the input can have moved the output
    by more than its first significant tap (``t <= k``, ``k`` the first tap beyond :data:`TAP_T`
    standard errors): there the output is the start's level, and later rows would carry the FIR
    model's errors in the response (a truncated, noisy FIR) into it.  None when the FIR model's step
    response does not settle within it (its last quarter carries more than :data:`SETTLED_TAIL` of
    its gain), when no tap is significant, when the regressor is zero, or when the estimate lies
    beyond the input's range by more than that range.
    """
    u, y, g, c = np.asarray(d.u, float), np.asarray(d.y, float), fir.g, fir.c
    if not _settles(g):
        return None
    k, big = min(16, g.size), np.zeros(0, int)
    while True:  # the leading taps' errors, in growing blocks until one is significant
        big = np.nonzero(np.abs(g[:k]) > TAP_T * fir.leading_tap_se(k))[0]
        if big.size or k == g.size:
            break
        k = min(4 * k, g.size)
    if not big.size:
        return None
    rows = int(big[0]) + 1
    remainder = (float(np.sum(g)) - np.cumsum(g))[:rows]
    known = np.convolve(u[:rows], g[:rows])[:rows]
    ss = float(remainder @ remainder)
    if not ss > 0.0:
        return None
    ur = float(remainder @ (y[:rows] - c - known)) / ss
    lo, hi = float(np.min(u)), float(np.max(u))
    return ur if math.isfinite(ur) and lo - (hi - lo) <= ur <= hi + (hi - lo) else None


def _sum_se(fir: _FIR, w: np.ndarray) -> float:
    """The standard error of ``w @ [taps, constant]`` (white residuals)."""
    try:
        return math.sqrt(max(fir.s2 * float(w @ np.linalg.solve(fir.H, w)), 0.0))
    except np.linalg.LinAlgError:
        return math.inf


def _settles(g: np.ndarray) -> bool:
    """The FIR model's step response settles within it: its last quarter carries at most
    :data:`SETTLED_TAIL` of its gain."""
    return abs(float(np.sum(g[g.size - g.size // 4:]))) <= SETTLED_TAIL * abs(float(np.sum(g)))


def _means_point(d: IOData, fir: _FIR) -> OperatingPoint:
    """The ``means`` point of a record whose FIR model is singular: the mean input, and the FIR model's output at
    rest there when the data determine it (a sine's: the rows from ``L`` on, past the start's transient), else the
    mean output."""
    ubar = float(np.mean(d.u))
    estimable = fir.estimable(np.r_[np.full(fir.g.size, ubar), 1.0])
    level = fir.c + ubar * float(np.sum(fir.g)) if estimable else float(np.mean(d.y))
    return OperatingPoint(ubar, level, "means")


def _integrating_point(d: IOData, fir: _FIR) -> OperatingPoint | None:
    """The ``integrating`` point of a drifting record whose FIR model does not settle (else None)."""
    if _settles(fir.g):
        return None
    y = np.asarray(d.y, float)
    inc = _fir(d.replace(t=d.t[1:], u=d.u[1:], y=np.diff(y)), check=False)
    L = inc.g.size
    tail = np.r_[np.zeros(L - L // 4), np.ones(L // 4), 0.0]
    gain, tail_sum = float(np.sum(inc.g)), float(np.sum(inc.g[L - L // 4:]))
    gain_se, tail_se = _sum_se(inc, np.r_[np.ones(L), 0.0]), _sum_se(inc, tail)
    if not abs(gain) > TAP_T * gain_se:
        return None
    if not (abs(tail_sum) <= SETTLED_TAIL * abs(gain) or abs(tail_sum) <= TAP_T * tail_se):
        return None  # the increments do not settle either: a slow plant, not an integrator
    level = float(np.mean(fir.g[fir.g.size - fir.g.size // 4:]))
    if not 0.2 <= level / gain <= 5.0:
        return None  # the impulse response does not tend to the increments' gain: ringing, not integrating
    ur = -inc.c / gain
    lo, hi = float(np.min(d.u)), float(np.max(d.u))
    if not (math.isfinite(ur) and lo - (hi - lo) <= ur <= hi + (hi - lo)):
        return None
    step = np.cumsum(np.r_[0.0, np.convolve(np.ones(d.n), inc.g)[: d.n - 1]])  # the response to a unit input
    path = np.cumsum(np.r_[0.0, np.convolve(np.asarray(d.u, float) - ur, inc.g)[: d.n - 1]])
    y0, du = np.linalg.lstsq(np.column_stack([np.ones(d.n), -step]), y - path, rcond=None)[0]
    return OperatingPoint(float(ur + du), float(y0), "integrating")


def estimate_operating_point(d: IOData) -> OperatingPoint:
    """The operating point of one absolute record (see the module docstring).

    Parameters
    ----------
    d : IOData
        The record.

    Returns
    -------
    OperatingPoint
        With ``how`` ``"rest"``, ``"equilibrium"``, ``"first input"``, ``"integrating"`` or ``"means"``.
    """
    u0 = float(d.u[0])
    m = _rest_samples(d.u)
    fir = _fir(d)
    c, g1 = fir.c, float(np.sum(fir.g))
    rest = float(np.mean(d.y[:m])) if m >= MIN_REST_SAMPLES and _flat(d.y[:m]) else None
    if not fir.identifiable:  # no equilibrium line: the rest stretch, else the records' means
        if rest is not None:
            return OperatingPoint(u0, rest, "rest", rest if u0 == 0.0 else math.nan)
        return _means_point(d, fir)
    integrating = _integrating_point(d, fir)
    if integrating is not None:
        return integrating
    described = fir.r2 >= MIN_EXPLAINED and not _drifting(d)
    if rest is not None and abs(rest - (c + g1 * u0)) <= REST_AGREEMENT * float(np.ptp(d.y)):
        return OperatingPoint(u0, rest, "rest", c if described else math.nan)
    ur = _rest_input(d, fir) if described else None
    if ur is None:
        return OperatingPoint(u0, c + g1 * u0, "first input", c if described else math.nan)
    return OperatingPoint(ur, c + g1 * ur, "equilibrium", c)


def _material(op: OperatingPoint, d: IOData) -> bool:
    """The record is not about the origin: its output at rest at zero input is material, and the estimate is
    credible (within the output's range widened by that range on each side, and from an FIR model that
    explains the record: a drifting, integrating plant has no equilibrium to estimate)."""
    ry = float(np.ptp(d.y))
    if op.how in ("integrating", "means"):  # no level at zero input: the point itself
        return abs(op.input) > MATERIAL_FRACTION * float(np.ptp(d.u)) or abs(op.output) > MATERIAL_FRACTION * ry
    credible = float(np.min(d.y)) - ry <= op.output <= float(np.max(d.y)) + ry
    return credible and abs(op.at_zero) > MATERIAL_FRACTION * ry


def origin_hint(d: IOData) -> str:
    """A warning for a record fitted with ``offsets="none"`` that is not about the origin (else ``""``).

    Parameters
    ----------
    d : IOData
        The record, as fitted.

    Returns
    -------
    str
    """
    op = estimate_operating_point(d)
    if not _material(op, d):
        return ""
    return (f"{d.name or 'the data'} is not about the origin (the output at rest at zero input is about "
            f"{op.at_zero:.4g}{suffix(d.units[2])}): with offsets none the model must explain that level as a "
            f"response to the input; fit with offsets auto (the default) to remove the operating point")


def remove_operating_points(exps: Sequence[IOData], offsets: str) -> tuple[list[IOData], list[OperatingPoint]]:
    """New records with their operating points removed, and the points.

    Parameters
    ----------
    exps : sequence of IOData
        The records.
    offsets : {"auto", "estimate", "none", "mean", "initial"}
        ``auto``: :func:`estimate_operating_point`, removed when material; ``estimate``: removed
        always; ``none``: nothing; ``mean``, ``initial``: each record's mean or first sample.

    Returns
    -------
    (list of IOData, list of OperatingPoint)

    Raises
    ------
    IdentificationError
        An unknown option.
    """
    if offsets in (None, False):
        offsets = "none"
    if offsets not in OFFSET_OPTIONS:
        raise IdentificationError(f"unknown offsets option {offsets!r}; use one of {', '.join(OFFSET_OPTIONS)}")
    out, ops = [], []
    for d in exps:
        if offsets == "none":
            op = OperatingPoint(0.0, 0.0, "none")
        elif offsets in ("mean", "initial"):
            u0, y0 = (d.u.mean(), d.y.mean()) if offsets == "mean" else (d.u[0], d.y[0])
            op = OperatingPoint(float(u0), float(y0), offsets)
        else:
            op = estimate_operating_point(d)
            if offsets == "auto" and not _material(op, d):
                op = OperatingPoint(0.0, 0.0, "none")
        if not (math.isfinite(op.input) and math.isfinite(op.output)):
            raise IdentificationError(f"{d.name or 'data'}: the operating point could not be estimated")
        out.append(d if not op.removed else d.replace(u=d.u - op.input, y=d.y - op.output))
        ops.append(op)
    return out, ops
