"""The loop thread: the only owner of the rig, the controllers and the network in use.

It steps the closed loop in blocks, paced to the wall clock (x1, x10) or as fast as it
can; between two blocks it applies the queued commands (each answered with the simulated
time at which it took effect), checks the protective trips and publishes the block to the
:class:`~stribeck.server.hub.Hub`. API handlers and the panel only ever call :meth:`LoopThread.submit`.
Training runs in a worker thread; its result comes back to the loop as data.

Nothing that a client sends can kill this thread: every block runs inside a guard that turns
an exception into a safe stop with the reason in the state.
"""

from __future__ import annotations

import concurrent.futures as cf
import gc
import logging
import queue
import resource
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from stribeck.core.control import vectors as V
from stribeck.core.errors import StribeckError
from stribeck.core.experiments.cycles import CycleRms
from stribeck.core.experiments.home import home_procedure
from stribeck.core.experiments.identify import IdentificationResult, identify_procedure, planned_duration_s
from stribeck.core.experiments.informed import Informed
from stribeck.core.experiments.presliding import PreslidingResult, presliding_procedure, static_curve
from stribeck.core.experiments.train import Training, train
from stribeck.core.friction import Tustin
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.params import NOMINAL_FRICTION, NOMINAL_RIG
from stribeck.core.recording.names import LIBRARY
from stribeck.core.reference import PAPER_REFERENCE, Constant
from stribeck.core.trace import Trace
from stribeck.core.trips import (
    G_CODE,
    G_K,
    G_ON,
    G_RUN,
    G_VALUE,
    TRACK_START_MARGIN_M,
    TRIP_END_STOP,
    TRIP_FOLLOWING,
    TRIP_NON_FINITE,
    TRIP_NONE,
    TRIP_OVERSPEED,
    TRIP_REASONS,
    TRIP_TRAVEL,
    track_start_zone_m,
)
from stribeck.core.warmup import warm_up
from stribeck.server import commands as cm
from stribeck.server.capture import CaptureEngine
from stribeck.server.hub import Hub
from stribeck.server.live import LiveSettings, apply_patch, settings_doc
from stribeck.server.paramsets import flatten
from stribeck.server.procstat import RT_PRIORITY, SchedClock, StealClock, freeze_heap, name_thread, set_realtime

log = logging.getLogger("stribeck.loop")

BLOCK_S = 0.005
"""wall-clock length of one block when paced [s]: 200 blocks per second at x1 and x10"""
BLOCK_MAX_SPEED_S = 1.0
"""block length when running as fast as possible [s]: 10 000 steps, under a millisecond of wall
time here. Commands (a stop, a home) take effect between blocks: blocks of 5 s ran the carriage
into its end stop at 3 rps before a home could act, for 4 % more speed (py-spy, 2026-12-18: the
compiled steps 61 % of the loop thread with blocks of 1 s, 73 % with 5 s; the README's server
section)"""
SNAPSHOT_EVERY_S = 0.01
"""the state snapshot is rebuilt at most this often [s] (and after every command): clients
read it at up to 60 Hz, and the signals themselves come whole with the blocks; rebuilding it
every block (and, with the loop in its own process, sending it) cost as much as the step"""
CYCLE_HISTORY = 200
"""cycles of RMS error the state lists (the latest)"""
LATENESS_WINDOW = 2000
"""blocks over which lateness percentiles are taken"""
STALL_S = 0.25
"""a block this late [s] is a stall: an event, and the loop goes on from now without catching up"""
LATE_BLOCK_S = 0.01
"""a block later by more than this [s] than the one before it (and not a stall; the blocks that
then catch up are no events) is an event ``late_block`` that says where its time went:
computing (``cpu_ms``), runnable but waiting for a CPU (``cpu_wait_ms``, the thread's
schedstat), or neither (``other_ms``: the interpreter lock, a page fault, I/O); with the
thread's counts over the block (getrusage): ``sleeps`` (voluntary context switches: 1 is the
pacing wait alone, more is a wait on a lock), ``preempted``, ``page_faults``, ``disk_faults``;
and ``steal_ms``, the time the hypervisor took from the machine's CPUs meanwhile (in a virtual
machine: all of this machine's late blocks of 14-36 ms came with it; see the README)"""
LATENESS_EVERY_S = 0.2
"""the lateness percentiles in the state are this fresh [s]"""


class CommandError(StribeckError):
    """A well-formed command that cannot be carried out now (e.g. train before identify)."""


