"""Controller structures as nested decision spaces: PI inside PID inside PIDF.

A structure is a restriction of the problem's bounds (:func:`structure_bounds`):

* ``pi``: ``Kd = 0`` (the derivative filter is then irrelevant and stays fixed);
* ``pid``: ``Kd`` within its bounds, the filter ``Tf`` fixed at the controller's value
  (``Tf = 0``: eq. (4), derivative pole at z = -1);
* ``pidf``: ``Kd`` and ``Tf`` within their bounds: the problem's range for ``Tf``, or, when
  the problem states no filter at all, the range derived from the plant
  (:func:`eapopt.problem.bounds.derived_filter_range`: ``[0, max(10 Ts, 1 / (2 pi f_x))]``).
  A problem that states the filter (``Tf = [0, 0]``, or ``derivative_filter_s`` fixed) has no
  PIDF structure.

Each contains the previous one (``Kd = 0`` is inside every ``Kd`` range that starts at 0;
the controller's ``Tf`` is inside the ``Tf`` range), which is what lets
:func:`eapopt.tuning.tune` start each structure from the smaller one's optimum, so that a
larger structure never ends worse.  :func:`fitting_structures` lists the structures a
problem's bounds and constraints admit (``--structure auto``).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from eapopt.errors import InfeasibleError, TuningError
from eapopt.problem.problem_file import CONTROLLER_STRUCTURES

__all__ = ["STRUCTURES", "STRUCTURE_CHOICES", "FIXED_TF_STRUCTURES", "structure_bounds", "fitting_structures"]

#: Controller structures, smallest first: PI (Kd = 0), PID (Kd tuned, the filter Tf fixed at
#: the controller's; Tf = 0 is eq. (4)), PIDF (Kd and Tf tuned).  Each contains the previous.
STRUCTURES = CONTROLLER_STRUCTURES  # one list with the problem files' ([tuning] structure)

#: The structures whose derivative filter Tf is fixed at the controller's (only PIDF tunes it).
FIXED_TF_STRUCTURES = ("pi", "pid")

#: What ``tune(structure=...)`` and ``eapopt tune --structure`` accept.
STRUCTURE_CHOICES = STRUCTURES + ("auto",)


def _fixed_tf(b: Mapping[str, tuple[float, float]], tf_controller: float) -> tuple[float, float]:
    v = float(np.clip(tf_controller, *b["Tf"]))
    return (v, v)


def _dm_forces_kd_zero(b, cons: Mapping[str, Any], tf_fixed: tuple[float, float]) -> bool:
    return bool(cons.get("delay_margin_samples")) and tf_fixed == (0.0, 0.0) and b["Kd"][1] > 0


def nyquist_gain(plant) -> float:
    """``P(-1)``, the plant's gain at the Nyquist frequency (real; the delay's sign included)."""
    num, den = plant.tf_num_den()
    return float(np.polyval(num, -1.0) / np.polyval(den, -1.0))


def eq4_derivative_unstable(plants) -> str:
    """Why eq. (4)'s unfiltered derivative destabilises every plant of the set (a reason) or "".

    With ``Tf = 0`` the controller's denominator is ``(z - 1)(z + 1)``, so the closed-loop
    polynomial ``chi = D_C D_P + N_C N_P`` has ``chi(-1) = N_C(-1) N_P(-1) = 4 beta N_P(-1)``
    (``beta = 2 Kd / Ts``).  A Schur-stable real polynomial of degree n with a positive
    leading coefficient has ``(-1)^n chi(-1) > 0`` (a necessary condition); for a stable
    plant ``(-1)^m D_P(-1) > 0`` (m its order), so the condition reads ``beta P(-1) > 0``:
    with ``P(-1) <= 0`` no ``Kd > 0`` is stable (the loop's root near z = -1 lies on or
    outside the unit circle).  Proven for each plant whose own poles are inside the circle.
    """
    for p in plants:
        if not p.is_stable():
            continue
        g = nyquist_gain(p)
        if g <= 0:
            return (f"P(-1) = {g:.4g} <= 0 on {p.name or 'the plant'}, so eq. (4)'s derivative (pole at z = -1) "
                    "makes every Kd > 0 unstable (a necessary condition of stability, (-1)^n chi(-1) > 0, fails)")
    return ""


def structure_bounds(structure: str, b: Mapping[str, tuple[float, float]], tf_controller: float,
                     cons: Mapping[str, Any], plants=(), tf_range: tuple[float, float] | None = None
                     ) -> dict[str, tuple[float, float]]:
    """The bounds of ``structure`` inside the problem's bounds ``b``.

    Parameters
    ----------
    structure : str
        One of :data:`STRUCTURES`.
    b : dict name -> (lo, hi)
        The problem's bounds of every variable.
    tf_controller : float
        The controller's own filter ``Tf`` (s): what PI and PID keep.
    cons : dict
        The problem's constraints (a delay margin rules out eq. (4)'s derivative).
    plants : sequence of PolynomialModel
        The plants (the sign of ``P(-1)`` rules out eq. (4)'s derivative).
    tf_range : (float, float), optional
        The derived range of ``Tf`` PIDF tunes when ``b`` fixes ``Tf`` only because the problem
        states no filter (:attr:`eapopt.problem.problem_file.Problem.filter_range`); None: the
        problem states the filter, and PIDF needs ``b["Tf"]`` to be a range.

    Raises
    ------
    TuningError
        An unknown structure, or bounds that contradict it (``pi`` with ``Kd`` fixed above
        0, ``pid``/``pidf`` with ``Kd`` fixed at 0, ``pidf`` with a fixed ``Tf``).
    InfeasibleError
        ``pid`` with eq. (4)'s unfiltered derivative and a delay margin, or a plant with
        ``P(-1) <= 0`` (:func:`eq4_derivative_unstable`): proven, the derivative's pole at
        z = -1 makes every ``Kd > 0`` unstable (with one sample of delay, or at all).
    """
    if structure not in STRUCTURES:
        raise TuningError(f"unknown controller structure {structure!r}; use one of {', '.join(STRUCTURE_CHOICES)}")
    out = dict(b)
    if structure in FIXED_TF_STRUCTURES:
        out["Tf"] = _fixed_tf(b, tf_controller)
    kd_lo, kd_hi = b["Kd"]
    if structure == "pi":
        if kd_lo > 0:
            raise TuningError(f"contradictory bounds: the PI structure has Kd = 0, but the bounds fix Kd >= {kd_lo:g}")
        out["Kd"] = (0.0, 0.0)
        return out
    if kd_hi <= 0:
        raise TuningError(f"contradictory bounds: the {structure.upper()} structure tunes Kd, but the bounds fix "
                          "Kd = 0 (that is the PI structure)")
    if structure == "pid":
        if _dm_forces_kd_zero(b, cons, out["Tf"]):
            raise InfeasibleError(
                f"a delay margin of {cons['delay_margin_samples']} sample(s) rules out the PID structure with "
                "eq. (4)'s unfiltered derivative: its pole at z = -1 makes every Kd > 0 unstable with one sample "
                "of delay (proven); use the PI structure, or PIDF with a range for Tf")
        why = eq4_derivative_unstable(plants) if out["Tf"] == (0.0, 0.0) else ""
        if why:
            raise InfeasibleError(f"the PID structure with eq. (4)'s unfiltered derivative cannot be stable here: "
                                  f"{why} (proven); use the PI structure, or PIDF with a range for Tf")
        return out
    if b["Tf"][0] == b["Tf"][1]:
        if tf_range is not None and tf_range[1] > tf_range[0]:
            out["Tf"] = (float(tf_range[0]), float(tf_range[1]))
            return out
        raise TuningError(f"the PIDF structure tunes the derivative filter Tf, but the problem fixes Tf = "
                          f"{b['Tf'][0]:g} s (a stated filter: [bounds] Tf or [controller] derivative_filter_s): "
                          "give it a range ([bounds] Tf = [lo, hi] or --bound Tf=LO,HI), or leave both out "
                          "for the range derived from the plant")
    return out


def fitting_structures(b: Mapping[str, tuple[float, float]], tf_controller: float,
                       cons: Mapping[str, Any], plants=(), tf_range: tuple[float, float] | None = None
                       ) -> tuple[str, ...]:
    """The structures of :data:`STRUCTURES` that the bounds, constraints and plants admit,
    smallest first (what ``structure="auto"`` tunes); the parameters are
    :func:`structure_bounds`'."""
    out = []
    for s in STRUCTURES:
        try:
            structure_bounds(s, b, tf_controller, cons, plants, tf_range)
        except TuningError:  # InfeasibleError included: the structure does not fit
            continue
        out.append(s)
    return tuple(out)
