"""``eapopt reproduce``: the whole study on the embedded data (report + figures)."""

from __future__ import annotations

from eapopt.commands._preflight import Paths, preflight

PATHS = Paths(folders={"out": ("*",)}, shipped=("**/*",))


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="run the whole study on the embedded data and write results/",
                       description="Fit, the paper's design, tuned designs, comparison and report.md.")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--quick", action="store_true", help="fewer starts, no order sweep (a smoke run)")
    p.set_defaults(run=run)


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt.study.reproduce import reproduce

    res = reproduce(args.out, quick=args.quick)
    print(f"wrote {len(res.files)} files under {res.folder} in {res.time_s:.1f} s; start with {res.folder}/report.md")
    return 0
