"""eapopt reproduce: the whole study, quick variant (no order sweep)."""

import re

import pytest

from eapopt.reproduce import reproduce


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


def test_committed_results_exist():
    """results/ is committed so readers see the outputs without running anything."""
    from pathlib import Path

    res = Path(__file__).resolve().parents[1] / "results"
    assert (res / "report.md").is_file() and (res / "compare-response-step-0.8mm.png").is_file()
