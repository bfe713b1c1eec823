"""``eapopt export``: a design as dependency-free C99 code for a DSP board."""

from __future__ import annotations

from eapopt.commands._preflight import Paths, preflight
from eapopt.data.units import suffix
from eapopt.errors import EapoptError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export",
        help="export a design as code for a controller board (C99)",
        description=(
            "Write the controller of a design JSON (law, saturation, anti-windup, and the inverse "
            "hysteresis of a design with a compensator) as "
            "<prefix>.h and <prefix>.c: dependency-free C99 (no libm) with a state struct, "
            "<prefix>_init, <prefix>_start(state, r, ym, u_now) (a bumpless start from where the plant is), "
            "<prefix>_step(state, r, ym) and <prefix>_step_feedthrough; r, ym and the drive are absolute "
            "(the design's operating point, its offsets, is built in)."
        ),
    )
    p.add_argument("design", metavar="DESIGN.json", help="design file (eapopt design|tune --out)")
    p.add_argument("--c", action="store_true", help="export as C99 (the only target so far)")
    p.add_argument("--float", action="store_true", help="single precision (default: double)")
    p.add_argument("--prefix", default="eapopt_pid", help="prefix of the C names and files (default eapopt_pid)")
    p.add_argument("--out", default=".", metavar="DIR", help="output folder (default: the current folder)")
    p.set_defaults(run=run)


PATHS = Paths(inputs=("design",), folders={"out": ("*.h", "*.c")})


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt.loop.pid import design_units_of, load_design
    from eapopt.report.c_export import export_c

    if not args.c:
        raise EapoptError("choose what to export: --c (C99 code)")
    pid = load_design(args.design)
    units = design_units_of(args.design)
    code = export_c(pid, precision="float" if args.float else "double", prefix=args.prefix, units=units)
    h, c = code.write(args.out)
    (u0, y0), (lo, hi) = pid.offsets, pid.absolute_limits
    absolute = (u0, y0) != (0.0, 0.0)
    lim = (f"drive limits [{lo:g}, {hi:g}]{suffix(units[0])}{' absolute' if absolute else ''}" if pid.saturates
           else "no saturation")
    print(f"wrote {h} and {c}: {code.precision} precision, Ts = {pid.Ts:g} s, "
          f"anti-windup {pid.antiwindup}, {lim}")
    if absolute:
        print(f"  operating point built in: u0 = {u0:.6g}{suffix(units[0])}, y0 = {y0:.6g}{suffix(units[1])}; r and ym "
              "are absolute, the step returns the absolute drive u0 + usat")
    if pid.compensator is not None:
        print(f"  with the hysteresis compensator: the inverse of a PI operator of {pid.compensator.n_plays} plays "
              "ahead of the drive limits")
    drive = "u" if absolute else "usat"
    print(f"  call {code.prefix}_init(&s) once (or {code.prefix}_start(&s, r, ym, u_now) to take over where the plant "
          f"is), then {drive} = {code.prefix}_step(&s, r, ym) every Ts")
    return 0
