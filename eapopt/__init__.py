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
"""

from __future__ import annotations

__version__ = "0.1.0"

from .compare import Comparison, compare
from .control import PID, load_design, save_design
from .data import ExperimentSet, IOData, load_data, merge_experiments, save_data
from .designs import PaperDesign, design_paper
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
from .evaluation import Evaluation, evaluate
from .export_c import CCode, export_c
from .identification import (
    FitResult,
    OrderSelection,
    ResidualAnalysis,
    default_data_path,
    fit,
    residual_analysis,
    select_order,
)
from .margins import Margins, loop_margins, loop_margins_of
from .metrics import StepMetrics, multi_step_metrics, step_metrics
from .models import PolynomialModel, load_model, save_model
from .problems import Problem, default_problem_path, load_problem
from .rig import Rig
from .scenarios import Scenario
from .signals import Reference, back_and_forth, chirp, multisine, prbs, step, steps
from .simulation import SimResult, simulate
from .study import paper_eq2_model, paper_model  # the paper's plants, re-exported (eapopt.study)
from .sweeps import BatchResult, MonteCarloResult, TradeoffResult, batch, monte_carlo, tradeoff
from .tuning import PhysicalLimit, TuneResult, physical_limit, tune
from .tuning.convex import ConvexDesignResult, convex_design
from .tuning.robust import plant_set

#: ``ea.margins(plant, controller)``: the name of the public API (docs/user-guide.md) for
#: :func:`eapopt.margins.loop_margins_of` (it hides the module ``eapopt.margins`` as an
#: attribute of the package; import from the module by name: ``from eapopt.margins import ...``).
margins = loop_margins_of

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
