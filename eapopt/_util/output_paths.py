"""Output locations checked before any work: writable, and never one of the run's inputs.

An output that is the same file as an input (the same path, a symlink to it or a hard link
of it) would replace the input with the result; a missing output folder found only after
minutes of work wastes the work.  :func:`check_outputs` refuses both up front, in one line.
"""

from __future__ import annotations

import fnmatch
import os
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from eapopt.errors import OutputError

__all__ = ["same_file", "check_outputs", "check_output_file", "check_output_folder"]

PathLike = str | os.PathLike


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether ``a`` and ``b`` name one file: equal resolved paths, or the same inode (a hard link)."""
    try:
        if os.path.samefile(a, b):
            return True
    except OSError:
        pass
    return Path(a).resolve() == Path(b).resolve()


def _clash(out: PathLike, inputs: Sequence[PathLike], flag: str) -> None:
    for inp in inputs:
        if same_file(out, inp):
            if Path(out).resolve() != Path(inp).resolve():
                how = " (a hard link of it)"
            elif os.path.abspath(out) != os.path.abspath(inp):
                how = f" (through a symbolic link: both are {str(Path(inp).resolve())!r})"
            else:
                how = ""
            raise OutputError(f"{flag} {str(out)!r} is the input {str(inp)!r}{how}: writing it would destroy "
                              f"the input; choose another output path")


def _given(path: PathLike, flag: str) -> Path:
    if not str(path).strip():
        raise OutputError(f"{flag} is empty")
    return Path(str(path))


def _writable(folder: Path, what: str) -> None:
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{what}: folder {str(folder)!r} is not writable")


def _nearest_folder(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def check_output_file(path: PathLike, inputs: Sequence[PathLike] = (), *, flag: str = "--out") -> Path:
    """Check that ``path`` can receive a file and is no input; nothing is created.

    Parameters
    ----------
    path : path
        The output file.
    inputs : sequence of paths
        The files the run reads.
    flag : str
        The option that named ``path``, for the message.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        An empty path, a folder where the file should go, a missing or read-only folder, or
        ``path`` the same file as an input.
    """
    p = _given(path, flag)
    text = str(path)
    if p.is_dir():
        raise OutputError(f"{flag} {text!r} is a folder; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        why = "is a file, not a folder" if parent.exists() else "does not exist"
        raise OutputError(f"cannot write {text!r}: folder {str(parent)!r} {why}")
    _writable(parent, f"cannot write {text!r}")
    _clash(p, inputs, flag)
    return p


def check_output_folder(path: PathLike, inputs: Sequence[PathLike] = (), *, names: Iterable[str] = ("*",),
                        flag: str = "--out") -> Path:
    """Check that ``path`` is, or can become, a writable folder whose outputs are no input; nothing is created.

    Parameters
    ----------
    path : path
        The output folder (created later, by the writer).
    inputs : sequence of paths
        The files the run reads.
    names : iterable of str
        The names (glob patterns, relative to the folder) of the files the run writes there: an
        input inside the folder that matches one would be overwritten.  A pattern without ``/``
        names files of the folder itself (``*.json`` does not match ``sub/m.json``).
    flag : str
        The option that named ``path``, for the message.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        An empty path, a file where the folder should go, a folder that cannot be created or
        written, or an input among the files the run writes there.
    """
    p = _given(path, flag)
    text = str(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"output folder {text!r} ({flag}) is a file, not a folder")
    base = _nearest_folder(p.resolve())
    if not base.is_dir():
        raise OutputError(f"cannot create the output folder {text!r}: {str(base)!r} is a file, not a folder")
    _writable(base, f"cannot write into the output folder {text!r}")
    root = p.resolve()
    pats = tuple(names)
    for inp in inputs:
        q = Path(inp).resolve()
        try:
            rel = q.relative_to(root).as_posix()
        except ValueError:
            continue
        if any(fnmatch.fnmatch(rel, pat) and ("/" in pat or "/" not in rel) for pat in pats):
            raise OutputError(f"{flag} {text!r} would overwrite the input {str(inp)!r}: choose another output "
                              f"folder")
    return p


def check_outputs(inputs: Iterable[PathLike | None] = (), files: Mapping[str, PathLike | None] | None = None,
                  folders: Mapping[str, tuple[PathLike | None, Iterable[str]]] | None = None) -> None:
    """Check every output location of a run against each other and against its inputs, before any work.

    Parameters
    ----------
    inputs : iterable of paths
        The files the run reads (None entries are skipped; missing files are the reader's business).
    files : mapping
        Option name (``--out``) -> output file (None: not asked for).
    folders : mapping
        Option name -> (output folder or None, the glob patterns of the files written there).

    Raises
    ------
    OutputError
        As :func:`check_output_file` and :func:`check_output_folder`, or two outputs at one path.
    """
    ins = [p for p in inputs if p is not None and str(p).strip() and Path(p).exists()]
    chosen: list[tuple[str, PathLike]] = []
    for flag, path in (files or {}).items():
        if path is not None:
            check_output_file(path, ins, flag=flag)
            chosen.append((flag, path))
    for flag, (path, names) in (folders or {}).items():
        if path is not None:
            check_output_folder(path, ins, names=names, flag=flag)
    for i, (fa, a) in enumerate(chosen):
        for fb, b in chosen[i + 1:]:
            if same_file(a, b):
                raise OutputError(f"{fa} and {fb} name the same file {str(a)!r}")
