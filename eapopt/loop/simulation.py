"""Closed-loop simulation of a polynomial plant with a saturated PID: :func:`simulate`.

The loop is ``r -> PID -> clip -> plant -> y``, with an optional input load disturbance
``l`` (added to the applied input at the plant), an additive output disturbance ``d``
(part of the position) and measurement noise ``n`` (seen by the controller only)::

    y[k]  = G(q) (usat[k] + l[k]) + d[k]
    ym[k] = y[k] + n[k]

The loop starts from rest (every state zero) or, ``start="setpoint"``, at rest on the
set-point ``r[0]``: the plant in steady state at ``y = r[0]`` with the input
``u_ss = r[0]/G(1)`` and the controller's integrator holding it (:func:`steady_state`).

The plant is realised in transposed direct form II (the recursion of
``scipy.signal.lfilter``), so its output before this sample's input is known,
``y[k] = y_free[k] + b0*usat[k]``, and the algebraic loop through the direct
feedthrough ``b0`` is solved exactly by :func:`eapopt.loop.pid.pid_step`.  One sample
of the whole loop is :func:`loop_step`; the tuning NLP unrolls the same function
over CasADi symbols.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple, Sequence

import numpy as np

from eapopt._util.double_range import MAX_COEFFICIENT
from eapopt.errors import DesignError, ModelError, SimulationOverflowError
from eapopt.loop.pid import PID, ControllerState, LawCoefficients, NumpyOps, as_pid, law_coefficients, pid_step
from eapopt.models.hysteresis import PIOperator, is_hammerstein
from eapopt.models.polynomial import PolynomialModel, as_model

__all__ = ["SimResult", "PlantRecursion", "plant_recursion", "loop_step", "simulate", "sample_reference",
           "steady_state"]


class PlantRecursion(NamedTuple):
    """Transposed direct form II of G(z) = num/den (descending, equal length, den[0] = 1)."""

    num: tuple[float, ...]
    den: tuple[float, ...]

    @property
    def order(self) -> int:
        return len(self.den) - 1

    @property
    def b0(self) -> float:
        return self.num[0]

    def initial_state(self) -> list:
        return [0.0] * self.order

    def y_free(self, z: Sequence) -> Any:
        """Output before this sample's input acts (0 for a static plant)."""
        return z[0] if self.order else 0.0

    def next_state(self, z: Sequence, u, y) -> list:
        """State after applying ``u`` with plant output ``y`` (disturbance excluded)."""
        n = self.order
        return [
            self.num[i + 1] * u - self.den[i + 1] * y + (z[i + 1] if i + 1 < n else 0.0)
            for i in range(n)
        ]


def plant_recursion(model: PolynomialModel) -> PlantRecursion:
    """The :class:`PlantRecursion` of a model's plant G."""
    num, den = model.tf_num_den()
    d0 = den[0]
    if d0 == 0:
        raise ModelError("plant denominator has a zero leading coefficient (non-causal)")
    return PlantRecursion(tuple(float(v) for v in num / d0), tuple(float(v) for v in den / d0))


def loop_step(
    plant: PlantRecursion,
    co: LawCoefficients,
    ctrl: ControllerState,
    z: Sequence,
    r,
    u_min,
    u_max,
    antiwindup: str,
    noise=0.0,
    disturbance=0.0,
    ops=NumpyOps,
    load=0.0,
):
    """One sample of the closed loop (no computation delay); ``load`` is added to the
    applied input at the plant (its direct feedthrough included).

    Returns
    -------
    (y, ym, u, usat, integ), new_ctrl, new_z
        ``integ`` is the integrator state used in this sample.
    """
    yf_plant = plant.y_free(z) + plant.b0 * load
    u, usat, ym, new_ctrl = pid_step(
        co, ctrl, r, yf_plant + disturbance + noise, plant.b0, u_min, u_max, antiwindup, ops
    )
    y_plant = yf_plant + plant.b0 * usat
    new_z = plant.next_state(z, usat + load, y_plant)
    return (y_plant + disturbance, ym, u, usat, ctrl.integ), new_ctrl, new_z


