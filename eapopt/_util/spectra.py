"""Welch spectral densities and the periodic cosine windows, without ``scipy.signal``.

The same estimates as ``scipy.signal.csd`` / ``welch`` with ``detrend="constant"``,
``scaling="density"`` and one-sided spectra of real signals: segments of ``nperseg`` samples
every ``nperseg - noverlap``, each with its mean removed and windowed, ``conj(X) Y`` scaled by
``1 / (fs sum w^2)``, doubled except at DC (and Nyquist for an even length), averaged.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["cosine_window", "cross_spectral_density", "WINDOWS"]

#: The cosine-sum windows by name: ``w(n) = sum_k (-1)^k c_k cos(2 pi k n / N)``.
WINDOWS = {
    "hann": (0.5, 0.5),
    "blackmanharris": (0.35875, 0.48829, 0.14128, 0.01168),
}


def cosine_window(name: str, n: int) -> np.ndarray:
    """The periodic window ``name`` of ``n`` samples (``scipy.signal.get_window(name, n)``).

    Parameters
    ----------
    name : {"hann", "blackmanharris"}
        The window (:data:`WINDOWS`).
    n : int
        Its length.

    Returns
    -------
    numpy.ndarray
        The window, periodic (for spectral analysis: the DFT-even form); read-only (one per name
        and length is kept).
    """
    return _window(name, int(n))


@lru_cache(maxsize=16)
def _window(name: str, n: int) -> np.ndarray:
    c = WINDOWS[name]
    x = 2.0 * np.pi * np.arange(int(n)) / max(int(n), 1)
    w = np.zeros(int(n))
    for k, ck in enumerate(c):
        w += (-1) ** k * ck * np.cos(k * x)
    w.setflags(write=False)
    return w


def cross_spectral_density(x, y, fs: float, nperseg: int, noverlap: int,
                           window: str = "hann") -> tuple[np.ndarray, np.ndarray]:
    """Welch's estimate of the cross spectral density ``P_xy`` (``scipy.signal.csd``).

    ``cross_spectral_density(x, x, ...)`` is the power spectral density of ``x``
    (``scipy.signal.welch``), real up to rounding.

    Parameters
    ----------
    x, y : array_like
        Real signals of one length N >= ``nperseg``.
    fs : float
        Sampling frequency (Hz).
    nperseg : int
        Segment length.
    noverlap : int
        Samples shared by consecutive segments (< ``nperseg``).
    window : str
        A name of :data:`WINDOWS`.

    Returns
    -------
    f : numpy.ndarray
        Frequencies (Hz), ``0 .. fs/2``.
    Pxy : numpy.ndarray
        The one-sided cross spectral density (complex; unit of x times unit of y per Hz).
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    step = nperseg - noverlap
    n_seg = (x.size - noverlap) // step
    w = cosine_window(window, nperseg)
    f = np.fft.rfftfreq(nperseg, 1.0 / fs)
    P = np.zeros(f.size, complex)
    same = y is x
    for k in range(n_seg):
        sx = x[k * step: k * step + nperseg]
        X = np.fft.rfft((sx - sx.mean()) * w)
        if same:
            P += (X.conj() * X).real
        else:
            sy = y[k * step: k * step + nperseg]
            P += X.conj() * np.fft.rfft((sy - sy.mean()) * w)
    P *= 1.0 / (fs * float(w @ w) * max(n_seg, 1))
    P[1:] *= 2.0
    if nperseg % 2 == 0:
        P[-1] /= 2.0
    return f, P
