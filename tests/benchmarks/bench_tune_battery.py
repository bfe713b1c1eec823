"""Benchmark: eapopt tune on a battery of plants it was not built for, against the physical
limit and a well-converged differential evolution (DE) on the same exact objective.

Run:  python tests/benchmarks/bench_tune_battery.py [--recompute-de] [--plants a,b] [--jobs 2] [--stored-de]
      [--recheck-de]

The plants (tests/benchmarks/battery.py) cover ten plant classes: a slow lag with a
one-sided drive, a light resonance, a direct term with non-minimum-phase zeros, a
near-integrator, dead time of several samples, a higher-order lag, a reverse-acting plant,
a second-order lag with P(-1) < 0, a lag with a resonance above crossover.  Each has a
saturating set-point step and a load step, a PM constraint (some also a delay margin or
Ms), a sensor noise level (so the default drive-noise limit applies), and two problems:
``settling`` on the step and ``iae-load`` on the load step.

References, per plant and problem:

* the physical limit (``settling``: the LP of eapopt.tuning.limits, any input within the
  drive limits; no controller settles sooner);
* DE (scipy.optimize.differential_evolution, popsize 20, 300 generations, tol 0 and atol
  -1 so that it runs them all, 2 seeds, polish off) on the same exact objective as eapopt's
  verification (the CasADi exact simulation, margins.py) with an exact-constraint penalty
  (feasible designs first, whatever the objective's magnitude; the constraint tolerances
  halved, so that a design DE drives onto a tolerance edge still verifies), on every
  structure ``structure="auto"`` searches (PI, PID, PIDF: those the problem admits; PIDF with
  the problem's ``Tf`` range, or, when the problem states no filter, the range derived from
  the plant, :attr:`eapopt.problem.problem_file.Problem.filter_range`), over the log of each
  gain's range (a linear box of gains spanning decades leaves DE's uniform population almost
  all infeasible), with :func:`de_runner.de_optimum` (the runner of every tuning benchmark);
  the best verified design over structures and seeds is the reference.  DE counts as
  converged on a problem when its two seeds' best designs (over the structures) agree within
  0.5 %, or when one reaches the physical limit; otherwise a third run (seed 3, generations
  doubled) is made in the structure of the better seed, and DE is converged when it does not
  improve on the first two by more than 0.5 %.  DE is slow (one to five minutes a run), so its results are kept in battery_de.json,
  keyed by a fingerprint of each problem as written and, per run, of the space it searched
  (:func:`space_fingerprint`: the structure's box of every variable and DE's settings): a
  changed problem is recomputed, a run whose space is not the one its structure has today is
  recomputed, ``--recompute-de`` recomputes all.

Targets: no false refusal; verified value within 1 % of DE's best (or better);
eapopt's CPU time <= 1/10 of one DE run's (the shortest of that problem's) and < 5 s (CPU, not
wall: the references were computed at another time on a shared machine; both are printed); the
default design's drive noise below the documented limit; paper.toml keeps its certified
1.552 s in < 0.5 s; paper-robust within 1 % of DE (same DE settings).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

warnings.filterwarnings("ignore")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
DE_JSON = HERE / "battery_de.json"
DE_SETTINGS = {"popsize": 20, "maxiter": 300, "tol": 0.0, "seeds": [1, 2], "polish": False, "log_floor": 1e-6,
               "tol_scale": 0.5}
#: The seed of the third run, made where the first two disagree (:func:`converged`): generations doubled.
DOUBLED_SEED = 3
#: Relative difference within which two DE results agree.
AGREE = 0.005


def settings_for(seed: int) -> dict:
    """DE's settings of a run with ``seed`` (:data:`DOUBLED_SEED`: generations doubled)."""
    return DE_SETTINGS | ({"maxiter": 2 * DE_SETTINGS["maxiter"]} if seed == DOUBLED_SEED else {})


# ------------------------------------------------------------------ problems
def problems():
    """(name, Problem, objective, scenario) of every benchmark problem: the battery's two
    per plant, and the paper's robust case."""
    return [t[:4] for t in _problems()]


