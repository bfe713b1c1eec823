"""``eapopt design``: the paper's pole-cancellation design (or the convex design)."""

from __future__ import annotations

import math
import sys

from eapopt._util.formatting import fmt, table
from eapopt.commands._common import model_arg, problem_scenarios
from eapopt.commands._numbers import angle, complex_number, finite, positive, real, whole
from eapopt.commands._preflight import Paths, preflight
from eapopt.data.units import gains_text, label
from eapopt.errors import DesignError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "design",
        help="PID design from a model (the paper's pole cancellation, or convex loop shaping)",
        description="Design a PID for a model. --method paper reproduces the paper's eqs. (4)-(5). "
                    "The drive limits, the phase-margin target and Ka come from the problem file "
                    "(default problems/paper.toml: +-7 V, 60 deg, Ka = 50, for the paper's plant; another "
                    "plant without --problem: unsaturated, 60 deg) unless given here; without a Ka, Ka = Ki/Kp "
                    "(a tracking time equal to the integral time, as eapopt tune's paper row and starts).",
    )
    p.add_argument("--method", choices=("paper", "convex"), default="paper")
    p.add_argument("--model", help="model JSON or name (paper-eq3, paper-eq2); default: the problem's plant")
    tgt = p.add_mutually_exclusive_group()
    tgt.add_argument("--pm", type=angle(), metavar="DEG", help="phase-margin target (default: the problem's [design])")
    tgt.add_argument("--crossover-hz", type=positive(), metavar="F", help="crossover-frequency target")
    tgt.add_argument("--kc", type=finite(), help="eq. (5)'s gain, given directly")
    p.add_argument("--cancel", type=complex_number(), nargs="+", metavar="P",
                   help="plant poles to cancel: two real poles, a complex pole such as 0.99+0.0997j (its "
                        "conjugate comes with it), or one real pole (a PI); default: the two nearest the origin "
                        "when they are both real or a pair, else the first choice that meets the target")
    p.add_argument("--pole-digits", type=whole(0, 17), help="round the cancelled poles (the paper prints 4)")
    p.add_argument("--ka", type=real(0.0), help="back-calculation gain Ka (default: the problem's [design] Ka, else Ki/Kp, "
                                                  "within the problem's [bounds] Ka)")
    p.add_argument("--saturation", type=positive(), metavar="U",
                   help="drive limit +-U about the operating-point drive u0 (default: the problem's [controller] "
                        "u_min, u_max)")
    p.add_argument("--problem", help="problem file: limits, targets and the scenarios simulated "
                                     "(default problems/paper.toml)")
    p.add_argument("--out", help="write the design JSON here")
    p.set_defaults(run=run)


def _settings(args, prob) -> tuple[float, float, float | None]:
    """(u_min, u_max, pm_deg) from the options, else from the problem file (without one:
    unsaturated, PM 60 deg)."""
    if args.saturation is not None:
        if not (args.saturation > 0 and math.isfinite(args.saturation)):
            raise DesignError(f"--saturation must be a positive number, got {args.saturation:g}")
        lo, hi = -args.saturation, args.saturation
    elif prob is not None:
        lo, hi = prob.controller.u_min, prob.controller.u_max
    else:
        lo, hi = -math.inf, math.inf
    pm = args.pm
    if pm is None and args.crossover_hz is None and args.kc is None:
        pm = prob.design.pm_deg if prob is not None else 60.0
    return lo, hi, pm


def _ka(args, prob, pid) -> float:
    """``--ka``, else :func:`eapopt.designs.back_calculation.design_ka` of the design: the problem's
    ``[design] Ka``, else ``Ki / Kp``, within its ``[bounds] Ka`` (the Ka of ``eapopt tune``'s paper row)."""
    if args.ka is not None:
        return float(args.ka)
    from eapopt.designs.back_calculation import design_ka

    if prob is None:
        return design_ka(pid.Kp, pid.Ki)
    return design_ka(pid.Kp, pid.Ki, prob.design.Ka, prob.bounds.Ka)


def _plant_and_problem(args):
    """(model, problem or None, scenarios or None): --problem's; without one the shipped paper problem
    only for a plant it fits (its Ts and units); another plant gets no paper limits or Ka."""
    if args.problem:
        prob, scen = problem_scenarios(args.problem)
        return model_arg(args.model, prob.model, command=f"design --method {args.method}"), prob, scen
    prob, scen = problem_scenarios(None)
    model = model_arg(args.model, prob.model, command=f"design --method {args.method}")
    same_ts = abs(model.Ts - prob.controller.Ts) <= 1e-9 * prob.controller.Ts
    same_units = model.units == prob.model.units or model.units == ("", "")
    if same_ts and same_units:
        return model, prob, scen
    print("eapopt design: the model is not the shipped problem's plant (Ts or units differ): no drive limit "
          "or Ka from problems/paper.toml (give --saturation, --ka, or --problem)", file=sys.stderr)
    return model, None, None


def _supported_band(model_path: str | None):
    """The band a fitted model's data support (``excitation`` in ``eapopt fit --out``'s JSON), else None."""
    if not model_path or not str(model_path).lower().endswith(".json"):
        return None
    from eapopt._util.files import read_json_file

    try:
        d, _ = read_json_file(model_path, DesignError, "model")
    except DesignError:
        return None
    from eapopt.identification.excitation import supported_band

    ex = d.get("excitation") if isinstance(d, dict) else None
    try:
        return supported_band(float(ex["f_lo_hz"]), float(ex["f_hi_hz"]), float(ex["nyquist_hz"])) if ex else None
    except (KeyError, TypeError, ValueError):
        return None


