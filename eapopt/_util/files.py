"""Atomic file writes: a failed run never leaves a half-written output behind."""

from __future__ import annotations

import filecmp
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

from eapopt.errors import EapoptError

__all__ = ["atomic_write", "atomic_write_text", "atomic_write_json", "json_text", "ensure_writable_dir", "read_json_file"]


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` (and parents) if needed and check it is a writable directory."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise EapoptError(f"cannot create output folder {str(p)!r}: {exc.strerror}") from None
    if not p.is_dir():
        raise EapoptError(f"output folder {str(p)!r} is a file, not a folder")
    try:  # os.access is not enough (root, immutable folders): try it
        fd, probe = tempfile.mkstemp(prefix=".eapopt-probe.", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise EapoptError(f"output folder {str(p)!r} is not writable: {exc.strerror}") from None
    return p


def atomic_write(path: str | os.PathLike, writer: Callable[[str], None], suffix: str = "") -> Path:
    """Call ``writer(tmp_path)`` then rename the temporary file onto ``path``.

    The temporary file lives in the target's directory so the rename is atomic.  When ``path``
    already holds exactly the bytes written, it is left untouched (a rerun of ``eapopt
    reproduce`` rewrites only what changed, so a git checkout stays clean).
    """
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        why = "is a file, not a folder" if parent.exists() else "does not exist"
        raise EapoptError(f"cannot write {str(target)!r}: {str(parent)!r} {why}")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix or target.suffix, dir=parent)
    except OSError as exc:
        raise EapoptError(f"cannot write {str(target)!r}: {exc.strerror or exc}") from None
    os.close(fd)
    try:
        writer(tmp)
        if target.is_file() and filecmp.cmp(tmp, target, shallow=False):
            _silent_unlink(tmp)  # same content: leave the file (and its time stamp) as it is
            return target
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, target)
    except OSError as exc:
        _silent_unlink(tmp)
        raise EapoptError(f"cannot write {str(target)!r}: {exc.strerror or exc}") from None
    except BaseException:
        _silent_unlink(tmp)
        raise
    return target


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8)."""

    def _w(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)

    return atomic_write(path, _w)


def json_text(obj: Any) -> str:
    """The text of ``obj`` as eapopt's JSON files hold it (indented; inf/nan written as strings)."""
    return json.dumps(json_safe(obj), indent=2) + "\n"


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON atomically (:func:`json_text`)."""
    return atomic_write_text(path, json_text(obj))


def read_json_file(path: str | os.PathLike, error: type[EapoptError], what: str) -> tuple[Any, Path]:
    """Parse a JSON file, raising ``error`` with a one-line message if missing or invalid."""
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: no such {what} file")
    try:
        return json.loads(p.read_text(encoding="utf-8")), p
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{p}: not valid JSON ({exc})") from None


def json_safe(obj: Any) -> Any:
    """Recursively convert numpy scalars/arrays and non-finite floats to JSON values.

    Non-finite floats become the strings ``"inf"``, ``"-inf"`` and ``"nan"`` so that
    the files stay strict JSON; :func:`json_float` reads them back.
    """
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


def json_float(v: Any) -> float:
    """Read a float written by :func:`json_safe` (accepts "inf", "-inf", "nan")."""
    return float(v)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _silent_unlink(p: str) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass
