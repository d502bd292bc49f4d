"""Each browser's 3-D camera frames the whole rig in the canvas it has: the canvas is what
the two docked panels leave of the window, 170 px wide at 1280x720 and 810 px at
1920x1080, so one camera for all would cut the stroke off in one or waste the other.

A browser sends its camera (with the canvas's aspect) when it connects, on every orbit and
on a resize; the camera is framed anew whenever the aspect is new, so an orbit is kept until
the window or a panel changes size."""

from __future__ import annotations

import math
import threading

import numpy as np

VIEW_DIR = np.array([0.15, -0.88, 0.46]) / np.linalg.norm([0.15, -0.88, 0.46])
"""from the rig's centre towards the camera: in front, a little from the right, above"""
MARGIN = 1.15
"""the framed box and this much room around it"""
ASPECT_CHANGE = 0.02
"""a relative change of the canvas's aspect that counts as a new canvas"""


def project(points: np.ndarray, position: np.ndarray, look_at: np.ndarray, fov_rad: float, aspect: float):
    """``points`` (n, 3) [m] in normalised device coordinates (n, 2) of a camera at
    ``position`` looking at ``look_at``, z up: inside the canvas where both are in [-1, 1]."""
    fwd = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(fwd, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = points - position
    depth = rel @ fwd
    t = math.tan(fov_rad / 2)
    return np.stack([(rel @ right) / (depth * t * aspect), (rel @ up) / (depth * t)], axis=1)


def fit_distance(corners: np.ndarray, center: np.ndarray, fov_rad: float, aspect: float) -> float:
    """How far [m] from ``center`` along VIEW_DIR a camera of vertical field of view
    ``fov_rad`` and canvas ``aspect`` (width / height) stands to show all ``corners`` (n, 3)
    [m], with MARGIN: the nearest such distance, by bisection (the near corners of a box
    grow faster than the far ones as the camera comes closer)."""

    def fits(d: float) -> bool:
        ndc = project(corners, center + d * VIEW_DIR, center, fov_rad, aspect)
        return bool(np.all(np.abs(ndc) * MARGIN <= 1.0))

    lo, hi = 0.0, 1.0
    while not fits(hi):
        lo, hi = hi, 2 * hi
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return hi


class CameraFraming:
    """Frames the box from corner ``lo`` to corner ``hi`` [m] in every browser of ``server``."""

    def __init__(self, server, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> None:
        lo_, hi_ = np.asarray(lo, float), np.asarray(hi, float)
        self.center = (lo_ + hi_) / 2
        self.corners = np.array([[a[0], b[1], c[2]] for a in (lo_, hi_) for b in (lo_, hi_) for c in (lo_, hi_)])
        self._aspect: dict[int, float] = {}
        self._lock = threading.Lock()  # camera callbacks run on viser's thread pool
        server.initial_camera.look_at = tuple(self.center)
        server.initial_camera.position = tuple(self.pose(math.radians(50.0), 1.0))  # until a browser says its aspect
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)

    def pose(self, fov_rad: float, aspect: float) -> np.ndarray:
        """The camera's position [m] for a canvas of ``aspect``."""
        return self.center + fit_distance(self.corners, self.center, fov_rad, aspect) * VIEW_DIR

    def _on_connect(self, client) -> None:
        client.camera.on_update(lambda cam: self._on_camera(client, cam))

    def _on_disconnect(self, client) -> None:
        with self._lock:
            self._aspect.pop(client.client_id, None)

    def _on_camera(self, client, cam) -> None:
        aspect = cam.aspect
        if not (math.isfinite(aspect) and aspect > 0):
            return
        with self._lock:
            last = self._aspect.get(client.client_id)
            if last is not None and abs(aspect / last - 1) < ASPECT_CHANGE:
                return
            self._aspect[client.client_id] = aspect
        with client.atomic():
            cam.look_at = tuple(self.center)
            cam.position = tuple(self.pose(cam.fov, aspect))
