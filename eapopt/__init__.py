"""eapopt: optimisation-based identification and PID/anti-windup design for
precision position control of smart-material actuators.

The public API (see DESIGN.md)::

    import eapopt as ea
    data  = ea.load_data("problems/data/eap_chirp.csv")
    fit   = ea.fit(data, structure="armax", orders=(3, 3, 3, 0))
    paper = ea.design_paper(ea.paper_model(), pm_deg=60)
    tuned = ea.tune(ea.load_problem("problems/paper.toml"), objective="settling")
    sim   = ea.simulate(ea.paper_model(), tuned.design, ea.step(0.8, duration=20))
    table = ea.compare([paper, tuned.design], model=ea.paper_model())
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import (  # noqa: F401
    EapoptError, DataError, ModelError, DesignError, ProblemError,
    IdentificationError, TuningError, InfeasibleError,
)
from .data import IOData, ExperimentSet, load_data, save_data, merge_experiments  # noqa: F401
from .models import (  # noqa: F401
    PolynomialModel, paper_model, paper_eq2_model, load_model, save_model,
)
from .signals import Reference, step, back_and_forth, chirp, prbs, multisine  # noqa: F401
from .control import PID, load_design, save_design  # noqa: F401
from .simulation import SimResult, simulate  # noqa: F401
from .metrics import StepMetrics, step_metrics, multi_step_metrics  # noqa: F401
from .margins import Margins, loop_margins, margins  # noqa: F401
from .designs import PaperDesign, design_paper  # noqa: F401
from .evaluation import Evaluation, evaluate  # noqa: F401
from .compare import Comparison, compare  # noqa: F401
from .problems import Problem, load_problem  # noqa: F401
from .rig import Rig  # noqa: F401
from .export_c import CCode, export_c  # noqa: F401
from .identification import (  # noqa: F401
    FitResult, fit, default_data_path, OrderSelection, select_order, ResidualAnalysis, residual_analysis,
)
from .tuning import TuneResult, tune, physical_limit, PhysicalLimit  # noqa: F401
from .tuning.convex import ConvexDesignResult, convex_design  # noqa: F401
from .tuning.robust import plant_set  # noqa: F401
from .signals import steps  # noqa: F401
from .problems import Scenario, default_problem_path  # noqa: F401

__all__ = [
    "__version__",
    "EapoptError", "DataError", "ModelError", "DesignError", "ProblemError",
    "IdentificationError", "TuningError", "InfeasibleError",
    "IOData", "ExperimentSet", "load_data", "save_data", "merge_experiments",
    "PolynomialModel", "paper_model", "paper_eq2_model", "load_model", "save_model",
    "Reference", "step", "back_and_forth", "chirp", "prbs", "multisine",
    "PID", "load_design", "save_design",
    "SimResult", "simulate",
    "StepMetrics", "step_metrics", "multi_step_metrics",
    "Margins", "loop_margins", "margins",
    "PaperDesign", "design_paper",
    "Evaluation", "evaluate",
    "Comparison", "compare",
    "Problem", "load_problem",
    "Rig",
    "FitResult", "fit", "default_data_path", "OrderSelection", "select_order",
    "ResidualAnalysis", "residual_analysis",
    "TuneResult", "tune", "physical_limit", "PhysicalLimit", "ConvexDesignResult", "convex_design", "plant_set",
    "CCode", "export_c", "steps", "Scenario", "default_problem_path",
]
