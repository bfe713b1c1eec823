"""Regenerate the shipped data sets in problems/data/ (SIMULATED, not measured) and models/.

The paper publishes no data, so these records are made with eapopt's virtual test rig as the
paper describes it (eapopt.study.paper_rig(): 16-bit D/A and A/D over +-10 V, +-7 V drive limit,
laser sensor with 10 um rms noise and 5 um resolution at 1 V/mm) on the paper's published eq. (3)
plant (eapopt.study.paper_model()).  models/paper-eq3.json and paper-eq2.json are the paper's
models as data (eapopt.study.models.model_file_text), for [plant] model = "paper-eq3".

    python problems/make_data.py            # rewrite the three data files and the two model files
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
MODELS = HERE / "models"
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
    from eapopt.data import signals as sg
    from eapopt.study import paper_model, paper_rig

    spec = DATASETS[name]
    model = paper_model()
    rig = paper_rig(model, seed=spec["seed"])
    if spec["kind"] == "chirp":
        _, u = sg.chirp(spec["f0"], spec["f1"], spec["duration"], model.Ts, spec["amplitude"])
    else:
        _, u = sg.steps(spec["levels"], spec["holds"], model.Ts)
    data = rig.run_open_loop(u, name=Path(name).stem)
    buf = io.StringIO()
    header = [
        "SIMULATED DATA - not a measurement. The paper publishes no data; this record was made with",
        "eapopt's virtual test rig on the paper's published eq. (3) model (eapopt.study.paper_model()):",
        "P(z) = (0.02752 z^3 - 0.05163 z^2 + 0.0242 z) / (z^3 - 0.9644 z^2 - 0.9194 z + 0.8845), Ts = 4 ms.",
        f"input: {spec['what']}.",
        "chain: 16-bit D/A over +-10 V, +-7 V drive limit, plant, laser sensor (10 um rms Gaussian noise,",
        "5 um resolution, 1 V/mm), 16-bit A/D over +-10 V (eapopt.study.paper_rig()).",
        f"noise seed: {spec['seed']} (numpy.random.default_rng)",
        "command: python problems/make_data.py",
        "columns: t [s], u [V] as applied (D/A level), y [mm] as measured; 8 significant digits",
    ]
    for line in header:
        buf.write(f"# {line}\n")
    buf.write("t,{},{}\n".format(*(f"{c}_{u}" for c, u in zip("uy", model.units))))  # t,u_V,y_mm
    for t, uu, yy in zip(data.t, data.u, data.y):
        buf.write(f"{t:.3f},{_fmt(uu)},{_fmt(yy)}\n")
    return buf.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare with the files on disk")
    args = ap.parse_args(argv)
    from eapopt._util.files import atomic_write_text
    from eapopt.study.models import MODEL_FILES, model_file_text

    status = 0
    jobs = [(DATA / name, lambda n=name: build(n)) for name in DATASETS]
    jobs += [(MODELS / f"{name}.json", lambda n=name: model_file_text(n)) for name in MODEL_FILES]
    for path, make in jobs:
        text = make()
        if args.check:
            same = path.is_file() and path.read_text(encoding="utf-8") == text
            print(f"{'ok     ' if same else 'DIFFERS'} {path}")
            status |= 0 if same else 1
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, text)
            path.chmod(0o644)  # atomic_write's temp file is created 0600
            print(f"wrote {path} ({len(text) / 1e3:.0f} kB)")
    return status


if __name__ == "__main__":
    sys.exit(main())
