"""The Foxglove WebSocket server beside the API (foxglove-sdk: its server runs on its own Rust
threads; our side queues messages and answers callbacks).

- One publisher thread reads the hub as the websocket clients do and logs to the channels
  only what a client subscribed to; the loop never waits for it.
- A parameter set or a service call goes through the same validated command path as the API
  (:func:`stribeck.server.api.run.run_command`, on the server's event loop), and is refused,
  with the server's value back and a status naming why, where the API would refuse it.
- With a token, a client may watch, but may set and call only after it set the parameter
  ``/session/token`` to the token (foxglove-sdk shows us no connection URL or header).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import threading
import time
from collections.abc import Callable

import foxglove
from foxglove import Channel, Context, Parameter, Schema, StatusLevel
from foxglove.channels import SceneUpdateChannel
from foxglove.websocket import (
    Capability,
    Client,
    MessageSchema,
    ServerListener,
    Service,
    ServiceRequest,
    ServiceSchema,
)
from pydantic import BaseModel, ValidationError

from stribeck.core.params import NOMINAL_RIG
from stribeck.server import commands as cm
from stribeck.server.api.deps import ServerContext, short_error
from stribeck.server.api.run import RefusedError, run_command
from stribeck.server.foxglove import channels as ch
from stribeck.server.foxglove.params import flatten, patch_for
from stribeck.server.foxglove.scene import rig_scene

log = logging.getLogger("stribeck.foxglove")

TOKEN_PARAM = "/session/token"
TICK_S = 0.01
"""the publisher's period [s]: signals each tick, state, events and parameters every STATE_TICKS"""
STATE_TICKS = 10
SCENE_TICKS = 3
BACKLOG_MESSAGES = 4096
"""messages queued per client (foxglove-sdk drops a slow client's oldest data beyond it): 4 s of
/rig/signals"""
COMMAND_TIMEOUT_S = 15.0


class NoRequest(cm.Strict):
    """A service without fields."""


SERVICES: dict[str, tuple[type[BaseModel], Callable[[BaseModel], object]]] = {
    "stop": (NoRequest, lambda _: cm.StopOp(op="stop")),
    "home": (NoRequest, lambda _: cm.HomeOp(op="home")),
    "ack_trip": (NoRequest, lambda _: cm.AckTripOp(op="ack_trip")),
    "mode": (cm.ModeRequest, lambda r: r),
    "capture": (cm.CaptureRequest, lambda r: r),
    "load_paramset": (
        cm.LoadParamsetOp,
        lambda r: r,
    ),
}
"""each service: its request model (its JSON schema is the service's) and the command it makes"""


def _json_schema(name: str, model: type[BaseModel]) -> MessageSchema:
    schema = model.model_json_schema()
    if model is cm.LoadParamsetOp:  # its op is the service's name
        schema["properties"].pop("op", None)
        schema["required"] = [r for r in schema.get("required", []) if r != "op"]
    return MessageSchema(
        encoding="json", schema=Schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
    )


