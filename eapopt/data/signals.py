"""Reference profiles and excitation signals.

Two kinds of object live here:

* :class:`Reference` — a frozen, piecewise-constant (or sampled) *reference* for
  closed-loop scenarios: steps (:func:`step`, e.g. the paper's 0.8 mm and 50 µm steps), a
  back-and-forth sequence (:func:`back_and_forth`, the paper's Section 5.3 test) and
  arbitrary sampled profiles (:meth:`Reference.from_array`).  ``Reference.sample(Ts)`` returns ``(t, r)``
  with ``n = round(duration / Ts)`` samples at ``t = k * Ts``.
* *input signals* for open-loop identification experiments, returned as plain
  ``(t, u)`` numpy arrays: a linear :func:`chirp` (the paper's excitation), a maximum-length
  :func:`prbs`, a :func:`multisine` and a staircase of :func:`steps`.

The sampling period ``Ts`` is always the caller's (there is no default), and amplitudes
default to 1.  Units follow ``docs/glossary.md``: time in s, frequency in Hz, the input in
the plant's input unit, a reference in its output unit (V and mm for the paper).
Bad arguments raise :class:`SignalError` (an :class:`~eapopt.errors.EapoptError`)
with a one-line message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from eapopt.errors import EapoptError

__all__ = [
    "SignalError",
    "sample_count",
    "Reference",
    "step",
    "back_and_forth",
    "sine",
    "triangle",
    "PERIODIC_KINDS",
    "chirp",
    "chirp_frequency",
    "prbs",
    "multisine",
    "steps",
    "crest_factor",
]

_EPS = 1e-9


class SignalError(EapoptError):
    """A signal or reference specification that cannot be honoured."""


# ----------------------------------------------------------------- checks
def _num(x: Any, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise SignalError(f"{what} must be a number, got {x!r}")
    v = float(x)
    if not math.isfinite(v):
        raise SignalError(f"{what} must be finite, got {v!r}")
    return v


def _pos(x: Any, what: str) -> float:
    v = _num(x, what)
    if v <= 0:
        raise SignalError(f"{what} must be positive, got {v:g}")
    return v


def _nonneg(x: Any, what: str) -> float:
    v = _num(x, what)
    if v < 0:
        raise SignalError(f"{what} must be non-negative, got {v:g}")
    return v


def _check_samples(n: float, what: str) -> None:
    from eapopt._util.memory_budget import BYTES_PER_SAMPLE, check_count

    check_count(n, f"{what} ({n:.4g} samples)", bytes_each=BYTES_PER_SAMPLE)


def _n_samples(duration: float, Ts: float, what: str = "duration") -> int:
    from eapopt._util.memory_budget import BYTES_PER_SAMPLE, check_count

    ratio = duration / Ts
    if ratio < 0.5:
        raise SignalError(f"{what} {duration:g} s is shorter than one sample (Ts = {Ts:g} s)")
    return max(1, check_count(round(ratio) if ratio < 2.0**62 else float("inf"),
                              f"{what} {duration:g} s at Ts = {Ts:g} s ({ratio:.4g} samples)",
                              bytes_each=BYTES_PER_SAMPLE))


def sample_count(duration: float, Ts: float, what: str = "duration") -> int:
    """``round(duration / Ts)`` samples, refused in one line when fewer than one or too many to hold.

    Parameters
    ----------
    duration : float
        Length of the record (s).
    Ts : float
        Sampling period (s).
    what : str
        What the duration belongs to, for the message.

    Raises
    ------
    SignalError
        Shorter than one sample.
    ResourceError
        The samples would not fit in memory (:func:`eapopt._util.memory_budget.check_count`).
    """
    return _n_samples(_pos(duration, what), _pos(Ts, "sampling period Ts"), what)


def _time(n: int, Ts: float) -> np.ndarray:
    return np.arange(n) * Ts


# -------------------------------------------------------------- references
#: The periodic reference kinds: ``offset + amplitude * wave(frequency_hz * t)``, rising from ``offset`` at t = 0.
PERIODIC_KINDS = ("sine", "triangle")


@dataclass(frozen=True)
class Reference:
    """A reference profile ``r(t)`` over ``[0, duration)``.

    A piecewise-constant reference is ``initial`` before the first change and then
    takes ``levels[i]`` from ``times[i]`` on (``times`` increasing).  A sampled
    reference (``kind == "array"``) holds ``values`` at the period ``values_Ts``
    (zero-order hold when sampled at another period).  A periodic reference (``"sine"``,
    ``"triangle"``) is ``offset + amplitude * wave(frequency_hz * t)``, the wave rising from 0 at
    ``t = 0`` to 1 at a quarter period (the triangle is linear between its extremes).

    The loop is at rest before ``t = 0``: a reference with ``r[0] != 0`` is a step
    at ``k0 = 0`` from rest (the paper's scenarios).

    Attributes
    ----------
    name : str
    kind : {"step", "back-and-forth", "steps", "array", "sine", "triangle"}
    duration : float
        Length (s); ``sample(Ts)`` returns ``round(duration / Ts)`` samples.
    initial : float
        Level before the first change (output unit).
    times, levels : tuple of float
        Change instants (s) and the levels that start there (output unit).
    values, values_Ts : tuple of float, float
        The samples of an ``"array"`` reference and their period.
    amplitude, frequency_hz, offset : float
        A periodic reference's amplitude and centre (output unit) and frequency (Hz).
    """

    name: str
    kind: str
    duration: float
    initial: float = 0.0
    times: tuple[float, ...] = ()
    levels: tuple[float, ...] = ()
    values: tuple[float, ...] = ()
    values_Ts: float = float("nan")
    amplitude: float = 0.0
    frequency_hz: float = float("nan")
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("step", "back-and-forth", "steps", "array") + PERIODIC_KINDS:
            raise SignalError(f"unknown reference kind {self.kind!r}")
        if self.kind in PERIODIC_KINDS:
            object.__setattr__(self, "amplitude", _pos(self.amplitude, f"reference {self.name!r}: amplitude"))
            object.__setattr__(self, "frequency_hz", _pos(self.frequency_hz, f"reference {self.name!r}: frequency_hz"))
            object.__setattr__(self, "offset", _num(self.offset, f"reference {self.name!r}: offset"))
        object.__setattr__(self, "duration", _pos(self.duration, f"reference {self.name!r}: duration"))
        object.__setattr__(self, "initial", _num(self.initial, f"reference {self.name!r}: initial level"))
        times = tuple(_nonneg(v, f"reference {self.name!r}: change time") for v in self.times)
        levels = tuple(_num(v, f"reference {self.name!r}: level") for v in self.levels)
        if len(times) != len(levels):
            raise SignalError(f"reference {self.name!r}: {len(times)} change times but {len(levels)} levels")
        if any(b <= a for a, b in zip(times, times[1:])):
            raise SignalError(f"reference {self.name!r}: change times must increase")
        if times and times[-1] >= self.duration:
            raise SignalError(
                f"reference {self.name!r}: change at {times[-1]:g} s is not before the end ({self.duration:g} s)"
            )
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "levels", levels)
        vals = tuple(float(v) for v in self.values)
        if self.kind == "array":
            if not vals:
                raise SignalError(f"reference {self.name!r}: no samples")
            if not all(math.isfinite(v) for v in vals):
                raise SignalError(f"reference {self.name!r}: samples contain NaN/inf")
            object.__setattr__(self, "values_Ts", _pos(self.values_Ts, f"reference {self.name!r}: Ts"))
        object.__setattr__(self, "values", vals)

    # ------------------------------------------------------------ factories
    @classmethod
    def from_array(cls, r, Ts: float, name: str = "array") -> "Reference":
        """A sampled reference: ``r[k]`` holds on ``[k Ts, (k+1) Ts)``."""
        try:
            a = np.asarray(r, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise SignalError(f"reference {name!r}: samples are not numeric") from None
        Ts = _pos(Ts, f"reference {name!r}: Ts")
        if a.size == 0:
            raise SignalError(f"reference {name!r}: no samples")
        return cls(name=name, kind="array", duration=a.size * Ts, values=tuple(a), values_Ts=Ts)

    # ------------------------------------------------------------- queries
    @property
    def t0(self) -> float:
        """First instant at which the reference departs from rest (s).

        For a piecewise-constant reference with ``initial != 0`` that is ``0``.
        """
        if self.kind == "array":
            nz = np.flatnonzero(np.asarray(self.values) != 0.0)
            return float(nz[0] * self.values_Ts) if nz.size else math.inf
        if self.kind in PERIODIC_KINDS:
            return 0.0
        if self.initial != 0.0:
            return 0.0
        for t, lv in zip(self.times, self.levels):
            if lv != 0.0:
                return t
        return math.inf

    def value(self, t) -> np.ndarray:
        """r at the times ``t`` (a change at ``tc`` applies from ``t >= tc``)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "array":
            k = np.floor(t / self.values_Ts + _EPS).astype(int)
            k = np.clip(k, 0, len(self.values) - 1)
            return np.asarray(self.values)[k]
        if self.kind == "sine":
            return self.offset + self.amplitude * np.sin(2 * np.pi * self.frequency_hz * t)
        if self.kind == "triangle":
            x = np.mod(self.frequency_hz * t + 0.25, 1.0)
            return self.offset + self.amplitude * (1.0 - 4.0 * np.abs(x - 0.5))
        r = np.full(t.shape, self.initial)
        for tc, lv in zip(self.times, self.levels):
            r = np.where(t >= tc - _EPS, lv, r)
        return r

    def sample(self, Ts: float) -> tuple[np.ndarray, np.ndarray]:
        """``(t, r)`` with ``n = round(duration / Ts)`` samples, ``t = k * Ts``."""
        Ts = _pos(Ts, "sampling period Ts")
        n = _n_samples(self.duration, Ts, f"reference {self.name!r}: duration")
        t = _time(n, Ts)
        if self.kind == "array" and abs(Ts - self.values_Ts) <= 1e-12 * Ts:
            return t, np.asarray(self.values, dtype=float).copy()
        # Each change takes effect at the first sample at or after its instant.
        return t, self.value(t)

    def n_samples(self, Ts: float) -> int:
        """Number of samples ``sample(Ts)`` returns."""
        return _n_samples(self.duration, _pos(Ts, "sampling period Ts"), f"reference {self.name!r}: duration")

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "kind": self.kind, "duration_s": self.duration}
        if self.kind == "array":
            d["Ts"] = self.values_Ts
            d["n"] = len(self.values)
        elif self.kind in PERIODIC_KINDS:
            d.update(amplitude=self.amplitude, frequency_hz=self.frequency_hz, offset=self.offset)
        else:
            d["initial"] = self.initial
            d["times_s"] = list(self.times)
            d["levels"] = list(self.levels)
        return d


