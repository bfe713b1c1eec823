"""The files eapopt ships are inputs too: a command that reads one by default (``fit`` without DATA, the
default problem and model, ``reproduce``) refuses an output onto it, a link to it, or a folder holding it."""

from __future__ import annotations

import os
import time

import pytest

from eapopt._util.resources import shipped_folder
from eapopt.cli import main

SHIPPED = shipped_folder()


@pytest.fixture()
def guard():
    """Every shipped file's bytes, compared (and restored) after the test."""
    files = {p: p.read_bytes() for p in SHIPPED.rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    yield
    changed = [p for p, b in files.items() if not p.is_file() or p.read_bytes() != b]
    for p in changed:
        p.write_bytes(files[p])
    assert not changed, f"shipped files overwritten: {changed}"


def _refused(capsys, argv, *needles):
    t0 = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - t0 < 5.0  # before any fit or tuning
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eapopt: error: "), err
    for n in needles:
        assert n in err[0], err[0]


@pytest.mark.usefixtures("guard")
def test_fit_without_data_refuses_to_write_over_the_embedded_data(capsys, tmp_path):
    data = SHIPPED / "data" / "eap_chirp.csv"
    _refused(capsys, ["fit", "--structure", "oe", "--orders", "2", "2", "0", "--out", str(data)],
             "is the input", "eap_chirp.csv")
    link = tmp_path / "model.json"
    link.symlink_to(data)
    _refused(capsys, ["fit", "--structure", "oe", "--orders", "2", "2", "0", "--out", str(link)], "symbolic link")
    hard = tmp_path / "hard.json"
    try:
        os.link(data, hard)
    except OSError:
        pytest.skip("no hard links across these folders")
    _refused(capsys, ["fit", "--out", str(hard)], "hard link")


@pytest.mark.usefixtures("guard")
def test_default_problem_and_model_are_inputs(capsys):
    _refused(capsys, ["tune", "--out", str(SHIPPED / "paper.toml")], "is the input")
    _refused(capsys, ["design", "--model", "paper-eq3", "--out", str(SHIPPED / "models" / "paper-eq3.json")],
             "is the input")
    _refused(capsys, ["design", "--out", str(SHIPPED / "models" / "paper-eq3.json")], "is the input")
    _refused(capsys, ["tune", "--problem", "paper-robust", "--out", str(SHIPPED / "paper-robust.toml")],
             "is the input")


@pytest.mark.usefixtures("guard")
def test_reproduce_and_paper_check_never_write_over_shipped_files(capsys):
    _refused(capsys, ["reproduce", "--out", str(SHIPPED / "data")], "would overwrite the input")
    _refused(capsys, ["reproduce", "--out", str(SHIPPED)], "would overwrite the input")
    _refused(capsys, ["paper-check", "--out", str(SHIPPED / "paper.toml")], "is the input")
