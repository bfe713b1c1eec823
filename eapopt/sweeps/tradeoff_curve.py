"""Trade-off curves: one verified tuning per value of a constraint's limit.

``tradeoff(problem, vary="ms=1.2:2.0:9")`` tunes the problem once for every value of one key
of its ``[constraints]`` table (the others as the file says), each point a full
:func:`eapopt.tune` with exact verification, run on an :mod:`eapopt._util.executor` backend.  The
result lists, per point, the verified objective (the settling time for the settling
objective), the value the design reaches of the varied quantity, the margins and the gains;
a point the tuning refuses (infeasible, say) is a point with its reason.  The physical limit
(no input within the drive limits settles sooner, :func:`eapopt.tuning.limits.physical_limit`)
is the floor every point sits on.  Nothing here knows the paper: marking a reference design
is the caller's (:func:`measure_design`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from eapopt._util.executor import Executor, Task, as_executor, peaks_text, run_all, task_seed, worker_peaks
from eapopt.errors import EapoptError, SweepError
from eapopt.sweeps.store import TaskStore, signature
from eapopt.tuning.constraints import CONSTRAINT_KEYS, constraint_unit
from eapopt.tuning.options import check_tune_options

__all__ = ["VARY", "Vary", "parse_vary", "TradeoffPoint", "TradeoffResult", "tradeoff", "measure_design"]

#: ``--vary`` names: name -> (the problem's ``[constraints]`` key, the verified check's key in
#: :data:`eapopt.tuning.constraints.CONSTRAINT_KEYS`).  Any other ``[constraints]`` key may be
#: varied by its own name when it is listed in :data:`CHECK_OF`.
#: ``drive-noise`` is the rms drive from sensor noise (``drive_noise_rms``, input unit; the
#: problem must carry a sensor-noise level), ``noise-gain`` the noise gain max|KS| (input per
#: output unit).
VARY = {
    "ms": ("ms_max", "ms"),
    "mt": ("mt_max", "mt"),
    "pm": ("pm_deg", "pm_deg"),
    "gm": ("gm_db", "gm_db"),
    "delay-margin": ("delay_margin_samples", "delay_margin_samples"),
    "drive-noise": ("drive_noise_rms", "drive_noise_rms"),
    "noise-gain": ("noise_gain_max", "noise_gain"),
    "overshoot": ("overshoot_max_pct", "overshoot_pct"),
    "peak-u": ("peak_u_max", "peak_u"),
}
#: ``[constraints]`` key -> the key of the check that verifies it.
CHECK_OF = {key: check for key, check in VARY.values()}
#: A point is flagged when a tighter limit reached an objective lower by more than this fraction.
DOMINANCE_RTOL = 0.01
#: The ``[constraints]`` keys that are lower limits (a larger value is tighter); the rest are upper limits.
LOWER_LIMITS = ("pm_deg", "gm_db", "delay_margin_samples")


@dataclass(frozen=True)
class Vary:
    """What a trade-off varies: a ``[constraints]`` key and its values (strictly monotone)."""

    name: str
    key: str
    values: tuple[float, ...]
    #: The plant's (input, output) units, for the unit of a limit such as the noise gain.
    units: tuple[str, str] = ("", "")

    @property
    def check(self) -> str:
        return CHECK_OF[self.key]

    @property
    def label(self) -> str:
        """E.g. ``"Ms"``, ``"phase margin"`` (from :data:`CONSTRAINT_KEYS`)."""
        return CONSTRAINT_KEYS[self.check][0]

    @property
    def unit(self) -> str:
        return constraint_unit(self.check, self.units).strip()

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "key": self.key, "values": list(self.values), "label": self.label,
                "unit": self.unit}


def _floats(texts: Sequence[str], bad: str) -> list[float]:
    try:
        return [float(t) for t in texts]
    except ValueError:
        raise SweepError(bad) from None


#: Memory a trade-off holds per point besides its horizon: the task, the tuned point's record and
#: design file (bytes).
POINT_BYTES = 64 * 1024
#: Memory a point holds per sample of the problem's horizon (one double: the sampled scenarios a
#: task carries to a worker and back).
POINT_BYTES_PER_SAMPLE = 8


def _point_bytes(problem) -> float:
    """Memory per point (bytes): :data:`POINT_BYTES` plus one double per sample of the scenarios."""
    n = 0
    for sc in getattr(problem, "scenarios", ()):
        try:
            n += int(sc.reference.n_samples(problem.controller.Ts))
        except (AttributeError, TypeError, ValueError):
            continue
    return POINT_BYTES + POINT_BYTES_PER_SAMPLE * n


def _range_values(name: str, spec: str, point_bytes: float = POINT_BYTES) -> list[float]:
    """``LO:HI:N`` (N evenly spaced values) or ``V1,V2,...``; N checked against the memory first."""
    from eapopt._util.memory_budget import check_count

    bad = f"--vary {name}={spec}: give LO:HI:N (e.g. {name}=1.2:2.0:9) or V1,V2,..."
    if ":" not in spec:
        vals = _floats([v for v in spec.split(",") if v.strip()], bad)
        if not vals:
            raise SweepError(f"--vary {name}=: the range is empty")
        return vals
    parts = spec.split(":")
    if len(parts) != 3:
        raise SweepError(bad)
    lo, hi = _floats(parts[:2], bad)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise SweepError(f"--vary {name}={spec}: LO and HI must be finite numbers")
    n = parts[2].strip()
    if not n.lstrip("-").isdigit():
        raise SweepError(f"--vary {name}={spec}: the number of points N must be a whole number, got {n!r}")
    n = int(n)
    if n < 1:
        raise SweepError(f"--vary {name}={spec}: the range is empty (N = {n} points)")
    if n == 1 and lo != hi:
        raise SweepError(f"--vary {name}={spec}: one point needs LO = HI (or give N >= 2)")
    check_count(n, f"--vary {name}={spec}: {n} points", bytes_each=point_bytes)
    return [float(v) for v in np.linspace(lo, hi, n)]


def _checked_values(name: str, key: str, vals: Sequence[float], integer: bool) -> tuple[float, ...]:
    vals = [float(v) for v in vals]
    if not vals:
        raise SweepError(f"--vary {name}: the range is empty")
    if not all(math.isfinite(v) for v in vals):
        raise SweepError(f"--vary {name}: the values must be finite, got {vals}")
    if any(v < 0 for v in vals):
        raise SweepError(f"--vary {name}: {key} limits are non-negative, got {min(vals):g}")
    d = np.diff(vals)
    if len(vals) > 1 and not (np.all(d > 0) or np.all(d < 0)):
        raise SweepError(f"--vary {name}: the values are not strictly monotone "
                         f"({', '.join(f'{v:g}' for v in vals)})")
    if integer:
        if any(v != round(v) for v in vals):
            raise SweepError(f"--vary {name}: {key} is a whole number of samples, got "
                             f"{', '.join(f'{v:g}' for v in vals)}")
        return tuple(float(int(round(v))) for v in vals)
    return tuple(vals)


def _integer_key(problem, key: str) -> bool:
    """Whether a ``[constraints]`` key is an integer (its dataclass field says ``int``)."""
    f = getattr(type(problem.constraints), "__dataclass_fields__", {}).get(key)
    return f is not None and "int" in str(f.type).replace(" ", "").split("|")


def parse_vary(vary, problem) -> Vary:
    """A :class:`Vary` from ``"NAME=LO:HI:N"``, ``"NAME=V1,V2,..."``, ``(NAME, values)`` or a Vary.

    ``NAME`` is a key of :data:`VARY` (``ms``, ``delay-margin``, ``drive-noise``, ``noise-gain``...) or a
    ``[constraints]`` key of the problem (``ms_max``...).

    Raises
    ------
    SweepError
        Unknown name, a key the problem has no constraint for (or ``drive-noise`` without a
        sensor-noise level), an empty or non-monotone
        range, non-integer values of an integer key.
    """
    if isinstance(vary, Vary):
        name, vals = vary.name, vary.values
    elif isinstance(vary, str):
        name, eq, spec = vary.partition("=")
        name = name.strip()
        if not eq:
            raise SweepError(f"--vary {vary!r}: give NAME=LO:HI:N, e.g. ms=1.2:2.0:9")
        vals = None
    else:
        try:
            name, vals = vary
        except (TypeError, ValueError):
            raise SweepError(f"vary must be 'NAME=LO:HI:N' or (name, values), got {vary!r}") from None
    known = problem.constraints.to_dict()
    key = VARY[name][0] if name in VARY else name
    if key not in CHECK_OF or key not in known:
        names = [n for n, (k, _) in VARY.items() if k in known]
        raise SweepError(f"--vary {name!r}: not a constraint that can be varied; use one of {', '.join(names)} "
                         f"(or its [constraints] key)")
    if key == "drive_noise_rms" and problem.noise_std is None:
        raise SweepError(f"--vary {name!r}: the drive noise needs the sensor noise; give [plant] noise_std in the "
                         "problem file (or a model with a noise variance), or vary noise-gain (max|KS|)")
    if vals is None:
        vals = _range_values(name, spec.strip(), _point_bytes(problem))
    return Vary(name, key, _checked_values(name, key, vals, _integer_key(problem, key)),
                tuple(getattr(problem.model, "units", ("", ""))))


@dataclass(frozen=True)
class TradeoffPoint:
    """One point of the curve: the limit, and what the verified tuning reached under it.

    ``refusal`` is the reason a tuning was refused (an eapopt error: infeasible, say);
    ``error`` a task that failed outright.  ``design_file`` is the design JSON of the point
    (``eapopt tradeoff --out-design``), None without a design.
    """

    value: float
    verified: bool
    objective_value: float
    achieved: float
    pm_deg: float
    ms: float
    gains: Mapping[str, float] = field(default_factory=dict)
    design_file: Mapping[str, Any] | None = None
    refusal: str = ""
    error: str = ""
    time_s: float = 0.0
    #: The limit of the (tighter) point whose design started this point's second tuning, or None.
    warm_start: float | None = None

    @property
    def status(self) -> str:
        return "verified" if self.verified else ("error" if self.error else ("refused" if self.refusal else "failed"))

    @property
    def note(self) -> str:
        return self.error or self.refusal

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "status": self.status, "verified": self.verified,
                "objective_value": self.objective_value, "achieved": self.achieved, "pm_deg": self.pm_deg,
                "ms": self.ms, "gains": dict(self.gains), "design_file": self.design_file,
                "refusal": self.refusal, "error": self.error, "time_s": self.time_s, "warm_start": self.warm_start}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TradeoffPoint":
        f = float
        return cls(f(d["value"]), bool(d["verified"]), f(d["objective_value"]), f(d["achieved"]), f(d["pm_deg"]),
                   f(d["ms"]), {k: f(v) for k, v in dict(d.get("gains") or {}).items()}, d.get("design_file"),
                   str(d.get("refusal", "")), str(d.get("error", "")), f(d.get("time_s", 0.0)),
                   None if d.get("warm_start") is None else f(d["warm_start"]))


def _achieved(check: str, checks: Sequence[Mapping[str, Any]], margins=None) -> float:
    """The design's value of a verified quantity on the nominal plant: the worst over its checks
    (the whole-sample delay from ``margins`` when no delay check was made, a limit of 0)."""
    vals = [(float(c["value"]), c["sense"]) for c in checks if c["key"] == check and c["plant"] == "nominal"
            and math.isfinite(float(c["value"]))]
    if not vals:
        if check == "delay_margin_samples" and margins is not None:
            return float(margins.max_stable_delay_samples)
        return math.nan
    return min(v for v, _ in vals) if vals[0][1] == ">=" else max(v for v, _ in vals)


def _tune_point(problem, key: str, value: float, integer: bool, objective, seed: int,
                options: Mapping[str, Any], warm_start: float | None = None) -> TradeoffPoint:
    """One point (a task): :func:`eapopt.tune` with ``key = value``; an eapopt error is a refusal."""
    from eapopt.tuning import tune
    from eapopt.tuning.tuning_problem import GAINS

    t0 = time.perf_counter()
    nan = math.nan
    try:
        r = tune(problem, objective, constraints={key: int(value) if integer else float(value)}, seed=seed,
                 progress=False, **dict(options))
    except EapoptError as exc:
        return TradeoffPoint(float(value), False, math.inf, nan, nan, nan, refusal=str(exc),
                             time_s=time.perf_counter() - t0)
    design_file = r.design_record()  # what eapopt tune --out writes
    mg = r.margins[0]
    gains = {k: float(getattr(r.design, k)) for k in GAINS} | r.tuned_options()
    return TradeoffPoint(float(value), bool(r.success), float(r.objective_value),
                         _achieved(CHECK_OF[key], r.checks, mg), float(mg.phase_margin_deg), float(mg.ms), gains,
                         design_file, "" if r.success else r.message, "", time.perf_counter() - t0, warm_start)


@dataclass(frozen=True)
class TradeoffResult:
    """What :func:`tradeoff` returns: the points in the order of the varied values.

    Attributes
    ----------
    problem : str
        The problem's name.
    vary : Vary
        The varied constraint and its values.
    objective : str
        The objective every point minimises.
    points : tuple of TradeoffPoint
        One verified tuning per value.
    physical_limit_s : float or None
        The scenario's physical limit (s), when it was computed.
    backend : str
        The executor that ran the points (serial, local, dask).
    time_s : float
        Wall time of the sweep (s).
    resumed : int
        Points read back from the records of an earlier run.
    worker_rss_mb : mapping
        Peak resident memory per worker (MB).
    physical_limit_note : str
        Why the physical limit is not exact or not given (an LP without a certificate); ``""`` when it is.
    """

    problem: str
    vary: Vary
    objective: str
    points: tuple[TradeoffPoint, ...]
    physical_limit_s: float | None
    backend: str
    time_s: float
    resumed: int = 0
    #: ``host:pid`` of each worker -> its peak resident memory (MB)
    worker_rss_mb: Mapping[str, float] = field(default_factory=dict)
    #: Why the physical limit is not exact or has no certificate ("" when it is exact)
    physical_limit_note: str = ""

    @property
    def failures(self) -> tuple[TradeoffPoint, ...]:
        """Points without a verified design (refused or failed tasks)."""
        return tuple(p for p in self.points if not p.verified)

    def point_at(self, value: float) -> TradeoffPoint:
        """The point whose limit is nearest ``value``."""
        return min(self.points, key=lambda p: abs(p.value - float(value)))

    def best(self) -> TradeoffPoint | None:
        """The verified point of the lowest objective (the tighter limit on a tie), or None."""
        ok = [p for p in self.points if p.verified]
        return min(ok, key=lambda p: p.objective_value) if ok else None

    def dominated(self, rtol: float = DOMINANCE_RTOL) -> dict[int, int]:
        """Point index -> the index of a point with a *tighter* limit and a verified objective lower
        by more than ``rtol`` (default :data:`DOMINANCE_RTOL`; the second round re-tunes with 0).

        Such a design also meets the looser limit, so the tuning at the looser point stopped in a
        worse local minimum (the multi-start is local, and its seed differs per point): the table
        says so rather than hiding it.
        """
        lower = self.vary.key in LOWER_LIMITS
        out = {}
        for i, p in enumerate(self.points):
            if not p.verified:
                continue
            tighter = [j for j, q in enumerate(self.points) if q.verified
                       and (q.value > p.value if lower else q.value < p.value)
                       and q.objective_value < (1.0 - rtol) * p.objective_value]
            if tighter:
                out[i] = min(tighter, key=lambda j: self.points[j].objective_value)
        return out

    def rows(self) -> list[tuple]:
        dom = self.dominated()
        notes = [p.note or (f"a tighter limit ({self.points[dom[i]].value:g}) reached "
                            f"{self.points[dom[i]].objective_value:.4g}" if i in dom else
                            (f"re-tuned from the design at {p.warm_start:g}" if p.warm_start is not None else ""))
                 for i, p in enumerate(self.points)]
        return [(p.value, p.status, p.objective_value, p.achieved, p.pm_deg, p.ms,
                 p.gains.get("Kp", math.nan), p.gains.get("Ki", math.nan), p.gains.get("Kd", math.nan),
                 p.gains.get("Ka", math.nan), note) for p, note in zip(self.points, notes)]

    def headers(self) -> tuple[str, ...]:
        u = f" ({self.vary.unit})" if self.vary.unit else ""
        obj = "settling (s)" if self.objective == "settling" else self.objective
        return (f"{self.vary.key}", "status", obj, f"reached: {self.vary.label}{u}", "PM (deg)", "Ms",
                "Kp", "Ki", "Kd", "Ka", "note")

    def table(self) -> str:
        from eapopt._util.formatting import table

        return table(self.rows(), self.headers())

    def markdown(self) -> str:
        """The table in Markdown (numbers to 4 significant digits)."""
        from eapopt._util.formatting import fmt, md_cell

        hdr = self.headers()
        lines = ["| " + " | ".join(md_cell(h) for h in hdr) + " |", "|" + "---|" * len(hdr)]
        lines += ["| " + " | ".join(md_cell(fmt(v) if isinstance(v, float) else v) for v in r) + " |"
                  for r in self.rows()]
        return "\n".join(lines) + "\n"

    def _repr_html_(self) -> str:
        """The summary, the table and the figure (physical limit marked) as HTML, for a notebook."""
        from eapopt._util.formatting import html_block, html_figure, html_table
        from eapopt.sweeps.plotting import plot_tradeoff

        fig = plot_tradeoff(self)
        return html_block(self.summary(timing=False), (), [html_table(self.rows(), self.headers()), html_figure(fig)])

    def csv(self) -> str:
        """The table as CSV (full precision)."""
        def cell(v) -> str:
            t = f"{v:.10g}" if isinstance(v, float) else str(v)
            return '"' + t.replace('"', '""') + '"' if any(c in t for c in ',"\n') else t

        return ",".join(self.headers()) + "\n" + "".join(",".join(cell(v) for v in r) + "\n" for r in self.rows())

    def summary(self, timing: bool = True) -> str:
        """One line: what was varied, how many points were verified, the physical limit; with
        ``timing`` also the backend, the wall time and the workers' peak memory."""
        lim = "" if self.physical_limit_s is None else f"; physical limit {self.physical_limit_s:.4g} s"
        if self.physical_limit_note:
            lim += f" ({self.physical_limit_note})" if lim else f"; physical limit: {self.physical_limit_note}"
        n_ok = sum(p.verified for p in self.points)
        head = (f"trade-off of {self.problem!r}: {self.objective} against {self.vary.key} over "
                f"{len(self.points)} values ({n_ok} verified, {len(self.points) - n_ok} without a design){lim}")
        if not timing:
            return head
        return (head + f"; {self.backend}, {self.time_s:.1f} s" + (f", {self.resumed} resumed" if self.resumed else "")
                + peaks_text(self.worker_rss_mb))

    def to_dict(self) -> dict[str, Any]:
        return {"problem": self.problem, "vary": self.vary.to_dict(), "objective": self.objective,
                "points": [p.to_dict() for p in self.points], "physical_limit_s": self.physical_limit_s,
                "physical_limit_note": self.physical_limit_note,
                "backend": self.backend, "time_s": self.time_s, "resumed": self.resumed,
                "worker_rss_mb": dict(self.worker_rss_mb)}


