"""Starting points of the PEM multi-start (the strategies of docs/identification.md).

========  ==================================================================
``arx``   least-squares ARX plant (and, for BJ, a Hannan-Rissanen noise model)
``iv``    instrumental variables refined from the ARX plant
``hoarx`` Hannan-Rissanen: a high-order ARX, reduced to the orders
``lower``  continuation in the order: a fit one order lower, plus a cancelled pole/zero pair
          at +0.9 and (a second start) at -0.9
``regarx`` a kernel-regularised ARX (TC prior, empirical Bayes) reduced to the orders by equation
          error on its noise-free output, noise by Hannan-Rissanen
``sm``     the same regularised ARX reduced by Steiglitz-McBride (output error)
``armax`` (OE, BJ) the plant of an ARMAX fit of the same order
``random`` random perturbations of the best minimum (:func:`perturb`, added by the caller)
========  ==================================================================

A user may also give :class:`~eapopt.models.polynomial.PolynomialModel` instances or theta vectors.
The ``lower`` and ``armax`` strategies fit a smaller problem first; the fitting function
is passed in (``sub_fit``), so this module does not depend on :mod:`.fitting`.
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from eapopt._util.filtering import lfilter
from eapopt.errors import IdentificationError
from eapopt.identification.linear import (
    arx_ls,
    high_order,
    hr_arma,
    hr_armax,
    iv_estimate,
    reduce_plant,
    regularized_arx,
    stabilize,
    steiglitz_mcbride,
)
from eapopt.identification.orders import ORDER_FORMS, param_names
from eapopt.identification.pem_problem import PEMProblem
from eapopt.models.polynomial import PolynomialModel

__all__ = ["START_STRATEGIES", "DEFAULT_STARTS", "start_names", "start_points", "perturb"]

#: Named starting strategies of the PEM multi-start (see docs/identification.md).
START_STRATEGIES = ("arx", "iv", "hoarx", "lower", "regarx", "sm", "armax", "random")
#: The default set, chosen by the multi-start study in docs/identification.md.
DEFAULT_STARTS: Mapping[str, tuple[str, ...]] = {
    "armax": ("hoarx", "lower", "regarx", "sm"),
    "oe": ("hoarx", "lower", "regarx", "sm", "armax"),
    "bj": ("hoarx", "lower", "regarx", "sm", "armax"),
}
#: The starts of the fits a strategy runs inside (a smaller problem: no continuation, no random).
INNER_STARTS = ("hoarx", "regarx")

#: ``sub_fit(experiments, structure, orders, **options) -> FitResult``, i.e. :func:`~.fitting.fit`.
SubFit = Callable[..., object]


def start_names(structure: str, starts) -> tuple:
    """The sequence of starts ``fit(starts=...)`` asks for ("auto": :data:`DEFAULT_STARTS`)."""
    if isinstance(starts, np.ndarray):
        names = (starts,)
    elif isinstance(starts, str) and starts == "auto":
        names = DEFAULT_STARTS.get(structure, ("arx",))
    elif isinstance(starts, (str, PolynomialModel)):
        names = (starts,)
    else:
        names = tuple(starts)
    if structure in ("ar", "arx"):
        names = tuple(n for n in names if not (isinstance(n, str) and n in ("armax",))) or ("arx",)
    return names


def start_points(prob: PEMProblem, names: Sequence, max_iter: int, sub_fit: SubFit) -> list[tuple[str, np.ndarray]]:
    """``(name, theta)`` of every deterministic start in ``names`` (``random`` is skipped).

    Raises
    ------
    IdentificationError
        An unknown strategy name, a user model of another structure or orders, a theta
        of the wrong length, an unstable user start.
    """
    builder = _Starts(prob, max_iter, sub_fit)
    out: list[tuple[str, np.ndarray]] = []
    for nm in names:
        if isinstance(nm, PolynomialModel):
            out.append((nm.name or "user model", _theta_from_model(prob, nm)))
            continue
        if isinstance(nm, (np.ndarray, list, tuple)) and not isinstance(nm, str):
            out.append(("user theta", _user_theta(prob, nm)))
            continue
        build = _Starts.STRATEGIES.get(nm) if isinstance(nm, str) else None
        if build is None:
            raise IdentificationError(f"unknown start {nm!r}; use {', '.join(START_STRATEGIES)}, a model or a theta")
        th = build(builder)
        if isinstance(th, list):  # a strategy with several points: [(name, theta)]
            out += th
        elif th is not None:
            out.append((nm, th))
    return out


class _Starts:
    """The named strategies for one problem (the ARX plant is computed once and shared)."""

    def __init__(self, prob: PEMProblem, max_iter: int, sub_fit: SubFit):
        self.prob = prob
        self.max_iter = max_iter
        self.sub_fit = sub_fit
        o = prob.o
        self.npl = o["nf"] if prob.structure in ("oe", "bj") else o["na"]  # order of the plant's denominator
        self._arx = None
        self._reg = None

    def arx_plant(self):
        """(A, B) of the least-squares ARX fit with the plant's orders (cached)."""
        if self._arx is None:
            o = self.prob.o
            th = arx_ls(self.prob.exps, self.npl, o["nb"], o["nk"])
            self._arx = (np.r_[1.0, th[:self.npl]], th[self.npl:])
        return self._arx

    def theta_from_plant(self, A, B, C=(1.0,), D=(1.0,)):
        """theta of a plant B/A (B/F for OE and BJ, with F = A stabilised) and a noise model."""
        sp = self.prob.spec
        if self.prob.structure in ("oe", "bj"):
            return sp.theta_from(B=B, F=stabilize(A), C=C, D=D)
        return sp.theta_from(A=A, B=B, C=C, D=D)

    def noise_for(self, A, B, armax: bool = False):
        """C (and D) for BJ from the plant's output error v; with ``armax``, C of ARMAX from ``A v``."""
        prob = self.prob
        if prob.structure != "bj" and not (armax and prob.structure == "armax" and prob.o["nc"]):
            return (1.0,), (1.0,)
        nk = prob.o["nk"]
        vs = [d.y - lfilter(np.r_[np.zeros(nk), B], stabilize(A), d.u) for d in prob.exps]
        if prob.structure == "armax":  # A y = B u + C e: A v = C e, an MA(nc)
            return hr_arma([lfilter(A, [1.0], v) for v in vs], prob.o["nc"], 0)[0], (1.0,)
        return hr_arma(vs, prob.o["nc"], prob.o["nd"])

    def arx(self):
        A, B = self.arx_plant()
        C, D = self.noise_for(A, B)
        return self.theta_from_plant(A, B, C, D)

    def iv(self):
        o = self.prob.o
        A0, B0 = self.arx_plant()
        A, B = iv_estimate(self.prob.exps, self.npl, o["nb"], o["nk"], A0, B0)
        C, D = self.noise_for(A, B)
        return self.theta_from_plant(A, B, C, D)

    def hoarx(self):
        prob, o = self.prob, self.prob.o
        if prob.structure == "armax":
            A, B, C = hr_armax(prob.exps, o["na"], o["nb"], o["nc"], o["nk"])
            return prob.spec.theta_from(A=A, B=B, C=C)
        N = sum(d.n for d in prob.exps)
        nh = high_order(N, o["nb"] + o["nf"])
        th = arx_ls(prob.exps, nh, nh, o["nk"])
        B, F = reduce_plant(prob.exps, o["nb"], o["nf"], o["nk"], np.r_[1.0, th[:nh]], th[nh:])
        C, D = self.noise_for(F, B)
        return prob.spec.theta_from(B=B, F=F, C=C, D=D)

    def armax(self):
        """(OE, BJ) continuation: the plant of an ARMAX(nf, nb, nf, nk) fit."""
        prob, o = self.prob, self.prob.o
        if prob.structure not in ("oe", "bj"):
            return None
        r = self.sub_fit(prob.exps, "armax", (o["nf"], o["nb"], o["nf"], o["nk"]), starts=INNER_STARTS,
                         n_random=0, initial="zero", focus="prediction", diagnostics=False, max_iter=self.max_iter)
        A, B = np.asarray(r.model.A), np.asarray(r.model.B)
        C, D = self.noise_for(A, B)
        return self.theta_from_plant(A, B, C, D)

    def lower(self):
        return _lower_order_start(self.prob, self.max_iter, self.sub_fit)

    def regularized(self):
        """(A, B) of the TC-regularised ARX of order ``max(10, 2 x the largest order)`` (cached: the
        continuation's lower-order fit of the same data usually needs the same one)."""
        if self._reg is None:
            o = self.prob.o
            n = max(10, 2 * max(self.npl, o["nb"] - 1, o["nc"], o["nd"]))
            self._reg = _regularized_cached(_digest(self.prob.exps), n, o["nk"], self.prob.exps)
        return self._reg

    def regarx(self):
        """The regularised ARX reduced by equation error on its own noise-free output
        (:func:`~.linear.reduce_plant`); the noise model by Hannan-Rissanen."""
        prob, o = self.prob, self.prob.o
        Ah, Bh = self.regularized()
        B, F = reduce_plant(prob.exps, o["nb"], self.npl, o["nk"], Ah, Bh)
        C, D = self.noise_for(F, B, armax=True)
        return self.theta_from_plant(F, B, C, D)

    def sm(self):
        """The regularised ARX reduced by Steiglitz-McBride on its own noise-free output."""
        prob, o = self.prob, self.prob.o
        Ah, Bh = self.regularized()
        num = np.r_[np.zeros(o["nk"]), Bh]
        sims = [d.replace(y=lfilter(num, stabilize(Ah), d.u)) for d in prob.exps]
        B, F = steiglitz_mcbride(sims, o["nb"], self.npl, o["nk"])
        C, D = self.noise_for(F, B, armax=True)
        return self.theta_from_plant(F, B, C, D)

    def random(self):
        return None  # added after the deterministic starts have run

    STRATEGIES: Mapping[str, Callable[[_Starts], np.ndarray | None]] = {
        "arx": arx, "iv": iv, "hoarx": hoarx, "lower": lower, "regarx": regarx, "sm": sm, "armax": armax,
        "random": random,
    }


