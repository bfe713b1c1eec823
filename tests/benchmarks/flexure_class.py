"""The flexure class: lightly damped, non-collocated two-mode plants.

Each plant is ``g (w1^2 / (s^2 + 2 z w1 s + w1^2) - r w2^2 / (s^2 + 2 z w2 s + w2^2))``: two
light modes (damping ratio ``z`` of 0.015 to 0.03) of opposite residues, so that with
``r w2^2 > w1^2`` a real zero lies in the right half-plane (outside the unit circle once
discretised).  The plants differ in their mode frequencies, gain and sign, residue, sampling
period and drive range; each is written as a user would (:mod:`battery`'s problem: a
saturating step, PM constraint, sensor noise, the bounds of :func:`battery.scaled_bounds`
with a range for the derivative filter Tf).
"""

from __future__ import annotations

import math

import numpy as np
from battery import Plant


def two_mode(name: str, f1: float, f2: float, zeta: float, residue: float, gain: float, **kw) -> Plant:
    """The two-mode plant of the module docstring (mode frequencies in Hz)."""
    w1, w2 = 2 * math.pi * f1, 2 * math.pi * f2
    m1, m2 = [1.0, 2 * zeta * w1, w1 ** 2], [1.0, 2 * zeta * w2, w2 ** 2]
    num = gain * np.polysub(np.polymul([w1 ** 2], m2), np.polymul([residue * w2 ** 2], m1))
    cls = (f"two light modes ({f1:g}, {f2:g} Hz, zeta {zeta:g}), opposite residues, gain {gain:g}: "
           "a zero outside the unit circle")
    return Plant(name, cls, tuple(float(v) for v in num), tuple(float(v) for v in np.polymul(m1, m2)),
                 tf_bounds=True, **kw)


PLANTS = (
    two_mode("flex-3-17", 3.0, 17.0, 0.02, 0.25, 1.0, Ts=0.005, delay=0, u_min=-2.0, u_max=2.0, step=1.0,
             duration=8.0, pm_deg=45.0, noise_std=1e-4, load=0.3),
    two_mode("flex-6-31-rev", 6.0, 31.0, 0.015, 0.15, -1.5, Ts=0.002, delay=0, u_min=-1.5, u_max=1.5, step=0.8,
             duration=5.0, pm_deg=45.0, noise_std=1e-4, load=0.2),
    two_mode("flex-2.5-11", 2.5, 11.0, 0.03, 0.3, 0.5, Ts=0.01, delay=0, u_min=-3.0, u_max=3.0, step=-1.0,
             duration=10.0, pm_deg=50.0, noise_std=2e-4, load=0.5),
    two_mode("flex-8-40", 8.0, 40.0, 0.02, 0.12, 2.0, Ts=0.002, delay=1, u_min=-1.0, u_max=1.0, step=1.5,
             duration=5.0, pm_deg=40.0, noise_std=1e-4, load=0.2),
)
