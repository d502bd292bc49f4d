"""What the panel shows can be trusted: trips act at the sample that crosses a limit, idle holds
still, Track starts only where its reference stays inside the travel limit, a setting that
cannot act now says so, the kernels are compiled before the loop needs them, and the lateness
window leaves out the start-up."""

import contextlib
import functools
import re
import time
from collections import deque

import httpx
import numpy as np
import pytest
from serverutil import running_server, wait_state

from stribeck.core.errors import ParameterError
from stribeck.core.loop import ClosedLoop, LoopConfig, run_block
from stribeck.core.params import NOMINAL_RIG, TRIP_LIMITS, IdentifyPlan
from stribeck.core.reference import PAPER_REFERENCE, Constant
from stribeck.core.trace import Trace
from stribeck.core.trips import (
    G_CODE,
    G_K,
    G_ON,
    G_RUN,
    N_GUARD,
    TRACK_START_MARGIN_M,
    TRIP_OVERSPEED,
    track_start_zone_m,
)
from stribeck.core.warmup import live_kernels
from stribeck.server import commands as cm
from stribeck.server.hub import Hub
from stribeck.server.live import LiveSettings, apply_patch
from stribeck.server.loop import dispatch as LT
from stribeck.server.loop.thread import CommandError, LoopThread

DT = NOMINAL_RIG.dt_s


class KeptHub(Hub):
    """A hub that also keeps the newest 4000 blocks it was given, and counts them all."""

    def __init__(self) -> None:
        super().__init__()
        self.kept: deque[Trace] = deque(maxlen=4000)
        self.count = 0

    def publish(self, trace, state):
        self.kept.append(trace)
        self.count += 1
        return super().publish(trace, state)

    def after(self, n: int, more: int = 3) -> Trace:
        """The blocks published after the first ``n``, once ``more`` of them are in."""
        until(lambda: self.count >= n + more)
        return Trace.concat(list(self.kept)[n - self.count :])


@contextlib.contextmanager
def live(tmp_path, **settings):
    hub = KeptHub()
    lt = LoopThread(hub, LiveSettings(**settings), recordings=tmp_path / "recordings", realtime=False)
    lt.start()
    try:
        yield lt, hub
    finally:
        lt.shutdown()


def until(pred, timeout_s: float = 60.0):
    deadline = time.monotonic() + timeout_s
    while not (v := pred()):
        assert time.monotonic() < deadline, "never happened"
        time.sleep(0.01)
    return v


def trip_sample(hub: KeptHub, trip: dict) -> tuple[Trace, int]:
    tr = Trace.concat(list(hub.kept))
    (k,) = np.flatnonzero(np.abs(tr["t"] - trip["at_s"]) < DT / 4)
    return tr, int(k)


# --- 1. trips at the sample ---------------------------------------------------------------
@pytest.mark.parametrize("rig", [{"fidelity": "nominal"}, {"fidelity": "standin", "scenario": "lab-rig"}])
def test_open_loop_overspeed_trips_at_the_sample_that_crosses_30_rps(tmp_path, rig):
    with live(tmp_path, speed="1") as (lt, hub):
        lt.submit(cm.ParamsPatch.model_validate({"rig": rig, "u_ref_A": 1.5})).result(30)
        lt.submit(cm.ModeRequest(mode="track", controller="open_loop")).result(30)
        trip = until(lambda: getattr(hub.state(), "trip", None))
        hub.after(hub.count)  # and a few blocks after it
    tr, k = trip_sample(hub, trip)
    w, limit = np.abs(tr["omega"]), TRIP_LIMITS.overspeed_rps
    assert trip["reason"] == "overspeed"
    assert w[k - 1] <= limit < w[k]  # the first sample beyond it: within one step's change
    assert trip["detail"] == f"|omega| {w[k]:.3f} rps > {limit} rps"
    assert tr["u"][k - 1] == 1.5 and np.all(tr["u"][k:] == 0.0) and np.all(tr["i"][k:] == 0.0)
    assert np.abs(tr["omega"][-1]) < w[k]  # it coasts down under friction


def test_a_travel_trip_acts_at_the_sample_beyond_the_soft_limit(tmp_path):
    with live(tmp_path, speed="10") as (lt, hub):
        lt.submit(cm.ParamsPatch.model_validate({"reference": {"kind": "constant", "value_rps": 10.0}})).result(30)
        lt.submit(cm.ModeRequest(mode="track", controller="nfl")).result(30)
        trip = until(lambda: getattr(hub.state(), "trip", None))
    tr, k = trip_sample(hub, trip)
    x, limit = np.abs(tr["x"]), TRIP_LIMITS.travel_limit_m
    assert trip["reason"] == "travel_limit"
    assert x[k - 1] <= limit < x[k]
    assert f"{x[k]:.4f} m" in trip["detail"]
    assert np.all(tr["u"][k:] == 0.0)


