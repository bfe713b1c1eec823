"""Where eapopt keeps what it can rebuild: the user cache directory.

Compiled CasADi functions (the PEM predictor's C code, see :func:`eapopt._util.casadi_backend.compiled`)
are kept here, so that nothing is ever written into the current directory and a second
process does not compile again.  The folder is ``platformdirs.user_cache_dir("eapopt")``
(``~/.cache/eapopt`` on Linux) unless the environment variable ``EAPOPT_CACHE_DIR`` names
another one.  Deleting it is always safe.

The folder is bounded: :func:`prune` (called after each new library) removes the libraries not
used for :data:`MAX_AGE_DAYS` days, then the least recently used ones until the rest take at
most ``$EAPOPT_CACHE_MAX_MB`` (default :data:`DEFAULT_MAX_MB`) MB; a library is marked as used
each time it is loaded.  Build folders left by a killed compilation are removed after an hour.
"""

from __future__ import annotations

import glob
import os
import shutil
import time
from pathlib import Path

__all__ = ["CACHE_ENV", "SIZE_ENV", "DEFAULT_MAX_MB", "MAX_AGE_DAYS", "cache_dir", "prune", "touch"]

#: Environment variable that overrides the cache folder.
CACHE_ENV = "EAPOPT_CACHE_DIR"
#: Environment variable that bounds the size of a cache subfolder (MB).
SIZE_ENV = "EAPOPT_CACHE_MAX_MB"
#: The default bound of a cache subfolder (MB): some 1,500 compiled predictors of 40 kB.
DEFAULT_MAX_MB = 64.0
#: Entries unused for longer than this are removed (days).
MAX_AGE_DAYS = 30.0
_BUILD_AGE_S = 3600.0


def cache_dir(sub: str = "") -> Path:
    """The cache folder (created on first use), or its subfolder ``sub``.

    ``$EAPOPT_CACHE_DIR`` when set and non-empty, else the platform's user cache folder
    of eapopt (``platformdirs.user_cache_dir("eapopt")``).
    """
    env = os.environ.get(CACHE_ENV, "").strip()
    if env:
        root = Path(env).expanduser()
    else:
        from platformdirs import user_cache_dir

        root = Path(user_cache_dir("eapopt", appauthor=False))
    p = root / sub if sub else root
    p.mkdir(parents=True, exist_ok=True)
    return p


def touch(path: str | os.PathLike) -> None:
    """Mark a cache entry as used now (its modification time orders :func:`prune`).

    Parameters
    ----------
    path : path
        The cache entry.
    """
    try:
        os.utime(path)
    except OSError:
        pass


def _max_bytes() -> float:
    text = os.environ.get(SIZE_ENV, "").strip()
    try:
        mb = float(text) if text else DEFAULT_MAX_MB
    except ValueError:
        mb = DEFAULT_MAX_MB
    return max(0.0, mb) * 1024 * 1024


def prune(folder: str | os.PathLike, pattern: str = "*.so", *, keep: tuple = (), max_bytes: float | None = None,
          max_age_days: float = MAX_AGE_DAYS, now: float | None = None) -> list[Path]:
    """Bound a cache folder by age and size; returns the entries removed.

    Parameters
    ----------
    folder : path
        The cache subfolder.
    pattern : str
        The entries it holds (glob).
    keep : tuple of paths
        Entries never removed (the one just built or loaded).  The files named after a removed
        entry (``<entry>.*``: a library's checksum) go with it.
    max_bytes : float, optional
        The size bound (default ``$EAPOPT_CACHE_MAX_MB`` MB, else :data:`DEFAULT_MAX_MB`).
    max_age_days : float
        Entries not used for longer are removed.
    now : float, optional
        The current time (``time.time()``; for tests).
    """
    now = time.time() if now is None else now
    limit = _max_bytes() if max_bytes is None else float(max_bytes)
    keep_set = {Path(k).resolve() for k in keep}
    entries = []
    for p in Path(folder).glob(pattern):
        try:
            st = p.stat()
        except OSError:
            continue
        entries.append((st.st_mtime, st.st_size, p))
    entries.sort()  # oldest use first
    removed: list[Path] = []
    total = sum(size for _, size, _ in entries)
    for mtime, size, p in entries:
        if p.resolve() in keep_set:
            continue
        if now - mtime > max_age_days * 86400.0 or total > limit:
            try:
                p.unlink()
            except OSError:
                continue
            for companion in p.parent.glob(glob.escape(p.name) + ".*"):
                companion.unlink(missing_ok=True)
            total -= size
            removed.append(p)
    for b in Path(folder).glob(".build-*"):
        try:
            if now - b.stat().st_mtime > _BUILD_AGE_S:
                shutil.rmtree(b, ignore_errors=True)
        except OSError:
            pass
    return removed
