"""``eapopt tune``: NLP tuning of the PID + anti-windup gains over the saturated loop."""

from __future__ import annotations

import math
import os
import sys

from eapopt._util.formatting import fmt, table
from eapopt.commands._common import load_problem_arg, model_arg, robust_source
from eapopt.commands._numbers import angle, finite, fraction, positive, real, seed, whole
from eapopt.commands._preflight import Paths, preflight
from eapopt.data.units import label
from eapopt.errors import TuningError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "tune",
        help="tune PID + anti-windup gains by NLP over the saturated closed loop (verified)",
        description="Tune (Kp, Ki, Kd, Ka), and the filter Tf and set-point weights b, c when --bound "
                    "gives them a range, by nonlinear programming over the simulated saturated response "
                    "under phase-margin (and other) constraints; verify exactly. A result at the "
                    "physical limit is certified optimal by an LP over all input sequences.",
    )
    p.add_argument("--objective", default=None,
                   help="settling (default), overshoot, iae, ise, itae, effort, or weights "
                        "like 'iae=1,effort=0.01'; tracking-rms (rms error after the first period) with "
                        "--scenario naming a sine or triangle scenario")
    p.add_argument("--problem", help="problem TOML, or a shipped problem's name (paper, paper-robust; default paper)")
    p.add_argument("--model", action="append",
                   help="model JSON or name (paper-eq3, paper-eq2) replacing the problem's plant; a Hammerstein "
                        "model (eapopt fit --hysteresis) is tuned over the nonlinear loop, with and without its "
                        "compensator; repeated (--model A.json --model B.json): one design for all of them "
                        "(models fitted at different times), the worst is the objective")
    p.add_argument("--pm", type=angle(), metavar="DEG", help="phase-margin target (default: the problem's)")
    p.add_argument("--structure", choices=("auto", "pi", "pid", "pidf"), default=None,
                   help="controller structure: pi (Kd = 0), pid (Kd tuned, filter Tf fixed), pidf (Kd and Tf "
                        "tuned: in --bound Tf=LO,HI, the problem's [bounds] Tf, or, when the problem states no "
                        "filter, a range derived from Ts and the plant); auto tunes each that fits, smallest "
                        "first, returns the best and what each other costs (default: the problem's [tuning] "
                        "structure, else auto)")
    p.add_argument("--noise", type=real(0.0), metavar="STD",
                   help="white sensor noise, 1 sigma in output units (default: the problem's [plant] noise_std, "
                        "else the model's innovation std, entering through its noise model H); sets the "
                        "drive-noise report and default limit")
    p.add_argument("--constraint", action="append", metavar="KEY=VALUE",
                   help="override a constraint of the problem, e.g. ms_max=1.6, delay_margin_samples=1, "
                        "drive_noise_rms=0.2 (inf: no limit), pm_deg=50 (repeatable)")
    q = p.add_argument_group("a quick problem without a file (with --model; what eapopt problem new would write)")
    q.add_argument("--drive", nargs=2, type=finite(), metavar=("LO", "HI"), help="drive limits (input unit)")
    q.add_argument("--step", type=finite(), metavar="SIZE", help="step size (output unit), from rest")
    q.add_argument("--duration", type=positive(), metavar="S", help="horizon of the step (s; default from the plant)")
    p.add_argument("--band", type=fraction(), help="settling band as a fraction of the step (default 0.02)")
    p.add_argument("--scenario", action="append", help="tune on this scenario (repeatable)")
    p.add_argument("--robust", type=whole(1), metavar="N",
                   help="robust tuning over N plants: when --model is a fit (eapopt fit --out), its model, its "
                        "alternative minima (the models the data cannot rule out) and draws from its parameter "
                        "covariance; else the named family")
    p.add_argument("--family", action="store_true",
                   help="with --robust: use the named (hydration) family even if --model has a covariance")
    p.add_argument("--bound", action="append", metavar="NAME=LO,HI",
                   help="bounds of a decision variable, e.g. Ki=0,200; Tf=0,0.02 (derivative filter, s), "
                        "b=0,1 and c=0,1 (set-point weights) make those tuned too (repeatable)")
    p.add_argument("--starts", type=whole(1), default=2,
                   help="best screened starts the NLP may refine, besides the paper design (default 2)")
    p.add_argument("--random", type=whole(0), default=6, help="random starting points screened (default 6)")
    p.add_argument("--sobol", type=whole(0), default=256,
                   help="log-space Sobol points of the gain box screened (default 256)")
    p.add_argument("--convex-start", action="store_true",
                   help="add the convex loop-shaping design (cvxpy, Hast et al. 2013) to the starts")
    p.add_argument("--seed", type=seed(), default=0, help="seed of the random and Sobol starts (default 0)")
    p.add_argument("--nlp-solver", choices=("slsqp", "ipopt"), default="slsqp",
                   help="solver of the NLPs: slsqp (default, scipy, CasADi derivatives) or ipopt")
    p.add_argument("--nlp-max-iter", type=whole(1), metavar="N", help="iteration limit of each NLP solve")
    p.add_argument("--limit", action="store_true", help="also compute the physical limit (LP)")
    p.add_argument("--compromise", action="store_true",
                   help="when infeasible, report the best compromise (exit 1) instead of an error")
    p.add_argument("--out", help="write the design JSON here")
    p.add_argument("--plot", metavar="DIR", help="write the response figure here")
    p.set_defaults(run=run)


