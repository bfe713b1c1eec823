"""The local server of the tuner: :func:`serve_app` (Panel's Bokeh server, every asset served by it)."""

from __future__ import annotations

import sys
from typing import Any, Callable, Mapping

from eapopt.errors import EapoptError

__all__ = ["APP_EXTRA", "app_available", "check_port", "serve_app"]

#: What to install for the tuner.
APP_EXTRA = "pip install 'eapopt[app]'"


def app_available() -> bool:
    """Whether panel (and so bokeh) is installed."""
    import importlib.util

    return importlib.util.find_spec("panel") is not None


def check_port(port: int) -> int:
    """``port`` when it is a port number (1..65535) that nothing on 127.0.0.1 listens on now.

    Checked before the curve is computed, so that a port in use costs nothing.

    Parameters
    ----------
    port : int
        The local port.

    Raises
    ------
    EapoptError
        Not a port number, or the port is in use (or not ours to take).
    """
    import socket

    from eapopt._util.numeric_range import NumberRange, checked_number

    port = checked_number(port, "--port", EapoptError, NumberRange(1, 65535, integer=True))
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will: a TIME_WAIT port is free
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise EapoptError(f"--port {port}: cannot serve on 127.0.0.1:{port} ({exc.strerror or exc}); "
                              "choose another port") from None
    return port


def serve_app(problem: str | None = None, model: str | None = None, *, vary: str | None = None, port: int = 5006,
              show: bool = True, tune_options: Mapping[str, Any] | None = None,
              progress: Callable[[str], None] | None = None) -> None:
    """Compute the curve of ``problem`` (default the shipped ``paper``), then serve the tuner on
    ``http://localhost:PORT`` until interrupted.

    Parameters
    ----------
    problem : str, optional
        A problem TOML or a shipped problem's name.
    model : str, optional
        A model JSON or a shipped model's name replacing the problem's plant.
    vary : str, optional
        The curve, as ``eapopt tradeoff --vary`` (default
        :func:`eapopt.app.session.default_vary`).
    port : int
        The local port.
    show : bool
        Open the page in the default browser.
    tune_options : dict, optional
        More keyword arguments of every :func:`eapopt.tune`.
    progress : callable, optional
        Called with each line of the curve's progress (before serving).

    Raises
    ------
    EapoptError
        panel is not installed, or a bad problem, model or curve (raised before serving).
    """
    if not app_available():
        raise EapoptError(f"eapopt app needs HoloViz Panel: {APP_EXTRA}")
    check_port(port)
    from eapopt.app.session import build_curve, load_inputs

    curve = build_curve(load_inputs(problem, model), vary, progress=progress, tune_options=tune_options)
    import panel as pn

    from eapopt.app.page import TunerPage

    pn.extension(inline=True)

    def page():
        return TunerPage(curve, problem_arg=problem, model_arg=model, vary=vary, tune_options=tune_options).layout

    url = f"http://localhost:{port}/"
    print(f"eapopt app: serving {url} (Ctrl+C stops it)", file=sys.stderr, flush=True)
    pn.serve({"/": page}, port=int(port), address="127.0.0.1", show=show, title="eapopt tuner",
             websocket_origin=[f"localhost:{port}", f"127.0.0.1:{port}"], print=False, threaded=False)