_REG_CACHE: dict = {}


def _digest(exps) -> str:
    """A content hash of the experiments' u and y (the cache key of the regularised ARX)."""
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    for d in exps:
        h.update(np.ascontiguousarray(d.u).tobytes())
        h.update(np.ascontiguousarray(d.y).tobytes())
    return h.hexdigest()


def _regularized_cached(key: str, n: int, nk: int, exps):
    """:func:`~.linear.regularized_arx` remembered for the last few data sets (a small FIFO cache)."""
    k = (key, n, nk)
    if k not in _REG_CACHE:
        if len(_REG_CACHE) >= 8:
            _REG_CACHE.pop(next(iter(_REG_CACHE)))
        _REG_CACHE[k] = regularized_arx(exps, n, nk)
    return _REG_CACHE[k]


def _lower_order_start(prob: PEMProblem, max_iter: int, sub_fit: SubFit, poles: Sequence[float] = (0.9, -0.9)):
    """Continuation in the order: fit one order lower, then add a pole and a zero at each of ``poles``.

    The extra pole/zero pair starts exactly cancelled (the predictor is unchanged) and
    the optimiser moves it; one start per position of the pair (a slow one at +0.9 and
    one near Nyquist at -0.9), named ``lower(+0.9)`` and ``lower(-0.9)``.  None when the
    orders have no lower order.
    """
    s, o = prob.structure, prob.o
    kw = dict(starts=INNER_STARTS, n_random=0, diagnostics=False, max_iter=max_iter)
    if s == "armax" and o["na"] >= 2 and o["nb"] >= 2:
        r = sub_fit(prob.exps, s, (o["na"] - 1, o["nb"] - 1, max(o["nc"] - 1, 0), o["nk"]), **kw)
    elif s in ("oe", "bj") and o["nf"] >= 2 and o["nb"] >= 2:
        lo = (o["nb"] - 1, o["nf"] - 1, o["nk"]) if s == "oe" else (o["nb"] - 1, o["nc"], o["nd"], o["nf"] - 1, o["nk"])
        r = sub_fit(prob.exps, s, lo, **kw)
    else:
        return None
    m = r.model
    out = []
    for p0 in poles:
        f = np.array([1.0, -p0])
        if s == "armax":
            C = np.convolve(m.C, f) if o["nc"] >= 1 else np.ones(1)
            th = prob.spec.theta_from(A=np.convolve(m.A, f), B=np.convolve(m.B, f), C=C)
        else:
            th = prob.spec.theta_from(B=np.convolve(m.B, f), F=np.convolve(m.F, f), C=m.C, D=m.D)
        out.append((f"lower({p0:+g})", th))
    return out


