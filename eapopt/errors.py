"""Typed exceptions of eapopt.

Every error a user can cause by a bad input derives from :class:`EapoptError`; its
message is one line that names the problem and where it is.  The CLI prints
``eapopt: error: <message>`` and exits with status 2 for these, without a traceback.
"""

from __future__ import annotations

__all__ = [
    "EapoptError",
    "DataError",
    "ModelError",
    "DesignError",
    "ProblemError",
    "IdentificationError",
    "TuningError",
    "InfeasibleError",
    "ExecutorError",
    "SweepError",
    "OutputError",
    "ResourceError",
    "SimulationOverflowError",
]


class EapoptError(ValueError):
    """Base class of all user-facing eapopt errors."""


class DataError(EapoptError):
    """Input/output data that cannot be used (missing columns, NaN, non-uniform time...)."""


class ModelError(EapoptError):
    """A model that is malformed, unstable where stability is needed, or of the wrong kind."""


class DesignError(EapoptError):
    """A controller design request or a design file that cannot be honoured."""


class ProblemError(EapoptError):
    """A problem file (TOML) with unknown keys, wrong types or missing fields."""


class IdentificationError(EapoptError):
    """An identification request that cannot be carried out (orders, excitation...)."""


class TuningError(EapoptError):
    """A tuning request that cannot be carried out (objective, bounds, band...)."""


class InfeasibleError(TuningError):
    """A tuning or design problem with no design found, or none possible.

    ``proven`` tells the two apart: True when no design can exist (an analytic argument or
    an LP certificate, given in the message); False when the search found none within its
    budget (the message then says so, with the best compromise and what to relax).
    """

    def __init__(self, message: str = "", *, proven: bool = True):
        super().__init__(message)
        self.proven = bool(proven)


class ExecutorError(EapoptError):
    """A sweep backend that cannot be used (worker count, dask not installed, no scheduler answering)."""


class OutputError(EapoptError):
    """An output location that cannot be written, or that would overwrite one of the run's inputs."""


class ResourceError(EapoptError):
    """A request whose work would need more memory than the machine has, or values a double cannot carry."""


class SimulationOverflowError(DesignError):
    """A closed-loop simulation whose signals leave what a double carries partway through the horizon.

    An unstable loop (or huge gains) run over a long horizon grows until a signal is inf or nan, or
    beyond :data:`eapopt._util.double_range.MAX_COEFFICIENT` (1e150, whose square a double still holds,
    so that every metric stays finite); :func:`eapopt.loop.simulation.simulate` raises this instead of
    returning such a response.

    Attributes
    ----------
    signal : str
        The first signal that overflowed (``"y"``, ``"u"``, ...).
    sample : int
        The first sample at which a signal overflowed.
    t_s : float
        Its time (s).
    result : SimResult or None
        The whole simulated response (inf/nan from ``sample`` on), for callers that count the
        divergence as a failure instead of refusing it.
    """

    def __init__(self, message: str = "", *, signal: str = "", sample: int = -1, t_s: float = float("nan"),
                 result=None):
        super().__init__(message)
        self.signal = signal
        self.sample = int(sample)
        self.t_s = float(t_s)
        self.result = result


class SweepError(EapoptError):
    """A sweep request that cannot be carried out (vary range, data folder, output folder...)."""