def _problems():
    """As :func:`problems`, with what each problem was written from (for :func:`fingerprint`)."""
    import dataclasses

    import battery

    from eapopt.problem.problem_file import default_problem_path, load_problem

    out = []
    for p in battery.PLANTS:
        prob = battery.problem(p)
        m = p.model()
        raw = {"plant": dataclasses.asdict(p), "model": [m.A, m.B, m.nk, m.noise_variance],
               "problem": battery.fingerprinted_dict(p)}
        for label, obj, sc in battery.OBJECTIVES:
            out.append((f"{p.name}/{label}", prob, obj, sc, raw))
    path = default_problem_path("paper-robust")
    out.append(("paper-robust/settling", load_problem(path), "settling", None, toml_as_written(path.read_text())))
    return out


#: Former names of problem-file keys (eapopt.problem.problem_file accepts both): a file that only renames
#: a key is the same problem.
KEY_ALIASES = {"size_mm": "size", "amplitude_mm": "amplitude", "peak_u_max_V": "peak_u_max"}


def toml_as_written(text: str) -> dict:
    """A problem file's content as parsed (comments and layout dropped), former key names
    replaced by the current ones."""
    import tomllib

    def norm(x):
        if isinstance(x, dict):
            return {KEY_ALIASES.get(k, k): norm(v) for k, v in x.items()}
        if isinstance(x, list):
            return [norm(v) for v in x]
        return x

    return norm(tomllib.loads(text))


def _tp(prob, obj, sc, structure=None):
    from eapopt.tuning import make_tuning_problem

    return make_tuning_problem(prob, objective=obj, scenarios=None if sc is None else [sc], structure=structure)


#: Significant digits of the numbers a fingerprint hashes: the discretised models' coefficients
#: differ in their last bits between python-control/scipy versions (a third-order ZOH model
#: by 1e-12 relative), which changes no DE result.
FINGERPRINT_DIGITS = 12


def _rounded(x):
    """``x`` with every float rounded to :data:`FINGERPRINT_DIGITS` significant digits (tuples as lists)."""
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_rounded(v) for v in x]
    if isinstance(x, float) and math.isfinite(x):
        return float(f"{x:.{FINGERPRINT_DIGITS}g}")
    return x


def fingerprint(raw, obj, sc) -> str:
    """What DE's result depends on, as the problem was written (the battery's plant and
    problem dict, or the TOML file's parsed content; numbers to :data:`FINGERPRINT_DIGITS`
    digits), the objective and scenario tuned, and DE's settings; not eapopt's internal
    representation, so that a refactoring does not invalidate the stored references (a change
    of eapopt's exact objective needs ``--recompute-de``)."""
    d = {"problem": _rounded(raw), "objective": obj, "scenario": sc, "de": DE_SETTINGS}
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def space_fingerprint(tp, seed: int) -> str:
    """What one DE run searches: tuning problem ``tp``'s structure, the box of every variable in
    it (numbers to :data:`FINGERPRINT_DIGITS` digits; PIDF's ``Tf`` range included, derived from
    the plant where the problem states no filter) and the run's DE settings
    (:func:`settings_for`)."""
    d = {"structure": tp.structure, "bounds": _rounded({k: list(v) for k, v in tp.bounds.items()}),
         "de": settings_for(seed)}
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def searched_spaces(prob, obj, sc) -> dict:
    """Structure -> its tuning problem, for every structure ``structure="auto"`` searches."""
    return {s: _tp(prob, obj, sc, s) for s in _tp(prob, obj, sc).fitting}


def current_runs(runs, spaces: dict) -> list:
    """The stored runs that searched the space their structure has today (:func:`space_fingerprint`)."""
    return [r for r in runs if r["structure"] in spaces
            and r.get("space") == space_fingerprint(spaces[r["structure"]], r["seed"])]


def seed_bests(runs, structures) -> dict | None:
    """Seed -> the best verified value over ``structures`` of each of DE's first seeds, or None
    while some structure lacks a run of some seed."""
    have = {(r["structure"], r["seed"]) for r in runs}
    if any((st, seed) not in have for st in structures for seed in DE_SETTINGS["seeds"]):
        return None
    return {seed: min((r["value"] for r in runs if r["seed"] == seed and r["feasible"]), default=math.inf)
            for seed in DE_SETTINGS["seeds"]}


