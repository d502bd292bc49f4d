"""The closed loop (rig + controller + network), stepped in blocks.

Why numba: one step is a few dozen floating-point operations with branches (Karnopp,
clamp, anti-windup) and a dependency from each step to the next, so it cannot be
vectorised over time; the interpreter spends ~10 us per step on it, numba's compiled
block about 50 ns. The kernel is compiled once and cached on disk (``cache=True``).

:func:`run_block` is pure apart from writing its outputs and the caller's state vectors;
:class:`ClosedLoop` holds that state between blocks so a server can pace, record and
change parameters between two blocks.  ``run_block.py_func`` is the same loop, interpreted:
the plain-Python baseline of ``stribeck bench`` and an oracle in the tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from stribeck.core.control import KIND, LuGreGains, NFLAdaptiveGains, NFLGains, PIDGains, PIGains
from stribeck.core.control import vectors as V
from stribeck.core.errors import ParameterError
from stribeck.core.friction import FrictionModel
from stribeck.core.network.model import PAPER_WEIGHTS
from stribeck.core.params import (
    ADAPTATION,
    GAIN_SETS,
    IDENTIFY_PI_GAINS,
    NOMINAL_FRICTION,
    NOMINAL_RIG,
    AdaptationSettings,
    NetworkWeights,
    RigParams,
)
from stribeck.core.reference import PAPER_REFERENCE, SINE_RESYNC_STEPS, kernel_table, reference_step
from stribeck.core.rig import P_DT, plant_vector, rig_step
from stribeck.core.step import cogging_feed_forward, controller_step, friction_estimate, registers
from stribeck.core.trace import Trace
from stribeck.core.trips import G_CODE, G_K, G_RUN, G_SAT, G_VALUE, N_GUARD, guard_limits, guard_sample

# controller parameter vector
C_KP, C_KI, C_KD, C_N, C_KV, C_JHAT, C_IMAX = range(7)
# state vector x: theta [rev], omega [rps], omega one step earlier [rps]
X_THETA, X_OMEGA, X_OMEGA_PREV = range(3)
# controller state: integral [A], derivative filter [A]
S_INTEG, S_FILT = range(2)
# rows of the block output
OUT_THETA, OUT_OMEGA, OUT_U, OUT_FHAT, OUT_FRICTION, OUT_OMEGA_REF, OUT_THETA_REF = range(7)
OPEN_LOOP, PI, PID, NFL = KIND["open_loop"], KIND["pi"], KIND["pid"], KIND["nfl"]
NFL_ADAPTIVE, LUGRE = KIND["nfl_adaptive"], KIND["lugre"]


@njit(cache=True, nogil=True)
def run_block(k0, x, cs, plant, fp, ckind, cp, W1, W2, rkind, rp, rtab, rs, rk0, rth0, u_ref, out, guard):
    """Step ``out.shape[1]`` samples from step number ``k0`` (time k0*dt [s]).

    The reference runs on its own clock: at step k it reads time (k - rk0)*dt [s] and its
    angle is offset by ``rth0`` [rev], so a reference can start at any step and position.

    Sample k of ``out`` holds the state at k, the reference and the command u_k computed
    from them; ``x``, ``cs`` and the sine phasor ``rs`` are advanced in place to the state
    after the block.

    The reference (``rkind``, ``rp``, table ``rtab``, phasor state ``rs``) is evaluated by
    :func:`stribeck.core.reference.reference_step`.

    ``guard`` (:mod:`stribeck.core.trips`, float64[N_GUARD]) checks each sample when on: at the first
    that crosses a limit the command is zero from that sample on (the rig still steps: the
    carriage coasts), and the trip's code, step and value stay in ``guard`` until its owner
    clears them.
    """
    plant, fp, cp, W1, W2, rp = registers(plant, fp, cp, W1, W2, rp)
    gl = guard_limits(guard)
    g_on = gl[0]
    follow_on = gl[2] and ckind != OPEN_LOOP
    run, sat, code = int(guard[G_RUN]), int(guard[G_SAT]), int(guard[G_CODE])
    k_trip, value = guard[G_K], guard[G_VALUE]
    dt = plant[P_DT]
    theta, omega, omega_prev = x[0], x[1], x[2]
    integ, filt = cs[0], cs[1]
    ph_s, ph_c, started = rs[0], rs[1], rs[2]
    rot_c, rot_s = math.cos(rp[1] * dt), math.sin(rp[1] * dt)
    sync = (k0 - rk0) % SINE_RESYNC_STEPS
    for k in range(out.shape[1]):
        w_ref, dw_ref, th_ref, ph_s, ph_c, started, sync = reference_step(
            rkind, rp, rtab, k0 + k - rk0, dt, ph_s, ph_c, started, sync, rot_c, rot_s
        )
        th_ref += rth0
        fh = friction_estimate(ckind, cp, cs, omega, omega_prev, W1, W2, dt) + cogging_feed_forward(cp, theta)
        u, integ, filt = controller_step(
            ckind, cp, cs, w_ref - omega, th_ref - theta, dw_ref, fh, integ, filt, u_ref[k], dt
        )
        if g_on:
            if code == 0:
                code, value, run, sat = guard_sample(
                    gl, follow_on, run, sat, theta, omega, theta, u, fh, w_ref - omega, dt
                )
                if code != 0:
                    k_trip = k0 + k
            if code != 0:
                u = 0.0
        theta_n, omega_n, fr = rig_step(theta, omega, u, fp, plant)
        out[0, k] = theta
        out[1, k] = omega
        out[2, k] = u
        out[3, k] = fh
        out[4, k] = fr
        out[5, k] = w_ref
        out[6, k] = th_ref
        omega_prev = omega
        theta, omega = theta_n, omega_n
    x[0], x[1], x[2] = theta, omega, omega_prev
    cs[0], cs[1] = integ, filt
    rs[0], rs[1], rs[2] = ph_s, ph_c, started
    if g_on:
        guard[G_RUN], guard[G_SAT], guard[G_CODE], guard[G_K], guard[G_VALUE] = run, sat, code, k_trip, value


_GAIN_TYPES = {"pi": PIGains, "pid": PIDGains, "nfl": NFLGains, "nfl_adaptive": NFLAdaptiveGains, "lugre": LuGreGains}


@dataclass(frozen=True)
class LoopConfig:
    """Everything that defines the closed loop; change it between blocks with ``replace``."""

    controller: str = "nfl"
    """open_loop, pi, pid or nfl"""
    gains: PIDGains | PIGains | NFLGains | None = None
    """gains of ``controller``; None = its defaults (paper-sim for pid/nfl, the identification PI)"""
    weights: NetworkWeights = field(default_factory=lambda: PAPER_WEIGHTS)
    reference: object = PAPER_REFERENCE
    """a reference of :mod:`stribeck.core.reference` (``kernel_params()`` -> kind, vector)"""
    rig: RigParams = NOMINAL_RIG
    friction: FrictionModel = NOMINAL_FRICTION
    J_hat_A_per_rps2: float | None = None
    """NFL's inertia estimate [A per rps/s]; None = the rig's J'"""
    standin: object = None
    """None: the nominal rig (``rig``, ``friction``); a :class:`stribeck.core.standin.Standin`: that unit
    with its effects is the plant instead (the controller still uses the datasheet's ``rig``)"""
    adaptation: AdaptationSettings = ADAPTATION
    """nfl_adaptive's adaptation"""
    adapted_W2_A: tuple | None = None
    """nfl_adaptive's output weights [A] after a reset; None: the network's ``weights.W2``"""
    cogging_ff: tuple = (0.0, 0.0, 0.0)
    """a cogging feed-forward added to F_hat at the measured angle: (amplitude [A], ripples per
    rev, phase [rad]); amplitude 0: none (the diagnosis-informed NFL)"""

    def __post_init__(self) -> None:
        if self.controller not in KIND:
            raise ParameterError(f"unknown controller {self.controller!r}; choose one of {', '.join(KIND)}")
        want = _GAIN_TYPES.get(self.controller)
        if self.gains is None and want is not None:
            default = IDENTIFY_PI_GAINS if self.controller == "pi" else GAIN_SETS["sim"][self.controller]
            object.__setattr__(self, "gains", default)
        if want is not None and not isinstance(self.gains, want):
            raise ParameterError(f"controller {self.controller} needs {want.__name__}, got {type(self.gains).__name__}")

    def controller_vector(self) -> np.ndarray:
        cp = np.zeros(V.N_CP)
        g = self.gains
        if isinstance(g, (PIDGains, PIGains)):
            cp[C_KP], cp[C_KI] = g.kp, g.ki
        if isinstance(g, PIDGains):
            cp[C_KD], cp[C_N] = g.kd, g.n
        if isinstance(g, NFLGains):
            cp[C_KP], cp[C_KV] = g.kp, g.kv
        cp[C_JHAT] = self.rig.J_prime_A_per_rps2 if self.J_hat_A_per_rps2 is None else self.J_hat_A_per_rps2
        cp[C_IMAX] = self.rig.i_max_A
        a = self.adaptation
        cp[V.C_ADAPT] = 1.0 if a.enabled else 0.0
        cp[V.C_LAMBDA], cp[V.C_DEADBAND], cp[V.C_P0], cp[V.C_PMAX] = a.forgetting, a.deadband_rps, a.P0, a.P_max
        cp[V.C_FILT_A] = 1.0 - math.exp(-self.rig.dt_s / a.filter_s)
        cp[V.C_HOLD] = round(3.0 * a.filter_s / self.rig.dt_s)
        cp[V.C_LO : V.C_LO + 3], cp[V.C_HI : V.C_HI + 3] = a.W2_min_A, a.W2_max_A
        cp[V.C_ACTIVE : V.C_ACTIVE + 3] = self.weights.mask.max(axis=1) > 0
        # a hidden output's size at 10 rps: the viscous neuron's (W1 ~ 6e-4) is ~0.006, the others' 1
        cp[V.C_SCALE : V.C_SCALE + 3] = np.maximum(np.tanh(10.0 * np.abs(self.weights.W1).sum(axis=1)), 1e-6)
        cp[V.C_COG_AMP], cp[V.C_COG_N], cp[V.C_COG_PHASE] = self.cogging_ff
        if isinstance(g, LuGreGains):
            cp[V.C_SIGMA0], cp[V.C_SIGMA1], cp[V.C_FC] = g.sigma0, g.sigma1, g.F_C
            cp[V.C_FS], cp[V.C_WS], cp[V.C_FV] = g.F_S, g.omega_s, g.F_v
        return cp

    def start_W2(self) -> np.ndarray:
        """nfl_adaptive's output weights after a reset [A], within the bounds; zero for a neuron
        whose inputs are all pruned."""
        w = np.array(self.weights.W2 if self.adapted_W2_A is None else self.adapted_W2_A, dtype=float)
        w = np.clip(w, self.adaptation.W2_min_A, self.adaptation.W2_max_A)
        return np.where(self.weights.mask.max(axis=1) > 0, w, 0.0)


