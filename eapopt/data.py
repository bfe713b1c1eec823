"""Input/output records: :class:`IOData`, its file formats and its preprocessing.

An :class:`IOData` is one uniformly sampled experiment: time ``t`` (s), input ``u``
(V) and output ``y`` (mm).  It is immutable: every operation returns a new record.
Files: CSV with a header naming at least ``t,u,y`` (``#`` comment lines allowed),
``.npz`` with keys ``t,u,y`` and MATLAB ``.mat`` with variables ``t,u,y``.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ._io import atomic_write, atomic_write_text
from .errors import DataError

__all__ = [
    "IOData",
    "ExperimentSet",
    "load_data",
    "save_data",
    "merge_experiments",
    "check_identification_data",
]

_UNIFORM_RTOL = 1e-6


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
        Time (s), input (V) and output (mm), all of the same length.
    Ts : float, optional
        Sampling period (s).  Taken from ``t`` when omitted; checked against it otherwise.
    units : tuple of str
        Units of (t, u, y).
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
    units: tuple[str, str, str] = ("s", "V", "mm")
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
        if np.max(dev) > _UNIFORM_RTOL * ts_t + 1e-12:
            k = int(np.argmax(dev))
            raise DataError(
                f"{where}: time is not uniform at row {k + 1} (step {dt[k]:g} s, mean {ts_t:g} s)"
            )
        Ts = float(self.Ts)
        if np.isnan(Ts):
            Ts = ts_t
        elif not (Ts > 0) or abs(Ts - ts_t) > 1e-6 * ts_t:
            raise DataError(f"{where}: Ts={Ts:g} s disagrees with the time column ({ts_t:g} s)")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "Ts", Ts)
        object.__setattr__(self, "units", tuple(self.units))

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
    """Collect experiments (same Ts and units) into one :class:`ExperimentSet`."""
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
def _load_csv(path: Path, cols: Sequence[str]) -> dict[str, np.ndarray]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a UTF-8 text CSV file") from None
    numbered = [(i, ln) for i, ln in enumerate(text.splitlines(), start=1)
                if ln.strip() and not ln.lstrip().startswith("#")]
    lines = [ln for _, ln in numbered]
    line_no = [i for i, _ in numbered]  # file line of each kept line, for messages
    if not lines:
        raise DataError(f"{path}: empty CSV file")
    reader = csv.reader(io.StringIO("\n".join(lines)))
    header = [h.strip() for h in next(reader)]
    missing = [c for c in cols if c not in header]
    if missing:
        raise DataError(
            f"{path}: missing column(s) {', '.join(missing)} (header has: {', '.join(header)})"
        )
    idx = [header.index(c) for c in cols]
    out = {c: [] for c in cols}
    for k, row in enumerate(reader, start=1):
        row_no = line_no[k]
        if len(row) < len(header):
            raise DataError(f"{path}: line {row_no} has {len(row)} fields, header has {len(header)}")
        for c, i in zip(cols, idx):
            s = row[i].strip()
            try:
                out[c].append(float(s))
            except ValueError:
                raise DataError(f"{path}: line {row_no}, column {c!r}: {s!r} is not a number") from None
    return {c: np.asarray(v, dtype=float) for c, v in out.items()}


def _load_arrays(path: Path, cols: Sequence[str]) -> dict[str, np.ndarray]:
    if path.suffix.lower() == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                keys = list(z.keys())
                missing = [c for c in cols if c not in keys]
                if missing:
                    raise DataError(f"{path}: missing key(s) {', '.join(missing)} (has: {', '.join(keys)})")
                return {c: np.asarray(z[c], dtype=float).reshape(-1) for c in cols}
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: not a readable .npz file ({exc})") from None
    from scipy.io import loadmat

    try:
        m = loadmat(str(path))
    except Exception as exc:  # scipy raises several types for bad files
        raise DataError(f"{path}: not a readable .mat file ({type(exc).__name__})") from None
    keys = [k for k in m if not k.startswith("__")]
    missing = [c for c in cols if c not in keys]
    if missing:
        raise DataError(f"{path}: missing variable(s) {', '.join(missing)} (has: {', '.join(keys)})")
    try:
        return {c: np.asarray(m[c], dtype=float).reshape(-1) for c in cols}
    except (TypeError, ValueError):
        raise DataError(f"{path}: variables {', '.join(cols)} must be numeric vectors") from None


def load_data(
    path: str | os.PathLike,
    *,
    t_col: str = "t",
    u_col: str = "u",
    y_col: str = "y",
    ts: float | None = None,
    name: str | None = None,
) -> IOData:
    """Load an experiment from CSV, ``.npz`` or ``.mat``.

    Parameters
    ----------
    path : path-like
        The file; its suffix selects the format.
    t_col, u_col, y_col : str
        Names of the time, input and output columns/keys.
    ts : float, optional
        Sampling period; checked against the time column.

    Raises
    ------
    DataError
        Missing file or columns, non-numeric cells and every check of :class:`IOData`.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: no such data file")
    cols = (t_col, u_col, y_col)
    suffix = p.suffix.lower()
    if suffix in (".csv", ".txt"):
        arrays = _load_csv(p, cols)
    elif suffix in (".npz", ".mat"):
        arrays = _load_arrays(p, cols)
    else:
        raise DataError(f"{p}: unknown data format {suffix!r}; use .csv, .npz or .mat")
    return IOData(
        t=arrays[t_col],
        u=arrays[u_col],
        y=arrays[y_col],
        Ts=float("nan") if ts is None else float(ts),
        name=name if name is not None else p.stem,
    )


def save_data(data: IOData, path: str | os.PathLike, *, header_comment: str = "") -> Path:
    """Write ``data`` to CSV, ``.npz`` or ``.mat`` (by suffix), atomically."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".csv", ".txt"):
        buf = io.StringIO()
        for line in header_comment.splitlines():
            buf.write(f"# {line}\n")
        buf.write("t,u,y\n")
        for t, u, y in zip(data.t, data.u, data.y):
            buf.write(f"{t:.15g},{u:.10g},{y:.10g}\n")  # t exact enough for the uniformity check
        return atomic_write_text(p, buf.getvalue())
    if suffix == ".npz":
        def _w(tmp: str) -> None:
            with open(tmp, "wb") as fh:
                np.savez(fh, t=data.t, u=data.u, y=data.y, Ts=data.Ts)

        return atomic_write(p, _w)
    if suffix == ".mat":
        from scipy.io import savemat

        def _w(tmp: str) -> None:
            with open(tmp, "wb") as fh:
                savemat(fh, {"t": data.t, "u": data.u, "y": data.y, "Ts": data.Ts})

        return atomic_write(p, _w)
    raise DataError(f"{p}: unknown data format {suffix!r}; use .csv, .npz or .mat")


def as_experiments(data: IOData | ExperimentSet | Iterable[IOData]) -> ExperimentSet:
    """Normalise one record, a set, or an iterable of records to an :class:`ExperimentSet`."""
    if isinstance(data, ExperimentSet):
        return data
    if isinstance(data, IOData):
        return ExperimentSet((data,))
    return merge_experiments(*list(data))
