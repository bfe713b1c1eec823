"""The options of :func:`~.fitting.fit`, grouped by what they decide.

=====================  ==========================================================================
group                  fields
=====================  ==========================================================================
:class:`CriterionOptions`  what is minimised: ``focus``, ``initial``, ``offsets``, ``bounds``,
                           ``dc_gain_prior``
:class:`StartOptions`      where the solver starts: ``strategies``, ``n_random``, ``seed``
:class:`SolverOptions`     how long it runs: ``max_iter``
:class:`SelectionOptions`  which minimum is returned: ``rank``, ``alpha``
:class:`DiagnosticOptions` what is checked and reported: ``check_excitation``, ``horizon``,
                           ``compute``, ``keep_signals``
=====================  ==========================================================================

:class:`FitOptions` holds one of each; ``fit(data, ..., options=FitOptions(...))``, the sweeps'
``fit_options`` and the command line all take it.  The flat keywords of the groups' fields
(``fit(data, max_iter=50, seed=3)``; ``starts`` for ``strategies``, ``diagnostics`` for ``compute``)
stay accepted and replace the fields they name (:meth:`FitOptions.replace`).  The values are
checked by ``fit`` itself, with one-line :class:`~eapopt.errors.IdentificationError` messages.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any, Mapping, Sequence

from eapopt.errors import IdentificationError

__all__ = ["CriterionOptions", "StartOptions", "SolverOptions", "SelectionOptions", "DiagnosticOptions",
           "FitOptions", "FLAT_NAMES"]


@dataclass(frozen=True)
class CriterionOptions:
    """What the prediction-error criterion is.

    Attributes
    ----------
    focus : {"prediction", "simulation"}
        ``prediction`` minimises the one-step prediction error; ``simulation`` fits the plant by
        the output error first, then the noise model with the plant fixed.
    initial : {"zero", "estimate"}
        Initial conditions: rest before the record, or estimated (free pulses).
    offsets : {"auto", "estimate", "none", "mean", "initial"}
        The operating point removed from u and y before fitting (:mod:`.operating_point`):
        ``auto`` estimates it and removes it when the record is not about the origin.
    bounds : dict or None
        ``{parameter name: (lower, upper)}`` box bounds (None for unbounded).
    dc_gain_prior : (g0, std) or None
        Gaussian prior on the DC gain G(1), added to the criterion.
    """

    focus: str = "prediction"
    initial: str = "zero"
    offsets: str = "auto"
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None
    dc_gain_prior: tuple[float, float] | None = None


@dataclass(frozen=True)
class StartOptions:
    """Where the Gauss-Newton solver starts.

    Attributes
    ----------
    strategies : "auto" or sequence
        Start strategies (``START_STRATEGIES``), PolynomialModel instances or theta vectors;
        ``"auto"``: ``DEFAULT_STARTS``.
    n_random : int or "auto"
        Random perturbations of the best minimum added as starts; ``"auto"``: more when they are
        cheap (:func:`~.fitting.random_restarts`).
    seed : int
        Seed of those perturbations.
    """

    strategies: Sequence[Any] | str = "auto"
    n_random: int | str = "auto"
    seed: int = 0


@dataclass(frozen=True)
class SolverOptions:
    """How long the solver runs.

    Attributes
    ----------
    max_iter : int
        Gauss-Newton iterations per start (a fit stopped there is returned with
        ``solver.success = False``).
    """

    max_iter: int = 200


@dataclass(frozen=True)
class SelectionOptions:
    """Which of the local minima is returned.

    Attributes
    ----------
    rank : {"principle", "validation"}
        Among the minima the data cannot rule out: the physical principle (default) or the best
        mean validation fit.
    alpha : float
        Level of the likelihood-ratio test that decides which minima the data rule out.
    """

    rank: str = "principle"
    alpha: float = 0.05


@dataclass(frozen=True)
class DiagnosticOptions:
    """What is checked before the fit and reported after it.

    Attributes
    ----------
    check_excitation : bool
        Refuse inputs not persistently exciting of the needed order.
    horizon : int
        k of the k-step prediction fit.
    compute : bool
        Compute the covariance, fits, residual tests and identifiability, and the warning of a
        record fitted with ``offsets="none"`` that is not about the origin (False: the bare
        minimum, for inner fits).
    keep_signals : bool
        Keep the measured and simulated signals in ``FitResult.signals`` (for plots).
    """

    check_excitation: bool = True
    horizon: int = 10
    compute: bool = True
    keep_signals: bool = True


#: The flat keyword of every field: ``name -> (group, field)``.
FLAT_NAMES: dict[str, tuple[str, str]] = {
    "focus": ("criterion", "focus"), "initial": ("criterion", "initial"), "offsets": ("criterion", "offsets"),
    "bounds": ("criterion", "bounds"), "dc_gain_prior": ("criterion", "dc_gain_prior"),
    "starts": ("starts", "strategies"), "n_random": ("starts", "n_random"), "seed": ("starts", "seed"),
    "max_iter": ("solver", "max_iter"),
    "rank": ("selection", "rank"), "alpha": ("selection", "alpha"),
    "check_excitation": ("diagnostics", "check_excitation"), "horizon": ("diagnostics", "horizon"),
    "diagnostics": ("diagnostics", "compute"), "keep_signals": ("diagnostics", "keep_signals"),
}

_GROUPS = {"criterion": CriterionOptions, "starts": StartOptions, "solver": SolverOptions,
           "selection": SelectionOptions, "diagnostics": DiagnosticOptions}


@dataclass(frozen=True)
class FitOptions:
    """Every option of a fit, one group each.

    Attributes
    ----------
    criterion : CriterionOptions
        What is minimised.
    starts : StartOptions
        Where the solver starts.
    solver : SolverOptions
        How long it runs.
    selection : SelectionOptions
        Which minimum is returned.
    diagnostics : DiagnosticOptions
        What is checked and reported.
    """

    criterion: CriterionOptions = field(default_factory=CriterionOptions)
    starts: StartOptions = field(default_factory=StartOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)
    selection: SelectionOptions = field(default_factory=SelectionOptions)
    diagnostics: DiagnosticOptions = field(default_factory=DiagnosticOptions)

    def __post_init__(self) -> None:
        for name, cls in _GROUPS.items():
            if not isinstance(getattr(self, name), cls):
                raise IdentificationError(f"FitOptions.{name} must be a {cls.__name__}, "
                                          f"got {type(getattr(self, name)).__name__}")

    def replace(self, **flat: Any) -> "FitOptions":
        """A copy with the fields named by their flat keywords (:data:`FLAT_NAMES`) replaced.

        Parameters
        ----------
        **flat
            ``max_iter=50``, ``seed=3``, ``starts=("arx",)``, ...

        Raises
        ------
        IdentificationError
            A keyword that names no option.
        """
        changes: dict[str, dict[str, Any]] = {}
        for k, v in flat.items():
            if k not in FLAT_NAMES:
                raise IdentificationError(f"unknown fit option {k!r}; the options are {', '.join(FLAT_NAMES)}")
            group, name = FLAT_NAMES[k]
            changes.setdefault(group, {})[name] = v
        return replace(self, **{g: replace(getattr(self, g), **c) for g, c in changes.items()})

    def flat(self) -> dict[str, Any]:
        """The options as flat keywords (every field, the inverse of :meth:`replace`)."""
        return {k: getattr(getattr(self, g), f) for k, (g, f) in FLAT_NAMES.items()}

    def changed(self) -> dict[str, Any]:
        """The flat keywords whose values differ from the defaults (what a sweep records)."""
        default = FitOptions().flat()
        return {k: v for k, v in self.flat().items() if not _same(v, default[k])}

    def to_dict(self) -> dict[str, Any]:
        """The groups as nested plain dicts."""
        return {g: asdict(getattr(self, g)) for g in _GROUPS}

    @classmethod
    def of(cls, options: "FitOptions | Mapping[str, Any] | None" = None, **flat: Any) -> "FitOptions":
        """Options from a :class:`FitOptions`, a mapping of flat keywords or None, then ``flat``.

        Parameters
        ----------
        options : FitOptions, mapping or None
            The base options (None: the defaults).
        **flat
            Flat keywords that replace fields of the base.
        """
        if options is None:
            base = cls()
        elif isinstance(options, FitOptions):
            base = options
        elif isinstance(options, Mapping):
            base = cls().replace(**dict(options))
        else:
            raise IdentificationError(f"fit options must be a FitOptions or a mapping, got {type(options).__name__}")
        return base.replace(**flat) if flat else base


def _same(a: Any, b: Any) -> bool:
    """``a == b`` as one truth value (False where the comparison is not one: arrays, models)."""
    if a is b:
        return True
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False
