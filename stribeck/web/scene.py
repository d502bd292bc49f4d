"""The 3-D view: four rods, the carriage moving with x between the end stops, the drum and
the motor turning with theta, the string; the carriage's colour tells stuck from slipping,
and a red haze around the rig shows a trip until it is acknowledged. Every browser's camera
frames the whole rig (:mod:`stribeck.web.camera`). World units: metres, the stroke along the scene's
x axis."""

from __future__ import annotations

import math

import numpy as np

from stribeck.core import geometry as geo
from stribeck.core.params import NOMINAL_RIG
from stribeck.web.camera import CameraFraming

STUCK = (220, 70, 60)
SLIPPING = (60, 170, 90)
TRIPPED = (201, 42, 42)
"""stribeck.web.safety's banner red"""


def _quat_x(angle_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(angle_rad / 2), math.sin(angle_rad / 2), 0.0, 0.0)


class RigScene:
    def __init__(self, server, rig=NOMINAL_RIG) -> None:
        self.rig = rig
        sc = server.scene
        # No shadows: viser renders cascaded shadow maps, extra passes over the scene at every
        # frame, and a moving carriage keeps it rendering. Three browsers drawing in software
        # (this machine's headless chromium) showed 6.6 page updates/s with them, 11.0 without.
        sc.configure_default_lights(cast_shadow=False)
        # No image-based lighting: a browser without a GPU prefilters viser's HDRI in software,
        # and its new page takes no click until that is done (docs/panel.md); a hemisphere fills.
        sc.configure_environment_map(None)
        sc.add_light_hemisphere("/light/fill", sky_color=(255, 255, 255), ground_color=(110, 110, 120), intensity=2.2)
        half = geo.rod_half_length_m(rig)
        about_x = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # cylinders lie along x
        for i, (y, z) in enumerate([(y, z) for y in geo.ROD_Y_M for z in geo.ROD_Z_M]):
            sc.add_cylinder(
                f"/rig/rod{i}",
                radius=geo.ROD_RADIUS_M,
                height=2 * half,
                color=(180, 180, 190),
                position=(0.0, y, z),
                wxyz=about_x,
            )
        for sgn in (-1, 1):
            sc.add_box(
                f"/rig/stop{sgn}",
                dimensions=geo.STOP_SIZE_M,
                color=(90, 90, 100),
                position=(sgn * geo.stop_x_m(rig), 0.0, geo.CARRIAGE_Z_M),
            )
        self.carriage = sc.add_box(
            "/rig/carriage", dimensions=geo.CARRIAGE_SIZE_M, color=STUCK, position=(0.0, 0.0, geo.CARRIAGE_Z_M)
        )
        drum_x = geo.drum_x_m(rig)
        self.drum = sc.add_cylinder(
            "/rig/drum",
            radius=rig.drum_radius_m * geo.DRUM_SCALE,
            height=geo.DRUM_WIDTH_M,
            color=(200, 160, 60),
            position=(drum_x, 0.0, geo.CARRIAGE_Z_M),
            wxyz=_quat_x(0.0),
        )
        self.drum_mark = sc.add_box(
            "/rig/drum/mark",
            dimensions=(0.004, 0.004, rig.drum_radius_m * 5),
            color=(40, 40, 40),
            position=(0.0, 0.012, 0.0),
        )
        self.motor = sc.add_cylinder(
            "/rig/motor",
            radius=geo.MOTOR_RADIUS_M,
            height=geo.MOTOR_LENGTH_M,
            color=(60, 90, 160),
            position=(drum_x, 0.0, geo.MOTOR_Z_M),
            wxyz=_quat_x(0.0),
        )
        self.motor_mark = sc.add_box(
            "/rig/motor/mark", dimensions=(0.004, 0.004, 0.03), color=(230, 230, 230), position=(0.0, 0.027, 0.0)
        )
        self.drum_x = drum_x
        self._color = STUCK
        self.string = sc.add_line_segments(
            "/rig/string", points=self._string(0.0), colors=(30, 30, 30), thickness=0.0015
        )
        sc.add_grid("/ground", width=0.5, height=0.3, position=(0.0, 0.0, -0.06), cell_size=0.05)
        left, right = drum_x - 0.02, rig.stroke_m + 0.045  # the drum's rim, the outer face of the end stop
        self.trip_haze = sc.add_box(
            "/rig/trip",
            dimensions=(right - left, 0.12, 0.14),
            color=TRIPPED,
            opacity=0.3,
            position=((left + right) / 2, 0.0, 0.005),
            visible=False,
        )
        self.camera = CameraFraming(server, (left, -0.045, -0.06), (right, 0.045, 0.07))

    def _string(self, x_m: float) -> np.ndarray:
        return np.array([[[self.drum_x, 0.0, 0.025 + self.rig.drum_radius_m * 3], [x_m - 0.025, 0.0, 0.035]]])

    def show_trip(self, tripped: bool) -> None:
        if tripped != self.trip_haze.visible:  # a message to every browser only when it changes
            self.trip_haze.visible = tripped

    def update(self, x_m: float, theta_rev: float, stuck: bool) -> None:
        self.carriage.position = (float(x_m), 0.0, geo.CARRIAGE_Z_M)
        color = STUCK if stuck else SLIPPING
        if color != self._color:  # a message to every browser only when it changes
            self.carriage.color = self._color = color
        self.motor.wxyz = _quat_x(2 * math.pi * theta_rev)
        self.drum.wxyz = _quat_x(2 * math.pi * theta_rev / self.rig.gear_ratio)
        self.string.points = self._string(float(x_m))
