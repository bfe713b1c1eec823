"""Seeded draws of plants from the plant classes tuning must handle (beside :mod:`flexure_class`).

Each class draws :data:`PER_CLASS` plants from its own seed: gains (and their signs), time
constants and sampling periods vary within the class, and the drive range, step and horizon
follow from the draw by one rule per class (the step saturates the drive; the horizon is a
fixed multiple of the plant's slowest time scale).  Every plant is written as a user would
(:func:`battery.problem`: eq. (4) with back-calculation, the drive limits, a saturating step,
a PM constraint, sensor noise, the bounds of :func:`battery.scaled_bounds`).

The classes:

* ``integrator``: ``g / (s^n (t1 s + 1)(t2 s + 1))`` with ``n`` = 1 or 2 poles at s = 0, either sign
  (the double integrator has a derivative filter range: PIDF);
* ``unstable``: ``g / ((s - a)(t s + 1))``, one right-half-plane pole, either sign;
* ``piezo``: a lightly damped mode ``g w^2 / (s^2 + 2 z w s + w^2)`` sampled at 20-100 us, tuned as
  PI and as PIDF;
* ``deadtime``: ``g e^{-d Ts s} / (t s + 1)`` with 8-30 samples of dead time and a one-sided drive
  ``[0, u_max]`` (a reverse-acting draw steps down);
* ``creep``: ``g ((1 - c) / (t1 s + 1) + c / (t2 s + 1))``, an EAP-like creep (a slow second time
  constant ``t2`` of 10-30 ``t1`` carrying a fraction ``c`` of the gain).

The gains' signs alternate within a class (+, -, +, ...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from battery import Plant

PER_CLASS = 3
CLASSES = ("integrator", "unstable", "piezo", "deadtime", "creep")
_SEEDS = {"integrator": 101, "unstable": 202, "piezo": 303, "deadtime": 405, "creep": 505}


@dataclass(frozen=True)
class ClassPlant:
    """A drawn plant, the class it belongs to and the controller structure it is tuned with.

    Attributes
    ----------
    cls : str
        The class (:data:`CLASSES`).
    plant : battery.Plant
        The plant and its problem.
    structure : str or None
        ``"pi"`` when the user asks for a PI (``--structure pi``), else None (the problem's own choice).
    """

    cls: str
    plant: Plant
    structure: str | None = None

    @property
    def name(self) -> str:
        return self.plant.name


def _r(x: float) -> float:
    """Three significant digits (the draws read like numbers a user writes)."""
    return float(f"{x:.3g}")


def _logu(rng, lo: float, hi: float) -> float:
    return _r(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _sign(i: int) -> float:
    """The signs of a class's draws alternate (+, -, +, ...)."""
    return -1.0 if i % 2 else 1.0


def integrators(n: int = PER_CLASS) -> list[ClassPlant]:
    rng = np.random.default_rng(_SEEDS["integrator"])
    out = []
    for i in range(n):
        poles = 2 if i == n - 1 else 1
        g = _sign(i) * _logu(rng, 0.3, 300.0)
        t1 = _logu(rng, 0.02, 0.5)
        t2 = _r(t1 * rng.uniform(0.05, 0.3))
        Ts = _r(t1 / rng.uniform(6.0, 12.0))
        u = _r(rng.uniform(0.5, 10.0))
        den = np.polymul(np.polymul([t1, 1.0], [t2, 1.0]), [1.0] + [0.0] * poles)
        # the fastest the drive moves the output over t1 (or over t1^2 for a double integrator)
        rate = abs(g) * u * (t1 if poles == 1 else t1 * t1)
        step = _r(np.sign(rng.uniform(-1, 1)) * rate * rng.uniform(3.0, 8.0))
        out.append(ClassPlant("integrator", Plant(
            f"int{poles}-{i + 1}", f"{poles} pole(s) at s=0, gain {g:g}, lags {t1:g} s, {t2:g} s", (g,),
            tuple(float(v) for v in den), Ts=Ts, delay=0, u_min=-u, u_max=u, step=step, duration=_r(60 * t1 * poles),
            pm_deg=45.0, noise_std=_r(1e-4 * abs(step)), load=_r(0.2 * u), tf_bounds=poles == 2)))
    return out


def unstable(n: int = PER_CLASS) -> list[ClassPlant]:
    rng = np.random.default_rng(_SEEDS["unstable"])
    out = []
    for i in range(n):
        g = _sign(i) * _logu(rng, 0.2, 50.0)
        a = _logu(rng, 0.3, 5.0)
        t = _r(rng.uniform(0.05, 0.2) / a)
        Ts = _r(t / rng.uniform(4.0, 10.0))
        u = _r(rng.uniform(1.0, 10.0))
        # the levels the drive can hold lie within |y| < |g| u / a; the step asks for a third of that
        step = _r(np.sign(rng.uniform(-1, 1)) * abs(g) * u / a * rng.uniform(0.2, 0.4))
        out.append(ClassPlant("unstable", Plant(
            f"unst-{i + 1}", f"one RHP pole at {a:g} rad/s, lag {t:g} s, gain {g:g}", (g,),
            tuple(float(v) for v in np.polymul([1.0, -a], [t, 1.0])), Ts=Ts, delay=0, u_min=-u, u_max=u, step=step,
            duration=_r(10.0 / a), pm_deg=40.0, noise_std=_r(1e-4 * abs(step)), load=_r(0.1 * u))))
    return out


def piezos(n: int = PER_CLASS + 1) -> list[ClassPlant]:
    rng = np.random.default_rng(_SEEDS["piezo"])
    out = []
    for i in range(n):
        Ts = _r(rng.uniform(20e-6, 100e-6))
        f = _r(rng.uniform(0.04, 0.1) / Ts)
        z = _r(rng.uniform(0.01, 0.05))
        g = _sign(i) * _logu(rng, 0.05, 20.0)
        u = _r(rng.uniform(10.0, 150.0))
        w = 2 * math.pi * f
        step = _r(np.sign(g) * abs(g) * u * rng.uniform(0.3, 0.6))
        pi = i % 2 == 0
        out.append(ClassPlant("piezo", Plant(
            f"piezo-{'pi' if pi else 'pidf'}-{i + 1}", f"piezo stage, {f:g} Hz mode, zeta {z:g}, gain {g:g}",
            (g * w * w,), (1.0, 2 * z * w, w * w), Ts=Ts, delay=0, u_min=-u, u_max=u, step=step,
            duration=_r(60.0 / f), pm_deg=45.0, noise_std=_r(1e-4 * abs(step)), load=_r(0.1 * u),
            tf_bounds=not pi), "pi" if pi else None))
    return out


def deadtimes(n: int = PER_CLASS) -> list[ClassPlant]:
    rng = np.random.default_rng(_SEEDS["deadtime"])
    out = []
    for i in range(n):
        g = _sign(i) * _logu(rng, 0.2, 20.0)
        t = _logu(rng, 0.5, 50.0)
        Ts = _r(t / rng.uniform(6.0, 15.0))
        d = int(rng.integers(8, 31))
        u = _r(rng.uniform(1.0, 20.0))
        step = _r(g * u * rng.uniform(0.4, 0.7))
        out.append(ClassPlant("deadtime", Plant(
            f"dead-{d}-{i + 1}", f"lag {t:g} s, {d} samples of dead time, one-sided drive, gain {g:g}", (g,),
            (t, 1.0), Ts=Ts, delay=d, u_min=0.0, u_max=u, step=step, duration=_r(4 * d * Ts + 10 * t), pm_deg=50.0,
            noise_std=_r(1e-3 * abs(step)), load=_r(0.1 * u))))
    return out


def creeps(n: int = PER_CLASS) -> list[ClassPlant]:
    rng = np.random.default_rng(_SEEDS["creep"])
    out = []
    for i in range(n):
        g = _sign(i) * _logu(rng, 0.05, 5.0)
        t1 = _logu(rng, 0.005, 0.5)
        t2 = _r(t1 * rng.uniform(10.0, 30.0))
        c = _r(rng.uniform(0.1, 0.35))
        Ts = _r(t1 / rng.uniform(3.0, 8.0))
        u = _r(rng.uniform(2.0, 10.0))
        num = np.polyadd(np.polymul([g * (1 - c)], [t2, 1.0]), np.polymul([g * c], [t1, 1.0]))
        step = _r(np.sign(rng.uniform(-1, 1)) * abs(g) * u * rng.uniform(0.3, 0.6))
        out.append(ClassPlant("creep", Plant(
            f"creep-{i + 1}", f"EAP-like creep: lag {t1:g} s, creep {t2:g} s carrying {c:g}, gain {g:g}",
            tuple(float(v) for v in num), tuple(float(v) for v in np.polymul([t1, 1.0], [t2, 1.0])), Ts=Ts, delay=0,
            u_min=-u, u_max=u, step=step, duration=_r(3 * t2), pm_deg=60.0, noise_std=_r(1e-3 * abs(step)),
            load=_r(0.2 * u))))
    return out


def draws(classes=CLASSES) -> list[ClassPlant]:
    """Every drawn plant of the named classes, class by class."""
    makers = {"integrator": integrators, "unstable": unstable, "piezo": piezos, "deadtime": deadtimes,
              "creep": creeps}
    return [cp for c in classes for cp in makers[c]()]
