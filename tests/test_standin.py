"""The real-rig stand-in: each effect alone changes a recording the way its physics says;
with every effect, noise and spread off it is the nominal rig bit for bit; friction never
injects energy; the stiff effects are sub-stepped and stable."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from stribeck.core.errors import ParameterError
from stribeck.core.experiments.protocols import GAP_PROBE
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.params import NOMINAL_FRICTION, NOMINAL_RIG
from stribeck.core.recording.record import record
from stribeck.core.standin import CATALOGUE, Standin, make_effect, parse_effect
from stribeck.core.standin import kernel as K
from stribeck.core.standin.scenarios import build_standin, load_scenario, scenario_names

J = NOMINAL_RIG.J_prime_A_per_rps2
TRAVEL = NOMINAL_RIG.travel_m_per_rev
PHASES = {n: (a, b) for n, a, b in GAP_PROBE.phases()}


def rec(*effects, protocol="gap-probe", rate=1000.0):
    """A clean recording (no noise, no unit spread) of the stand-in with ``effects``."""
    return record(protocol, Standin.unit(effects, spread=None, noise=False), rate_hz=rate)


@pytest.fixture(scope="module")
def nominal():
    return rec()


def residual(tr, key="u"):
    """Current residual against the datasheet's inverse dynamics on the measured motion [A]."""
    return tr[key] - (J * np.gradient(tr["omega"], tr["t"]) + NOMINAL_FRICTION.force_A(tr["omega"]))


def hold(tr, v_rps, settle=0.5):
    """Samples of the sweep's hold at ``v_rps``, after its first half."""
    a, b = PHASES["sweep"]
    idx = np.flatnonzero((tr["t"] > a) & (tr["t"] < b) & (np.abs(tr["omega_ref"] - v_rps) < 1e-9))
    return idx[int(len(idx) * settle) :]


def chirp(tr):
    a, b = PHASES["chirp"]
    return (tr["t"] > a + 0.5) & (tr["t"] < b)


def transfer(tr, y, u, sel, f_lo=3.0, f_hi=48.0):
    """Frequencies [Hz] and the transfer Y/U over the chirp's band (Welch cross-spectra, 1 s
    segments)."""
    fs = 1.0 / np.median(np.diff(tr["t"]))
    f, Puy = signal.csd(u[sel], y[sel], fs=fs, nperseg=int(fs))
    _, Puu = signal.welch(u[sel], fs=fs, nperseg=int(fs))
    band = (f > f_lo) & (f < f_hi)
    return f[band], (Puy / Puu)[band]


def test_no_effects_is_the_nominal_rig_bit_for_bit(nominal):
    for controller in ("pid", "nfl", "pi"):
        a = ClosedLoop(LoopConfig(controller=controller)).run(30_000)
        b = ClosedLoop(LoopConfig(controller=controller, standin=Standin.unit((), spread=None, noise=False))).run(
            30_000
        )
        for k in ("theta", "omega", "u", "x", "i", "friction"):
            assert np.array_equal(a[k], b[k]), (controller, k)
    sim = record("gap-probe", None)
    for k in sim.signals:
        assert np.array_equal(sim[k], nominal[k]), k


def test_cogging_ripple_at_n_per_rev(nominal):
    tr = rec(make_effect("cogging", amplitude_A=0.02, per_rev=9))
    peaks = []
    for t in (nominal, tr):
        i = hold(t, 2.0)
        r = residual(t)[i]
        S = np.abs(np.fft.rfft(r - r.mean())) * 2 / len(r)
        f = np.fft.rfftfreq(len(r), 1e-3)
        expect = 9 * float(np.mean(t["omega"][i]))  # ripples per second at ~2 rps
        near = np.abs(f - expect) < 0.5
        peaks.append((f[np.argmax(S * (f > 3))], S[near].max()))
    assert abs(peaks[1][0] - 18.0) < 0.5
    assert peaks[1][1] > 0.008 and peaks[0][1] < 1e-4  # ripple amplitude [A]


def test_direction_asymmetry_shifts_the_residual_one_way(nominal):
    tr = rec(make_effect("direction_asymmetry", ratio=0.2, direction=1))
    up, down = residual(tr)[hold(tr, 2.0)].mean(), residual(tr)[hold(tr, -2.0)].mean()
    f_up = float(NOMINAL_FRICTION.force_A(2.0))
    assert up == pytest.approx(0.2 * f_up, rel=0.15)
    assert abs(down) < 1e-3
    assert abs(residual(nominal)[hold(nominal, 2.0)].mean()) < 1e-6


