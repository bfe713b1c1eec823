"""Order selection: fit a grid of structures/orders/delays and rank them.

``select_order(data, validation=..., grid=...)`` fits every entry of the grid with
:func:`~eapopt.identification.fit` and ranks the rows:

1. rows whose model is not trustworthy come last, flagged: an unstable plant, a diverging
   simulation, a negative simulation fit (``FitResult.flags``), or a selected minimum with an
   exactly cancelled pole/zero pair (a lower order in disguise);
2. rows whose residual tests fail (the model does not explain the data) come after every row
   whose residuals pass, whatever their criteria;
3. within each group, by mean validation simulation fit (when validation data is given, higher
   first) or by BIC (lower first: its ``k ln N`` penalty is consistent for the order, where
   AIC's ``2k`` lets a lightly damped pair fitted to a noise peak win, e.g. ARMAX(4,4,4,1) on the
   embedded chirp, 15 % on the step record);
4. **parsimony**: the best is the row with the fewest parameters among those that tie with
   the top one: validation fit within ``VALIDATION_TIE`` (0.1 point) or BIC within ``BIC_TIE``
   (2: "not worth more than a bare mention", Kass and Raftery, *Bayes factors*, JASA 1995).

:func:`default_grid` sweeps the delay ``nk`` from 0 to ``DEFAULT_MAX_NK`` (3) at every order.
Progress goes to stderr (or to a callable).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from eapopt._util.formatting import fmt
from eapopt.data.iodata import as_experiments
from eapopt.errors import EapoptError
from eapopt.identification.fitting import fit
from eapopt.identification.operating_point import remove_operating_points
from eapopt.identification.options import FitOptions
from eapopt.identification.orders import parse_orders

__all__ = ["OrderSelection", "OrderRow", "select_order", "default_grid", "DEFAULT_MAX_NK", "BIC_TIE",
           "VALIDATION_TIE"]

#: The delays :func:`default_grid` sweeps: nk = 0 .. DEFAULT_MAX_NK.
DEFAULT_MAX_NK = 3
#: BIC differences below this are ties (the lower order wins).
BIC_TIE = 2.0
#: Validation-fit differences (percentage points) below this are ties (the lower order wins).
VALIDATION_TIE = 0.1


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
    flags: tuple[str, ...] = ()

    @property
    def trustworthy(self) -> bool:
        """Fitted, and not flagged (stable, not diverging, positive fit, no exactly cancelled pair)."""
        return not self.error and not self.flags and math.isfinite(self.loss)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["orders"] = list(self.orders)
        d["flags"] = list(self.flags)
        return d


@dataclass(frozen=True)
class OrderSelection:
    """Outcome of :func:`select_order`: the rows in ranking order, the best, the best by each criterion.

    Attributes
    ----------
    rows : tuple of OrderRow
        Every fitted (structure, orders), in ranking order.
    ranking : str
        The rule the rows are ranked by, in words.
    best : OrderRow or None
        The first row (``None`` when every fit failed).
    by_criterion : dict
        Criterion (``aic``, ``bic``, ``validation``, ...) -> the row it prefers.
    """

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
               f"{'fit%':>10s} {'val%':>10s} {'step%':>10s} {'resid':>5s}")
        lines = [hdr]
        for r in self.rows:
            if r.error:
                lines.append(f"{r.structure:<7s} {str(r.orders):<16s}  error: {r.error}")
                continue
            lines.append(
                f"{r.structure:<7s} {str(r.orders):<16s} {r.n_parameters:>3d} {r.loss:>11.5g} {r.aic:>10.6g} "
                f"{r.bic:>10.6g} {_f(r.fit_percent)} {_f(r.validation_fit)} {_f(r.step_fit)} "
                f"{'pass' if r.residuals_pass else 'FAIL':>5s}" + (f"  FLAGGED: {'; '.join(r.flags)}" if r.flags else ""))
        lines.append(f"ranked by {self.ranking}")
        if self.best is not None and not self.best.residuals_pass:
            lines.append("no row passes the residual tests: none explains the data (a larger order or delay than "
                         "the sweep's, or a nonlinearity)")
        for k, v in self.by_criterion.items():
            if v is not None:
                lines.append(f"  best by {k}: {v.structure} {v.orders}")
        return "\n".join(lines)


def _f(v: float) -> str:
    """A percentage cell, 5 significant digits (a diverging fit is -1.3e+29, not 30 digits)."""
    return f"{fmt(float(v), 5):>10s}" if np.isfinite(v) else f"{'-':>10s}"


def default_grid(structures: Sequence[str] = ("arx", "armax", "oe", "bj"), max_order: int = 4,
                 nk: Sequence[int] | None = None) -> list[tuple[str, tuple[int, ...]]]:
    """Equal-order grid: n = 1..max_order for every structure and delay (nk = 0..DEFAULT_MAX_NK by default)."""
    nk = tuple(range(DEFAULT_MAX_NK + 1)) if nk is None else tuple(nk)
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
    executor=None,
    options: FitOptions | None = None,
    **fit_kwargs: Any,
) -> OrderSelection:
    """Fit every (structure, orders) of ``grid`` and rank them (the module's rules).

    Ranking: untrustworthy rows last (flagged); the others by mean validation simulation
    fit if ``validation`` is given, else by BIC, the fewest parameters winning a tie.
    Fits that fail with an :class:`EapoptError` are kept as rows with the error message.
    ``progress=True`` writes ``[i/n] structure orders ...`` lines to stderr.  ``executor`` (an
    :mod:`eapopt._util.executor` backend) fits the grid's entries in parallel (one task each; the same
    rows as serially, and its own progress lines).

    Parameters
    ----------
    data : IOData, ExperimentSet or iterable of IOData
        Estimation experiments.
    validation : data, optional
        Validation experiments (they rank the rows when given).
    grid : iterable of (structure, orders), optional
        The candidates (default :func:`default_grid`).
    progress : bool or callable
        Progress lines: to stderr (True), to a callable, or none.
    executor : Executor, optional
        Fit the grid's entries in parallel on it.
    options : FitOptions, optional
        The options of every fit (:func:`~.fitting.fit`; ``keep_signals`` is False).
    **fit_kwargs
        Flat keywords of those options (``max_iter=50``), replacing fields of ``options``.
    """
    opts = FitOptions.of(options, **fit_kwargs).replace(keep_signals=False)
    fit_kwargs = {"options": opts}
    grid = list(default_grid() if grid is None else grid)
    for s, o in grid:
        parse_orders(s, o)
    data, validation, fit_kwargs = _without_operating_points(data, validation, fit_kwargs)
    if executor is not None:
        return _ranked(_rows_on(executor, data, grid, validation, fit_kwargs, progress), validation is not None)
    emit: Callable[[str], None] | None
    if progress is True:
        emit = lambda msg: (sys.stderr.write(msg + "\n"), sys.stderr.flush())  # noqa: E731
    elif callable(progress):
        emit = progress
    else:
        emit = None
    rows = []
    for i, (s, o) in enumerate(grid, 1):
        row = _row(data, s, o, validation, fit_kwargs)
        rows.append(row)
        if emit:
            emit(f"[{i}/{len(grid)}] {s} {tuple(o)}: " + _progress_text(row))
    return _ranked(rows, validation is not None)


def _without_operating_points(data, validation, fit_kwargs):
    """The records with their operating points removed once for the whole grid (the fit options'
    ``offsets``, default ``"auto"``), and the fit options that then remove none."""
    opts = fit_kwargs["options"]
    offsets = opts.criterion.offsets
    exps, _ = remove_operating_points(list(as_experiments(data)), offsets)
    vexps = None if validation is None else remove_operating_points(list(as_experiments(validation)), offsets)[0]
    return exps, vexps, dict(fit_kwargs, options=opts.replace(offsets="none"))


def _row(data, s: str, o, validation, fit_kwargs) -> OrderRow:
    """One grid point: its fit's criteria, fits and flags, or the error that stopped it."""
    t0 = time.perf_counter()
    orders = tuple(int(v) for v in o)
    try:
        r = fit(data, s, orders, validation=validation, **fit_kwargs)
    except EapoptError as exc:
        return _error_row(s, orders, time.perf_counter() - t0, str(exc))
    sf = [f.simulation_fit for f in r.validation if f.step_like]
    sel = [c for c in r.candidates if c.selected]
    flags = list(r.flags)
    if sel and any(f.startswith("exactly cancelled pair") for f in sel[0].flags):
        flags.append("exactly cancelled pole/zero pair (a lower order fits as well)")
    return OrderRow(s, orders, r.n_parameters, r.loss, r.aic, r.aicc, r.bic, r.fpe, r.fit_percent, r.validation_fit,
                    float(np.mean(sf)) if sf else math.nan, r.residuals.passed, r.starts_disagree,
                    time.perf_counter() - t0, "", tuple(flags))


