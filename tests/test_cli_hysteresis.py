"""``eapopt fit --hysteresis`` and ``eapopt experiment --kind hysteresis`` through eapopt.cli.main, and the
one-line refusals of the commands that need a linear model."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_status import exit_code
from hysteresis_strip import estimation_input, strip, validation_input

import eapopt as ea
from eapopt.cli import main


@pytest.fixture(scope="module")
def strip_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("strip")
    s = strip(4)
    ea.save_data(s.record(estimation_input(24.0), 1, "est"), d / "est.csv")
    ea.save_data(s.record(validation_input(6, 12.0), 2, "val"), d / "val.csv")
    return d, s


@pytest.fixture(scope="module")
def fitted(strip_files):
    d, _ = strip_files
    out = d / "hm.json"
    rc = main(["fit", str(d / "est.csv"), "--hysteresis", "6", "--orders", "3", "3", "1",
               "--validate", str(d / "val.csv"), "--out", str(out), "--plot", str(d / "figs")])
    assert rc == 0
    return out


def test_fit_hysteresis_writes_a_hammerstein_model(strip_files, fitted):
    d, s = strip_files
    doc = json.loads(fitted.read_text())
    assert doc["kind"] == "eapopt.model" and len(doc["hysteresis"]["weights"]) == 6
    assert abs(doc["hysteresis_estimate"]["ratio"] - s.model.hysteresis_ratio()) < 0.02
    m = ea.load_model(fitted)
    assert isinstance(m, ea.HammersteinModel) and m.units == ("V", "mm")
    val = ea.load_data(d / "val.csv")
    assert ea.identification.nrmse_fit(val.y, m.simulate(val.u)) > 97.0
    assert (d / "figs" / "fit_hysteresis_loops.png").stat().st_size > 10_000
    assert (d / "figs" / "fit_measured_vs_model.png").stat().st_size > 10_000


def test_fit_hysteresis_quiet_line_reports_the_ratio(strip_files, capsys):
    d, _ = strip_files
    rc = main(["fit", str(d / "est.csv"), "--hysteresis", "3", "--orders", "2", "2", "1", "--quiet"])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(out) == 1 and "hysteresis ratio" in out[0] and "3 plays" in out[0]


@pytest.mark.parametrize("argv, what", [
    (["--hysteresis", "x"], "number of plays"),
    (["--hysteresis", "3", "--structure", "arx"], "OE linear part"),
    (["--hysteresis", "3", "--orders", "2", "2"], "NB NF NK"),
    (["--hysteresis", "3", "--select-order", "3"], "does not apply"),
])
def test_fit_hysteresis_bad_options_exit_2_in_one_line(strip_files, capsys, argv, what):
    d, _ = strip_files
    rc = exit_code(["fit", str(d / "est.csv"), *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and what in err and len(err.splitlines()) == 1 and err.startswith("eapopt: error:")


def test_fit_hysteresis_refuses_a_monotone_record(tmp_path, capsys):
    n = 3000
    u = np.linspace(-3, 3, n)
    ea.save_data(ea.IOData(np.arange(n) * 0.004, u, 0.1 * u), tmp_path / "ramp.csv")
    rc = exit_code(["fit", str(tmp_path / "ramp.csv"), "--hysteresis", "auto", "--out", str(tmp_path / "m.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "never reverses" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "m.json").exists()


@pytest.mark.parametrize("argv", [["design", "--model"],
                                  ["problem", "new", "--drive", "-7", "7", "--step", "0.3", "--out", "p.toml",
                                   "--model"]])
def test_linear_commands_refuse_a_hammerstein_model_in_one_line(fitted, capsys, argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = exit_code([*argv, str(fitted)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "Hammerstein model" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "p.toml").exists()


def test_experiment_kind_hysteresis(tmp_path, capsys):
    out = tmp_path / "sweep.csv"
    rc = main(["experiment", "--kind", "hysteresis", "--band", "0.05", "3", "--amplitude", "6", "--duration", "40",
               "--ts", "0.004", "--out", str(out)])
    assert rc == 0 and "hysteresis" in capsys.readouterr().out
    from eapopt.identification.experiment import load_input
    from eapopt.identification.hysteretic import count_reversals

    t, u = load_input(out)
    assert u.size == 10_000 and np.max(np.abs(u)) <= 6.0 + 1e-9 and count_reversals(u) >= 30
