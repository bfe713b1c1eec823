"""Plants unlike the paper's, for the tests of every claim eapopt prints.

* :func:`thermal`: a heater stage, input in %, output in degC, a 30 s lag with 2 s of dead
  time, sampled at 0.5 s (a slow plant with dead time).
* :func:`voice_coil`: a focusing stage, input in A, output in um, an 80 Hz resonance
  (damping 0.05) over a 1 kHz pole, sampled at 5 kHz (a fast resonant plant).

Each is the ZOH discretisation of its continuous model (python-control); a problem for it is
``problem_dict`` of :mod:`eapopt.problem.template` with its drive and a step.
"""

from __future__ import annotations

import math
from pathlib import Path

import control as ct

import eapopt as ea

THERMAL_TS, THERMAL_GAIN, THERMAL_TAU, THERMAL_DELAY = 0.5, 0.6, 30.0, 4  # degC/%, s, samples
VCM_TS, VCM_F_HZ, VCM_ZETA, VCM_GAIN = 2e-4, 80.0, 0.05, 50.0  # s, Hz, -, um/A


def thermal() -> ea.PolynomialModel:
    """0.6 degC/% over a 30 s lag, 2 s (4 samples) of dead time, Ts = 0.5 s."""
    g = ct.sample_system(ct.tf([THERMAL_GAIN], [THERMAL_TAU, 1.0]), THERMAL_TS, "zoh")
    m = ea.PolynomialModel.from_tf(g, name="thermal")
    return m.replace(nk=m.nk + THERMAL_DELAY, units=("%", "degC"))


def voice_coil() -> ea.PolynomialModel:
    """50 um/A, an 80 Hz resonance (zeta 0.05) and a 1 kHz pole, Ts = 0.2 ms."""
    w = 2 * math.pi * VCM_F_HZ
    wp = 2 * math.pi * 1000.0
    g = ct.tf([VCM_GAIN * w ** 2 * wp], [1.0, 2 * VCM_ZETA * w, w ** 2]) * ct.tf([1.0], [1.0, wp])
    m = ea.PolynomialModel.from_tf(ct.sample_system(g, VCM_TS, "zoh"), name="voice-coil")
    return m.replace(units=("A", "um"))


def problem_for(model: ea.PolynomialModel, folder: Path, drive, step: float, **kw):
    """The problem ``problem new`` would write for ``model`` (saved beside it), loaded; ``kw`` are
    extra top-level tables merged in (``constraints``, ``scenarios``, ``tuning``)."""
    from eapopt.problem.problem_file import problem_from_dict
    from eapopt.problem.template import problem_dict

    path = Path(folder) / f"{model.name or 'plant'}.json"
    ea.save_model(model, path)
    d = problem_dict(model, {"path": path.name}, drive, step)
    for key, value in kw.items():
        if isinstance(value, dict):
            d[key] = {**d.get(key, {}), **value}
        else:
            d[key] = value
    return problem_from_dict(d, where="test problem", base=Path(folder)), d
