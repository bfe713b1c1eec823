"""``eapopt rig``: run experiments on the virtual test rig.

    eapopt rig open-loop [--signal chirp|prbs|multisine|steps] [--model M.json] [--seed N] --out data.csv
    eapopt rig closed-loop DESIGN.json [--scenario NAME] [--problem P.toml] [--seed N] --out sim.csv

Both write atomically; nothing is written when an input is bad.
"""

from __future__ import annotations

import io
import math
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from eapopt.commands._numbers import positive, seed, whole
from eapopt.commands._preflight import Paths, preflight
from eapopt.errors import EapoptError

if TYPE_CHECKING:
    import numpy as np

SIGNALS = ("chirp", "prbs", "multisine", "steps")


def add_parser(sub) -> None:
    from eapopt.study.rig import PAPER_EXCITATION as ex

    p = sub.add_parser(
        "rig",
        help="run open- or closed-loop experiments on the virtual test rig",
        description="The virtual test rig: a plant model behind the paper's measurement chain "
        "(16-bit D/A and A/D over +-10 V, +-7 V drive limit, laser sensor with 10 um noise and 5 um "
        "resolution at 1 V/mm). Output is SIMULATED data.",
    )
    rs = p.add_subparsers(dest="rig_command", metavar="EXPERIMENT", parser_class=type(p))
    p.set_defaults(run=_no_experiment, _rig_parser=p)

    o = rs.add_parser("open-loop", help="run an excitation signal through the rig (identification data)",
                      description="Run an excitation signal open loop; write t, u (applied), y (measured).")
    o.add_argument("--signal", choices=SIGNALS, default="chirp", help="excitation (default: the paper's chirp)")
    o.add_argument("--input", metavar="FILE", help="run this input file (t, u; eapopt experiment --out) instead of "
                                                  "--signal")
    o.add_argument("--model", metavar="M.json", help="plant model JSON (default: the paper's eq. (3))")
    o.add_argument("--seed", type=seed(), default=0, help="noise seed (default 0)")
    o.add_argument("--amplitude", type=positive(), default=None, metavar="V",
                   help=f"signal amplitude (default {ex['amplitude_V']:g} V for chirp/multisine, "
                        f"{ex['binary_amplitude_V']:g} V for prbs/steps)")
    o.add_argument("--duration", type=positive(), default=ex["duration_s"], metavar="S",
                   help=f"length in s (default {ex['duration_s']:g})")
    o.add_argument("--f0", type=positive(), default=ex["f0_hz"], metavar="HZ",
                   help=f"chirp/multisine lowest frequency ({ex['f0_hz']:g})")
    o.add_argument("--f1", type=positive(), default=ex["f1_hz"], metavar="HZ",
                   help=f"chirp/multisine highest frequency ({ex['f1_hz']:g})")
    o.add_argument("--clock", type=whole(1), default=25, metavar="N", help="PRBS samples per bit (default 25)")
    o.add_argument("--hold", type=positive(), default=5.0, metavar="S", help="steps: hold time per level (5 s)")
    o.add_argument("--out", required=True, metavar="FILE", help="output data file (.csv, .npz or .mat)")
    o.set_defaults(run=run_open_loop)

    c = rs.add_parser("closed-loop", help="run a design on a problem scenario (sensor noise included)",
                      description="Run a design JSON on a scenario of a problem file; write t, r, u, y "
                      "(recorded), y_true, ym, u_cmd, e, integrator.")
    c.add_argument("design", metavar="DESIGN.json", help="design file (eapopt design|tune --out)")
    c.add_argument("--problem", metavar="P.toml", default=None,
                   help="problem file with the scenarios (default problems/paper.toml)")
    c.add_argument("--scenario", default=None, metavar="NAME",
                   help="scenario name (default: the first of the problem)")
    c.add_argument("--model", metavar="M.json", help="plant model JSON (default: the problem's plant)")
    c.add_argument("--seed", type=seed(), default=0, help="noise seed (default 0)")
    c.add_argument("--delay", type=whole(0), default=0, metavar="N", help="computation delay in samples (0)")
    c.add_argument("--out", required=True, metavar="FILE", help="output CSV")
    c.set_defaults(run=run_closed_loop)


def _no_experiment(args) -> int:
    args._rig_parser.print_help()
    return 2


def _command_line() -> str:
    return "eapopt " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else "eapopt rig"


