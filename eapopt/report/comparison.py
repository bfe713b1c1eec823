"""Compare designs side by side: :func:`compare` -> :class:`Comparison`.

Every number in a comparison comes from :func:`eapopt.loop.evaluation.evaluate` (exact
saturated simulation + loop margins), for the nominal model and, optionally, for a
set of perturbed plants (robustness columns: min / median / max).
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from eapopt._util.files import atomic_write_text, ensure_writable_dir
from eapopt.errors import DesignError
from eapopt.loop.evaluation import Evaluation, evaluate
from eapopt.loop.pid import PID, as_pid
from eapopt.models.polynomial import PolynomialModel, as_model

__all__ = ["Comparison", "compare", "loop_figures", "COLUMNS"]

#: Table columns: (key, header, unit); ``{u}`` is the plant's input unit (:meth:`Comparison.columns`).
COLUMNS = (
    ("design", "design", ""),
    ("scenario", "scenario", ""),
    ("overshoot_pct", "overshoot", "%"),
    ("settling_time_s", "settling 2%", "s"),
    ("settling_time_5pct_s", "settling 5%", "s"),
    ("rise_time_s", "rise", "s"),
    ("peak_time_s", "peak time", "s"),
    ("effort_Vs", "effort", "{u} s"),
    ("peak_u_V", "peak abs(u)", "{u}"),
    ("time_saturated_s", "saturated", "s"),
    ("tracking_rms", "tracking rms", "{y}"),
    ("phase_margin_deg", "PM", "deg"),
    ("crossover_hz", "crossover", "Hz"),
    ("gain_margin_db", "GM", "dB"),
    ("ms", "Ms", ""),
    ("delay_margin_samples", "delay margin", "samples"),
    ("max_stable_delay_samples", "delay tolerated", "whole samples"),
    ("verified", "verified", ""),
)
_ROBUST_KEYS = ("settling_time_s", "overshoot_pct", "phase_margin_deg")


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
        Members of the plant set of the robust rows (0 without one).
    """

    designs: tuple[PID, ...]
    evaluations: tuple[Evaluation, ...]
    rows: tuple[dict, ...]
    robust: tuple[dict, ...] = ()
    model: PolynomialModel | None = None
    n_plants: int = 0

    @property
    def units(self) -> tuple[str, str]:
        """(input unit, output unit) of the nominal plant (``""``: not stated)."""
        return self.model.units if self.model is not None else ("", "")

    def columns(self) -> list[tuple[str, str, str]]:
        """:data:`COLUMNS` with the plant's units filled in (a unit not stated is left out)."""
        u, y = self.units
        periodic = any(math.isfinite(r.get("tracking_rms", math.nan)) for r in self.rows)
        return [(k, h, "" if ("{u}" in unit and not u) or ("{y}" in unit and not y) else unit.format(u=u, y=y))
                for k, h, unit in COLUMNS if periodic or k != "tracking_rms"]

    def _heads(self) -> list[str]:
        return [h + (f" ({u})" if u else "") for _, h, u in self.columns()]

    # ---------------------------------------------------------------- text
    def to_text(self) -> str:
        """The table as aligned plain text (what the CLI prints)."""
        from eapopt._util.formatting import table

        keys = [k for k, _, _ in self.columns()]
        heads = self._heads()
        out = table([[r[k] for k in keys] for r in self.rows], heads)
        if self.robust:
            rk = ["design", "scenario"] + [f"{k}_{s}" for k in _ROBUST_KEYS for s in ("min", "median", "max")]
            out += f"\n\nover {self.n_plants} perturbed plants (min / median / max):\n"
            out += table([[r[k] for k in rk] for r in self.robust], rk)
        return out

    def __str__(self) -> str:
        return self.to_text()

    def to_markdown(self) -> str:
        """The table in Markdown (numbers to 4 significant digits)."""
        from eapopt._util.formatting import fmt

        keys = [k for k, _, _ in self.columns()]
        heads = self._heads()
        lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
        for r in self.rows:
            lines.append("| " + " | ".join(fmt(r[k]) for k in keys) + " |")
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
                "units": {k: u for k, _, u in self.columns() if u}, "plant_units": list(self.units)}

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
                           band=self.evaluations[0].band, path=p)
            paths.append(p)
        if self.model is not None:
            paths += loop_figures(self.model, self.designs, [ev.margins for ev in self.evaluations], out, prefix)
        if not scenarios:
            return paths
        first = scenarios[0].name
        sel = [r for r in self.rows if r["scenario"] == first]
        bars = {f"{h} ({u})" if u else h: [r[k] for r in sel]
                for k, h, u in self.columns() if k in ("settling_time_s", "overshoot_pct", "effort_Vs", "phase_margin_deg")}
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


