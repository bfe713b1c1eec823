"""The back-calculation gain of a design whose method gives none.

The pole-cancellation and convex designs are linear: they set ``Kp``, ``Ki`` and ``Kd``, not the
anti-windup gain ``Ka`` of eq. (4), which acts only in saturation.  Every place that needs a
``Ka`` for such a design (``eapopt design``, the paper row and the starts of ``eapopt tune``)
takes it from :func:`design_ka`: the one the user names, else ``Ki / Kp``, a tracking time equal
to the integral time ``Ti = Kp / Ki`` (Astrom & Hagglund's rule of thumb).
"""

from __future__ import annotations

import math
from typing import Sequence

__all__ = ["design_ka"]


def design_ka(Kp: float, Ki: float, named: float | None = None,
              bounds: Sequence[float] = (0.0, math.inf)) -> float:
    """``named`` when given, else ``Ki / Kp`` (the lower bound without integral or proportional
    action, or when their signs differ), clipped into ``bounds``.

    Parameters
    ----------
    Kp, Ki : float
        The design's proportional and integral gains.
    named : float, optional
        The gain the user names (a problem's ``[design] Ka``, ``eapopt design --ka``).
    bounds : (float, float), optional
        The Ka range (a problem's ``[bounds] Ka``).
    """
    lo, hi = float(bounds[0]), float(bounds[1])
    ka = named if named is not None else (Ki / Kp if Kp * Ki > 0 else lo)
    return float(min(max(ka, lo), hi))
