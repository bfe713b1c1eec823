"""Compare designs side by side: :func:`compare` -> :class:`Comparison`.

Every number in a comparison comes from :func:`eapopt.loop.evaluation.evaluate` (exact
saturated simulation + loop margins) and :mod:`eapopt.loop.noise` (the rms drive from
sensor noise), for the nominal model and, optionally, for a set of perturbed plants
(robustness columns: min / median / max).  A design is ``verified`` on a scenario when
every constraint holds (:mod:`eapopt.tuning.constraints`, the checks the tuning
verifies): a problem's ``[constraints]`` with its default drive-noise limit, or without
a problem the phase margin ``pm_min``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from eapopt._util.files import atomic_write_text, ensure_writable_dir
from eapopt.errors import DesignError
from eapopt.loop.evaluation import Evaluation, evaluate
from eapopt.loop.pid import PID, as_pid
from eapopt.models.polynomial import PolynomialModel, as_model
from eapopt.report.levels import level_cells, scenario_levels

__all__ = ["Comparison", "compare", "loop_figures", "loop_frequency_response", "COLUMNS", "PM_MIN_DEFAULT",
           "verified_against", "bode_band"]

#: Table columns: (key, header, unit); ``{u}`` is the plant's input unit (:meth:`Comparison.columns`).
#: The ``*_abs`` columns (absolute levels, :mod:`eapopt.report.levels`) replace ``peak_u`` when a design
#: or the model has an operating point; without one they are left out.
COLUMNS = (
    ("design", "design", ""),
    ("scenario", "scenario", ""),
    ("from_abs", "from", "{y} abs"),
    ("setpoint_abs", "set-point", "{y} abs"),
    ("u_low_abs", "u low", "{u} abs"),
    ("u_high_abs", "u high", "{u} abs"),
    ("overshoot_pct", "overshoot", "%"),
    ("settling_time_s", "settling 2%", "s"),
    ("settling_time_5pct_s", "settling 5%", "s"),
    ("rise_time_s", "rise", "s"),
    ("peak_time_s", "peak time", "s"),
    ("effort", "effort", "{u} s"),
    ("peak_u", "peak abs(u)", "{u}"),
    ("time_saturated_s", "saturated", "s"),
    ("tracking_rms", "tracking rms", "{y}"),
    ("peak_deviation", "load peak deviation", "{y}"),
    ("phase_margin_deg", "PM", "deg"),
    ("crossover_hz", "crossover", "Hz"),
    ("gain_margin_db", "GM", "dB"),
    ("ms", "Ms", ""),
    ("drive_noise_rms", "drive noise", "{u} rms"),
    ("delay_margin_samples", "delay margin", "samples"),
    ("max_stable_delay_samples", "delay tolerated", "whole samples"),
    ("verified", "verified", ""),
)
_ROBUST_KEYS = ("settling_time_s", "overshoot_pct", "phase_margin_deg")
_LEVEL_KEYS = ("from_abs", "setpoint_abs", "u_low_abs", "u_high_abs", "peak_u")


class _Default(float):
    """The default phase margin of :func:`compare` (60 deg), told apart from a value given."""


#: ``compare``'s default ``pm_min``: 60 deg without a problem, the problem's ``pm_deg`` with one.
PM_MIN_DEFAULT = _Default(60.0)


@dataclass(frozen=True)
class Comparison:
    """Designs evaluated on the same model and scenarios.

    Attributes
    ----------
    designs : tuple of PID
    evaluations : tuple of Evaluation (nominal model), one per design
    rows : tuple of dict, one per (design, scenario), keys of :data:`COLUMNS` (one per
        design, with the step metrics nan, when there is no scenario)
    robust : tuple of dict (design, scenario, and ``<key>_min/_median/_max``), empty
        when no plant set was given
    model : the nominal model
    n_plants : int
        The size of the plant set of ``robust`` (0 without one).
    checks : tuple of tuple of ConstraintCheck
        Per design, every constraint verified on the nominal model (what ``verified`` follows).
    constraints : dict
        The constraints verified (None: not imposed).
    noise_std : float or None
        The noise level (1 sigma, output units) of the drive-noise column; None: unknown.
    noise_source : str
        What ``noise_std`` is the std of: ``"sensor"`` (white sensor noise the user gave) or
        ``"model"`` (the model's innovation, entering as ``H e``).
    """

    designs: tuple[PID, ...]
    evaluations: tuple[Evaluation, ...]
    rows: tuple[dict, ...]
    robust: tuple[dict, ...] = ()
    model: PolynomialModel | None = None
    n_plants: int = 0
    checks: tuple[tuple, ...] = ()
    constraints: dict = field(default_factory=dict)
    noise_std: float | None = None
    noise_source: str = "sensor"

    @property
    def units(self) -> tuple[str, str]:
        """(input unit, output unit) of the nominal plant (``""``: not stated)."""
        return self.model.units if self.model is not None else ("", "")

    @property
    def absolute(self) -> bool:
        """True when a design or the model has an operating point: the drive and output levels are printed
        absolute (the ``*_abs`` columns), the other columns stay deviations."""
        from eapopt.report.levels import has_operating_point

        return any(has_operating_point(d.offsets) for d in self.designs) or (
            self.model is not None and has_operating_point(self.model.offsets))

    def columns(self) -> list[tuple[str, str, str]]:
        """:data:`COLUMNS` with the plant's units filled in (a unit not stated is left out); the absolute
        levels instead of ``peak_u`` when :attr:`absolute`."""
        u, y = self.units
        periodic = any(math.isfinite(r.get("tracking_rms", math.nan)) for r in self.rows)
        loads = any(math.isfinite(r.get("peak_deviation", math.nan)) for r in self.rows)
        absolute = self.absolute

        def unit_of(key: str, unit: str) -> str:
            if key.endswith("_abs"):
                return unit.format(u=u, y=y).strip()
            if key == "effort" and absolute:
                unit = "{u} s, of u-u0"
            return "" if ("{u}" in unit and not u) or ("{y}" in unit and not y) else unit.format(u=u, y=y)

        return [(k, h, unit_of(k, unit)) for k, h, unit in COLUMNS
                if (periodic or k != "tracking_rms") and (loads or k != "peak_deviation")
                and (k.endswith("_abs") == absolute or k not in _LEVEL_KEYS)]

    def _heads(self) -> list[str]:
        return [h + (f" ({u})" if u else "") for _, h, u in self.columns()]

    # ---------------------------------------------------------------- text
    def to_text(self) -> str:
        """The table as aligned plain text (what the CLI prints)."""
        from eapopt._util.formatting import table

        keys = [k for k, _, _ in self.columns()]
        heads = self._heads()
        out = table([[r[k] for k in keys] for r in self.rows], heads)
        for line in self.failures():
            out += "\n" + line
        if self.robust:
            rk = ["design", "scenario"] + [f"{k}_{s}" for k in _ROBUST_KEYS for s in ("min", "median", "max")]
            out += f"\n\nover {self.n_plants} perturbed plants (min / median / max):\n"
            out += table([[r[k] for k in rk] for r in self.robust], rk)
        return out

    def __str__(self) -> str:
        return self.to_text()

    def failures(self) -> list[str]:
        """One line per design that is not verified: the constraints it fails, with their numbers."""
        out = []
        for d, checks in zip(self.designs, self.checks):
            bad: dict[str, list] = {}
            for c in checks:
                if not c.ok:
                    bad.setdefault(c.key, []).append(c)
            if bad:
                parts = [cs[0].describe() + (f" and {len(cs) - 1} more" if len(cs) > 1 else "") for cs in bad.values()]
                out.append(f"{d.label} not verified: " + "; ".join(parts))
        return out

    def _repr_html_(self) -> str:
        """The table as HTML (a notebook's rich output), with the robustness columns when present."""
        from eapopt._util.formatting import html_table

        keys = [k for k, _, _ in self.columns()]
        out = html_table([[r[k] for k in keys] for r in self.rows], self._heads(),
                         f"{len(self.designs)} design(s) on the nominal plant")
        if self.robust:
            rk = ["design", "scenario"] + [f"{k}_{s}" for k in _ROBUST_KEYS for s in ("min", "median", "max")]
            out += html_table([[r[k] for k in rk] for r in self.robust], rk,
                              f"over {self.n_plants} perturbed plants (min / median / max)")
        return out

    def to_markdown(self) -> str:
        """The table in Markdown (numbers to 4 significant digits)."""
        from eapopt._util.formatting import fmt

        keys = [k for k, _, _ in self.columns()]
        heads = self._heads()
        lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
        for r in self.rows:
            lines.append("| " + " | ".join(fmt(r[k]) for k in keys) + " |")
        fails = self.failures()
        if fails:
            lines += [""] + [f"- {ln}" for ln in fails]
        if self.robust:
            lines += ["", f"Over {self.n_plants} perturbed plants (min / median / max):", ""]
            rk = [f"{k}" for k in _ROBUST_KEYS]
            lines.append("| design | scenario | " + " | ".join(rk) + " |")
            lines.append("|" + "---|" * (2 + len(rk)))
            for r in self.robust:
                cells = [" / ".join(fmt(r[f"{k}_{s}"]) for s in ("min", "median", "max")) for k in _ROBUST_KEYS]
                lines.append(f"| {r['design']} | {r['scenario']} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """The nominal table as CSV (full precision)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        keys = [k for k, _, _ in self.columns()]
        w.writerow(keys)
        for r in self.rows:
            w.writerow([r[k] for k in keys])
        return buf.getvalue()

    def to_dict(self) -> dict[str, Any]:
        return {"designs": [d.to_dict() for d in self.designs], "rows": [dict(r) for r in self.rows],
                "robust": [dict(r) for r in self.robust], "n_plants": self.n_plants,
                "units": {k: u for k, _, u in self.columns() if u}, "plant_units": list(self.units),
                "constraints": dict(self.constraints), "noise_std": self.noise_std,
                "noise_source": self.noise_source, "checks": {d.label: [c.to_dict() for c in ch] for d, ch in zip(self.designs, self.checks)}}

    # ------------------------------------------------------------- figures
    def figures(self, folder: str | os.PathLike, prefix: str = "compare") -> list[Path]:
        """Write responses (per scenario), Bode, Nyquist and metric bars as PNG."""
        from eapopt.report.plotting import plot_metric_bars, plot_responses

        out = ensure_writable_dir(folder)
        paths: list[Path] = []
        labels = [d.label for d in self.designs]
        scenarios = self.evaluations[0].scenarios
        for i, sc in enumerate(scenarios):
            sims = [ev.scenarios[i].sim for ev in self.evaluations]
            p = out / f"{prefix}-response-{sc.name}.png"
            plot_responses(sims, labels, title=f"{sc.name}", limits=(sims[0].design.u_min, sims[0].design.u_max),
                           band=self.evaluations[0].band, path=p, halfwidth=sc.halfwidth())
            paths.append(p)
        if self.model is not None:
            paths += loop_figures(self.model, self.designs, [ev.margins for ev in self.evaluations], out, prefix,
                                  ms_max=self.constraints.get("ms_max"))
        if not scenarios:
            return paths
        first = scenarios[0].name
        sel = [r for r in self.rows if r["scenario"] == first]
        bars = {f"{h} ({u})" if u else h: [r[k] for r in sel]
                for k, h, u in self.columns() if k in ("settling_time_s", "overshoot_pct", "effort", "phase_margin_deg")}
        p = out / f"{prefix}-metrics.png"
        plot_metric_bars([r["design"] for r in sel], bars, path=p, title=f"metrics on {first}")
        paths.append(p)
        return paths

    def write(self, folder: str | os.PathLike, prefix: str = "compare") -> list[Path]:
        """Table (Markdown, CSV) and figures into ``folder``."""
        out = ensure_writable_dir(folder)
        paths = [atomic_write_text(out / f"{prefix}.md", self.to_markdown()),
                 atomic_write_text(out / f"{prefix}.csv", self.to_csv())]
        return paths + self.figures(out, prefix)


_CONSTRAINT_TEXT = {"pm_deg": ("PM", ">=", " deg at every gain crossover"), "gm_db": ("GM", ">=", " dB"),
                    "ms_max": ("Ms", "<=", ""), "mt_max": ("Mt", "<=", ""),
                    "noise_gain_max": ("max |KS|", "<=", ""), "drive_noise_rms": ("drive noise", "<=", " rms"),
                    "delay_margin_samples": ("whole-sample delay tolerated", ">=", " samples"),
                    "overshoot_max_pct": ("overshoot", "<=", " %"), "peak_u_max": ("peak |u|", "<=", "")}


def verified_against(cmp: Comparison) -> str:
    """What ``verified`` means in ``cmp``: the constraints checked, with their limits, in one line."""
    from eapopt.data.units import suffix

    u, y = cmp.units
    parts = ["closed-loop stability"]
    for key, (label, sense, unit) in _CONSTRAINT_TEXT.items():
        v = cmp.constraints.get(key)
        if v is None or (key == "delay_margin_samples" and not v):
            continue
        if key in ("drive_noise_rms", "peak_u_max"):
            unit = suffix(u) + unit
        text = f"{label} {sense} {float(v):.4g}{unit}"
        if key == "drive_noise_rms" and cmp.noise_std is not None:
            text += (f" (the model's noise H e, sigma_e = {cmp.noise_std:.3g}{suffix(y)})"
                     if cmp.noise_source == "model" else f" (white sensor noise {cmp.noise_std:.3g}{suffix(y)} rms)")
        parts.append(text)
    parts.append("zero steady-state error within the settling band")
    text = ", ".join(parts)
    if cmp.constraints.get("drive_noise_rms") is None and cmp.noise_std is None:
        text += "; drive noise not computed (the sensor noise is unknown: [plant] noise_std)"
    return text


def loop_frequency_response(model: PolynomialModel, designs: Sequence[PID], n: int = 3000,
                            f_range: tuple[float, float] | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """The loop ``L = C P`` of each design on a log frequency grid.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    designs : sequence of PID
        The controllers.
    n : int
        Number of frequencies.
    f_range : (float, float), optional
        The grid's band (Hz); default from five decades below Nyquist to Nyquist (the Bode
        figure uses :func:`bode_band`).

    Returns
    -------
    (f_hz, loops)
        The frequencies (Hz) and, per design, the complex ``L`` there (what the Bode and
        Nyquist figures draw).
    """
    nyq = 0.5 / model.Ts
    lo, hi = f_range if f_range is not None else (1e-5 * nyq, nyq * 0.999)
    f = np.logspace(math.log10(lo), math.log10(hi), n)
    z = np.exp(2j * np.pi * f * model.Ts)
    G = model.frequency_response(f)
    loops = []
    for d in designs:
        num, den = d.tf_num_den()
        loops.append(np.polyval(num, z) / np.polyval(den, z) * G)
    return f, loops


def bode_band(model: PolynomialModel, margins: Sequence) -> tuple[float, float]:
    """(f_lo, f_hi) of a loop's Bode axis (Hz): a decade and a half below the lowest of the
    crossovers and the plant's slowest pole (its natural frequency), up to Nyquist; at most
    five decades.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    margins : sequence of Margins
        The loops' margins (their gain and phase crossovers).
    """
    nyq = 0.5 / model.Ts
    marks = [c.frequency_hz for m in margins for c in (*m.gain_crossovers, *m.phase_crossovers)]
    for p in model.poles():
        p = complex(p)
        if 0 < abs(p) < 1:
            marks.append(min(abs(np.log(p)) / (2 * math.pi * model.Ts), nyq))
    marks = [f for f in marks if math.isfinite(f) and f > 0]
    lo = (min(marks) / 30.0) if marks else 1e-3 * nyq
    return float(min(max(lo, 1e-5 * nyq), 1e-2 * nyq)), float(nyq * 0.999)


def loop_figures(model: PolynomialModel, designs: Sequence[PID], margins: Sequence, folder, prefix: str = "",
                 ms_max: float | None = None) -> list[Path]:
    """Bode and Nyquist plots of L = C P for each design, margins marked; returns the paths.

    Files are ``<prefix>-bode.png`` and ``<prefix>-nyquist.png`` (``bode.png``, ``nyquist.png``
    without a prefix).  The Bode axis spans :func:`bode_band`; ``ms_max`` (a constraint) adds
    its circle to the Nyquist plot.
    """
    from eapopt.report.plotting import plot_bode, plot_nyquist

    f, loops = loop_frequency_response(model, designs, f_range=bode_band(model, margins))
    labels = [d.label for d in designs]
    stem = f"{prefix}-" if prefix else ""
    bode, nyq = Path(folder) / f"{stem}bode.png", Path(folder) / f"{stem}nyquist.png"
    plot_bode(loops, labels, margins, f_hz=f, path=bode, title="loop L = C P with gain crossovers")
    plot_nyquist(loops, labels, margins, path=nyq, title="Nyquist of L = C P (dotted: 1/Ms circles)", ms_max=ms_max)
    return [bode, nyq]


_METRIC_KEYS = ("overshoot_pct", "settling_time_s", "settling_time_5pct_s", "rise_time_s", "peak_time_s",
                "effort", "peak_u", "time_saturated_s", "tracking_rms")


def _row(design: PID, ev: Evaluation, sc, checks: Sequence, drive_noise: float) -> dict:
    """One table row: a scenario's metrics (nan without a scenario), the loop's margins and
    drive noise, and whether every check of the loop and of this scenario holds."""
    mg = ev.margins
    ok = mg.closed_loop_stable and all(c.ok for c in checks if sc is None or _of(c, sc.name))
    m = sc.summary() if sc is not None else {}  # the worst step of a multi-step scenario
    lv = scenario_levels(sc.sim, sc.steps, design.offsets) if sc is not None else None
    return {
        "design": design.label, "scenario": "" if sc is None else sc.name,
        **dict(zip(("from_abs", "setpoint_abs", "u_low_abs", "u_high_abs"),
                   level_cells(lv) if lv is not None else (math.nan,) * 4)),
        **{k: m.get(k, math.nan) for k in _METRIC_KEYS},
        "peak_deviation": _peak_deviation(sc),
        "phase_margin_deg": mg.phase_margin_deg, "crossover_hz": mg.crossover_hz,
        "gain_margin_db": mg.gain_margin_db, "ms": mg.ms, "drive_noise_rms": drive_noise,
        "delay_margin_samples": mg.delay_margin_samples,
        "max_stable_delay_samples": mg.max_stable_delay_samples, "verified": bool(ok),
    }


def _peak_deviation(sc) -> float:
    """The largest ``max |r - y|`` after a load step of a load scenario (nan for other kinds)."""
    peaks = [float(s.peak_deviation) for s in (sc.steps if sc is not None else ()) if hasattr(s, "peak_deviation")]
    return max(peaks) if peaks else math.nan


_SCENARIO_KEYS = ("steady_state_error", "overshoot_pct", "peak_u", "bounded")


def _of(check, name: str) -> bool:
    """Whether ``check`` belongs to the scenario ``name`` (a loop check belongs to every one)."""
    if check.key not in _SCENARIO_KEYS:
        return True
    return check.where == name or check.where.startswith(f"{name} step ") or check.where.startswith(f"{name} load ")


def _verification(model: PolynomialModel, design: PID, ev: Evaluation, cons: dict, noise: float | None,
                  band: float, source: str) -> tuple[tuple, float]:
    """(every constraint check of ``design`` on ``model``, its rms drive from the noise of ``source``)."""
    from eapopt.loop.noise import noise_gain_of, noise_h2_of
    from eapopt.tuning.constraints import margin_checks, response_checks

    mg = ev.margins
    ng, ng_hz = noise_gain_of(model, design)
    h2 = noise_h2_of(model, design, source) if mg.closed_loop_stable else math.inf
    dn = noise * h2 if noise is not None else math.nan
    if cons.get("pm_deg") is not None:
        checks = margin_checks(cons, "nominal", mg, ng, ng_hz, dn)
    else:  # closed-loop stability only
        checks = margin_checks({"pm_deg": 0.0}, "nominal", mg, ng, ng_hz, dn)[:1]
    for s in ev.scenarios:
        checks += response_checks(cons, band, "nominal", s.name, s.at_setpoint, s.sim.usat, s.steps)
    return tuple(replace(c, units=model.units) for c in checks), dn


def _rows(design: PID, ev: Evaluation, checks: Sequence, drive_noise: float) -> list[dict]:
    return [_row(design, ev, sc, checks, drive_noise) for sc in (ev.scenarios or (None,))]


def _robust_rows(design: PID, per: Sequence[Evaluation]) -> list[dict]:
    """min / median / max of :data:`_ROBUST_KEYS` over the plant set, per scenario."""
    table = [_rows(design, ev, (), math.nan) for ev in per]  # plant -> scenario -> row
    out = []
    for i, first in enumerate(table[0]):
        entry = {"design": design.label, "scenario": first["scenario"]}
        for k in _ROBUST_KEYS:
            a = np.asarray([rows[i][k] for rows in table], dtype=float)
            entry[f"{k}_min"] = float(np.min(a))
            entry[f"{k}_median"] = float(np.median(a))
            entry[f"{k}_max"] = float(np.max(a))
        out.append(entry)
    return out


def compare(
    designs: Sequence[Any],
    model: PolynomialModel | None = None,
    scenarios: Iterable | None = None,
    *,
    problem=None,
    plants: Sequence[PolynomialModel] | None = None,
    band: float = 0.02,
    pm_min: float | None = PM_MIN_DEFAULT,
) -> Comparison:
    """Evaluate designs on one model and scenarios, and optionally a plant set.

    Parameters
    ----------
    designs : sequence of PID, results with ``.design`` or design JSON paths
    model : PolynomialModel or HammersteinModel, optional
        The nominal plant; default ``problem.model``.  A Hammerstein plant's loop is simulated
        through its hysteresis; its margins, noise gains and figures are those of its linear part
        (:attr:`Comparison.model`).
    scenarios : iterable of Scenario, optional
        Default ``problem.scenarios``; none at all: one row of margins per design.
    problem : Problem, optional
        A loaded problem file, where the plant and scenarios come from when not given.
    plants : perturbed plants for the robustness columns
    band : settling band of the step metrics
    pm_min : float or None
        The phase margin (deg, at every gain crossover) a design must keep.  With ``problem``:
        replaces its ``[constraints] pm_deg`` when given; every other constraint of the problem
        (``gm_db``, ``ms_max``, ``drive_noise_rms`` with its default limit, ``overshoot_max_pct``,
        ...) is verified as the tuning verifies it.  Without a problem: default 60; None:
        closed-loop stability only.

    Raises
    ------
    DesignError
        No designs, no model (neither ``model`` nor ``problem``), or designs for
        different Ts (or a Ts different from the model's).
    """
    pids = tuple(as_pid(d) for d in designs)
    if not pids:
        raise DesignError("compare needs at least one design")
    if model is None:
        if problem is None:
            raise DesignError("compare needs the plant: give model= (or problem=, a loaded problem file)")
        model = problem.model
    if scenarios is None and problem is not None:
        scenarios = problem.scenarios
    model = as_model(model, pids[0].Ts)
    ts = {round(d.Ts, 12) for d in pids}
    if len(ts) > 1:
        raise DesignError("designs have different sampling periods: " + ", ".join(f"{d.label} {d.Ts:g} s" for d in pids))
    labels = [d.label for d in pids]
    if len(set(labels)) < len(labels):  # make labels unique for tables and legends
        pids = tuple(d.replace(name=f"{d.label} #{i + 1}") for i, d in enumerate(pids))
    scen = tuple(scenarios) if scenarios is not None else ()
    if problem is not None:
        from eapopt.tuning.tuning_problem import problem_constraints, problem_noise_source

        cons, noise = problem_constraints(problem, pm_deg=None if pm_min is PM_MIN_DEFAULT else pm_min)
        source = problem_noise_source(problem)
    else:
        source = "model"
        cons = {"pm_deg": None if pm_min is None else float(pm_min)}
        v = model.noise_variance
        noise = math.sqrt(v) if math.isfinite(v) and v > 0 else None
    evs = tuple(evaluate(model, d, scen, band=band) for d in pids)
    lin = getattr(model, "linear", model)  # a Hammerstein plant's loop margins, noise gains and figures are C G's
    checks, rows = [], []
    for d, ev in zip(pids, evs):
        ch, dn = _verification(lin, d, ev, cons, noise, band, source)
        checks.append(ch)
        rows += _rows(d, ev, ch, dn)
    robust: list[dict] = []
    for d in pids if plants else ():
        robust += _robust_rows(d, [evaluate(p, d, scen, band=band, load_gain=model) for p in plants])
    return Comparison(pids, evs, tuple(rows), tuple(robust), lin, len(plants or ()), tuple(checks), dict(cons),
                      noise, source)
