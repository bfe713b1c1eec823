"""The prediction-error NLP: a CasADi one-sample predictor, unrolled, and its solver.

The general model ``A y = q^-nk B/F u + C/D e`` has the one-step predictor, written
as three delay-line recursions (one per filter), for every sample ``t``::

    w(t) = sum_i b_i u(t-nk-i) - sum_i f_i w(t-i)          (F w = q^-nk B u)
    v(t) = y(t) + sum_i a_i y(t-i) - w(t)                   (v = A y - w)
    e(t) = v(t) + sum_i d_i v(t-i) - sum_i c_i e(t-i)       (C e = D v)

``e`` is the prediction error (the residual).  The recursion is written once, as a
CasADi ``SX`` function of (state, [y(t), u(t)], p); CasADi differentiates it and we
carry the forward sensitivities ``S = d(state)/dp`` along, so the same function
returns ``e(t)`` and the exact ``de(t)/dp``.  ``mapaccum`` unrolls it over a block
of samples; blocks are chained through the state, so one compiled function serves
every record length (the last block is zero-padded: padding after the data cannot
change the residuals before it).  Functions are built once per
structure/orders/initial-condition layout and cached, compiled to C when a C compiler is
available; the compiled library is kept in the user cache folder
(:func:`eapopt._util.casadi_backend.compiled`), so a new process loads it instead of compiling again.

The NLP ``min_p  sum_t e(t, p)^2`` (plus optional prior residuals) is solved by a
Gauss-Newton SQP with Levenberg-Marquardt damping (:func:`.solver.gauss_newton`), with box
bounds handled exactly in the step subproblem.  Stability: the predictor filters
``1/C``, ``1/D`` and ``1/F`` must be stable.  Roots of C and D that leave the unit
circle are *reflected* (``z -> 1/conj(z)``), which leaves the noise spectrum
unchanged; F is *constrained*: a step that would put a root of F on or outside the
unit circle is rejected (the damping is raised), because reflecting F would change
the plant.

Initial conditions: ``initial="zero"`` assumes rest before the record;
``initial="estimate"`` adds the effect of the unknown past as free pulse
parameters injected into the recursions (a minimal parameterisation: for
structures without F, one pulse sequence of length ``max(na, nk+nb-1, nc)`` in the
``e`` equation; for OE/BJ one of length ``max(nf, nk+nb-1)`` in the ``w`` equation
and one of length ``max(nc, nd)`` in the ``e`` equation).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from eapopt._util.casadi_backend import ca, compiled_as, jit_allowed

__all__ = [
    "PredictorSpec",
    "Predictor",
    "get_predictor",
    "stable_poly",
    "reflect_poly",
    "jit_available",
]

_BLOCK = 1000
_UNROLL = 10  # samples per expanded inner function (a divisor of _BLOCK)


@dataclass(frozen=True)
class PredictorSpec:
    """Layout of the parameter vector and predictor state (hashable: the cache key)."""

    na: int = 0
    nb: int = 0
    nc: int = 0
    nd: int = 0
    nf: int = 0
    nk: int = 0
    n_pe: int = 0  # initial-condition pulses injected into the e equation
    n_pw: int = 0  # ... into the w equation

    @property
    def n_theta(self) -> int:
        return self.na + self.nb + self.nc + self.nd + self.nf

    @property
    def n_pulse(self) -> int:
        return self.n_pe + self.n_pw

    @property
    def n_p(self) -> int:
        return self.n_theta + self.n_pulse

    @property
    def n_uhist(self) -> int:
        return max(self.nk + self.nb - 1, 0) if self.nb > 0 else 0

    @property
    def n_xe(self) -> int:
        return self.na + self.n_uhist

    @property
    def n_xd(self) -> int:
        return self.nf + self.nd + self.nc + self.n_pe + self.n_pw

    def groups(self) -> tuple[tuple[int, int], ...]:
        """``(first index, length)`` in p of every coefficient group: A, B, C, D, F, then the pulses.

        Within a group the sensitivities are shifts of the first one's (see :func:`_build_step`).
        """
        out, k = [], 0
        for n in (self.na, self.nb, self.nc, self.nd, self.nf, self.n_pe, self.n_pw):
            if n:
                out.append((k, n))
            k += n
        return tuple(out)

    @property
    def n_sens(self) -> int:
        """Sensitivities carried in the state: one per coefficient group."""
        return len(self.groups())

    @property
    def n_z(self) -> int:
        return self.n_xe + self.n_xd + self.n_xd * self.n_sens

    def slices(self) -> dict[str, slice]:
        """Where each polynomial's free coefficients sit in theta."""
        out = {}
        k = 0
        for name, n in (("A", self.na), ("B", self.nb), ("C", self.nc), ("D", self.nd), ("F", self.nf)):
            out[name] = slice(k, k + n)
            k += n
        return out

    def polys(self, theta) -> dict[str, np.ndarray]:
        """The five polynomials (ascending powers of q^-1) from theta."""
        th = np.asarray(theta, dtype=float)
        s = self.slices()
        one = np.ones(1)
        return {
            "A": np.concatenate((one, th[s["A"]])),
            "B": th[s["B"]].copy() if self.nb else np.zeros(1),
            "C": np.concatenate((one, th[s["C"]])),
            "D": np.concatenate((one, th[s["D"]])),
            "F": np.concatenate((one, th[s["F"]])),
        }

    def theta_from(self, A=(1.0,), B=(0.0,), C=(1.0,), D=(1.0,), F=(1.0,)) -> np.ndarray:
        """theta from polynomials (padded/truncated to the spec's orders)."""

        def take(p, n, monic):
            p = np.asarray(p, dtype=float)
            p = p[1:] if monic else p
            out = np.zeros(n)
            m = min(n, len(p))
            out[:m] = p[:m]
            return out

        return np.concatenate([
            take(A, self.na, True), take(B, self.nb, False), take(C, self.nc, True),
            take(D, self.nd, True), take(F, self.nf, True),
        ])


