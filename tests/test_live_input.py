"""A live input never writes the server's value over text the user has just typed: viser
takes a browser's text into the handle on its event loop and runs the callback later on
its thread pool, and the sync thread's write in between lost a paste (CI, 2026-12-22:
"3e-3" pasted into kv right after a restore never reached the server)."""

import asyncio

import pytest
import viser
from viser import _messages

from stribeck.bench.subprocess_server import free_port
from stribeck.web.liveinput import LiveInput


@pytest.fixture
def gui():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield server.gui
    server.stop()


def from_browser(gui, handle, value) -> None:
    """viser's own handling of a browser's update, up to where it would hand the callback to
    its thread pool (a client id it does not know stops it there): the window of the race."""
    message = _messages.GuiUpdateMessage(handle._impl.uuid, {"value": value})
    asyncio.run(gui._handle_gui_updates(-1, message))


def test_text_typed_before_its_callback_survives_a_restore(gui):
    live = LiveInput(gui, "kv [1/s]", lo=0.0, hi=1e5, step=1.0, span=(0.0, 2000.0), submit=lambda c, v: None)
    live.show(150.0)
    live._restore = True  # as after a commit of the value the server already held
    from_browser(gui, live.handle, "3e-3")
    live.show(150.0)
    assert live.handle.value == "3e-3"


def test_a_drag_before_its_callback_survives_a_restore(gui):
    live = LiveInput(gui, "kv [1/s]", lo=0.0, hi=1e5, step=1.0, span=(0.0, 2000.0), submit=lambda c, v: None)
    live.show(150.0)
    live._restore = True
    from_browser(gui, live.slider, 700.0)
    live.show(150.0)
    assert live.slider.value == 700.0


def test_the_server_value_is_still_shown_when_nothing_is_pending(gui):
    live = LiveInput(gui, "kv [1/s]", lo=0.0, hi=1e5, step=1.0, span=(0.0, 2000.0), submit=lambda c, v: None)
    live.show(150.0)
    live.show(3000.0)
    assert (live.handle.value, live.slider.value, live.slider.max) == ("3000", 3000.0, 5000.0)
