"""Key frames and the top view of a composition rendered off screen (pyvista), for the report.

pyvista (and VTK) is imported by the functions that render, not at module import: a report
made with ``--no-render`` (or the JSON alone) needs no OpenGL and does not pay VTK's import.
The render camera follows :func:`sketchanim.core.camera.world_view` (azimuth about +Y from +Z);
a camera below the floor (negative elevation) looks at the ground plane's underside, which hides
the figure: key frames are rendered from the mirrored elevation instead (:func:`camera_above_floor`),
and the report says so.
"""

from __future__ import annotations

import io
import math
import os
from typing import Mapping, Sequence

import numpy as np

from sketchanim.core.camera import world_view
from sketchanim.core.compose import Composed
from sketchanim.core.skeleton import CANONICAL_NAMES, CANONICAL_PARENTS
from sketchanim.storage.scene import image_plane, mesh_polydata

__all__ = ["render_keyframes", "render_overview", "keyframe_choice", "camera_above_floor", "DEFAULT_CAMERA"]

_BONE_COLOURS = {"l_": (0.85, 0.25, 0.2), "r_": (0.2, 0.4, 0.85)}
# The view of a project that records no camera: azimuth / elevation (degrees), distance (m).
DEFAULT_CAMERA = {"azimuth_deg": 35.0, "elevation_deg": 12.0, "distance_m": 5.0}


def _ensure_offscreen() -> None:
    if not os.environ.get("DISPLAY") and os.name != "nt":
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def camera_above_floor(camera: Mapping | None) -> dict:
    """The camera key frames are rendered from: ``camera`` (:data:`DEFAULT_CAMERA` for what it
    leaves out), its elevation mirrored when it is below the floor.

    Returns
    -------
    dict
        ``requested`` (the camera as given, defaults filled in), ``used`` (the same with
        ``elevation_deg`` made non-negative), ``mirrored`` (bool) and ``note`` (one line
        saying what was done, None when nothing was).
    """
    given = {k: v for k, v in (camera or {}).items() if v is not None} if isinstance(camera, Mapping) else {}
    requested = {**DEFAULT_CAMERA, **given}
    used = dict(requested)
    try:
        elevation = float(requested["elevation_deg"])
    except (TypeError, ValueError):
        elevation = float(DEFAULT_CAMERA["elevation_deg"])
    mirrored = elevation < 0.0
    note = None
    if mirrored:
        used["elevation_deg"] = -elevation
        note = (f"The camera is below the floor (elevation {elevation:.1f}°): from there the ground plane hides "
                f"the figure, so the key frames are rendered from the mirrored elevation {-elevation:.1f}° "
                "(same azimuth and distance, above the floor).")
    return {"requested": requested, "used": used, "mirrored": mirrored, "note": note}


def _camera_position(target: np.ndarray, camera: Mapping | None, distance: float):
    """pyvista's ``[eye, focus, view up]`` of the render camera ``camera`` (world azimuth and
    elevation in degrees, ``distance_m``; :data:`DEFAULT_CAMERA` for what it leaves out)."""
    cam = {**DEFAULT_CAMERA, "distance_m": distance, **{k: v for k, v in (camera or {}).items() if v is not None}}
    direction, up = world_view(float(cam["azimuth_deg"]), float(cam["elevation_deg"]))
    eye = target + float(cam["distance_m"]) * direction
    return [tuple(eye), tuple(target), tuple(up)]


def _add(pl, mesh, **kw):
    # Adding an actor renders the window by default (~0.1 s each with software OpenGL).
    return pl.add_mesh(mesh, render=False, **kw)


