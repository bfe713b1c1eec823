"""The checks of a problem file's tables (:mod:`eapopt.problem.problem_file`): a type checker whose
messages name the file, table and key, and the ``[[scenarios]]`` tables (step,
back-and-forth, file, load, sine, triangle) read into :class:`eapopt.loop.scenarios.Scenario`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from eapopt.data.signals import Reference, SignalError, back_and_forth, sine, step, triangle
from eapopt.errors import DataError, ProblemError, ResourceError
from eapopt.loop.scenarios import SCENARIO_KINDS, Scenario

if TYPE_CHECKING:  # pragma: no cover
    from eapopt.problem.problem_file import ControllerSpec

__all__ = ["Checker", "scenario_table"]


class Checker:
    """Type checks with messages that name the file, table and key."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, msg: str):
        raise ProblemError(f"{self.where}: {msg}")

    def table(self, d: Any, table: str) -> Mapping[str, Any]:
        if not isinstance(d, Mapping):
            self.fail(f"{table} must be a table, got {type(d).__name__}")
        return d

    def keys(self, d: Mapping[str, Any], table: str, allowed, required=()) -> None:
        for k in d:
            if k not in allowed:
                self.fail(f"unknown key {k!r} in {table} (allowed: {', '.join(allowed)})")
        for k in required:
            if k not in d:
                self.fail(f"missing required key {k!r} in {table}")

    def number(self, d, key: str, table: str, default: Any = ..., *, positive=False, nonneg=False):
        if key not in d:
            if default is ...:
                self.fail(f"missing required key {key!r} in {table}")
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"{table} {key} must be a number, got {type(v).__name__} {v!r}")
        v = float(v)
        if math.isnan(v):
            self.fail(f"{table} {key} is NaN")
        if positive and not (v > 0 and math.isfinite(v)):
            self.fail(f"{table} {key} must be positive, got {v:g}")
        if nonneg and not v >= 0:
            self.fail(f"{table} {key} must be non-negative, got {v:g}")
        return v

    def integer(self, d, key: str, table: str, default: Any = ..., *, minimum: int = 0):
        if key not in d:
            if default is ...:
                self.fail(f"missing required key {key!r} in {table}")
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(f"{table} {key} must be an integer, got {type(v).__name__} {v!r}")
        if v < minimum:
            self.fail(f"{table} {key} must be >= {minimum}, got {v}")
        return int(v)

    def string(self, d, key: str, table: str, default: Any = ..., choices=None):
        if key not in d:
            if default is ...:
                self.fail(f"missing required key {key!r} in {table}")
            return default
        v = d[key]
        if not isinstance(v, str):
            self.fail(f"{table} {key} must be a string, got {type(v).__name__} {v!r}")
        if choices is not None and v not in choices:
            self.fail(f"unknown {key} {v!r} in {table}; use one of {', '.join(choices)}")
        return v

    def limits(self, lo: float, hi: float, table: str) -> None:
        if not lo < hi:
            self.fail(f"{table} u_min ({lo:g}) must be below u_max ({hi:g})")



_SCEN_COMMON = ("name", "kind", "u_min", "u_max")
_SCEN_KIND = {
    "step": ("size", "size_mm", "setpoint", "duration_s", "t_step_s"),
    "back-and-forth": ("amplitude", "amplitude_mm", "period_s", "t_first_s", "n_steps", "duration_s"),
    "file": ("path",),
    "load": ("load", "t_load_s", "setpoint", "duration_s"),
    "sine": ("amplitude", "frequency_hz", "duration_s", "offset"),
    "triangle": ("amplitude", "frequency_hz", "duration_s", "offset"),
}
#: Unit-neutral scenario keys and the names older files used for them (read, never written).
_FORMER = {"size": "size_mm", "amplitude": "amplitude_mm"}


def _neutral(c: Checker, d, key: str, t: str, **kw):
    """``d[key]`` or its former name (``size_mm`` for ``size``); giving both is an error."""
    old = _FORMER[key]
    if key in d and old in d:
        c.fail(f"{t} gives {key} twice ({old} is its former name): keep {key}")
    if old in d:
        return c.number(d, old, t, **kw)
    return c.number(d, key, t, **kw)



