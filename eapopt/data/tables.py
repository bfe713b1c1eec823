"""Reading a table of named numeric columns from CSV, ``.npz`` or ``.mat`` files.

Only the file formats live here; which column is time, input or output, and their units,
is :func:`eapopt.data.iodata.load_data`'s business.  A :class:`Table` knows its column names and
converts a column to numbers only when it is asked for, so a CSV may carry text columns
(dates, comments) beside the ones used.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Sequence

import numpy as np

from eapopt.errors import DataError

__all__ = ["Table", "read_table", "FORMATS"]

#: File suffixes and the format each is read as.
FORMATS = {".csv": "csv", ".txt": "csv", ".npz": "npz", ".mat": "mat"}


class Table:
    """Named columns of one file: ``names`` in file order, ``column(name)`` as a float array."""

    def __init__(self, path: Path, names: Sequence[str], getter, scalars: dict[str, float] | None = None):
        self.path = path
        self.names = list(names)
        self._get = getter
        #: scalar variables of a .npz/.mat file (e.g. ``Ts``), not columns
        self.scalars = dict(scalars or {})

    def column(self, name: str) -> np.ndarray:
        """The column ``name`` as a 1-D float array (DataError if a cell is not a number)."""
        return self._get(name)


def _header(path: Path) -> tuple[list[str], int]:
    """The header fields and the number of file lines up to and including the header line."""
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            for i, ln in enumerate(fh, start=1):
                if ln.strip() and not ln.lstrip().startswith("#"):
                    return [h.strip() for h in next(csv.reader([ln]))], i
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a UTF-8 text CSV file") from None
    raise DataError(f"{path}: empty CSV file")


def _fast_columns(path: Path, skip: int, width: int) -> np.ndarray | None:
    """Every column of an all-numeric CSV body read straight into one float array, or None.

    None (any cell not a number, a row of another width, a quote): the checking reader
    :func:`_checked_table` reads the file and names the problem.
    """
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "empty input file" and the like: let the checking reader say it
            # utf-8, not utf-8-sig: numpy decodes it natively (2.5x faster), and a byte-order mark
            # can only be on the skipped lines
            a = np.loadtxt(path, delimiter=",", comments="#", skiprows=skip, ndmin=2, encoding="utf-8")
    except (ValueError, UserWarning):
        return None
    if a.shape[1] != width:
        return None
    return np.ascontiguousarray(a.T)


def _csv_table(path: Path) -> Table:
    """A CSV file: all-numeric files parsed in one pass into float columns, others by :func:`_checked_table`."""
    header, skip = _header(path)
    cols = _fast_columns(path, skip, len(header))
    if cols is None or len(set(header)) != len(header):
        return _checked_table(path)
    return Table(path, header, lambda name: cols[header.index(name)])


def _checked_table(path: Path) -> Table:
    """The CSV reader for files with text cells or ragged rows: converts a column when asked, names bad cells."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a UTF-8 text CSV file") from None
    numbered = [(i, ln) for i, ln in enumerate(text.splitlines(), start=1)
                if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise DataError(f"{path}: empty CSV file")
    rows = list(csv.reader(io.StringIO("\n".join(ln for _, ln in numbered))))
    header = [h.strip() for h in rows[0]]
    line_no = [i for i, _ in numbered]  # file line of each kept line, for messages
    for k, row in enumerate(rows[1:], start=1):
        if len(row) < len(header):
            raise DataError(f"{path}: line {line_no[k]} has {len(row)} fields, header has {len(header)}")

    def column(name: str) -> np.ndarray:
        i = header.index(name)
        out = np.empty(len(rows) - 1)
        for k, row in enumerate(rows[1:], start=1):
            s = row[i].strip()
            try:
                out[k - 1] = float(s)
            except ValueError:
                raise DataError(f"{path}: line {line_no[k]}, column {name!r}: {s!r} is not a number") from None
        return out

    return Table(path, header, column)


def _vector(path: Path, name: str, value) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{path}: variable {name!r} is not numeric") from None
    if a.ndim > 1 and sorted(a.shape)[-2] > 1:
        raise DataError(f"{path}: variable {name!r} is a {'x'.join(map(str, a.shape))} matrix, not a vector")
    return a.reshape(-1)


def _split_vars(path: Path, items) -> Table:
    """Vectors become columns, 1x1 values scalars (``Ts``); other variables are ignored."""
    cols: dict[str, np.ndarray] = {}
    scalars: dict[str, float] = {}
    for k, v in items:
        a = np.asarray(v)
        if a.dtype.kind not in "biuf":
            continue  # strings, structs, cells: not data columns
        if a.size == 1:
            scalars[k] = float(a.reshape(-1)[0])
        else:
            cols[k] = _vector(path, k, a)
    return Table(path, list(cols), lambda n: cols[n], scalars)


def _npz_table(path: Path) -> Table:
    try:
        with np.load(path, allow_pickle=False) as z:
            return _split_vars(path, [(k, z[k]) for k in z.keys()])
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not a readable .npz file ({exc})") from None


def _mat_table(path: Path) -> Table:
    from scipy.io import loadmat

    try:
        m = loadmat(str(path))
    except Exception as exc:  # scipy raises several types for bad files
        raise DataError(f"{path}: not a readable .mat file ({type(exc).__name__})") from None
    return _split_vars(path, [(k, v) for k, v in m.items() if not k.startswith("__")])


def read_table(path: Path) -> Table:
    """The columns of a CSV (header line, ``#`` comments), ``.npz`` or ``.mat`` file.

    Raises
    ------
    DataError
        Unknown suffix, unreadable file, ragged CSV rows.
    """
    kind = FORMATS.get(path.suffix.lower())
    if kind is None:
        raise DataError(f"{path}: unknown data format {path.suffix!r}; use .csv, .npz or .mat")
    return {"csv": _csv_table, "npz": _npz_table, "mat": _mat_table}[kind](path)
