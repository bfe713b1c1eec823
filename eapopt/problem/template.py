"""A complete problem file for any plant: what ``eapopt problem new`` writes and ``tune --drive`` uses.

:func:`problem_dict` builds the problem (a dict in the schema of ``docs/problem-file.md``)
from a model, the drive limits and a step size: Ts and units come from the model, the
bounds from :func:`eapopt.problem.problem_file.default_bounds`, the step's horizon from the plant's
slowest pole (:func:`step_duration`).  :func:`problem_toml` writes it as a commented TOML
file that :func:`eapopt.problem.problem_file.load_problem` reads back to the same problem.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from eapopt.data.units import controller_gain_units, ratio, suffix, times
from eapopt.errors import ProblemError
from eapopt.loop.scenarios import check_holdable
from eapopt.models.polynomial import PolynomialModel
from eapopt.problem.bounds import FILTER_MAX_SAMPLES
from eapopt.problem.problem_file import default_bounds

__all__ = ["problem_dict", "problem_toml", "step_duration", "step_name", "default_step", "default_scenarios",
           "MIN_STEP_SAMPLES", "MAX_STEP_SAMPLES"]

#: The horizon of a generated step scenario, in samples: at least / at most.
MIN_STEP_SAMPLES = 500
MAX_STEP_SAMPLES = 10_000
#: Multiples of the plant's slowest time constant a generated step lasts.
STEP_TIME_CONSTANTS = 10.0


#: A pole within this distance of z = 1 integrates for every horizon a step scenario gets (its time
#: constant is beyond 1e6 samples): :func:`step_duration` and :func:`default_step` treat it as an
#: integrator (a fitted integrator's pole lies a rounding inside z = 1).
NEAR_UNIT_POLE = 1e-6


def _near_unit_pole(model: PolynomialModel) -> float | None:
    """The largest real pole in ``[1 - NEAR_UNIT_POLE, 1)`` (None when there is none)."""
    p = model.poles()
    near = p[(np.abs(p.imag) < 1e-12) & (p.real >= 1 - NEAR_UNIT_POLE) & (p.real < 1)].real
    return float(np.max(near)) if near.size else None


def _slowest_time_constant(model: PolynomialModel) -> float:
    """The slowest time constant (s) of the poles inside the unit circle (0 without one)."""
    p = np.abs(model.poles())
    p = p[(p > 0) & (p < 1 - NEAR_UNIT_POLE)]  # integrators (and poles outside the circle) have no time constant
    return float(np.max(-model.Ts / np.log(p))) if p.size else 0.0


def duration_note(model: PolynomialModel, duration: float) -> str:
    """The comment ``problem new`` writes beside a step's ``duration_s``: how it was chosen.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    duration : float
        The horizon written (s).
    """
    if abs(duration - step_duration(model)) > 1e-9 * duration:
        return "s: horizon (as given by --duration)"
    tau = _slowest_time_constant(model)
    ten = STEP_TIME_CONSTANTS * tau
    if ten / model.Ts > MAX_STEP_SAMPLES:
        return (f"s: horizon ({MAX_STEP_SAMPLES:,} samples, the most: {STEP_TIME_CONSTANTS:g} open-loop time "
                f"constants would be {ten:.3g} s)")
    if ten / model.Ts < MIN_STEP_SAMPLES:
        what = f"would be {ten:.3g} s" if tau else "do not exist (an integrator)"
        return f"s: horizon ({MIN_STEP_SAMPLES} samples, the least: {STEP_TIME_CONSTANTS:g} open-loop time constants {what})"
    return f"s: horizon ({STEP_TIME_CONSTANTS:g} open-loop time constants of {tau:.3g} s)"


def step_duration(model: PolynomialModel) -> float:
    """A horizon (s) for a step scenario on ``model``: 10 times the slowest time constant of its
    poles inside the unit circle (``-Ts / ln|p|``; an integrator has none), within 500 and 10,000
    samples, rounded up to a readable value.

    A closed loop usually settles faster than the open-loop plant; ten open-loop time constants
    leave room for a slow, well-damped design and for the settling metric to see the end.
    """
    n = min(max(STEP_TIME_CONSTANTS * _slowest_time_constant(model) / model.Ts, MIN_STEP_SAMPLES), MAX_STEP_SAMPLES)
    d = n * model.Ts
    e = 10 ** math.floor(math.log10(d))
    return float(math.ceil(d / e * 2 - 1e-9) / 2 * e)  # 1, 1.5, 2, 2.5, ... times a power of ten


#: Upper bound of the derivative filter time constant a generated problem tunes, in samples
#: (the floor of the range a problem that states no filter derives, :func:`eapopt.problem.bounds.derived_filter_range`).
TF_MAX_SAMPLES = int(FILTER_MAX_SAMPLES)


def _tf_max(Ts: float) -> float:
    return float(f"{TF_MAX_SAMPLES * Ts:.6g}")


def step_name(size: float, unit: str) -> str:
    """``step-80um`` (``step-0.8`` without a unit)."""
    return f"step-{size:g}{unit}"


def problem_dict(model: PolynomialModel, plant: dict[str, str], drive: tuple[float, float], step: float, *,
                 pm_deg: float = 60.0, delay_margin: int | None = None, duration: float | None = None,
                 name: str = "mine", description: str = "", band_hz: float | None = None) -> dict[str, Any]:
    """The problem (the parsed-TOML dict of ``docs/problem-file.md``) of a step on ``model``.

    Parameters
    ----------
    model : PolynomialModel
        The plant; Ts, units and the bounds' scale come from it.
    plant : dict
        The ``[plant]`` table: ``{"path": "m.json"}`` or ``{"model": "<shipped name>"}``.
    drive : (float, float)
        Drive limits ``(u_min, u_max)`` (absolute input units).
    step : float
        Step size (output unit), from rest at t = 0 at the model's operating point
        (``model.offsets``; a model with one gets an ``[operating_point]`` table and a scenario
        whose ``setpoint`` is the absolute level after the step).
    pm_deg, delay_margin : constraints (a phase margin, optionally whole samples of delay).
    duration : float, optional
        Horizon of the step (s); default :func:`step_duration`.
    name, description : str
        The problem's name and description (default: one made from the plant and step).
    band_hz : float, optional
        The top of the band the model's data support (:func:`default_bounds`; None: Nyquist).

    Raises
    ------
    ProblemError
        ``u_min >= u_max``, a zero step, a bad duration or margin.
    InfeasibleError
        The drive cannot hold the step at steady state (the message gives the input needed).
    """
    lo, hi = float(drive[0]), float(drive[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ProblemError(f"--drive LO HI needs LO < HI (finite), got {lo:g} {hi:g}")
    if not (math.isfinite(step) and step != 0):
        raise ProblemError(f"--step must be a non-zero size, got {step:g}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ProblemError(f"--duration must be a positive number of seconds, got {duration:g}")
    if not 0 < pm_deg < 180:
        raise ProblemError(f"--pm must lie in (0, 180) degrees, got {pm_deg:g}")
    if delay_margin is not None and delay_margin < 0:
        raise ProblemError(f"--delay-margin must be >= 0 samples, got {delay_margin}")
    y_unit = model.output_unit
    u0, y0 = model.offsets
    check_holdable(model, [step], lo - u0, hi - u0,
                   f"a step of {step:g}{suffix(y_unit)}{_from_op(model)} within [{lo:g}, {hi:g}]{suffix(model.input_unit)}",
                   offsets=model.offsets)
    dur = duration if duration is not None else step_duration(model)
    if dur < 2 * model.Ts:
        raise ProblemError(f"--duration {dur:g} s is shorter than 2 samples (Ts = {model.Ts:g} s)")
    b = default_bounds(model, lo - u0, hi - u0, band_hz=band_hz).as_dict()
    # eq. (4)'s derivative has its pole at z = -1; a plant sampled fast through a ZOH has a zero
    # near z = -1 (relative degree >= 2), and the two make a closed-loop pole on the unit circle
    # for any Kd > 0.  The derivative filter Tf moves that pole inside: tuned by default.
    b["Tf"] = (0.0, _tf_max(model.Ts))
    has_op = model.offsets != (0.0, 0.0)
    sname = f"step-to-{_level(y0 + step):g}{y_unit}" if has_op else step_name(step, y_unit)
    cons: dict[str, Any] = {"pm_deg": float(pm_deg)}
    if delay_margin:
        cons["delay_margin_samples"] = int(delay_margin)
    scen: dict[str, Any] = {"name": sname, "kind": "step"}
    scen.update({"setpoint": _level(y0 + step)} if has_op else {"size": float(step)})
    scen.update({"duration_s": float(dur), "t_step_s": 0.0})
    out = {
        "name": name,
        "description": description or f"{model.structure.upper()} plant, a step "
                                      + (f"from {y0:.6g} to {_level(y0 + step):g}{suffix(y_unit)}" if has_op
                                         else f"of {step:g}{suffix(y_unit)}")
                                      + f" within [{lo:g}, {hi:g}]{suffix(model.input_unit)}, PM >= {pm_deg:g} deg",
        "plant": dict(plant),
        "controller": {"law": "paper-eq4", "antiwindup": "back-calculation", "derivative_filter_s": 0.0,
                       "Ts": model.Ts, "u_min": lo, "u_max": hi},
        "design": {"pm_deg": float(pm_deg)},
        "constraints": cons,
        "bounds": {k: list(v) for k, v in b.items()},
        "tuning": {"objective": "settling", "band": 0.02, "scenarios": [sname], "aggregate": "worst",
                   "widen_bounds": True},
        "scenarios": [scen],
    }
    if has_op:
        out["operating_point"] = {"input": float(u0), "output": float(y0)}
    return out


def _level(x: float) -> float:
    """An absolute level as written (12 significant digits: 40.0, not 39.999999999999993)."""
    return float(f"{x:.12g}")


def _from_op(model: PolynomialModel) -> str:
    """`` from 22 degC`` for a model with an operating point, else nothing."""
    if model.offsets == (0.0, 0.0):
        return ""
    return f" from {model.offsets[1]:.6g}{suffix(model.output_unit)}"


def _v(x: Any) -> str:
    """A TOML value."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return _float(x)
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_v(v) for v in x) + "]"
    raise TypeError(f"no TOML for {type(x).__name__}")


