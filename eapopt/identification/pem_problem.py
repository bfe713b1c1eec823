"""The prediction-error problem of one structure and orders on a set of experiments.

:class:`PEMProblem` stacks the residuals and Jacobians of every experiment (shared
theta, one set of initial-condition pulses per experiment), admits or rejects trial
points (:meth:`PEMProblem.project`), carries the optional DC-gain prior and box
bounds, and solves from one start with :func:`~.pem.gauss_newton`.
:func:`solve_simulation_focus` is the two-stage solve of ``focus="simulation"``.
"""

from __future__ import annotations

import math

import numpy as np

from eapopt.errors import IdentificationError
from eapopt.identification.linear import stabilize
from eapopt.identification.orders import param_names, pulse_lengths
from eapopt.identification.pem import PredictorSpec, get_predictor, reflect_poly, shifted_columns, stable_poly
from eapopt.identification.solver import GNResult, Gram, gauss_newton
from eapopt.models.polynomial import STRUCTURES, PolynomialModel

__all__ = ["PEMProblem", "fit_pulses", "solve_simulation_focus", "safe_solve", "CHUNK_SAMPLES"]

#: Records longer than this are linearised chunk by chunk (:meth:`PEMProblem.linearize`): the
#: Jacobian exists this many rows at a time, never whole.
CHUNK_SAMPLES = 65_536


