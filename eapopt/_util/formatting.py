"""Number and table formatting shared by summaries, reports and the CLI.

One place for how eapopt prints a number: :func:`fmt` (a table cell), :func:`table` (an
aligned plain-text table), :func:`fmt_complex` (a pole or zero), :func:`md_cell`
(a Markdown table cell) and :func:`html_table` / :func:`html_figure` (the notebooks' rich
output, ``_repr_html_``).  Library modules and the CLI both use these; nothing here
knows about units or the paper.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

__all__ = ["fmt", "table", "fmt_complex", "md_cell", "html_table", "html_figure", "html_block"]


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


def html_table(rows: Iterable[Sequence[Any]], header: Sequence[str], caption: str = "") -> str:
    """An HTML table (cells by :func:`fmt`, escaped), for a notebook's rich output."""
    from html import escape

    head = "".join(f"<th>{escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{escape(fmt(c))}</td>" for c in r) + "</tr>" for r in rows)
    cap = f"<caption style='text-align:left'>{escape(caption)}</caption>" if caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def html_figure(fig) -> str:
    """A matplotlib figure as an inline PNG ``<img>`` (the figure is closed)."""
    import base64
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return f'<img src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode("ascii")}"/>'


def html_block(title: str, lines: Sequence[str] = (), parts: Sequence[str] = ()) -> str:
    """A titled block: ``title`` in bold, ``lines`` as escaped text lines, then the HTML ``parts``."""
    from html import escape

    text = "".join(f"<div>{escape(x)}</div>" for x in lines)
    return f"<div><b>{escape(title)}</b>{text}{''.join(parts)}</div>"
