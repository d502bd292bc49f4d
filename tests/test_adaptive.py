"""nfl_adaptive: RLS on the network's output weights inside the compiled loops. It lowers the
error where the friction changed, never moves a pruned neuron's weight or a weight beyond its
bounds, does not adapt at standstill, resets; the API refuses what it must and changes nothing."""

import math

import httpx
import numpy as np
import pytest
from serverutil import running_server, wait_state

from stribeck.core.control import vectors as V
from stribeck.core.experiments.track import track
from stribeck.core.friction import Tustin
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.network.model import PAPER_WEIGHTS, make_weights
from stribeck.core.params import GAIN_SETS, NOMINAL_FRICTION, PAPER_W1, PAPER_W2, AdaptationSettings
from stribeck.core.reference import PAPER_REFERENCE, Constant, Sine
from stribeck.core.standin import Standin
from stribeck.core.standin.model import NO_NOISE

F = NOMINAL_FRICTION
HEAVIER = Standin(
    (),
    friction=Tustin(
        F_S_A=1.5 * F.F_S_A, F_C_A=1.5 * F.F_C_A, omega_s_rps=F.omega_s_rps, F_v_A_per_rps=2 * F.F_v_A_per_rps
    ),
    noise=NO_NOISE,
)
"""a unit whose friction is half as high again as the paper's network says (and twice the viscous)"""
CYCLE = round(PAPER_REFERENCE.period_s / 1e-4)


def adaptive_loop(**kw) -> ClosedLoop:
    kw.setdefault("gains", GAIN_SETS["sim"]["nfl_adaptive"])
    return ClosedLoop(LoopConfig(controller="nfl_adaptive", **kw))


@pytest.mark.slow
def test_adaptation_lowers_the_error_where_the_friction_changed():
    nfl = track("nfl", cycles=3, standin=HEAVIER).cycle_rms_rps
    ada = track("nfl_adaptive", cycles=3, standin=HEAVIER).cycle_rms_rps
    assert ada[1:].mean() < 0.8 * nfl[1:].mean(), (nfl, ada)
    # on the rig the paper's weights were fitted to, adapting costs nothing
    nom = track("nfl", cycles=2).cycle_rms_rps
    nom_ada = track("nfl_adaptive", cycles=2).cycle_rms_rps
    assert nom_ada.mean() == pytest.approx(nom.mean(), rel=0.01)


def test_a_pruned_neuron_keeps_a_zero_weight_and_pruned_inputs_stay_zero():
    mask = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])  # the Stribeck neuron pruned away
    w = make_weights(PAPER_W1, PAPER_W2, mask)
    loop = adaptive_loop(weights=w, standin=HEAVIER)
    assert loop.adapted_W2_A[0] == 0.0
    loop.run(CYCLE)
    assert loop.cs[V.S_UPDATES] > 1000
    assert loop.adapted_W2_A[0] == 0.0
    assert loop.adapted_W2_A[2] != pytest.approx(PAPER_W2[2], rel=0.05)  # the others did adapt
    assert (loop._W1[mask == 0] == 0).all()