def _shift_in(new, buf):
    if buf.numel() == 0:
        return buf
    if buf.numel() == 1:
        return new
    return ca.vertcat(new, buf[:-1])


def _build_step(spec: PredictorSpec):
    """The one-sample predictor with forward sensitivities, as an SX Function.

    Only the sensitivities to the *first* coefficient of each group (a1, b0, c1, d1, f1, the
    first pulse of each register) are carried: every regressor of the predictor is zero
    before the record starts (rest, and pulses injected from t = 0), so ``de(t)/da_i`` is
    ``de(t - i + 1)/da_1`` and the other columns of the Jacobian are shifts
    (:meth:`Predictor.run` assembles them).  This carries ``n_xd x n_sens`` numbers per
    sample instead of ``n_xd x n_p``.
    """
    SX = ca.SX
    th = SX.sym("p", spec.n_p)
    xe = SX.sym("xe", spec.n_xe)
    xd = SX.sym("xd", spec.n_xd)
    S = SX.sym("S", spec.n_xd, spec.n_sens)
    dat = SX.sym("d", 2)
    yt, ut = dat[0], dat[1]
    buf = _buffers(spec, xe, xd)
    w, v, e = _step_equations(spec, th, buf, yt, ut)
    xe_n, xd_n = _next_state(spec, buf, yt, ut, w, v, e)
    first = [g[0] for g in spec.groups()]
    if spec.n_xd:
        S_n = ca.mtimes(ca.jacobian(xd_n, xd), S) + ca.jacobian(xd_n, th)[:, first]
        de = ca.mtimes(ca.jacobian(e, xd), S) + ca.jacobian(e, th)[:, first]
    else:
        S_n = SX(0, spec.n_sens)
        de = ca.jacobian(e, th)[:, first]
    z = ca.vertcat(xe, xd, ca.vec(S))
    z_n = ca.vertcat(xe_n, xd_n, ca.vec(S_n))
    out = ca.densify(ca.vertcat(e, de.T))
    # dense outputs: the buffers below are dense numpy arrays
    return ca.Function("pem_step", [z, dat, th], [ca.densify(z_n), out])


