"""Operating points: the pair ``(u0, y0)`` of absolute input and output levels a model or a design is about.

Models (:class:`eapopt.models.polynomial.PolynomialModel`) and designs (:class:`eapopt.loop.pid.PID`)
carry one as ``offsets``; their JSON writes it as ``{"input": u0, "output": y0}``.  This module only
reads and checks the pair; it is estimated by :mod:`eapopt.identification.operating_point`.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from eapopt.errors import DataError

__all__ = ["operating_pair", "offsets_dict", "NO_OFFSETS"]

#: The operating point of data about the origin.
NO_OFFSETS = (0.0, 0.0)


def operating_pair(value: Any, where: str = "offsets", error: type[Exception] = DataError) -> tuple[float, float]:
    """``(u0, y0)`` from a pair or a mapping ``{"input": u0, "output": y0}`` (None: ``(0, 0)``).

    Parameters
    ----------
    value : pair, mapping or None
        The operating point.
    where : str
        What is read, for the message.
    error : exception type
        Raised (with a one-line message) for anything but two finite numbers.

    Returns
    -------
    (float, float)
    """
    if value is None:
        return NO_OFFSETS
    try:
        if isinstance(value, Mapping):
            unknown = sorted(set(value) - {"input", "output"})
            if unknown:
                raise error(f"{where}: unknown key(s) {', '.join(map(str, unknown))}; use input and output")
            pair = (float(value.get("input", 0.0)), float(value.get("output", 0.0)))
        else:
            u0, y0 = value
            pair = (float(u0), float(y0))
    except (TypeError, ValueError):
        raise error(f"{where} must be two numbers (input, output), got {value!r}") from None
    if not all(math.isfinite(v) for v in pair):
        raise error(f"{where} must be finite, got {pair}")
    return pair


def offsets_dict(pair: tuple[float, float]) -> dict[str, float]:
    """``{"input": u0, "output": y0}`` (the JSON form)."""
    return {"input": float(pair[0]), "output": float(pair[1])}
