"""From the fit to the design: experiment design, the supported band in design, alternatives as robust plants."""

from __future__ import annotations

import numpy as np
import pytest

import eapopt as ea
from eapopt.cli import main
from eapopt.errors import IdentificationError
from eapopt.identification import fit
from eapopt.identification.experiment import PRBS_3DB, design_experiment, load_input
from eapopt.study import paper_model, paper_rig

TS = 0.004


@pytest.mark.parametrize("kind", ["multisine", "prbs", "chirp"])
def test_experiment_excites_the_band_asked_for(kind):
    e = design_experiment((0.05, 60.0), 7.0, 30.0, TS, kind)
    assert e.t.size == 7500 and np.max(np.abs(e.u)) == pytest.approx(7.0, rel=1e-6)
    ex = e.excitation
    assert ex.pe_order > 150 and not ex.narrow_band
    assert ex.f_hi_hz > 0.8 * 60.0 and ex.f_lo_hz < 2.0
    if kind == "multisine":
        assert e.details["lines"] == 1799 and e.crest_factor < 2.0  # Schroeder phases
    if kind == "prbs":
        k = e.details["bit_samples"]
        assert k == int(PRBS_3DB / (60.0 * TS)) and PRBS_3DB / (k * TS) >= 60.0
        assert (2 ** e.details["register_bits"] - 1) * k * TS >= 1 / 0.05
    assert "supports models with na + nb + nf <=" in e.describe()


def test_experiment_bad_input(tmp_path, capsys):
    for band, msg in (((0.05, 130.0), "not below the Nyquist"), ((0.001, 1.0), "resolves frequencies down to"),
                      ((2.0, 1.0), "0 < F1 < F2")):
        with pytest.raises(IdentificationError, match=msg):
            design_experiment(band, 7.0, 30.0, TS)
    with pytest.raises(IdentificationError, match="amplitude must be positive"):
        design_experiment((0.1, 1.0), -1.0, 30.0, TS)
    assert main(["experiment", "--band", "0.05", "200", "--amplitude", "7", "--duration", "30", "--ts", "0.004",
                 "--out", str(tmp_path / "x.csv")]) == 2
    assert "Nyquist" in capsys.readouterr().err and not (tmp_path / "x.csv").exists()


def test_broadband_experiment_supports_the_pole_the_paper_design_cancels(tmp_path, capsys):
    """experiment -> rig -> fit -> design: with an input reaching 100 Hz the data determine eq. (3)'s pole at
    -0.958 (one minimum, no alternatives) and the paper design made on the fit holds on eq. (3); on the
    0.01-1 Hz chirp the same pole is outside the supported band and the design says so."""
    inp = tmp_path / "in.csv"
    assert main(["experiment", "--band", "0.05", "100", "--amplitude", "7", "--duration", "30", "--ts", "0.004",
                 "--kind", "prbs", "--out", str(inp)]) == 0
    assert "supports models with" in capsys.readouterr().out
    t, u = load_input(inp)
    assert t.size == 7500
    data = tmp_path / "rig.csv"
    assert main(["rig", "open-loop", "--input", str(inp), "--seed", "3", "--out", str(data)]) == 0
    model_json = tmp_path / "m.json"
    assert main(["fit", str(data), "--out", str(model_json), "--quiet"]) == 0
    r = fit(ea.load_data(data), "armax", (3, 3, 3, 0))
    assert r.alternatives == () and not r.excitation.narrow_band
    assert np.min(np.abs(r.model.poles() + 0.958)) < 0.01
    capsys.readouterr()
    assert main(["design", "--model", str(model_json)]) == 0
    assert "Warning" not in capsys.readouterr().out  # the cancelled -0.958 is supported by these data
    d = ea.design_paper(r.model, pm_deg=60, supported_band_hz=r.excitation.supported_hz)
    m = ea.margins(paper_model(), d.pid)
    assert d.warnings == () and m.closed_loop_stable and m.phase_margin_deg >= 55
    # the paper's chirp supports 0.033-1.2 Hz: both cancelled poles, -0.958 (125 Hz) and 0.928 (2.97 Hz), are above
    w = ea.design_paper(paper_model(), pm_deg=60, supported_band_hz=(1 / 30, 1.2)).warnings
    assert len(w) == 2 and "the design cancels the pole -0.9583 (125 Hz), outside the band" in " ".join(w)
    assert "the design cancels the pole 0.9276 (2.99 Hz)" in " ".join(w)


def test_alternatives_are_robust_plants(tmp_path, capsys):
    from eapopt.models.polynomial import save_model
    from eapopt.tuning.robust import load_model_covariance, plant_set

    data = paper_rig(paper_model(), seed=2).run_open_loop(ea.chirp(0.01, 1.0, 30.0, TS, 7.0)[1])
    r = fit(data, "armax", (3, 3, 3, 0))
    stable_alts = [a for a in r.alternatives if a.model.is_stable()]
    assert stable_alts, "the chirp leaves several minima the data cannot rule out"
    plants, names = plant_set(r.model, 2 + len(stable_alts), fit=r, seed=0)
    assert plants[0] == r.model and names[1].startswith("alternative (")
    assert [p.B for p in plants[1:1 + len(stable_alts)]] == [a.model.B for a in stable_alts]
    path = tmp_path / "m.json"
    save_model(r.model, path, extra=r.model_json_extra())
    mc = load_model_covariance(path)
    assert [a.model.B for a in mc.alternatives] == [a.model.B for a in r.alternatives]
    # compare --robust over the fit's plants says where they come from
    design = tmp_path / "paper.json"
    assert main(["design", "--model", "paper-eq3", "--out", str(design)]) == 0
    capsys.readouterr()
    assert main(["compare", str(design), "--model", str(path), "--robust", "3", "--scenario", "step-50um"]) == 0
    err = capsys.readouterr().err
    assert f"from the fit in {path}: the nominal model, its {len(stable_alts)} stable alternative minima" in err
    # a fit with one minimum (least squares): said so
    one = fit(data, "arx", (3, 3, 0))
    p2 = tmp_path / "arx.json"
    save_model(one.model, p2, extra=one.model_json_extra())
    assert main(["compare", str(design), "--model", str(p2), "--robust", "3", "--scenario", "step-50um"]) == 0
    assert "no alternatives (the data separated the minima: only one exists)" in capsys.readouterr().err


@pytest.mark.slow
def test_chain_on_fitted_models():
    """fit -> design, verified on eq. (3): tune on the default fit of the paper's chirp, and
    the paper design and tune on the default fit of a broadband experiment, are stable with PM >= 55 deg and
    settle within 15 % of what the fitted model said."""
    from ident_study import chain, rig_case

    for seed in (1, 2, 3):
        _, checks = chain(rig_case(seed).data, robust=False)
        tuned = [c for c in checks if c.what == "tune"][0]
        assert tuned.ok, tuned
        _, checks = chain(rig_case(seed, broadband=True).data, robust=False)
        assert [c.what for c in checks] == ["paper design", "tune"] and all(c.ok for c in checks), checks
        assert all(not c.warnings for c in checks)  # the broadband data support the cancelled poles


@pytest.mark.slow
def test_study_set_sample():
    """A sample of the benchmark's study set: every ARMAX-noise case reaches the truth-started optimum with the
    same noise-free fit; on the rig (output-error noise) the data cannot separate the minima, which is flagged."""
    from ident_study import armax_case, rig_case, run_case

    for sigma in (1.5e-3, 5e-3):
        for seed in range(4):
            o = run_case(armax_case(seed, sigma))
            assert o.success, (o.case.data.name, o.rel, o.nf, o.nf0)
    rig = [run_case(rig_case(seed)) for seed in range(1, 7)]
    assert sum(o.success for o in rig) >= 4  # the benchmark's 20 seeds: 15 (docs/identification.md)
    assert all(o.flagged for o in rig if not o.success)
