"""Geometry of the 3D views: projecting through a renderer's camera, and framing a pose.

:func:`project_to_view` and :func:`view_ray` map between world points and viewport pixels
through a VTK renderer's active camera (what the screenshot shows); :func:`heading`,
:func:`camera_target` and :func:`floor_height` say how a pose is framed. World: metres, Y up.
"""

from __future__ import annotations

import numpy as np

from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.core.snapshots import body_yaw


def project_to_view(renderer, points: np.ndarray) -> np.ndarray:
    """Pixels ``[..., 2]`` (x right, y down from the top-left of the renderer's viewport) of
    world points ``[..., 3]`` through the renderer's active camera (what the screenshot shows)."""
    w, h = renderer.GetSize()
    cam = renderer.GetActiveCamera()
    m = cam.GetCompositeProjectionTransformMatrix(w / max(h, 1), -1.0, 1.0)
    M = np.array([[m.GetElement(r, c) for c in range(4)] for r in range(4)])
    p = np.asarray(points, np.float64)
    hp = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1) @ M.T
    ndc = hp[..., :3] / hp[..., 3:4]
    return np.stack([(ndc[..., 0] + 1.0) * 0.5 * w, (1.0 - ndc[..., 1]) * 0.5 * h], axis=-1)


def view_ray(renderer, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """``(origin [3], unit direction [3])`` of the ray through viewport pixel ``(x, y)`` (x right,
    y down), from the near clipping plane into the scene."""
    w, h = renderer.GetSize()
    cam = renderer.GetActiveCamera()
    m = cam.GetCompositeProjectionTransformMatrix(w / max(h, 1), -1.0, 1.0)
    M = np.array([[m.GetElement(r, c) for c in range(4)] for r in range(4)])
    inv = np.linalg.inv(M)
    nx, ny = 2.0 * x / w - 1.0, 1.0 - 2.0 * y / h
    a = inv @ np.array([nx, ny, -1.0, 1.0])
    b = inv @ np.array([nx, ny, 1.0, 1.0])
    a, b = a[:3] / a[3], b[:3] / b[3]
    d = b - a
    return a, d / max(np.linalg.norm(d), 1e-12)


def heading(positions: np.ndarray) -> float:
    """Heading (radians about +Y) of one pose ``[18, 3]`` from its hip line (as the snapshots')."""
    return float(body_yaw(np.asarray(positions, np.float64)[None])[0])


def camera_target(positions: np.ndarray, stature: float, floor: float = 0.0) -> np.ndarray:
    """Where a camera looks for a pose: the pelvis, but no lower than a third of the stature
    over the floor (so jumps, flips and lying down all stay in view, the floor too)."""
    pel = np.asarray(positions, np.float64)[CANONICAL_INDEX["pelvis"]]
    return np.array([pel[0], max(pel[1], floor + stature / 3.0), pel[2]])


def floor_height(world: np.ndarray) -> float:
    """The floor of a clip ``[F, 18, 3]``: the 2nd percentile of its lowest joint per frame
    (sources do not all stand on ``y = 0``; jumps and lying down stay above it)."""
    w = np.asarray(world)
    low = w[..., 1].min(axis=-1)
    return float(np.percentile(low, 2)) - 0.03 if len(low) else 0.0
