"""One check for every "a number in this range, or refuse" of the package and the CLI.

A :class:`NumberRange` states the numbers an argument accepts: whole or real, a lower and an
upper limit (each open or closed).  Every real number must also be finite and no larger in
magnitude than :data:`eapopt._util.double_range.MAX_COEFFICIENT` (1e150: a value whose square
a double still holds, so that nothing computed from it overflows); every whole number must fit
in 64 bits.  :func:`checked_number` refuses anything else with one line naming the argument, the
range and the value, raising the caller's error type; the command line uses the same ranges as
argparse types (``eapopt.commands._numbers``), so that a bad option is refused before any work.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from eapopt._util.double_range import MAX_COEFFICIENT

__all__ = ["NumberRange", "checked_number", "MAX_WHOLE", "SEED_RANGE"]

#: The largest whole number an argument may be (it fits in a signed 64-bit integer).
MAX_WHOLE = 2 ** 63 - 1


@dataclass(frozen=True)
class NumberRange:
    """The numbers an argument accepts.

    Attributes
    ----------
    low, high : float or None
        The limits (None: -1e150 and 1e150 for a real number, the 64-bit range for a whole one).
    low_open, high_open : bool
        Whether the limit itself is excluded (``> low`` instead of ``>= low``).
    integer : bool
        Whole numbers only.
    """

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    @property
    def lowest(self) -> float:
        """The lower limit in force (the default one when ``low`` is None)."""
        if self.low is not None:
            return self.low
        return -MAX_WHOLE - 1 if self.integer else -MAX_COEFFICIENT

    @property
    def highest(self) -> float:
        """The upper limit in force (the default one when ``high`` is None)."""
        if self.high is not None:
            return self.high
        return MAX_WHOLE if self.integer else MAX_COEFFICIENT

    def contains(self, value) -> bool:
        """Whether ``value`` (a number) is in the range."""
        if isinstance(value, bool) or type(value).__name__ == "bool_":
            return False
        if not isinstance(value, numbers.Integral if self.integer else numbers.Real):
            return False
        v = value if self.integer else float(value)
        if not self.integer and not math.isfinite(v):
            return False
        lo, hi = self.lowest, self.highest
        above = v > lo if self.low_open else v >= lo
        below = v < hi if self.high_open else v <= hi
        return bool(above and below)

    def describe(self) -> str:
        """The range in words: ``"a whole number >= 1"``, ``"a number in (0, 1)"``."""
        kind = "a whole number" if self.integer else "a finite number"

        def fmt(v):
            return f"{v:d}" if self.integer else f"{v:g}"

        if self.low is not None and self.high is not None:
            return (f"{kind} in {'(' if self.low_open else '['}{fmt(self.low)}, {fmt(self.high)}"
                    f"{')' if self.high_open else ']'}")
        if self.low is not None:
            return f"{kind} {'>' if self.low_open else '>='} {fmt(self.low)}"
        if self.high is not None:
            return f"{kind} {'<' if self.high_open else '<='} {fmt(self.high)}"
        return kind + ("" if self.integer else f" of magnitude <= {MAX_COEFFICIENT:.0e}")

    def refusal(self, shown: str, value=None) -> str:
        """The message tail for a refused value: what the range is, and why a huge value is beyond it."""
        why = ""
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            if self.integer and self.high is None and value > MAX_WHOLE:
                why = " (at most 2^63 - 1)"
            elif not self.integer and self.high is None and abs(value) > MAX_COEFFICIENT:
                why = f" (at most {MAX_COEFFICIENT:.0e} in magnitude: its square must fit in a double)"
        return f"must be {self.describe()}{why}, got {shown}"

    def parse(self, text: str):
        """The number written in ``text`` (``int`` for a whole-number range), or None if it is none."""
        try:
            return int(text, 10) if self.integer else float(text)
        except (TypeError, ValueError):
            return None


#: The seeds numpy's generators take without folding them (0 .. 2^32 - 1).
SEED_RANGE = NumberRange(0, 2 ** 32 - 1, integer=True)


def checked_number(value, what: str, error: type[Exception], valid: NumberRange, *, allow_none: bool = False):
    """``value`` as an ``int`` or ``float`` in the range ``valid``, else ``error`` in one line.

    Parameters
    ----------
    value : number or None
        The value given.
    what : str
        Its name in the message (``"n_starts"``, ``"--duration"``).
    error : exception type
        What to raise (``TuningError``, ``OutputError``, ...).
    valid : NumberRange
        The numbers accepted.
    allow_none : bool
        Return None for None instead of refusing it.

    Returns
    -------
    int, float or None

    Raises
    ------
    error
        ``value`` is not a number, not finite, or outside ``valid``.
    """
    if value is None and allow_none:
        return None
    if not valid.contains(value):
        shown = f"{value:g}" if isinstance(value, float) else repr(value)
        raise error(f"{what} {valid.refusal(shown, value)}")
    return int(value) if valid.integer else float(value)
