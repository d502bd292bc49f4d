"""What every tab of the panel shares: the command path to the loop thread (submit, patch,
notify, the token check), the latest state snapshot, the parameter sets, and the worker
process for heavy reads.

Threads: viser calls plain ``def`` callbacks on its thread pool. Callbacks never touch the
simulation: they build the same pydantic commands as the API (:mod:`stribeck.server.commands`) and
submit them to the loop thread, which validates and applies them. They read the server's
state only from the hub's snapshots (:meth:`Ctx.state`), never from the loop thread's objects.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import threading
from collections.abc import Callable
from pathlib import Path

import viser
from pydantic import ValidationError

from stribeck.core.errors import DataError, StribeckError
from stribeck.server import commands as cm
from stribeck.server.hub import Hub
from stribeck.server.loop.thread import CommandError
from stribeck.server.services.paramsets import ParamSets
from stribeck.server.state import LoopState

TOKEN_NEEDED = "this server needs the token: enter it under Experiment > Access"


def validation_message(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()[:3])


class Ctx:
    def __init__(
        self,
        server: viser.ViserServer,
        submit: Callable,
        hub: Hub,
        *,
        token: str | None,
        recordings: Path,
        paramsets: Path,
        dt_s: float,
        stop: threading.Event,
    ) -> None:
        self.server, self._submit, self.hub, self.token = server, submit, hub, token
        self.recordings, self.sets = Path(recordings), ParamSets(paramsets)
        self.dt_s = dt_s
        """the rig's sample time [s]"""
        self.stop = stop
        self.authorized: set[int] = set()
        self._pool: cf.ProcessPoolExecutor | None = None
        self._pool_lock = threading.Lock()
        self._on_recordings: list[Callable[[str | None], None]] = []

    # --- the command path --------------------------------------------------------------
    def allowed(self, client) -> bool:
        if not self.token or (client is not None and client.client_id in self.authorized):
            return True
        self.notify(client, "Refused", TOKEN_NEEDED)
        return False

    def notify(self, client, title: str, text: str, error: bool = True) -> None:
        if client is not None:
            client.add_notification(
                title, text, color="red" if error else None, auto_close_seconds=6.0 if error else 4.0
            )

    def send(self, client, command) -> dict | None:
        """Submit through the loop's validated path; errors come back as a visible message."""
        if not self.allowed(client):
            return None
        try:
            applied = self._submit(command, source="panel").result(10)
            return {"applied_at_s": applied.applied_at_s, **applied.detail}
        except (CommandError, StribeckError, ValueError) as exc:
            self.notify(client, "Refused", str(exc))
            return None

    def patch(self, client, **fields) -> dict | None:
        try:
            patch = cm.ParamsPatch.model_validate(fields)
        except ValidationError as exc:
            self.notify(client, "Refused", validation_message(exc))
            return None
        return self.send(client, patch)

    def patch_error(self, client, **fields) -> str | None:
        """A parameter patch from a live input: None when applied, else why it was refused
        (the input shows it beside itself and notifies the client)."""
        if self.token and (client is None or client.client_id not in self.authorized):
            return TOKEN_NEEDED
        try:
            self._submit(cm.ParamsPatch.model_validate(fields), source="panel").result(10)
        except ValidationError as exc:
            return validation_message(exc)
        except (CommandError, StribeckError, ValueError) as exc:
            return str(exc)
        return None

    def load_set(self, client, name: str, part: str | None = None) -> None:
        """The set ``name``, or only its ``part`` (``gains``, ``network``)."""
        try:
            doc = self.sets.get(name)
        except (KeyError, DataError, ValidationError) as exc:
            self.notify(client, "Sets", f"cannot load {name}: {exc}")
            return
        self.patch(client, **(doc if part is None else {part: doc[part]}))

    # --- the server's state --------------------------------------------------------------
    def state(self) -> LoopState | None:
        """The loop's latest snapshot (None before its first block)."""
        return self.hub.state()

    def current(self, what: str):
        """A live setting by its dotted path (``gains.nfl.kp``), None if absent."""
        st = self.state()
        node = st.params if st is not None else {}
        for part in what.split("."):
            if not isinstance(node, dict) or part not in node:
                return None
            node = node[part]
        return node

    # --- recordings --------------------------------------------------------------------
    def on_recordings_changed(self, fn: Callable[[str | None], None]) -> None:
        """``fn(selected_name)`` runs when the recordings folder changed (a capture, an
        upload, a delete, a refresh)."""
        self._on_recordings.append(fn)

    def recordings_changed(self, select: str | None = None) -> None:
        for fn in self._on_recordings:
            fn(select)

    # --- heavy work off the loop's interpreter --------------------------------------------
    def offload(self, fn, *args, timeout_s: float = 120.0):
        """Run ``fn`` in the panel's worker process: reading and converting a recording is
        seconds of Python that would otherwise take the interpreter from the loop thread."""
        with self._pool_lock:
            if self._pool is None:
                self._pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
            pool = self._pool
        try:
            return pool.submit(fn, *args).result(timeout_s)
        except cf.process.BrokenProcessPool:
            with self._pool_lock:
                self._pool = None
            raise DataError("the panel's worker process died; try again") from None

    def close(self) -> None:
        with self._pool_lock:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
