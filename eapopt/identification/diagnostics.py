"""Diagnostics of a fitted model: conditioning, uncertainty of derived quantities, flags.

* :func:`identifiability` - Jacobian condition numbers, DC gain and pole magnitudes with
  delta-method standard deviations, near pole-zero cancellations of G, lightly damped
  poles above the excited band (the band is :func:`.excitation.excited_band`'s).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from eapopt.identification.result import Identifiability
from eapopt.models.polynomial import PolynomialModel

if TYPE_CHECKING:  # pragma: no cover
    from eapopt.identification.pem_problem import PEMProblem

__all__ = ["identifiability", "no_identifiability", "pole_frequency",
           "pole_damping"]


def pole_frequency(p, Ts) -> float:
    """Oscillation frequency (Hz) of a discrete pole: |arg p| / (2 pi Ts)."""
    return float(abs(np.angle(complex(p))) / (2 * np.pi * Ts))


def pole_damping(p) -> float:
    """Damping ratio of a discrete pole (that of its continuous-time equivalent ``log p``)."""
    if p == 0:
        return 1.0
    s = np.log(complex(p))
    return float(-s.real / abs(s)) if abs(s) > 0 else 1.0


def no_identifiability() -> Identifiability:
    """The empty diagnostics of a fit run with ``diagnostics=False``."""
    return Identifiability(math.nan, math.nan, (), math.nan, math.nan, np.zeros(0), np.zeros(0), np.zeros(0), ())


def identifiability(prob: PEMProblem, theta, cov, J, model: PolynomialModel, f_max_exc: float) -> Identifiability:
    """Conditioning of ``J`` and delta-method uncertainty of the DC gain and the poles' magnitudes."""
    cond, cond_raw = _conditions(J, prob.spec.n_theta)
    if prob.structure == "ar":
        g, gstd = math.nan, math.nan
    else:
        g, grad = prob.dc_gain_and_grad(theta)
        gstd = float(math.sqrt(max(grad @ cov @ grad, 0.0)))
    poles = model.poles()
    zeros = model.zeros()
    pstd = _pole_abs_std(prob, theta, cov, poles)
    canc = _cancellations(poles, zeros, model.Ts)
    light = []
    for p in poles:
        if abs(p.imag) > 1e-9 and p.imag > 0:
            zeta = pole_damping(p)
            f = pole_frequency(p, model.Ts)
            if zeta < 0.2 and f > f_max_exc:
                light.append({"pole": [float(p.real), float(p.imag)], "f_hz": f, "damping": zeta})
    return Identifiability(cond, cond_raw, tuple(canc), float(g), gstd, poles, np.asarray(pstd), zeros,
                           tuple(light))


def _conditions(J, nth: int) -> tuple[float, float]:
    """Condition numbers of theta's Jacobian columns: with unit-norm columns, and raw."""
    Jt = J[:, :nth] if J.shape[1] >= nth else J
    cn = np.linalg.norm(Jt, axis=0)
    cn[cn == 0] = 1.0
    try:
        sv = np.linalg.svd(Jt / cn, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
        svr = np.linalg.svd(Jt, compute_uv=False)
        cond_raw = float(svr[0] / svr[-1]) if svr[-1] > 0 else math.inf
    except np.linalg.LinAlgError:
        cond = cond_raw = math.nan
    return cond, cond_raw


def _pole_abs_std(prob: PEMProblem, theta, cov, poles) -> list[float]:
    """Std of |p| for each pole of G = B/(A F): ``dp = -(d den/d theta)(p) / den'(p)`` in z."""
    sp = prob.spec
    nth = sp.n_theta
    pol = sp.polys(theta)
    den = np.convolve(pol["A"], pol["F"])
    n = den.size - 1
    pstd = []
    sl = sp.slices()
    for p in poles:
        # den(z) = sum den_k z^{n-k}; d/dz
        dden = sum(den[k] * (n - k) * p ** (n - k - 1) for k in range(n))
        grad = np.zeros(nth, complex)
        # d den_k / d a_i = F_{k-i};  d den_k / d f_i = A_{k-i}
        for P, other in (("A", pol["F"]), ("F", pol["A"])):
            s_ = sl[P]
            for j, idx in enumerate(range(s_.start, s_.stop)):
                i = j + 1
                dd = sum(other[k - i] * p ** (n - k) for k in range(i, min(n, i + other.size - 1) + 1))
                grad[idx] = -dd / dden if dden != 0 else np.nan
        # |p| sensitivity
        ga = np.real(np.conj(p) * grad) / abs(p) if abs(p) > 0 else np.real(grad)
        pstd.append(float(math.sqrt(max(ga @ cov @ ga, 0.0))) if np.all(np.isfinite(ga)) else math.nan)
    return pstd


def _cancellations(poles, zeros, Ts) -> list[dict]:
    """Pole-zero pairs of G closer than 2% (poles with |p| > 0.3)."""
    canc = []
    for p in poles:
        for z in zeros:
            dist = abs(p - z)
            if abs(p) > 0.3 and dist < 0.02 * max(1.0, abs(p)):
                canc.append({"pole": [float(p.real), float(p.imag)], "zero": [float(z.real), float(z.imag)],
                             "distance": float(dist), "f_hz": pole_frequency(p, Ts), "damping": pole_damping(p)})
    return canc
