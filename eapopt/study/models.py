"""The paper's plant models, eqs. (2) and (3), as :class:`~eapopt.models.polynomial.PolynomialModel`.

The coefficients are :mod:`eapopt.study.paper_values`'s, as printed.  The same models are
shipped as data in ``problems/models/paper-eq3.json`` and ``paper-eq2.json`` (the text of
:func:`model_file_text`, written by ``python problems/make_data.py``; tested equal), so that problem files and general code can name
the paper's plant without importing this package.
"""

from __future__ import annotations

import json

from eapopt.models.polynomial import PolynomialModel
from eapopt.study import paper_values as pv

__all__ = ["PAPER_TS", "PAPER_UNITS", "paper_model", "paper_eq2_model", "MODEL_FILES", "model_file_text"]

#: The paper's sampling period (s), 250 Hz.
PAPER_TS = pv.TS_S
#: The paper's units: input in V, position in mm.
PAPER_UNITS = ("V", "mm")


def paper_model() -> PolynomialModel:
    """The paper's eq. (3) plant as an ARMAX-form model with nk = 0 and C = 1.

    P(z) = (0.02752 z^3 - 0.05163 z^2 + 0.0242 z) / (z^3 - 0.9644 z^2 - 0.9194 z + 0.8845),
    i.e. A = [1, -0.9644, -0.9194, 0.8845], B = [0.02752, -0.05163, 0.0242] (the
    trailing zero coefficient of the numerator is a zero at z = 0, dropped).
    The paper prints no noise model for eq. (3), so C = 1.
    """
    return PolynomialModel(
        "armax", PAPER_TS, A=pv.EQ3_DEN, B=pv.EQ3_NUM[:3], C=(1.0,), nk=0, name="paper eq. (3)",
        units=PAPER_UNITS,
    )


def paper_eq2_model() -> PolynomialModel:
    """The paper's eq. (2) ARMAX polynomials, as printed (nk = 0, Ts = 4 ms)."""
    return PolynomialModel(
        "armax", PAPER_TS, A=pv.EQ2_A, B=pv.EQ2_B, C=pv.EQ2_C, nk=0, name="paper eq. (2)",
        units=PAPER_UNITS,
    )


#: The shipped model files (``problems/models/<name>.json``) and the models they hold.
MODEL_FILES = {"paper-eq3": paper_model, "paper-eq2": paper_eq2_model}

_NOTES = {
    "paper-eq3": "the paper's eq. (3) as printed (eapopt.study.paper_model()); C = 1: no noise model printed",
    "paper-eq2": "the paper's eq. (2) as printed (eapopt.study.paper_eq2_model()); unstable, see docs/eq2-vs-eq3.md",
}


def model_file_text(name: str) -> str:
    """The text of ``problems/models/<name>.json``: the model JSON without a noise variance.

    ``noise_variance`` is left out (the paper prints none), so the file reads back as a
    model equal to the function's, field by field.
    """
    d = MODEL_FILES[name]().to_dict()
    keep = {k: d[k] for k in ("kind", "structure", "name", "units", "Ts", "nk", "A", "B", "C")}
    keep["note"] = _NOTES[name]
    return json.dumps(keep, indent=2) + "\n"
