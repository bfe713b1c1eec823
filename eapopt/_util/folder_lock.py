"""One writer per output folder: a lock file naming the run that holds it.

Two sweeps writing into one folder overwrite each other's files and leave a summary that
belongs to neither.  :class:`FolderLock` creates ``FOLDER/.eapopt.lock`` exclusively
(``O_CREAT | O_EXCL``) with the holder's host, PID and process start time; a second run is
refused in one line naming that PID.  A lock whose process is gone (killed, crashed; or a PID
now reused by another program, told apart by its start time) is stale and taken over.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
import uuid
from pathlib import Path

from eapopt.errors import SweepError

__all__ = ["FolderLock", "LOCK_NAME", "process_start_time"]

#: The lock file's name inside the folder.
LOCK_NAME = ".eapopt.lock"
#: Folders this process holds -> how many nested holders (a command and the sweep it calls).
_HELD: dict[Path, int] = {}


def process_start_time(pid: int) -> str:
    """The start time of process ``pid`` in clock ticks since boot (``/proc/PID/stat``), "" if unknown.

    Parameters
    ----------
    pid : int
        The process id.
    """
    try:
        with open(f"/proc/{int(pid)}/stat", encoding="ascii", errors="replace") as fh:
            text = fh.read()
    except OSError:
        return ""
    fields = text[text.rfind(")") + 2:].split()
    return fields[19] if len(fields) > 19 else ""


def _alive(pid: int, start: str) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    except OSError:
        return False
    now = process_start_time(pid)
    return not (start and now and now != start)


class FolderLock:
    """An exclusive lock on an output folder, held by this process while the block runs.

    Parameters
    ----------
    folder : path
        The output folder (it must exist).

    Raises
    ------
    SweepError
        Another live run holds the folder (the message names its PID and host), or the lock
        file cannot be created.

    Notes
    -----
    Re-entrant within a process: a sweep that locks the folder its command already locked
    shares that lock, which is released when the outermost holder ends.
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._key = self.folder.resolve()
        self._held = False

    def _record(self) -> dict:
        return {"pid": os.getpid(), "host": socket.gethostname(), "start": process_start_time(os.getpid()),
                "since": time.strftime("%Y-%m-%d %H:%M:%S"), "command": " ".join(sys.argv[:3])}

    def _create(self) -> bool:
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        except OSError as exc:
            raise SweepError(f"cannot lock the output folder {str(self.folder)!r}: {exc.strerror}") from None
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(self._record(), fh)
        return True

    def holder(self) -> dict | None:
        """The lock file's record (pid, host, start, since, command), None when there is none."""
        try:
            d = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return {}
        return d if isinstance(d, dict) else {}

    def _stale(self, d: dict) -> bool:
        if not d:  # half-written by a run killed while it wrote it
            return time.time() - _mtime(self.path) > 10.0
        try:
            pid = int(d.get("pid"))
        except (TypeError, ValueError):
            return True
        if d.get("host") not in (None, socket.gethostname()):
            return False  # another machine's process cannot be checked from here
        return pid != os.getpid() and not _alive(pid, str(d.get("start") or ""))

    def acquire(self) -> "FolderLock":
        """Take the lock (a stale one is taken over; re-entrant in one process); see the class for the errors."""
        if _HELD.get(self._key):
            _HELD[self._key] += 1
            self._held = True
            return self
        for _ in range(5):
            if self._create():
                _HELD[self._key] = 1
                self._held = True
                return self
            d = self.holder()
            if d is None:
                continue  # released in between
            if not self._stale(d):
                who = f"PID {d.get('pid')}" + (f" on {d['host']}" if d.get("host") != socket.gethostname() else "")
                since = f", since {d['since']}" if d.get("since") else ""
                raise SweepError(f"the output folder {str(self.folder)!r} is in use by another eapopt run "
                                 f"({who}{since}: {d.get('command', '?')}); wait for it to end or choose "
                                 f"another --out (a lock left by a run that died is taken over)")
            aside = self.path.with_name(f"{LOCK_NAME}.stale-{uuid.uuid4().hex[:8]}")
            try:  # only one of several runs that found it stale moves it aside
                os.replace(self.path, aside)
                os.unlink(aside)
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise SweepError(f"cannot take over the stale lock {str(self.path)!r}: {exc.strerror}") from None
        raise SweepError(f"cannot lock the output folder {str(self.folder)!r}: the lock keeps changing hands")

    def release(self) -> None:
        """Remove the lock file if this process still holds it."""
        if not self._held:
            return
        self._held = False
        _HELD[self._key] = _HELD.get(self._key, 1) - 1
        if _HELD[self._key] > 0:
            return
        del _HELD[self._key]
        d = self.holder()
        if d and d.get("pid") == os.getpid() and d.get("host") == socket.gethostname():
            try:
                os.unlink(self.path)
            except OSError:
                pass

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _mtime(p: Path) -> float:
    try:
        return p.stat().st_mtime
    except OSError:
        return 0.0
