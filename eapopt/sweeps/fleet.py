"""A fleet: fit every data file of a folder, tune every fitted model.

``batch(DATA_DIR, problem, out=OUT_DIR)`` reads each data file here (an unreadable one is
listed with its reason and the rest go on), fits and tunes each on the executor (one task
per file: :func:`eapopt.fit`, then :func:`eapopt.tune` with the fitted model as the plant),
and writes, as each task ends, ``OUT/<name>.model.json``, ``OUT/<name>.design.json`` and
``OUT/records/<name>.json`` (last: a file is complete when its record is there), each
atomically; then ``summary.csv`` and ``summary.md`` (fit %, settling, PM, refusals with
their reasons).  With ``resume`` a file whose record matches (same data bytes, problem and
options) is not computed again.  Data files are read by the client and their contents sent
to the workers, and the workers return the JSON to the client: a cluster needs no shared disk.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from eapopt._util.executor import Executor, Task, as_executor, peaks_text, run_all, task_seed, worker_peaks
from eapopt._util.files import atomic_write_json, atomic_write_text, ensure_writable_dir
from eapopt._util.folder_lock import FolderLock
from eapopt.errors import EapoptError, SweepError
from eapopt.sweeps.store import TaskStore, file_digest, signature
from eapopt.tuning.options import check_tune_options

if TYPE_CHECKING:
    from eapopt.identification.options import FitOptions

__all__ = ["DATA_SUFFIXES", "FleetItem", "BatchResult", "batch", "find_data_files"]

#: The data files a folder is searched for (``eapopt.load_data`` reads them).
DATA_SUFFIXES = (".csv", ".npz", ".mat")
STATUSES = ("ok", "refused", "fit failed", "unreadable", "error")


#: The files a batch writes at the top of its output folder (never read back as data).
SUMMARY_NAMES = ("summary.csv", "summary.md")


def _not_outputs(files, out) -> list[Path]:
    """``files`` without the summaries a batch into ``out`` writes: outputs are never inputs."""
    if out is None:
        return list(files)
    from eapopt._util.output_paths import same_file

    mine = [Path(out) / n for n in SUMMARY_NAMES]
    return [f for f in files if not any(same_file(f, m) for m in mine)]


def find_data_files(folder: str | os.PathLike, out: str | os.PathLike | None = None) -> tuple[Path, ...]:
    """The data files of ``folder`` (not recursive; hidden files skipped), sorted by name.

    Parameters
    ----------
    folder : path
        The data folder.
    out : path, optional
        The batch's output folder: its summaries are left out (a batch run into its own data
        folder does not read its last summary as data).

    Raises
    ------
    SweepError
        Not a folder, or no data file in it.
    """
    d = Path(folder)
    if not d.is_dir():
        raise SweepError(f"{d}: no such data folder")
    files = _not_outputs(sorted(p for p in d.iterdir() if p.is_file() and p.suffix.lower() in DATA_SUFFIXES
                                and not p.name.startswith(".")), out)
    if not files:
        raise SweepError(f"{d}: no data files ({', '.join(DATA_SUFFIXES)}) in this folder")
    return tuple(files)


@dataclass(frozen=True)
class FleetItem:
    """One data file of the fleet: what was fitted and tuned, or why not.

    ``status``: ``ok`` (fitted, tuned and verified), ``refused`` (fitted; the tuning refused,
    with its reason), ``fit failed``, ``unreadable`` (the data file) or ``error`` (the task failed).
    ``model_file``/``design_file`` are the JSON contents (None when there is none).
    """

    name: str
    path: str
    status: str
    reason: str = ""
    structure: str = ""
    orders: tuple[int, ...] = ()
    fit_percent: float = math.nan
    loss: float = math.nan
    settling_s: float = math.nan
    pm_deg: float = math.nan
    ms: float = math.nan
    gains: Mapping[str, float] = field(default_factory=dict)
    model_file: Mapping[str, Any] | None = None
    design_file: Mapping[str, Any] | None = None
    time_s: float = 0.0

    def row(self) -> tuple:
        g = self.gains
        return (self.name, self.status, self.structure, " ".join(map(str, self.orders)), self.fit_percent,
                self.settling_s, self.pm_deg, self.ms, g.get("Kp", math.nan), g.get("Ki", math.nan),
                g.get("Kd", math.nan), g.get("Ka", math.nan), self.reason)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "path": self.path, "status": self.status, "reason": self.reason,
                "structure": self.structure, "orders": list(self.orders), "fit_percent": self.fit_percent,
                "loss": self.loss, "settling_s": self.settling_s, "pm_deg": self.pm_deg, "ms": self.ms,
                "gains": dict(self.gains), "model_file": self.model_file, "design_file": self.design_file,
                "time_s": self.time_s}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "FleetItem":
        f = float
        return cls(str(d["name"]), str(d["path"]), str(d["status"]), str(d.get("reason", "")),
                   str(d.get("structure", "")), tuple(int(v) for v in d.get("orders", ())), f(d["fit_percent"]),
                   f(d["loss"]), f(d["settling_s"]), f(d["pm_deg"]), f(d["ms"]),
                   {k: f(v) for k, v in dict(d.get("gains") or {}).items()}, d.get("model_file"),
                   d.get("design_file"), f(d.get("time_s", 0.0)))


HEADERS = ("file", "status", "structure", "orders", "fit %", "settling (s)", "PM (deg)", "Ms", "Kp", "Ki", "Kd",
           "Ka", "reason")


@dataclass(frozen=True)
class BatchResult:
    """What :func:`batch` returns: one item per data file, in file-name order.

    Attributes
    ----------
    problem : str
        The problem's name.
    items : tuple of FleetItem
        One fit and tune per data file.
    backend : str
        The executor that ran them.
    time_s : float
        Wall time (s).
    resumed : int
        Files read back from the records of an earlier run.
    out : str or None
        The output folder.
    worker_rss_mb : mapping
        Peak resident memory per worker (MB).
    """

    problem: str
    items: tuple[FleetItem, ...]
    backend: str
    time_s: float
    resumed: int = 0
    out: str | None = None
    #: ``host:pid`` of each worker -> its peak resident memory (MB)
    worker_rss_mb: Mapping[str, float] = field(default_factory=dict)

    def counts(self) -> dict[str, int]:
        return {s: n for s in STATUSES if (n := sum(i.status == s for i in self.items))}

    @property
    def failures(self) -> tuple[FleetItem, ...]:
        return tuple(i for i in self.items if i.status != "ok")

    def table(self) -> str:
        from eapopt._util.formatting import table

        return table([i.row() for i in self.items], HEADERS)

    def csv(self) -> str:
        def cell(v) -> str:
            s = f"{v:.10g}" if isinstance(v, float) else str(v)
            return '"' + s.replace('"', '""') + '"' if any(c in s for c in ',"\n') else s

        return ",".join(HEADERS) + "\n" + "".join(",".join(cell(v) for v in i.row()) + "\n" for i in self.items)

    def markdown(self) -> str:
        from eapopt._util.formatting import fmt, md_cell

        lines = [self.summary(), "", "| " + " | ".join(HEADERS) + " |", "|" + "---|" * len(HEADERS)]
        lines += ["| " + " | ".join(md_cell(fmt(v) if isinstance(v, float) else v) for v in i.row()) + " |"
                  for i in self.items]
        return "\n".join(lines) + "\n"

    def summary(self) -> str:
        c = ", ".join(f"{n} {s}" for s, n in self.counts().items())
        return (f"batch of {len(self.items)} data files on {self.problem!r}: {c}; {self.backend}, "
                f"{self.time_s:.1f} s" + (f", {self.resumed} resumed" if self.resumed else "") + peaks_text(self.worker_rss_mb))

    def to_dict(self) -> dict[str, Any]:
        return {"problem": self.problem, "items": [i.to_dict() for i in self.items], "backend": self.backend,
                "time_s": self.time_s, "resumed": self.resumed, "out": self.out, "counts": self.counts(),
                "worker_rss_mb": dict(self.worker_rss_mb)}


def _fit_and_tune(data, name: str, path: str, problem, structure: str, orders, seed: int,
                  fit_options: Mapping[str, Any], tune_options: Mapping[str, Any]) -> FleetItem:
    """One file (a task): fit, then tune on the fitted model; eapopt errors become the item's reason."""
    from eapopt.identification import fit
    from eapopt.tuning import tune
    from eapopt.tuning.tuning_problem import GAINS

    t0 = time.perf_counter()
    base = dict(name=name, path=path, structure=structure, orders=tuple(orders))
    try:
        res = fit(data, structure, tuple(orders), options=fit_options, seed=seed, keep_signals=False)
    except EapoptError as exc:
        return FleetItem(status="fit failed", reason=str(exc), time_s=time.perf_counter() - t0, **base)
    model_file = dict(res.model.to_dict(), **res.model_json_extra())
    fitted = dict(base, fit_percent=float(res.fit_percent), loss=float(res.loss), model_file=model_file)
    if not res.solver.success:
        return FleetItem(status="fit failed", reason=f"the fit did not converge ({res.solver.message})",
                         time_s=time.perf_counter() - t0, **fitted)
    try:
        r = tune(problem, model=res.model, seed=seed, progress=False, **dict(tune_options))
    except EapoptError as exc:
        return FleetItem(status="refused", reason=str(exc), time_s=time.perf_counter() - t0, **fitted)
    design_file = dict(r.design.to_dict(), **r.design_json(), objective=r.objective, verified=r.success,
                       model=name + ".model.json", constraints=dict(r.problem.get("constraints", {})))
    mg = r.margins[0]
    return FleetItem(status="ok" if r.success else "refused", reason="" if r.success else r.message,
                     settling_s=float(r.objective_value), pm_deg=float(mg.phase_margin_deg), ms=float(mg.ms),
                     gains={k: float(getattr(r.design, k)) for k in GAINS} | r.tuned_options(),
                     design_file=design_file, time_s=time.perf_counter() - t0, **fitted)


