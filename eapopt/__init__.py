"""eapopt: optimisation-based identification and PID/anti-windup design for
precision position control of smart-material actuators.

The public API (``docs/user-guide.md``; every name in ``docs/api.md``)::

    import eapopt as ea
    data  = ea.load_data("problems/data/eap_chirp.csv")
    fit   = ea.fit(data, structure="armax", orders=(3, 3, 3, 0))
    paper = ea.design_paper(ea.paper_model(), pm_deg=60)
    tuned = ea.tune(ea.load_problem("problems/paper.toml"), objective="settling")
    sim   = ea.simulate(ea.paper_model(), tuned.design, ea.step(0.8, duration=20))
    table = ea.compare([paper, tuned.design], model=ea.paper_model())

Names are imported on first use (PEP 562 ``__getattr__``), so that ``import eapopt`` and the
command line start without loading numpy, scipy, CasADi or matplotlib; ``eapopt.__all__``
lists every public name and each resolves to the same object as before.
"""

from __future__ import annotations

import importlib
import sys
import types

from .errors import (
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

#: Public name -> the module that defines it (imported when the name is first used).
_LAZY = {
    "Comparison": ".compare",
    "PID": ".control", "load_design": ".control", "save_design": ".control",
    "ExperimentSet": ".data", "IOData": ".data", "load_data": ".data", "merge_experiments": ".data",
    "save_data": ".data",
    "PaperDesign": ".designs", "design_paper": ".designs",
    "Evaluation": ".evaluation", "evaluate": ".evaluation",
    "CCode": ".export_c",
    "FitResult": ".identification", "OrderSelection": ".identification", "ResidualAnalysis": ".identification",
    "default_data_path": ".identification", "fit": ".identification", "residual_analysis": ".identification",
    "select_order": ".identification",
    "Margins": ".margins", "loop_margins": ".margins", "loop_margins_of": ".margins",
    "StepMetrics": ".metrics", "multi_step_metrics": ".metrics", "step_metrics": ".metrics",
    "PolynomialModel": ".models", "from_control": ".models", "load_model": ".models", "save_model": ".models",
    "Problem": ".problems", "default_problem_path": ".problems", "load_problem": ".problems",
    "Rig": ".rig",
    "Scenario": ".scenarios",
    "Reference": ".signals", "back_and_forth": ".signals", "chirp": ".signals", "multisine": ".signals",
    "prbs": ".signals", "step": ".signals", "steps": ".signals",
    "SimResult": ".simulation", "simulate": ".simulation",
    "paper_eq2_model": ".study", "paper_model": ".study",  # the paper's plants, re-exported (eapopt.study)
    "PhysicalLimit": ".tuning", "TuneResult": ".tuning", "physical_limit": ".tuning", "tune": ".tuning",
    "ConvexDesignResult": ".tuning.convex", "convex_design": ".tuning.convex",
    "plant_set": ".tuning.robust",
    "BatchResult": ".sweeps", "MonteCarloResult": ".sweeps", "TradeoffResult": ".sweeps", "batch": ".sweeps",
    "monte_carlo": ".sweeps", "tradeoff": ".sweeps",
}


#: Public functions named like the module that defines them: ``eapopt.<name>`` is the function
#: (``ea.margins`` is :func:`eapopt.margins.loop_margins_of`, the public API's name for it).
_SHADOWED = {"margins": (".margins", "loop_margins_of"), "compare": (".compare", "compare"),
             "export_c": (".export_c", "export_c")}


def __getattr__(name: str):
    """Import a public name (or a subpackage, e.g. ``eapopt.study``) on first use."""
    mod = _LAZY.get(name)
    if mod is not None:
        value = getattr(importlib.import_module(mod, __name__), name)
        globals()[name] = value
        return value
    try:
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def _function_of(name: str) -> property:
    """``eapopt.<name>`` stays the function even after the submodule of that name is imported
    (the import system binds a submodule as an attribute of its package; this ignores that).
    The module stays importable by name: ``from eapopt.margins import loop_margins``."""
    mod, attr = _SHADOWED[name]

    def get(_self):
        return getattr(importlib.import_module(mod, __name__), attr)

    def set_(_self, _value) -> None:
        pass

    return property(get, set_)


class _Package(types.ModuleType):
    """The package's module type: the functions of :data:`_SHADOWED` are not hidden by their modules."""

    margins = _function_of("margins")
    compare = _function_of("compare")
    export_c = _function_of("export_c")


sys.modules[__name__].__class__ = _Package

__all__ = [
    "__version__",
    "EapoptError", "DataError", "ModelError", "DesignError", "ProblemError",
    "IdentificationError", "TuningError", "InfeasibleError",
    "IOData", "ExperimentSet", "load_data", "save_data", "merge_experiments",
    "PolynomialModel", "paper_model", "paper_eq2_model", "load_model", "save_model", "from_control",
    "Reference", "step", "back_and_forth", "chirp", "prbs", "multisine",
    "PID", "load_design", "save_design",
    "SimResult", "simulate",
    "StepMetrics", "step_metrics", "multi_step_metrics",
    "Margins", "loop_margins", "loop_margins_of", "margins",
    "PaperDesign", "design_paper",
    "Evaluation", "evaluate",
    "Comparison", "compare",
    "Problem", "load_problem",
    "Rig",
    "FitResult", "fit", "default_data_path", "OrderSelection", "select_order",
    "ResidualAnalysis", "residual_analysis",
    "TuneResult", "tune", "physical_limit", "PhysicalLimit", "ConvexDesignResult", "convex_design", "plant_set",
    "CCode", "export_c", "steps", "Scenario", "default_problem_path",
    "tradeoff", "TradeoffResult", "batch", "BatchResult", "monte_carlo", "MonteCarloResult",
]
