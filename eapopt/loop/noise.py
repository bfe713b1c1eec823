"""Sensor noise through the loop: ``K S = C / (1 + C P)``, its peak and its H2 norm.

The loop is taken in minimal form (:func:`eapopt.loop.stability_margins.minimal_num_den`), the peak by the
one peak-gain routine (:func:`eapopt.loop.stability_margins.peak_gain`).  The rms drive that white sensor
noise of standard deviation ``noise_std`` causes is ``noise_std * noise_h2_of(plant, design)``
(docs/method.md, "Noise").
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from eapopt.loop.stability_margins import _common_ts, _controller, _stable, minimal_num_den, peak_gain

__all__ = ["N_GRID_NOISE", "noise_tf_of", "noise_h2_of", "noise_gain_of"]

#: Default number of log-spaced grid points of :func:`noise_gain_of`.
N_GRID_NOISE = 4000


def noise_tf_of(plant, controller) -> tuple[np.ndarray, np.ndarray]:
    """``K S = C / (1 + C P)`` (sensor noise to drive) as (top, char), descending powers of
    z, both factors in minimal form (:func:`minimal_num_den`)."""
    nc, dc = minimal_num_den(*controller.tf_num_den())
    npl, dpl = minimal_num_den(*plant.tf_num_den())
    top = np.polymul(nc, dpl)
    char = np.polyadd(np.polymul(dc, dpl), np.polymul(nc, npl))
    return top, char


def noise_h2_of(plant, controller) -> float:
    """The H2 norm of ``K S = C / (1 + C P)``: the rms of the drive per unit rms of white
    sensor noise (input units per output unit); ``inf`` for an unstable loop.

    ``sqrt(sum_k h_k^2)`` over the impulse response ``h`` of ``K S`` (its direct term
    included): ``sqrt(C W C' + D D')`` of a state-space realisation
    (:func:`scipy.signal.tf2ss`) with ``W`` the controllability Gramian, the solution of the
    discrete Lyapunov equation ``W = A W A' + B B'`` (:func:`scipy.linalg.solve_discrete_lyapunov`;
    what ``control.system_norm`` computes, without importing python-control on the tuning's
    path).  The drive noise of a design is ``noise_std * noise_h2_of(plant, design)``.
    """
    from scipy.linalg import solve_discrete_lyapunov
    from scipy.signal import tf2ss

    controller = _controller(controller)
    _common_ts(plant, controller)  # the sampling periods must agree
    top, char = noise_tf_of(plant, controller)
    top, char = np.trim_zeros(top, "f"), np.trim_zeros(char, "f")
    if char.size == 1:  # a static gain
        return float(abs(top[-1] / char[0])) if top.size else 0.0
    if not _stable(np.roots(char)):
        return float("inf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        A, B, C, D = tf2ss(top, char)
        W = solve_discrete_lyapunov(A, B @ B.T)
        v2 = float((C @ W @ C.T + D @ D.T)[0, 0])
    return math.sqrt(v2) if math.isfinite(v2) and v2 >= 0 else float("inf")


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
