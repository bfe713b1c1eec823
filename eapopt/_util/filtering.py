"""Linear filtering ``y = B(q^-1) / A(q^-1) x``, without ``scipy``.

The fits and simulations need ``scipy.signal.lfilter`` only, and ``scipy.signal`` imports
``scipy.stats`` (half a second), ``scipy.linalg`` a quarter of one (its array-API layer).  Here
the FIR part ``B x`` is a sum of shifted copies of ``x`` (numpy) and the recursive part
``A y = B x`` the recursion ``y(t) = (B x)(t) - a_n y(t-n) - ... - a_1 y(t-1)`` from rest, the
forward substitution of the lower-triangular banded Toeplitz system ``A y = B x`` term by term
in the order LAPACK's banded solve (``dtbtrs``) takes them: the results are ``dtbtrs``'s to the
last bit up to order 16.

The recursion is a CasADi function over blocks of :data:`BLOCK` samples (CasADi is on the fit
path already), compiled to C once per machine and loaded from the cache folder
(:func:`eapopt._util.casadi_backend.compiled_group`), interpreted when there is no C compiler
(or ``EAPOPT_JIT=0``).  One function serves every order up to its own (:data:`ORDERS`: the
missing coefficients are zeros, and an output that overflowed is computed again at its own
order, where ``0 * inf`` does not make a nan); the functions of those orders are compiled into
one library.  Compiled, it takes about half the time of the banded solve at 7,500 samples and
twice that of ``scipy.signal.lfilter``, whose import is paid back on records of
:data:`LONG_RECORD` samples or more: those are filtered by it.
"""

from __future__ import annotations

import threading
from functools import lru_cache

import numpy as np

__all__ = ["lfilter", "LONG_RECORD", "BLOCK", "ORDERS"]

#: Records at least this long are filtered by ``scipy.signal.lfilter``.
LONG_RECORD = 100_000
#: Samples per call of the recursion.
BLOCK = 1000
#: The orders of the recursion functions: an order up to one of them is served by it; a higher
#: one by a function of the next multiple of the last.
ORDERS = (4, 16)
_UNROLL = 50  # samples per step of the generated loop (a divisor of BLOCK)
_FLAGS = ("-O2", "-ffp-contract=off")  # a multiply and a subtraction, each rounded, on every platform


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
    b, a = b / a[0], a / a[0]
    a = a[: np.flatnonzero(a)[-1] + 1]  # trailing zeros trimmed (numpy.trim_zeros costs more than a short filter)
    x = np.asarray(x, float)
    one_d = x.ndim == 1 and axis in (0, -1)
    xm = x if one_d else np.moveaxis(x, axis, 0)
    shape = xm.shape
    x2 = xm.reshape(shape[0], -1)
    N = x2.shape[0]
    w = np.zeros_like(x2)
    for k in range(min(b.size, N)):
        if b[k] != 0:
            w[k:] += b[k] * x2[: N - k]
    n = a.size - 1
    if n and w.size:
        y = _recursion(_order(n), True)(a[1:], w)
        if _order(n) != n and not np.all(np.isfinite(y)):
            # an overflow met a missing (zero) coefficient: 0 * inf is nan where the recursion of order n has inf
            y = _recursion(n, False)(a[1:], w)
        w = y
    return w.reshape(shape) if one_d else np.moveaxis(w.reshape(shape), 0, axis)