def step(
    size: float,
    duration: float = 20.0,
    t_step: float = 0.0,
    initial: float = 0.0,
    name: str | None = None,
) -> Reference:
    """A step of ``size`` (output unit) from ``initial`` at ``t_step`` (s), lasting ``duration`` s.

    The default ``t_step = 0`` is the paper's case: the reference is ``size`` from
    the first sample, a step at ``k0 = 0`` from rest.

    Parameters
    ----------
    size : float
        Step size (output unit).
    duration : float
        Length of the reference (s).
    t_step : float
        Instant of the step (s), before ``duration``.
    initial : float
        Level before the step (output unit); the step goes to ``initial + size``.
    name : str, optional
        Label; default ``"step-<size>"``.

    Returns
    -------
    Reference
    """
    size = _num(size, "step size")
    duration = _pos(duration, "step duration")
    t_step = _nonneg(t_step, "step time")
    if t_step >= duration:
        raise SignalError(f"step time {t_step:g} s is not before the end ({duration:g} s)")
    nm = name if name is not None else f"step-{size:g}"
    if t_step == 0.0:
        return Reference(name=nm, kind="step", duration=duration, initial=0.0, times=(0.0,),
                         levels=(initial + size,))
    return Reference(name=nm, kind="step", duration=duration, initial=initial, times=(t_step,),
                     levels=(initial + size,))