def _names(files: Sequence[Path]) -> list[str]:
    """Output names: the file's stem, or its whole name where two stems clash (a.csv, a.npz)."""
    stems = [f.stem for f in files]
    return [f.stem if stems.count(f.stem) == 1 else f.name for f in files]


def _write_item(out: Path, item: FleetItem) -> None:
    if item.model_file is not None:
        atomic_write_json(out / f"{item.name}.model.json", item.model_file)
    if item.design_file is not None:
        atomic_write_json(out / f"{item.name}.design.json", item.design_file)


def batch(data, problem, *, out: str | os.PathLike | None = None, structure: str = "armax",
          orders: Sequence[int] | None = None, fit_options: FitOptions | Mapping[str, Any] | None = None,
          tune_options: Mapping[str, Any] | None = None, executor: Executor | None = None, seed: int = 0,
          resume: bool = False, progress: bool = False) -> BatchResult:
    """Fit and tune every data file of a folder (or of a list of files).

    Parameters
    ----------
    data : folder or sequence of paths
    problem : Problem or path
        The controller, constraints, scenarios and objective every fitted plant is tuned for.
    out : folder, optional
        Where the model/design JSONs, the per-file records and ``summary.csv``/``summary.md`` go.
    structure, orders :
        The model every file is fitted with (default orders: the structure's ``DEFAULT_ORDERS``).
    fit_options : FitOptions or dict, optional
        The options of :func:`eapopt.fit` (a :class:`~eapopt.identification.options.FitOptions`, or its
        flat keywords); each file's ``seed`` and ``keep_signals=False`` replace theirs.
    tune_options : dict, optional
        More keyword arguments of :func:`eapopt.tune` (the option objects ``search=SearchOptions(...)``,
        ``solver=``, ``verification=`` too; checked before any task starts).
    executor : Executor, optional
        Default serial.
    seed : int
        The sweep seed; each file's fit and tune seed is :func:`eapopt._util.executor.task_seed` of its name.
    resume : bool
        Skip the files whose record in ``out`` matches (needs ``out``).
    progress : bool
        Print one line per finished file on stderr.

    Raises
    ------
    SweepError
        No data file, ``resume`` without ``out``.
    IdentificationError
        Bad structure or orders (before any work).
    """
    from eapopt.identification import DEFAULT_ORDERS, parse_orders

    t0 = time.perf_counter()
    if not hasattr(problem, "tuning"):
        from eapopt.problem.problem_file import load_problem

        problem = load_problem(problem)
    files = (find_data_files(data, out) if isinstance(data, (str, os.PathLike))
             else tuple(_not_outputs((Path(p) for p in data), out)))
    if not files:
        raise SweepError("no data files given")
    orders = tuple(orders) if orders is not None else tuple(DEFAULT_ORDERS[structure])
    parse_orders(structure, orders)
    if resume and out is None:
        raise SweepError("resume needs the output folder of the last run")
    out_dir = ensure_writable_dir(out) if out is not None else None
    with FolderLock(out_dir) if out_dir is not None else contextlib.nullcontext():
        return _batch(files, problem, out_dir, structure, orders, fit_options, tune_options, executor, seed,
                      resume, progress, t0)


