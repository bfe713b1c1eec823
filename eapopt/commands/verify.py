"""``eapopt verify``: Monte-Carlo verification of a design over a fitted model's parameter covariance."""

from __future__ import annotations

import sys

from eapopt.commands._common import add_executor_args, executor_arg, load_problem_arg
from eapopt.commands._numbers import seed, whole
from eapopt.commands._preflight import Paths, preflight


def add_parser(sub) -> None:
    p = sub.add_parser(
        "verify",
        help="Monte-Carlo check of a design: plants drawn from a fitted model's covariance (and its alternatives)",
        description="Draw N plants from the parameter covariance of MODEL.json (eapopt fit --out writes it; each "
                    "entry of its 'alternatives', where the fit found some, is drawn from too) and check the "
                    "design on each: closed-loop stability, phase margin, Ms and the settling time on the "
                    "problem's tuning scenarios. Prints the fraction of stable loops and the quantiles.",
    )
    p.add_argument("design", metavar="DESIGN.json", help="design JSON (eapopt design|tune --out)")
    p.add_argument("--model", required=True, metavar="MODEL.json", help="model JSON with a covariance (eapopt fit --out)")
    p.add_argument("--draws", type=whole(1), default=1000, metavar="N", help="plant draws per source (default 1000)")
    p.add_argument("--problem", help="problem TOML (or a shipped problem's name) whose tuning scenarios measure the settling (default paper)")
    p.add_argument("--seed", type=seed(), default=0, help="seed of the draws (default 0)")
    p.add_argument("--chunk", type=whole(1), default=250, metavar="K", help="draws per task (default 250)")
    p.add_argument("--out", metavar="PATH", help="write the result as JSON here")
    add_executor_args(p)
    p.set_defaults(run=run)


PATHS = Paths(inputs=("design",), models=("model",), problems=("problem",), files=("out",))


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt.loop.pid import load_design
    from eapopt.sweeps.montecarlo import check_draws, draw_sources, draws_text, monte_carlo

    pid = load_design(args.design)
    prob = load_problem_arg(args.problem)
    sources = draw_sources(args.model)  # a model without covariance fails before any worker starts
    check_draws(sources, args.draws, args.chunk)
    if args.out and not args.out.strip():
        from eapopt.errors import SweepError

        raise SweepError("--out is empty")
    with executor_arg(args) as ex:
        print(f"eapopt verify: {draws_text(sources, args.draws)}, on {ex.describe()}", file=sys.stderr)
        res = monte_carlo(pid, args.model, draws=args.draws, problem=prob, executor=ex, seed=args.seed,
                          chunk=args.chunk, progress=True)
    print(res.summary())
    print(res.table())
    if args.out:
        from eapopt._util.files import atomic_write_json

        atomic_write_json(args.out, res.to_dict())
        print(f"wrote {args.out}", file=sys.stderr)
    return 0
