"""Shared argument handling of the subcommands: models and problem scenarios."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

from eapopt._util.resources import model_file
from eapopt.commands._numbers import positive, whole
from eapopt.errors import EapoptError

if TYPE_CHECKING:  # the subcommands import the library inside run(): `eapopt --help` stays fast
    from eapopt.models.polynomial import PolynomialModel


def model_arg(value: str | None, default: PolynomialModel | None = None, *, command: str = "") -> PolynomialModel:
    """``--model``: a model JSON path or the name of a shipped model (``paper-eq3``, ``paper-eq2``).

    Without ``--model`` the ``default`` (the problem's plant), else the shipped ``paper-eq3``.
    Names are the files of ``problems/models/``, the same names a problem file's
    ``[plant] model = ...`` accepts.
    """
    from eapopt.models.polynomial import load_model, load_model_or_name

    if value is None:
        model = default if default is not None else load_model(model_file("paper-eq3"))
    else:
        model = load_model_or_name(value)
    return linear_only(model, command, value)


def linear_only(model, command: str, source: str | None = None):
    """``model`` when it is linear; a one-line error saying why ``eapopt COMMAND`` does not take a
    Hammerstein model (its methods need G's transfer function, which a hysteresis operator ahead of G
    does not have)."""
    from eapopt.models.hysteresis import is_hammerstein

    if not is_hammerstein(model):
        return model
    from eapopt.errors import ModelError

    raise ModelError(f"{source or 'the model'} is a Hammerstein model (a hysteresis operator ahead of G); "
                     f"eapopt {command or 'this command'} works on linear plants: give the model of G (its "
                     "\"hysteresis\" object removed) to design for the compensated loop")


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


def robust_source(robust, family: bool, model_path: str | None):
    """(fit, description) of ``--robust``: the model file's covariance and alternatives when it has them.

    ``fit`` is None when the named family is to be used (``--family``, no model file, or a file
    without covariance); the description says which set it is, and when the file has no
    alternatives, that the data separated the minima (only one exists).
    """
    from eapopt.errors import TuningError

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
