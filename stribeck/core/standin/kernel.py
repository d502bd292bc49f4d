"""The stand-in's compiled closed loop: the nominal loop of :mod:`stribeck.core.loop` with the
effects of :mod:`stribeck.core.standin.effects` switched in by ``flags``.

Order of one step k (as the nominal loop, with the effects in their places):
sensors (encoder quantisation, velocity by differencing and filtering) -> reference ->
network and controller on what the sensors say -> command delay -> amplifier (first-order
lag) -> mechanics over ``n_sub`` sub-steps: one rigid inertia with Karnopp sticking
(:func:`stribeck.core.rig.rig_step`) or LuGre bristles, or two inertias (motor, carriage) joined by a
string spring and a gear dead zone; cogging acts on the motor, friction on the carriage.

With no flag set, every operation is the nominal loop's, in the same order, so the stand-in
with no effects reproduces :func:`stribeck.core.loop.run_block` bit for bit (tested).

State ``xs`` (float64[N_STATE]) and ring buffers ``buf`` (float64[N_BUF]) are advanced in
place; parameters: ``plant`` (the unit's own dt, J', band, stop), ``fp`` (its asymmetric
Tustin 8-vector), ``ep`` (effect parameters, indices E_*).
"""

from __future__ import annotations

import math

from numba import njit

from stribeck.core.control.vectors import N_CS
from stribeck.core.reference import SINE_RESYNC_STEPS, reference_step
from stribeck.core.rig import _gauss, friction_A, rig_step
from stribeck.core.step import cogging_feed_forward, controller_step, friction_estimate, registers
from stribeck.core.trips import G_CODE, G_K, G_RUN, G_SAT, G_VALUE, guard_limits, guard_sample

# flags
F_LUGRE, F_POSITION, F_COGGING, F_TWO_MASS, F_BACKLASH, F_LAG, F_SENSING, F_DELAY, F_DRIFT = (1 << i for i in range(9))
F_STROKE, F_DRAG, F_DRUM = (1 << i for i in range(9, 12))
"""the test-only effects outside the catalogue (:mod:`stribeck.core.standin.outside`)"""
F_EXTERNAL = F_STROKE | F_DRAG | F_DRUM

# effect parameter vector ep
(
    E_SIGMA0,
    E_SIGMA1,
    E_SIGMA1_DECAY,
    E_POS_SHAPE,
    E_POS_AMP,
    E_POS_WAVE,
    E_POS_PHASE,
    E_POS_CENTER,
    E_POS_WIDTH,
    E_COG_AMP,
    E_COG_N,
    E_COG_PHASE,
    E_K,
    E_C,
    E_JM,
    E_JC,
    E_HALF_GAP,
    E_LAG_A,
    E_COUNTS,
    E_DIFF_N,
    E_FILT_A,
    E_DELAY_N,
    E_DRIFT_RATE,
    E_NSUB,
    E_TRAVEL,
    E_STROKE_SLOPE,
    E_STROKE_CENTER,
    E_DRAG_C,
    E_DRUM_AMP,
    E_DRUM_ORDER,
    E_DRUM_PHASE,
) = range(31)
N_EP = 31

# state xs
(
    X_THETA_M,
    X_OMEGA_M,
    X_SEEN_PREV,
    X_THETA_C,
    X_OMEGA_C,
    X_Z,
    X_I,
    X_OMEGA_F,
    X_INTEG,
    X_FILT,
) = range(10)
N_STATE = X_INTEG + N_CS
"""the controller's state vector (:mod:`stribeck.core.control.vectors`) is the tail from X_INTEG"""
DELAY_RING = 8
ENC_RING = 32
N_BUF = DELAY_RING + ENC_RING

# rows of the output
(
    O_THETA,
    O_OMEGA,
    O_U,
    O_FHAT,
    O_FRICTION,
    O_OMEGA_REF,
    O_THETA_REF,
    O_I,
    O_THETA_C,
    O_THETA_M,
    O_OMEGA_M,
) = range(11)
N_OUT = 11