class FoxgloveBridge(ServerListener):
    """The Foxglove server of one stribeck server: :meth:`start`, then :meth:`stop`."""

    def __init__(self, ctx: ServerContext, aloop: asyncio.AbstractEventLoop, host: str, port: int) -> None:
        self.ctx, self.aloop, self.host, self.port = ctx, aloop, host, port
        self.fox = Context()
        self.server: foxglove.WebSocketServer | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish, name="foxglove-publisher", daemon=True)
        self._unlocked: set[int] = set()
        self._lock = threading.Lock()  # guards _unlocked
        self.sent = {"messages": 0, "bytes": 0}
        """what the publisher logged, for bench-server"""

    # --- life ----------------------------------------------------------------------------
    def start(self) -> None:
        fox = self.fox
        self.signals = self._channel(ch.TOPIC_SIGNALS, "stribeck.Signals", ch.SIGNALS_SCHEMA)
        self.state = self._channel(ch.TOPIC_STATE, "stribeck.RigState", ch.STATE_SCHEMA)
        self.events = self._channel(ch.TOPIC_EVENTS, "stribeck.Event", ch.EVENT_SCHEMA)
        self.changes = self._channel(ch.TOPIC_PARAMS, "stribeck.ParamChange", ch.PARAM_SCHEMA)
        self.scene = SceneUpdateChannel(ch.TOPIC_SCENE, context=fox)
        self.server = foxglove.start_server(
            name="stribeck",
            host=self.host,
            port=self.port,
            capabilities=[Capability.Parameters, Capability.Services, Capability.Time],
            server_listener=self,
            supported_encodings=["json"],
            services=[self._service(name) for name in SERVICES],
            context=fox,
            message_backlog_size=BACKLOG_MESSAGES,
            **self._tls(),
        )
        self.port = self.server.port
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        if self.server is not None:
            self.server.stop()

    def _tls(self) -> dict:
        tls = self.ctx.cfg.tls
        if tls is None:
            return {}
        cert, key = tls.pem()
        return {"tls_cert": cert, "tls_key": key}

    def _channel(self, topic: str, schema_name: str, schema: bytes) -> Channel:
        """A JSON channel with its JSON schema, in this server's context."""
        jsonschema = Schema(name=schema_name, encoding="jsonschema", data=schema)
        return Channel(topic, message_encoding="json", schema=jsonschema, context=self.fox)

    # --- access --------------------------------------------------------------------------
    def _may_command(self, client_id: int) -> bool:
        if not self.ctx.cfg.token:
            return True
        with self._lock:
            return client_id in self._unlocked

    def _offer_token(self, client: Client, value) -> Parameter:
        ok = isinstance(value, str) and hmac.compare_digest(value.encode(), self.ctx.cfg.token.encode())
        if ok:
            with self._lock:
                self._unlocked.add(client.id)
        else:
            self._status(f"{TOKEN_PARAM}: not the server's token; this client may watch only", StatusLevel.Warning)
        return Parameter(TOKEN_PARAM, value="accepted" if ok else "")

    # --- parameters (ServerListener) -------------------------------------------------------
    def on_get_parameters(self, client: Client, param_names: list[str], request_id: str | None = None) -> list:
        values = flatten(self.ctx.params())
        if self.ctx.cfg.token:
            values[TOKEN_PARAM] = ""
        names = param_names or list(values)
        return [Parameter(n, value=values[n]) for n in names if n in values]

    def on_set_parameters(self, client: Client, parameters: list, request_id: str | None = None) -> list:
        return [self._set(client, p) for p in parameters]

    def _set(self, client: Client, p: Parameter) -> Parameter:
        if p.name == TOKEN_PARAM and self.ctx.cfg.token:
            return self._offer_token(client, p.get_value())
        doc = self.ctx.params()
        now = flatten(doc).get(p.name)
        why = None if self._may_command(client.id) else f"setting {p.name} needs the token: set {TOKEN_PARAM} first"
        if why is None and (wait := self.ctx.rates.wait_s(("foxglove", client.id))) > 0:
            why = self.ctx.rates.refusal(wait)
        if why is None:
            why = self._apply(p.name, _native(p.get_value()), doc)
        if why is None:
            return Parameter(p.name, value=flatten(self.ctx.params()).get(p.name, _native(p.get_value())))
        self._status(f"{p.name} refused: {why}; kept {now}", StatusLevel.Warning)
        return Parameter(p.name, value=now)

    def _apply(self, name: str, value, doc: dict) -> str | None:
        """None once the loop applied ``name`` = ``value``, else why not."""
        try:
            patch = cm.ParamsPatch.model_validate(patch_for(name, value, doc))
        except KeyError as exc:
            return str(exc.args[0])
        except ValidationError as exc:
            return short_error(exc)
        try:
            self._run(patch)
        except RefusedError as exc:
            return str(exc)
        return None

    def _run(self, command) -> dict:
        """``command`` through the API's path, on the server's event loop; RefusedError."""
        future = asyncio.run_coroutine_threadsafe(run_command(self.ctx, command, "foxglove"), self.aloop)
        try:
            return future.result(COMMAND_TIMEOUT_S)
        except TimeoutError:
            future.cancel()
            raise RefusedError(f"the loop did not answer in {COMMAND_TIMEOUT_S:g} s") from None

    def _status(self, message: str, level: StatusLevel) -> None:
        if self.server is not None:
            self.server.publish_status(message, level)

    # --- services --------------------------------------------------------------------------
    def _service(self, name: str) -> Service:
        model, _ = SERVICES[name]
        schema = ServiceSchema(
            f"stribeck.{name}",
            request=_json_schema(f"stribeck.{name}.Request", model),
            response=MessageSchema(
                encoding="json",
                schema=Schema(name="stribeck.Applied", encoding="jsonschema", data=b'{"type":"object"}'),
            ),
        )
        return Service(name, schema=schema, handler=lambda req, name=name: self._call(name, req))

    def _call(self, name: str, req: ServiceRequest) -> bytes:
        """A service call's answer (JSON); an exception is the call's failure, its text the reason."""
        if not self._may_command(req.client_id):
            raise PermissionError(f"{name} needs the token: set the parameter {TOKEN_PARAM} first")
        if name != "stop" and (wait := self.ctx.rates.wait_s(("foxglove", req.client_id))) > 0:
            raise RuntimeError(self.ctx.rates.refusal(wait))
        model, make = SERVICES[name]
        try:
            doc = json.loads(req.payload or b"{}")
            if model is cm.LoadParamsetOp and isinstance(doc, dict):
                doc = {**doc, "op": "load_paramset"}
            command = make(model.model_validate(doc))
        except ValueError as exc:  # ValidationError and JSONDecodeError are ValueErrors
            raise ValueError(f"{name}'s request: {short_error(exc)}") from None
        if name == "mode":
            why = cm.informed_refusal(command.controller, self.ctx.loop_state().informed is not None)
            if why:
                raise ValueError(why)
        try:
            return json.dumps(self._run(command)).encode()
        except RefusedError as exc:
            raise RuntimeError(f"{name} refused: {exc}") from None

    # --- the publisher thread --------------------------------------------------------------
    def _publish(self) -> None:
        hub, seq, tick = self.ctx.hub, self.ctx.hub.seq, 0
        seen_events: list[dict] = []
        shown: dict = {}
        while not self._stop.wait(TICK_S):
            try:
                seq = self._signals(hub, seq)
                tick += 1
                state = hub.state()
                if state is None:
                    continue
                if tick % SCENE_TICKS == 0 and self.scene.has_sinks():
                    self._scene(state)
                if tick % STATE_TICKS == 0:
                    seen_events = self._slow(state, seen_events, shown)
            except Exception:  # a bad message must not end the publisher
                log.exception("foxglove publisher")
                time.sleep(1.0)

    def _log(self, channel: Channel, msg: dict, log_time_ns: int) -> None:
        data = json.dumps(msg).encode()
        channel.log(data, log_time=log_time_ns)
        self.sent["messages"] += 1
        self.sent["bytes"] += len(data)

    def _signals(self, hub, seq: int) -> int:
        blocks, _lost = hub.since(seq)
        if not blocks:
            return seq
        state = hub.state()
        if self.signals.has_sinks() and state is not None:
            stride = ch.SIGNAL_STRIDES[state.speed]
            for _, trace in blocks:
                for ns, row in ch.signal_rows(trace.signals, stride):
                    self._log(self.signals, row, ns)
        return blocks[-1][0]

    def _scene(self, state) -> None:
        sig = state.signals
        stuck = abs(sig.get("omega", 0.0)) < NOMINAL_RIG.karnopp_band_rps
        update = rig_scene(state.sim_time_s, sig.get("x", 0.0), sig.get("theta", 0.0), stuck)
        self.scene.log(update, log_time=round(state.sim_time_s * 1e9))

    def _slow(self, state, seen_events: list[dict], shown: dict) -> list[dict]:
        """State, new events and changed parameters; the events seen now."""
        t_ns = round(state.sim_time_s * 1e9)
        if self.state.has_sinks():
            self._log(self.state, ch.state_message(state), t_ns)
        for event in ch.new_events(seen_events, state.events):
            topic, messages = ch.event_messages(event)
            channel = self.changes if topic == ch.TOPIC_PARAMS else self.events
            for m in messages:
                self._log(channel, m, round(event["t_s"] * 1e9))
        values = flatten(state.params)
        changed = [Parameter(n, value=v) for n, v in values.items() if shown.get(n) != v]
        if changed and shown and self.server is not None:
            self.server.publish_parameter_values(changed)
        shown.update(values)
        if self.server is not None:
            self.server.broadcast_time(t_ns)
        return list(state.events)


def _native(v):
    """A parameter's value as the settings hold it (the app sends whole numbers as integers)."""
    if isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    if isinstance(v, list):
        return [float(x) if isinstance(x, int) else x for x in v]
    return v
