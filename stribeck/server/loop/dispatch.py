"""What each command does to the loop: one handler per command model of
:mod:`stribeck.server.commands`, found by the command's type in :data:`HANDLERS`.

A handler runs on the loop thread between two blocks, with the loop thread as its first
argument; it returns the detail of the command's answer (or None), or raises
:class:`~stribeck.server.commands.CommandError` (or core's ParameterError) before it changes
anything. (``lt``, the loop thread, goes without an annotation: its module imports this one.)"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from pydantic import ValidationError

from stribeck.core.errors import StribeckError
from stribeck.core.experiments.home import home_procedure
from stribeck.core.experiments.identify import identify_procedure
from stribeck.core.experiments.informed import Informed
from stribeck.core.experiments.presliding import PreslidingResult, presliding_procedure, static_curve
from stribeck.core.friction import Tustin
from stribeck.core.trips import TRACK_START_MARGIN_M, track_start_zone_m
from stribeck.server import commands as cm
from stribeck.server.commands import CommandError
from stribeck.server.live import LiveSettings, apply_patch, settings_doc
from stribeck.server.loop.snapshot import informed_doc
from stribeck.server.services.paramsets import flatten

Handler = Callable[[Any, Any], dict | None]
"""(the loop thread, the command) -> the answer's detail"""


def handler_for(cmd) -> Handler:
    """The handler of ``cmd``'s model (or of the model it extends: ``ParamsOp`` is a
    ``ParamsPatch``); CommandError for a command the loop does not take."""
    for model in type(cmd).__mro__:
        handler = HANDLERS.get(model)
        if handler is not None:
            return handler
    raise CommandError(f"unknown command {type(cmd).__name__}")


# --- settings and modes ---------------------------------------------------------------------
def apply_params(lt, patch: cm.ParamsPatch) -> dict:
    old = lt.s
    new = apply_patch(old, patch)  # raises before anything changes
    lt.s = new
    if new.speed != old.speed:
        lt.pacer.new_speed()
    if new.rig_doc != old.rig_doc:  # the plant changes under the running controller
        lt.loop.configure(replace(lt.loop.config, standin=new.standin))
        lt.event("rig", rig=new.rig_doc)
    if lt.mode == "track" and lt.activity is None:
        if new.controller != old.controller:
            lt.bank_adapted()
        lt.loop.configure(lt.config(new.controller), reset_controller=new.controller != old.controller)
        if new.reference_doc != old.reference_doc:
            lt.loop.restart_reference()
            lt.cycles.restart()
    changed = patch.model_dump(exclude_none=True, exclude={"op"})
    a, b = flatten(settings_doc(old)), flatten(settings_doc(new))
    changes = [{"name": k, "old": a.get(k), "new": v} for k, v in b.items() if a.get(k) != v]
    lt.event("params", changed=changed, changes=changes, who=lt.source)
    out = {"changed": changed}
    if patch.u_ref_A is not None and not (lt.mode == "track" and lt.activity is None and new.controller == "open_loop"):
        out["note"] = (
            f"u_ref_A applies in Track with the open_loop controller (now: {lt.activity or lt.mode}, "
            f"controller {new.controller}); it is kept until then"
        )
    return out


def set_mode(lt, req: cm.ModeRequest) -> dict:
    if req.mode == "train" and lt.identification is None:
        raise CommandError("no identification data: run identify first")
    new = lt.s
    if req.controller is not None or req.reference is not None:
        new = apply_patch(lt.s, cm.ParamsPatch(controller=req.controller, reference=req.reference))
    if req.mode == "track":
        _refuse_unsafe_start(lt, new)
    lt.s = new
    lt.safe_stop(None)
    lt.trip = None
    lt.error = None
    lt.mode = req.mode
    if req.mode == "identify":
        lt.ident_gen = identify_procedure(lt.loop, block_steps=lt.block_steps())
        lt.ident_t0 = lt.loop.t_s
    elif req.mode == "train":
        lt.train_job.start(lt.identification)
    elif req.mode == "track":
        lt.bank_adapted()
        lt.loop.configure(lt.config(lt.s.controller), reset_controller=True)
        lt.loop.restart_reference()
        lt.cycles.restart()
    lt.mode_to = req.mode
    lt.event("mode", mode=req.mode, controller=lt.s.controller)
    return {"mode": req.mode}


def _refuse_unsafe_start(lt, s: LiveSettings) -> None:
    """CommandError where Track, starting ``s``'s reference from here, would run the carriage
    past the soft travel limit (the reference moves it from wherever Track starts)."""
    zone = track_start_zone_m(s.reference, s.limits.travel_limit_m, lt.rig.travel_m_per_rev)
    x = lt.loop.x_m
    if zone is None or zone[0] <= x <= zone[1]:
        return
    lo, hi = zone
    raise CommandError(
        f"Track refused: the carriage is at x = {x:+.3f} m, outside the safe start zone "
        f"[{lo:+.3f}, {hi:+.3f}] m for this reference (its excursion from the start, kept "
        f"{TRACK_START_MARGIN_M} m inside the soft travel limit of {s.limits.travel_limit_m} m): Home first"
    )


def stop(lt, cmd: cm.StopOp) -> None:
    lt.safe_stop(None)
    lt.event("stop")


def serving(lt, cmd: cm.ServingOp) -> None:
    lt.pacer.serving()


