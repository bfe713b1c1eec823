"""The virtual test rig: a plant model behind a measurement chain.

::

    controller --D/A--> drive (limited to [u_min, u_max]) --> plant --> sensor
       ^                                                                 |
       +-------------------------- A/D <---- sensor_V_per_mm <-----------+

* **D/A converter** (``dac_bits`` over ``dac_range_V``; None: ideal).  The command is
  rounded to the nearest code, and the codes are limited to those inside the drive limit
  ``[u_min, u_max]``, so the applied input is always a D/A level and never exceeds the limit.
* **Plant**: ``model.simulate`` (its G, from rest; the noise model is not used).
* **Sensor**: white Gaussian noise of standard deviation ``sensor_std_mm`` added to the
  position, then rounded to its resolution ``sensor_resolution_mm``, then converted at
  ``sensor_V_per_mm``.
* **A/D converter** (``adc_bits`` over ``adc_range_V``; None: ideal): rounded to the nearest
  code and clipped to the range; the recorded value is the code times the LSB, converted
  back to output units.  When the resolution is not a whole number of A/D LSBs, each
  recorded value is the A/D level *nearest* to a multiple of the resolution.

The plant and the drive limits have no defaults (they are the caller's actuator); the sensor
and the converters default to ideal (no noise, no quantisation).  The paper's rig (+-7 V,
16-bit converters over +-10 V, a 10 um / 5 um laser sensor at 1 V/mm, eq. (3)) is
:func:`eapopt.study.paper_rig`.

**Closed loop.**  With a direct feedthrough (``b0 != 0``) the loop is algebraic, and
:func:`eapopt.loop.simulation.simulate` solves it exactly each sample.  A quantiser inside an
algebraic loop has no exact solution (the fixed point may not exist), so
:meth:`Rig.run_closed_loop` feeds the controller the position plus the Gaussian sensor noise
only, and applies the resolution and A/D quantisation to the *recorded* measurement; the D/A
quantisation is not applied in closed loop either (the drive limit is: the design's limits
are intersected with the rig's).  See ``docs/rig.md``.
"""

from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass
from typing import Any

import numpy as np

from eapopt._util.double_range import MAX_COEFFICIENT
from eapopt.data.iodata import IOData
from eapopt.errors import EapoptError
from eapopt.models.polynomial import PolynomialModel

__all__ = ["Rig", "RigTrace", "ClosedLoopRun", "RigError", "quantise"]


class RigError(EapoptError):
    """A rig configuration or experiment that cannot be run."""


def quantise(x, step: float) -> np.ndarray:
    """Round ``x`` to the nearest multiple of ``step`` (ties to even)."""
    return np.round(np.asarray(x, dtype=float) / step) * step


