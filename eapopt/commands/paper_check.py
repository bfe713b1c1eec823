"""``eapopt paper-check``: regenerate docs/paper-check.md."""

from __future__ import annotations

import sys

from eapopt.commands._preflight import Paths, preflight


def add_parser(sub) -> None:
    p = sub.add_parser("paper-check", help="recompute every number the paper publishes (docs/paper-check.md)")
    p.add_argument("--out", default=None, help="write the Markdown report here (default: print it)")
    p.set_defaults(run=run)


PATHS = Paths(files=("out",), shipped=("**/*",))


def run(args) -> int:
    preflight(args, PATHS)
    from eapopt._util.files import atomic_write_text
    from eapopt.study.paper_check import paper_check, render_markdown

    text = render_markdown(paper_check())
    if args.out:
        from pathlib import Path

        from eapopt._util.files import ensure_writable_dir

        ensure_writable_dir(Path(args.out).parent)
        atomic_write_text(args.out, text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(text)
    return 0
