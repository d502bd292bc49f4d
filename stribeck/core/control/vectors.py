"""Index layout of the two vectors every compiled loop hands its controller: the parameter
vector ``cp`` (built by :meth:`stribeck.core.loop.LoopConfig.controller_vector`, read only) and the
controller state ``cs`` (advanced in place, carried across blocks by
:class:`stribeck.core.loop.ClosedLoop`; in the stand-in's state it is ``xs[X_INTEG:]``)."""

# --- cp: gains and settings ------------------------------------------------------------------
C_KP, C_KI, C_KD, C_N, C_KV, C_JHAT, C_IMAX = range(7)
C_ADAPT = 7
"""nfl_adaptive: 1 adapting, 0 frozen"""
C_LAMBDA = 8
"""forgetting factor [-]"""
C_DEADBAND = 9
"""no adaptation while |omega| is below this [rps] ..."""
C_HOLD = 10
"""... nor for this many steps after it was [-]"""
C_FILT_A = 11
"""coefficient of the regression's first-order filters per step [-]"""
C_PMAX = 12
"""cap on the trace of the covariance: no forgetting above it [A^2]"""
C_P0 = 13
"""covariance after a reset, times the identity [A^2] (of the scaled weights, see C_SCALE)"""
C_LO, C_HI, C_ACTIVE = 14, 17, 20
"""W2 bounds [A] (3 each) and which neurons have an input left after pruning (3 of 0/1)"""
C_SIGMA0, C_SIGMA1, C_FC, C_FS, C_WS, C_FV = range(23, 29)
"""lugre: sigma0 [A/rev], sigma1 [A/rps], F_C [A], F_S [A], omega_s [rps], F_v [A/rps]"""
C_SCALE = 29
"""nfl_adaptive: each hidden output's scale in the fit (3) [-], so that all are of order 1"""
C_COG_AMP, C_COG_N, C_COG_PHASE = 32, 33, 34
"""a cogging feed-forward added to F_hat at the measured motor angle theta, amp sin(2 pi n theta +
phase): amp [A] (0: none), n [1/rev], phase [rad] (the diagnosis-informed NFL,
stribeck/core/experiments/informed.py)"""
N_CP = 35

# --- cs: controller state --------------------------------------------------------------------
S_INTEG, S_FILT = 0, 1
"""integral [A], derivative filter [A] (pi, pid)"""
S_W2 = 2
"""nfl_adaptive: the adapted output weights [A] (3)"""
S_P = 5
"""its RLS covariance, 3x3 row by row (9), of the scaled weights W2/scale"""
S_UF, S_WF, S_PHIF = 14, 15, 16
"""filtered command [A], velocity [rps] and hidden outputs (3) of the regression"""
S_MOVING = 19
"""steps since |omega| was last inside the dead band"""
S_UPDATES = 20
"""RLS updates since the last reset"""
S_Z = 21
"""lugre: the observer's bristle deflection [rev]"""
N_CS = 22
