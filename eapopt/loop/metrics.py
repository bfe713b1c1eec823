"""Step-response metrics of sampled closed-loop responses: :class:`StepMetrics`.

Pure numpy.  Conventions (docs/glossary.md): for a step of signed size ``s``
at sample ``k0`` from ``y0``, every time is measured from ``t[k0]``; ``y0`` is the
output *before* the step, ``y[k0 - 1]``, because ``y[k0]`` already responds through a
direct feedthrough.  The loop is at rest before the record starts: a reference with
``r[0] != 0`` is a step of size ``r[0]`` at ``k0 = 0`` from ``y0 = 0``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from eapopt.errors import DataError, DesignError, EapoptError

__all__ = ["StepMetrics", "StepSegment", "step_metrics", "step_instants", "step_segments", "band_halfwidth",
           "multi_step_metrics", "scenario_summary", "SUMMARY_RULES", "settling_indices", "LoadMetrics",
           "load_metrics", "load_band_scale", "tracking_rms", "tracking_summary", "FORMER_METRIC_KEYS",
           "current_metric_keys", "halfwidths"]

_SAT_RTOL = 1e-12


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step of the reference.

    Attributes
    ----------
    k0 : int
        Sample at which the reference steps.
    t0 : float
        Step instant ``t[k0]`` (s).
    y0 : float
        Output before the step, ``y[k0 - 1]`` (0 for a step from rest at ``k0 = 0``).
    step : float
        Signed step size ``s`` (output unit).
    overshoot_pct : float
        ``100 * max(0, peak - |s|) / |s|`` with ``peak = max sign(s) * (y - y0)``.
    settling_time_s : float
        Time from ``t0`` after which ``|y - r| <= band * |s|`` for the rest of the
        segment (sample-exact); inf if it does not hold at the last sample.
    settling_time_5pct_s : float
        The same with a 5 % band.
    rise_time_s : float
        Time from the 10 % to the 90 % crossing of ``s``; inf if 90 % is never reached.
    peak_time_s : float
        Time from ``t0`` to the sample of the peak excursion.
    peak_value : float
        Output ``y`` at the peak sample (output unit).
    steady_state_error : float
        ``r - y`` at the last sample of the segment.
    iae, ise, itae : float
        ``Ts*sum|e|``, ``Ts*sum e^2``, ``Ts*sum (t - t0)|e|`` with ``e = r - y``.
    effort : float
        ``Ts*sum|usat|`` (nan without ``usat``), in input-unit seconds (the name is the
        documented key, from the paper's V s; :func:`eapopt.data.units.metric_units`).
    peak_u : float
        ``max|usat|`` (nan without ``usat``), in the input unit.
    time_saturated_s : float
        ``Ts`` times the number of samples where ``u != usat`` (0 without both).
    band : float
        Relative band used for ``settling_time_s``.
    """

    k0: int
    t0: float
    y0: float
    step: float
    overshoot_pct: float
    settling_time_s: float
    settling_time_5pct_s: float
    rise_time_s: float
    peak_time_s: float
    peak_value: float
    steady_state_error: float
    iae: float
    ise: float
    itae: float
    effort: float
    peak_u: float
    time_saturated_s: float
    band: float

    @property
    def halfwidth(self) -> float:
        """The settling band's half-width ``band * |step|`` (output units)."""
        return self.band * abs(self.step)

    def to_dict(self) -> dict:
        """Plain-Python view (``k0`` an int, the rest floats; inf stays ``float('inf')``)."""
        d = {k: float(v) for k, v in asdict(self).items()}
        d["k0"] = int(self.k0)
        return d


