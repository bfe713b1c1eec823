"""Absolute levels of a simulated loop: what the tables print beside a design with an operating point.

A design's loop is simulated on deviations (``y - y0 = G (u - u0)``); the plant on the bench sees
``y0 + y`` and ``u0 + usat``.  :func:`absolute_levels` gives, for one segment of a simulation, the
absolute output it starts from, the absolute set-point it goes to (or holds, under a load) and the
lowest and highest absolute drive applied; deviation quantities (overshoot %, settling and rise
times, IAE, effort of ``u - u0``) stay as the metrics give them.  :func:`level_columns` and
:func:`level_cells` are the table columns every command prints them in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from eapopt.data.units import label, suffix, times

__all__ = ["AbsoluteLevels", "absolute_levels", "step_levels", "scenario_levels", "has_operating_point",
           "level_columns", "level_cells", "same_operating_point", "effort_header", "own_limits", "operating_point_line"]


@dataclass(frozen=True)
class AbsoluteLevels:
    """One segment of a closed-loop simulation in absolute units.

    Attributes
    ----------
    start : float
        The absolute output before the segment: ``y0`` plus the deviation the loop rested at
        (``y0`` for a step from rest).
    setpoint : float
        The absolute set-point of the segment, ``y0 + r`` (after a step; held under a load).
    u_low, u_high : float
        The lowest and the highest absolute drive applied in the segment, ``u0 + usat``.
    """

    start: float
    setpoint: float
    u_low: float
    u_high: float


def has_operating_point(offsets: Sequence[float]) -> bool:
    """True when ``offsets`` (``(u0, y0)``) is not the origin: the tables then print absolute levels."""
    return tuple(float(v) for v in offsets) != (0.0, 0.0)


def same_operating_point(a: Sequence[float], b: Sequence[float]) -> bool:
    """True when two operating points ``(u0, y0)`` agree to 1e-9 of their size (a problem file writes them to
    the digits they need, so a design tuned on it carries its model's point to about 1e-13).

    Parameters
    ----------
    a, b : (float, float)
        The two operating points.
    """
    return all(math.isclose(float(x), float(y), rel_tol=1e-9, abs_tol=1e-12) for x, y in zip(a, b))


def absolute_levels(sim, offsets: Sequence[float], k0: int = 0, k_end: int | None = None,
                    before: float | None = None) -> AbsoluteLevels:
    """The absolute levels of samples ``k0 .. k_end - 1`` of a simulation.

    Parameters
    ----------
    sim : SimResult
        The simulation (deviations).
    offsets : (float, float)
        The operating point ``(u0, y0)`` the deviations are about.
    k0 : int
        First sample of the segment (the step or load instant).
    k_end : int, optional
        One past its last sample (default: the end of the record).
    before : float, optional
        The output deviation the loop rested at before ``k0`` (default ``y[k0 - 1]``, 0 at ``k0 = 0``:
        from rest at the operating point).
    """
    u0, y0 = (float(v) for v in offsets)
    r, y, usat = (np.asarray(v, float) for v in (sim.r, sim.y, sim.usat))
    seg = slice(k0, len(r) if k_end is None else k_end)
    if before is None:
        before = float(y[k0 - 1]) if k0 > 0 else 0.0
    return AbsoluteLevels(start=y0 + float(before), setpoint=y0 + float(r[k0]),
                          u_low=u0 + float(np.min(usat[seg])), u_high=u0 + float(np.max(usat[seg])))


def step_levels(sim, steps: Sequence, offsets: Sequence[float]) -> tuple[AbsoluteLevels, ...]:
    """:func:`absolute_levels` of each step (or load step) of an evaluated scenario, each up to the next.

    A step starts from the output before it (``StepMetrics.y0``); a load step from the set-point the
    loop rests on.

    Parameters
    ----------
    sim : SimResult
        The simulation (deviations).
    steps : sequence of StepMetrics or LoadMetrics
        Its steps (``ScenarioResult.steps``).
    offsets : (float, float)
        The operating point ``(u0, y0)``.
    """
    ks = [int(m.k0) for m in steps]
    ends = ks[1:] + [None]
    r = np.asarray(sim.r, float)
    return tuple(absolute_levels(sim, offsets, k, e, before=getattr(m, "y0", r[k])) for m, k, e in zip(steps, ks, ends))


def scenario_levels(sim, steps: Sequence, offsets: Sequence[float]) -> AbsoluteLevels:
    """The absolute levels of a whole scenario: where its first step starts, its final set-point, the
    range of the drive over the whole record.

    Parameters
    ----------
    sim : SimResult
        The simulation (deviations).
    steps : sequence of StepMetrics or LoadMetrics
        Its steps (``ScenarioResult.steps``; empty for a periodic scenario).
    offsets : (float, float)
        The operating point ``(u0, y0)``.
    """
    whole = absolute_levels(sim, offsets, before=float(np.asarray(sim.y, float)[0]))
    levels = step_levels(sim, steps, offsets)
    start = levels[0].start if levels else whole.start
    return AbsoluteLevels(start, float(offsets[1]) + float(np.asarray(sim.r)[-1]), whole.u_low, whole.u_high)


def level_columns(units: Sequence[str], *, start: bool = True) -> tuple[str, ...]:
    """Headers of the absolute columns: ``from``, ``set-point`` (output), ``u low``, ``u high`` (input),
    each marked ``abs`` (``"set-point (degC abs)"``).

    Parameters
    ----------
    units : (str, str)
        The plant's input and output units.
    start : bool
        Include the ``from`` column (a load test holds one set-point: no ``from``).
    """
    u, y = units
    heads = (_abs("from", y),) if start else ()
    return heads + (_abs("set-point", y), _abs("u low", u), _abs("u high", u))


def _abs(text: str, unit: str) -> str:
    """``"text (unit abs)"``: a header of an absolute level."""
    return f"{text} ({unit + ' ' if unit else ''}abs)"


def level_cells(lv: AbsoluteLevels, *, start: bool = True) -> tuple[float, ...]:
    """The cells of :func:`level_columns` for ``lv``.

    Parameters
    ----------
    lv : AbsoluteLevels
        The levels.
    start : bool
        Include the ``from`` cell.
    """
    return ((lv.start,) if start else ()) + (lv.setpoint, lv.u_low, lv.u_high)


def effort_header(units: Sequence[str], absolute: bool) -> str:
    """The effort column's header: of ``u - u0`` when the other drive levels are absolute.

    Parameters
    ----------
    units : (str, str)
        The plant's input and output units.
    absolute : bool
        Whether the table has an operating point.
    """
    return label("effort of u-u0" if absolute else "effort", times(units[0], "s"))


def own_limits(named_sims: Sequence, design) -> tuple[tuple[str, float, float], ...]:
    """``(scenario, lo, hi)`` (absolute) of each simulation that ran within other drive limits than
    ``design``'s (a scenario's own ``u_min``/``u_max``, or ``--saturation``).

    Parameters
    ----------
    named_sims : sequence of (str, SimResult)
        The scenarios' names and simulations.
    design : PID
        The design whose limits the others are compared with.
    """
    out = []
    for name, sim in named_sims:
        if (sim.design.u_min, sim.design.u_max) != (design.u_min, design.u_max):
            lo, hi = sim.design.absolute_limits
            out.append((name, lo, hi))
    return tuple(out)


def operating_point_line(offsets: Sequence[float], limits: Sequence[float], units: Sequence[str],
                         others: Sequence[tuple[str, float, float]] = ()) -> str:
    """One line stating the operating point, the absolute drive limits and how the table reads.

    Parameters
    ----------
    offsets : (float, float)
        ``(u0, y0)``.
    limits : (float, float)
        The absolute drive limits.
    units : (str, str)
        The plant's input and output units.
    others : sequence of (str, float, float)
        Scenarios run within other absolute limits (:func:`own_limits`).
    """
    u, y = units
    (u0, y0), (lo, hi) = offsets, limits
    own = "".join(f", {name!r} within [{a:.6g}, {b:.6g}]{suffix(u)}" for name, a, b in others)
    return (f"operating point: u0 = {u0:.6g}{suffix(u)}, y0 = {y0:.6g}{suffix(y)}, drive [{lo:.6g}, {hi:.6g}]"
            f"{suffix(u)} absolute{own}; columns marked abs are absolute (y0 + y, u0 + usat), the others are "
            "deviations (overshoot, times, errors, effort of u - u0)")