def test_the_compiled_guard_matches_the_interpreted_one():
    def run(kernel):
        loop = ClosedLoop(LoopConfig(controller="open_loop", reference=Constant(0.0)))
        rig = NOMINAL_RIG
        loop.guard[G_ON:G_RUN] = (1, 1, 1, 30.0, 0.14, rig.travel_m_per_rev, rig.stroke_rev, 8.0, 0.5, 2.0, 2.0)
        tr = loop.run(400, 1.5, kernel=kernel)
        return tr, loop.guard.copy()

    (a, ga), (b, gb) = run(run_block), run(run_block.py_func)
    assert ga[G_CODE] == TRIP_OVERSPEED and np.array_equal(ga, gb)
    assert all(np.array_equal(a[s], b[s]) for s in ("omega", "u", "theta"))
    assert a["u"][int(ga[G_K])] == 0.0 and a["u"][int(ga[G_K]) - 1] == 1.5


def test_the_guard_is_off_by_default():
    loop = ClosedLoop(LoopConfig(controller="open_loop", reference=Constant(0.0)))
    assert loop.guard.shape == (N_GUARD,) and not loop.guard.any()
    tr = loop.run(400, 1.5)
    assert np.abs(tr["omega"]).max() > 30.0 and np.all(tr["u"] == 1.5)


# --- 2. idle is idle --------------------------------------------------------------------------
def test_idle_after_identify_and_home_runs_no_reference(tmp_path, monkeypatch):
    small = IdentifyPlan(n_speeds=2, ramp_max_s=0.5)
    monkeypatch.setattr(LT, "identify_procedure", functools.partial(LT.identify_procedure, plan=small))
    with live(tmp_path, speed="max") as (lt, hub):
        lt.submit(cm.ModeRequest(mode="identify")).result(30)
        until(lambda: hub.state().mode == "identify")
        until(lambda: hub.state().mode == "idle" and hub.state().identification is not None)
        idle = hub.after(hub.count + 1)
        assert np.all(idle["omega_ref"] == 0.0) and np.array_equal(idle["error"], -idle["omega"])
        assert np.all(idle["u"] == 0.0)
        st = hub.state()
        assert st.signals["omega_ref"] == 0.0 and st.signals["error"] == -st.signals["omega"]
        lt.submit(cm.HomeOp(op="home")).result(30)
        until(lambda: any(e["kind"] in ("homed", "home_failed") for e in hub.state().events))
        assert np.all(hub.after(hub.count + 1)["omega_ref"] == 0.0)
        assert hub.state().realtime_factor > 1.0  # idle at max speed steps a rig at rest, flat out


# --- 3. Track starts where its reference stays inside the travel limit -----------------------
def test_the_paper_reference_start_zone():
    lo, hi = track_start_zone_m(PAPER_REFERENCE, 0.14, NOMINAL_RIG.travel_m_per_rev)
    excursion_m = 2 * 12.0 / 2.5 * NOMINAL_RIG.travel_m_per_rev  # theta_d from 0 to 2a/f
    assert lo == pytest.approx(-0.14 + TRACK_START_MARGIN_M)
    assert hi == pytest.approx(0.14 - TRACK_START_MARGIN_M - excursion_m)
    assert lo < 0.0 < hi < 0.12  # from x = 0.12 it tripped the 0.14 m limit
    assert track_start_zone_m(Constant(3.0), 0.14, NOMINAL_RIG.travel_m_per_rev) is None


def test_track_refuses_to_start_outside_the_zone_and_home_makes_it_safe(tmp_path):
    with running_server(tmp_path, speed="max", loop="thread") as (base, _):
        httpx.patch(f"{base}/api/params", json={"reference": {"kind": "constant", "value_rps": 3.0}})
        httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "pid"})
        wait_state(base, lambda s: s["signals"]["x"] > 0.09)
        assert httpx.post(f"{base}/api/stop").status_code == 200
        r = httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl", "reference": {"kind": "paper"}})
        assert r.status_code == 409, r.text
        why = r.json()["detail"]
        assert why.startswith("Track refused: the carriage is at x = +0.") and why.endswith("Home first")
        st = httpx.get(f"{base}/api/state").json()
        assert st["mode"] == "idle" and st["params"]["reference"] == {"kind": "constant", "value_rps": 3.0}
        assert httpx.post(f"{base}/api/home").status_code == 200
        wait_state(base, lambda s: any(e["kind"] == "homed" for e in s["events"]), timeout_s=60)
        r = httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl", "reference": {"kind": "paper"}})
        assert r.status_code == 200, r.text


