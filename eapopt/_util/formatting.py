"""Number and table formatting shared by summaries, reports and the CLI.

One place for how eapopt prints a number: :func:`fmt` (a table cell), :func:`table` (an
aligned plain-text table), :func:`fmt_complex` (a pole or zero) and :func:`md_cell`
(a Markdown table cell).  Library modules and the CLI both use these; nothing here
knows about units or the paper.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

__all__ = ["fmt", "table", "fmt_complex", "md_cell"]


def fmt(v: Any, digits: int = 4) -> str:
    """A table cell: floats with ``digits`` significant digits, inf/nan spelled out.

    Booleans print as ``yes``/``no``; anything that is not a number prints as ``str(v)``.
    """
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and math.isnan(v):
            return "nan"
        if isinstance(v, float) and math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.{digits}g}"
    return str(v)


def table(rows: Iterable[Sequence[Any]], header: Sequence[str]) -> str:
    """A plain aligned text table: a header, a rule, then one line per row (cells by :func:`fmt`)."""
    cells = [[str(h) for h in header]] + [[fmt(c) for c in r] for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in cells]
    lines.insert(1, "  ".join("-" * x for x in w))
    return "\n".join(lines)


def fmt_complex(z: complex, digits: int) -> str:
    """A complex number with ``digits`` significant digits; a real one without ``+0j``."""
    z = complex(z)
    if abs(z.imag) < 1e-12:
        return f"{z.real:.{digits}g}"
    return f"{z.real:.{digits}g}{z.imag:+.{digits}g}j"


def md_cell(text: Any) -> str:
    """Text for a Markdown table cell: the column separator ``|`` escaped."""
    return str(text).replace("|", "\\|")