def _float(x: float) -> str:
    """A TOML float to the digits it needs: the shortest of 1 to 15 significant digits that reads
    back within 1e-12 of ``x`` (``1.4``, not ``1.4000000000000001``; ``inf``; ``1e-05``)."""
    if not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    for d in range(1, 16):
        v = float(f"{x:.{d}g}")
        if abs(v - x) <= 1e-12 * abs(x):
            return repr(v)
    return repr(x)


def _table(lines: list[str], rows: list[tuple[str, Any, str]]) -> None:
    for k, v, note in rows:
        text = f"{k} = {_v(v)}"
        lines.append(f"{text:<40s}# {note}" if note else text)


def problem_toml(d: dict[str, Any], model: PolynomialModel, source: str = "") -> str:
    """The problem ``d`` (from :func:`problem_dict`) as a commented TOML file."""
    u, y = model.units
    gu = controller_gain_units(u, y)
    c, sc = d["controller"], d["scenarios"][0]
    plant_key, plant_val = next(iter(d["plant"].items()))
    lines = [
        "# Problem file written by `eapopt problem new`" + (f" for {source}" if source else "") + ".",
        f"# Plant: {model.structure.upper()} model, Ts = {model.Ts:g} s, {plant_gain_text(model, sc['duration_s'])}"
        + (f", input in {u}, output in {y}" if u and y else
           f", input in {u or '(unit not stated)'}, output in {y or '(unit not stated)'}") + ".",
        "# Every section and key is explained in docs/problem-file.md; edit freely, then",
        "#   eapopt tune --problem THIS_FILE      (and eapopt design --method paper --problem THIS_FILE)",
        "",
    ]
    _table(lines, [("name", d["name"], ""), ("description", d["description"], "")])
    lines += ["", "[plant]"]
    _table(lines, [(plant_key, plant_val, "relative to this file's folder" if plant_key == "path" else
                    "a model shipped with eapopt")])
    if "operating_point" in d:
        op = d["operating_point"]
        lines += ["", "[operating_point]                       # the model's offsets: every drive limit and "
                  "set-point below is absolute"]
        _table(lines, [("input", op["input"], f"u0{' (' + u + ')' if u else ''}"),
                       ("output", op["output"], f"y0{' (' + y + ')' if y else ''}: the plant at rest at u0")])
    lines += ["", "[controller]"]
    _table(lines, [
        ("law", c["law"], "C(z) = Kp + Ki Ts/(z-1) + (2 Kd/Ts)(z-1)/(z+1)"),
        ("antiwindup", c["antiwindup"], "or \"none\", \"clamping\""),
        ("derivative_filter_s", c["derivative_filter_s"], "s; 0 = eq. (4) exactly (derivative pole at z = -1)"),
        ("Ts", c["Ts"], "s: the model's sampling period (they must agree)"),
        ("u_min", c["u_min"], f"drive limits{' (' + u + ')' if u else ''}"),
        ("u_max", c["u_max"], ""),
    ])
    lines += ["", "[design]                                # targets of eapopt design --method paper"]
    _table(lines, [("pm_deg", d["design"]["pm_deg"], "deg")])
    lines += ["", "[constraints]                           # every tuned design must keep these (verified)"]
    _table(lines, [(k, v, {"pm_deg": "deg, at every gain crossover",
                           "delay_margin_samples": "whole samples of loop delay the design must tolerate"}.get(k, ""))
                   for k, v in d["constraints"].items()])
    lines += ["", "# Optional constraints: gm_db, ms_max, mt_max, noise_gain_max"
              + (f" ({gu['Kp']})" if gu["Kp"] else "") + ", overshoot_max_pct, peak_u_max"
              + (f" ({u})" if u else "") + ", drive_noise_rms" + (f" ({u} rms)" if u else " (rms)") + "."]
    lines += ["# " + _drive_noise_note(model, float(c["u_min"]), float(c["u_max"]), d.get("plant", {}))]
    lines += ["", "[bounds]                                # scaled to this plant: eapopt.problem.problem_file.default_bounds"]
    _table(lines, [(k, v, gu.get(k, "") if k != "Tf" else "s: derivative filter, tuned (eq. (4)'s unfiltered "
                    "derivative can destabilise a plant with a zero near z = -1)") for k, v in d["bounds"].items()])
    lines += ["", "[tuning]"]
    t = d["tuning"]
    _table(lines, [("objective", t["objective"], "or overshoot, iae, ise, itae, effort, or a table of weights"),
                   ("band", t["band"], "settling band, a fraction of the step"),
                   ("scenarios", t["scenarios"], "the scenarios the objective covers"),
                   ("aggregate", t["aggregate"], "or \"sum\" over several scenarios"),
                   ("widen_bounds", t["widen_bounds"], "an upper gain bound the optimum sits on is widened "
                    "10x and re-tuned (at most twice); false: report it")])
    lines += ["", "[[scenarios]]"]
    level = (("setpoint", sc["setpoint"], f"absolute level after the step{' (' + y + ')' if y else ''}, from rest "
              f"at the operating point") if "setpoint" in sc else
             ("size", sc["size"], f"step size{' (' + y + ')' if y else ''}, from rest"))
    _table(lines, [("name", sc["name"], ""), ("kind", sc["kind"], "or \"back-and-forth\", \"file\", \"load\""),
                   level,
                   ("duration_s", sc["duration_s"], duration_note(model, sc["duration_s"])),
                   ("t_step_s", sc["t_step_s"], "s: when the step happens")])
    return "\n".join(lines) + "\n"


