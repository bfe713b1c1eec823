"""``eapopt fit``: identify a polynomial model from input/output data."""

from __future__ import annotations

import argparse

from eapopt._util.formatting import fmt
from eapopt.commands._common import add_executor_args, executor_arg
from eapopt.commands._numbers import fraction, positive, whole
from eapopt.commands._preflight import Paths, preflight
from eapopt.errors import DataError, EapoptError, IdentificationError

_ORDERS_HELP = (
    "orders in the structure's form: armax NA NB NC NK; arx NA NB NK; oe NB NF NK; "
    "bj NB NC ND NF NK; ar NA (default: the paper's 3rd order, nk = 0)"
)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "fit",
        help="identify an AR/ARX/ARMAX/OE/BJ model by prediction-error minimisation",
        description=(
            "Fit a discrete-time polynomial model to input/output data (CSV/NPZ/MAT; columns t, u, y "
            "unless named with --time/--input/--output; units from --units or the headers, e.g. "
            "position_um). With no DATA the embedded data set problems/data/eap_chirp.csv is fitted and, "
            "unless --validate is given, validated on eap_chirp_val.csv and eap_step_val.csv."
        ),
    )
    p.add_argument("data", nargs="*", metavar="DATA",
                   help="estimation data file (default: embedded eap_chirp.csv); several files: each is fitted with "
                        "the same structure and options and the drift of gain, poles and hysteresis between them "
                        "is reported (docs/identification.md)")
    p.add_argument("--structure", default=None, choices=("armax", "arx", "oe", "bj", "ar"),
                   help="the linear structure (default armax; oe with --hysteresis, the only one it takes)")
    p.add_argument("--hysteresis", metavar="N|auto", default=None,
                   help="fit a Hammerstein model: N Prandtl-Ishlinskii plays (thresholds spread over the input "
                        "range) ahead of an OE model, or 'auto' to choose N (and the OE orders when --orders is not "
                        "given) by the validation fit, else BIC (docs/hysteresis.md)")
    p.add_argument("--orders", nargs="+", type=whole(0), metavar="N", help=_ORDERS_HELP)
    p.add_argument("--nk", metavar="auto|N",
                   help="the input delay, replacing the last order: a number, or 'auto' to estimate it "
                        "(ARX sweep over 0..10 samples with a likelihood-ratio test; docs/identification.md)")
    p.add_argument("--validate", action="append", metavar="DATA2", default=None,
                   help="validation data file (repeat for several, e.g. a chirp and a step test; with several DATA "
                        "files, one per DATA file, in the same order)")
    p.add_argument("--focus", default="prediction", choices=("prediction", "simulation"))
    p.add_argument("--initial", default="zero", choices=("zero", "estimate"),
                   help="initial conditions: zero (rest) or estimated")
    p.add_argument("--offsets", default="auto", choices=("auto", "estimate", "none", "mean", "initial"),
                   help="the operating point removed from u and y before fitting and recorded in the model: "
                        "auto (default) estimates it (the input the plant rests at when the record starts, and the output at rest there) and removes it when "
                        "it is material; estimate always; none never; mean or initial: each record's mean or "
                        "first sample")
    p.add_argument("--starts", nargs="+", default=None, metavar="NAME",
                   help="start strategies: arx iv hoarx lower armax (default: the measured set)")
    p.add_argument("--random", type=whole(0), default=None, metavar="K",
                   help="random restarts (default: 2 to 8, more when the problem is small)")
    p.add_argument("--rank", choices=("principle", "validation"), default="principle",
                   help="how the minimum is chosen among those the data cannot rule out: the physical "
                        "principle (default; docs/identification.md) or the best validation fit (opt-in)")
    p.add_argument("--max-iter", type=whole(1), default=200)
    g = p.add_argument_group("data columns and preprocessing (applied to DATA and every --validate file)")
    g.add_argument("--time", metavar="COL|none", default=None,
                   help="time column (default t or time; 'none': the file has no time column, give --ts)")
    g.add_argument("--input", metavar="COL", default=None, help="input column (default u)")
    g.add_argument("--output", metavar="COL", default=None, help="output column (default y)")
    g.add_argument("--ts", type=positive(), default=None,
                   help="sampling period in s (required without a time column; checked against it otherwise)")
    g.add_argument("--units", metavar="U,Y", default=None,
                   help="units of the input and output, e.g. V,um (default: the headers' suffixes, "
                        "e.g. voltage_V, position_um; else not stated)")
    g.add_argument("--detrend", choices=("none", "mean", "linear"), default="none",
                   help="remove each record's mean (the same as --offsets mean: recorded as the model's operating "
                        "point) or least-squares line (not an operating point: not recorded) from u and y first")
    g.add_argument("--range", metavar="T0:T1", default=None,
                   help="fit only the samples with T0 <= t < T1 (s; either end may be empty) of DATA")
    g.add_argument("--split", type=fraction(), metavar="F", default=None,
                   help="estimate on the first fraction F of DATA (after --range), validate on the rest")
    p.add_argument("--select-order", type=whole(1), default=None, metavar="MAXN",
                   help="sweep orders 1..MAXN and delays 0..--max-nk of the structure first and fit the best")
    p.add_argument("--max-nk", type=whole(0), default=None, metavar="K",
                   help="largest delay the order sweep tries (default 3)")
    add_executor_args(p, sweep=False)  # --select-order's fits in parallel
    p.add_argument("--alpha", type=fraction(), default=0.05,
                   help="with several DATA files: the family-wise level at which a drift is significant (default 0.05)")
    p.add_argument("--out", metavar="MODEL.json|DIR",
                   help="write the model JSON here; with several DATA files a folder: one model JSON per file "
                        "(named by the file) and drift.json")
    p.add_argument("--plot", metavar="DIR", help="write the fit figures (PNG) into DIR")
    p.add_argument("--quiet", action="store_true", help="print only the one-line result")
    p.set_defaults(run=run)


