"""The whole study on the embedded data, from nothing: :func:`reproduce`.

Fit -> the paper's design (from the fitted model and from eq. (3)) -> tuned designs
-> comparison -> ``report.md`` and the paper's figures redrawn, under one folder.
Each stage prints one progress line on stderr.

A second run writes the same bytes: a file is rewritten only when its content changes
(:func:`eapopt._util.files.atomic_write`), and wall times are kept out of the report, the model and
the design files; they go to ``timings.json`` beside them (git-ignored in ``results/``).
"""

from __future__ import annotations

import json
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from eapopt._util.files import atomic_write_text, ensure_writable_dir
from eapopt._util.formatting import fmt, md_cell
from eapopt._util.resources import data_file
from eapopt.errors import EapoptError
from eapopt.loop.evaluation import design_json_sections
from eapopt.loop.pid import PID, save_design
from eapopt.models.polynomial import save_model
from eapopt.report.comparison import compare
from eapopt.study import paper_values as pv
from eapopt.study.design import PAPER_KA, PAPER_LIMITS, paper_design
from eapopt.study.models import paper_model
from eapopt.study.paper_check import paper_check, render_markdown

__all__ = ["reproduce", "ReproduceResult"]


@dataclass(frozen=True)
class ReproduceResult:
    folder: Path
    files: tuple[Path, ...]
    time_s: float


_PROGRESS = {"on": True}
#: Wall times of the run (file or stage -> s), written to timings.json, never into tracked files.
_TIMINGS: dict[str, float] = {}
_TOTAL_TIME = re.compile(r"; total (?:time )?[0-9.eE+-]+ s")


def _untimed_text(text: str) -> str:
    """A summary without its ``total time`` (kept in timings.json instead)."""
    return _TOTAL_TIME.sub("", text)


def _untimed(d: dict | None, key: str) -> dict | None:
    """A copy of a JSON section (or of its ``solver`` entry) without ``time_s``, recorded under ``key``."""
    if d is None:
        return None
    out = dict(d)
    inner = out.get("solver")
    if isinstance(inner, dict) and "time_s" in inner:
        inner = dict(inner)
        _TIMINGS[key] = float(inner.pop("time_s"))
        out["solver"] = inner
    if "time_s" in out:
        _TIMINGS[key] = float(out.pop("time_s"))
    return out


def progress_enabled() -> bool:
    return _PROGRESS["on"]


class _Progress:
    def __init__(self, stream=sys.stderr):
        self.t0 = time.perf_counter()
        self.stream = stream

    def __call__(self, msg: str) -> None:
        self.stream.write(f"[{time.perf_counter() - self.t0:6.1f} s] {msg}\n")
        self.stream.flush()


