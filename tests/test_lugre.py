"""lugre: the LuGre-observer compensator and the presliding test that gives its bristles. The
observer's deflection follows the stand-in's bristles; the test recovers sigma0 where there is
presliding and says so where there is none (the nominal Karnopp rig)."""

import httpx
import numpy as np
import pytest
from serverutil import running_server, wait_state

from stribeck.core.control import vectors as V
from stribeck.core.experiments.presliding import lugre_gains, presliding_test, static_curve
from stribeck.core.experiments.track import track
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.params import GAIN_SETS, NOMINAL_FRICTION
from stribeck.core.standin import kernel as K
from stribeck.core.standin import make_effect
from stribeck.core.standin.scenarios import build_standin

BRISTLES = build_standin(None, (make_effect("dynamic_friction", sigma0_A_per_rev=60.0),), spread=False, noise=False)


def test_presliding_test_recovers_sigma0_on_a_stand_in_with_bristles():
    pre = presliding_test(BRISTLES)
    assert pre.presliding and pre.displacement_rev > 1e-4
    assert pre.sigma0_A_per_rev == pytest.approx(60.0, rel=0.1)
    assert pre.sigma1_A_per_rps > 0.0


def test_presliding_test_says_the_nominal_rig_has_none():
    pre = presliding_test(None)
    assert not pre.presliding and pre.sigma0_A_per_rev is None
    assert "no presliding" in pre.message and "Karnopp" in pre.message
    with pytest.raises(ValueError, match="no presliding"):
        lugre_gains(NOMINAL_FRICTION, pre)


def test_the_observer_follows_the_bristles_and_beats_the_static_network_there():
    pre = presliding_test(BRISTLES)
    g = lugre_gains(NOMINAL_FRICTION, pre)
    loop = ClosedLoop(LoopConfig(controller="lugre", gains=g, standin=BRISTLES))
    z_ss = NOMINAL_FRICTION.F_C_A / g.sigma0
    errs = []
    for _ in range(40):
        loop.run(500)
        errs.append(abs(loop.cs[V.S_Z] - loop._xs[K.X_Z]))
    assert max(errs[10:]) < 0.1 * z_ss, errs
    lugre = track("lugre", g, cycles=2, standin=BRISTLES).mean_rms_rps
    nfl = track("nfl", cycles=2, standin=BRISTLES).mean_rms_rps
    assert lugre < 0.6 * nfl, (lugre, nfl)


def test_static_curve_recovers_the_tustin_parameters():
    f = NOMINAL_FRICTION
    w = np.concatenate([np.geomspace(0.05, 15, 40), -np.geomspace(0.05, 15, 40)])
    c = static_curve(w, f.force_A(w))
    assert pytest.approx(f.F_S_A, rel=1e-3) == c.F_S_A and pytest.approx(f.F_C_A, rel=1e-3) == c.F_C_A
    assert c.omega_s_rps == pytest.approx(f.omega_s_rps, rel=1e-2)
    assert c.F_v_A_per_rps == pytest.approx(f.F_v_A_per_rps, rel=1e-2)
    assert GAIN_SETS["exp"]["lugre"].kp == GAIN_SETS["exp"]["nfl"].kp


def test_the_server_runs_the_presliding_test_and_sets_lugre_bristles(tmp_path):
    """POST /api/lugre/presliding runs the test on the live rig: on the nominal rig it says
    there is no presliding and changes nothing; on a stand-in with bristles, sigma0 and sigma1
    go into lugre's gains (kp and kv as they were), and the rig is left idle; after an
    identification, with the static curve fitted to its pairs."""
    with running_server(tmp_path) as (base, _):
        before = httpx.get(f"{base}/api/params").json()["gains"]["lugre"]
        httpx.post(f"{base}/api/lugre/presliding").raise_for_status()
        st = wait_state(base, lambda s: s.get("presliding") is not None and s["activity"] is None)
        assert st["presliding"]["presliding"] is False and "no presliding" in st["presliding"]["message"]
        assert httpx.get(f"{base}/api/params").json()["gains"]["lugre"] == before
        rig = {"fidelity": "standin", "effects": {"dynamic_friction": {"sigma0_A_per_rev": 60.0}}}
        httpx.patch(f"{base}/api/params", json={"rig": rig}).raise_for_status()
        httpx.post(f"{base}/api/lugre/presliding").raise_for_status()
        st = wait_state(base, lambda s: (s.get("presliding") or {}).get("presliding") is True and not s["activity"])
        pre, g = st["presliding"], httpx.get(f"{base}/api/params").json()["gains"]["lugre"]
        assert pre["applied"] and pre["static_curve"] == "gains" and st["mode"] == "idle"
        assert g["sigma0"] == pre["sigma0_A_per_rev"] == pytest.approx(60.0, rel=0.2)
        assert g["sigma1"] == pre["sigma1_A_per_rps"] > 0.0
        assert (g["kp"], g["kv"]) == (before["kp"], before["kv"])
        # after an identification, the static curve is the one fitted to its pairs
        httpx.patch(f"{base}/api/params", json={"speed": "max"}).raise_for_status()
        httpx.post(f"{base}/api/mode", json={"mode": "identify"}).raise_for_status()
        wait_state(base, lambda s: (s["identification"] or {}).get("pairs") == 136 and s["mode"] == "idle", 120)
        httpx.post(f"{base}/api/lugre/presliding").raise_for_status()
        st = wait_state(base, lambda s: s["presliding"]["static_curve"] == "identification" and not s["activity"])
        g = httpx.get(f"{base}/api/params").json()["gains"]["lugre"]
        assert st["presliding"]["applied"] and g["F_S"] != before["F_S"] and 0.05 < g["F_C"] <= g["F_S"] < 0.2