def _add_scene(pl, scene, bounds_xz: np.ndarray) -> None:
    import pyvista as pv

    lo, hi = bounds_xz
    size = float(max(hi - lo).max()) + 16.0
    centre = (lo + hi) / 2
    ground = pv.Plane(center=(centre[0], -0.002, centre[1]), direction=(0, 1, 0), i_size=size, j_size=size,
                      i_resolution=int(size), j_resolution=int(size))
    _add(pl, ground, color=(0.86, 0.86, 0.82), show_edges=True, edge_color=(0.7, 0.7, 0.66), lighting=False)
    if scene is None:
        return
    for item in scene.images:
        quad, tex = image_plane(item)
        _add(pl, quad, texture=tex, lighting=False)
    for item in scene.meshes:
        _add(pl, mesh_polydata(item), color=(0.62, 0.66, 0.72), opacity=0.55, smooth_shading=True)


def _scene_plotter(scene, bounds_xz: np.ndarray, size):
    """An off-screen ``pyvista.Plotter`` of ``size`` pixels on the report's background, holding
    the ground grid and ``scene`` (:func:`_add_scene`) around ``bounds_xz``; closed again when
    building it fails."""
    import pyvista as pv

    pl = pv.Plotter(off_screen=True, window_size=tuple(int(v) for v in size))
    try:
        pl.set_background((0.97, 0.97, 0.99))
        _add_scene(pl, scene, bounds_xz)
    except BaseException:
        pl.close()
        raise
    return pl


def _joint_balls(pl, pos: np.ndarray, radius: float):
    """Add a dark ball of ``radius`` metres at every joint of one pose ``[18, 3]``; returns the actor."""
    import pyvista as pv

    return _add(pl, pv.PolyData(pos).glyph(geom=pv.Sphere(radius=radius), scale=False, orient=False),
                color=(0.15, 0.15, 0.15))


