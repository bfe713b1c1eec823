"""Simulated smart-material strips for the hysteresis tests and benchmark.

A strip is a Prandtl-Ishlinskii operator with many plays at thresholds of its own (not the evenly
spread grid a fit uses) ahead of a linear part with a bending mode and a slow creep mode,
discretised by zero-order hold.  ``strip(seed, drifted)`` draws one of the class: 10-15 %
hysteresis; after drift the gain is lower, the modes slower and the loops wider.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from eapopt.data.iodata import IOData
from eapopt.identification.experiment import design_experiment
from eapopt.models.hysteresis import HammersteinModel, PIOperator
from eapopt.models.polynomial import from_control

TS = 0.004
U_MAX = 7.0


@dataclass(frozen=True)
class Strip:
    model: HammersteinModel
    noise_std: float

    def record(self, u, seed: int, name: str = "") -> IOData:
        u = np.asarray(u, float)
        y = self.model.simulate(u)
        y = y + np.random.default_rng(seed).normal(0.0, self.noise_std, y.size)
        return IOData(np.arange(u.size) * TS, u, y, name=name, units=("s", "V", "mm"))


def strip(seed: int = 0, drifted: bool = False, target_ratio: float | None = None) -> Strip:
    """A strip of the class (module docstring); ``target_ratio`` fixes its hysteresis ratio."""
    rng = np.random.default_rng(seed)
    n = 25
    r = np.concatenate([[0.0], np.sort(rng.uniform(0.05, 1.0, n - 1))]) * U_MAX
    dens = np.exp(-r / (U_MAX * rng.uniform(0.2, 0.4))) * rng.uniform(0.5, 1.5, n)
    ratio = target_ratio if target_ratio is not None else rng.uniform(0.10, 0.15)
    if drifted:
        ratio *= 1.3
    w = _weights_for_ratio(r, dens, ratio)
    op = PIOperator(tuple(r), tuple(w))
    gain = rng.uniform(0.1, 0.2) * (0.75 if drifted else 1.0)
    fn = rng.uniform(3.0, 6.0) * (0.85 if drifted else 1.0)
    zeta = rng.uniform(0.15, 0.3)
    creep_frac = rng.uniform(0.15, 0.3)
    tau = rng.uniform(1.0, 3.0) * (1.3 if drifted else 1.0)
    wn = 2 * np.pi * fn
    bend = ct.tf([wn ** 2], [1, 2 * zeta * wn, wn ** 2])
    creep = ct.tf([1.0], [tau, 1.0])
    g = gain * ((1 - creep_frac) * bend + creep_frac * creep * bend)
    lin = from_control(ct.minreal(g, verbose=False), TS, units=("V", "mm"))
    m = HammersteinModel(op, lin, (-U_MAX, U_MAX), name=f"strip {seed}{' drifted' if drifted else ''}")
    return Strip(m, 0.003 * gain * U_MAX)


def _weights_for_ratio(r, dens, ratio: float) -> np.ndarray:
    """Weights ``w_0 = 1 - s, w_i = s dens_i / sum(dens_1..)`` with ``s`` chosen so the major-loop ratio is ``ratio``."""
    lo, hi = 0.0, 0.95
    for _ in range(50):
        s = 0.5 * (lo + hi)
        w = np.concatenate([[1 - s], s * dens[1:] / dens[1:].sum()])
        if PIOperator(tuple(r), tuple(w)).hysteresis_ratio(-U_MAX, U_MAX) < ratio:
            lo = s
        else:
            hi = s
    return w


def estimation_input(duration: float = 48.0, amplitude: float = U_MAX) -> np.ndarray:
    """The ``hysteresis`` experiment of ``eapopt experiment`` (0.05-3 Hz)."""
    return design_experiment((0.05, 3.0), amplitude, duration, TS, "hysteresis").u


def validation_input(seed: int = 1, duration: float = 30.0) -> np.ndarray:
    """Other shapes and amplitudes: random levels joined by ramps, plus a sine of another amplitude."""
    rng = np.random.default_rng(seed)
    n = int(round(duration / TS))
    half = n // 2
    knots = np.linspace(0, half, 13).astype(int)
    levels = rng.uniform(-0.8, 0.8, knots.size) * U_MAX
    levels[0] = 0.0
    stairs = np.interp(np.arange(half), knots, levels)
    t = np.arange(n - half) * TS
    sine = 0.55 * U_MAX * np.sin(2 * np.pi * 0.7 * t) * np.minimum(1.0, t / 2.0) + stairs[-1] * np.exp(-t / 0.5)
    return np.concatenate([stairs, sine])
