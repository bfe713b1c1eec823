"""Output noise through the loop: ``K S = C / (1 + C P)``, its peak, and the H2 norm of ``K S H``.

The loop is taken in minimal form (:func:`eapopt.loop.stability_margins.minimal_num_den`), the peak by the
one peak-gain routine (:func:`eapopt.loop.stability_margins.peak_gain`).  The noise at the output is
``H e`` with ``e`` white of standard deviation ``noise_std``: ``H = 1`` for a sensor-noise level the user
gives (``source="sensor"``), the model's noise model ``H = C / (A D)`` for its innovation std
(``source="model"``).  The rms drive it causes is ``noise_std * noise_h2_of(plant, design, source)``
(docs/method.md, "Noise").
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from eapopt.errors import DesignError
from eapopt.loop.stability_margins import _common_ts, _controller, _stable, minimal_num_den, peak_gain

__all__ = ["N_GRID_NOISE", "NOISE_SOURCES", "noise_shaping_of", "noise_tf_of", "noise_h2_of", "noise_gain_of"]

#: What a noise level is the standard deviation of: ``"sensor"``, white measurement noise at
#: the output (``H = 1``); ``"model"``, the model's innovation ``e``, entering as ``H e``.
NOISE_SOURCES = ("sensor", "model")

#: Default number of log-spaced grid points of :func:`noise_gain_of`.
N_GRID_NOISE = 4000


def noise_shaping_of(plant, den, source: str = "sensor") -> tuple[np.ndarray, np.ndarray]:
    """``den * H`` as (num, den), descending powers of z: the plant denominator ``den`` times
    the noise model of ``source``, the factors shared on or outside the unit circle divided out.

    ``K S H = N_C (den H) / (D_C den + N_C num)`` for the plant ``num / den``: an integrator
    of an ARMAX model's ``A`` (in both ``den`` and ``H = C / A``) cancels here.  A pole of ``H``
    left outside the unit circle (a covariance draw of ``D``) is reflected inside, ``p -> 1 /
    conj(p)`` with the gain times ``|p|``: the same ``|H|`` on the circle, so the same noise
    spectrum and rms; one on the circle stays (an infinite drive noise).

    Parameters
    ----------
    plant : PolynomialModel
        The plant, whose ``noise_num_den()`` gives ``H = C / (A D)`` for ``source="model"``.
    den : array_like
        The plant's denominator (descending powers of z) the loop is built with.
    source : {"sensor", "model"}
        ``"sensor"``: ``H = 1``; ``"model"``: the model's noise model.

    Raises
    ------
    DesignError
        An unknown ``source``.
    """
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if source == "sensor":
        return den, np.ones(1)
    if source != "model":
        raise DesignError(f"noise source must be one of {', '.join(NOISE_SOURCES)}, got {source!r}")
    hn, hd = (np.asarray(v, dtype=float) for v in plant.noise_num_den())
    wn, wd = minimal_num_den(np.polymul(den, hn), np.trim_zeros(hd, "f"))
    roots = np.roots(wd)
    out = np.abs(roots) > 1.0 + 1e-9
    if not out.any():
        return wn, wd
    inside = np.where(out, 1.0 / np.conj(roots), roots)
    return wn, np.real(np.poly(inside)) * wd[0] * float(np.prod(np.abs(roots[out])))


def noise_tf_of(plant, controller, source: str = "sensor") -> tuple[np.ndarray, np.ndarray]:
    """``K S H = C H / (1 + C P)`` (the noise ``e`` to the drive; ``H`` of ``source``, see
    :func:`noise_shaping_of`) as (top, char), descending powers of z, the controller and
    the plant in minimal form (:func:`minimal_num_den`)."""
    nc, dc = minimal_num_den(*controller.tf_num_den())
    npl, dpl = minimal_num_den(*plant.tf_num_den())
    wn, wd = noise_shaping_of(plant, dpl, source)
    top = np.polymul(nc, wn)
    char = np.polymul(np.polyadd(np.polymul(dc, dpl), np.polymul(nc, npl)), wd)
    return top, char


def noise_h2_of(plant, controller, source: str = "sensor") -> float:
    """The H2 norm of ``K S H = C H / (1 + C P)``: the rms of the drive per unit std of the
    white noise ``e`` (input units per output unit); ``inf`` for an unstable loop.

    ``H = 1`` (``source="sensor"``: ``e`` is white sensor noise) or the model's noise model
    ``C / (A D)`` (``source="model"``: ``e`` is its innovation), :func:`noise_shaping_of`.
    ``sqrt(sum_k h_k^2)`` over the impulse response ``h`` of ``K S H`` (its direct term
    included): ``sqrt(C W C' + D D')`` of a state-space realisation
    (:func:`scipy.signal.tf2ss`) with ``W`` the controllability Gramian, the solution of the
    discrete Lyapunov equation ``W = A W A' + B B'`` (:func:`scipy.linalg.solve_discrete_lyapunov`;
    what ``control.system_norm`` computes, without importing python-control on the tuning's
    path).  The drive noise of a design is ``noise_std * noise_h2_of(plant, design, source)``.

    Parameters
    ----------
    plant : PolynomialModel
        The plant (and, for ``source="model"``, its noise model).
    controller : PID
        The design.
    source : {"sensor", "model"}
        What the noise level is the std of (:data:`NOISE_SOURCES`).
    """
    from scipy.linalg import solve_discrete_lyapunov
    from scipy.signal import tf2ss

    controller = _controller(controller)
    _common_ts(plant, controller)  # the sampling periods must agree
    top, char = noise_tf_of(plant, controller, source)
    top, char = np.trim_zeros(top, "f"), np.trim_zeros(char, "f")
    if char.size == 1:  # a static gain
        return float(abs(top[-1] / char[0])) if top.size else 0.0
    poles = np.roots(char)
    if not _stable(poles):
        return float("inf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        A, B, C, D = tf2ss(top, char)
        try:
            W = solve_discrete_lyapunov(A, B @ B.T)
            v2 = float((C @ W @ C.T + D @ D.T)[0, 0])
        except np.linalg.LinAlgError:  # I - A (x) A singular in rounding (poles close together near z = 1)
            v2 = _impulse_energy(top, char, float(np.max(np.abs(poles))))
    return math.sqrt(v2) if math.isfinite(v2) and v2 >= 0 else float("inf")


#: The most samples of the impulse response :func:`noise_h2_of` sums when the Lyapunov solve fails.
MAX_IMPULSE_SAMPLES = 2_000_000


def _impulse_energy(top: np.ndarray, char: np.ndarray, radius: float) -> float:
    """``sum_k h_k^2`` of ``top / char`` (a stable loop whose slowest pole has modulus ``radius``), summed until
    that pole has decayed by ``e^-40`` in energy (at most :data:`MAX_IMPULSE_SAMPLES`)."""
    from scipy.signal import lfilter

    n = int(min(MAX_IMPULSE_SAMPLES, max(1000, math.ceil(20.0 / max(-math.log(radius), 1e-12)))))
    h = lfilter(top, char, np.r_[1.0, np.zeros(n - 1)])
    return float(h @ h)


def noise_gain_of(plant, controller, *, n_grid: int | None = None) -> tuple[float, float]:
    """``max |C / (1 + C P)|`` over [0, Nyquist] (input units per output unit) and where (Hz).

    :func:`peak_gain` of ``C S`` on ``n_grid`` log-spaced points (default
    :data:`N_GRID_NOISE`), denser near Nyquist; ``|KS|`` is flat at its peak, so the
    refinement stops at 1e-10 rad.

    Raises
    ------
    DesignError
        The two sampling periods differ, or ``controller`` is no design.
    """
    controller = _controller(controller)
    _common_ts(plant, controller)
    n = N_GRID_NOISE if n_grid is None else int(n_grid)
    top, char = noise_tf_of(plant, controller)
    th = np.unique(np.concatenate([[0.0], np.geomspace(1e-6, math.pi, n),
                                   math.pi - np.geomspace(1e-7, 0.3, n // 4), [math.pi]]))
    return peak_gain(top, char, th, float(controller.Ts), xatol=1e-10)
