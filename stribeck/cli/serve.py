"""``serve``: the one place that hands the panel to the server (the server never imports
``stribeck.web``)."""

from __future__ import annotations


def cmd_serve(args) -> None:
    from stribeck.server.main import serve
    from stribeck.web.panel import make_panel

    serve(args, panel=make_panel)