@dataclass(frozen=True)
class Applied:
    """What :meth:`LoopThread.submit`'s future resolves to."""

    applied_at_s: float
    """simulated time at which the command took effect [s]"""
    detail: dict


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
        :func:`stribeck.server.procstat.set_realtime`)."""
        super().__init__(name="stribeck-loop", daemon=True)
        self.hub = hub
        self._commands: queue.Queue = queue.Queue()
        self._stop_event = threading.Event()
        self._workers = cf.ThreadPoolExecutor(  # started by the loop: leave its real-time class
            max_workers=1, thread_name_prefix="stribeck-train", initializer=set_realtime, initargs=(None,)
        )
        # --- everything below is touched by the loop thread only -------------------------
        self.s = settings or LiveSettings()
        self.rig, self.friction = rig, friction
        self.loop = ClosedLoop(self._config("open_loop", Constant(0.0)))
        self.mode = "idle"
        self.activity: str | None = None  # "homing", "presliding"
        self.trip: dict | None = None
        self.error: str | None = None
        self.events: deque[dict] = deque(maxlen=200)
        self.commands_applied = 0
        self._ident_gen = None
        self._activity_run: tuple | None = None  # (the activity's generator, what to do with its result)
        self._pre_curve: tuple[Tustin, str] | None = None  # the presliding test's static curve, and whose
        self.presliding: dict | None = None
        """the last presliding test's result (``PreslidingResult.to_json``, what it set)"""
        self._informed_ref: tuple | None = None  # (compensation, reference, the reference nfl_informed tracks)
        self._ident_t0 = 0.0
        self.identification: IdentificationResult | None = None
        self._train_future: cf.Future | None = None
        self._train_progress: dict = {"state": "none"}
        self._train_epochs: queue.SimpleQueue = queue.SimpleQueue()  # worker -> loop: (epoch, sse)
        self._train_cancel = threading.Event()
        self.training: Training | None = None
        self._cycles: CycleRms | None = None
        self._history_key: tuple | None = None
        self._history: list[float] = []
        self._lateness: deque[float] = deque(maxlen=LATENESS_WINDOW)
        self._armed_for: tuple | None = None  # (mode, activity, limits) the guard was armed for
        self._warm = threading.Event()  # set by the warm-up thread once every kernel is compiled
        self._lateness_restart = False  # the server serves now: the window starts afresh
        self._prev_late = 0.0  # the last block's lateness [s]
        self._rate: deque[tuple[float, float]] = deque(maxlen=400)  # (wall [s], sim [s])
        self._anchor: tuple[float, float] | None = None
        self.cpu_s = 0.0
        self.blocks = 0
        self.capture = CaptureEngine(recordings, rig.dt_s)
        self._pending_events: list[dict] = []
        self._snap: dict = {}
        self._lat_stats: dict = {}
        self._lat_at = 0.0
        self._snap_wall = 0.0
        self._mode_to: str | None = None
        self._source = "api"
        self.realtime = realtime
        self.scheduling = "normal"
        """the loop thread's scheduling class, as the kernel granted it"""
        self._paced: bool | None = None
        self.extra_state: dict = {}
        """constant entries for the state (the loop's process, when it runs in one)"""

    # --- public, any thread --------------------------------------------------------------
    def submit(self, command, source: str = "api") -> cf.Future:
        """Queue a validated command (a model of :mod:`stribeck.server.commands`); the future resolves to
        :class:`Applied` once the loop applied it, or raises :class:`CommandError`. ``source``
        (rest, ws, panel) is logged with parameter changes."""
        fut: cf.Future = cf.Future()
        if self._stop_event.is_set():
            fut.set_exception(CommandError("the loop is shutting down"))
        else:
            self._commands.put((command, fut, source))
        return fut

    def shutdown(self, timeout_s: float = 5.0) -> None:
        self._stop_event.set()
        self._train_cancel.set()
        self.join(timeout_s)
        self._workers.shutdown(wait=False, cancel_futures=True)
        self.capture.writer.stop()

    # --- the loop ------------------------------------------------------------------------
    def run(self) -> None:
        name_thread("stribeck-loop")
        threading.Thread(target=self._warm_up, name="stribeck-warm", daemon=True).start()
        freeze_heap()
        frozen = False
        cpu0 = time.thread_time()
        self._sched = SchedClock()
        self._steal = StealClock()
        while not self._stop_event.is_set():
            start = time.perf_counter()
            # the clocks a late block's event reads; none at max speed, where no block is late
            self._block0 = None if self._paced is False else self._clocks()
            done: list = []
            try:
                done = self._apply_commands()
                tr = self._step()
                self._check(tr)
            except Exception as exc:  # the loop must survive anything
                log.exception("loop block failed")
                self.error = f"{type(exc).__name__}: {exc}"
                self._safe_stop("internal error", self.error)
                tr = self.loop.run(1)
            cycle_starts = self._track_cycles(tr)
            try:
                self.capture.on_block(tr, self._capture_meta, self._mode_to, cycle_starts, self._pending_events)
            except Exception as exc:  # a capture must never stop the loop
                log.exception("capture engine failed")
                self.error = f"capture: {type(exc).__name__}: {exc}"
            self._pending_events = []
            self.cpu_s = time.thread_time() - cpu0
            self.blocks += 1
            now = time.perf_counter()
            if done or self._mode_to is not None or now - self._snap_wall >= SNAPSHOT_EVERY_S:
                self._snap = self._snapshot(tr)
                self._snap_wall = now
            if self._mode_to is not None:  # the real-time factor of the new mode, not a mix with
                self._rate.clear()  # the last (identify's ramp steps 10 samples a block, idle 10 000)
            self._mode_to = None
            self.hub.publish(tr, self._snap)
            # answered after the publish, so a caller then sees the change in the state
            for fut, applied in done:
                fut.set_result(applied)
            if done:
                self.hub.notify_command()
            if not frozen:  # what the first block loaded (the compiled loop) joins the rest
                gc.freeze()
                frozen = True
            self._pace(start)
        self._drain_commands()
        self._sched.close()
        self._steal.close()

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
            self._warm.set()

    def _keep_lateness(self, late_s: float) -> None:
        """One block's lateness [s] into the window of the state's percentiles, once start-up is
        over: not while the warm-up compiles (it holds the interpreter lock in turns with the
        loop), and the window starts afresh when the server serves (its own start shares the
        CPUs)."""
        if not self._warm.is_set():
            return
        if self._lateness_restart:
            self._lateness.clear()
            self._lat_stats = {}
            self._lateness_restart = False
        self._lateness.append(late_s)

    def _clocks(self) -> tuple:
        return time.thread_time(), self._sched.read_s(), resource.getrusage(resource.RUSAGE_THREAD)

    def _pace(self, start: float) -> None:
        speed = self.s.speed_factor
        if (speed is not None) != self._paced:  # real time when paced; never while it runs flat out
            self._paced = speed is not None
            self.scheduling = set_realtime(RT_PRIORITY if self._paced and self.realtime else None)
            self._steal.delta_s()  # paced blocks count the steal from here
        now = time.perf_counter()
        self._rate.append((now, self.loop.t_s))
        if speed is None:  # flat out: no block is late, and the clocks' reads (/proc) are skipped
            self._anchor = None
            self._keep_lateness(0.0)
            self.hub.record_lateness((0.0,), (0.0,))
            time.sleep(0)  # let the API threads have the interpreter
            return
        if self._anchor is None:
            self._anchor = (start, self.loop.t_s - self._block_steps() * self.rig.dt_s)
        wall0, sim0 = self._anchor
        deadline = wall0 + (self.loop.t_s - sim0) / speed
        if deadline > now:
            self._stop_event.wait(deadline - now)
        late = time.perf_counter() - deadline
        stolen = self._steal.delta_s()  # since the last wake: this block and its wait
        # an event for the block that made the loop late, not for each that catches up after it
        if late - self._prev_late > LATE_BLOCK_S and late <= STALL_S and self.blocks > 1:
            self._late_block(start, now, deadline, late, stolen)
        self._prev_late = max(0.0, late)
        self._keep_lateness(max(0.0, late))
        self.hub.record_lateness((max(0.0, late),), (stolen,))
        if late > STALL_S:  # fell far behind (stopped, swapped out): a new time base, no sprint
            self._anchor = None
            if self.blocks > 1:  # the first block loads the compiled loop: slow, not a stall
                self._event("stall", length_s=round(late, 3))
                log.warning("the loop stalled for %.3f s; it goes on at real time from now", late)

    def _late_block(self, start: float, now: float, deadline: float, late: float, stolen: float) -> None:
        if self._block0 is None:  # the first paced block after max speed
            return
        cpu0, wait0, ru0 = self._block0
        wall = time.perf_counter() - start
        cpu = time.thread_time() - cpu0
        wait = self._sched.read_s() - wait0
        ru = resource.getrusage(resource.RUSAGE_THREAD)
        slept = max(0.0, deadline - now)
        self._event(
            "late_block",
            late_ms=round(late * 1e3, 2),
            block_ms=round(wall * 1e3, 2),
            cpu_ms=round(cpu * 1e3, 2),
            cpu_wait_ms=round(wait * 1e3, 2),
            other_ms=round(max(0.0, wall - slept - cpu - wait) * 1e3, 2),
            sleeps=ru.ru_nvcsw - ru0.ru_nvcsw,
            preempted=ru.ru_nivcsw - ru0.ru_nivcsw,
            page_faults=ru.ru_minflt - ru0.ru_minflt,
            disk_faults=ru.ru_majflt - ru0.ru_majflt,
            steal_ms=round(stolen * 1e3, 1),
        )

    def _block_steps(self) -> int:
        """Steps per block: BLOCK_S of wall time when paced (x10 steps ten times as many per
        block as x1, not ten times as many blocks: a block's own cost would cap x10 near x5
        on a 2-core machine), BLOCK_MAX_SPEED_S when as fast as possible."""
        speed = self.s.speed_factor
        block_s = BLOCK_MAX_SPEED_S if speed is None else BLOCK_S * speed
        return round(block_s / self.rig.dt_s)

    def _config(self, controller: str, reference=None) -> LoopConfig:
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

    def _informed_doc(self) -> dict | None:
        """What the state says of nfl_informed's compensation (None: none yet)."""
        inf = self.s.informed
        if inf is None:
            return None
        return {
            "feed_forward": list(inf.effects),
            "ignored": list(inf.ignored),
            "J_hat_A_per_rps2": inf.J_hat_A_per_rps2,
            # the feed-forward along the reference needs a periodic one (the paper's, a sine)
            "along_reference": getattr(self.s.reference, "period_s", None) is not None,
        }

    def _bank_adapted(self) -> None:
        """Keep nfl_adaptive's weights in the settings before its state is reset (stop, another
        controller, a new Track): adaptation goes on from them; Reset restores the network's."""
        if self.loop.config.controller == "nfl_adaptive":
            self.s = replace(self.s, adapted_W2_A=tuple(float(v) for v in self.loop.adapted_W2_A))

    def _params_doc(self) -> dict:
        """The live settings with nfl_adaptive's weights as adapted now (a set saved from the
        state keeps them)."""
        doc = settings_doc(self.s)
        if self.loop.config.controller == "nfl_adaptive":
            doc["adaptation"]["W2_A"] = self.loop.adapted_W2_A.tolist()
        return doc

    def _event(self, kind: str, **detail) -> None:
        e = {"t_s": round(self.loop.t_s, 6), "kind": kind, **detail}
        self.events.append(e)
        self._pending_events.append(e)

    def _capture_meta(self, c) -> tuple[dict, dict]:
        """Metadata record and attachment of a capture's file, at its trigger."""
        doc = settings_doc(self.s)
        rig = {
            **asdict(self.rig),
            "J_prime_A_per_rps2": self.rig.J_prime_A_per_rps2,
            "travel_m_per_rev": self.rig.travel_m_per_rev,
        }
        meta = {
            "source": "sim",
            "protocol": "",
            "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "software": LIBRARY,
            "rig": rig,
            "friction": {"model": type(self.friction).__name__, **asdict(self.friction)},
            "fidelity": self.s.rig_doc["fidelity"],
            "scenario": self.s.rig_doc.get("scenario"),
            "effects": self.s.standin.describe()["effects"] if self.s.standin is not None else {},
            "mode": self.mode,
            "controller": self.loop.config.controller if self.mode != "track" else self.s.controller,
            "gains": doc["gains"],
            "network": doc["network"],
            "reference": doc["reference"],
            "capture": {"id": c.id, "file": c.file_index, **c.req.model_dump()},
            "sample_interval_s": self.rig.dt_s * c.req.decimation,
        }
        return meta, doc

    # --- commands ------------------------------------------------------------------------
    def _apply_commands(self) -> list:
        """Apply the queued commands in order; returns the (future, Applied) pairs to answer."""
        done = []
        while True:
            try:
                cmd, fut, self._source = self._commands.get_nowait()
            except queue.Empty:
                break
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                detail = self._apply(cmd) or {}
            except (StribeckError, ValueError) as exc:
                fut.set_exception(CommandError(str(exc)))
                continue
            self.commands_applied += 1
            done.append((fut, Applied(self.loop.t_s, detail)))
        return done

    def _drain_commands(self) -> None:
        while True:
            try:
                _, fut, _ = self._commands.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                fut.set_exception(CommandError("the loop is shutting down"))

    def _apply(self, cmd) -> dict | None:
        if isinstance(cmd, cm.ParamsPatch):
            return self._apply_params(cmd)
        if isinstance(cmd, cm.ModeRequest):
            return self._set_mode(cmd)
        if isinstance(cmd, cm.StopOp):
            self._safe_stop(None)
            self._event("stop")
            return None
        if isinstance(cmd, cm.HomeOp):
            self._start_activity("homing", home_procedure(self.loop, block_steps=self._block_steps()), self._homed)
            self._event("home")
            return None
        if isinstance(cmd, cm.PreslidingOp):
            self._pre_curve = (c, source) = self._static_curve()
            gen = presliding_procedure(self.loop, c.F_S_A, c.F_v_A_per_rps, block_steps=self._block_steps())
            self._start_activity("presliding", gen, self._presliding_done)
            self._event("presliding_test", static_curve=source)
            return None
        if isinstance(cmd, cm.ServingOp):
            self._lateness_restart = True
            return None
        if isinstance(cmd, cm.AckTripOp):
            if self.trip is None:
                raise CommandError("no trip to acknowledge")
            self._event("trip_ack", reason=self.trip["reason"])
            self.trip = None
            return None
        if isinstance(cmd, cm.CaptureRequest):
            req = cm.CaptureRequest.model_validate(cmd.model_dump(exclude={"op"}))
            return {"id": self.capture.arm(req)}
        if isinstance(cmd, cm.CancelCaptureOp):
            try:
                self.capture.cancel(cmd.id)
            except KeyError:
                raise CommandError(f"no capture {cmd.id}") from None
            return {"id": cmd.id}
        if isinstance(cmd, cm.ResetAdaptationOp):
            if self.s.controller != "nfl_adaptive":
                raise CommandError(f"adaptation runs in the controller nfl_adaptive, not {self.s.controller}")
            self.s = replace(self.s, adapted_W2_A=None)
            if self.loop.config.controller == "nfl_adaptive":
                self.loop.configure(replace(self.loop.config, adapted_W2_A=None))
                self.loop.reset_adaptation()
            self._event("adaptation_reset", W2_A=self.s.weights.W2.tolist())
            return {"W2_A": self.s.weights.W2.tolist()}
        if isinstance(cmd, cm.SetInformedOp):
            inf = Informed.from_json(cmd.informed.model_dump())
            self.s = replace(self.s, informed=inf)
            if self.mode == "track" and self.activity is None and self.s.controller == "nfl_informed":
                self.loop.configure(self._config("nfl_informed"), reset_controller=True)
            self._event("informed", feed_forward=list(inf.effects), ignored=list(inf.ignored))
            return self._informed_doc()
        if isinstance(cmd, cm.ApplyTrainingOp):
            if self.training is None:
                raise CommandError("no training result to apply: train first")
            w = self.training.lm.weights
            self._apply_params(cm.ParamsPatch(network=cm.NetworkPatch(W1=w.W1.tolist(), W2=w.W2.tolist())))
            return {"W1": w.W1.tolist(), "W2": w.W2.tolist()}
        raise CommandError(f"unknown command {type(cmd).__name__}")

    def _apply_params(self, patch: cm.ParamsPatch) -> dict:
        old = self.s
        new = apply_patch(old, patch)  # raises before anything changes
        self.s = new
        if new.speed != old.speed:
            self._anchor = None
            self._rate.clear()  # the real-time factor of the new speed, not a mix of both
        if new.rig_doc != old.rig_doc:  # the plant changes under the running controller
            self.loop.configure(replace(self.loop.config, standin=new.standin))
            self._event("rig", rig=new.rig_doc)
        if self.mode == "track" and self.activity is None:
            if new.controller != old.controller:
                self._bank_adapted()
            self.loop.configure(self._config(new.controller), reset_controller=new.controller != old.controller)
            if new.reference_doc != old.reference_doc:
                self.loop.restart_reference()
                self._cycles = None
        changed = patch.model_dump(exclude_none=True, exclude={"op"})
        a, b = flatten(settings_doc(old)), flatten(settings_doc(new))
        changes = [{"name": k, "old": a.get(k), "new": v} for k, v in b.items() if a.get(k) != v]
        self._event("params", changed=changed, changes=changes, who=self._source)
        out = {"changed": changed}
        if patch.u_ref_A is not None and not (
            self.mode == "track" and self.activity is None and new.controller == "open_loop"
        ):
            out["note"] = (
                f"u_ref_A applies in Track with the open_loop controller (now: {self.activity or self.mode}, "
                f"controller {new.controller}); it is kept until then"
            )
        return out

    def _set_mode(self, req: cm.ModeRequest) -> dict:
        if req.mode == "train" and self.identification is None:
            raise CommandError("no identification data: run identify first")
        new = self.s
        if req.controller is not None or req.reference is not None:
            new = apply_patch(self.s, cm.ParamsPatch(controller=req.controller, reference=req.reference))
        if req.mode == "track":
            self._refuse_unsafe_start(new)
        self.s = new
        self._safe_stop(None)
        self.trip = None
        self.error = None
        self.mode = req.mode
        if req.mode == "identify":
            self._ident_gen = identify_procedure(self.loop, block_steps=self._block_steps())
            self._ident_t0 = self.loop.t_s
        elif req.mode == "train":
            self._start_training()
        elif req.mode == "track":
            self._bank_adapted()
            self.loop.configure(self._config(self.s.controller), reset_controller=True)
            self.loop.restart_reference()
            self._cycles = None
        self._mode_to = req.mode
        self._event("mode", mode=req.mode, controller=self.s.controller)
        return {"mode": req.mode}

    def _refuse_unsafe_start(self, s: LiveSettings) -> None:
        """CommandError where Track, starting ``s``'s reference from here, would run the carriage
        past the soft travel limit (the reference moves it from wherever Track starts)."""
        zone = track_start_zone_m(s.reference, s.limits.travel_limit_m, self.rig.travel_m_per_rev)
        x = self.loop.x_m
        if zone is None or zone[0] <= x <= zone[1]:
            return
        lo, hi = zone
        raise CommandError(
            f"Track refused: the carriage is at x = {x:+.3f} m, outside the safe start zone "
            f"[{lo:+.3f}, {hi:+.3f}] m for this reference (its excursion from the start, kept "
            f"{TRACK_START_MARGIN_M} m inside the soft travel limit of {s.limits.travel_limit_m} m): Home first"
        )

    def _start_training(self) -> None:
        self._train_cancel = cancel = threading.Event()
        self._train_epochs = epochs = queue.SimpleQueue()
        self._train_progress = {"state": "running", "epoch": 0, "sse": None, "sse_per_epoch": []}

        def on_epoch(epoch: int, sse: float) -> None:  # runs on the worker thread
            if cancel.is_set():
                raise CommandError("training cancelled")
            epochs.put((epoch, sse))

        self._train_future = self._workers.submit(train, self.identification, baselines=False, on_epoch=on_epoch)

    def _safe_stop(self, reason: str | None, detail: str | None = None, at_s: float | None = None) -> None:
        """Current to zero at once, mode idle; ``reason`` set = a trip, at ``at_s`` [s] (None: now)."""
        for gen in (self._ident_gen, self._activity_run and self._activity_run[0]):
            if gen is not None:
                gen.close()
        self._ident_gen = self._activity_run = None
        if self._train_future is not None and not self._train_future.done():
            self._train_cancel.set()
            self._train_progress = {**self._train_progress, "state": "cancelled"}
        self._train_future = None
        if self.mode != "idle":
            self._mode_to = "idle"
        self.mode = "idle"
        self.activity = None
        self._bank_adapted()
        self._idle()
        self.loop.guard[G_RUN:] = 0.0  # the guard's counts and its latched trip: cleared
        if reason is not None:
            self.trip = {"reason": reason, "detail": detail, "at_s": self.loop.t_s if at_s is None else at_s}
            self._event("trip", reason=reason, detail=detail, at_s=self.trip["at_s"])

    # --- one block -------------------------------------------------------------------------
    def _step(self) -> Trace:
        n = self._block_steps()
        self._arm_guard()
        if self.mode == "identify" and self._ident_gen is not None:
            try:
                return next(self._ident_gen)
            except StopIteration as stop:
                self.identification = stop.value
                self.hub.set_artifact("identification", self.identification)
                self._ident_gen = None
                self._event("identified", pairs=self.identification.pairs)
                self.mode, self._mode_to = "idle", "idle"
                self._idle()
        if self.mode == "train" and self._train_future is not None:
            self._drain_training_progress()
            if self._train_future.done():
                self._finish_training()
        if self._activity_run is not None:
            gen, done = self._activity_run
            try:
                return next(gen)
            except StopIteration as stop:
                self._activity_run = self.activity = None
                self._idle()
                done(stop.value)
        self._arm_guard()  # the mode may have changed above
        if self.mode == "track":
            return self.loop.run(n, self.s.u_ref_A)
        return self.loop.run(n, 0.0)

    def _idle(self) -> None:
        """The loop as idle runs it: open loop at zero current with no reference (a procedure's
        or the Track's would go on moving omega_ref and the error while nothing moves)."""
        self.loop.configure(self._config("open_loop", Constant(0.0)), reset_controller=True)

    def _start_activity(self, name: str, gen, done) -> None:
        """Stop what runs and drive the rig with ``gen`` (a generator not yet started: its body
        runs from the next block, one trace a block) until it returns; ``done(result)`` then."""
        self._safe_stop(None)
        self.trip = None
        self.activity = name
        self._activity_run = (gen, done)

    def _homed(self, ok: bool) -> None:
        self._event("homed" if ok else "home_failed")

    def _static_curve(self) -> tuple[Tustin, str]:
        """lugre's static curve for the presliding test: the identification's, else its gains'."""
        if self.identification is not None:
            return static_curve(self.identification.omega_rps, self.identification.current_A), "identification"
        g = self.s.gains["lugre"]
        return Tustin(F_S_A=g.F_S, F_C_A=g.F_C, omega_s_rps=g.omega_s, F_v_A_per_rps=g.F_v), "gains"

    def _presliding_done(self, pre: PreslidingResult) -> None:
        """The test's bristles, and the static curve it used, into lugre's gains (its kp and kv
        as they are), as a PATCH of them would; on a rig without presliding, nothing changes."""
        c, source = self._pre_curve
        doc = {**pre.to_json(), "static_curve": source, "applied": False}
        if pre.presliding:
            lugre = {"sigma0": pre.sigma0_A_per_rev, "sigma1": pre.sigma1_A_per_rps, "F_C": c.F_C_A, "F_S": c.F_S_A}
            lugre |= {"omega_s": c.omega_s_rps, "F_v": c.F_v_A_per_rps}
            try:
                self._apply_params(cm.ParamsPatch.model_validate({"gains": {"lugre": lugre}}))
                doc["applied"] = True
            except (ValidationError, StribeckError) as exc:
                doc["message"] += f"; not applied: {exc}"
        self.presliding = doc
        keys = ("presliding", "sigma0_A_per_rev", "sigma1_A_per_rps", "applied")
        self._event("presliding", **{k: doc[k] for k in keys})

    def _drain_training_progress(self) -> None:
        p = self._train_progress
        while True:
            try:
                epoch, sse = self._train_epochs.get_nowait()
            except queue.Empty:
                return
            p = {**p, "epoch": epoch, "sse": sse, "sse_per_epoch": [*p["sse_per_epoch"], sse]}
            self._train_progress = p

    def _finish_training(self) -> None:
        fut, self._train_future = self._train_future, None
        self.mode, self._mode_to = "idle", "idle"
        try:
            self.training = fut.result()
        except Exception as exc:  # reported, not raised
            self._train_progress = {**self._train_progress, "state": "failed", "error": str(exc)}
            self._event("train_failed", error=str(exc))
            return
        self.hub.set_artifact("training", self.training)
        lm = self.training.lm
        self._train_progress = {
            "state": "done",
            "epoch": lm.epochs_run,
            "sse": lm.final_sse,
            "epochs": lm.epochs,
            "final_sse": lm.final_sse,
            "sse_per_epoch": lm.sse_per_epoch,
            "stop_reason": lm.stop_reason,
            "W1": lm.weights.W1.tolist(),
            "W2": lm.weights.W2.tolist(),
        }
        self._event("trained", epochs=lm.epochs, final_sse=lm.final_sse)

    # --- trips -----------------------------------------------------------------------------
    def _arm_guard(self) -> None:
        """The trips' limits into the loop's guard for its next block: the non-finite check
        always, the motion trips while something drives the rig, the following error while no
        activity does (the kernel leaves it out in open loop)."""
        lim, rig = self.s.limits, self.rig
        armed = self._armed_for
        if armed is not None and armed[0] == self.mode and armed[1] == self.activity and armed[2] is lim:
            return  # as armed: most blocks
        self._armed_for = (self.mode, self.activity, lim)
        driving = self.mode in ("track", "identify") or self.activity is not None
        self.loop.guard[G_ON:G_RUN] = (
            1.0,
            float(driving),
            float(driving and self.activity is None),
            lim.overspeed_rps,
            lim.travel_limit_m,
            rig.travel_m_per_rev,
            rig.stroke_rev,
            lim.following_error_rps,
            lim.following_error_s,
            rig.i_max_A,
            lim.saturation_s,
        )

    def _check(self, tr: Trace) -> None:
        """Act on the trip the block's guard caught (at its sample: the current is zero from
        there on already): a safe stop with that sample's time and value."""
        g = self.loop.guard
        code = int(g[G_CODE])
        at_s = float(g[G_K]) * self.rig.dt_s
        if code == TRIP_NON_FINITE or not (np.isfinite(self.loop.x).all() and np.isfinite(self.loop.cs).all()):
            last = tr["theta"][np.isfinite(tr["theta"])]
            theta = float(np.clip(last[-1], -self.rig.stroke_rev, self.rig.stroke_rev)) if last.size else 0.0
            self.loop.reset_state(theta)
            detail = "a non-finite number in the rig or the controller"
            self._safe_stop("non_finite", detail, at_s if code == TRIP_NON_FINITE else None)
            return
        if code != TRIP_NONE:
            self._safe_stop(TRIP_REASONS[code], self._trip_detail(code, float(g[G_VALUE])), at_s)

    def _trip_detail(self, code: int, value: float) -> str:
        """What crossed which limit, with the value at the sample that crossed it."""
        lim = self.s.limits
        if code == TRIP_OVERSPEED:
            return f"|omega| {value:.3f} rps > {lim.overspeed_rps} rps"
        if code == TRIP_TRAVEL:
            return f"|x| {value:.4f} m beyond the soft limit {lim.travel_limit_m} m, moving outward"
        if code == TRIP_END_STOP:
            return f"end stop contact at |x| {value:.4f} m"
        if code == TRIP_FOLLOWING:
            return f"|omega_ref - omega| > {lim.following_error_rps} rps for {value:.2f} s"
        return f"current at the {self.rig.i_max_A} A clamp for a net {value:.2f} s"

    # --- tracking figures ------------------------------------------------------------------
    def _track_cycles(self, tr: Trace) -> list[int]:
        """Accumulate the cycle RMS; returns the indices in ``tr`` where a cycle starts."""
        if self.mode != "track" or self.activity is not None:
            return []
        if self._cycles is None:
            ref = self.loop.config.reference
            # a reference without a period (constant, step) is scored over the paper's cycle
            self._cycles = CycleRms(getattr(ref, "period_s", PAPER_REFERENCE.period_s), keep=CYCLE_HISTORY)
        return self._cycles.add(tr["t"] - self.loop.ref_k0 * self.rig.dt_s, tr["error"])

    @property
    def cycle_rms(self) -> list[float]:
        """RMS error of the latest closed tracking cycles [rps] since Track started (CYCLE_HISTORY
        or more of them)"""
        return self._cycles.values if self._cycles is not None else []

    def _cycle_history(self) -> list[float]:
        """The newest CYCLE_HISTORY cycles' RMS [rps]: the same list until a cycle closes (the
        loop's process sends it only when it is not the one it sent before)."""
        key = (self._cycles, self._cycles.count if self._cycles is not None else 0)
        if key != self._history_key:  # (a CycleRms compares by identity)
            self._history_key, self._history = key, self.cycle_rms[-CYCLE_HISTORY:]
        return self._history

    # --- state -----------------------------------------------------------------------------
    def _lateness_stats(self) -> dict:
        """Percentiles of the lateness window [ms], recomputed at most every LATENESS_EVERY_S:
        sorting 2000 values for each 4 ms snapshot was a measurable share of the loop."""
        now = time.perf_counter()
        if now - self._lat_at >= LATENESS_EVERY_S or not self._lat_stats:
            lat = np.array(self._lateness) * 1e3 if self._lateness else np.zeros(1)
            p50, p99 = np.percentile(lat, (50, 99))
            self._lat_stats = {
                "lateness_p50_ms": float(p50),
                "lateness_p99_ms": float(p99),
                "lateness_max_ms": float(lat.max()),
                "lateness_window_blocks": len(self._lateness),
            }
            self._lat_at = now
        return self._lat_stats

    def _snapshot(self, tr: Trace) -> dict:
        rtf, sps = 0.0, 0.0
        if len(self._rate) > 1:
            (w0, s0), (w1, s1) = self._rate[0], self._rate[-1]
            if w1 > w0:
                rtf = (s1 - s0) / (w1 - w0)
                sps = rtf / self.rig.dt_s
        last = {k: float(v[-1]) for k, v in tr.signals.items() if k != "friction"}
        ident = None
        if self.mode == "identify":
            ident = {"progress": min(0.99, (self.loop.t_s - self._ident_t0) / planned_duration_s(dt_s=self.rig.dt_s))}
        elif self.identification is not None:
            ident = {"progress": 1.0, "pairs": self.identification.pairs}
        tp = self._train_progress
        return {
            "mode": self.mode,
            "activity": self.activity,
            "sim_time_s": self.loop.t_s,
            "controller": self.s.controller if self.mode == "track" else self.loop.config.controller,
            "speed": self.s.speed,
            "realtime_factor": rtf,
            "steps_per_s": sps,
            **self._lateness_stats(),
            "blocks": self.blocks,
            "loop_cpu_s": self.cpu_s,
            "commands_applied": self.commands_applied,
            "signals": last,
            "cycle_rms_rps": self.cycle_rms[-1] if self.cycle_rms else None,
            "mean_cycle_rms_rps": self._cycles.mean_rps if self._cycles is not None else None,
            "cycles": self._cycles.count if self._cycles is not None else 0,
            "cycle_rms_history_rps": self._cycle_history(),
            "trip": self.trip,
            "error": self.error,
            "identification": ident,
            "training": {k: v for k, v in tp.items() if k != "sse_per_epoch"},
            "params": self._params_doc(),
            "adaptation": {"W2_A": self.loop.adapted_W2_A.tolist(), "updates": int(self.loop.cs[V.S_UPDATES])}
            if self.loop.config.controller == "nfl_adaptive"
            else None,
            "informed": self._informed_doc(),
            "presliding": self.presliding,
            "captures": self.capture.snapshot(),
            "writer_restarts": self.capture.writer.restarts,
            "writer_pid": self.capture.writer.process.pid if self.capture.writer.process is not None else None,
            "events": list(self.events)[-20:],
            "loop_scheduling": self.scheduling,
            "loop_warm": self._warm.is_set(),
            **self.extra_state,
        }
