"""Compare designs side by side: :func:`compare` -> :class:`Comparison`.

Every number in a comparison comes from :func:`eapopt.evaluation.evaluate` (exact
saturated simulation + loop margins), for the nominal model and, optionally, for a
set of perturbed plants (robustness columns: min / median / max).
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ._io import atomic_write_text, ensure_writable_dir
from ._resources import model_file
from .control import PID, load_design
from .errors import DesignError
from .evaluation import Evaluation, evaluate
from .models import PolynomialModel, load_model

__all__ = ["Comparison", "compare", "as_design", "loop_figures", "COLUMNS"]

#: Table columns: (key, header, unit).
COLUMNS = (
    ("design", "design", ""),
    ("scenario", "scenario", ""),
    ("overshoot_pct", "overshoot", "%"),
    ("settling_time_s", "settling 2%", "s"),
    ("settling_time_5pct_s", "settling 5%", "s"),
    ("rise_time_s", "rise", "s"),
    ("peak_time_s", "peak time", "s"),
    ("effort_Vs", "effort", "V s"),
    ("peak_u_V", "peak abs(u)", "V"),
    ("time_saturated_s", "saturated", "s"),
    ("phase_margin_deg", "PM", "deg"),
    ("crossover_hz", "crossover", "Hz"),
    ("gain_margin_db", "GM", "dB"),
    ("ms", "Ms", ""),
    ("delay_margin_samples", "delay margin", "samples"),
    ("max_stable_delay_samples", "delay tolerated", "whole samples"),
    ("verified", "verified", ""),
)
_ROBUST_KEYS = ("settling_time_s", "overshoot_pct", "phase_margin_deg")


def as_design(obj: Any) -> PID:
    """A :class:`PID` from a PID, any result with ``.design``, or a design JSON path."""
    if isinstance(obj, PID):
        return obj
    if isinstance(obj, (str, os.PathLike)):
        return load_design(obj)
    d = getattr(obj, "design", None)
    if isinstance(d, PID):
        return d
    raise DesignError(f"cannot compare a {type(obj).__name__}: give a PID, a result with .design, or a design file")


@dataclass(frozen=True)
class Comparison:
    """Designs evaluated on the same model and scenarios.

    Attributes
    ----------
    designs : tuple of PID
    evaluations : tuple of Evaluation (nominal model), one per design
    rows : tuple of dict, one per (design, scenario), keys of :data:`COLUMNS`
    robust : tuple of dict (design, scenario, and ``<key>_min/_median/_max``), empty
        when no plant set was given
    model : the nominal model
    """

    designs: tuple[PID, ...]
    evaluations: tuple[Evaluation, ...]
    rows: tuple[dict, ...]
    robust: tuple[dict, ...] = ()
    model: PolynomialModel | None = None
    n_plants: int = 0

    # ---------------------------------------------------------------- text
    def to_text(self) -> str:
        """The table as aligned plain text (what the CLI prints)."""
        from ._format import table

        keys = [k for k, _, _ in COLUMNS]
        heads = [h + (f" ({u})" if u else "") for _, h, u in COLUMNS]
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
        from ._format import fmt

        keys = [k for k, _, _ in COLUMNS]
        heads = [h + (f" ({u})" if u else "") for _, h, u in COLUMNS]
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
        keys = [k for k, _, _ in COLUMNS]
        w.writerow(keys)
        for r in self.rows:
            w.writerow([r[k] for k in keys])
        return buf.getvalue()

    def to_dict(self) -> dict[str, Any]:
        return {"designs": [d.to_dict() for d in self.designs], "rows": [dict(r) for r in self.rows],
                "robust": [dict(r) for r in self.robust], "n_plants": self.n_plants}

    # ------------------------------------------------------------- figures
    def figures(self, folder: str | os.PathLike, prefix: str = "compare") -> list[Path]:
        """Write responses (per scenario), Bode, Nyquist and metric bars as PNG."""
        from .plotting import plot_metric_bars, plot_responses

        out = ensure_writable_dir(folder)
        paths: list[Path] = []
        labels = [d.label for d in self.designs]
        for i, sc in enumerate(self.evaluations[0].scenarios):
            sims = [ev.scenarios[i].sim for ev in self.evaluations]
            p = out / f"{prefix}-response-{sc.name}.png"
            plot_responses(sims, labels, title=f"{sc.name}", limits=(sims[0].design.u_min, sims[0].design.u_max),
                           band=self.evaluations[0].band, path=p)
            paths.append(p)
        if self.model is not None:
            paths += loop_figures(self.model, self.designs, [ev.margins for ev in self.evaluations], out, prefix)
        first = self.evaluations[0].scenarios[0].name
        sel = [r for r in self.rows if r["scenario"] == first]
        bars = {f"{h} ({u})" if u else h: [r[k] for r in sel]
                for k, h, u in COLUMNS if k in ("settling_time_s", "overshoot_pct", "effort_Vs", "phase_margin_deg")}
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
    from .plotting import plot_bode, plot_nyquist

    f = np.logspace(-3, math.log10(0.5 / model.Ts * 0.999), 3000)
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


def _row(design: PID, ev: Evaluation, sc, pm_min: float | None) -> dict:
    mg = ev.margins
    ok = mg.closed_loop_stable and (pm_min is None or mg.phase_margin_deg >= pm_min - 1e-6)
    m = sc.summary()  # the worst step of a multi-step scenario (eapopt.metrics.scenario_summary)
    return {
        "design": design.label, "scenario": sc.name,
        **{k: m[k] for k in ("overshoot_pct", "settling_time_s", "settling_time_5pct_s", "rise_time_s",
                             "peak_time_s", "effort_Vs", "peak_u_V", "time_saturated_s")},
        "phase_margin_deg": mg.phase_margin_deg, "crossover_hz": mg.crossover_hz,
        "gain_margin_db": mg.gain_margin_db, "ms": mg.ms,
        "delay_margin_samples": mg.delay_margin_samples,
        "max_stable_delay_samples": mg.max_stable_delay_samples, "verified": bool(ok),
    }


def compare(
    designs: Sequence[Any],
    model: PolynomialModel | None = None,
    scenarios: Iterable | None = None,
    *,
    plants: Sequence[PolynomialModel] | None = None,
    band: float = 0.02,
    pm_min: float | None = 60.0,
) -> Comparison:
    """Evaluate designs on one model and scenarios, and optionally a plant set.

    Parameters
    ----------
    designs : sequence of PID, results with ``.design`` or design JSON paths
    model : the nominal plant (default: the paper's eq. (3))
    scenarios : objects with ``name, reference, u_min, u_max`` (default: the 0.8 mm step)
    plants : perturbed plants for the robustness columns
    pm_min : a design is ``verified`` when its closed loop is stable and its PM,
        over every crossover, is at least this (None: stability only)

    Raises
    ------
    DesignError
        No designs, or designs for different Ts (or a Ts different from the model's).
    """
    pids = tuple(as_design(d) for d in designs)
    if not pids:
        raise DesignError("compare needs at least one design")
    model = model or load_model(model_file("paper-eq3"))  # the shipped eq. (3) (issue 10: the caller's)
    ts = {round(d.Ts, 12) for d in pids}
    if len(ts) > 1:
        raise DesignError("designs have different sampling periods: " + ", ".join(f"{d.label} {d.Ts:g} s" for d in pids))
    labels = [d.label for d in pids]
    if len(set(labels)) < len(labels):  # make labels unique for tables and legends
        pids = tuple(d.replace(name=f"{d.label} #{i + 1}") for i, d in enumerate(pids))
    scen = tuple(scenarios) if scenarios is not None else None
    evs = tuple(evaluate(model, d, scen, band=band) for d in pids)
    rows = tuple(_row(d, ev, sc, pm_min) for d, ev in zip(pids, evs) for sc in ev.scenarios)
    robust: list[dict] = []
    if plants:
        for d in pids:
            per = [evaluate(p, d, scen, band=band) for p in plants]
            for i, sc in enumerate(per[0].scenarios):
                vals = {k: [] for k in _ROBUST_KEYS}
                for ev in per:
                    r = _row(d, ev, ev.scenarios[i], pm_min)
                    for k in _ROBUST_KEYS:
                        vals[k].append(r[k])
                entry = {"design": d.label, "scenario": sc.name}
                for k, v in vals.items():
                    a = np.asarray(v, dtype=float)
                    entry[f"{k}_min"] = float(np.min(a))
                    entry[f"{k}_median"] = float(np.median(a))
                    entry[f"{k}_max"] = float(np.max(a))
                robust.append(entry)
    return Comparison(pids, evs, rows, tuple(robust), model, len(plants or ()))
