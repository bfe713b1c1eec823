"""Linear filtering ``y = B(q^-1) / A(q^-1) x``, without ``scipy.signal``.

``scipy.signal`` imports ``scipy.stats`` (half a second); the fits and simulations need its
``lfilter`` only.  Here the FIR part ``B x`` is a sum of shifted copies of ``x`` and the
recursive part ``A y = B x`` the forward substitution of a lower-triangular banded Toeplitz
system (LAPACK ``dtbtrs``): the same recursion ``y(t) = (B x)(t) - a_1 y(t-1) - ...`` from
rest that ``lfilter`` runs, with memory ``len(a)`` numbers per sample.  That substitution takes
about three times ``lfilter``'s time per sample, so a record of :data:`LONG_RECORD` samples or
more is filtered by ``scipy.signal.lfilter`` itself, imported then: its import is paid back there.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dtbtrs

__all__ = ["lfilter", "LONG_RECORD"]

#: Records at least this long are filtered by ``scipy.signal.lfilter``.
LONG_RECORD = 100_000


def lfilter(b, a, x, axis: int = -1) -> np.ndarray:
    """Filter ``x`` along ``axis`` by ``B/A`` from rest (``scipy.signal.lfilter(b, a, x, axis)``).

    Parameters
    ----------
    b : array_like
        Numerator coefficients, ascending powers of ``q^-1``.
    a : array_like
        Denominator coefficients, ascending powers of ``q^-1``; ``a[0]`` must be non-zero.
    x : array_like
        The signal (1-D, or N-D filtered along ``axis``).
    axis : int
        The time axis of ``x``.

    Returns
    -------
    numpy.ndarray
        The filtered signal, of the shape of ``x`` (float).

    Raises
    ------
    ValueError
        ``a`` empty or ``a[0] = 0``.
    """
    if np.shape(x)[axis] >= LONG_RECORD:
        from scipy.signal import lfilter as _lfilter

        return _lfilter(b, a, np.asarray(x, float), axis=axis)
    b = np.atleast_1d(np.asarray(b, float))
    a = np.atleast_1d(np.asarray(a, float))
    if a.size == 0 or a[0] == 0:
        raise ValueError("lfilter: a[0] must be non-zero")
    b, a = b / a[0], np.trim_zeros(a / a[0], "b")
    xm = np.moveaxis(np.asarray(x, float), axis, 0)
    shape = xm.shape
    x2 = xm.reshape(shape[0], -1)
    N = x2.shape[0]
    w = np.zeros_like(x2)
    for k in range(min(b.size, N)):
        if b[k] != 0:
            w[k:] += b[k] * x2[: N - k]
    if a.size > 1 and N:
        band = np.repeat(a[:, None], N, axis=1)
        w, info = dtbtrs(band, w, uplo="L", overwrite_b=1)
        if info != 0:  # pragma: no cover - a[0] = 1 keeps the system regular
            raise ValueError(f"lfilter: LAPACK dtbtrs failed (info {info})")
    return np.moveaxis(w.reshape(shape), 0, axis)
