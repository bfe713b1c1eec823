"""What a fit request must satisfy before any work: options, samples, excitation.

Every check raises :class:`~eapopt.errors.IdentificationError` with a one-line message
naming the problem.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from eapopt._util.memory_budget import check_memory
from eapopt.data.iodata import IOData
from eapopt.errors import IdentificationError
from eapopt.identification.excitation import Excitation
from eapopt.identification.orders import named_orders

__all__ = ["MAX_PEM_PARAMETERS", "check_options", "check_request"]

#: Largest number of parameters of an iterative (CasADi) PEM problem; ARX/AR have no limit.
MAX_PEM_PARAMETERS = 150


def check_options(structure: str, focus: str, initial: str, max_iter: int,
                  dc_gain_prior) -> tuple[float, float] | None:
    """Check the options of :func:`~eapopt.identification.fit`; return the DC-gain prior as floats."""
    if focus not in ("prediction", "simulation"):
        raise IdentificationError(f"unknown focus {focus!r}; use 'prediction' or 'simulation'")
    if initial not in ("zero", "estimate"):
        raise IdentificationError(f"unknown initial {initial!r}; use 'zero' or 'estimate'")
    if int(max_iter) < 1:
        raise IdentificationError(f"max_iter must be >= 1, got {max_iter}")
    if dc_gain_prior is None:
        return None
    try:
        g0, gs = (float(v) for v in dc_gain_prior)
    except (TypeError, ValueError):
        raise IdentificationError("dc_gain_prior must be (gain, std)") from None
    if not (gs > 0 and math.isfinite(g0)):
        raise IdentificationError(f"dc_gain_prior std must be positive, got {gs}")
    if structure == "ar":
        raise IdentificationError("an AR model has no input: a DC-gain prior does not apply")
    return (g0, gs)


#: Bytes per sample and parameter (or signal) of a fit: the Jacobian of the predictor, its
#: Gauss-Newton product and the starts' least-squares regressors each hold one double.
FIT_BYTES_PER_VALUE = 4 * 8
#: Signals a fit holds per sample besides the parameters' columns (data, prediction, residuals,
#: the predictor's states, the starts' high-order ARX regressors): a fit was measured to peak at
#: about 1.1 kB per sample for 4 to 19 parameters up to 4e4 samples and at 0.26 kB per sample at
#: 1.6e5, where the long-record path takes over (tests/benchmarks/bench_memory.py); 35 x 4 doubles
#: besides the parameters' cover both.  (Before the operating point's FIR regression formed its
#: normal equations from lagged products, its 300-column regressor alone was 2.4 kB per sample.)
FIT_SIGNALS = 35


def fit_memory_bytes(n_samples: int, n_params: int) -> float:
    """The memory a fit of ``n_samples`` x ``n_params`` needs (bytes), as checked before it starts.

    Parameters
    ----------
    n_samples : int
        Samples of every estimation record together.
    n_params : int
        Parameters of the structure.
    """
    return float(FIT_BYTES_PER_VALUE) * n_samples * (n_params + FIT_SIGNALS)


def check_request(structure: str, o: Mapping[str, int], exps: Sequence[IOData], n_params: int,
                  excitation: Excitation | None) -> None:
    """Enough samples for the parameters, a usable delay, an input that excites the orders.

    ``excitation`` is the inputs' :class:`~.excitation.Excitation` (None: not checked).  The
    input must be persistently exciting of order ``na + nb + nf`` (the spectral count of
    :mod:`.excitation`: ``k`` sinusoids are of order ``2k``, a sweep or noise of every order).
    """
    N = sum(d.n for d in exps)
    nk = o["nk"]
    lag = max(o["na"], o["nk"] + o["nb"] - 1 if o["nb"] else 0, o["nc"], o["nd"], o["nf"])
    orders = tuple(named_orders(structure, o).values())
    for d in exps:
        if nk >= d.n - 1:
            raise IdentificationError(
                f"{d.name or 'data'}: delay nk={nk} leaves no usable samples of the {d.n}-sample record")
    need = max(2 * n_params, n_params + 10) + lag
    if N < need:
        raise IdentificationError(
            f"{structure} orders {orders} have {n_params} parameters (lag {lag}) and need at least {need} samples; "
            f"the data has {N}")
    check_memory(fit_memory_bytes(N, n_params), f"a {structure} fit of {N} samples x {n_params} parameters")
    if structure not in ("ar", "arx") and n_params > MAX_PEM_PARAMETERS:
        raise IdentificationError(
            f"{structure} orders {orders} have {n_params} parameters; a PEM fit takes at most "
            f"{MAX_PEM_PARAMETERS} (fit a high-order ARX by least squares instead)")
    if structure == "ar":
        return
    for d in exps:
        if np.ptp(d.u) <= 1e-12 * max(1.0, float(np.max(np.abs(d.u)))):
            raise IdentificationError(f"{d.name or 'data'}: input u is constant ({d.u[0]:g}); it excites nothing")
    if excitation is not None:
        need_pe = o["nb"] + o["na"] + o["nf"]
        pe = excitation.pe_order
        if pe < need_pe:
            raise IdentificationError(
                f"input is not persistently exciting of order {need_pe}, which {structure} {orders} needs: its "
                f"spectrum has {excitation.n_frequencies} distinct frequenc{'y' if excitation.n_frequencies == 1 else 'ies'}"
                f" at the record's resolution (1/T = {1.0 / max(d.duration for d in exps):.3g} Hz; order {pe}"
                f"{', with its mean' if pe % 2 else ''}; k sinusoids are of order 2k); use a richer or longer input "
                f"(chirp, PRBS, multisine) or lower orders")
