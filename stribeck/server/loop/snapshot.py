"""What the loop thread says of itself: the state snapshot it publishes with its blocks, and the
metadata a capture's file gets at its trigger. Functions of the loop thread ``lt``, called on
it (without an annotation: its module imports this one)."""

from __future__ import annotations

import time
from dataclasses import asdict

from stribeck.core.control import vectors as V
from stribeck.core.experiments.identify import planned_duration_s
from stribeck.core.recording.names import LIBRARY
from stribeck.core.trace import Trace
from stribeck.server.live import LiveSettings, settings_doc
from stribeck.server.state import LoopState


def snapshot(lt, tr: Trace) -> LoopState:
    """The state after block ``tr``: what ``GET /api/state`` answers."""
    rtf, sps = lt.pacer.rate()
    last = {k: float(v[-1]) for k, v in tr.signals.items() if k != "friction"}
    tp = lt.train_job.progress
    writer, cycles = lt.capture.writer, lt.cycles
    return LoopState(
        mode=lt.mode,
        activity=lt.activity,
        sim_time_s=lt.loop.t_s,
        controller=lt.s.controller if lt.mode == "track" else lt.loop.config.controller,
        speed=lt.s.speed,
        realtime_factor=rtf,
        steps_per_s=sps,
        **lt.pacer.lateness_stats(),
        blocks=lt.blocks,
        loop_cpu_s=lt.cpu_s,
        commands_applied=lt.commands_applied,
        signals=last,
        cycle_rms_rps=cycles.values[-1] if cycles.values else None,
        mean_cycle_rms_rps=cycles.mean_rps,
        cycles=cycles.count,
        cycle_rms_history_rps=cycles.history(),
        trip=lt.trip,
        error=lt.error,
        identification=_identification_doc(lt),
        training={k: v for k, v in tp.items() if k != "sse_per_epoch"},
        params=lt.params_doc(),
        adaptation=_adaptation_doc(lt),
        informed=informed_doc(lt.s),
        presliding=lt.presliding,
        captures=lt.capture.snapshot(),
        writer_restarts=writer.restarts,
        writer_pid=writer.process.pid if writer.process is not None else None,
        events=list(lt.events)[-20:],
        loop_scheduling=lt.pacer.scheduling,
        loop_warm=lt.warm.is_set(),
        loop_process=lt.loop_process,
    )


def _identification_doc(lt) -> dict | None:
    """The identification's progress (0 to 1) while it runs, its pairs once done."""
    if lt.mode == "identify":
        return {"progress": min(0.99, (lt.loop.t_s - lt.ident_t0) / planned_duration_s(dt_s=lt.rig.dt_s))}
    if lt.identification is not None:
        return {"progress": 1.0, "pairs": lt.identification.pairs}
    return None


def _adaptation_doc(lt) -> dict | None:
    """nfl_adaptive's weights as adapted now [A] and its count of updates (None: another controller)."""
    if lt.loop.config.controller != "nfl_adaptive":
        return None
    return {"W2_A": lt.loop.adapted_W2_A.tolist(), "updates": int(lt.loop.cs[V.S_UPDATES])}


def informed_doc(s: LiveSettings) -> dict | None:
    """What the state says of nfl_informed's compensation (None: none yet)."""
    inf = s.informed
    if inf is None:
        return None
    return {
        "feed_forward": list(inf.effects),
        "ignored": list(inf.ignored),
        "J_hat_A_per_rps2": inf.J_hat_A_per_rps2,
        # the feed-forward along the reference needs a periodic one (the paper's, a sine)
        "along_reference": getattr(s.reference, "period_s", None) is not None,
    }


def capture_meta(lt, c) -> tuple[dict, dict]:
    """Metadata record and attachment of capture ``c``'s file, at its trigger."""
    doc = settings_doc(lt.s)
    rig = {
        **asdict(lt.rig),
        "J_prime_A_per_rps2": lt.rig.J_prime_A_per_rps2,
        "travel_m_per_rev": lt.rig.travel_m_per_rev,
    }
    meta = {
        "source": "sim",
        "protocol": "",
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "software": LIBRARY,
        "rig": rig,
        "friction": {"model": type(lt.friction).__name__, **asdict(lt.friction)},
        "fidelity": lt.s.rig_doc["fidelity"],
        "scenario": lt.s.rig_doc.get("scenario"),
        "effects": lt.s.standin.describe()["effects"] if lt.s.standin is not None else {},
        "mode": lt.mode,
        "controller": lt.loop.config.controller if lt.mode != "track" else lt.s.controller,
        "gains": doc["gains"],
        "network": doc["network"],
        "reference": doc["reference"],
        "capture": {"id": c.id, "file": c.file_index, **c.req.model_dump()},
        "sample_interval_s": lt.rig.dt_s * c.req.decimation,
    }
    return meta, doc
