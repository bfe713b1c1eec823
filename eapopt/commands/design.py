"""``eapopt design``: the paper's pole-cancellation design (or the convex design)."""

from __future__ import annotations

import math
import sys

from ..control import save_design
from ..designs import design_paper
from ..errors import DesignError
from ..evaluation import design_json_sections, evaluate
from ._common import fmt, model_arg, problem_scenarios, table


def add_parser(sub) -> None:
    p = sub.add_parser(
        "design",
        help="PID design from a model (the paper's pole cancellation, or convex loop shaping)",
        description="Design a PID for a model. --method paper reproduces the paper's eqs. (4)-(5).",
    )
    p.add_argument("--method", choices=("paper", "convex"), default="paper")
    p.add_argument("--model", help="model JSON or name (paper-eq3, paper-eq2); default paper-eq3")
    tgt = p.add_mutually_exclusive_group()
    tgt.add_argument("--pm", type=float, metavar="DEG", help="phase-margin target (default 60)")
    tgt.add_argument("--crossover-hz", type=float, metavar="F", help="crossover-frequency target")
    tgt.add_argument("--kc", type=float, help="eq. (5)'s gain, given directly")
    p.add_argument("--cancel", type=float, nargs=2, metavar=("P1", "P2"),
                   help="plant poles to cancel (default: the two closest to the origin)")
    p.add_argument("--pole-digits", type=int, help="round the cancelled poles (the paper prints 4)")
    p.add_argument("--ka", type=float, default=50.0, help="back-calculation gain Ka (default 50, Table 2)")
    p.add_argument("--saturation", type=float, default=7.0, metavar="V", help="drive limit +-V (default 7)")
    p.add_argument("--problem", help="problem file whose scenarios are simulated (default problems/paper.toml)")
    p.add_argument("--out", help="write the design JSON here")
    p.set_defaults(run=run)


def run(args) -> int:
    model = model_arg(args.model)
    if not (args.saturation > 0 and math.isfinite(args.saturation)):
        raise DesignError(f"--saturation must be a positive number of volts, got {args.saturation:g}")
    lim = args.saturation
    if args.method == "convex":
        from ..tuning.convex import convex_design  # provided by the tuning package

        res = convex_design(model, pm_deg=args.pm if args.pm is not None else 60.0, Ka=args.ka,
                            u_min=-lim, u_max=lim)
        pid, extra, head = res.design, {"solver": res.solver.to_dict()}, "convex loop-shaping design"
    else:
        res = design_paper(model, pm_deg=args.pm, crossover_hz=args.crossover_hz, kc=args.kc,
                           cancel=args.cancel, pole_digits=args.pole_digits, Ka=args.ka,
                           u_min=-lim, u_max=lim)
        pid = res.pid
        extra = {"kc": res.kc, "pd1": res.pd1.real, "pd2": res.pd2.real, "target": res.target,
                 "solver": res.solver.to_dict()}
        head = (f"paper design (pole cancellation): kc = {res.kc:.6g}, pd1 = {res.pd1.real:.6g}, "
                f"pd2 = {res.pd2.real:.6g}, target {res.target}")
    _, scen = problem_scenarios(args.problem)
    ev = evaluate(model, pid, scen)
    sections = design_json_sections(ev)
    mg = ev.margins
    print(head)
    print(f"  Kp = {pid.Kp:.6g} V/mm   Ki = {pid.Ki:.6g} V/(mm s)   Kd = {pid.Kd:.6g} V s/mm   "
          f"Ka = {pid.Ka:.6g}   Ts = {pid.Ts:g} s")
    print(f"  PM = {fmt(mg.phase_margin_deg)} deg at {fmt(mg.crossover_hz)} Hz; all gain crossovers: "
          + ", ".join(f"{c.margin:.2f} deg @ {c.frequency_hz:.4g} Hz" for c in mg.gain_crossovers))
    print(f"  GM = {fmt(mg.gain_margin_db)} dB   Ms = {fmt(mg.ms)}   delay margin = "
          f"{fmt(mg.delay_margin_samples)} samples   closed loop stable: {fmt(mg.closed_loop_stable)}")
    rows = [(s.name, s.first.overshoot_pct, s.first.settling_time_s, s.first.rise_time_s,
             s.first.effort_Vs, s.first.peak_u_V) for s in ev.scenarios]
    print(table(rows, ("scenario", "overshoot %", "settling 2% (s)", "rise (s)", "effort (Vs)", "peak |u| (V)")))
    if args.out:
        save_design(pid, args.out, margins=sections["margins"], metrics=sections["metrics"], extra=extra)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0