PATHS = Paths(models=("model",), problems=("problem",), files=("out",))


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt.designs.pole_cancellation import design_paper
    from eapopt.loop.evaluation import design_json_sections, evaluate
    from eapopt.loop.pid import save_design
    from eapopt.report.levels import (
        effort_header,
        has_operating_point,
        level_cells,
        level_columns,
        operating_point_line,
        own_limits,
        scenario_levels,
    )

    model, prob, scen = _plant_and_problem(args)
    lo, hi, pm = _settings(args, prob)
    if args.method == "convex":
        from eapopt.problem.bounds import default_bounds
        from eapopt.tuning.convex import convex_design  # provided by the tuning package

        bounds = (prob.bounds if prob is not None else default_bounds(model, lo, hi)).as_dict()
        res = convex_design(model, pm_deg=pm if pm is not None else 60.0, u_min=lo, u_max=hi, bounds=bounds)
        pid, extra = res.design, {"solver": res.solver.to_dict()}
        head = (f"convex loop-shaping design (max Ki with |S| <= {res.ms_max:.4g} on the CCP's grid; "
                f"verified Ms {res.margins.ms:.4g})")
        if res.note:
            head += f"\n  {res.note}"
        for k in res.on_bounds:
            head += (f"\n  {k} = {getattr(pid, k):.4g} is at its upper bound: the bound, not Ms, limits the "
                     "design (widen [bounds] for more)")
    else:
        band = _supported_band(args.model)
        try:
            res = design_paper(model, pm_deg=pm, crossover_hz=args.crossover_hz, kc=args.kc,
                               cancel=args.cancel, pole_digits=args.pole_digits, u_min=lo, u_max=hi,
                               supported_band_hz=band)
        except DesignError as exc:
            if band is None or band[1] >= 0.5 / model.Ts:
                raise
            raise DesignError(f"{exc} (the model's data support {band[0]:.4g}-{band[1]:.4g} Hz only: the poles the "
                              f"method cancels above that are extrapolated; identify with an input that reaches "
                              f"them: eapopt experiment)") from None
        pid = res.pid
        extra = {"kc": res.kc, "pd1": _json_z(res.pd1), "pd2": _json_z(res.pd2), "target": res.target,
                 "solver": res.solver.to_dict()}
        head = (f"paper design (pole cancellation): kc = {res.kc:.6g}, pd1 = {_z(res.pd1)}, "
                f"pd2 = {_z(res.pd2)}, target {res.target}" + (f"\n  {res.note}" if res.note else ""))
    pid = pid.replace(Ka=_ka(args, prob, pid))
    op = prob.operating_point if prob is not None else model.offsets
    if op != pid.offsets:
        pid = pid.replace(offsets=op)  # the design is for the plant at its operating point
    if scen is None:
        from eapopt.problem.template import default_scenarios

        scen, note = default_scenarios(model, [pid])
        print(note, file=sys.stderr)
    ev = evaluate(model, pid, scen)
    sections = design_json_sections(ev)
    mg = ev.margins
    print(head)
    print(f"  {gains_text(pid, model.units)}   Ts = {pid.Ts:g} s")
    if args.ka is None and (prob is None or prob.design.Ka is None):
        print("  Ka from Ki/Kp (a tracking time equal to the integral time; --ka or [design] Ka to choose one)")
    print(f"  PM = {fmt(mg.phase_margin_deg)} deg at {fmt(mg.crossover_hz)} Hz; all gain crossovers: "
          + ", ".join(f"{c.margin:.2f} deg @ {c.frequency_hz:.4g} Hz" for c in mg.gain_crossovers))
    print(f"  GM = {fmt(mg.gain_margin_db)} dB   Ms = {fmt(mg.ms)}   delay margin = "
          f"{fmt(mg.delay_margin_samples)} samples   closed loop stable: {mg.stability_text()}")
    absolute = has_operating_point(pid.offsets)
    if absolute:
        others = own_limits([(s.name, s.sim) for s in ev.scenarios], pid)
        print("  " + operating_point_line(pid.offsets, pid.absolute_limits, model.units, others))
    loads = any(s.kind == "load" for s in ev.scenarios)
    rows = [(s.name, *(level_cells(scenario_levels(s.sim, s.steps, pid.offsets)) if absolute else ()),
             s.first.overshoot_pct, s.first.settling_time_s, s.first.rise_time_s,
             *((s.summary().get("peak_deviation", math.nan),) if loads else ()), s.first.effort,
             *(() if absolute else (s.first.peak_u,))) for s in ev.scenarios]
    u = model.input_unit
    print(table(rows, ("scenario", *(level_columns(model.units) if absolute else ()), "overshoot %",
                       "settling 2% (s)", "rise (s)", *((label("load peak deviation", model.output_unit),) if loads else ()),
                       effort_header(model.units, absolute),
                       *(() if absolute else (label("peak |u|", u),)))))
    for w in getattr(res, "warnings", ()):
        print(f"Warning: {w}")
    if args.out:
        save_design(pid, args.out, margins=sections["margins"], metrics=sections["metrics"], extra=extra,
                    units=model.units)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _z(p: complex) -> str:
    p = complex(p)
    return f"{p.real:.6g}" if abs(p.imag) < 1e-12 else f"{p.real:.6g}{p.imag:+.6g}j"


def _json_z(p: complex):
    """A cancelled zero in the design JSON: a number, or [re, im] for a complex one."""
    p = complex(p)
    return p.real if abs(p.imag) < 1e-12 else [p.real, p.imag]
