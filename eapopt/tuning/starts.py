"""Starting points of the multi-start: classical designs on the model, random and Sobol points.

Every start is a dict of gains (``Kp, Ki, Kd, Ka`` and, where the structure tunes them,
``Tf``), clipped into the bounds by :meth:`TuningProblem.design` before it is screened:

* the paper's pole-cancellation design, when its method applies to the plant;
* :func:`classical_points`: in the PI structure SIMC and AMIGO PI on the model's
  step-response fit, in PID/PIDF AMIGO PID (a larger structure starts from the smaller one's
  optimum, so the PI rules are not repeated there); and loop shaping at a crossover (the PI,
  or PID with a derivative tied to the crossover, whose loop has exactly a given phase margin
  at each crossover of a log grid up to Nyquist), each with a few back-calculation gains;
* the convex design (optional), given gains, the previous structure's optimum;
* random points (half uniform in the bounds, half log-normal around the paper design or
  the bounds' log-midpoint) and scrambled-Sobol points log-uniform over the bounds.

Nothing here assumes the magnitudes of a particular plant: the crossover grid is a
fraction of Nyquist, the Ka variants span the Ka bounds, and every gain is clipped into
the problem's bounds.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from eapopt.errors import TuningError
from eapopt.tuning.screen import sobol_count, sobol_log_points
from eapopt.tuning.tuning_problem import GAINS, TuningProblem

__all__ = ["paper_start", "classical_points", "starting_points", "gain_floors"]

#: Crossovers of the loop-shaping starts: this many, log-spaced over this range of
#: fractions of the Nyquist frequency.
N_CROSSOVERS = 36
CROSSOVER_RANGE = (1e-4, 0.9)
#: Derivative time times crossover frequency of the loop-shaping PID starts.
TD_RATIOS = (0.25, 0.6)
#: More phase lead, tried when no crossover admits a start at :data:`TD_RATIOS`, and on a plant
#: with two or more integrators at the crossovers below the lowest one they admit (a double
#: integrator needs more than 45 deg of lead beyond the PI's lag: ``atan(Td wc)``).
TD_RATIOS_LEAD = (1.5, 4.0)
#: Phase margins of the loop-shaping starts: the target and this many more, evenly spaced
#: up to 89 deg (a margin above the target is feasible too, e.g. integral-only control of a
#: lightly damped plant, whose phase margin is near 90 deg).
N_EXTRA_PM = 2
#: Derivative filter of the PIDF starts: Tf = Td / N.
FILTER_N = (3.0, 10.0)
#: SIMC closed-loop time constants, in units of the fitted dead time.
SIMC_TAU = (0.5, 1.0, 2.0, 4.0, 8.0)
#: Back-calculation gains tried with each classical start besides the problem's: this many
#: log-spaced over the Ka bounds.
N_KA = 3


def _paper_start(tp: TuningProblem) -> tuple[dict[str, float] | None, str]:
    """(gains, "") of the pole-cancellation design on the nominal plant, or (None, why not)."""
    from eapopt.designs.pole_cancellation import design_paper

    try:
        d = design_paper(tp.model, pm_deg=float(tp.constraints["pm_deg"]))
    except (ValueError, ArithmeticError) as exc:  # DesignError and ModelError are ValueErrors
        return None, str(exc)
    gains = {g: getattr(d.pid, g) for g in GAINS}
    gains["Ka"] = tp.start_ka(gains["Kp"], gains["Ki"])
    return gains, ""


def paper_start(tp: TuningProblem) -> dict[str, float] | None:
    """The paper's pole-cancellation design (:func:`eapopt.designs.pole_cancellation.design_paper` at the
    problem's PM, Ka = :meth:`TuningProblem.start_ka`) on the nominal plant, as gains; None when the
    method does not apply to the plant."""
    return _paper_start(tp)[0]


def _log_centre(tp: TuningProblem) -> dict[str, float]:
    """The log-midpoint of each gain's bounds (a lower bound of 0 taken as 1e-4 of the upper)."""
    out = {}
    for k in GAINS:
        lo, hi = tp.bounds[k]
        out[k] = math.sqrt(max(lo, 1e-4 * hi) * hi)
    return out