def _paper_figures(out: Path, model, t2pid: PID, files: list, say: Callable) -> dict:
    """Figs. 8, 10-14 of the paper redrawn on a model (Table 3's three cases and more)."""
    from eapopt.data.signals import back_and_forth, step
    from eapopt.loop.simulation import simulate
    from eapopt.report.plotting import plot_measured_run, plot_responses, plot_spectrum
    from eapopt.study.rig import paper_rig

    lo, hi = PAPER_LIMITS
    step08 = step(0.8, duration=20.0, name="step-0.8mm")
    cases = [
        ("without saturation", t2pid.unsaturated()),
        (f"with +-{hi:g} V saturation", t2pid.replace(Ka=0.0, u_min=lo, u_max=hi)),
        (f"saturation + anti-windup Ka = {PAPER_KA:g}", t2pid.replace(Ka=PAPER_KA, u_min=lo, u_max=hi)),
    ]
    sims = [simulate(model, d, step08) for _, d in cases]
    p = out / "fig08-step-0.8mm-table3.png"
    plot_responses(sims, [c for c, _ in cases], title="Fig. 8 redrawn: 0.8 mm step, Table 2 gains on eq. (3)",
                   limits=(lo, hi), path=p)
    files.append(p)
    bf_lim = pv.SECTION5["back_and_forth_limit_V"]
    bf = back_and_forth(pv.SECTION5["back_and_forth_step_mm"], pv.SECTION5["back_and_forth_period_s"], 5.0,
                        n_steps=5, duration=55.0, name="back-and-forth")
    sims_bf = [simulate(model, t2pid.replace(Ka=PAPER_KA, u_min=-bf_lim, u_max=bf_lim), bf)]
    p = out / "fig11-12-back-and-forth-3V.png"
    plot_responses(sims_bf, [f"Table 2 + Ka = {PAPER_KA:g}, +-{bf_lim:g} V"], limits=(-bf_lim, bf_lim), path=p,
                   title=f"Figs. 11-12 redrawn: +-0.8 mm every 10 s, +-{bf_lim:g} V (infeasible on eq. (3))")
    files.append(p)

    micro = step(0.05, duration=10.0, t_step=2.0, name="step-50um")  # the paper steps at 2 s
    run = paper_rig(model, seed=15).run_closed_loop(t2pid.replace(Ka=PAPER_KA), micro)
    s = run.sim
    p = out / "fig13-14-step-50um-rig.png"
    plot_measured_run(s.t, s.r, run.y_measured, s.y, s.usat, units=model.units, path=p,
                      recorded="recorded (sensor noise, 5 um, 16-bit A/D)",
                      title="Figs. 13-14 redrawn: 50 um step at 2 s on the virtual rig (Table 2 + Ka = 50)")
    files.append(p)
    k0 = int(round(2.0 / model.Ts))
    seg = run.y_measured[k0:] - np.mean(run.y_measured[k0:])
    mag = np.abs(np.fft.rfft(seg)) / seg.size
    f = np.fft.rfftfreq(seg.size, model.Ts)
    p = out / "fig15-fft-50um-rig.png"
    lo10 = (f > 0) & (f <= 10.0)
    plot_spectrum(f[lo10], mag[lo10], marks_hz=(pv.RESONANCE_HZ,), ylabel="|FFT| of recorded y (mm)", path=p,
                  title="Fig. 15 redrawn: the paper's 2.8 Hz peak has no counterpart in eq. (3)")
    files.append(p)
    band = (f > 2.55) & (f < 3.05)
    rest = ((f > 1.8) & (f <= 2.55)) | ((f >= 3.05) & (f < 3.8))  # the flanks of the band
    say("paper figures 8, 11-15 redrawn")
    return {c: s_ for (c, _), s_ in zip(cases, sims)} | {
        "_fig15": (float(np.mean(mag[band])), float(np.mean(mag[rest])), float(np.ptp(s.usat[k0:])))}


_INTRO = [
    "# eapopt reproduce: the EAP study end to end", "",
    "Everything below was computed by `eapopt reproduce` from the embedded data set",
    "`problems/data/eap_chirp.csv`. **The data are simulated** from the paper's eq. (3) through",
    "eapopt's virtual rig (sensor noise 10 um, 5 um resolution, 16-bit converters, +-7 V), because",
    "the paper publishes none; every design below is judged on eq. (3), the plant that made the data.",
    "",
]