def ack_trip(lt, cmd: cm.AckTripOp) -> None:
    if lt.trip is None:
        raise CommandError("no trip to acknowledge")
    lt.event("trip_ack", reason=lt.trip["reason"])
    lt.trip = None


# --- activities: homing, the presliding test --------------------------------------------------
def home(lt, cmd: cm.HomeOp) -> None:
    lt.start_activity("homing", home_procedure(lt.loop, block_steps=lt.block_steps()), functools.partial(_homed, lt))
    lt.event("home")


def _homed(lt, ok: bool) -> None:
    lt.event("homed" if ok else "home_failed")


def presliding(lt, cmd: cm.PreslidingOp) -> None:
    c, source = _static_curve(lt)
    gen = presliding_procedure(lt.loop, c.F_S_A, c.F_v_A_per_rps, block_steps=lt.block_steps())
    lt.start_activity("presliding", gen, functools.partial(_presliding_done, lt, c, source))
    lt.event("presliding_test", static_curve=source)


def _static_curve(lt) -> tuple[Tustin, str]:
    """lugre's static curve for the presliding test: the identification's, else its gains'."""
    if lt.identification is not None:
        return static_curve(lt.identification.omega_rps, lt.identification.current_A), "identification"
    g = lt.s.gains["lugre"]
    return Tustin(F_S_A=g.F_S, F_C_A=g.F_C, omega_s_rps=g.omega_s, F_v_A_per_rps=g.F_v), "gains"


def _presliding_done(lt, c: Tustin, source: str, pre: PreslidingResult) -> None:
    """The test's bristles, and the static curve ``c`` it used, into lugre's gains (its kp and
    kv as they are), as a PATCH of them would; on a rig without presliding, nothing changes."""
    doc = {**pre.to_json(), "static_curve": source, "applied": False}
    if pre.presliding:
        lugre = {"sigma0": pre.sigma0_A_per_rev, "sigma1": pre.sigma1_A_per_rps, "F_C": c.F_C_A, "F_S": c.F_S_A}
        lugre |= {"omega_s": c.omega_s_rps, "F_v": c.F_v_A_per_rps}
        try:
            apply_params(lt, cm.ParamsPatch.model_validate({"gains": {"lugre": lugre}}))
            doc["applied"] = True
        except (ValidationError, StribeckError) as exc:
            doc["message"] += f"; not applied: {exc}"
    lt.presliding = doc
    keys = ("presliding", "sigma0_A_per_rev", "sigma1_A_per_rps", "applied")
    lt.event("presliding", **{k: doc[k] for k in keys})


# --- captures ---------------------------------------------------------------------------------
def arm_capture(lt, cmd: cm.CaptureRequest) -> dict:
    req = cm.CaptureRequest.model_validate(cmd.model_dump(exclude={"op"}))
    return {"id": lt.capture.arm(req)}


def cancel_capture(lt, cmd: cm.CancelCaptureOp) -> dict:
    try:
        lt.capture.cancel(cmd.id)
    except KeyError:
        raise CommandError(f"no capture {cmd.id}") from None
    return {"id": cmd.id}


# --- the network's weights: adaptation, compensation, training --------------------------------
def reset_adaptation(lt, cmd: cm.ResetAdaptationOp) -> dict:
    if lt.s.controller != "nfl_adaptive":
        raise CommandError(f"adaptation runs in the controller nfl_adaptive, not {lt.s.controller}")
    lt.s = replace(lt.s, adapted_W2_A=None)
    if lt.loop.config.controller == "nfl_adaptive":
        lt.loop.configure(replace(lt.loop.config, adapted_W2_A=None))
        lt.loop.reset_adaptation()
    lt.event("adaptation_reset", W2_A=lt.s.weights.W2.tolist())
    return {"W2_A": lt.s.weights.W2.tolist()}


def set_informed(lt, cmd: cm.SetInformedOp) -> dict | None:
    inf = Informed.from_json(cmd.informed.model_dump())
    lt.s = replace(lt.s, informed=inf)
    if lt.mode == "track" and lt.activity is None and lt.s.controller == "nfl_informed":
        lt.loop.configure(lt.config("nfl_informed"), reset_controller=True)
    lt.event("informed", feed_forward=list(inf.effects), ignored=list(inf.ignored))
    return informed_doc(lt.s)


def apply_training(lt, cmd: cm.ApplyTrainingOp) -> dict:
    training = lt.train_job.result
    if training is None:
        raise CommandError("no training result to apply: train first")
    w = training.lm.weights
    apply_params(lt, cm.ParamsPatch(network=cm.NetworkPatch(W1=w.W1.tolist(), W2=w.W2.tolist())))
    return {"W1": w.W1.tolist(), "W2": w.W2.tolist()}


HANDLERS: dict[type, Handler] = {
    cm.ParamsPatch: apply_params,
    cm.ModeRequest: set_mode,
    cm.StopOp: stop,
    cm.HomeOp: home,
    cm.PreslidingOp: presliding,
    cm.ServingOp: serving,
    cm.AckTripOp: ack_trip,
    cm.CaptureRequest: arm_capture,
    cm.CancelCaptureOp: cancel_capture,
    cm.ResetAdaptationOp: reset_adaptation,
    cm.SetInformedOp: set_informed,
    cm.ApplyTrainingOp: apply_training,
}
"""command model -> its handler (a model that extends one, e.g. ``ParamsOp``, finds its base's)"""