def _load(path, args):
    from eapopt.data.iodata import load_data
    from eapopt.data.units import parse_units

    units = parse_units(args.units) if args.units is not None else None
    time = ... if args.time is None else args.time
    d = load_data(path, time=time, input=args.input, output=args.output, ts=args.ts, units=units)
    return d if args.detrend != "linear" else d.detrend("linear")


def _time_range(text: str) -> tuple[float | None, float | None]:
    """``--range T0:T1`` -> (t0, t1), either None."""
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        t0 = float(lo) if lo.strip() else None
        t1 = float(hi) if hi.strip() else None
    except ValueError:
        raise DataError(f"--range {text!r} is not T0:T1 in seconds (e.g. 2:30, 5: or :60)") from None
    if t0 is not None and t1 is not None and not t0 < t1:
        raise DataError(f"--range {text!r}: T0 must be below T1")
    return t0, t1


def _data(args):
    """(estimation data, validation data) from DATA/--validate, or the shipped data sets."""
    from eapopt._util.resources import data_file

    if args.split is not None and not 0 < args.split < 1:
        raise DataError(f"--split must lie strictly between 0 and 1, got {args.split:g}")
    rng = _time_range(args.range) if args.range is not None else None  # checked before any file is read
    if args.data is None:
        data = _load(data_file("eap_chirp.csv"), args)
        vpaths = args.validate
        if vpaths is None and args.split is None:
            vpaths = []
            for name in ("eap_chirp_val.csv", "eap_step_val.csv"):
                try:
                    vpaths.append(str(data_file(name)))
                except EapoptError:
                    pass
    else:
        data = _load(args.data, args)
        vpaths = args.validate
    vals = [_load(v, args) for v in vpaths or []]
    if rng is not None:
        data = data.slice_time(*rng)
    if args.split is not None:
        data, val = data.split(args.split)
        vals.insert(0, val)
    return data, vals


def _check_args(args, orders) -> None:
    """One-line errors for bad options before any work."""
    from eapopt.identification import parse_orders

    parse_orders(args.structure, orders)  # names the form of the structure's orders
    if args.max_iter < 1:
        raise IdentificationError(f"--max-iter must be >= 1, got {args.max_iter}")
    if args.out:
        from pathlib import Path

        parent = Path(args.out).resolve().parent
        if not parent.is_dir():
            raise EapoptError(f"cannot write {args.out!r}: folder {str(parent)!r} does not exist")


