"""eapopt: optimisation-based identification and PID/anti-windup design for
precision position control of smart-material actuators.

The public API is flat, as python-control's is (every name is documented in the API
reference of the docs site)::

    import eapopt as ea
    data  = ea.load_data(ea.default_data_path())
    fit   = ea.fit(data, structure="armax", orders=(3, 3, 3, 0))
    paper = ea.design_paper(ea.paper_model(), pm_deg=60)
    tuned = ea.tune(ea.load_problem("paper"), objective="settling")
    sim   = ea.simulate(ea.paper_model(), tuned.design, ea.step(0.8, duration=20))
    table = ea.compare([paper, tuned.design], model=ea.paper_model())

The implementation lives in one subpackage per layer (``data``, ``models``,
``identification``, ``loop``, ``designs``, ``problem``, ``tuning``, ``report``, ``sweeps``,
``study``, ``app``; ``docs/architecture.md``).  Names are imported on first use (PEP 562
``__getattr__``), so that ``import eapopt`` and the command line start without loading numpy,
scipy, CasADi or matplotlib.  No public name is also the name of a submodule:
``import eapopt.<module>`` always gives a module, ``eapopt.<name>`` always the function.
"""

from __future__ import annotations

import importlib

from eapopt.errors import (
    DataError,
    DesignError,
    EapoptError,
    IdentificationError,
    InfeasibleError,
    ModelError,
    ProblemError,
    TuningError,
)

__version__ = "0.1.0"

#: The module that defines each public name (imported when one of its names is first used).
_PUBLIC = {
    "eapopt.data.iodata": ("IOData", "ExperimentSet", "load_data", "save_data", "merge_experiments"),
    "eapopt.data.signals": ("Reference", "step", "steps", "back_and_forth", "sine", "triangle", "chirp",
                          "prbs", "multisine"),
    "eapopt.models.polynomial": ("PolynomialModel", "load_model", "save_model", "from_control"),
    "eapopt.models.hysteresis": ("PIOperator", "HammersteinModel", "play", "spread_thresholds"),
    "eapopt.identification.hysteretic": ("HysteresisEstimate", "fit_hammerstein"),
    "eapopt.identification.drift": ("DriftReport", "DriftQuantity", "DriftChange", "parameter_drift", "fit_drift"),
    "eapopt.study": ("paper_model", "paper_eq2_model"),
    "eapopt.identification": ("FitResult", "fit", "default_data_path", "OrderSelection", "select_order",
                              "ResidualAnalysis", "residual_analysis", "OperatingPoint", "estimate_operating_point"),
    "eapopt.identification.options": ("FitOptions", "CriterionOptions", "StartOptions", "SolverOptions",
                                      "SelectionOptions", "DiagnosticOptions"),
    "eapopt.loop.pid": ("PID", "load_design", "save_design", "design_metrics_of"),
    "eapopt.loop.simulation": ("SimResult", "simulate"),
    "eapopt.loop.compensation": ("HysteresisCompensator",),
    "eapopt.loop.metrics": ("StepMetrics", "step_metrics", "multi_step_metrics", "tracking_rms", "tracking_summary"),
    "eapopt.loop.stability_margins": ("Margins", "margins"),
    "eapopt.loop.scenarios": ("Scenario",),
    "eapopt.loop.evaluation": ("Evaluation", "evaluate"),
    "eapopt.loop.rig": ("Rig",),
    "eapopt.designs.pole_cancellation": ("PaperDesign", "design_paper"),
    "eapopt.designs.back_calculation": ("design_ka",),
    "eapopt.problem.problem_file": ("Problem", "load_problem", "default_problem_path"),
    "eapopt.tuning": ("TuneResult", "tune", "physical_limit", "PhysicalLimit"),
    "eapopt.tuning.convex": ("ConvexDesignResult", "convex_design"),
    "eapopt.tuning.robust": ("plant_set",),
    "eapopt.tuning.model_set": ("tune_models", "ModelSetReport"),
    "eapopt.tuning.options": ("SearchOptions", "NLPSolverOptions", "VerificationOptions"),
    "eapopt.tuning.reference": ("PaperReference", "paper_reference"),
    "eapopt.report.comparison": ("Comparison", "compare"),
    "eapopt.report.c_export": ("CCode", "export_c"),
    "eapopt.report.levels": ("AbsoluteLevels", "absolute_levels"),
    "eapopt.sweeps": ("tradeoff", "TradeoffResult", "batch", "BatchResult", "monte_carlo", "MonteCarloResult"),
    "eapopt.app.server": ("serve_app",),
}

_MODULE_OF = {name: module for module, names in _PUBLIC.items() for name in names}

__all__ = [
    "__version__",
    "EapoptError", "DataError", "ModelError", "DesignError", "ProblemError",
    "IdentificationError", "TuningError", "InfeasibleError",
    *_MODULE_OF,
]


#: The layer subpackages, reachable as attributes (``ea.study.paper_design()``) without an import.
_SUBPACKAGES = ("data", "models", "identification", "loop", "designs", "problem", "tuning", "report", "sweeps",
                "study", "app")


def __getattr__(name: str):
    """Import a public name, or a layer subpackage, on first use."""
    module = _MODULE_OF.get(name)
    if module is not None:
        value = getattr(importlib.import_module(module), name)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(__all__) | set(_SUBPACKAGES))
