"""Identification: polynomial models from input/output data -> :class:`FitResult`.

``fit(data, structure, orders)`` estimates an AR, ARX, ARMAX, OE or BJ model.  AR and
ARX are linear least squares; ARMAX, OE and BJ minimise the prediction-error
criterion ``(1/N) sum e(t)^2`` posed as a CasADi NLP and solved by a Gauss-Newton
SQP (:mod:`.pem`) from several starting points, because that criterion has
several local minima on lightly damped, slowly sampled plants such as the paper's.

Orders are given in MATLAB's per-structure form (never guessed from the length):

=========  ===========================  =========================
structure  tuple                        model
=========  ===========================  =========================
``ar``     ``(na,)``                    A y = e
``arx``    ``(na, nb, nk)``             A y = q^-nk B u + e
``armax``  ``(na, nb, nc, nk)``         A y = q^-nk B u + C e
``oe``     ``(nb, nf, nk)``             y = q^-nk B/F u + e
``bj``     ``(nb, nc, nd, nf, nk)``     y = q^-nk B/F u + C/D e
=========  ===========================  =========================

``nb`` counts B coefficients (``B = [b0, ..., b_{nb-1}]`` multiplies ``u(t-nk)``);
``nk = 0`` is direct feedthrough.  A dict with exactly these keys is accepted too.

Modules, one concept each (docs/architecture.md):

==================  ==============================================================
``orders``          order tuples, parameter names, initial-condition pulse lengths
``request``         option, sample-count and excitation checks
``operating_point`` the operating point (u0, y0) of absolute data, removed before fitting
``excitation``      spectral lines, persistent-excitation order and band of an input
``linear``          ARX least squares, instrumental variables, Hannan-Rissanen
``pem``             the CasADi one-step predictor (sensitivities, unrolled blocks, JIT)
``solver``          the Gauss-Newton SQP with Levenberg-Marquardt damping
``problem``         the PEM problem of one structure on a set of experiments
``starts``          the starting points of the multi-start
``selection``       the minima the data cannot rule out, the principle, the alternatives
``fitting``         ``fit``: estimate -> rank -> statistics -> diagnose
``options``         ``FitOptions``: the options of ``fit``, in groups
``result``          ``FitResult`` and its parts
``delay``           the input delay from data (``nk = "auto"``)
``experiment``      input design: an excitation for a band (``eapopt experiment``)
``validation``      simulation / k-step fits (MATLAB's ``compare``)
``diagnostics``     conditioning, delta-method uncertainty, cancellations
``residual_tests``  whiteness and input-independence of the residuals
``frf``             input/output spectra, |G| with its uncertainty, the data's own FRF
``order_selection`` a grid of structures/orders, ranked
``plotting``        the figures of a fit (imported on demand: it loads matplotlib)
``datasets``        the embedded data sets
==================  ==============================================================
"""

from __future__ import annotations

from eapopt.identification.datasets import default_data_path
from eapopt.identification.delay import DelayEstimate, estimate_delay
from eapopt.identification.excitation import (
    Excitation,
    excited_band,
    input_excitation,
    persistent_excitation_order,
    supported_band,
)
from eapopt.identification.experiment import ExperimentDesign, design_experiment
from eapopt.identification.fitting import fit
from eapopt.identification.frf import (
    EmpiricalFRF,
    FrequencyBand,
    IOSpectrum,
    empirical_frf,
    frequency_response_band,
    io_spectrum,
)
from eapopt.identification.linear import arx_ls, arx_regressors
from eapopt.identification.operating_point import OperatingPoint, estimate_operating_point
from eapopt.identification.options import (
    CriterionOptions,
    DiagnosticOptions,
    FitOptions,
    SelectionOptions,
    SolverOptions,
    StartOptions,
)
from eapopt.identification.order_selection import OrderRow, OrderSelection, default_grid, select_order
from eapopt.identification.orders import DEFAULT_ORDERS, ORDER_FORMS, parse_orders
from eapopt.identification.request import MAX_PEM_PARAMETERS
from eapopt.identification.residual_tests import ResidualAnalysis, residual_analysis
from eapopt.identification.result import Candidate, FitResult, FitSignals, Identifiability, ValidationFit
from eapopt.identification.selection import Alternative
from eapopt.identification.starts import DEFAULT_STARTS, START_STRATEGIES
from eapopt.identification.validation import compare_model, nrmse_fit

__all__ = [
    "ORDER_FORMS",
    "DEFAULT_ORDERS",
    "START_STRATEGIES",
    "DEFAULT_STARTS",
    "MAX_PEM_PARAMETERS",
    "parse_orders",
    "default_data_path",
    "fit",
    "FitOptions",
    "CriterionOptions",
    "StartOptions",
    "SolverOptions",
    "SelectionOptions",
    "DiagnosticOptions",
    "FitResult",
    "Candidate",
    "ValidationFit",
    "Identifiability",
    "FitSignals",
    "arx_regressors",
    "arx_ls",
    "nrmse_fit",
    "compare_model",
    "persistent_excitation_order",
    "input_excitation",
    "excited_band",
    "Excitation",
    "supported_band",
    "EmpiricalFRF",
    "empirical_frf",
    "Alternative",
    "DelayEstimate",
    "estimate_delay",
    "OperatingPoint",
    "estimate_operating_point",
    "ExperimentDesign",
    "design_experiment",
    "io_spectrum",
    "IOSpectrum",
    "frequency_response_band",
    "FrequencyBand",
    "ResidualAnalysis",
    "residual_analysis",
    "OrderSelection",
    "OrderRow",
    "select_order",
    "default_grid",
]
