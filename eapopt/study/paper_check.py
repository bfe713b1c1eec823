"""Every number the paper publishes that its own equations let us compute, checked.

:func:`paper_check` recomputes them from eq. (3) (and eq. (2)) with eapopt's
design, margins, simulation and metrics, and :func:`render_markdown` writes
``docs/paper-check.md`` (``eapopt paper-check --out docs/paper-check.md``).
Nothing is tuned to make a number match.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from eapopt._util.formatting import fmt
from eapopt.data.signals import step
from eapopt.designs.pole_cancellation import design_paper, pid_from_pole_cancellation
from eapopt.loop.evaluation import evaluate
from eapopt.loop.pid import PID
from eapopt.loop.scenarios import Scenario
from eapopt.loop.stability_margins import margins
from eapopt.study import paper_values as pv
from eapopt.study.models import paper_eq2_model, paper_model

__all__ = ["CheckRow", "PaperCheck", "paper_check", "render_markdown"]


@dataclass(frozen=True)
class CheckRow:
    """One published number against its recomputation."""

    section: str
    quantity: str
    published: float | str
    computed: float | str
    digits: int | None
    note: str

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class PaperCheck:
    rows: tuple[CheckRow, ...]
    findings: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"rows": [r.to_dict() for r in self.rows], "findings": list(self.findings)}


def _row(section, quantity, published, computed, note="", score=True) -> CheckRow:
    digits = None
    if score and isinstance(published, (int, float)) and isinstance(computed, (int, float)) and math.isfinite(computed):
        digits = pv.matching_digits(float(published), float(computed))
    return CheckRow(section, quantity, published, computed, digits, note)


def _dc_gain_range(num, den, num_decimals, den_decimals) -> tuple[float, float]:
    """DC gain range over every coefficient perturbed by half a unit of its last printed digit."""
    lo, hi = math.inf, -math.inf
    hn = [0.5 * 10.0 ** -d for d in num_decimals]
    hd = [0.5 * 10.0 ** -d for d in den_decimals]
    for sn in itertools.product((-1, 1), repeat=len(num)):
        n = sum(c + s * h for c, s, h in zip(num, sn, hn))
        for sd in itertools.product((-1, 1), repeat=len(den) - 1):
            d = den[0] + sum(c + s * h for c, s, h in zip(den[1:], sd, hd[1:]))
            g = n / d
            lo, hi = min(lo, g), max(hi, g)
    return lo, hi


def paper_check() -> PaperCheck:
    """Recompute the paper's numbers; see the module docstring.

    One section of the paper per helper below, in the order of ``docs/paper-check.md``;
    each appends its rows and findings.
    """
    m = paper_model()
    rows: list[CheckRow] = []
    findings: list[str] = []
    _check_table2(m, rows, findings)
    t2pid = _check_margins(m, rows, findings)
    t3 = _check_table3(m, t2pid, rows, findings)
    _check_section5(m, t3, rows, findings)
    _check_eq2(m.dc_gain(), rows, findings)
    _check_unscored(rows)
    return PaperCheck(tuple(rows), tuple(findings))


def _check_table2(m, rows: list, findings: list) -> None:
    """eq. (3)'s poles against Table 2's pd1, pd2; Table 2's gains; which target gives kc."""
    t2 = pv.TABLE2
    poles = sorted(m.poles().real)
    rows.append(_row("Table 2", "pd1 (plant pole of eq. (3))", t2["pd1"], poles[0],
                     "eq. (3)'s pole -0.958265 rounds to the printed -0.9583"))
    rows.append(_row("Table 2", "pd2 (plant pole of eq. (3))", t2["pd2"], poles[1],
                     "eq. (3)'s pole is 0.927602; the printed 0.9279 is not its rounding "
                     "(3.0e-4 away): the design cancelled a pole of a model more precise than eq. (3)"))
    findings.append(
        f"The poles of eq. (3) are {poles[0]:.6f}, {poles[1]:.6f} and {poles[2]:.6f}. Table 2 cancels "
        f"-0.9583 and 0.9279; the second is not eq. (3)'s 0.9276, so Table 2 was computed from an "
        "unrounded model, not from the printed eq. (3)."
    )

    # Table 2 gains from kc and the printed pd1, pd2 (eq. (4) = eq. (5))
    printed = design_paper(m, kc=t2["kc"], cancel=(t2["pd1"], t2["pd2"]))
    printed_pd = (t2["pd1"], t2["pd2"])
    Kp, Ki, Kd = pid_from_pole_cancellation(t2["kc"], *printed_pd, pv.TS_S)
    rows.append(_row("Table 2", "Kp from kc, pd1, pd2 (V/mm)", t2["Kp"], Kp, "eq. (4) matched to eq. (5)"))
    rows.append(_row("Table 2", "Ki from kc, pd1, pd2 (V/(mm s))", t2["Ki"], Ki, ""))
    rows.append(_row("Table 2", "Kd from kc, pd1, pd2 (V s/mm)", t2["Kd"], Kd,
                     "printed to one significant digit: 2.66e-5 rounds to 3e-5"))
    exact = design_paper(m, kc=t2["kc"])
    rows.append(_row("Table 2", "Ki from kc with eq. (3)'s exact poles", t2["Ki"], exact.pid.Ki,
                     "cancelling eq. (3)'s own poles changes Ki in the 3rd digit (through pd2)"))

    # which target gives kc = 0.66225?
    d60 = design_paper(m, pm_deg=t2["target_pm_deg"], cancel=printed_pd)
    dfc = design_paper(m, crossover_hz=t2["target_crossover_hz"], cancel=printed_pd)
    rows.append(_row("Table 2", "kc for PM = 60 deg (V/mm)", t2["kc"], d60.kc,
                     f"the 60 deg target puts the crossover at {d60.design_crossover_hz:.4f} Hz"))
    rows.append(_row("Table 2", "kc for crossover 0.171 Hz (V/mm)", t2["kc"], dfc.kc,
                     f"the PM there is {dfc.margins.phase_margin_deg:.2f} deg"))
    findings.append(
        f"No stated target reproduces kc = 0.66225: a 60 deg phase margin needs kc = {d60.kc:.5f} "
        f"(crossover {d60.design_crossover_hz:.4f} Hz) and a 0.171 Hz crossover needs kc = {dfc.kc:.5f} "
        f"(PM {dfc.margins.phase_margin_deg:.2f} deg). kc = 0.66225 is the gain of a "
        f"{printed.margins.phase_margin_deg:.2f} deg margin at {printed.margins.crossover_hz:.4f} Hz."
    )


