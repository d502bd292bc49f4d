"""Tustin / Armstrong-Helouvry exponential friction, eq. (3.4)-(3.5) of the paper.

F(omega) = [F_C + (F_S - F_C) * exp(-(omega/omega_s)^2)] * sgn(omega) + F_v * omega
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stribeck.core.errors import ParameterError
from stribeck.core.friction.base import FrictionModel


@dataclass(frozen=True)
class Tustin(FrictionModel):
    """Symmetric Stribeck curve, friction in motor current [A]."""

    F_S_A: float
    """static (breakaway) level [A]"""
    F_C_A: float
    """Coulomb level [A]"""
    omega_s_rps: float
    """Stribeck velocity [rps]"""
    F_v_A_per_rps: float
    """viscous coefficient [A/rps]"""

    def __post_init__(self) -> None:
        vals = (self.F_S_A, self.F_C_A, self.omega_s_rps, self.F_v_A_per_rps)
        if not all(np.isfinite(vals)):
            raise ParameterError(f"Tustin parameters must be finite, got {vals}")
        if self.F_S_A < 0 or self.F_C_A < 0 or self.F_v_A_per_rps < 0 or self.omega_s_rps <= 0:
            raise ParameterError(f"Tustin parameters out of range: {self}")

    @classmethod
    def physical(cls, F_S_A: float, F_C_A: float, omega_s_rps: float, F_v_A_per_rps: float) -> Tustin:
        """A curve from fitted levels, kept physical: F_S > F_C > 0, F_v >= 0 (a refit on a
        recording that barely moves can give any sign)."""
        f_c = max(F_C_A, 1e-6)
        return cls(max(F_S_A, f_c + 1e-6), f_c, omega_s_rps, max(F_v_A_per_rps, 0.0))

    def kernel_params(self) -> np.ndarray:
        side = [self.F_S_A, self.F_C_A, self.omega_s_rps, self.F_v_A_per_rps]
        return np.array(side + side, dtype=np.float64)


@dataclass(frozen=True)
class CoulombViscous(FrictionModel):
    """Coulomb plus viscous friction, optionally different by direction (no Stribeck dip)."""

    F_C_pos_A: float
    F_C_neg_A: float
    F_v_pos_A_per_rps: float
    F_v_neg_A_per_rps: float

    def kernel_params(self) -> np.ndarray:
        # omega_s = 1 is arbitrary: with F_S = F_C the exponential term vanishes.
        return np.array(
            [
                self.F_C_pos_A,
                self.F_C_pos_A,
                1.0,
                self.F_v_pos_A_per_rps,
                self.F_C_neg_A,
                self.F_C_neg_A,
                1.0,
                self.F_v_neg_A_per_rps,
            ],
            dtype=np.float64,
        )