def _objective(text):
    if text is None or "=" not in text:
        return text
    w = {}
    for part in text.split(","):
        k, _, v = part.partition("=")
        try:
            w[k.strip()] = float(v)
        except ValueError:
            raise TuningError(f"--objective weight {part!r} is not name=number") from None
    return w


def _bounds(items):
    if not items:
        return None
    out = {}
    for item in items:
        name, eq, rest = item.partition("=")
        parts = rest.split(",")
        try:
            if not eq or len(parts) != 2:
                raise ValueError
            out[name.strip()] = (float(parts[0]), float(parts[1]))
        except ValueError:
            raise TuningError(f"--bound {item!r} is not NAME=LO,HI (e.g. Tf=0,0.02)") from None
    return out


def _constraints(items):
    if not items:
        return None
    out = {}
    for item in items:
        key, eq, val = item.partition("=")
        try:
            if not eq:
                raise ValueError
            v = float(val)
        except ValueError:
            raise TuningError(f"--constraint {item!r} is not KEY=NUMBER (e.g. ms_max=1.6)") from None
        key = key.strip()
        out[key] = int(v) if key == "delay_margin_samples" and v.is_integer() else v
    return out


def _quick_problem(args):
    """The problem of ``--model M --drive LO HI --step SIZE [--duration S]`` (``problem new``'s, in memory)."""
    from pathlib import Path

    from eapopt.commands.problem import plant_table
    from eapopt.problem.problem_file import problem_from_dict
    from eapopt.problem.template import problem_dict

    if args.problem:
        raise TuningError("--drive/--step describe a problem: give them or --problem, not both")
    if not (args.model and args.drive and args.step is not None):
        raise TuningError("a quick run needs --model, --drive LO HI and --step SIZE together")
    model = model_arg(args.model, command="tune")
    d = problem_dict(model, plant_table(args.model, Path.cwd()), tuple(args.drive), args.step,
                     pm_deg=args.pm if args.pm is not None else 60.0, duration=args.duration, name="quick")
    return problem_from_dict(d, where="--model/--drive/--step", base=Path.cwd())


PATHS = Paths(problems=("problem",), models=("model",), files=("out",), folders={"plot": ("tune_response.png",)})


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt._util.files import atomic_write_json
    from eapopt.tuning import tune
    from eapopt.tuning.options import NLPSolverOptions, SearchOptions, VerificationOptions
    from eapopt.tuning.reference import paper_reference

    _check_counts(args)
    bounds = _bounds(args.bound)
    members = _model_set(args)
    if members is not None:
        return _run_model_set(args, members, bounds)
    args.model = args.model[0] if args.model else None
    prob = _quick_problem(args) if args.drive or args.step is not None else load_problem_arg(args.problem)
    model = model_arg(args.model, command="tune") if args.model and not args.drive else None
    fit, source = robust_source(args.robust, args.family, args.model, None if args.model else prob)
    search = SearchOptions(n_starts=args.starts, n_random=args.random, n_sobol=args.sobol, seed=args.seed,
                           convex_start=args.convex_start)
    solver = NLPSolverOptions(nlp_solver=args.nlp_solver, nlp_max_iter=args.nlp_max_iter)
    verification = VerificationOptions(compromise=args.compromise, with_limit=args.limit)
    if args.robust:
        print(f"eapopt tune: robust tuning over {args.robust} plants from the {source}", file=sys.stderr)
    overrides = dict(objective=_objective(args.objective), pm_deg=args.pm, band=args.band, model=model,
                     noise_std=args.noise, constraints=_constraints(args.constraint), scenarios=args.scenario,
                     bounds=bounds)
    res = tune(prob, structure=args.structure, robust=args.robust, fit=fit, search=search, solver=solver,
               verification=verification, progress=True, **overrides)
    if args.plot:  # created only now: no input can fail after this point
        from eapopt._util.files import ensure_writable_dir

        ensure_writable_dir(args.plot)
    d = res.design
    ref = paper_reference(prob, **overrides)
    tp, ppv = ref.problem, ref.verification
    print("\n".join(res.summary_head()))
    _print_comparison(res, ref)
    print("\n".join(res.summary_tail()))
    if args.out:
        atomic_write_json(args.out, res.design_record())
        print(f"wrote {args.out}", file=sys.stderr)
    if args.plot:
        _plot(args.plot, tp, d, ppv)
    return 0 if res.success else 1


