"""The paper study: the EAP actuator of Kim et al., and only that.

Everything that holds one of the paper's numbers lives here, so that the rest of eapopt
serves any actuator.  Nothing outside ``eapopt.study``, ``eapopt/__init__.py`` (which
re-exports :func:`paper_model` and :func:`paper_eq2_model`), ``eapopt/cli.py`` and
``eapopt/commands/`` imports it (``tests/test_imports.py`` checks this).

========================  =====================================================
module                    what it holds
========================  =====================================================
``paper_values``          the published numbers, as printed (eqs. (2)-(3), Tables 2-4, Sections 2-5)
``models``                eqs. (2) and (3) as models, and the shipped ``problems/models/*.json``
``design``                :func:`paper_design`: the pole-cancellation design with Ka = 50, +-7 V
``rig``                   :func:`paper_rig`: the virtual rig with the paper's sensor and converters
``paper_check``           every published number recomputed (``eapopt paper-check``)
``reproduce``             the whole study end to end (``eapopt reproduce``)
========================  =====================================================

``paper_check`` and ``reproduce`` are imported on use (they pull in the tuning and plotting).
"""

from __future__ import annotations

from .design import PAPER_KA, PAPER_LIMITS, paper_design
from .models import PAPER_TS, paper_eq2_model, paper_model
from .rig import PAPER_RIG, paper_rig

__all__ = [
    "PAPER_TS", "PAPER_KA", "PAPER_LIMITS", "PAPER_RIG",
    "paper_model", "paper_eq2_model", "paper_design", "paper_rig",
]