def _check_out(path: str, suffixes) -> Path:
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise EapoptError(f"--out {path}: unknown output format {p.suffix!r}; use {', '.join(suffixes)}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise EapoptError(f"--out {path}: folder {str(parent)!r} does not exist")
    return p


def excitation(signal: str, Ts: float, *, amplitude=None, duration=None, f0=None, f1=None,
               clock=25, hold=5.0, seed=0) -> tuple["np.ndarray", "np.ndarray", str]:
    """(t, u, description) of a CLI excitation; defaults are :data:`eapopt.study.rig.PAPER_EXCITATION`."""
    import numpy as np

    from eapopt.data import signals as sg
    from eapopt.study.rig import PAPER_EXCITATION as ex

    duration = ex["duration_s"] if duration is None else duration
    f0 = ex["f0_hz"] if f0 is None else f0
    f1 = ex["f1_hz"] if f1 is None else f1
    wide = ex["amplitude_V"] if amplitude is None else amplitude
    binary = ex["binary_amplitude_V"] if amplitude is None else amplitude
    if signal == "chirp":
        a = wide
        t, u = sg.chirp(f0, f1, duration, Ts, a)
        return t, u, f"linear chirp {f0:g} -> {f1:g} Hz over {duration:g} s, amplitude {a:g} V"
    if signal == "prbs":
        a = binary
        n = int(round(duration / Ts))
        if n < 2:
            raise sg.SignalError(f"PRBS duration {duration:g} s is shorter than 2 samples")
        nb = max(2, math.ceil(math.log2(n / clock + 1)))
        t, u = sg.prbs(nb, Ts, a, seed=seed, clock_samples=clock, length=n)
        return t, u, f"PRBS ({nb}-bit LFSR, {clock} samples per bit), amplitude {a:g} V, {duration:g} s"
    if signal == "multisine":
        a = wide
        df = 1.0 / duration
        k0, k1 = max(1, math.ceil(f0 / df - 1e-9)), math.floor(f1 / df + 1e-9)
        if k1 < k0:
            raise sg.SignalError(f"multisine: no harmonic of 1/{duration:g} s between {f0:g} and {f1:g} Hz")
        freqs = np.arange(k0, k1 + 1) * df
        t, u = sg.multisine(freqs, duration, Ts, a, seed=seed)
        return t, u, (f"Schroeder multisine, {freqs.size} harmonics of {df:g} Hz in [{f0:g}, {f1:g}] Hz, "
                      f"peak {a:g} V, {duration:g} s")
    if signal == "steps":
        a = binary
        n_lv = max(1, int(round(duration / hold)))
        levels = [(0.0, a, 0.0, -a)[i % 4] for i in range(n_lv)]
        t, u = sg.steps(levels, hold, Ts)
        return t, u, f"steps between 0 and +-{a:g} V, {hold:g} s each, {t.size * Ts:g} s"
    raise EapoptError(f"unknown signal {signal!r}; use one of {', '.join(SIGNALS)}")


def _input_file(path: str, Ts: float) -> tuple[np.ndarray, np.ndarray, str]:
    """(t, u, description) of an input file; its sampling period must be the model's."""
    import numpy as np

    from eapopt.identification.experiment import load_input

    t, u = load_input(path)
    dt = np.diff(t)
    if t.size > 1 and not np.allclose(dt, Ts, rtol=1e-6, atol=0):
        raise EapoptError(f"--input {path}: sampled every {float(np.median(dt)):g} s, the model's Ts is {Ts:g} s")
    return np.arange(u.size) * Ts, u, f"input file {path} ({u.size} samples)"


def _converter_text(bits, what: str) -> str:
    return f"ideal {what}" if bits is None else f"{bits}-bit {what}"


def _range_text(rng) -> str:
    lo, hi = rng
    return f"+-{hi:g} V" if lo == -hi else f"{lo:g}..{hi:g} V"


def _resolution_text(rig) -> str:
    r = rig.sensor_resolution_mm
    return "infinite sensor resolution" if r is None else f"{1000 * r:g} um resolution"


def chain_text(rig) -> str:
    """The rig's measurement chain in words (for the data files' headers)."""
    dac = _converter_text(rig.dac_bits, "D/A")
    adc = _converter_text(rig.adc_bits, "A/D")
    if rig.dac_bits is not None:
        dac += f" ({_range_text(rig.dac_range_V)})"
    if rig.adc_bits is not None:
        adc += f" ({_range_text(rig.adc_range_V)})"
    lim = _range_text((rig.u_min, rig.u_max))
    return (f"{dac}, {lim} drive limit, {1000 * rig.sensor_std_mm:g} um rms sensor noise, {_resolution_text(rig)}, "
            f"{rig.sensor_V_per_mm:g} V/mm, {adc}")


OPEN_LOOP_PATHS = Paths(inputs=("input",), models=("model",), files=("out",))
CLOSED_LOOP_PATHS = Paths(inputs=("design",), problems=("problem",), models=("model",), files=("out",))


def run_open_loop(args) -> int:
    preflight(args, OPEN_LOOP_PATHS)
    from eapopt.data.iodata import save_data
    from eapopt.models.polynomial import load_model
    from eapopt.study import paper_rig

    out = _check_out(args.out, (".csv", ".txt", ".npz", ".mat"))
    from eapopt.commands._common import linear_only

    model = linear_only(load_model(args.model), "rig", args.model) if args.model else None
    rig = paper_rig(model, seed=args.seed)
    model = rig.model
    if getattr(args, "input", None):
        t, u, desc = _input_file(args.input, model.Ts)
    else:
        t, u, desc = excitation(args.signal, model.Ts, amplitude=args.amplitude, duration=args.duration,
                                f0=args.f0, f1=args.f1, clock=args.clock, hold=args.hold, seed=args.seed)
    data = rig.run_open_loop(u, name=out.stem)
    header = "\n".join([
        f"SIMULATED open-loop data from the virtual test rig (eapopt.loop.rig), plant: "
        f"{model.name or args.model}.",
        f"input: {desc}; sensor noise seed {args.seed}.",
        f"chain: {chain_text(rig)}.",
        f"command: {_command_line()}",
        "columns: t [s], u [V] as applied, y [mm] as measured",
    ])
    save_data(data, out, header_comment=header)
    print(f"wrote {out} ({data.n} samples, {data.duration:g} s)")
    return 0


def run_closed_loop(args) -> int:
    preflight(args, CLOSED_LOOP_PATHS)
    import numpy as np

    from eapopt._util.files import atomic_write_text
    from eapopt.commands._common import linear_only, load_problem_arg
    from eapopt.loop.pid import load_design
    from eapopt.models.polynomial import load_model
    from eapopt.study import paper_rig

    out = _check_out(args.out, (".csv", ".txt"))
    design = load_design(args.design)
    prob = load_problem_arg(args.problem)
    scen = prob.scenario(args.scenario) if args.scenario else prob.scenarios[0]
    model = linear_only(load_model(args.model), "rig", args.model) if args.model else prob.model
    if args.delay < 0:
        raise EapoptError(f"--delay must be >= 0, got {args.delay}")
    # the paper's sensor and converters, with the problem's drive limits
    rig = paper_rig(model, seed=args.seed, u_min=prob.controller.u_min, u_max=prob.controller.u_max)
    run = rig.run_closed_loop(design, scen.reference, u_min=scen.u_min, u_max=scen.u_max,
                              delay_samples=args.delay, name=scen.name)
    cols = run.columns()
    buf = io.StringIO()
    for line in (
        f"SIMULATED closed-loop run on the virtual test rig (eapopt.loop.rig), plant: {model.name or args.model}.",
        f"design: {args.design}; problem: {prob.source}; scenario: {scen.name}; "
        f"limits [{max(scen.u_min, rig.u_min):g}, {min(scen.u_max, rig.u_max):g}] V; seed {args.seed}; "
        f"delay {args.delay} samples.",
        f"the controller sees y_true + {1000 * rig.sensor_std_mm:g} um Gaussian sensor noise (ym); y is ym after "
        f"the {_resolution_text(rig)} and the {_converter_text(rig.adc_bits, 'A/D')} "
        "(recorded only).",
        f"command: {_command_line()}",
    ):
        buf.write(f"# {line}\n")
    names = list(cols)
    buf.write(",".join(names) + "\n")
    mat = np.column_stack([cols[n] for n in names])
    for row in mat:
        buf.write(f"{row[0]:.6f}," + ",".join(f"{v:.10g}" for v in row[1:]) + "\n")
    atomic_write_text(out, buf.getvalue())
    print(f"wrote {out} ({len(mat)} samples, scenario {scen.name})")
    return 0