def perturb(prob: PEMProblem, theta: np.ndarray, rng, sigma=0.1) -> np.ndarray:
    """Random start: roots of every polynomial moved by ~sigma (stable ones kept stable)."""
    sp = prob.spec
    pol = sp.polys(theta)
    new = {P: _perturb_roots(pol[P], rng, sigma, keep_stable=P != "A") for P in ("A", "C", "D", "F")}
    B = pol["B"] * (1 + sigma * rng.standard_normal(pol["B"].size))
    return sp.theta_from(A=new["A"], B=B, C=new["C"], D=new["D"], F=new["F"])


def _perturb_roots(p: np.ndarray, rng, sigma: float, keep_stable: bool) -> np.ndarray:
    """Monic polynomial with each root (conjugate pairs consistently) moved by ~sigma.

    Roots inside the unit circle stay inside radius 0.999; so do all roots when
    ``keep_stable`` (the noise and F polynomials).
    """
    if p.size <= 1:
        return p
    r = np.roots(p).astype(complex)
    # perturb conjugate pairs consistently: perturb upper-half/real roots, mirror
    out = []
    used = np.zeros(r.size, bool)
    for i, z in enumerate(r):
        if used[i]:
            continue
        used[i] = True
        fac = np.exp(sigma * rng.standard_normal()) * np.exp(1j * sigma * rng.standard_normal())
        z2 = z * fac if abs(z.imag) > 1e-12 else complex(z.real * np.exp(sigma * rng.standard_normal()))
        if keep_stable or abs(z) < 1:
            if abs(z2) >= 0.999:
                z2 = z2 / abs(z2) * 0.999
        out.append(z2)
        if abs(z.imag) > 1e-12:
            j = np.argmin(np.abs(r - np.conj(z)) + used * 1e9)
            used[j] = True
            out.append(np.conj(z2))
    return np.real(np.poly(out))


