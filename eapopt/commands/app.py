"""``eapopt app``: the browser tuner (trade-off slider, responses, margins, verified tune, downloads)."""

from __future__ import annotations

import sys

from eapopt.commands._numbers import whole
from eapopt.errors import EapoptError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "app",
        help="browser tuner: slide along the trade-off curve, see the responses and margins, tune and download",
        description="Serve a local page (HoloViz Panel; no internet needed) on the problem's trade-off curve: "
                    "each point a verified tune, a slider along it, the saturated responses with the drive and "
                    "its limits, Bode with the margins, Nyquist with the Ms circle, every constraint's status, "
                    "a button that runs the verified tune and downloads of the design JSON and its C. "
                    "Needs pip install 'eapopt[app]'.",
    )
    p.add_argument("--problem", help="problem TOML, or a shipped problem's name (paper, paper-robust; default paper)")
    p.add_argument("--model", help="model JSON or name (paper-eq3, paper-eq2) replacing the problem's plant")
    p.add_argument("--port", type=whole(1, 65535), default=5006, help="local port (default 5006)")
    p.add_argument("--vary", metavar="NAME=LO:HI:N",
                   help="the curve, as eapopt tradeoff --vary (default: the noise gain max|KS|, from the "
                        "unconstrained design's down to a fifth of it, 6 points)")
    p.add_argument("--no-browser", action="store_true", help="serve without opening a browser")
    p.set_defaults(run=run)


def run(args) -> int:
    from eapopt.app.server import APP_EXTRA, app_available, serve_app

    if not app_available():
        raise EapoptError(f"eapopt app needs HoloViz Panel: {APP_EXTRA}")
    serve_app(args.problem, args.model, vary=args.vary, port=args.port, show=not args.no_browser,
              progress=lambda m: print(f"eapopt app: {m}", file=sys.stderr, flush=True))
    return 0