#: The keyword arguments of :func:`eapopt.tune` that shape the tuning problem itself.
_PROBLEM_OPTIONS = ("structure", "band", "pm_deg", "model", "plants", "plant_names", "scenarios", "bounds",
                    "aggregate", "robust_aggregate", "noise_std")


def _tuning_problem(problem, objective, options: Mapping[str, Any]):
    """The tuning problem every point shares (checked before any point runs: a problem the
    tuning refuses whatever the limit, e.g. a scenario the objective does not measure, fails once)."""
    from eapopt.tuning.tuning_problem import make_tuning_problem

    return make_tuning_problem(problem, objective=objective,
                               **{k: options[k] for k in _PROBLEM_OPTIONS if k in options})


def _physical_limit(tp) -> tuple[float | None, str]:
    """The worst scenario's proven physical limit (s) when the objective is the worst-case
    settling time (None without any proof), and a note when it is not exact (an LP that
    was not solved: "no certificate" and why)."""
    from eapopt.tuning.limits import limit_report

    if tp.objective != "settling":
        return None, ""
    tp = tp.real()
    values, notes = limit_report(tp.model, tp.scenarios, tp.band)
    note = "; ".join(f"{k}: {v}" for k, v in notes.items())
    return (float(max(values.values())) if values else None), note


