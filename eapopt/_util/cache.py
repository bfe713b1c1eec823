"""Where eapopt keeps what it can rebuild: the user cache directory.

Compiled CasADi functions (the PEM predictor's C code, see :func:`eapopt._util.casadi_backend.compiled`)
are kept here, so that nothing is ever written into the current directory and a second
process does not compile again.  The folder is ``platformdirs.user_cache_dir("eapopt")``
(``~/.cache/eapopt`` on Linux) unless the environment variable ``EAPOPT_CACHE_DIR`` names
another one.  Deleting it is always safe.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["CACHE_ENV", "cache_dir"]

#: Environment variable that overrides the cache folder.
CACHE_ENV = "EAPOPT_CACHE_DIR"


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
