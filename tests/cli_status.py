"""The exit status of ``eapopt.cli.main`` for a test, whether it returns it or argparse exits."""

from eapopt.cli import main


def exit_code(argv) -> int:
    """main's status, whether it returns it or argparse exits."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)
