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

import importlib

#: The module that defines each name of the package (imported when one of its names is first used, so that
#: ``eapopt fit`` loads the modules of a fit only, not those of input design or order selection).
_NAMES = {
    "datasets": ("default_data_path",),
    "delay": ("DelayEstimate", "estimate_delay"),
    "excitation": ("Excitation", "excited_band", "input_excitation", "persistent_excitation_order", "supported_band"),
    "experiment": ("ExperimentDesign", "design_experiment"),
    "fitting": ("fit",),
    "frf": ("EmpiricalFRF", "FrequencyBand", "IOSpectrum", "empirical_frf", "frequency_response_band", "io_spectrum"),
    "linear": ("arx_ls", "arx_regressors"),
    "operating_point": ("OperatingPoint", "estimate_operating_point"),
    "options": ("CriterionOptions", "DiagnosticOptions", "FitOptions", "SelectionOptions", "SolverOptions",
                "StartOptions"),
    "order_selection": ("OrderRow", "OrderSelection", "default_grid", "select_order"),
    "orders": ("DEFAULT_ORDERS", "ORDER_FORMS", "parse_orders"),
    "request": ("MAX_PEM_PARAMETERS",),
    "residual_tests": ("ResidualAnalysis", "residual_analysis"),
    "result": ("Candidate", "FitResult", "FitSignals", "Identifiability", "ValidationFit"),
    "selection": ("Alternative",),
    "starts": ("DEFAULT_STARTS", "START_STRATEGIES"),
    "validation": ("compare_model", "nrmse_fit"),
}
_MODULE_OF = {name: module for module, names in _NAMES.items() for name in names}

__all__ = [name for names in _NAMES.values() for name in names]


def __getattr__(name: str):
    """Import a name of the package on first use (PEP 562)."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