def _with_nk(args, orders):
    """The orders with --nk (a number or 'auto') in place of the delay."""
    if args.nk is None:
        return orders
    if args.structure == "ar":
        raise IdentificationError("--nk: an AR model has no input delay")
    text = str(args.nk).strip().lower()
    if text == "auto":
        return tuple(orders[:-1]) + ("auto",)
    try:
        nk = int(text)
    except ValueError:
        raise IdentificationError(f"--nk must be 'auto' or a non-negative integer, got {args.nk!r}") from None
    if nk < 0:
        raise IdentificationError(f"--nk must be >= 0, got {nk}")
    return tuple(orders[:-1]) + (nk,)


def _plots(args, res, data) -> None:
    from eapopt._util.files import ensure_writable_dir
    from eapopt.identification import frequency_response_band, io_spectrum
    from eapopt.identification import plotting as pf

    d = ensure_writable_dir(args.plot)
    pf.plot_measured_vs_model(res, path=d / "fit_measured_vs_model.png")
    pf.plot_io_fft(io_spectrum(data), path=d / "fit_fft.png")
    pf.plot_residual_correlations(res.residuals, path=d / "fit_residuals.png")
    pf.plot_bode_band(frequency_response_band(res), frf=res.frf, path=d / "fit_bode.png")
    print(f"figures written to {d}")


def _hysteresis_arg(text: str) -> int | str:
    """``--hysteresis N|auto`` -> a number of plays or "auto"."""
    t = str(text).strip().lower()
    if t == "auto":
        return t
    try:
        n = int(t)
    except ValueError:
        raise IdentificationError(f"--hysteresis must be 'auto' or a number of plays >= 1, got {text!r}") from None
    if n < 1:
        raise IdentificationError(f"--hysteresis must be >= 1 play, got {n}")
    return n


def _hysteresis_kwargs(args) -> dict:
    """``ea.fit`` keywords of ``--hysteresis`` (checked in one line each)."""
    n = _hysteresis_arg(args.hysteresis)
    if args.structure not in (None, "oe"):
        raise IdentificationError(f"--hysteresis fits an OE linear part: drop --structure {args.structure} (or give oe)")
    for opt, bad in (("--select-order", args.select_order), ("--nk", args.nk), ("--starts", args.starts),
                     ("--random", args.random)):
        if bad:
            raise IdentificationError(f"{opt} does not apply to --hysteresis (its orders are chosen when --orders "
                                      "is not given)")
    if args.orders is not None and len(args.orders) != 3:
        raise IdentificationError(f"--hysteresis takes OE orders NB NF NK, got {len(args.orders)} numbers")
    _check_args(argparse.Namespace(**{**vars(args), "structure": "oe"}), tuple(args.orders or (1, 1, 0)))
    return {"orders": tuple(args.orders) if args.orders else None, "offsets": args.offsets,
            "max_iter": args.max_iter, "hysteresis": n}


def _hysteresis_line(res) -> str:
    h = res.hysteresis
    val = f", validation fit {fmt(res.validation_fit, 5)} %" if res.validation else ""
    return (f"hammerstein oe {tuple(res.orders.values())} with {h.n_plays} plays: hysteresis ratio "
            f"{100 * h.ratio:.3g} +- {100 * h.ratio_std:.2g} %, fit {fmt(res.fit_percent, 5)} %{val}, {res.verdict}")


def _hysteresis_plots(res, d, prefix: str = "fit_") -> None:
    from eapopt.identification import plotting as pf

    pf.plot_measured_vs_model(res, path=d / f"{prefix}measured_vs_model.png")
    pf.plot_hysteresis_loops(res, path=d / f"{prefix}hysteresis_loops.png")


def _run_hysteresis(args, data, vals) -> int:
    """``--hysteresis``: the Hammerstein fit, its summary, loops figure and model JSON."""
    from eapopt.identification import fit
    from eapopt.models.polynomial import save_model

    res = fit(data, validation=vals or None, **_hysteresis_kwargs(args))
    print(_hysteresis_line(res) if args.quiet else res.summary())
    _converged(res)
    if args.plot:
        from eapopt._util.files import ensure_writable_dir

        d = ensure_writable_dir(args.plot)
        _hysteresis_plots(res, d)
        print(f"figures written to {d}")
    if args.out:
        save_model(res.model, args.out, extra=res.model_json_extra())
        print(f"model written to {args.out}")
    return 0


