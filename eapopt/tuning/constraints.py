"""Verification of a design against a tuning problem's constraints (exact, no surrogate).

Every number here comes from :mod:`eapopt.margins` (``loop_margins_of``, ``noise_gain_of``),
:func:`eapopt.simulation.simulate` and :mod:`eapopt.metrics`.  The controller's
transfer function is taken in *minimal* form: with ``Kd = 0`` and no derivative
filter, eq. (4)'s common factor ``(z + 1)`` cancels exactly (the derivative state is
identically zero), so it is removed before the margins are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..control import PID
from ..margins import Margins, loop_margins_of, noise_gain_of
from ..metrics import StepMetrics, multi_step_metrics
from ..simulation import SimResult, simulate

__all__ = ["CONSTRAINT_KEYS", "ConstraintCheck", "PlantVerification", "verify_design", "PM_TOL_DEG", "REL_TOL"]

#: Tolerances of the verification (a verified constraint may miss by at most this).
PM_TOL_DEG = 1e-3
REL_TOL = 1e-6

#: What each verified constraint is: key -> (label, what the value is, unit).  A unit ``{u}`` or
#: ``{y}`` is the plant's input or output unit (left out when not stated).
CONSTRAINT_KEYS = {
    "stable": ("closed-loop stability", "max |pole| ", ""),
    "pm_deg": ("phase margin", "", " deg"),
    "gm_db": ("gain margin", "", " dB"),
    "ms": ("Ms", "", ""),
    "mt": ("Mt", "", ""),
    "noise_gain": ("noise gain max|KS|", "", "{u}/{y}"),
    "delay_margin_samples": ("whole-sample delay tolerated", "", " samples"),
    "bounded": ("bounded simulation", "", ""),
    "steady_state_error": ("steady-state error", "", "{y}"),
    "overshoot_pct": ("overshoot", "", " %"),
    "peak_u": ("peak |u|", "", "{u}"),
}


def constraint_unit(key: str, units: tuple[str, str] = ("", "")) -> str:
    """The unit of a constraint's value, with the plant's (input, output) units filled in
    (``" V/um"``; ``""`` when the unit needs a plant unit that is not stated)."""
    unit = CONSTRAINT_KEYS[key][2]
    if "{" not in unit:
        return unit
    u, y = units
    return "" if ("{u}" in unit and not u) or ("{y}" in unit and not y) else " " + unit.format(u=u, y=y)


def _num(v: float) -> str:
    return f"{v:.4g}"


@dataclass(frozen=True)
class ConstraintCheck:
    """One verified constraint: ``value`` against ``limit`` (``sense`` ">=", "<=" or "<").

    ``key`` (one of :data:`CONSTRAINT_KEYS`) identifies it; the display text
    (:attr:`name`, :meth:`describe`) is derived from the key, value, limit and unit.
    """

    key: str
    plant: str
    value: float
    limit: float
    sense: str
    ok: bool
    where: str = ""
    units: tuple[str, str] = ("", "")  # the plant's (input, output) units, for the text

    @property
    def name(self) -> str:
        """The constraint's label, e.g. ``"phase margin"``."""
        return CONSTRAINT_KEYS[self.key][0]

    @property
    def slack(self) -> float:
        return self.value - self.limit if self.sense == ">=" else self.limit - self.value

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "name": self.name, "plant": self.plant, "value": float(self.value),
                "limit": float(self.limit), "sense": self.sense, "ok": bool(self.ok),
                "slack": float(self.slack), "where": self.where}

    def describe(self) -> str:
        """E.g. ``closed-loop stability: max |pole| 1.002 (needs < 1)`` (4 significant digits)."""
        label, what, _ = CONSTRAINT_KEYS[self.key]
        unit = constraint_unit(self.key, self.units)
        if self.key == "bounded":
            text = f"{label}: {'bounded' if self.ok else 'diverges'}"
        else:
            text = f"{label}: {what}{_num(self.value)}{unit} (needs {self.sense} {_num(self.limit)}{unit})"
        return (text + (f" on {self.plant}" if self.plant != "nominal" else "")
                + (f" [{self.where}]" if self.where else ""))


@dataclass(frozen=True)
class PlantVerification:
    """Margins, simulations and metrics of one design on one plant."""

    plant: str
    margins: Margins
    noise_gain: float
    sims: tuple[SimResult, ...]
    metrics: tuple[tuple[StepMetrics, ...], ...]  # per scenario, per step


def _check(key, plant, value, limit, sense, where="", tol=REL_TOL) -> ConstraintCheck:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        ok = False
    elif sense == ">=":
        ok = value >= limit - tol * max(1.0, abs(limit))
    else:
        ok = value <= limit + tol * max(1.0, abs(limit))
    return ConstraintCheck(key, plant, float(value), float(limit), sense, bool(ok), where)


def _diverged(step, band) -> StepMetrics:
    k0, _, s = step
    inf = math.inf
    return StepMetrics(k0=k0, t0=math.nan, y0=math.nan, step=s, overshoot_pct=inf, settling_time_s=inf,
                       settling_time_5pct_s=inf, rise_time_s=inf, peak_time_s=inf, peak_value=inf,
                       steady_state_error=inf, iae=inf, ise=inf, itae=inf, effort_Vs=inf, peak_u_V=inf,
                       time_saturated_s=inf, band=band)


