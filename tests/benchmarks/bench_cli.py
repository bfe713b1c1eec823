"""Benchmark: how fast the command line starts, and what the on-disk CasADi cache saves.

Run:  python tests/benchmarks/bench_cli.py [--runs N]

Prints wall times (min / median / max over N runs, each a new process) of

* ``eapopt --help`` (target < 0.3 s) and ``eapopt fit --help`` (target < 0.5 s): the
  subcommands import the library inside ``run()``, and ``import eapopt`` is lazy (PEP 562);
* ``eapopt fit --quiet`` cold (an empty cache folder: the PEM predictors are compiled to C)
  and warm (the same cache folder: the compiled libraries are loaded, nothing is compiled).

Each run gets ``EAPOPT_CACHE_DIR`` pointing at a temporary folder of this benchmark; the
user's own cache is not touched.
"""

from __future__ import annotations

import argparse
import os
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


def _time(cmd: list[str], env: dict, cwd: str) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr.strip()[-300:]}")
    return dt


def _row(label: str, times: list[float], target: float | None = None) -> str:
    lo, med, hi = min(times), statistics.median(times), max(times)
    verdict = "" if target is None else (f"  target < {target:g} s: {'met' if med < target else 'MISSED'}")
    return f"{label:<34s} {lo:7.3f} {med:7.3f} {hi:7.3f}{verdict}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="runs of each measurement (default 5)")
    args = ap.parse_args(argv)
    exe = _exe()
    work = tempfile.mkdtemp(prefix="eapopt-bench-cli-")
    try:
        env = dict(os.environ, MPLBACKEND="Agg")
        print(f"{'wall time (s), new process each run':<34s} {'min':>7s} {'median':>7s} {'max':>7s}")
        env["EAPOPT_CACHE_DIR"] = os.path.join(work, "cache-help")
        print(_row("eapopt --help", [_time(exe + ["--help"], env, work) for _ in range(args.runs)], 0.3))
        print(_row("eapopt fit --help", [_time(exe + ["fit", "--help"], env, work) for _ in range(args.runs)], 0.5))
        cold, warm = [], []
        for i in range(args.runs):
            env["EAPOPT_CACHE_DIR"] = os.path.join(work, f"cache-{i}")  # empty: compile
            cold.append(_time(exe + ["fit", "--quiet"], env, work))
            warm.append(_time(exe + ["fit", "--quiet"], env, work))  # same folder: load
        print(_row("eapopt fit --quiet, cold cache", cold))
        print(_row("eapopt fit --quiet, warm cache", warm))
        stray = sorted(set(os.listdir(work)) - {f"cache-{i}" for i in range(args.runs)} - {"cache-help"})
        print(f"warm saves {statistics.median(cold) - statistics.median(warm):.3f} s of "
              f"{statistics.median(cold):.3f} s (median); files written into the current folder: "
              f"{', '.join(stray) or 'none'}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
