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
from dataclasses import dataclass, field

import numpy as np

from eapopt._util.casadi_backend import SolverInfo
from eapopt.errors import InfeasibleError, TuningError
from eapopt.loop.pid import PID
from eapopt.loop.stability_margins import Margins, margins

__all__ = ["ConvexDesignResult", "convex_design", "ccp_pid", "MS_FLOOR"]


#: The smallest Ms the bisection of :func:`convex_design` tries: ``|S| <= 1`` at every frequency
#: is out of reach of any loop that rolls off (Bode's sensitivity integral), so it starts above 1.
MS_FLOOR = 1.05
#: How far the verified Ms (``margins.py``, the exact peak) may exceed the CCP's bound on its grid.
MS_TOL = 0.01


@dataclass(frozen=True)
class ConvexDesignResult:
    """What :func:`convex_design` returns.

    Attributes
    ----------
    design : PID
        The design (method ``"convex"``).
    margins : Margins
        Its loop margins (``margins.py``).
    ms_max : float
        The Ms bound of the CCP run that gave it.
    iterations : int
        CCP iterations over every run.
    solver : SolverInfo
        How it ended.
    on_bounds : tuple of str
        The gains at the upper end of their bound: there the bound, not Ms, limits the design.
    bounds : dict
        The bounds (lo, hi) of Kp, Ki, Kd used.
    note : str
        Why the design has no derivative term when one was allowed (``""`` otherwise).
    """

    design: PID
    margins: Margins
    ms_max: float
    iterations: int
    solver: SolverInfo
    on_bounds: tuple[str, ...] = ()
    bounds: dict = field(default_factory=dict)
    note: str = ""

    def to_dict(self):
        return {"design": self.design.to_dict(), "margins": self.margins.to_dict(), "ms_max": self.ms_max,
                "iterations": self.iterations, "solver": self.solver.to_dict(), "on_bounds": list(self.on_bounds),
                "bounds": {k: list(v) for k, v in self.bounds.items()}, "note": self.note}


