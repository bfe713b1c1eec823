"""Bad inputs that must cost nothing: outputs that would destroy inputs, work too big to hold,
values a double cannot carry, arguments checked before any work.  Each is one line, exit 2,
nothing written (the fault tests with real processes are in test_faults.py)."""

from __future__ import annotations

import json
import os
import re
import shutil
import time
import warnings

import numpy as np
import pytest

import eapopt as ea
from eapopt._util.executor import check_address, check_seed, task_seed
from eapopt._util.folder_lock import LOCK_NAME, FolderLock
from eapopt._util.memory_budget import check_count, check_memory, format_bytes
from eapopt._util.output_paths import check_output_file, check_output_folder, same_file
from eapopt.cli import main
from eapopt.errors import DataError, DesignError, EapoptError, OutputError, ResourceError, SweepError


def _one_error(capsys, *needles):
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eapopt: error: "), cap.err
    for n in needles:
        assert n in err[0], err[0]
    return err[0]


@pytest.fixture()
def chirp(tmp_path):
    p = tmp_path / "g.csv"
    shutil.copy(ea.default_data_path(), p)
    return p


@pytest.fixture(scope="module")
def design_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("d") / "paper.json"
    assert main(["design", "--method", "paper", "--pm", "60", "--out", str(p)]) == 0
    return p