def converged(runs, structures, limit: float = math.nan) -> tuple[bool | None, str]:
    """Whether DE's runs of one problem count as converged (None: not decided yet), and why;
    a run at the physical limit ``limit`` (nan: none) is converged whatever the other seeds gave."""
    best = min((r["value"] for r in runs if r["feasible"]), default=math.inf)
    if math.isfinite(limit) and best <= limit * (1 + 1e-9):
        return True, "at the physical limit"
    bests = seed_bests(runs, structures)
    if bests is None:
        return None, "seeds missing"
    vals = sorted(bests.values())
    if not math.isfinite(vals[0]):
        return False, "no verified design"
    if math.isfinite(vals[-1]) and vals[-1] <= vals[0] * (1 + AGREE):
        return True, "seeds agree"
    dbl = [r["value"] for r in runs if r["seed"] == DOUBLED_SEED and r["feasible"]]
    if not any(r["seed"] == DOUBLED_SEED for r in runs):
        return None, "seeds differ, doubled run missing"
    if min(dbl, default=math.inf) >= vals[0] * (1 - AGREE):
        return True, "doubled run no better"
    return False, "doubled run improved"


def doubled_structure(runs) -> str:
    """The structure of the best first-seed run (where the doubled run searches)."""
    first = [r for r in runs if r["seed"] in DE_SETTINGS["seeds"] and r["feasible"]]
    return min(first, key=lambda r: r["value"])["structure"]


#: A stored DE run still stands for its problem when its design, verified again on the problem
#: as built now, gives its stored value to this relative tolerance (and the same verdict).
RECHECK_RTOL = 1e-9


def recheck_de(names) -> dict:
    """Verify every stored DE run's design again on its problem as built now; where a problem's
    stored fingerprint differs from today's but every run reproduces its value (within
    :data:`RECHECK_RTOL`) and verdict, adopt today's fingerprint (the difference is round-off:
    nothing DE depends on changed).  Returns problem -> the largest relative difference."""
    from eapopt.tuning.search import Candidate

    stored = json.loads(DE_JSON.read_text()) if DE_JSON.exists() else {}
    worst = {}
    for name, prob, obj, sc, raw in _problems():
        runs = stored.get(name, {}).get("runs", [])
        if name not in names or not runs:
            continue
        diffs = []
        for r in runs:
            real = _tp(prob, obj, sc, r["structure"]).real()
            c = Candidate(real, real.base.replace(**r["gains"]))
            v = c.value if c.feasible else math.inf
            same = c.feasible == r["feasible"] and (v == r["value"] or abs(v - r["value"]) <= RECHECK_RTOL * abs(r["value"]))
            diffs.append(0.0 if v == r["value"] else abs(v - r["value"]) / abs(r["value"]) if same else math.inf)
        worst[name] = max(diffs)
        fp = fingerprint(raw, obj, sc)
        old = stored[name]["fingerprint"]
        verdict = "matches" if old == fp else ("adopted" if worst[name] <= RECHECK_RTOL else "STALE (recompute)")
        if old != fp and worst[name] <= RECHECK_RTOL:
            stored[name]["fingerprint"] = fp
        print(f"  {name:24s} {len(runs)} runs, largest relative difference {worst[name]:.2e}: fingerprint {verdict}",
              file=sys.stderr, flush=True)
    DE_JSON.write_text(json.dumps(stored, indent=1, sort_keys=True, default=float))
    return worst


# ------------------------------------------------------------------ DE
def de_run(task):
    """One DE run: (name, structure, seed) -> its record (value verified like eapopt's; ``space``:
    :func:`space_fingerprint`)."""
    from de_runner import de_optimum

    name, structure, seed = task
    prob, obj, sc = next((p, o, s) for n, p, o, s in problems() if n == name)
    tp = _tp(prob, obj, sc, structure)
    return {"name": name, "structure": structure, "seed": seed, "space": space_fingerprint(tp, seed)} | de_optimum(
        tp, seed, settings_for(seed))


