"""Benchmark: how fast the command line starts, and what the on-disk CasADi cache saves.

Run:  python tests/benchmarks/bench_cli.py [--runs N]

Prints wall times (min / median / max over N runs, each a new process) of

* ``eapopt --help`` (target < 0.3 s) and ``eapopt fit --help`` (target < 0.5 s): the
  subcommands import the library inside ``run()``, and ``import eapopt`` is lazy (PEP 562);
* ``eapopt fit --quiet`` cold (an empty cache folder: the PEM predictors are compiled to C)
  and warm (the same cache folder: the compiled libraries are loaded, nothing is compiled),
  target <= 0.6 s warm;
* the baselines, measured in the same run: the bare interpreter (``python -c pass``), the
  interpreter with the imports a fit cannot do without (numpy and casadi; a fit on a record of
  usual length imports no scipy), and the same fit inside one process (``main(["fit", "--quiet"])``
  timed after the imports and one warm-up call: the work alone).

The first line says whether Python may cache bytecode: with ``PYTHONDONTWRITEBYTECODE`` set,
every process compiles eapopt's modules from source (about 0.1 s of a fit's start), which an
installed package does not.

Each row gives the wall time and the CPU time (user + system) of the process: on a loaded
machine the wall time grows with the load, the CPU time much less.

Each run gets ``EAPOPT_CACHE_DIR`` pointing at a temporary folder of this benchmark; the
user's own cache is not touched.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _exe() -> list[str]:
    found = shutil.which("eapopt", path=str(Path(sys.executable).parent))
    return [found] if found else [sys.executable, "-m", "eapopt.cli"]


CPU: list[float] = []  # the CPU time of each _time call, in order

_IN_PROCESS = ("import time, io, contextlib; from eapopt.cli import main\n"
               "with contextlib.redirect_stdout(io.StringIO()): main(['fit', '--quiet'])\n"
               "t0 = time.perf_counter(); c0 = time.process_time()\n"
               "with contextlib.redirect_stdout(io.StringIO()): main(['fit', '--quiet'])\n"
               "print(time.perf_counter() - t0, time.process_time() - c0)")


def _time(cmd: list[str], env: dict, cwd: str) -> float:
    t0 = time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(cmd, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr.strip()[-300:]}")
    return dt


def _row(label: str, times: list[float], target: float | None = None, cpu: list[float] | None = None) -> str:
    lo, med, hi = min(times), statistics.median(times), max(times)
    cpu = CPU[-len(times):] if cpu is None else cpu
    verdict = "" if target is None else (f"  target <= {target:g} s: {'met' if med <= target else 'MISSED'}")
    return f"{label:<34s} {lo:7.3f} {med:7.3f} {hi:7.3f} {statistics.median(cpu):7.3f}{verdict}"


def _in_process(env: dict, cwd: str, runs: int) -> tuple[list[float], list[float]]:
    """(wall, CPU) of the fit inside one warm process, one process per run."""
    walls, cpus = [], []
    for _ in range(runs):
        r = subprocess.run([sys.executable, "-c", _IN_PROCESS], env=env, cwd=cwd, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"in-process fit failed: {r.stderr.strip()[-300:]}")
        w, c = (float(v) for v in r.stdout.split()[-2:])
        walls.append(w)
        cpus.append(c)
    return walls, cpus


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="runs of each measurement (default 5)")
    args = ap.parse_args(argv)
    exe = _exe()
    work = tempfile.mkdtemp(prefix="eapopt-bench-cli-")
    try:
        env = dict(os.environ, MPLBACKEND="Agg")
        print("bytecode cache: " + ("off (PYTHONDONTWRITEBYTECODE is set: modules compiled from source each run)"
                                    if env.get("PYTHONDONTWRITEBYTECODE") else "on"))
        print(f"{'wall time (s), new process each run':<34s} {'min':>7s} {'median':>7s} {'max':>7s} {'CPU med':>7s}")
        env["EAPOPT_CACHE_DIR"] = os.path.join(work, "cache-help")
        py = [sys.executable, "-c"]
        print(_row("baseline: python -c pass", [_time(py + ["pass"], env, work) for _ in range(args.runs)]))
        need = "import numpy, casadi"
        print(_row("baseline: the fit's imports", [_time(py + [need], env, work) for _ in range(args.runs)]))
        print(_row("eapopt --help", [_time(exe + ["--help"], env, work) for _ in range(args.runs)], 0.3))
        print(_row("eapopt fit --help", [_time(exe + ["fit", "--help"], env, work) for _ in range(args.runs)], 0.5))
        cold, warm = [], []
        for i in range(args.runs):
            env["EAPOPT_CACHE_DIR"] = os.path.join(work, f"cache-{i}")  # empty: compile
            cold.append(_time(exe + ["fit", "--quiet"], env, work))
            warm.append(_time(exe + ["fit", "--quiet"], env, work))  # same folder: load
        print(_row("eapopt fit --quiet, cold cache", cold, cpu=CPU[-2 * args.runs::2]))
        print(_row("eapopt fit --quiet, warm cache", warm, 0.6, cpu=CPU[-2 * args.runs + 1::2]))
        w, c = _in_process(env, work, args.runs)
        print(_row("baseline: the same fit in-process", w, cpu=c))
        stray = sorted(set(os.listdir(work)) - {f"cache-{i}" for i in range(args.runs)} - {"cache-help"})
        print(f"warm saves {statistics.median(cold) - statistics.median(warm):.3f} s of "
              f"{statistics.median(cold):.3f} s (median); files written into the current folder: "
              f"{', '.join(stray) or 'none'}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
