"""The rig on ``foxglove.SceneUpdate`` for the app's 3D panel: the rods, the end stops, the
carriage at x (red while it sticks, green while it slips), the drum turned with theta and the
string, in metres in the frame ``rig`` (:mod:`stribeck.core.geometry`, as the panel draws it)."""

from __future__ import annotations

import math

from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    LinePrimitive,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    Vector3,
)

from stribeck.core import geometry as geo
from stribeck.core.params import NOMINAL_RIG, RigParams

FRAME = "rig"
STUCK = Color(r=0.86, g=0.27, b=0.24, a=1.0)
SLIPPING = Color(r=0.24, g=0.67, b=0.35, a=1.0)
STEEL = Color(r=0.7, g=0.7, b=0.75, a=1.0)
DARK = Color(r=0.35, g=0.35, b=0.4, a=1.0)
BRASS = Color(r=0.78, g=0.63, b=0.24, a=1.0)
ALONG_X = Quaternion(x=0.0, y=math.sqrt(0.5), z=0.0, w=math.sqrt(0.5))
"""a cylinder's axis (z) turned onto x"""


def _about_y(angle_rad: float) -> Quaternion:
    """a cylinder's axis turned onto y, then turned by ``angle_rad`` about it"""
    half = angle_rad / 2
    qx = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))  # z onto -y
    qy = (0.0, math.sin(half), 0.0, math.cos(half))
    x = qy[3] * qx[0] + qy[0] * qx[3] + qy[1] * qx[2] - qy[2] * qx[1]
    y = qy[3] * qx[1] - qy[0] * qx[2] + qy[1] * qx[3] + qy[2] * qx[0]
    z = qy[3] * qx[2] + qy[0] * qx[1] - qy[1] * qx[0] + qy[2] * qx[3]
    w = qy[3] * qx[3] - qy[0] * qx[0] - qy[1] * qx[1] - qy[2] * qx[2]
    return Quaternion(x=x, y=y, z=z, w=w)


def _pose(x: float, y: float, z: float, q: Quaternion | None = None) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=q or Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _box(x: float, y: float, z: float, size, color: Color) -> CubePrimitive:
    return CubePrimitive(pose=_pose(x, y, z), size=Vector3(x=size[0], y=size[1], z=size[2]), color=color)


def rig_scene(t_s: float, x_m: float, theta_rev: float, stuck: bool, rig: RigParams = NOMINAL_RIG) -> SceneUpdate:
    """The whole rig at the simulated time ``t_s`` [s], carriage at ``x_m`` [m], motor at
    ``theta_rev`` [rev]."""
    half = geo.rod_half_length_m(rig)
    rods = [
        CylinderPrimitive(
            pose=_pose(0.0, y, z, ALONG_X),
            size=Vector3(x=2 * geo.ROD_RADIUS_M, y=2 * geo.ROD_RADIUS_M, z=2 * half),
            bottom_scale=1.0,
            top_scale=1.0,
            color=STEEL,
        )
        for y in geo.ROD_Y_M
        for z in geo.ROD_Z_M
    ]
    stops = [_box(s * geo.stop_x_m(rig), 0.0, geo.CARRIAGE_Z_M, geo.STOP_SIZE_M, DARK) for s in (-1, 1)]
    carriage = _box(x_m, 0.0, geo.CARRIAGE_Z_M, geo.CARRIAGE_SIZE_M, STUCK if stuck else SLIPPING)
    drum_x, r = geo.drum_x_m(rig), rig.drum_radius_m * geo.DRUM_SCALE
    angle = 2 * math.pi * theta_rev / rig.gear_ratio
    drum = CylinderPrimitive(
        pose=_pose(drum_x, 0.0, geo.CARRIAGE_Z_M, _about_y(angle)),
        size=Vector3(x=2 * r, y=2 * r, z=geo.DRUM_WIDTH_M),
        bottom_scale=1.0,
        top_scale=1.0,
        color=BRASS,
    )
    mark = _box(drum_x + r * math.cos(angle), 0.012, geo.CARRIAGE_Z_M - r * math.sin(angle), (0.004,) * 3, DARK)
    string = LinePrimitive(
        thickness=0.0015,
        points=[Point3(x=drum_x, y=0.0, z=geo.CARRIAGE_Z_M + r), Point3(x=x_m - 0.025, y=0.0, z=0.035)],
        color=DARK,
    )
    ns = round(t_s * 1e9)
    ts = Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)
    entity = SceneEntity(
        timestamp=ts,
        frame_id=FRAME,
        id="rig",
        cubes=[*stops, carriage, mark],
        cylinders=[*rods, drum],
        lines=[string],
    )
    return SceneUpdate(entities=[entity])