class PEMProblem:
    """The PEM problem of one structure/orders on a set of experiments.

    Parameters
    ----------
    structure : str
        Model structure (already validated).
    o : dict
        All six orders (:func:`~.orders.parse_orders`).
    exps : list of IOData
        Estimation experiments, offsets already removed.
    initial : {"zero", "estimate"}
        Rest before the record, or free initial-condition pulses.
    dc_prior : (g0, std), optional
        Gaussian prior on G(1), weighted by the loss at the first start.
    bounds : dict, optional
        ``{parameter name: (lower, upper)}``.
    """

    def __init__(self, structure, o, exps, initial, dc_prior=None, bounds=None):
        self.structure = structure
        self.o = o
        self.exps = exps
        self.initial = initial
        n_pe, n_pw = pulse_lengths(structure, o, initial)
        self.spec = PredictorSpec(o["na"], o["nb"] if structure != "ar" else 0, o["nc"], o["nd"], o["nf"],
                                  o["nk"], n_pe, n_pw)
        self.pred = get_predictor(self.spec)
        self._packed = [self.pred.pack(d.y, d.u) for d in exps]
        sp = self.spec
        self.n_theta = sp.n_theta
        self.n_p = sp.n_theta + sp.n_pulse * len(exps)
        self.N = sum(d.n for d in exps)
        self.dc_prior = dc_prior
        self.bounds = bounds
        self.lam0 = None
        self.lower = self.upper = None
        if bounds:
            self.lower, self.upper = self._box(bounds)

    def _box(self, bounds) -> tuple[np.ndarray, np.ndarray]:
        names = param_names(self.spec)
        lo = -np.inf * np.ones(self.n_p)
        hi = np.inf * np.ones(self.n_p)
        for k, (a, b) in bounds.items():
            if k not in names:
                raise IdentificationError(f"bounds: unknown parameter {k!r}; parameters are {', '.join(names)}")
            lo[names.index(k)] = -np.inf if a is None else float(a)
            hi[names.index(k)] = np.inf if b is None else float(b)
            if lo[names.index(k)] > hi[names.index(k)]:
                raise IdentificationError(f"bounds for {k}: lower {a} > upper {b}")
        return lo, hi

    def p_from_theta(self, theta):
        """The full decision vector: theta and zero initial-condition pulses."""
        return np.r_[np.asarray(theta, float), np.zeros(self.n_p - self.n_theta)]

    def evaluate(self, p):
        """Stacked residuals ``e`` (N,) and Jacobian ``de/dp`` (N, n_p) of every experiment."""
        sp = self.spec
        es, Js = [], []
        th = p[: sp.n_theta]
        for k, d in enumerate(self.exps):
            pk = p if len(self.exps) == 1 else np.concatenate(
                (th, p[sp.n_theta + k * sp.n_pulse: sp.n_theta + (k + 1) * sp.n_pulse]))
            e, J = self.pred.run_packed(self._packed[k], d.n, pk)
            if sp.n_pulse and len(self.exps) > 1:
                Jf = np.zeros((d.n, self.n_p))
                Jf[:, : sp.n_theta] = J[:, : sp.n_theta]
                c0 = sp.n_theta + k * sp.n_pulse
                Jf[:, c0: c0 + sp.n_pulse] = J[:, sp.n_theta:]
                J = Jf
            es.append(e)
            Js.append(J)
        if len(es) == 1:
            return es[0], Js[0]
        return np.concatenate(es), np.vstack(Js)

    def linearize(self, p, factor: bool = False):
        """``(e, J)`` as :meth:`evaluate` on records up to :data:`CHUNK_SAMPLES` samples; on longer ones
        ``(e, Gram)``, the Jacobian's ``J'J`` and ``J'e`` summed over chunks of that many rows (with
        ``factor``, its R factor too, by a QR of the stacked chunks), so that a sample costs the
        residual and one sensitivity per coefficient group, whatever the parameter count.
        """
        if self.N <= CHUNK_SAMPLES:
            return self.evaluate(p)
        sp = self.spec
        th = p[: sp.n_theta]
        lag = max(n for _, n in sp.groups()) - 1
        H, g = np.zeros((self.n_p, self.n_p)), np.zeros(self.n_p)
        R = np.zeros((0, self.n_p))
        es = []
        for k, d in enumerate(self.exps):
            many = sp.n_pulse and len(self.exps) > 1
            pk = p if len(self.exps) == 1 else np.concatenate(
                (th, p[sp.n_theta + k * sp.n_pulse: sp.n_theta + (k + 1) * sp.n_pulse]))
            base = self.pred.run_base(self._packed[k], d.n, pk)
            e = np.ascontiguousarray(base[:, 0])
            for c0 in range(0, d.n, CHUNK_SAMPLES):
                c1 = min(c0 + CHUNK_SAMPLES, d.n)
                lo = max(c0 - lag, 0)
                J = shifted_columns(base[lo:c1, 1:], sp.groups(), sp.n_p)[c0 - lo:]
                if many:
                    Jf = np.zeros((c1 - c0, self.n_p))
                    Jf[:, : sp.n_theta] = J[:, : sp.n_theta]
                    Jf[:, sp.n_theta + k * sp.n_pulse: sp.n_theta + (k + 1) * sp.n_pulse] = J[:, sp.n_theta:]
                    J = Jf
                H += J.T @ J
                g += J.T @ e[c0:c1]
                if factor:
                    R = np.linalg.qr(np.vstack([R, J]), mode="r")
            es.append(e)
            del base
        return (es[0] if len(es) == 1 else np.concatenate(es)), Gram(H, g, R if factor else None)

    def project(self, p):
        """Admissible point: C, D reflected inside the unit circle; None if F unstable."""
        if not np.all(np.isfinite(p)):
            return None, False
        if self.lower is not None:
            p = np.clip(p, self.lower, self.upper)
        sp = self.spec
        pol = sp.polys(p[: sp.n_theta])
        if sp.nf and not stable_poly(pol["F"], 1e-9):
            return None, False
        refl = False
        q = p.copy()
        sl = sp.slices()
        for P in ("C", "D"):
            n = getattr(sp, "n" + P.lower())
            if n and not stable_poly(pol[P], 1e-6):
                q[sl[P]] = reflect_poly(pol[P], 1.0 - 1e-6)[1:]
                refl = True
        return q, refl

    def dc_gain_and_grad(self, theta):
        """G(1) = B(1) / (A(1) F(1)) and its gradient with respect to theta."""
        sp = self.spec
        pol = sp.polys(theta)
        sa, sb, sf = pol["A"].sum(), pol["B"].sum(), pol["F"].sum()
        g = sb / (sa * sf)
        grad = np.zeros(sp.n_theta)
        sl = sp.slices()
        grad[sl["A"]] = -g / sa
        grad[sl["B"]] = 1.0 / (sa * sf)
        grad[sl["F"]] = -g / sf
        return g, grad

    def prior(self):
        """The DC-gain prior as extra residual rows ``p -> (r, Jr)``, or None."""
        if self.dc_prior is None:
            return None
        g0, sig = self.dc_prior

        def pr(p):
            g, grad = self.dc_gain_and_grad(p[: self.n_theta])
            w = math.sqrt(self.lam0) / sig
            Jr = np.zeros((1, self.n_p))
            Jr[0, : self.n_theta] = w * grad
            return np.array([w * (g - g0)]), Jr

        return pr

    def model(self, theta, noise_variance=math.nan, name=""):
        """The :class:`~eapopt.models.polynomial.PolynomialModel` of theta."""
        pol = self.spec.polys(theta)
        s = self.structure
        kw = {P: pol[P] for P in STRUCTURES[s]}
        if s == "ar":
            kw["B"] = (0.0,)
        return PolynomialModel(s, self.exps[0].Ts, nk=self.o["nk"] if s != "ar" else 0,
                               noise_variance=noise_variance, name=name, units=self.exps[0].units[1:], **kw)

    def solve(self, theta0, max_iter) -> GNResult:
        """Gauss-Newton from theta0 (or a full decision vector with pulses)."""
        p0 = self.p_from_theta(theta0) if len(theta0) == self.n_theta else np.asarray(theta0, float)
        if self.dc_prior is not None and self.lam0 is None:
            pp = self.project(p0)[0]
            e, _ = self.linearize(pp if pp is not None else p0)
            self.lam0 = max(float(e @ e) / self.N, 1e-300)
        return gauss_newton(self.linearize, p0, project=self.project, lower=self.lower,
                            upper=self.upper, prior=self.prior(), max_iter=max_iter)


