"""``eapopt problem new``: a complete, commented problem file for your plant."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from eapopt.commands._numbers import angle, finite, positive, whole
from eapopt.commands._preflight import Paths, preflight


def add_parser(sub) -> None:
    p = sub.add_parser("problem", help="write a problem file for your own plant (eapopt problem new)",
                       description="Problem files (docs/problem-file.md). 'new' writes a complete, commented one: "
                                   "Ts and units from the model, a step scenario, bounds scaled to the plant.")
    ps = p.add_subparsers(dest="action", metavar="ACTION", parser_class=p.__class__)
    n = ps.add_parser("new", help="write a problem file for a model, a drive range and a step",
                      description="Write a problem file for MODEL: a step of SIZE (output unit) within the drive "
                                  "limits LO..HI (input unit), PM >= DEG, bounds scaled to the plant. It reads back "
                                  "with load_problem and tunes: eapopt tune --problem FILE.")
    n.add_argument("--model", required=True, help="model JSON (eapopt fit --out) or a shipped model name")
    n.add_argument("--drive", nargs=2, type=finite(), required=True, metavar=("LO", "HI"),
                   help="drive limits in the input unit, absolute (e.g. 0 24 for a heater), e.g. -10 10")
    g = n.add_mutually_exclusive_group(required=True)
    g.add_argument("--step", type=finite(), metavar="SIZE", help="step size in the output unit, from the operating point")
    g.add_argument("--setpoint", type=finite(), metavar="LEVEL",
                   help="the absolute output level to step to from the model's operating point (its offsets)")
    n.add_argument("--pm", type=angle(), default=60.0, metavar="DEG", help="phase-margin constraint (default 60)")
    n.add_argument("--delay-margin", type=whole(0), default=None, metavar="N",
                   help="whole samples of loop delay a design must tolerate (default: not imposed)")
    n.add_argument("--duration", type=positive(), default=None, metavar="S",
                   help="horizon of the step (s; default 10 open-loop time constants, 500-10,000 samples)")
    n.add_argument("--name", default=None, help="problem name (default: the output file's stem, else 'mine')")
    n.add_argument("--out", metavar="FILE.toml", help="write here (default: print to stdout)")
    n.set_defaults(run=run)
    p.set_defaults(run=lambda _args: (p.print_help(), 0)[1])


def plant_table(model_arg: str, folder: Path) -> dict[str, str]:
    """``[plant]``: a shipped model by name, else the model file's path relative to ``folder``."""
    from eapopt._util.resources import model_names

    if model_arg in model_names():
        return {"model": model_arg}
    p = Path(model_arg).resolve()
    try:
        rel = os.path.relpath(p, folder.resolve())
    except ValueError:  # another drive (Windows)
        rel = str(p)
    return {"path": Path(rel).as_posix()}


PATHS = Paths(models=("model",), files=("out",))


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt._util.files import atomic_write_text
    from eapopt.commands._common import model_arg
    from eapopt.problem.problem_file import problem_from_dict, tomllib
    from eapopt.problem.template import problem_dict, problem_toml

    model = model_arg(args.model, command="problem new")
    folder = Path(args.out).resolve().parent if args.out else Path.cwd()
    if args.out and not folder.is_dir():
        from eapopt.errors import ProblemError

        raise ProblemError(f"cannot write {args.out!r}: folder {str(folder)!r} does not exist")
    name = args.name or (Path(args.out).stem if args.out else "mine")
    from eapopt.problem.bounds import supported_band_hz

    band = supported_band_hz(args.model) if Path(args.model).is_file() else None
    step = args.step if args.setpoint is None else args.setpoint - model.offsets[1]
    if args.setpoint is not None and step == 0:
        from eapopt.errors import ProblemError

        raise ProblemError(f"--setpoint {args.setpoint:g} is the model's operating-point output (its offsets): "
                           "no step; give another level")
    d = problem_dict(model, plant_table(args.model, folder), tuple(args.drive), step, pm_deg=args.pm,
                     delay_margin=args.delay_margin, duration=args.duration, name=name, band_hz=band)
    text = problem_toml(d, model, source=args.model)
    # the file must read back to the same problem before anything is written
    problem_from_dict(tomllib.loads(text), where=args.out or "problem", base=folder)
    if args.out:
        atomic_write_text(args.out, text)
        print(f"wrote {args.out}: tune it with eapopt tune --problem {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
