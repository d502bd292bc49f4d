"""The gap diagnosis: each step alone, the whole pipeline on stand-in recordings whose effect it
is not told, bad input, and a small seeded run of the withheld-effect benchmark."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from stribeck.core.diagnosis import locate
from stribeck.core.diagnosis.benchmark import TUNING_SEED, plan, run_case, summarize
from stribeck.core.diagnosis.data import STANDSTILL_RPS, load, prepare
from stribeck.core.diagnosis.nominal import DATASHEET, fit_nominal, gap_ms
from stribeck.core.diagnosis.pipeline import diagnose
from stribeck.core.errors import DataError
from stribeck.core.recording.csv_io import write_csv
from stribeck.core.recording.record import record, write_recording
from stribeck.core.standin import Standin, make_effect
from stribeck.core.standin.scenarios import build_standin
from stribeck.core.trace import Trace

ROOT = Path(__file__).resolve().parents[1]
SEED = 11  # not the tuning seed
assert SEED != TUNING_SEED


@pytest.fixture(scope="module")
def null_probe():
    return record("gap-probe", build_standin(None, (), seed=SEED), seed=SEED)


@pytest.fixture(scope="module")
def cogging_probe():
    e = make_effect("cogging", amplitude_A=0.018, per_rev=11, phase_rad=1.0)
    return record("gap-probe", build_standin(None, (e,), seed=SEED), seed=SEED)


def test_nominal_refit_finds_the_units_spread_not_an_effect(null_probe):
    sd = build_standin(None, (), seed=SEED)
    rec = prepare(null_probe)
    nom = fit_nominal(rec, rec.fit)
    truth = sd.friction
    for name in ("F_C_A", "F_v_A_per_rps"):
        got, want = getattr(nom, name), getattr(truth, name)
        assert abs(got - want) < max(4 * nom.std[name], 0.01 * want), name
    # F_S and omega_s are weakly identified: the metric's samples start at 0.25 rps and the
    # probe's slowest hold is 0.5 rps, where the Stribeck term is 8 % of its value at rest. The
    # curve over the speeds the data hold is what is identified; F_S comes out a few per cent off.
    w = np.array([0.3, 0.5, 1.0, 2.0, 5.0, 10.0])
    want = truth.F_C_A + (truth.F_S_A - truth.F_C_A) * np.exp(-((w / truth.omega_s_rps) ** 2)) + truth.F_v_A_per_rps * w
    got = nom.predict(w, np.zeros_like(w)) - nom.offset_A
    assert np.all(np.abs(got / want - 1.0) < 0.03), got / want - 1.0
    assert pytest.approx(truth.F_S_A, rel=0.10) == nom.F_S_A
    assert abs(nom.offset_A) < 1e-3
    # the re-identified model closes most of the datasheet's gap on a unit with spread
    assert gap_ms(rec, nom.predict(rec.omega, rec.domega)) < 0.2 * gap_ms(rec, DATASHEET.predict(rec.omega, rec.domega))


def test_standstill_is_excluded_and_counted(null_probe):
    rec = prepare(null_probe)
    slow = np.abs(rec.omega) < STANDSTILL_RPS
    assert not np.any(rec.moving & slow)
    # what else is left out lies next to a standstill sample (its central difference straddles it)
    near = slow | np.roll(slow, 1) | np.roll(slow, -1)
    assert np.all(near[~rec.moving])
    assert 0.01 < np.mean(~rec.moving) < 0.5
    assert 0.4 < np.mean(rec.fit) < 0.6  # alternate segments


def test_the_slow_probe_identifies_F_S_and_omega_s_within_five_per_cent():
    """gap-probe-slow: the gap probe, then holds of +-0.3, 0.2, 0.1 rps under the PI. Steady
    slow motion is not standstill, so the Stribeck curve below 0.5 rps is in the fit."""
    sd = build_standin(None, (), seed=SEED)
    tr = record("gap-probe-slow", sd, seed=SEED, label=True)
    assert list(tr.meta["phases"]) == ["tracking", "sweep", "chirp", "slow holds"]
    rec = prepare(tr)
    a, b = tr.meta["phases"]["slow holds"]
    holds = (rec.t > a + 0.5) & (rec.t < b) & (np.abs(rec.omega) < STANDSTILL_RPS)
    assert np.mean(rec.moving[holds]) > 0.7  # the holds at 0.1 and 0.2 rps, past their steps
    assert not np.any(rec.moving & (np.abs(rec.omega) < 0.05))
    nom = fit_nominal(rec, rec.fit)
    for name in ("F_S_A", "omega_s_rps", "F_C_A", "F_v_A_per_rps"):
        assert getattr(nom, name) == pytest.approx(getattr(sd.friction, name), rel=0.05), name
    # the plain gap probe's standstill is what it was: nothing below 0.25 rps moves there
    plain = prepare(record("gap-probe", sd, seed=SEED))
    assert not np.any(plain.moving & (np.abs(plain.omega) < STANDSTILL_RPS))
    assert abs(fit_nominal(plain, plain.fit).omega_s_rps / sd.friction.omega_s_rps - 1.0) > 0.05  # why it exists


@pytest.mark.slow
def test_the_whole_diagnosis_runs_on_a_slow_probe_with_its_closed_loop():
    e = make_effect("cogging", amplitude_A=0.018, per_rev=11, phase_rad=1.0)
    doc = diagnose(record("gap-probe-slow", build_standin(None, (e,), seed=SEED), seed=SEED)).to_json()
    assert doc["top_effect"] == "cogging" and doc["recording"]["protocol"] == "gap-probe-slow"
    cl = doc["closed_loop"]
    assert cl["protocol"] == "gap-probe-slow" and cl["nrmse_after"] < cl["nrmse_before"]
    assert any(loc["where"] == "|omega| 0.05-0.25 rps" for loc in doc["location_map"])


def test_locations_put_a_position_bump_where_it_is(null_probe):
    rec = prepare(null_probe)
    x = rec.x
    r = np.where((x > 0.04) & (x < 0.05), 0.01, 0.0) + np.random.default_rng(0).normal(0, 1e-4, rec.n)
    where = locate.locations(rec, r)
    assert where["top"][0]["where"] == "x 4-5 cm" and where["top"][0]["share"] > 0.9
    shares = [e["share"] for e in where["all"] if e["kind"] == "velocity"]
    assert sum(shares) == pytest.approx(1.0)


@pytest.mark.slow
def test_null_recording_has_no_effect(null_probe):
    doc = diagnose(null_probe, closed_loop=False).to_json()
    assert doc["top_effect"] is None and doc["found"] == []
    assert doc["gap"]["unexplained"] == 1.0
    # nothing outside the catalogue either, and the refit is plausible
    assert doc["outside_catalogue"] is False and not doc["plausibility"]["implausible"]
    assert doc["verdict"]["text"].startswith("no gap beyond the noise floor")


@pytest.mark.slow
def test_cogging_is_found_named_and_closed(cogging_probe):
    doc = diagnose(cogging_probe).to_json()
    assert doc["top_effect"] == "cogging"
    top = doc["effects"][0]
    assert top["params"]["per_rev"] == 11 and top["params"]["amplitude_A"] == pytest.approx(0.018, rel=0.1)
    assert top["heldout_shrink"] > 0.8 and doc["gap"]["unexplained"] < 0.2
    assert doc["verdict"]["text"].startswith("explained by cogging (") and doc["outside_catalogue"] is False
    assert any("11 per motor rev" in x["where"] for x in doc["locations"])
    assert doc["closed_loop"]["nrmse_after"] < doc["closed_loop"]["nrmse_before"]
    g = doc["gap"]
    assert g["velocity_prediction"]["after_rps2"] < g["velocity_prediction"]["before_rps2"]


def test_the_shared_base_scan_fits_what_the_joined_designs_fit(null_probe):
    """scan_extra (the base's residuals, never the joined designs) against the least squares
    on [base, extra] for every grid point: the same grid point chosen, the same fit, also with a
    column that is zero on every fitting row (a bump off the stroke) and with no base at all."""
    from stribeck.core.diagnosis.candidates.base import Channel, base_design, scan, scan_extra, u_channel

    rec = prepare(null_probe)
    nom = fit_nominal(rec, rec.fit)
    ch = u_channel(rec)
    rng = np.random.default_rng(5)
    B0 = base_design(rec, nom)
    E = rng.normal(size=(6, rec.n, 2)) * 0.01
    E[:, :, 0] += np.sin(rec.omega * np.arange(1, 7)[:, None])  # grid points that differ
    E[3, :, 1] = 0.0
    E[4, :, :] = 0.0
    E[4, 10:20, 0] = 1.0
    E[4, rec.fit, 0] = 0.0  # nothing on the fitting rows
    y = ch.y + 0.05 * E[2, :, 0]  # grid point 2 is the one in the data
    ch = Channel("u", y, ch.sel)
    for base in (B0, np.zeros((rec.n, 0))):
        X = np.concatenate([np.broadcast_to(base, (E.shape[0], *base.shape)), E], axis=2)
        k, coef, pred = scan(X, ch, rec, "cpu")
        k2, coef2, pred2, base_pred = scan_extra(base, E, ch, rec, "cpu")
        assert k2 == k
        np.testing.assert_allclose(coef2, coef, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(pred2, pred, rtol=0, atol=1e-12)
        if base.shape[1]:  # (without the base the friction in y decides the grid point)
            assert k == 2
            full = scan(base[None], ch, rec, "cpu")[2]
            np.testing.assert_allclose(base_pred, full, rtol=0, atol=1e-12)


def test_the_contact_model_follows_the_carriage_behind_a_gear_play():
    """``_contact`` driven by the motor of a noise-free backlash recording, with the unit's own
    friction and the stand-in's contact (300 Hz), puts the carriage where the recording has it
    and passes the torque the motor's equation needs; with no play it is a stiff string."""
    import math

    from stribeck.core.diagnosis.candidates import channel_x as C
    from stribeck.core.standin.model import BACKLASH_CONTACT_HZ, NO_NOISE

    gap = 0.02
    sd = build_standin(None, (make_effect("backlash", gap_rev=gap),), seed=SEED)
    rec = prepare(record("gap-probe", replace(sd, noise=NO_NOISE), seed=SEED))
    fr = sd.friction
    mu = C.J_MOTOR * C.J_CARRIAGE / (C.J_MOTOR + C.J_CARRIAGE)
    wr = 2 * math.pi * BACKLASH_CONTACT_HZ

    def run(half):
        return C._contact(rec.theta, rec.omega, rec.dt_s, half, wr * wr * mu, 1.4 * wr * mu, fr.F_S_A, fr.F_C_A,
                          fr.omega_s_rps, fr.F_v_A_per_rps, C.J_CARRIAGE, C.CONTACT_SUBSTEPS)  # fmt: skip

    th_c, _, tau = run(0.5 * gap)
    delta = C._stretch(rec)
    assert np.percentile(np.abs(delta), 99) > 0.5 * gap  # the motor does cross the play
    assert np.sqrt(np.mean((rec.x / C.TRAVEL_M_PER_REV - th_c) ** 2)) < 0.05 * gap
    T = rec.u - C.J_MOTOR * rec.domega
    err = np.sqrt(np.mean((T - tau)[rec.moving] ** 2))
    assert err < 0.05 * np.sqrt(np.mean(T[rec.moving] ** 2))
    _, _, tau0 = run(0.0)  # without the play the torque misses the gap's zeros and impacts
    assert np.sqrt(np.mean((T - tau0)[rec.moving] ** 2)) > 2 * err


@pytest.mark.slow
def test_backlash_is_found_with_its_play_and_closes_the_gap():
    sd = build_standin(None, (make_effect("backlash", gap_rev=0.015),), seed=SEED)
    doc = diagnose(record("gap-probe", sd, seed=SEED), closed_loop=False).to_json()
    assert doc["top_effect"] == "backlash"
    top = {e["name"]: e for e in doc["effects"]}["backlash"]
    assert top["heldout_shrink"] > 0.8
    assert 0.010 < top["params"]["gap_rev"] < 0.025  # the play and the contact's compliance trade a little


@pytest.mark.slow
def test_a_drift_beside_a_gear_play_is_found_second_with_its_fall():
    effects = (make_effect("backlash", gap_rev=0.018), make_effect("thermal_drift", fall_per_min=0.3))
    doc = diagnose(record("gap-probe", build_standin(None, effects, seed=SEED), seed=SEED), closed_loop=False).to_json()
    assert doc["found"] == ["backlash", "thermal_drift"]
    drift = {e["name"]: e for e in doc["second_effect_candidates"]}["thermal_drift"]
    assert drift["significant"] and drift["by"] == "DRIFT_SECOND_FLOORS"  # not half of its channel
    assert drift["null_floors_closed"] > 4.0 and drift["gain_A2"] > 0.0  # it closes more of the common gap
    alone = {e["name"]: e for e in doc["effects"]}["backlash"]["heldout_shrink"]
    assert drift["heldout_shrink"] > alone
    assert drift["params"]["fall_per_min"] == pytest.approx(0.3, rel=0.15)  # refitted beside the play


def test_a_rising_viscous_friction_is_no_drift_from_a_cold_start():
    from stribeck.core.diagnosis.candidates import Fitted
    from stribeck.core.diagnosis.selection import DRIFT_SECOND_FLOORS, _drift_beside

    def drift(fall):
        return Fitted("thermal_drift", "u", {"fall_per_min": fall}, 2, 1.0, 0.5, np.zeros(1))

    assert _drift_beside(drift(0.3), DRIFT_SECOND_FLOORS * 2)
    assert not _drift_beside(drift(-0.16), DRIFT_SECOND_FLOORS * 2)  # friction that rises
    assert not _drift_beside(drift(0.3), DRIFT_SECOND_FLOORS * 0.9)
    assert not _drift_beside(drift(float("nan")), DRIFT_SECOND_FLOORS * 2)
    assert not _drift_beside(drift(0.3), None)  # no null recording


def test_what_a_recording_cannot_reveal():
    tr = record("tracking", Standin.unit((), seed=2), seed=2)
    bare = Trace({k: tr[k] for k in ("t", "u", "omega")}, {"source": "rig"})
    names = {x["name"] for x in locate.not_excited(prepare(bare))}
    assert {"current_lag", "time_delay", "string_compliance", "backlash", "cogging", "velocity_sensing"} <= names
    doc = diagnose(bare).to_json()
    assert doc["closed_loop"] is None and doc["noise_floor"] == "time-shifted surrogates"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def stribeck(*args):
    return subprocess.run([sys.executable, "-m", "stribeck.cli", *args], capture_output=True, text=True, cwd=ROOT)


@pytest.mark.slow
def test_bad_recordings_get_a_clear_message_and_exit_2(tmp_path, null_probe, capsys):
    t = np.arange(0, 8, 1e-3)
    ok = "t,u,omega\n" + "\n".join(f"{a},{0.1},{1.0}" for a in t)
    cases = {
        "missing.csv": "t,u\n0,1\n0.001,2\n",
        "nan.csv": ok.replace("\n0.5,0.1,1.0", "\n0.5,nan,1.0"),
        "repeated.csv": ok.replace("\n0.002,", "\n0.001,"),
        "backwards.csv": "t,u,omega\n0,0,0\n0.002,0,0\n0.001,0,0\n" + "\n".join(f"{a},0,0" for a in t[3:]),
        "short.csv": "t,u,omega\n" + "\n".join(f"{a},0.1,1" for a in t[:2000]),
        "slow.csv": "t,u,omega\n" + "\n".join(f"{a},0.1,1" for a in np.arange(0, 20, 0.01)),
        "truncated.csv": ok[: len(ok) // 2].rsplit(",", 1)[0],
        "foreign.csv": "\x89PNG\r\n\x1a\n binary",
        "empty.csv": "",
    }
    from stribeck.cli import main

    for k, (name, text) in enumerate(cases.items()):
        path = str(_write(tmp_path / name, text))
        if k == 0:  # one through a real interpreter; the rest through the same main, in this one
            p = stribeck("diagnose", path, "--json")
            code, err = p.returncode, p.stderr
        else:
            code, err = main(["diagnose", path, "--json"]), capsys.readouterr().err
        assert code == 2, (name, err[-300:])
        assert "error" in err and "Traceback" not in err, (name, err[-300:])
    mcap = write_recording(null_probe, tmp_path / "ok.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 3])
    p = stribeck("diagnose", str(cut))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert stribeck("diagnose", str(tmp_path / "nothing.csv")).returncode == 2
    with pytest.raises(DataError, match="increase"):
        prepare(Trace({"t": np.array([0.0, 1.0, 1.0, *range(2, 20)]), "u": np.zeros(21), "omega": np.zeros(21)}))


@pytest.mark.slow
def test_diagnose_json_shape_from_mcap_at_10_khz(tmp_path, cogging_probe):
    e = make_effect("payload", mass_factor=3.0)
    tr = record("gap-probe", build_standin(None, (e,), seed=3), seed=3, rate_hz=10_000)
    path = write_recording(tr, tmp_path / "p.mcap")
    p = stribeck("diagnose", str(path), "--json")
    assert p.returncode == 0, p.stderr[-500:]
    doc = json.loads(p.stdout)
    assert set(doc) >= {
        "top_effect",
        "effects",
        "gap",
        "locations",
        "nominal",
        "not_excited",
        "closed_loop",
        "elapsed_s",
    }
    assert set(doc["gap"]) >= {"metric", "before", "after", "unexplained"}
    assert set(doc["closed_loop"]) >= {"nrmse_before", "nrmse_after"}
    assert set(doc["effects"][0]) >= {"name", "params", "heldout_shrink", "score", "significant"}
    assert doc["top_effect"] == "payload" and doc["effects"][0]["params"]["mass_factor"] == pytest.approx(3.0, rel=0.1)
    assert doc["recording"]["rate_hz"] == pytest.approx(10_000, rel=1e-3)
    csv = tmp_path / "c.csv"
    write_csv(cogging_probe, csv, cogging_probe.meta)
    assert load(csv).meta == {"source": "stand-in", "protocol": "gap-probe"}


@pytest.mark.slow
def test_withheld_effect_benchmark_small_seeded_run():
    """A small version of `stribeck gap-benchmark` on a seed the thresholds were not set on."""
    cases = plan(seed=SEED, cases=1)
    pick = [c for c in cases if c["kind"] == "null"][:1]
    pick += [c for c in cases if c["kind"] == "single" and c["truth"] in ("position_friction", "payload", "time_delay")]
    results = [run_case(c) for c in pick]
    s = summarize(results)
    assert s["null_false_positive_rate"] == 0.0
    assert s["top1_accuracy"] == 1.0
    assert s["median_heldout_shrink"] > 0.6
    assert s["confusion"]["none"]["none"] == 1
    assert set(s["nominal_error_on_nulls"]) == {"gap-probe"} and s["slow_probe_nominal_error"] is None
    assert {c["protocol"] for c in cases if c["kind"] == "null"} == {"gap-probe", "gap-probe-slow", "tracking"}


def test_the_shortest_recording_is_counted_in_samples():
    """5 s at 10 kHz is 50 000 samples, t = 0 ... 4.9999 s: accepted; one sample fewer
    than 5 s by more than a sample is refused, and the message counts the same way."""
    from stribeck.core.diagnosis.data import MIN_DURATION_S

    def trace(n, rate):
        t = np.arange(n) / rate
        return Trace({"t": t, "u": 0.1 * np.sin(t), "omega": np.sin(t)})

    prepare(trace(int(MIN_DURATION_S * 10_000), 10_000.0))
    prepare(trace(int(MIN_DURATION_S * 1_000), 1_000.0))
    with pytest.raises(DataError, match=r"covers 4\.99 s \(4990 samples at 1000 Hz\): .* at least 5 s"):
        prepare(trace(4990, 1_000.0))


def test_a_refit_gone_negative_drives_no_contact_simulation_to_infinity(null_probe):
    """On a recording of many effects the nominal refit can come out with negative friction (seed 2's
    16th `many` case of `--cases 4`: F_S -0.74 A, F_v -0.016 A/rps): the gear play's carriage then
    gained energy and diverged, and MKL printed its complaint into the --json document. The
    carriage runs on the physical curve, and a design that is not finite is never fitted."""
    from stribeck.core.diagnosis.candidates import channel_x
    from stribeck.core.diagnosis.candidates.base import batched_lstsq

    rec = prepare(null_probe)
    bad = replace(fit_nominal(rec, rec.fit), F_S_A=-0.74, F_C_A=-0.026, F_v_A_per_rps=-0.016)
    X, _ = channel_x._contact_designs(rec, bad, channel_x.BACKLASH_GAPS_REV, 150.0, channel_x.COARSE_SUBSTEPS)
    assert np.isfinite(X).all()
    X[0, rec.fit.argmax(), 1] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        batched_lstsq(X, rec.u, rec.fit)


def test_what_cannot_be_fitted_is_a_stated_limit_and_the_rest_goes_on():
    from stribeck.core.diagnosis.candidates.base import batched_lstsq
    from stribeck.core.diagnosis.limits import Limits

    lim = Limits()
    fit = np.zeros(50, bool)
    fit[:2] = True  # two fitting samples for three columns
    got = lim.attempt("candidate x", "left out", lambda: batched_lstsq(np.ones((1, 50, 3)), np.ones(50), fit), None)
    assert got is None
    assert lim.to_json() == [
        {
            "step": "candidate x",
            "reason": "DataError: 2 fitting samples for 3 columns: too few to fit",
            "consequence": "left out",
        }
    ]
    with pytest.raises(KeyError):  # a bug is not a limit: it still stops the run
        lim.attempt("candidate y", "left out", lambda: {}["k"], None)


def test_a_refit_with_negative_levels_still_makes_a_physical_model_unit():
    from stribeck.core.diagnosis.closedloop import nominal_unit
    from stribeck.core.diagnosis.nominal import NominalFit

    nom = NominalFit(-0.66, -0.7, 0.3, -0.001, 0.0, {}, 8e-5, 0.0)  # F_S < F_C < 0, F_v < 0
    fr = nominal_unit(nom).friction
    assert fr.F_S_A > fr.F_C_A > 0 and fr.F_v_A_per_rps == 0.0