def steady_state(plant: PlantRecursion, co: LawCoefficients, r0) -> tuple[ControllerState, list, Any]:
    """The loop at rest on the set-point ``r0``: (controller state, plant state, ``u_ss``).

    ``u_ss = r0 / G(1)`` (0 for an integrating plant, ``G(1) = inf``); the plant state is that of the constant input ``u_ss`` and output
    ``r0`` (transposed direct form II: ``z_i = sum_{j > i} (num_j u_ss - den_j r0)``); the
    integrator holds ``u_ss - Kp (b - 1) r0`` (the proportional term of the set-point weight
    ``b`` is part of the law's output), the derivative state is 0 and the last derivative
    error ``(c - 1) r0``.  Works on numbers and CasADi symbols alike (``r0`` and the gains).
    """
    if isinstance(r0, (int, float)) and r0 == 0:
        return ControllerState(0.0, 0.0, 0.0), plant.initial_state(), 0.0
    u_ss = r0 * sum(plant.den) / sum(plant.num)
    n = plant.order
    z = [sum(plant.num[j] * u_ss - plant.den[j] * r0 for j in range(i + 1, n + 1)) for i in range(n)]
    return ControllerState(u_ss - co.kp * (co.b - 1.0) * r0, 0.0 * r0, (co.c - 1.0) * r0), z, u_ss


