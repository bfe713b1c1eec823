"""eapopt reproduce: the whole study, quick variant (no order sweep), checked by its numbers."""

import csv
import json
import re
from pathlib import Path

import pytest

from eapopt.study.reproduce import reproduce

pytestmark = pytest.mark.slow  # the whole study (25 s on 2 cores): CI runs it with -m slow


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    return reproduce(out, quick=True, progress=False)


def test_report_and_figures_written(run):
    names = {p.name for p in run.files}
    for f in ("report.md", "compare.md", "compare.csv", "paper-check.md", "fig06-fit.png", "fig05-fft.png",
              "fig08-step-0.8mm-table3.png", "fig04-chirp-experiment.png", "fig13-14-step-50um-rig.png",
              "fig15-fft-50um-rig.png", "compare-bode.png", "compare-nyquist.png", "model-armax-3330.json"):
        assert f in names
        assert (run.folder / f).stat().st_size > 500


def _settling(report: str, label: str) -> float:
    m = re.search(rf"\*\*{re.escape(label)}\*\*: 2 % settling ([0-9.]+) s", report)
    assert m, label
    return float(m.group(1))


def test_key_results_are_consistent(run):
    rep = (run.folder / "report.md").read_text()
    limit = float(re.search(r"settles faster than ([0-9.]+) s", rep).group(1))
    tuned = _settling(rep, "tuned: settling")
    paper = _settling(rep, "paper method, eq. (3), PM 60")
    robust = _settling(rep, "tuned: settling, robust problem")
    assert limit <= tuned < robust < paper          # physics <= NLP, robustness costs speed
    assert tuned <= 1.05 * limit                      # issue target: within 5 % of the physical limit
    assert "no design" in rep                         # the fitted ARMAX case is reported, not hidden


def test_report_numbers(run):
    """The report's tables carry the recomputed numbers (deterministic: no timing, seeded rig)."""
    rep = (run.folder / "report.md").read_text()
    # Table 2 as printed, and the paper's method on eq. (3) for PM = 60 deg
    assert "| Table 2 as published | 0.66225 | -0.9583 | 0.9279 | 0.64894 | 11.68817 | 3e-05 |" in rep
    assert "| paper method on eq. (3), PM 60 | 0.545292 | -0.958265 | 0.927602 | 0.534325 | 9.66352 | " in rep
    assert re.search(r"\| paper method on eq\. \(3\), PM 60 \|.*\| 60\.000 \| 0\.1560 \|", rep)
    # the physical limit of the 0.8 mm step within +-7 V, from the LP
    limit = float(re.search(r"settles faster than ([0-9.]+) s", rep).group(1))
    assert limit == pytest.approx(1.552, abs=5e-4)
    # Table 3 recomputed on eq. (3) (published | eapopt | ...)
    for row in ("| without saturation | 10.33 | 12.57 | 6.26 | 3.74 | 4.14 | 1.35 | 1.27 |",
                "| with +-7 V saturation | 3.24 | 11.05 | 13.29 | 4.90 | 5.34 | 1.69 | 1.43 |",
                "| saturation + anti-windup Ka = 50 | 1.58 | 5.86 | 4.61 | 3.45 | 4.21 | 1.69 | 1.43 |"):
        assert row in rep
    assert "**Table 2 (printed)**: 2 % settling 4.212 s, overshoot 5.857 %, PM 57.4 deg" in rep


def test_comparison_csv_and_design_files(run):
    rows = {(r["design"], r["scenario"]): r for r in csv.DictReader((run.folder / "compare.csv").open())}
    t2 = rows[("Table 2 (printed)", "step-0.8mm")]
    assert float(t2["settling_time_s"]) == pytest.approx(4.212, abs=1e-9)
    assert float(t2["phase_margin_deg"]) == pytest.approx(57.3968, abs=1e-4)
    assert float(t2["peak_u"]) == 7.0 and t2["verified"] == "False"  # PM 57.4 < 60
    p = rows[("paper method, eq. (3), PM 60", "step-0.8mm")]
    assert float(p["settling_time_s"]) == pytest.approx(4.616, abs=1e-9) and p["verified"] == "True"
    bf = rows[("Table 2 (printed)", "back-and-forth")]
    assert float(bf["peak_u"]) == 3.0 and bf["settling_time_s"] == "inf"  # +-3 V cannot hold 0.8 mm
    d = json.loads((run.folder / "design-paper-method--eq---3---pm-60.json").read_text())
    assert (d["Ka"], d["u_min"], d["u_max"], d["Ts"]) == (50.0, -7.0, 7.0, 0.004)
    assert d["margins"]["phase_margin_deg"] == pytest.approx(60.0, abs=1e-6)


