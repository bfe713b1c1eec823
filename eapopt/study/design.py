"""The paper's design as the paper made it: pole cancellation with Table 2's Ka and the drive limit.

:func:`eapopt.designs.pole_cancellation.design_paper` is the method for any plant and carries no paper number
(no saturation and Ka = 0 unless told).  :func:`paper_design` fills in what the paper used:
eq. (3) as the plant, a 60 deg phase-margin target, Ka = 50 (Table 2) and the +-7 V drive
limit (Section 4).
"""

from __future__ import annotations

from typing import Any

from eapopt.designs.pole_cancellation import PaperDesign, design_paper
from eapopt.models.polynomial import PolynomialModel
from eapopt.study import paper_values as pv
from eapopt.study.models import paper_model

__all__ = ["PAPER_KA", "PAPER_LIMITS", "paper_design"]

#: Table 2's back-calculation gain (the paper prints it in mm/V; it is 1/s in eq. (4)'s law).
PAPER_KA = pv.TABLE2["Ka_with"]
#: The drive limits of Section 4 (V).
PAPER_LIMITS = (-pv.DRIVE_LIMIT_V, pv.DRIVE_LIMIT_V)


def paper_design(model: PolynomialModel | None = None, **kw: Any) -> PaperDesign:
    """:func:`~eapopt.designs.pole_cancellation.design_paper` with the paper's defaults.

    Parameters
    ----------
    model : PolynomialModel, optional
        The plant; default eq. (3) (:func:`eapopt.study.paper_model`).
    **kw
        Any argument of :func:`~eapopt.designs.pole_cancellation.design_paper`; ``pm_deg`` defaults to Table 2's
        60 deg target (unless ``crossover_hz`` or ``kc`` is given), ``Ka`` to 50 and
        ``u_min``/``u_max`` to -7/+7 V.
    """
    if not any(k in kw for k in ("pm_deg", "crossover_hz", "kc")):
        kw["pm_deg"] = pv.TABLE2["target_pm_deg"]
    kw.setdefault("Ka", PAPER_KA)
    kw.setdefault("u_min", PAPER_LIMITS[0])
    kw.setdefault("u_max", PAPER_LIMITS[1])
    return design_paper(paper_model() if model is None else model, **kw)