def _order(n: int) -> int:
    """The order of the recursion function that serves order ``n``."""
    for m in ORDERS:
        if n <= m:
            return m
    return -(-n // ORDERS[-1]) * ORDERS[-1]


def _block_function(n: int):
    """The recursion of order ``n`` over one block: ``(state, w, a) -> (state at the end, y)``.

    ``state`` holds ``y(t-1), ..., y(t-n)``; ``a`` holds ``a_1, ..., a_n``; ``w`` is ``(B x)``
    over the block.  The terms are subtracted from the highest lag down (``dtbtrs``'s order).
    """
    from eapopt._util.casadi_backend import ca

    SX = ca.SX
    s, w, a = SX.sym("s", n), SX.sym("w", 1, _UNROLL), SX.sym("a", n)
    past = [s[k] for k in range(n)]
    ys = []
    for j in range(_UNROLL):
        y = w[j]
        for k in range(n - 1, -1, -1):
            y = y - a[k] * past[k]
        past = [y] + past[:-1]
        ys.append(y)
    inner = ca.Function("lfilter_inner", [s, w, a], [ca.vertcat(*past), ca.horzcat(*ys)])
    loop = inner.mapaccum("lfilter_loop", BLOCK // _UNROLL)
    S, W, A = ca.MX.sym("s", n), ca.MX.sym("w", 1, BLOCK), ca.MX.sym("a", n)
    end, Y = loop(S, W, ca.repmat(A, 1, BLOCK // _UNROLL))
    return ca.Function(f"lfilter{n}", [S, W, A], [end[:, -1], Y])


class _Recursion:
    """The recursion of order ``n`` on numpy columns, block by block through CasADi's buffers."""

    def __init__(self, n: int, compile: bool):
        from eapopt._util.casadi_backend import compiled_as, jit_allowed

        self.n = n
        fun, self.compiled = None, False
        if compile and jit_allowed():
            try:
                fun = (_compiled_orders()[ORDERS.index(n)] if n in ORDERS else
                       compiled_as(f"lfilter{n}", __file__, f"{n}|{BLOCK}|{_UNROLL}", lambda: _block_function(n),
                                   _FLAGS))
                self.compiled = True
            except RuntimeError:  # pragma: no cover - depends on the toolchain
                fun = None
        self.function = fun if fun is not None else _block_function(n)
        self._s, self._a, self._end = np.zeros(n), np.zeros(n), np.zeros(n)
        self._w, self._y = np.zeros(BLOCK), np.zeros(BLOCK)
        self._buf, self._call = self.function.buffer()
        self._buf.set_arg(0, memoryview(self._s))
        self._buf.set_arg(2, memoryview(self._a))
        self._buf.set_res(0, memoryview(self._end))
        self._buf.set_arg(1, memoryview(self._w))  # each block is copied in and out: cheaper than re-binding
        self._buf.set_res(1, memoryview(self._y))
        self._lock = threading.Lock()

    def __call__(self, a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``y`` with ``y(t) = w(t) - sum_k a_k y(t-k)`` from rest, for each column of ``w`` (N, m)."""
        N, m = w.shape
        Y = np.empty((N, m))
        with self._lock:
            self._a[:] = 0.0
            self._a[: a.size] = a
            w_in, y_out, s, end = self._w, self._y, self._s, self._end
            for j in range(m):
                s[:] = 0.0
                col, out = w[:, j], Y[:, j]
                for k0 in range(0, N, BLOCK):
                    k1 = min(N, k0 + BLOCK)
                    w_in[: k1 - k0] = col[k0:k1]
                    w_in[k1 - k0:] = 0.0
                    self._call()
                    out[k0:k1] = y_out[: k1 - k0]
                    s[:] = end
            if self._buf.ret() != 0:  # pragma: no cover - the function has no failure mode
                raise RuntimeError("lfilter: the CasADi recursion failed to evaluate")
        return Y


@lru_cache(maxsize=1)
def _compiled_orders():
    """The functions of the orders :data:`ORDERS`, compiled into one library (one compilation on a new machine)."""
    from eapopt._util.casadi_backend import compiled_group

    return compiled_group("lfilter", tuple(f"lfilter{n}" for n in ORDERS), __file__, f"{ORDERS}|{BLOCK}|{_UNROLL}",
                          lambda: tuple(_block_function(n) for n in ORDERS), _FLAGS)


@lru_cache(maxsize=None)
def _recursion(n: int, compile: bool) -> _Recursion:
    """The recursion of order ``n``, compiled when ``compile`` and compiled functions are allowed."""
    return _Recursion(n, compile)
