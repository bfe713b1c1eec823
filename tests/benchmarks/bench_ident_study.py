"""Benchmark: the identification study (targets printed with their ratios).

Run:  OPENBLAS_NUM_THREADS=1 python tests/benchmarks/bench_ident_study.py [--seeds 20] [--chain 10] [--robust]

1. The study set (tests/ident_study.py): the paper's plant with coloured ARMAX noise at 1.5e-3 and
   5e-3 mm on the noise-free 0.01-1 Hz chirp, and the paper's rig (output-error noise), SEEDS
   seeds each.  For every case the truth-started optimum (the fit from the true parameters) and
   the default ``fit``; a case succeeds when the default fit's loss is at or below the
   truth-started one's (1e-4 relative) and its noise-free validation fit of B/A on the step input
   is within 1 point of it.  Cases where the fit says the data cannot separate its minima
   (``starts_disagree``) are counted apart.
2. Plants unlike the paper's: a lightly damped resonance, delays of 2 and 3 samples, a
   non-minimum-phase zero, an integrator (3 seeds each), same success rule.
3. The chain on CHAIN rig data sets: the default fit, then the paper design, ``tune`` (and with
   --robust a robust ``tune`` over the fit's alternatives), each verified on eq. (3): stable, PM >=
   55 deg, settling within 15 % of the model's.  Once with the paper's chirp, once with
   ``eapopt experiment``'s PRBS over 0.05-100 Hz.

Single-threaded BLAS is recommended on a shared machine (the matrices are small; threads only
contend).  Timings are wall-clock of this run.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ident_study import armax_case, chain, other_case, rig_case, run_case  # noqa: E402


def _study(cases, title):
    print(f"\n== {title}")
    print(f"{'case':<18s} {'rel loss':>10s} {'nf fit':>8s} {'nf truth':>8s} {'ok':>3s} {'flag':>4s} {'time s':>7s}  selection")
    out = []
    for c in cases:
        o = run_case(c)
        out.append(o)
        sel = [x.start for x in o.result.candidates if x.selected][0]
        print(f"{c.data.name:<18s} {o.rel:>+10.2e} {o.nf:>8.3f} {o.nf0:>8.3f} {'yes' if o.success else 'NO':>3s} "
              f"{'yes' if o.flagged else '':>4s} {o.time_s:>7.2f}  {sel}", flush=True)
    return out


def _summary(outs, label):
    by = defaultdict(list)
    for o in outs:
        by[o.case.group].append(o)
    print(f"\n-- {label}")
    for g, os_ in by.items():
        ok = sum(o.success for o in os_)
        fl = sum(o.flagged for o in os_)
        ok_unflagged = sum(o.success for o in os_ if not o.flagged)
        print(f"{g:<22s} {ok:>3d}/{len(os_):<3d} = {100 * ok / len(os_):5.1f} % succeed; flagged (data cannot separate "
              f"the minima) {fl}; unflagged succeed {ok_unflagged}/{len(os_) - fl}")
    ok = sum(o.success for o in outs)
    print(f"{'all':<22s} {ok:>3d}/{len(outs):<3d} = {100 * ok / len(outs):5.1f} % succeed (target >= 90 %: "
          f"{'met' if ok >= 0.9 * len(outs) else 'MISSED'})")
    fails = [o for o in outs if not o.success]
    for o in fails:
        why = []
        if o.rel > 1e-4:
            why.append(f"loss {o.rel:+.2e} above the truth-started optimum")
        if o.nf < o.nf0 - 1:
            why.append(f"noise-free fit {o.nf:.3f} % vs {o.nf0:.3f} %")
        print(f"   {o.case.data.name}: {'; '.join(why)}{' (flagged)' if o.flagged else ''}")
    t = np.array([o.time_s for o in outs])
    print(f"   fit time: median {np.median(t):.3f} s, max {t.max():.3f} s")


def _chain(n, robust):
    print(f"\n== the chain on {n} rig data sets (verified on eq. (3): stable, PM >= 55 deg, settling within 15 %)")
    tally = defaultdict(lambda: [0, 0, 0])  # produced, ok, total
    for kind in ("chirp 0.01-1 Hz", "PRBS 0.05-100 Hz"):
        for seed in range(1, n + 1):
            r, checks = chain(rig_case(seed, broadband=kind.startswith("PRBS")).data, robust=robust)
            cells = []
            for c in checks:
                t = tally[(kind, c.what)]
                t[0] += c.produced
                t[1] += c.ok
                t[2] += 1
                cells.append(f"{c.what}: " + (f"PM {c.pm_deg:.1f}, settling {c.settling_model_s:.3f}/{c.settling_true_s:.3f} s"
                                              f" {'ok' if c.ok else 'FAILS'}" if c.produced and not c.reason else
                                              f"not produced ({c.reason[:70]})"))
                if c.warnings:
                    cells[-1] += f" [{len(c.warnings)} warning(s): cancels a pole outside the supported band]"
            print(f"{kind:<16s} seed {seed:>2d} ({len(r.alternatives)} alternatives): " + "; ".join(cells), flush=True)
    print()
    for (kind, what), (p, ok, tot) in tally.items():
        print(f"{kind:<16s} {what:<12s} produced {p}/{tot}, verified {ok}/{tot} (target >= 10: "
              f"{'met' if ok >= 10 else 'MISSED'})")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--other-seeds", type=int, default=3)
    ap.add_argument("--chain", type=int, default=10)
    ap.add_argument("--robust", action="store_true", help="also a robust tune over the fit's alternatives (slow)")
    ap.add_argument("--skip", nargs="*", default=(), choices=("study", "armax", "other", "chain"))
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    if "study" not in a.skip:
        outs = []
        if "armax" not in a.skip:
            outs += _study([armax_case(s, 1.5e-3) for s in range(a.seeds)], "paper plant, ARMAX noise 1.5e-3 mm")
            outs += _study([armax_case(s, 5e-3) for s in range(a.seeds)], "paper plant, ARMAX noise 5e-3 mm")
        outs += _study([rig_case(s) for s in range(1, a.seeds + 1)], "paper rig (output-error noise)")
        _summary(outs, "study set")
    if "other" not in a.skip:
        kinds = ("resonant", "delay2", "delay3", "nmp", "integrating")
        others = _study([other_case(k, s) for k in kinds for s in range(a.other_seeds)], "plants unlike the paper's")
        _summary(others, "plants unlike the paper's")
    if "chain" not in a.skip and a.chain:
        _chain(a.chain, a.robust)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
