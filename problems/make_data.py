"""Regenerate the embedded data sets in problems/data/ (SIMULATED, not measured).

The paper publishes no data, so these records are made with eapopt's virtual test rig
(eapopt.rig.Rig: 16-bit D/A and A/D over +-10 V, +-7 V drive limit, laser sensor with
10 um rms noise and 5 um resolution at 1 V/mm) on the paper's published eq. (3) plant
(eapopt.models.paper_model()).

    python problems/make_data.py            # rewrite the three files
    python problems/make_data.py --check    # exit 1 if a file differs from what it would write

Files (t [s], u [V] as applied, y [mm] as measured; '#' comment header):

* eap_chirp.csv      the paper's chirp experiment: 0.01 -> 1 Hz over 30 s at 250 Hz, 7 V, seed 1
* eap_chirp_val.csv  validation: a chirp 0.02 -> 1.2 Hz over 30 s, 7 V, seed 2
* eap_step_val.csv   validation: open-loop steps 0, +3, -3, 0 V (1, 10, 10, 9 s), seed 3
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path


HERE = Path(__file__).resolve().parent
DATA = HERE / "data"
SIG_DIGITS = 8

DATASETS = {
    "eap_chirp.csv": dict(
        seed=1, kind="chirp", f0=0.01, f1=1.0, duration=30.0, amplitude=7.0,
        what="the paper's chirp identification experiment (section 3.1): linear chirp 0.01 -> 1 Hz "
             "over 30 s at 250 Hz, amplitude 7 V",
    ),
    "eap_chirp_val.csv": dict(
        seed=2, kind="chirp", f0=0.02, f1=1.2, duration=30.0, amplitude=7.0,
        what="validation record: linear chirp 0.02 -> 1.2 Hz over 30 s at 250 Hz, amplitude 7 V "
             "(a different sweep and noise seed from eap_chirp.csv)",
    ),
    "eap_step_val.csv": dict(
        seed=3, kind="steps", levels=(0.0, 3.0, -3.0, 0.0), holds=(1.0, 10.0, 10.0, 9.0),
        what="validation record: open-loop steps 0, +3, -3, 0 V held 1, 10, 10, 9 s (DC gain and "
             "slow dynamics that a chirp cannot tell apart)",
    ),
}


def _fmt(v: float) -> str:
    s = f"{v + 0.0:.{SIG_DIGITS}g}"
    return "0" if s in ("-0", "0") else s


def build(name: str) -> str:
    """The text of one data file."""
    from eapopt import signals as sg
    from eapopt.models import paper_model
    from eapopt.rig import Rig

    spec = DATASETS[name]
    model = paper_model()
    rig = Rig(model=model, seed=spec["seed"])
    if spec["kind"] == "chirp":
        _, u = sg.chirp(spec["f0"], spec["f1"], spec["duration"], model.Ts, spec["amplitude"])
    else:
        _, u = sg.steps(spec["levels"], spec["holds"], model.Ts)
    data = rig.run_open_loop(u, name=Path(name).stem)
    buf = io.StringIO()
    header = [
        "SIMULATED DATA - not a measurement. The paper publishes no data; this record was made with",
        "eapopt's virtual test rig on the paper's published eq. (3) model (eapopt.models.paper_model()):",
        "P(z) = (0.02752 z^3 - 0.05163 z^2 + 0.0242 z) / (z^3 - 0.9644 z^2 - 0.9194 z + 0.8845), Ts = 4 ms.",
        f"input: {spec['what']}.",
        "chain: 16-bit D/A over +-10 V, +-7 V drive limit, plant, laser sensor (10 um rms Gaussian noise,",
        "5 um resolution, 1 V/mm), 16-bit A/D over +-10 V (eapopt.rig.Rig defaults).",
        f"noise seed: {spec['seed']} (numpy.random.default_rng)",
        "command: python problems/make_data.py",
        "columns: t [s], u [V] as applied (D/A level), y [mm] as measured; 8 significant digits",
    ]
    for line in header:
        buf.write(f"# {line}\n")
    buf.write("t,u,y\n")
    for t, uu, yy in zip(data.t, data.u, data.y):
        buf.write(f"{t:.3f},{_fmt(uu)},{_fmt(yy)}\n")
    return buf.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare with the files on disk")
    args = ap.parse_args(argv)
    from eapopt._io import atomic_write_text

    status = 0
    for name in DATASETS:
        text = build(name)
        path = DATA / name
        if args.check:
            same = path.is_file() and path.read_text(encoding="utf-8") == text
            print(f"{'ok     ' if same else 'DIFFERS'} {path}")
            status |= 0 if same else 1
        else:
            DATA.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, text)
            path.chmod(0o644)  # atomic_write's temp file is created 0600
            print(f"wrote {path} ({len(text) / 1e3:.0f} kB)")
    return status


if __name__ == "__main__":
    sys.exit(main())
