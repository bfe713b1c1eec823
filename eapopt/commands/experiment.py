"""``eapopt experiment``: design an excitation input for the band where the loop will act."""

from __future__ import annotations

import shlex
import sys

from eapopt.commands._numbers import finite, positive, seed
from eapopt.commands._preflight import Paths, preflight


def add_parser(sub) -> None:
    p = sub.add_parser(
        "experiment",
        help="design an identification input (multisine, PRBS, chirp, hysteresis sweep) for a frequency band",
        description="Write an excitation input file (t, u) that excites F1..F2 Hz and say which model "
                    "orders it supports and up to which frequency a model fitted to its response is "
                    "supported (docs/identification.md, 'Experiment design').",
    )
    p.add_argument("--band", nargs=2, type=positive(), required=True, metavar=("F1", "F2"),
                   help="the band to excite (Hz): up to where the loop will cross over, and beyond")
    p.add_argument("--amplitude", type=positive(), required=True, metavar="A", help="peak amplitude (input units)")
    p.add_argument("--offset", type=finite(), default=0.0, metavar="U0",
                   help="the level the input varies about (input units; default 0): e.g. 2.5 for a one-sided "
                        "0..5 V drive, whose input then spans 2.5 +- A")
    p.add_argument("--duration", type=positive(), required=True, metavar="T", help="record length (s)")
    p.add_argument("--ts", type=positive(), required=True, metavar="TS", help="sampling period (s)")
    p.add_argument("--kind", choices=("multisine", "prbs", "chirp", "hysteresis"), default="multisine",
                   help="multisine (default: Schroeder phases, one period), prbs (clock from F2), chirp, or "
                        "hysteresis (a sweep reversing at many amplitudes inside +-A, for --hysteresis fits)")
    p.add_argument("--seed", type=seed(), default=0, help="PRBS register seed (default 0)")
    p.add_argument("--out", required=True, metavar="FILE", help="output CSV (t, u)")
    p.set_defaults(run=run)


PATHS = Paths(files=("out",))


def run(args) -> int:
    preflight(args, PATHS)
    from pathlib import Path

    from eapopt.errors import EapoptError
    from eapopt.identification.experiment import design_experiment, save_input

    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".txt"):
        raise EapoptError(f"--out {args.out}: write the input as .csv")
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise EapoptError(f"--out {args.out}: folder {str(out.parent)!r} does not exist")
    design = design_experiment(tuple(args.band), args.amplitude, args.duration, args.ts, args.kind, seed=args.seed)
    if args.offset:
        from dataclasses import replace

        design = replace(design, u=design.u + args.offset, details={**design.details, "offset": args.offset})
    save_input(design, out, command="eapopt " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    about = (f"; about u0 = {args.offset:g}: u within [{design.u.min():.6g}, {design.u.max():.6g}]"
             if args.offset else "")
    print(f"wrote {out}: {design.describe()}{about}")
    return 0