@njit(cache=True)
def stribeck_level_A(omega, fp):
    """g(omega) [A]: the Coulomb + Stribeck part of the (asymmetric) Tustin curve, > 0; the
    + side at omega = 0."""
    if omega >= 0.0:
        return fp[1] + (fp[0] - fp[1]) * _gauss(omega / fp[2])
    return fp[5] + (fp[4] - fp[5]) * _gauss(omega / fp[6])


@njit(cache=True)
def lugre_force_A(z, omega, g, sigma0, sigma1, decay, fv):
    """LuGre friction [A] at bristle deflection ``z`` [rev], velocity ``omega`` [rps], level
    ``g`` [A]; returns (F [A], dz/dt [rps])."""
    zdot = omega - sigma0 * abs(omega) * z / g
    s1 = sigma1 * _gauss(omega / decay)
    return sigma0 * z + s1 * zdot + fv * omega, zdot


@njit(cache=True)
def lugre_z_next(z, omega, g, sigma0, h):
    """Bristle deflection after ``h`` [s] at constant ``omega`` [rps]: the exact solution of the
    linear ODE (stable however stiff it is)."""
    a = sigma0 * abs(omega) / g
    if a * h < 1e-12:
        return z + h * omega
    z_ss = g / sigma0 if omega > 0.0 else -g / sigma0
    return z_ss + (z - z_ss) * math.exp(-a * h)


@njit(cache=True)
def position_factor(x, ep):
    """1 + p(x): the factor on Coulomb and static levels at carriage position ``x`` [m]."""
    if ep[E_POS_SHAPE] == 0.0:
        return 1.0 + ep[E_POS_AMP] * math.sin(2.0 * math.pi * x / ep[E_POS_WAVE] + ep[E_POS_PHASE])
    d = x - ep[E_POS_CENTER]
    w = ep[E_POS_WIDTH]
    if abs(d) >= 0.5 * w:
        return 1.0
    return 1.0 + ep[E_POS_AMP] * 0.5 * (1.0 + math.cos(2.0 * math.pi * d / w))


@njit(cache=True)
def effective_fp(fp, flags, ep, x, t):
    """The friction 8-vector at carriage position ``x`` [m] and time ``t`` [s]."""
    fs_p, fc_p, ws_p, fv_p, fs_n, fc_n, ws_n, fv_n = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7]
    if flags & F_POSITION:
        p = position_factor(x, ep)
        fs_p, fc_p, fs_n, fc_n = fs_p * p, fc_p * p, fs_n * p, fc_n * p
    if flags & F_DRIFT:
        d = math.exp(ep[E_DRIFT_RATE] * t)
        fv_p, fv_n = fv_p * d, fv_n * d
    return (fs_p, fc_p, ws_p, fv_p, fs_n, fc_n, ws_n, fv_n)


@njit(cache=True)
def standin_friction_A(omega, x, t, fp, flags, ep):
    """Static friction [A] at velocity ``omega`` [rps], position ``x`` [m], time ``t`` [s]: the
    stand-in's curve outside the Karnopp band (for the energy tests and plots)."""
    return friction_A(omega, effective_fp(fp, flags, ep, x, t))


@njit(cache=True)
def external_force_A(x, omega, theta_m, flags, ep):
    """The test-only forces outside the catalogue [A] at carriage position ``x`` [m], velocity
    ``omega`` [rps] and motor angle ``theta_m`` [rev] (:mod:`stribeck.core.standin.outside`): a force
    along the stroke, a drag growing with the square of the speed, a ripple locked to the drum."""
    f = 0.0
    if flags & F_STROKE:
        f += ep[E_STROKE_SLOPE] * (x - ep[E_STROKE_CENTER])
    if flags & F_DRAG:
        f += ep[E_DRAG_C] * omega * abs(omega)
    if flags & F_DRUM:
        f += ep[E_DRUM_AMP] * math.sin(2.0 * math.pi * ep[E_DRUM_ORDER] * theta_m + ep[E_DRUM_PHASE])
    return f