def de_references(names, recompute: bool, jobs: int, compute: bool = True) -> dict:
    """The stored DE runs of problems ``names`` that searched today's spaces, the missing ones
    computed (unless ``compute`` is false): both seeds of every structure, then a doubled run
    where the seeds disagree (:func:`converged`)."""
    stored = json.loads(DE_JSON.read_text()) if DE_JSON.exists() else {}
    spaces = {name: searched_spaces(prob, obj, sc) for name, prob, obj, sc in problems() if name in names}
    for _round in range(2):
        todo = []
        for name, prob, obj, sc, raw in _problems():
            if name not in names:
                continue
            fp = fingerprint(raw, obj, sc)
            if recompute and _round == 0 or stored.get(name, {}).get("fingerprint") != fp:
                stored[name] = {"fingerprint": fp, "runs": []}
            runs = current_runs(stored[name]["runs"], spaces[name])
            if len(runs) < len(stored[name]["runs"]):
                print(f"DE: {name}: {len(stored[name]['runs']) - len(runs)} stored runs searched another space "
                      "than their structure's today: dropped", file=sys.stderr, flush=True)
                stored[name]["runs"] = runs
            done = {(r["structure"], r["seed"]) for r in runs}
            todo += [(name, s, seed) for s in spaces[name] for seed in DE_SETTINGS["seeds"] if (s, seed) not in done]
            if converged(runs, spaces[name])[1] == "seeds differ, doubled run missing" and \
                    converged(runs, spaces[name], physical_limit_of(prob, obj, sc))[0] is None:
                todo.append((name, doubled_structure(runs), DOUBLED_SEED))
        if not todo:
            break
        todo.sort(key=lambda t: t[2])  # every problem's first seed first
        if not compute:
            print(f"DE: {len(todo)} runs missing, not computed (--stored-de): those problems' references have "
                  "fewer seeds or structures", file=sys.stderr, flush=True)
            break
        print(f"DE: {len(todo)} runs to compute ({jobs} at a time)", file=sys.stderr, flush=True)
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            for rec in ex.map(de_run, todo):
                stored[rec["name"]]["runs"].append(rec)
                print(f"  DE {rec['name']} {rec['structure']} seed {rec['seed']}: {rec['value']:.5g} "
                      f"({'verified' if rec['feasible'] else 'FAILED'}) in {rec['wall_s']:.1f} s "
                      f"(cpu {rec['cpu_s']:.1f} s), {rec['nfev']} evals", file=sys.stderr, flush=True)
                DE_JSON.write_text(json.dumps(stored, indent=1, sort_keys=True, default=float))
    return stored


# ------------------------------------------------------------------ eapopt
def eapopt_run(prob, obj, sc, structure=None):
    from eapopt.errors import InfeasibleError
    from eapopt.tuning import tune

    t0, c0 = time.perf_counter(), time.process_time()
    try:
        res = tune(prob, objective=obj, scenarios=None if sc is None else [sc], structure=structure)
    except InfeasibleError as exc:
        return None, time.perf_counter() - t0, time.process_time() - c0, str(exc)
    return res, time.perf_counter() - t0, time.process_time() - c0, ""


