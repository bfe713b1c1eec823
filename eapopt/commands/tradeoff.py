"""``eapopt tradeoff``: one verified tuning per value of a constraint's limit; table and figure."""

from __future__ import annotations

import sys

from eapopt.commands._common import add_executor_args, executor_arg, load_problem_arg
from eapopt.commands._numbers import finite, seed, whole
from eapopt.commands._preflight import Paths, preflight
from eapopt.errors import SweepError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "tradeoff",
        help="trade-off curve: settling time against a robustness limit (Ms, delay margin, drive noise...)",
        description="Tune the problem once per value of one [constraints] limit (each a full verified tune), "
                    "on local processes or a dask cluster; print the table, write the figure (with the "
                    "physical limit, and the paper's design when the plant is the paper's) and, on request, "
                    "one point's design JSON.",
    )
    p.add_argument("--problem", help="problem TOML, or a shipped problem's name (paper, paper-robust; default paper)")
    p.add_argument("--vary", required=True, metavar="NAME=LO:HI:N",
                   help="the limit and its values: ms=1.2:2.0:9, delay-margin=0:3:4, noise-gain=8:24:5, "
                        "drive-noise=0.05:0.2:4 (rms drive from sensor noise), pm=40:70:7 (or V1,V2,...; NAME may be any [constraints] key such as ms_max)")
    p.add_argument("--objective", default=None, help="as eapopt tune (default the problem's)")
    p.add_argument("--seed", type=seed(), default=0, help="sweep seed; each point's seed derives from it (default 0)")
    p.add_argument("--sobol", type=whole(0), default=None, help="Sobol starts screened per point (default tune's)")
    p.add_argument("--random", type=whole(0), default=None, help="random starts screened per point (default tune's)")
    p.add_argument("--out", metavar="DIR",
                   help="write tradeoff.csv, tradeoff.md, tradeoff.json, tradeoff.png and the per-point records here")
    p.add_argument("--resume", action="store_true", help="with --out: reuse the points already computed")
    p.add_argument("--out-design", metavar="PATH", help="write the design JSON of one point (see --at)")
    p.add_argument("--at", type=finite(), metavar="VALUE",
                   help="the point of --out-design: the limit nearest VALUE (default: the fastest verified point)")
    p.add_argument("--no-limit", action="store_true", help="skip the physical-limit LP")
    add_executor_args(p)
    p.set_defaults(run=run)


def _write_outputs(args, res, marks) -> None:
    import os

    from eapopt._util.files import atomic_write_json, atomic_write_text
    from eapopt.sweeps.plotting import plot_tradeoff

    atomic_write_text(os.path.join(args.out, "tradeoff.csv"), res.csv())
    atomic_write_text(os.path.join(args.out, "tradeoff.md"), res.summary() + "\n\n" + res.markdown())
    atomic_write_json(os.path.join(args.out, "tradeoff.json"),
                      dict(res.to_dict(), marks=[{"label": a, "x": x, "y": y} for a, x, y in marks]))
    plot_tradeoff(res, marks=marks, path=os.path.join(args.out, "tradeoff.png"))
    print(f"wrote {args.out}/tradeoff.csv, tradeoff.md, tradeoff.json, tradeoff.png", file=sys.stderr)


def _check(args) -> None:
    if args.resume and not args.out:
        raise SweepError("--resume needs --out DIR (where the points of the last run were written)")
    if args.at is not None and not args.out_design:
        raise SweepError("--at chooses the point of --out-design; give --out-design PATH too")
    for name in ("out", "out_design"):
        v = getattr(args, name)
        if v is not None and not v.strip():
            raise SweepError(f"--{name.replace('_', '-')} is empty")
    if args.out_design:
        from pathlib import Path

        parent = Path(args.out_design).resolve().parent
        if not parent.is_dir():
            raise SweepError(f"cannot write {args.out_design!r}: folder {str(parent)!r} does not exist")


PATHS = Paths(problems=("problem",), files=("out_design",),
              folders={"out": ("tradeoff.*", "points/*")})


def run(args) -> int:
    from eapopt.sweeps import parse_vary

    preflight(args, PATHS)
    _check(args)
    prob = load_problem_arg(args.problem)
    vary = parse_vary(args.vary, prob)  # bad ranges fail before any worker starts or folder is made
    if not args.out:
        return _run(args, prob, vary)
    from eapopt._util.files import ensure_writable_dir
    from eapopt._util.folder_lock import FolderLock

    with FolderLock(ensure_writable_dir(args.out)):  # one trade-off per output folder
        return _run(args, prob, vary)


def _run(args, prob, vary) -> int:
    from eapopt.sweeps import tradeoff
    from eapopt.sweeps.store import TaskStore

    opts = {k: v for k, v in (("n_sobol", args.sobol), ("n_random", args.random)) if v is not None}
    store = None
    if args.out:
        import os

        store = TaskStore(os.path.join(args.out, "points"), resume=args.resume)
    with executor_arg(args) as ex:
        print(f"eapopt tradeoff: {len(vary.values)} points of {vary.key} on {ex.describe()}", file=sys.stderr)
        res = tradeoff(prob, vary, objective=args.objective, executor=ex, seed=args.seed, tune_options=opts,
                       with_limit=not args.no_limit, store=store, progress=True)
    print(res.summary())
    print(res.table())
    from eapopt.study.tradeoffs import paper_mark

    marks = [m for m in [paper_mark(prob, vary)] if m is not None]
    for label, x, y in marks:
        print(f"  {label}: {vary.label} {x:.4g}, {res.objective} {y:.4g}")
    if args.out:
        _write_outputs(args, res, marks)
    if args.out_design:
        _write_design(args, res, vary)
    return 0 if not res.failures else 1


def _write_design(args, res, vary) -> None:
    from eapopt._util.files import atomic_write_json

    pt = res.point_at(args.at) if args.at is not None else res.best()
    if pt is None or pt.design_file is None:
        raise SweepError("no verified point to write with --out-design" if pt is None else
                         f"the point {vary.key} = {pt.value:g} has no design ({pt.note})")
    atomic_write_json(args.out_design, dict(pt.design_file, tradeoff={vary.key: pt.value}))
    print(f"wrote {args.out_design} ({vary.key} = {pt.value:g}: {res.objective} {pt.objective_value:.4g}, "
          f"{pt.status})", file=sys.stderr)
