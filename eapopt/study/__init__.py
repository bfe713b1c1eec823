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

import importlib

#: Public name -> its module, imported on first use (PEP 562), so that reading a constant of
#: ``eapopt.study.rig`` does not import the whole library.
_LAZY = {"PAPER_KA": ".design", "PAPER_LIMITS": ".design", "paper_design": ".design",
         "PAPER_TS": ".models", "paper_eq2_model": ".models", "paper_model": ".models",
         "PAPER_RIG": ".rig", "paper_rig": ".rig"}


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(mod, __name__), name)
    globals()[name] = value
    return value

__all__ = [
    "PAPER_TS", "PAPER_KA", "PAPER_LIMITS", "PAPER_RIG",
    "paper_model", "paper_eq2_model", "paper_design", "paper_rig",
]
