"""Benchmark: eapopt tune on the flexure class (lightly damped, non-collocated two-mode plants,
:mod:`flexure_class`), against a converged differential evolution (DE) on the same law.

Run:  python tests/benchmarks/bench_tune_flexure.py [--recompute-de] [--plants a,b] [--jobs 2] [--de-only]
      [--stored-de]

References: scipy.optimize.differential_evolution over the log of each gain's range in the
PIDF structure (it contains PI and PID: Kd and Tf reach 1e-6 of their upper bounds), on the
exact objective of eapopt's verification with an exact-constraint penalty (the constraints'
tolerances halved), popsize 15, 200 generations, tol 0 and atol -1 (all run), polish off,
seeds 1 and 2; each DE optimum is verified like eapopt's result (``simulate`` and
``margins.py`` on the real plant).  The runs are kept in flexure_de.json, keyed by a
fingerprint of each problem as written (a changed problem is recomputed).

Targets per plant: a verified design; its settling time within 1 % of DE's best (or
better); eapopt's CPU time <= 1/10 of the shortest DE run's of that plant (CPU, not wall:
the DE references were computed at another time on a shared machine; both are printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

warnings.filterwarnings("ignore")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
DE_JSON = HERE / "flexure_de.json"
DE_SETTINGS = {"popsize": 15, "maxiter": 200, "tol": 0.0, "seeds": [1, 2], "polish": False, "log_floor": 1e-6,
               "tol_scale": 0.5, "structure": "pidf"}


def problems():
    """(name, Problem, what it was written from) of every plant of the class (settling on the step)."""
    import battery
    import flexure_class

    out = []
    for p in flexure_class.PLANTS + tuple(q for q in battery.PLANTS if q.name == "flexure"):
        m = p.model()
        raw = {"plant": dataclasses.asdict(p), "model": [m.A, m.B, m.nk, m.noise_variance],
               "problem": battery.fingerprinted_dict(p)}
        out.append((p.name, battery.problem(p), raw))
    return out


def _fingerprint(raw) -> str:
    from bench_tune_battery import fingerprint

    return fingerprint(raw, "settling", "step") + "-" + fingerprint(DE_SETTINGS, "", "")[:6]


def de_run(task):
    """One DE run: (name, seed) -> its record (the optimum verified like eapopt's)."""
    from bench_tune_battery import _tp
    from de_runner import de_optimum

    name, seed = task
    prob = next(p for n, p, _ in problems() if n == name)
    return {"name": name, "seed": seed} | de_optimum(_tp(prob, "settling", "step", DE_SETTINGS["structure"]), seed,
                                                     DE_SETTINGS)


def de_references(names, recompute: bool, jobs: int, compute: bool = True) -> dict:
    stored = json.loads(DE_JSON.read_text()) if DE_JSON.exists() else {}
    todo = []
    for name, _prob, raw in problems():
        if name not in names:
            continue
        fp = _fingerprint(raw)
        if recompute or stored.get(name, {}).get("fingerprint") != fp:
            stored[name] = {"fingerprint": fp, "runs": []}
        done = {r["seed"] for r in stored[name]["runs"]}
        todo += [(name, s) for s in DE_SETTINGS["seeds"] if s not in done]
    todo.sort(key=lambda t: t[1])
    if todo and not compute:
        print(f"DE: {len(todo)} runs missing, not computed (--stored-de)", file=sys.stderr, flush=True)
    elif todo:
        print(f"DE: {len(todo)} runs to compute ({jobs} at a time)", file=sys.stderr, flush=True)
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            for rec in ex.map(de_run, todo):
                stored[rec["name"]]["runs"].append(rec)
                print(f"  DE {rec['name']} seed {rec['seed']}: {rec['value']:.5g} "
                      f"({'verified' if rec['feasible'] else 'FAILED'}) in {rec['wall_s']:.1f} s", file=sys.stderr,
                      flush=True)
                DE_JSON.write_text(json.dumps(stored, indent=1, sort_keys=True, default=float))
    return stored


def _verdict(met: bool | None) -> str:
    return "n/a (no DE run)" if met is None else "MET" if met else "MISSED"


def main(argv=None) -> int:
    from bench_tune_battery import eapopt_run

    ap = argparse.ArgumentParser()
    ap.add_argument("--recompute-de", action="store_true")
    ap.add_argument("--plants", help="comma-separated plant names (default all)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--de-only", action="store_true")
    ap.add_argument("--stored-de", action="store_true", help="use the stored DE runs only (compute none)")
    args = ap.parse_args(argv)
    allp = problems()
    names = [n for n, *_ in allp if not args.plants or n in args.plants.split(",")]
    de = de_references(names, args.recompute_de, args.jobs, compute=not args.stored_de)
    if args.de_only:
        return 0
    print(f"{'plant':16s} {'eapopt':>8s} {'DE best':>8s} {'ratio':>7s} {'wall':>6s} {'DE wall':>7s} {'cpu':>6s} "
          f"{'DE cpu':>7s} {'seeds':>5s} {'struct':6s} targets")
    all_ok = True
    for name, prob, _raw in allp:
        if name not in names:
            continue
        res, wall, cpu, refusal = eapopt_run(prob, "settling", "step")
        runs = de.get(name, {}).get("runs", [])
        de_best = min((r["value"] for r in runs if r["feasible"]), default=math.inf)
        de_wall = min((r["wall_s"] for r in runs), default=math.nan)
        de_cpu = min((r["cpu_s"] for r in runs), default=math.nan)
        v = res.objective_value if res is not None and res.success else math.inf
        # without a DE run (a stale or missing reference) neither target can be shown met
        within = v <= de_best * 1.01 + 1e-12 if runs else None
        # on a shared machine the wall times of runs made at different hours are not comparable:
        # the CPU times of the same process are the fair ratio; both are printed
        fast = cpu <= de_cpu / 10 if runs else None
        all_ok &= bool(within) and bool(fast)
        ratio = v / de_best if math.isfinite(de_best) else math.nan
        print(f"{name:16s} {v:8.4g} {de_best:8.4g} {ratio:7.4f} {wall:6.2f} {de_wall:7.1f} {cpu:6.2f} "
              f"{de_cpu:7.1f} {len(runs):5d} "
              f"{res.structure if res is not None else '-':6s} <=1%DE:{_verdict(within)} time:{_verdict(fast)}")
        if refusal:
            print(f"    refused: {refusal}")
    print("\nall targets met" if all_ok else "\nSOME TARGETS MISSED (see above)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