def sine(amplitude: float, frequency_hz: float, duration_s: float, offset: float = 0.0,
         name: str | None = None) -> Reference:
    """``offset + amplitude sin(2 pi frequency_hz t)`` over ``duration_s`` seconds (a scanning reference).

    Parameters
    ----------
    amplitude : float
        Amplitude (output unit), > 0.
    frequency_hz : float
        Frequency (Hz), > 0.
    duration_s : float
        Length (s).
    offset : float
        Centre of the oscillation (output unit); the loop starts at rest, so a non-zero offset is a
        step at t = 0.
    name : str, optional
        Label (default ``sine-<amplitude>@<frequency>Hz``).
    """
    return Reference(name=name or f"sine-{amplitude:g}@{frequency_hz:g}Hz", kind="sine", duration=duration_s,
                     amplitude=amplitude, frequency_hz=frequency_hz, offset=offset)


def triangle(amplitude: float, frequency_hz: float, duration_s: float, offset: float = 0.0,
             name: str | None = None) -> Reference:
    """A triangle wave between ``offset - amplitude`` and ``offset + amplitude``, rising from ``offset`` at t = 0.

    Parameters
    ----------
    amplitude : float
        Amplitude (output unit), > 0.
    frequency_hz : float
        Frequency (Hz), > 0.
    duration_s : float
        Length (s).
    offset : float
        Centre (output unit).
    name : str, optional
        Label (default ``triangle-<amplitude>@<frequency>Hz``).
    """
    return Reference(name=name or f"triangle-{amplitude:g}@{frequency_hz:g}Hz", kind="triangle",
                     duration=duration_s, amplitude=amplitude, frequency_hz=frequency_hz, offset=offset)


