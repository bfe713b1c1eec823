"""Benchmark: one design for a strip before and after drift, exported to C and run on the strip.

Run:  python tests/benchmarks/bench_strip.py [--seeds 11 12] [--figure docs/figures/hysteresis_tuned.png]

For each simulated strip of ``tests/hysteresis_strip.py`` (seeds the unit tests do not use), in its
first state and after drift (lower gain, slower modes, wider loops):

1. **hysteretic pipeline**: each state's experiment (``eapopt experiment --kind hysteresis``, 48 s,
   noise) fitted by ``ea.fit(..., hysteresis="auto")``; ONE design from both models,
   ``ea.tune(problem, model=[first, drifted])`` over the nonlinear loop (with and without the
   compensator, the better kept); its C export;
2. **linear pipeline**: the first state's experiment fitted by a linear OE(3, 3, 1) and tuned on it
   (``ea.tune``); its C export.  One linear design over both states' linear fits
   (``ea.tune(problem, plants=[...])``) is attempted too and reported.

Both designs minimise the worst settling time of a multi-level set-point profile (five steps of
different sizes and signs, 4 s each) under PM >= 50 deg, as PIDF (the derivative filter tuned:
eq. (4)'s unfiltered derivative cannot be stable on a fit with a pole near z = -1).  Each exported controller is compiled
(``cc``) and run in closed loop with the TRUE strip (its own 25-play hysteresis, the harness of
``tests/test_export_c_hysteresis.py``) in either state, on the multi-level profile and on a 0.2 Hz sine.
The script prints the worst settling time (target: hysteretic <= 1.1 x linear) and the sine's rms
error after the first period in % of its amplitude (targets: <= 5 % in the first state, <= 7 % after
drift), and says which targets are met.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import eapopt as ea
from eapopt.data.signals import Reference
from eapopt.data.units import gains_text
from eapopt.loop.metrics import multi_step_metrics
from eapopt.loop.simulation import plant_recursion
from eapopt.report.c_export import export_c

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from c_compiler import CC, compile_c  # noqa: E402
from c_compiler import run_c as run_exe  # noqa: E402
from hysteresis_strip import TS, U_MAX, estimation_input, strip  # noqa: E402
from test_export_c_hysteresis import _harness  # noqa: E402

SINE_HZ = 0.2
#: How long each set-point of the multi-level profile holds (s): the creep mode settles within it.
HOLD_S = 4.0
PROBLEM = """
name = "strip bench"
[plant]
path = "{path}"
noise_std = {noise}
[controller]
Ts = {ts}
u_min = -{umax}
u_max = {umax}
[constraints]
pm_deg = 50.0
[bounds]
Kp = [0.0, 200.0]
Ki = [0.0, 5000.0]
Kd = [0.0, 2.0]
Ka = [0.0, 1000.0]
Tf = [0.0, 0.05]
[tuning]
objective = "settling"
scenarios = ["step"]
[[scenarios]]
name = "step"
kind = "step"
size = {step}
duration_s = 2.0
"""


def levels_reference(scale: float) -> Reference:
    """Five set-points of different sizes and signs, :data:`HOLD_S` each (output units)."""
    lv = tuple(float(scale * f) for f in (0.35, 0.85, 0.15, 0.6, -0.45))
    return Reference(name="levels", kind="steps", duration=5 * HOLD_S, times=tuple(HOLD_S * i for i in range(5)),
                     levels=lv)


def run_c(design, plant, r, work: Path, tag: str) -> np.ndarray:
    """The exported C controller of ``design`` in closed loop with the Hammerstein ``plant``: y per sample."""
    d = work / tag
    export_c(design, prefix="strip").write(d)
    (d / "harness.c").write_text(_harness("strip", plant))
    exe = compile_c(d / "harness", [d / "strip.c", d / "harness.c"])
    mode = "b" if plant_recursion(plant.linear).b0 == 0.0 else "c"
    return run_exe(exe, [mode], r)[:, 0]


def measure(design, plant, ref_levels, amplitude, work, tag) -> tuple[float, float, np.ndarray, np.ndarray]:
    """(worst settling time of the levels, sine rms error % of amplitude, sine y, sine r) on the C loop."""
    t, r = ref_levels.sample(TS)
    y = run_c(design, plant, r, work, tag + "-levels")
    ref_sim = ea.simulate(plant, design, ref_levels)
    assert np.array_equal(y, ref_sim.y), "the C loop differs from ea.simulate"
    settle = max(m.settling_time_s for m in multi_step_metrics(t, r, y, band=0.02))
    ts, rs = ea.sine(amplitude, SINE_HZ, 15.0).sample(TS)
    ys = run_c(design, plant, rs, work, tag + "-sine")
    rms = ea.tracking_rms(ts, rs, ys, 1.0 / SINE_HZ) / amplitude * 100.0
    return settle, rms, ys, rs


def one(seed: int, work: Path, opts: dict) -> dict:
    states = (strip(seed), strip(seed, drifted=True))
    est = [s.record(estimation_input(), 100 + seed + 7 * k, f"est{k}") for k, s in enumerate(states)]
    t0 = time.perf_counter()
    hfits = [ea.fit(e, hysteresis="auto") for e in est]
    t_fit = time.perf_counter() - t0
    lfits = [ea.fit(e, structure="oe", orders=(3, 3, 1)) for e in est]
    # the levels and the sine are set from the fitted (drifted: smallest) gain, not the truth
    reach = min(f.model.dc_gain() for f in hfits) * U_MAX
    ref_levels = levels_reference(0.6 * reach)
    amplitude = 0.4 * reach
    ea.save_model(lfits[0].model, work / "lin0.json")
    (work / "p.toml").write_text(PROBLEM.format(path="lin0.json", noise=states[0].noise_std, ts=TS, umax=U_MAX, step=0.3 * reach))
    prob = ea.load_problem(work / "p.toml")
    t0 = time.perf_counter()
    if opts.get("objective") == "tracking-rms":  # the NLP on the levels, then the sine's rms on the exact loops
        hres = ea.tune(prob, "tracking-rms", model=[f.model for f in hfits], plant_names=["first", "drifted"],
                       scenarios=[ref_levels, ea.sine(amplitude, SINE_HZ, 2.0 / SINE_HZ)], n_sobol=opts["n_sobol"])
    else:
        hres = ea.tune(prob, model=[f.model for f in hfits], plant_names=["first", "drifted"],
                       scenarios=[ref_levels], n_sobol=opts["n_sobol"])
    t_h = time.perf_counter() - t0
    t0 = time.perf_counter()
    lres = ea.tune(prob, scenarios=[ref_levels], n_sobol=opts["n_sobol"])  # the linear fit of the first state, tuned on it
    t_l = time.perf_counter() - t0
    try:
        both = ea.tune(prob, plants=[f.model for f in lfits], plant_names=["first", "drifted"],
                       scenarios=[ref_levels], n_sobol=opts["n_sobol"])
        lboth = f"one linear design over both linear fits: worst settling {both.objective_value:.3f} s on them"
    except ea.InfeasibleError as exc:
        lboth = f"one linear design over both linear fits: none ({str(exc)[:160]}...)"
    row = {"strip": seed, "fit_s": t_fit, "tune_h_s": t_h, "tune_l_s": t_l, "hres": hres, "lres": lres,
           "ratios": [f.hysteresis.ratio for f in hfits], "amplitude": amplitude, "lboth": lboth}
    for k, s in enumerate(states):
        for name, res in (("h", hres), ("l", lres)):
            st, rms, ys, rs = measure(res.design, s.model, ref_levels, amplitude, work, f"{seed}-{k}-{name}")
            row[f"settle_{name}{k}"], row[f"rms_{name}{k}"] = st, rms
            row[f"sine_{name}{k}"] = (ys, rs)
    return row


def figure(row, path) -> None:
    """The 0.2 Hz sine on the true strip in both states: the linear pipeline's design against the hysteretic one."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for k, ax in enumerate(axes):
        ys_l, rs = row[f"sine_l{k}"]
        ys_h, _ = row[f"sine_h{k}"]
        t = np.arange(rs.size) * TS
        ax.plot(t, rs, "k--", lw=1, label="reference")
        ax.plot(t, ys_l, label=f"linear pipeline ({row[f'rms_l{k}']:.2f} % rms)")
        ax.plot(t, ys_h, label=f"one design from both Hammerstein models ({row[f'rms_h{k}']:.2f} % rms)")
        ax.set_ylabel("y (mm)")
        amp = float(np.max(np.abs(rs)))
        ax.set_ylim(-1.3 * amp, 2.0 * amp)
        ax.set_title(f"strip {row['strip']}, {'first state' if k == 0 else 'after drift'}: exported C on the strip")
        ax.legend(fontsize=8, loc="upper left", ncol=2)
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(r) -> tuple[bool, bool]:
    """Print one strip's rows; (settling target met, sine targets met)."""
    ok_settle = ok_sine = True
    for k, state in enumerate(("first", "drifted")):
        sl, sh = r[f"settle_l{k}"], r[f"settle_h{k}"]
        ratio = sh / sl if math.isfinite(sl) and sl > 0 else math.inf
        ok_settle &= ratio <= 1.1
        ok_sine &= r[f"rms_h{k}"] <= (5.0 if k == 0 else 7.0)
        print(f"{r['strip']:>5} {state:>8} {sl:14.3f} {sh:15.3f} {ratio:6.2f} {r[f'rms_l{k}']:10.2f} "
              f"{r[f'rms_h{k}']:11.2f}")
    h = r["hres"]
    v = h.model_set.chosen_variant
    print(f"      hysteretic design: {v.label}; {gains_text(h.design, h.units)}; "
          f"fitted ratios {', '.join(f'{100 * x:.1f} %' for x in r['ratios'])}; fit {r['fit_s']:.1f} s, "
          f"tune {r['tune_h_s']:.1f} s (linear {r['tune_l_s']:.1f} s)")
    print(f"      linear design (OE(3, 3, 1) of the first state): {gains_text(r['lres'].design, h.units)}; "
          f"{r['lboth']}")
    for w in h.model_set.variants:
        print(f"        {w.label}: worst {h.objective} {w.value:.4g} in the nonlinear loops of the fitted models")
    sys.stdout.flush()
    return ok_settle, ok_sine


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[11, 12])
    ap.add_argument("--figure", help="write the tracking figure of the first seed here (PNG)")
    ap.add_argument("--sobol", type=int, default=64, help="Sobol points screened per tuning (default 64)")
    ap.add_argument("--objective", choices=("settling", "tracking-rms"), default="settling",
                    help="the hysteretic design's objective: the levels' worst settling time (default), or the "
                         "0.2 Hz sine's rms error (the NLP on the levels first)")
    args = ap.parse_args(argv)
    if CC is None:
        print("no C compiler (cc/gcc/clang or $CC) on PATH: the benchmark runs the exported C", file=sys.stderr)
        return 2
    opts = {"n_sobol": args.sobol, "objective": args.objective}
    rows = []
    print(f"{'strip':>5} {'state':>8} {'settle lin (s)':>14} {'settle hyst (s)':>15} {'ratio':>6} "
          f"{'sine lin %':>10} {'sine hyst %':>11}", flush=True)
    ok_settle = ok_sine = True
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            work = Path(tmp) / str(seed)
            work.mkdir()
            rows.append(one(seed, work, opts))
            settle, sine = report(rows[-1])
            ok_settle &= settle
            ok_sine &= sine
    print(f"settling within 1.1x the linear pipeline's: {'met' if ok_settle else 'NOT met'}; sine rms <= 5 % "
          f"(first) and <= 7 % (drifted): {'met' if ok_sine else 'NOT met'}")
    if args.figure and rows:
        figure(rows[0], args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