def _drive_noise_note(model: PolynomialModel, lo: float, hi: float, plant: dict) -> str:
    """What ``drive_noise_rms`` does when it is left out: its default limit, and whether it applies."""
    from eapopt.problem.problem_file import DRIVE_NOISE_FRACTION

    u, y = model.units
    lim = DRIVE_NOISE_FRACTION * (hi - lo)
    text = (f"drive_noise_rms applies by default: {lim:.4g}{suffix(u)} rms "
            f"({100 * DRIVE_NOISE_FRACTION:g} % of the drive range) whenever the sensor noise is known")
    v = model.noise_variance
    if plant.get("noise_std") is not None:
        return text + f" (here [plant] noise_std = {plant['noise_std']:g}{suffix(y)}); inf lifts it."
    if math.isfinite(v) and v > 0:
        return text + f" (here the model's noise variance: {math.sqrt(v):.3g}{suffix(y)} rms); inf lifts it."
    return text + " ([plant] noise_std, or a model with a noise variance; this one has none)."


#: A real pole whose time constant exceeds this many scenario horizons makes the plant an
#: integrator over the horizon (:func:`plant_gain_text`).
INTEGRATING_HORIZONS = 10.0


def plant_gain_text(model: PolynomialModel, horizon_s: float) -> str:
    """The plant's gain as a problem file's header states it: its DC gain, or for a plant that
    integrates over the scenario horizon ``horizon_s`` (poles at z = 1, or a fitted integrator:
    a real pole whose time constant exceeds :data:`INTEGRATING_HORIZONS` horizons, whose DC
    gain is then no steady state the loop ever sees) the rate it integrates at, in output
    units per input unit and second.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    horizon_s : float
        The step scenario's horizon (s).
    """
    import numpy as np

    rate_unit = ratio(model.output_unit, times(model.input_unit, "s"))
    m = model.integrators()
    if m:
        rate = model.low_frequency_gain() / model.Ts**m
        sec = "s" if m == 1 else f"s^{m}"
        unit = ratio(model.output_unit, times(model.input_unit, sec))
        return (f"an integrating plant ({m} pole{'s' if m > 1 else ''} at z = 1): it integrates its input at "
                f"{rate:.4g}{suffix(unit)}")
    g = float(model.dc_gain())
    poles = model.poles()
    real = poles[(np.abs(poles.imag) < 1e-12) & (poles.real > 0) & (poles.real < 1)].real
    if math.isfinite(g) and real.size:
        p = float(np.max(real))
        tau = -model.Ts / math.log(p)
        if tau > INTEGRATING_HORIZONS * horizon_s:
            rate = g * -math.log(p) / model.Ts
            return (f"DC gain {g:.4g}{suffix(model.gain_unit)} from a pole at z = {p:.12g} (time constant "
                    f"{tau:.3g} s, {tau / horizon_s:.3g}x the {horizon_s:g} s horizon): over the horizon it integrates "
                    f"its input at {rate:.4g}{suffix(rate_unit)}, a fitted integrator")
    return f"DC gain {g:.4g}{suffix(model.gain_unit)}"