def test_a_refused_track_is_a_command_error_on_the_loop(tmp_path):
    with live(tmp_path, speed="max") as (lt, hub):
        lt.submit(cm.ParamsPatch.model_validate({"reference": {"kind": "constant", "value_rps": -3.0}})).result(30)
        lt.submit(cm.ModeRequest(mode="track", controller="pid")).result(30)
        until(lambda: hub.state().signals["x"] < -0.135)
        with pytest.raises(CommandError, match="outside the safe start zone"):
            lt.submit(cm.ModeRequest(mode="track", reference={"kind": "paper"})).result(30)


# --- 4. a setting that cannot act now says so ------------------------------------------------
def test_an_open_loop_current_outside_track_says_what_it_needs(tmp_path):
    with running_server(tmp_path, speed="max", loop="thread") as (base, _):
        r = httpx.patch(f"{base}/api/params", json={"u_ref_A": 0.05})  # below breakaway (0.11 A)
        assert r.status_code == 200 and r.json()["changed"] == {"u_ref_A": 0.05}
        assert r.json()["note"].startswith("u_ref_A applies in Track with the open_loop controller (now: idle")
        httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "open_loop"})
        r = httpx.patch(f"{base}/api/params", json={"u_ref_A": 0.06})
        assert r.status_code == 200 and "note" not in r.json(), r.json()


# --- 5. a pruned weight ----------------------------------------------------------------------
PRUNED = {"network": {"items": [{"which": "W1", "row": 0, "col": 1, "value": 1.5}]}}


def test_a_patch_of_a_pruned_weight_is_refused():
    with pytest.raises(ParameterError, match=re.escape("W1[0][1] is pruned")):
        apply_patch(LiveSettings(), cm.ParamsPatch.model_validate(PRUNED))
    items = [*PRUNED["network"]["items"], {"which": "mask", "row": 0, "col": 1, "value": 1}]
    s = apply_patch(LiveSettings(), cm.ParamsPatch.model_validate({"network": {"items": items}}))
    assert s.weights.W1[0, 1] == 1.5


def test_the_api_answers_422_for_a_pruned_weight(tmp_path):
    with running_server(tmp_path, speed="max", loop="thread") as (base, _):
        r = httpx.patch(f"{base}/api/params", json=PRUNED)
        assert r.status_code == 422 and "W1[0][1] is pruned" in r.json()["detail"]


# --- 6. compiled before the loop needs it ----------------------------------------------------
def test_the_kernels_are_compiled_at_start_and_nothing_compiles_mid_run(tmp_path):
    with running_server(tmp_path, speed="max", loop="thread") as (base, _):
        wait_state(base, lambda s: s["loop_warm"], timeout_s=120)
        warm = {k: list(k.signatures) for k in live_kernels()}
        assert all(warm.values()), warm
        assert httpx.post(f"{base}/api/lugre/presliding").status_code == 200
        wait_state(base, lambda s: s["presliding"] is not None, timeout_s=60)
        httpx.patch(f"{base}/api/params", json={"rig": {"fidelity": "standin", "scenario": "lab-rig"}})
        assert httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).status_code == 200
        t = wait_state(base, lambda s: s["mode"] == "track")["sim_time_s"]
        wait_state(base, lambda s: s["sim_time_s"] > t + 1.0)
        assert httpx.post(f"{base}/api/lugre/presliding").status_code == 200
        wait_state(base, lambda s: s["activity"] is None and s["presliding"]["static_curve"], timeout_s=60)
        assert {k: list(k.signatures) for k in live_kernels()} == warm


# --- 7. the lateness window without the start-up --------------------------------------------
def test_the_lateness_window_leaves_out_the_start_up(tmp_path):
    lt = LoopThread(Hub(), recordings=tmp_path / "recordings", realtime=False)  # not started
    for _ in range(30):  # while the warm-up compiles
        lt.pacer.keep_lateness(0.14)
    assert len(lt.pacer.lateness) == 0
    lt.warm.set()
    for _ in range(30):  # the server's own start
        lt.pacer.keep_lateness(0.13)
    assert list(lt.pacer.lateness) == [0.13] * 30
    lt._apply(cm.ServingOp())
    for _ in range(100):
        lt.pacer.keep_lateness(0.0002)
    assert list(lt.pacer.lateness) == [0.0002] * 100
    assert lt.pacer.lateness_stats()["lateness_p99_ms"] == pytest.approx(0.2)