def _user_theta(prob: PEMProblem, nm) -> np.ndarray:
    th = np.asarray(nm, float)
    if th.shape != (prob.n_theta,):
        raise IdentificationError(
            f"initial theta has {th.size} values; {prob.structure} with these orders has {prob.n_theta} "
            f"({', '.join(param_names(prob.spec))})")
    _check_user_start(prob, th, "initial theta")
    return th


def _theta_from_model(prob: PEMProblem, m: PolynomialModel) -> np.ndarray:
    if m.structure != prob.structure:
        raise IdentificationError(f"initial model is {m.structure.upper()}, the fit is {prob.structure.upper()}")
    mo = m.orders
    o = prob.o
    for k in ORDER_FORMS[prob.structure]:
        if mo[k] != o[k]:
            raise IdentificationError(f"initial model has {k}={mo[k]}, the fit has {k}={o[k]}")
    th = prob.spec.theta_from(A=m.A, B=m.B, C=m.C, D=m.D, F=m.F)
    _check_user_start(prob, th, "initial model")
    return th


def _check_user_start(prob: PEMProblem, th: np.ndarray, what: str) -> None:
    pol = prob.spec.polys(th)
    for P in ("C", "D", "F"):
        p = pol[P]
        if p.size > 1:
            r = np.max(np.abs(np.roots(p)))
            if r >= 1.0:
                raise IdentificationError(
                    f"{what} is unstable: {P} has a root at |z| = {r:.4g} >= 1, so the predictor "
                    f"filter 1/{P} diverges; give a start with {P} stable (roots inside the unit circle)")
