"""Where the embedded data sets live (``problems/data``, shipped in the wheel)."""

from __future__ import annotations

from pathlib import Path

from eapopt._util.resources import data_file

__all__ = ["default_data_path"]


def default_data_path(name: str = "eap_chirp.csv") -> Path:
    """Path of a data set shipped with eapopt (``problems/data/<name>``).

    Parameters
    ----------
    name : str
        The file name in ``problems/data/``.

    Raises
    ------
    DataError
        No shipped data set of that name (the message lists the ones there are).
    """
    return data_file(name)
