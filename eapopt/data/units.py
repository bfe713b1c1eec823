"""Units of the input and output signals: parsed from files and options, printed beside numbers.

eapopt computes in the data's own units.  Time is always seconds at the interfaces; the
input ``u`` and the output ``y`` carry whatever unit the data says (``V``, ``um``, ``mm``,
``N``, ...).  A unit is a short string; the empty string means *not stated*: data without
unit information has generic units, and nothing prints a unit for it (``DC gain: 2.3``,
axis ``output y``) rather than guessing one.  Derived units (a plant gain ``um/V``, a
controller gain ``V/um``, a control effort ``V s``) are built here, and are empty whenever
one of their parts is.  ``docs/glossary.md`` ("Units") states the rule.
"""

from __future__ import annotations

import re
from typing import Sequence

from eapopt.errors import DataError

__all__ = ["UNKNOWN", "TIME_SCALE", "is_unit", "parse_units", "split_unit", "label", "ratio", "times",
           "per_second", "suffix", "controller_gain_units", "metric_units", "design_units", "gains_text",
           "units_dict", "units_from"]

#: The unit of a signal whose unit is not stated.
UNKNOWN = ""

#: Time units a time column may be given in, and their factor to seconds.
TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "min": 60.0}

# Units recognised at the end of a column name (``position_um``, ``voltage [V]``): a known
# SI symbol with an optional prefix, so that ``dc_gain`` or ``y_ref`` are not read as units.
_PREFIX = "(?:[pnuµmcdkMG])?"
_BASE = "(?:V|A|W|m|g|N|Pa|s|Hz|rad|deg|K|C|bar|F|Ohm|T)"
_UNIT_RE = re.compile(rf"^{_PREFIX}{_BASE}(?:[/*]{_PREFIX}{_BASE}(?:\^?-?\d)?)?$|^(?:%|min|rpm|counts|cts|ppm|degC|degF|°C|°F)$")
_SUFFIX_RE = re.compile(r"^(?P<name>.*?)(?:\s*[\[(](?P<b>[^\])]+)[\])]|_(?P<u>[^_\s]+))\s*$")
_VALID = re.compile(r"^[^\s,/][^\s,]*$")


def is_unit(text: str) -> bool:
    """True when ``text`` is a unit eapopt recognises at the end of a column name."""
    return bool(_UNIT_RE.match(text))


def split_unit(column: str) -> tuple[str, str]:
    """``(name, unit)`` of a column header: ``position_um`` -> ``("position", "um")``.

    Also ``voltage [V]`` and ``y (mm)``.  A suffix that is not a recognised unit is part of
    the name (``dc_gain`` -> ``("dc_gain", "")``).
    """
    m = _SUFFIX_RE.match(column.strip())
    if m:
        unit = (m.group("b") or m.group("u") or "").strip()
        if unit and m.group("name") and is_unit(unit):
            return m.group("name"), unit
    return column.strip(), UNKNOWN


def parse_units(text: str) -> tuple[str, str]:
    """``--units U,Y`` -> ``(input unit, output unit)``, e.g. ``"V,um"`` -> ``("V", "um")``.

    Raises
    ------
    DataError
        Not two comma-separated, non-empty units without spaces.
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 2 or not all(parts) or not all(_VALID.match(p) for p in parts):
        raise DataError(f"--units {text!r} is not U,Y (the input and output units, e.g. V,um)")
    return parts[0], parts[1]


def label(text: str, unit: str) -> str:
    """``"text (unit)"``, or ``text`` alone when the unit is not stated."""
    return f"{text} ({unit})" if unit else text


def suffix(unit: str) -> str:
    """``" unit"`` to print after a number, or ``""`` when the unit is not stated."""
    return f" {unit}" if unit else ""


def _wrap(u: str) -> str:
    return f"({u})" if any(c in u for c in "/ *") else u


def ratio(num: str, den: str) -> str:
    """``num/den`` (e.g. ``um/V``); empty when either is not stated."""
    if not num or not den:
        return UNKNOWN
    return f"{num}/{_wrap(den)}"


def times(a: str, b: str) -> str:
    """``a b`` (e.g. ``V s``); empty when either is not stated."""
    return f"{a} {b}" if a and b else UNKNOWN


def per_second(u: str) -> str:
    """``u/s``; empty when ``u`` is not stated."""
    return ratio(u, "s")


def controller_gain_units(u: str, y: str) -> dict[str, str]:
    """Units of Kp, Ki, Kd of a controller from output ``y`` to input ``u`` (``V/um``, ...)."""
    kp = ratio(u, y)
    return {"Kp": kp, "Ki": ratio(u, times(y, "s")) if kp else UNKNOWN,
            "Kd": ratio(times(u, "s"), y) if kp else UNKNOWN, "Ka": "1/s"}


def units_dict(u: str, y: str) -> dict[str, str]:
    """The ``units`` field of a model or design JSON: ``{"input": u, "output": y}``."""
    return {"input": u, "output": y}


def units_from(value, where: str = "units") -> tuple[str, str]:
    """``(input, output)`` from a JSON ``units`` field (a dict or a pair), or generic when None."""
    if value is None:
        return UNKNOWN, UNKNOWN
    if isinstance(value, dict):
        u, y = value.get("input", UNKNOWN), value.get("output", UNKNOWN)
    elif isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2:
        u, y = value
    else:
        raise DataError(f"{where}: units must be {{'input': U, 'output': Y}}, got {value!r}")
    if not (isinstance(u, str) and isinstance(y, str)):
        raise DataError(f"{where}: units must be strings, got {value!r}")
    return u, y


def metric_units(u: str, y: str) -> dict[str, str]:
    """Units of the step metrics (the keys of the design JSON's ``metrics``) for input ``u``,
    output ``y``: ``effort`` is in ``u s`` and ``peak_u`` in ``u`` (the keys name no unit; this
    table, the design JSON's ``units`` field, says what they are)."""
    return {"step": y, "overshoot_pct": "%", "settling_time_s": "s", "settling_time_5pct_s": "s",
            "rise_time_s": "s", "peak_time_s": "s", "effort": times(u, "s"), "peak_u": u,
            "time_saturated_s": "s", "iae": times(y, "s"), "ise": times(f"{y}^2", "s") if y else UNKNOWN,
            "itae": times(y, "s^2"), "tracking_rms": y, "peak_deviation": y}


def design_units(u: str, y: str) -> dict:
    """The ``units`` field of a design JSON: the plant's input/output units, the gains' and
    the metrics' units."""
    return {"input": u, "output": y, "gains": controller_gain_units(u, y), "metrics": metric_units(u, y)}


def gains_text(pid, units: tuple[str, str] = (UNKNOWN, UNKNOWN), digits: int = 6) -> str:
    """``Kp = 0.65 V/mm   Ki = 11.7 V/(mm s)   Kd = 3e-05 V s/mm   Ka = 50`` in the plant's units."""
    gu = controller_gain_units(*units)
    return "   ".join(f"{k} = {getattr(pid, k) + 0.0:.{digits}g}{suffix(gu[k]) if k != 'Ka' else ''}"
                      for k in ("Kp", "Ki", "Kd", "Ka"))
