"""The files eapopt ships: problem files, their data sets and model files.

The top-level ``problems/`` folder of the repository is the one copy.  It is installed as
the package ``eapopt.problem_files`` (``pyproject.toml`` maps it; ``problems/__init__.py``
makes it a package) and found through its import spec, so the same lookup works in a
checkout (editable install) and in an installed wheel::

    problems/<name>.toml          problem_file(name)
    problems/data/<name>          data_file(name)
    problems/models/<name>.json   model_file(name)   (the names [plant] model = ... accepts)

Each lookup raises the typed error of its kind, naming what exists, when a name is unknown.
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path

from eapopt.errors import DataError, EapoptError, ModelError, ProblemError

__all__ = ["PACKAGE", "shipped_folder", "problem_file", "data_file", "model_file",
           "problem_names", "data_names", "model_names"]

#: The package that holds the shipped files (the repository's ``problems/`` folder).
PACKAGE = "eapopt.problem_files"


@lru_cache(maxsize=1)
def shipped_folder() -> Path:
    """The folder of the shipped files (``problems/`` of a checkout, or inside the installed package).

    Found once per process, from the package's import spec (the folder ``importlib.resources``
    would give for a package on disk, without importing ``importlib.resources``, ``zipfile``
    and their readers).
    """
    try:
        spec = importlib.util.find_spec(PACKAGE)
    except ModuleNotFoundError:
        spec = None
    if spec is None or not spec.submodule_search_locations:
        raise EapoptError(
            f"eapopt's shipped problem files are not installed (no package {PACKAGE!r}); "
            "install eapopt with pip (pip install . or pip install -e .)"
        )
    p = Path(list(spec.submodule_search_locations)[0])
    if not p.is_dir():  # a zip import: every shipped file is read through the file system
        raise EapoptError(f"eapopt's shipped files are not in a folder ({p}); install eapopt unzipped")
    return p


def _names(folder: Path, pattern: str, strip_suffix: bool) -> list[str]:
    if not folder.is_dir():
        return []
    return sorted(q.stem if strip_suffix else q.name for q in folder.glob(pattern) if q.is_file())


def problem_names() -> list[str]:
    """Names of the shipped problem files (``paper``, ``paper-robust``, ...)."""
    return _names(shipped_folder(), "*.toml", True)


def data_names() -> list[str]:
    """File names of the shipped data sets (``eap_chirp.csv``, ...)."""
    return _names(shipped_folder() / "data", "*.csv", False)


def model_names() -> list[str]:
    """Names of the shipped model files (``paper-eq3``, ``paper-eq2``)."""
    return _names(shipped_folder() / "models", "*.json", True)


def problem_file(name: str) -> Path:
    """``problems/<name>.toml`` (``name`` with or without ``.toml``).

    Raises
    ------
    ProblemError
        No shipped problem of that name (the message lists the ones there are).
    """
    stem = name[:-5] if name.endswith(".toml") else name
    p = shipped_folder() / f"{stem}.toml"
    if not p.is_file():
        have = ", ".join(problem_names()) or "none"
        raise ProblemError(f"no problem named {name!r} among eapopt's shipped problems (has: {have})")
    return p


def data_file(name: str) -> Path:
    """``problems/data/<name>``, e.g. ``data_file("eap_chirp.csv")``.

    Raises
    ------
    DataError
        No shipped data set of that name (the message lists the ones there are).
    """
    p = shipped_folder() / "data" / name
    if not p.is_file():
        have = ", ".join(data_names()) or "none"
        raise DataError(
            f"embedded data set {name!r} not found (shipped: {have}); pass a data file explicitly "
            "(eapopt fit DATA) or generate one with the rig"
        )
    return p


def model_file(name: str) -> Path:
    """``problems/models/<name>.json``, e.g. ``model_file("paper-eq3")``.

    Raises
    ------
    ModelError
        No shipped model of that name (the message lists the ones there are).
    """
    p = shipped_folder() / "models" / f"{name}.json"
    if not p.is_file():
        have = ", ".join(model_names()) or "none"
        raise ModelError(f"no model named {name!r} among eapopt's shipped models (has: {have})")
    return p