# ---------------------------------------------------------------- validation
def _as_1d(x, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DataError(f"step metrics: {name!r} is not numeric") from None
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise DataError(
            f"step metrics: {name!r} has {bad.size} NaN/inf value(s), first at {bad[0]}"
        )
    return a


def _check_arrays(t, r, y, usat, u):
    t, r, y = _as_1d(t, "t"), _as_1d(r, "r"), _as_1d(y, "y")
    opt = {n: None if a is None else _as_1d(a, n) for n, a in (("usat", usat), ("u", u))}
    lengths = {"t": len(t), "r": len(r), "y": len(y)}
    lengths.update({n: len(a) for n, a in opt.items() if a is not None})
    if len(set(lengths.values())) > 1:
        shown = ", ".join(f"{n}={m}" for n, m in lengths.items())
        raise DataError(f"step metrics: arrays of different lengths ({shown})")
    if len(t) < 2:
        raise DataError(f"step metrics: needs at least 2 samples, got {len(t)}")
    if not t[1] > t[0]:
        raise DataError(f"step metrics: time is not increasing (t[0]={t[0]:g}, t[1]={t[1]:g})")
    return t, r, y, opt["usat"], opt["u"]


def _check_band(band: float) -> float:
    band = float(band)
    if not 0.0 < band < 1.0:
        raise EapoptError(f"step metrics: band must lie in (0, 1), got {band:g}")
    return band


# ---------------------------------------------------------------- segmentation
class StepSegment(NamedTuple):
    """One step of a piecewise-constant reference: samples ``[k0, k_end)``, signed size.

    The one segmentation of a reference (:func:`step_segments`): the step metrics, the
    tuning problem's scenarios, the physical-limit LP and the plotted settling band all
    use it.  Unpacks as ``k0, k_end, size``.
    """

    k0: int
    k_end: int
    size: float

    def y0(self, y) -> float:
        """Output before the step: ``y[k0 - 1]``, or 0 for the step from rest at ``k0 = 0``."""
        return 0.0 if self.k0 == 0 else float(y[self.k0 - 1])


def step_instants(r) -> np.ndarray:
    """Samples at which a reference changes value.

    Parameters
    ----------
    r : array_like
        Reference samples.

    Returns
    -------
    numpy.ndarray
        Increasing integer indices ``k >= 1`` with ``r[k] != r[k-1]``.  (A reference
        starting away from 0 also steps from rest at ``k = 0``; that instant is not
        listed here, :func:`step_segments` adds it.)
    """
    r = _as_1d(r, "r")
    return np.flatnonzero(np.diff(r)) + 1


def _step_size(r: np.ndarray, k0: int) -> float:
    """Signed size of the step at ``k0`` (from rest, 0, at ``k0 = 0``)."""
    return float(r[0]) if k0 == 0 else float(r[k0] - r[k0 - 1])


def step_segments(r) -> tuple[StepSegment, ...]:
    """The steps of a piecewise-constant reference, in time order.

    Each segment runs from its step instant to the next one (the last to the end of the
    record); a reference starting away from 0 begins with a step from rest at ``k0 = 0``.

    Parameters
    ----------
    r : array_like
        Reference samples.

    Returns
    -------
    tuple of StepSegment
        Empty for a reference that is 0 throughout.
    """
    r = _as_1d(r, "r")
    ks = [int(k) for k in step_instants(r)]
    starts = ([0] if r[0] != 0.0 else []) + ks
    ends = starts[1:] + [len(r)]
    return tuple(StepSegment(k0, k1, _step_size(r, k0)) for k0, k1 in zip(starts, ends))


def band_halfwidth(r, band: float) -> np.ndarray:
    """``band * |s|`` on each step's segment of ``r`` (the settling band), 0 before the first step."""
    r = _as_1d(r, "r")
    tol = np.zeros_like(r)
    for seg in step_segments(r):
        tol[seg.k0:seg.k_end] = band * abs(seg.size)
    return tol


def halfwidths(n: int, steps) -> np.ndarray:
    """The settling band's half-width at each of ``n`` samples of a scenario measured as
    ``steps`` (StepMetrics or LoadMetrics): each step's ``halfwidth`` from its ``k0`` to the
    next step, 0 before the first (a load step's band is ``band |G(1) d|``)."""
    tol = np.zeros(int(n))
    for m in sorted(steps, key=lambda m: m.k0):
        tol[int(m.k0):] = m.halfwidth
    return tol


def settling_indices(err, tol) -> np.ndarray:
    """Settling index of each row of ``err``: the first sample from which ``|err| <= tol``
    holds to the end of the row; -1 when the last sample is outside the band.

    The one definition of settling (``settling_time_s`` is ``t[index] - t[0]``); 2-D so
    that the tuning's screening scores hundreds of responses at once.

    Parameters
    ----------
    err : array_like, shape (n,) or (m, n)
        Errors ``r - y`` from the step instant on.
    tol : float or array_like of shape (m,)
        Band half-width, per row.

    Returns
    -------
    numpy.ndarray of int, shape (m,)
    """
    e = np.atleast_2d(np.asarray(err, float))
    tol = np.broadcast_to(np.asarray(tol, float), e.shape[:1])[:, None]
    outside = np.abs(e) > tol
    n = e.shape[1]
    last = n - 1 - np.argmax(outside[:, ::-1], axis=1)
    idx = np.where(outside.any(axis=1), last + 1, 0)
    return np.where(outside[:, -1], -1, idx).astype(int)


def _settling_index(err: np.ndarray, tol: float) -> int | None:
    """First index from which ``|err| <= tol`` holds to the end, None if not at the end."""
    k = int(settling_indices(err, tol)[0])
    return None if k < 0 else k


def _settling_time(ts: np.ndarray, err: np.ndarray, tol: float) -> float:
    k = _settling_index(err, tol)
    return float("inf") if k is None else float(ts[k] - ts[0])


def _crossing_time(ts: np.ndarray, x: np.ndarray, level: float) -> float:
    """First time the normalised excursion ``x`` reaches ``level``, linearly interpolated.

    A segment whose first sample is already past ``level`` (direct feedthrough) crosses
    at ``ts[0]``: the jump from ``y0`` happens at the step instant itself.
    """
    above = np.flatnonzero(x >= level)
    if above.size == 0:
        return float("inf")
    i = int(above[0])
    if i == 0:
        return float(ts[0])
    frac = (level - x[i - 1]) / (x[i] - x[i - 1])
    return float(ts[i - 1] + frac * (ts[i] - ts[i - 1]))


def _input_metrics(Ts: float, usat, u) -> tuple[float, float, float]:
    if usat is None:
        return float("nan"), float("nan"), 0.0
    effort = Ts * float(np.sum(np.abs(usat)))
    peak = float(np.max(np.abs(usat)))
    if u is None:
        return effort, peak, 0.0
    saturated = np.abs(u - usat) > _SAT_RTOL * np.maximum(1.0, np.abs(u))
    return effort, peak, Ts * float(np.count_nonzero(saturated))


def _default_segment(r: np.ndarray, k0, k_end) -> tuple[int, int]:
    """``k0`` (default: the first change of ``r``, else the step from rest) and ``k_end``
    (default: the next step instant, or the end of the record)."""
    segs = step_segments(r)
    if k0 is None:
        later = [s.k0 for s in segs if s.k0 >= 1]
        if not segs:
            raise DataError("step metrics: the reference has no step (it is 0 throughout)")
        k0 = later[0] if later else 0
    k0 = int(k0)
    if k_end is None:
        after = [s.k0 for s in segs if s.k0 > k0]
        k_end = after[0] if after else len(r)
    return k0, int(k_end)


# ---------------------------------------------------------------- public
def step_metrics(t, r, y, usat=None, u=None, *, k0=None, k_end=None, band=0.02) -> StepMetrics:
    """Metrics of the step of ``r`` at sample ``k0``, over samples ``[k0, k_end)``.

    Parameters
    ----------
    t, r, y : array_like
        Uniform time (s), reference and output (output unit), of equal length >= 2.
    usat, u : array_like, optional
        Applied (saturated) and unsaturated controller output (input unit).
    k0 : int, optional
        Step sample.  Default: the first sample where ``r`` differs from ``r[0]``; for a
        constant reference, 0 (a step of size ``r[0]`` from rest).
    k_end : int, optional
        End (exclusive) of the segment.  Default: the next step instant, or ``len(t)``.
    band : float
        Relative settling band for ``settling_time_s``, in (0, 1).

    Returns
    -------
    StepMetrics

    Raises
    ------
    DataError
        Mismatched lengths, fewer than 2 samples, NaN/inf, non-increasing time, a
        segment out of range, or a zero step at ``k0``.
    EapoptError
        ``band`` outside (0, 1).
    """
    t, r, y, usat, u = _check_arrays(t, r, y, usat, u)
    band = _check_band(band)
    n = len(t)
    k0, k_end = _default_segment(r, k0, k_end)
    if not 0 <= k0 < k_end <= n:
        raise DataError(f"step metrics: segment [{k0}, {k_end}) is not inside [0, {n})")
    segment = StepSegment(k0, k_end, _step_size(r, k0))
    if segment.size == 0.0:
        raise DataError(f"step metrics: zero step size at k0={k0}")
    return _metrics(t, r, y, usat, u, segment, band)


def _metrics(t, r, y, usat, u, segment: StepSegment, band) -> StepMetrics:
    k0, s, y0 = segment.k0, segment.size, segment.y0(y)
    seg = slice(k0, segment.k_end)
    ts, rs, ys = t[seg], r[seg], y[seg]
    Ts = float(t[1] - t[0])
    size = abs(s)
    x = np.sign(s) * (ys - y0) / size  # excursion in units of |s|, positive towards r
    kp = int(np.argmax(x))
    err = rs - ys
    aerr = np.abs(err)
    effort, peak_u, t_sat = _input_metrics(
        Ts, None if usat is None else usat[seg], None if u is None else u[seg]
    )
    return StepMetrics(
        k0=k0,
        t0=float(ts[0]),
        y0=y0,
        step=s,
        overshoot_pct=100.0 * max(0.0, float(x[kp]) - 1.0),
        settling_time_s=_settling_time(ts, err, band * size),
        settling_time_5pct_s=_settling_time(ts, err, 0.05 * size),
        rise_time_s=_crossing_time(ts, x, 0.9) - _crossing_time(ts, x, 0.1),
        peak_time_s=float(ts[kp] - ts[0]),
        peak_value=float(ys[kp]),
        steady_state_error=float(err[-1]),
        iae=Ts * float(np.sum(aerr)),
        ise=Ts * float(np.sum(err**2)),
        itae=Ts * float(np.sum((ts - ts[0]) * aerr)),
        effort=effort,
        peak_u=peak_u,
        time_saturated_s=t_sat,
        band=band,
    )


def multi_step_metrics(t, r, y, usat=None, u=None, band=0.02) -> tuple[StepMetrics, ...]:
    """One :class:`StepMetrics` per step of a piecewise-constant reference.

    Each segment runs from its step instant to the next one (the last to the end of the
    record); a reference starting away from 0 adds a leading step from rest at ``k0 = 0``.

    Parameters
    ----------
    t, r, y : array_like
        Uniform time (s), reference and output (output unit).
    usat, u : array_like, optional
        Applied and unsaturated controller output (input unit).
    band : float
        Relative settling band, in (0, 1).

    Returns
    -------
    tuple of StepMetrics
        In time order.

    Raises
    ------
    DataError, EapoptError
        As :func:`step_metrics`; also a reference that is 0 throughout.
    """
    t, r, y, usat, u = _check_arrays(t, r, y, usat, u)
    band = _check_band(band)
    segments = step_segments(r)
    if not segments:
        raise DataError("step metrics: the reference has no step (it is 0 throughout)")
    return tuple(_metrics(t, r, y, usat, u, seg, band) for seg in segments)


#: How :func:`scenario_summary` combines the steps of a scenario, per metric.
SUMMARY_RULES = {
    "overshoot_pct": "max", "settling_time_s": "max", "settling_time_5pct_s": "max",
    "rise_time_s": "max", "peak_time_s": "max", "peak_u": "max",
    "effort": "sum", "time_saturated_s": "sum", "iae": "sum",
}


#: Metric keys of files written before the keys named no unit: former name -> key (same meaning).
FORMER_METRIC_KEYS = {"effort_Vs": "effort", "peak_u_V": "peak_u"}


def current_metric_keys(metrics: dict) -> dict:
    """A scenario's metrics (a design JSON's ``metrics[<scenario>]``) with the former key names
    of :data:`FORMER_METRIC_KEYS` read as today's; a file giving both keeps today's value."""
    out = {}
    for k, v in metrics.items():
        new = FORMER_METRIC_KEYS.get(k, k)
        if new != k and new in metrics:
            continue
        out[new] = v
    return out


def scenario_summary(steps) -> dict:
    """One number per metric for a scenario of one or more steps (the design-JSON ``metrics``).

    Times and overshoot: the worst step; peak input: the largest; effort, IAE and time in
    saturation: totals over the scenario.  For a single step these are its own values.  A load
    scenario adds ``peak_deviation``, the largest of its load steps'.
    """
    steps = tuple(steps)
    if not steps:
        raise EapoptError("a scenario summary needs at least one step")
    out = {}
    for key, rule in SUMMARY_RULES.items():
        vals = [float(getattr(m, key)) for m in steps]
        out[key] = max(vals) if rule == "max" else float(sum(vals))
    if all(isinstance(m, LoadMetrics) for m in steps):
        out["peak_deviation"] = max(float(m.peak_deviation) for m in steps)
    return out


# ---------------------------------------------------------------- load disturbances
def load_band_scale(plant, size: float, samples: int | None = None, band: float | None = None) -> float:
    """The reference deviation of a load step (output units); the settling band of a load
    scenario is ``band`` times it (docs/glossary.md, "load band scale").

    ``|G(1) d|``, the output change the load ``d`` would cause in steady state without
    control.  An integrating plant (``G(1) = inf``) has no steady state: its reference is the
    largest output change the load causes without control within the segment,
    ``|d| max |y_step[k]|``, k < ``samples``.  So is that of a plant the segment sees as one
    (a fitted integrator, whose pole lies a rounding away from ``z = 1``, has a finite but
    meaningless ``G(1)``): when ``band |G(1) d|`` is at least that drift, the open loop
    itself would stay inside the band for the whole segment and the steady state is no
    reference.

    Parameters
    ----------
    plant : PolynomialModel or float
        The plant (or its DC gain ``G(1)``: then ``|G(1) d|``).
    size : float
        The load step ``d`` (input units).
    samples : int, optional
        The length of the load's segment (needed, with the model, for an integrating plant).
    band : float, optional
        The settling band the scale is for (a fraction); None: the steady state is the
        reference whenever ``G(1)`` is finite.
    """
    g = float(plant.dc_gain()) if hasattr(plant, "dc_gain") else float(plant)
    drift = _open_loop_drift(plant, size, samples)
    if math.isfinite(g) and (drift is None or band is None or band * abs(g * float(size)) < drift):
        return abs(g * float(size))
    if drift is None:
        raise EapoptError("the load band of an integrating plant needs the plant and its segment's length")
    return drift


def _open_loop_drift(plant, size: float, samples: int | None) -> float | None:
    """``|d| max |y_step[k]|`` over the segment (None without a model or a length)."""
    if not hasattr(plant, "step_response") or not samples:
        return None
    with np.errstate(all="ignore"):
        y = np.abs(np.asarray(plant.step_response(int(samples)), dtype=float))
    peak = float(np.max(y)) if y.size and np.all(np.isfinite(y)) else math.inf
    return abs(float(size)) * peak


@dataclass(frozen=True)
class LoadMetrics:
    """Metrics of the rejection of one input load step (docs/glossary.md).

    The loop is at rest on the set-point ``r`` when the load ``d`` (input units) steps in at
    ``k0``; ``e = r - y`` from ``k0`` to the end of the segment.

    Attributes
    ----------
    k0 : int
        Sample at which the load steps.
    t0 : float
        Its instant (s).
    size : float
        Signed load step ``d`` (input units).
    scale : float
        Reference deviation ``|G(1) d|`` (output units) of :func:`load_band_scale`.
    peak_deviation : float
        ``max |e|`` after the load (output units).
    peak_time_s : float
        Time from ``t0`` to that peak.
    settling_time_s : float
        Time from ``t0`` after which ``|e| <= band * scale`` for the rest of the segment
        (sample-exact, the definition of :func:`settling_indices`); inf if not at its end.
    settling_time_5pct_s : float
        The same with a 5 % band.
    steady_state_error : float
        ``e`` at the last sample.
    iae, ise, itae : float
        ``Ts sum |e|``, ``Ts sum e^2``, ``Ts sum (t - t0)|e|`` from ``k0`` on.
    effort, peak_u, time_saturated_s : float
        As :class:`StepMetrics`, over the segment.
    band : float
    """

    k0: int
    t0: float
    size: float
    scale: float
    peak_deviation: float
    peak_time_s: float
    settling_time_s: float
    settling_time_5pct_s: float
    steady_state_error: float
    iae: float
    ise: float
    itae: float
    effort: float
    peak_u: float
    time_saturated_s: float
    band: float

    #: Set-point metrics that a load step does not have (so that :func:`scenario_summary`
    #: and the tables read both kinds).
    overshoot_pct = float("nan")
    rise_time_s = float("nan")

    @property
    def halfwidth(self) -> float:
        """The settling band's half-width ``band * scale`` (output units)."""
        return self.band * self.scale

    def to_dict(self) -> dict:
        d = {k: float(v) for k, v in asdict(self).items()}
        d["k0"] = int(self.k0)
        return d


def load_metrics(t, r, y, *, k0: int, size: float, scale: float, k_end: int | None = None, usat=None, u=None,
                 band: float = 0.02) -> LoadMetrics:
    """Metrics of the rejection of the load step ``size`` at sample ``k0`` (see :class:`LoadMetrics`).

    Raises
    ------
    DataError
        Bad arrays (as :func:`step_metrics`), a segment outside the record, a scale that is
        not a positive number.
    EapoptError
        ``band`` outside (0, 1).
    """
    t, r, y, usat, u = _check_arrays(t, r, y, usat, u)
    band = _check_band(band)
    n = len(t)
    k0, k_end = int(k0), n if k_end is None else int(k_end)
    if not 0 <= k0 < k_end <= n:
        raise DataError(f"load metrics: segment [{k0}, {k_end}) is not inside [0, {n})")
    if not (np.isfinite(scale) and scale > 0):
        raise DataError(f"load metrics: the band scale must be a positive number, got {scale!r}")
    seg = slice(k0, k_end)
    ts, err = t[seg], r[seg] - y[seg]
    aerr = np.abs(err)
    kp = int(np.argmax(aerr))
    Ts = float(t[1] - t[0])
    effort, peak_u, t_sat = _input_metrics(Ts, None if usat is None else usat[seg], None if u is None else u[seg])
    return LoadMetrics(
        k0=k0, t0=float(ts[0]), size=float(size), scale=float(scale), peak_deviation=float(aerr[kp]),
        peak_time_s=float(ts[kp] - ts[0]), settling_time_s=_settling_time(ts, err, band * scale),
        settling_time_5pct_s=_settling_time(ts, err, 0.05 * scale), steady_state_error=float(err[-1]),
        iae=Ts * float(np.sum(aerr)), ise=Ts * float(np.sum(err ** 2)), itae=Ts * float(np.sum((ts - ts[0]) * aerr)),
        effort=effort, peak_u=peak_u, time_saturated_s=t_sat, band=band,
    )


def tracking_rms(t, r, y, period_s: float) -> float:
    """The rms tracking error ``sqrt(mean((y - r)^2))`` after the first period (``t >= period_s``), output units.

    Parameters
    ----------
    t, r, y : array_like
        Time (s), reference and output of one response.
    period_s : float
        The reference's period (s); the first period (the transient from rest) is left out.
    """
    t, r, y = (np.asarray(a, dtype=float) for a in (t, r, y))
    if not (np.isfinite(period_s) and period_s > 0):
        raise DesignError(f"tracking_rms needs a positive period, got {period_s!r}")
    keep = t >= period_s - 1e-9 * period_s
    if not keep.any():
        raise DesignError(f"the response is not longer than one period ({period_s:g} s): no error after the first "
                          "period to measure")
    return float(np.sqrt(np.mean((y[keep] - r[keep]) ** 2)))


def tracking_summary(t, r, y, period_s: float, usat=None, u=None) -> dict:
    """The design-JSON metrics of a periodic (sine or triangle) tracking scenario.

    ``tracking_rms`` (:func:`tracking_rms`, after the first period, output units) and, over the
    whole record, the input metrics of :class:`StepMetrics` (``effort``, ``peak_u``,
    ``time_saturated_s``).

    Parameters
    ----------
    t, r, y : array_like
        Uniform time (s), reference and output of one response.
    period_s : float
        The reference's period (s).
    usat, u : array_like, optional
        Applied and unsaturated controller output (input unit).
    """
    t, r, y, usat, u = _check_arrays(t, r, y, usat, u)
    effort, peak, t_sat = _input_metrics(float(t[1] - t[0]), usat, u)
    return {"tracking_rms": tracking_rms(t, r, y, period_s), "effort": effort, "peak_u": peak,
            "time_saturated_s": t_sat}
