"""Tuning of PID + anti-windup gains by NLP over the saturated closed loop.

Public entry point: :func:`tune` (``eapopt.tune``).  Parts: :mod:`.problem`
(TuningProblem, checks), :mod:`.nlp` (CasADi NLPs), :mod:`.constraints` and
:mod:`.objectives` (exact verification), :mod:`.limits` (the physical limit LP),
:mod:`.convex` (convex loop shaping), :mod:`.robust` (plant sets), :mod:`.result`,
:mod:`.options` (the search, solver and verification options), :mod:`.reference` (the paper
design verified beside a tuned one).
"""

from eapopt.tuning.limits import PhysicalLimit, physical_limit, physical_limits  # noqa: F401
from eapopt.tuning.options import NLPSolverOptions, SearchOptions, VerificationOptions  # noqa: F401
from eapopt.tuning.result import StartResult, TuneResult  # noqa: F401
from eapopt.tuning.solve import tune  # noqa: F401
from eapopt.tuning.tuning_problem import TuningProblem, make_tuning_problem  # noqa: F401

__all__ = ["tune", "TuneResult", "StartResult", "TuningProblem", "make_tuning_problem",
           "PhysicalLimit", "physical_limit", "physical_limits", "SearchOptions", "NLPSolverOptions",
           "VerificationOptions"]
