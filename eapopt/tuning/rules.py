"""Classical PI/PID rules for any stable model: a step-response fit, SIMC and AMIGO, and
loop shaping at a target crossover.

These are the tuning's classical starting points (:mod:`eapopt.tuning.starts`); each is a
textbook rule applied to the model, nothing tuned to a plant:

* :func:`step_response_fit` -- first order plus dead time ``K e^{-Ls}/(Ts + 1)`` by the area
  method (Astrom & Hagglund, *Advanced PID Control*, 2006, section 2.7), or, when the step
  response has not settled within the fitted record, an integrator plus dead time
  ``k e^{-Ls}/s`` from its final slope;
* :func:`simc` -- Skogestad's SIMC PI rule (2003) for a closed-loop time constant ``tau_c``;
* :func:`amigo` -- Astrom & Hagglund's AMIGO PI and PID rules (2004);
* :func:`pm_at_crossover` -- the PI or PID (at a given derivative-to-crossover ratio and
  filter) whose loop crosses over at ``w_c`` with the phase margin ``PM`` there: two linear
  equations in ``(Kp, Ki)`` on the exact discrete frequency response.

Gains are those of ``C(s) = Kp + Ki/s + Kd s`` (``Ki`` in 1/s of ``Kp``, ``Kd`` in s of it),
the parallel form of :class:`eapopt.loop.pid.PID`.  The sampling adds half a period of
delay to the loop (the hold), so the rules use ``L + Ts/2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eapopt.errors import DesignError
from eapopt.loop.pid import PID, controller_coefficients, law_coefficients

__all__ = ["StepFit", "step_response_fit", "simc", "amigo", "pm_at_crossover"]

#: The longest step response the fit simulates (samples).
MAX_FIT_SAMPLES = 20000


@dataclass(frozen=True)
class StepFit:
    """A step-response fit: ``K e^{-Ls}/(T s + 1)`` or, integrating, ``k e^{-Ls}/s``.

    Attributes
    ----------
    K : float
        Static gain (nan when integrating).
    T : float
        Time constant (s; inf when integrating).
    L : float
        Apparent dead time (s), the hold's half period included.
    k : float
        Integrating gain ``K/T`` (output units per input unit per s).
    integrating : bool
    """

    K: float
    T: float
    L: float
    k: float
    integrating: bool

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _fit_length(model) -> int:
    """Samples of the step response to fit: ten of the slowest time constants besides an
    integrator (one pole at z = 1 is allowed: the response then ramps)."""
    poles = np.atleast_1d(model.poles())
    if model.integrators() == 1:
        poles = np.delete(poles, int(np.argmin(np.abs(poles - 1.0))))
    rho = float(np.max(np.abs(poles))) if poles.size else 0.0
    if rho >= 1.0:
        raise DesignError("a step-response fit needs a stable plant (or one integrator with stable lags)")
    n = 10.0 / max(1.0 - rho, 1e-12) + 10 * (model.nk + len(model.B))
    return int(min(max(n, 50), MAX_FIT_SAMPLES))


def step_response_fit(model) -> StepFit:
    """Fit of the model's unit step response by the area method (see the module docstring).

    Raises
    ------
    DesignError
        An unstable plant, a zero DC gain, or a step response the area method cannot fit.
    """
    n = _fit_length(model)
    Ts = model.Ts
    y = model.step_response(n)
    K = float(model.dc_gain())
    if math.isnan(K) or K == 0:
        raise DesignError(f"a step-response fit needs a non-zero DC gain, got {K:g}")
    tail = y[int(0.9 * n):]
    settled = math.isfinite(K) and float(np.max(np.abs(tail - K))) <= 0.02 * abs(K)
    if not settled:  # integrating over the record: final slope and its intercept
        k = float((y[-1] - y[-2]) / Ts)
        if not k * K > 0:
            raise DesignError("the step response neither settles nor ramps towards its DC gain")
        L = max(float((n - 1) * Ts - y[-1] / k), 0.0) + 0.5 * Ts
        return StepFit(math.nan, math.inf, L, k, True)
    A0 = Ts * float(np.sum(K - y))  # area between the final value and the response
    Tar = A0 / K  # average residence time T + L
    m = int(min(max(round(Tar / Ts), 1), n))
    A1 = Ts * float(np.sum(y[:m]))  # area under the response up to Tar
    T = max(math.e * A1 / K, 0.0)
    L = max(Tar - T, 0.0) + 0.5 * Ts
    if not (math.isfinite(T) and math.isfinite(L)) or T + L <= 0:
        raise DesignError("the area method found no time constant and dead time")
    return StepFit(K, max(T, 1e-3 * Ts), L, K / max(T, 1e-3 * Ts), False)


def simc(fit: StepFit, tau_c: float) -> tuple[float, float, float]:
    """SIMC PI (Skogestad 2003): ``Kp = T/(K (tau_c + L))``, ``Ti = min(T, 4 (tau_c + L))``;
    integrating: ``Kp = 1/(k (tau_c + L))``, ``Ti = 4 (tau_c + L)``.  Returns (Kp, Ki, 0)."""
    if tau_c <= 0:
        raise DesignError(f"SIMC needs tau_c > 0, got {tau_c:g}")
    if fit.integrating:
        kp = 1.0 / (fit.k * (tau_c + fit.L))
        ti = 4.0 * (tau_c + fit.L)
    else:
        kp = fit.T / (fit.K * (tau_c + fit.L))
        ti = min(fit.T, 4.0 * (tau_c + fit.L))
    return kp, kp / ti, 0.0


def amigo(fit: StepFit, derivative: bool) -> tuple[float, float, float]:
    """AMIGO PI or PID (Astrom & Hagglund 2004) of a (non-integrating) fit: (Kp, Ki, Kd)."""
    K, T, L = fit.K, fit.T, fit.L
    if fit.integrating:
        T = 1e3 * L  # the lag-dominated limit of the rules, with K = k T
        K = fit.k * T
    if derivative:
        kp = (0.2 + 0.45 * T / L) / K
        ti = (0.4 * L + 0.8 * T) / (L + 0.1 * T) * L
        td = 0.5 * L * T / (0.3 * L + T)
        return kp, kp / ti, kp * td
    kp = 0.15 / K + (0.35 - L * T / (L + T) ** 2) * T / (K * L)
    ti = 0.35 * L + 13.0 * L * T ** 2 / (T ** 2 + 12.0 * L * T + 7.0 * L ** 2)
    return kp, kp / ti, 0.0


def pm_at_crossover(model, w_c: float, pm_deg: float, *, td_ratio: float = 0.0, Tf: float = 0.0
                    ) -> tuple[float, float, float] | None:
    """The controller whose loop with ``model`` has ``|L| = 1`` and the phase margin
    ``pm_deg`` at ``w_c`` (rad/s), or None when that needs a negative gain.

    ``C = Kp (1 + td_ratio/w_c * D(z)) + Ki Ts/(z - 1)`` with ``D`` the law's derivative
    (filter ``Tf``; ``Kd = Kp td_ratio / w_c``): ``C(e^{j w_c Ts}) = -e^{j PM} / P`` fixes
    ``(Kp, Ki)`` by two linear equations.  Returns (Kp, Ki, Kd).
    """
    Ts = model.Ts
    if not 0 < w_c * Ts < math.pi:
        raise DesignError(f"the crossover {w_c:g} rad/s is not below Nyquist")
    z = complex(math.cos(w_c * Ts), math.sin(w_c * Ts))
    P = complex(model.frequency_response(w_c / (2 * math.pi))[()])
    target = -complex(math.cos(math.radians(pm_deg)), math.sin(math.radians(pm_deg))) / P
    # the law's C(z) as a combination of its gains: the one formula of eapopt.loop.pid
    base = PID(Kp=0.0, Ki=0.0, Kd=0.0, Ts=Ts, Tf=Tf)

    def c_of(kp, ki, kd):
        num, den = controller_coefficients(law_coefficients(base, Kp=kp, Ki=ki, Kd=kd))
        return np.polyval(num, z) / np.polyval(den, z)

    cp = c_of(1.0, 0.0, td_ratio / w_c)  # the Kp part (with its tied derivative)
    ci = c_of(0.0, 1.0, 0.0)  # the Ki part
    M = np.array([[cp.real, ci.real], [cp.imag, ci.imag]])
    if abs(np.linalg.det(M)) < 1e-14 * max(1.0, float(np.max(np.abs(M)))) ** 2:
        return None
    kp, ki = np.linalg.solve(M, [target.real, target.imag])
    if not (kp >= 0 and ki > 0):
        return None
    return float(kp), float(ki), float(kp * td_ratio / w_c)
