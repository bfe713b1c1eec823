"""Lab data for a non-paper actuator, made with eapopt's own tools (docs/getting-started.md).

    python docs/examples/own_actuator.py [OUT_DIR]

The actuator: a piezo stage with a lightly damped 12 Hz resonance, 5 um/V at DC, sampled at
1 kHz and driven within +-10 V:

    G(s) = 5 um/V * w^2 / (s^2 + 2 zeta w s + w^2),   w = 2 pi 12 rad/s,  zeta = 0.05

It is discretised with a zero-order hold (``eapopt.from_control``) and run open loop on
eapopt's virtual rig (``eapopt.Rig``: +-10 V drive, 20 nm rms sensor noise, seed 1) under a
0.5 -> 60 Hz chirp of 4 V.  The record is written the way a lab logger writes it:

    OUT_DIR/lab.csv          time_s,voltage,position_um  (time to 10 significant digits)
    OUT_DIR/lab-val.csv      a second record (a 1 -> 40 Hz chirp of 3 V, seed 2), for validation
    OUT_DIR/stage-true.json  the model the data come from (to compare a fit with)

This is SIMULATED data; with a real stage, start from your own logger's file.
"""

import sys
from pathlib import Path

import control as ct
import numpy as np

import eapopt as ea

F_RES_HZ, ZETA, GAIN_UM_PER_V = 12.0, 0.05, 5.0
TS = 1e-3                     # 1 kHz
DRIVE = (-10.0, 10.0)         # V


def stage_model() -> ea.PolynomialModel:
    """The stage as a discrete model (ZOH at 1 kHz), units V -> um."""
    w = 2 * np.pi * F_RES_HZ
    g = ct.tf([GAIN_UM_PER_V * w**2], [1.0, 2 * ZETA * w, w**2])
    return ea.from_control(g, Ts=TS, method="zoh", units=("V", "um"), name="stage (true)")


def lab_record(model: ea.PolynomialModel, f0=0.5, f1=60.0, amplitude=4.0, seed=1, name="lab") -> ea.IOData:
    """A chirp experiment from rest on the virtual rig, as recorded (20 nm rms sensor noise)."""
    _, u = ea.chirp(f0, f1, 8.0, TS, amplitude=amplitude)
    rig = ea.Rig(model, u_min=DRIVE[0], u_max=DRIVE[1], seed=seed, sensor_std_mm=0.02)  # 0.02 um: output units
    return rig.run_open_loop(u, name=name)


def write_lab_csv(data: ea.IOData, path: Path) -> Path:
    """``time_s,voltage,position_um`` with time printed to 10 significant digits, as loggers do."""
    lines = ["time_s,voltage,position_um"]
    lines += [f"{t:.10g},{u:.6g},{y:.6g}" for t, u, y in zip(data.t, data.u, data.y)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    model = stage_model()
    ea.save_model(model, out / "stage-true.json")
    write_lab_csv(lab_record(model), out / "lab.csv")
    write_lab_csv(lab_record(model, 1.0, 40.0, 3.0, seed=2, name="lab-val"), out / "lab-val.csv")
    print(f"wrote {out / 'lab.csv'}, {out / 'lab-val.csv'} (8000 samples at 1 kHz each) and {out / 'stage-true.json'}; "
          f"DC gain {model.dc_gain():.4g} um/V")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "stage"))