def reproduce(out: str | Path = "results", *, quick: bool = False, progress: bool = True) -> ReproduceResult:
    """Run the whole study and write everything under ``out``.

    The stages (each a helper below, each returning its report lines): fit, the paper's
    design, tuning, comparison, the paper's tables and figures, the physical limit, the
    paper check; the key results are put at the top from the numbers computed below them.

    Parameters
    ----------
    out : folder (created if needed)
    quick : fewer multi-start points and no order-selection sweep (for tests)
    """
    from eapopt.problem.problem_file import default_problem_path, load_problem

    t_start = time.perf_counter()
    say = _Progress() if progress else (lambda _msg: None)
    _PROGRESS["on"] = progress
    folder = ensure_writable_dir(out)
    files: list[Path] = []
    report: list[str] = list(_INTRO)

    fit_section, fitted, preferred = _fit_stage(folder, files, say, quick)
    head_at = len(report)
    report += fit_section

    m3 = paper_model()
    design_section, designs, solvers, design_failures, t2pid = _design_stage(m3, fitted, preferred)
    report += design_section
    say("paper designs computed")

    tune_section, tuned = _tune_stage(say)
    designs += [d for d, _ in tuned]
    solvers.update({d.label: info for d, info in tuned})
    report += tune_section

    prob = load_problem(default_problem_path("paper"))
    cmp = _compare_stage(folder, files, say, m3, designs, solvers, prob)
    report += _compare_lines(cmp)
    report += _table3_section(folder, files, say, m3, t2pid)
    limits_section, limits = _limits_section(cmp, prob, say)
    report += limits_section
    from eapopt.study.tradeoffs import tradeoff_section

    report += tradeoff_section(folder, files, say, quick)

    chk = paper_check()
    files.append(atomic_write_text(folder / "paper-check.md", render_markdown(chk)))
    report += ["## What the paper's numbers turn out to be", ""] + [f"- {f}" for f in chk.findings]
    report += ["", "The full table is in [paper-check.md](paper-check.md).", ""]
    report[head_at:head_at] = _key_results(cmp, limits, design_failures)
    elapsed = time.perf_counter() - t_start
    report += ["_Generated by `eapopt reproduce`; its wall times are in timings.json (not tracked)._", ""]
    files.append(atomic_write_text(folder / "report.md", "\n".join(report)))
    _TIMINGS["total"] = elapsed
    atomic_write_text(folder / "timings.json", json.dumps(dict(sorted(_TIMINGS.items())), indent=2) + "\n")
    say(f"report written: {folder / 'report.md'}")
    return ReproduceResult(folder, tuple(files), elapsed)


def _design_stage(m3, fitted, preferred):
    """Table 2 as printed and the paper's method on eq. (3) and on the fitted models.

    Returns (report lines, designs, solver records, failures, Table 2's PID).
    """
    t2 = pv.TABLE2
    lo, hi = PAPER_LIMITS
    t2pid = PID(t2["Kp"], t2["Ki"], t2["Kd"], Ka=PAPER_KA, Ts=pv.TS_S, u_min=lo, u_max=hi,
                method="paper", name="Table 2 (printed)")
    d_eq3 = paper_design(m3, pm_deg=60.0, name="paper method, eq. (3), PM 60")
    designs: list = [t2pid, d_eq3.pid]
    solvers = {d_eq3.pid.label: d_eq3.solver.to_dict()}
    lines = ["## The paper's design", "",
             "| design | kc | pd1 | pd2 | Kp | Ki | Kd | PM (deg) | crossover (Hz) |",
             "|---|---|---|---|---|---|---|---|---|"]
    lines.append(f"| Table 2 as published | {t2['kc']} | {t2['pd1']} | {t2['pd2']} | {t2['Kp']} | {t2['Ki']} | "
                 f"{t2['Kd']} | {t2['target_pm_deg']} (claimed) | {t2['target_crossover_hz']} (claimed) |")
    rows_d = [("paper method on eq. (3), PM 60", d_eq3)]
    failures = []
    fitted_models = ([("fitted ARMAX(3,3,3,0)", fitted)] if fitted is not None else []) + \
        ([(f"preferred {preferred[0]}", preferred[1])] if preferred is not None else [])
    for lab, mdl in fitted_models:
        try:
            d = paper_design(mdl, pm_deg=60.0, name=f"paper method, {lab}, PM 60")
            rows_d.append((f"paper method on the {lab} model, PM 60", d))
            designs.append(d.pid)
            solvers[d.pid.label] = d.solver.to_dict()
        except EapoptError as exc:  # the method may not apply to the fitted model: say why
            failures.append((lab, str(exc), mdl, m3))
            lines.append(f"| paper method on the {lab} model | {md_cell(f'no design: {exc}')} | | | | | | | |")
    for lab, d in rows_d:
        lines.append(f"| {lab} | {d.kc:.6g} | {d.pd1.real:.6g} | {d.pd2.real:.6g} | {d.pid.Kp:.6g} | {d.pid.Ki:.6g} | "
                     f"{d.pid.Kd:.4g} | {d.margins.phase_margin_deg:.3f} | {d.margins.crossover_hz:.4f} |")
    lines.append("")
    return lines, designs, solvers, failures, t2pid


