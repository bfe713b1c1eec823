"""Verification of a design against a tuning problem's constraints (exact, no surrogate).

Every number here comes from :mod:`eapopt.loop.stability_margins` (``margins``), :mod:`eapopt.loop.noise`,
:func:`eapopt.loop.simulation.simulate` and :mod:`eapopt.loop.metrics`.  The controller's
transfer function is taken in *minimal* form: with ``Kd = 0`` and no derivative
filter, eq. (4)'s common factor ``(z + 1)`` cancels exactly (the derivative state is
identically zero), so it is removed before the margins are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from eapopt.errors import SimulationOverflowError
from eapopt.loop.metrics import LoadMetrics, StepMetrics
from eapopt.loop.noise import noise_gain_of, noise_h2_of
from eapopt.loop.pid import PID
from eapopt.loop.simulation import SimResult, plant_recursion
from eapopt.loop.stability_margins import Margins, margins
from eapopt.tuning.objectives import scenario_metrics

__all__ = ["CONSTRAINT_KEYS", "ConstraintCheck", "PlantVerification", "verify_design", "PM_TOL_DEG", "REL_TOL",
           "margin_checks", "response_checks"]

#: Tolerances of the verification (a verified constraint may miss by at most this).
PM_TOL_DEG = 1e-3
REL_TOL = 1e-6
#: A verified check whose value lies within this fraction of its limit is reported as active.
ACTIVE_RTOL = 0.01

#: What each verified constraint is: key -> (label, what the value is, unit).  A unit ``{u}`` or
#: ``{y}`` is the plant's input or output unit (left out when not stated).
CONSTRAINT_KEYS = {
    "stable": ("closed-loop stability", "max |pole| ", ""),
    "pm_deg": ("phase margin", "", " deg"),
    "gm_db": ("gain margin", "", " dB"),
    "ms": ("Ms", "", ""),
    "mt": ("Mt", "", ""),
    "noise_gain": ("noise gain max|KS|", "", "{u}/{y}"),
    "drive_noise_rms": ("drive noise (rms u from the output noise)", "", "{u}"),
    "well_posed": ("algebraic loop", "", ""),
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


def _pair(value: float, limit: float) -> tuple[str, str]:
    """``value`` and ``limit`` to 4 significant digits, or to as many more as it takes for
    the two to read differently (a pole of modulus 1.00001 against 1)."""
    for d in range(4, 16):
        a, b = f"{value:.{d}g}", f"{limit:.{d}g}"
        if a != b or value == limit:
            return a, f"{limit:.4g}"
    return f"{value:.17g}", f"{limit:.4g}"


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
        return self.value - self.limit if self.sense in (">=", ">") else self.limit - self.value

    def active(self, rtol: float = ACTIVE_RTOL) -> bool:
        """Whether the check holds with its value on its limit: within ``rtol`` of ``|limit|``
        (of 1 for a zero limit), e.g. a drive noise of 0.0299 V against 0.03 V, not 0.0236 V.

        Parameters
        ----------
        rtol : float
            The relative distance from the limit that counts as on it.
        """
        scale = abs(self.limit) if self.limit else 1.0
        return bool(self.ok and math.isfinite(self.value) and abs(self.slack) <= rtol * scale)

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
        elif self.key == "well_posed":
            text = f"{label}: 1 + (Kp + 2Kd/(2Tf+Ts)) b0 = {_num(self.value)} (needs > 0)"
        else:
            v, lim = _pair(self.value, self.limit)
            text = f"{label}: {what}{v}{unit} (needs {self.sense} {lim}{unit}"
            if self.key == "stable" and math.isfinite(self.value) and self.value >= 1.0:
                text += f"; {_num(self.value - 1.0)} outside the unit circle"
            elif self.ok and self.slack < 0:
                text += f"; past it by {_num(-self.slack)}{unit}, within the verification tolerance"
            text += ")"
        return (text + (f" on {self.plant}" if self.plant != "nominal" else "")
                + (f" [{self.where}]" if self.where else ""))


@dataclass(frozen=True)
class PlantVerification:
    """Margins, simulations and metrics of one design on one plant."""

    plant: str
    margins: Margins
    noise_gain: float  # max |KS| (input units per output unit)
    sims: tuple[SimResult, ...]
    metrics: tuple[tuple[StepMetrics, ...], ...]  # per scenario, per step
    ks_h2: float = math.nan  # H2 norm of K S H: rms drive per unit std of e (H = 1 for sensor noise)
    drive_noise_rms: float = math.nan  # noise_std * ks_h2 (nan when the noise is unknown)
    noise_gain_hz: float = math.nan  # where max |KS| is reached (Hz)


def _check(key, plant, value, limit, sense, where="", tol=REL_TOL) -> ConstraintCheck:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        ok = False
    elif sense == ">=":
        ok = value >= limit - tol * max(1.0, abs(limit))
    else:
        ok = value <= limit + tol * max(1.0, abs(limit))
    return ConstraintCheck(key, plant, float(value), float(limit), sense, bool(ok), where)


def _diverged(tp, js: int) -> tuple:
    """The metrics of scenario ``js`` for a response that diverged (or was not simulated)."""
    inf, sc = math.inf, tp.scenarios[js]
    if sc.at_setpoint:
        return tuple(LoadMetrics(k0=k0, t0=math.nan, size=d, scale=scale, peak_deviation=inf, peak_time_s=inf,
                                 settling_time_s=inf, settling_time_5pct_s=inf, steady_state_error=inf, iae=inf,
                                 ise=inf, itae=inf, effort=inf, peak_u=inf, time_saturated_s=inf, band=tp.band)
                     for (k0, _k1, d), scale in zip(sc.loads, tp.load_scales[js]))
    return tuple(StepMetrics(k0=k0, t0=math.nan, y0=math.nan, step=s, overshoot_pct=inf, settling_time_s=inf,
                             settling_time_5pct_s=inf, rise_time_s=inf, peak_time_s=inf, peak_value=inf,
                             steady_state_error=inf, iae=inf, ise=inf, itae=inf, effort=inf, peak_u=inf,
                             time_saturated_s=inf, band=tp.band) for k0, _k1, s in sc.steps)


def margin_checks(cons, pname: str, mg: Margins, ng: float, ng_hz: float, drive_noise: float
                  ) -> list[ConstraintCheck]:
    """Closed-loop stability, PM at every crossover and the optional frequency-domain constraints.

    Parameters
    ----------
    cons : mapping
        The constraints (keys of ``[constraints]``; None: not imposed).
    pname : str
        The plant's name (``"nominal"``), for the messages.
    mg : Margins
        The loop's margins.
    ng, ng_hz : float
        ``max |KS|`` and where it is reached (Hz).
    drive_noise : float
        The rms drive from sensor noise (nan when the noise is unknown).
    """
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
    if cons.get("drive_noise_rms") is not None:
        checks.append(_check("drive_noise_rms", pname, drive_noise, cons["drive_noise_rms"], "<="))
    if cons.get("delay_margin_samples"):
        checks.append(_check("delay_margin_samples", pname, mg.max_stable_delay_samples,
                             float(cons["delay_margin_samples"]), ">=", tol=0.0))
    return checks


def well_posedness(plant, pid: PID) -> float:
    """``1 + (Kp + 2Kd/(2Tf+Ts)) b0``: the algebraic loop through the plant's direct
    feedthrough ``b0`` has a unique solution when this is positive (docs/method.md, section 2)."""
    return 1.0 + (pid.Kp + 2.0 * pid.Kd / (2.0 * pid.Tf + pid.Ts)) * plant_recursion(plant).b0


def response_checks(cons, band: float, pname: str, name: str, at_setpoint: bool, usat, ms
                    ) -> list[ConstraintCheck]:
    """Zero steady-state error of every step (within its settling band; for a load step
    ``band |G(1) d|``), and the optional overshoot (tracking) and peak-input limits.

    Parameters
    ----------
    cons : mapping
        The constraints (keys of ``[constraints]``; None: not imposed).
    band : float
        The settling band (fraction of the step).
    pname, name : str
        The plant's and the scenario's names, for the messages.
    at_setpoint : bool
        A load scenario (its metrics are LoadMetrics).
    usat : array_like
        The applied input over the scenario.
    ms : sequence of StepMetrics or LoadMetrics
        The scenario's metrics, one per step.
    """
    checks = []
    for j, m in enumerate(ms):
        lab = name if len(ms) == 1 else f"{name} {'load' if at_setpoint else 'step'} {j + 1}"
        half = m.halfwidth if at_setpoint else band * abs(m.step)
        checks.append(_check("steady_state_error", pname, abs(m.steady_state_error), half, "<=", lab, tol=0.0))
        if cons.get("overshoot_max_pct") is not None and not at_setpoint:
            checks.append(_check("overshoot_pct", pname, m.overshoot_pct, cons["overshoot_max_pct"], "<=", lab))
    if cons.get("peak_u_max") is not None:
        checks.append(_check("peak_u", pname, float(np.max(np.abs(usat))), cons["peak_u_max"], "<=", name))
    return checks


def verify_design(tp, pid: PID, n_grid: int | None = None, simulator=None, margins_of=None
                  ) -> tuple[tuple[PlantVerification, ...], tuple[ConstraintCheck, ...]]:
    """Exact verification of ``pid`` on every plant and scenario of ``tp``.

    Returns the per-plant verifications and every constraint check (closed-loop
    stability, PM at every crossover, the optional margins, delay margin, overshoot,
    peak input, zero steady-state error).

    ``simulator(plant_index, scenario_index, design) -> SimResult`` replaces
    :func:`eapopt.loop.simulation.simulate` (the tuning's search uses the CasADi-evaluated
    exact loop, which gives the same numbers faster); ``n_grid`` the margins' grid.
    ``margins_of(plant_index, design) -> Margins`` replaces ``margins(plant, design,
    n_grid=n_grid)`` (the same numbers, remembered by the caller).
    """
    pvs, checks = [], []
    for ip, (plant, pname) in enumerate(zip(tp.plants, tp.plant_names)):
        mg = margins(plant, pid, n_grid=n_grid) if margins_of is None else margins_of(ip, pid)
        ng, ng_hz = noise_gain_of(plant, pid, n_grid=n_grid)
        h2 = noise_h2_of(plant, pid, tp.noise_source) if mg.closed_loop_stable else math.inf
        dn = tp.noise_std * h2 if tp.noise_std is not None else math.nan
        checks += margin_checks(tp.constraints, pname, mg, ng, ng_hz, dn)
        wp = well_posedness(plant, pid)
        if wp <= 0:  # no simulation: the algebraic loop has no unique solution
            checks.append(ConstraintCheck("well_posed", pname, wp, 0.0, ">", False))
            mets = tuple(_diverged(tp, js) for js in range(len(tp.scenarios)))
            pvs.append(PlantVerification(pname, mg, ng, (), mets, h2, dn, ng_hz))
            continue
        sims, mets = [], []
        for js in range(len(tp.scenarios)):
            sim, ms, more = _scenario_checks(tp, ip, js, plant, pname, pid, simulator)
            sims.append(sim)
            mets.append(ms)
            checks += more
        pvs.append(PlantVerification(pname, mg, ng, tuple(sims), tuple(mets), h2, dn, ng_hz))
    units = tp.model.units
    return tuple(pvs), tuple(replace(c, units=units) for c in checks)


def _scenario_checks(tp, ip: int, js: int, plant, pname: str, pid: PID, simulator):
    """(simulation, metrics, checks) of scenario ``js`` on plant ``ip``."""
    sc = tp.scenarios[js]
    overflow = False
    with np.errstate(all="ignore"):
        if simulator is not None:
            sim = simulator(ip, js, pid.replace(u_min=sc.u_min, u_max=sc.u_max))
        else:
            try:
                sim = sc.simulate(plant, pid)
            except SimulationOverflowError as exc:  # diverged: the bounded check fails
                sim, overflow = exc.result, True
    if overflow or not (np.all(np.isfinite(sim.y)) and np.all(np.isfinite(sim.u))):
        return sim, _diverged(tp, js), [ConstraintCheck("bounded", pname, math.inf, 0.0, "<=", False, sc.name)]
    ms = scenario_metrics(tp, js, sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u)
    return sim, ms, response_checks(tp.constraints, tp.band, pname, sc.name, sc.at_setpoint, sim.usat, ms)