def safe_solve(runner, th) -> GNResult | None:
    """``runner(th)``, or None when the start is inadmissible or the linear algebra fails."""
    try:
        r = runner(th)
    except ValueError:
        return None
    except (np.linalg.LinAlgError, FloatingPointError):
        return None
    return r


def fit_pulses(prob: PEMProblem, p: np.ndarray) -> np.ndarray:
    """Linear least squares for the initial-condition pulses with theta fixed."""
    e, J = prob.evaluate(p)
    cols = np.arange(prob.n_theta, prob.n_p)
    dp = np.linalg.lstsq(J[:, cols], -e, rcond=None)[0]
    q = p.copy()
    q[cols] += dp
    return q


def solve_simulation_focus(prob: PEMProblem, th0, max_iter) -> GNResult:
    """Focus 'simulation': the plant by output error, then the noise model with G fixed."""
    s, o = prob.structure, prob.o
    sp = prob.spec
    # stage 1: an OE problem on the same data, plant (B, F) = (B, A) for arx/armax
    if s in ("arx", "armax"):
        oe = PEMProblem("oe", {**o, "nf": o["na"], "na": 0, "nc": 0, "nd": 0}, prob.exps, prob.initial,
                        prob.dc_prior, None)
        pol = sp.polys(th0)
        th_oe = oe.spec.theta_from(B=pol["B"], F=stabilize(pol["A"]))
        r1 = oe.solve(th_oe, max_iter)
        pol1 = oe.spec.polys(r1.p[: oe.n_theta])
        th1 = sp.theta_from(A=pol1["F"], B=pol1["B"], C=pol["C"])
    else:  # bj: C = D = 1 during stage 1
        pol = sp.polys(th0)
        oe = PEMProblem("oe", {**o, "nc": 0, "nd": 0}, prob.exps, prob.initial, prob.dc_prior, None)
        r1 = oe.solve(oe.spec.theta_from(B=pol["B"], F=pol["F"]), max_iter)
        pol1 = oe.spec.polys(r1.p[: oe.n_theta])
        th1 = sp.theta_from(B=pol1["B"], F=pol1["F"], C=pol["C"], D=pol["D"])
    free = np.zeros(prob.n_p, bool)
    sl = sp.slices()
    free[sl["C"]] = True
    free[sl["D"]] = True
    free[sp.n_theta:] = True
    if not free.any() or s == "arx":
        e, J = prob.linearize(prob.p_from_theta(th1))
        return GNResult(prob.p_from_theta(th1), float(e @ e), float(e @ e), e.size, e, J, r1.iterations,
                        r1.n_evals, r1.success, r1.status, r1.message, r1.time_s, False)
    r2 = gauss_newton(prob.linearize, prob.p_from_theta(th1), project=prob.project, free=free,
                      max_iter=max_iter)
    return GNResult(r2.p, r2.cost, r2.sse, r2.n_res, r2.e, r2.J, r1.iterations + r2.iterations,
                    r1.n_evals + r2.n_evals, r1.success and r2.success, r2.status if r1.success else r1.status,
                    r2.message if r1.success else r1.message, r1.time_s + r2.time_s, r2.reflected)
