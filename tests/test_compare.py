"""`stribeck compare`: the row schema on a short run, the figures, the refusals, and
the diagnosis-informed compensation's settings and feed-forward hook."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stribeck.core.experiments.compare import ROWS, targets
from stribeck.core.experiments.informed import informed_from_diagnosis
from stribeck.core.experiments.tasks import make_task
from stribeck.core.experiments.track import track
from stribeck.core.names import CONTROLLERS
from stribeck.core.network.model import forward
from stribeck.core.params import GAIN_SETS, NOMINAL_RIG

ROOT = Path(__file__).resolve().parents[1]


def stribeck(*args):
    return subprocess.run([sys.executable, "-m", "stribeck.cli", *args], capture_output=True, text=True, cwd=ROOT)


def test_compare_json_rows_and_figures(tmp_path):
    rows = ["pid", "nfl-paper", "nfl-trained"] + [r for r in ("nfl_adaptive", "lugre") if r in CONTROLLERS]
    p = stribeck(
        "compare", "--rig", "standin", "--scenario", "lab-rig", "--task", "reversals", "--cycles", "2",
        "--rows", ",".join(rows), "--json", "--out", str(tmp_path),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert [r["controller"] for r in doc["rows"]] == rows
    assert doc["rig"] == "lab-rig" and doc["task"] == "reversals" and doc["gains"] == "exp"
    for r in doc["rows"]:
        assert len(r["rms_per_cycle_rps"]) == 2 and all(math.isfinite(v) and v > 0 for v in r["rms_per_cycle_rps"])
        assert r["mean_rms_rps"] == pytest.approx(np.mean(r["rms_per_cycle_rps"]))
        assert r["stable"] in (True, False) and r["follows"] in (True, False)
    by = {r["controller"]: r["mean_rms_rps"] for r in doc["rows"]}
    assert by["pid"] > 2 * by["nfl-paper"]  # the compensations compensate
    assert doc["targets"]["best"] in rows[2:]
    assert len(doc["figures"]) == 2
    for f in doc["figures"]:
        assert Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_payload_step_on_an_effect_with_the_simulation_gains_and_on_the_nominal_rig():
    rows = "pid,nfl-paper,nfl_adaptive"
    p = stribeck(
        "compare", "--rig", "standin", "--effect", "payload:mass_factor=1", "--task", "payload-step",
        "--gains", "sim", "--cycles", "16", "--rows", rows, "--json",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["rig"] == "standin-payload" and doc["effects"] == {"payload": {"mass_factor": 1}}
    assert doc["gains"] == "sim" and doc["task"] == "payload-step"
    for r in doc["rows"]:
        c, rec = r["rms_per_cycle_rps"], r["recovery"]
        assert len(c) == 16 and rec["pre_rms_rps"] == pytest.approx(np.mean(c[5:10]))
        assert abs(c[11] - c[9]) > 1e-3  # the mass doubled at cycle 10 (before it, cycle after cycle alike)
        assert rec["recovered"] == (rec["cycles_to_recover"] is not None and rec["cycles_to_recover"] <= 5)
    by = {r["controller"]: r for r in doc["rows"]}
    assert doc["targets"]["adaptive_recovers"] is by["nfl_adaptive"]["recovery"]["recovered"]
    p = stribeck("compare", "--rig", "nominal", "--cycles", "2", "--rows", "pid,nfl-paper", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["rig"] == "nominal" and doc["effects"] == {} and doc["gains"] == "exp"
    assert doc["rows"][0]["mean_rms_rps"] > 2 * doc["rows"][1]["mean_rms_rps"]


def test_a_stiff_outer_loop_lets_lugre_follow_the_low_velocity_task_where_the_nfl_limit_cycles():
    """``--outer KP,KV`` sets the compensations' outer loop; the references keep the paper's."""
    args = ("compare", "--rig", "standin", "--scenario", "lab-rig", "--task", "low-velocity", "--cycles", "2")
    p = stribeck(*args, "--outer", "3e5,1100", "--rows", "nfl-paper,nfl_adaptive,lugre", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["outer_loop"] == {"kp": 3e5, "kv": 1100.0}
    by = {r["controller"]: r for r in doc["rows"]}
    assert by["lugre"]["gains_used"]["kp"] == 3e5 and by["lugre"]["follows"] and by["lugre"]["trip"] is None
    assert not by["nfl_adaptive"]["follows"]  # the same loop around the network still limit-cycles
    assert doc["targets"]["best"] == "lugre" and doc["targets"]["best_30pct_below_nfl_paper"]
    plain = json.loads(stribeck(*args, "--rows", "nfl-paper", "--json").stdout)
    assert plain["outer_loop"] is None and plain["rows"][0]["mean_rms_rps"] == by["nfl-paper"]["mean_rms_rps"]
    for bad in ("1,2,3", "nan,1"):
        p = stribeck("compare", "--outer", bad, "--rows", "pid")
        assert p.returncode == 2 and p.stdout == "" and "outer" in p.stderr, (bad, p.stderr)


def test_compare_refuses_a_bad_task_and_row():
    p = stribeck("compare", "--task", "sprint", "--rows", "pid")
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.strip().splitlines() == [
        "stribeck: error: unknown task 'sprint'; choose one of paper, low-velocity, reversals, payload-step"
    ]
    p = stribeck("compare", "--rows", "pid,fuzzy")
    assert p.returncode == 2 and "unknown row 'fuzzy'" in p.stderr
    assert set(ROWS) == {"pid", "nfl-paper", "nfl-trained", "nfl_adaptive", "lugre", "nfl_informed"}


def test_targets_are_measured_from_the_rows():
    rows = [
        {"controller": "pid", "mean_rms_rps": 7.0, "stable": True, "follows": False},
        {"controller": "nfl-paper", "mean_rms_rps": 1.0, "stable": True, "follows": True},
        {"controller": "nfl-trained", "mean_rms_rps": 0.6, "stable": True, "follows": True},
        {"controller": "lugre", "mean_rms_rps": 0.1, "stable": True, "follows": False},  # stood still
        {"controller": "nfl_informed", "mean_rms_rps": 0.8, "stable": False, "follows": False},
    ]
    t = targets({"rows": rows})
    assert t["best"] == "nfl-trained" and t["best_below_nfl_paper"] == pytest.approx(0.4)
    assert t["best_30pct_below_nfl_paper"] and not t["nfl_based_stable"] and t["unstable"] == ["nfl_informed"]
    assert t["not_following"] == ["pid", "lugre", "nfl_informed"]


def _found(doc: dict, names: list[str]) -> dict:
    """``doc`` with ``names`` found, each with the parameters its ``effects`` entry has."""
    params = {e["name"]: e["params"] for e in doc["effects"]}
    return doc | {"found": names, "found_effects": [{"name": n, "params": params[n]} for n in names]}


def _diagnosis():
    """A diagnosis JSON as ``stribeck diagnose --json`` gives it, cut to what the informed
    compensation reads: cogging, a time delay (no feed-forward), friction along the stroke and
    a payload found; a direction asymmetry significant but not found."""
    curve = {"F_S_A": 0.12, "F_C_A": 0.09, "omega_s_rps": 0.4, "F_v_A_per_rps": 0.002, "offset_A": 0.004}
    doc = {
        "effects": [
            {"name": "cogging", "significant": True, "params": {"amplitude_A": 0.02, "per_rev": 8, "phase_rad": 0.5}},
            {"name": "time_delay", "significant": True, "params": {"samples": 2}},
            {
                "name": "position_friction",
                "significant": True,
                "params": {"shape": "sine", "amplitude": 0.2, "wavelength_m": 0.1, "phase_rad": 0.5},
            },
            {"name": "payload", "significant": True, "params": {"mass_factor": 2.0, "J_prime_A_per_rps2": 8.5e-5}},
            {"name": "backlash", "significant": False, "params": {"gap_rev": 0.02}},
            {"name": "direction_asymmetry", "significant": True, "params": {"ratio": 0.2, "direction": 1}},
        ],
        "nominal": {"refit": curve},
        "closed_loop": {"nominal_with_effects": curve},
    }
    return _found(doc, ["cogging", "time_delay", "position_friction", "payload"])


def test_informed_settings_from_a_diagnosis():
    inf = informed_from_diagnosis(_diagnosis())
    # what was found, and nothing else: the asymmetry is significant but not found
    assert set(inf.effects) == {"cogging", "position_friction", "payload"} and inf.ignored == ("time_delay",)
    assert inf.not_compensated() == {"time_delay": "a delay needs a predictor, not a feed-forward"}
    assert inf.cogging_ff == (0.02, 8.0, 0.5)
    assert inf.J_hat_A_per_rps2 == 8.5e-5 and inf.offset_A == 0.004
    w = np.concatenate([np.geomspace(0.3, 15, 50), -np.geomspace(0.3, 15, 50)])
    np.testing.assert_allclose(forward(inf.weights, w, w), inf.curve.force_A(w), atol=0.01)  # re-trained on it
    th = np.linspace(-20, 20, 101)
    c = inf.curve
    for w in (5.0, -0.3):
        level = np.sign(w) * (c.F_C_A + (c.F_S_A - c.F_C_A) * np.exp(-((w / c.omega_s_rps) ** 2)))
        x = th * NOMINAL_RIG.travel_m_per_rev
        u = inf.feed_forward_A(np.full_like(th, w), th)
        np.testing.assert_allclose(u, 0.004 + 0.2 * np.sin(2 * np.pi * x / 0.1 + 0.5) * level, atol=1e-12)


def test_informed_feed_forward_of_a_direction_asymmetry_gives_each_direction_its_curve():
    """With the direction asymmetry found, the feed-forward adds to the symmetric curve what
    makes each direction's own (Coulomb level, viscous slope, the stronger side's Stribeck
    hump), and the nominal fit's constant offset is no longer fed forward."""
    doc = _diagnosis()
    asym = {"ratio": 0.2, "direction": -1, "F_C_plus_A": 0.085, "F_C_minus_A": 0.095}
    asym |= {"F_v_plus_A_per_rps": 0.0015, "F_v_minus_A_per_rps": 0.0025}
    doc["effects"] = [{"name": "direction_asymmetry", "significant": True, "params": asym}]
    inf = informed_from_diagnosis(_found(doc, ["direction_asymmetry"]))
    assert set(inf.effects) == {"direction_asymmetry"} and inf.offset_A == 0.0
    c = inf.curve
    w = np.array([5.0, 0.2, -0.2, -5.0])
    hump = (c.F_S_A - c.F_C_A) * np.exp(-((w / c.omega_s_rps) ** 2))
    own = np.where(
        w > 0,
        asym["F_C_plus_A"] + hump + asym["F_v_plus_A_per_rps"] * w,
        -(asym["F_C_minus_A"] + 1.2 * hump) + asym["F_v_minus_A_per_rps"] * w,  # direction -1: the stronger
    )
    sym = np.sign(w) * (c.F_C_A + hump) + c.F_v_A_per_rps * w
    np.testing.assert_allclose(sym + inf.feed_forward_A(w, np.zeros_like(w)), own, atol=1e-12)


