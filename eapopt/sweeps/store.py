"""Per-task records on disk: written atomically as each task ends, read back by ``--resume``.

A record is one JSON file per task in a folder, carrying a ``signature`` (a SHA-256 of
everything the task's result depends on: the problem, the options, the data file's bytes).
A rerun with ``resume`` takes a record only when its signature matches; anything else (no
file, another signature, a file that does not parse) is computed again.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any, Mapping

from eapopt._util.files import atomic_write_json, ensure_writable_dir, json_safe

__all__ = ["TaskStore", "signature", "file_digest"]


def signature(*parts: Any) -> str:
    """SHA-256 (hex) of the JSON of ``parts`` (keys sorted; numpy values and inf/nan made JSON)."""
    text = json.dumps(json_safe(list(parts)), sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def file_digest(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def safe_name(name: str) -> str:
    """A file-name-safe form of a task name (letters, digits, ``._=-+``; the rest ``_``)."""
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", name).strip(".") or "_"


class TaskStore:
    """A folder of per-task JSON records (``<name>.json``)."""

    def __init__(self, folder: str | Path, *, resume: bool = False):
        self.folder = ensure_writable_dir(folder)
        self.resume = bool(resume)

    def path(self, name: str) -> Path:
        return self.folder / f"{safe_name(name)}.json"

    def load(self, name: str, sig: str) -> dict[str, Any] | None:
        """The stored record of ``name`` when resuming and its signature is ``sig``; else None."""
        if not self.resume:
            return None
        p = self.path(name)
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(d, Mapping) or d.get("signature") != sig:
            return None
        return dict(d.get("record") or {})

    def save(self, name: str, sig: str, record: Mapping[str, Any]) -> Path:
        """Write ``record`` atomically (temp file + rename)."""
        return atomic_write_json(self.path(name), {"name": name, "signature": sig, "record": dict(record)})