def _buffers(spec: PredictorSpec, xe, xd) -> dict:
    """The delay lines in the state: past y and u (xe); past w, v, e and the pulse registers (xd)."""
    buf = {"y": xe[: spec.na], "u": xe[spec.na:]}
    o = 0
    for name, n in (("w", spec.nf), ("v", spec.nd), ("e", spec.nc), ("pe", spec.n_pe), ("pw", spec.n_pw)):
        buf[name] = xd[o:o + n]
        o += n
    return buf


def _step_equations(spec: PredictorSpec, th, buf: dict, yt, ut):
    """w, v and the prediction error e of one sample (the three recursions of the module docstring)."""
    sl = spec.slices()
    a, b, c, d, f = (th[sl[k]] for k in "ABCDF")
    w = ca.SX(0)
    if spec.nb:
        uall = ca.vertcat(ut, buf["u"])
        for i in range(spec.nb):
            w = w + b[i] * uall[spec.nk + i]
    for i in range(spec.nf):
        w = w - f[i] * buf["w"][i]
    if spec.n_pw:
        w = w + buf["pw"][0]
    v = yt - w
    for i in range(spec.na):
        v = v + a[i] * buf["y"][i]
    e = v
    for i in range(spec.nd):
        e = e + d[i] * buf["v"][i]
    for i in range(spec.nc):
        e = e - c[i] * buf["e"][i]
    if spec.n_pe:
        e = e + buf["pe"][0]
    return w, v, e


def _next_state(spec: PredictorSpec, buf: dict, yt, ut, w, v, e):
    """(xe, xd) of the next sample: every delay line shifted, the pulse registers advanced."""
    SX = ca.SX
    xe_next = []
    if spec.na:
        xe_next.append(_shift_in(yt, buf["y"]))
    if spec.n_uhist:
        xe_next.append(ca.vertcat(ut, buf["u"])[: spec.n_uhist])
    xd_next = []
    for n, new, name in ((spec.nf, w, "w"), (spec.nd, v, "v"), (spec.nc, e, "e")):
        if n:
            xd_next.append(_shift_in(new, buf[name]))
    for n, name in ((spec.n_pe, "pe"), (spec.n_pw, "pw")):
        if n:
            xd_next.append(ca.vertcat(buf[name][1:], SX(0)) if n > 1 else SX(0))
    xe_n = ca.vertcat(*xe_next) if xe_next else SX(0, 1)
    xd_n = ca.vertcat(*xd_next) if xd_next else SX(0, 1)
    return xe_n, xd_n


_JIT_STATE: dict[str, object] = {"ok": None}
_LOCK = threading.Lock()


def jit_available() -> bool:
    """True when CasADi can JIT-compile (a C compiler is on PATH and not disabled)."""
    if _JIT_STATE["ok"] is False:
        return False
    return jit_allowed()