def _grid(n: int = 400, poles=()) -> np.ndarray:
    """Normalised frequencies (rad/sample) of the CCP's constraints: log-spaced, dense near
    Nyquist, and dense across the peak of every lightly damped plant pole (a resonance
    narrower than the log spacing would slip between the points)."""
    parts = [np.geomspace(1e-4, math.pi * (1 - 1e-4), n), math.pi - np.geomspace(1e-4, 0.3, n // 4)]
    for p in poles:
        p = complex(p)
        th, width = abs(math.atan2(p.imag, p.real)), max(1.0 - abs(p), 1e-6)
        if 1e-4 < th < math.pi and abs(p) < 1.0:
            parts.append(np.clip(th + width * np.linspace(-6.0, 6.0, 61), 1e-4, math.pi * (1 - 1e-4)))
    return np.unique(np.concatenate(parts))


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

    th = _grid(poles=model.poles())
    z = np.exp(1j * th)
    P = model.frequency_response(th / (2 * math.pi * Ts))
    basis = np.vstack([np.ones_like(z), Ts / (z - 1), (2 / Ts) * (z - 1) / (z + 1)])  # C = k @ basis
    x = cp.Variable(3)
    xk = np.asarray(_small_pi(model, Ts) if x0 is None else x0, float)
    cons = [x >= 0]
    tops = np.array([kp_max, ki_max, kd_max if kd else 0.0], float)
    for i, top in enumerate(tops):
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
        xn = np.minimum(xn, tops)  # the solver's tolerance may step over a bound
        if not kd:
            xn[2] = 0.0  # exactly: a solver's 1e-12 would bring eq. (4)'s derivative pole at z = -1 back
        if np.max(np.abs(xn - xk) / np.maximum(1.0, np.abs(xk))) < tol:
            xk = xn
            break
        xk = xn
    return tuple(float(v) for v in xk), it


def _verified(pid_mg, ms: float, pm_deg: float) -> bool:
    """The CCP's design is kept only as ``margins.py`` verifies it: a stable loop, the PM, and
    the Ms it was designed for (the CCP sees a frequency grid only)."""
    _pid, mg = pid_mg
    return bool(mg.closed_loop_stable and mg.phase_margin_deg >= pm_deg and mg.ms <= ms * (1 + MS_TOL))


def _bisect(design, pm_deg: float):
    """((pid, margins, Ms), iterations): the largest Ms in [MS_FLOOR, 2] whose design is verified."""
    lo, hi = MS_FLOOR, 2.0
    try:
        pid, mg, total = design(lo)
    except InfeasibleError:
        raise InfeasibleError(f"the CCP step from a small PI is infeasible at Ms <= {lo:g}") from None
    if not _verified((pid, mg), lo, pm_deg):
        why = ("the loop is unstable" if not mg.closed_loop_stable else
               f"PM {mg.phase_margin_deg:.1f} deg < {pm_deg:g}" if mg.phase_margin_deg < pm_deg else
               f"the verified Ms is {mg.ms:.4g}")
        raise InfeasibleError(f"at Ms <= {lo:g} {why}")
    best = (pid, mg, lo)
    for _ in range(6):
        mid = 0.5 * (lo + hi)
        try:
            p2, m2, it = design(mid)
        except InfeasibleError:
            hi = mid
            continue
        total += it
        if _verified((p2, m2), mid, pm_deg):
            best, lo = (p2, m2, mid), mid
        else:
            hi = mid
    return best, total


def convex_design(model, *, pm_deg: float = 60.0, ms_max: float | None = None,
                  noise_gain_max: float | None = None, Ka: float = 0.0, u_min: float = -math.inf,
                  u_max: float = math.inf, kd: bool = True, Ts: float | None = None,
                  bounds=None) -> ConvexDesignResult:
    """Convex loop-shaping PID design (maximise Ki subject to Ms, noise gain; PM verified).

    With ``ms_max`` given, one CCP run at that Ms; otherwise a bisection on Ms in
    [:data:`MS_FLOOR`, 2] for the largest Ms whose verified phase margin is >= ``pm_deg``
    (a CCP step that finds no feasible point counts as a miss).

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
    bounds : mapping name -> (lo, hi), optional
        Bounds of ``Kp``, ``Ki``, ``Kd`` (a problem's ``[bounds]``; their upper ends are used):
        maximising ``Ki`` is unbounded without them.  Default: the plant's
        :func:`eapopt.problem.bounds.default_bounds`.  A gain that ends at its upper bound is
        named in ``on_bounds``: the bound, not the Ms constraint, limits the design there.

    Raises
    ------
    TuningError
        An unstable plant, bounds without Kp, Ki or Kd.
    InfeasibleError
        No Ms in the bisection's range gives a design with the phase margin.
    """
    t0 = time.perf_counter()
    Ts = model.Ts if Ts is None else Ts
    if not model.is_stable():
        raise TuningError("convex design: the plant must be stable (the CCP starts from a small PI)")
    if bounds is None:
        from eapopt.problem.bounds import default_bounds

        bounds = default_bounds(model, u_min, u_max).as_dict()
    try:
        maxima = {f"{k.lower()}_max": float(bounds[k][1]) for k in ("Kp", "Ki", "Kd")}
    except (KeyError, TypeError, IndexError, ValueError):
        raise TuningError("convex design: give the bounds of Kp, Ki and Kd (maximising Ki is unbounded "
                          "without them)") from None

    def design(ms, with_kd):
        (kp, ki, kdv), it = ccp_pid(model, Ts, ms, noise_gain_max=noise_gain_max, kd=with_kd, **maxima)
        pid = PID(Kp=kp, Ki=ki, Kd=kdv, Ka=Ka, Ts=Ts, u_min=u_min, u_max=u_max, method="convex",
                  name="convex design")
        return pid, margins(model, pid), it

    note = ""
    if ms_max is not None:
        pid, mg, total = design(ms_max, kd)
        ms_used = ms_max
    else:
        found, reasons, total = [], [], 0
        for with_kd in ((True, False) if kd else (False,)):
            try:
                best, n = _bisect(lambda ms, w=with_kd: design(ms, w), pm_deg)
            except InfeasibleError as exc:
                reasons.append(f"{'PID' if with_kd else 'PI'}: {exc}")
                continue
            total += n
            found.append(best)
        if not found:
            raise InfeasibleError("convex design: no design meets the phase margin within the bounds (" +
                                  "; ".join(reasons) + ")")
        pid, mg, ms_used = max(found, key=lambda b: b[0].Ki)
        if reasons:
            note = "no PID with a derivative term is verified (" + reasons[0].split(": ", 1)[1] + "): a PI"
    info = SolverInfo(True, "converged", f"CCP at Ms <= {ms_used:.4g}", total, time.perf_counter() - t0)
    on = tuple(k for k in ("Kp", "Ki", "Kd") if math.isfinite(maxima[f"{k.lower()}_max"]) and maxima[
        f"{k.lower()}_max"] > 0 and getattr(pid, k) >= maxima[f"{k.lower()}_max"] * (1 - 1e-6))
    used = {k: (float(bounds[k][0]), float(bounds[k][1])) for k in ("Kp", "Ki", "Kd")}
    return ConvexDesignResult(pid, mg, ms_used, total, info, on, used, note)