def _check_margins(m, rows: list, findings: list) -> PID:
    """The margins of Table 2's gains as printed; returns that PID (unsaturated, Ka = 0)."""
    t2 = pv.TABLE2
    t2pid = PID(t2["Kp"], t2["Ki"], t2["Kd"], Ts=pv.TS_S, method="paper", name="Table 2")
    mg = margins(m, t2pid)
    rows.append(_row("Sec. 4 / Concl.", "phase margin of Table 2 gains (deg)", t2["target_pm_deg"],
                     mg.phase_margin_deg, "smallest over all gain crossovers"))
    rows.append(_row("Sec. 4 / Concl.", "gain crossover of Table 2 gains (Hz)", t2["target_crossover_hz"],
                     mg.crossover_hz, ""))
    extra = [c for c in mg.gain_crossovers if c.frequency_hz > 1.0]
    if extra:
        c = extra[0]
        findings.append(
            f"The Table 2 loop has a second gain crossover at {c.frequency_hz:.2f} Hz (eq. (4)'s derivative "
            f"pole at z = -1 makes |C| infinite at Nyquist); its margin is {c.margin:.1f} deg, so the "
            f"low-frequency crossover sets the PM. GM = {mg.gain_margin_db:.3g} dB, Ms = {mg.ms:.3f}, "
            f"delay margin = {mg.delay_margin_samples:.3f} samples."
        )

    rows.append(_row("Sec. 4", "whole samples of extra delay the Table 2 loop tolerates", "(a DSP board has >= 1)",
                     float(mg.max_stable_delay_samples),
                     "one sample of computation delay destabilises the loop", score=False))
    if mg.max_stable_delay_samples < 1:
        findings.append(
            "With one sample of computation delay (what a DSP board that samples, computes, then writes "
            "adds) the Table 2 loop on eq. (3) is unstable: |L| is infinite at Nyquist (eq. (4)'s z = -1 "
            "derivative pole), so a delay that rotates the near-Nyquist part of the Nyquist curve changes "
            "the encirclements of -1. The paper's experiments ran on such a board, which again says the "
            "real plant is not eq. (3) at high frequency (or the law ran with a filtered derivative)."
        )
    return t2pid


