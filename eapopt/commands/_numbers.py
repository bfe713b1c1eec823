"""The argparse types of every numeric option: each states its range, checked while parsing.

``p.add_argument("--starts", type=whole(1))`` refuses ``--starts 0`` (or ``nan``, ``1e300``,
``2**64``) with one line, exit 2, before the command starts any work: the range is an
:class:`eapopt._util.numeric_range.NumberRange`, the one check of the package's number arguments.
"""

from __future__ import annotations

import argparse

from eapopt._util.numeric_range import SEED_RANGE, NumberRange

__all__ = ["NumberType", "ComplexType", "whole", "real", "positive", "fraction", "angle", "seed", "finite",
           "complex_number"]


class NumberType:
    """An argparse ``type`` that parses a number and refuses it outside :attr:`valid`.

    Attributes
    ----------
    valid : NumberRange
        The numbers the option accepts.
    """

    def __init__(self, valid: NumberRange):
        self.valid = valid
        self.__name__ = "whole number" if valid.integer else "number"  # argparse's "invalid <name> value"

    def __call__(self, text: str):
        v = self.valid.parse(text)
        if v is None or not self.valid.contains(v):
            raise argparse.ArgumentTypeError(self.valid.refusal(text, v))
        return v

    def __repr__(self) -> str:
        return f"NumberType({self.valid.describe()})"


def whole(low: int | None = None, high: int | None = None) -> NumberType:
    """A whole number in ``[low, high]`` (None: the 64-bit limit)."""
    return NumberType(NumberRange(low, high, integer=True))


def real(low: float | None = None, high: float | None = None, *, low_open: bool = False,
         high_open: bool = False) -> NumberType:
    """A finite real number in the range given (None: +-1e150)."""
    return NumberType(NumberRange(low, high, low_open, high_open))


def positive() -> NumberType:
    """A finite number > 0 (a duration, a period, a frequency, an amplitude)."""
    return real(0.0, low_open=True)


def fraction() -> NumberType:
    """A number in (0, 1) (a settling band, a split)."""
    return real(0.0, 1.0, low_open=True, high_open=True)


def angle() -> NumberType:
    """A phase margin in degrees, in (0, 180)."""
    return real(0.0, 180.0, low_open=True, high_open=True)


def seed() -> NumberType:
    """A seed numpy takes as it is: 0 .. 2^32 - 1."""
    return NumberType(SEED_RANGE)


def finite() -> NumberType:
    """Any finite number of magnitude <= 1e150 (a level, a limit, a step that may be negative)."""
    return real()


class ComplexType:
    """An argparse ``type`` for a complex number (``0.99+0.0997j``) whose parts are finite and <= 1e150."""

    __name__ = "complex"

    def __call__(self, text: str) -> complex:
        try:
            z = complex(text)
        except ValueError:
            z = None
        part = NumberRange()
        if z is None or not (part.contains(z.real) and part.contains(z.imag)):
            raise argparse.ArgumentTypeError(f"must be a complex number with finite parts (such as 0.99+0.1j), "
                                             f"got {text}")
        return z


def complex_number() -> ComplexType:
    """A complex number with finite parts of magnitude <= 1e150."""
    return ComplexType()
