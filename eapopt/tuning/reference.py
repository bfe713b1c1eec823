"""The paper's pole-cancellation design as the reference a tuned design is shown against.

:func:`paper_reference` states the tuning problem as :func:`eapopt.tune` does (the same
overrides of the problem file) on the real plant and drive limits, designs the paper's
pole-cancellation controller at the problem's PM (:func:`eapopt.tuning.starts.paper_start`)
and verifies it exactly on the nominal plant (:func:`eapopt.tuning.constraints.verify_design`):
its margins, simulations and step metrics, the numbers ``eapopt tune`` prints beside the
tuned design's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from eapopt.loop.pid import PID
from eapopt.tuning.constraints import PlantVerification, verify_design
from eapopt.tuning.starts import paper_start
from eapopt.tuning.tuning_problem import TuningProblem, make_tuning_problem

__all__ = ["PaperReference", "paper_reference"]


@dataclass(frozen=True)
class PaperReference:
    """The tuning problem on the real plant, and the paper design verified on it.

    Attributes
    ----------
    problem : TuningProblem
        The tuning problem on the real plants and drive limits (``direction == 1``).
    design : PID or None
        The pole-cancellation design; None when its method does not apply to the plant.
    verification : PlantVerification or None
        Its exact verification on the nominal plant (margins, simulations, metrics per
        scenario), or None without a design.
    """

    problem: TuningProblem
    design: PID | None
    verification: PlantVerification | None


def paper_reference(problem, *, objective=None, band: float | None = None, pm_deg: float | None = None,
                    model=None, scenarios: Sequence | None = None,
                    bounds: Mapping[str, Sequence[float]] | None = None,
                    constraints: Mapping[str, Any] | None = None, noise_std: float | None = None) -> PaperReference:
    """The paper design on the problem :func:`eapopt.tune` would tune, verified exactly.

    Parameters
    ----------
    problem : Problem
        The problem file's contents.
    objective, band, pm_deg, model, scenarios, bounds, constraints, noise_std : optional
        The overrides of the problem, as :func:`eapopt.tune` takes them.

    Returns
    -------
    PaperReference

    Raises
    ------
    TuningError
        A problem :func:`eapopt.tuning.tuning_problem.make_tuning_problem` refuses.
    """
    tp = make_tuning_problem(problem, objective=objective, pm_deg=pm_deg, band=band, model=model,
                             scenarios=scenarios, bounds=bounds, noise_std=noise_std, constraints=constraints)
    gains = paper_start(tp)
    real = tp.real()
    if gains is None:
        return PaperReference(real, None, None)
    design = tp.real_design(tp.design(gains=gains, method="paper", name="paper design"))
    return PaperReference(real, design, verify_design(real, design)[0][0])
