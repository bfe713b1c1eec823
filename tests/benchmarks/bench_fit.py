"""Benchmark: eapopt.fit (CasADi Gauss-Newton PEM) vs a scipy least_squares PEM.

Run:  OPENBLAS_NUM_THREADS=1 python tests/benchmarks/bench_fit.py [--sippy]

Same data, same ARX start, ARMAX 3-3-3-0 on the paper's chirp experiment (7,500
samples, the embedded data set when present) and on 50,000 / 200,000-sample records
of the same plant.  Prints times (cold = first call in the process, including the
CasADi construction/JIT; warm = cached functions), the ratio to scipy, the losses
and the validation fits, and whether each target is met (one start no slower
than scipy from the same start; the default fit, global search included, <= 0.3 s warm
at 7,500 samples).  Single-threaded BLAS is recommended on a shared machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import scipy.signal as ss

import eapopt as ea
from eapopt.errors import DataError
from eapopt.identification import arx_ls, default_data_path, fit, nrmse_fit
from eapopt.study import paper_model

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from scipy_pem import scipy_armax_pem  # noqa: E402

NA, NB, NC, NK = 3, 3, 3, 0


def record(n, seed, f1=1.0):
    m = paper_model()
    t = np.arange(n) * 0.004
    T = min(n * 0.004, 30.0)
    u = 7 * ss.chirp(np.mod(t, T), 0.01, T, f1)
    u = np.round(u / (20 / 2**16)) * (20 / 2**16)
    y = m.simulate(u) + 0.01 * np.random.default_rng(seed).standard_normal(n)
    return ea.IOData(t=t, u=u, y=np.round(y / 0.005) * 0.005, name=f"chirp{n}")


def scipy_pem(d, **tol):
    th0 = np.r_[arx_ls([d], NA, NB, NK), np.zeros(NC)]
    th, loss = scipy_armax_pem(d.y, d.u, th0, NA, NB, NC, NK, **tol)
    return ea.PolynomialModel("armax", d.Ts, A=np.r_[1, th[:NA]], B=th[NA:NA + NB], C=np.r_[1, th[NA + NB:]],
                              nk=NK), loss


CPU = {}  # the best CPU time of the last best_of(f) calls, by function name


def best_of(f, k=3, label=None):
    """(best wall time, result); the best CPU time (process_time) is kept in CPU[label] (a shared machine's
    load inflates the wall time of both programs alike, not always by the same factor)."""
    ts, cs, out = [], [], None
    for _ in range(k):
        t0, c0 = time.perf_counter(), time.process_time()
        out = f()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    if label:
        CPU[label] = min(cs)
    return min(ts), out


def _time_to_reach(d):
    """(eapopt's time to reach the loss scipy's default run ends at, scipy's time), same ARX start, warm."""
    from eapopt.identification.orders import parse_orders
    from eapopt.identification.pem_problem import PEMProblem

    ts, (_, ls) = best_of(lambda: scipy_pem(d))
    prob = PEMProblem("armax", parse_orders("armax", (NA, NB, NC, NK)), [d], "zero")
    th0 = np.r_[arx_ls([d], NA, NB, NK), np.zeros(NC)]
    prob.solve(th0, 200)
    best = np.inf
    for _ in range(3):
        t0, hit = time.perf_counter(), [np.inf]
        orig = prob.linearize  # what the solver evaluates (whole Jacobians, or chunked on long records)

        def ev(p, factor=False, orig=orig, t0=t0, hit=hit):
            e, J = orig(p, factor)
            if not np.isfinite(hit[0]) and float(e @ e) / e.size <= ls:
                hit[0] = time.perf_counter() - t0
            return e, J

        prob.linearize = ev
        prob.solve(th0, 200)
        prob.linearize = orig
        best = min(best, hit[0])
    return best, ts


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sippy", action="store_true", help="also time SIPPY's ARMAX if installed")
    ap.add_argument("--sizes", nargs="+", type=int, default=[7500, 50000, 200000])
    a = ap.parse_args(argv)
    try:
        est = ea.load_data(default_data_path("eap_chirp.csv"))
        val = [ea.load_data(default_data_path("eap_chirp_val.csv")), ea.load_data(default_data_path("eap_step_val.csv"))]
    except DataError:
        est, val = record(7500, 1), [record(7500, 2), record(7500, 3)]
    truth = paper_model()
    print(f"ARMAX {NA}-{NB}-{NC}-{NK}, ARX start, one start (like the scipy PEM); times are best of 3")
    print(f"{'N':>7s} {'scipy s':>8s} {'eapopt cold':>11s} {'warm s':>7s} {'ratio':>6s} {'loss scipy':>13s} "
          f"{'loss eapopt':>13s} {'rel diff':>9s} {'val scipy':>9s} {'val eapopt':>10s}")
    rows = []
    for n in a.sizes:
        d = est if n == est.n else record(n, 10 + n)
        vv = val if n == est.n else [record(7500, 2)]
        t0 = time.perf_counter()
        fit(d, "armax", (NA, NB, NC, NK), starts=("arx",), n_random=0, diagnostics=False)  # builds the functions
        cold = time.perf_counter() - t0
        ts, (ms, ls) = best_of(lambda d=d: scipy_pem(d), label="scipy")
        te, r = best_of(lambda d=d: fit(d, "armax", (NA, NB, NC, NK), starts=("arx",), n_random=0, diagnostics=False),
                        label="eapopt")
        vs = np.mean([nrmse_fit(truth.simulate(v.u), ms.simulate(v.u)) for v in vv])
        ve = np.mean([nrmse_fit(truth.simulate(v.u), r.model.simulate(v.u)) for v in vv])
        rel = (r.loss - ls) / ls
        rows.append((n, ts, te, rel, CPU["scipy"], CPU["eapopt"]))
        print(f"{n:>7d} {ts:>8.4f} {cold:>11.3f} {te:>7.4f} {te / ts:>6.2f} {ls:>13.9g} {r.loss:>13.9g} "
              f"{rel:>9.1e} {vs:>9.3f} {ve:>10.3f}   cpu {CPU['scipy']:.4f}/{CPU['eapopt']:.4f} s")
    print("(val = noise-free validation simulation fit %, mean over the validation records)")
    n0 = rows[0]
    print()
    print(f"target loss <= scipy (1e-6 rel): {'met' if all(r[3] <= 1e-6 for r in rows) else 'MISSED'}")
    print(f"target one start no slower than scipy from the same start (warm, {n0[0]:,} samples): "
          f"{'met' if n0[2] <= n0[1] else 'MISSED'} (wall ratio {n0[2] / n0[1]:.2f}, CPU ratio {n0[5] / n0[4]:.2f})")
    if len(rows) > 1:
        print("  longer records (not a target): "
              + ", ".join(f"{r[0]:,} samples wall ratio {r[2] / r[1]:.2f} CPU {r[5] / r[4]:.2f}" for r in rows[1:])
              + " (eapopt runs to ftol 1e-11, scipy's defaults stop at 1e-8)")
    print(f"one start at 7,500 samples warm: {n0[2]:.4f} s")
    # scipy's defaults (ftol 1e-8) stop it before the minimum on this long curved valley; to the same depth:
    d0 = est if est.n == rows[0][0] else record(rows[0][0], 10 + rows[0][0])
    tt, (_, lt) = best_of(lambda: scipy_pem(d0, xtol=1e-12, ftol=1e-12, gtol=1e-12), label="tight")
    print(f"scipy run to convergence (tolerances 1e-12) at {rows[0][0]} samples: {tt:.4f} s (CPU {CPU['tight']:.4f}), "
          f"loss {lt:.9g}: eapopt's one start takes {n0[2] / tt:.2f} of it")
    t_reach, t_sc = _time_to_reach(d0)
    print(f"eapopt reaches the loss scipy's defaults stop at in {t_reach:.4f} s (scipy {t_sc:.4f} s): "
          f"ratio {t_reach / t_sc:.2f}")
    if len(rows) > 1:
        per = [r[2] / r[0] * 1e6 for r in rows]
        print("time per sample (us): " + ", ".join(f"{p:.2f}" for p in per) + " (linear growth: roughly constant)")
    # the full default fit (global search: every start, random restarts, the choice among minima, diagnostics)
    fit(est, "armax", (NA, NB, NC, NK))
    tf, rf = best_of(lambda: fit(est, "armax", (NA, NB, NC, NK)), 3, label="default")
    tv, rv = best_of(lambda: fit(est, "armax", (NA, NB, NC, NK), validation=val), 2)
    print()
    print(f"default fit ({len(rf.candidates)} starts, the choice among minima, diagnostics, FRF): {tf:.3f} s warm, "
          f"(CPU {CPU['default']:.3f} s), loss {rf.loss:.9g}, selected {[c.start for c in rf.candidates if c.selected][0]}; "
          f"target <= 0.3 s: {'met' if tf <= 0.3 else 'MISSED'}")
    print(f"  with the two validation records: {tv:.3f} s, val fit {rv.validation_fit:.3f} %; {rv.agreement}")
    if a.sippy:
        try:
            from sippy import system_identification as sid  # type: ignore
        except ImportError:
            print("SIPPY not installed: skipped")
        else:
            t0 = time.perf_counter()
            sid(est.y, est.u, "ARMAX", ARMAX_orders=[NA, NB, NC, NK], ARMAX_mod="ILLS")
            print(f"SIPPY ARMAX ILLS: {time.perf_counter() - t0:.3f} s")


if __name__ == "__main__":
    main()