def _ka_values(tp: TuningProblem, kp: float, ki: float) -> list[float]:
    """The problem's start Ka and :data:`N_KA` log-spaced over the Ka bounds (in a structure
    with a derivative, only their log-middle: the smaller structure's optimum brings its Ka,
    and the pattern search moves Ka)."""
    lo, hi = tp.bounds["Ka"]
    vals = [tp.start_ka(kp, ki)]
    if hi > lo:
        ka = np.geomspace(max(lo, 1e-3 * hi), hi, N_KA)
        vals += list(ka) if tp.bounds["Kd"][1] <= 0 else [float(ka[len(ka) // 2])]
    return list(dict.fromkeys(float(np.clip(v, lo, hi)) for v in vals))


def _linear_designs(tp: TuningProblem) -> list[tuple[str, float, float, float, float]]:
    """(label, Kp, Ki, Kd, Tf) of the rules and the loop-shaping family for ``tp``'s structure."""
    from eapopt.errors import DesignError
    from eapopt.tuning.rules import amigo, simc, step_response_fit

    model, Ts = tp.model, tp.base.Ts
    kd_free = tp.bounds["Kd"][1] > 0
    tf_free = tp.bounds["Tf"][1] > tp.bounds["Tf"][0]
    tf0 = tp.bounds["Tf"][0]
    pm = float(tp.constraints["pm_deg"])
    out = []
    try:
        fit = step_response_fit(model)
    except DesignError:
        fit = None
    if fit is not None:
        if not kd_free:  # the PI rules (a structure with a derivative starts from the PI optimum)
            for tau in SIMC_TAU:
                out.append((f"SIMC tau_c={tau:g}L", *simc(fit, tau * fit.L), tf0))
            out.append(("AMIGO PI", *amigo(fit, False), tf0))
        else:
            kp, ki, kd = amigo(fit, True)
            filt = [kd / kp / n for n in FILTER_N] if tf_free else [tf0]
            out += [("AMIGO PID", kp, ki, kd, tf) for tf in filt]
    double = kd_free and model.integrators() >= 2
    shaped = _loop_shaping(model, Ts, pm, TD_RATIOS if kd_free else (0.0,), kd_free, tf_free, tf0,
                           TD_RATIOS_LEAD if double else ())
    if not shaped and kd_free:
        shaped = _loop_shaping(model, Ts, pm, TD_RATIOS_LEAD, kd_free, tf_free, tf0)
    return out + shaped


def _loop_shaping(model, Ts, pm, ratios, kd_free, tf_free, tf0, lead=()) -> list[tuple[str, float, float, float, float]]:
    """The loop-shaping family: at each crossover of the grid, each derivative ratio, filter
    and phase margin, the PI(D) whose loop has exactly that margin there.  At the crossovers
    below the lowest one that ``ratios`` admit, the ``lead`` ratios are tried instead (given
    for a plant with two or more integrators: a double integrator has too little phase at a
    slow crossover for the smaller leads, and under a saturating drive a slow crossover is
    where its fast designs are)."""
    out = []
    nyq = math.pi / Ts
    extra = N_EXTRA_PM if not kd_free else 1  # a derivative multiplies the family by its Td and Tf choices
    pms = [pm + (89.0 - pm) * i / (extra + 1) for i in range(extra + 1)] if pm < 89.0 else [pm]
    grid = [float(f * nyq) for f in np.geomspace(*CROSSOVER_RANGE, N_CROSSOVERS if not kd_free
                                                 else (2 * N_CROSSOVERS) // 3)]
    at = [_shaped_at(model, wc, pms, ratios, tf_free, tf0) for wc in grid]
    first = next((i for i, d in enumerate(at) if d), len(grid))
    for i, wc in enumerate(grid):
        out += at[i] if i >= first or not lead else _shaped_at(model, wc, pms, lead, tf_free, tf0)
    return out


def _shaped_at(model, wc, pms, ratios, tf_free, tf0) -> list[tuple[str, float, float, float, float]]:
    """The loop-shaping designs at crossover ``wc`` (rad/s) for each derivative ratio, filter and margin."""
    from eapopt.errors import DesignError
    from eapopt.tuning.rules import pm_at_crossover

    out = []
    for r in ratios:
        filt = [r / wc / n for n in FILTER_N] if (r and tf_free) else [tf0]
        for tf, target in ((tf, t) for tf in filt for t in pms):
            try:
                g = pm_at_crossover(model, wc, target, td_ratio=r, Tf=tf)
            except DesignError:
                g = None
            if g is not None:
                out.append((f"PM {target:.3g} at {wc / (2 * math.pi):.4g} Hz" + (f", Td wc={r:g}" if r else ""), *g, tf))
    return out


def gain_floors(points) -> dict[str, float]:
    """The lower ends of the Sobol box and where the pattern search lifts a variable from 0:
    a tenth of the smallest positive value among the classical designs (their scale is the
    plant's, not the bounds')."""
    out = {}
    for k in ("Kp", "Ki", "Kd", "Ka", "Tf"):
        vals = [g[k] for _lab, g in points if g.get(k, 0.0) > 0]
        if vals:
            out[k] = 0.1 * min(vals)
    return out


def classical_points(tp: TuningProblem) -> list[tuple[str, dict]]:
    """The classical starts of the module docstring for ``tp``'s structure, labelled."""
    pts = []
    for label, kp, ki, kd, tf in _linear_designs(tp):
        if not all(math.isfinite(v) for v in (kp, ki, kd, tf)) or kp < 0 or ki <= 0 or kd < 0:
            continue
        for ka in _ka_values(tp, kp, ki):
            pts.append((label, {"Kp": kp, "Ki": ki, "Kd": kd, "Ka": ka, "Tf": tf}))
    return pts


def _convex_point(tp: TuningProblem, say) -> list[tuple[str, dict]]:
    try:
        from eapopt.tuning.convex import convex_design

        cd = convex_design(tp.model, pm_deg=float(tp.constraints["pm_deg"]), bounds=tp.bounds,
                           u_min=tp.base.u_min, u_max=tp.base.u_max)
    except Exception as exc:  # noqa: BLE001 - a start we cannot build is only a start lost
        if say:
            say(f"convex start skipped ({exc})")
        return []
    gains = {g: getattr(cd.design, g) for g in GAINS}
    gains["Ka"] = tp.start_ka(gains["Kp"], gains["Ki"])
    return [("convex", gains)]


def _given_points(tp: TuningProblem, starts) -> list[tuple[str, dict]]:
    """Given gains (a ``"label"`` key names one); for a reverse-acting plant, given for the
    real plant: their magnitudes are the mirrored problem's gains."""
    out = []
    for i, s in enumerate(starts or ()):
        g = {k: v for k, v in dict(s).items() if k != "label"}
        if tp.direction < 0:
            g = {k: abs(v) if k in ("Kp", "Ki", "Kd") else v for k, v in g.items()}
        out.append((str(dict(s).get("label", f"given {i + 1}")), g))
    return out


def starting_points(tp: TuningProblem, starts: Sequence | None, n_random: int, n_sobol: int, convex_start: bool,
                    seed: int, classical: bool = True, say=None) -> tuple[list[tuple[str, dict]], dict]:
    """The multi-start's points, labelled: the paper design first (when its method applies
    to the plant), then the convex design (if asked), the given gains, the classical starts,
    ``n_random`` random points and ``n_sobol`` log-space Sobol points (more in a space of many
    free variables: :func:`~eapopt.tuning.screen.sobol_count`); and the variables'
    floors (:func:`gain_floors`, empty without classical starts)."""
    rng = np.random.default_rng(seed)
    points: list[tuple[str, dict]] = []
    paper, why = _paper_start(tp)
    if paper is None:
        if say:
            say(f"no paper start: the pole-cancellation design does not apply to this plant ({why})")
    else:
        points.append(("paper", paper))
    if convex_start:
        points += _convex_point(tp, say)
    points += _given_points(tp, starts)
    floors = None
    if classical:
        cps = classical_points(tp)
        points += cps
        floors = gain_floors(cps)
    ps = paper if paper is not None else _log_centre(tp)
    for i in range(n_random):
        if i % 2 == 0:  # uniform in the bounds
            points.append((f"random {i + 1}", tp.gains(rng.random(len(tp.free)))))
        else:  # log-normal around the paper design (Ka log-uniform over its range)
            g = {k: ps[k] * math.exp(rng.normal(0.0, 1.0)) for k in ("Kp", "Ki", "Kd")}
            lo_a, hi_a = tp.bounds["Ka"]
            a_lo = max(lo_a, 1e-4 * hi_a) if hi_a > 0 else 0.0
            g["Ka"] = math.exp(rng.uniform(math.log(a_lo), math.log(hi_a))) if hi_a > a_lo > 0 else lo_a
            points.append((f"random {i + 1}", g))
    for i, g in enumerate(sobol_log_points(tp, sobol_count(n_sobol, len(tp.free)), seed, floors)):
        points.append((f"sobol {i + 1}", g))
    if not points:
        raise TuningError("no starting point: the paper design does not apply to this plant and no random, "
                          "Sobol, given or convex start was asked for")
    return points, floors or {}
