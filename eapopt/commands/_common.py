"""Shared argument handling of the subcommands: models, scenarios, tables."""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

from ..errors import EapoptError
from ..models import PolynomialModel, load_model, paper_eq2_model, paper_model

#: Model names accepted wherever a model file is.
NAMED_MODELS = {"paper-eq3": paper_model, "paper-eq2": paper_eq2_model}


def model_arg(value: str | None) -> PolynomialModel:
    """``--model``: a model JSON path or a name (default: the paper's eq. (3))."""
    if value is None:
        return paper_model()
    if value in NAMED_MODELS:
        return NAMED_MODELS[value]()
    return load_model(value)


def problem_scenarios(problem_path: str | None, names: Sequence[str] | None = None):
    """Scenarios of a problem file (default ``problems/paper.toml``), optionally selected."""
    from ..problems import default_problem_path, load_problem

    prob = load_problem(problem_path or default_problem_path("paper"))
    scen = tuple(prob.scenarios)
    if names:
        known = {s.name: s for s in scen}
        missing = [n for n in names if n not in known]
        if missing:
            raise EapoptError(
                f"unknown scenario(s) {', '.join(missing)} (the problem has: {', '.join(known)})"
            )
        scen = tuple(known[n] for n in names)
    return prob, scen


def fmt(v: Any, digits: int = 4) -> str:
    """A table cell: floats with ``digits`` significant digits, inf/nan spelled out."""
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
    """A plain aligned text table."""
    cells = [[str(h) for h in header]] + [[fmt(c) for c in r] for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in cells]
    lines.insert(1, "  ".join("-" * x for x in w))
    return "\n".join(lines)