def _check_pos(v, what: str) -> float:
    if isinstance(v, bool):
        raise RigError(f"rig {what} must be a number, got {v!r}")
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise RigError(f"rig {what} must be a number, got {v!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise RigError(f"rig {what} must be positive and finite, got {v!r}")
    return v


def _check_bits(v, what: str):
    if v is None:
        return None
    if isinstance(v, bool) or int(v) != v or not 1 <= int(v) <= 32:
        raise RigError(f"rig {what} must be an integer in 1..32 or None, got {v!r}")
    return int(v)


@dataclass(frozen=True)
class RigTrace:
    """Every signal of one open-loop run (arrays are read-only).

    Attributes
    ----------
    t : time (s)
    u_command : the input asked for (input unit, V for a D/A converter)
    u_applied : after D/A quantisation and the drive limit
    y_true : plant output (output unit)
    y_sensor : output + sensor noise, before any quantisation (output unit)
    y_measured : after the sensor resolution and the A/D converter (output unit)
    seed : the seed of the noise
    dac_lsb_V : one D/A step of the rig that ran it (V; 0 for an ideal converter)
    """

    t: np.ndarray
    u_command: np.ndarray
    u_applied: np.ndarray
    y_true: np.ndarray
    y_sensor: np.ndarray
    y_measured: np.ndarray
    seed: int | None
    name: str = ""
    dac_lsb_V: float = 0.0
    units: tuple[str, str] = ("", "")

    @property
    def saturated(self) -> np.ndarray:
        """Samples at which the drive limit cut the command (more than D/A rounding; boolean array)."""
        return np.abs(self.u_command - self.u_applied) > 0.6 * self.dac_lsb_V

    def to_iodata(self) -> IOData:
        """The record an experimenter would keep: t, u as applied, y as measured."""
        return IOData(t=self.t, u=self.u_applied, y=self.y_measured, name=self.name, units=("s", *self.units))


@dataclass(frozen=True)
class ClosedLoopRun:
    """A closed-loop run on the rig.

    Attributes
    ----------
    sim : SimResult
        The exact closed loop (``sim.ym`` = position + Gaussian sensor noise, what the
        controller saw).
    y_measured : numpy.ndarray
        ``sim.ym`` after the sensor resolution and the A/D converter (what is recorded).
    seed : int or None
    """

    sim: Any
    y_measured: np.ndarray
    seed: int | None

    @property
    def t(self) -> np.ndarray:
        return self.sim.t

    def to_iodata(self) -> IOData:
        """t, u (applied, ``usat``) and y (recorded measurement)."""
        return IOData(t=self.sim.t, u=self.sim.usat, y=self.y_measured, name=self.sim.name,
                      units=("s", *self.sim.units))

    def columns(self) -> dict[str, np.ndarray]:
        """Named columns for a CSV: t, r, u (applied), y (recorded), and the rest."""
        s = self.sim
        return {
            "t": s.t, "r": s.r, "u": s.usat, "y": self.y_measured, "y_true": s.y,
            "ym": s.ym, "u_cmd": s.u, "e": s.e, "integrator": s.integrator,
        }


@dataclass(frozen=True)
class Rig:
    """The virtual test rig (see the module docstring for the chain).

    :func:`eapopt.study.paper_rig` builds the paper's rig.

    Parameters
    ----------
    model : PolynomialModel
        The plant.
    u_min, u_max : float
        Drive limit (V), keyword-only and required: the actuator's, not a default.
    seed : int or None
        Seed of the sensor noise (``numpy.random.default_rng``); None for fresh noise.
    sensor_std_mm : float
        Sensor noise standard deviation (output units); 0 (the default) switches the noise off.
    sensor_resolution_mm : float or None
        Sensor resolution (output units); None (the default) for none.
    sensor_V_per_mm : float
        Sensor conversion factor (V per output unit), default 1.
    adc_bits, dac_bits : int or None
        Converter resolutions; None (the default) for an ideal converter.
    adc_range_V, dac_range_V : (float, float)
        Converter ranges (V), (-10, 10) unless given; used only with ``*_bits``.
    """

    model: PolynomialModel
    _: KW_ONLY
    u_min: float
    u_max: float
    seed: int | None = 0
    sensor_std_mm: float = 0.0
    sensor_resolution_mm: float | None = None
    sensor_V_per_mm: float = 1.0
    adc_bits: int | None = None
    adc_range_V: tuple[float, float] = (-10.0, 10.0)
    dac_bits: int | None = None
    dac_range_V: tuple[float, float] = (-10.0, 10.0)

    def __post_init__(self) -> None:
        if not isinstance(self.model, PolynomialModel):
            raise RigError(f"rig model must be a PolynomialModel, got {type(self.model).__name__}")
        if self.seed is not None and (isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0):
            raise RigError(f"rig seed must be a non-negative integer or None, got {self.seed!r}")
        std = float(self.sensor_std_mm)
        if not (math.isfinite(std) and std >= 0):
            raise RigError(f"rig sensor_std_mm must be >= 0, got {self.sensor_std_mm!r}")
        object.__setattr__(self, "sensor_std_mm", std)
        if self.sensor_resolution_mm is not None:
            object.__setattr__(self, "sensor_resolution_mm", _check_pos(self.sensor_resolution_mm, "sensor_resolution_mm"))
        object.__setattr__(self, "sensor_V_per_mm", _check_pos(self.sensor_V_per_mm, "sensor_V_per_mm"))
        object.__setattr__(self, "adc_bits", _check_bits(self.adc_bits, "adc_bits"))
        object.__setattr__(self, "dac_bits", _check_bits(self.dac_bits, "dac_bits"))
        for nm in ("adc_range_V", "dac_range_V"):
            rng = getattr(self, nm)
            try:
                lo, hi = (float(v) for v in rng)
            except (TypeError, ValueError):
                raise RigError(f"rig {nm} must be a pair (lo, hi), got {rng!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0 < hi):
                raise RigError(f"rig {nm} must satisfy lo < 0 < hi, got {rng!r}")
            object.__setattr__(self, nm, (lo, hi))
        try:
            lo, hi = float(self.u_min), float(self.u_max)
        except (TypeError, ValueError):
            raise RigError("rig drive limits u_min, u_max must be numbers") from None
        if not lo < hi:
            raise RigError(f"rig drive limit u_min ({lo:g} V) must be below u_max ({hi:g} V)")
        dlo, dhi = self.dac_range_V
        if self.dac_bits is not None and (lo < dlo or hi > dhi):
            raise RigError(f"rig drive limit [{lo:g}, {hi:g}] V exceeds the D/A range [{dlo:g}, {dhi:g}] V")
        object.__setattr__(self, "u_min", lo)
        object.__setattr__(self, "u_max", hi)
        if self.seed is not None:
            object.__setattr__(self, "seed", int(self.seed))

    # ----------------------------------------------------------- converters
    @property
    def Ts(self) -> float:
        """Sampling period (s), the model's."""
        return self.model.Ts

    @property
    def dac_lsb_V(self) -> float:
        """One D/A step (V): ``(hi - lo) / 2**bits`` (0 for an ideal converter)."""
        if self.dac_bits is None:
            return 0.0
        lo, hi = self.dac_range_V
        return (hi - lo) / 2**self.dac_bits

    @property
    def adc_lsb_V(self) -> float:
        """One A/D step (V)."""
        if self.adc_bits is None:
            return 0.0
        lo, hi = self.adc_range_V
        return (hi - lo) / 2**self.adc_bits

    def replace(self, **changes) -> "Rig":
        kw = {f: getattr(self, f) for f in self.__dataclass_fields__}
        kw.update(changes)
        return Rig(**kw)

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.name or self.model.structure,
            "Ts": self.Ts,
            "seed": self.seed,
            "sensor_std_mm": self.sensor_std_mm,
            "sensor_resolution_mm": self.sensor_resolution_mm,
            "sensor_V_per_mm": self.sensor_V_per_mm,
            "adc_bits": self.adc_bits,
            "adc_range_V": list(self.adc_range_V),
            "dac_bits": self.dac_bits,
            "dac_range_V": list(self.dac_range_V),
            "u_min": self.u_min,
            "u_max": self.u_max,
        }

    def apply_drive(self, u) -> np.ndarray:
        """D/A quantisation and the drive limit: the input the actuator receives (V)."""
        u = np.asarray(u, dtype=float)
        if not np.all(np.isfinite(u)):
            k = int(np.flatnonzero(~np.isfinite(u))[0])
            raise RigError(f"input u has a NaN/inf value at sample {k}")
        if self.dac_bits is None:
            return np.clip(u, self.u_min, self.u_max)
        q = self.dac_lsb_V
        lo, hi = self.dac_range_V
        code_lo = max(math.ceil(self.u_min / q - 1e-9), math.ceil(lo / q - 1e-9))
        code_hi = min(math.floor(self.u_max / q + 1e-9), 2 ** (self.dac_bits - 1) - 1 if lo == -hi else math.floor(hi / q))
        codes = np.clip(np.round(u / q), code_lo, code_hi)
        return codes * q

    def quantise_measurement(self, y_sensor) -> np.ndarray:
        """Sensor resolution, mm→V, A/D converter and back to mm (no noise added)."""
        y = np.asarray(y_sensor, dtype=float)
        if self.sensor_resolution_mm is not None:
            y = quantise(y, self.sensor_resolution_mm)
        v = y * self.sensor_V_per_mm
        if self.adc_bits is not None:
            q = self.adc_lsb_V
            lo, hi = self.adc_range_V
            code_hi = 2 ** (self.adc_bits - 1) - 1 if lo == -hi else math.floor(hi / q)
            v = np.clip(np.round(v / q), math.ceil(lo / q), code_hi) * q
        return v / self.sensor_V_per_mm

    def sensor_noise(self, n: int, seed: int | None = None) -> np.ndarray:
        """``n`` samples of the sensor's Gaussian noise (mm), from ``seed`` (default the rig's)."""
        rng = np.random.default_rng(self.seed if seed is None else seed)
        if self.sensor_std_mm == 0:
            return np.zeros(int(n))
        return rng.normal(0.0, self.sensor_std_mm, int(n))

    # ------------------------------------------------------------ open loop
    def trace_open_loop(self, u, name: str = "open-loop", seed: int | None = None) -> RigTrace:
        """Run the input ``u`` (V, one value per sample, from rest) through the chain."""
        try:
            u = np.asarray(u, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise RigError("input u must be a sequence of numbers") from None
        if u.size < 2:
            raise RigError(f"input u needs at least 2 samples, got {u.size}")
        seed = self.seed if seed is None else seed
        ua = self.apply_drive(u)
        with np.errstate(over="ignore", invalid="ignore"):
            y = self.model.simulate(ua)
            bad = np.flatnonzero(~(np.abs(y) <= MAX_COEFFICIENT))
        if bad.size:
            raise RigError(f"the plant's open-loop output leaves what a double carries (|y| > {MAX_COEFFICIENT:.0e}) at "
                           f"t = {bad[0] * self.Ts:.4g} s: the model is unstable (pole of modulus "
                           f"{max(abs(p) for p in self.model.poles()):.6g}); shorten the record or close the loop")
        ys = y + self.sensor_noise(u.size, seed)
        ym = self.quantise_measurement(ys)
        t = np.arange(u.size) * self.Ts
        arrays = [t, u.copy(), ua, y, ys, ym]
        for a in arrays:
            a.setflags(write=False)
        return RigTrace(*arrays, seed=seed, name=name, dac_lsb_V=self.dac_lsb_V, units=self.model.units)

    def run_open_loop(self, u, name: str = "open-loop", seed: int | None = None) -> IOData:
        """Open-loop experiment: IOData with ``u`` as applied and ``y`` as measured."""
        return self.trace_open_loop(u, name=name, seed=seed).to_iodata()

    # ---------------------------------------------------------- closed loop
    def run_closed_loop(
        self,
        design,
        reference,
        *,
        u_min: float | None = None,
        u_max: float | None = None,
        disturbance=None,
        seed: int | None = None,
        delay_samples: int = 0,
        name: str | None = None,
    ) -> ClosedLoopRun:
        """Closed-loop run of ``design`` (a :class:`eapopt.loop.pid.PID`) on the rig.

        The controller's limits are ``[max(u_min, rig.u_min), min(u_max, rig.u_max)]``,
        ``u_min``/``u_max`` defaulting to the design's (a scenario's +-3 V, say).  The
        controller sees position + Gaussian sensor noise; the recorded ``y_measured``
        adds the resolution and A/D quantisation (see the module docstring).
        """
        from eapopt.loop.simulation import sample_reference, simulate

        lo = design.u_min if u_min is None else float(u_min)
        hi = design.u_max if u_max is None else float(u_max)
        lo, hi = max(lo, self.u_min), min(hi, self.u_max)
        if not lo < hi:
            raise RigError(f"drive limits [{lo:g}, {hi:g}] V leave no range")
        design = design.replace(u_min=lo, u_max=hi)
        if abs(design.Ts - self.Ts) > 1e-9 * self.Ts:
            raise RigError(f"Ts mismatch: rig model {self.Ts:g} s, design {design.Ts:g} s")
        _, r, ref_name = sample_reference(reference, design.Ts)
        seed = self.seed if seed is None else seed
        noise = self.sensor_noise(r.size, seed)
        sim = simulate(self.model, design, reference, noise=noise, disturbance=disturbance,
                       delay_samples=delay_samples, name=name if name is not None else ref_name)
        ym = self.quantise_measurement(sim.ym)
        ym.setflags(write=False)
        return ClosedLoopRun(sim=sim, y_measured=ym, seed=seed)