def _check_table3(m, t2pid: PID, rows: list, findings: list) -> dict:
    """Table 3 (the simulated 0.8 mm step) recomputed; returns the metrics of its three cases."""
    lim = pv.DRIVE_LIMIT_V
    sc = (Scenario("step-0.8mm", step(0.8, duration=20.0), -math.inf, math.inf),)
    sc7 = (Scenario("step-0.8mm", step(0.8, duration=20.0), -lim, lim),)
    cases = {
        "no_saturation": (t2pid, sc),
        "with_saturation": (t2pid.replace(Ka=0.0), sc7),
        "with_anti_windup": (t2pid.replace(Ka=pv.TABLE2["Ka_with"]), sc7),
    }
    t3 = {}
    for key, (pid, scen) in cases.items():
        res = evaluate(m, pid, scen).scenarios[0].first
        t3[key] = res
        pub = pv.TABLE3[key]
        lab = key.replace("_", " ")
        rows.append(_row("Table 3", f"{lab}: overshoot (%)", pub["overshoot_pct"], res.overshoot_pct, ""))
        rows.append(_row("Table 3", f"{lab}: settling 5% (s)", pub["settling_s"], res.settling_time_5pct_s,
                         "the text says 5% (and later 2%)"))
        rows.append(_row("Table 3", f"{lab}: settling 2% (s)", pub["settling_s"], res.settling_time_s, ""))
        rows.append(_row("Table 3", f"{lab}: rise 10-90% (s)", pub["rise_s"], res.rise_time_s, ""))
    findings.append(_table3_finding(t3))
    return t3


def _table3_finding(t3: dict) -> str:
    ns, ws, aw_ = t3["no_saturation"], t3["with_saturation"], t3["with_anti_windup"]
    orderings = []
    if ws.overshoot_pct < ns.overshoot_pct:
        orderings.append("saturated overshoot below the unsaturated one (the drive limit also caps the first push)")
    if aw_.overshoot_pct < ws.overshoot_pct:
        orderings.append("anti-windup lowers the saturated overshoot")
    if aw_.settling_time_s < ws.settling_time_s and aw_.settling_time_5pct_s < ws.settling_time_5pct_s:
        orderings.append("anti-windup settles faster than plain saturation")
    if ws.rise_time_s > ns.rise_time_s:
        orderings.append("the rise time grows under saturation")
    pub = [pv.TABLE3[k]["settling_s"] for k in ("no_saturation", "with_saturation", "with_anti_windup")]
    ratios = [p_ / m_ for p_, res in zip(pub, (ns, ws, aw_))
              for m_ in (res.settling_time_5pct_s, res.settling_time_s)]
    return (
        "Table 3 is not reproduced by eq. (3) with the Table 2 gains: unsaturated overshoot "
        f"{ns.overshoot_pct:.2f}% (published 10.33%), saturated without anti-windup "
        f"{ws.overshoot_pct:.2f}% (published 3.24%), with Ka = 50 {aw_.overshoot_pct:.2f}% (published 1.58%). "
        + (f"Reproduced: {'; '.join(orderings)}. " if orderings else "")
        + f"The published settling times (6.26 / 13.29 / 4.61 s) are {min(ratios):.2f} to {max(ratios):.2f} "
        "times eapopt's (5 % and 2 % bands)."
    )


def _check_section5(m, t3: dict, rows: list, findings: list) -> None:
    """Section 5's voltages: steady state, the back-and-forth test, the anti-windup savings."""
    dc = m.dc_gain()
    rows.append(_row("Sec. 5", "steady-state input for 0.8 mm (V)", pv.SECTION5["steady_state_u_without_aw_V"],
                     0.8 / dc, "eq. (3)'s DC gain 0.1286 mm/V needs 6.22 V; measured 2.2 V (1.8 V with AW)", score=True))
    rows.append(_row("Sec. 5", "input change for the 50 um step (V)", pv.SECTION5["micro_step_u_span_V"],
                     0.05 / dc, "published: min-max span of u; computed: steady-state change", score=False))
    lo, hi = _dc_gain_range(pv.EQ3_NUM[:3], pv.EQ3_DEN, (5, 5, 4), (0, 4, 4, 4))
    findings.append(
        f"eq. (3)'s DC gain is {dc:.4f} mm/V, a ratio of two sums that nearly cancel (num 9e-5, den 7e-4): "
        f"moving each printed coefficient by half a unit of its last digit moves the DC gain over "
        f"[{lo:.3f}, {hi:.3f}] mm/V. The measured 2.2 V for 0.8 mm implies about {0.8 / 2.2:.2f} mm/V, "
        "outside even that range; so either the experiment's operating point differs from the identification "
        "experiment's (EAP hydration changes the gain, as the paper notes) or eq. (3) is not the model used."
    )
    lim = pv.SECTION5["back_and_forth_limit_V"]
    need = pv.SECTION5["back_and_forth_step_mm"] / dc
    rows.append(_row("Sec. 5.3", "input to hold +-0.8 mm (V), limit +-3 V", lim, need,
                     "eq. (3) cannot hold 0.8 mm within +-3 V: the back-and-forth test is infeasible on the model",
                     score=False))
    findings.append(
        f"The back-and-forth experiment (+-0.8 mm, drive limited to +-{lim:g} V) is infeasible on eq. (3): holding "
        f"0.8 mm takes {need:.2f} V. The experiment held it, so the real strip had a DC gain above "
        f"{0.8 / lim:.3f} mm/V there, at least {0.8 / lim / dc:.1f} times eq. (3)'s."
    )
    aw, noaw = t3["with_anti_windup"], t3["with_saturation"]
    rows.append(_row("Sec. 5", "effort reduction by AW, simulated (%)", pv.SECTION5["overall_voltage_reduction_pct"],
                     100 * (1 - aw.effort / noaw.effort),
                     "published is experimental (16.1% in Sec. 5, 16.3% in abstract/conclusion)", score=False))
    rows.append(_row("Sec. 5", "peak abs(u) reduction by AW, simulated (%)", pv.SECTION5["peak_voltage_reduction_pct"],
                     100 * (1 - aw.peak_u / noaw.peak_u),
                     "both simulations sit at the 7 V limit; the published value is experimental", score=False))


