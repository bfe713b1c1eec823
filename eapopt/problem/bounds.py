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

__all__ = ["GAINS", "OPTIONAL_BOUNDS", "Bounds", "default_bounds", "plant_peak_gain"]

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


#: Loop gain at the plant's peak gain that bounds Kp, and the other scale factors of
#: :func:`default_bounds` (documented in docs/problem-file.md, "[bounds]").
BOUND_LOOP_GAIN = 10.0
BOUND_TI_SAMPLES = 10.0
BOUND_TD_SAMPLES = 1.0
BOUND_KA_TS = 4.0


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


def default_bounds(model: PolynomialModel, u_min: float = -math.inf, u_max: float = math.inf) -> "Bounds":
    """Decision-variable bounds scaled to the plant, for a problem without (some of) [bounds].

    With ``K`` the plant's peak gain ``max |G|`` over frequency (output per input unit, the
    gain that limits how much proportional gain any loop takes) and ``Ts`` its sampling period:

    * ``Kp`` in ``[0, 10 / K]``: a loop gain of at most 10 where the plant is largest;
    * ``Ki`` in ``[0, Kp_max / (10 Ts)]``: integral times down to 10 samples at the largest Kp;
    * ``Kd`` in ``[0, Kp_max Ts]``: eq. (4)'s derivative gain ``2 Kd / Ts`` at the sample rate
      up to twice the largest Kp;
    * ``Ka`` in ``[0, 4 / Ts]``: back-calculation up to ``Ka Ts = 4``.

    For the paper's plant (K = 0.644 mm/V at Nyquist, Ts = 4 ms) this gives Kp 15.5, Ki 388,
    Kd 0.062 and Ka 1000, the magnitudes of ``problems/paper.toml``'s own bounds.  The drive
    range enters only through a plant whose gain is not finite (an integrator has an infinite
    peak gain at DC): then ``K`` is taken as the gain that turns the drive's half range into
    one output unit per second of integration, ``(u_max - u_min) / 2 * Ts`` per sample.

    Raises
    ------
    ProblemError
        The plant has no gain at all (B = 0).
    """
    K = plant_peak_gain(model)
    if not (math.isfinite(K) and K > 0):
        half = (u_max - u_min) / 2 if math.isfinite(u_max - u_min) else 1.0
        K = half * model.Ts if half > 0 else math.nan
    if not (math.isfinite(K) and K > 0):
        raise ProblemError("the plant has no gain (its numerator is zero): no bounds can be scaled to it")
    kp = BOUND_LOOP_GAIN / K
    return Bounds(Kp=(0.0, _round_up(kp)), Ki=(0.0, _round_up(kp / (BOUND_TI_SAMPLES * model.Ts))),
                  Kd=(0.0, _round_up(kp * BOUND_TD_SAMPLES * model.Ts)), Ka=(0.0, _round_up(BOUND_KA_TS / model.Ts)))


def _round_up(x: float) -> float:
    """``x`` rounded up to two significant digits (bounds a person reads)."""
    if x <= 0 or not math.isfinite(x):
        return x
    e = math.floor(math.log10(x)) - 1
    return math.ceil(x / 10**e - 1e-9) * 10**e if e < 0 else float(math.ceil(x / 10**e - 1e-9) * 10**e)