def tradeoff(problem, vary, *, objective=None, executor: Executor | None = None, seed: int = 0,
             tune_options: Mapping[str, Any] | None = None, with_limit: bool = True,
             store: TaskStore | None = None, progress: bool = False) -> TradeoffResult:
    """One verified :func:`eapopt.tune` per value of a constraint's limit.

    Parameters
    ----------
    problem : Problem or path
    vary : str, (name, values) or Vary
        ``"ms=1.2:2.0:9"``, ``"delay-margin=0:3:4"``, ``("ms_max", [1.2, 1.5])``: see :func:`parse_vary`.
    objective : optional
        Overrides the problem's (as :func:`eapopt.tune`).
    executor : Executor, optional
        Where the points run (:func:`eapopt._util.executor.make_executor`); default serial.
    seed : int
        The sweep seed; each point's tuning seed is :func:`eapopt._util.executor.task_seed` of its key.
    tune_options : dict, optional
        More keyword arguments of :func:`eapopt.tune` (``n_sobol``, ``bounds``..., or the option objects
        ``search=SearchOptions(...)``, ``solver=``, ``verification=``; checked before any task starts).
    with_limit : bool
        Compute the physical limit (settling objective only; in this process).
    store : TaskStore, optional
        Per-point records (written as each point ends; with ``resume``, matching ones are reused).
    progress : bool
        Progress on stderr.

    Raises
    ------
    SweepError
        A bad ``vary`` (see :func:`parse_vary`).
    """
    t0 = time.perf_counter()
    if not hasattr(problem, "tuning"):
        from eapopt.problem.problem_file import load_problem

        problem = load_problem(problem)
    v = parse_vary(vary, problem)
    options = dict(tune_options or {})
    check_tune_options(options)
    for bad in ("constraints", "seed", "progress"):
        if bad in options:
            raise SweepError(f"tune_options cannot set {bad!r} (the trade-off sets it per point)")
    tp = _tuning_problem(problem, objective, options)
    points: list[TradeoffPoint | None] = [None] * len(v.values)
    integer = _integer_key(problem, v.key)
    tasks, where, sigs = [], [], {}
    base = {"problem": problem.to_dict(), "objective": objective, "options": options, "seed": seed, "key": v.key}
    for i, val in enumerate(v.values):
        key = f"tradeoff/{problem.name}/{v.key}={val:.12g}"
        sigs[i] = signature(base, val)
        rec = store.load(key, sigs[i]) if store is not None else None
        if rec is not None:
            points[i] = TradeoffPoint.from_dict(rec)
            continue
        tasks.append(Task(key, _tune_point, {"problem": problem, "key": v.key, "value": val, "integer": integer,
                                             "objective": objective, "seed": task_seed(key, seed),
                                             "options": options}))
        where.append(i)

    def done(j: int, out) -> None:
        i = where[j]
        pt = out.value if out.ok else TradeoffPoint(v.values[i], False, math.inf, math.nan, math.nan, math.nan,
                                                   error=out.error, time_s=out.time_s)
        points[i] = pt
        if store is not None and out.ok:  # a crashed task is retried by the next --resume
            store.save(out.key, sigs[i], pt.to_dict())

    outs = run_all(tasks, executor, label=f"eapopt tradeoff ({v.key})", progress=progress, on_done=done,
                   noun="points", resumable=store is not None)
    first = _result(problem, v, objective, points, None, executor, t0, len(v.values) - len(tasks), outs)
    points, outs2 = _warm_round(first, problem, objective, integer, seed, options, executor, store, progress)
    limit, note = _physical_limit(tp) if with_limit else (None, "")
    return _result(problem, v, objective, points, limit, executor, t0, len(v.values) - len(tasks),
                   tuple(outs) + tuple(outs2), note)


