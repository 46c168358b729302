"""Shared 3D helpers: stick-figure actors, ground, cameras from azimuth/elevation, off-screen tiles.

Every 3D view of the window (the results grid, the pose panel, the animation panel) renders
with an **off-screen** pyvista :class:`~pyvista.Plotter` into an image shown in a Qt label,
instead of one VTK render window (``QtInteractor``) per view:

- one render window for the whole results grid: the plotter has one viewport per result
  (``shape=(rows, cols)``), a frame of all previews is ONE render and ONE read-back, and the
  image is cut into tiles; actors are created once and their points updated in place;
- it needs no X server (EGL), works on Qt's ``offscreen`` platform, and avoids a GL context
  per widget (which is what makes a grid of ``QtInteractor`` previews slow and fragile);
- mouse orbit / zoom is done by :class:`SceneLabel`, which turns drags and wheel steps into
  azimuth / elevation / zoom changes of a :class:`ViewCamera`.

Multisampling is off: with Mesa's llvmpipe it costs about 6x the render time of the grid; the
figure is drawn with thick lines and sphere-impostor joints instead.

World: metres, Y up (FORMATS.md). A camera is given like the matcher's (``core/camera.py``): in
the body frame of a reference frame (pelvis at the origin, facing +Z), azimuth 0 looks at the
character's front, 90 deg from its left (+X); elevation up from level. :func:`camera_vectors`
turns it into world vectors by the reference frame's heading (yaw).

The image label (:class:`SceneLabel`) is in :mod:`sketchanim.app.scene_label`; projecting
through a renderer's camera and framing a pose (:func:`project_to_view`, :func:`view_ray`,
:func:`heading`, :func:`camera_target`, :func:`floor_height`) in
:mod:`sketchanim.app.view_geometry`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

import numpy as np

# VTK with no usable backend segfaults; without an X display, EGL is what works (ENVIRONMENT.md).
if not os.environ.get("DISPLAY") and not os.environ.get("VTK_DEFAULT_OPENGL_WINDOW"):
    os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"

import pyvista as pv  # noqa: E402
from PIL import Image  # noqa: E402
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402

from sketchanim.app.scene_label import SceneLabel, to_qimage  # noqa: E402
from sketchanim.app.view_geometry import camera_target, floor_height, heading, project_to_view, view_ray  # noqa: E402
from sketchanim.core.camera import world_view  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_PARENTS, N_CANONICAL  # noqa: E402
from sketchanim.storage.scene import image_plane, mesh_polydata  # noqa: E402

__all__ = [
    "BACKGROUND", "BONES", "FIGURE_COLOUR", "GHOST_COLOUR", "GRID_COLOUR", "GRID_SIZE", "GROUND_COLOUR",
    "GROUND_SIZE", "MATCH_COLOUR", "PAPER", "Ground", "SceneLabel", "SketchProjection", "StickFigure",
    "TileScene", "ViewCamera", "camera_target", "camera_vectors", "cast_view", "fit_sketch_projection",
    "floor_height", "heading", "hex_rgb", "project_to_view", "projection_rms", "sketch_backdrop", "to_qimage",
    "view_ray",
]

#: Bones as (parent, child) canonical joint indices.
BONES = np.array([(int(p), j) for j, p in enumerate(CANONICAL_PARENTS) if p >= 0], np.int64)
_LINES = np.hstack([[2, a, b] for a, b in BONES]).astype(np.int64)

BACKGROUND = (0.96, 0.96, 0.94)
GROUND_COLOUR = (0.80, 0.80, 0.77)
GRID_COLOUR = (0.62, 0.62, 0.60)
FIGURE_COLOUR = (0.16, 0.35, 0.78)
MATCH_COLOUR = (0.94, 0.45, 0.0)
GHOST_COLOUR = (0.99, 0.80, 0.58)  # the matched pose: pale orange, opaque (translucency doubles the render time)
GROUND_SIZE = 30.0  # metres, square
GRID_SIZE = 10.0  # metres of 1 m grid around the figure (further out the lines only make moire)


@dataclass(frozen=True)
class ViewCamera:
    """An orthographic view around a moving figure.

    Attributes
    ----------
    azimuth_deg, elevation_deg : float
        The view in the body frame of the reference heading (see the module docstring).
    yaw : float
        Heading (radians about +Y) of the reference frame's body frame.
    zoom : float
        1 shows about the figure's height (``stature``) with a margin; 2 is twice as close.
    stature : float
        The figure's height in metres.
    """

    azimuth_deg: float = 0.0
    elevation_deg: float = 10.0
    yaw: float = 0.0
    zoom: float = 1.0
    stature: float = 1.7

    def orbited(self, d_az: float, d_el: float) -> "ViewCamera":
        """This camera turned by ``d_az`` / ``d_el`` degrees (elevation kept within +-89)."""
        return replace(self, azimuth_deg=(self.azimuth_deg + d_az + 180.0) % 360.0 - 180.0,
                       elevation_deg=float(np.clip(self.elevation_deg + d_el, -89.0, 89.0)))

    def zoomed(self, factor: float) -> "ViewCamera":
        return replace(self, zoom=float(np.clip(self.zoom * factor, 0.2, 8.0)))


def camera_vectors(az_deg: float, el_deg: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """World ``(direction to the camera, view up)`` unit vectors of a body-frame view.

    ``direction = R_y(yaw) (sin az cos el, sin el, cos az cos el)`` (core/camera.py's ``view``),
    ``up = R_y(yaw) (-sin az sin el, cos el, -cos az sin el)``.
    """
    return world_view(az_deg, el_deg, math.degrees(yaw))


# The sketch's l_/r_ labels only group the limbs (pose2d.py): these chains are swapped to try
# every assignment when fitting a sketch to a pose.
_ARM_SWAP = (("l_shoulder", "r_shoulder"), ("l_elbow", "r_elbow"), ("l_hand", "r_hand"))
_LEG_SWAP = (("l_hip", "r_hip"), ("l_knee", "r_knee"), ("l_foot", "r_foot"))
PAPER = (255, 255, 255)  # the sketch canvas's paper (app/canvas.py paints the photo over it)


@dataclass(frozen=True)
class SketchProjection:
    """How a world pose maps onto a sketch's canvas: an orthographic view without roll,
    ``canvas_xy = scale * (p . right, -p . up) + offset`` (pixels, x right, y down).

    Attributes
    ----------
    right, up, direction : (float, float, float)
        World unit vectors: the canvas's x axis, its up (-y) axis and the direction to the camera.
    scale : float
        Canvas pixels per metre.
    offset : (float, float)
        Canvas pixels of the world origin's projection.
    canvas : (int, int)
        Width and height of the canvas, pixels.
    depth : float
        ``p . direction`` of the fitted pose's pelvis (where the camera's focal point lies).
    rms_px : float
        RMS distance (canvas pixels) between the sketched joints and the pose's projected ones.
    n_joints : int
        Sketched joints used in the fit.
    used : tuple of str
        Their names (the sketch's labels); the others were left out as outliers (a stick
        figure's limbs start at the pelvis and the collar, so its hips and shoulders are often
        there, and a bend it does not show is a guess).
    swap : str
        Which of the sketch's limb labels were swapped to fit (``none``, ``arms``, ``legs``, ``both``).
    """

    right: tuple[float, float, float]
    up: tuple[float, float, float]
    direction: tuple[float, float, float]
    scale: float
    offset: tuple[float, float]
    canvas: tuple[int, int]
    depth: float
    rms_px: float
    n_joints: int
    swap: str
    used: tuple[str, ...] = ()

    def project(self, points: np.ndarray) -> np.ndarray:
        """Canvas pixels ``[..., 2]`` of world points ``[..., 3]``."""
        p = np.asarray(points, np.float64)
        return np.stack([self.scale * (p @ np.asarray(self.right)) + self.offset[0],
                         -self.scale * (p @ np.asarray(self.up)) + self.offset[1]], axis=-1)

    def unproject(self, xy) -> np.ndarray:
        """The world point ``[3]`` at canvas pixel ``xy`` at the fitted pose's depth."""
        x, y = float(xy[0]), float(xy[1])
        return ((x - self.offset[0]) / self.scale * np.asarray(self.right)
                - (y - self.offset[1]) / self.scale * np.asarray(self.up) + self.depth * np.asarray(self.direction))

    def canvas_rect(self, width: int, height: int) -> tuple[float, float, float]:
        """``(k, x0, y0)``: a viewport of ``width x height`` pixels shows the canvas scaled by ``k``
        with its top-left corner at ``(x0, y0)`` (fitted and centred, as the canvas widget does)."""
        cw, ch = self.canvas
        k = min(width / cw, height / ch)
        return k, (width - k * cw) / 2.0, (height - k * ch) / 2.0

    def to_view(self, xy, width: int, height: int) -> np.ndarray:
        """Viewport pixels ``[..., 2]`` of canvas pixels ``xy [..., 2]``."""
        k, x0, y0 = self.canvas_rect(width, height)
        return np.asarray(xy, np.float64) * k + np.array([x0, y0])


