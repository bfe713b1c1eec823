"""Convex PID loop shaping by convex-concave iterations (Hast, Astrom, Bernhardsson, Boyd 2013).

``C(e^{jw}) = Kp + Ki Ts/(z - 1) + Kd (2/Ts)(z - 1)/(z + 1)`` is linear in the gains, so
``L = P C`` is linear too.  The robustness constraint ``|1 + L(w_i)| >= 1/Ms`` on a
frequency grid is non-convex; at iterate ``k`` it is replaced by its (inner)
linearisation

    Re( conj(1 + L_k(w_i)) (1 + L(w_i)) ) / |1 + L_k(w_i)| >= 1/Ms,

which implies it (Cauchy-Schwarz), so every iterate stays feasible; the noise gain
``|C S| <= eta`` becomes the second-order cone ``|C(w_i)| <= eta * (linearised |1+L|)``.
Each step maximises ``Ki`` (integrated-error performance for a step load) subject to
these; iterate to convergence (cvxpy, CLARABEL).  A phase-margin target is met by a
bisection on ``Ms`` with the phase margin verified by ``margins.py``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from eapopt._util.casadi_backend import SolverInfo
from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.pid import PID
from eapopt.loop.stability_margins import Margins, margins

__all__ = ["ConvexDesignResult", "convex_design", "ccp_pid"]


@dataclass(frozen=True)
class ConvexDesignResult:
    """The convex (Ms-constrained, convex-concave) design and what it verified.

    Attributes
    ----------
    design : PID
        The design.
    margins : Margins
        Its verified margins on the plant.
    ms_max : float
        The sensitivity-peak limit the design was made for.
    iterations : int
        Convex-concave iterations used.
    solver : SolverInfo
        The last convex solve's status and time.
    """

    design: PID
    margins: Margins
    ms_max: float
    iterations: int
    solver: SolverInfo

    def to_dict(self):
        return {"design": self.design.to_dict(), "margins": self.margins.to_dict(), "ms_max": self.ms_max,
                "iterations": self.iterations, "solver": self.solver.to_dict()}


def _grid(n: int = 400) -> np.ndarray:
    return np.unique(np.r_[np.geomspace(1e-4, math.pi * (1 - 1e-4), n), math.pi - np.geomspace(1e-4, 0.3, n // 4)])


def _small_pi(model, Ts: float) -> tuple[float, float, float]:
    """A PI of loop gain 1e-3 at DC and integral time 100 samples: inside the Ms region
    (|1 + L| ~ 1) for any stable plant, so the first linearisation is feasible."""
    g = abs(float(model.dc_gain()))
    kp = 1e-3 / g if math.isfinite(g) and g > 0 else 1e-3
    return kp, kp / (100.0 * Ts), 0.0


def ccp_pid(model, Ts: float, ms_max: float, *, noise_gain_max: float | None = None,
            kd: bool = True, x0=None, iters: int = 30, tol: float = 1e-6,
            kp_max: float, ki_max: float, kd_max: float):
    """Convex-concave iterations for a given Ms; returns ((Kp, Ki, Kd), iterations).

    ``x0`` is the first iterate (default a small PI, :func:`_small_pi`); ``kp_max``,
    ``ki_max``, ``kd_max`` bound the gains (a tuning problem's bounds: maximising ``Ki`` is
    unbounded without them).
    """
    import cvxpy as cp

    th = _grid()
    z = np.exp(1j * th)
    P = model.frequency_response(th / (2 * math.pi * Ts))
    basis = np.vstack([np.ones_like(z), Ts / (z - 1), (2 / Ts) * (z - 1) / (z + 1)])  # C = k @ basis
    x = cp.Variable(3)
    xk = np.asarray(_small_pi(model, Ts) if x0 is None else x0, float)
    cons = [x >= 0]
    for i, top in enumerate((kp_max, ki_max, kd_max if kd else 0.0)):
        if math.isfinite(top):
            cons.append(x[i] <= top)
    it = 0
    for it in range(1, iters + 1):  # noqa: B007 - the count is returned
        Lk = P * (xk @ basis)
        dk = (1 + Lk) / np.abs(1 + Lk)
        PB = P[None, :] * basis  # L = x @ PB
        re = np.real(np.conj(dk)[None, :] * PB)  # Re(conj(dk) * L) = x @ re
        lin = np.real(np.conj(dk)) + x @ re  # Re(conj(dk)(1 + L))
        cc = [lin >= 1.0 / ms_max]
        if noise_gain_max is not None:
            Cr, Ci = np.real(basis), np.imag(basis)
            cc.append(cp.norm(cp.vstack([x @ Cr, x @ Ci]), 2, axis=0) <= noise_gain_max * lin)
        prob = cp.Problem(cp.Maximize(x[1]), cons + cc)
        try:
            prob.solve(solver="CLARABEL")
        except Exception:  # noqa: BLE001
            prob.solve(solver="SCS")
        if prob.status not in ("optimal", "optimal_inaccurate"):
            raise InfeasibleError(f"convex design: the CCP step is {prob.status} at Ms <= {ms_max:g}")
        xn = np.maximum(np.asarray(x.value, float), 0.0)
        if np.max(np.abs(xn - xk) / np.maximum(1.0, np.abs(xk))) < tol:
            xk = xn
            break
        xk = xn
    return tuple(float(v) for v in xk), it


def convex_design(model, *, pm_deg: float = 60.0, ms_max: float | None = None,
                  noise_gain_max: float | None = None, Ka: float = 0.0, u_min: float = -math.inf,
                  u_max: float = math.inf, kd: bool = True, Ts: float | None = None,
                  bounds) -> ConvexDesignResult:
    """Convex loop-shaping PID design (maximise Ki subject to Ms, noise gain; PM verified).

    With ``ms_max`` given, one CCP run at that Ms; otherwise a bisection on Ms in
    [1, 2] for the largest Ms whose verified phase margin is >= ``pm_deg``.

    Parameters
    ----------
    model : PolynomialModel
        A stable plant.
    pm_deg, ms_max, noise_gain_max :
        The phase-margin target, a fixed Ms bound, a bound on ``max |KS|``.
    Ka, u_min, u_max : float
        Anti-windup gain and drive limits of the returned design (they do not enter the
        linear design; default, as :class:`eapopt.loop.pid.PID`: no anti-windup, no limits).
    kd : bool
        Allow a derivative term.
    Ts : float, optional
        Sampling period (default the model's).
    bounds : mapping name -> (lo, hi)
        Bounds of ``Kp``, ``Ki``, ``Kd`` (a problem's ``[bounds]``; their upper ends are used):
        maximising ``Ki`` is unbounded without them.
    """
    t0 = time.perf_counter()
    Ts = model.Ts if Ts is None else Ts
    try:
        maxima = {f"{k.lower()}_max": float(bounds[k][1]) for k in ("Kp", "Ki", "Kd")}
    except (KeyError, TypeError, IndexError, ValueError):
        raise TuningError("convex design: give the bounds of Kp, Ki and Kd (maximising Ki is unbounded "
                          "without them)") from None
    if not model.is_stable():
        raise TuningError("convex design: the plant must be stable (the CCP starts from a small PI)")

    def design(ms):
        (kp, ki, kdv), it = ccp_pid(model, Ts, ms, noise_gain_max=noise_gain_max, kd=kd, **maxima)
        pid = PID(Kp=kp, Ki=ki, Kd=kdv, Ka=Ka, Ts=Ts, u_min=u_min, u_max=u_max, method="convex",
                  name="convex design")
        return pid, margins(model, pid), it

    total = 0
    if ms_max is not None:
        pid, mg, total = design(ms_max)
        ms_used = ms_max
    else:
        lo, hi = 1.0, 2.0
        best = None
        pid, mg, it = design(lo)
        total += it
        if not (mg.closed_loop_stable and mg.phase_margin_deg >= pm_deg):
            raise InfeasibleError(f"convex design: PM {mg.phase_margin_deg:.1f} deg < {pm_deg:g} even at Ms = {lo:g}")
        best = (pid, mg, lo)
        for _ in range(6):
            mid = 0.5 * (lo + hi)
            p2, m2, it = design(mid)
            total += it
            if m2.closed_loop_stable and m2.phase_margin_deg >= pm_deg:
                best, lo = (p2, m2, mid), mid
            else:
                hi = mid
        pid, mg, ms_used = best
    info = SolverInfo(True, "converged", f"CCP at Ms <= {ms_used:.4g}", total, time.perf_counter() - t0)
    return ConvexDesignResult(pid, mg, ms_used, total, info)
