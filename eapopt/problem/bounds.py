"""Decision-variable bounds of a tuning: :class:`Bounds` and :func:`default_bounds`.

A problem file's ``[bounds]`` (``docs/problem-file.md``) gives ranges ``[lo, hi]`` of the PID +
anti-windup gains and, optionally, of the derivative filter and set-point weights; a gain it
leaves out gets :func:`default_bounds`, scaled to the plant (its peak gain and Ts).  Kept apart
from :mod:`eapopt.problem.problem_file` (which re-exports every name here) so that each module holds one
concept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from eapopt.errors import ProblemError
from eapopt.models.polynomial import PolynomialModel

__all__ = ["GAINS", "OPTIONAL_BOUNDS", "Bounds", "CrossoverReach", "crossover_reach", "default_bounds",
           "derived_filter_range", "plant_peak_gain", "supported_band_hz", "FILTER_MAX_SAMPLES"]

#: The gains every tuning decides; [bounds] may omit any (then :func:`default_bounds` gives it).
GAINS = ("Kp", "Ki", "Kd", "Ka")
#: Optional decision variables: derivative filter (s) and set-point weights (fixed unless bounded).
OPTIONAL_BOUNDS = ("Tf", "b", "c")


@dataclass(frozen=True)
class Bounds:
    """Decision-variable bounds ``(lo, hi)`` of the PID + anti-windup gains, and optionally
    of the derivative filter ``Tf`` (s) and the set-point weights ``b``, ``c`` (None: fixed
    at the ``[controller]`` value)."""

    Kp: tuple[float, float]
    Ki: tuple[float, float]
    Kd: tuple[float, float]
    Ka: tuple[float, float]
    Tf: tuple[float, float] | None = None
    b: tuple[float, float] | None = None
    c: tuple[float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) for k, v in self.__dict__.items() if v is not None}

    def as_dict(self) -> dict[str, tuple[float, float]]:
        return {k: v for k, v in self.__dict__.items() if v is not None}


#: Loop gain at the crossover reach that bounds Kp, and the other scale factors of
#: :func:`default_bounds` (documented in docs/problem-file.md, "[bounds]").
BOUND_LOOP_GAIN = 10.0
#: The loop gain at the reach when the plant's lag passes 240 deg inside the band: the loop
#: must cross over below the reach, and ``|C| >= Re C = Kp - Ki Ts / 2`` there, so a larger
#: Kp only pushes the crossover where no PID has 30 deg of margin.
BOUND_LOOP_GAIN_BARRIER = 2.0
BOUND_TI_SAMPLES = 10.0
BOUND_TD_SAMPLES = 1.0
BOUND_KA_TS = 4.0
#: The most phase lag (deg) a PID loop can cross over at: 180 deg, plus the 90 deg of lead an
#: ideal derivative gives at most, less a 30 deg margin.
CROSSOVER_LAG_DEG = 240.0


@dataclass(frozen=True)
class CrossoverReach:
    """How high a PID loop on the plant can cross over, and the plant's gain there.

    Attributes
    ----------
    f_hz : float
        The crossover reach: the frequency up to ``f_top_hz`` at which the plant's phase lag
        first exceeds :data:`CROSSOVER_LAG_DEG` (``f_top_hz`` if it never does).
    gain : float
        ``|G|`` at ``f_hz`` (output per input unit): a proportional crossover at the reach
        needs the gain ``1 / gain``.
    f_top_hz : float
        The band searched: Nyquist, or the top of the band the identification data support.
    """

    f_hz: float
    gain: float
    f_top_hz: float


def crossover_reach(model: PolynomialModel, band_hz: float | None = None, n: int = 4000) -> CrossoverReach:
    """The band a PID loop on ``model`` can cross over in (:class:`CrossoverReach`).

    The phase lag is measured from the plant's phase at DC: its sign is no lag, each
    integrator (pole at ``z = 1``) is ``90 deg``.  The phase is unwrapped on a log grid up to
    ``f_top`` (Nyquist, or ``band_hz`` when the model's data support only that band) from a
    hundredth of the plant's lowest corner frequency (or ``1e-5 f_top`` when that is lower),
    where the lag of everything but the integrators is below a degree a pole, so the lag a
    slow plant accumulates below ``1e-5 f_top`` counts.  A plant with a zero at ``z = 1`` no integrator cancels is measured from
    the grid's first point.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    band_hz : float, optional
        The top of the band the identification data support (None: up to Nyquist).
    n : int
        Grid points.
    """
    import numpy as np

    nyq = 0.5 / model.Ts
    top = nyq if band_hz is None or not (0 < band_hz < nyq) else float(band_hz)
    poles, zeros = model.poles(), model.zeros()
    m, m_zero = model.unit_roots()
    rest = [np.delete(r, np.argsort(np.abs(r - 1.0))[:k]) for r, k in ((poles, m), (zeros, m_zero))]
    with np.errstate(divide="ignore"):
        corners = np.abs(np.log(np.concatenate([r[r != 0] for r in rest])))
    corners = corners[corners > 0]
    lo = min(1e-5 * top, 1e-2 * float(np.min(corners, initial=math.inf)) / (2 * math.pi * model.Ts))
    decades = math.log10(top / lo)
    f = np.logspace(math.log10(lo), math.log10(top * (1 - 1e-9)), max(n, int(n * decades / 5)))
    with np.errstate(all="ignore"):
        g = model.frequency_response(f)
    ok = np.isfinite(g) & (np.abs(g) > 0)
    if not np.any(ok):
        return CrossoverReach(math.nan, math.nan, top)
    f, g = f[ok], g[ok]
    phase = np.unwrap(np.angle(g))
    if m_zero == 0:
        dc = -0.5 * math.pi * m + math.pi * float(np.real(g[0] * 1j**m) < 0)
        phase = phase + 2 * math.pi * round((dc - phase[0]) / (2 * math.pi))
    else:
        dc = phase[0]
    lag = np.degrees(dc - phase) + 90.0 * m
    beyond = np.nonzero(lag > CROSSOVER_LAG_DEG)[0]
    i = int(beyond[0]) - 1 if beyond.size else f.size - 1
    i = max(i, 0)
    return CrossoverReach(float(f[i]), float(np.abs(g[i])), top)


def default_bounds(model: PolynomialModel, u_min: float = -math.inf, u_max: float = math.inf, *,
                   band_hz: float | None = None) -> "Bounds":
    """Decision-variable bounds scaled to what a loop on the plant can do, for a problem
    without (some of) [bounds].

    With ``f_x`` the crossover reach (:func:`crossover_reach`: up to Nyquist or the band the
    data support, the frequency where the plant's phase lag first leaves a PID loop less than
    30 deg of margin), ``K = |G(f_x)|`` and ``Ts`` the sampling period:

    * ``Kp`` in ``[0, 2 / K]`` when the lag passes 240 deg inside the band (the loop must cross
      over below ``f_x``, where ``|C| >= Kp - Ki Ts / 2``: more Kp only moves the crossover
      past the reach); ``[0, 10 / K]`` when it never does (the loop gain may stay above 1 up
      to the band's top);
    * ``Ki`` in ``[0, Kp_max / (10 Ts)]``: integral times down to 10 samples at the largest Kp;
    * ``Kd`` in ``[0, Kp_max Ts max(1, 1 / (2 tan(pi f_x Ts)))]``: eq. (4)'s derivative alone
      reaches the largest Kp at the sample rate, and at ``f_x``;
    * ``Ka`` in ``[0, 4 / Ts]``: back-calculation up to ``Ka Ts = 4``.

    A resonant plant's crossover is therefore not capped below its resonance: above it the
    gain falls and the bounds grow with what a crossover there needs.  The drive range is
    not used (a bound is on the gains, whatever the drive); it is accepted for the callers.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    u_min, u_max : float
        The drive limits (not used by the scale; kept for the callers).
    band_hz : float, optional
        The top of the band the identification data support (None: Nyquist).

    Raises
    ------
    ProblemError
        The plant has no gain at all (B = 0).
    """
    del u_min, u_max
    reach = crossover_reach(model, band_hz)
    K = reach.gain
    if not (math.isfinite(K) and K > 0):
        raise ProblemError("the plant has no gain (its numerator is zero): no bounds can be scaled to it")
    kp = (BOUND_LOOP_GAIN_BARRIER if reach.f_hz < reach.f_top_hz * (1 - 1e-6) else BOUND_LOOP_GAIN) / K
    td = BOUND_TD_SAMPLES * max(1.0, 1.0 / (2.0 * math.tan(math.pi * min(reach.f_hz * model.Ts, 0.4999))))
    return Bounds(Kp=(0.0, _round_up(kp)), Ki=(0.0, _round_up(kp / (BOUND_TI_SAMPLES * model.Ts))),
                  Kd=(0.0, _round_up(kp * td * model.Ts)), Ka=(0.0, _round_up(BOUND_KA_TS / model.Ts)))


#: The derived derivative-filter range reaches at least this many sampling periods
#: (:func:`derived_filter_range`; also what ``eapopt problem new`` writes).
FILTER_MAX_SAMPLES = 10.0


def derived_filter_range(model: PolynomialModel, band_hz: float | None = None) -> tuple[float, float]:
    """The range of the derivative filter ``Tf`` (s) the PIDF structure tunes when a problem
    states no filter: ``[0, max(10 Ts, 1 / (2 pi f_x))]``, rounded up to two digits.

    The filtered derivative ``Kd s / (Tf s + 1)`` (bilinear, pole at
    ``(2 Tf - Ts) / (2 Tf + Ts)``) spans, from ``Tf = 0`` (eq. (4), pole at z = -1) through
    ``Tf = Ts / 2`` (pole at 0), corners ``1 / (2 pi Tf)`` from above Nyquist down to
    ``f_N / (10 pi)`` at ``10 Ts``, and down to the crossover reach ``f_x``
    (:func:`crossover_reach`) on a plant whose reach lies lower still.  A corner below every
    crossover a PID loop on the plant can reach filters the derivative's lead away where it
    acts (the loop becomes a PI with a lag), so the range stops there.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    band_hz : float, optional
        The top of the band the identification data support (None: Nyquist).

    Returns
    -------
    (float, float)
        ``(0, Tf_max)`` in seconds.
    """
    reach = crossover_reach(model, band_hz)
    top = FILTER_MAX_SAMPLES * model.Ts
    if math.isfinite(reach.f_hz) and reach.f_hz > 0:
        top = max(top, 1.0 / (2.0 * math.pi * reach.f_hz))
    return (0.0, _round_up(top))


def supported_band_hz(path) -> float | None:
    """The top of the band a fitted model's data support (Hz), from its model JSON's
    ``excitation`` record (``eapopt fit --out``): the excited band's top, or Nyquist when the
    data excite past half of it; None when the file records none (or cannot be read).

    Parameters
    ----------
    path : str or path-like
        A model JSON file.
    """
    import json

    try:
        ex = json.loads(open(path, encoding="utf-8").read()).get("excitation")
        lo, hi, nyq = float(ex["f_lo_hz"]), float(ex["f_hi_hz"]), float(ex["nyquist_hz"])
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None
    if not (math.isfinite(hi) and hi > 0 and math.isfinite(nyq) and nyq > 0):
        return None
    from eapopt.identification.excitation import supported_band

    return supported_band(lo, hi, nyq)[1]


def plant_peak_gain(model: PolynomialModel, n: int = 2000) -> float:
    """``max |G(e^{jw})|`` over a log grid from 1e-5 Nyquist to Nyquist (and DC): a scale, not a
    margin; inf for an integrating plant (poles at z = 1), whose gain at DC is."""
    import numpy as np

    if model.integrators():
        return math.inf

    nyq = 0.5 / model.Ts
    f = np.r_[0.0, np.logspace(math.log10(1e-5 * nyq), math.log10(nyq), n)]
    with np.errstate(all="ignore"):
        g = np.abs(model.frequency_response(f))
    g = g[np.isfinite(g)]
    return float(np.max(g)) if g.size else math.nan


def _round_up(x: float) -> float:
    """``x`` rounded up to two significant digits (bounds a person reads)."""
    if x <= 0 or not math.isfinite(x):
        return x
    e = math.floor(math.log10(x)) - 1
    return float(f"{math.ceil(x / 10**e - 1e-9)}e{e}")  # parsed from decimal: 1.4, not 1.4000000000000001
