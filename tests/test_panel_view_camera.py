"""The 3-D camera's framing: every corner of the rig's box projects inside the canvas, for
the canvases the docked panels leave at the common window sizes."""

import math

import numpy as np
import pytest

from stribeck.web.camera import CameraFraming, project

CANVASES = [(170, 720), (290, 900), (810, 1080), (1000, 300)]
"""canvas width, height [px]: 1280x720, 1400x900, 1920x1080 less both panels, and a wide one"""


class _Camera:
    position = look_at = None


class _Server:
    """just what CameraFraming touches when built"""

    def __init__(self):
        self.initial_camera = _Camera()

    def on_client_connect(self, cb):
        return cb

    def on_client_disconnect(self, cb):
        return cb


@pytest.mark.parametrize("canvas", CANVASES)
def test_the_whole_rig_is_in_the_canvas(canvas):
    framing = CameraFraming(_Server(), (-0.255, -0.045, -0.06), (0.195, 0.045, 0.07))
    fov, aspect = math.radians(50.0), canvas[0] / canvas[1]
    pos = framing.pose(fov, aspect)
    ndc = project(framing.corners, pos, framing.center, fov, aspect)
    assert np.all(np.abs(ndc) < 1), (canvas, ndc)
    # and not lost in it: the box fills the canvas's width or its height
    span = ndc.max(axis=0) - ndc.min(axis=0)
    assert span.max() > 1.5, (canvas, span)


def test_the_stroke_ends_are_inside_at_1280x720():
    framing = CameraFraming(_Server(), (-0.255, -0.045, -0.06), (0.195, 0.045, 0.07))
    fov, aspect = math.radians(50.0), 170 / 720
    ends = np.array([[s * 0.15 + d, y, 0.025] for s in (-1, 1) for d in (-0.025, 0.025) for y in (-0.04, 0.04)])
    assert np.all(np.abs(project(ends, framing.pose(fov, aspect), framing.center, fov, aspect)) < 1)
