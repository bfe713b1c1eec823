"""Bounds that cap the optimum: widened and re-tuned, or reported as the reason.

A tuned design whose gain sits on its upper bound may be capped by the bound rather than by
the loop.  For the gains the problem lets the tuner widen (``[tuning] widen_bounds``: by
default the gains whose bounds are defaults, :func:`eapopt.problem.bounds.default_bounds`),
the bound is multiplied by :data:`WIDEN_FACTOR` and the whole tuning is run again, started
also from the capped design, at most :data:`MAX_WIDENINGS` times; the re-tuned design is
kept only when it is verified and strictly better; a design certified optimal (the
physical-limit LP) ends the widening.  A bound the optimum still sits on afterwards (a
stated bound, or one widened the most times) is reported in ``TuneResult.limiting_bounds``:
the result may not be the best reachable.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any, Mapping

from eapopt._util.threads import one_blas_thread

__all__ = ["MAX_WIDENINGS", "WIDEN_FACTOR", "Widening", "widens_bounds"]

#: Each widening multiplies the active upper bounds by this.
WIDEN_FACTOR = 10.0
#: The most widening rounds (re-tunings) of one tuning, so a bound grows at most ``WIDEN_FACTOR ** 2``.
MAX_WIDENINGS = 2


@dataclass(frozen=True)
class Widening:
    """One widening of the upper bounds the optimum sat on, and its re-tuning.

    Attributes
    ----------
    gains : tuple of str
        The gains widened.
    before, after : dict
        Their ranges ``(lo, hi)`` before and after.
    objective_before, objective_after : float
        The verified objective before, and of the re-tuning (inf when it found no verified
        design).
    kept : bool
        The re-tuned design was better and replaced the previous one.
    """

    gains: tuple[str, ...]
    before: Mapping[str, tuple[float, float]]
    after: Mapping[str, tuple[float, float]]
    objective_before: float
    objective_after: float
    kept: bool

    def describe(self) -> str:
        """One line: what was widened and what it gave."""
        from eapopt._util.formatting import fmt

        ranges = ", ".join(f"{g} <= {fmt(self.before[g][1])} -> {fmt(self.after[g][1])}" for g in self.gains)
        verdict = "kept" if self.kept else "not better: the previous design kept"
        return f"{ranges}: objective {fmt(self.objective_before)} -> {fmt(self.objective_after)} ({verdict})"

    def to_dict(self) -> dict[str, Any]:
        return {"gains": list(self.gains), "before": {k: list(v) for k, v in self.before.items()},
                "after": {k: list(v) for k, v in self.after.items()},
                "objective_before": self.objective_before, "objective_after": self.objective_after,
                "kept": self.kept}


def _upper_active(res, gains) -> tuple[str, ...]:
    return tuple(g for g, side in res.active_bounds.items() if side == "upper" and g in gains)


def _limiting(res, widenable, history) -> tuple[str, ...]:
    """The upper bounds the optimum sits on, each with why it was not widened (further)."""
    failed = set(history[-1].gains) if history and not history[-1].kept else set()
    out = []
    for g, side in res.active_bounds.items():
        if side != "upper":
            continue
        if g in failed:
            why = f"widened {WIDEN_FACTOR:g}x and re-tuned: no better design"
        elif g in widenable:
            why = f"not widened further: the {MAX_WIDENINGS} widenings allowed were used"
        else:
            why = "a stated bound: widen it in [bounds] or set [tuning] widen_bounds"
        out.append(f"{g} (upper; {why})")
    return tuple(out)


def widens_bounds(tune_once):
    """Wrap a tuning function ``tune_once(problem, objective=None, **options) -> TuneResult``
    so that an upper gain bound the optimum sits on is widened and re-tuned (this module).

    The wrapped function takes one more keyword, ``widen_bounds``: None (the problem's
    ``[tuning] widen_bounds``), False (none) or True (``Kp``, ``Ki``, ``Kd``).  A gain the
    caller bounds through ``bounds=`` is never widened.

    Parameters
    ----------
    tune_once : callable
        One tuning (:func:`eapopt.tuning.solve.tune` before wrapping).
    """

    @functools.wraps(tune_once)
    def tune(problem, objective=None, *, widen_bounds: bool | None = None, **options):
        with one_blas_thread():  # the NLP solver's small dense algebra: threads only cost (eapopt._util.threads)
            return _tune(problem, objective, widen_bounds=widen_bounds, **options)

    def _tune(problem, objective=None, *, widen_bounds: bool | None = None, **options):
        if not hasattr(problem, "tuning"):
            from eapopt.problem.problem_file import load_problem

            problem = load_problem(problem)
        from eapopt.problem.problem_file import WIDENABLE
        from eapopt.tuning.model_set import TRACKING_RMS, is_model_set

        if is_model_set(options.get("model")) or objective == TRACKING_RMS:  # widened inside, on the linear parts
            return tune_once(problem, objective, widen_bounds=widen_bounds, **options)
        res = tune_once(problem, objective, **options)
        stated = set((options.get("bounds") or {}).keys())
        if widen_bounds is None:
            gains = tuple(g for g in getattr(problem.tuning, "widen_bounds", ()) if g not in stated)
        else:
            gains = tuple(g for g in WIDENABLE if g not in stated) if widen_bounds else ()
        history: list[Widening] = []
        bounds = {k: tuple(v) for k, v in (options.get("bounds") or {}).items()}
        while res.success and not res.optimality and len(history) < MAX_WIDENINGS:
            active = _upper_active(res, gains)
            if not active:
                break
            cur = {k: tuple(v) for k, v in res.problem.get("bounds", {}).items()}
            wide = {g: (cur[g][0], cur[g][1] * WIDEN_FACTOR) for g in active}
            start = {"label": "before widening", **{k: float(getattr(res.design, k)) for k in ("Kp", "Ki", "Kd", "Ka")},
                     **res.tuned_options()}
            again = options | {"bounds": {**bounds, **{k: list(v) for k, v in wide.items()}},
                               "starts": list(options.get("starts") or ()) + [start], "with_limit": False}
            new = tune_once(problem, objective, **again)
            better = new.success and new.objective_value < res.objective_value * (1 - 1e-9)
            history.append(Widening(active, {g: cur[g] for g in active}, wide, float(res.objective_value),
                                    float(new.objective_value) if new.success else float("inf"), bool(better)))
            if not better:
                break
            bounds.update(wide)
            res = dataclasses.replace(new, physical_limit=res.physical_limit,
                                      physical_limit_notes=res.physical_limit_notes)
        limiting = () if res.optimality else _limiting(res, gains, history)  # a proven optimum is the best reachable
        return dataclasses.replace(res, widenings=tuple(history), limiting_bounds=limiting)

    return tune
