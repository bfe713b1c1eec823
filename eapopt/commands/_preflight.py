"""Every argument and output location checked before a command starts its work.

Each subcommand declares what it reads and writes as a :class:`Paths` and calls
:func:`preflight` first in its ``run``: the options shared by several commands (seeds, start
counts, the executor's) are checked, and every output location is checked to be writable and
to be none of the run's inputs (:mod:`eapopt._util.output_paths`).  Nothing is created here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from eapopt._util.numeric_range import NumberRange, checked_number
from eapopt.errors import EapoptError

__all__ = ["Paths", "preflight", "problem_inputs"]


@dataclass(frozen=True)
class Paths:
    """What a command reads and writes, by the names of its ``args`` attributes.

    Attributes
    ----------
    inputs : tuple of str
        Attributes holding input files (a path, or a list of paths).
    problems : tuple of str
        Attributes holding a problem file or a shipped problem's name: the file and the model
        and scenario files it names are inputs.
    models : tuple of str
        Attributes holding a model file or a shipped model's name.
    files : tuple of str
        Attributes holding output files.
    folders : mapping
        Attribute holding an output folder -> the glob patterns of the files written into it.
    needs : mapping
        Attribute -> the attribute it needs (``{"duration": "step"}``: ``--duration`` only with ``--step``).
    defaults : mapping
        Input attribute -> the shipped file (relative to the shipped folder) the command reads when
        the attribute is not given (``{"data": "data/eap_chirp.csv"}``: ``fit`` without DATA).
    shipped : tuple of str
        Glob patterns (relative to the shipped folder) of shipped files the command always reads.

    Notes
    -----
    A problem or model attribute that is not given counts the shipped default (``paper.toml``,
    ``models/paper-eq3.json``) as read, and a shipped name (``paper``, ``paper-eq3``) its file: no
    output may overwrite the files eapopt ships, which an editable install reads from the checkout.
    """

    inputs: tuple[str, ...] = ()
    problems: tuple[str, ...] = ()
    models: tuple[str, ...] = ()
    files: tuple[str, ...] = ()
    folders: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    needs: Mapping[str, str] = field(default_factory=dict)
    defaults: Mapping[str, str] = field(default_factory=dict)
    shipped: tuple[str, ...] = ()


def _flag(attr: str) -> str:
    return "--" + attr.replace("_", "-")


def _values(args, attr: str) -> list[str]:
    v = getattr(args, attr, None)
    if v is None:
        return []
    return [str(x) for x in (v if isinstance(v, (list, tuple)) else [v])]


def problem_inputs(value: str | None) -> list[Path]:
    """The files a problem (a path or a shipped name) reads: itself, its plant model, its scenario files.

    Parameters
    ----------
    value : str or None
        ``--problem``'s value: a path, a shipped problem's name, or None (the shipped ``paper``).
    """
    from eapopt._util.resources import problem_names, shipped_folder

    if value is None:
        value = "paper"
    p = Path(value)
    stem = value[:-5] if value.endswith(".toml") else value
    if not p.is_file() and stem in problem_names():
        p = shipped_folder() / f"{stem}.toml"
    if not p.is_file():
        return []
    out = [p]
    try:
        import tomllib
    except ImportError:  # pragma: no cover - Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        d = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return out  # the problem loader reports it
    base = p.resolve().parent
    plant = d.get("plant") if isinstance(d.get("plant"), dict) else {}
    refs = [plant.get("path")] + [s.get("path") for s in d.get("scenarios", []) if isinstance(s, dict)]
    for ref in refs:
        if isinstance(ref, str) and ref.strip():
            q = Path(ref)
            out.append(q if q.is_absolute() else base / q)
    return out


def _check_counts(args) -> None:
    for attr, low in (("random", 0), ("sobol", 0), ("fit_random", 0), ("draws", 1),
                      ("chunk", 1), ("max_iter", 1)):
        checked_number(getattr(args, attr, None), _flag(attr), EapoptError, NumberRange(low, integer=True),
                       allow_none=True)


def _check_executor(args) -> None:
    if not hasattr(args, "connect_timeout"):
        return
    from eapopt._util.executor import check_address
    from eapopt.errors import ExecutorError

    checked_number(args.connect_timeout, "--connect-timeout (seconds)", ExecutorError, NumberRange(0.0, low_open=True))
    w = checked_number(getattr(args, "workers", None), "--workers", ExecutorError, NumberRange(1, integer=True),
                       allow_none=True)
    sched = getattr(args, "scheduler", None)
    if sched is not None:
        if w is not None:
            raise ExecutorError("give --workers (local processes) or --scheduler (a dask cluster), not both")
        if not sched.strip():
            raise ExecutorError("--scheduler is empty (give tcp://HOST:PORT)")
        check_address(sched)


def _model_path(value: str) -> Path:
    """A model argument's file: the path, or the shipped model of that name."""
    from eapopt._util.resources import model_names, shipped_folder

    p = Path(value)
    return shipped_folder() / "models" / f"{value}.json" if not p.is_file() and value in model_names() else p


def _shipped_inputs(args, paths: Paths) -> list[Path]:
    """The shipped files the run reads: the defaults of the inputs not given, and the ones it always reads."""
    from eapopt._util.resources import shipped_folder

    base = shipped_folder()
    out = [base / rel for attr, rel in paths.defaults.items() if getattr(args, attr, None) is None]
    for pat in paths.shipped:
        out += [q for q in base.glob(pat) if q.is_file()]
    return out


def preflight(args: Any, paths: Paths = Paths()) -> None:
    """Check the shared options and every output location of a command before any work.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    paths : Paths
        What the command reads and writes.

    Raises
    ------
    EapoptError
        A bad seed, count or executor option, an option given without the one it needs, or an
        output location that cannot be written or is one of the inputs (:class:`OutputError`).
    """
    from eapopt._util.output_paths import check_outputs

    if getattr(args, "seed", None) is not None:
        from eapopt._util.executor import check_seed

        check_seed(args.seed, "--seed")
    _check_counts(args)
    _check_executor(args)
    for attr, other in paths.needs.items():
        if getattr(args, attr, None) is not None and getattr(args, other, None) is None:
            raise EapoptError(f"{_flag(attr)} applies to {_flag(other)} only; give {_flag(other)} too")
    inputs: list[str | Path] = [v for a in paths.inputs for v in _values(args, a)]
    for a in paths.problems:
        for v in _values(args, a) or [None]:
            inputs += problem_inputs(v)
    for a in paths.models:
        inputs += [_model_path(v) for v in _values(args, a) or ["paper-eq3"]]
    inputs += _shipped_inputs(args, paths)
    check_outputs(inputs, files={_flag(a): getattr(args, a, None) for a in paths.files},
                  folders={_flag(a): (getattr(args, a, None), names) for a, names in paths.folders.items()})