def _block_function(spec: PredictorSpec, B: int) -> "ca.Function":
    """The predictor over a block of ``B`` samples: ``(state, [y; u] block, p) -> (state at the end, [e, de/dp])``."""
    step = _build_step(spec)
    z = ca.MX.sym("z", spec.n_z)
    D = ca.MX.sym("D", 2, B)
    p = ca.MX.sym("p", spec.n_p)
    # a few samples unrolled into one SX function (expanded), then mapped over the block: the
    # generated code runs about 1.5x faster per sample than mapping the one-sample step
    inner = step.mapaccum("pem_inner", _UNROLL).expand() if B % _UNROLL == 0 else step
    acc = inner.mapaccum("pem_block", B // _UNROLL if inner is not step else B)
    zs, ej = acc(z, D, ca.repmat(p, 1, B))
    zs, ej = ca.densify(zs), ca.densify(ej)
    return ca.Function("pem_blk", [z, D, p], [zs[:, -1], ej])


class Predictor:
    """Residuals and exact Jacobian of the one-step predictor for one spec.

    ``run(y, u, p)`` returns ``(e, J)`` with ``e`` of shape (N,) and ``J`` of shape
    (N, n_p).  The block function is evaluated through CasADi's buffer interface
    into preallocated numpy arrays (no DM conversions).
    """

    def __init__(self, spec: PredictorSpec, block: int = _BLOCK, jit: bool | None = None):
        t0 = time.perf_counter()
        self.spec = spec
        self.block = B = int(block)
        jit = jit_available() if jit is None else bool(jit)
        fun = None
        self.jit = False
        if jit:
            try:  # C code compiled once per machine and cached on disk (eapopt._util.cache), found by the
                # spec and this module's source: a new process loads it without building the function
                fun = compiled_as("pem_blk", __file__, f"{spec!r}|{B}|{_UNROLL}", lambda: _block_function(spec, B))
                self.jit = True
            except Exception:  # pragma: no cover - depends on the toolchain
                _JIT_STATE["ok"] = False
                fun = None
        if fun is None:
            fun = _block_function(spec, B)
        self.function = fun
        self._z_in = np.zeros(spec.n_z)
        self._d_in = np.zeros(2 * B)
        self._p_in = np.zeros(spec.n_p)
        self._z_out = np.zeros(spec.n_z)
        self._ej_out = np.zeros((1 + spec.n_sens) * B)
        self._buf, self._call = fun.buffer()
        self._buf.set_arg(0, memoryview(self._z_in))
        self._buf.set_arg(1, memoryview(self._d_in))
        self._buf.set_arg(2, memoryview(self._p_in))
        self._buf.set_res(0, memoryview(self._z_out))
        self._buf.set_res(1, memoryview(self._ej_out))
        self._lock = threading.Lock()
        self.build_time_s = time.perf_counter() - t0

    def initial_state(self, pulses=None) -> np.ndarray:
        """State at t = 0: zero past, pulse registers holding the pulse parameters."""
        sp = self.spec
        z = np.zeros(sp.n_z)
        if sp.n_pulse:
            S = np.zeros((sp.n_xd, sp.n_sens))
            r0 = sp.nf + sp.nd + sp.nc
            col = {g[0]: j for j, g in enumerate(sp.groups())}
            if sp.n_pe:  # the first register of each pulse group holds its first pulse
                S[r0, col[sp.n_theta]] = 1.0
            if sp.n_pw:
                S[r0 + sp.n_pe, col[sp.n_theta + sp.n_pe]] = 1.0
            if pulses is not None:
                z[sp.n_xe + r0: sp.n_xe + r0 + sp.n_pulse] = pulses
            z[sp.n_xe + sp.n_xd:] = S.reshape(-1, order="F")
        return z

    def pack(self, y, u) -> np.ndarray:
        """``[y, u]`` interleaved and zero-padded to whole blocks (what :meth:`run_packed` reads)."""
        y = np.asarray(y, dtype=float)
        u = np.asarray(u, dtype=float)
        N = y.size
        data = np.zeros((-(-N // self.block) * self.block, 2))
        data[:N, 0] = y
        data[:N, 1] = u
        data.setflags(write=False)
        return data

    def run(self, y, u, p) -> tuple[np.ndarray, np.ndarray]:
        """Residuals e (N,) and Jacobian de/dp (N, n_p) of one experiment."""
        return self.run_packed(self.pack(y, u), np.asarray(y).size, p)

    def run_packed(self, data: np.ndarray, N: int, p) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`run` on data packed by :meth:`pack` (a problem packs its experiments once)."""
        out = self.run_base(data, N, p)
        return out[:, 0].copy(), shifted_columns(out[:, 1:], self.spec.groups(), self.spec.n_p)

    def run_base(self, data: np.ndarray, N: int, p) -> np.ndarray:
        """``[e, one Jacobian column per coefficient group]`` (N, 1 + n_sens) of packed data: the
        residuals and what :func:`shifted_columns` makes the Jacobian of (``1 + n_sens`` numbers a sample)."""
        sp = self.spec
        B = self.block
        nrow = 1 + sp.n_sens
        nblk = data.shape[0] // B
        flat_d = data.reshape(-1)
        out = np.empty((nblk * B, nrow))
        flat_o = out.reshape(-1)
        with self._lock:
            self._p_in[:] = p
            self._z_in[:] = self.initial_state(np.asarray(p, float)[sp.n_theta:])
            buf = self._buf
            for k in range(nblk):
                buf.set_arg(1, memoryview(flat_d[2 * B * k: 2 * B * (k + 1)]))
                buf.set_res(1, memoryview(flat_o[nrow * B * k: nrow * B * (k + 1)]))
                self._call()
                self._z_in[:] = self._z_out
            buf.set_arg(1, memoryview(self._d_in))
            buf.set_res(1, memoryview(self._ej_out))
        return out[:N]


def shifted_columns(base: np.ndarray, groups, n_p: int) -> np.ndarray:
    """The full Jacobian (N, n_p) from one column per group: column i of a group is its first shifted by i."""
    N = base.shape[0]
    J = np.zeros((N, n_p), order="F")  # column writes are contiguous
    for j, (g0, n) in enumerate(groups):
        J[:, g0] = base[:, j]
        for i in range(1, min(n, N)):
            J[i:, g0 + i] = base[: N - i, j]
    return J


@lru_cache(maxsize=64)
def _cached_predictor(spec: PredictorSpec, jit: bool) -> Predictor:
    return Predictor(spec, jit=jit)


def get_predictor(spec: PredictorSpec) -> Predictor:
    """The cached :class:`Predictor` for ``spec`` (built on first use)."""
    with _LOCK:
        return _cached_predictor(spec, jit_available())


# ----------------------------------------------------------------- stability
def reflect_poly(p, radius: float = 1.0) -> np.ndarray:
    """Monic polynomial (ascending q^-1) with roots outside ``radius`` reflected inside.

    Reflection ``z -> 1/conj(z)`` keeps ``|C(e^jw)|`` up to a constant gain, so the
    noise spectrum (hence the predictor's asymptotic cost) is unchanged.
    """
    p = np.asarray(p, dtype=float)
    if p.size <= 1:
        return p.copy()
    r = np.roots(p)
    bad = np.abs(r) >= radius
    if not np.any(bad):
        return p.copy()
    r = r.astype(complex)
    r[bad] = 1.0 / np.conj(r[bad])
    # keep away from the unit circle itself
    mag = np.abs(r)
    r = np.where(mag > 0.9999, r / mag * 0.9999, r)
    q = np.real(np.poly(r))
    return q


def stable_poly(p, margin: float = 0.0) -> bool:
    """True when all roots (in z) of the monic polynomial ``p`` lie inside |z| < 1 - margin.

    Schur-Cohn step-down test (reflection coefficients |k| < 1) on the polynomial
    with roots scaled by ``1/(1 - margin)``; no root finding.
    """
    a = np.asarray(p, dtype=float)
    if a.size <= 1:
        return True
    if not np.all(np.isfinite(a)):
        return False
    rho = 1.0 - margin
    a = a / a[0] * rho ** -np.arange(a.size)
    for i in range(a.size - 1, 0, -1):
        k = a[i]
        if abs(k) >= 1.0:
            return False
        a = (a[:i] - k * a[i:0:-1]) / (1.0 - k * k)
    return True


# the solver lives in .solver; its names stay importable from here
from eapopt.identification.solver import GNResult, gauss_newton  # noqa: E402, F401
