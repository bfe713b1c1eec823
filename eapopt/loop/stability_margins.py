"""Discrete-time loop margins of ``L(z) = C(z) P(z)``: :class:`Margins`.

``L`` is given by its numerator and denominator in *descending* powers of ``z`` and is
evaluated exactly on the unit circle, ``L = polyval(num, z) / polyval(den, z)`` with
``z = exp(j w Ts)``.  Crossovers are bracketed on a dense grid of ``(0, Nyquist)``
and refined by :func:`scipy.optimize.brentq`; every one of them counts, including
those near Nyquist created by a pole of ``L`` at ``z = -1``.

Conventions (docs/glossary.md):

* at a gain crossover (``|L| = 1``) the margin is the angular distance from ``L`` to
  -1, ``180 - |angle(L)|`` degrees with the angle in (-180, 180]; the loop's phase
  margin is the smallest.  (python-control 0.10 reports ``angle - 180``, negative, at
  crossovers where the phase is positive; the magnitudes agree.)
* at a phase crossover (``L`` real and negative) the margin is ``-20 log10 |L|`` dB.
  The loop's gain margin follows :func:`control.stability_margins`: the crossover
  whose gain margin is closest to 0 dB.  ``w = 0`` counts when ``L(1)`` is finite and
  negative; the Nyquist frequency itself never does.
"""

from __future__ import annotations

import cmath
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from eapopt.errors import DesignError, ModelError

__all__ = ["Crossover", "Margins", "N_GRID", "loop_margins", "loop_num_den", "margins", "minimal_num_den", "peak_gain"]

#: Default number of log-spaced grid points of :func:`loop_margins`.
N_GRID = 20000

_STABLE_TOL = 1e-9  # closed-loop poles must satisfy |p| < 1 - _STABLE_TOL
_LOW = 1e-6  # lowest grid frequency, as a fraction of Nyquist
_NEAR_NYQUIST = 1e-9  # the grid stops this fraction short of Nyquist
_ROOT_NOISE = 1e3  # |poly(z)| below this many rounding errors: a root on the unit circle
_MAX_GAP = 3  # a sign change may span at most this many grid steps of unresolved values
_MAX_DELAY_CHECK = 200  # samples of added delay checked by roots when |L(-1)| >= 1


@dataclass(frozen=True)
class Crossover:
    """One crossover of the loop frequency response.

    Attributes
    ----------
    frequency_hz : float
        Crossover frequency (Hz).
    margin : float
        At a gain crossover: ``180 - |angle(L)|`` (deg).  At a phase crossover: the gain
        margin ``-20 log10 |L|`` (dB).
    unit : str
        ``"deg"`` (gain crossover) or ``"dB"`` (phase crossover).
    phase_deg : float
        ``angle(L)`` in (-180, 180] at the crossover.
    gain_db : float
        ``20 log10 |L|`` at the crossover.
    """

    frequency_hz: float
    margin: float
    unit: str
    phase_deg: float
    gain_db: float

    def to_dict(self) -> dict:
        """Plain-Python view."""
        return {
            "frequency_hz": float(self.frequency_hz),
            "margin": float(self.margin),
            "unit": self.unit,
            "phase_deg": float(self.phase_deg),
            "gain_db": float(self.gain_db),
        }


