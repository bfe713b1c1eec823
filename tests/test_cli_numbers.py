"""Every numeric option of every command states its range and is refused outside it while parsing:
one line, exit 2, in well under a second, nothing written.  The options are found by walking the
argparse parsers, so that an option added later without a range fails here."""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time

import pytest

from eapopt._util.numeric_range import MAX_WHOLE, NumberRange, checked_number
from eapopt.cli import build_parser, main
from eapopt.commands._numbers import ComplexType, NumberType
from eapopt.errors import TuningError

#: The values every numeric option is fed where its range excludes them.
CANDIDATES = ("0", "-1", "nan", "inf", "-inf", "1e300", str(2 ** 64))


def _subparsers(parser: argparse.ArgumentParser, path=()):
    for act in parser._actions:
        if isinstance(act, argparse._SubParsersAction):
            for name, sub in act.choices.items():
                yield from _subparsers(sub, path + (name,))
    if path:
        yield path, parser


def _numeric_options():
    out = []
    for path, parser in _subparsers(build_parser()):
        for act in parser._actions:
            if act.option_strings and act.type is not None:
                out.append((path, act))
    return out


OPTIONS = _numeric_options()


def _status(argv) -> int:
    """The exit status of ``eapopt ARGV`` in this process (argparse's usage errors exit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def _invalid(valid: NumberRange, text: str) -> bool:
    """Whether ``text`` lies outside ``valid`` - worked out here from the stated limits, not by the range."""
    if valid.integer:
        try:
            v = int(text)
        except ValueError:
            return True  # nan, inf, 1e300: no whole number
        lo = valid.low if valid.low is not None else -MAX_WHOLE - 1
        hi = valid.high if valid.high is not None else MAX_WHOLE
        return not (lo <= v <= hi)
    v = float(text)
    if not math.isfinite(v) or abs(v) > 1e150:
        return True
    if valid.low is not None and (v <= valid.low if valid.low_open else v < valid.low):
        return True
    return valid.high is not None and (v >= valid.high if valid.high_open else v > valid.high)


def test_every_numeric_option_states_its_range():
    assert len(OPTIONS) > 60
    for path, act in OPTIONS:
        assert act.type not in (int, float, complex), f"{' '.join(path)} {act.option_strings[0]}: bare {act.type}"
        assert isinstance(act.type, (NumberType, ComplexType)), (path, act.option_strings, act.type)
        if isinstance(act.type, NumberType) and act.default is not None and not isinstance(act.default, str):
            for d in act.default if isinstance(act.default, (list, tuple)) else [act.default]:
                assert act.type.valid.contains(d), (path, act.option_strings, d)


CASES = [(path, act.option_strings[0], act.nargs, text)
         for path, act in OPTIONS if isinstance(act.type, NumberType)
         for text in CANDIDATES if _invalid(act.type.valid, text)]


@pytest.mark.parametrize("path,opt,nargs,text", CASES, ids=[f"{' '.join(c[0])} {c[1]} {c[3]}" for c in CASES])
def test_out_of_range_option_is_one_line_exit_2_nothing_written(path, opt, nargs, text, tmp_path, monkeypatch,
                                                                capsys):
    monkeypatch.chdir(tmp_path)
    values = [text] * (nargs if isinstance(nargs, int) else 1)
    t0 = time.perf_counter()
    code = _status([*path, f"{opt}={text}"] if not values[1:] and text.startswith("-") else [*path, opt, *values])
    dt = time.perf_counter() - t0
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    # argparse reads "-inf" after a two-value option as the next option, and says so
    assert len(err) == 1 and (err[0].startswith(f"eapopt: error: {opt} must be ")
                              or (text == "-inf" and err[0].startswith(f"eapopt: error: argument {opt}: expected"))), err
    assert dt < 1.0
    assert os.listdir(tmp_path) == []


def test_the_cases_cover_the_known_gaps():
    names = {(" ".join(p), o, t) for p, o, _n, t in CASES}
    for case in [("tune", "--starts", "0"), ("tune", "--starts", "-1"), ("verify", "--draws", "0"),
                 ("verify", "--chunk", "0"), ("tune", "--seed", str(2 ** 64)), ("experiment", "--duration", "1e300"),
                 ("simulate", "--band", "0"), ("fit", "--ts", "nan"), ("tradeoff", "--random", "-1")]:
        assert case in names, case


def test_design_cancel_refuses_non_finite_poles(capsys):
    assert _status(["design", "--cancel", "nan+1j"]) == 2
    assert "eapopt: error: --cancel must be a complex number" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["tune", "--starts", "0"], ["verify", "d.json", "--draws", "-5"],
                                  ["experiment", "--duration", "1e300", "--band", "1", "2", "--amplitude", "1",
                                   "--ts", "0.01", "--out", "x.csv"],
                                  ["tune", "--seed", str(2 ** 64), "--out", "t.json"]])
def test_real_process(argv, tmp_path):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "eapopt.cli", *argv], cwd=tmp_path, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    opt = next(a for a in argv if a in ("--starts", "--draws", "--duration", "--seed"))
    assert r.stderr.startswith(f"eapopt: error: {opt} must be ") and r.stdout == ""
    assert time.perf_counter() - t0 < 10.0  # interpreter start included
    assert os.listdir(tmp_path) == []


def test_checked_number_is_the_library_check_too():
    rng = NumberRange(0.0, 1.0, low_open=True, high_open=True)
    assert checked_number(0.25, "band", TuningError, rng) == 0.25
    for bad in (0.0, 1.0, math.nan, math.inf, "0.5", True, None):
        with pytest.raises(TuningError, match="band must be a finite number in"):
            checked_number(bad, "band", TuningError, rng)
    assert checked_number(None, "band", TuningError, rng, allow_none=True) is None
    whole = NumberRange(1, integer=True)
    assert checked_number(3, "n", TuningError, whole) == 3
    for bad in (0, 2.0, 2 ** 64, False):
        with pytest.raises(TuningError, match="n must be a whole number >= 1"):
            checked_number(bad, "n", TuningError, whole)
