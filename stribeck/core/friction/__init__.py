"""Friction models: one file per model, one shared interface (:class:`FrictionModel`)."""

from stribeck.core.friction.base import N_KERNEL_PARAMS, FrictionModel, tustin_curve_A
from stribeck.core.friction.tustin import CoulombViscous, Tustin

__all__ = ["N_KERNEL_PARAMS", "CoulombViscous", "FrictionModel", "Tustin", "tustin_curve_A"]