def _limb_swaps():
    """The four ways a sketch's left / right limb labels may be meant, in a fixed order:
    ``(arms, legs, swap)``, ``swap`` mapping a sketched joint name to the pose's joint it stands
    for (left and right arms exchanged when ``arms``, legs when ``legs``)."""
    for arms in (False, True):
        for legs in (False, True):
            swap = {}
            for on, pairs in ((arms, _ARM_SWAP), (legs, _LEG_SWAP)):
                if on:
                    for a, b in pairs:
                        swap[a], swap[b] = b, a
            yield arms, legs, swap


def fit_sketch_projection(positions: np.ndarray, joints, canvas: tuple[int, int], azimuth_deg: float,
                          elevation_deg: float, yaw: float) -> SketchProjection:
    """The :class:`SketchProjection` of a body-frame camera (:func:`camera_vectors`) that puts
    the pose ``positions [18, 3]`` (world, metres) on the sketched ``joints`` (canonical name ->
    canvas ``(x, y)`` pixels).

    The view direction is the camera's; scale and offset are fitted by linear least squares
    over the joints the sketch has, for each assignment of its left / right arm and leg labels,
    then once more without joints over 2.5 times the median residual (a sketch's knee or elbow
    on a straight limb is a guess along the stroke); the assignment kept is the one whose fit
    puts every sketched joint nearest on average.

    Raises
    ------
    ValueError
        Fewer than three sketched joints, or a fit that mirrors the pose (negative scale).
    """
    d, up = camera_vectors(azimuth_deg, elevation_deg, yaw)
    right = np.cross(up, d)
    pos = np.asarray(positions, np.float64)
    names = [n for n in joints if n in CANONICAL_INDEX]
    if len(names) < 3:
        raise ValueError(f"the sketch has {len(names)} joints; at least 3 are needed to fit it to the pose")
    xy = np.array([joints[n] for n in names], np.float64)
    best = None
    for arms, legs, swap in _limb_swaps():
        idx = np.array([CANONICAL_INDEX[swap.get(n, n)] for n in names])
        u, v = pos[idx] @ right, -(pos[idx] @ up)
        keep = np.ones(len(names), bool)
        for _ in range(2):
            A = np.zeros((2 * keep.sum(), 3))
            A[0::2, 0], A[0::2, 1] = u[keep], 1.0
            A[1::2, 0], A[1::2, 2] = v[keep], 1.0
            rhs = xy[keep].reshape(-1)
            (sc, tx, ty), *_ = np.linalg.lstsq(A, rhs, rcond=None)
            res = np.hypot(sc * u + tx - xy[:, 0], sc * v + ty - xy[:, 1])
            med = float(np.median(res))
            new = res <= max(2.5 * med, 1.0)
            if new.sum() < 3 or np.array_equal(new, keep):
                break
            keep = new
        rms = float(np.sqrt(np.mean(res[keep] ** 2)))
        # the labels are chosen by the mean distance of every joint, dropped ones included: the
        # joints a fit leaves out are the ones that tell two labellings apart
        spread = float(np.mean(res))
        if sc > 0 and (best is None or spread < best[0]):
            name = {(False, False): "none", (True, False): "arms", (False, True): "legs", (True, True): "both"}
            best = (spread, rms, sc, tx, ty, int(keep.sum()), name[(arms, legs)],
                    tuple(n for n, k in zip(names, keep) if k))
    if best is None:
        raise ValueError("the sketch does not fit the pose from this camera (the fit mirrors it)")
    _, rms, sc, tx, ty, n, swap_name, used = best
    depth = float(pos[CANONICAL_INDEX["pelvis"]] @ d)
    return SketchProjection(tuple(map(float, right)), tuple(map(float, up)), tuple(map(float, d)), float(sc),
                            (float(tx), float(ty)), (int(canvas[0]), int(canvas[1])), depth, rms, n, swap_name,
                            used)


