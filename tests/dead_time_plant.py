"""Simulated records of a slow first-order plant with dead time and an operating point (test helper).

``y = y_rest + K / (tau s + 1) e^{-dead s} (u - u_rest)`` sampled through a zero-order hold, driven by
random levels held ``hold`` seconds within ``[lo, hi]`` after ``rest`` seconds at rest at
``u_rest``, with white measurement noise; in absolute units (a thermal stage: heater volts and
degC over the ambient).
"""

from __future__ import annotations

import math

import numpy as np

import eapopt as ea


def plant_model(K: float, tau: float, dead: float, Ts: float, units=("", "")) -> ea.PolynomialModel:
    """The exact discrete model of the plant's deviations (OE, ``nk = dead/Ts + 1``)."""
    a = math.exp(-Ts / tau)
    return ea.PolynomialModel("oe", Ts, B=[K * (1 - a)], F=[1.0, -a], nk=int(round(dead / Ts)) + 1, units=units)


def record(*, K=1.5, tau=25.0, dead=2.0, Ts=0.5, u_rest=0.0, y_rest=22.0, lo=0.0, hi=24.0, sigma=0.1, hold=8.0,
           rest=20.0, n=2400, seed=0, units=("V", "degC"), name="thermal") -> ea.IOData:
    """One absolute record of the plant (see the module docstring)."""
    rng = np.random.default_rng(seed)
    m = plant_model(K, tau, dead, Ts)
    nh, nr = int(round(hold / Ts)), int(round(rest / Ts))
    u = np.repeat(lo + (hi - lo) * rng.uniform(0.1, 0.9, size=n // nh + 2), nh)[:n]
    u[:nr] = u_rest
    y = y_rest + m.simulate(u - u_rest) + sigma * rng.standard_normal(n)
    return ea.IOData(t=np.arange(n) * Ts, u=u, y=y, units=("s",) + tuple(units), name=f"{name}{seed}")


def absolute_plant(model: ea.PolynomialModel, u_rest: float, y_rest: float):
    """The absolute plant at rest at ``(u_rest, y_rest)``: ``advance(u_abs) -> y_abs``.

    ``advance`` applies the input of sample k (held through sample k + 1) and returns the measurement of
    sample k + 1; the plant has no feedthrough (``nk >= 1``).
    """
    num, den = (np.asarray(p, float) for p in model.plant_polynomials())
    assert model.nk >= 1
    past_u = [0.0] * (len(num) - 1)  # u(k), u(k-1), ... (deviations)
    past_y = [0.0] * (len(den) - 1)  # y(k), y(k-1), ...

    def advance(u_abs: float) -> float:
        past_u.insert(0, u_abs - u_rest)
        past_u.pop()
        y = float(np.dot(num[1:], past_u) - np.dot(den[1:], past_y))
        past_y.insert(0, y)
        past_y.pop()
        return y_rest + y

    return advance
