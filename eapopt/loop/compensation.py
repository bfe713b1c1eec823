"""The hysteresis compensator: the inverse Prandtl-Ishlinskii operator between the PID and the drive.

The PID computes ``v``, the input the linear part ``G`` should see; the compensator drives
``u = Gamma^-1[v]`` (the closed-form inverse of :mod:`eapopt.models.hysteresis`), so that a
plant whose hysteresis is ``Gamma`` sees ``Gamma[u] = v``.  The drive limits act on ``u``, the
real drive.  Because ``Gamma`` is increasing, ``Gamma[clip(u, u_min, u_max)] =
clip(v, v_min, v_max)`` with ``v_min = Gamma_k(u_min)`` and ``v_max = Gamma_k(u_max)`` the values
``Gamma`` would take this sample at the limits: the saturation, seen from the PID, is a clip
whose limits move with the hysteresis state.  The PID law (:func:`eapopt.loop.pid.pid_step`)
therefore runs unchanged with those limits, and its anti-windup acts on what the real drive
delivers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from eapopt.errors import DesignError
from eapopt.models.hysteresis import PIOperator

__all__ = ["HysteresisCompensator", "CompensatorState"]


class CompensatorState(NamedTuple):
    """The play states of ``Gamma`` and of its inverse after the last sample."""

    forward: np.ndarray
    inverse: np.ndarray


@dataclass(frozen=True)
class HysteresisCompensator:
    """The inverse of a PI operator, placed between the PID and the drive (module docstring).

    Parameters
    ----------
    operator : PIOperator
        The hysteresis to compensate (a Hammerstein model's ``operator``).

    Attributes
    ----------
    operator : PIOperator
        The compensated hysteresis ``Gamma``.
    inverse : PIOperator
        Its closed-form inverse.
    """

    operator: PIOperator
    inverse: PIOperator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.operator, PIOperator):
            raise DesignError("a hysteresis compensator needs a PIOperator (a Hammerstein model's operator)")
        object.__setattr__(self, "inverse", self.operator.inverse())

    def initial_state(self) -> CompensatorState:
        """Rest: every play state zero."""
        return CompensatorState(np.zeros(self.operator.n_plays), np.zeros(self.inverse.n_plays))

    def limits(self, state: CompensatorState, u_min: float, u_max: float) -> tuple[float, float]:
        """``(v_min, v_max)``: what ``Gamma`` would deliver this sample at the drive limits.

        Parameters
        ----------
        state : CompensatorState
            The states after the previous sample.
        u_min, u_max : float
            The drive limits (infinite for none).
        """
        lo = self.operator.step(state.forward, u_min)[1] if np.isfinite(u_min) else u_min
        hi = self.operator.step(state.forward, u_max)[1] if np.isfinite(u_max) else u_max
        return lo, hi

    def fixed_limits(self, u_min: float, u_max: float) -> tuple[float, float, bool]:
        """``(v_min, v_max, exact)``: limits of the PID output that hold from rest whatever the history.

        With every input inside ``[u_min, u_max]`` (the limited drive), a play of threshold
        ``r`` sits at exactly ``u_max - r`` when the drive is at ``u_max`` if ``r <= u_max``
        (and at ``u_min + r`` at ``u_min`` if ``r <= -u_min``): :meth:`limits` is then the same
        every sample, the compensated loop seen from the PID is the linear part with a fixed clip
        at ``(v_min, v_max)``, and ``exact`` is true.  Otherwise ``(v_min, v_max)`` are the
        tightest values :meth:`limits` can take (the worst case over the play states the drive
        can reach from rest).

        Parameters
        ----------
        u_min, u_max : float
            The drive limits (infinite for none), with ``u_min <= 0 <= u_max``.
        """
        r = np.asarray(self.operator.thresholds)
        w = np.asarray(self.operator.weights)
        lo = hi = None
        exact = True
        if np.isfinite(u_max):
            a, b = u_max - r, np.maximum(u_max - r, 0.0)
            hi = float(np.sum(np.minimum(w * a, w * b)))
            exact &= bool(np.all(r <= u_max))
        if np.isfinite(u_min):
            a, b = np.minimum(u_min + r, 0.0), u_min + r
            lo = float(np.sum(np.maximum(w * a, w * b)))
            exact &= bool(np.all(r <= -u_min))
        return (u_min if lo is None else lo), (u_max if hi is None else hi), exact

    def request(self, state: CompensatorState, v: float) -> float:
        """The drive ``Gamma^-1[v]`` would ask for this sample (the state is not advanced).

        Parameters
        ----------
        state : CompensatorState
            The states after the previous sample.
        v : float
            The PID's output before the limits.
        """
        return self.inverse.step(state.inverse, v)[1]

    def drive(self, state: CompensatorState, v: float, u_min: float, u_max: float) -> tuple[float, CompensatorState]:
        """``(u, new state)``: the drive for the (limited) PID output ``v`` and the states after it.

        Parameters
        ----------
        state : CompensatorState
            The states after the previous sample.
        v : float
            The PID's output within :meth:`limits`.
        u_min, u_max : float
            The drive limits (rounding never takes ``u`` past them).
        """
        zi, u = self.inverse.step(state.inverse, v)
        u = min(max(u, u_min), u_max)
        zf, _ = self.operator.step(state.forward, u)
        return u, CompensatorState(zf, zi)
