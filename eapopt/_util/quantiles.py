"""Quantiles of the normal and chi-square distributions, in the standard library's ``math``.

The residual tests of every fit need two quantiles (normal and chi-square).  ``scipy.stats`` costs
half a second to import and ``scipy.special`` a third of one (its array-API layer), which is most
of what ``eapopt fit --quiet`` would spend importing, so both are computed here from ``math``:

* the normal quantile inverts ``Phi(z) = erfc(-z / sqrt 2) / 2`` (``math.erfc``) by Halley's
  method from Acklam's rational approximation;
* the chi-square quantile with ``k`` degrees of freedom is ``2 x`` with ``P(k/2, x) = q``, ``P``
  the regularised lower incomplete gamma function (series below ``a + 1``, Lentz's continued
  fraction above; Numerical Recipes, 3rd ed., 6.2), inverted by safeguarded Newton steps on the
  logarithm of the smaller tail from the Wilson-Hilferty approximation.

Both agree with ``scipy.stats.norm.ppf`` / ``scipy.stats.chi2.ppf`` to about 1e-14 relative over
probabilities from 1e-100 to 1 - 1e-10 and 0.1 to 1e5 degrees of freedom (``tests/test_numerics.py``).
"""

from __future__ import annotations

import math

__all__ = ["chi2_quantile", "normal_quantile"]

_EPS = 1e-16
_ACKLAM_A = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
             1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00)
_ACKLAM_B = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
             6.680131188771972e+01, -1.328068155288572e+01)
_ACKLAM_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
             -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00)
_ACKLAM_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)


def _check_probability(q: float) -> float:
    q = float(q)
    if not 0.0 < q < 1.0:
        raise ValueError(f"a probability in (0, 1) is needed, got {q!r}")
    return q


def _normal_cdf(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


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
    q = _check_probability(q)
    a, b, c, d = _ACKLAM_A, _ACKLAM_B, _ACKLAM_C, _ACKLAM_D
    if q < 0.02425 or q > 1 - 0.02425:
        t = math.sqrt(-2.0 * math.log(min(q, 1.0 - q)))
        z = ((((((c[0] * t + c[1]) * t + c[2]) * t + c[3]) * t + c[4]) * t + c[5])
             / ((((d[0] * t + d[1]) * t + d[2]) * t + d[3]) * t + 1.0))
        z = z if q < 0.5 else -z
    else:
        s = q - 0.5
        t = s * s
        z = ((((((a[0] * t + a[1]) * t + a[2]) * t + a[3]) * t + a[4]) * t + a[5]) * s
             / (((((b[0] * t + b[1]) * t + b[2]) * t + b[3]) * t + b[4]) * t + 1.0))
    for _ in range(3):  # Halley's method on Phi(z) - q; the residual is taken on the smaller tail
        e = (_normal_cdf(z) - q) if q < 0.5 else ((1.0 - q) - _normal_cdf(-z))
        u = e * math.sqrt(2.0 * math.pi) * math.exp(0.5 * z * z)
        z -= u / (1.0 + 0.5 * z * u)
    return z


def _incomplete_gamma(a: float, x: float) -> tuple[float, float]:
    """``(P(a, x), Q(a, x))``, the regularised incomplete gamma functions (a > 0, x >= 0).

    Each is computed directly where it is the smaller one, so that neither loses its digits to
    ``1 - the other``.
    """
    if x <= 0.0:
        return 0.0, 1.0
    front = math.exp(-x + a * math.log(x) - math.lgamma(a))
    if x < a + 1.0:
        term = total = 1.0 / a
        n = a
        for _ in range(100_000):
            n += 1.0
            term *= x / n
            total += term
            if abs(term) < abs(total) * _EPS:
                break
        p = min(total * front, 1.0)
        return p, 1.0 - p
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 100_000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    qq = min(front * h, 1.0)
    return 1.0 - qq, qq


def chi2_quantile(q: float, dof: float) -> float:
    """The ``q`` quantile of the chi-square distribution with ``dof`` degrees of freedom.

    Parameters
    ----------
    q : float
        Probability, in [1e-100, 1).
    dof : float
        Degrees of freedom, > 0.

    Returns
    -------
    float
        ``x`` with ``P(X <= x) = q``, as ``scipy.stats.chi2.ppf(q, dof)``.
    """
    q = _check_probability(q)
    if q < 1e-100:
        raise ValueError(f"chi-square quantiles are computed for probabilities >= 1e-100, got {q!r}")
    k = float(dof)
    if not (k > 0.0 and math.isfinite(k)):
        raise ValueError(f"degrees of freedom must be positive and finite, got {dof!r}")
    a = 0.5 * k
    z = normal_quantile(q)
    wh = 1.0 - 2.0 / (9.0 * k) + z * math.sqrt(2.0 / (9.0 * k))
    x = 0.5 * k * wh ** 3 if wh > 0 else 0.0
    small = math.exp((math.log(q) + math.log(a) + math.lgamma(a)) / a)  # P(a, x) ~ x^a / (a Gamma(a))
    if x <= 0.0 or x < small < 0.1 * a:  # Wilson-Hilferty fails in the far lower tail
        x = small
    upper = q > 0.5  # solve on the smaller tail, in logarithms: log Q(a, x) = log(1 - q) there
    target = math.log1p(-q) if upper else math.log(q)
    lo, hi = 0.0, math.inf
    for _ in range(200):
        p_low, p_up = _incomplete_gamma(a, x)
        tail = p_up if upper else p_low
        if tail <= 0.0:
            error = math.inf if upper else -math.inf
        else:
            error = (target - math.log(tail)) if upper else (math.log(tail) - target)
        if error < 0:
            lo = x
        else:
            hi = x
        if tail > 0.0 and x > 0.0:  # |d log(tail) / dx| = density / tail, formed in logarithms
            slope = math.exp(min((a - 1.0) * math.log(x) - x - math.lgamma(a) - math.log(tail), 700.0))
        else:
            slope = 0.0
        x_new = x - error / slope if slope > 0 and math.isfinite(error) else math.nan
        if not (lo < x_new < hi):  # outside the bracket: bisect (or grow it)
            x_new = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * max(x, lo, 1e-300)
        if abs(x_new - x) <= 4 * _EPS * x_new:
            x = x_new
            break
        x = x_new
    return 2.0 * x