@dataclass(frozen=True)
class Margins:
    """Stability margins of a discrete-time loop ``L = C P``.

    Attributes
    ----------
    phase_margin_deg : float
        Smallest margin over all gain crossovers below Nyquist; inf without one.
    crossover_hz : float
        Gain crossover where it occurs (nan without one).
    gain_crossovers : tuple of Crossover
        All gain crossovers, by frequency.
    gain_margin_db : float
        Margin of the phase crossover closest to 0 dB (python-control's choice); inf
        without a phase crossover.
    phase_crossover_hz : float
        Phase crossover where it occurs (nan without one).
    phase_crossovers : tuple of Crossover
        All phase crossovers, by frequency.
    ms, ms_hz : float
        ``max |1/(1+L)|`` over ``[0, Nyquist]`` and where it occurs.
    mt, mt_hz : float
        ``max |L/(1+L)|`` over ``[0, Nyquist]`` and where it occurs.
    delay_margin_s : float
        Smallest extra delay that rotates a gain crossover onto -1:
        ``min_i ((angle(L_i) + 180) mod 360) / w_i`` (rad, rad/s); 0 for an unstable
        loop, inf for a stable loop without gain crossover.  Exact for whole samples
        of delay when ``|L(-1)| < 1``; see ``max_stable_delay_samples`` otherwise.
    delay_margin_samples : float
        ``delay_margin_s / Ts``.
    max_stable_delay_samples : float
        Largest whole number ``k`` such that the loop stays stable with ``z^-j`` added
        for every ``j <= k``; -1 for an unstable loop.  From ``delay_margin_samples``
        when ``|L(-1)| < 1`` (possibly inf); otherwise by closed-loop roots, checked up
        to 200 samples (a lower bound when that many pass).
    closed_loop_stable : bool
        All roots of ``den + num`` have modulus below ``1 - 1e-9``.
    closed_loop_poles : tuple of complex
        Those roots.
    Ts : float
        Sampling period (s).
    """

    phase_margin_deg: float
    crossover_hz: float
    gain_crossovers: tuple[Crossover, ...]
    gain_margin_db: float
    phase_crossover_hz: float
    phase_crossovers: tuple[Crossover, ...]
    ms: float
    ms_hz: float
    mt: float
    mt_hz: float
    delay_margin_s: float
    delay_margin_samples: float
    max_stable_delay_samples: float
    closed_loop_stable: bool
    closed_loop_poles: tuple[complex, ...]
    Ts: float

    def stability_text(self) -> str:
        """``"yes"`` or ``"no"`` with its reason: the largest closed-loop pole modulus (below 1 is stable)."""
        r = max((abs(complex(p)) for p in self.closed_loop_poles), default=0.0)
        if self.closed_loop_stable:
            return f"yes (largest closed-loop pole |z| = {r:.4g} < 1)"
        return f"no (a closed-loop pole at |z| = {r:.4g} >= 1)"

    def to_dict(self) -> dict:
        """JSON-serialisable view (poles as ``[re, im]`` pairs; inf stays a float)."""
        out = {}
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if name in ("gain_crossovers", "phase_crossovers"):
                out[name] = [c.to_dict() for c in v]
            elif name == "closed_loop_poles":
                out[name] = [[float(p.real), float(p.imag)] for p in v]
            elif name == "closed_loop_stable":
                out[name] = bool(v)
            else:
                out[name] = float(v)
        return out


# ---------------------------------------------------------------- validation
def _poly(c, name: str) -> np.ndarray:
    try:
        a = np.atleast_1d(np.asarray(c, dtype=float)).reshape(-1)
    except (TypeError, ValueError):
        raise ModelError(f"loop margins: {name} is not a real coefficient vector") from None
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise ModelError(f"loop margins: {name} is empty or has NaN/inf coefficients")
    nz = np.flatnonzero(a)
    return a[nz[0]:] if nz.size else np.zeros(1)


def _check_loop(num, den, Ts) -> tuple[np.ndarray, np.ndarray, float]:
    num, den = _poly(num, "num"), _poly(den, "den")
    if not np.any(den):
        raise ModelError("loop margins: the denominator is zero")
    if len(num) > len(den):
        raise ModelError(
            f"loop margins: L is improper (numerator degree {len(num) - 1} > "
            f"denominator degree {len(den) - 1})"
        )
    Ts = float(Ts)
    if not (math.isfinite(Ts) and Ts > 0):
        raise ModelError(f"loop margins: Ts must be a positive number, got {Ts!r}")
    return num, den, Ts


# ---------------------------------------------------------------- frequency response
def _eval(p: np.ndarray, theta) -> np.ndarray:
    return np.polyval(p, np.exp(1j * np.asarray(theta, dtype=float)))


def _eval_scalar(p: list, theta: float) -> complex:
    """``p(exp(j theta))`` for one ``theta`` by Horner's rule in Python complex arithmetic
    (the recursion of ``np.polyval`` without its per-call overhead; it may differ from it in
    the last bit): for the many calls of the root refinement only, whose result is evaluated
    again with :func:`_eval`."""
    z = cmath.exp(1j * theta)
    acc = 0j
    for c in p:
        acc = acc * z + c
    return acc