def hex_rgb(colour: str) -> tuple[float, float, float]:
    """``"#rrggbb"`` as an RGB triple in 0..1 (what the actors take)."""
    c = str(colour).lstrip("#")
    if len(c) != 6:
        raise ValueError(f"a colour is '#rrggbb', got {colour!r}")
    return tuple(int(c[k:k + 2], 16) / 255.0 for k in (0, 2, 4))


def cast_view(cam: ViewCamera, target, points: np.ndarray, aspect: float):
    """An orthographic camera that keeps every point in view: ``(focal, position, up,
    parallel_scale)`` for :meth:`TileScene.set_view_camera`.

    ``cam`` gives the direction (:func:`camera_vectors`), the zoom and the figure's ``stature``;
    ``target`` (world ``[3]``) is where a single figure's view looks (:func:`camera_target`);
    ``points`` (world ``[N, 3]``, NaN rows ignored) are the joints of every figure shown;
    ``aspect`` is the viewport's width over its height. The view is centred on the points'
    extent across the view (at the target's depth) and its half height is the single figure's
    (``0.62 * stature``) or what the extent needs with a margin, whichever is larger, divided
    by the zoom.
    """
    d, up = camera_vectors(cam.azimuth_deg, cam.elevation_deg, cam.yaw)
    right = np.cross(up, d)
    t = np.asarray(target, np.float64)
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    half = 0.62 * cam.stature
    focal = t
    if len(pts):
        u, v = pts @ right, pts @ up
        margin = 0.15 * cam.stature
        cu, cv = (u.min() + u.max()) / 2.0, (v.min() + v.max()) / 2.0
        need = max((v.max() - v.min()) / 2.0 + margin, ((u.max() - u.min()) / 2.0 + margin) / max(aspect, 1e-3))
        half = max(half, need)
        focal = t + (cu - t @ right) * right + (cv - t @ up) * up
    dist = 6.0 * max(cam.stature, 0.5)
    return focal, focal + dist * d, up, half / cam.zoom