@njit(cache=True)
def _lugre_body(theta, omega, z, drive, J, fp, ep, h, stop):
    """One sub-step of a body of inertia ``J`` [A per rps/s] under ``drive`` [A] with LuGre
    friction; semi-implicit: velocity from the force at the start, then z (exact) and angle
    from the new velocity. Returns (theta, omega, z, friction [A])."""
    g = stribeck_level_A(omega, fp)
    fv = fp[3] if omega >= 0.0 else fp[7]
    fr, _ = lugre_force_A(z, omega, g, ep[E_SIGMA0], ep[E_SIGMA1], ep[E_SIGMA1_DECAY], fv)
    omega_n = omega + h * (drive - fr) / J
    z = lugre_z_next(z, omega_n, stribeck_level_A(omega_n, fp), ep[E_SIGMA0], h)
    theta_n = theta + h * omega_n
    if theta_n > stop:
        theta_n = stop
        if omega_n > 0.0:
            omega_n = 0.0
    elif theta_n < -stop:
        theta_n = -stop
        if omega_n < 0.0:
            omega_n = 0.0
    return theta_n, omega_n, z, fr


@njit(cache=True, nogil=True)
def standin_block(  # noqa: C901, PLR0912, PLR0915 - one compiled loop per block, its state held in registers
    k0, xs, buf, plant, fp, flags, ep, ckind, cp, W1, W2, rkind, rp, rtab, rs, rk0, rth0, u_ref, out, guard
):
    """Step ``out.shape[1]`` samples of the stand-in from step ``k0``; see the module docstring.
    Rows of ``out``: the sensed angle [rev] and velocity [rps], u [A], F_hat [A], friction [A],
    omega_ref [rps], theta_ref [rev], current [A], carriage angle [rev], motor angle [rev] and
    velocity [rps] (true). ``guard``: the protective trips, as in :func:`stribeck.core.loop.run_block`;
    a trip also disables the amplifier at once (current zero, the delayed commands dropped)."""
    plant, fp, cp, W1, W2, rp = registers(plant, fp, cp, W1, W2, rp)
    gl = guard_limits(guard)
    g_on = gl[0]
    follow_on = gl[2] and ckind != 0  # open loop: no velocity loop to follow
    run, sat, code = int(guard[G_RUN]), int(guard[G_SAT]), int(guard[G_CODE])
    k_trip, value = guard[G_K], guard[G_VALUE]
    dt = plant[0]
    n_sub = int(ep[E_NSUB])
    h = dt / n_sub
    stop = plant[3]
    travel = ep[E_TRAVEL]
    th_m, w_m, seen_prev = xs[X_THETA_M], xs[X_OMEGA_M], xs[X_SEEN_PREV]
    th_c, w_c, z, cur, w_f = xs[X_THETA_C], xs[X_OMEGA_C], xs[X_Z], xs[X_I], xs[X_OMEGA_F]
    integ, filt = xs[X_INTEG], xs[X_FILT]
    cs = xs[X_INTEG:]  # the controller's state (stribeck.core.control.vectors); integ, filt kept in registers
    ph_s, ph_c, started = rs[0], rs[1], rs[2]
    rot_c, rot_s = math.cos(rp[1] * dt), math.sin(rp[1] * dt)
    sync = (k0 - rk0) % SINE_RESYNC_STEPS
    counts = ep[E_COUNTS]
    n_diff = int(ep[E_DIFF_N])
    n_delay = int(ep[E_DELAY_N])
    two_mass = flags & F_TWO_MASS
    for j in range(out.shape[1]):
        k = k0 + j
        # sensors: what the controller sees
        if flags & F_SENSING:
            q = math.floor(th_m * counts) / counts
            buf[DELAY_RING + k % ENC_RING] = q
            w_diff = (q - buf[DELAY_RING + (k - n_diff) % ENC_RING]) / (n_diff * dt)
            w_f = w_f + ep[E_FILT_A] * (w_diff - w_f)
            th_seen, w_seen = q, w_f
        else:
            th_seen, w_seen = th_m, w_m
        w_ref, dw_ref, th_ref, ph_s, ph_c, started, sync = reference_step(
            rkind, rp, rtab, k - rk0, dt, ph_s, ph_c, started, sync, rot_c, rot_s
        )
        th_ref += rth0
        fh = friction_estimate(ckind, cp, cs, w_seen, seen_prev, W1, W2, dt) + cogging_feed_forward(cp, th_seen)
        u, integ, filt = controller_step(
            ckind, cp, cs, w_ref - w_seen, th_ref - th_seen, dw_ref, fh, integ, filt, u_ref[j], dt
        )
        # the carriage's angle as the trace reports it
        th_x = th_c if two_mass else th_m
        if g_on:
            if code == 0:
                code, value, run, sat = guard_sample(
                    gl, follow_on, run, sat, th_seen, w_seen, th_x, u, fh, w_ref - w_seen, dt
                )
                if code != 0:
                    k_trip = k
                    buf[:DELAY_RING] = 0.0
            if code != 0:
                u = 0.0
        # command delay and amplifier
        if flags & F_DELAY:
            u_app = buf[(k - n_delay) % DELAY_RING]
            buf[k % DELAY_RING] = u
        else:
            u_app = u
        cur = cur + ep[E_LAG_A] * (u_app - cur) if flags & F_LAG else u_app
        if code != 0:
            cur = 0.0
        # mechanics
        x_c = th_x * travel
        f = effective_fp(fp, flags, ep, x_c, k * dt) if flags & (F_POSITION | F_DRIFT) else fp
        out[O_THETA_REF, j] = th_ref
        out[O_THETA, j] = th_seen
        out[O_OMEGA, j] = w_seen
        out[O_THETA_C, j] = th_x
        out[O_THETA_M, j] = th_m
        out[O_OMEGA_M, j] = w_m
        if not two_mass:
            drive = cur
            if flags & F_COGGING:
                drive = cur - ep[E_COG_AMP] * math.sin(2.0 * math.pi * ep[E_COG_N] * th_m + ep[E_COG_PHASE])
            if flags & F_EXTERNAL:
                drive -= external_force_A(x_c, w_m, th_m, flags, ep)
            if flags & F_LUGRE:
                fr = 0.0
                for _ in range(n_sub):
                    th_m, w_m, z, fr = _lugre_body(th_m, w_m, z, drive, plant[1], f, ep, h, stop)
            else:
                th_m, w_m, fr = rig_step(th_m, w_m, drive, f, plant)
        else:
            fr = 0.0
            jm, jc, kk, cc, half = ep[E_JM], ep[E_JC], ep[E_K], ep[E_C], ep[E_HALF_GAP]
            plant_c = (h, jc, plant[2], stop)
            for _ in range(n_sub):
                d = th_m - th_c
                if flags & F_BACKLASH:
                    if d > half:
                        tau = kk * (d - half) + cc * (w_m - w_c)
                    elif d < -half:
                        tau = kk * (d + half) + cc * (w_m - w_c)
                    else:
                        tau = 0.0
                else:
                    tau = kk * d + cc * (w_m - w_c)
                drive_m = cur - tau
                if flags & F_COGGING:
                    drive_m -= ep[E_COG_AMP] * math.sin(2.0 * math.pi * ep[E_COG_N] * th_m + ep[E_COG_PHASE])
                w_m = w_m + h * drive_m / jm
                th_m = th_m + h * w_m
                tau_c = tau
                if flags & F_EXTERNAL:
                    tau_c = tau - external_force_A(th_c * travel, w_c, th_m, flags, ep)
                if flags & F_LUGRE:
                    th_c, w_c, z, fr = _lugre_body(th_c, w_c, z, tau_c, jc, f, ep, h, stop)
                else:
                    th_c, w_c, fr = rig_step(th_c, w_c, tau_c, f, plant_c)
        out[O_U, j] = u
        out[O_FHAT, j] = fh
        out[O_FRICTION, j] = fr
        out[O_OMEGA_REF, j] = w_ref
        out[O_I, j] = cur
        seen_prev = w_seen
    xs[X_THETA_M], xs[X_OMEGA_M], xs[X_SEEN_PREV] = th_m, w_m, seen_prev
    xs[X_THETA_C], xs[X_OMEGA_C], xs[X_Z], xs[X_I], xs[X_OMEGA_F] = th_c, w_c, z, cur, w_f
    xs[X_INTEG], xs[X_FILT] = integ, filt
    rs[0], rs[1], rs[2] = ph_s, ph_c, started
    if g_on:
        guard[G_RUN], guard[G_SAT], guard[G_CODE], guard[G_K], guard[G_VALUE] = run, sat, code, k_trip, value