def _noise(p: np.ndarray) -> float:
    """Rounding-error bound of Horner's rule for ``p`` on the unit circle."""
    return len(p) * np.finfo(float).eps * float(np.sum(np.abs(p)))


def _log_gain(num, den):
    """``log|L|`` (zero at gain crossovers) and its rounding error."""
    nn, nd = _noise(num), _noise(den)

    def f(theta):
        an, ad = np.abs(_eval(num, theta)), np.abs(_eval(den, theta))
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.clip(np.log(an) - np.log(ad), -1e3, 1e3)
            return v, nn / an + nd / ad

    pn, pd = num.tolist(), den.tolist()

    def scalar(x):  # the value alone at one frequency, for brentq
        an, ad = abs(_eval_scalar(pn, x)), abs(_eval_scalar(pd, x))
        return min(max(math.log(an) - math.log(ad), -1e3), 1e3) if an > 0 and ad > 0 else float(f(x)[0])

    f.scalar = scalar
    return f


def _imag_part(num, den):
    """``Im(num * conj(den))`` (the sign of ``Im L``, no poles) and its rounding error."""
    nn, nd = _noise(num), _noise(den)

    def g(theta):
        vn, vd = _eval(num, theta), _eval(den, theta)
        return np.imag(vn * np.conj(vd)), nn * np.abs(vd) + nd * np.abs(vn)

    pn, pd = num.tolist(), den.tolist()
    g.scalar = lambda x: (_eval_scalar(pn, x) * _eval_scalar(pd, x).conjugate()).imag
    return g


