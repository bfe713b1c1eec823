"""Shared argument handling of the subcommands: models and problem scenarios."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

from eapopt._util.resources import model_file
from eapopt.commands._numbers import positive, whole
from eapopt.errors import EapoptError

if TYPE_CHECKING:  # the subcommands import the library inside run(): `eapopt --help` stays fast
    from eapopt.models.polynomial import PolynomialModel


def model_arg(value: str | None, default: PolynomialModel | None = None, *, command: str = "",
              hysteresis: bool = False) -> PolynomialModel:
    """``--model``: a model JSON path or the name of a shipped model (``paper-eq3``, ``paper-eq2``).

    Without ``--model`` the ``default`` (the problem's plant), else the shipped ``paper-eq3``.
    Names are the files of ``problems/models/``, the same names a problem file's
    ``[plant] model = ...`` accepts.  A Hammerstein model is refused in one line unless
    ``hysteresis`` (the command simulates the loop through it).
    """
    from eapopt.models.polynomial import load_model, load_model_or_name

    if value is None:
        model = default if default is not None else load_model(model_file("paper-eq3"))
    else:
        model = load_model_or_name(value)
    return model if hysteresis else linear_only(model, command, value)


def linear_part(model):
    """``G``: a Hammerstein model's linear part, or a linear model itself."""
    return getattr(model, "linear", model)


def hysteresis_note(model, designs) -> str | None:
    """What the margins of a loop with a Hammerstein plant are (None for a linear plant)."""
    from eapopt.models.hysteresis import is_hammerstein

    if not is_hammerstein(model):
        return None
    own = [d.label for d in designs if d.compensator is not None and d.compensator == model.operator]
    other = [d.label for d in designs if d.compensator is not None and d.compensator != model.operator]
    bare = [d.label for d in designs if d.compensator is None]
    parts = []
    if own:
        parts.append(f"{', '.join(own)}: the compensated loop, exactly (its compensator is the model's inverse)")
    if other:
        parts.append(f"{', '.join(other)}: approximately (its compensator is not this model's inverse)")
    if bare:
        parts.append(f"{', '.join(bare)}: approximately (no compensator: the hysteresis's slope lies between "
                     f"{model.operator.initial_slope:.3g} and {model.operator.final_slope:.3g} of G's)")
    return ("note: the plant is a Hammerstein model; the loop is simulated through its hysteresis and the margins "
            "are those of C G, its linear part - " + "; ".join(parts))


#: Why a command's method needs a linear plant, by command (said when it is handed a Hammerstein model).
_WHY_LINEAR = {
    "design --method paper": "the pole-cancellation design cancels poles of G's transfer function with the PID's "
                             "zeros, and a hysteresis operator ahead of G has no transfer function",
    "design --method convex": "the convex design shapes the frequency response of C G, and a hysteresis operator "
                              "ahead of G has none",
    "problem new": "a problem's plant sets the bounds, margins and designs from G's transfer function, which a "
                   "hysteresis operator ahead of G has not",
    "rig": "the virtual rig runs a linear plant and its noise model",
}


def linear_only(model, command: str, source: str | None = None):
    """``model`` when it is linear; a one-line error saying why ``eapopt COMMAND`` does not take a
    Hammerstein model (its methods need G's transfer function, which a hysteresis operator ahead of G
    does not have)."""
    from eapopt.models.hysteresis import is_hammerstein

    if not is_hammerstein(model):
        return model
    from eapopt.errors import ModelError

    why = _WHY_LINEAR.get(command, "it works on linear plants")
    raise ModelError(f"{source or 'the model'} is a Hammerstein model (a hysteresis operator ahead of G); "
                     f"eapopt {command or 'this command'} does not apply: {why}; give the model of G (its "
                     "\"hysteresis\" object removed) to design for the compensated loop, and simulate or compare "
                     "the design on the Hammerstein model")


def load_problem_arg(problem_path: str | None):
    """``--problem``: a problem file, default the shipped ``problems/paper.toml``."""
    from eapopt.problem.problem_file import default_problem_path, load_problem

    return load_problem(problem_path or default_problem_path("paper"))


def problem_scenarios(problem_path: str | None, names: Sequence[str] | None = None):
    """(problem, scenarios) of a problem file (default ``problems/paper.toml``), optionally selected."""
    prob = load_problem_arg(problem_path)
    scen = tuple(prob.scenarios)
    if names:
        known = {s.name: s for s in scen}
        missing = [n for n in names if n not in known]
        if missing:
            raise EapoptError(
                f"unknown scenario(s) {', '.join(missing)} (the problem has: {', '.join(known)})"
            )
        scen = tuple(known[n] for n in names)
    return prob, scen


def robust_source(robust, family: bool, model_path: str | None, problem=None):
    """(fit, description) of ``--robust``: the model file's covariance and alternatives when it has them.

    The model file is ``model_path`` (``--model``), else the file the problem's ``[plant] path``
    names (a fitted model, as ``problem new`` writes it).  ``fit`` is None when the named family
    is to be used (``--family``, no model file, or a file without covariance); the description
    says which set it is, and when the file has no alternatives, that the data separated the
    minima (only one exists).
    """
    from eapopt.errors import TuningError

    if not model_path and problem is not None and getattr(problem.plant, "path", None) is not None:
        model_path = str(problem.plant.path)

    if not robust or family or not model_path or not str(model_path).lower().endswith(".json"):
        return None, "named family"
    from eapopt.tuning.robust import load_model_covariance

    try:
        cov = load_model_covariance(model_path)
    except TuningError as exc:
        if "no parameter covariance" in str(exc):
            return None, "named family (the model file has no covariance)"
        raise
    n_alt = sum(1 for a in cov.alternatives if a.model.is_stable())
    alt = (f"its {n_alt} stable alternative minima and " if n_alt else
           "no alternatives (the data separated the minima: only one exists), so ")
    return cov, f"fit in {model_path}: the nominal model, {alt}draws from its parameter covariance"


def add_executor_args(p, *, sweep: bool = True) -> None:
    """``--workers N`` / ``--scheduler ADDRESS`` / ``--connect-timeout S`` of the sweeps (eapopt._util.executor)."""
    default = "the CPU count" if sweep else "1 (in this process)"
    p.add_argument("--workers", type=whole(1), metavar="N",
                   help=f"local worker processes (default {default}; 1 = serial)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a dask scheduler, e.g. tcp://HOST:8786 (default $EAPOPT_SCHEDULER when --workers is "
                        "not given); needs pip install 'eapopt[distributed]'")
    p.add_argument("--connect-timeout", type=positive(), default=10.0, metavar="S",
                   help="how long to wait for the scheduler (default 10 s)")


def executor_arg(args, *, sweep: bool = True):
    """The executor of ``--workers``/``--scheduler`` (eapopt._util.executor.make_executor; dask imported only here)."""
    from eapopt._util.executor import make_executor

    if not args.connect_timeout > 0:
        raise EapoptError(f"--connect-timeout must be positive, got {args.connect_timeout:g}")
    return make_executor(args.workers, args.scheduler, default=None if sweep else 1, timeout_s=args.connect_timeout)