def test_paper_check_written_is_the_committed_one(run):
    doc = Path(__file__).resolve().parents[1] / "docs" / "paper-check.md"
    assert (run.folder / "paper-check.md").read_text() == doc.read_text()


def test_committed_results_are_the_librarys():
    """results/ is committed so readers see the outputs without running anything: every figure the
    report shows is there, and the committed designs carry the numbers the library computes now."""
    import eapopt as ea

    res = Path(__file__).resolve().parents[1] / "results"
    report = (res / "report.md").read_text()
    figures = set(re.findall(r"\(([\w.-]+\.png)\)", report))
    assert figures and all((res / f).is_file() for f in figures), sorted(f for f in figures if not (res / f).is_file())
    paper = ea.design_paper(ea.paper_model(), pm_deg=60)
    committed = ea.load_design(res / "design-paper-method--eq---3---pm-60.json")
    for k in ("Kp", "Ki", "Kd"):
        assert getattr(committed, k) == pytest.approx(getattr(paper.pid, k), rel=1e-9), k
    tuned = json.loads((res / "design-tuned--settling.json").read_text())
    prob = ea.load_problem("paper")
    step = next(sc for sc in prob.scenarios if sc.name == "step-0.8mm")
    m = ea.simulate(ea.paper_model(), ea.load_design(res / "design-tuned--settling.json"), step.reference).metrics()
    assert tuned["metrics"]["step-0.8mm"]["settling_time_s"] == pytest.approx(m.settling_time_s, abs=1e-12)


def test_tracked_files_carry_no_wall_times(run):
    """Wall times go to timings.json (git-ignored in results/), so a rerun rewrites nothing."""
    rep = (run.folder / "report.md").read_text()
    assert "total time" not in rep and not re.search(r"; total [0-9.]+ s", rep) and "Generated by" in rep
    for p in run.folder.glob("*.json"):
        if p.name != "timings.json":
            assert '"time_s"' not in p.read_text(), p.name
    timings = json.loads((run.folder / "timings.json").read_text())
    assert timings["total"] > 0 and "model-armax-3330.json" in timings
    ignored = (Path(__file__).resolve().parents[1] / ".gitignore").read_text()
    assert "/results/timings.json" in ignored


def test_a_file_with_the_same_bytes_is_not_rewritten(tmp_path):
    import os

    from eapopt._util.files import atomic_write_text

    p = atomic_write_text(tmp_path / "a.txt", "same\n")
    os.utime(p, ns=(1_000_000_000, 1_000_000_000))
    atomic_write_text(p, "same\n")
    assert p.stat().st_mtime_ns == 1_000_000_000 and sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]
    atomic_write_text(p, "changed\n")
    assert p.read_text() == "changed\n" and p.stat().st_mtime_ns != 1_000_000_000


def test_tradeoff_section(run):
    """The report's trade-off curve (quick: three Ms limits on paper.toml) with the paper's design marked."""
    from eapopt.loop.stability_margins import margins
    from eapopt.study import paper_design, paper_model

    rep = (run.folder / "report.md").read_text()
    assert "## Trade-off curves (`eapopt tradeoff`)" in rep and "![tradeoff-paper-ms.png](tradeoff-paper-ms.png)" in rep
    assert (run.folder / "tradeoff-paper-ms.png").stat().st_size > 5000
    ms = margins(paper_model(), paper_design().pid).ms
    assert f"The paper's design: Ms {ms:.4g}, settling 4.616 s." in rep
    rows = [r for r in rep.splitlines() if r.startswith("| 0.8 |") or r.startswith("| 1.2 |") or r.startswith("| 1.6 |")]
    assert len(rows) == 3 and all("| verified |" in r for r in rows)