def test_backlash_dead_time_at_reversals(nominal):
    gap = 0.02
    tr = rec(make_effect("backlash", gap_rev=gap))
    d = tr["x"] - tr["theta"] * TRAVEL
    hyst = d[hold(tr, -2.0)].mean() - d[hold(tr, 2.0)].mean()
    assert gap * TRAVEL < hyst < 2 * gap * TRAVEL  # the gap plus the contact's deflection
    # at the +2 -> -2 reversal the carriage stands still while the motor crosses the gap
    assert _dead_time_s(tr) > 0.01
    assert abs(_dead_time_s(nominal)) < 2e-3


def _dead_time_s(tr, drop_m=2e-5):
    """Time from the motor's turn to the carriage's turn at the sweep's +2 -> -2 reversal,
    each counted when it has come back ``drop_m`` from its furthest point [s]."""
    a = PHASES["sweep"][0] + 9.0
    w = np.flatnonzero((tr["t"] > a) & (tr["t"] < a + 2.0))
    th, x, t = tr["theta"][w] * TRAVEL, tr["x"][w], tr["t"][w]

    def turned(y):
        top = int(np.argmax(y))
        return t[top + int(np.argmax(y[top:] < y[top] - drop_m))]

    return turned(x) - turned(th)


def test_string_compliance_resonance_peak():
    tr = rec(make_effect("string_compliance", resonance_Hz=36.0, damping_ratio=0.05))
    stretch = tr["theta"] - tr["x"] / TRAVEL
    f, H = transfer(tr, stretch, tr["i"], chirp(tr))
    assert abs(f[np.argmax(np.abs(H))] - 36.0) < 3.0
    assert np.abs(H).max() > 3 * np.abs(H[0])  # resonant gain over the quasi-static one


@pytest.mark.parametrize(
    ("effect", "lag_s"),
    [(make_effect("current_lag", tau_ms=2.0), None), (make_effect("time_delay", samples=3), 3e-4)],
)
def test_current_lag_and_delay_are_phase_lags(effect, lag_s):
    tr = rec(effect, rate=10_000.0)
    f, H = transfer(tr, tr["i"], tr["u"], chirp(tr), 5.0, 45.0)
    phase = np.unwrap(np.angle(H))
    if lag_s is None:  # first order: tan(-phase) = 2 pi f tau
        tau = np.median(np.tan(-phase) / (2 * np.pi * f))
        assert tau == pytest.approx(2e-3, rel=0.1)
        assert np.abs(H[-1]) < 0.9
    else:  # pure delay: phase = -2 pi f T, unit gain
        delay_s = -np.polyfit(2 * np.pi * f, phase, 1)[0]
        assert delay_s == pytest.approx(lag_s, rel=0.1)
        assert np.median(np.abs(H)) == pytest.approx(1.0, abs=0.02)
        assert np.array_equal(tr["i"][3:], tr["u"][:-3])  # at 10 kHz: three samples late, exactly


def test_thermal_drift_residual_changes_with_time():
    tr = rec(make_effect("thermal_drift", fall_per_min=0.4), protocol="tracking")
    r, w = residual(tr), tr["omega"]
    slopes = []
    for a, b in ((0.0, 10.0), (40.0, 50.0)):
        sel = (tr["t"] >= a) & (tr["t"] < b) & (np.abs(w) > 1.0)
        slopes.append(np.polyfit(w[sel], r[sel], 1)[0])  # change of F_v [A/rps]
    fv = NOMINAL_FRICTION.F_v_A_per_rps
    expect = fv * ((0.6 ** (45 / 60)) - (0.6 ** (5 / 60)))
    assert slopes[1] - slopes[0] == pytest.approx(expect, rel=0.3)


def test_payload_changes_the_inertia_estimate(nominal):
    est = []
    for tr in (nominal, rec(make_effect("payload", mass_factor=3.0))):
        w, dw = tr["omega"], np.gradient(tr["omega"], tr["t"])
        m = np.abs(w) > 0.5
        X = np.column_stack([dw, np.sign(w), w])[m]
        est.append(np.linalg.lstsq(X, tr["u"][m], rcond=None)[0][0] / J)
    expected = (NOMINAL_RIG.J_rotor_kgm2 + 3 * NOMINAL_RIG.J_carriage_kgm2) / NOMINAL_RIG.J_kgm2
    assert est[0] == pytest.approx(1.0, abs=0.05)
    assert est[1] == pytest.approx(expected, rel=0.08)


