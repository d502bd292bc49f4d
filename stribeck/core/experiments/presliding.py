"""The presliding test, for the LuGre compensator (``lugre``): a current sine well below
breakaway, open loop, from rest; the rig answers with a bristle deflection, not a slide.

In presliding the LuGre friction is F = sigma0*z + (sigma1 + F_v)*dz/dt with z the motor's
displacement (dz/dt = omega while sigma0*|z| << g), so the recorded current i and angle theta
satisfy the linear regression  i - J'*d2(theta)/dt2 = sigma0*theta + (sigma1 + F_v)*d(theta)/dt
+ c, solved by least squares (J' the datasheet's, F_v the static curve's). At 20 Hz with an
amplitude of 0.2*F_S the stiffness term carries most of the current and the damping a quarter
of it, so both are identifiable; the inertia's share is ~2 %. The nominal Karnopp rig does not
move at all below breakaway: the test says so instead of giving numbers.

:func:`static_curve` fits the Tustin curve (F_C, F_S, omega_s, F_v) to the identification's
velocity-current pairs; :func:`lugre_gains` joins both into the compensator's gains.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass, replace

import numpy as np

from stribeck.core.control import LuGreGains
from stribeck.core.experiments.identify import finish, run_blocks
from stribeck.core.friction import Tustin
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.params import GAIN_SETS, NOMINAL_FRICTION, NOMINAL_RIG
from stribeck.core.reference import Constant
from stribeck.core.trace import Trace

FREQUENCY_HZ = 20.0
"""the sine's frequency [Hz], well below the bristle mode (sqrt(sigma0/J')/2pi ~ 140 Hz for 40 A/rev)"""
AMPLITUDE_OF_FS = 0.2
"""the sine's amplitude as a share of the static level F_S [-]: deep in presliding"""
DURATION_S = 0.5
MOVED_REV = 1e-9
"""below this peak displacement [rev] the rig did not move: no presliding"""


@dataclass(frozen=True)
class PreslidingResult:
    presliding: bool
    """the rig moved below breakaway (a LuGre-like bristle deflection)"""
    message: str
    sigma0_A_per_rev: float | None
    """bristle stiffness [A/rev]"""
    sigma1_A_per_rps: float | None
    """bristle damping at rest [A/rps]"""
    amplitude_A: float
    frequency_Hz: float
    displacement_rev: float
    """peak displacement from the start [rev]"""

    def to_json(self) -> dict:
        return dict(self.__dict__)


def presliding_test(
    standin=None,
    F_S_A: float = NOMINAL_FRICTION.F_S_A,
    F_v_A_per_rps: float = NOMINAL_FRICTION.F_v_A_per_rps,
    rig=NOMINAL_RIG,
) -> PreslidingResult:
    """Run the test on ``standin`` (None: the nominal rig), from rest at t = 0; ``F_S_A`` [A]
    and ``F_v_A_per_rps`` [A/rps] from the static curve."""
    loop = ClosedLoop(LoopConfig(controller="open_loop", reference=Constant(0.0), rig=rig, standin=standin))
    return finish(presliding_procedure(loop, F_S_A, F_v_A_per_rps, rest_s=0.0))


REST_S = 0.3
"""[s] of zero current before the sine on a live rig, which may have been moving: the carriage
stops well within it (its friction decelerates it by ~2000 rps/s)"""


def presliding_procedure(
    loop: ClosedLoop, F_S_A: float, F_v_A_per_rps: float, block_steps: int = 10_000, rest_s: float = REST_S
) -> Generator[Trace, None, PreslidingResult]:
    """The test on ``loop`` as it is (its rig, its stand-in), open loop: ``rest_s`` at zero
    current, then the sine; yields each block's trace and returns the fit."""
    rig = loop.config.rig
    idle = replace(loop.config, controller="open_loop", gains=None, reference=Constant(0.0))
    loop.configure(idle, reset_controller=True)
    dt = rig.dt_s
    yield from run_blocks(loop, round(rest_s / dt), block_steps)
    amp = AMPLITUDE_OF_FS * F_S_A
    n = round(DURATION_S / dt)
    u = amp * np.sin(2.0 * math.pi * FREQUENCY_HZ * np.arange(n) * dt)
    traces = []
    for a in range(0, n, block_steps):
        traces.append(loop.run(len(u[a : a + block_steps]), u[a : a + block_steps]))
        yield traces[-1]
    return _fit(Trace.concat(traces), amp, F_v_A_per_rps, rig)


def _fit(tr: Trace, amp: float, F_v_A_per_rps: float, rig) -> PreslidingResult:
    dt, n = rig.dt_s, len(tr)
    th = tr["theta"] - tr["theta"][0]
    moved = float(np.abs(th).max())
    if moved < MOVED_REV:
        return PreslidingResult(
            False,
            "no presliding: the rig does not move at all below breakaway (Karnopp sticking), so a LuGre "
            "compensator's sigma0 and sigma1 cannot be identified here; use nfl on this rig",
            None,
            None,
            amp,
            FREQUENCY_HZ,
            moved,
        )
    i = tr["i"]
    w = np.gradient(th, dt)
    acc = np.gradient(w, dt)
    keep = slice(round(0.1 / dt), n - 2)  # after the start, away from the ends of the differences
    X = np.stack([th[keep], w[keep], np.ones_like(th[keep])], axis=1)
    y = i[keep] - rig.J_prime_A_per_rps2 * acc[keep]
    (s0, c, _), *_ = np.linalg.lstsq(X, y, rcond=None)
    return PreslidingResult(
        True,
        f"presliding: {moved:.3g} rev peak under {amp:.3g} A at {FREQUENCY_HZ:g} Hz",
        float(s0),
        float(max(0.0, c - F_v_A_per_rps)),
        amp,
        FREQUENCY_HZ,
        moved,
    )


def static_curve(omega_rps: np.ndarray, current_A: np.ndarray) -> Tustin:
    """The symmetric Tustin curve fitted to velocity-current pairs (the identification's), by
    least squares on |omega| and the current's sign-corrected value."""
    from scipy.optimize import least_squares

    w, i = np.abs(np.asarray(omega_rps, float)), np.asarray(current_A, float) * np.sign(omega_rps)
    f0 = NOMINAL_FRICTION

    def res(p):
        fs, fc, ws, fv = p
        return fc + (fs - fc) * np.exp(-((w / ws) ** 2)) + fv * w - i

    p0 = (f0.F_S_A, f0.F_C_A, f0.omega_s_rps, f0.F_v_A_per_rps)
    fit = least_squares(res, p0, bounds=([0.0, 0.0, 1e-3, 0.0], [1.5, 1.5, 10.0, 0.1]))
    fs, fc, ws, fv = fit.x
    return Tustin(F_S_A=float(max(fs, fc + 1e-6)), F_C_A=float(fc), omega_s_rps=float(ws), F_v_A_per_rps=float(fv))


def lugre_gains(curve: Tustin, pre: PreslidingResult, gain_set: str = "sim") -> LuGreGains:
    """The compensator's gains: the outer loop of ``gain_set``, the static curve, the bristles."""
    if not pre.presliding:
        raise ValueError(pre.message)
    return replace(
        GAIN_SETS[gain_set]["lugre"],
        sigma0=pre.sigma0_A_per_rev,
        sigma1=pre.sigma1_A_per_rps,
        F_C=curve.F_C_A,
        F_S=curve.F_S_A,
        omega_s=curve.omega_s_rps,
        F_v=curve.F_v_A_per_rps,
    )