def _converged(res, what: str = "the fit") -> None:
    if not res.solver.success:
        hint = "raise --max-iter" if res.hysteresis is not None else "raise --max-iter or change the starts"
        raise IdentificationError(f"{what} did not converge ({res.solver.message}); no model written ({hint})")


PATHS = Paths(inputs=("data", "validate"), files=("out",), folders={"plot": ("fit_*.png",)},
              defaults={"data": "data/eap_chirp.csv"})
#: Several DATA files: ``--out`` is a folder of model JSONs and the drift report.
DRIFT_PATHS = Paths(inputs=("data", "validate"), folders={"out": ("*.json",), "plot": ("fit_*.png", "drift_*.png")})


def run(args: argparse.Namespace) -> int:
    if len(args.data) > 1:
        preflight(args, DRIFT_PATHS)
        return run_drift(args)
    args.data = args.data[0] if args.data else None
    preflight(args, PATHS)
    from eapopt.identification import fit
    from eapopt.models.polynomial import save_model

    data, vals = _data(args)
    if args.hysteresis is not None:
        return _run_hysteresis(args, data, vals)
    kw = _linear_kwargs(args)
    structure, orders, opts = kw["structure"], kw["orders"], kw["options"]
    if args.select_order:
        from eapopt._util.executor import SerialExecutor
        from eapopt.identification.order_selection import DEFAULT_MAX_NK, default_grid, select_order

        max_nk = DEFAULT_MAX_NK if args.max_nk is None else args.max_nk
        if max_nk < 0:
            raise IdentificationError(f"--max-nk must be >= 0, got {max_nk}")
        grid = default_grid((structure,), max_order=args.select_order, nk=range(max_nk + 1))
        with executor_arg(args, sweep=False) as ex:
            sel = select_order(data, validation=vals or None, grid=grid, progress=True,
                               executor=None if isinstance(ex, SerialExecutor) else ex, options=opts)
        print(sel.table())
        if sel.best is None:
            raise IdentificationError(_no_best(sel))
        orders = sel.best.orders
        print()
    res = fit(data, structure, orders, validation=vals or None, options=opts)
    print(_linear_line(res) if args.quiet else res.summary())
    if not res.solver.success:
        raise IdentificationError(
            f"the fit did not converge ({res.solver.message}); the best point is printed above, "
            f"no model written (raise --max-iter or change the starts)")
    if args.plot:
        _plots(args, res, data)
    if args.out:
        save_model(res.model, args.out, extra=res.model_json_extra())
        print(f"model written to {args.out}")
    return 0


def _no_best(sel) -> str:
    """Why an order sweep chose no model: every row failed, or every fitted one is flagged."""
    fitted = [r for r in sel.rows if not r.error]
    if not fitted:
        return "no order of the sweep could be fitted (each row above gives its error)"
    flags = sorted({f.split(" (")[0] for r in fitted for f in r.flags})
    return (f"every order of the sweep fitted, and each of the {len(fitted)} is flagged untrustworthy "
            f"({'; '.join(flags)}): no model chosen; check the operating point (--offsets), the initial "
            f"conditions (--initial estimate) and the data before widening the sweep")


def _linear_kwargs(args) -> dict:
    """``ea.fit`` keywords of a linear fit (structure, orders with ``--nk``, the options), checked."""
    from eapopt.identification import (
        DEFAULT_ORDERS,
        CriterionOptions,
        DiagnosticOptions,
        FitOptions,
        SelectionOptions,
        SolverOptions,
        StartOptions,
    )

    structure = args.structure or "armax"
    orders = tuple(args.orders) if args.orders else DEFAULT_ORDERS[structure]
    _check_args(argparse.Namespace(**{**vars(args), "structure": structure}), orders)
    orders = _with_nk(argparse.Namespace(**{**vars(args), "structure": structure}), orders)
    if args.detrend == "mean" and args.offsets not in ("auto", "mean"):
        raise IdentificationError(f"--detrend mean removes the means: it cannot go with --offsets {args.offsets}")
    opts = FitOptions(
        criterion=CriterionOptions(focus=args.focus, initial=args.initial,
                                   offsets="mean" if args.detrend == "mean" else args.offsets),
        starts=StartOptions(strategies=tuple(args.starts) if args.starts else "auto",
                            n_random="auto" if args.random is None else max(args.random, 0)),
        solver=SolverOptions(max_iter=args.max_iter), selection=SelectionOptions(rank=args.rank),
        diagnostics=DiagnosticOptions(keep_signals=bool(args.plot)))  # the signals are for the figures only
    return {"structure": structure, "orders": orders, "options": opts}


