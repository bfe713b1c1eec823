"""Input/output records: :class:`IOData`, its file formats and its preprocessing.

An :class:`IOData` is one uniformly sampled experiment: time ``t`` (s), input ``u`` and
output ``y`` in the units the record states (``units``; not stated: ``""``, see
:mod:`eapopt.data.units`).  It is immutable: every operation returns a new record.
Files (:func:`load_data`): CSV with a header line (``#`` comment lines allowed), ``.npz``
and MATLAB ``.mat``; the time, input and output columns are ``t``/``time``, ``u``, ``y``
unless named, a file may have no time column (then ``ts`` gives the sampling period), and
units come from the caller or from the headers (``position_um``).
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from eapopt._util.files import atomic_write, atomic_write_text
from eapopt.data.tables import read_table
from eapopt.data.units import TIME_SCALE, parse_units, split_unit
from eapopt.errors import DataError

__all__ = [
    "IOData",
    "ExperimentSet",
    "load_data",
    "save_data",
    "merge_experiments",
    "check_identification_data",
]

_UNIFORM_RTOL = 1e-6
#: Significant digits a time column must at least be printed with to pass the uniformity check.
TIME_DIGITS = 10


def time_tolerance(t: np.ndarray, ts: float) -> float:
    """Largest deviation of a time step from the mean step that still counts as uniform (s).

    ``1e-6 * Ts``, or the rounding of a time column printed to :data:`TIME_DIGITS`
    significant digits, whichever is larger: two such rounded values differ from the exact
    step by up to one unit of the last printed digit of the largest time (a 131,072-sample
    record at 610 Hz, printed as ``214.8852459``, steps by 0.0016393 +- 1e-7 s).
    """
    tmax = float(np.max(np.abs(t))) if t.size else 0.0
    digit = 10.0 ** (math.floor(math.log10(tmax)) - (TIME_DIGITS - 1)) if tmax > 0 else 0.0
    return max(_UNIFORM_RTOL * ts, 1.5 * digit) + 1e-12


def _frozen_array(x, what: str, where: str) -> np.ndarray:
    try:
        a = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DataError(f"{where}: column {what!r} is not numeric") from None
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class IOData:
    """One uniformly sampled input/output experiment.

    Parameters
    ----------
    t, u, y : array_like
        Time (s), input and output (in ``units``), all of the same length.
    Ts : float, optional
        Sampling period (s).  Taken from ``t`` when omitted; checked against it otherwise
        (within :func:`time_tolerance`).
    units : tuple of str
        Units of (t, u, y): ``("s", "V", "um")``; ``""`` for a unit not stated (the default:
        eapopt never assumes one).
    name : str
        A label (file name or experiment name).

    Raises
    ------
    DataError
        For mismatched lengths, NaN/inf, fewer than 2 samples, non-increasing or
        non-uniform time, or a Ts that disagrees with ``t``.
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    Ts: float = float("nan")
    units: tuple[str, str, str] = ("s", "", "")
    name: str = ""

    def __post_init__(self) -> None:
        where = self.name or "data"
        t = _frozen_array(self.t, "t", where)
        u = _frozen_array(self.u, "u", where)
        y = _frozen_array(self.y, "y", where)
        if not (len(t) == len(u) == len(y)):
            raise DataError(
                f"{where}: mismatched lengths t={len(t)}, u={len(u)}, y={len(y)}"
            )
        if len(t) < 2:
            raise DataError(f"{where}: needs at least 2 samples, got {len(t)}")
        for col, a in (("t", t), ("u", u), ("y", y)):
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                raise DataError(
                    f"{where}: column {col!r} has {bad.size} NaN/inf value(s), first at row {bad[0]}"
                )
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.flatnonzero(dt <= 0)[0])
            raise DataError(f"{where}: time is not increasing at row {k + 1} (t={t[k + 1]:g})")
        ts_t = float((t[-1] - t[0]) / (len(t) - 1))
        dev = np.abs(dt - ts_t)
        tol = time_tolerance(t, ts_t)
        if np.max(dev) > tol:
            k = int(np.argmax(dev))
            raise DataError(
                f"{where}: time is not uniform at row {k + 1} (step {dt[k]:g} s, mean {ts_t:g} s)"
            )
        Ts = float(self.Ts)
        if np.isnan(Ts):
            Ts = ts_t
        elif not (Ts > 0) or abs(Ts - ts_t) > tol:
            raise DataError(f"{where}: Ts={Ts:g} s disagrees with the time column ({ts_t:.7g} s); "
                            "give the time column's period or drop the time column (--time none)")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "Ts", Ts)
        units = tuple(self.units)
        if len(units) != 3 or not all(isinstance(x, str) for x in units):
            raise DataError(f"{where}: units must be three strings (t, u, y), got {self.units!r}")
        object.__setattr__(self, "units", units)

    # ------------------------------------------------------------------ basics
    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.t)

    def __len__(self) -> int:
        return self.n

    @property
    def duration(self) -> float:
        """Record length (s), ``n * Ts``."""
        return self.n * self.Ts

    def replace(self, **changes) -> "IOData":
        """A copy with some fields replaced (validated again)."""
        kw = dict(t=self.t, u=self.u, y=self.y, Ts=self.Ts, units=self.units, name=self.name)
        kw.update(changes)
        if "t" in changes and "Ts" not in changes:
            kw["Ts"] = float("nan")
        return IOData(**kw)

    def to_dict(self) -> dict:
        """Plain-Python summary (no arrays): name, n, Ts, units, ranges."""
        return {
            "name": self.name,
            "n": self.n,
            "Ts": self.Ts,
            "units": list(self.units),
            "u_range": [float(self.u.min()), float(self.u.max())],
            "y_range": [float(self.y.min()), float(self.y.max())],
        }

    # ---------------------------------------------------------- preprocessing
    def detrend(self, kind: str = "mean") -> "IOData":
        """Remove offsets from ``u`` and ``y``.

        Parameters
        ----------
        kind : {"mean", "linear", "initial"}
            ``mean`` subtracts the means, ``linear`` a least-squares line, ``initial``
            the first sample (for records that start at rest at an operating point).
        """
        if kind == "mean":
            return self.replace(u=self.u - self.u.mean(), y=self.y - self.y.mean())
        if kind == "initial":
            return self.replace(u=self.u - self.u[0], y=self.y - self.y[0])
        if kind == "linear":
            from scipy.signal import detrend as _dt

            return self.replace(u=_dt(self.u), y=_dt(self.y))
        raise DataError(f"unknown detrend kind {kind!r}; use 'mean', 'linear' or 'initial'")

    def offsets(self) -> tuple[float, float]:
        """Means of (u, y)."""
        return float(self.u.mean()), float(self.y.mean())

    def slice_time(self, t_start: float | None = None, t_stop: float | None = None) -> "IOData":
        """Samples with ``t_start <= t < t_stop`` (either bound may be None)."""
        lo = -np.inf if t_start is None else t_start
        hi = np.inf if t_stop is None else t_stop
        keep = (self.t >= lo - 1e-9 * self.Ts) & (self.t < hi - 1e-9 * self.Ts)
        if keep.sum() < 2:
            raise DataError(
                f"{self.name or 'data'}: time slice [{t_start}, {t_stop}) keeps fewer than 2 samples"
            )
        return self.replace(t=self.t[keep], u=self.u[keep], y=self.y[keep], Ts=self.Ts)

    def split(self, fraction: float = 0.5) -> tuple["IOData", "IOData"]:
        """Split into (estimation, validation) parts; ``fraction`` goes to estimation."""
        if not 0 < fraction < 1:
            raise DataError(f"split fraction must lie in (0, 1), got {fraction}")
        k = int(round(self.n * fraction))
        if k < 2 or self.n - k < 2:
            raise DataError(f"{self.name or 'data'}: split at {fraction} leaves a part with < 2 samples")
        a = self.replace(t=self.t[:k], u=self.u[:k], y=self.y[:k], Ts=self.Ts, name=f"{self.name}[est]")
        b = self.replace(t=self.t[k:], u=self.u[k:], y=self.y[k:], Ts=self.Ts, name=f"{self.name}[val]")
        return a, b


