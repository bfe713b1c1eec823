"""The trade-off figure: the verified objective against the varied limit, with the physical
limit and any marked designs.  Takes a :class:`~eapopt.sweeps.tradeoff_curve.TradeoffResult`,
computes nothing (imported on use: it loads matplotlib)."""

from __future__ import annotations

import math
from typing import Sequence

from eapopt.report.plotting import _finish, plt

__all__ = ["plot_tradeoff", "spans_decades", "LOG_AXIS_RATIO"]


#: Points whose largest and smallest (positive) values differ by more than this factor get a log axis.
LOG_AXIS_RATIO = 30.0


def spans_decades(values) -> bool:
    """True when the finite values are all positive and span more than :data:`LOG_AXIS_RATIO`."""
    v = [float(x) for x in values if math.isfinite(float(x))]
    return bool(v) and min(v) > 0 and max(v) / min(v) > LOG_AXIS_RATIO


def plot_tradeoff(result, *, marks: Sequence[tuple[str, float, float]] = (), title: str = "", path=None):
    """Settling time (or the objective) of each verified point against the limit it was tuned under.

    An axis whose values span more than :data:`LOG_AXIS_RATIO` (all positive) is logarithmic.

    Parameters
    ----------
    result : TradeoffResult
    marks : sequence of (label, x, y)
        Designs to mark (e.g. a reference design at its own value of the varied quantity).
    title : str
    path : optional
        Save the PNG here (atomically).
    """
    v = result.vary
    unit = f" ({v.unit})" if v.unit else ""
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    ok = [p for p in result.points if p.verified and math.isfinite(p.objective_value)]
    ax.plot([p.value for p in ok], [p.objective_value for p in ok], "o-", color="C0", label="tuned (verified)")
    dom = [result.points[i] for i in result.dominated()]
    if dom:
        ax.plot([p.value for p in dom], [p.objective_value for p in dom], "o", mfc="white", mec="C0", ms=9,
                label="a tighter limit did better (the tuning stopped in a local minimum)")
    bad = [p for p in result.points if not p.verified]
    if bad:
        ymin = min((p.objective_value for p in ok), default=1.0)
        ax.plot([p.value for p in bad], [ymin] * len(bad), "x", color="C3", ms=9,
                label=f"no design ({len(bad)}: refused or failed)")
    if result.physical_limit_s is not None and math.isfinite(result.physical_limit_s):
        ax.axhline(result.physical_limit_s, color="k", ls="--", lw=1.2,
                   label=f"physical limit {result.physical_limit_s:.4g} s (no input settles sooner)")
    for i, (label, x, y) in enumerate(marks):
        if math.isfinite(x) and math.isfinite(y):
            ax.plot([x], [y], marker="*", ms=14, ls="none", color=f"C{i + 1}", label=label)
    xs = [p.value for p in result.points] + [x for _l, x, _y in marks]
    ys = [p.objective_value for p in ok] + [y for _l, _x, y in marks]
    if result.physical_limit_s is not None and math.isfinite(result.physical_limit_s):
        ys.append(result.physical_limit_s)
    if spans_decades(xs):
        ax.set_xscale("log")
    if spans_decades(ys):
        ax.set_yscale("log")
    ax.set_xlabel(f"{v.label} limit ({v.key}){unit}")
    ax.set_ylabel("settling time (s)" if result.objective == "settling" else result.objective)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _finish(fig, ax, title or f"{result.problem}: {result.objective} vs {v.label} limit", path)