def physical_limit_of(prob, obj, sc) -> float:
    from eapopt.tuning import physical_limit

    tp = _tp(prob, obj, sc)
    if not tp.exact_settling:
        return math.nan
    return max(physical_limit(tp.model, s, tp.band).settling_time_s for s in tp.scenarios)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--recompute-de", action="store_true", help="recompute every DE reference")
    ap.add_argument("--plants", help="comma-separated plant names (default all)")
    ap.add_argument("--jobs", type=int, default=2, help="DE runs at a time (default 2)")
    ap.add_argument("--de-only", action="store_true", help="compute the DE references and stop")
    ap.add_argument("--stored-de", action="store_true",
                    help="use the stored DE runs only (compute none; the seeds column says how many each has)")
    ap.add_argument("--recheck-de", action="store_true",
                    help="verify the stored DE designs again on today's problems, adopt today's fingerprint where "
                         "every one reproduces its value (round-off only), and stop")
    args = ap.parse_args(argv)
    allp = problems()
    names = [n for n, *_ in allp if not args.plants or n.split("/")[0] in args.plants.split(",")]
    if args.recheck_de:
        recheck_de(names)
        return 0
    de = de_references(names, args.recompute_de, args.jobs, compute=not args.stored_de)
    if args.de_only:
        return 0
    rows, all_ok, not_covered = [], True, {}
    for name, prob, obj, sc in allp:
        if name not in names:
            continue
        res, wall, cpu, refusal = eapopt_run(prob, obj, sc)
        spaces = searched_spaces(prob, obj, sc)
        runs = current_runs(de.get(name, {}).get("runs", []), spaces)
        de_best = min((r["value"] for r in runs if r["feasible"]), default=math.inf)
        de_wall = min((r["wall_s"] for r in runs), default=math.nan)
        de_cpu = min((r.get("cpu_s", math.nan) for r in runs), default=math.nan)
        lim = physical_limit_of(prob, obj, sc)
        uncovered = [st for st in spaces if st not in {r["structure"] for r in runs}]
        if uncovered:
            not_covered[name] = uncovered
        rows.append((name, res, (wall, cpu), refusal, de_best, (de_wall, de_cpu), lim, runs, spaces))
    print()
    print(f"{'problem':24s} {'eapopt':>9s} {'DE best':>9s} {'ratio':>7s} {'limit':>8s} {'wall':>5s} {'cpu':>5s} "
          f"{'DE wall':>7s} {'DE cpu':>6s} {'cpu/DE':>6s} {'seeds':>5s} {'noise/limit':>11s} {'struct':6s} "
          f"{'DE':26s} targets")
    one_seed = []
    for name, res, (wall, cpu), refusal, de_best, (de_wall, de_cpu), lim, runs, spaces in rows:
        seeds = min((len({r["seed"] for r in runs if r["structure"] == st and r["seed"] in DE_SETTINGS["seeds"]})
                     for st in spaces), default=0)  # the fewest seeds any searched structure has
        if seeds < len(DE_SETTINGS["seeds"]):
            one_seed.append(name)
        conv, why = converged(runs, spaces, lim)
        v = res.objective_value if res is not None and res.success else math.inf
        ratio = v / de_best if math.isfinite(de_best) and de_best > 0 else (1.0 if v == de_best else math.nan)
        no_false_refusal = res is not None and res.success or not math.isfinite(de_best)
        within = v <= de_best * 1.01 + 1e-12
        fast = cpu < 5.0 and (not math.isfinite(de_cpu) or cpu <= de_cpu / 10)
        dn, dn_lim = (res.noise.get("drive_noise_rms", math.nan), res.problem["constraints"].get("drive_noise_rms")) \
            if res is not None else (math.nan, None)
        quiet = dn_lim is None or (math.isfinite(dn) and dn <= dn_lim * (1 + 1e-6))
        ok = no_false_refusal and within and fast and quiet
        all_ok &= ok
        flags = " ".join(f"{k}:{'MET' if f else 'MISSED'}" for k, f in (
            ("refusal", no_false_refusal), ("time", fast), ("noise", quiet)))
        vs_de = f"<=1%DE:{'MET' if within else 'MISSED'}" if math.isfinite(de_best) else \
            "<=1%DE:n/a (" + ("no DE run" if not runs else "DE verified no design") + ")"
        noise = f"{dn:.3g}/{dn_lim:.3g}" if dn_lim is not None else "n/a"
        st = res.structure if res is not None else "-"
        print(f"{name:24s} {v:9.5g} {de_best:9.5g} {ratio:7.4f} {lim:8.4g} {wall:5.2f} {cpu:5.2f} {de_wall:7.1f} "
              f"{de_cpu:6.1f} {cpu / de_cpu:6.3f} {seeds:5d} {noise:>11s} {st:6s} "
              f"{({True: 'converged: ', False: 'NOT converged: '}.get(conv, 'undecided: ')) + why:26s} {vs_de} {flags}")
        if refusal:
            print(f"    refused: {refusal}")
    if one_seed:
        print(f"\nDE reference with fewer than {len(DE_SETTINGS['seeds'])} seeds (in some structure): "
              + ", ".join(one_seed))
    if not_covered:
        print("DE reference without runs of a structure auto searches (its DE best is over the others): "
              + ", ".join(f"{k} ({', '.join(v)})" for k, v in not_covered.items()))
    if not args.plants:
        all_ok &= paper_target()
    print("\nall targets met" if all_ok else "\nSOME TARGETS MISSED (see above)")
    return 0


def paper_target() -> bool:
    """paper.toml: the certified 1.552 s in < 0.5 s (best of three runs: the first builds
    the CasADi functions)."""
    from eapopt.problem.problem_file import default_problem_path, load_problem
    from eapopt.tuning import tune

    prob = load_problem(default_problem_path("paper"))
    walls, res = [], None
    for _ in range(3):
        t0 = time.perf_counter()
        res = tune(prob)
        walls.append(time.perf_counter() - t0)
    ok = bool(res.optimality) and abs(res.objective_value - 1.552) < 1e-9 and min(walls) < 0.5
    print(f"paper.toml: {res.objective_value:.4f} s, {'certified' if res.optimality else 'NOT certified'}, "
          f"wall {min(walls):.2f} s (runs {', '.join(f'{w:.2f}' for w in walls)}) "
          f"[{'MET' if ok else 'MISSED'}: certified 1.552 s in < 0.5 s]")
    return ok


if __name__ == "__main__":
    raise SystemExit(main())