def test_informed_feed_forward_reaches_the_nfl_command():
    """u = J_hat (dw_ref + kv e + kp e_theta) + F_hat + u_ff on every sample off the clamp, and
    F_hat holds the ripple at the measured angle."""
    inf = informed_from_diagnosis(_diagnosis())
    task = make_task("paper")
    ref = inf.reference(task.reference, 2 * task.period_s)
    kw = dict(weights=inf.weights, J_hat_A_per_rps2=inf.J_hat_A_per_rps2, cycles=2, reference=ref)
    r = track("nfl", cogging_ff=inf.cogging_ff, **kw)
    tr, g = r.trace, GAIN_SETS["sim"]["nfl"]
    _, dw, _ = task.reference.sample(tr["t"])
    e_th = tr["theta_ref"] - tr["theta"]
    fb = inf.J_hat_A_per_rps2 * (dw + g.kv * tr["error"] + g.kp * e_th) + tr["friction_hat"]
    off = np.abs(tr["u"]) < NOMINAL_RIG.i_max_A
    ff = inf.feed_forward_A(tr["omega_ref"], tr["theta_ref"])
    np.testing.assert_allclose((tr["u"] - fb)[off], ff[off], atol=1e-9)
    assert np.ptp(ff) > 0.03
    net = forward(inf.weights, tr["omega"], np.concatenate([[0.0], tr["omega"][:-1]]))
    np.testing.assert_allclose(tr["friction_hat"] - net, 0.02 * np.sin(2 * np.pi * 8 * tr["theta"] + 0.5), atol=1e-9)