@dataclass(frozen=True)
class ExperimentSet:
    """Several experiments with one sampling period, fitted jointly (no data joined)."""

    experiments: tuple[IOData, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        exps = tuple(self.experiments)
        if not exps:
            raise DataError("an experiment set needs at least one experiment")
        ts = exps[0].Ts
        for e in exps[1:]:
            if abs(e.Ts - ts) > 1e-9 * ts:
                raise DataError(
                    f"experiments have different sampling periods: {exps[0].name or '#0'} {ts:g} s, "
                    f"{e.name or '?'} {e.Ts:g} s"
                )
            if e.units != exps[0].units:
                raise DataError(f"experiments have different units: {exps[0].units} vs {e.units}")
        object.__setattr__(self, "experiments", exps)

    @property
    def Ts(self) -> float:
        return self.experiments[0].Ts

    @property
    def n(self) -> int:
        return sum(e.n for e in self.experiments)

    def __iter__(self):
        return iter(self.experiments)

    def __len__(self) -> int:
        return len(self.experiments)


def merge_experiments(*datasets: IOData | ExperimentSet) -> ExperimentSet:
    """Collect experiments (same Ts and units) into one :class:`ExperimentSet`.

    Parameters
    ----------
    *datasets : IOData or ExperimentSet
        The experiments (an ExperimentSet contributes all of its own).
    """
    exps: list[IOData] = []
    for d in datasets:
        if isinstance(d, ExperimentSet):
            exps.extend(d.experiments)
        elif isinstance(d, IOData):
            exps.append(d)
        else:
            raise DataError(f"cannot merge a {type(d).__name__}; expected IOData")
    return ExperimentSet(tuple(exps))


def check_identification_data(data: IOData, n_params: int, max_lag: int) -> None:
    """Raise :class:`DataError` if ``data`` cannot identify a model of this size.

    Parameters
    ----------
    n_params : int
        Number of free parameters of the model.
    max_lag : int
        Largest lag (in samples) the predictor needs; those samples carry no equation.
    """
    where = data.name or "data"
    usable = data.n - max_lag
    if usable < max(2 * n_params, n_params + 10):
        raise DataError(
            f"{where}: {data.n} samples are too few for {n_params} parameters with lag {max_lag} "
            f"(needs at least {max(2 * n_params, n_params + 10) + max_lag})"
        )
    if np.ptp(data.u) <= 1e-12 * max(1.0, float(np.max(np.abs(data.u)))):
        raise DataError(f"{where}: input u is constant ({data.u[0]:g}); it excites nothing")


# ------------------------------------------------------------------- file I/O
#: Column names tried for each role when none is named (a header's unit suffix aside:
#: ``time_s`` is the column ``time``, in seconds).
DEFAULT_COLUMNS = {"time": ("t", "time"), "input": ("u",), "output": ("y",)}
_NONE = ("none", "")


def _choose(table, want: str | None, role: str, flag: str, required: bool = True) -> str | None:
    """The column of ``table`` for ``role``: ``want`` (default: the role's usual names) by its
    full name or by its name without the unit suffix (``position`` finds ``position_um``)."""
    names = table.names
    cands = DEFAULT_COLUMNS[role] if want is None else (want,)
    for c in cands:
        if c in names:
            return c
    for c in cands:
        hits = [n for n in names if split_unit(n)[0] == c]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise DataError(f"{table.path}: {flag} {c!r} matches several columns ({', '.join(hits)}); name one")
    if not required:
        return None
    raise DataError(f"{table.path}: no column {cands[0]!r} for the {role}; the file has: {', '.join(names)} "
                    f"(name it with {flag} COL)")


def _time_axis(table, col: str | None, n: int, ts: float | None) -> tuple[np.ndarray, float]:
    """(t in seconds, Ts or nan) from the time column (scaled by its unit) or from ``ts``."""
    if col is None:
        if ts is None:
            scal = table.scalars.get("Ts")
            if scal is None:
                raise DataError(
                    f"{table.path}: no time column (the file has: {', '.join(table.names)}); name it with "
                    "--time COL (time=...), or give the sampling period with --time none --ts S")
            ts = scal
        if not (ts > 0 and math.isfinite(ts)):
            raise DataError(f"{table.path}: the sampling period must be a positive number of seconds, got {ts:g}")
        return np.arange(n) * ts, float(ts)
    t = table.column(col)
    scale = TIME_SCALE.get(split_unit(col)[1], 1.0)
    return t * scale, float("nan") if ts is None else float(ts)


def _signal_units(table, cols: tuple[str, str], units) -> tuple[str, str]:
    """(input unit, output unit): from ``units`` (a pair or ``"U,Y"``), else the headers."""
    if units is None:
        return split_unit(cols[0])[1], split_unit(cols[1])[1]
    if isinstance(units, str):
        return parse_units(units)
    if not (isinstance(units, (tuple, list)) and len(units) == 2 and all(isinstance(x, str) for x in units)):
        raise DataError(f"{table.path}: units must be (input unit, output unit), got {units!r}")
    return units[0].strip(), units[1].strip()


def load_data(
    path: str | os.PathLike,
    *,
    time: str | None = ...,  # type: ignore[assignment]
    input: str | None = None,  # noqa: A002 - the documented keyword
    output: str | None = None,
    ts: float | None = None,
    units: tuple[str, str] | str | None = None,
    name: str | None = None,
    t_col: str | None = ...,  # type: ignore[assignment]
    u_col: str | None = None,
    y_col: str | None = None,
) -> IOData:
    """Load an experiment from CSV, ``.npz`` or ``.mat``, choosing its columns.

    Parameters
    ----------
    path : path-like
        The file; its suffix selects the format (``.csv``/``.txt`` with a header line and
        ``#`` comment lines, ``.npz``, ``.mat``).
    time : str or None
        The time column.  By default ``t`` or ``time`` when the file has one; ``None`` (or
        ``"none"``) for a file without time, which then needs ``ts`` (or a scalar ``Ts``
        variable in a ``.npz``/``.mat``).  A unit suffix scales it to seconds
        (``time_ms``).
    input, output : str
        The input and output columns (default ``u`` and ``y``).  A name matches a column
        exactly or without its unit suffix: ``output="position"`` finds ``position_um``.
    ts : float, optional
        Sampling period (s): required without a time column, checked against it otherwise.
    units : (str, str) or "U,Y", optional
        Units of the input and output.  By default the headers' unit suffixes
        (``voltage_V``, ``position [um]``), else not stated (``""``, see
        :mod:`eapopt.data.units`).
    name : str, optional
        A label (default the file name without suffix).
    t_col, u_col, y_col : str
        The former names of ``time``, ``input``, ``output`` (still accepted).

    Raises
    ------
    DataError
        Missing file, unknown column (the message lists the file's columns), one column named
        for two roles, no time and no ``ts``, malformed units, non-numeric cells and every
        check of :class:`IOData`.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: no such data file")
    if time is not ... and t_col is not ...:
        raise DataError("give the time column once: time= (t_col= is its former name)")
    time = t_col if time is ... else time
    for new, old, what in ((input, u_col, "input"), (output, y_col, "output")):
        if new is not None and old is not None:
            raise DataError(f"give the {what} column once: {what}= ({what[0]}_col= is its former name)")
    table = read_table(p)
    cu = _choose(table, input if input is not None else u_col, "input", "--input")
    cy = _choose(table, output if output is not None else y_col, "output", "--output")
    if time is ...:  # the usual names if the file has one, else no time column
        ct = _choose(table, None, "time", "--time", required=False)
    elif time is None or (isinstance(time, str) and time.strip().lower() in _NONE):
        ct = None
    else:
        ct = _choose(table, time, "time", "--time")
    roles = [("time", ct), ("input", cu), ("output", cy)]
    for i, (ra, ca) in enumerate(roles):
        for rb, cb in roles[i + 1:]:
            if ca is not None and ca == cb:
                raise DataError(f"{p}: column {ca!r} is named for both the {ra} and the {rb}")
    u = table.column(cu)
    y = table.column(cy)
    t, Ts = _time_axis(table, ct, len(u), ts)
    uu, yu = _signal_units(table, (cu, cy), units)
    return IOData(t=t, u=u, y=y, Ts=Ts, units=("s", uu, yu), name=name if name is not None else p.stem)


def _load_csv(path: Path, cols: Sequence[str]) -> dict[str, np.ndarray]:
    """Exactly the columns ``cols`` of a CSV file (the problem files' reference tables)."""
    table = read_table(path)
    missing = [c for c in cols if c not in table.names]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)} (header has: {', '.join(table.names)})")
    return {c: table.column(c) for c in cols}