def _print_comparison(res, ref) -> None:
    """The margins of the paper design and the tuned one, and their metrics table (absolute levels beside an
    operating point, :mod:`eapopt.report.levels`)."""
    from eapopt.report.levels import effort_header, has_operating_point, level_columns, operating_point_line

    d, tp, ppv = res.design, ref.problem, ref.verification
    rows = []
    loops = ([("paper", ppv.margins)] if ppv else []) + [("tuned", res.margins[0])]
    if ppv:
        print(f"  paper  = the pole-cancellation design at the problem's PM with Ka = {ref.design.Ka:.4g} (the problem's "
              "[design] Ka, else Ki/Kp: the tuning's start, and eapopt design --method paper's without --ka)")
    for lab, mg in loops:
        xs = ", ".join(f"{c.margin:.2f} deg @ {c.frequency_hz:.4g} Hz" for c in mg.gain_crossovers)
        print(f"  {lab:6s} PM = {fmt(mg.phase_margin_deg)} deg (crossovers: {xs}); GM = {fmt(mg.gain_margin_db)} dB; "
              f"Ms = {fmt(mg.ms)}; stable delay = {fmt(mg.max_stable_delay_samples)} samples")
    u = tp.model.input_unit
    absolute = has_operating_point(d.offsets)
    levels = _levels(tp, d, ppv) if absolute else {}
    loads = any(sc.at_setpoint for sc in tp.scenarios)
    for sc, ms in zip(tp.scenarios, ppv.metrics if ppv else ()):
        m = ms[0]
        dev = (max(getattr(x, "peak_deviation", math.nan) for x in ms),) if loads else ()
        rows.append(("paper", sc.name, *levels.get(("paper", sc.name), ()), m.overshoot_pct,
                     max(x.settling_time_s for x in ms), m.rise_time_s, *dev, m.effort,
                     *(() if absolute else (m.peak_u,))))
    for name, m in res.metrics.items():
        rows.append(("tuned", name, *levels.get(("tuned", name), (math.nan,) * 4 if absolute else ()),
                     m["overshoot_pct"], m["settling_time_s"], m["rise_time_s"],
                     *((m.get("peak_deviation", math.nan),) if loads else ()), m["effort"],
                     *(() if absolute else (m["peak_u"],))))
    if absolute:
        print("  " + operating_point_line(d.offsets, d.absolute_limits, tp.model.units)
              + "; tuned on the deviations")
    print(table(rows, ("design", "scenario", *(level_columns(tp.model.units) if absolute else ()), "overshoot %",
                       f"settling {100 * tp.band:g}% (s)", "rise (s)",
                       *((label("load peak deviation", tp.model.output_unit),) if loads else ()),
                       effort_header(tp.model.units, absolute),
                       *(() if absolute else (label("peak |u|", u),)))))


def _levels(tp, design, ppv) -> dict:
    """(``"paper"``/``"tuned"``, scenario) -> the absolute levels' cells of its row (:mod:`eapopt.report.levels`):
    the paper design's from its verification, the tuned design's simulated on the real plant."""
    from eapopt.report.levels import level_cells, scenario_levels
    from eapopt.tuning.objectives import scenario_metrics

    out = {}
    for i, sc in enumerate(tp.scenarios):
        if ppv:
            out["paper", sc.name] = level_cells(scenario_levels(ppv.sims[i], ppv.metrics[i], ppv.sims[i].design.offsets))
        sim = sc.simulate(tp.model, design)
        steps = scenario_metrics(tp, i, sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u)
        out["tuned", sc.name] = level_cells(scenario_levels(sim, steps, design.offsets))
    return out


def _check_counts(args) -> None:
    if args.out and not args.out.strip():
        raise TuningError("--out is empty")