def projection_rms(projection: "SketchProjection", positions: np.ndarray, joints) -> tuple[float, int]:
    """RMS distance (canvas pixels) between sketched ``joints`` (canonical name -> canvas
    ``(x, y)``) and the pose ``positions [18, 3]`` projected by ``projection`` (no refit: the
    camera is another figure's), with the sketch's left / right limb labels assigned as fits
    best (:func:`fit_sketch_projection`); ``(nan, 0)`` without sketched joints."""
    names = [n for n in joints if n in CANONICAL_INDEX]
    if not names:
        return float("nan"), 0
    xy = np.array([joints[n] for n in names], np.float64)
    best = float("inf")
    for *_, swap in _limb_swaps():
        idx = np.array([CANONICAL_INDEX[swap.get(n, n)] for n in names])
        proj = projection.project(np.asarray(positions, np.float64)[idx])
        best = min(best, float(np.sqrt(np.mean(np.sum((proj - xy) ** 2, axis=1)))))
    return best, len(names)


def sketch_backdrop(photo: np.ndarray | None, opacity: float, canvas: tuple[int, int], width: int, height: int,
                    fill=BACKGROUND) -> np.ndarray:
    """What the sketch canvas shows under the ink, fitted into a ``width x height`` viewport
    (the canvas fitted and centred in it, ``fill`` around): paper white with ``photo``
    (``[h, w, 3]`` uint8) fitted and centred in the canvas at ``opacity`` (0..1), as
    :meth:`sketchanim.app.canvas.SketchCanvas._paint_background` draws it. ``uint8 [height, width, 3]``."""
    cw, ch = int(canvas[0]), int(canvas[1])
    k = min(width / cw, height / ch)
    out = np.empty((int(height), int(width), 3), np.float32)
    out[:] = np.asarray(fill, np.float32) * (255.0 if max(fill) <= 1.0 else 1.0)
    # the canvas rectangle in the viewport, then the photo's rectangle inside it
    x0, y0 = (width - k * cw) / 2.0, (height - k * ch) / 2.0
    cx0, cy0, cx1, cy1 = (int(round(x0)), int(round(y0)), int(round(x0 + k * cw)), int(round(y0 + k * ch)))
    out[cy0:cy1, cx0:cx1] = PAPER
    if photo is not None and opacity > 0.0:
        ph = np.asarray(photo)[..., :3]
        kp = min(cw / ph.shape[1], ch / ph.shape[0]) * k
        pw, phh = ph.shape[1] * kp, ph.shape[0] * kp
        px0, py0 = x0 + (k * cw - pw) / 2.0, y0 + (k * ch - phh) / 2.0
        ix0, iy0 = int(round(px0)), int(round(py0))
        ix1, iy1 = int(round(px0 + pw)), int(round(py0 + phh))
        if ix1 > ix0 and iy1 > iy0:
            scaled = np.asarray(Image.fromarray(np.ascontiguousarray(ph, np.uint8)).resize(
                (ix1 - ix0, iy1 - iy0), Image.Resampling.BILINEAR), np.float32)
            a = float(min(max(opacity, 0.0), 1.0))
            out[iy0:iy1, ix0:ix1] = a * scaled + (1.0 - a) * out[iy0:iy1, ix0:ix1]
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