def _file_reference(c: Checker, path: Path, Ts: float, name: str, table: str, y0: float = 0.0) -> Reference:
    """The reference of a ``kind = "file"`` scenario (``r`` absolute in the file; its deviation from ``y0``)."""
    from eapopt.data.iodata import _load_csv

    if not path.is_file():
        c.fail(f"{table} path: no such file {str(path)!r}")
    try:
        cols = _load_csv(path, ("t", "r"))
    except DataError as exc:
        c.fail(f"{table} path: {exc}")
    import numpy as np

    t, r = cols["t"], cols["r"]
    if t.size < 2:
        c.fail(f"{table} path {path}: needs at least 2 samples")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
        c.fail(f"{table} path {path}: NaN/inf values")
    dt = np.diff(t)
    if np.any(dt <= 0):
        c.fail(f"{table} path {path}: time is not increasing at row {int(np.flatnonzero(dt <= 0)[0]) + 2}")
    if np.max(np.abs(dt - Ts)) > 1e-6 * Ts + 1e-12:
        k = int(np.argmax(np.abs(dt - Ts)))
        c.fail(f"{table} path {path}: time step {dt[k]:g} s at row {k + 2} differs from [controller] Ts = {Ts:g} s")
    if abs(t[0]) > 1e-9:
        c.fail(f"{table} path {path}: time must start at 0, starts at {t[0]:g}")
    return Reference.from_array(r - y0 if y0 else r, Ts, name)


def scenario_table(c: Checker, i: int, d: Any, ctrl: "ControllerSpec", base: Path | None) -> Scenario:
    d = c.table(d, f"[[scenarios]] #{i + 1}")
    label = d.get("name") if isinstance(d.get("name"), str) else f"#{i + 1}"
    t = f"[[scenarios]] {label!r}"
    name = c.string(d, "name", t)
    if not name.strip():
        c.fail(f"{t} name is empty")
    kind = c.string(d, "kind", t)
    if kind not in SCENARIO_KINDS:
        c.fail(f"unknown scenario kind {kind!r} in {t}; use one of {', '.join(SCENARIO_KINDS)}")
    c.keys(d, t, _SCEN_COMMON + _SCEN_KIND[kind])
    u0, y0 = ctrl.offsets
    lo = c.number(d, "u_min", t) - u0 if "u_min" in d else ctrl.u_min  # the file's limits are absolute
    hi = c.number(d, "u_max", t) - u0 if "u_max" in d else ctrl.u_max
    c.limits(lo + u0, hi + u0, t)
    spec: dict[str, Any] = {}
    load = None
    try:
        if kind == "step":
            size = _step_size(c, d, t, y0)
            dur = c.number(d, "duration_s", t, positive=True)
            ts = c.number(d, "t_step_s", t, 0.0, nonneg=True)
            if ts >= dur:
                c.fail(f"{t} t_step_s ({ts:g}) must be before the end (duration_s = {dur:g})")
            ref = step(size, duration=dur, t_step=ts, name=name)
            spec = {"size": size, "duration_s": dur, "t_step_s": ts}
        elif kind == "back-and-forth":
            amp = _neutral(c, d, "amplitude", t, positive=True)
            per = c.number(d, "period_s", t, positive=True)
            t1 = c.number(d, "t_first_s", t, 0.0, nonneg=True)
            ns = c.integer(d, "n_steps", t, minimum=1)
            dur = c.number(d, "duration_s", t, None, positive=True)
            if dur is not None and t1 + (ns - 1) * per >= dur:
                c.fail(f"{t} the last of {ns} steps ({t1 + (ns - 1) * per:g} s) is not before duration_s = {dur:g}")
            ref = back_and_forth(amp, per, t1, ns, dur, name=name)
            spec = {"amplitude": amp, "period_s": per, "t_first_s": t1, "n_steps": ns,
                    "duration_s": ref.duration}
        elif kind == "load":
            ref, load, spec = _load_scenario(c, d, t, name, y0)
        elif kind in ("sine", "triangle"):
            ref, spec = _periodic_scenario(c, d, t, name, kind, ctrl.Ts)
        else:
            rel = Path(c.string(d, "path", t))
            p = rel if rel.is_absolute() or base is None else base / rel
            ref = _file_reference(c, p, ctrl.Ts, name, t, y0)
            spec = {"path": p}
    except SignalError as exc:
        c.fail(f"{t}: {exc}")
        raise  # unreachable
    try:
        n = ref.n_samples(ctrl.Ts)
    except ResourceError as exc:  # a horizon too long to simulate: refused with the file's name
        c.fail(f"{t}: {exc}")
    if n < 2:
        c.fail(f"{t} lasts less than 2 samples")
    return Scenario(name=name, reference=ref, u_min=lo, u_max=hi, kind=kind, spec=tuple(spec.items()),
                    load=load)


