"""The largest coefficient a model or a controller may have: one whose square a double still holds.

A loop multiplies the controller's and the plant's coefficients by each other and by the
signals, and the margins and noise gains square them (``|C|^2``, ``|L|^2``).  A coefficient
above :data:`MAX_COEFFICIENT` (1e150) overflows there, and every number computed from it (a
phase margin of inf at nan Hz, an Ms of 1e-298) is meaningless; such values are refused where a
model or a design is built, in one line.
"""

from __future__ import annotations

import math
from typing import Iterable

__all__ = ["MAX_COEFFICIENT", "check_coefficients"]

#: The largest magnitude of a model or controller coefficient (its square is below 1.8e308).
MAX_COEFFICIENT = 1e150


def check_coefficients(items: Iterable[tuple[str, float]], error: type[Exception], what: str) -> None:
    """Refuse any coefficient above :data:`MAX_COEFFICIENT` in magnitude (or not finite).

    Parameters
    ----------
    items : iterable of (name, value)
        The coefficients, named for the message (``"Kp"``, ``"B[1]"``).
    error : exception type
        What to raise (``DesignError`` for a PID, ``ModelError`` for a model).
    what : str
        Whose coefficients they are (``"PID"``, ``"polynomial B"``).

    Raises
    ------
    error
        The first coefficient out of range, with its value.
    """
    for name, value in items:
        v = float(value)
        if not (math.isfinite(v) and abs(v) <= MAX_COEFFICIENT):
            raise error(f"{what} coefficient {name} = {v:.3g} is beyond {MAX_COEFFICIENT:.0e}: its square "
                        f"overflows a double, so neither the margins nor the loop can be computed")