def _margin_checks(cons, pname: str, mg: Margins, ng: float, ng_hz: float) -> list[ConstraintCheck]:
    """Closed-loop stability, PM at every crossover and the optional frequency-domain constraints."""
    checks = [ConstraintCheck("stable", pname, float(max(abs(p) for p in mg.closed_loop_poles)), 1.0, "<",
                              bool(mg.closed_loop_stable))]
    for c in mg.gain_crossovers:
        checks.append(_check("pm_deg", pname, c.margin, cons["pm_deg"], ">=",
                             f"crossover {c.frequency_hz:.4g} Hz", tol=PM_TOL_DEG / 180.0))
    if not mg.gain_crossovers:
        checks.append(ConstraintCheck("pm_deg", pname, math.inf, cons["pm_deg"], ">=", True, "no gain crossover"))
    if cons.get("gm_db") is not None:
        for c in mg.phase_crossovers:
            checks.append(_check("gm_db", pname, c.margin, cons["gm_db"], ">=",
                                 f"phase crossover {c.frequency_hz:.4g} Hz"))
    if cons.get("ms_max") is not None:
        checks.append(_check("ms", pname, mg.ms, cons["ms_max"], "<=", f"{mg.ms_hz:.4g} Hz"))
    if cons.get("mt_max") is not None:
        checks.append(_check("mt", pname, mg.mt, cons["mt_max"], "<=", f"{mg.mt_hz:.4g} Hz"))
    if cons.get("noise_gain_max") is not None:
        checks.append(_check("noise_gain", pname, ng, cons["noise_gain_max"], "<=", f"{ng_hz:.4g} Hz"))
    if cons.get("delay_margin_samples"):
        checks.append(_check("delay_margin_samples", pname, mg.max_stable_delay_samples,
                             float(cons["delay_margin_samples"]), ">=", tol=0.0))
    return checks


def _response_checks(tp, pname: str, sc, sim: SimResult, ms) -> list[ConstraintCheck]:
    """Zero steady-state error of every step, and the optional overshoot and peak-input limits."""
    cons = tp.constraints
    checks = []
    for j, m in enumerate(ms):
        lab = sc.name if len(ms) == 1 else f"{sc.name} step {j + 1}"
        checks.append(_check("steady_state_error", pname, abs(m.steady_state_error), tp.band * abs(m.step), "<=",
                             lab, tol=0.0))
        if cons.get("overshoot_max_pct") is not None:
            checks.append(_check("overshoot_pct", pname, m.overshoot_pct, cons["overshoot_max_pct"], "<=", lab))
    if cons.get("peak_u_max_V") is not None:
        checks.append(_check("peak_u", pname, float(np.max(np.abs(sim.usat))), cons["peak_u_max_V"], "<=",
                             sc.name))
    return checks


def verify_design(tp, pid: PID, n_grid: int | None = None, simulator=None
                  ) -> tuple[tuple[PlantVerification, ...], tuple[ConstraintCheck, ...]]:
    """Exact verification of ``pid`` on every plant and scenario of ``tp``.

    Returns the per-plant verifications and every constraint check (closed-loop
    stability, PM at every crossover, the optional margins, delay margin, overshoot,
    peak input, zero steady-state error).

    ``simulator(plant_index, scenario_index, design) -> SimResult`` replaces
    :func:`eapopt.simulation.simulate` (the tuning's search uses the CasADi-evaluated
    exact loop, which gives the same numbers faster); ``n_grid`` the margins' grid.
    """
    pvs, checks = [], []
    for ip, (plant, pname) in enumerate(zip(tp.plants, tp.plant_names)):
        mg = loop_margins_of(plant, pid, n_grid=n_grid)
        ng, ng_hz = math.nan, math.nan
        if tp.constraints.get("noise_gain_max") is not None:
            ng, ng_hz = noise_gain_of(plant, pid, n_grid=n_grid)
        checks += _margin_checks(tp.constraints, pname, mg, ng, ng_hz)
        sims, mets = [], []
        for js, sc in enumerate(tp.scenarios):
            d = pid.replace(u_min=sc.u_min, u_max=sc.u_max)
            with np.errstate(all="ignore"):
                sim = simulate(plant, d, sc.r, name=sc.name) if simulator is None else simulator(ip, js, d)
            sims.append(sim)
            if not (np.all(np.isfinite(sim.y)) and np.all(np.isfinite(sim.u))):
                checks.append(ConstraintCheck("bounded", pname, math.inf, 0.0, "<=", False, sc.name))
                mets.append(tuple(_diverged(st, tp.band) for st in sc.steps))
                continue
            ms = multi_step_metrics(sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u, band=tp.band)
            mets.append(ms)
            checks += _response_checks(tp, pname, sc, sim, ms)
        pvs.append(PlantVerification(pname, mg, ng, tuple(sims), tuple(mets)))
    units = tp.model.units
    return tuple(pvs), tuple(replace(c, units=units) for c in checks)
