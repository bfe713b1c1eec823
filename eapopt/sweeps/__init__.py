"""Sweeps at scale: trade-off curves, fleets of data files, Monte-Carlo verification.

Each sweep builds :class:`eapopt._util.executor.Task` objects and runs them on one backend
(serial, local processes or a dask cluster; :func:`eapopt._util.executor.make_executor`), with the
same results whichever backend runs them (``docs/scale.md``).

==================  ===========================================================
module              what it holds
==================  ===========================================================
``tradeoff_curve``  :func:`tradeoff`: one verified tuning per value of a constraint's limit
``fleet``           :func:`batch`: fit and tune every data file of a folder
``montecarlo``      :func:`monte_carlo`: a design over plants drawn from a fit's covariance
``store``           per-task records written atomically, read back by ``--resume``
``plotting``        the trade-off figure (imported on use: it loads matplotlib)
==================  ===========================================================
"""

from __future__ import annotations

from eapopt.sweeps.fleet import BatchResult, FleetItem, batch, find_data_files
from eapopt.sweeps.montecarlo import MonteCarloResult, MonteCarloRow, monte_carlo
from eapopt.sweeps.tradeoff_curve import VARY, TradeoffPoint, TradeoffResult, Vary, measure_design, parse_vary, tradeoff

__all__ = ["tradeoff", "TradeoffResult", "TradeoffPoint", "Vary", "VARY", "parse_vary", "measure_design",
           "batch", "BatchResult", "FleetItem", "find_data_files", "monte_carlo", "MonteCarloResult", "MonteCarloRow"]
