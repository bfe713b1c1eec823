"""``eapopt simulate``: the exact saturated closed-loop response of a design."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

from .._format import fmt, table
from ..control import load_design
from ..errors import DesignError
from ..evaluation import evaluate
from ..scenarios import Scenario
from ._common import load_problem_arg, model_arg, problem_scenarios


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a design in closed loop with saturation",
                       description="Simulate DESIGN (a design JSON) on a model and print its step metrics.")
    p.add_argument("design", help="design JSON (from eapopt design/tune)")
    p.add_argument("--model", help="model JSON or name (paper-eq3, paper-eq2); default: the problem's plant")
    p.add_argument("--problem", help="problem file with the scenarios (default problems/paper.toml)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scenario", action="append", help="scenario name (repeatable; default all)")
    g.add_argument("--step", type=float, metavar="MM", help="a step of this size instead")
    p.add_argument("--duration", type=float, default=20.0, help="duration of --step (s)")
    p.add_argument("--saturation", type=float, metavar="V",
                   help="drive limit +-V (overrides the scenarios'; a --step uses the design's limits unless given)")
    p.add_argument("--band", type=float, default=0.02, help="settling band (default 0.02)")
    p.add_argument("--plot", metavar="DIR", help="write response and Bode/Nyquist figures here")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..signals import step

    design = load_design(args.design)
    if args.saturation is not None and not (args.saturation > 0 and math.isfinite(args.saturation)):
        raise DesignError(f"--saturation must be a positive number of volts, got {args.saturation:g}")
    if args.step is not None:
        if args.step == 0 or not math.isfinite(args.step):
            raise DesignError(f"--step must be a non-zero size in mm, got {args.step:g}")
        prob = load_problem_arg(args.problem)
        lo, hi = ((design.u_min, design.u_max) if args.saturation is None
                  else (-args.saturation, args.saturation))
        name = f"step-{args.step:g}mm"
        scen = (Scenario(name, step(args.step, duration=args.duration, name=name), lo, hi),)
    else:
        prob, scen = problem_scenarios(args.problem, args.scenario)
        if args.saturation is not None:
            scen = tuple(replace(s, u_min=-args.saturation, u_max=args.saturation) for s in scen)
    model = model_arg(args.model, prob.model)
    ev = evaluate(model, design, scen, band=args.band)
    mg = ev.margins
    print(f"{design.label}: Kp = {design.Kp:.6g}, Ki = {design.Ki:.6g}, Kd = {design.Kd:.6g}, Ka = {design.Ka:.6g}")
    print(f"  PM = {fmt(mg.phase_margin_deg)} deg at {fmt(mg.crossover_hz)} Hz, GM = {fmt(mg.gain_margin_db)} dB, "
          f"Ms = {fmt(mg.ms)}, stable: {fmt(mg.closed_loop_stable)}")
    rows = []
    for s in ev.scenarios:
        for i, m in enumerate(s.steps):
            rows.append((s.name if i == 0 else "", f"{m.t0:g}", m.step, m.overshoot_pct, m.settling_time_s,
                         m.rise_time_s, m.peak_time_s, m.effort_Vs, m.peak_u_V, m.time_saturated_s))
    print(table(rows, ("scenario", "t0 (s)", "step (mm)", "overshoot %", f"settling {args.band:g} (s)",
                       "rise (s)", "peak (s)", "effort (Vs)", "peak |u| (V)", "saturated (s)")))
    if args.plot:
        from .._io import ensure_writable_dir
        from ..plotting import plot_responses

        ensure_writable_dir(args.plot)  # only now: bad inputs leave no folder behind

        for s in ev.scenarios:
            path = Path(args.plot) / f"response-{s.name}.png"
            plot_responses([s.sim], [design.label], title=f"{design.label}: {s.name}",
                           limits=(s.sim.design.u_min, s.sim.design.u_max), band=args.band, path=path)
            print(f"wrote {path}", file=sys.stderr)
        from ..compare import loop_figures

        for p in loop_figures(model, [design], [ev.margins], args.plot):
            print(f"wrote {p}", file=sys.stderr)
    return 0