def test_lugre_presliding_under_sub_breakaway_current():
    u = 0.5 * NOMINAL_FRICTION.F_S_A
    ramp = np.linspace(0.0, u, 5000)  # 0.5 s up to half the breakaway current, slowly
    moved = []
    for fx in ((), (make_effect("dynamic_friction", sigma0_A_per_rev=40.0, damping_ratio=1.0),)):
        loop = ClosedLoop(LoopConfig(controller="open_loop", standin=Standin.unit(fx, spread=None, noise=False)))
        loop.run(5000, ramp)
        on = loop.run(2000, u)
        loop.run(5000, ramp[::-1])
        off = loop.run(2000, 0.0)
        moved.append((on["x"][-1], off["x"][-1]))
    assert moved[0] == (0.0, 0.0)  # the nominal rig sticks: Karnopp holds it exactly
    x_on, x_off = moved[1]
    # quasi-static LuGre: d(theta) = dz / (1 - sigma0 z / g), so theta = -(g/sigma0) ln(1 - u/g)
    g = NOMINAL_FRICTION.F_S_A
    assert x_on == pytest.approx(-(g / 40.0) * math.log(1 - u / g) * TRAVEL, rel=0.05)  # ~12 um
    assert 0 < x_off < 0.6 * x_on  # partly elastic: it springs back when the current goes


def test_position_friction_residual_follows_x():
    e = make_effect("position_friction", shape="sine", amplitude=0.25, wavelength_m=0.08)
    tr = rec(e)
    a, b = PHASES["sweep"]
    sel = (tr["t"] > a) & (tr["t"] < b) & (np.abs(tr["omega"]) > 1.5) & (np.abs(np.gradient(tr["omega"])) < 1e-3)
    r = residual(tr)[sel] * np.sign(tr["omega"][sel])
    p = np.sin(2 * np.pi * tr["x"][sel] / 0.08)
    assert np.corrcoef(r, p)[0, 1] > 0.9
    assert np.polyfit(p, r, 1)[0] == pytest.approx(0.25 * NOMINAL_FRICTION.F_C_A, rel=0.15)


def test_velocity_sensing_controller_sees_the_encoder():
    tr = rec(make_effect("velocity_sensing", counts_per_rev=2000, filter_ms=1.0, pot_noise_m=0.0), rate=10_000.0)
    q = tr["theta"] * 2000
    assert np.allclose(q, np.round(q), atol=1e-6)  # point samples at 10 kHz: whole counts
    # velocity from differencing whole counts over 1 ms: multiples of 0.5 rps before the filter
    loop = ClosedLoop(
        LoopConfig(controller="nfl", standin=Standin.unit((make_effect("velocity_sensing"),), spread=None))
    )
    t = loop.run(20_000)
    assert not np.array_equal(t["omega"], t["omega_motor"])
    assert np.max(np.abs(t["omega"] - t["omega_motor"])) > 0.05


def test_logger_noise_and_unit_spread_from_the_seed():
    sd = build_standin(None, (), seed=5)
    a = record("tracking", sd, seed=5)
    b = record("tracking", build_standin(None, (), seed=5), seed=5)
    assert np.array_equal(a["omega"], b["omega"])
    clean = record("tracking", Standin.unit((), spread=None, noise=False))
    assert np.std(a["i"] - a["u"]) == pytest.approx(0.002, rel=0.1)  # measured current noise [A]
    assert sd.rig != NOMINAL_RIG and abs(sd.rig.J_kgm2 / NOMINAL_RIG.J_kgm2 - 1) <= 0.05
    assert not np.array_equal(a["omega"], clean["omega"])
    assert a.meta == {"source": "stand-in", "protocol": "tracking"}  # no effect named unless --label


def test_static_friction_never_injects_energy():
    rng = np.random.default_rng(0)
    sd = Standin.unit(
        (
            make_effect("position_friction", shape="sine", amplitude=0.3, wavelength_m=0.06),
            make_effect("direction_asymmetry", ratio=0.25, direction=-1),
            make_effect("thermal_drift", fall_per_min=0.5),
        ),
        seed=1,
    )
    _, fp, flags, ep = sd.kernel()
    for _ in range(200):  # random trajectories: velocity, position, time
        w = np.cumsum(rng.normal(0, 1.0, 500))
        x = np.clip(np.cumsum(w) * 1e-4 * TRAVEL, -0.15, 0.15)
        t = np.linspace(0, rng.uniform(1, 600), 500)
        p = np.array([K.standin_friction_A(w[k], x[k], t[k], fp, flags, ep) * w[k] for k in range(500)])
        assert p.min() >= 0.0
    bump = Standin.unit((make_effect("position_friction", shape="bump", amplitude=0.6),), spread=None)
    _, fp, flags, ep = bump.kernel()
    for x in np.linspace(-0.15, 0.15, 301):
        assert K.standin_friction_A(1.0, x, 0.0, fp, flags, ep) > 0
    with pytest.raises(ParameterError):
        Standin.unit((make_effect("position_friction", amplitude=1.2),))


