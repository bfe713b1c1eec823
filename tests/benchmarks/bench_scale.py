"""Benchmark of the sweeps on the executor: scaling, speed-up, dask overhead, memory.

Run:  python tests/benchmarks/bench_scale.py [--quick] [--no-dask]

1. Cost per task from 8 to 256 tasks (2 local workers, and the dask cluster): wall time / tasks,
   with the workers started before the clock (a linear sweep keeps it constant).
2. A 32-point trade-off (problems/paper-robust.toml, --vary noise-gain=8:40:32, each point a full
   verified tune of about 1-2 s), every backend giving the same points:
   2a. with no dask cluster running: serial vs 2 local processes (target >= 1.7x), two runs each,
       interleaved (serial, local, local, serial), medians compared;
   2b. with a dask cluster up: dask vs 2 local processes (target <= 10 % overhead), three runs
       each, interleaved (local, dask, dask, local, local, dask), medians compared.
   A single run moves by +-10 % on this shared 2-core machine: hence the interleaved medians.
3. Peak resident memory per worker, and a 10^4-draw Monte-Carlo verification (target < 500 MB
   per worker).
The dask cluster is a real one: `dask scheduler --port 0` and two `dask worker --nworkers 1
--nthreads 1` subprocesses (tests/dask_cluster.py).  The machine has 2 cores, shared: the
numbers move with the load (printed).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: dask_cluster


def _case(folder: Path):
    """A model fitted from the shipped chirp record (with its covariance) and a
    design tuned on it (the same case as tests/test_sweeps_verify.py)."""

    import eapopt as ea

    d = ea.load_data(ea.default_data_path("eap_chirp.csv"))  # the whole record: its first 10 s excite too little
    res = ea.fit(d, "armax", (3, 3, 3, 0))
    ea.save_model(res.model, folder / "m.json", extra=res.model_json_extra())
    tuned = ea.tune(ea.load_problem(ea.default_problem_path("paper")), model=res.model)
    ea.save_design(tuned.design, folder / "d.json")
    return folder / "d.json", folder / "m.json"


def _per_task(ex, design, model, sizes, draws_per_task) -> list[tuple[int, float]]:
    from eapopt.sweeps.montecarlo import monte_carlo

    monte_carlo(design, model, draws=4, chunk=2, executor=ex)  # the workers are up and warm
    out = []
    for n in sizes:
        t0 = time.perf_counter()
        monte_carlo(design, model, draws=n * draws_per_task, chunk=draws_per_task, executor=ex)
        out.append((n, (time.perf_counter() - t0) / n))
    return out


def _same(a, b) -> bool:
    from eapopt._util.files import json_safe

    def key(r):
        return json_safe([(p.value, p.status, p.objective_value, dict(p.gains)) for p in r.points])

    return key(a) == key(b)


def _interleaved(backends: dict, rounds: int, run) -> dict[str, list[float]]:
    """Wall times of ``run(name, executor)`` per backend, in the order A B B A A B ...: the
    backends see the same drift of a shared machine."""
    times: dict[str, list[float]] = {name: [] for name in backends}
    names = list(backends)
    for r in range(rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            t0 = time.perf_counter()
            run(name, backends[name])
            times[name].append(time.perf_counter() - t0)
            print(f"  run: {name:6s} {times[name][-1]:.1f} s", flush=True)
    return times


def main(argv=None) -> int:
    import eapopt as ea
    from eapopt._util.executor import make_executor
    from eapopt.sweeps import tradeoff
    from eapopt.sweeps.montecarlo import monte_carlo

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="8-point trade-off, 8..64 tasks, 10^3 draws, one round")
    ap.add_argument("--no-dask", action="store_true", help="skip the dask cluster")
    ap.add_argument("--no-mc", action="store_true", help="skip the 10^4-draw verification (part 3)")
    args = ap.parse_args(argv)
    sizes = (8, 32) if args.quick else (8, 32, 128, 256)
    n_points = 8 if args.quick else 32
    n_draws = 1000 if args.quick else 10_000
    rounds = 1 if args.quick else 3
    from dask_cluster import dask_available, local_dask_cluster

    use_dask = not args.no_dask and dask_available()
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        design, model = _case(Path(tmp))
        prob = ea.load_problem(ea.default_problem_path("paper-robust"))
        vary = f"noise-gain=8:40:{n_points}"
        results = {}

        def sweep(name, ex):
            results[name] = tradeoff(prob, vary, with_limit=False, executor=ex)

        print("\n1. cost per task (Monte-Carlo chunks of 5 draws; workers started before the clock)")
        with make_executor(2) as ex:
            local = _per_task(ex, design, model, sizes, 5)
        print("  2 local processes (s/task): " + ", ".join(f"{n} tasks {t:.4f}" for n, t in local))
        spread = max(t for _, t in local) / min(t for _, t in local)
        print(f"  largest/smallest per-task time {spread:.2f} (1 = perfectly linear)")

        print(f"\n2a. {n_points}-point trade-off of paper-robust ({vary}), each point a full verified tune: "
              "serial vs 2 local processes (no dask cluster running)")
        t0 = time.perf_counter()
        with make_executor(2) as ex:
            tradeoff(prob, "noise-gain=8,9", with_limit=False, executor=ex)  # starts the pool
            t_start = time.perf_counter() - t0
            runs = _interleaved({"serial": None, "local": ex}, max(1, rounds - 1), sweep)
        serial, par = results["serial"], results["local"]
        t_serial, t_par = statistics.median(runs["serial"]), statistics.median(runs["local"])
        per_point = sorted(p.time_s for p in serial.points)
        print(f"  serial (median of {len(runs['serial'])}): {t_serial:.1f} s (median point "
              f"{per_point[len(per_point) // 2]:.2f} s, shortest {per_point[0]:.2f} s)")
        print(f"  2 local processes (median of {len(runs['local'])}): {t_par:.1f} s -> speed-up "
              f"{t_serial / t_par:.2f}x (target >= 1.7x); counting the pool's start-up ({t_start:.1f} s with its "
              f"first 2 points) {t_serial / (t_par + t_start):.2f}x; same points: {_same(par, serial)}")
        print(f"  peak memory per worker (MB): {', '.join(f'{v:.0f}' for v in par.worker_rss_mb.values())}")

        if use_dask:
            with local_dask_cluster(2) as addr, make_executor(2) as lp, make_executor(scheduler=addr) as dk:
                print("\n1b. cost per task on the dask cluster (s/task): ", end="")
                dask_rows = _per_task(dk, design, model, sizes, 5)
                print(", ".join(f"{n} tasks {t:.4f}" for n, t in dask_rows))
                print(f"\n2b. the same trade-off: dask (2 `dask worker` defaults) vs 2 local processes, "
                      f"{rounds} runs each, interleaved, the cluster up throughout")
                for ex in (lp, dk):  # both warm: the workers import eapopt and build their first problem
                    tradeoff(prob, "noise-gain=8,9", with_limit=False, executor=ex)
                runs = _interleaved({"local": lp, "dask": dk}, rounds, sweep)
            t_loc, t_dask = statistics.median(runs["local"]), statistics.median(runs["dask"])
            dkr = results["dask"]
            print(f"  local (median of {len(runs['local'])}): {t_loc:.1f} s; dask (median of {len(runs['dask'])}): "
                  f"{t_dask:.1f} s -> overhead over local processes {100 * (t_dask / t_loc - 1):+.1f} % "
                  f"(target <= 10 %); same points: {_same(dkr, serial)}")
            print(f"  peak memory per dask worker (MB): {', '.join(f'{v:.0f}' for v in dkr.worker_rss_mb.values())}")

        if not args.no_mc:
            print(f"\n3. Monte-Carlo verification, {n_draws} draws (2 local processes, chunks of 250)")
            t0 = time.perf_counter()
            with make_executor(2) as ex:
                mc = monte_carlo(design, model, draws=n_draws, problem=ea.default_problem_path("paper"), executor=ex)
            print(f"  {time.perf_counter() - t0:.1f} s; " + mc.rows[0].source + f": stable {100 * mc.rows[0].fraction_stable:.2f} %")
            peak = max(mc.worker_rss_mb.values())
            print(f"  peak memory per worker (MB): {', '.join(f'{v:.0f}' for v in mc.worker_rss_mb.values())} "
                  f"-> max {peak:.0f} MB (target < 500 MB)")
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