def test_the_weights_stay_within_their_bounds():
    a = AdaptationSettings(W2_min_A=(-0.05, 1.0, 0.05), W2_max_A=(0.0, 2.1, 0.12), forgetting=0.9999)
    loop = adaptive_loop(adaptation=a, standin=HEAVIER)
    hit = False
    for _ in range(20):
        loop.run(CYCLE // 10)
        w = loop.adapted_W2_A
        assert (np.array(a.W2_min_A) <= w).all() and (w <= np.array(a.W2_max_A)).all(), w
        hit |= bool(np.isclose(w, a.W2_max_A).any())
    assert hit, "the friction is higher than the bounds allow: a weight should sit at its bound"


def test_no_adaptation_at_standstill_or_below_the_dead_band():
    for ref in (Constant(0.0), Sine(amplitude_rps=0.05, frequency_rad_s=2.5)):
        loop = adaptive_loop(reference=ref, standin=HEAVIER)
        loop.run(CYCLE)
        assert loop.cs[V.S_UPDATES] == 0, ref
        assert (loop.adapted_W2_A == PAPER_W2).all()


def test_reset_restores_the_start_weights_and_switching_off_freezes_them():
    loop = adaptive_loop(standin=HEAVIER)
    loop.run(CYCLE // 2)
    adapted = loop.adapted_W2_A
    assert not np.allclose(adapted, PAPER_W2, rtol=0.02)
    off = LoopConfig(**{**loop.config.__dict__, "adaptation": AdaptationSettings(enabled=False)})
    loop.configure(off)
    n = loop.cs[V.S_UPDATES]
    loop.run(CYCLE // 4)
    assert loop.cs[V.S_UPDATES] == n and (loop.adapted_W2_A == adapted).all()
    loop.reset_adaptation()
    assert (loop.adapted_W2_A == PAPER_W2).all()
    P0 = loop.config.adaptation.P0
    assert (loop.cs[V.S_P : V.S_P + 9] == P0 * np.eye(3).ravel()).all() and loop.cs[V.S_UPDATES] == 0


def test_the_stand_in_without_effects_adapts_bit_for_bit_as_the_nominal_loop():
    sd = Standin((), noise=NO_NOISE)
    a, b = adaptive_loop(), adaptive_loop(standin=sd)
    ta, tb = a.run(CYCLE // 2), b.run(CYCLE // 2)
    assert (ta["u"] == tb["u"]).all() and (a.cs == b.cs).all()


def test_bad_settings_are_refused():
    for bad in ({"forgetting": 0.0}, {"forgetting": 1.01}, {"forgetting": math.nan}, {"W2_min_A": (1.0, 0.0, 0.0)}):
        with pytest.raises(Exception, match="adaptation"):
            AdaptationSettings(**bad)


def test_api_refuses_changes_nothing_shows_saves_and_resets(tmp_path):
    with running_server(tmp_path) as (base, _):
        before = httpx.get(f"{base}/api/params").json()
        assert before["controller"] == "nfl" and before["adaptation"]["enabled"] is False
        for body in (
            '{"adaptation": {"forgetting": 0}}',
            '{"adaptation": {"forgetting": 1.5}}',
            '{"adaptation": {"forgetting": NaN}}',
            '{"adaptation": {"W2_max_A": [0.1, 0.1]}}',
            '{"adaptation": {"W2_min_A": [1, 0, 0]}}',  # above the upper bound as it is (0.2 A)
            '{"adaptation": {"W2_min_A": [0.1, 0, 0], "W2_max_A": [0, 1, 1]}}',
            '{"adaptation": {"enabled": true}}',  # the controller is nfl
            '{"controller": "pid", "adaptation": {"enabled": true}}',
        ):
            r = httpx.patch(f"{base}/api/params", content=body, headers={"content-type": "application/json"})
            assert r.status_code == 422, (body, r.text)
        r = httpx.patch(f"{base}/api/params", json={"adaptation": {"enabled": True}})
        assert "nfl_adaptive" in r.json()["detail"]
        r = httpx.post(f"{base}/api/adaptation/reset")
        assert r.status_code == 422 and "nfl_adaptive" in r.json()["detail"]
        assert httpx.get(f"{base}/api/params").json() == before
        # choose it: adaptation on; run on a unit with heavier friction, as fast as it goes
        rig = {"fidelity": "standin", "effects": {"payload": {"mass_factor": 1.0}}}
        r = httpx.patch(f"{base}/api/params", json={"controller": "nfl_adaptive", "speed": "max", "rig": rig})
        r.raise_for_status()
        assert httpx.get(f"{base}/api/params").json()["adaptation"]["enabled"] is True
        httpx.post(f"{base}/api/mode", json={"mode": "track"}).raise_for_status()
        st = wait_state(base, lambda s: (s.get("adaptation") or {}).get("updates", 0) > 10000, timeout_s=60)
        live = st["params"]["adaptation"]["W2_A"]
        assert live == st["adaptation"]["W2_A"] and live != PAPER_W2.tolist()
        assert httpx.put(f"{base}/api/paramsets/adapted").status_code == 200
        saved = httpx.get(f"{base}/api/paramsets/adapted").json()["adaptation"]["W2_A"]
        assert saved != PAPER_W2.tolist()
        httpx.post(f"{base}/api/stop").raise_for_status()
        kept = httpx.get(f"{base}/api/params").json()["adaptation"]["W2_A"]
        assert kept != PAPER_W2.tolist()  # stopped: the weights are kept for the next Track
        r = httpx.post(f"{base}/api/adaptation/reset")
        assert r.status_code == 200, r.text
        assert httpx.get(f"{base}/api/params").json()["adaptation"]["W2_A"] == PAPER_WEIGHTS.W2.tolist()
        httpx.post(f"{base}/api/paramsets/adapted/load").raise_for_status()
        assert httpx.get(f"{base}/api/params").json()["adaptation"]["W2_A"] == saved
        # leaving nfl_adaptive switches it off
        httpx.patch(f"{base}/api/params", json={"controller": "nfl"}).raise_for_status()
        assert httpx.get(f"{base}/api/params").json()["adaptation"]["enabled"] is False
        # weights given outside the bounds are taken into them, as the loop takes them
        httpx.patch(f"{base}/api/params", json={"adaptation": {"W2_A": [5, 5, 5]}}).raise_for_status()
        assert httpx.get(f"{base}/api/params").json()["adaptation"]["W2_A"] == [0.2, 5.0, 0.5]
