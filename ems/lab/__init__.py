"""The teaching lab: ``ems lab`` starts a local web app (Dash) in the browser.

Pick a vehicle (or upload a TOML file) and see its components, pick a cycle (or upload a
CSV), choose a strategy and its settings, run, and look at the speed, SOC, fuel, power
split, engine operating points, energy flows and KPIs; validate on the forward model;
compare every run of the session and download its time series; follow guided lessons.

Dash (Plotly) serves the page from this process: no other service, nothing leaves the
machine. :func:`serve` is what ``ems lab`` calls; :func:`create_app` builds the app for
tests or for embedding (``create_app().server`` is the Flask WSGI app).
"""
from __future__ import annotations

import socket
import threading
import webbrowser

from .session import Lab

DEFAULT_PORT = 8050


def create_app(lab: Lab | None = None, warm_up: bool = False):
    """The lab's Dash app over ``lab`` (a new :class:`~ems.lab.session.Lab` by default);
    with ``warm_up`` the compiled kernels are loaded (or compiled) in the background first."""
    from .app import build

    lab = lab or Lab()
    if warm_up:
        lab.warm_up()
    return build(lab)


def check_port(host: str, port: int) -> int:
    """``port`` if it can be bound on ``host`` (0: a free one), else ``ValueError`` naming it."""
    if not 0 <= int(port) <= 65535:
        raise ValueError(f"--port {port}: a port is a whole number from 1 to 65535 (0: any free port)")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds it: a port in TIME_WAIT is free
        try:
            s.bind((host, int(port)))
        except OSError as e:
            raise ValueError(f"--port {port}: cannot listen on {host}:{port} ({e.strerror}); "
                             f"give another port, e.g. --port {int(port) + 1}") from None
        return s.getsockname()[1]


def serve(port: int = DEFAULT_PORT, host: str = "127.0.0.1", open_browser: bool = True) -> None:
    """Start the lab on ``host:port`` (checked first) and open it in the default browser;
    runs until interrupted (Ctrl+C)."""
    import logging

    port = check_port(host, port)
    logging.getLogger("werkzeug").setLevel(logging.WARNING)  # no line per request; errors still show
    app = create_app(warm_up=True)
    url = f"http://{host}:{port}/"
    print(f"hev-ems lab: {url}  (Ctrl+C stops it)", flush=True)
    if open_browser:
        threading.Timer(1.0, webbrowser.open, args=(url,)).start()
    app.run(host=host, port=port, debug=False)


__all__ = ["Lab", "create_app", "serve", "check_port", "DEFAULT_PORT"]