def test_the_live_compensation_repeats_one_period_and_survives_its_json():
    """The server's nfl_informed: the compensation passes as JSON (the API, the loop process) and
    tracks a repeating table of one period of the reference, the feed-forward in it."""
    from stribeck.core.errors import ParameterError
    from stribeck.core.experiments.informed import Informed
    from stribeck.core.loop import ClosedLoop, LoopConfig
    from stribeck.core.reference import Constant

    inf = informed_from_diagnosis(_diagnosis())
    back = Informed.from_json(json.loads(json.dumps(inf.to_json())))
    assert back.to_json() == inf.to_json()
    ref = make_task("paper").reference
    tab = inf.live_reference(ref)
    n = tab.table.shape[1]
    assert tab.repeats and n == round(ref.period_s / NOMINAL_RIG.dt_s)
    np.testing.assert_array_equal(tab.table, inf.reference(ref, 2 * ref.period_s).table[:, :n])
    # the compiled loop wraps the table: the second period's reference is the first's
    cfg = LoopConfig(controller="nfl", gains=GAIN_SETS["sim"]["nfl"], weights=inf.weights, reference=tab)
    tr = ClosedLoop(cfg).run(2 * n)
    np.testing.assert_array_equal(tr["omega_ref"][n:], tr["omega_ref"][:n])
    np.testing.assert_array_equal(tab.sample(np.arange(2 * n) * NOMINAL_RIG.dt_s)[0], tr["omega_ref"])
    assert inf.live_reference(Constant(3.0)) is None  # no period: the ripple alone goes forward
    bad = inf.to_json() | {"J_hat_A_per_rps2": -1.0}
    with pytest.raises(ParameterError, match="J_hat"):
        Informed.from_json(bad)
    with pytest.raises(ParameterError, match="fitted parameters"):
        Informed.from_json(inf.to_json() | {"feed_forward": {"cogging": {"amplitude_A": 0.02}}})
