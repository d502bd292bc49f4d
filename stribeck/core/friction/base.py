"""The friction family: every model maps motor velocity [rps] to friction as motor current [A].

A model is a frozen dataclass. Two views of it:

* ``force_A(omega_rps)`` -- numpy, vectorised, for plots, fits and tests;
* ``kernel_params()`` -- a float64 vector of :data:`N_KERNEL_PARAMS` values read by the
  compiled loop (:func:`stribeck.core.rig.friction_A`): an asymmetric Tustin curve,
  ``[F_S+, F_C+, omega_s+, F_v+, F_S-, F_C-, omega_s-, F_v-]``.  Every static model of the
  family is a special case of it, so the compiled loop needs no dispatch.  Stateful models
  (LuGre, of the stand-in) extend the loop with their own state instead.
"""

from __future__ import annotations

import abc

import numpy as np

N_KERNEL_PARAMS = 8


class FrictionModel(abc.ABC):
    """Static friction curve F(omega) [A] with a breakaway level for Karnopp sticking."""

    @abc.abstractmethod
    def kernel_params(self) -> np.ndarray:
        """The 8-vector of the asymmetric Tustin curve equal to this model."""

    def force_A(self, omega_rps: np.ndarray | float) -> np.ndarray:
        """Friction [A] at motor velocity ``omega_rps`` [rps]; 0 at exactly 0."""
        return tustin_curve_A(np.asarray(omega_rps, dtype=float), self.kernel_params())

    def breakaway_A(self, direction: int) -> float:
        """Static friction level [A] that a current must exceed to break away in ``direction`` (+1/-1)."""
        p = self.kernel_params()
        return float(p[0] if direction > 0 else p[4])


def tustin_curve_A(omega_rps: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Vectorised twin of :func:`stribeck.core.rig.friction_A` (same formula, numpy)."""
    w = np.asarray(omega_rps, dtype=float)
    pos = p[1] + (p[0] - p[1]) * np.exp(-((w / p[2]) ** 2)) + p[3] * w
    neg = -(p[5] + (p[4] - p[5]) * np.exp(-((w / p[6]) ** 2))) + p[7] * w
    return np.where(w > 0, pos, np.where(w < 0, neg, 0.0))