# ------------------------------------------------------------------ outputs never destroy inputs
@pytest.mark.parametrize("how", ["same", "symlink", "hardlink"])
def test_fit_refuses_to_write_over_its_data(chirp, how, capsys):
    out = chirp.with_name("out.csv")
    if how == "same":
        out = chirp
    elif how == "symlink":
        out.symlink_to(chirp)
    else:
        os.link(chirp, out)
    before = chirp.read_bytes()
    t0 = time.perf_counter()
    assert main(["fit", str(chirp), "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 5.0  # refused before the fit
    msg = _one_error(capsys, "would destroy the input")
    assert ("hard link" in msg) == (how == "hardlink") and ("symbolic link" in msg) == (how == "symlink")
    assert chirp.read_bytes() == before


def _problem_with_model(tmp_path):
    model = tmp_path / "m.json"
    shutil.copy(ea.default_problem_path("paper").parent / "models" / "paper-eq3.json", model)
    prob = tmp_path / "P.toml"
    assert main(["problem", "new", "--model", str(model), "--drive", "-7", "7", "--step", "0.8",
                 "--out", str(prob)]) == 0
    return prob, model


def test_every_command_refuses_an_output_that_is_one_of_its_inputs(tmp_path, design_file, capsys):
    prob, model = _problem_with_model(tmp_path)
    capsys.readouterr()
    inp = tmp_path / "in.csv"
    assert main(["experiment", "--band", "0.05", "10", "--amplitude", "1", "--duration", "20", "--ts", "0.004",
                 "--out", str(inp)]) == 0
    design = tmp_path / "D.json"
    shutil.copy(design_file, design)
    cases = [
        ["tune", "--problem", str(prob), "--out", str(prob)],
        ["tune", "--problem", str(prob), "--out", str(model)],  # the plant the problem names
        ["verify", str(design), "--model", str(model), "--out", str(design)],
        ["rig", "open-loop", "--input", str(inp), "--out", str(inp)],
        ["rig", "closed-loop", str(design), "--out", str(design)],
        ["problem", "new", "--model", str(model), "--drive", "-7", "7", "--step", "0.8", "--out", str(model)],
        ["tradeoff", "--problem", str(prob), "--vary", "pm=50,60", "--out-design", str(prob)],
        ["design", "--model", str(model), "--out", str(model)],
    ]
    snapshot = {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    for argv in cases:
        assert main(argv) == 2, argv
        _one_error(capsys, "input")
    assert {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == snapshot


def test_an_output_folder_that_would_overwrite_an_input(tmp_path, design_file, capsys):
    d = tmp_path / "compare.md"
    shutil.copy(design_file, d)  # a design file whose name compare writes into its --out folder
    assert main(["compare", str(d), "--out", str(tmp_path)]) == 2
    _one_error(capsys, "would overwrite the input")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output_folder(d)
    check_output_folder(tmp_path / "new" / "deeper")  # can be created: fine, and not created here
    assert not (tmp_path / "new").exists()


def test_output_path_helpers(tmp_path):
    a = tmp_path / "a"
    a.write_text("x")
    (tmp_path / "l").symlink_to(a)
    assert same_file(a, tmp_path / "l") and same_file(a, tmp_path / "." / "a")
    assert not same_file(a, tmp_path / "b")
    with pytest.raises(OutputError, match="does not exist"):
        check_output_file(tmp_path / "missing" / "x.json")
    with pytest.raises(OutputError, match="is a folder"):
        check_output_file(tmp_path)
    with pytest.raises(OutputError, match="is empty"):
        check_output_file("  ")


def test_locations_are_checked_before_the_work(tmp_path, capsys):
    figs = tmp_path / "figs"
    t0 = time.perf_counter()
    assert main(["tune", "--plot", str(figs), "--out", str(tmp_path / "missing" / "t.json")]) == 2
    assert time.perf_counter() - t0 < 5.0  # before the tuning
    _one_error(capsys, "does not exist")
    assert not figs.exists()
    out = tmp_path / "to"
    for bad in (["--workers", "0"], ["--workers", "-2"], ["--connect-timeout", "0"],
                ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], ["--seed", "-1"]):
        assert main(["tradeoff", "--vary", "ms=1.2,1.6", "--out", str(out)] + bad) == 2
        _one_error(capsys)
        assert not out.exists()
    assert main(["batch", str(tmp_path), "--out", str(tmp_path / "fleet"), "--workers", "0"]) == 2
    _one_error(capsys, "--workers")
    assert not (tmp_path / "fleet").exists()


def test_batch_into_its_own_data_folder_never_reads_its_summary(tmp_path):
    from eapopt.sweeps.fleet import find_data_files

    shutil.copy(ea.default_data_path(), tmp_path / "unit1.csv")
    (tmp_path / "summary.csv").write_text("name,status\nunit1,ok\n")
    assert [p.name for p in find_data_files(tmp_path, out=tmp_path)] == ["unit1.csv"]
    assert [p.name for p in find_data_files(tmp_path, out=tmp_path / "elsewhere")] == ["summary.csv", "unit1.csv"]


# ------------------------------------------------------------------ bounded work from one number
def test_memory_check_is_exact_about_its_limit():
    check_memory(500, "x", available=1000)
    with pytest.raises(ResourceError, match=r"x would need 1\.95 KiB of memory; this machine has 1000 B available"):
        check_memory(2000, "x", available=1000)
    with pytest.raises(ResourceError, match="unbounded memory"):
        check_count(float("inf"), "inf items", bytes_each=1, available=1 << 30)
    assert check_count(10, "ten", bytes_each=8, available=1000) == 10
    assert format_bytes(18.6 * 2 ** 30) == "18.6 GiB" and format_bytes(512) == "512 B"


@pytest.mark.parametrize("argv, needle", [
    (["tradeoff", "--vary", "ms=1.2:2.0:100000000"], "100000000 points would need"),
    (["experiment", "--band", "0.05", "10", "--amplitude", "7", "--duration", "1e9", "--ts", "0.004",
      "--out", "OUT/in.csv"], "2.5e+11 samples"),
    (["experiment", "--band", "0.05", "10", "--amplitude", "7", "--duration", "1e9", "--ts", "0.004",
      "--kind", "chirp", "--out", "OUT/in.csv"], "2.5e+11 samples"),
    (["simulate", "DESIGN", "--step", "0.5", "--duration", "1e9"], "2.5e+11 samples"),
    (["rig", "open-loop", "--duration", "1e9", "--out", "OUT/x.csv"], "samples"),
])
def test_work_too_big_to_hold_is_one_line_at_once(argv, needle, tmp_path, design_file, capsys):
    argv = [a.replace("OUT", str(tmp_path)).replace("DESIGN", str(design_file)) for a in argv]
    assert main(argv) == 2
    _one_error(capsys, needle, "of memory")
    t0 = time.perf_counter()  # again, with the modules imported: the check itself is immediate
    assert main(argv) == 2
    assert time.perf_counter() - t0 < 1.0
    capsys.readouterr()
    assert list(tmp_path.iterdir()) == []


def test_a_problem_horizon_too_long_is_refused(tmp_path, capsys):
    text = ea.default_problem_path("paper").read_text()
    long = tmp_path / "long.toml"
    long.write_text(re.sub(r"duration_s = [0-9.]+", "duration_s = 1e7", text))
    assert "duration_s = 1e7\n" in long.read_text()
    assert main(["tune", "--problem", str(long)]) == 2
    _one_error(capsys, str(long), "[[scenarios]] 'step-0.8mm'", "2.5e+09 samples", "of memory")
    t0 = time.perf_counter()
    assert main(["tune", "--problem", str(long)]) == 2
    assert time.perf_counter() - t0 < 1.0


def _model_with_covariance(tmp_path):
    d = json.loads((ea.default_problem_path("paper").parent / "models" / "paper-eq3.json").read_text())
    d["parameter_names"] = ["a1", "a2", "a3", "b0"]
    d["covariance"] = (1e-10 * np.eye(4)).tolist()
    m = tmp_path / "m.json"
    m.write_text(json.dumps(d))
    return m, d


def test_verify_draws_too_many_to_hold(design_file, tmp_path, capsys):
    m, _ = _model_with_covariance(tmp_path)
    assert main(["verify", str(design_file), "--model", str(m), "--draws", str(10 ** 15)]) == 2
    _one_error(capsys, "--draws 1000000000000000 x 1 source(s) would need", "of memory")


def test_a_fit_of_more_samples_and_parameters_than_memory_holds():
    from eapopt.identification.orders import parse_orders
    from eapopt.identification.request import check_request

    data = ea.load_data(ea.default_data_path())
    o = parse_orders("arx", (2, 2, 0))
    check_request("arx", o, [data], 4, None)  # fine
    from unittest import mock

    with mock.patch("eapopt._util.memory_budget.available_memory_bytes", return_value=10 ** 6):
        with pytest.raises(ResourceError, match=rf"fit of {data.n} samples x 4 parameters would need"):
            check_request("arx", o, [data], 4, None)


# ------------------------------------------------------------------ values a double cannot carry
def test_data_scaled_beyond_a_double_is_refused(tmp_path, capsys):
    d = ea.load_data(ea.default_data_path())
    with pytest.raises(DataError, match="column 'u' reaches 7e\\+300: its sum of squares"):
        ea.IOData(d.t, d.u * 1e300, d.y)
    with pytest.raises(DataError, match="column 'y'"):
        ea.IOData(d.t, d.u, d.y * 1e300)
    ea.IOData(d.t, d.u * 1e100, d.y * 1e100)  # large but carried
    big = tmp_path / "big.csv"
    np.savetxt(big, np.c_[d.t, d.u * 1e300, d.y], delimiter=",", header="t,u,y", comments="")
    assert main(["fit", str(big), "--structure", "arx", "--orders", "2", "2", "0"]) == 2
    _one_error(capsys, "overflows a double")


def test_a_design_with_gains_a_double_cannot_carry(design_file, tmp_path, capsys):
    with pytest.raises(DesignError, match="Kp = 1e\\+300 is beyond 1e\\+150"):
        ea.PID(Kp=1e300, Ki=1.0, Kd=0.0, Ts=0.004)
    with pytest.raises(DesignError, match="2\\*Kd/Ts"):
        ea.PID(Kp=1.0, Ki=1.0, Kd=1e300, Ts=1e-3)
    d = json.loads(design_file.read_text())
    d["Kp"] = 1e300
    big = tmp_path / "big.json"
    big.write_text(json.dumps(d))
    out = tmp_path / "c"
    assert main(["export", str(big), "--c", "--out", str(out)]) == 2
    _one_error(capsys, "Kp = 1e+300")
    assert not out.exists()


def test_a_model_with_coefficients_a_double_cannot_carry(design_file, tmp_path, capsys):
    d = json.loads((ea.default_problem_path("paper").parent / "models" / "paper-eq3.json").read_text())
    d["B"] = [b * 1e300 for b in d["B"]]
    m = tmp_path / "big.json"
    m.write_text(json.dumps(d))
    with pytest.raises(EapoptError, match=r"polynomial B coefficient B\[0\] = 2\.75e\+298 is beyond 1e\+150"):
        ea.load_model(m)
    for argv in (["simulate", str(design_file), "--model", str(m)], ["design", "--model", str(m)]):
        assert main(argv) == 2  # not "PM = inf deg at nan Hz, Ms = 1.35e-298, stable: yes"
        _one_error(capsys, "overflows a double")
    ea.PolynomialModel("oe", 0.01, B=[1e100], F=[1.0, -0.5])  # large, still carried


# ------------------------------------------------------------------ the smaller list
@pytest.mark.parametrize("extra, needle", [(["--draws", "-5"], "--draws"), (["--draws", "0"], "--draws"),
                                           (["--chunk", "0"], "--chunk")])
def test_verify_counts_fail_before_any_progress_line(extra, needle, design_file, capsys):
    assert main(["verify", str(design_file), "--model", "paper-eq3"] + extra) == 2
    _one_error(capsys, needle)  # exactly one line: no "eapopt verify: ..." progress first


def test_vary_with_inf_is_one_line_without_a_numpy_warning(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["tradeoff", "--vary", "ms=1.2:inf:3"]) == 2
        assert main(["tradeoff", "--vary", "ms=1.2,inf"]) == 2
    cap = capsys.readouterr()
    assert "RuntimeWarning" not in cap.err and "nan" not in cap.err
    assert len(cap.err.strip().splitlines()) == 2


def test_seeds_out_of_32_bits_are_refused(capsys):
    assert check_seed(2 ** 32 - 1) == 2 ** 32 - 1
    for bad in (2 ** 32, -1, 1.5, True):
        with pytest.raises(EapoptError, match="seed"):
            check_seed(bad)
    with pytest.raises(EapoptError):
        task_seed("k", 2 ** 32)  # it would silently equal seed 0
    for cmd in (["tune"], ["tradeoff", "--vary", "ms=1.2,1.6"], ["rig", "open-loop", "--out", "x.csv"]):
        assert main(cmd + ["--seed", "4294967296"]) == 2
        _one_error(capsys, "4294967296")


def test_negative_start_counts_are_refused(capsys):
    assert main(["tune", "--random", "-1"]) == 2
    _one_error(capsys, "--random must be a whole number >= 0, got -1")
    assert main(["tradeoff", "--vary", "ms=1.2,1.6", "--sobol", "-3"]) == 2
    _one_error(capsys, "--sobol")
    assert main(["batch", ".", "--out", "x", "--fit-random", "-1"]) == 2
    _one_error(capsys, "--fit-random")


def test_simulate_duration_needs_a_step(design_file, capsys):
    assert main(["simulate", str(design_file), "--duration", "5"]) == 2
    _one_error(capsys, "--duration applies to --step only")


def test_design_refuses_the_covariance_verify_refuses(tmp_path, design_file, capsys):
    m, d = _model_with_covariance(tmp_path)
    d["covariance"] = [[1e-6]]
    m.write_text(json.dumps(d))
    for argv in (["design", "--model", str(m)], ["verify", str(design_file), "--model", str(m)]):
        assert main(argv) == 2
        _one_error(capsys, "the covariance is not a finite 4 x 4 matrix")
    with pytest.raises(EapoptError, match="4 x 4"):
        ea.load_model(m)


def test_batch_help_shows_a_single_percent_sign(capsys):
    with pytest.raises(SystemExit):
        main(["batch", "--help"])
    out = capsys.readouterr().out
    assert "fit %" in out and "%%" not in out


def test_scheduler_address_typos_are_refused_at_once(capsys):
    for bad in ("foo://bar:xx", "tcp://host", "tcp://host:0", "tcp://:8786", "host:99999"):
        with pytest.raises(EapoptError, match="--scheduler"):
            check_address(bad)
    assert check_address("tcp://10.0.0.1:8786") == "tcp://10.0.0.1:8786"
    assert check_address("127.0.0.1:8786") == "127.0.0.1:8786"
    t0 = time.perf_counter()
    assert main(["tradeoff", "--vary", "ms=1.2,1.6", "--scheduler", "foo://bar:xx"]) == 2
    assert time.perf_counter() - t0 < 2.0  # no connection tried, no dask imported
    _one_error(capsys, "unknown protocol 'foo'")



# ------------------------------------------------------------------ the output-folder lock
def test_folder_lock_refuses_a_live_holder_and_takes_over_a_dead_one(tmp_path):
    import socket
    import subprocess
    import sys

    from eapopt._util.folder_lock import process_start_time

    host = socket.gethostname()
    with FolderLock(tmp_path):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
        with FolderLock(tmp_path):  # re-entrant in one process (a command and its sweep)
            pass
        assert (tmp_path / LOCK_NAME).exists()
    assert not (tmp_path / LOCK_NAME).exists()
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        start = process_start_time(other.pid)
        assert start
        (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": other.pid, "host": host, "start": start,
                                                      "command": "eapopt batch"}))
        with pytest.raises(SweepError, match=rf"in use by another eapopt run \(PID {other.pid}"):
            FolderLock(tmp_path).acquire()
        # the same PID with another start time: a program that reused the number, not the holder
        (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": other.pid, "host": host, "start": start + "1"}))
        with FolderLock(tmp_path):
            assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    finally:
        other.kill()
        other.wait()
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": other.pid, "host": host, "start": start}))
    with FolderLock(tmp_path):  # its process is gone: stale, taken over
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert not (tmp_path / LOCK_NAME).exists()
