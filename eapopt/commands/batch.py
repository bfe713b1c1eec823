"""``eapopt batch``: fit every data file of a folder and tune every fitted model (a fleet)."""

from __future__ import annotations

import sys

from eapopt.commands._common import add_executor_args, executor_arg, load_problem_arg
from eapopt.commands._numbers import seed, whole
from eapopt.commands._preflight import Paths, preflight


def add_parser(sub) -> None:
    p = sub.add_parser(
        "batch",
        help="fit and tune every data file of a folder: one model and one design JSON per file, a summary table",
        description="For each data file (.csv, .npz, .mat) of DATA_DIR: fit the model (eapopt fit), tune the "
                    "problem's controller on it (eapopt tune, verified), write OUT_DIR/<name>.model.json and "
                    "<name>.design.json, and at the end summary.csv and summary.md (fit %, settling, PM, "
                    "refusals with their reasons). Unreadable files are listed and the rest processed; "
                    "--resume skips the files already complete.",
    )
    p.add_argument("data_dir", metavar="DATA_DIR", help="folder of data files (not searched recursively)")
    p.add_argument("--problem", help="problem TOML or a shipped problem's name (default paper): controller, constraints, scenarios")
    p.add_argument("--structure", default="armax", choices=("armax", "arx", "oe", "bj", "ar"))
    p.add_argument("--orders", nargs="+", type=whole(0), metavar="N", help="orders in the structure's form (as eapopt fit)")
    p.add_argument("--out", required=True, metavar="OUT_DIR", help="output folder")
    p.add_argument("--resume", action="store_true", help="skip the files whose outputs in OUT_DIR are complete")
    p.add_argument("--seed", type=seed(), default=0, help="sweep seed; each file's seed derives from it (default 0)")
    p.add_argument("--fit-random", type=whole(0), default=None, metavar="K", help="random restarts of each fit")
    p.add_argument("--sobol", type=whole(0), default=None, help="Sobol starts screened per tuning (default tune's)")
    p.add_argument("--random", type=whole(0), default=None, help="random starts screened per tuning (default tune's)")
    add_executor_args(p)
    p.set_defaults(run=run)


PATHS = Paths(problems=("problem",), folders={"out": ("*.model.json", "*.design.json", "summary.*", "records/*")})


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt._util.files import ensure_writable_dir
    from eapopt._util.folder_lock import FolderLock
    from eapopt.sweeps.fleet import batch, find_data_files

    prob = load_problem_arg(args.problem)
    files = find_data_files(args.data_dir, out=args.out)  # an empty folder fails before any worker starts
    from eapopt.identification import FitOptions, StartOptions

    fit_opts = FitOptions() if args.fit_random is None else FitOptions(starts=StartOptions(n_random=max(0, args.fit_random)))
    tune_opts = {k: v for k, v in (("n_sobol", args.sobol), ("n_random", args.random)) if v is not None}
    with FolderLock(ensure_writable_dir(args.out)), executor_arg(args) as ex:  # a second run: refused here
        print(f"eapopt batch: {len(files)} data files on {ex.describe()}", file=sys.stderr)
        res = batch(files, prob, out=args.out, structure=args.structure, orders=args.orders, fit_options=fit_opts,
                    tune_options=tune_opts, executor=ex, seed=args.seed, resume=args.resume, progress=True)
    print(res.summary())
    print(res.table())
    print(f"wrote {args.out}/summary.csv, summary.md and one model/design JSON per file", file=sys.stderr)
    return 0 if not res.failures else 1
