"""eapopt: optimisation-based identification and PID/anti-windup design for
precision position control of smart-material actuators."""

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

__all__ = [
    "__version__",
    "EapoptError", "DataError", "ModelError", "DesignError", "ProblemError",
    "IdentificationError", "TuningError", "InfeasibleError",
    "IOData", "ExperimentSet", "load_data", "save_data", "merge_experiments",
    "PolynomialModel", "paper_model", "paper_eq2_model", "load_model", "save_model",
]
