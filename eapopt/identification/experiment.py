"""Input design: an excitation that reaches where the loop will cross over (``eapopt experiment``).

A model is supported by its data only where the input has power (:mod:`.excitation`): a
0.01-1 Hz chirp determines ``G`` up to about 1.2 Hz and nothing above, so a controller that
crosses over at 100 Hz, or cancels a pole at 125 Hz, relies on an extrapolation the data never
checked.  :func:`design_experiment` makes an input whose band is the one asked for:

* ``multisine``: every harmonic of ``1/duration`` inside the band (the record is one period,
  so each line is an exact DFT bin), equal amplitudes, Schroeder phases (low crest factor),
  scaled to the amplitude;
* ``prbs``: a maximum-length binary sequence whose bit lasts ``k`` samples with
  ``k = floor(0.443 / (f_hi Ts))`` (its spectrum, ``sinc^2(f k Ts)``, is 3 dB down at
  ``0.443 / (k Ts) >= f_hi``) and whose period ``(2^n - 1) k Ts`` is at least ``1 / f_lo``
  (the lowest line of a periodic sequence is one over its period; a period longer than the
  record is truncated to it, which the details say);
* ``chirp``: a linear sweep from ``f_lo`` to ``f_hi`` over the duration;
* ``hysteresis``: a logarithmic sweep from ``f_lo`` to ``f_hi`` whose amplitude rises and falls
  (``HYSTERESIS_ENVELOPES`` times, between 15 % and 100 % of the amplitude) around a slowly
  moving centre, so that the input reverses at many amplitudes and levels inside
  ``[-amplitude, amplitude]``: the minor loops a hysteresis model is identified from
  (:mod:`.hysteretic`).

The design reports the input's persistent-excitation order (the largest ``na + nb + nf`` it
supports) and its excited band (99 % of its power), both from :func:`.excitation.input_excitation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from eapopt.data import signals as sg
from eapopt.errors import IdentificationError
from eapopt.identification.excitation import Excitation, input_excitation

__all__ = ["ExperimentDesign", "design_experiment", "EXPERIMENT_KINDS", "PRBS_3DB", "HYSTERESIS_ENVELOPES"]

EXPERIMENT_KINDS = ("multisine", "prbs", "chirp", "hysteresis")
#: Rise-and-fall cycles of the amplitude of a ``hysteresis`` input.
HYSTERESIS_ENVELOPES = 5
#: A PRBS with a bit of T seconds is 3 dB down at PRBS_3DB / T (sinc^2).
PRBS_3DB = 0.443


@dataclass(frozen=True)
class ExperimentDesign:
    """An excitation signal and what it supports.

    Attributes
    ----------
    kind : str
    t, u : numpy.ndarray
        Time (s) and input (the caller's units, e.g. V).
    Ts, amplitude, duration_s : float
    band_hz : (float, float)
        The band asked for.
    excitation : Excitation
        What the signal excites (order, band) by the spectral count of :mod:`.excitation`.
    crest_factor : float
        ``max |u| / rms(u)``.
    details : dict
        How it was built (lines, bit length, register, ...).
    """

    kind: str
    t: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    Ts: float
    amplitude: float
    duration_s: float
    band_hz: tuple[float, float]
    excitation: Excitation
    crest_factor: float
    details: dict

    @property
    def supported_order(self) -> int:
        """The largest ``na + nb + nf`` a fit of these data accepts (the persistent-excitation order)."""
        return self.excitation.pe_order

    def describe(self) -> str:
        ex = self.excitation
        how = ", ".join(f"{k} {v}" for k, v in self.details.items())
        return (f"{self.kind} {self.band_hz[0]:.4g}-{self.band_hz[1]:.4g} Hz, amplitude {self.amplitude:g}, "
                f"{self.duration_s:g} s at Ts = {self.Ts:g} s ({self.t.size} samples; {how}); crest factor "
                f"{self.crest_factor:.3g}; persistently exciting of order {ex.pe_order}: it supports models "
                f"with na + nb + nf <= {ex.pe_order} (e.g. ARMAX up to na = nb = {ex.pe_order // 2}); it excites "
                f"{ex.describe()}, so a model fitted to its response is supported up to {ex.f_hi_hz:.4g} Hz "
                f"and a loop may cross over there")

    def to_dict(self) -> dict:
        return {"kind": self.kind, "Ts": self.Ts, "amplitude": self.amplitude, "duration_s": self.duration_s,
                "band_hz": list(self.band_hz), "excitation": self.excitation.to_dict(),
                "crest_factor": self.crest_factor, "details": dict(self.details), "n": int(self.t.size)}


def _check(band, amplitude, duration, Ts, kind) -> tuple[float, float, float, float, float]:
    try:
        f_lo, f_hi = (float(v) for v in band)
        amplitude, duration, Ts = float(amplitude), float(duration), float(Ts)
    except (TypeError, ValueError):
        raise IdentificationError("experiment: band, amplitude, duration and Ts must be numbers") from None
    if kind not in EXPERIMENT_KINDS:
        raise IdentificationError(f"unknown experiment kind {kind!r}; use {', '.join(EXPERIMENT_KINDS)}")
    for v, what in ((amplitude, "amplitude"), (duration, "duration"), (Ts, "sampling period Ts")):
        if not (math.isfinite(v) and v > 0):
            raise IdentificationError(f"experiment: the {what} must be positive, got {v:g}")
    nyq = 0.5 / Ts
    if not (0 < f_lo < f_hi):
        raise IdentificationError(f"experiment: the band needs 0 < F1 < F2, got {f_lo:g}-{f_hi:g} Hz")
    if f_hi >= nyq:
        raise IdentificationError(f"experiment: F2 = {f_hi:g} Hz is not below the Nyquist frequency {nyq:g} Hz")
    if duration < 2 * Ts or f_lo < 1.0 / duration * (1 - 1e-9):
        raise IdentificationError(
            f"experiment: a {duration:g} s record resolves frequencies down to {1.0 / duration:.4g} Hz only "
            f"(F1 = {f_lo:g} Hz needs at least {1.0 / f_lo:.4g} s)")
    return f_lo, f_hi, amplitude, duration, Ts


def _prbs(f_lo, f_hi, amplitude, duration, Ts, seed):
    k = max(1, int(math.floor(PRBS_3DB / (f_hi * Ts))))
    n = int(round(duration / Ts))
    bits = 2
    while (2 ** bits - 1) * k * Ts < 1.0 / f_lo and bits < 30:
        bits += 1
    period = (2 ** bits - 1) * k
    t, u = sg.prbs(bits, Ts, amplitude, seed=seed, clock_samples=k, length=n)
    return t, u, {"bit_samples": k, "register_bits": bits, "periods": round(n / period, 3)}


def _hysteresis_sweep(f_lo, f_hi, amplitude, duration, Ts):
    """A log sweep with a rising-and-falling amplitude around a moving centre, inside +-amplitude."""
    from eapopt.identification.hysteretic import count_reversals

    n = int(round(duration / Ts))
    t = np.arange(n) * Ts
    phase = 2 * np.pi * f_lo * duration / math.log(f_hi / f_lo) * (np.exp(t / duration * math.log(f_hi / f_lo)) - 1)
    m = HYSTERESIS_ENVELOPES
    env = 0.15 + 0.85 * 0.5 * (1 - np.cos(2 * np.pi * m * t / duration))
    centre = 0.3 * np.sin(2 * np.pi * (m + 0.5) * t / duration + 0.7)
    u = (centre * (1 - env) / 0.85 + env * np.sin(phase)) * amplitude
    u *= amplitude / max(float(np.max(np.abs(u))), 1e-300)
    return t, u, {"sweep": "logarithmic", "envelopes": m, "reversals": count_reversals(u)}


def design_experiment(band_hz, amplitude: float, duration: float, Ts: float, kind: str = "multisine",
                      seed: int = 0) -> ExperimentDesign:
    """An input exciting ``band_hz = (F1, F2)`` (the module docstring), with what it supports.

    Raises
    ------
    IdentificationError
        An unknown kind, a band not inside (1/duration, Nyquist), non-positive amplitude,
        duration or Ts, a PRBS period that does not fit in the record.
    """
    f_lo, f_hi, amplitude, duration, Ts = _check(band_hz, amplitude, duration, Ts, kind)
    sg.sample_count(duration, Ts, "experiment: the duration")
    if kind == "multisine":
        k = np.arange(int(math.ceil(f_lo * duration - 1e-9)), int(math.floor(f_hi * duration + 1e-9)) + 1)
        freqs = k[k > 0] / duration
        if freqs.size == 0:
            raise IdentificationError(f"experiment: no harmonic of 1/{duration:g} s lies in {f_lo:g}-{f_hi:g} Hz")
        t, u = sg.multisine(freqs, duration, Ts, amplitude, phases="schroeder")
        details = {"lines": int(freqs.size), "line_spacing_hz": round(1.0 / duration, 9)}
    elif kind == "prbs":
        t, u, details = _prbs(f_lo, f_hi, amplitude, duration, Ts, seed)
    elif kind == "hysteresis":
        t, u, details = _hysteresis_sweep(f_lo, f_hi, amplitude, duration, Ts)
    else:
        t, u = sg.chirp(f_lo, f_hi, duration, Ts, amplitude)
        details = {"sweep": "linear"}
    u = np.asarray(u, float)
    return ExperimentDesign(kind, np.asarray(t, float), u, Ts, amplitude, duration, (f_lo, f_hi),
                            input_excitation(u, Ts), float(sg.crest_factor(u)), details)


def save_input(design: ExperimentDesign, path, command: str = "") -> None:
    """Write the input as CSV ``t,u`` with a ``#`` header saying what it is and what it supports (atomic)."""
    import io

    from eapopt._util.files import atomic_write_text

    buf = io.StringIO()
    lines = ["excitation input designed by eapopt (eapopt.identification.experiment.design_experiment)",
             design.describe()]
    if command:
        lines.append(f"command: {command}")
    lines.append("columns: t [s], u (input units); run it through the actuator (or eapopt rig open-loop --input)")
    for line in lines:
        buf.write(f"# {line}\n")
    buf.write("t,u\n")
    for t, u in zip(design.t, design.u):
        buf.write(f"{t:.15g},{u:.10g}\n")
    atomic_write_text(path, buf.getvalue())


def load_input(path) -> tuple[np.ndarray, np.ndarray]:
    """``(t, u)`` of an input file written by :func:`save_input` (CSV with a header naming t and u)."""
    import csv
    from pathlib import Path

    from eapopt.errors import DataError

    p = Path(path)
    if not p.is_file():
        raise DataError(f"no such input file: {p}")
    rows = [r for r in csv.reader(line for line in p.read_text().splitlines() if line and not line.startswith("#"))]
    if not rows or "u" not in [c.strip() for c in rows[0]]:
        raise DataError(f"{p}: an input file needs a header with a 'u' column (and 't')")
    head = [c.strip() for c in rows[0]]
    try:
        body = np.array([[float(v) for v in r] for r in rows[1:]], float)
    except ValueError:
        raise DataError(f"{p}: the input file has a non-numeric value") from None
    if body.ndim != 2 or body.shape[0] < 2 or body.shape[1] != len(head):
        raise DataError(f"{p}: the input file needs at least 2 rows of {len(head)} columns")
    u = body[:, head.index("u")]
    t = body[:, head.index("t")] if "t" in head else np.arange(u.size, dtype=float)
    return t, u