def _check_eq2(dc: float, rows: list, findings: list) -> None:
    """eq. (2) as printed against eq. (3) (DC gain ``dc``)."""
    e2 = paper_eq2_model()
    rows.append(_row("Eq. (2)", "DC gain of eq. (2) vs eq. (3) (mm/V)", f"{dc:.4f} (eq. 3)", e2.dc_gain(), "", score=False))
    p2 = e2.poles()
    rows.append(_row("Eq. (2)", "largest pole modulus of eq. (2)", "stable model implied", float(np.max(np.abs(p2))),
                     "eq. (2) as printed is unstable", score=False))
    rows.append(_row("Eq. (2)", "largest root modulus of C in eq. (2)", "< 1 for a PEM noise model",
                     float(np.max(np.abs(e2.noise_zeros()))), "C as printed is not minimum phase", score=False))
    findings.append(
        "eq. (2) as printed cannot be the model of eq. (3): its A has roots "
        + ", ".join(f"{z.real:.4f}" for z in p2)
        + " (one outside the unit circle), its DC gain is "
        f"{e2.dc_gain():.4f} mm/V against {dc:.4f}, and its C has a root outside the unit circle, which a "
        "prediction-error fit never returns. B/A of eq. (2) and eq. (3) share neither poles nor zeros; see "
        "docs/eq2-vs-eq3.md."
    )


def _check_unscored(rows: list) -> None:
    """Published statements that are not a number eq. (3) can reproduce."""
    rows.append(_row("Table 2", "Ka unit", "mm/V", "1/s",
                     "Ka multiplies (usat - u) in V inside the integrator update, which is in V/s", score=False))
    rows.append(_row("Fig. 15", "2.8 Hz resonance in the model", pv.RESONANCE_HZ, "none",
                     "eq. (3)'s poles are real (0.995, 0.928, -0.958): the model has no resonance", score=False))
    rows.append(_row("Table 4", "experimental 0.8 mm step", "37.1% / 1.61 s / 0.79 s", "not computable",
                     "experimental data, not published", score=False))


def _cell(v) -> str:
    if isinstance(v, float):
        return "inf" if math.isinf(v) else fmt(v, 6)
    return str(v)


def render_markdown(check: PaperCheck) -> str:
    """``docs/paper-check.md``."""
    out = [
        "# The paper check",
        "",
        "Every number the paper publishes that can be computed from its own equations, recomputed by",
        "eapopt from eq. (3) (and eq. (2)) with the paper's Table 2 values. *Digits* counts the leading",
        "significant digits of the printed value that the computed value reproduces (after rounding to",
        "the same number of digits); blank where the comparison is not a like-for-like number.",
        "Regenerate with `eapopt paper-check --out docs/paper-check.md`. Nothing is tuned to match.",
        "",
        "## Findings",
        "",
    ]
    out += [f"- {f}" for f in check.findings]
    out += ["", "## Numbers", "", "| section | quantity | published | computed | digits | note |",
            "|---|---|---|---|---|---|"]
    for r in check.rows:
        d = "" if r.digits is None else str(r.digits)
        out.append(f"| {r.section} | {r.quantity} | {_cell(r.published)} | {_cell(r.computed)} | {d} | {r.note} |")
    out.append("")
    return "\n".join(out)