class StickFigure:
    """A stick figure's actors in one renderer: bones (lines) and joints (sphere points).

    The meshes are created once; :meth:`set_positions` updates their points in place.
    """

    def __init__(self, plotter: pv.Plotter, colour=FIGURE_COLOUR, *, line_width: float = 5.0,
                 point_size: float = 9.0, opacity: float = 1.0) -> None:
        pts = np.zeros((N_CANONICAL, 3), np.float32)
        self.bones = pv.PolyData(pts.copy(), lines=_LINES)
        self.joints = pv.PolyData(pts.copy())
        # both meshes share one vtkPoints; ``_xyz`` is a numpy view of its buffer, written in
        # place per frame (no pyvista wrapper work in the render loop)
        self.joints.SetPoints(self.bones.GetPoints())
        self._points = self.bones.GetPoints()
        self._xyz = vtk_to_numpy(self._points.GetData())
        self.bone_actor = plotter.add_mesh(self.bones, color=colour, line_width=line_width, lighting=False,
                                           opacity=opacity, reset_camera=False, render_lines_as_tubes=False)
        self.joint_actor = plotter.add_mesh(self.joints, color=colour, point_size=point_size, lighting=False,
                                            render_points_as_spheres=True, opacity=opacity, reset_camera=False)
        self._props = (self.bone_actor.GetProperty(), self.joint_actor.GetProperty())
        self._colour = tuple(float(c) for c in colour)

    def set_positions(self, positions: np.ndarray) -> None:
        """Joint positions ``[18, 3]`` (metres, world)."""
        self._xyz[:] = positions
        self._points.Modified()

    def set_colour(self, colour) -> None:
        c = tuple(float(v) for v in colour)
        if c != self._colour:
            self._colour = c
            for p in self._props:
                p.SetColor(c)

    def set_visible(self, on: bool) -> None:
        self.bone_actor.SetVisibility(bool(on))
        self.joint_actor.SetVisibility(bool(on))

    def set_widths(self, line_width: float, point_size: float) -> None:
        """Bone line width and joint dot size, pixels."""
        self._props[0].SetLineWidth(float(line_width))
        self._props[1].SetPointSize(float(point_size))


class Ground:
    """A ground plane at ``y = 0`` with a 1 m grid, moved in whole metres to follow the figure."""

    def __init__(self, plotter: pv.Plotter, size: float = GROUND_SIZE, grid: float = GRID_SIZE) -> None:
        n = int(grid)
        plane = pv.Plane(center=(0, -0.002, 0), direction=(0, 1, 0), i_size=size, j_size=size,
                         i_resolution=1, j_resolution=1)
        grid = pv.Plane(center=(0, 0, 0), direction=(0, 1, 0), i_size=grid, j_size=grid,
                        i_resolution=n, j_resolution=n).extract_all_edges()
        self.plane_actor = plotter.add_mesh(plane, color=GROUND_COLOUR, lighting=False, reset_camera=False)
        # seen from below (an estimated camera may be) the plane must not hide the figure
        self.plane_actor.prop.backface_culling = True
        self.grid_actor = plotter.add_mesh(grid, color=GRID_COLOUR, line_width=1, lighting=False, reset_camera=False)

    def follow(self, x: float, z: float, y: float = 0.0) -> None:
        pos = (float(round(x)), float(y), float(round(z)))
        self.plane_actor.SetPosition(pos)
        self.grid_actor.SetPosition(pos)

    def set_visible(self, on: bool) -> None:
        self.plane_actor.SetVisibility(bool(on))
        self.grid_actor.SetVisibility(bool(on))


