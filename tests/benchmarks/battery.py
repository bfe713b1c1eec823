"""The tuning battery: plants of our own making, one per plant class.

Each plant is a continuous-time transfer function discretised by zero-order hold
(python-control), with a dead time of whole samples where it has one, a drive range,
a saturating set-point step and robustness constraints.  The bounds follow one rule
for every plant (:func:`scaled_bounds`), stated so that nothing is tuned to a plant.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Plant:
    name: str
    cls: str                      # the plant class it stands for
    num: tuple                    # continuous-time numerator (descending powers of s)
    den: tuple
    Ts: float
    delay: int                    # dead time in whole samples (on top of the ZOH's)
    u_min: float
    u_max: float
    step: float                   # set-point step (output units)
    duration: float               # s
    pm_deg: float = 45.0
    constraints: dict = field(default_factory=dict)
    noise_std: float | None = None   # sensor noise (output units, 1 sigma)
    load: float = 0.0             # input load step for the load scenario (input units)
    tf_bounds: bool = False       # give Tf a range (the PIDF structure)

    def model(self):
        import control as ct

        from eapopt.models.polynomial import PolynomialModel

        gd = ct.c2d(ct.tf(list(self.num), list(self.den)), self.Ts, "zoh")
        num = np.atleast_1d(np.squeeze(gd.num[0][0])).astype(float)
        den = np.atleast_1d(np.squeeze(gd.den[0][0])).astype(float)
        den = den / den[0]
        num = num / gd.den[0][0][0]
        # descending powers of z -> ascending powers of q^-1 with input delay nk
        nk = len(den) - len(num) + self.delay
        nv = math.nan if self.noise_std is None else self.noise_std ** 2
        return PolynomialModel("arx", self.Ts, A=tuple(den), B=tuple(num), nk=nk, noise_variance=nv,
                               name=self.name)


def scaled_bounds(p: Plant) -> dict[str, list[float]]:
    """One rule for every plant: the gains a drive range, a step and a sampling period allow.

    Kp up to the gain at which 1 % of the step already spans the drive range; Ki up to
    Kp_max / Ts; Kd up to Kp_max * 10 Ts... (equivalently: derivative gain 2 Kd / Ts up
    to 20 Kp_max); Ka up to 4 / Ts (Ka Ts = 4, as the paper's 1000 1/s at 4 ms).
    """
    span = p.u_max - p.u_min
    kp = span / (0.01 * abs(p.step))
    out = {"Kp": [0.0, kp], "Ki": [0.0, kp / p.Ts], "Kd": [0.0, 10.0 * kp * p.Ts], "Ka": [0.0, 4.0 / p.Ts]}
    if p.tf_bounds:
        out["Tf"] = [0.0, 20.0 * p.Ts]
    return out


PLANTS = (
    Plant("thermal", "slow lag, one-sided drive", (2.0,), (60.0, 1.0), Ts=0.5, delay=4, u_min=0.0, u_max=10.0,
          step=15.0, duration=400.0, pm_deg=60.0, noise_std=0.02, load=-2.0),
    Plant("resonance", "light resonance (12 Hz, zeta 0.05)", ((2 * math.pi * 12) ** 2,),
          (1.0, 2 * 0.05 * 2 * math.pi * 12, (2 * math.pi * 12) ** 2), Ts=0.002, delay=0, u_min=-10.0, u_max=10.0,
          step=8.0, duration=3.0, pm_deg=45.0, noise_std=1e-3, load=2.0),
    Plant("nmp-direct", "direct term, non-minimum-phase zeros", (0.072, -0.09, 1.0), (0.24, 1.1, 1.0), Ts=0.01,
          delay=0, u_min=-2.0, u_max=2.0, step=1.5, duration=10.0, pm_deg=50.0, noise_std=1e-3, load=0.4),
    Plant("near-integrator", "near-integrating", (1000.0,), (100.0, 1001.0, 10.0, 1.0)[:0] or (100.0, 1000.1, 1.0),
          Ts=0.01, delay=0, u_min=-1.0, u_max=1.0, step=0.5, duration=10.0, pm_deg=50.0,
          constraints={"ms_max": 1.6}, noise_std=1e-4, load=0.3),
    Plant("deadtime", "first-order lag, 3 samples of dead time", (1.0,), (1.0, 1.0), Ts=0.1, delay=3, u_min=-1.5,
          u_max=1.5, step=1.2, duration=30.0, pm_deg=50.0, constraints={"delay_margin_samples": 1},
          noise_std=5e-3, load=0.4),
    Plant("lag3", "higher-order lag 1/(s+1)^3", (1.0,), (1.0, 3.0, 3.0, 1.0), Ts=0.05, delay=0, u_min=-2.0,
          u_max=2.0, step=1.5, duration=40.0, pm_deg=50.0, noise_std=2e-3, load=0.5, tf_bounds=True),
    Plant("reverse", "reverse-acting (negative DC gain)", (-2.0,), (0.6, 2.3, 1.0), Ts=0.02, delay=0, u_min=-1.0,
          u_max=1.0, step=1.6, duration=15.0, pm_deg=55.0, constraints={"ms_max": 1.5}, noise_std=2e-3,
          load=0.15),
    Plant("pneg-lag2", "second-order lag with P(-1) < 0 and a fast pole", (1.0,), (0.01, 0.2, 1.0), Ts=0.02,
          delay=0, u_min=-3.0, u_max=3.0, step=2.0, duration=6.0, pm_deg=60.0, noise_std=1e-3, load=0.8,
          tf_bounds=True),
    Plant("two-mass", "lag with a resonance above crossover", (400.0,), (1.0, 4.0, 400.0)[:0] or
          np.polymul([1.0, 1.0], [1.0, 4.0, 400.0]).tolist(), Ts=0.01, delay=0, u_min=-2.0, u_max=2.0,
          step=1.5, duration=12.0, pm_deg=50.0, constraints={"ms_max": 1.7, "delay_margin_samples": 1},
          noise_std=1e-3, load=0.5),
    Plant("integrator", "exact integrator with lags", (1000.0,), tuple(np.polymul([1.0, 0.05, 0.0], [0.01, 1.0])),
          Ts=0.001, delay=0, u_min=-1.0, u_max=1.0, step=1.0, duration=1.0, pm_deg=45.0, noise_std=1e-4, load=0.2,
          tf_bounds=True),
    Plant("integrator-rev", "reverse-acting integrator", (-1.0,), (0.5, 1.0, 0.0), Ts=0.02, delay=0, u_min=-1.0,
          u_max=1.0, step=1.0, duration=10.0, pm_deg=45.0, noise_std=1e-3, load=0.2),
    Plant("unstable", "open-loop unstable, DC gain < 0", (1.0,), (0.1, 0.9, -1.0), Ts=0.01, delay=0, u_min=-5.0,
          u_max=5.0, step=1.0, duration=3.0, pm_deg=40.0, noise_std=1e-3, load=0.5),
    Plant("flexure", "two light modes (5, 23 Hz, zeta 0.02), opposite residues: a zero outside the unit circle",
          tuple(np.polysub(np.polymul([(2 * math.pi * 5) ** 2], [1.0, 2 * 0.02 * 2 * math.pi * 23, (2 * math.pi * 23) ** 2]),
                           np.polymul([0.2 * (2 * math.pi * 23) ** 2], [1.0, 2 * 0.02 * 2 * math.pi * 5,
                                                                          (2 * math.pi * 5) ** 2]))),
          tuple(np.polymul([1.0, 2 * 0.02 * 2 * math.pi * 5, (2 * math.pi * 5) ** 2],
                           [1.0, 2 * 0.02 * 2 * math.pi * 23, (2 * math.pi * 23) ** 2])),
          Ts=0.004, delay=0, u_min=-2.0, u_max=2.0, step=1.0, duration=8.0, pm_deg=45.0, noise_std=1e-4, load=0.3,
          tf_bounds=True),
)


def problem_dict(p: Plant, model_path: Path) -> dict[str, Any]:
    """The problem file of plant ``p`` (as a dict): a saturating step (tuned on by default)
    and a load step at the step's level, 10 % into the record."""
    cons = {"pm_deg": p.pm_deg} | dict(p.constraints)
    scen = [{"name": "step", "kind": "step", "size_mm": p.step, "duration_s": p.duration},
            {"name": "load", "kind": "load", "load": p.load, "setpoint": p.step, "t_load_s": 0.1 * p.duration,
             "duration_s": p.duration}]
    return {
        "name": p.name,
        "description": p.cls,
        "plant": {"path": str(model_path)} | ({} if p.noise_std is None else {"noise_std": p.noise_std}),
        "controller": {"Ts": p.Ts, "u_min": p.u_min, "u_max": p.u_max},
        "constraints": cons,
        "bounds": scaled_bounds(p),
        "tuning": {"objective": "settling", "scenarios": ["step"]},
        "scenarios": scen,
    }


#: The two tuning problems of every plant: (label, objective, scenario).
OBJECTIVES = (("settling", "settling", "step"), ("iae-load", "iae-load", "load"))


_TMP = None


def fingerprinted_dict(p: Plant) -> dict[str, Any]:
    """:func:`problem_dict` as the stored DE references' fingerprints take it: without the plant's
    ``noise_std``, which the fingerprint already holds through the plant itself (stating it in the
    problem file as well changed no problem)."""
    d = problem_dict(p, Path("model.json"))
    d["plant"].pop("noise_std", None)
    return d


def problem(p: Plant, **kw):
    """The battery problem of plant ``p`` (a :class:`eapopt.problem.problem_file.Problem`)."""
    global _TMP
    from eapopt.models.polynomial import save_model
    from eapopt.problem.problem_file import problem_from_dict

    if _TMP is None:
        _TMP = Path(tempfile.mkdtemp(prefix="eapopt-battery-"))
    path = _TMP / f"{p.name}.json"
    save_model(p.model(), path)
    return problem_from_dict(problem_dict(p, path, **kw), where=f"battery {p.name}")
