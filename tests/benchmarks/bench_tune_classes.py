"""Benchmark: eapopt tune on seeded draws of five plant classes (:mod:`plant_classes`: exact
integrators, open-loop unstable plants, piezo stages, long dead time with a one-sided drive,
EAP-like creep), against a converged differential evolution (DE) on the same law.

Run:  python tests/benchmarks/bench_tune_classes.py [--classes a,b] [--plants a,b] [--jobs 2] [--de-only]
      [--stored-de] [--recompute-de]

References: :func:`de_runner.de_optimum` (the runner of every tuning benchmark) in the
structure the plant is tuned with (PI where the user asks for PI, else the largest structure
the problem admits; PIDF and PID contain the smaller structures: their gains reach 1e-6 of
their upper bounds), popsize 15, 200 generations, seeds 1 and 2.  DE counts as
converged on a plant when its two seeds agree within 0.5 %; otherwise a third run with
popsize and generations doubled (seed 3) is made, and DE is converged when it does not
improve on the best of the first two by more than 0.5 %.  On the open-loop unstable plants DE's
log box reaches 1e-9 of each upper bound (1e-6 elsewhere) and its initial population is drawn
from the designs that pass the necessary stability and margin conditions
(:data:`UNSTABLE_SETTINGS`): with the plain settings no run found a stabilising design.  The
runs are kept in classes_de.json,
keyed by a fingerprint of each problem as written (a changed problem is recomputed).

Targets per plant: a verified design; its settling time within 1 % of DE's best (or better);
eapopt's CPU time <= 1/10 of the shortest DE run's (CPU, not wall: the references were computed
at another time on a shared machine; both are printed).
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
DE_JSON = HERE / "classes_de.json"
DE_SETTINGS = {"popsize": 10, "maxiter": 150, "tol": 0.0, "seeds": [1, 2], "polish": False, "log_floor": 1e-6,
               "tol_scale": 0.5}
#: On an open-loop unstable plant the stabilising designs have integral gains far below the
#: box's 1e-6 of its upper bound (a near-proportional loop): DE's log box reaches 1e-9, and its
#: initial population is drawn from the stabilising designs (:mod:`de_runner`).
UNSTABLE_SETTINGS = {"log_floor": 1e-9, "init": "stabilising"}
DOUBLED_SEED = 3
AGREE = 0.005


def de_structure(cp, prob) -> str:
    """The structure DE searches for class plant ``cp``: the one the user asks for, else the
    largest the problem admits (PIDF and PID contain the smaller ones)."""
    from bench_tune_battery import _tp

    return cp.structure or _tp(prob, "settling", "step").fitting[-1]


def problems(classes=None):
    """(ClassPlant, Problem, what it was written from) of every drawn plant."""
    import battery
    import plant_classes

    out = []
    for cp in plant_classes.draws(classes or plant_classes.CLASSES):
        m = cp.plant.model()
        raw = {"plant": dataclasses.asdict(cp.plant), "structure": cp.structure,
               "model": [m.A, m.B, m.nk, m.noise_variance], "problem": battery.fingerprinted_dict(cp.plant)}
        out.append((cp, battery.problem(cp.plant), raw))
    return out


def settings_for(cls: str, seed: int = 1) -> dict:
    """DE's settings for a plant of class ``cls`` (seed :data:`DOUBLED_SEED`: popsize and
    generations doubled)."""
    out = DE_SETTINGS | (UNSTABLE_SETTINGS if cls == "unstable" else {})
    return out | {"popsize": 2 * out["popsize"], "maxiter": 2 * out["maxiter"]} if seed == DOUBLED_SEED else out


def _fingerprint(raw, cls: str = "") -> str:
    from bench_tune_battery import fingerprint

    return fingerprint(raw, "settling", "step") + "-" + fingerprint(settings_for(cls), "", "")[:6]


def de_run(task):
    """One DE run: (name, seed) -> its record (seed :data:`DOUBLED_SEED` with the doubled settings)."""
    from bench_tune_battery import _tp
    from de_runner import de_optimum

    name, seed = task
    cp, prob, _raw = next(t for t in problems() if t[0].name == name)
    st = de_structure(cp, prob)
    return {"name": name, "seed": seed, "structure": st} | de_optimum(_tp(prob, "settling", "step", st), seed,
                                                                      settings_for(cp.cls, seed))


def _best(runs) -> float:
    return min((r["value"] for r in runs if r["feasible"]), default=math.inf)


def converged(runs) -> tuple[bool | None, str]:
    """Whether DE's runs of one plant count as converged (None: not decided yet), and why."""
    first = [r for r in runs if r["seed"] in DE_SETTINGS["seeds"]]
    vals = sorted(r["value"] for r in first)
    if len(first) < len(DE_SETTINGS["seeds"]):
        return None, "seeds missing"
    if not math.isfinite(vals[0]):
        return False, "no verified design"
    if math.isfinite(vals[-1]) and vals[-1] <= vals[0] * (1 + AGREE):
        return True, "seeds agree"
    dbl = [r for r in runs if r["seed"] == DOUBLED_SEED]
    if not dbl:
        return None, "seeds differ, doubled run missing"
    if dbl[0]["value"] >= vals[0] * (1 - AGREE):
        return True, "doubled run no better"
    return False, "doubled run improved"