@dataclass(frozen=True)
class SimResult:
    """A closed-loop simulation: every signal, sample by sample.

    Attributes
    ----------
    t, r : time (s) and reference (output unit)
    y : plant output (output unit), disturbance included
    ym : measurement seen by the controller (y + noise)
    u : controller output before saturation (input unit)
    usat : applied input (input unit)
    e : error r - ym
    integrator : integrator state I[k] used at sample k
    design : the :class:`PID` simulated
    Ts : sampling period (s)
    name : scenario label
    units : (input unit, output unit) of the plant (``""``: not stated)

    delay_samples : computation delay of the loop (samples) the simulation used
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    ym: np.ndarray
    u: np.ndarray
    usat: np.ndarray
    e: np.ndarray
    integrator: np.ndarray
    design: PID
    Ts: float
    name: str = ""
    delay_samples: int = 0
    units: tuple[str, str] = ("", "")

    @property
    def saturated(self) -> bool:
        """True when the drive limit was hit at least once."""
        return bool(np.any(np.abs(self.u - self.usat) > 1e-12 * np.maximum(1.0, np.abs(self.u))))

    def metrics(self, band: float = 0.02):
        """Step metrics of this response (see :mod:`eapopt.loop.metrics`)."""
        from eapopt.loop.metrics import step_metrics

        return step_metrics(self.t, self.r, self.y, usat=self.usat, u=self.u, band=band)

    def to_dict(self, arrays: bool = False) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "Ts": self.Ts, "n": len(self.t),
                             "design": self.design.to_dict(), "saturated": self.saturated,
                             "delay_samples": self.delay_samples, "units": list(self.units)}
        if arrays:
            for k in ("t", "r", "y", "ym", "u", "usat", "e", "integrator"):
                d[k] = getattr(self, k).tolist()
        return d


def sample_reference(reference, Ts: float) -> tuple[np.ndarray, np.ndarray, str]:
    """(t, r, name) from a :class:`eapopt.data.signals.Reference` or a 1-D array."""
    if hasattr(reference, "sample"):
        t, r = reference.sample(Ts)
        t, r, name = np.asarray(t, float), np.asarray(r, float), getattr(reference, "name", "")
    else:
        r = np.asarray(reference, dtype=float).reshape(-1)
        if r.size < 2:
            raise DesignError("a reference needs at least 2 samples")
        t, name = np.arange(r.size) * Ts, "reference"
    _check_signal(r, "the reference")
    return t, r, name


def _check_signal(a: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(a)):
        raise DesignError(f"{what} has NaN/inf values")
    big = float(np.max(np.abs(a))) if a.size else 0.0
    if big > MAX_COEFFICIENT:
        raise DesignError(f"{what} reaches {big:.3g}, beyond {MAX_COEFFICIENT:.0e}: its square overflows a double, "
                          "so the loop cannot be simulated")


def _optional(x, n: int, what: str) -> np.ndarray:
    if x is None:
        return np.zeros(n)
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.full(n, float(a[0]))
    elif a.size != n:
        raise DesignError(f"{what} has {a.size} samples, the reference has {n}")
    _check_signal(a, what)
    return a


def _setpoint_reachable(model: PolynomialModel, r0: float) -> None:
    g = float(model.dc_gain())
    if r0 != 0.0 and (math.isnan(g) or g == 0.0):
        raise DesignError(f"a loop at rest on the set-point {r0:g} needs a non-zero DC gain, got {g:g}")


def check_compatible(model: PolynomialModel, design: PID) -> None:
    """Raise :class:`DesignError` if model and design have different sampling periods."""
    if abs(model.Ts - design.Ts) > 1e-9 * model.Ts:
        raise DesignError(f"Ts mismatch: model {model.Ts:g} s, design {design.Ts:g} s")


def simulate(
    model: PolynomialModel,
    design: PID,
    reference,
    *,
    noise=None,
    disturbance=None,
    load=None,
    start: str = "rest",
    delay_samples: int = 0,
    name: str | None = None,
    compensator: Any = None,
) -> SimResult:
    """Simulate the saturated closed loop from rest.

    Parameters
    ----------
    model : PolynomialModel or control.TransferFunction / StateSpace
        The plant (its G; the noise model is not used).  A SISO python-control system is
        converted (:func:`eapopt.models.polynomial.from_control`); a continuous one is discretised
        with ZOH at the design's Ts (a one-line ``UserWarning`` says so).
    design : PID (or a result with ``.design``)
        Gains, law, drive limits and anti-windup scheme.
    reference : Reference or array_like
        A :class:`eapopt.data.signals.Reference` (sampled at ``design.Ts``) or samples.
    noise : array_like, optional
        Additive measurement noise (output unit), seen by the controller only.
    disturbance : array_like, optional
        Additive output disturbance (output unit), part of the position ``y``.
    load : array_like, optional
        Input load disturbance (input units), added to the applied input at the plant.
    start : {"rest", "setpoint"}
        From rest, or at rest on the set-point ``r[0]`` (:func:`steady_state`; needs a
        non-zero DC gain: an integrating plant rests there with zero input).
    name : str, optional
        The scenario label of the result (default the reference's name).
    delay_samples : int
        Computation delay: ``usat[k]`` reaches the plant at sample ``k + delay``
        (0 is the paper's simulation; a DSP board has at least 1).
    compensator : HysteresisCompensator or PIOperator, optional
        The inverse hysteresis between the PID and the drive (:mod:`eapopt.loop.compensation`):
        ``u`` is then the drive the compensator asks for and ``usat`` the limited drive.  A
        Hammerstein ``model`` (:class:`eapopt.models.hysteresis.HammersteinModel`) passes the drive
        through its operator before ``G``.  Both need ``start="rest"`` and no delay.  Default: the
        design's own ``compensator`` (none for a linear design).

    Returns
    -------
    SimResult

    Raises
    ------
    DesignError
        Ts mismatch, bad signal lengths, input signals beyond 1e150, or an ill-posed algebraic loop
        (``1 + (Kp + 2Kd/(2Tf+Ts)) b0 <= 0``).
    SimulationOverflowError
        The loop diverges partway: a signal becomes inf or nan, or exceeds 1e150 in magnitude
        (an unstable loop over a long horizon, huge gains); it carries the first such sample and
        the whole response (:class:`eapopt.errors.SimulationOverflowError`).
    """
    # ~90 lines with its numpydoc: checks, then one loop per timing (no delay / delayed input).
    design = as_pid(design)
    if start not in ("rest", "setpoint"):
        raise DesignError(f"start must be 'rest' or 'setpoint', got {start!r}")
    model = as_model(model, design.Ts)
    check_compatible(model, design)
    if compensator is None:
        compensator = design.compensator
    if compensator is not None or is_hammerstein(model):
        with np.errstate(over="ignore", invalid="ignore"):
            return _simulate_hysteretic(model, design, reference, compensator, noise, disturbance, load, start,
                                        delay_samples, name)
    if int(delay_samples) != delay_samples or delay_samples < 0:
        raise DesignError(f"delay_samples must be a non-negative integer, got {delay_samples!r}")
    delay_samples = int(delay_samples)
    t, r, ref_name = sample_reference(reference, design.Ts)
    n = r.size
    nz = _optional(noise, n, "noise")
    dist = _optional(disturbance, n, "disturbance")
    ld = _optional(load, n, "load")
    plant = plant_recursion(model)
    co = law_coefficients(design)
    b0_loop = plant.b0 if delay_samples == 0 else 0.0
    if 1.0 + (co.kp + co.beta) * b0_loop <= 0:
        raise DesignError(
            "the algebraic loop through the plant's direct feedthrough is ill-posed: "
            f"1 + (Kp + 2Kd/(2Tf+Ts))*b0 = {1.0 + (co.kp + co.beta) * b0_loop:.3g} <= 0"
        )
    out = np.zeros((6, n))
    ctrl, z, u0 = ControllerState(0.0, 0.0, 0.0), plant.initial_state(), 0.0
    if start == "setpoint":
        _setpoint_reachable(model, float(r[0]))
        ctrl, z, u0 = steady_state(plant, co, float(r[0]))
    lo, hi, aw = design.u_min, design.u_max, design.antiwindup
    r_l, n_l, d_l, l_l = r.tolist(), nz.tolist(), dist.tolist(), ld.tolist()
    if delay_samples == 0:
        for k in range(n):
            (y, ym, u, usat, integ), ctrl, z = loop_step(
                plant, co, ctrl, z, r_l[k], lo, hi, aw, n_l[k], d_l[k], load=l_l[k]
            )
            out[:, k] = (y, ym, u, usat, integ, r_l[k] - ym)
    else:
        queue = [u0] * delay_samples  # inputs computed but not yet applied
        for k in range(n):
            u_applied = queue[0] + l_l[k]
            y_plant = plant.y_free(z) + plant.b0 * u_applied
            ym_k = y_plant + d_l[k] + n_l[k]
            integ = ctrl.integ
            u, usat, ym, ctrl = pid_step(co, ctrl, r_l[k], ym_k, 0.0, lo, hi, aw)
            z = plant.next_state(z, u_applied, y_plant)
            queue = queue[1:] + [usat]
            out[:, k] = (y_plant + d_l[k], ym, u, usat, integ, r_l[k] - ym)
    return _bounded_result(t, r, out, design, name if name is not None else ref_name, delay_samples, model.units)


#: The signals of a simulation, in the order of its output rows.
_SIGNALS = ("y", "ym", "u", "usat", "integrator", "e")


def _bounded_result(t: np.ndarray, r: np.ndarray, out: np.ndarray, design: PID, name: str, delay_samples: int,
                    units: tuple[str, str]) -> SimResult:
    """The :class:`SimResult` of the rows ``out``, or :class:`SimulationOverflowError` at the first
    sample where a signal is not finite or beyond :data:`MAX_COEFFICIENT` in magnitude."""
    for row in out:
        row.setflags(write=False)
    t.setflags(write=False)
    r.setflags(write=False)
    res = SimResult(t=t, r=r, y=out[0], ym=out[1], u=out[2], usat=out[3], integrator=out[4], e=out[5],
                    design=design, Ts=design.Ts, name=name, delay_samples=delay_samples, units=units)
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(out) <= MAX_COEFFICIENT)
    if not bad.any():
        return res
    k = int(np.flatnonzero(bad.any(axis=0))[0])
    sig = _SIGNALS[int(np.flatnonzero(bad[:, k])[0])]
    v = float(out[_SIGNALS.index(sig), k])
    raise SimulationOverflowError(
        f"the closed loop diverges: {sig} = {v:.3g} at t = {float(t[k]):.4g} s (sample {k} of {t.size}) is beyond "
        f"what a double carries through the loop (|{sig}| > {MAX_COEFFICIENT:.0e})",
        signal=sig, sample=k, t_s=float(t[k]), result=res)


def _simulate_hysteretic(model, design: PID, reference, compensator, noise, disturbance, load, start: str,
                         delay_samples: int, name) -> SimResult:
    """:func:`simulate` with a hysteresis compensator and/or a Hammerstein plant (one sample: the PID law
    with the compensator's moving limits, the inverse, the drive limits, the plant's hysteresis, G)."""
    from eapopt.loop.compensation import HysteresisCompensator

    if start != "rest" or delay_samples != 0:
        raise DesignError("a loop with hysteresis (a compensator or a Hammerstein plant) is simulated from rest "
                          "without a computation delay")
    comp = HysteresisCompensator(compensator) if isinstance(compensator, PIOperator) else compensator
    if comp is not None and not isinstance(comp, HysteresisCompensator):
        raise DesignError(f"compensator must be a HysteresisCompensator or a PIOperator, got {type(comp).__name__}")
    act = model.operator if is_hammerstein(model) else None
    lin = model.linear if is_hammerstein(model) else model
    t, r, ref_name = sample_reference(reference, design.Ts)
    n = r.size
    nz, dist, ld = _optional(noise, n, "noise"), _optional(disturbance, n, "disturbance"), _optional(load, n, "load")
    plant = plant_recursion(lin)
    co = law_coefficients(design)
    exact = act is None if comp is None else act == comp.operator and not np.any(ld)
    b0 = plant.b0 if exact else 0.0
    if plant.b0 != 0.0 and not exact:
        raise DesignError("the plant has direct feedthrough (b0 != 0) and hysteresis the compensator does not cancel "
                          "exactly: the algebraic loop is not linear in the drive; fit the model with nk >= 1")
    if 1.0 + (co.kp + co.beta) * b0 <= 0:
        raise DesignError("the algebraic loop through the plant's direct feedthrough is ill-posed: "
                          f"1 + (Kp + 2Kd/(2Tf+Ts))*b0 = {1.0 + (co.kp + co.beta) * b0:.3g} <= 0")
    out = np.zeros((6, n))
    ctrl, z = ControllerState(0.0, 0.0, 0.0), plant.initial_state()
    cs = comp.initial_state() if comp is not None else None
    za = np.zeros(act.n_plays) if act is not None else None
    lo, hi, aw = design.u_min, design.u_max, design.antiwindup
    for k in range(n):
        yf = plant.y_free(z)
        v_lo, v_hi = comp.limits(cs, lo, hi) if comp is not None else (lo, hi)
        v, v_sat, ym, new_ctrl = pid_step(co, ctrl, r[k], yf + dist[k] + nz[k], b0, v_lo, v_hi, aw)
        if comp is not None:
            u = comp.request(cs, v)
            usat, cs = comp.drive(cs, v_sat, lo, hi)
        else:
            u, usat = v, v_sat
        g = usat + ld[k]
        if act is not None:
            za, g = act.step(za, g)
        y_plant = yf + plant.b0 * g
        z = plant.next_state(z, g, y_plant)
        out[:, k] = (y_plant + dist[k], ym, u, usat, ctrl.integ, r[k] - ym)
        ctrl = new_ctrl
    return _bounded_result(t, r, out, design, name if name is not None else ref_name, 0, lin.units)