def _result(problem, v, objective, points, limit, executor, t0, resumed, outs, note: str = "") -> TradeoffResult:
    return TradeoffResult(problem.name, v, _objective_name(problem, objective), tuple(points), limit,
                          as_executor(executor).describe(), time.perf_counter() - t0,
                          resumed=resumed, worker_rss_mb=worker_peaks(outs), physical_limit_note=note)


def _warm_round(first: TradeoffResult, problem, objective, integer: bool, seed: int, options, executor,
                store: TaskStore | None, progress: bool):
    """Second round: a point that a tighter limit beats is tuned again from that point's design.

    The tighter point's design meets the looser limit too (every other constraint is the same),
    so the re-tuned point, whose screen verifies that start, ends at least as good: the curve is
    monotone in the limit.  Returns (points, outcomes of the new tasks).
    """
    points = list(first.points)
    dom = first.dominated(rtol=0.0)  # any lower tighter point: the curve must not rise as the limit loosens
    if not dom:
        return points, ()
    v = first.vary
    tasks, where, sigs = [], [], {}
    for i, j in sorted(dom.items()):
        start = dict(points[j].gains)
        key = f"tradeoff/{problem.name}/{v.key}={v.values[i]:.12g}/from={v.values[j]:.12g}"
        sigs[i] = signature({"problem": problem.to_dict(), "objective": objective, "options": options,
                             "seed": seed, "key": v.key, "start": start}, v.values[i])
        rec = store.load(key, sigs[i]) if store is not None else None
        if rec is not None:
            points[i] = _better(points[i], TradeoffPoint.from_dict(rec))
            continue
        opts = dict(options, starts=list(options.get("starts") or ()) + [start])
        tasks.append(Task(key, _tune_point, {"problem": problem, "key": v.key, "value": v.values[i],
                                             "integer": integer, "objective": objective,
                                             "seed": task_seed(key, seed), "options": opts,
                                             "warm_start": v.values[j]}))
        where.append(i)

    def done(k: int, out) -> None:
        i = where[k]
        if out.ok:
            points[i] = _better(points[i], out.value)
            if store is not None:
                store.save(out.key, sigs[i], out.value.to_dict())

    outs = run_all(tasks, executor, label=f"eapopt tradeoff ({v.key}, re-tuned from tighter points)",
                   progress=progress, on_done=done, noun="re-tuned points", resumable=store is not None)
    return points, outs


