"""The input delay ``nk`` from data: a sweep with a likelihood-ratio verdict (``--nk auto``).

For every ``nk = 0 .. max_nk`` an ARX(``na``, ``nb``, nk) model is fitted by least squares (by
default a short B of two coefficients, as MATLAB's ``delayest``: it covers lags ``nk .. nk+nb-1``
only, so a delay too short or too long leaves part of the true response out and fits worse;
``fit(..., nk="auto")`` sweeps with the plant orders it fits).  The
estimate is the ``nk`` of the lowest loss ``V``; it is *determined* when every other delay is
rejected against it by the likelihood-ratio test ``N ln(V_nk / V_best) > chi2_{0.95}(1)``
(3.84), and reported as undetermined otherwise (a smooth, oversampled input cannot resolve a
delay to the sample).

ARX's least squares are biased when the noise is not ARX's (white noise on the output of a slow
plant: its delay can come out "determined" and wrong), so :func:`resolve_auto_delay` sweeps the
*fitted* structure too (OE, ARMAX, BJ: one prediction-error fit per delay, through the ``sub_fit``
it is handed) and decides on that sweep; the ARX choice is reported beside it, and said to be
not confirmed when the two differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from eapopt._util.quantiles import chi2_quantile
from eapopt.data.iodata import IOData, as_experiments
from eapopt.errors import IdentificationError
from eapopt.identification.linear import arx_ls, arx_regressors

__all__ = ["DelayEstimate", "estimate_delay", "structure_sweep", "resolve_auto_delay", "DEFAULT_DELAY_SEARCH"]

#: The delays ``estimate_delay`` tries by default: 0 .. DEFAULT_DELAY_SEARCH samples.
DEFAULT_DELAY_SEARCH = 10
_LEVEL = 0.95


@dataclass(frozen=True)
class DelayEstimate:
    """Outcome of :func:`estimate_delay`.

    Attributes
    ----------
    nk : int
        The estimate: the delay (samples) of the lowest loss when determined, else the smallest
        delay the test cannot reject.
    losses : tuple of float
        Mean squared ARX residual for nk = 0 .. max_nk.
    lr : tuple of float
        ``N ln(V_nk / V_best)`` for every nk.
    limit : float
        ``chi2_{0.95}(1)``.
    determined : bool
        Every other nk has ``lr > limit``.
    na, nb : int
        The ARX orders of the sweep (the plant's denominator and numerator orders).
    structure : str
        The structure of the sweep the verdict is made on (``"arx"``, or the fitted one).
    arx_nk : int or None
        The ARX sweep's choice when the verdict is made on another structure's sweep.
    """

    nk: int
    losses: tuple[float, ...]
    lr: tuple[float, ...]
    limit: float
    determined: bool
    na: int
    nb: int = 2
    structure: str = "arx"
    arx_nk: int | None = None

    @property
    def max_nk(self) -> int:
        return len(self.losses) - 1

    @property
    def plausible(self) -> tuple[int, ...]:
        """The delays the test cannot reject."""
        return tuple(k for k, v in enumerate(self.lr) if v <= self.limit)

    @property
    def confirmed(self) -> bool:
        """The ARX sweep's choice is the fitted structure's (True for an ARX sweep)."""
        return self.arx_nk is None or self.arx_nk == self.nk

    def describe(self) -> str:
        how = ("determined: the lowest loss, every other delay rejected (LR > {:.3g})".format(self.limit)
               if self.determined else
               f"not determined: nk in {list(self.plausible)} fit as well (LR <= {self.limit:.3g}); the smallest")
        sweep = (f"ARX({self.na}, {self.nb}, nk) sweep" if self.structure == "arx"
                 else f"{self.structure.upper()} sweep with the fitted orders, nk")
        text = f"nk = {self.nk} ({sweep} over 0..{self.max_nk}; {how})"
        if self.arx_nk is not None:
            text += (f"; the ARX({self.na}, {self.nb}, nk) sweep agrees" if self.confirmed else
                     f"; the ARX({self.na}, {self.nb}, nk) sweep chose {self.arx_nk}, not confirmed by the "
                     f"{self.structure.upper()} fits")
        return text

    def to_dict(self) -> dict:
        return {"nk": self.nk, "losses": list(self.losses), "lr": list(self.lr), "limit": self.limit,
                "determined": self.determined, "na": self.na, "nb": self.nb, "plausible": list(self.plausible),
                "structure": self.structure, "arx_nk": self.arx_nk, "confirmed": self.confirmed}


def estimate_delay(data: IOData | Iterable[IOData], max_nk: int | None = None, na: int = 4,
                   nb: int = 2) -> DelayEstimate:
    """The delay of the data's input-output response (see the module docstring).

    Parameters
    ----------
    data : IOData or experiments
    max_nk : int, optional
        The largest delay tried (default :data:`DEFAULT_DELAY_SEARCH`, capped so that the
        record keeps ten times the parameters).
    na, nb : int
        Orders of the ARX models of the sweep.

    Raises
    ------
    IdentificationError
        ``max_nk`` negative or larger than the record allows, a constant input.
    """
    exps = list(as_experiments(data))
    N = min(d.n for d in exps)
    if int(na) != na or int(nb) != nb or na < 0 or nb < 1:
        raise IdentificationError(f"delay sweep orders must be integers na >= 0, nb >= 1, got {na}, {nb}")
    na, nb = int(na), int(nb)
    cap = N - 10 * (na + nb) - 1
    if max_nk is None:
        max_nk = max(0, min(DEFAULT_DELAY_SEARCH, cap))
    if int(max_nk) != max_nk or max_nk < 0:
        raise IdentificationError(f"the largest delay tried must be a non-negative integer, got {max_nk!r}")
    max_nk = int(max_nk)
    if max_nk > cap:
        raise IdentificationError(f"a delay of {max_nk} samples leaves too little of the {N}-sample record "
                                  f"(at most {max(cap, 0)})")
    for d in exps:
        if np.ptp(d.u) <= 1e-12 * max(1.0, float(np.max(np.abs(d.u)))):
            raise IdentificationError(f"{d.name or 'data'}: input u is constant; no delay can be estimated")
    losses = []
    L = max_nk + nb + na  # compare the same samples for every nk
    n_rows = 0
    for nk in range(max_nk + 1):
        th = arx_ls(exps, na, nb, nk)
        sse, n_rows = 0.0, 0
        for d in exps:
            P, t = arx_regressors(d.y, d.u, na, nb, nk)
            r = (t - P @ th)[L:]
            sse += float(r @ r)
            n_rows += r.size
        losses.append(sse / n_rows)
    return _verdict(losses, n_rows, na, nb)


def _verdict(losses, n_rows: int, na: int, nb: int, structure: str = "arx",
             arx_nk: int | None = None) -> DelayEstimate:
    """The :class:`DelayEstimate` of a sweep's losses (``n_rows`` residuals each)."""
    best = int(np.argmin(losses))
    lr = tuple(n_rows * math.log(max(v, 1e-300) / max(losses[best], 1e-300)) if math.isfinite(v) else math.inf
               for v in losses)
    limit = chi2_quantile(_LEVEL, 1)
    determined = all(v > limit for k, v in enumerate(lr) if k != best)
    nk = best if determined else min(k for k, v in enumerate(lr) if v <= limit)
    return DelayEstimate(nk, tuple(float(v) for v in losses), lr, limit, bool(determined), na, nb, structure, arx_nk)


def structure_sweep(arx: DelayEstimate, structure: str, named: dict, exps, sub_fit) -> DelayEstimate:
    """The delay swept with the fitted structure itself, over the ARX sweep's range.

    Parameters
    ----------
    arx : DelayEstimate
        The ARX sweep (its range and choice).
    structure : str
        The structure being fitted (``"armax"``, ``"oe"``, ``"bj"``).
    named : dict
        Its orders by name (``nk`` replaced in turn).
    exps : list of IOData
        The estimation experiments (offsets removed).
    sub_fit : callable
        ``sub_fit(exps, structure, orders) -> FitResult`` (``fit`` without diagnostics).

    Returns
    -------
    DelayEstimate
        On the structure's losses (mean squared one-step prediction error over every sample; a
        delay whose fit fails has an infinite loss), with ``arx_nk`` the ARX choice.
    """
    losses = []
    for nk in range(arx.max_nk + 1):
        try:
            r = sub_fit(exps, structure, dict(named, nk=nk))
            losses.append(float(r.loss) if r.solver.success or math.isfinite(r.loss) else math.inf)
        except IdentificationError:
            losses.append(math.inf)
    if not any(math.isfinite(v) for v in losses):
        return arx
    n = sum(d.n for d in exps)
    return _verdict(losses, n, arx.na, arx.nb, structure, arx.nk)


def resolve_auto_delay(structure: str, orders, exps, sub_fit=None) -> tuple[object, DelayEstimate | None]:
    """``orders`` with an ``nk`` of ``"auto"`` replaced by the estimated delay.

    The ARX sweep :func:`estimate_delay` with the plant orders, then (for ARMAX, OE and BJ, when
    ``sub_fit`` is given) :func:`structure_sweep` with the fitted structure, whose verdict is kept.

    Parameters
    ----------
    structure : str
        The structure being fitted.
    orders : sequence or dict
        Its orders, ``nk`` possibly ``"auto"``.
    exps : list of IOData
        The estimation experiments (offsets removed).
    sub_fit : callable, optional
        ``sub_fit(exps, structure, orders) -> FitResult``; None: the ARX sweep only.

    Returns
    -------
    (orders, DelayEstimate or None)
        The orders (unchanged when nk is not "auto") and the estimate (None then).
    """
    from collections.abc import Mapping

    from eapopt.identification.orders import ORDER_FORMS

    form = ORDER_FORMS.get(str(structure).lower(), ())
    if "nk" not in form or orders is None:
        return orders, None
    if isinstance(orders, Mapping):
        if orders.get("nk") != "auto":
            return orders, None
        named = dict(orders)
    else:
        vals = list(orders)
        if len(vals) != len(form) or vals[-1] != "auto":
            return orders, None
        named = dict(zip(form, vals))
    try:
        na = int(named.get("na") or named.get("nf") or 1)  # the plant's denominator order
        nb = int(named["nb"])
    except (TypeError, ValueError, KeyError):
        return orders, None  # parse_orders names the problem
    est = estimate_delay(exps, na=max(na, 1), nb=max(nb, 1))
    if sub_fit is not None and str(structure).lower() in ("armax", "oe", "bj"):
        est = structure_sweep(est, str(structure).lower(), named, exps, sub_fit)
    named["nk"] = est.nk
    return (named if isinstance(orders, Mapping) else tuple(named[k] for k in form)), est