def _model_set(args):
    """The models of a model-set tuning (several --model, a Hammerstein one, or tracking-rms), else None."""
    from eapopt.models.hysteresis import is_hammerstein
    from eapopt.models.polynomial import load_model_or_name
    from eapopt.tuning.model_set import TRACKING_RMS

    paths = list(args.model or [])
    models = [load_model_or_name(v) for v in paths]
    if len(models) < 2 and not any(is_hammerstein(m) for m in models) and args.objective != TRACKING_RMS:
        return None
    for flag, given in (("--robust", args.robust is not None), ("--family", args.family),
                        ("--drive/--step", bool(args.drive) or args.step is not None), ("--limit", args.limit)):
        if given:
            raise TuningError(f"{flag} does not apply to a Hammerstein model, several --model or tracking-rms "
                              "(the models are the plant set; give the problem with --problem)")
    return models


def _run_model_set(args, models, bounds) -> int:
    """``tune`` over the exact nonlinear loops of a model set (eapopt.tuning.model_set)."""
    from eapopt._util.files import atomic_write_json
    from eapopt.tuning import tune
    from eapopt.tuning.options import NLPSolverOptions, SearchOptions, VerificationOptions

    prob = load_problem_arg(args.problem)
    search = SearchOptions(n_starts=args.starts, n_random=args.random, n_sobol=args.sobol, seed=args.seed,
                           convex_start=args.convex_start)
    solver = NLPSolverOptions(nlp_solver=args.nlp_solver, nlp_max_iter=args.nlp_max_iter)
    verification = VerificationOptions(compromise=args.compromise)
    names = [os.path.splitext(os.path.basename(p))[0] for p in args.model or []]
    print(f"eapopt tune: one design for {len(models) or 1} model(s) over the exact nonlinear loop", file=sys.stderr)
    res = tune(prob, _objective(args.objective), model=tuple(models) if models else None,
               plant_names=names or None,
               pm_deg=args.pm, band=args.band, noise_std=args.noise, constraints=_constraints(args.constraint),
               scenarios=args.scenario, bounds=bounds, structure=args.structure, search=search, solver=solver,
               verification=verification, progress=True)
    if args.plot:
        from eapopt._util.files import ensure_writable_dir

        ensure_writable_dir(args.plot)
    print(res.summary())
    if args.out:
        atomic_write_json(args.out, res.design_record())
        print(f"wrote {args.out}", file=sys.stderr)
    if args.plot:
        _plot_members(args.plot, prob, res, models, names)
    return 0 if res.success else 1


def _plot_members(folder, prob, res, models, names) -> None:
    """The chosen design's response on every member (its nonlinear loop), first scenario tuned."""
    from eapopt.loop.scenarios import as_scenario
    from eapopt.report.plotting import plot_responses

    ms = res.model_set
    sc_name = next(iter(ms.chosen_variant.members[0].metrics), None)
    sc = as_scenario(prob.scenario(sc_name) if sc_name else prob.scenarios[0])
    sc = sc.with_limits(prob.controller.u_min, prob.controller.u_max)
    sims = [sc.sample(prob.controller.Ts).simulate(m, res.design) for m in (models or [prob.model])]
    plot_responses(sims, list(names or ["model"]), limits=(sc.u_min, sc.u_max),
                   title=f"{sc.name}: one design, {ms.chosen_variant.label}",
                   path=os.path.join(folder, "tune_response.png"))


def _plot(folder, tp, design, ppv) -> None:
    """The response figure: the paper design's (when it applies) and the tuned design's first scenario."""
    import os

    from eapopt.loop.metrics import halfwidths
    from eapopt.report.plotting import plot_responses
    from eapopt.tuning.objectives import scenario_metrics

    sims = [ppv.sims[0]] if ppv else []
    from eapopt.errors import SimulationOverflowError

    sc = tp.scenarios[0]
    try:
        sim = sc.simulate(tp.model, design)
    except SimulationOverflowError as exc:  # an unverified compromise that runs away: no figure of it
        print(f"eapopt tune: no response figure: {exc}", file=sys.stderr)
        return
    sims.append(sim)
    hw = halfwidths(sim.t.size, scenario_metrics(tp, 0, sim.t, sim.r, sim.y, usat=sim.usat, u=sim.u))
    plot_responses(sims, ["paper design", "tuned"][-len(sims):], limits=(sc.u_min, sc.u_max), band=tp.band,
                   title=f"{sc.name}: {'paper vs ' if ppv else ''}tuned", halfwidth=hw,
                   path=os.path.join(folder, "tune_response.png"))