def back_and_forth(
    amplitude: float,
    period: float,
    t_first: float,
    n_steps: int,
    duration: float | None = None,
    name: str | None = None,
) -> Reference:
    """A back-and-forth sequence (the paper's Section 5.3, figure 11, is ``(0.8, 10, 5, 5)``).

    ``0`` until ``t_first``, then ``+amplitude``, and the level changes sign every
    ``period`` seconds (the paper's: 0 → +0.8 mm at 5 s, −0.8 at 15 s, +0.8 at 25 s, ...),
    ``n_steps`` changes in all.  ``duration`` defaults to ``t_first + n_steps * period``
    (the last level is held for one full period).

    Parameters
    ----------
    amplitude : float
        Level of each half (output unit), > 0.
    period : float
        Time between sign changes (s).
    t_first : float
        Instant of the first change (s).
    n_steps : int
        Number of changes (>= 1).
    duration : float, optional
        Length of the reference (s); default ``t_first + n_steps * period``.
    name : str, optional
        Label; default ``"back-and-forth"``.

    Returns
    -------
    Reference
    """
    amplitude = _pos(amplitude, "back-and-forth amplitude")
    period = _pos(period, "back-and-forth period")
    t_first = _nonneg(t_first, "back-and-forth first step time")
    if isinstance(n_steps, bool) or int(n_steps) != n_steps or n_steps < 1:
        raise SignalError(f"back-and-forth n_steps must be a positive integer, got {n_steps!r}")
    n_steps = int(n_steps)
    dur = t_first + n_steps * period if duration is None else _pos(duration, "back-and-forth duration")
    times = tuple(t_first + i * period for i in range(n_steps))
    levels = tuple(amplitude * (1 if i % 2 == 0 else -1) for i in range(n_steps))
    if times[-1] >= dur:
        raise SignalError(
            f"back-and-forth: step {n_steps} at {times[-1]:g} s is not before the end ({dur:g} s)"
        )
    return Reference(name=name or "back-and-forth", kind="back-and-forth", duration=dur,
                     initial=0.0, times=times, levels=levels)