def _column_names(data: IOData, identifiers: bool = False) -> tuple[str, str, str]:
    """``t``, ``u_<unit>``, ``y_<unit>`` (plain ``u``, ``y`` when a unit is not stated, or,
    for ``identifiers``, is not a valid variable-name part): :func:`load_data` reads them back."""
    def one(base: str, unit: str) -> str:
        if not unit or (identifiers and not (unit.isascii() and unit.replace("_", "a").isalnum())):
            return base
        return f"{base}_{unit}"

    return "t", one("u", data.units[1]), one("y", data.units[2])


def save_data(data: IOData, path: str | os.PathLike, *, header_comment: str = "") -> Path:
    """Write ``data`` to CSV, ``.npz`` or ``.mat`` (by suffix), atomically.

    The columns are ``t``, ``u`` and ``y``, with the units as suffixes when stated
    (``t,u_V,y_um``), so that :func:`load_data` reads the record back with its units.

    Parameters
    ----------
    data : IOData
        The record.
    path : str or path
        The file; ``.csv`` (or ``.txt``), ``.npz`` or ``.mat``.
    header_comment : str
        A ``#`` comment line written above the CSV header (CSV only).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".csv", ".txt"):
        buf = io.StringIO()
        for line in header_comment.splitlines():
            buf.write(f"# {line}\n")
        buf.write(",".join(_column_names(data)) + "\n")
        for t, u, y in zip(data.t, data.u, data.y):
            buf.write(f"{t:.15g},{u:.10g},{y:.10g}\n")  # t exact enough for the uniformity check
        return atomic_write_text(p, buf.getvalue())
    if suffix not in (".npz", ".mat"):
        raise DataError(f"{p}: unknown data format {suffix!r}; use .csv, .npz or .mat")
    nt, nu, ny = _column_names(data, identifiers=True)
    arrays = {nt: data.t, nu: data.u, ny: data.y, "Ts": data.Ts}
    if suffix == ".npz":
        def _w(tmp: str) -> None:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
    else:
        from scipy.io import savemat

        def _w(tmp: str) -> None:
            with open(tmp, "wb") as fh:
                savemat(fh, arrays)

    return atomic_write(p, _w)


def as_experiments(data: IOData | ExperimentSet | Iterable[IOData]) -> ExperimentSet:
    """Normalise one record, a set, or an iterable of records to an :class:`ExperimentSet`."""
    if isinstance(data, ExperimentSet):
        return data
    if isinstance(data, IOData):
        return ExperimentSet((data,))
    return merge_experiments(*list(data))
