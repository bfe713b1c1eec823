"""Regenerate docs/api.md from the docstrings of eapopt's public names.

    python docs/make_api.py            # writes docs/api.md
"""

from __future__ import annotations

import inspect
import sys
from pathlib import Path


def render() -> str:
    import eapopt

    out = ["# API reference", "",
           "Generated from the numpydoc docstrings by `python docs/make_api.py`; the public names are",
           "those of `eapopt.__all__`.", ""]
    for name in eapopt.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(eapopt, name)
        try:
            sig = str(inspect.signature(obj)) if callable(obj) else ""
        except (TypeError, ValueError):
            sig = ""
        kind = "class" if inspect.isclass(obj) else "function"
        out += [f"## `{name}{sig}`", "", f"*{kind}*, from `{obj.__module__}`", ""]
        doc = inspect.getdoc(obj) or "(no docstring)"
        out += ["```text", doc, "```", ""]
    return "\n".join(out)


if __name__ == "__main__":
    target = Path(__file__).with_name("api.md")
    target.write_text(render(), encoding="utf-8")
    sys.stderr.write(f"wrote {target}\n")