def _linear_line(res) -> str:
    """The one-line result of a linear fit."""
    op = res.operating_point
    at = (f"operating point u0 = {op.input:.6g}, y0 = {op.output:.6g} ({op.how}), "
          if op is not None and op.removed else "")
    return (f"{res.structure} {tuple(res.orders.values())}: loss {res.loss:.6g}, fit {fmt(res.fit_percent, 5)} %, "
            f"{at}residuals {'pass' if res.residuals.passed else 'FAIL'}, {res.verdict}")


# ------------------------------------------------------------------ several DATA files: the drift report
def _drift_inputs(args):
    """``(names, estimation data, validation lists)`` of every DATA file, checked alike before any fit."""
    from pathlib import Path

    from eapopt.identification.drift import check_same_recording

    if args.select_order:
        raise IdentificationError("--select-order does not apply to several DATA files: select the orders on one "
                                  "file, then give them with --orders")
    if args.structure == "ar":
        raise IdentificationError("a drift report compares gains and input hysteresis: an AR model has neither "
                                  "(give --structure armax, arx, oe or bj)")
    if args.out and str(args.out).lower().endswith(".json"):
        raise IdentificationError(f"with several DATA files --out is a folder (one model JSON per file and "
                                  f"drift.json), not the file {args.out!r}")
    n = len(args.data)
    if args.validate is not None and len(args.validate) != n:
        raise IdentificationError(f"with {n} DATA files give one --validate per file, in the same order "
                                  f"(got {len(args.validate)})")
    names = [Path(p).stem for p in args.data]
    dup = sorted({m for m in names if names.count(m) > 1})
    if dup:
        raise IdentificationError(f"two DATA files are both named {dup[0]!r}: the models written are named by the "
                                  "file, rename one")
    datas, vals = [], []
    for k, path in enumerate(args.data):
        one = argparse.Namespace(**{**vars(args), "data": path,
                                    "validate": None if args.validate is None else [args.validate[k]]})
        d, v = _data(one)
        datas.append(d)
        vals.append(v or None)
    check_same_recording(datas, names)
    return names, datas, vals


def run_drift(args) -> int:
    """Several DATA files: fit each alike, print one line per fit and the drift table, write models/figures."""
    from eapopt.identification.drift import fit_drift

    kw = _hysteresis_kwargs(args) if args.hysteresis is not None else _linear_kwargs(args)
    names, datas, vals = _drift_inputs(args)
    report = fit_drift(datas, names=names, validation=vals, alpha=args.alpha, **kw)
    for name, res in zip(names, report.fits):
        line = _hysteresis_line(res) if res.hysteresis is not None else _linear_line(res)
        if not args.quiet:
            print(f"{name}: {line}")
    for name, res in zip(names, report.fits):
        _converged(res, f"the fit of {name}")
    print(report.verdict() if args.quiet else "\n" + report.table())
    if args.plot:
        _drift_plots(args, report, names)
    if args.out:
        _drift_out(args, report, names)
    return 0


def _drift_plots(args, report, names) -> None:
    from eapopt._util.files import ensure_writable_dir
    from eapopt.identification import plotting as pf

    d = ensure_writable_dir(args.plot)
    pf.plot_drift(report, path=d / "drift_parameters.png")
    for name, res in zip(names, report.fits):
        if res.hysteresis is not None:
            _hysteresis_plots(res, d, prefix=f"fit_{name}_")
        else:
            pf.plot_measured_vs_model(res, path=d / f"fit_{name}_measured_vs_model.png")
    print(f"figures written to {d}")


def _drift_out(args, report, names) -> None:
    from eapopt._util.files import atomic_write_json, ensure_writable_dir
    from eapopt.models.polynomial import save_model

    d = ensure_writable_dir(args.out)
    for name, res in zip(names, report.fits):
        save_model(res.model, d / f"{name}.json", extra=res.model_json_extra())
    doc = report.to_dict()
    doc["models"] = [f"{name}.json" for name in names]
    atomic_write_json(d / "drift.json", doc)
    print(f"models and drift.json written to {d}")