def loop_figures(model: PolynomialModel, designs: Sequence[PID], margins: Sequence, folder, prefix: str = "") -> list[Path]:
    """Bode and Nyquist plots of L = C P for each design, margins marked; returns the paths.

    Files are ``<prefix>-bode.png`` and ``<prefix>-nyquist.png`` (``bode.png``, ``nyquist.png``
    without a prefix).
    """
    from eapopt.report.plotting import plot_bode, plot_nyquist

    nyq = 0.5 / model.Ts
    f = np.logspace(math.log10(1e-5 * nyq), math.log10(nyq * 0.999), 3000)  # five decades below Nyquist
    z = np.exp(2j * np.pi * f * model.Ts)
    G = model.frequency_response(f)
    loops = []
    for d in designs:
        num, den = d.tf_num_den()
        loops.append(np.polyval(num, z) / np.polyval(den, z) * G)
    labels = [d.label for d in designs]
    stem = f"{prefix}-" if prefix else ""
    bode, nyq = Path(folder) / f"{stem}bode.png", Path(folder) / f"{stem}nyquist.png"
    plot_bode(loops, labels, margins, f_hz=f, path=bode, title="loop L = C P with gain crossovers")
    plot_nyquist(loops, labels, margins, path=nyq, title="Nyquist of L = C P (dotted: 1/Ms circles)")
    return [bode, nyq]


_METRIC_KEYS = ("overshoot_pct", "settling_time_s", "settling_time_5pct_s", "rise_time_s", "peak_time_s",
                "effort_Vs", "peak_u_V", "time_saturated_s", "tracking_rms")


def _row(design: PID, ev: Evaluation, sc, pm_min: float | None) -> dict:
    """One table row: a scenario's metrics (nan without a scenario) and the loop's margins."""
    mg = ev.margins
    ok = mg.closed_loop_stable and (pm_min is None or mg.phase_margin_deg >= pm_min - 1e-6)
    m = sc.summary() if sc is not None else {}  # the worst step of a multi-step scenario
    return {
        "design": design.label, "scenario": "" if sc is None else sc.name,
        **{k: m.get(k, math.nan) for k in _METRIC_KEYS},
        "phase_margin_deg": mg.phase_margin_deg, "crossover_hz": mg.crossover_hz,
        "gain_margin_db": mg.gain_margin_db, "ms": mg.ms,
        "delay_margin_samples": mg.delay_margin_samples,
        "max_stable_delay_samples": mg.max_stable_delay_samples, "verified": bool(ok),
    }


def _rows(design: PID, ev: Evaluation, pm_min: float | None) -> list[dict]:
    return [_row(design, ev, sc, pm_min) for sc in (ev.scenarios or (None,))]


def _robust_rows(design: PID, per: Sequence[Evaluation], pm_min: float | None) -> list[dict]:
    """min / median / max of :data:`_ROBUST_KEYS` over the plant set, per scenario."""
    table = [_rows(design, ev, pm_min) for ev in per]  # plant -> scenario -> row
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
    pm_min: float | None = 60.0,
) -> Comparison:
    """Evaluate designs on one model and scenarios, and optionally a plant set.

    Parameters
    ----------
    designs : sequence of PID, results with ``.design`` or design JSON paths
    model : PolynomialModel, optional
        The nominal plant; default ``problem.model``.
    scenarios : iterable of Scenario, optional
        Default ``problem.scenarios``; none at all: one row of margins per design.
    problem : Problem, optional
        A loaded problem file, where the plant and scenarios come from when not given.
    plants : perturbed plants for the robustness columns
    band : settling band of the step metrics
    pm_min : a design is ``verified`` when its closed loop is stable and its PM,
        over every crossover, is at least this (None: stability only)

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
    evs = tuple(evaluate(model, d, scen, band=band) for d in pids)
    rows = tuple(r for d, ev in zip(pids, evs) for r in _rows(d, ev, pm_min))
    robust: list[dict] = []
    for d in pids if plants else ():
        robust += _robust_rows(d, [evaluate(p, d, scen, band=band) for p in plants], pm_min)
    return Comparison(pids, evs, rows, tuple(robust), model, len(plants or ()))