def default_step(model: PolynomialModel, u_min: float, u_max: float) -> tuple[float, str]:
    """A step size that makes sense for ``model`` driven within ``[u_min, u_max]``, and why.

    Half the output the drive holds at steady state (``G(1) * u_max``, or ``u_min`` for a
    negative gain), rounded to two significant digits; without finite limits, the output of a
    unit input at steady state; for a plant without a finite, non-zero DC gain, or with a pole
    within :data:`NEAR_UNIT_POLE` of z = 1 (a fitted integrator), 1.
    """
    g = float(model.dc_gain())
    y = model.output_unit
    lim = u_max if g > 0 else u_min
    if not (math.isfinite(g) and g != 0):
        return 1.0, "the plant has no finite DC gain: a unit step"
    near = _near_unit_pole(model)
    if near is not None:
        return 1.0, (f"the plant integrates over any horizon (a pole at z = {near:.12g}; its DC gain "
                     f"{g:.4g}{suffix(model.gain_unit)} is never reached): a unit step")
    if not math.isfinite(lim) or lim == 0:
        s = _sig2(abs(g))
        return s, f"no finite drive limit: the steady-state output of a unit input ({s:g}{suffix(y)})"
    s = _sig2(abs(0.5 * g * lim))
    return s, (f"half the output the drive holds at steady state (DC gain {g:.4g}{suffix(model.gain_unit)} "
               f"x {lim:g}{suffix(model.input_unit)} / 2)")


def _sig2(x: float) -> float:
    return float(f"{x:.2g}")


def default_scenarios(model: PolynomialModel, designs) -> tuple[tuple, str]:
    """One step scenario for comparing ``designs`` on ``model`` without a problem file, and a note.

    The size is :func:`default_step` for the narrowest drive range among the designs; the
    scenario names no drive limits, so each design runs at its own; the horizon is
    :func:`step_duration`.
    """
    from eapopt.data.signals import step as step_reference
    from eapopt.loop.scenarios import Scenario

    lo = max(d.u_min for d in designs)
    hi = min(d.u_max for d in designs)
    size, why = default_step(model, lo, hi)
    dur = step_duration(model)
    name = step_name(size, model.output_unit)
    sc = Scenario(name, step_reference(size, duration=dur, name=name))
    return (sc,), (f"scenario {name}: a {size:g}{suffix(model.output_unit)} step over {dur:g} s, {why}; "
                   "each design at its own drive limits (give --problem or --step for others)")
