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


def _row(data, structure: str, orders: tuple[int, ...], validation, fit_kwargs) -> OrderRow:
    """Fit one (structure, orders) of the grid: its row, or the row of the eapopt error that stopped it."""
    t0 = time.perf_counter()
    o = tuple(int(v) for v in orders)
    try:
        r = fit(data, structure, o, validation=validation, keep_signals=False, **fit_kwargs)
        sf = [f.simulation_fit for f in r.validation if f.step_like]
        return OrderRow(structure, o, r.n_parameters, r.loss, r.aic, r.aicc, r.bic, r.fpe,
                        r.fit_percent, r.validation_fit, float(np.mean(sf)) if sf else math.nan,
                        r.residuals.passed, r.starts_disagree, time.perf_counter() - t0)
    except EapoptError as exc:
        return _error_row(structure, o, time.perf_counter() - t0, str(exc))


def _error_row(structure: str, orders: tuple[int, ...], time_s: float, error: str) -> OrderRow:
    nan = math.nan
    return OrderRow(structure, orders, 0, nan, nan, nan, nan, nan, nan, nan, nan, False, False, time_s, error)


def _rows_on(executor, data, grid, validation, fit_kwargs, progress) -> list[OrderRow]:
    """The grid's rows fitted on an :mod:`eapopt.executor` backend (one task per entry; a failed
    task is a row with its error)."""
    from ..executor import Progress, Task

    tasks = [Task(f"select_order/{s}/{'-'.join(map(str, o))}", _row,
                  {"data": data, "structure": s, "orders": tuple(o), "validation": validation,
                   "fit_kwargs": dict(fit_kwargs)}) for s, o in grid]
    outs = executor.map(tasks, progress=Progress(len(tasks), "eapopt fit --select-order", enabled=bool(progress)))
    return [o.value if o.ok else _error_row(s, tuple(int(v) for v in orders), o.time_s, o.error)
            for o, (s, orders) in zip(outs, grid)]


def select_order(
    data,
    *,
    validation=None,
    grid: Iterable[tuple[str, Sequence[int]]] | None = None,
    progress: bool | Callable[[str], None] = True,
    executor=None,
    **fit_kwargs: Any,
) -> OrderSelection:
    """Fit every (structure, orders) of ``grid`` and rank them.

    Ranking: by mean validation simulation fit if ``validation`` is given, else by
    AIC.  Fits that fail with an :class:`EapoptError` are kept as rows with the
    error message.  ``progress=True`` writes ``[i/n] structure orders ...`` lines
    to stderr.  ``executor`` (an :mod:`eapopt.executor` backend) fits the grid's entries
    in parallel (one task each; the same rows as serially, and its own progress lines).
    """
    grid = list(default_grid() if grid is None else grid)
    for s, o in grid:
        parse_orders(s, o)
    if executor is not None:
        rows = _rows_on(executor, data, grid, validation, fit_kwargs, progress)
    else:
        rows = _rows_serial(data, grid, validation, fit_kwargs, progress)
    return _ranked(rows, validation)


def _rows_serial(data, grid, validation, fit_kwargs, progress) -> list[OrderRow]:
    emit: Callable[[str], None] | None
    if progress is True:
        emit = lambda msg: (sys.stderr.write(msg + "\n"), sys.stderr.flush())  # noqa: E731
    elif callable(progress):
        emit = progress
    else:
        emit = None
    rows = []
    for i, (s, o) in enumerate(grid, 1):
        row = _row(data, s, tuple(o), validation, fit_kwargs)
        rows.append(row)
        if emit:
            if row.error:
                emit(f"[{i}/{len(grid)}] {s} {tuple(o)}: error: {row.error}")
            else:
                v = "" if not np.isfinite(row.validation_fit) else f", val fit {row.validation_fit:.2f}%"
                emit(f"[{i}/{len(grid)}] {s} {tuple(o)}: loss {row.loss:.6g}, AIC {row.aic:.1f}{v} "
                     f"({row.time_s:.2f} s)")
    return rows


def _ranked(rows: list[OrderRow], validation) -> OrderSelection:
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