def _compare_stage(folder: Path, files: list, say: Callable, m3, designs, solvers, prob):
    """Every design on eq. (3) and the paper's scenarios: compare.* and one design JSON each."""
    cmp = compare(designs, model=m3, scenarios=prob.scenarios)
    files += cmp.write(folder, "compare")
    for d in cmp.designs:
        ev = next(e for e in cmp.evaluations if e.design == d)
        slug = "".join(ch if ch.isalnum() else "-" for ch in d.label.lower()).strip("-")
        files.append(save_design(d, folder / f"design-{slug}.json",
                                 solver=_untimed(solvers.get(d.label), f"design-{slug}.json"),
                                 **design_json_sections(ev)))
    say(f"comparison of {len(cmp.designs)} designs on {len(prob.scenarios)} scenarios written")
    return cmp


def _compare_lines(cmp) -> list[str]:
    return ["## Comparison on eq. (3) (exact saturated simulation, every crossover counted)", "",
            cmp.to_markdown(), "",
            "![responses](compare-response-step-0.8mm.png)", "",
            "![bode](compare-bode.png)", "", "![nyquist](compare-nyquist.png)", ""]


def _table3_section(folder: Path, files: list, say: Callable, m3, t2pid: PID) -> list[str]:
    """Table 3 published vs recomputed, and the paper's figures redrawn."""
    from eapopt.loop.metrics import step_metrics

    sims = _paper_figures(folder, m3, t2pid, files, say)
    lines = ["## Table 3 (simulated 0.8 mm step): published vs eapopt on eq. (3)", "",
             "| case | overshoot % (paper) | overshoot % (eapopt) | settling (paper) | settling 5% | settling 2% "
             "| rise (paper) | rise (eapopt) |",
             "|---|---|---|---|---|---|---|---|"]
    fig15 = sims.pop("_fig15")
    for (lab, sim), key in zip(sims.items(), ("no_saturation", "with_saturation", "with_anti_windup")):
        m = step_metrics(sim.t, sim.r, sim.y, sim.usat, sim.u)
        p = pv.TABLE3[key]
        lines.append(f"| {lab} | {p['overshoot_pct']} | {m.overshoot_pct:.2f} | {p['settling_s']} | "
                     f"{m.settling_time_5pct_s:.2f} | {m.settling_time_s:.2f} | {p['rise_s']} | {m.rise_time_s:.2f} |")
    ratio = fig15[0] / fig15[1]
    lines += ["", "![Fig. 8](fig08-step-0.8mm-table3.png)", "",
              "![Figs. 11-12](fig11-12-back-and-forth-3V.png)", "",
              "### The 50 um step (Figs. 13-15) on the virtual rig", "",
              f"The input moves over {fig15[2]:.3f} V after the step (the paper: 0.186 V min-max). The FFT of the "
              f"recorded position has a mean magnitude of {fig15[0]:.2e} mm in 2.55-3.05 Hz against {fig15[1]:.2e} mm "
              f"on its flanks (1.8-2.55 and 3.05-3.8 Hz), a ratio of {ratio:.2f}"
              + (": no peak. " if ratio < 2.0 else ": a peak (unexpected for a model without a mode there). ")
              + ("eq. (3) has only real poles and no mode near 2.8 Hz, so the paper's Fig. 15 peak (the strip's "
                 "first bending mode) is outside what the published model can show."
                 if all(abs(p.imag) < 1e-12 for p in m3.poles()) else ""),
              "", "![Figs. 13-14](fig13-14-step-50um-rig.png)", "", "![Fig. 15](fig15-fft-50um-rig.png)", ""]
    return lines