def _grid(num, den, n: int) -> np.ndarray:
    """Normalised frequencies ``theta = w Ts`` in (0, pi), dense near both ends and
    around roots of ``num`` and ``den`` close to the unit circle."""
    lo, hi = _LOW * math.pi, math.pi * (1 - _NEAR_NYQUIST)
    parts = [np.geomspace(lo, hi, n), math.pi * (1 - np.geomspace(_NEAR_NYQUIST, 1e-2, n // 10))]
    for root in np.concatenate([np.roots(num), np.roots(den)]):
        dist = abs(1 - abs(root))
        angle = abs(np.angle(root))
        if dist < 0.1 and lo < angle < hi:
            off = max(dist, 1e-12) * np.geomspace(1e-3, 1e2, 200)
            parts.append(np.concatenate([angle - off, angle + off]))
    theta = np.unique(np.concatenate(parts))
    return theta[(theta >= lo) & (theta <= hi)]


def _roots_of(f, theta: np.ndarray, what: str) -> list[float]:
    """Sign changes of ``f`` on the grid, refined by brentq.

    Grid values within rounding error carry no sign; a sign change across more than
    ``_MAX_GAP`` of them is unresolved (warned about, not reported).
    """
    v, err = f(theta)
    s = np.where(np.abs(v) > err, np.sign(v), 0.0)
    idx = np.flatnonzero(s)
    change = np.flatnonzero(s[idx[:-1]] != s[idx[1:]])  # consecutive signed values of opposite sign
    found, unresolved = [], []
    for i, j in zip(idx[change].tolist(), idx[change + 1].tolist()):
        if j - i > _MAX_GAP:
            unresolved.append((theta[i], theta[j]))
            continue
        a, b = theta[i], theta[j]
        fx = getattr(f, "scalar", None) or (lambda x: float(f(x)[0]))
        found.append(brentq(fx, a, b, xtol=1e-15 * a, maxiter=200))
    if unresolved:
        lo, hi = unresolved[0]
        warnings.warn(
            f"loop margins: {len(unresolved)} {what} crossing(s) not resolved above rounding "
            f"error (first between theta={lo:.3g} and {hi:.3g} rad/sample); not reported",
            RuntimeWarning,
            stacklevel=4,
        )
    return found


#: A loop gain below this many rounding errors of the loop's own scale is numerically zero: no
#: double-precision evaluation of L resolves its phase there, so a sign change of Im(L) at such a
#: gain is rounding noise (a multiple zero that the coefficients' rounding split into a cluster, as
#: a discretised relative degree gives at z = -1), not a phase crossover.
_ZERO_GAIN_ROUNDINGS = 1000.0


def _numerically_zero_gain(num, den, theta) -> float:
    """The loop gain at or below which ``|L|`` is numerically zero on the grid ``theta``.

    The loop's scale is its largest ``|L|`` once its poles at z = 1 and z = -1 (integrators,
    eq. (4)'s derivative pole: they make ``|L|`` as large as the grid comes close to them) are
    divided out; ``_ZERO_GAIN_ROUNDINGS`` rounding errors of that scale is the threshold.
    """
    reduced = den
    for theta_pole, factor in ((0.0, [1.0, -1.0]), (math.pi, [1.0, 1.0])):
        while reduced.size > 1 and _on_circle_root(reduced, theta_pole):
            reduced = _divide_out(reduced, np.array(factor))
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = np.abs(_eval(num, theta)) / np.abs(_eval(reduced, theta))
    finite = mag[np.isfinite(mag)]
    scale = float(finite.max()) if finite.size else 0.0
    return _ZERO_GAIN_ROUNDINGS * np.finfo(float).eps * scale


def _on_circle_root(p: np.ndarray, theta: float) -> bool:
    return abs(_eval(p, theta)) <= _ROOT_NOISE * _noise(p)


def _crossover(num, den, theta: float, Ts: float, kind: str) -> Crossover:
    L = complex(_eval(num, theta) / _eval(den, theta))
    phase = math.degrees(np.angle(L))
    if abs(abs(phase) - 180.0) < 1e-9 * 180.0:
        phase = 180.0                       # -180 and +180 are one phase; the sign is rounding (numpy's angle)
    gain_db = 20 * math.log10(abs(L))
    margin, unit = (180.0 - abs(phase), "deg") if kind == "gain" else (-gain_db, "dB")
    return Crossover(theta / (2 * math.pi * Ts), margin, unit, phase, gain_db)


def _gain_crossovers(num, den, theta, Ts) -> tuple[Crossover, ...]:
    roots = _roots_of(_log_gain(num, den), theta, "gain")
    return tuple(_crossover(num, den, x, Ts, "gain") for x in roots)


def _phase_crossovers(num, den, theta, Ts) -> tuple[Crossover, ...]:
    cands = _roots_of(_imag_part(num, den), theta, "phase")
    if not _on_circle_root(den, 0.0):
        cands = [0.0] + cands  # L(1) is real; it counts if it is negative
    if not _on_circle_root(den, math.pi) and not any(abs(x - math.pi) < 1e-6 for x in cands):
        cands = cands + [math.pi]  # so is L(-1) at Nyquist (e.g. a PI loop without a z = -1 pole)
    zero_gain = _numerically_zero_gain(num, den, theta)
    keep = []
    for x in cands:
        if _on_circle_root(den, x) or _on_circle_root(num, x):
            continue  # Im(L) changes sign through a pole or a zero, not through -180
        L = complex(_eval(num, x) / _eval(den, x))
        if L.real < 0 and abs(L) > zero_gain:  # a rounding-level |L| has no phase to cross with
            keep.append(_crossover(num, den, x, Ts, "phase"))
    return tuple(keep)


def peak_gain(top, char, theta, Ts: float, *, xatol: float | None = None) -> tuple[float, float]:
    """``max |top(z) / char(z)|`` over the unit circle, ``z = exp(j theta)``, and where (Hz).

    The one peak-gain routine (``Ms``, ``Mt``, ``max |KS|``): the largest value on the
    grid ``theta``, refined by a bounded scalar search between the grid neighbours of
    that point.  A grid point where ``char`` vanishes gives ``inf`` there.

    Parameters
    ----------
    top, char : array_like
        Numerator and denominator in descending powers of ``z``.
    theta : array_like
        Increasing normalised frequencies ``w Ts`` in [0, pi] (include the ends to cover them).
    Ts : float
        Sampling period (s), to report the frequency in Hz.
    xatol : float, optional
        Absolute tolerance of the refinement (rad); default ``1e-12`` times the upper end
        of the bracket.

    Returns
    -------
    (float, float)
        The peak and its frequency (Hz).
    """
    top, char = np.asarray(top), np.asarray(char)
    grid = np.asarray(theta, dtype=float)

    def mag(x):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs(_eval(top, x) / _eval(char, x))

    pt, pc = top.tolist(), char.tolist()

    def mag1(x):  # one frequency, for the refinement
        d = _eval_scalar(pc, float(x))
        return abs(_eval_scalar(pt, float(x)) / d) if d != 0 else math.inf

    v = mag(grid)
    if not np.all(np.isfinite(v)):
        i = int(np.flatnonzero(~np.isfinite(v))[0])
        return float("inf"), float(grid[i] / (2 * math.pi * Ts))
    i = int(np.argmax(v))
    best, x_best = float(v[i]), float(grid[i])
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    if b > a:
        tol = 1e-12 * max(b, 1e-300) if xatol is None else float(xatol)
        res = minimize_scalar(lambda x: -mag1(x), bounds=(a, b), method="bounded",
                              options={"xatol": tol})
        if -res.fun > best:
            best, x_best = float(-res.fun), float(res.x)
    return best, x_best / (2 * math.pi * Ts)


def _peak(num, den, theta: np.ndarray, Ts: float, top) -> tuple[float, float]:
    """``max |top / (den + num)|`` over [0, pi]: :func:`peak_gain` on the margins' grid."""
    return peak_gain(top, np.polyadd(den, num), np.concatenate([[0.0], theta, [math.pi]]), Ts)


# ---------------------------------------------------------------- stability and delay
def _closed_loop_poles(num, den) -> np.ndarray:
    char = np.polyadd(den, num)
    if abs(char[0]) <= 1e-12 * float(np.sum(np.abs(char))):
        raise ModelError("loop margins: the loop is ill-posed (1 + L(z) -> 0 as z -> inf)")
    return np.roots(char)


def _stable(poles: np.ndarray) -> bool:
    return bool(np.all(np.abs(poles) < 1 - _STABLE_TOL))


def _delay_margin_s(crossings: tuple[Crossover, ...], stable: bool) -> float:
    if not stable:
        return 0.0
    # An added delay tau lowers the phase by w*tau: the lag that brings L onto -1.
    lags = [
        math.radians((c.phase_deg + 180.0) % 360.0) / (2 * math.pi * c.frequency_hz)
        for c in crossings
    ]
    return min(lags, default=float("inf"))


def _max_stable_delay(num, den, stable: bool, dm_samples: float) -> float:
    if not stable:
        return -1.0
    nyq_den, nyq_num = abs(np.polyval(den, -1.0)), abs(np.polyval(num, -1.0))
    if nyq_num < nyq_den:
        # |L(-1)| < 1: the Nyquist curve changes winding about -1 only when a gain
        # crossover is rotated onto it, so whole delays below dm are all stable.
        return float("inf") if math.isinf(dm_samples) else float(math.ceil(dm_samples) - 1)
    for k in range(1, _MAX_DELAY_CHECK + 1):
        delayed = np.polymul(den, np.r_[1.0, np.zeros(k)])
        if not _stable(np.roots(np.polyadd(delayed, num))):
            return float(k - 1)
    return float(_MAX_DELAY_CHECK)


# ---------------------------------------------------------------- public
def loop_margins(num, den, Ts, *, n_grid: int | None = None) -> Margins:
    """Margins of the discrete-time loop ``L(z) = num(z) / den(z)``.

    Parameters
    ----------
    num, den : array_like
        Coefficients in descending powers of ``z``; ``L`` must be proper.
    Ts : float
        Sampling period (s).
    n_grid : int, optional
        Number of log-spaced grid points over ``(1e-6, 1 - 1e-9)`` times Nyquist used
        to bracket crossovers (extra points are added near Nyquist and around roots
        close to the unit circle); default :data:`N_GRID`.

    Returns
    -------
    Margins

    Raises
    ------
    ModelError
        Non-finite or empty coefficients, a zero denominator, an improper or ill-posed
        loop, a non-positive ``Ts``.
    DesignError
        ``n_grid`` below 100.
    """
    num, den, Ts = _check_loop(num, den, Ts)
    n_grid = N_GRID if n_grid is None else n_grid
    if int(n_grid) < 100:
        raise DesignError(f"loop margins: n_grid must be at least 100, got {n_grid}")
    theta = _grid(num, den, int(n_grid))
    gains = _gain_crossovers(num, den, theta, Ts)
    phases = _phase_crossovers(num, den, theta, Ts)
    pm = min(gains, key=lambda c: c.margin, default=None)
    gm = _gm_choice(phases)
    poles = _closed_loop_poles(num, den)
    stable = _stable(poles)
    ms, ms_hz = _peak(num, den, theta, Ts, den)
    mt, mt_hz = _peak(num, den, theta, Ts, num)
    dm = _delay_margin_s(gains, stable)
    return Margins(
        phase_margin_deg=float("inf") if pm is None else pm.margin,
        crossover_hz=float("nan") if pm is None else pm.frequency_hz,
        gain_crossovers=gains,
        gain_margin_db=float("inf") if gm is None else gm.margin,
        phase_crossover_hz=float("nan") if gm is None else gm.frequency_hz,
        phase_crossovers=phases,
        ms=ms,
        ms_hz=ms_hz,
        mt=mt,
        mt_hz=mt_hz,
        delay_margin_s=dm,
        delay_margin_samples=dm / Ts,
        max_stable_delay_samples=_max_stable_delay(num, den, stable, dm / Ts),
        closed_loop_stable=stable,
        closed_loop_poles=tuple(complex(p) for p in poles),
        Ts=Ts,
    )


def _gm_choice(phases: tuple[Crossover, ...]) -> Crossover | None:
    # python-control: the finite gain margin with the smallest |log GM|.
    finite = [c for c in phases if math.isfinite(c.margin)]
    return min(finite, key=lambda c: abs(c.margin), default=None)


def _controller(controller):
    """``controller`` itself when it has a transfer function, else :func:`eapopt.loop.pid.as_pid` of it."""
    if hasattr(controller, "tf_num_den"):
        return controller
    from eapopt.loop.pid import as_pid

    return as_pid(controller)


def _common_ts(plant, controller) -> float:
    Tp, Tc = float(plant.Ts), float(controller.Ts)
    if not abs(Tp - Tc) <= 1e-9 * max(abs(Tp), abs(Tc)):
        raise DesignError(f"margins: plant Ts={Tp:g} s and controller Ts={Tc:g} s differ")
    return Tp


#: A root of ``den`` this close to (or beyond) the unit circle is cancelled when ``num``
#: vanishes there too (to this many rounding errors): see :func:`minimal_num_den`.
_CANCEL_RADIUS = 1.0 - 1e-6


def _divide_out(p: np.ndarray, factor: np.ndarray) -> np.ndarray:
    q, _rem = np.polydiv(p, factor)
    return np.atleast_1d(np.real_if_close(q)).astype(float)


def minimal_num_den(num, den) -> tuple[np.ndarray, np.ndarray]:
    """``num/den`` (descending powers of z) with the factors they share on or outside the
    unit circle divided out.

    A factor common to the numerator and the denominator of one transfer function (the
    controller's ``(z + 1)`` of eq. (4) with ``Kd = 0`` written over ``(z - 1)(z + 1)``,
    its ``(z - 1)`` with ``Ki = 0``, a plant model with a cancelled pole on the circle) is
    a mode the input never excites: it is not a closed-loop pole of the loop as built
    from rest, so the stability verdict is taken on the minimal form.  Only roots of
    ``den`` with modulus above ``1 - 1e-6`` are tested (a common factor inside the circle
    changes no verdict), each as a root of ``num`` to within rounding (the test of
    :func:`_on_circle_root`).  Factors shared by the controller and the plant are *not*
    cancelled here: such a hidden mode is a true closed-loop pole.
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if den.size < 2 or num.size < 2 or not np.any(num):
        return num, den
    for root in np.roots(den):
        if abs(root) < _CANCEL_RADIUS or root.imag < -1e-12:
            continue  # inside the circle; a conjugate is handled with its partner
        scale = _ROOT_NOISE * max(_noise(num), 1e-300)
        if abs(np.polyval(num, root)) > scale * max(1.0, abs(root)) ** num.size:
            continue
        factor = np.real(np.poly([root, root.conjugate()])) if abs(root.imag) > 1e-12 else np.array([1.0, -root.real])
        if abs(np.polyval(den, root)) > _ROOT_NOISE * _noise(den) * max(1.0, abs(root)) ** den.size:
            continue
        num, den = _divide_out(num, factor), _divide_out(den, factor)
        return minimal_num_den(num, den)  # the next common factor, if any
    return num, den


def loop_num_den(plant, controller) -> tuple[np.ndarray, np.ndarray]:
    """``L = C P`` in descending powers of ``z``, each factor in minimal form
    (:func:`minimal_num_den`: the controller's and the plant's own cancelled factors on
    the unit circle removed; ``PID.tf_num_den`` is already minimal for ``Kd = 0``)."""
    pn, pd = minimal_num_den(*plant.tf_num_den())
    cn, cd = minimal_num_den(*controller.tf_num_den())
    num = np.polymul(np.asarray(cn, dtype=float), np.asarray(pn, dtype=float))
    den = np.polymul(np.asarray(cd, dtype=float), np.asarray(pd, dtype=float))
    return num, den


def margins(plant, controller=None, *, n_grid: int | None = None) -> Margins:
    """Margins of a loop: ``controller * plant``, or a loop transfer function given whole.

    The one entry point (``ea.margins``); :func:`loop_margins` is its core on the loop's
    polynomials.

    Parameters
    ----------
    plant : object
        With ``controller``: anything with ``tf_num_den() -> (num, den)`` in descending powers
        of ``z`` and an attribute ``Ts`` (s) (a :class:`~eapopt.models.polynomial.PolynomialModel`),
        or a SISO python-control system (a continuous one is discretised with ZOH at the
        controller's Ts, with a one-line ``UserWarning``).  Without ``controller``: the loop
        ``L`` itself, a discrete-time SISO python-control transfer function (or anything with
        ``tf_num_den()`` and ``Ts``).
    controller : object, optional
        The controller: anything with ``tf_num_den()`` and ``Ts``, or anything
        :func:`eapopt.loop.pid.as_pid` accepts (a ``PID``, a result with a design, a design
        JSON path).
    n_grid : int, optional
        Number of log-spaced grid points that bracket the crossovers (:func:`loop_margins`).

    Returns
    -------
    Margins

    Raises
    ------
    DesignError
        The two sampling periods differ (relative 1e-9), or ``controller`` is no design.
    ModelError
        A loop given whole that is not SISO, continuous-time or with no numeric ``dt``.
    """
    if controller is None:
        num, den, Ts = _loop_of(plant)
        return loop_margins(num, den, Ts, n_grid=n_grid)
    controller = _controller(controller)
    from eapopt.models.polynomial import as_model

    plant = as_model(plant, controller.Ts)  # a python-control system (a continuous one: ZOH at the controller's Ts)
    Ts = _common_ts(plant, controller)
    num, den = loop_num_den(plant, controller)
    return loop_margins(num, den, Ts, n_grid=n_grid)


def _loop_of(L) -> tuple[np.ndarray, np.ndarray, float]:
    """The polynomials and Ts of a loop given whole (a python-control system or a ``tf_num_den`` object)."""
    if hasattr(L, "tf_num_den") and hasattr(L, "Ts"):
        num, den = L.tf_num_den()
        return np.asarray(num, dtype=float), np.asarray(den, dtype=float), float(L.Ts)
    import control as ct

    if not isinstance(L, ct.TransferFunction):
        if isinstance(L, ct.InputOutputSystem):
            L = ct.tf(L)
        else:
            raise ModelError(f"margins: a loop given alone must be a python-control system or have tf_num_den() "
                             f"and Ts, got {type(L).__name__}")
    if L.ninputs != 1 or L.noutputs != 1:
        raise ModelError(f"margins: the loop must be SISO, got {L.noutputs}x{L.ninputs}")
    dt = L.dt
    if dt is None or dt is True or isinstance(dt, bool) or not dt > 0:
        raise ModelError(f"margins: the loop must be discrete-time with a numeric dt, got dt={dt!r}")
    return np.asarray(L.num[0][0], dtype=float), np.asarray(L.den[0][0], dtype=float), float(dt)