def _batch(files, problem, out_dir, structure, orders, fit_options, tune_options, executor, seed, resume,
           progress, t0) -> BatchResult:
    store = TaskStore(out_dir / "records", resume=resume) if out_dir is not None else None
    from eapopt.identification.options import FitOptions

    fit_options, tune_options = FitOptions.of(fit_options).changed(), dict(tune_options or {})
    check_tune_options(tune_options)
    base = {"problem": problem.to_dict(), "structure": structure, "orders": orders, "fit": fit_options,
            "tune": tune_options, "seed": seed}
    items, tasks, where, sigs = _prepare(files, base, store, problem, structure, orders, seed, fit_options,
                                         tune_options)

    def done(j: int, outcome) -> None:
        i = where[j]
        f = files[i]
        item = outcome.value if outcome.ok else FleetItem(tasks[j].kwargs["name"], str(f), "error", outcome.error,
                                                          structure, orders, time_s=outcome.time_s)
        items[i] = item
        if out_dir is not None and outcome.ok:  # the record last: it marks the file complete
            _write_item(out_dir, item)
            store.save(item.name, sigs[i], item.to_dict())

    outs = run_all(tasks, executor, label="eapopt batch", progress=progress, on_done=done, noun="files",
                   resumable=store is not None)
    res = BatchResult(problem.name, tuple(items), as_executor(executor).describe(), time.perf_counter() - t0,
                      resumed=len(files) - len(tasks) - sum(i.status == "unreadable" for i in items),
                      out=str(out_dir) if out_dir is not None else None, worker_rss_mb=worker_peaks(outs))
    if out_dir is not None:
        atomic_write_text(out_dir / "summary.csv", res.csv())
        atomic_write_text(out_dir / "summary.md", res.markdown())
    return res


def _prepare(files, base, store, problem, structure, orders, seed, fit_options, tune_options):
    """Read every file here: (items so far, tasks, their file indices, signatures)."""
    from eapopt.data.iodata import load_data

    items: list[FleetItem | None] = [None] * len(files)
    tasks, where, sigs = [], [], {}
    for i, (f, name) in enumerate(zip(files, _names(files))):
        try:
            digest = file_digest(f)
            data = load_data(f)
        except (EapoptError, OSError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            items[i] = FleetItem(name, str(f), "unreadable", " ".join(str(why).split()), structure, orders)
            continue
        sigs[i] = signature(base, name, digest)
        rec = store.load(name, sigs[i]) if store is not None else None
        if rec is not None:
            items[i] = FleetItem.from_dict(rec)
            continue
        key = f"batch/{name}"
        tasks.append(Task(key, _fit_and_tune, {"data": data, "name": name, "path": str(f), "problem": problem,
                                               "structure": structure, "orders": orders,
                                               "seed": task_seed(key, seed), "fit_options": fit_options,
                                               "tune_options": tune_options}))
        where.append(i)
    return items, tasks, where, sigs
