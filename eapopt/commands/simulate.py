"""``eapopt simulate``: the exact saturated closed-loop response of a design."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

from eapopt._util.formatting import fmt, table
from eapopt.commands._common import hysteresis_note, linear_part, model_arg, problem_scenarios
from eapopt.commands._numbers import finite, fraction, positive
from eapopt.commands._preflight import Paths, preflight
from eapopt.data.units import gains_text, label, times
from eapopt.errors import DesignError


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a design in closed loop with saturation",
                       description="Simulate DESIGN (a design JSON) on a model and print its step metrics. "
                                   "Without --problem the design runs at its own drive limits and Ts on a step "
                                   "sized for the model (said in the output); --problem uses that file's scenarios "
                                   "and plant.")
    p.add_argument("design", help="design JSON (from eapopt design/tune)")
    p.add_argument("--model", help="model JSON or name (paper-eq3, paper-eq2); default: the problem's plant, "
                                   "else the shipped paper-eq3")
    p.add_argument("--problem", help="problem file with the scenarios (and the plant, unless --model)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scenario", action="append",
                   help="scenario name of --problem (default problems/paper.toml; repeatable)")
    g.add_argument("--step", type=finite(), metavar="SIZE", help="a step of this size (output unit) instead")
    p.add_argument("--duration", type=positive(), default=None,
                   help="duration of --step (s; default from the plant's slowest pole)")
    p.add_argument("--saturation", type=positive(), metavar="U",
                   help="drive limit +-U about the design's operating-point drive u0 (overrides the design's and "
                        "the scenarios'; the table states the absolute limits)")
    p.add_argument("--band", type=fraction(), default=0.02, help="settling band (default 0.02)")
    p.add_argument("--plot", metavar="DIR", help="write response and Bode/Nyquist figures here")
    p.set_defaults(run=run)


def _scenarios(args, design):
    """(model, scenarios): --problem's, a --step, or a step sized for the model at the design's limits."""
    from eapopt.data.signals import step
    from eapopt.loop.scenarios import Scenario
    from eapopt.problem.template import default_scenarios, step_duration, step_name

    prob = None
    if args.problem or args.scenario:  # --scenario alone: of the shipped problems/paper.toml
        prob, scen = problem_scenarios(args.problem, args.scenario)
    model = model_arg(args.model, prob.model if prob is not None else None, command="simulate", hysteresis=True)
    if args.step is not None:
        if args.step == 0 or not math.isfinite(args.step):
            raise DesignError(f"--step must be a non-zero size, got {args.step:g}")
        dur = args.duration if args.duration is not None else step_duration(linear_part(model))
        name = step_name(args.step, model.output_unit)
        scen = (Scenario(name, step(args.step, duration=dur, name=name)),)  # at the design's limits
    elif prob is None:
        scen, note = default_scenarios(linear_part(model), [design])
        print(note, file=sys.stderr)
    if args.saturation is not None:
        scen = tuple(replace(s, u_min=-args.saturation, u_max=args.saturation) for s in scen)
    return model, scen


def _print_margins(design, model, mg) -> None:
    print(f"{design.label}: {gains_text(design, model.units)}")
    print(f"  PM = {fmt(mg.phase_margin_deg)} deg at {fmt(mg.crossover_hz)} Hz, GM = {fmt(mg.gain_margin_db)} dB, "
          f"Ms = {fmt(mg.ms)}, stable: {mg.stability_text()}")
    note = hysteresis_note(model, [design])
    if note:
        print("  " + note)


PATHS = Paths(inputs=("design",), models=("model",), problems=("problem",), folders={"plot": ("*.png",)},
              needs={"duration": "step"})


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt.loop.evaluation import evaluate
    from eapopt.loop.pid import load_design

    design = load_design(args.design)
    if args.saturation is not None and not (args.saturation > 0 and math.isfinite(args.saturation)):
        raise DesignError(f"--saturation must be a positive number, got {args.saturation:g}")
    model, scen = _scenarios(args, design)
    ev = evaluate(model, design, scen, band=args.band)
    _print_margins(design, model, ev.margins)
    _print_tables(ev, design, model, args.band)
    if args.plot:
        from eapopt._util.files import ensure_writable_dir
        from eapopt.report.plotting import plot_responses

        ensure_writable_dir(args.plot)  # only now: bad inputs leave no folder behind

        for s in ev.scenarios:
            path = Path(args.plot) / f"response-{s.name}.png"
            plot_responses([s.sim], [design.label], title=f"{design.label}: {s.name}",
                           limits=(s.sim.design.u_min, s.sim.design.u_max),
                           band=None if s.tracking is not None else args.band, path=path,
                           halfwidth=None if s.tracking is not None else s.halfwidth())
            print(f"wrote {path}", file=sys.stderr)
        from eapopt.report.comparison import loop_figures

        for p in loop_figures(linear_part(model), [design], [ev.margins], args.plot):
            print(f"wrote {p}", file=sys.stderr)
    return 0


def _print_tables(ev, design, model, band: float) -> None:
    """The step, load and tracking tables of ``ev``; absolute levels beside a design with an operating point."""
    from eapopt.report.levels import (
        effort_header,
        has_operating_point,
        level_cells,
        level_columns,
        operating_point_line,
        own_limits,
        scenario_levels,
        step_levels,
    )

    u, y = model.units
    absolute = has_operating_point(design.offsets)
    rows, loads = [], []
    for s in ev.scenarios:
        levels = step_levels(s.sim, s.steps, design.offsets)
        for i, (m, lv) in enumerate(zip(s.steps, levels)):
            name = s.name if i == 0 else ""
            if s.at_setpoint:
                level = level_cells(lv, start=False) if absolute else ()
                loads.append((name, f"{m.t0:g}", m.size, *level, m.peak_deviation, m.settling_time_s,
                              m.peak_time_s, m.iae, m.effort, *(() if absolute else (m.peak_u,)), m.time_saturated_s))
            else:
                level = level_cells(lv) if absolute else (m.step,)
                rows.append((name, f"{m.t0:g}", *level, m.overshoot_pct, m.settling_time_s, m.rise_time_s,
                             m.peak_time_s, m.effort, *(() if absolute else (m.peak_u,)), m.time_saturated_s))
    effort = effort_header(model.units, absolute)
    peak = () if absolute else (label("peak |u|", u),)
    if absolute:
        others = own_limits([(s.name, s.sim) for s in ev.scenarios], design)
        print("  " + operating_point_line(design.offsets, design.absolute_limits, model.units, others))
    if rows:
        steps = level_columns(model.units) if absolute else (label("step", y),)
        print(table(rows, ("scenario", "t0 (s)", *steps, "overshoot %", f"settling {band:g} (s)",
                           "rise (s)", "peak (s)", effort, *peak, "saturated (s)")))
    if loads:
        held = level_columns(model.units, start=False) if absolute else ()
        print(f"load steps (the loop at rest on its set-point; settling band {band:g} |G(1) load|, or {band:g} |load| max|y_step| over the "
              "segment on an integrating plant):")
        print(table(loads, ("scenario", "t0 (s)", label("load", u), *held, label("peak deviation", y),
                            f"settling {band:g} (s)", "peak (s)", label("IAE", times(y, "s")),
                            effort, *peak, "saturated (s)")))
    periodic = [(s, s.tracking) for s in ev.scenarios if s.tracking is not None]
    if periodic:
        def drive(s, m):
            return level_cells(scenario_levels(s.sim, s.steps, design.offsets))[2:] if absolute else (m["peak_u"],)

        print(table([(s.name, m["tracking_rms"], m["effort"], *drive(s, m), m["time_saturated_s"]) for s, m in periodic],
                    ("scenario", label("tracking rms after the first period", y), effort,
                     *(level_columns(model.units)[2:] if absolute else peak), "saturated (s)")))
