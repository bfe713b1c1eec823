"""Fleets: every data file fitted and tuned, unreadable ones listed, equal results on every backend, resume."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

import eapopt as ea
from eapopt._util.executor import make_executor
from eapopt.cli import main
from eapopt.data.iodata import save_data
from eapopt.errors import SweepError
from eapopt.sweeps.fleet import batch, find_data_files

FIT = {"n_random": 0}
TUNE = {"n_sobol": 16, "n_random": 0}


def _fleet(folder):
    """Three units of the shipped chirp record with the output scaled (unit-to-unit gain), one at
    another sampling period (its model cannot be tuned for the 4 ms controller), one broken file."""
    d = ea.load_data(ea.default_data_path("eap_chirp.csv"))
    n = d.n  # the whole record: its first 10 s excite one frequency only (too little for order 3)
    for i, g in enumerate((0.9, 1.0, 1.15)):
        save_data(dataclasses.replace(d, t=d.t[:n], u=d.u[:n], y=d.y[:n] * g, name=f"unit{i}"), folder / f"unit{i}.csv")
    save_data(dataclasses.replace(d, t=2 * d.t[:n], u=d.u[:n], y=d.y[:n], Ts=2 * d.Ts, name="slow"),
              folder / "slow.csv")
    (folder / "broken.csv").write_text("t,u,y\n0,1\n")
    (folder / "notes.txt").write_text("not a data file\n")
    return folder


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    return _fleet(tmp_path_factory.mktemp("fleet"))


@pytest.fixture(scope="module")
def serial(fleet, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    return batch(fleet, ea.default_problem_path("paper"), out=out, fit_options=FIT, tune_options=TUNE), out


@pytest.mark.slow  # 2 s of CPU (its module fixture: a batch): CI runs it with -m slow
def test_every_file_has_an_outcome_and_its_outputs(serial):
    res, out = serial
    assert [i.name for i in res.items] == ["broken", "slow", "unit0", "unit1", "unit2"]  # notes.txt is no data
    st = {i.name: i for i in res.items}
    assert st["broken"].status == "unreadable" and "line 2 has 2 fields" in st["broken"].reason
    assert st["slow"].status == "refused" and "Ts = 0.008 s differs from the controller's Ts = 0.004 s" in st["slow"].reason
    assert (out / "slow.model.json").exists() and not (out / "slow.design.json").exists()
    for name in ("unit0", "unit1", "unit2"):
        it = st[name]
        assert it.status == "ok" and it.fit_percent > 90 and it.pm_deg >= 60 - 1e-3 and math.isfinite(it.settling_s)
        m = ea.load_model(out / f"{name}.model.json")
        assert json.loads((out / f"{name}.model.json").read_text())["fit_percent"] == it.fit_percent
        pid = ea.load_design(out / f"{name}.design.json")
        assert (pid.Kp, pid.Ki) == (it.gains["Kp"], it.gains["Ki"])
        # the design is verified on the fitted model: its PM recomputed from the two files agrees
        assert ea.margins(m, pid).phase_margin_deg == pytest.approx(it.pm_deg, rel=1e-9)
    # the unit gains differ, so do the fitted DC gains (ordered as the scale factors)
    dc = [ea.load_model(out / f"unit{i}.model.json").dc_gain() for i in range(3)]
    assert dc[0] < dc[1] < dc[2] and dc[2] / dc[0] == pytest.approx(1.15 / 0.9, rel=0.02)
    assert res.counts() == {"ok": 3, "refused": 1, "unreadable": 1}
    csv = (out / "summary.csv").read_text().splitlines()
    assert csv[0].startswith("file,status,structure,orders,fit %,settling (s),PM (deg)") and len(csv) == 6
    md = (out / "summary.md").read_text()
    assert "3 ok, 1 refused, 1 unreadable" in md and "| unit1 | ok |" in md
    assert not [p for p in out.rglob(".*")]  # no temporary file left behind


def _same(a, b):
    from eapopt._util.files import json_safe  # nan -> "nan": equal to itself

    def key(r):
        return json_safe([(i.name, i.status, i.reason, i.fit_percent, i.settling_s, dict(i.gains)) for i in r.items])

    return key(a) == key(b)


@pytest.mark.slow  # spawns two processes (tests/test_executor.py covers the backend in the default run)
def test_local_processes_equal_serial(fleet, serial):
    with make_executor(2) as ex:
        res = batch(fleet, ea.default_problem_path("paper"), fit_options=FIT, tune_options=TUNE, executor=ex)
    assert _same(res, serial[0])


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_dask_cluster_equals_serial(fleet, serial, dask_scheduler, tmp_path):
    with make_executor(scheduler=dask_scheduler) as ex:
        res = batch(fleet, ea.default_problem_path("paper"), out=tmp_path, fit_options=FIT, tune_options=TUNE,
                    executor=ex)
    assert _same(res, serial[0])
    assert (tmp_path / "unit2.design.json").read_text() != ""  # the client wrote what the workers returned


@pytest.mark.slow  # 3 s of CPU: CI runs it with -m slow
def test_resume_skips_complete_files_only(fleet, tmp_path):
    import shutil

    src = tmp_path / "data"
    shutil.copytree(fleet, src)
    out = tmp_path / "out"
    first = batch(src, ea.default_problem_path("paper"), out=out, fit_options=FIT, tune_options=TUNE)
    again = batch(src, ea.default_problem_path("paper"), out=out, fit_options=FIT, tune_options=TUNE, resume=True)
    assert again.resumed == 4 and _same(again, first)
    # a changed data file and a lost record are computed again; the rest is reused
    d = ea.load_data(src / "unit1.csv")
    save_data(dataclasses.replace(d, y=d.y * 1.05), src / "unit1.csv")
    (out / "records" / "unit2.json").unlink()
    third = batch(src, ea.default_problem_path("paper"), out=out, fit_options=FIT, tune_options=TUNE, resume=True)
    assert third.resumed == 2
    assert third.items[3].fit_percent != first.items[3].fit_percent or third.items[3].gains != first.items[3].gains


def test_bad_inputs(tmp_path, capsys):
    with pytest.raises(SweepError, match="no data files"):
        find_data_files(tmp_path)
    with pytest.raises(SweepError, match="no such data folder"):
        find_data_files(tmp_path / "nope")
    with pytest.raises(SweepError, match="resume needs the output folder"):
        batch([tmp_path / "x.csv"], ea.default_problem_path("paper"), resume=True)
    assert main(["batch", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no data files (.csv, .npz, .mat) in this folder" in capsys.readouterr().err
    assert main(["batch", str(tmp_path), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert main(["batch", str(tmp_path), "--out", str(tmp_path / "o"), "--structure", "arx", "--orders", "1"]) == 2


def test_cli_batch_exit_1_with_refusals(fleet, tmp_path, capsys):
    rc = main(["batch", str(fleet), "--out", str(tmp_path), "--workers", "1", "--sobol", "16", "--random", "0",
               "--fit-random", "0"])
    cap = capsys.readouterr()
    assert rc == 1 and "3 ok, 1 refused, 1 unreadable" in cap.out
    assert sorted(p.name for p in tmp_path.glob("*.json")) == [
        "slow.model.json", "unit0.design.json", "unit0.model.json", "unit1.design.json", "unit1.model.json",
        "unit2.design.json", "unit2.model.json"]
