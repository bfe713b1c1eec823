"""Where the embedded data sets live (``problems/data`` of the repository)."""

from __future__ import annotations

from pathlib import Path

from ..errors import DataError

__all__ = ["default_data_path"]


def default_data_path(name: str = "eap_chirp.csv") -> Path:
    """Path of an embedded data set under ``problems/data`` of the repository.

    Raises
    ------
    DataError
        When the file does not exist (the embedded data has not been generated).
    """
    import eapopt

    p = Path(eapopt.__file__).resolve().parents[1] / "problems" / "data" / name
    if not p.is_file():
        raise DataError(
            f"embedded data set {name!r} not found at {p}; pass a data file explicitly "
            f"(eapopt fit DATA) or generate it with the rig"
        )
    return p