def _better(old: TradeoffPoint, new: TradeoffPoint) -> TradeoffPoint:
    """The re-tuned point when it is verified and lower, else the first one."""
    return new if new.verified and new.objective_value < old.objective_value else old


def _objective_name(problem, objective) -> str:
    if objective is None:
        return problem.tuning.objective
    return objective if isinstance(objective, str) else "weighted"


def measure_design(problem, vary, pid, *, objective=None) -> tuple[float, float]:
    """(value of the varied quantity, objective) of a given design on the problem, verified exactly.

    For marking a reference design on the curve (the CLI marks the paper's design when the plant
    is the paper's).  The quantity is measured with the constraint imposed at the range's last
    non-zero value (so that its check is made); the objective as :func:`eapopt.tune` scores it.
    """
    from eapopt.tuning.constraints import verify_design
    from eapopt.tuning.objectives import objective_value
    from eapopt.tuning.tuning_problem import make_tuning_problem

    v = vary if isinstance(vary, Vary) else parse_vary(vary, problem)
    probe = next((x for x in reversed(v.values) if x), 1.0)
    probe = int(probe) if _integer_key(problem, v.key) else probe
    tp = make_tuning_problem(problem, objective=objective, constraints={v.key: probe})
    pvs, checks = verify_design(tp, pid)
    return _achieved(v.check, [c.to_dict() for c in checks], pvs[0].margins), float(objective_value(tp, pvs))
