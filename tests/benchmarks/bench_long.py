"""Benchmark: long records, OE(2,2,1) at 10^4, 10^5 and 10^6 samples, in time and memory per sample.

Run:  OPENBLAS_NUM_THREADS=1 python tests/benchmarks/bench_long.py [--sizes 10000 100000 1000000]

For each size a CSV record of a second-order plant with white output noise is written, then
each measurement runs in a process of its own (its peak RSS from ``os.wait4``):

* ``eapopt fit FILE --structure oe --orders 2 2 1 --quiet``: the whole command (start-up, CSV,
  multistart, statistics, diagnostics), target < 4 s and < 300 MB at 10^6 samples;
* one Gauss-Newton start of eapopt's PEM from the ARX start, and the baseline measured beside it:
  scipy ``least_squares(method="lm")`` on the same residuals from the same start
  (``tests/scipy_pem.py``, ``lfilter`` and the analytic Jacobian);
* the CSV load alone (``ea.load_data``) and the default ``ea.fit`` of the loaded record (the API:
  every start, the statistics and the diagnostics).

Printed: wall s, s per sample, CPU s (user + system of the whole CLI process, process time of the
timed section otherwise: the figure to read on a loaded machine, with the load average printed first), peak RSS (MB) and bytes per sample above an
idle interpreter with the same imports, and the losses (the two starts must agree).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _record(path: Path, n: int, seed: int = 1) -> None:
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    y = lfilter([0.0, 0.5, 0.3], [1.0, -1.5, 0.7], u) + 0.1 * rng.standard_normal(n)
    np.savetxt(path, np.c_[np.arange(n) * 1e-3, u, y], delimiter=",", header="t,u,y", comments="", fmt="%.10g")


def _child(kind: str, path: str) -> dict:
    """One measurement inside the child process."""
    import eapopt as ea

    if kind == "idle":
        from eapopt.identification import fit  # noqa: F401 - the imports of the others

        return {}
    t0, c0 = time.perf_counter(), time.process_time()
    data = ea.load_data(path)
    if kind == "load":
        return {"time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    from eapopt.identification import arx_ls
    from eapopt.identification.orders import parse_orders
    from eapopt.identification.pem_problem import PEMProblem

    if kind == "fit":
        from eapopt.identification import fit

        t0, c0 = time.perf_counter(), time.process_time()
        r = fit(data, "oe", (2, 2, 1))
        return {"time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "loss": r.loss}
    ab = arx_ls([data], 2, 2, 1)
    th0 = np.r_[ab[2:], ab[:2]]  # (b0, b1, f1, f2): F = the ARX A
    if kind == "scipy":
        sys.path.insert(0, str(HERE.parent))
        from scipy_pem import scipy_oe_pem

        t0, c0 = time.perf_counter(), time.process_time()
        _, loss = scipy_oe_pem(data.y, data.u, th0, 2, 2, 1)
        return {"time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "loss": loss}
    prob = PEMProblem("oe", parse_orders("oe", (2, 2, 1)), [data], "zero")
    prob.solve(th0, 1)  # the predictor built (and loaded from the cache) outside the timing
    t0, c0 = time.perf_counter(), time.process_time()
    r = prob.solve(th0, 200)
    return {"time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "loss": r.sse / data.n}


def _measure(cmd: list[str], env: dict) -> tuple[float, float, str, float]:
    """(wall s, the child's own peak RSS in MB, stdout, its CPU s) of one process (``os.wait4`` reaps it)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out = p.stdout.read().decode()
    err = p.stderr.read().decode()
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {err.strip()[-400:]}")
    return wall, ru.ru_maxrss / 1024, out, ru.ru_utime + ru.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--child", nargs=2, metavar=("KIND", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(*args.child)))
        return 0
    work = Path(tempfile.mkdtemp(prefix="eapopt-bench-long-"))
    env = dict(os.environ, EAPOPT_CACHE_DIR=str(work / "cache"), MPLBACKEND="Agg")
    me = [sys.executable, str(Path(__file__).resolve()), "--child"]
    eapopt = shutil.which("eapopt", path=str(Path(sys.executable).parent))
    cli = [eapopt] if eapopt else [sys.executable, "-m", "eapopt.cli"]
    try:
        _measure(me + ["idle", "-"], env)
        _, idle_mb, _, _ = _measure(me + ["idle", "-"], env)
        print(f"load average {' '.join(f'{a:.2f}' for a in os.getloadavg())}; idle interpreter with "
              f"eapopt.identification imported: {idle_mb:.0f} MB peak RSS")
        print(f"{'N':>9s}  {'measurement':<28s} {'s':>8s} {'us/sample':>10s} {'CPU s':>7s} {'peak MB':>8s} "
              f"{'B/sample':>9s}  loss")
        for n in args.sizes:
            path = work / f"oe_{n}.csv"
            _record(path, n)
            _measure(cli + ["fit", str(path), "--structure", "oe", "--orders", "2", "2", "1", "--quiet"], env)  # compile
            rows = []
            wall, mb, out, cpu = _measure(cli + ["fit", str(path), "--structure", "oe", "--orders", "2", "2", "1",
                                                 "--quiet"], env)
            rows.append(("eapopt fit (CLI, whole)", wall, mb, out.strip().split("loss ")[-1].split(",")[0], cpu))
            for kind, label in (("load", "CSV load (ea.load_data)"), ("fit", "ea.fit, default (API)"),
                                ("one", "one start, eapopt GN"),
                                ("scipy", "one start, scipy LM (baseline)")):
                _, mb, out, _ = _measure(me + [kind, str(path)], env)
                res = json.loads(out)
                rows.append((label, res["time_s"], mb, f"{res['loss']:.9g}" if "loss" in res else "", res["cpu_s"]))
            for label, s, mb, loss, cpu in rows:
                print(f"{n:>9d}  {label:<28s} {s:8.3f} {1e6 * s / n:10.3f} {cpu:7.3f} {mb:8.0f} "
                      f"{1e6 * (mb - idle_mb) / n * 1.048576:9.1f}  {loss}")
            api, one, sp = rows[2][1], rows[3][1], rows[4][1]
            print(f"{n:>9d}  one start eapopt / scipy: {one / sp:.2f}x;  default fit / one start: {api / one:.1f}x "
                  f"(API), {rows[0][1] / one:.1f}x (CLI)")
        big = max(args.sizes)
        print(f"target at {big}: the CLI fit < 4 s and < 300 MB peak (see the rows above)")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
