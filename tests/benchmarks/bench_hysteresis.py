"""Benchmark: the Hammerstein (Prandtl-Ishlinskii + OE) fit against the linear OE pipeline.

Run:  python tests/benchmarks/bench_hysteresis.py [--seeds 0 1 2]

For each simulated strip of ``tests/hysteresis_strip.py`` (10-15 % hysteresis at thresholds of
its own, a bending mode, a creep mode; and the same strip after drift: lower gain, slower,
wider loops) it records 12,000 samples of the ``eapopt experiment --kind hysteresis`` input
and a validation record of other shapes and amplitudes (random levels joined by ramps, a sine),
both with seeded noise, and prints:

* the fit time (wall and CPU) of ``ea.fit(est, hysteresis="auto")`` (orders and plays chosen by BIC: the
  validation record is not seen) and its validation fit, against the targets (>= 98 %, <= 10 s);
* the validation fit of a fit started at the truth (the strip's own thresholds and weights;
  target: within 1 point of it) and of the truth itself (the noise ceiling);
* the linear OE(3, 3, 1) fit's validation fit;
* the rms error tracking a 0.2 Hz sine (after the first period, % of the amplitude) on the
  strip, of one PID (the pole-cancellation design on the linear fit, 60 deg) without and with
  the identified inverse hysteresis between it and the drive.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

import eapopt as ea
from eapopt.identification.hysteretic import _Problem
from eapopt.identification.solver import gauss_newton
from eapopt.identification.validation import nrmse_fit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hysteresis_strip import U_MAX, estimation_input, strip, validation_input  # noqa: E402

AMPLITUDE = 0.4  # of the tracked sine, in output units (about half the strip's range)


def truth_start_fit(s, est, val) -> float:
    """Validation fit of the fit started at the truth (its own thresholds, orders and parameters)."""
    m = s.model
    lin = m.linear
    prob = _Problem([est], m.operator.thresholds, len(lin.B), len(lin.F) - 1, lin.nk)
    p0 = prob.theta(np.asarray(lin.B), np.asarray(lin.F), np.asarray(m.operator.weights))
    lo, hi = prob.bounds()
    res = gauss_newton(prob.evaluate, p0, project=prob.project, lower=lo, upper=hi, max_iter=50)
    vys, _ = _Problem([val], prob.r, prob.nb, prob.nf, prob.nk).simulate_parts(res.p)
    return nrmse_fit(val.y, vys[0])


def tracking(s, pid, comp) -> float:
    sim = ea.simulate(s.model, pid, ea.sine(AMPLITUDE, 0.2, 15.0), compensator=comp)
    return ea.tracking_rms(sim.t, sim.r, sim.y, 1 / 0.2) / AMPLITUDE * 100


def one(seed: int, drifted: bool) -> dict:
    s = strip(seed, drifted)
    est = s.record(estimation_input(), 10 + seed, "est")
    val = s.record(validation_input(20 + seed), 30 + seed, "val")
    t0, c0 = time.perf_counter(), time.process_time()
    hf = ea.fit(est, hysteresis="auto")
    t_fit, c_fit = time.perf_counter() - t0, time.process_time() - c0
    vf = nrmse_fit(val.y, hf.model.simulate(val.u))
    lf = ea.fit(est, structure="oe", orders=(3, 3, 1), validation=val)
    pid = ea.design_paper(lf.model, pm_deg=60).design.replace(u_min=-U_MAX, u_max=U_MAX)
    return {"strip": f"{seed}{'d' if drifted else ''}", "n": est.n, "time_s": t_fit, "cpu_s": c_fit, "val_fit": vf,
            "truth_start": truth_start_fit(s, est, val), "ceiling": nrmse_fit(val.y, s.model.simulate(val.u)),
            "linear": lf.validation_fit, "ratio": hf.hysteresis.ratio, "ratio_std": hf.hysteresis.ratio_std,
            "true_ratio": s.model.hysteresis_ratio(), "plays": hf.hysteresis.n_plays,
            "orders": tuple(hf.orders.values()), "rms_lin": tracking(s, pid, None),
            "rms_comp": tracking(s, pid, hf.model.operator)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args(argv)
    rows = [one(seed, drifted) for seed in args.seeds for drifted in (False, True)]
    print(f"load average {' '.join(f'{a:.2f}' for a in os.getloadavg())}")
    print(f"{'strip':>6} {'N':>6} {'fit s':>6} {'CPU s':>6} {'val %':>7} {'truth-start %':>13} {'ceiling %':>9} "
          f"{'linear %':>8} {'ratio %':>13} {'true %':>6} {'plays':>5} {'orders':>10} {'rms lin %':>9} "
          f"{'rms comp %':>10}")
    for r in rows:
        print(f"{r['strip']:>6} {r['n']:>6} {r['time_s']:6.2f} {r['cpu_s']:6.2f} {r['val_fit']:7.2f} {r['truth_start']:13.2f} "
              f"{r['ceiling']:9.2f} {r['linear']:8.2f} {100 * r['ratio']:6.2f} +- {100 * r['ratio_std']:4.2f} "
              f"{100 * r['true_ratio']:6.2f} {r['plays']:5d} {str(r['orders']):>10} {r['rms_lin']:9.2f} "
              f"{r['rms_comp']:10.2f}")
    fit_ok = all(r["val_fit"] >= 98.0 for r in rows)
    near = all(r["val_fit"] >= r["truth_start"] - 1.0 for r in rows)
    fast = all(r["time_s"] <= 10.0 for r in rows)
    print(f"validation fit >= 98 %: {'met' if fit_ok else 'NOT met'}; within 1 point of the truth-started fit: "
          f"{'met' if near else 'NOT met'}; fit <= 10 s on 12,000 samples: {'met' if fast else 'NOT met'} "
          f"(slowest {max(r['time_s'] for r in rows):.2f} s wall, {max(r['cpu_s'] for r in rows):.2f} s CPU)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
