"""The loop thread: the only owner of the rig, the controllers and the network in use.

It steps the closed loop in blocks, paced to the wall clock by its
:class:`~stribeck.server.loop.pacer.Pacer`; between two blocks it applies the queued commands
(:mod:`stribeck.server.loop.dispatch`, each answered with the simulated time at which it took
effect), checks the protective trips (:func:`stribeck.core.trips.caught_trip`) and publishes
the block to the :class:`~stribeck.server.hub.Hub`. API handlers and the panel only ever call
:meth:`LoopThread.submit`. Training runs in a worker thread
(:class:`~stribeck.server.loop.training.TrainingJob`); its result comes back to the loop as data.

Nothing that a client sends can kill this thread: every block runs inside a guard that turns
an exception into a safe stop with the reason in the state.

Which thread runs what: :meth:`LoopThread.submit` and :meth:`LoopThread.shutdown` any thread;
everything else the loop thread alone (the command handlers included), so its attributes need
no lock.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import gc
import logging
import queue
import threading
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np

from stribeck.core.errors import StribeckError
from stribeck.core.experiments.identify import IdentificationResult
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.params import NOMINAL_FRICTION, NOMINAL_RIG
from stribeck.core.reference import Constant
from stribeck.core.trace import Trace
from stribeck.core.trips import G_ON, G_RUN, caught_trip, guard_settings
from stribeck.core.warmup import warm_up
from stribeck.server.capture.engine import CaptureEngine
from stribeck.server.commands import MAX_PENDING_COMMANDS, CommandError, LoopBusyError, StopOp
from stribeck.server.hub import Hub
from stribeck.server.live import LiveSettings, settings_doc
from stribeck.server.loop import dispatch
from stribeck.server.loop.cycles import TrackCycles
from stribeck.server.loop.pacer import Pacer, block_steps
from stribeck.server.loop.snapshot import capture_meta, snapshot
from stribeck.server.loop.training import TrainingJob
from stribeck.server.messages import Applied, Submitted
from stribeck.server.realtime import freeze_heap, name_thread, set_realtime

log = logging.getLogger("stribeck.loop")

SNAPSHOT_EVERY_S = 0.01
"""the state snapshot is rebuilt at most this often [s] (and after every command): clients
read it at up to 60 Hz, and the signals themselves come whole with the blocks; rebuilding it
every block (and, with the loop in its own process, sending it) cost as much as the step"""


class LoopThread(threading.Thread):
    def __init__(
        self,
        hub: Hub,
        settings: LiveSettings | None = None,
        rig=NOMINAL_RIG,
        friction=NOMINAL_FRICTION,
        recordings: Path = Path("recordings"),
        realtime: bool = True,
    ):
        """``realtime``: ask for the real-time scheduling class while paced (see
        :func:`stribeck.server.realtime.set_realtime`)."""
        super().__init__(name="stribeck-loop", daemon=True)
        self.hub = hub
        self._commands: queue.Queue[Submitted] = queue.Queue()
        self._stop_event = threading.Event()
        self.warm = threading.Event()
        """set by the warm-up thread once every kernel is compiled"""
        self.train_job = TrainingJob()
        # --- everything below is touched by the loop thread only -------------------------
        self.s = settings or LiveSettings()
        self.rig, self.friction = rig, friction
        self.loop = ClosedLoop(self.config("open_loop", Constant(0.0)))
        self.mode = "idle"
        self.mode_to: str | None = None
        """the mode this block changed to (None: unchanged): the captures' mode trigger"""
        self.activity: str | None = None  # "homing", "presliding"
        self.trip: dict | None = None
        self.error: str | None = None
        self.events: deque[dict] = deque(maxlen=200)
        self.commands_applied = 0
        self.source = "api"
        """who sent the command being applied (rest, ws, panel)"""
        self.ident_gen = None
        """the identification's procedure while it runs (a generator of blocks)"""
        self.ident_t0 = 0.0
        self.identification: IdentificationResult | None = None
        self.presliding: dict | None = None
        """the last presliding test's result (``PreslidingResult.to_json``, what it set)"""
        self._activity_run: tuple | None = None  # (the activity's generator, what to do with its result)
        self._informed_ref: tuple | None = None  # (compensation, reference, the reference nfl_informed tracks)
        self.cycles = TrackCycles()
        self._armed_for: tuple | None = None  # (mode, activity, limits) the guard was armed for
        self.pacer = Pacer(rig.dt_s, self._stop_event, self.warm, hub.record_lateness, self.event, realtime)
        self.cpu_s = 0.0
        self.blocks = 0
        self.capture = CaptureEngine(recordings, rig.dt_s)
        self._capture_meta = functools.partial(capture_meta, self)  # the metadata of a capture's file
        self._pending_events: list[dict] = []
        self._snap: dict = {}
        self._snap_wall = 0.0
        self.loop_process: dict | None = None  # set in a loop process of its own: its pid and helpers
        """constant entries for the state (the loop's process, when it runs in one)"""

    # --- public, any thread --------------------------------------------------------------
    def submit(self, command, source: str = "api") -> cf.Future:
        """Queue a validated command (a model of :mod:`stribeck.server.commands`); the future resolves to
        :class:`~stribeck.server.messages.Applied` once the loop applied it, or raises
        :class:`~stribeck.server.commands.CommandError`. ``source`` (rest, ws, panel) is logged
        with parameter changes."""
        fut: cf.Future = cf.Future()
        if self._stop_event.is_set():
            fut.set_exception(CommandError("the loop is shutting down"))
        elif self._commands.qsize() >= MAX_PENDING_COMMANDS and not isinstance(command, StopOp):
            fut.set_exception(LoopBusyError())
        else:
            self._commands.put(Submitted(command, fut, source))
        return fut

    def shutdown(self, timeout_s: float = 5.0) -> None:
        self._stop_event.set()
        self.train_job.abort()
        self.join(timeout_s)
        self.train_job.close()
        self.capture.writer.stop()

    # --- the loop ------------------------------------------------------------------------
    def run(self) -> None:
        name_thread("stribeck-loop")
        threading.Thread(target=self._warm_up, name="stribeck-warm", daemon=True).start()
        freeze_heap()
        frozen = False
        cpu0 = time.thread_time()
        self.pacer.open()
        while not self._stop_event.is_set():
            start = time.perf_counter()
            self.pacer.block_started()
            done: list = []
            try:
                done = self._apply_commands()
                tr = self._step()
                self._check(tr)
            except Exception as exc:  # the loop must survive anything
                log.exception("loop block failed")
                self.error = f"{type(exc).__name__}: {exc}"
                self.safe_stop("internal error", self.error)
                tr = self.loop.run(1)
            self._publish(tr, done, cpu0)
            if not frozen:  # what the first block loaded (the compiled loop) joins the rest
                gc.freeze()
                frozen = True
            self.pacer.pace(start, self.loop.t_s, self.s.speed_factor, self.blocks)
        self._drain_commands()
        self.pacer.close()

    def _publish(self, tr: Trace, done: list, cpu0: float) -> None:
        """The block to the captures and the hub, the state with it when due; then the answers."""
        cycle_starts = self._track_cycles(tr)
        try:
            self.capture.on_block(tr, self._capture_meta, self.mode_to, cycle_starts, self._pending_events)
        except Exception as exc:  # a capture must never stop the loop
            log.exception("capture engine failed")
            self.error = f"capture: {type(exc).__name__}: {exc}"
        self._pending_events = []
        self.cpu_s = time.thread_time() - cpu0
        self.blocks += 1
        now = time.perf_counter()
        if done or self.mode_to is not None or now - self._snap_wall >= SNAPSHOT_EVERY_S:
            self._snap = snapshot(self, tr)
            self._snap_wall = now
        if self.mode_to is not None:
            self.pacer.new_mode()
        self.mode_to = None
        self.hub.publish(tr, self._snap)
        # answered after the publish, so a caller then sees the change in the state
        for fut, applied in done:
            fut.set_result(applied)
        if done:
            self.hub.notify_command()

    def _warm_up(self) -> None:
        """The warm-up thread: every kernel the loop may call, compiled now rather than in the
        middle of a run (:mod:`stribeck.core.warmup`); the loop steps meanwhile."""
        name_thread("stribeck-warm")
        set_realtime(None)  # never above the loop, whose class it was started with
        try:
            warm_up()
        except Exception:  # the loop compiles what it needs itself then
            log.exception("the kernels' warm-up failed")
        finally:
            self.warm.set()

    # --- commands ------------------------------------------------------------------------
    def _apply_commands(self) -> list:
        """Apply the queued commands in order; returns the (future, Applied) pairs to answer."""
        done = []
        while True:
            try:
                item = self._commands.get_nowait()
            except queue.Empty:
                break
            fut, self.source = item.future, item.source
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                detail = self._apply(item.command) or {}
            except (StribeckError, ValueError) as exc:  # a CommandError among them
                fut.set_exception(CommandError(str(exc)))
                continue
            self.commands_applied += 1
            done.append((fut, Applied(self.loop.t_s, detail)))
        return done

    def _apply(self, cmd) -> dict | None:
        """One command, by its handler in :data:`stribeck.server.loop.dispatch.HANDLERS`."""
        return dispatch.handler_for(cmd)(self, cmd)

    def _drain_commands(self) -> None:
        while True:
            try:
                item = self._commands.get_nowait()
            except queue.Empty:
                return
            if item.future.set_running_or_notify_cancel():
                item.future.set_exception(CommandError("the loop is shutting down"))

    # --- what the command handlers call ----------------------------------------------------
    def block_steps(self) -> int:
        return block_steps(self.s.speed_factor, self.rig.dt_s)

    def config(self, controller: str, reference=None) -> LoopConfig:
        """The loop's configuration for ``controller`` with the live settings (and ``reference``,
        default: the settings' one)."""
        reference = reference if reference is not None else self.s.reference
        extra: dict = {"weights": self.s.weights}
        if controller == "nfl_informed":  # the NFL with its gains and the compensation's parts
            inf = self.s.informed
            extra = {"weights": inf.weights, "J_hat_A_per_rps2": inf.J_hat_A_per_rps2, "cogging_ff": inf.cogging_ff}
            reference = self._informed_reference(inf, reference)
            controller = "nfl"
        return LoopConfig(
            controller=controller,
            gains=self.s.gains.get(controller),
            reference=reference,
            rig=self.rig,
            friction=self.friction,
            standin=self.s.standin,
            adaptation=self.s.adaptation,
            adapted_W2_A=self.s.adapted_W2_A,
            **extra,
        )

    def _informed_reference(self, inf, reference):
        """The reference with nfl_informed's feed-forward in it (one period, repeating), kept while
        the compensation and the reference stay: a table is compared by identity, and a new one
        would restart the reference at every gain change."""
        kept = self._informed_ref
        if kept is None or kept[0] is not inf or kept[1] != reference:
            kept = self._informed_ref = (inf, reference, inf.live_reference(reference, self.rig.dt_s) or reference)
        return kept[2]

    def bank_adapted(self) -> None:
        """Keep nfl_adaptive's weights in the settings before its state is reset (stop, another
        controller, a new Track): adaptation goes on from them; Reset restores the network's."""
        if self.loop.config.controller == "nfl_adaptive":
            self.s = replace(self.s, adapted_W2_A=tuple(float(v) for v in self.loop.adapted_W2_A))

    def params_doc(self) -> dict:
        """The live settings with nfl_adaptive's weights as adapted now (a set saved from the
        state keeps them)."""
        doc = settings_doc(self.s)
        if self.loop.config.controller == "nfl_adaptive":
            doc["adaptation"]["W2_A"] = self.loop.adapted_W2_A.tolist()
        return doc

    def event(self, kind: str, **detail) -> None:
        """An entry of the event log (the state's, and the captures' at this block)."""
        e = {"t_s": round(self.loop.t_s, 6), "kind": kind, **detail}
        self.events.append(e)
        self._pending_events.append(e)

    def safe_stop(self, reason: str | None, detail: str | None = None, at_s: float | None = None) -> None:
        """Current to zero at once, mode idle; ``reason`` set = a trip, at ``at_s`` [s] (None: now)."""
        for gen in (self.ident_gen, self._activity_run and self._activity_run[0]):
            if gen is not None:
                gen.close()
        self.ident_gen = self._activity_run = None
        self.train_job.cancel()
        if self.mode != "idle":
            self.mode_to = "idle"
        self.mode = "idle"
        self.activity = None
        self.bank_adapted()
        self.idle()
        self.loop.guard[G_RUN:] = 0.0  # the guard's counts and its latched trip: cleared
        if reason is not None:
            self.trip = {"reason": reason, "detail": detail, "at_s": self.loop.t_s if at_s is None else at_s}
            self.event("trip", reason=reason, detail=detail, at_s=self.trip["at_s"])

    def idle(self) -> None:
        """The loop as idle runs it: open loop at zero current with no reference (a procedure's
        or the Track's would go on moving omega_ref and the error while nothing moves)."""
        self.loop.configure(self.config("open_loop", Constant(0.0)), reset_controller=True)

    def start_activity(self, name: str, gen, done) -> None:
        """Stop what runs and drive the rig with ``gen`` (a generator not yet started: its body
        runs from the next block, one trace a block) until it returns; ``done(result)`` then."""
        self.safe_stop(None)
        self.trip = None
        self.activity = name
        self._activity_run = (gen, done)

    # --- one block -------------------------------------------------------------------------
    def _step(self) -> Trace:
        n = self.block_steps()
        self._arm_guard()
        if self.mode == "identify" and self.ident_gen is not None:
            try:
                return next(self.ident_gen)
            except StopIteration as stop:
                self.identification = stop.value
                self.hub.set_artifact("identification", self.identification)
                self.ident_gen = None
                self.event("identified", pairs=self.identification.pairs)
                self.mode, self.mode_to = "idle", "idle"
                self.idle()
        if self.mode == "train" and self.train_job.running and self.train_job.poll():
            self.mode, self.mode_to = "idle", "idle"
            kind, detail = self.train_job.finish()
            if kind == "trained":
                self.hub.set_artifact("training", self.train_job.result)
            self.event(kind, **detail)
        if self._activity_run is not None:
            gen, done = self._activity_run
            try:
                return next(gen)
            except StopIteration as stop:
                self._activity_run = self.activity = None
                self.idle()
                done(stop.value)
        self._arm_guard()  # the mode may have changed above
        if self.mode == "track":
            return self.loop.run(n, self.s.u_ref_A)
        return self.loop.run(n, 0.0)

    # --- trips -----------------------------------------------------------------------------
    def _arm_guard(self) -> None:
        """The trips' limits into the loop's guard for its next block (:func:`guard_settings`):
        the motion trips while something drives the rig, the following error while no activity
        does."""
        lim = self.s.limits
        armed = self._armed_for
        if armed is not None and armed[0] == self.mode and armed[1] == self.activity and armed[2] is lim:
            return  # as armed: most blocks
        self._armed_for = (self.mode, self.activity, lim)
        driving = self.mode in ("track", "identify") or self.activity is not None
        self.loop.guard[G_ON:G_RUN] = guard_settings(lim, self.rig, driving, driving and self.activity is None)

    def _check(self, tr: Trace) -> None:
        """Act on the trip the block's guard caught (at its sample: the current is zero from
        there on already): a safe stop with that sample's time and value."""
        finite = bool(np.isfinite(self.loop.x).all() and np.isfinite(self.loop.cs).all())
        trip = caught_trip(self.loop.guard, self.rig.dt_s, self.s.limits, self.rig.i_max_A, finite)
        if trip is None:
            return
        if trip.reason == "non_finite":  # the rig from its last finite angle, at rest
            last = tr["theta"][np.isfinite(tr["theta"])]
            theta = float(np.clip(last[-1], -self.rig.stroke_rev, self.rig.stroke_rev)) if last.size else 0.0
            self.loop.reset_state(theta)
        self.safe_stop(trip.reason, trip.detail, trip.at_s)

    # --- tracking figures ------------------------------------------------------------------
    def _track_cycles(self, tr: Trace) -> list[int]:
        """Accumulate the cycle RMS; returns the indices in ``tr`` where a cycle starts."""
        if self.mode != "track" or self.activity is not None:
            return []
        return self.cycles.add(tr, self.loop.ref_k0 * self.rig.dt_s, self.loop.config.reference)
