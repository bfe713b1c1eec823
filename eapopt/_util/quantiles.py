"""Quantiles of the normal and chi-square distributions, from ``scipy.special``.

``scipy.stats`` costs half a second to import; the tests of identification need two of its
quantiles only, and ``scipy.special`` has both: the normal quantile is ``ndtri`` and the
chi-square quantile with ``k`` degrees of freedom is ``2 gammaincinv(k / 2, q)``.
"""

from __future__ import annotations

from scipy.special import gammaincinv, ndtri

__all__ = ["chi2_quantile", "normal_quantile"]


def chi2_quantile(q: float, dof: float) -> float:
    """The ``q`` quantile of the chi-square distribution with ``dof`` degrees of freedom.

    Parameters
    ----------
    q : float
        Probability, in (0, 1).
    dof : float
        Degrees of freedom, > 0.

    Returns
    -------
    float
        ``x`` with ``P(X <= x) = q``, as ``scipy.stats.chi2.ppf(q, dof)``.
    """
    return float(2.0 * gammaincinv(0.5 * float(dof), float(q)))


def normal_quantile(q: float) -> float:
    """The ``q`` quantile of the standard normal distribution (``scipy.stats.norm.ppf``).

    Parameters
    ----------
    q : float
        Probability, in (0, 1).

    Returns
    -------
    float
        ``z`` with ``P(Z <= z) = q``.
    """
    return float(ndtri(float(q)))
