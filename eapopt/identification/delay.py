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

The sweep's fits are cheap (two starts, no random restarts) and can stop in a worse local minimum
than the full fit reaches at the same delay (on an integrating stage, 13 times the noise variance at
the true delay): a verdict taken from them can call a wrong delay "determined" that the full fit at
the true delay beats.  A delay is only rejected on the minimum the full fit reaches, so
:func:`refine_sweep` refits every delay of the sweep with the full fit's own starts (random restarts
and seed included) and takes the verdict from those fits' losses (the very fit the chosen delay
then gets: a cheap fit's lower minimum that the full fit's ranking rules out is not used) (refitting only the neighbours of the cheap sweep's best is not enough: a delay two
samples away, left at its cheap loss, was beaten by its full fit).  The final fit at the chosen
delay is compared back (:func:`confirm_final`): its loss replaces the sweep's when lower.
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

__all__ = ["DelayEstimate", "estimate_delay", "structure_sweep", "refine_sweep", "confirm_final",
           "resolve_auto_delay", "DEFAULT_DELAY_SEARCH"]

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
    refit : tuple of int
        The delays whose loss is that of a fit with the full fit's starts (:func:`refine_sweep`;
        empty for an ARX sweep or a sweep not refined).
    n_rows : int
        The residuals behind each loss (the ``N`` of the likelihood ratio).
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
    refit: tuple[int, ...] = ()
    n_rows: int = 0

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
        if self.refit:
            every = list(self.refit) == list(range(len(self.losses)))
            text += ("; every delay refitted with the full fit's starts" if every else
                     f"; nk in {list(self.refit)} refitted with the full fit's starts")
        if self.arx_nk is not None:
            text += (f"; the ARX({self.na}, {self.nb}, nk) sweep agrees" if self.confirmed else
                     f"; the ARX({self.na}, {self.nb}, nk) sweep chose {self.arx_nk}, not confirmed by the "
                     f"{self.structure.upper()} fits")
        return text

    def to_dict(self) -> dict:
        return {"nk": self.nk, "losses": list(self.losses), "lr": list(self.lr), "limit": self.limit,
                "determined": self.determined, "na": self.na, "nb": self.nb, "plausible": list(self.plausible),
                "structure": self.structure, "arx_nk": self.arx_nk, "confirmed": self.confirmed,
                "refit": list(self.refit)}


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
             arx_nk: int | None = None, refit: tuple[int, ...] = ()) -> DelayEstimate:
    """The :class:`DelayEstimate` of a sweep's losses (``n_rows`` residuals each)."""
    best = int(np.argmin(losses))
    lr = tuple(n_rows * math.log(max(v, 1e-300) / max(losses[best], 1e-300)) if math.isfinite(v) else math.inf
               for v in losses)
    limit = chi2_quantile(_LEVEL, 1)
    determined = all(v > limit for k, v in enumerate(lr) if k != best)
    nk = best if determined else min(k for k, v in enumerate(lr) if v <= limit)
    return DelayEstimate(nk, tuple(float(v) for v in losses), lr, limit, bool(determined), na, nb, structure, arx_nk,
                         tuple(sorted(refit)), int(n_rows))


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
    losses = [_sweep_loss(sub_fit, exps, structure, dict(named, nk=nk)) for nk in range(arx.max_nk + 1)]
    if not any(math.isfinite(v) for v in losses):
        return arx
    n = sum(d.n for d in exps)
    return _verdict(losses, n, arx.na, arx.nb, structure, arx.nk)


def _sweep_loss(sub_fit, exps, structure: str, orders: dict) -> float:
    """The loss of one fit of a sweep; infinite when it fails."""
    try:
        r = sub_fit(exps, structure, orders)
    except IdentificationError:
        return math.inf
    return float(r.loss) if math.isfinite(r.loss) else math.inf


def refine_sweep(est: DelayEstimate, named: dict, exps, full_fit) -> DelayEstimate:
    """The structure sweep's verdict on the minima the full fit reaches (see the module docstring).

    Parameters
    ----------
    est : DelayEstimate
        A structure sweep (:func:`structure_sweep`); an ARX sweep is returned unchanged.
    named : dict
        The structure's orders by name (``nk`` replaced in turn).
    exps : list of IOData
        The estimation experiments (offsets removed).
    full_fit : callable
        ``full_fit(exps, structure, orders) -> FitResult`` with the full fit's starts.

    Returns
    -------
    DelayEstimate
        On each delay's full-fit loss (the cheap fit's where the full fit fails),
        :attr:`DelayEstimate.refit` naming the delays refitted (every delay of the sweep).
    """
    if est.structure == "arx":
        return est
    full = [_sweep_loss(full_fit, exps, est.structure, dict(named, nk=k)) for k in range(len(est.losses))]
    losses = [f if math.isfinite(f) else v for f, v in zip(full, est.losses)]
    return _verdict(losses, est.n_rows, est.na, est.nb, est.structure, est.arx_nk, tuple(range(len(losses))))


def confirm_final(est: DelayEstimate | None, structure: str, loss: float) -> DelayEstimate | None:
    """``est`` with the final fit's loss at its delay when that fit reached a lower minimum.

    Parameters
    ----------
    est : DelayEstimate or None
        The verdict behind ``nk = "auto"``.
    structure : str
        The structure of the final fit.
    loss : float
        The final fit's loss (at ``est.nk``).

    Returns
    -------
    DelayEstimate or None
        The verdict on the lower loss (lowering the chosen delay's loss keeps it the choice).
    """
    if est is None or est.structure != structure or not math.isfinite(loss) or loss >= est.losses[est.nk]:
        return est
    losses = list(est.losses)
    losses[est.nk] = float(loss)
    return _verdict(losses, est.n_rows, est.na, est.nb, est.structure, est.arx_nk, est.refit)


def resolve_auto_delay(structure: str, orders, exps, sub_fit=None,
                       full_fit=None) -> tuple[object, DelayEstimate | None]:
    """``orders`` with an ``nk`` of ``"auto"`` replaced by the estimated delay.

    The ARX sweep :func:`estimate_delay` with the plant orders, then (for ARMAX, OE and BJ, when
    ``sub_fit`` is given) :func:`structure_sweep` with the fitted structure, refined by
    :func:`refine_sweep` when ``full_fit`` is given, whose verdict is kept.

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
    full_fit : callable, optional
        The same with the full fit's starts: the close competitors are refitted with it.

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
        if full_fit is not None:
            est = refine_sweep(est, named, exps, full_fit)
    named["nk"] = est.nk
    return (named if isinstance(orders, Mapping) else tuple(named[k] for k in form)), est