class ClosedLoop:
    """Owner of one closed loop's state. Not thread-safe: one thread steps it."""

    def __init__(self, config: LoopConfig, theta0_rev: float = 0.0) -> None:
        self.x = np.array([theta0_rev, 0.0, 0.0])
        self.cs = np.zeros(V.N_CS)
        """the controller's state (:mod:`stribeck.core.control.vectors`): integral, filter, adaptation, observer"""
        self.k = 0
        """steps taken; simulated time is k * dt [s]"""
        self.ref_k0 = 0
        """step at which the reference's clock reads 0"""
        self.ref_theta0_rev = float(theta0_rev)
        """angle added to the reference's theta_d [rev]"""
        self.guard = np.zeros(N_GUARD)
        """the protective trips' limits and state (:mod:`stribeck.core.trips`), checked at each sample;
        all zeros: off"""
        self.configure(config)

    def restart_reference(self) -> None:
        """Start the reference now, from the present angle (its t = 0, theta_d = theta)."""
        self.ref_k0, self.ref_theta0_rev = self.k, float(self.x[0])
        self._rs[:] = 0.0

    def configure(self, config: LoopConfig, reset_controller: bool | None = None) -> None:
        """Apply a new configuration; the controller's state is reset when the controller changes."""
        old = getattr(self, "config", None)
        changed = old is not None and old.controller != config.controller
        reset = reset_controller or (reset_controller is None and changed)
        if reset:
            self.cs[:] = 0.0
        self.config = config
        self._configure_standin(old, config)
        self._plant = plant_vector(config.rig)
        self._fp = config.friction.kernel_params()
        self._cp = config.controller_vector()
        self._kind = KIND[config.controller]
        self._W1 = np.ascontiguousarray(config.weights.W1 * config.weights.mask)
        self._W2 = np.ascontiguousarray(config.weights.W2, dtype=float)
        if old is None or old.reference != config.reference:
            self._rkind, self._rp = config.reference.kernel_params()
            self._rtab = kernel_table(config.reference)
            self._rs = np.zeros(3)  # sine phasor: sin, cos, started (0/1)
        if old is None or reset or (old.adapted_W2_A != config.adapted_W2_A and self._kind == NFL_ADAPTIVE):
            self.reset_adaptation()

    def reset_adaptation(self) -> None:
        """nfl_adaptive from its start weights (:meth:`LoopConfig.start_W2`) with the covariance
        P0*I; the LuGre observer's bristles relaxed."""
        cs, a = self.cs, self.config.adaptation
        cs[V.S_W2 : V.S_W2 + 3] = self.config.start_W2()
        cs[V.S_P : V.S_P + 9] = (np.eye(3) * a.P0).ravel()
        cs[V.S_UF] = cs[V.S_MOVING] = cs[V.S_UPDATES] = cs[V.S_Z] = 0.0
        cs[V.S_WF] = self.x[1]
        cs[V.S_PHIF : V.S_PHIF + 3] = 0.0

    @property
    def adapted_W2_A(self) -> np.ndarray:
        """nfl_adaptive's output weights now [A]"""
        return self.cs[V.S_W2 : V.S_W2 + 3].copy()

    def _configure_standin(self, old: LoopConfig | None, config: LoopConfig) -> None:
        sd = config.standin
        if sd is None:
            self._sd = None
            return
        from stribeck.core.standin import kernel as K

        plant, fp, flags, ep = sd.kernel()
        was = getattr(self, "_sd", None)
        if was is None:  # switching in: start from the present motion, bristles relaxed
            self._xs, self._buf = sd.initial_state(float(self.x[0]), float(self.x[1]))
            self._xs[K.X_SEEN_PREV] = self.x[2]
            self._xs[K.X_INTEG :] = self.cs
        else:
            if (flags ^ was[2]) & K.F_TWO_MASS:  # the carriage joins or leaves the motor
                self._xs[K.X_THETA_C], self._xs[K.X_OMEGA_C] = self._xs[K.X_THETA_M], self._xs[K.X_OMEGA_M]
            if (flags ^ was[2]) & K.F_SENSING:
                _, buf = sd.initial_state(float(self._xs[K.X_THETA_M]))
                self._buf[K.DELAY_RING :] = buf[K.DELAY_RING :]
                self._xs[K.X_OMEGA_F] = self._xs[K.X_OMEGA_M]
            if not flags & K.F_LAG:
                self._xs[K.X_I] = 0.0
        self._sd = (plant, fp, flags, ep)

    def reset_state(self, theta_rev: float) -> None:
        """At rest at ``theta_rev`` [rev] with the controller's states zero."""
        self.x[:] = (theta_rev, 0.0, 0.0)
        self.cs[:] = 0.0
        self.reset_adaptation()
        if self._sd is not None:
            self._xs, self._buf = self.config.standin.initial_state(theta_rev)

    @property
    def x_m(self) -> float:
        """The carriage's position now [m] (the stand-in's own carriage where it has one)."""
        theta = self.x[0]
        if self._sd is not None:
            from stribeck.core.standin import kernel as K

            theta = self._xs[K.X_THETA_C] if self._sd[2] & K.F_TWO_MASS else self._xs[K.X_THETA_M]
        return float(theta) * self.config.rig.travel_m_per_rev

    @property
    def t_s(self) -> float:
        return self.k * self.config.rig.dt_s

    def run(self, n_steps: int, u_ref_A: np.ndarray | float = 0.0, *, kernel=run_block) -> Trace:
        """Step ``n_steps`` samples and return them as a :class:`Trace`.

        ``u_ref_A`` [A] is the open-loop current reference (scalar or one value per step).
        ``kernel=run_block.py_func`` runs the same loop in the interpreter.
        """
        if isinstance(u_ref_A, (int, float)):  # the live loop's case: np.broadcast_to cost more than the step
            u_ref = np.full(n_steps, float(u_ref_A))
        else:  # a copy: a read-only view is another numba signature, compiled in the middle of a run
            u_ref = np.array(np.broadcast_to(np.asarray(u_ref_A, dtype=float), (n_steps,)))
        if self._sd is not None:
            return self._run_standin(n_steps, u_ref, kernel)
        out = np.empty((7, n_steps))
        kernel(
            self.k,
            self.x,
            self.cs,
            self._plant,
            self._fp,
            self._kind,
            self._cp,
            self._W1,
            self._W2,
            self._rkind,
            self._rp,
            self._rtab,
            self._rs,
            self.ref_k0,
            self.ref_theta0_rev,
            u_ref,
            out,
            self.guard,
        )
        t = (self.k + np.arange(n_steps)) * self.config.rig.dt_s
        self.k += n_steps
        w_ref = out[OUT_OMEGA_REF]
        return Trace(
            {
                "t": t,
                "omega_ref": w_ref,
                "theta_ref": out[OUT_THETA_REF],
                "omega": out[OUT_OMEGA],
                "theta": out[OUT_THETA],
                "x": out[OUT_THETA] * self.config.rig.travel_m_per_rev,
                "u": out[OUT_U],
                "i": out[OUT_U],  # the nominal amplifier is ideal: current = command
                "friction_hat": out[OUT_FHAT],
                "friction": out[OUT_FRICTION],
                "error": w_ref - out[OUT_OMEGA],
                "theta_motor": out[OUT_THETA],  # one rigid inertia: the motor is the carriage
                "omega_motor": out[OUT_OMEGA],
            },
            {"controller": self.config.controller},
        )

    def _run_standin(self, n_steps: int, u_ref: np.ndarray, kernel) -> Trace:
        from stribeck.core.standin import kernel as K

        if kernel is run_block:
            kernel = K.standin_block
        elif kernel is run_block.py_func:
            kernel = K.standin_block.py_func
        plant, fp, flags, ep = self._sd
        xs = self._xs
        xs[K.X_INTEG :] = self.cs
        out = np.empty((K.N_OUT, n_steps))
        kernel(
            self.k, xs, self._buf, plant, fp, flags, ep, self._kind, self._cp, self._W1, self._W2,
            self._rkind, self._rp, self._rtab, self._rs, self.ref_k0, self.ref_theta0_rev, u_ref, out, self.guard,
        )  # fmt: skip
        self.cs[:] = xs[K.X_INTEG :]
        # what the rest of the project reads as "the state": what the sensors say
        self.x[:] = (xs[K.X_THETA_M], xs[K.X_OMEGA_M], xs[K.X_SEEN_PREV])
        t = (self.k + np.arange(n_steps)) * self.config.rig.dt_s
        self.k += n_steps
        w_ref = out[K.O_OMEGA_REF]
        travel = self.config.rig.travel_m_per_rev
        return Trace(
            {
                "t": t,
                "omega_ref": w_ref,
                "theta_ref": out[K.O_THETA_REF],
                "omega": out[K.O_OMEGA],
                "theta": out[K.O_THETA],
                "x": out[K.O_THETA_C] * travel,
                "u": out[K.O_U],
                "i": out[K.O_I],
                "friction_hat": out[K.O_FHAT],
                "friction": out[K.O_FRICTION],
                "error": w_ref - out[K.O_OMEGA],
                "theta_motor": out[K.O_THETA_M],
                "omega_motor": out[K.O_OMEGA_M],
            },
            {"controller": self.config.controller, "rig": "standin"},
        )