def de_references(names, recompute: bool, jobs: int, compute: bool = True) -> dict:
    stored = json.loads(DE_JSON.read_text()) if DE_JSON.exists() else {}
    for _round in range(2):  # the two seeds, then a doubled run where they disagree
        todo = []
        for cp, _prob, raw in problems():
            if cp.name not in names:
                continue
            fp = _fingerprint(raw, cp.cls)
            if recompute and _round == 0 or stored.get(cp.name, {}).get("fingerprint") != fp:
                stored[cp.name] = {"fingerprint": fp, "runs": []}
            runs = stored[cp.name]["runs"]
            done = {r["seed"] for r in runs}
            todo += [(cp.name, s) for s in DE_SETTINGS["seeds"] if s not in done]
            if converged(runs)[1] == "seeds differ, doubled run missing":
                todo.append((cp.name, DOUBLED_SEED))
        if not todo:
            break
        todo.sort(key=lambda t: t[1])
        if not compute:
            print(f"DE: {len(todo)} runs missing, not computed (--stored-de)", file=sys.stderr, flush=True)
            break
        print(f"DE: {len(todo)} runs to compute ({jobs} at a time)", file=sys.stderr, flush=True)
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            for rec in ex.map(de_run, todo):
                stored[rec["name"]]["runs"].append(rec)
                print(f"  DE {rec['name']} seed {rec['seed']}: {rec['value']:.5g} "
                      f"({'verified' if rec['feasible'] else 'FAILED'}) in {rec['wall_s']:.1f} s "
                      f"(cpu {rec['cpu_s']:.1f} s)", file=sys.stderr, flush=True)
                DE_JSON.write_text(json.dumps(stored, indent=1, sort_keys=True, default=float))
    return stored


def recheck(prob, cp, design) -> bool:
    """eapopt's design checked again the way DE's optimum is (every constraint on the real plant)."""
    from bench_tune_battery import _tp

    from eapopt.tuning.search import Candidate

    tp = _tp(prob, "settling", "step", de_structure(cp, prob))
    return Candidate(tp.real(), design).feasible


def main(argv=None) -> int:
    from bench_tune_battery import eapopt_run

    ap = argparse.ArgumentParser()
    ap.add_argument("--classes", help="comma-separated classes (default all)")
    ap.add_argument("--plants", help="comma-separated plant names (default all)")
    ap.add_argument("--recompute-de", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--de-only", action="store_true")
    ap.add_argument("--stored-de", action="store_true", help="use the stored DE runs only (compute none)")
    args = ap.parse_args(argv)
    allp = problems(args.classes.split(",") if args.classes else None)
    names = [cp.name for cp, *_ in allp if not args.plants or cp.name in args.plants.split(",")]
    de = de_references(names, args.recompute_de, args.jobs, compute=not args.stored_de)
    if args.de_only:
        return 0
    print(f"{'plant':14s} {'class':10s} {'eapopt':>9s} {'DE best':>9s} {'ratio':>7s} {'wall':>6s} {'cpu':>6s} "
          f"{'DE wall':>7s} {'DE cpu':>7s} {'struct':6s} {'DE':22s} targets")
    all_ok = True
    for cp, prob, _raw in allp:
        if cp.name not in names:
            continue
        res, wall, cpu, refusal = eapopt_run(prob, "settling", "step", cp.structure)
        runs = de.get(cp.name, {}).get("runs", [])
        de_best = _best(runs)
        de_wall = min((r["wall_s"] for r in runs), default=math.nan)
        de_cpu = min((r["cpu_s"] for r in runs), default=math.nan)
        conv, why = converged(runs)
        v = res.objective_value if res is not None and res.success else math.inf
        verified = res is not None and res.success and recheck(prob, cp, res.design)
        has_ref = math.isfinite(de_best)
        within = verified and has_ref and v <= de_best * 1.01 + 1e-12
        fast = math.isfinite(de_cpu) and cpu <= de_cpu / 10
        ok = within and fast and bool(conv)
        all_ok &= ok
        ratio = v / de_best if has_ref and de_best > 0 else math.nan
        if has_ref:
            vs_de = f"<=1%DE:{'MET' if within else 'MISSED'}"
        else:  # no DE design to compare with: no verdict on the 1 % target
            vs_de = "<=1%DE:n/a (" + ("no DE run" if not runs else "DE verified no design") + ")"
        print(f"{cp.name:14s} {cp.cls:10s} {v:9.4g} {de_best:9.4g} {ratio:7.4f} {wall:6.2f} {cpu:6.2f} "
              f"{de_wall:7.1f} {de_cpu:7.1f} {res.structure if res is not None else '-':6s} "
              f"{('converged: ' if conv else 'NOT converged: ') + why:22s} "
              f"verified:{'yes' if verified else 'NO'} {vs_de} "
              f"time:{'MET' if fast else ('MISSED' if runs else 'n/a')}", flush=True)
        if refusal:
            print(f"    refused: {refusal}")
    print("\nall targets met" if all_ok else "\nSOME TARGETS MISSED (see above)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
