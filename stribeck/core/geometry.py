"""The rig's shape as the 3-D views draw it (the panel's and Foxglove's): four rods along the
stroke, the carriage between two end stops, the drum and the motor at one end [m]. The stroke
lies along x; the carriage's centre is at x."""

from __future__ import annotations

from stribeck.core.params import RigParams

ROD_Y_M = (-0.03, 0.03)
ROD_Z_M = (0.0, 0.05)
ROD_RADIUS_M = 0.004
CARRIAGE_SIZE_M = (0.05, 0.08, 0.07)
CARRIAGE_Z_M = 0.025
STOP_SIZE_M = (0.01, 0.09, 0.09)
DRUM_WIDTH_M = 0.02
DRUM_SCALE = 3.0
"""the drum is drawn this many times its radius, to be seen"""
MOTOR_RADIUS_M = 0.018
MOTOR_LENGTH_M = 0.05
MOTOR_Z_M = -0.03


def rod_half_length_m(rig: RigParams) -> float:
    return rig.stroke_m + 0.03


def stop_x_m(rig: RigParams) -> float:
    """the end stops' centres are at +- this [m]"""
    return rig.stroke_m + 0.035


def drum_x_m(rig: RigParams) -> float:
    return -(rig.stroke_m + 0.08)
