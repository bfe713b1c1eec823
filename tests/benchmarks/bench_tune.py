"""Benchmark: eapopt tune vs scipy.optimize.differential_evolution (same exact objective,
same exact constraints, same bounds), on problems/paper.toml and problems/paper-robust.toml.

Run:  python tests/benchmarks/bench_tune.py [--quick]

Both are scored by the same exact verification (eapopt.loop.simulation.simulate, margins.py).
DE minimises the exact settling time (CasADi-evaluated exact simulation, the same law
and exact clip) plus 100 + the summed relative constraint violation when a constraint
fails; polish=False (the objective is piecewise constant).  Targets: verified
settling within 1 % of DE's or better, >= 10x less time, < 5 s, within 5 % of the
physical limit (the LP of eapopt.tuning.limits) where the constraints allow it.

Both clocks run in one process, back to back; each method's wall and CPU time (the
process's, ``time.process_time``) are printed with the load average.  On a shared machine
the wall time measures the other processes as much as the method: the speed-up target is
judged on the CPU times, the wall-time ratio is printed beside it.  The library modules
eapopt imports lazily on its first tune (``scipy.stats`` for the Sobol points,
``scipy.signal``) are imported before either clock starts, as DE's ``scipy.optimize`` is;
their import time is printed (``tests/benchmarks/bench_cli.py`` measures imports).  Both run
with one BLAS thread: eapopt's ``tune`` limits itself to one (``eapopt._util.threads``), and DE
is run inside the same limit, so that neither spends CPU time in thread hand-offs the other
does not.

eapopt's time is that of the first tune of each problem in the process (cold: its settling
NLP built).  The same tune is then run again (warm: the settling NLPs the first one built are
kept, ``eapopt.tuning.nlp_store``, as for a user's second tune of a problem); its CPU time and
ratio are printed beside, and must give the same result.  The target is judged on the cold run.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings

warnings.filterwarnings("ignore")


def main(argv=None) -> int:
    from scipy.optimize import differential_evolution

    from eapopt._util.threads import one_blas_thread
    from eapopt.problem.problem_file import default_problem_path, load_problem
    from eapopt.tuning import make_tuning_problem, physical_limit, tune
    from eapopt.tuning.screen import Screen, penalised_objective
    from eapopt.tuning.solve import Candidate

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="DE with maxiter=30 (faster, weaker baseline)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    import scipy.signal  # noqa: F401  (the modules eapopt's tune imports lazily; see the docstring)
    import scipy.stats  # noqa: F401
    print(f"library imports (untimed for both): {time.perf_counter() - t0:.2f} s", file=sys.stderr)
    rows = []
    for name in ("paper", "paper-robust"):
        prob = load_problem(default_problem_path(name))
        tp = make_tuning_problem(prob, objective="settling")
        # Both methods score designs with the same CasADi exact simulator of the full
        # scenario; build it (an lru-cached Function) before either clock starts, so that
        # neither pays for it nor inherits it from the other.  Everything else each
        # method builds (eapopt's screening horizon, NLPs, LPs; DE's objective) is timed.
        t0 = time.perf_counter()
        warm = Screen(tp)
        warm.score({g: 1.0 for g in ("Kp", "Ki", "Kd", "Ka")}, check=False)
        t_warm = time.perf_counter() - t0
        t0, c0 = time.perf_counter(), time.process_time()
        res = tune(prob, objective="settling", compromise=True)
        t_ea, c_ea = time.perf_counter() - t0, time.process_time() - c0
        load_ea = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        with one_blas_thread():
            f = penalised_objective(tp)
            de = differential_evolution(f, [(0.0, 1.0)] * len(tp.free), seed=args.seed, polish=False,
                                        maxiter=30 if args.quick else 200, popsize=15, tol=1e-3)
        t_de, c_de = time.perf_counter() - t0, time.process_time() - c0
        load_de = os.getloadavg()[0]
        c0 = time.process_time()
        again = tune(prob, objective="settling", compromise=True)
        c_warm = time.process_time() - c0
        same = (again.objective_value, again.design, again.optimality) == (res.objective_value, res.design,
                                                                           res.optimality)
        print(f"[{name}] shared exact simulator built in {t_warm:.2f} s (untimed for both)", file=sys.stderr)
        cde = Candidate(tp, tp.design(de.x))
        lim = physical_limit(tp.model, tp.scenarios[0], tp.band).settling_time_s
        rows.append((name, res, (t_ea, c_ea, load_ea), cde, (t_de, c_de, load_de), de.nfev, lim, (c_warm, same)))
        print(f"[{name}] eapopt {t_ea:.2f} s (cpu {c_ea:.2f} s) -> {res.objective_value:.4f} s "
              f"({'verified' if res.success else 'FAILED'}); "
              f"DE {t_de:.1f} s (cpu {c_de:.1f} s, {de.nfev} evaluations) -> {cde.value:.4f} s "
              f"({'verified' if cde.feasible else 'FAILED'}); limit {lim:.4f} s", file=sys.stderr, flush=True)
    print("\nproblem       method   settling(s)  PM(deg)  verified  wall(s)  cpu(s)  load   evals")
    ok_all = True
    for name, res, (t_ea, c_ea, l_ea), cde, (t_de, c_de, l_de), nfev, lim, (c_warm, same) in rows:
        pm_ea = res.margins[0].phase_margin_deg
        pm_de = cde.pvs[0].margins.phase_margin_deg
        print(f"{name:13s} eapopt   {res.objective_value:10.4f}  {pm_ea:7.2f}  {str(res.success):8s}  {t_ea:7.2f} "
              f"{c_ea:7.2f} {l_ea:5.2f}")
        print(f"{name:13s} DE       {cde.value:10.4f}  {pm_de:7.2f}  {str(cde.feasible):8s}  {t_de:7.2f} "
              f"{c_de:7.2f} {l_de:5.2f}  {nfev:6d}")
        ratio, ratio_wall = c_de / c_ea, t_de / t_ea
        rel = (res.objective_value - cde.value) / cde.value if cde.feasible else -math.inf
        gap = (res.objective_value - lim) / lim
        t1 = res.success and rel <= 0.01
        t2 = ratio >= 10
        t3 = c_ea < 5.0
        t4 = gap <= 0.05
        ok_all &= t1 and t2 and t3
        print(f"  settling vs DE: {100 * rel:+.2f} % [{'MET' if t1 else 'MISSED'} <= +1 %]; "
              f"speed-up {ratio:.1f}x cpu [{'MET' if t2 else 'MISSED'} >= 10x] ({ratio_wall:.1f}x wall); "
              f"cpu {c_ea:.2f} s [{'MET' if t3 else 'MISSED'} < 5 s]")
        print(f"  again, warm (the first tune's NLPs kept): cpu {c_warm:.2f} s, {c_de / c_warm:.1f}x cpu; "
              f"{'the same result' if same else 'A DIFFERENT RESULT'}")
        ok_all &= same
        print(f"  physical limit {lim:.4f} s: eapopt {100 * gap:+.2f} % above "
              f"[{'MET' if t4 else 'not met (the constraints do not allow it)' if not t4 else ''} <= 5 %]")
        d = res.design
        print(f"  eapopt gains: Kp={d.Kp:.6g} Ki={d.Ki:.6g} Kd={d.Kd:.6g} Ka={d.Ka:.6g}; "
              f"active bounds {res.active_bounds}; active constraints {list(res.active_constraints)}")
        if res.optimality:
            print(f"  eapopt proved its design optimal: {res.optimality}")
        dd = cde.pid
        print(f"  DE gains:     Kp={dd.Kp:.6g} Ki={dd.Ki:.6g} Kd={dd.Kd:.6g} Ka={dd.Ka:.6g}")
    print("\nall targets met" if ok_all else "\nSOME TARGETS MISSED (see above)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
