"""The paper's trade-off curves: ``eapopt tradeoff`` on the paper's problems, the paper's design marked.

:func:`paper_mark` is what the CLI asks for when a problem's plant is eq. (3); the general
:func:`eapopt.sweeps.tradeoff` knows no paper.  :func:`tradeoff_section` is the report's
section ("Trade-off curves") and its figures, for ``eapopt reproduce``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from eapopt.study.design import paper_design
from eapopt.study.models import paper_model

__all__ = ["CURVES", "is_paper_plant", "paper_mark", "tradeoff_section"]

#: The curves of the report: (problem, --vary); quick mode runs the first with three points.
CURVES = (("paper", "ms=0.8:1.6:9"), ("paper-robust", "noise-gain=8:24:9"), ("paper-robust", "delay-margin=0:3:4"))


def is_paper_plant(model) -> bool:
    """Whether ``model`` is eq. (3) (structure, delay, Ts and every coefficient)."""
    ref = paper_model()
    return (model.structure == ref.structure and model.nk == ref.nk and abs(model.Ts - ref.Ts) <= 1e-12
            and all(len(getattr(model, k)) == len(getattr(ref, k))
                    and np.allclose(getattr(model, k), getattr(ref, k), rtol=1e-12, atol=1e-15) for k in "ABCDF"))


def paper_mark(problem, vary) -> tuple[str, float, float] | None:
    """(label, value of the varied quantity, objective) of the paper's design on ``problem``, or
    None when the problem's plant is not eq. (3)."""
    from eapopt.sweeps import measure_design

    if not is_paper_plant(problem.model):
        return None
    pd = paper_design(problem.model, u_min=problem.controller.u_min, u_max=problem.controller.u_max)
    x, y = measure_design(problem, vary, pd.pid)
    return ("paper design (pole cancellation, PM 60 deg, Ka 50)", x, y)


def tradeoff_section(folder: Path, files: list, say: Callable, quick: bool) -> list[str]:
    """The report's trade-off curves: a table and a figure per curve of :data:`CURVES`."""
    from eapopt._util.executor import make_executor
    from eapopt._util.formatting import fmt
    from eapopt.problem.problem_file import default_problem_path, load_problem
    from eapopt.sweeps import tradeoff
    from eapopt.sweeps.plotting import plot_tradeoff

    lines = ["## Trade-off curves (`eapopt tradeoff`)", "",
             "Each point is a full verified `eapopt tune` with one limit of `[constraints]` set to the value",
             "on the left (the rest as the problem file says); the physical limit is the LP's (no input",
             "within the drive limits settles sooner); a point a tighter limit beats is tuned again from",
             "that point's design (which meets the looser limit too), so the curve never rises as the",
             "limit loosens.  Local processes, the same numbers as serially (docs/scale.md).", ""]
    curves = CURVES[:1] if quick else CURVES
    opts = {"n_sobol": 16, "n_random": 0} if quick else {}
    with make_executor(1 if quick else None) as ex:
        for prob_name, vary in curves:
            prob = load_problem(default_problem_path(prob_name))
            if quick:
                vary = vary.split("=")[0] + "=0.8,1.2,1.6"
            res = tradeoff(prob, vary, executor=ex, tune_options=opts)
            mark = paper_mark(prob, res.vary)
            name = f"tradeoff-{prob_name}-{res.vary.name}.png"
            plot_tradeoff(res, marks=[mark] if mark else (), path=folder / name)
            files.append(folder / name)
            say(f"trade-off {prob_name} {vary}: {res.summary()}")
            lines += [f"### `{prob_name}`: {res.objective} against `{res.vary.key}`", "", res.summary(timing=False) + ".", "",
                      res.markdown()]
            if mark:
                lines += [f"The paper's design: {res.vary.label} {fmt(mark[1])}, {res.objective} {fmt(mark[2])} s.", ""]
            lines += [f"![{name}]({name})", ""]
    return lines
