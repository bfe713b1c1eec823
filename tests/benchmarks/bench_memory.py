"""Benchmark: the memory estimates that refuse too-big work, against the memory the work really takes.

Run:  python tests/benchmarks/bench_memory.py [--quick]

For ``simulate``, ``experiment``, ``fit`` and ``tradeoff`` at a few sizes, each in a fresh
subprocess, this measures the peak memory the work itself adds (tracemalloc's peak of Python and
numpy allocations, and the growth of the resident set, ``ru_maxrss``, which also sees CasADi's C++
heap) and prints it beside the estimate eapopt checks before starting
(:mod:`eapopt._util.memory_budget`): the ratio estimate/measured must stay within
:data:`FACTOR_LOW` .. :data:`FACTOR_HIGH` for the per-sample (per-point) part, the part that grows
with the request.  The fixed part of a run (the interpreter, the imports, CasADi's compiled
functions) does not grow with the request and is not what the estimates bound.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

#: The estimate may be this much below the measured growth (never less: the check refuses too late) ...
FACTOR_LOW = 1.0
#: ... and at most this much above it (more would refuse work the machine can do).
FACTOR_HIGH = 8.0
#: A trade-off's estimate counts each point's task with its own copy of the sampled scenarios, as a
#: process pool or dask holds them; a serial run shares one copy, so it measures ~9x less per point.
FACTOR_HIGH_TRADEOFF = 16.0

_MEASURE = r'''
import resource, sys, tracemalloc
kind, n, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3]
import numpy as np
import eapopt as ea
def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
if kind == "simulate":
    from eapopt.study import paper_design
    m, d = ea.paper_model(), paper_design().pid
    ea.simulate(m, d, ea.step(0.8, duration=1.0))
    job = lambda: ea.simulate(m, d, ea.step(0.8, duration=n * m.Ts))
elif kind == "experiment":
    from eapopt.identification.experiment import design_experiment
    design_experiment((0.5, 10.0), 1.0, 10.0, 0.004, "multisine")
    job = lambda: design_experiment((0.5, 10.0), 1.0, n * 0.004, 0.004, "multisine")
elif kind == "fit":
    m = ea.paper_model()
    rng = np.random.default_rng(1)
    u = rng.choice([-7.0, 7.0], size=n).repeat(1)
    y = m.simulate(u, rng.normal(0, 1e-3, n))
    t = np.arange(n) * m.Ts
    data = ea.IOData(t, u, y)
    small = ea.IOData(t[:2000], u[:2000], y[:2000])
    ea.fit(small, structure="armax", orders=(3, 3, 3, 0), n_random=0)
    job = lambda: ea.fit(data, structure="armax", orders=(3, 3, 3, 0), n_random=0)
elif kind == "tradeoff":
    from eapopt.sweeps.tradeoff_curve import tradeoff
    prob = ea.load_problem("paper")
    job = lambda: tradeoff(prob, f"ms=1.3:1.8:{n}", with_limit=False, tune_options={"n_sobol": 16, "n_random": 0})
if mode == "traced":
    tracemalloc.start()
    job()
    print(tracemalloc.get_traced_memory()[1])
else:
    r0 = rss()
    job()
    print(max(0, rss() - r0))
'''


def measure(kind: str, n: int) -> dict:
    """The peak memory (bytes) the work of ``kind`` at size ``n`` adds, measured in fresh processes: the
    tracemalloc peak (``traced``) and, in another process without tracemalloc's own bookkeeping, the
    growth of the resident set (``rss``)."""
    got = {}
    for mode in ("traced", "rss"):
        out = subprocess.run([sys.executable, "-c", _MEASURE, kind, str(n), mode], capture_output=True, text=True,
                             timeout=900, check=True)
        got[mode] = int(out.stdout.strip().splitlines()[-1])
    return got


def estimate(kind: str, n: int) -> float:
    """The memory eapopt's up-front check assumes for the work of ``kind`` at size ``n`` (bytes)."""
    from eapopt._util.memory_budget import BYTES_PER_SAMPLE

    if kind in ("simulate", "experiment"):
        return BYTES_PER_SAMPLE * n
    if kind == "fit":
        from eapopt.identification.request import fit_memory_bytes

        return fit_memory_bytes(n, 10)  # ARMAX 3-3-3-0: 10 parameters
    if kind == "tradeoff":
        import eapopt as ea
        from eapopt.sweeps.tradeoff_curve import _point_bytes

        return _point_bytes(ea.load_problem("paper")) * n
    raise ValueError(kind)


SIZES = {"simulate": (25_000, 100_000, 400_000), "experiment": (25_000, 100_000, 400_000),
         "fit": (10_000, 40_000, 160_000), "tradeoff": (2, 4, 8)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the two smallest sizes, no trade-off")
    args = ap.parse_args()
    ok = True
    print(f"{'work':<11} {'size':>8} {'estimate':>12} {'traced':>12} {'rss growth':>12}   marginal est/measured")
    for kind, sizes in SIZES.items():
        if args.quick:
            if kind == "tradeoff":
                continue
            sizes = sizes[:2]
        prev = None
        high = FACTOR_HIGH_TRADEOFF if kind == "tradeoff" else FACTOR_HIGH
        for n in sizes:
            m = measure(kind, n)
            est = estimate(kind, n)
            used = m["traced"] if kind == "tradeoff" else max(m["traced"], m["rss"])  # rss: the pool's reuse hides a point
            line = f"{kind:<11} {n:>8} {est / 2**20:>10.2f}Mi {m['traced'] / 2**20:>10.2f}Mi {m['rss'] / 2**20:>10.2f}Mi"
            if prev is not None:
                d_est = est - prev[1]
                d_used = max(1.0, used - prev[2])
                ratio = d_est / d_used
                good = FACTOR_LOW <= ratio <= high
                ok &= good
                line += f"   {ratio:6.2f} {'ok' if good else 'OUT OF RANGE'}"
            print(line)
            if prev is None:
                prev = (n, est, used)  # marginals from the smallest size: the fixed part cancels
    print(f"stated factor: {FACTOR_LOW:g} <= estimate/measured <= {FACTOR_HIGH:g} per sample "
          f"({FACTOR_HIGH_TRADEOFF:g} per trade-off point), from the smallest size")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