def _lugre_power_min(sigma1, decay, sigma0=80.0):
    """min over a grid of F*omega - d/dt(sigma0 z^2/2): negative = energy injected [W-like, A*rps]."""
    worst, fp = np.inf, NOMINAL_FRICTION.kernel_params()
    for w in np.linspace(-15, 15, 301):
        g = K.stribeck_level_A(w, fp)
        for z in np.linspace(-1.5, 1.5, 61) * g / sigma0:
            f, zdot = K.lugre_force_A(z, w, g, sigma0, sigma1, decay, 0.0)
            worst = min(worst, f * w - sigma0 * z * zdot)
    return worst


def test_lugre_damping_keeps_the_model_dissipative():
    J_c = NOMINAL_RIG.J_prime_A_per_rps2
    sigma1 = 2 * 1.5 * math.sqrt(80.0 * J_c * 4)  # the largest of the ranges, with a payload
    assert _lugre_power_min(sigma1, 0.32) >= -1e-12  # the project's sigma1(omega)
    assert _lugre_power_min(sigma1, 1e6) < 0  # a constant sigma1 injects energy somewhere
    # and along a simulated trajectory: work done on the bristles >= what they store
    rng = np.random.default_rng(3)
    fp = NOMINAL_FRICTION.kernel_params()
    for _ in range(20):
        w = 3 * np.sin(np.cumsum(rng.uniform(0, 0.01, 20_000))) + rng.normal(0, 0.3)
        h, z, work = 1e-5, 0.0, 0.0
        for k in range(len(w)):
            g = K.stribeck_level_A(w[k], fp)
            f, _ = K.lugre_force_A(z, w[k], g, 80.0, sigma1, 0.32, 0.0)
            work += f * w[k] * h
            z = K.lugre_z_next(z, w[k], g, 80.0, h)
        assert work >= 0.5 * 80.0 * z * z - 1e-9
    with pytest.raises(ParameterError, match="inject energy"):
        Standin.unit((make_effect("dynamic_friction", sigma0_A_per_rev=1000, damping_ratio=3, damping_decay_rps=2),))


def test_stiff_effects_are_sub_stepped_and_stable():
    stiff = Standin.unit(
        (
            make_effect("dynamic_friction", sigma0_A_per_rev=80.0, damping_ratio=1.5),
            make_effect("string_compliance", resonance_Hz=200.0, damping_ratio=0.02),
            make_effect("backlash", gap_rev=0.03),
            make_effect("cogging"),
        ),
        spread=None,
        noise=False,
    )
    n_sub = int(stiff.kernel()[3][K.E_NSUB])
    assert n_sub >= 2
    out = []
    for factor in (1, 4):  # tracking under NFL with the computed sub-steps and four times as many
        loop = ClosedLoop(LoopConfig(controller="nfl", standin=stiff))
        loop._sd[3][K.E_NSUB] = n_sub * factor
        out.append(loop.run(20_000))
    for tr in out:
        assert np.isfinite(tr["omega_motor"]).all() and np.abs(tr["omega_motor"]).max() < 20
    # converged: finer sub-steps move the carriage's path by a tiny fraction of its excursion
    assert np.max(np.abs(out[0]["x"] - out[1]["x"])) < 1e-3 * np.ptp(out[1]["x"])


def test_every_effect_and_the_scenarios_run():
    assert {"lab-rig", "every-effect"} <= set(scenario_names())
    assert [e.name for e in load_scenario("every-effect")] == list(CATALOGUE)
    lab = build_standin("lab-rig", seed=0)
    assert len(lab.effects) >= 4
    tr = record("gap-probe", lab, seed=0)
    assert np.isfinite(np.column_stack(list(tr.signals.values()))).all()
    assert np.abs(tr["x"]).max() < 0.15
    with pytest.raises(ParameterError):
        load_scenario("no-such")
    with pytest.raises(ParameterError):
        parse_effect("cogging:per_rev=2.5")
    e = parse_effect("cogging:amplitude_A=0.02,per_rev=9")
    assert (e.amplitude_A, e.per_rev) == (0.02, 9)