# ------------------------------------------------------------ input signals
def _check_ts(Ts: float) -> float:
    return _pos(Ts, "sampling period Ts")


def chirp(
    f0: float,
    f1: float,
    duration: float,
    Ts: float,
    amplitude: float = 1.0,
    offset: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A linear swept sine: ``(t, u)``.

    ``u(t) = offset + amplitude * sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T)))`` on
    ``t = k Ts``, ``k = 0 .. round(T/Ts) - 1``: instantaneous frequency
    ``f0 + (f1 - f0) t / T`` (Hz).  The paper's (Section 3.1) is
    ``chirp(0.01, 1.0, 30.0, 0.004, 7.0)``: 0.01 → 1 Hz over 30 s at 250 Hz, ±7 V.

    Parameters
    ----------
    f0, f1 : float
        Start and end frequencies (Hz), >= 0.
    duration : float
        Length ``T`` (s).
    Ts : float
        Sampling period (s); ``f1`` must be below the Nyquist frequency ``1/(2 Ts)``.
    amplitude : float
        Peak deviation from ``offset`` (input unit).
    offset : float
        Mean level (input unit).

    Returns
    -------
    t, u : ndarray
        Sample times (s) and the input.
    """
    f0 = _nonneg(f0, "chirp start frequency f0")
    f1 = _pos(f1, "chirp end frequency f1")
    duration = _pos(duration, "chirp duration")
    Ts = _check_ts(Ts)
    amplitude = _pos(amplitude, "chirp amplitude")
    offset = _num(offset, "chirp offset")
    if f1 <= f0:
        raise SignalError(f"chirp end frequency f1 = {f1:g} Hz must exceed f0 = {f0:g} Hz")
    nyq = 0.5 / Ts
    if f1 >= nyq:
        raise SignalError(f"chirp end frequency f1 = {f1:g} Hz is not below the Nyquist frequency {nyq:g} Hz")
    n = _n_samples(duration, Ts, "chirp duration")
    t = _time(n, Ts)
    phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) * t**2 / duration)
    return t, offset + amplitude * np.sin(phase)


def chirp_frequency(t, f0: float, f1: float, duration: float) -> np.ndarray:
    """Instantaneous frequency (Hz) of :func:`chirp` at times ``t``."""
    return f0 + (f1 - f0) * np.asarray(t, dtype=float) / duration


def prbs(
    n_bits: int,
    Ts: float,
    amplitude: float = 1.0,
    seed: int | None = 0,
    clock_samples: int = 1,
    length: int | None = None,
    offset: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A maximum-length pseudo-random binary sequence: ``(t, u)``, ``u = offset ± amplitude``.

    The sequence is the output of an ``n_bits`` linear-feedback shift register with a
    primitive feedback polynomial (``scipy.signal.max_len_seq``), period
    ``2**n_bits - 1`` bits; each bit is held ``clock_samples`` samples (its spectrum
    then falls to zero at ``1 / (clock_samples Ts)``).  ``seed`` picks the initial
    (non-zero) register state, i.e. a cyclic shift of the same sequence.  ``length``
    (samples) defaults to one period, ``(2**n_bits - 1) * clock_samples``; longer
    lengths repeat the sequence.

    Parameters
    ----------
    n_bits : int
        Register length (2..32); the period is ``2**n_bits - 1`` bits.
    Ts : float
        Sampling period (s).
    amplitude : float
        The two levels are ``offset +- amplitude`` (input unit).
    seed : int or None
        Initial register state (a cyclic shift); ``None`` starts from all ones.
    clock_samples : int
        Samples each bit is held (>= 1).
    length : int, optional
        Number of samples; default one period.
    offset : float
        Mean level (input unit).

    Returns
    -------
    t, u : ndarray
        Sample times (s) and the input.
    """
    from scipy.signal import max_len_seq

    if isinstance(n_bits, bool) or int(n_bits) != n_bits or not 2 <= n_bits <= 32:
        raise SignalError(f"PRBS register length n_bits must be an integer in 2..32, got {n_bits!r}")
    n_bits = int(n_bits)
    if isinstance(clock_samples, bool) or int(clock_samples) != clock_samples or clock_samples < 1:
        raise SignalError(f"PRBS clock_samples must be a positive integer, got {clock_samples!r}")
    clock_samples = int(clock_samples)
    Ts = _check_ts(Ts)
    amplitude = _pos(amplitude, "PRBS amplitude")
    offset = _num(offset, "PRBS offset")
    period_bits = 2**n_bits - 1
    if length is None:
        n = period_bits * clock_samples
    else:
        if isinstance(length, bool) or int(length) != length or length < 1:
            raise SignalError(f"PRBS length must be a positive integer number of samples, got {length!r}")
        n = int(length)
    if n > 50_000_000:
        raise SignalError(f"PRBS of {n} samples is too long")
    _check_samples(n, f"a PRBS of {n} samples")
    rng = np.random.default_rng(seed)
    state = rng.integers(0, 2, n_bits).astype(np.int8)
    if not state.any():
        state[0] = 1
    n_bits_needed = -(-n // clock_samples)
    seq, _ = max_len_seq(n_bits, state=state, length=min(n_bits_needed, period_bits))
    if n_bits_needed > period_bits:
        seq = np.tile(seq, -(-n_bits_needed // period_bits))[:n_bits_needed]
    u = np.repeat(2.0 * seq.astype(float) - 1.0, clock_samples)[:n]
    return _time(n, Ts), offset + amplitude * u


def multisine(
    freqs_hz: Sequence[float],
    duration: float,
    Ts: float,
    amplitude: float = 1.0,
    seed: int | None = 0,
    phases: str = "schroeder",
    offset: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A sum of equal-amplitude cosines at ``freqs_hz``: ``(t, u)``.

    ``phases="schroeder"`` uses Schroeder's low-crest-factor phases
    ``phi_k = -pi k (k - 1) / K`` (k = 1..K, ``seed`` unused); ``"random"`` draws them
    uniformly from ``seed``; ``"zero"`` puts all in phase (the worst crest factor,
    ``sqrt(2 K)``).  The sum is scaled so that ``max |u - offset| = amplitude``.
    For a periodic record, choose the frequencies as multiples of ``1 / duration``.

    Parameters
    ----------
    freqs_hz : sequence of float
        The frequencies (Hz), each in ``(0, 1/(2 Ts))``, distinct.
    duration : float
        Length (s).
    Ts : float
        Sampling period (s).
    amplitude : float
        Peak deviation from ``offset`` (input unit).
    seed : int or None
        Seed of the random phases (``phases="random"`` only).
    phases : {"schroeder", "random", "zero"}
        How the phases are chosen.
    offset : float
        Mean level (input unit).

    Returns
    -------
    t, u : ndarray
        Sample times (s) and the input.
    """
    try:
        f = np.asarray(freqs_hz, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SignalError("multisine frequencies must be a list of numbers") from None
    if f.size == 0:
        raise SignalError("multisine needs at least one frequency")
    duration = _pos(duration, "multisine duration")
    Ts = _check_ts(Ts)
    amplitude = _pos(amplitude, "multisine amplitude")
    offset = _num(offset, "multisine offset")
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise SignalError("multisine frequencies must be positive and finite")
    nyq = 0.5 / Ts
    if np.any(f >= nyq):
        raise SignalError(f"multisine frequency {f.max():g} Hz is not below the Nyquist frequency {nyq:g} Hz")
    if np.unique(f).size != f.size:
        raise SignalError("multisine frequencies must be distinct")
    K = f.size
    k = np.arange(1, K + 1)
    if phases == "schroeder":
        phi = -np.pi * k * (k - 1) / K
    elif phases == "random":
        phi = np.random.default_rng(seed).uniform(-np.pi, np.pi, K)
    elif phases == "zero":
        phi = np.zeros(K)
    else:
        raise SignalError(f"unknown multisine phases {phases!r}; use 'schroeder', 'random' or 'zero'")
    n = _n_samples(duration, Ts, "multisine duration")
    t = _time(n, Ts)
    u = _sum_of_cosines(t, f, phi, n * Ts)
    peak = np.max(np.abs(u))
    return t, offset + amplitude * u / peak


#: The most values one block of the direct sum of cosines holds (8 MB of doubles).
_COSINE_BLOCK = 1 << 20


def _sum_of_cosines(t: np.ndarray, f: np.ndarray, phi: np.ndarray, period: float) -> np.ndarray:
    """``sum_k cos(2 pi f_k t + phi_k)`` in memory that grows with the samples only (not samples x frequencies).

    Frequencies that are all harmonics of ``1/period`` (a record of whole periods) are one inverse
    real FFT; other frequencies are summed directly, in blocks of frequencies.
    """
    n = t.size
    m = f * period
    harmonic = np.round(m)
    if np.all(np.abs(m - harmonic) <= 1e-9 * np.maximum(1.0, m)) and np.all((harmonic >= 1) & (2 * harmonic < n)):
        spec = np.zeros(n // 2 + 1, dtype=complex)
        spec[harmonic.astype(np.int64)] = np.exp(1j * phi)
        return np.fft.irfft(spec, n) * (n / 2.0)
    u = np.zeros(n)
    step = max(1, _COSINE_BLOCK // max(1, n))
    for i in range(0, f.size, step):
        u += np.cos(2 * np.pi * np.outer(t, f[i:i + step]) + phi[i:i + step]).sum(axis=1)
    return u


def steps(levels: Sequence[float], hold_s, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """A staircase: ``levels[i]`` held for ``hold_s`` s (a number or one per level).

    Parameters
    ----------
    levels : sequence of float
        The levels, in order (input unit).
    hold_s : float or sequence of float
        How long each level is held (s): one number for all, or one per level.
    Ts : float
        Sampling period (s).

    Returns
    -------
    t, u : ndarray
        Sample times (s) and the input.
    """
    try:
        lv = np.asarray(levels, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SignalError("step levels must be a list of numbers") from None
    if lv.size == 0:
        raise SignalError("steps needs at least one level")
    if not np.all(np.isfinite(lv)):
        raise SignalError("step levels must be finite")
    Ts = _check_ts(Ts)
    holds = np.broadcast_to(np.asarray(hold_s, dtype=float), lv.shape) if np.ndim(hold_s) == 0 else \
        np.asarray(hold_s, dtype=float).reshape(-1)
    if holds.shape != lv.shape:
        raise SignalError(f"steps: {holds.size} hold times for {lv.size} levels")
    if not np.all(np.isfinite(holds)) or np.any(holds <= 0):
        raise SignalError("step hold times must be positive")
    counts = [_n_samples(h, Ts, "step hold time") for h in holds]
    _check_samples(sum(counts), f"steps of {float(np.sum(holds)):g} s in all at Ts = {Ts:g} s")
    u = np.repeat(lv, counts)
    return _time(u.size, Ts), u


def crest_factor(u) -> float:
    """Peak over RMS of ``u`` about its mean."""
    u = np.asarray(u, dtype=float)
    d = u - u.mean()
    rms = float(np.sqrt(np.mean(d**2)))
    if rms == 0:
        raise SignalError("crest factor of a constant signal is undefined")
    return float(np.max(np.abs(d)) / rms)
