"""A smart-material strip before and after it dried out: how much did it drift? (docs/identification.md).

    python docs/examples/drift_strip.py [OUT_DIR]

The strip (SIMULATED): a Prandtl-Ishlinskii hysteresis of 20 plays ahead of a 4 Hz bending mode and a
2 s creep mode, 0.12 mm/V, sampled at 250 Hz with 0.003 mm rms sensor noise.  After drift its gain is
0.75 times, its bending mode 0.85 times and its creep 1.3 times slower, and its loops 1.3 times wider.
The script records the ``eapopt experiment --kind hysteresis`` input (24 s) in both states, fits each
(``ea.fit_drift``: a Hammerstein model, the number of plays and orders chosen on the first record),
prints the drift table and writes ``OUT_DIR/drift_parameters.png`` and ``OUT_DIR/drift.json``.
"""

import sys
from pathlib import Path

import control as ct
import numpy as np

import eapopt as ea
from eapopt._util.files import atomic_write_json
from eapopt.identification import plotting
from eapopt.identification.experiment import design_experiment

TS, U_MAX, NOISE = 0.004, 7.0, 0.003


def the_strip(dried: bool) -> ea.HammersteinModel:
    r = np.linspace(0.0, 0.9 * U_MAX, 20)
    share = 0.5 if not dried else 0.62           # the weight of the wide plays: the loops widen
    w = np.concatenate([[1 - share], share * np.exp(-r[1:] / 2.0) / np.exp(-r[1:] / 2.0).sum()])
    wn = 2 * np.pi * 4.0 * (0.85 if dried else 1.0)
    tau = 2.0 * (1.3 if dried else 1.0)
    bend = ct.tf([wn ** 2], [1, 2 * 0.2 * wn, wn ** 2])
    g = 0.12 * (0.75 if dried else 1.0) * (0.8 * bend + 0.2 * bend * ct.tf([1.0], [tau, 1.0]))
    lin = ea.from_control(ct.minreal(g, verbose=False), TS, units=("V", "mm"))
    return ea.HammersteinModel(ea.PIOperator(tuple(r), tuple(w)), lin, (-U_MAX, U_MAX))


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    u = design_experiment((0.05, 3.0), U_MAX, 24.0, TS, "hysteresis").u
    records = []
    for k, dried in enumerate((False, True)):
        y = the_strip(dried).simulate(u) + np.random.default_rng(k).normal(0.0, NOISE, u.size)
        records.append(ea.IOData(np.arange(u.size) * TS, u, y, name="dry" if dried else "wet",
                                 units=("s", "V", "mm")))
    report = ea.fit_drift(records, hysteresis="auto")
    print(report.table())
    truth = the_strip(True).hysteresis_ratio() / the_strip(False).hysteresis_ratio()
    print(f"true factors: gain 0.75, natural frequency 0.85, creep time constant 1.3, hysteresis ratio {truth:.3g}")
    plotting.plot_drift(report, path=out / "drift_parameters.png")
    atomic_write_json(out / "drift.json", report.to_dict())


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("drift-example"))
