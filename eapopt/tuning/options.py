"""The options of :func:`eapopt.tune`, grouped: the multi-start search, the NLP solver, the
final verification.

Each group is a frozen dataclass whose fields are checked when it is built
(:class:`~eapopt.errors.TuningError` naming the field).  ``tune``, ``eapopt tune`` and the
sweeps take the three objects; ``tune`` also takes any field as a keyword of its own
(``tune(p, n_sobol=64)`` is ``tune(p, search=SearchOptions(n_sobol=64))``), so that a script
names only what it changes.  :func:`split_options` does that mapping, in one place.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

import numpy as np

from eapopt._util.numeric_range import SEED_RANGE, NumberRange, checked_number
from eapopt.errors import TuningError

__all__ = ["SearchOptions", "NLPSolverOptions", "VerificationOptions", "split_options", "check_tune_options"]

NLP_SOLVERS = ("slsqp", "ipopt")


def _count(what: str, v, low: int = 1) -> int | None:
    """A whole number >= ``low`` (or None), else a TuningError naming ``what``."""
    return checked_number(v, what, TuningError, NumberRange(low, integer=True), allow_none=True)


@dataclass(frozen=True)
class SearchOptions:
    """The multi-start search of :func:`eapopt.tune` (:mod:`eapopt.tuning.starts`, :mod:`eapopt.tuning.search`).

    Attributes
    ----------
    n_random : int
        Random points screened (half uniform in the bounds, half log-normal around the paper design).
    n_sobol : int
        Scrambled-Sobol points screened in the log of the gain box (also the zoom's size), in a
        space of up to four free variables; in a larger one (PIDF: five) the same points per
        axis (:func:`~eapopt.tuning.screen.sobol_count`: 1,024 for 256 over five).
    n_starts : int
        How many of the best screened starts the NLP refines, besides the previous structure's
        optimum and the paper design.
    starts : tuple of dict
        Extra starting gains (a ``"label"`` key names one).
    classical_starts : bool
        Screen the classical starts (SIMC, AMIGO, loop shaping at a crossover).
    convex_start : bool
        Add the convex loop-shaping design (cvxpy).
    seed : int
        Seed of the random and Sobol points.
    max_solves : int
        The most NLP solves from each start (every continuation step of the settling oracle counts).
    pattern_iter : int
        The most iterations of each exact pattern search (before the NLP; a quarter after; 0: none).
    time_budget_s : float or None
        A wall-time cap (None: none, so that the result does not depend on the machine's load).
    """

    n_random: int = 6
    n_sobol: int = 256
    n_starts: int = 2
    starts: tuple = ()
    classical_starts: bool = True
    convex_start: bool = False
    seed: int = 0
    max_solves: int = 8
    pattern_iter: int = 24
    time_budget_s: float | None = None

    def __post_init__(self):
        for name, low in (("n_random", 0), ("n_sobol", 0), ("n_starts", 1), ("max_solves", 1), ("pattern_iter", 0)):
            v = getattr(self, name)
            if v is None:
                raise TuningError(f"{name} must be a whole number >= {low}, got None")
            object.__setattr__(self, name, _count(name, v, low))
        object.__setattr__(self, "seed", checked_number(self.seed, "seed", TuningError, SEED_RANGE))
        try:
            starts = tuple(dict(s) for s in (self.starts or ()))
        except (TypeError, ValueError):
            raise TuningError(f"starts must be a sequence of dicts of gains, got {self.starts!r}") from None
        object.__setattr__(self, "starts", starts)
        t = self.time_budget_s
        if t is not None:  # inf: no cap, as None
            object.__setattr__(self, "time_budget_s", None if t == math.inf else checked_number(
                t, "time_budget_s (seconds)", TuningError, NumberRange(0.0, low_open=True)))

    @property
    def wall_budget_s(self) -> float:
        """The wall-time cap in seconds (inf without one)."""
        return math.inf if self.time_budget_s is None else self.time_budget_s

    def to_dict(self) -> dict[str, Any]:
        return asdict(self) | {"starts": [dict(s) for s in self.starts]}


@dataclass(frozen=True)
class NLPSolverOptions:
    """The NLP solver of every refinement.

    Attributes
    ----------
    nlp_solver : {"slsqp", "ipopt"}
        SLSQP with CasADi's exact first derivatives, or IPOPT.
    nlp_max_iter : int or None
        Iteration limit of each solve (None: 30 per settling oracle, 80 otherwise).
    """

    nlp_solver: str = "slsqp"
    nlp_max_iter: int | None = None

    def __post_init__(self):
        if self.nlp_solver not in NLP_SOLVERS:
            raise TuningError(f"unknown NLP solver {self.nlp_solver!r}; use slsqp or ipopt")
        object.__setattr__(self, "nlp_max_iter", _count("the NLP iteration limit", self.nlp_max_iter))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class VerificationOptions:
    """What the final verification returns besides the verified design.

    Attributes
    ----------
    compromise : bool
        Without a verified feasible design, return the best compromise (``success=False``)
        instead of raising :class:`~eapopt.errors.InfeasibleError`.
    with_limit : bool
        Also compute the physical limit of every scenario (LPs; an LP that ends without a
        certificate leaves that scenario's limit NaN, the design stays).
    """

    compromise: bool = False
    with_limit: bool = False

    def __post_init__(self):
        for name in ("compromise", "with_limit"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise TuningError(f"{name} must be True or False, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_GROUPS = (("search", SearchOptions), ("solver", NLPSolverOptions), ("verification", VerificationOptions))


def split_options(search: SearchOptions | None = None, solver: NLPSolverOptions | None = None,
                  verification: VerificationOptions | None = None, **fields_given: Any
                  ) -> tuple[SearchOptions, NLPSolverOptions, VerificationOptions]:
    """The three option objects: the given ones (default ones where None), with any field given
    by name (``n_sobol=64``) replaced in its group.

    Parameters
    ----------
    search, solver, verification : optional
        The option objects (a dict of their fields is accepted too).
    **fields_given
        Fields of any of the three classes, by name.

    Raises
    ------
    TuningError
        An unknown field name, an object of the wrong class, or a bad value.
    """
    given = {"search": search, "solver": solver, "verification": verification}
    out = []
    rest = dict(fields_given)
    for key, cls in _GROUPS:
        obj = given[key]
        if obj is None:
            obj = cls()
        elif isinstance(obj, Mapping):
            obj = _from_mapping(cls, obj, key)
        elif not isinstance(obj, cls):
            raise TuningError(f"{key} must be a {cls.__name__}, got {type(obj).__name__}")
        names = {f.name for f in fields(cls)}
        mine = {k: rest.pop(k) for k in list(rest) if k in names}
        out.append(replace(obj, **mine) if mine else obj)
    if rest:
        known = sorted(f.name for _k, cls in _GROUPS for f in fields(cls))
        raise TuningError(f"unknown tuning option(s) {', '.join(sorted(rest))}; known: {', '.join(known)}")
    return out[0], out[1], out[2]


def _from_mapping(cls, values: Mapping, key: str):
    names = {f.name for f in fields(cls)}
    bad = sorted(set(values) - names)
    if bad:
        raise TuningError(f"unknown {key} option(s) {', '.join(bad)}; known: {', '.join(sorted(names))}")
    return cls(**dict(values))


def check_tune_options(tune_options: Mapping[str, Any]) -> None:
    """Check the option part of a sweep's ``tune_options`` (the option objects under ``search``,
    ``solver``, ``verification`` and any of their fields by name) before any task starts; the
    other keys are :func:`eapopt.tune`'s own (``bounds``, ``structure``...).

    Parameters
    ----------
    tune_options : dict
        Keyword arguments of :func:`eapopt.tune`.

    Raises
    ------
    TuningError
        An unknown keyword, a bad option object or field value.
    """
    import inspect

    from eapopt.tuning.solve import tune

    names = {f.name for _k, cls in _GROUPS for f in fields(cls)} | {k for k, _c in _GROUPS}
    own = {k for k, p in inspect.signature(tune).parameters.items() if p.kind is not p.VAR_KEYWORD}
    unknown = sorted(set(tune_options) - names - own)
    if unknown:
        raise TuningError(f"unknown tune option(s) {', '.join(unknown)}; known: {', '.join(sorted(names | own))}")
    split_options(**{k: v for k, v in tune_options.items() if k in names})