def _step_size(c: Checker, d, t: str, y0: float) -> float:
    """A step's size: ``size``, or ``setpoint`` (absolute) less the operating point's output ``y0``."""
    if "setpoint" in d:
        if "size" in d or "size_mm" in d:
            c.fail(f"{t} gives both size and setpoint: keep one (setpoint is the absolute level after the step)")
        level = c.number(d, "setpoint", t)
        if not math.isfinite(level):
            c.fail(f"{t} setpoint must be finite, got {level:g}")
        size = level - y0
        if size == 0:
            c.fail(f"{t} setpoint {level:g} is the operating point's output: no step")
        return size
    size = _neutral(c, d, "size", t)
    if size == 0:
        c.fail(f"{t} size must be non-zero")
    return size


def _periodic_scenario(c: Checker, d, t: str, name: str, kind: str, Ts: float):
    """(reference, spec) of a ``kind = "sine"`` or ``"triangle"`` scenario."""
    amp = c.number(d, "amplitude", t, positive=True)
    f = c.number(d, "frequency_hz", t, positive=True)
    dur = c.number(d, "duration_s", t, positive=True)
    off = c.number(d, "offset", t, 0.0)
    if not math.isfinite(off):
        c.fail(f"{t} offset must be finite, got {off:g}")
    if f >= 0.5 / Ts:
        c.fail(f"{t} frequency_hz = {f:g} is not below the Nyquist frequency of [controller] Ts "
               f"({0.5 / Ts:g} Hz)")
    if dur <= 1.0 / f:
        c.fail(f"{t} duration_s = {dur:g} must be longer than one period (1/frequency_hz = {1.0 / f:g} s): "
               "the tracking rms is measured after the first period")
    ref = (sine if kind == "sine" else triangle)(amp, f, dur, off, name=name)
    return ref, {"amplitude": amp, "frequency_hz": f, "duration_s": dur, "offset": off}


def _load_scenario(c: Checker, d, t: str, name: str, y0: float = 0.0):
    """(set-point reference, load reference, spec) of a ``kind = "load"`` scenario (set-point absolute, its
    deviation from ``y0`` in the reference)."""
    size = c.number(d, "load", t)
    if size == 0 or not math.isfinite(size):
        c.fail(f"{t} load must be a finite non-zero number (input units), got {size:g}")
    dur = c.number(d, "duration_s", t, positive=True)
    tl = c.number(d, "t_load_s", t, 0.0, nonneg=True)
    if tl >= dur:
        c.fail(f"{t} t_load_s ({tl:g}) must be before the end (duration_s = {dur:g})")
    r0 = c.number(d, "setpoint", t, y0)
    if not math.isfinite(r0):
        c.fail(f"{t} setpoint must be finite, got {r0:g}")
    spec = {"load": size, "t_load_s": tl, "setpoint": r0, "duration_s": dur}
    return (step(r0 - y0, duration=dur, name=name), step(size, duration=dur, t_step=tl, name=f"{name} load"),
            spec)