def _png(img) -> bytes:
    """PNG bytes of a screenshot ``[H, W, 3]``."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(img)).save(buf, format="PNG")
    return buf.getvalue()


def _snapshot(pl, actors) -> bytes:
    """PNG bytes of ``pl`` as it stands, then ``actors`` removed (for the next frame's)."""
    # Actors were swapped without rendering: render now, or the screenshot is the last frame's.
    pl.render()
    img = pl.screenshot(return_img=True)
    for actor in actors:
        pl.remove_actor(actor, render=False)
    return _png(img)


def _figure(pos: np.ndarray):
    """Tube bones ``pyvista.PolyData`` per side (left, right, centre) of one pose ``[18, 3]``."""
    import pyvista as pv

    groups: dict[str, list] = {"l_": [], "r_": [], "c": []}
    for j in range(1, len(CANONICAL_NAMES)):
        name = CANONICAL_NAMES[j]
        g = name[:2] if name[:2] in ("l_", "r_") else "c"
        groups[g].append((pos[CANONICAL_PARENTS[j]], pos[j]))
    out = {}
    for g, segs in groups.items():
        if not segs:
            continue
        pts = np.array([p for s in segs for p in s])
        lines = np.hstack([[2, 2 * k, 2 * k + 1] for k in range(len(segs))])
        out[g] = pv.PolyData(pts, lines=lines).tube(radius=0.022)
    return out


def render_keyframes(positions: np.ndarray, frames: Sequence[int], *, scene=None, camera: Mapping | None = None,
                     size=(480, 360), trail: np.ndarray | None = None, placements=()) -> list[bytes]:
    """PNG images of ``frames`` of ``positions [F, 18, 3]`` (metres, Y up) rendered off screen.

    A stick figure (left side red, right side blue) on a ground grid, the scene's images and
    meshes, the root's path (``trail [F, 3]``) and placement markers; the camera looks at the
    pelvis from ``camera`` (``azimuth_deg`` about +Y from +Z, ``elevation_deg``, ``distance_m``),
    its elevation mirrored when it is below the floor (:func:`camera_above_floor`).
    """
    camera = camera_above_floor(camera)["used"]
    _ensure_offscreen()
    import pyvista as pv

    pos = np.asarray(positions, dtype=np.float64)
    xz = pos[:, 0][:, [0, 2]]
    bounds = np.array([xz.min(axis=0), xz.max(axis=0)])
    out = []
    # One plotter: the scene is built once, the figure's actors are swapped per frame.
    pl = _scene_plotter(scene, bounds, size)
    try:
        if trail is not None:
            _add(pl, pv.lines_from_points(np.c_[trail[:, 0], np.full(len(trail), 0.004), trail[:, 2]]),
                        color=(0.3, 0.3, 0.3), line_width=2)
        for p in placements:
            a = math.radians(p.facing_deg)
            _add(pl, pv.Arrow(start=(p.position[0], 0.01, p.position[1]),
                                 direction=(math.sin(a), 0.0, math.cos(a)), scale=0.5), color=(0.1, 0.6, 0.2))
        for f in frames:
            actors = [_add(pl, mesh, color=_BONE_COLOURS.get(g, (0.25, 0.25, 0.25)), smooth_shading=True)
                      for g, mesh in _figure(pos[f]).items()]
            actors.append(_joint_balls(pl, pos[f], 0.035))
            target = pos[f, 0].copy()
            # Aim at mid-height of the figure (pelvis over the floor), not the pelvis itself.
            target[1] = 0.5 * (pos[f, :, 1].max() + min(0.0, pos[f, :, 1].min()))
            pl.camera_position = _camera_position(target, camera, 5.0)
            out.append(_snapshot(pl, actors))
    finally:
        pl.close()
    return out


def render_overview(positions: np.ndarray, scene, placements, size=(640, 480)) -> bytes:
    """Top-down view of the root's path over the scene, with the first pose."""
    _ensure_offscreen()
    import pyvista as pv

    pos = np.asarray(positions, dtype=np.float64)
    root = pos[:, 0]
    xz = root[:, [0, 2]]
    if scene is not None:
        # The view takes in the scene's meshes (not a whole floor plan: it may be a building).
        for item in scene.meshes:
            b = mesh_polydata(item).bounds
            xz = np.vstack([xz, [[b[0], b[4]], [b[1], b[5]]]])
    bounds = np.array([xz.min(axis=0), xz.max(axis=0)])
    pl = pv.Plotter(off_screen=True, window_size=tuple(size))
    try:
        pl.set_background((0.97, 0.97, 0.99))
        _add_scene(pl, scene, bounds)
        _add(pl, pv.lines_from_points(np.c_[root[:, 0], np.full(len(root), 0.01), root[:, 2]]),
                    color=(0.1, 0.1, 0.1), line_width=4)
        for k, f in enumerate((0, len(pos) - 1)):
            for g, mesh in _figure(pos[f]).items():
                _add(pl, mesh, color=_BONE_COLOURS.get(g, (0.25, 0.25, 0.25)))
        for p in placements:
            a = math.radians(p.facing_deg)
            _add(pl, pv.Arrow(start=(p.position[0], 0.02, p.position[1]),
                                 direction=(math.sin(a), 0.0, math.cos(a)), scale=0.6), color=(0.1, 0.6, 0.2))
        centre = (bounds[0] + bounds[1]) / 2
        span = float(max(bounds[1] - bounds[0]).max()) + 2.0
        pl.camera_position = [(centre[0], span * 1.6 + 2.0, centre[1] + 1e-3), (centre[0], 0.0, centre[1]),
                              (0.0, 0.0, -1.0)]
        img = pl.screenshot(return_img=True)
    finally:
        pl.close()
    return _png(img)


def keyframe_choice(composed: Composed, limit: int) -> list[int]:
    lay = composed.layout
    frames = [0]
    for j in lay.joins:
        if j.n_frames:
            frames.append((j.frames[0] + j.frames[1]) // 2)
    for k in lay.order:
        frames.append(lay.first[k] + lay.count[k] // 2)
    frames.append(composed.n_frames - 1)
    seen: list[int] = []
    for f in frames:
        if 0 <= f < composed.n_frames and f not in seen:
            seen.append(int(f))
    return sorted(seen)[: max(1, int(limit))]
