"""Adaptive NFL (``nfl_adaptive``): the NFL of :mod:`stribeck.core.control.nfl` whose output weights W2
are adapted online by recursive least squares with forgetting, on the friction the controller
sees.

Regression. The plant is J' d(omega)/dt = i - F(omega). With the command u standing in for
the current i (the amplifier follows it within a millisecond), the friction over one step is
y = u_{k-1} - J_hat*(omega_k - omega_{k-1})/dt, and the network is linear in W2 once W1 is
fixed: F_hat = W2 . h(omega), h the three hidden outputs. The raw difference quotient is noisy
(quantised encoders, the delay, the bristles), so u, omega and h all pass through the same
first-order filter (time constant ``filter_s``) before the fit: a linear filter on both sides
keeps the relation exact and needs no numerical derivative (d(omega_f)/dt is a difference of
filtered values). This target was chosen over the gradient law on the velocity error
(dW2/dt = gamma*h*e, stable because the error dynamics s/(s^2 + kv s + kp) are positive real)
because RLS needs no step size tuned per weight (the hidden outputs differ by three orders of
magnitude: the viscous neuron's is ~0.007 at 12 rps, the sign neuron's 1; the fit runs on each
neuron's share of F_hat at 10 rps, ``scale``, so one P0 suits all three) and converges within a
cycle; the forgetting factor lambda lets it follow a slow change of the friction (temperature,
wear; not of the inertia, which the network does not hold: with a payload the weights take up
what J_hat leaves, README).

Guards against drift: no update while |omega| or |omega_{k-1}| is inside the dead band or
within ``hold`` steps after (at standstill there is no excitation and the Karnopp/bristle
friction is not the curve); each weight is projected onto its bounds after every update; the
covariance stops forgetting once its trace reaches ``pmax`` (no wind-up); the output weight of a
neuron whose inputs are all pruned stays zero; a reset restores the start weights and P0*I.
"""

from numba import njit

from stribeck.core.control.vectors import (
    C_ACTIVE,
    C_ADAPT,
    C_DEADBAND,
    C_FILT_A,
    C_HI,
    C_HOLD,
    C_JHAT,
    C_LAMBDA,
    C_LO,
    C_P0,
    C_PMAX,
    C_SCALE,
    S_MOVING,
    S_P,
    S_PHIF,
    S_UF,
    S_UPDATES,
    S_W2,
    S_WF,
)
from stribeck.core.network.model import _tanh


@njit(cache=True)
def adaptive_f_hat(cp, cs, w, w_prev, W1, dt):
    """One step of the adaptation at velocity ``w`` [rps] (``w_prev`` one step earlier), then
    the friction estimate [A] with the adapted weights. Call :func:`after_command` with the
    step's command."""
    h0 = _tanh(W1[0][0] * w + W1[0][1] * w_prev)
    h1 = _tanh(W1[1][0] * w + W1[1][1] * w_prev)
    h2 = _tanh(W1[2][0] * w + W1[2][1] * w_prev)
    a = cp[C_FILT_A]
    wf_old = cs[S_WF]
    wf = wf_old + a * (w - wf_old)
    cs[S_WF] = wf
    if abs(w) > cp[C_DEADBAND] and abs(w_prev) > cp[C_DEADBAND]:
        cs[S_MOVING] += 1.0
    else:
        cs[S_MOVING] = 0.0
    if cp[C_ADAPT] > 0.0 and cs[S_MOVING] > cp[C_HOLD]:
        y = cs[S_UF] - cp[C_JHAT] * (wf - wf_old) / dt  # filtered friction over the last step [A]
        _rls(cp, cs, cs[S_PHIF] * cp[C_ACTIVE], cs[S_PHIF + 1] * cp[C_ACTIVE + 1], cs[S_PHIF + 2] * cp[C_ACTIVE + 2], y)
    cs[S_PHIF] += a * (h0 - cs[S_PHIF])
    cs[S_PHIF + 1] += a * (h1 - cs[S_PHIF + 1])
    cs[S_PHIF + 2] += a * (h2 - cs[S_PHIF + 2])
    return cs[S_W2] * h0 + cs[S_W2 + 1] * h1 + cs[S_W2 + 2] * h2


@njit(cache=True)
def after_command(cp, cs, u):
    """Advance the filtered command with this step's ``u`` [A]."""
    cs[S_UF] += cp[C_FILT_A] * (u - cs[S_UF])


@njit(cache=True)
def _rls(cp, cs, h0, h1, h2, y):
    """One RLS step on the filtered hidden outputs ``h`` and friction ``y`` [A], in the scaled
    coordinates v = W2*scale, phi = h/scale (the covariance is of v); symmetric update."""
    lam = cp[C_LAMBDA]
    p = (h0 / cp[C_SCALE], h1 / cp[C_SCALE + 1], h2 / cp[C_SCALE + 2])
    P = cs[S_P : S_P + 9]
    g0 = P[0] * p[0] + P[1] * p[1] + P[2] * p[2]  # P phi
    g1 = P[3] * p[0] + P[4] * p[1] + P[5] * p[2]
    g2 = P[6] * p[0] + P[7] * p[1] + P[8] * p[2]
    den = lam + p[0] * g0 + p[1] * g1 + p[2] * g2
    if not den > lam * 0.5 or not (P[0] > 0.0 and P[4] > 0.0 and P[8] > 0.0):  # lost its definiteness: restart P
        for i in range(9):
            P[i] = cp[C_P0] if i % 4 == 0 else 0.0
        return
    err = y - (cs[S_W2] * h0 + cs[S_W2 + 1] * h1 + cs[S_W2 + 2] * h2)
    g = (g0, g1, g2)
    for i in range(3):
        lo, hi = cp[C_LO + i], cp[C_HI + i]
        v = cs[S_W2 + i] + g[i] / den * err / cp[C_SCALE + i]
        if cp[C_ACTIVE + i] == 0.0:
            v = 0.0
        cs[S_W2 + i] = lo if v < lo else (hi if v > hi else v)
    # P <- (P - g g^T/den) / lambda, forgetting only below the cap; kept exactly symmetric
    f = 1.0 / lam if P[0] + P[4] + P[8] < cp[C_PMAX] else 1.0
    for i in range(3):
        for j in range(i, 3):
            v = (0.5 * (P[3 * i + j] + P[3 * j + i]) - g[i] * g[j] / den) * f
            P[3 * i + j] = v
            P[3 * j + i] = v
    cs[S_UPDATES] += 1.0
