"""The C compiler of the tests that compile and run exported controllers, found once.

``compile_c`` builds an executable (or, with ``shared=True``, a shared library) from generated
sources with the strict warning set the exported code must pass; ``run_c`` feeds an executable
numbers on stdin and reads its rows of numbers back; ``need_cc`` skips a test when no compiler is
on PATH, or fails it when CI demands one (``EAPOPT_REQUIRE_CC=1``, set by ``.ci/run``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pytest


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


CC = _compiler()
REQUIRE_CC = os.environ.get("EAPOPT_REQUIRE_CC", "") not in ("", "0")
NO_CC = ("no C compiler (cc/gcc/clang, or $CC) on PATH: the C export tests that compile and run the "
         "generated code are SKIPPED; install one, or set EAPOPT_REQUIRE_CC=1 to make this a failure")
CFLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wdouble-promotion",
          "-Wshadow", "-Wstrict-prototypes", "-Wmissing-prototypes"]


def need_cc() -> None:
    """Skip the calling test without a compiler (fail it instead when ``EAPOPT_REQUIRE_CC`` is set)."""
    if CC is None:
        if REQUIRE_CC:
            pytest.fail("EAPOPT_REQUIRE_CC is set but no C compiler (cc/gcc/clang, or $CC) is on PATH")
        pytest.skip(NO_CC)


def compile_c(out: Path, sources: Sequence[Path], *, shared: bool = False, timeout: float = 120) -> Path:
    """Compile ``sources`` into ``out`` (an executable, or a shared library); AssertionError with the diagnostics."""
    flags = ["-O2", "-std=c99", "-shared", "-fPIC"] if shared else CFLAGS
    res = subprocess.run([CC, *flags, "-o", str(out), *map(str, sources)], capture_output=True, text=True,
                         timeout=timeout)
    assert res.returncode == 0, f"compilation failed:\n{res.stderr}"
    return out


def run_c(exe: Path, args: Sequence[str] = (), rows: Iterable | None = None, *, timeout: float = 120) -> np.ndarray:
    """Run ``exe`` with ``args``, each row of ``rows`` one stdin line; its stdout as a 2-D float array."""
    text = None if rows is None else "".join(
        " ".join(repr(float(v)) for v in np.atleast_1d(row)) + "\n" for row in rows)
    res = subprocess.run([str(exe), *args], input=text, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, res.stderr
    return np.array([[float(v) for v in ln.split()] for ln in res.stdout.splitlines()])
