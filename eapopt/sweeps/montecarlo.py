"""Monte-Carlo verification of a design over plants drawn from a fit's parameter covariance.

``monte_carlo(design, "model.json", draws=10_000, problem=...)`` draws plants from
N(theta, covariance) of the model file (and of each entry of its ``alternatives``, where the
fit found some; a model without a covariance is evaluated as it is), in chunks of ``chunk``
draws, one task per chunk on the executor.  Each draw is checked as a design is everywhere in
eapopt: :func:`eapopt.loop.stability_margins.margins` (closed-loop stability, phase margin, Ms) and,
when stable, :func:`eapopt.loop.evaluation.evaluate` on the problem's tuning scenarios (the worst
settling time).  Draws are not rejected when the drawn plant is unstable: the question is
whether the *loop* is.  Chunk ``c`` of source ``s`` draws with the seed
:func:`eapopt._util.executor.task_seed` of ``"verify/<s>/<c>"``, so the draws are the same on every
backend.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from eapopt._util.executor import Executor, Task, as_executor, peaks_text, run_all, task_seed, worker_peaks
from eapopt._util.numeric_range import NumberRange, checked_number
from eapopt.errors import DesignError, EapoptError, SweepError

__all__ = ["QUANTILES", "MonteCarloRow", "MonteCarloResult", "monte_carlo", "draw_sources", "draw_counts",
           "draws_text", "check_draws"]

#: The quantiles reported (fractions).
QUANTILES = (0.05, 0.5, 0.95)


@dataclass(frozen=True)
class _Source:
    label: str
    model: Any  # PolynomialModel
    cov: Any = None  # ModelCovariance, or None: the model as it is


def _alternative_sources(alts, where: str) -> list[_Source]:
    """The fit's alternatives (``FitResult.alternatives`` / the model JSON's ``alternatives``)."""
    from eapopt.models.polynomial import PolynomialModel, model_from_dict
    from eapopt.tuning.robust import ModelCovariance, model_covariance_from_dict

    out = []
    for i, a in enumerate(alts or (), 1):
        if isinstance(a, PolynomialModel):
            out.append(_Source(f"alternative {i}", a))
        elif hasattr(a, "covariance") and hasattr(a, "model"):  # a FitResult-like object
            cov = ModelCovariance(a.model, np.asarray(a.theta, float), np.asarray(a.covariance, float),
                                  tuple(a.parameter_names))
            out.append(_Source(f"alternative {i}", a.model, cov))
        elif hasattr(a, "model"):  # FitResult.alternatives: a minimum (no covariance of its own)
            out.append(_Source(f"alternative {i} ({getattr(a, 'start', '')})", a.model))
        elif isinstance(a, dict) and isinstance(a.get("model"), dict):  # eapopt fit --out's "alternatives"
            # {"start", "model": {...}} as fit writes it; with "covariance" and "parameter_names" in the
            # entry, its draws come from that covariance, else the model is checked as it is
            w = f"{where} alternatives[{i - 1}]"
            label = str(a.get("name") or f"alternative {i} ({a.get('start', '')})")
            if a.get("covariance") is not None and a.get("parameter_names"):
                cov = model_covariance_from_dict(dict(a["model"], covariance=a["covariance"],
                                                      parameter_names=a["parameter_names"]), where=w)
                out.append(_Source(label, cov.model, cov))
            else:
                out.append(_Source(label, model_from_dict(a["model"], where=w)))
        else:
            raise SweepError(f"{where}: alternative {i} has no model (write alternatives with eapopt fit --out)")
    return out


def draw_sources(model) -> tuple[_Source, ...]:
    """Where the draws come from: the model (its covariance) first, then its alternatives.

    ``model`` is a model JSON path (``eapopt fit --out``), a FitResult, or a
    :class:`eapopt.tuning.robust.ModelCovariance`.

    Raises
    ------
    TuningError
        A model file without a parameter covariance (and no alternatives to draw from).
    """
    import json
    import os

    from eapopt.tuning.robust import ModelCovariance, model_covariance_from_dict

    if isinstance(model, (str, os.PathLike)):
        from eapopt._util.files import read_json_file
        from eapopt.errors import ModelError

        d, p = read_json_file(model, ModelError, "model")
        try:
            alts = _alternative_sources(d.get("alternatives"), str(p))
        except (TypeError, ValueError, json.JSONDecodeError) as exc:
            raise SweepError(f"{p}: unreadable alternatives ({exc})") from None
        return (_Source("fitted model", model_covariance_from_dict(d, where=str(p)).model,
                        model_covariance_from_dict(d, where=str(p))), *alts)
    if isinstance(model, ModelCovariance):
        return (_Source("fitted model", model.model, model),)
    cov = ModelCovariance(model.model, np.asarray(model.theta, float), np.asarray(model.covariance, float),
                          tuple(model.parameter_names))
    return (_Source("fitted model", model.model, cov),
            *_alternative_sources(getattr(model, "alternatives", None), "the fit"))


def draw_counts(sources, draws: int) -> tuple[int, ...]:
    """How many plants each source gives: ``draws`` from a covariance, 1 (the model as it is)
    from a source without one.

    Parameters
    ----------
    sources : sequence
        :func:`draw_sources` of the model.
    draws : int
        Draws per source with a covariance.
    """
    return tuple(int(draws) if s.cov is not None else 1 for s in sources)


def draws_text(sources, draws: int) -> str:
    """The plants :func:`monte_carlo` checks, as many as it runs: ``"502 plants: 500 draws from the
    covariance of fitted model, 1 each from 2 alternatives without a covariance"``.

    Parameters
    ----------
    sources : sequence
        :func:`draw_sources` of the model.
    draws : int
        Draws per source with a covariance.
    """
    counts = draw_counts(sources, draws)
    parts = []
    for n, s in zip(counts, sources):
        if s.cov is not None:
            parts.append(f"{n} draw{'s' * (n != 1)} from the covariance of {s.label}")
    bare = [s for s in sources if s.cov is None]
    if bare:
        parts.append(f"1 each from {len(bare)} alternative{'s' * (len(bare) != 1)} without a covariance"
                     if len(bare) > 1 else f"1 from {bare[0].label} (no covariance)")
    total = sum(counts)
    return f"{total} plant{'s' * (total != 1)}: " + ", ".join(parts)


def _draw(source: _Source, rng, i: int):
    from eapopt.tuning.robust import model_from_theta

    if source.cov is None:
        return source.model
    th = rng.multivariate_normal(source.cov.theta, source.cov.covariance)
    return model_from_theta(source.model, source.cov.parameter_names, th, name=f"{source.label} draw {i}")


def _chunk(source: _Source, pid, scenarios, band: float, n: int, seed: int) -> dict[str, list]:
    """``n`` draws (a task): per draw stable, PM (deg), Ms and the worst settling time (s); nan = not built."""
    from eapopt.loop.evaluation import evaluate
    from eapopt.loop.stability_margins import margins

    rng = np.random.default_rng(seed)
    out: dict[str, list] = {"built": [], "stable": [], "pm_deg": [], "ms": [], "settling_s": []}
    failed = {"stable": False, "pm_deg": -math.inf, "ms": math.inf, "settling_s": math.inf if scenarios else math.nan}
    for i in range(n):
        try:
            plant = _draw(source, rng, i)
            mg = margins(plant, pid)
        except (EapoptError, ArithmeticError, np.linalg.LinAlgError):
            out["built"].append(False)
            for k, v in failed.items():
                out[k].append(v)
            continue
        out["built"].append(True)
        if not mg.closed_loop_stable:
            for k, v in failed.items():
                out[k].append(v)
            continue
        settle = math.nan
        if scenarios:
            try:
                with np.errstate(all="ignore"):
                    ev = evaluate(plant, pid, scenarios, band=band, load_gain=source.model)
                settle = max(max(m.settling_time_s for m in s.steps) for s in ev.scenarios)
            except DesignError:  # overflowed although the linear loop is stable (saturation): never settles
                settle = math.inf
        out["stable"].append(True)
        out["pm_deg"].append(float(mg.phase_margin_deg))
        out["ms"].append(float(mg.ms))
        out["settling_s"].append(float(settle))
    return out


def _quantiles(x: np.ndarray) -> tuple[float, ...]:
    x = x[~np.isnan(x)]
    # no interpolation: a settling time of inf (never settled) stays inf instead of making nan
    return tuple(float(np.quantile(x, q, method="inverted_cdf")) for q in QUANTILES) if x.size \
        else (math.nan,) * len(QUANTILES)


@dataclass(frozen=True)
class MonteCarloRow:
    """The draws of one source: the fraction of stable loops, and PM/Ms/settling quantiles over every draw.

    A draw whose loop is unstable (or whose plant cannot be built) is a failure with the worst
    metrics: PM -inf, Ms inf, settling inf; a stable loop that overflows on a scenario (a saturated
    runaway) never settles (inf).  No quantile is NaN except the settling time without scenarios
    (not measured).

    Attributes
    ----------
    source : str
        The source's label (the fit, or an alternative minimum).
    draws : int
        Plants drawn.
    not_built : int
        Draws whose plant or margins could not be computed (counted as failures).
    fraction_stable : float
        Fraction of draws with a stable closed loop.
    fraction_settled : float
        Fraction of draws stable and settled on every scenario.
    pm_deg, ms, settling_s : tuple of float
        The :data:`QUANTILES` of the phase margin (deg), Ms and the worst settling time (s).
    failed_chunks : tuple of str
        The errors of tasks that did not finish.
    """

    source: str
    draws: int
    not_built: int
    fraction_stable: float
    fraction_settled: float
    pm_deg: tuple[float, ...]
    ms: tuple[float, ...]
    settling_s: tuple[float, ...]
    failed_chunks: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        q = [f"q{round(100 * v):02d}" for v in QUANTILES]
        return {"source": self.source, "draws": self.draws, "not_built": self.not_built,
                "fraction_stable": self.fraction_stable, "fraction_settled": self.fraction_settled,
                "pm_deg": dict(zip(q, self.pm_deg)), "ms": dict(zip(q, self.ms)),
                "settling_s": dict(zip(q, self.settling_s)), "failed_chunks": list(self.failed_chunks)}


@dataclass(frozen=True)
class MonteCarloResult:
    """What :func:`monte_carlo` returns: one row per source, the raw per-draw arrays per source.

    Attributes
    ----------
    design : str
        The design's label.
    rows : tuple of MonteCarloRow
        One summary per source (the fit and each alternative minimum).
    samples : dict
        Source -> structured array of the per-draw values.
    scenarios : tuple of str
        The scenarios measured.
    band : float
        The settling band.
    seed : int
        The sweep seed.
    backend : str
        The executor that ran the chunks.
    time_s : float
        Wall time (s).
    worker_rss_mb : dict
        Peak resident memory per worker (MB).
    """

    design: str
    rows: tuple[MonteCarloRow, ...]
    samples: dict
    scenarios: tuple[str, ...]
    band: float
    seed: int
    backend: str
    time_s: float
    #: ``host:pid`` of each worker -> its peak resident memory (MB)
    worker_rss_mb: dict = field(default_factory=dict)

    def table(self) -> str:
        from eapopt._util.formatting import table

        def q(t):
            return "not measured" if all(math.isnan(v) for v in t) else " / ".join(f"{v:.4g}" for v in t)

        qs = "/".join(f"{round(100 * v)}" for v in QUANTILES)
        return table([(r.source, r.draws, r.not_built, f"{100 * r.fraction_stable:.2f}",
                       f"{100 * r.fraction_settled:.2f}", q(r.pm_deg), q(r.ms), q(r.settling_s)) for r in self.rows],
                     ("source", "draws", "not built", "stable %", "settled %", f"PM deg (q{qs})", f"Ms (q{qs})",
                      f"settling s (q{qs})"))

    def summary(self) -> str:
        n = sum(r.draws for r in self.rows)
        sc = ", ".join(self.scenarios) or "none (margins only)"
        return (f"Monte-Carlo verification of {self.design}: {n} plant draws ({self.backend}, {self.time_s:.1f} s); "
                f"scenarios: {sc}; band {100 * self.band:g} %; seed {self.seed}" + peaks_text(self.worker_rss_mb))

    def to_dict(self) -> dict[str, Any]:
        return {"design": self.design, "rows": [r.to_dict() for r in self.rows], "scenarios": list(self.scenarios),
                "band": self.band, "seed": self.seed, "backend": self.backend, "time_s": self.time_s,
                "quantiles": list(QUANTILES), "worker_rss_mb": dict(self.worker_rss_mb)}


def _row(source: _Source, parts: list[dict | None], errors: list[str]) -> tuple[MonteCarloRow, dict]:
    got = [p for p in parts if p is not None]
    arr = {k: np.concatenate([np.asarray(p[k], dtype=float) for p in got]) if got else np.zeros(0)
           for k in ("built", "stable", "pm_deg", "ms", "settling_s")}
    n = int(arr["built"].size)
    st = arr["stable"].astype(bool)
    settled = np.isfinite(arr["settling_s"]) & st
    row = MonteCarloRow(source.label, n, int(n - arr["built"].sum()), float(st.mean()) if n else math.nan,
                        float(settled.mean()) if n else math.nan, _quantiles(arr["pm_deg"]), _quantiles(arr["ms"]),
                        _quantiles(arr["settling_s"]), tuple(errors))
    return row, arr


#: Memory per draw (bytes): the five results kept per drawn plant, and the concatenation's copy.
DRAW_BYTES = 2 * 5 * 8
#: Memory per task (bytes): the task with its design, scenarios and source, and its outcome.
CHUNK_BYTES = 64 * 1024


def check_draws(sources, draws: int, chunk: int) -> None:
    """Refuse draw counts whose results, or whose tasks, would not fit in memory (one line, at once).

    Parameters
    ----------
    sources : sequence
        The sources of :func:`draw_sources` (a source without a covariance is drawn once).
    draws : int
        Draws per source.
    chunk : int
        Draws per task.

    Raises
    ------
    ResourceError
        The draws' results or their tasks would need more memory than the machine has.
    """
    from eapopt._util.memory_budget import check_count

    drawn = [draws if s.cov is not None else 1 for s in sources]
    check_count(sum(drawn), f"--draws {draws} x {len(sources)} source(s)", bytes_each=DRAW_BYTES)
    n_tasks = sum(-(-n // chunk) for n in drawn)
    check_count(n_tasks, f"--draws {draws} in chunks of {chunk}: {n_tasks} tasks", bytes_each=CHUNK_BYTES)


def monte_carlo(design, model, *, draws: int, problem=None, scenarios: Sequence | None = None,
                band: float | None = None, executor: Executor | None = None, seed: int = 0, chunk: int = 250,
                progress: bool = False) -> MonteCarloResult:
    """Verify ``design`` on ``draws`` plants from ``model``'s covariance (and per alternative).

    Parameters
    ----------
    design : PID, design JSON path, or anything :func:`eapopt.loop.pid.as_pid` takes
    model : model JSON path, FitResult or ModelCovariance
    draws : int
        Draws per source (>= 1).
    problem : Problem or path, optional
        Its tuning scenarios (and band) measure the settling time; ``scenarios``/``band`` override.
    executor, seed, chunk :
        Where the chunks run; the sweep seed; draws per task.
    scenarios : sequence of Scenario, optional
        The scenarios to measure (default the problem's tuning scenarios).
    band : float, optional
        The settling band (default the problem's).
    progress : bool
        Print one line per finished chunk on stderr.

    Raises
    ------
    SweepError
        ``draws`` or ``chunk`` below 1.
    DesignError
        The design's Ts differs from the model's.
    """
    from eapopt.loop.pid import as_pid

    t0 = time.perf_counter()
    for what, v in (("draws", draws), ("chunk", chunk)):
        checked_number(v, f"--{what}", SweepError, NumberRange(1, integer=True))
    pid = as_pid(design)
    if problem is not None and not hasattr(problem, "tuning"):
        from eapopt.problem.problem_file import load_problem

        problem = load_problem(problem)
    scen = tuple(scenarios) if scenarios is not None else (problem.tuning_scenarios if problem is not None else ())
    band = float(band if band is not None else (problem.tuning.band if problem is not None else 0.02))
    sources = draw_sources(model)
    for s in sources:
        if abs(s.model.Ts - pid.Ts) > 1e-9 * pid.Ts:
            raise DesignError(f"the design's Ts = {pid.Ts:g} s differs from the model's ({s.label}) Ts = {s.model.Ts:g} s")
    check_draws(sources, int(draws), int(chunk))
    tasks, owner = [], []
    for si, (s, n_s) in enumerate(zip(sources, draw_counts(sources, draws))):
        for c, k0 in enumerate(range(0, n_s, int(chunk))):
            key = f"verify/{s.label}/{c}"
            tasks.append(Task(key, _chunk, {"source": s, "pid": pid, "scenarios": scen, "band": band,
                                            "n": min(int(chunk), n_s - k0), "seed": task_seed(key, seed)}))
            owner.append(si)
    outs = run_all(tasks, executor, label="eapopt verify", progress=progress, noun="chunks of draws")
    rows, samples = [], {}
    for si, s in enumerate(sources):
        mine = [o for o, w in zip(outs, owner) if w == si]
        row, arr = _row(s, [o.value if o.ok else None for o in mine], [f"{o.key}: {o.error}" for o in mine if not o.ok])
        rows.append(row)
        samples[s.label] = arr
    return MonteCarloResult(pid.label, tuple(rows), samples, tuple(getattr(x, "name", str(x)) for x in scen), band,
                            seed, as_executor(executor).describe(), time.perf_counter() - t0, worker_peaks(outs))