class TileScene:
    """One off-screen render window cut into ``rows x cols`` viewports ("tiles").

    Each tile has a moving :class:`StickFigure`, an optional ghost figure (the matched pose,
    translucent), a :class:`Ground` and, once :meth:`set_context_scene` is given one, the forensic
    scene's actors (moved by :meth:`place_context`). :meth:`render` draws every tile in one render and
    returns the image ``[rows * tile_h, cols * tile_w, 3]``; :meth:`tile_image` cuts one out.

    Parameters
    ----------
    rows, cols : int
    tile_size : (int, int)
        Width and height of one tile in pixels.
    ghost : bool
        Give every tile a ghost figure.
    """

    def __init__(self, rows: int, cols: int, tile_size: tuple[int, int] = (180, 180), *, ghost: bool = False,
                 line_width: float = 5.0, point_size: float = 9.0) -> None:
        self.rows, self.cols = int(rows), int(cols)
        self.tile_w, self.tile_h = int(tile_size[0]), int(tile_size[1])
        self.plotter = pv.Plotter(off_screen=True, shape=(self.rows, self.cols), border=False,
                                  window_size=(self.cols * self.tile_w, self.rows * self.tile_h),
                                  line_smoothing=False, point_smoothing=False, polygon_smoothing=False)
        self.plotter.ren_win.SetMultiSamples(0)
        self.figures: list[StickFigure] = []
        self.ghosts: list[StickFigure | None] = []
        self.grounds: list[Ground] = []
        for r in range(self.rows):
            for c in range(self.cols):
                self.plotter.subplot(r, c)
                self.plotter.set_background(BACKGROUND)
                self.grounds.append(Ground(self.plotter))
                self.ghosts.append(StickFigure(self.plotter, GHOST_COLOUR, line_width=line_width * 0.8,
                                               point_size=point_size * 0.6) if ghost else None)
                self.figures.append(StickFigure(self.plotter, line_width=line_width, point_size=point_size))
                self.plotter.renderer.camera.parallel_projection = True
        self._visible = [True] * len(self.figures)
        self._context_actors: list[list] = [[] for _ in self.figures]
        self._backdrops: dict[int, np.ndarray] = {}
        self.plotter.show(auto_close=False)
        self._closed = False

    @property
    def n_tiles(self) -> int:
        return len(self.figures)

    @property
    def closed(self) -> bool:
        """After :meth:`close` (a widget may still get resize events on its way out)."""
        return self._closed

    def renderer(self, i: int):
        return self.plotter.renderers[i]

    def set_tile_visible(self, i: int, on: bool) -> None:
        """Hide a tile's actors (an empty tile renders as background only)."""
        self._visible[i] = bool(on)
        self.figures[i].set_visible(on)
        self.grounds[i].set_visible(on)
        for a in self._context_actors[i]:
            a.SetVisibility(bool(on))
        if self.ghosts[i] is not None:
            self.ghosts[i].set_visible(on)

    def set_pose(self, i: int, positions: np.ndarray, *, colour=FIGURE_COLOUR, floor: float = 0.0) -> None:
        """Place tile ``i``'s figure (world ``[18, 3]``) and move its ground (at height ``floor``)
        under it."""
        self.figures[i].set_positions(positions)
        self.figures[i].set_colour(colour)
        pel = positions[CANONICAL_INDEX["pelvis"]]
        self.grounds[i].follow(pel[0], pel[2], floor)

    def set_context_scene(self, scene) -> None:
        """Draw a forensic scene (:class:`~sketchanim.storage.scene.Scene`: floor plans / photos
        on ``y = 0``, meshes) in every tile; None or an empty scene removes it.

        The geometry is read once and shared by the tiles: each tile has its own actors (so
        each can be moved under its own figure by :meth:`place_context`) over the same data.
        """
        for i, actors in enumerate(self._context_actors):
            for a in actors:
                self.plotter.renderers[i].remove_actor(a, render=False)
        self._context_actors = [[] for _ in self.figures]
        if scene is None or (not scene.images and not scene.meshes):
            return
        items = []
        for item in scene.images:
            quad, tex = image_plane(item)
            quad.points[:, 1] += 0.003  # just above the ground plane and its grid (y = 0 too)
            items.append((quad, {"texture": tex, "lighting": False}))
        for item in scene.meshes:
            items.append((mesh_polydata(item), {"color": (0.62, 0.66, 0.72), "opacity": 0.55,
                                                "smooth_shading": True}))
        for i in range(self.n_tiles):
            self.plotter.subplot(*divmod(i, self.cols))
            for data, kw in items:
                a = self.plotter.add_mesh(data, reset_camera=False, **kw)
                a.SetVisibility(self._visible[i])
                self._context_actors[i].append(a)

    def place_context(self, i: int, origin) -> None:
        """Draw tile ``i``'s scene with its origin at world ``origin`` ``[3]`` (metres; a translation)."""
        o = tuple(float(v) for v in origin)
        for a in self._context_actors[i]:
            a.SetPosition(o)

    def set_ghost(self, i: int, positions: np.ndarray | None) -> None:
        g = self.ghosts[i]
        if g is None:
            return
        if positions is None:
            g.set_visible(False)
        else:
            g.set_visible(self._visible[i])
            g.set_positions(positions)

    def set_camera(self, i: int, cam: ViewCamera, target: np.ndarray) -> None:
        """Point tile ``i``'s orthographic camera at ``target`` (world ``[3]``) from ``cam``."""
        d, up = camera_vectors(cam.azimuth_deg, cam.elevation_deg, cam.yaw)
        t = np.asarray(target, np.float64)
        ren = self.renderer(i)
        vc = ren.GetActiveCamera()  # raw VTK calls: pyvista's camera properties re-check and reset
        dist = 6.0 * max(cam.stature, 0.5)
        vc.SetFocalPoint(*t)
        vc.SetPosition(*(t + dist * d))
        vc.SetViewUp(*up)
        vc.SetParallelScale(0.62 * cam.stature / cam.zoom)
        vc.SetClippingRange(0.1, dist + 2.0 * GROUND_SIZE)
        ren.camera_set = True  # pyvista must not reset it on a first render

    def set_view_camera(self, i: int, focal, position, up, parallel_scale: float) -> None:
        """Tile ``i``'s orthographic camera given directly (world ``focal`` point, ``position``,
        ``up``, half the view's height in metres)."""
        ren = self.renderer(i)
        vc = ren.GetActiveCamera()
        vc.SetFocalPoint(*map(float, focal))
        vc.SetPosition(*map(float, position))
        vc.SetViewUp(*map(float, up))
        vc.SetParallelScale(float(parallel_scale))
        dist = float(np.linalg.norm(np.subtract(position, focal)))
        vc.SetClippingRange(0.1, dist + 2.0 * GROUND_SIZE)
        ren.camera_set = True

    def set_backdrop(self, i: int, rgb: np.ndarray | None) -> None:
        """Show ``rgb`` (``uint8 [h, w, 3]``, row 0 at the top) stretched over tile ``i``'s whole
        viewport behind everything drawn (a textured background: no depth, nothing hides it
        but the actors in front); None restores the plain background."""
        ren = self.renderer(i)
        if rgb is None:
            ren.SetTexturedBackground(False)
            self._backdrops.pop(i, None)
            return
        if self._backdrops.get(i) is rgb:  # per frame while playing: upload a texture once
            return
        self._backdrops[i] = rgb
        tex = pv.Texture(np.ascontiguousarray(rgb[..., :3], np.uint8))
        tex.SetInterpolate(True)
        ren.SetBackgroundTexture(tex)
        ren.SetTexturedBackground(True)

    def render(self) -> np.ndarray:
        """Render every tile (one render, one read-back); ``uint8 [H, W, 3]``."""
        self.plotter.render()
        return self.plotter.screenshot(return_img=True)

    def resize_tiles(self, width: int, height: int) -> None:
        """Change the tile size (the render window is resized; nothing else changes)."""
        w, h = max(16, int(width)), max(16, int(height))
        if (w, h) != (self.tile_w, self.tile_h):
            self.tile_w, self.tile_h = w, h
            self.plotter.window_size = (self.cols * w, self.rows * h)

    def tile_image(self, image: np.ndarray, i: int) -> np.ndarray:
        r, c = divmod(i, self.cols)
        return image[r * self.tile_h:(r + 1) * self.tile_h, c * self.tile_w:(c + 1) * self.tile_w]

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.plotter.close()