def _error_row(structure: str, orders: tuple[int, ...], time_s: float, error: str) -> OrderRow:
    nan = math.nan
    return OrderRow(structure, orders, 0, nan, nan, nan, nan, nan, nan, nan, nan, False, False, time_s, error)


def _rows_on(executor, data, grid, validation, fit_kwargs, progress) -> list[OrderRow]:
    """The grid's rows fitted on an :mod:`eapopt._util.executor` backend (one task per entry; a failed
    task is a row with its error)."""
    from eapopt._util.executor import Progress, Task

    tasks = [Task(f"select_order/{s}/{'-'.join(map(str, o))}", _row,
                  {"data": data, "s": s, "o": tuple(o), "validation": validation,
                   "fit_kwargs": dict(fit_kwargs)}) for s, o in grid]
    outs = executor.map(tasks, progress=Progress(len(tasks), "eapopt fit --select-order", enabled=bool(progress)))
    return [o.value if o.ok else _error_row(s, tuple(int(v) for v in orders), o.time_s, o.error)
            for o, (s, orders) in zip(outs, grid)]


def _progress_text(row: OrderRow) -> str:
    if row.error:
        return f"error: {row.error}"
    v = "" if not np.isfinite(row.validation_fit) else f", val fit {fmt(row.validation_fit, 5)} %"
    fl = f" FLAGGED: {'; '.join(row.flags)}" if row.flags else ""
    return f"loss {row.loss:.6g}, AIC {row.aic:.6g}{v} ({row.time_s:.2f} s){fl}"


