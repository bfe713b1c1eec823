"""A smart-material strip with hysteresis: identify it, compensate it, track a sine (docs/hysteresis.md).

    python docs/examples/hysteresis_strip.py [OUT_DIR]

The strip (SIMULATED): a Prandtl-Ishlinskii hysteresis of 20 plays (12.7 % of the range) ahead of a
4 Hz bending mode and a 2 s creep mode, 0.12 mm/V, driven within +-7 V and sampled at 250 Hz, with
0.003 mm rms sensor noise.  The script

1. records the ``eapopt experiment --kind hysteresis`` input (48 s, 12,000 samples) and a
   validation record of other shapes (levels joined by ramps, then a 0.7 Hz sine);
2. fits ``ea.fit(est, hysteresis="auto")`` and a linear OE(3, 3, 1) model, prints both
   validation fits and the hysteresis ratio, writes ``OUT_DIR/hysteresis_loops.png`` (the
   identified loops) and ``OUT_DIR/strip.json`` (the Hammerstein model);
3. designs one PID on the linear fit (the pole-cancellation design, 60 deg) and tracks a 0.2 Hz
   sine of 0.4 mm on the strip without and with the identified inverse hysteresis between the PID
   and the drive, prints the rms errors and writes ``OUT_DIR/hysteresis_tracking.png``.
"""

import sys
from pathlib import Path

import control as ct
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import eapopt as ea  # noqa: E402
from eapopt.identification import plotting  # noqa: E402
from eapopt.identification.experiment import design_experiment  # noqa: E402

TS, U_MAX, NOISE = 0.004, 7.0, 0.003


def the_strip() -> ea.HammersteinModel:
    r = np.linspace(0.0, 0.9 * U_MAX, 20)
    w = np.concatenate([[0.5], 0.5 * np.exp(-r[1:] / 2.0) / np.exp(-r[1:] / 2.0).sum()])
    wn = 2 * np.pi * 4.0
    bend = ct.tf([wn ** 2], [1, 2 * 0.2 * wn, wn ** 2])
    g = 0.12 * (0.8 * bend + 0.2 * bend * ct.tf([1.0], [2.0, 1.0]))
    lin = ea.from_control(ct.minreal(g, verbose=False), TS, units=("V", "mm"))
    return ea.HammersteinModel(ea.PIOperator(tuple(r), tuple(w)), lin, (-U_MAX, U_MAX), name="strip")


def record(strip, u, seed, name):
    y = strip.simulate(u) + np.random.default_rng(seed).normal(0.0, NOISE, u.size)
    return ea.IOData(np.arange(u.size) * TS, u, y, name=name, units=("s", "V", "mm"))


def validation_input():
    n = 7500
    knots = np.linspace(0, n // 2, 13).astype(int)
    levels = np.random.default_rng(3).uniform(-0.8, 0.8, knots.size) * U_MAX
    levels[0] = 0.0
    stairs = np.interp(np.arange(n // 2), knots, levels)
    t = np.arange(n - n // 2) * TS
    return np.concatenate([stairs, 0.55 * U_MAX * np.sin(2 * np.pi * 0.7 * t) + stairs[-1] * np.exp(-t / 0.5)])


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    strip = the_strip()
    est = record(strip, design_experiment((0.05, 3.0), U_MAX, 48.0, TS, "hysteresis").u, 1, "hysteresis sweep")
    val = record(strip, validation_input(), 2, "levels and sine")
    hf = ea.fit(est, hysteresis="auto", validation=val)
    lf = ea.fit(est, structure="oe", orders=(3, 3, 1), validation=val)
    print(f"Hammerstein fit: {hf.hysteresis.describe()}; OE{tuple(hf.orders.values())}; "
          f"validation fit {hf.validation_fit:.2f} % (linear OE(3, 3, 1): {lf.validation_fit:.2f} %); "
          f"true hysteresis ratio {100 * strip.hysteresis_ratio():.3g} %")
    plotting.plot_hysteresis_loops(hf, path=out / "hysteresis_loops.png")
    ea.save_model(hf.model, out / "strip.json", extra=hf.model_json_extra())

    pid = ea.design_paper(lf.model, pm_deg=60).design.replace(u_min=-U_MAX, u_max=U_MAX)
    ref = ea.sine(0.4, 0.2, 15.0)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    t, r = ref.sample(TS)
    a1.plot(t, r, "k:", lw=1.0, label="reference (0.2 Hz)")
    for comp, label, c in ((None, "PID alone", "C3"), (hf.model.operator, "PID + inverse hysteresis", "C0")):
        sim = ea.simulate(strip, pid, ref, compensator=comp)
        rms = ea.tracking_rms(sim.t, sim.r, sim.y, 1 / 0.2) / 0.4 * 100
        print(f"{label}: rms tracking error {rms:.2f} % of the amplitude (after the first period)")
        a1.plot(t, sim.y, c, lw=1.0, label=f"{label}: rms error {rms:.2f} %")
        a2.plot(t, sim.y - r, c, lw=1.0, label=label)
    a1.set_ylabel("position (mm)")
    a1.set_title("one PID on the strip, without and with the identified inverse hysteresis")
    a1.legend(loc="upper right", fontsize=8)
    a2.set_ylabel("error y - r (mm)")
    a2.set_xlabel("t (s)")
    a2.legend(loc="upper right", fontsize=8)
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "hysteresis_tracking.png", dpi=120)
    plt.close(fig)
    print(f"figures written to {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("hysteresis-out"))
