"""The ``eapopt`` command line: argument parsing only.

Each subcommand lives in ``eapopt/commands/<name>.py`` with two functions,
``add_parser(subparsers)`` and ``run(args) -> int``; they load inputs, call the
public API and write outputs.  User errors (:class:`eapopt.EapoptError`) print one
line ``eapopt: error: ...`` and exit with status 2, with no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

from eapopt import __version__
from eapopt.errors import EapoptError

#: Subcommands in the order ``--help`` lists them.
SUBCOMMANDS = ("fit", "experiment", "problem", "design", "simulate", "tune", "compare", "rig", "reproduce",
               "export", "paper-check", "tradeoff", "batch", "verify", "app")


class _Parser(argparse.ArgumentParser):
    """argparse with exit status 2 and a one-line message for usage errors."""

    def error(self, message: str) -> None:  # noqa: D401
        m = _OUT_OF_RANGE.match(message)
        if m:  # a number outside its option's range (eapopt.commands._numbers): the error of a bad value
            raise EapoptError(f"{m.group(1)} {m.group(2)}")
        sys.stderr.write(f"eapopt: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(2)


#: argparse's message for a value an option's type refused as outside its range.
_OUT_OF_RANGE = re.compile(r"^argument (\S+): (must be .*)$")


def _load(name: str):
    return importlib.import_module(f".commands.{name.replace('-', '_')}", __package__)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser: every subcommand registered, or only the subcommand ``only``.

    Parameters
    ----------
    only : str, optional
        A name of :data:`SUBCOMMANDS`: register (and import) that subcommand alone, for a
        command line that names it; None (or an unknown name) registers them all.
    """
    parser = _Parser(
        prog="eapopt",
        description="Identification, PID + anti-windup design and NLP tuning for smart-material actuators.",
    )
    parser.add_argument("--version", action="version", version=f"eapopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in (only,) if only in SUBCOMMANDS else SUBCOMMANDS:
        try:
            mod = _load(name)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.endswith(name.replace("-", "_")):
                continue  # subcommand not built yet
            raise
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)  # `eapopt fit ...` imports the fit command only
    try:
        args = parser.parse_args(argv)
    except EapoptError as exc:  # an option's value out of its range, found while parsing
        sys.stderr.write(f"eapopt: error: {exc}\n")
        return 2
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    from eapopt._util.termination import exit_status, signals_as_interrupt

    try:
        with signals_as_interrupt():  # SIGTERM, SIGHUP: the clean-up of Ctrl-C, then 128 + the signal
            return int(args.run(args) or 0)
    except EapoptError as exc:
        sys.stderr.write(f"eapopt: error: {exc}\n")
        return 2
    except BrokenPipeError:  # output piped into `head` and the like
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except KeyboardInterrupt as exc:
        why = f" by {exc}" if getattr(exc, "signum", None) else ""
        sys.stderr.write(f"eapopt: interrupted{why}\n")
        return exit_status(exc)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