def _ranked(rows: list[OrderRow], with_validation: bool) -> OrderSelection:
    """Trustworthy rows by the criterion with parsimony on ties (those whose residual tests pass
    first), then flagged rows, then errors."""
    good = [r for r in rows if r.trustworthy]
    flagged = [r for r in rows if not r.error and np.isfinite(r.loss) and not r.trustworthy]
    by = {}
    for crit in ("aic", "aicc", "bic", "fpe"):
        by[crit] = min(good, key=lambda r: getattr(r, crit)) if good else None
    use_val = with_validation and good and any(np.isfinite(r.validation_fit) for r in good)
    if use_val:
        by["validation_fit"] = max(good, key=lambda r: r.validation_fit)
        ranking = (f"mean validation simulation fit (higher first; fits within {VALIDATION_TIE:g} point of the best "
                   f"tie and the fewest parameters win)")
    else:
        ranking = f"BIC (lower first; BIC within {BIC_TIE:g} of the best ties and the fewest parameters win)"
    ranking += "; rows whose residual tests fail after those that pass; flagged models last"
    ordered = (_by_criterion([r for r in good if r.residuals_pass], use_val)
               + _by_criterion([r for r in good if not r.residuals_pass], use_val))
    ordered += sorted(flagged, key=lambda r: r.bic) + [r for r in rows if r.error]
    return OrderSelection(tuple(ordered), ranking, ordered[0] if good else None, by)


def _by_criterion(rows: list[OrderRow], use_validation: bool) -> list[OrderRow]:
    """``rows`` by validation fit or BIC, the fewest parameters among the ties with the top one first."""
    if not rows:
        return []
    if use_validation:
        ordered = sorted(rows, key=lambda r: -r.validation_fit)
        ties = [r for r in rows if r.validation_fit >= ordered[0].validation_fit - VALIDATION_TIE]
    else:
        ordered = sorted(rows, key=lambda r: r.bic)
        ties = [r for r in rows if r.bic <= ordered[0].bic + BIC_TIE]
    best = min(ties, key=lambda r: (r.n_parameters, ordered.index(r)))
    ordered.remove(best)
    return [best] + ordered
