"""The real-rig stand-in: the nominal rig plus the effects it leaves out, switchable one by one."""

from stribeck.core.standin.effects import CATALOGUE, Effect, make_effect, parse_effect
from stribeck.core.standin.model import NO_NOISE, LoggerNoise, Standin, UnitSpread

__all__ = ["CATALOGUE", "NO_NOISE", "Effect", "LoggerNoise", "Standin", "UnitSpread", "make_effect", "parse_effect"]