def _limits_section(cmp, prob, say: Callable):
    """The physical limits (LP over the input sequence) against every design's settling time."""
    from eapopt.tuning import make_tuning_problem, physical_limits

    tp = make_tuning_problem(prob, objective="settling", scenarios=["step-0.8mm", "step-50um"])
    limits = physical_limits(tp)
    say("physical limits (LP over the input sequence) computed")
    lines = ["## Against the physical limit", "",
             "The best 2 % settling time any input sequence within the drive limits can reach on eq. (3)",
             "(a linear program over the input sequence, bisection on the settling index):", "",
             "| scenario | physical limit (s) | " + " | ".join(md_cell(d.label) for d in cmp.designs) + " |",
             "|---|---|" + "---|" * len(cmp.designs)]
    for name, lim in limits.items():
        cells = [fmt(r["settling_time_s"]) for d in cmp.designs for r in cmp.rows
                 if r["design"] == d.label and r["scenario"] == name]
        lines.append(f"| {name} | {fmt(lim.settling_time_s)} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines, limits


def _key_results(cmp, limits, design_failures) -> list[str]:
    """The summary at the top of the report, from the numbers computed below it."""
    rows = {(r["design"], r["scenario"]): r for r in cmp.rows}
    lim = limits.get("step-0.8mm")
    out = ["## Key results", ""]

    def line(label: str) -> str:
        r = rows.get((label, "step-0.8mm"))
        if r is None:
            return ""
        return (f"2 % settling {fmt(r['settling_time_s'])} s, overshoot {fmt(r['overshoot_pct'])} %, "
                f"PM {fmt(r['phase_margin_deg'])} deg (smallest over every crossover), "
                f"{fmt(r['max_stable_delay_samples'])} whole samples of delay tolerated")

    if lim is not None:
        out.append(f"- **Physical limit** (0.8 mm step, +-7 V, eq. (3)): no input sequence settles faster than "
                   f"{fmt(lim.settling_time_s)} s.")
    for d in cmp.designs:
        out.append(f"- **{d.label}**: {line(d.label)}.")
    for lab, why, model_, eq3 in design_failures:
        text = f"- **Paper method on the {lab} model: no design.** {why}."
        num_f, _ = model_.tf_num_den()
        num_3, _ = eq3.tf_num_den()
        s_fit, s_eq3 = np.polyval(num_f, -1.0), np.polyval(num_3, -1.0)
        if "unstable" in why and np.sign(s_fit) != np.sign(s_eq3):
            text += (f" The fitted plant's numerator at z = -1 has the opposite sign to eq. (3)'s ({s_fit:.3g} vs "
                     f"{s_eq3:.3g}): the models agree where the chirp excites (<= 1 Hz) and differ at Nyquist "
                     "(125 Hz), where eq. (4)'s derivative pole at z = -1 makes closed-loop stability hang on "
                     "that sign.")
        out.append(text)
    for d, ev in zip(cmp.designs, cmp.evaluations):
        if d.label != "tuned: settling":
            continue
        r = rows[(d.label, "step-0.8mm")]
        f_top = max(c.frequency_hz for c in ev.margins.gain_crossovers)
        warn = []
        if f_top > 2.0:
            warn.append(f"the loop crosses over at {f_top:.3g} Hz, far above the band the identification data "
                        "excite (<= 1 Hz, see the Bode band)")
        if r["max_stable_delay_samples"] < 1:
            warn.append(f"it tolerates {fmt(r['max_stable_delay_samples'])} samples of computation delay "
                        "(a DSP board adds one)")
        if warn:
            out.append(
                "- **Read the settling-tuned design with care.** With PM >= 60 deg as the only constraint the "
                f"gains grow large (Kp = {d.Kp:.4g} V/mm, Ki = {d.Ki:.4g} V/(mm s)); " + "; ".join(warn) + ". "
                "`problems/paper-robust.toml` (one-sample delay, Ms and noise-gain limits) gives the design to deploy.")
    out.append("")
    return out


def _fit_stage(folder: Path, files: list, say: Callable, quick: bool):
    """Identification on the embedded data; returns (report lines, fitted model or None)."""
    try:
        from eapopt.identification import fit
    except ImportError:
        say("identification not available; skipping the fit")
        return (["## Identification", "", "_Not available in this build._", ""], None, None)
    from eapopt.data.iodata import load_data
    from eapopt.identification import frequency_response_band, io_spectrum
    from eapopt.identification import plotting as pf
    from eapopt.report.plotting import plot_io_record

    data = load_data(data_file("eap_chirp.csv"))
    plot_io_record(data.t, data.u, data.y, units=data.units[1:], path=folder / "fig04-chirp-experiment.png",
                   title="Fig. 4 redrawn: the (simulated) chirp experiment, 0.01 -> 1 Hz, 7 V")
    files.append(folder / "fig04-chirp-experiment.png")
    vals = [load_data(data_file(n)) for n in ("eap_chirp_val.csv", "eap_step_val.csv")]
    res = fit(data, structure="armax", orders=(3, 3, 3, 0), validation=vals)
    files.append(save_model(res.model, folder / "model-armax-3330.json",
                            extra=_untimed(res.model_json_extra(), "model-armax-3330.json")))
    figs = {"fig06-fit.png": lambda p: pf.plot_measured_vs_model(res, path=p),
            "fig05-fft.png": lambda p: pf.plot_io_fft(io_spectrum(data), f_max=5.0, path=p),  # Fig. 5's range
            "fit-residuals.png": lambda p: pf.plot_residual_correlations(res.residuals, path=p),
            "fit-bode.png": lambda p: pf.plot_bode_band(frequency_response_band(res), frf=res.frf, path=p)}
    for name, draw in figs.items():
        draw(folder / name)
        files.append(folder / name)
    say(f"ARMAX(3,3,3,0) fitted: loss {res.loss:.6g}, validation fit {res.validation_fit:.2f} %")
    lines = ["## Identification (ARMAX 3-3-3-0, the paper's structure)", "", "```", _untimed_text(res.summary()), "```", "",
             "![chirp experiment (Fig. 4)](fig04-chirp-experiment.png)", "",
             "![measured vs model (Fig. 6)](fig06-fit.png)", "", "![FFT (Fig. 5)](fig05-fft.png)", "",
             "![residual tests](fit-residuals.png)", "", "![Bode with uncertainty](fit-bode.png)", ""]
    if not quick:
        from eapopt.identification.order_selection import select_order

        sel = select_order(data, validation=vals, progress=progress_enabled())
        lines += ["### Order selection", "", "```", sel.table(), "```", ""]
        say("order selection done")
        b = sel.best
        if b is not None:
            pref = fit(data, structure=b.structure, orders=b.orders, validation=vals)
            files.append(save_model(pref.model, folder / f"model-{b.structure}-preferred.json",
                                    extra=_untimed(pref.model_json_extra(), f"model-{b.structure}-preferred.json")))
            lines += [f"### The order eapopt's selection prefers: {b.structure.upper()} {tuple(b.orders)}", "",
                      "```", _untimed_text(pref.summary()), "```", ""]
            say(f"preferred order {b.structure} {tuple(b.orders)} fitted: validation fit {pref.validation_fit:.2f} %")
            return lines, res.model, (f"{b.structure.upper()} {tuple(b.orders)}", pref.model)
    return lines, res.model, None


def _tune_stage(say: Callable):
    """Tuned designs (settling, overshoot, robust); returns (report lines, designs)."""
    try:
        from eapopt.tuning import tune
    except ImportError:
        say("tuning not available; skipping")
        return (["## Tuning", "", "_Not available in this build._", ""], [])
    from eapopt.problem.problem_file import default_problem_path, load_problem

    lines = ["## Tuned designs (NLP over the saturated closed loop, verified by exact simulation)", ""]
    out = []
    for label, prob_name, objective in (("tuned: settling", "paper", "settling"),
                                         ("tuned: overshoot", "paper", "overshoot"),
                                         ("tuned: settling, robust problem", "paper-robust", "settling")):
        prob = load_problem(default_problem_path(prob_name))
        res = tune(prob, objective=objective, progress=False)
        say(f"{label}: {res.summary_line()}")
        lines += [f"### {label} (`problems/{prob_name}.toml`)", "", "```", _untimed_text(res.summary()), "```", ""]
        if res.verified:
            out.append((res.design.replace(name=label), res.solver_record()))
    return lines, out
