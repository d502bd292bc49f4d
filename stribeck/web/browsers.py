"""A bound on the browsers that watch the panel (``stribeck serve --max-browsers N``).

viser 1.1 shares one GUI among all its clients and has no per-client refusal, and every
browser costs the server its share of each update (see the README's server section). So a
browser beyond the bound is refused before viser replays the GUI to it: the websocket is
closed at once with code 1002 and a reason. The viser client shows that reason in a red
"Connection rejected" notice (it shows close reasons for code 1002 only; 1013, "try again
later", would be the apt code but shows nothing), keeps its page, and tries again every
second while the page has focus: it gets in as soon as another browser leaves.

This reaches into two private members of viser 1.1 (its websocket server and the live
connections), checked by a browser test (tests/test_panel_settings.py)."""

from __future__ import annotations

REFUSAL_CODE = 1002


def refusal_reason(n: int) -> str:
    return f"{n} browsers already watch this panel (stribeck serve --max-browsers {n}); this page will try again"


def limit_browsers(server, max_browsers: int) -> None:
    """Refuse the viser server's websocket clients beyond ``max_browsers``."""
    ws = server._websock_server

    async def on_connect(conn) -> None:  # on viser's event loop, before the GUI's replay starts
        live = ws._live_connections
        if len(live) > max_browsers:
            connection = live.get(conn.client_id)
            if connection is not None:
                await connection.close(REFUSAL_CODE, refusal_reason(max_browsers))

    ws.on_client_connect(on_connect)
