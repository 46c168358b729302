"""``sketchanim.sketch/1`` documents drawn through the joints of a real frame (tests of the query).

A document's body strokes pass through the projected joints of one frame of a clip (the
figure 400 px tall, seen by an orthographic camera), the head a small loop; optionally a motion
curve: the projected trajectory of one joint over +-0.5 s around the frame, as a person would
trace it.
"""

from __future__ import annotations

import numpy as np
from sketchanim.core import camera as cam
from sketchanim.core import curves as cv
from sketchanim.core import snapshots as snap
from sketchanim.core.skeleton import CANONICAL_INDEX as CI

PX, OFF = 400.0, 500.0


def strokes_doc(world: np.ndarray, frame: int, fps: float, az_deg: float = 30.0, el_deg: float = 10.0,
                time: float | None = None, curve_joint: str | None = None, attach: str | None = None) -> dict:
    """The sketch of ``world[frame]`` (``world``: ``[F, 18, 3]`` metres); with ``curve_joint`` a
    motion curve of that joint's trajectory, carrying ``"joint": attach`` when given."""
    W = np.asarray(world, np.float64)
    body, _, _ = snap.normalise(W, [frame], snap.stature(positions=W))
    az, el = np.radians(az_deg), np.radians(el_deg)
    p = cam.project(body[0], az, el) * PX + OFF

    def J(n):
        return p[CI[n]]

    def stroke(role, names):
        pts = []
        for a, b in zip(names[:-1], names[1:]):
            for t in np.linspace(0, 1, 12, endpoint=False):
                pts.append([*(J(a) * (1 - t) + J(b) * t).tolist(), 0.0, 1.0])
        pts.append([*J(names[-1]).tolist(), 0.0, 1.0])
        return {"role": role, "points": pts}

    hc = J("head")
    head = [[*(hc + 12 * np.array([np.cos(a), np.sin(a)])).tolist(), 0.0, 1.0] for a in np.linspace(0, 2 * np.pi, 24)]
    strokes = [stroke("spine", ["pelvis", "spine_lower", "spine_upper", "collar"]),
               {"role": "head", "points": head},
               stroke("arm", ["l_shoulder", "l_elbow", "l_hand"]), stroke("arm", ["r_shoulder", "r_elbow", "r_hand"]),
               stroke("leg", ["l_hip", "l_knee", "l_foot"]), stroke("leg", ["r_hip", "r_knee", "r_foot"])]
    if curve_joint:
        bw = cv.body_window(W, frame, fps)
        xy = cv.project_trajectory(bw, CI[curve_joint], az, el) * PX + OFF
        curve = {"role": "motion", "points": [[float(x), float(y), 0.01 * k, 1.0] for k, (x, y) in enumerate(xy)]}
        if attach:
            curve["joint"] = attach
        strokes.append(curve)
    doc = {"format": "sketchanim.sketch/1", "canvas": [1200, 900], "strokes": strokes}
    if time is not None:
        doc["time"] = time
    return doc


def loose_doc(lib, name: str = "bow", seed: int = 0, noise_m: float = 0.12) -> dict:
    """A sketch (:func:`strokes_doc`) of a random frame of the clip ``name`` of ``lib`` (a
    :class:`~sketchanim.storage.library.Library`) with every joint moved by N(0, ``noise_m``)
    metres: a loose drawing, answered in expected-hit order."""
    c = next(c for c in lib.clips() if c.name == name)
    world = lib.clip_positions(c.id).copy()
    rng = np.random.default_rng(seed)
    f = int(rng.integers(0, c.n_frames))
    world[f] += rng.normal(0.0, noise_m, (18, 3))
    return strokes_doc(world, f, c.fps)
