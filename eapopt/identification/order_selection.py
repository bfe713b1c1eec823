"""Order selection: fit a grid of structures/orders and rank them.

``select_order(data, validation=..., grid=...)`` fits every entry of the grid with
:func:`~eapopt.identification.fit`, and ranks by mean validation simulation fit (when validation
data is given) and by the information criteria (AIC, AICc, BIC, FPE).  Progress
goes to stderr (or to a callable).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..errors import EapoptError
from .fitting import fit
from .orders import parse_orders

__all__ = ["OrderSelection", "OrderRow", "select_order", "default_grid"]


@dataclass(frozen=True)
class OrderRow:
    """One (structure, orders) of the sweep: its criteria and fits, or the error that stopped it."""

    structure: str
    orders: tuple[int, ...]
    n_parameters: int
    loss: float
    aic: float
    aicc: float
    bic: float
    fpe: float
    fit_percent: float
    validation_fit: float
    step_fit: float
    residuals_pass: bool
    starts_disagree: bool
    time_s: float
    error: str = ""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["orders"] = list(self.orders)
        return d


@dataclass(frozen=True)
class OrderSelection:
    """Outcome of :func:`select_order`: the rows in ranking order, the best, the best by each criterion."""

    rows: tuple[OrderRow, ...]
    ranking: str
    best: OrderRow | None
    by_criterion: dict

    def to_dict(self) -> dict:
        return {"rows": [r.to_dict() for r in self.rows], "ranking": self.ranking,
                "best": None if self.best is None else self.best.to_dict(),
                "by_criterion": {k: (None if v is None else v.to_dict()) for k, v in self.by_criterion.items()}}

    def table(self) -> str:
        hdr = (f"{'structure':<7s} {'orders':<16s} {'np':>3s} {'loss':>11s} {'AIC':>10s} {'BIC':>10s} "
               f"{'fit%':>7s} {'val%':>7s} {'step%':>7s} {'resid':>5s}")
        lines = [hdr]
        for r in self.rows:
            if r.error:
                lines.append(f"{r.structure:<7s} {str(r.orders):<16s}  error: {r.error}")
                continue
            lines.append(
                f"{r.structure:<7s} {str(r.orders):<16s} {r.n_parameters:>3d} {r.loss:>11.5g} {r.aic:>10.1f} "
                f"{r.bic:>10.1f} {r.fit_percent:>7.2f} {_f(r.validation_fit)} {_f(r.step_fit)} "
                f"{'pass' if r.residuals_pass else 'FAIL':>5s}")
        lines.append(f"ranked by {self.ranking}")
        for k, v in self.by_criterion.items():
            if v is not None:
                lines.append(f"  best by {k}: {v.structure} {v.orders}")
        return "\n".join(lines)


def _f(v: float) -> str:
    return f"{v:>7.2f}" if np.isfinite(v) else f"{'-':>7s}"


def default_grid(structures: Sequence[str] = ("arx", "armax", "oe", "bj"), max_order: int = 4,
                 nk: Sequence[int] = (0, 1)) -> list[tuple[str, tuple[int, ...]]]:
    """Equal-order grid: n = 1..max_order for every structure and delay."""
    out = []
    for s in structures:
        for n in range(1, max_order + 1):
            for k in nk:
                if s == "ar":
                    out.append((s, (n,)))
                elif s == "arx":
                    out.append((s, (n, n, k)))
                elif s == "armax":
                    out.append((s, (n, n, n, k)))
                elif s == "oe":
                    out.append((s, (n, n, k)))
                elif s == "bj":
                    out.append((s, (n, 1, 1, n, k)))
            if s == "ar":
                break
    # de-duplicate (ar ignores nk)
    seen, uniq = set(), []
    for g in out:
        if g not in seen:
            seen.add(g)
            uniq.append(g)
    return uniq


def select_order(
    data,
    *,
    validation=None,
    grid: Iterable[tuple[str, Sequence[int]]] | None = None,
    progress: bool | Callable[[str], None] = True,
    **fit_kwargs: Any,
) -> OrderSelection:
    """Fit every (structure, orders) of ``grid`` and rank them.

    Ranking: by mean validation simulation fit if ``validation`` is given, else by
    AIC.  Fits that fail with an :class:`EapoptError` are kept as rows with the
    error message.  ``progress=True`` writes ``[i/n] structure orders ...`` lines
    to stderr.
    """
    grid = list(default_grid() if grid is None else grid)
    for s, o in grid:
        parse_orders(s, o)
    emit: Callable[[str], None] | None
    if progress is True:
        emit = lambda msg: (sys.stderr.write(msg + "\n"), sys.stderr.flush())  # noqa: E731
    elif callable(progress):
        emit = progress
    else:
        emit = None
    rows = []
    for i, (s, o) in enumerate(grid, 1):
        t0 = time.perf_counter()
        try:
            r = fit(data, s, tuple(o), validation=validation, keep_signals=False, **fit_kwargs)
            sf = [f.simulation_fit for f in r.validation if f.step_like]
            row = OrderRow(s, tuple(int(v) for v in o), r.n_parameters, r.loss, r.aic, r.aicc, r.bic, r.fpe,
                           r.fit_percent, r.validation_fit, float(np.mean(sf)) if sf else math.nan,
                           r.residuals.passed, r.starts_disagree, time.perf_counter() - t0)
        except EapoptError as exc:
            row = OrderRow(s, tuple(int(v) for v in o), 0, math.nan, math.nan, math.nan, math.nan, math.nan,
                           math.nan, math.nan, math.nan, False, False, time.perf_counter() - t0, str(exc))
        rows.append(row)
        if emit:
            if row.error:
                emit(f"[{i}/{len(grid)}] {s} {tuple(o)}: error: {row.error}")
            else:
                v = "" if not np.isfinite(row.validation_fit) else f", val fit {row.validation_fit:.2f}%"
                emit(f"[{i}/{len(grid)}] {s} {tuple(o)}: loss {row.loss:.6g}, AIC {row.aic:.1f}{v} "
                     f"({row.time_s:.2f} s)")
    ok = [r for r in rows if not r.error and np.isfinite(r.loss)]
    by = {}
    for crit in ("aic", "aicc", "bic", "fpe"):
        by[crit] = min(ok, key=lambda r: getattr(r, crit)) if ok else None
    if validation is not None and ok:
        by["validation_fit"] = max(ok, key=lambda r: r.validation_fit)
        ranking = "mean validation simulation fit (higher first)"
        ordered = sorted(ok, key=lambda r: -r.validation_fit)
    else:
        ranking = "AIC (lower first)"
        ordered = sorted(ok, key=lambda r: r.aic)
    ordered += [r for r in rows if r not in ordered]
    return OrderSelection(tuple(ordered), ranking, ordered[0] if ok else None, by)
