"""``eapopt compare``: designs side by side (table + figures)."""

from __future__ import annotations

import sys

from eapopt.commands._common import hysteresis_note, linear_part, model_arg, problem_scenarios, robust_source
from eapopt.commands._numbers import angle, seed, whole
from eapopt.commands._preflight import Paths, preflight


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="compare design files side by side (table, CSV, figures)",
                       description="Evaluate designs on one model: exact saturated simulations and loop margins.")
    p.add_argument("designs", nargs="+", help="design JSON files")
    p.add_argument("--model", help="model JSON or name (paper-eq3, paper-eq2); default: the problem's plant, "
                                   "else the shipped paper-eq3")
    p.add_argument("--problem", help="problem file: its plant and scenarios (default: a step sized for the model, "
                                     "each design at its own drive limits)")
    p.add_argument("--scenario", action="append",
                   help="scenario name of --problem (default problems/paper.toml; repeatable)")
    p.add_argument("--pm", type=angle(), default=None,
                   help="PM (deg) a design must keep to count as verified (default: --problem's pm_deg, whose "
                        "other constraints are verified too; without --problem 60)")
    p.add_argument("--robust", type=whole(2), metavar="N",
                   help="add min/median/max columns over N plants: when --model is a fit (eapopt fit --out), "
                        "its alternative minima and covariance draws; else the named family (gain, damping)")
    p.add_argument("--family", action="store_true",
                   help="with --robust: use the named family even if --model has a covariance")
    p.add_argument("--seed", type=seed(), default=0, help="seed of the perturbed plants (default 0)")
    p.add_argument("--out", metavar="DIR", help="write compare.md, compare.csv and figures here")
    p.set_defaults(run=run)


def _operating_points(designs, model) -> list[str]:
    """What the table's levels are relative to, and designs made for another operating point than the model's."""
    from eapopt.data.units import suffix
    from eapopt.report.levels import has_operating_point, same_operating_point

    u, y = model.units
    lines, points = [], []
    for op in [model.offsets] + [d.offsets for d in designs]:
        if not any(same_operating_point(op, q) for q in points):
            points.append(op)
    for op in sorted(points):
        if not has_operating_point(op):
            continue
        who = [d.label for d in designs if same_operating_point(d.offsets, op)]
        lines.append(f"operating point u0 = {op[0]:.6g}{suffix(u)}, y0 = {op[1]:.6g}{suffix(y)}"
                     + (f" ({', '.join(who)})" if who else " (the model's; no design is for it)")
                     + ": columns marked abs are absolute (y0 + y, u0 + usat), the others deviations "
                     "(overshoot, times, effort of u - u0)")
    for d in designs:
        if not same_operating_point(d.offsets, model.offsets):
            lines.append(f"note: {d.label} was designed for the operating point {d.offsets}, the model's is "
                         f"{model.offsets}")
    return lines


def _robust_plants(args, model, prob=None):
    """The plants of ``--robust`` (None without it): draws from the fit's covariance or a named family."""
    if args.robust is None:
        return None
    from eapopt.errors import DesignError
    from eapopt.tuning.robust import plant_set

    if linear_part(model) is not model:
        raise DesignError("--robust perturbs the transfer function of a linear plant (a named family or the fit's "
                          "covariance draws), and this plant is a Hammerstein model: compare without --robust, or "
                          "--robust on the model of G")
    if args.robust < 2:
        raise DesignError(f"--robust needs at least 2 plants, got {args.robust}")
    fit, source = robust_source(args.robust, args.family, args.model, prob)
    print(f"eapopt compare: robust columns over {args.robust} plants from the {source}", file=sys.stderr)
    plants, _ = plant_set(model, args.robust, fit=fit, seed=args.seed)
    return plants


PATHS = Paths(inputs=("designs",), models=("model",), problems=("problem",), folders={"out": ("compare*", "*.png")})


def run(args) -> int:
    preflight(args, PATHS)
    from pathlib import Path

    from eapopt.loop.pid import load_design
    from eapopt.report.comparison import PM_MIN_DEFAULT, compare, verified_against

    designs = [load_design(p) for p in args.designs]  # every file is checked before anything runs
    labels = [d.label for d in designs]
    if len(set(labels)) < len(labels):  # same names inside the files: use the file names
        designs = [d.replace(name=Path(p).stem) for d, p in zip(designs, args.designs)]
    prob, note = None, None
    if args.problem or args.scenario:
        prob, scen = problem_scenarios(args.problem, args.scenario)
        model = model_arg(args.model, prob.model, command="compare", hysteresis=True)
    else:
        from eapopt.problem.template import default_scenarios

        model = model_arg(args.model, command="compare", hysteresis=True)
        scen, note = default_scenarios(linear_part(model), designs)
    plants = _robust_plants(args, model, prob)
    pm = PM_MIN_DEFAULT if args.pm is None else args.pm
    cmp = compare(designs, model=model, scenarios=scen, problem=prob, pm_min=pm, plants=plants)
    if note:  # what the default scenario is, once the comparison stands
        print(note, file=sys.stderr)
    if cmp.constraints:
        print("eapopt compare: verified = " + verified_against(cmp), file=sys.stderr)
    print(cmp.to_text())
    note = hysteresis_note(model, designs)
    if note:
        print(note)
    for line in _operating_points(designs, linear_part(model)):
        print(line)
    if args.out:
        for p in cmp.write(args.out):
            print(f"wrote {p}", file=sys.stderr)
    return 0
