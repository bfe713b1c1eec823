"""Verification of a design against a tuning problem's constraints (exact, no surrogate).

Every number here comes from :mod:`eapopt.margins` (``loop_margins`` on ``C P``),
:func:`eapopt.simulation.simulate` and :mod:`eapopt.metrics`.  The controller's
transfer function is taken in *minimal* form: with ``Kd = 0`` and no derivative
filter, eq. (4)'s common factor ``(z + 1)`` cancels exactly (the derivative state is
identically zero), so it is removed before the margins are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..control import PID
from ..margins import Margins, loop_margins
from ..metrics import StepMetrics, multi_step_metrics
from ..models import PolynomialModel
from ..simulation import SimResult, simulate

__all__ = ["ConstraintCheck", "PlantVerification", "controller_num_den", "loop_num_den",
           "verify_margins", "noise_gain", "verify_design", "PM_TOL_DEG"]

#: Tolerances of the verification (a verified constraint may miss by at most this).
PM_TOL_DEG = 1e-3
REL_TOL = 1e-6


def controller_num_den(pid: PID) -> tuple[np.ndarray, np.ndarray]:
    """C(z) in descending powers (``PID.tf_num_den``, which drops the common factor when ``beta = 0``)."""
    return pid.tf_num_den()


def loop_num_den(plant: PolynomialModel, pid: PID) -> tuple[np.ndarray, np.ndarray]:
    """L = C P in descending powers of z."""
    nc, dc = controller_num_den(pid)
    npl, dpl = plant.tf_num_den()
    return np.polymul(nc, npl), np.polymul(dc, dpl)


def verify_margins(plant: PolynomialModel, pid: PID, n_grid: int | None = None) -> Margins:
    """:func:`eapopt.margins.loop_margins` of the minimal ``C P`` (``n_grid`` its default if None)."""
    num, den = loop_num_den(plant, pid)
    if n_grid is None:
        return loop_margins(num, den, pid.Ts)
    return loop_margins(num, den, pid.Ts, n_grid=int(n_grid))


def noise_gain(plant: PolynomialModel, pid: PID, n: int = 4000) -> tuple[float, float]:
    """``max |C/(1 + C P)|`` over [0, Nyquist] (V/mm) and where (Hz): grid + refinement."""
    from scipy.optimize import minimize_scalar

    nc, dc = controller_num_den(pid)
    npl, dpl = plant.tf_num_den()
    top = np.polymul(nc, dpl)
    char = np.polyadd(np.polymul(dc, dpl), np.polymul(nc, npl))

    def mag(th):
        z = np.exp(1j * np.asarray(th, float))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs(np.polyval(top, z) / np.polyval(char, z))

    th = np.unique(np.concatenate([[0.0], np.geomspace(1e-6, math.pi, n),
                                   math.pi - np.geomspace(1e-7, 0.3, n // 4), [math.pi]]))
    v = mag(th)
    if not np.all(np.isfinite(v)):
        return math.inf, float(th[np.flatnonzero(~np.isfinite(v))[0]] / (2 * math.pi * pid.Ts))
    i = int(np.argmax(v))
    a, b = th[max(i - 1, 0)], th[min(i + 1, th.size - 1)]
    best, x = float(v[i]), float(th[i])
    if b > a:
        res = minimize_scalar(lambda s: -float(mag(s)), bounds=(a, b), method="bounded",
                              options={"xatol": 1e-10})  # |KS| is flat at its peak: 1e-10 rad moves it by ~1e-20
        if -res.fun > best:
            best, x = float(-res.fun), float(res.x)
    return best, x / (2 * math.pi * pid.Ts)


@dataclass(frozen=True)
class ConstraintCheck:
    """One verified constraint: ``value`` against ``limit`` (``sense`` ">=" or "<=")."""

    name: str
    plant: str
    value: float
    limit: float
    sense: str
    ok: bool
    where: str = ""

    @property
    def slack(self) -> float:
        return self.value - self.limit if self.sense == ">=" else self.limit - self.value

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "plant": self.plant, "value": float(self.value),
                "limit": float(self.limit), "sense": self.sense, "ok": bool(self.ok),
                "slack": float(self.slack), "where": self.where}

    def describe(self) -> str:
        return (f"{self.name} = {self.value:.6g} (needs {self.sense} {self.limit:.6g})"
                + (f" on {self.plant}" if self.plant != "nominal" else "")
                + (f" [{self.where}]" if self.where else ""))


@dataclass(frozen=True)
class PlantVerification:
    """Margins, simulations and metrics of one design on one plant."""

    plant: str
    margins: Margins
    noise_gain: float
    sims: tuple[SimResult, ...]
    metrics: tuple[tuple[StepMetrics, ...], ...]  # per scenario, per step


def _check(name, plant, value, limit, sense, where="", tol=REL_TOL) -> ConstraintCheck:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        ok = False
    elif sense == ">=":
        ok = value >= limit - tol * max(1.0, abs(limit))
    else:
        ok = value <= limit + tol * max(1.0, abs(limit))
    return ConstraintCheck(name, plant, float(value), float(limit), sense, bool(ok), where)


def _diverged(step, band) -> StepMetrics:
    k0, _, s = step
    inf = math.inf
    return StepMetrics(k0=k0, t0=math.nan, y0=math.nan, step=s, overshoot_pct=inf, settling_time_s=inf,
                       settling_time_5pct_s=inf, rise_time_s=inf, peak_time_s=inf, peak_value=inf,
                       steady_state_error=inf, iae=inf, ise=inf, itae=inf, effort_Vs=inf, peak_u_V=inf,
                       time_saturated_s=inf, band=band)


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
    cons = tp.constraints
    pvs, checks = [], []
    for ip, (plant, pname) in enumerate(zip(tp.plants, tp.plant_names)):
        mg = verify_margins(plant, pid, n_grid)
        ng = math.nan
        checks.append(ConstraintCheck("closed-loop stability", pname,
                                      float(max(abs(p) for p in mg.closed_loop_poles)), 1.0, "<=",
                                      bool(mg.closed_loop_stable), "max |pole|"))
        for c in mg.gain_crossovers:
            checks.append(_check("phase margin (deg)", pname, c.margin, cons["pm_deg"], ">=",
                                 f"crossover {c.frequency_hz:.5g} Hz", tol=PM_TOL_DEG / 180.0))
        if not mg.gain_crossovers:
            checks.append(ConstraintCheck("phase margin (deg)", pname, math.inf, cons["pm_deg"], ">=",
                                          True, "no gain crossover"))
        if cons.get("gm_db") is not None:
            for c in mg.phase_crossovers:
                checks.append(_check("gain margin (dB)", pname, c.margin, cons["gm_db"], ">=",
                                     f"phase crossover {c.frequency_hz:.5g} Hz"))
        if cons.get("ms_max") is not None:
            checks.append(_check("Ms", pname, mg.ms, cons["ms_max"], "<=", f"{mg.ms_hz:.5g} Hz"))
        if cons.get("mt_max") is not None:
            checks.append(_check("Mt", pname, mg.mt, cons["mt_max"], "<=", f"{mg.mt_hz:.5g} Hz"))
        if cons.get("noise_gain_max") is not None:
            ng, ng_hz = noise_gain(plant, pid) if n_grid is None else noise_gain(plant, pid, n=n_grid)
            checks.append(_check("noise gain max|KS| (V/mm)", pname, ng, cons["noise_gain_max"], "<=",
                                 f"{ng_hz:.5g} Hz"))
        if cons.get("delay_margin_samples"):
            checks.append(_check("stable delay (samples)", pname, mg.max_stable_delay_samples,
                                 float(cons["delay_margin_samples"]), ">=", tol=0.0))
        sims, mets = [], []
        for js, sc in enumerate(tp.scenarios):
            d = pid.replace(u_min=sc.u_min, u_max=sc.u_max)
            with np.errstate(all="ignore"):
                sim = simulate(plant, d, sc.r, name=sc.name) if simulator is None else simulator(ip, js, d)
            if not (np.all(np.isfinite(sim.y)) and np.all(np.isfinite(sim.u))):
                checks.append(ConstraintCheck("bounded simulation", pname, math.inf, 0.0, "<=", False, sc.name))
                sims.append(sim)
                mets.append(tuple(_diverged(st, tp.band) for st in sc.steps))
                continue
            ms = multi_step_metrics(sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u, band=tp.band)
            sims.append(sim)
            mets.append(ms)
            for j, m in enumerate(ms):
                lab = sc.name if len(ms) == 1 else f"{sc.name} step {j + 1}"
                checks.append(_check("steady-state error (mm)", pname, abs(m.steady_state_error),
                                     tp.band * abs(m.step), "<=", lab, tol=0.0))
                if cons.get("overshoot_max_pct") is not None:
                    checks.append(_check("overshoot (%)", pname, m.overshoot_pct,
                                         cons["overshoot_max_pct"], "<=", lab))
            if cons.get("peak_u_max_V") is not None:
                checks.append(_check("peak |u| (V)", pname, float(np.max(np.abs(sim.usat))),
                                     cons["peak_u_max_V"], "<=", sc.name))
        pvs.append(PlantVerification(pname, mg, ng, tuple(sims), tuple(mets)))
    return tuple(pvs), tuple(checks)
