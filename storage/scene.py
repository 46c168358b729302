"""Scene context of a reconstruction: meshes, floor plans / photos on the ground, block placement.

Stored in a project's ``settings["scene"]`` (free JSON values that the project file keeps)::

    {"meshes": [{"path": "room.obj", "sha256": "...", "scale": 1.0, "up_axis": "y",
                 "position": [x, y, z], "yaw_deg": 0.0, "label": "room"}],
     "images": [{"path": "plan.png", "sha256": "...", "metres_per_pixel": 0.01,
                 "origin_px": [u, v], "position": [x, z], "yaw_deg": 0.0, "label": "floor plan"}],
     "placements": [{"block": 0, "position": [x, z], "facing_deg": 90.0}]}

- A **mesh** is any file ``pyvista.read`` opens (OBJ, PLY, STL, VTK, glTF/GLB, ...). Its
  coordinates times ``scale`` are metres; ``up_axis`` ``"z"`` turns a Z-up file to Y up
  (``(x, y, z) -> (x, z, -y)``); then it is turned by ``yaw_deg`` about +Y and moved by
  ``position``.
- An **image** lies flat on the ground (``y = 0``): pixel ``(u, v)`` (x right, y down) is at
  ``((u - u0) * m, (v - v0) * m)`` in its own plane (image right -> world +X, image down ->
  world +Z), turned by ``yaw_deg`` and moved so that ``origin_px = (u0, v0)`` (default: the
  image centre) lies at world ``position = (x, z)``; ``m`` is ``metres_per_pixel``.
- A **placement** states where the subject is on the ground at the first frame of block
  ``block`` (its root's horizontal position, metres) and where it faces (``facing_deg``:
  heading about +Y, 0 = +Z, 90 = +X, the convention of :func:`sketchanim.core.quat.yaw`).
  Every placed block lands where it is placed: the composition is made with the placements
  (:func:`sketchanim.core.compose.compose`, step 2 of its method): the earliest placed block
  in time is the anchor (the blocks before it move and turn with it, rigidly); a later placed
  block overrides the match pivot, and the join into it absorbs the difference (interpolated
  across a gap, blended over an overlap; an adjacent join jumps, and retrieved-only mode
  refuses a placement that would need synthesised frames). :func:`placement_residuals` gives,
  per placement, the stated and the achieved position / facing, where the pivot would have put
  the block and which frames absorb the difference (what the report shows).

Paths are stored relative to the project's folder when the file lies inside it, else absolute;
every file's sha256 is kept so the report can show that the scene is the one imported.

:func:`apply_context` is what an export of a project applies after composing: the placements
(composing again with them) and the calibration (``settings["calibration"]``,
:mod:`sketchanim.core.calibrate`). The calibration scales root translations about the origin
(:func:`sketchanim.core.calibrate.root_scale`), so the placements are composed at ``position /
scale``: after calibrating, every placed block stands at its stated position (to float rounding).
:func:`compose_in_context` does both from a timeline in one composition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from PIL import Image, UnidentifiedImageError

from sketchanim.core import quat
from sketchanim.core.calibrate import Calibration, CalibrationError, calibrate, root_scale
from sketchanim.core.compose import KINDS, Composed, compose
from sketchanim.core.measure import MeasureError, _joint
from .filehash import file_sha256
from .project import PROJECT_SUFFIX, ProjectError, load_project, resolve_path

__all__ = [
    "SceneError",
    "MeshItem",
    "ImageItem",
    "Placement",
    "Scene",
    "file_sha256",
    "import_mesh",
    "import_image",
    "scene_of",
    "with_scene",
    "calibration_of",
    "with_calibration",
    "mesh_polydata",
    "image_plane",
    "place",
    "placement_residuals",
    "apply_context",
    "apply_project_context",
    "compose_in_context",
    "placements_of",
    "add_measurement",
]


class SceneError(ValueError):
    """A scene file or value that cannot be used (names the file or the field)."""


def _vec(v, n: int, what: str) -> tuple[float, ...]:
    try:
        a = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise SceneError(f"{what}: must be a list of {n} numbers, got {v!r}") from None
    if len(a) != n or not all(math.isfinite(x) for x in a):
        raise SceneError(f"{what}: must be a list of {n} finite numbers, got {v!r}")
    return a


@dataclass(frozen=True)
class MeshItem:
    path: Path
    sha256: str
    scale: float = 1.0
    up_axis: str = "y"
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    label: str = ""

    def __post_init__(self):
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise SceneError(f"{self.path}: scale must be a positive number, got {self.scale!r}")
        if self.up_axis not in ("y", "z"):
            raise SceneError(f"{self.path}: up_axis must be 'y' or 'z', got {self.up_axis!r}")
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "position", _vec(self.position, 3, f"{self.path}: position"))


@dataclass(frozen=True)
class ImageItem:
    path: Path
    sha256: str
    metres_per_pixel: float
    size_px: tuple[int, int]
    origin_px: tuple[float, float] | None = None
    position: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    label: str = ""

    def __post_init__(self):
        if not (math.isfinite(self.metres_per_pixel) and self.metres_per_pixel > 0):
            raise SceneError(f"{self.path}: metres_per_pixel must be a positive number, got {self.metres_per_pixel!r}")
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "position", _vec(self.position, 2, f"{self.path}: position"))
        if self.origin_px is not None:
            object.__setattr__(self, "origin_px", _vec(self.origin_px, 2, f"{self.path}: origin_px"))

    @property
    def origin(self) -> tuple[float, float]:
        return self.origin_px if self.origin_px is not None else (self.size_px[0] / 2, self.size_px[1] / 2)

    def corners(self) -> np.ndarray:
        """World corners ``[4, 3]`` (top-left, top-right, bottom-right, bottom-left pixels), y = 0."""
        w, h = self.size_px
        u0, v0 = self.origin
        m = self.metres_per_pixel
        local = np.array([[0 - u0, 0 - v0], [w - u0, 0 - v0], [w - u0, h - v0], [0 - u0, h - v0]]) * m
        out = np.zeros((4, 3))
        out[:, 0], out[:, 2] = local[:, 0], local[:, 1]
        out = _yaw_rotate(out, self.yaw_deg)
        out[:, 0] += self.position[0]
        out[:, 2] += self.position[1]
        return out


@dataclass(frozen=True)
class Placement:
    block: int
    position: tuple[float, float]
    facing_deg: float

    def __post_init__(self):
        if isinstance(self.block, bool) or int(self.block) != self.block or self.block < 0:
            raise SceneError(f"placement: block must be a block index >= 0, got {self.block!r}")
        object.__setattr__(self, "block", int(self.block))
        object.__setattr__(self, "position", _vec(self.position, 2, f"placement of block {self.block}: position"))
        if not math.isfinite(float(self.facing_deg)):
            raise SceneError(f"placement of block {self.block}: facing_deg must be finite")
        object.__setattr__(self, "facing_deg", float(self.facing_deg))


@dataclass(frozen=True)
class Scene:
    meshes: tuple[MeshItem, ...] = ()
    images: tuple[ImageItem, ...] = ()
    placements: tuple[Placement, ...] = ()

    @property
    def empty(self) -> bool:
        return not (self.meshes or self.images or self.placements)

    def to_dict(self, base_dir=None) -> dict:
        def rel(p: Path) -> str:
            p = Path(p).resolve()
            if base_dir is not None:
                try:
                    return p.relative_to(Path(base_dir).resolve()).as_posix()
                except ValueError:
                    pass
            return str(p)

        return {
            "meshes": [{"path": rel(m.path), "sha256": m.sha256, "scale": m.scale, "up_axis": m.up_axis,
                        "position": list(m.position), "yaw_deg": m.yaw_deg, "label": m.label} for m in self.meshes],
            "images": [{"path": rel(i.path), "sha256": i.sha256, "metres_per_pixel": i.metres_per_pixel,
                        "size_px": list(i.size_px), "origin_px": None if i.origin_px is None else list(i.origin_px),
                        "position": list(i.position), "yaw_deg": i.yaw_deg, "label": i.label} for i in self.images],
            "placements": [{"block": p.block, "position": list(p.position), "facing_deg": p.facing_deg}
                           for p in self.placements],
        }

    @classmethod
    def from_dict(cls, d: Mapping | None, base_dir=None) -> "Scene":
        if not d:
            return cls()
        if not isinstance(d, Mapping):
            raise SceneError(f"settings.scene must be an object, got {type(d).__name__}")

        def path(v, at):
            try:
                return resolve_path(v, None if base_dir is None else Path(base_dir), "<scene>", at)
            except ProjectError as exc:
                raise SceneError(str(exc)) from None

        try:
            meshes = tuple(MeshItem(path(m["path"], f"scene.meshes[{k}].path"), str(m["sha256"]),
                                    float(m.get("scale", 1.0)), str(m.get("up_axis", "y")),
                                    m.get("position", (0, 0, 0)), float(m.get("yaw_deg", 0.0)), str(m.get("label", "")))
                           for k, m in enumerate(d.get("meshes", [])))
            images = tuple(ImageItem(path(i["path"], f"scene.images[{k}].path"), str(i["sha256"]),
                                     float(i["metres_per_pixel"]), tuple(int(x) for x in i["size_px"]),
                                     i.get("origin_px"), i.get("position", (0, 0)), float(i.get("yaw_deg", 0.0)),
                                     str(i.get("label", "")))
                           for k, i in enumerate(d.get("images", [])))
            placements = tuple(Placement(p["block"], p["position"], p.get("facing_deg", 0.0))
                               for p in d.get("placements", []))
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
            if isinstance(exc, SceneError):
                raise
            raise SceneError(f"settings.scene: malformed entry ({exc!r})") from None
        return cls(meshes, images, placements)


def import_mesh(path, *, scale: float = 1.0, up_axis: str = "y", position=(0.0, 0.0, 0.0), yaw_deg: float = 0.0,
                label: str = "") -> MeshItem:
    """A mesh file as a scene item (read once with pyvista to check it opens and has points)."""
    p = Path(path)
    if not p.is_file():
        raise SceneError(f"{p}: no such file")
    item = MeshItem(p.resolve(), file_sha256(p), float(scale), str(up_axis), position, float(yaw_deg), label or p.name)
    mesh = mesh_polydata(item)
    if mesh.n_points == 0:
        raise SceneError(f"{p}: the mesh has no points")
    return item


def import_image(path, metres_per_pixel: float, *, origin_px=None, position=(0.0, 0.0), yaw_deg: float = 0.0,
                 label: str = "") -> ImageItem:
    """A floor plan or photo (PNG, JPEG, ...) to lay on the ground at ``metres_per_pixel``."""
    p = Path(path)
    try:
        with Image.open(p) as im:
            size = (int(im.size[0]), int(im.size[1]))
    except FileNotFoundError:
        raise SceneError(f"{p}: no such file") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise SceneError(f"{p}: not an image this sketchanim reads ({exc})") from None
    return ImageItem(p.resolve(), file_sha256(p), float(metres_per_pixel), size, origin_px, position, float(yaw_deg),
                     label or p.name)


def scene_of(project, base_dir=None) -> Scene:
    """The scene stored in a project's settings (empty when none)."""
    return Scene.from_dict(dict(project.settings).get("scene"), base_dir)


def with_scene(project, scene: Scene, base_dir=None):
    """A copy of ``project`` with ``scene`` in its settings (paths relative to ``base_dir``,
    the project's folder, where inside it)."""
    settings = dict(project.settings)
    settings["scene"] = scene.to_dict(base_dir)
    return replace(project, settings=settings)


def calibration_of(project_or_settings) -> Calibration | None:
    """The calibration in a project's settings (``settings["calibration"]``), or None."""
    s = getattr(project_or_settings, "settings", project_or_settings) or {}
    d = dict(s).get("calibration")
    if not d:
        return None
    try:
        return Calibration.from_dict(d)
    except (CalibrationError, TypeError, ValueError) as exc:  # limbs_m not a mapping, a length not a number
        raise SceneError(f"settings.calibration: {exc}") from None


def with_calibration(project, calibration: Calibration | None):
    """A copy of ``project`` with ``calibration`` (None removes it)."""
    settings = dict(project.settings)
    if calibration is None:
        settings.pop("calibration", None)
    else:
        settings["calibration"] = calibration.to_dict()
    return replace(project, settings=settings)


def add_measurement(project, frame: int, a: str, b: str | None = None, *, label: str = "", ground_y: float = 0.0):
    """A copy of ``project`` with one more measurement request in ``settings["measurements"]``
    (joint ``a`` to joint ``b``, or to the ground ``y = ground_y`` when ``b`` is None, at composed
    ``frame``); the report measures every request on the exported composition
    (:func:`sketchanim.core.measure.measure_all`)."""
    try:
        _joint(a)
        if b is not None:
            _joint(b)
    except MeasureError as exc:
        raise SceneError(f"measurement: {exc}") from None
    if isinstance(frame, bool) or int(frame) != frame or frame < 0:
        raise SceneError(f"measurement: frame must be an integer >= 0, got {frame!r}")
    settings = dict(project.settings)
    req = {"frame": int(frame), "a": a, "b": b, "label": str(label)}
    if b is None:
        req["ground_y"] = float(ground_y)
    settings["measurements"] = list(settings.get("measurements") or []) + [req]
    return replace(project, settings=settings)


# ----------------------------------------------------------------------------- geometry


def _yaw_rotate(points: np.ndarray, yaw_deg: float) -> np.ndarray:
    t = math.radians(yaw_deg)
    c, s = math.cos(t), math.sin(t)
    out = np.array(points, dtype=np.float64)
    x, z = out[..., 0].copy(), out[..., 2].copy()
    # Rotation about +Y: +Z goes to (sin t, 0, cos t).
    out[..., 0] = c * x + s * z
    out[..., 2] = -s * x + c * z
    return out


def mesh_polydata(item: MeshItem):
    """The mesh in world coordinates (metres, Y up) as ``pyvista.PolyData``."""
    # pyvista (VTK): 0.3 s that `sketchanim export` and `verify` do not need
    import pyvista as pv

    try:
        data = pv.read(str(item.path))
    except Exception as exc:  # pyvista raises ValueError/IOError/VTK errors for unknown or bad files
        raise SceneError(f"{item.path}: cannot be read as a mesh ({exc})") from None
    if isinstance(data, pv.MultiBlock):
        data = data.combine()
    if not isinstance(data, pv.PolyData):
        try:
            data = data.extract_surface(algorithm="dataset_surface")
        except TypeError:  # pyvista before the algorithm keyword
            data = data.extract_surface()
    pts = np.asarray(data.points, dtype=np.float64) * item.scale
    if item.up_axis == "z":
        pts = np.stack([pts[:, 0], pts[:, 2], -pts[:, 1]], axis=1)
    pts = _yaw_rotate(pts, item.yaw_deg) + np.asarray(item.position)
    out = data.copy()
    out.points = pts
    return out


def image_plane(item: ImageItem):
    """``(pyvista.PolyData quad with texture coordinates, pyvista.Texture)`` of an image on the ground."""
    # pyvista (VTK): 0.3 s that `sketchanim export` and `verify` do not need
    import pyvista as pv

    c = item.corners()
    quad = pv.PolyData(c, faces=np.array([4, 0, 1, 2, 3]))
    # VTK textures start at the bottom-left of the image; pixel row 0 is the top.
    quad.active_texture_coordinates = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    try:
        tex = pv.read_texture(str(item.path))
    except Exception as exc:
        raise SceneError(f"{item.path}: cannot be read as an image ({exc})") from None
    return quad, tex


def _check_blocks(placements, n_blocks: int) -> None:
    bad = [p.block for p in placements if p.block >= n_blocks]
    if bad:
        raise SceneError(f"placement of block {bad[0]}: the timeline has {n_blocks} blocks")


def _scaled_placements(placements, ratio: float):
    return tuple(Placement(p.block, (p.position[0] / ratio, p.position[1] / ratio), p.facing_deg)
                 for p in placements)


def _first_skeleton(timeline, motions):
    b = timeline.blocks[timeline.order()[0]]
    if callable(motions) and not isinstance(motions, Mapping):
        return motions(b).skeleton
    return motions[b.key].skeleton


def _composed_in_context(timeline, motions, cal: Calibration | None, placements, *, foot_lock: bool = True,
                         cache: dict | None = None) -> Composed:
    """Compose with ``placements`` (at ``position / root_scale``) and then calibrate."""
    _check_blocks(placements, len(timeline.blocks))
    ratio = 1.0
    if cal is not None:
        try:
            ratio = root_scale(_first_skeleton(timeline, motions), cal)
        except CalibrationError as exc:
            raise SceneError(f"settings.calibration: {exc}") from None
    c = compose(timeline, motions, foot_lock=foot_lock, cache=cache,
                placements=_scaled_placements(placements, ratio) if ratio != 1.0 else placements)
    if cal is not None:
        try:
            motion = calibrate(c.motion, cal)
        except CalibrationError as exc:
            raise SceneError(f"settings.calibration: {exc}") from None
        stated = {p.block: p for p in placements}
        reports = tuple(replace(r.scaled(ratio), stated_position=tuple(stated[r.block].position))
                        for r in c.placements)
        c = replace(c, motion=motion, placements=reports)
    return c


def place(composed: Composed, scene: Scene) -> Composed:
    """``composed`` composed again with ``scene``'s placements (every placed block where its
    placement says; see the module docstring); unchanged without placements.

    Raises
    ------
    SceneError
        A placement of a block the timeline does not have, or a composition that does not
        keep what it was composed from (``composed.motions``).
    RetrievedOnlyError
        A retrieved-only timeline and a placement that needs synthesised frames.
    """
    if not scene.placements:
        return composed
    _check_blocks(scene.placements, len(composed.timeline.blocks))
    if composed.motions is None:
        raise SceneError("placement: the composition does not keep its motions; compose it with "
                         "sketchanim.core.compose.compose")
    return compose(composed.timeline, composed.motions, foot_lock=composed.foot_lock, cache=composed.cache,
                   placements=scene.placements)


def placement_residuals(composed: Composed, scene: Scene) -> list[dict]:
    """Per placement of ``scene``: what was stated, what the composition achieved and how.

    Keys: ``block``, ``frame`` (the block's first composed frame), ``stated_position``
    ``[x, z]``, ``stated_facing_deg``; ``achieved_position``, ``achieved_facing_deg`` (the
    block's first frame as placed) with ``distance_m`` / ``facing_error_deg`` (achieved minus
    stated: 0 up to rounding when the placement was applied); ``composed_position``,
    ``composed_facing_deg``, ``frame_kind`` (the composed animation at ``frame``: the same
    as achieved unless that frame is a blend) with ``composed_distance_m`` /
    ``composed_facing_error_deg``; ``applied`` (False when ``composed`` was made without this
    placement, then ``achieved`` is the composed frame); ``join``, ``anchor``,
    ``pivot_position``, ``pivot_facing_deg``, ``offset_m``, ``offset_deg``, ``absorbed_by``,
    ``jumps``, ``needs_synthesis`` and ``description`` from
    :class:`sketchanim.core.compose.PlacementReport`.
    """
    out = []
    m = composed.motion
    lay = composed.layout
    reports = {r.block: r for r in composed.placements}
    for p in scene.placements:
        if p.block >= len(lay.first):
            raise SceneError(f"placement of block {p.block}: the timeline has {len(lay.first)} blocks")
        f0 = lay.first[p.block]
        root = m.root_positions[f0]
        heading = math.degrees(float(quat.yaw(m.rotations[f0, 0])))
        r = reports.get(p.block)
        applied = r is not None and math.isclose(r.stated_facing_deg, p.facing_deg, abs_tol=1e-9) and all(
            math.isclose(a, b, abs_tol=1e-9) for a, b in zip(r.stated_position, p.position))
        ach = (tuple(r.achieved_position), r.achieved_facing_deg) if applied else ((float(root[0]), float(root[2])), heading)

        def err(pos, face):
            return (math.hypot(pos[0] - p.position[0], pos[1] - p.position[1]),
                    (face - p.facing_deg + 180.0) % 360.0 - 180.0)

        d_ach, f_ach = err(*ach)
        d_c, f_c = err((float(root[0]), float(root[2])), heading)
        e = {"block": p.block, "frame": int(f0), "stated_position": list(p.position),
             "stated_facing_deg": p.facing_deg, "achieved_position": list(ach[0]), "achieved_facing_deg": ach[1],
             "distance_m": d_ach, "facing_error_deg": f_ach,
             "composed_position": [float(root[0]), float(root[2])], "composed_facing_deg": heading,
             "composed_distance_m": d_c, "composed_facing_error_deg": f_c,
             "frame_kind": KINDS[int(composed.provenance.kind[f0])], "applied": bool(applied)}
        if applied:
            e.update({"join": r.join, "anchor": r.anchor,
                      "pivot_position": None if r.pivot_position is None else list(r.pivot_position),
                      "pivot_facing_deg": r.pivot_facing_deg, "offset_m": r.offset_m, "offset_deg": r.offset_deg,
                      "absorbed_by": None if r.absorbed_by is None else list(r.absorbed_by), "jumps": r.jumps,
                      "needs_synthesis": r.needs_synthesis, "description": r.describe()})
        else:
            e.update({"join": None, "anchor": False, "pivot_position": None, "pivot_facing_deg": None,
                      "offset_m": None, "offset_deg": None, "absorbed_by": None, "jumps": False,
                      "needs_synthesis": False,
                      "description": f"block {p.block}: the placement was not applied to this composition"})
        out.append(e)
    return out


def placements_of(settings: Mapping[str, Any] | None) -> tuple[Placement, ...]:
    """The placements in a project's ``settings["scene"]`` (empty when none)."""
    sd = dict(settings or {}).get("scene") or {}
    if not isinstance(sd, Mapping):
        raise SceneError(f"settings.scene must be an object, got {type(sd).__name__}")
    placements = sd.get("placements") or []
    if not isinstance(placements, list):
        raise SceneError(f"settings.scene.placements must be a list, got {type(placements).__name__}")
    try:
        return tuple(Placement(p["block"], p["position"], p.get("facing_deg", 0.0)) for p in placements)
    except (KeyError, TypeError, AttributeError, ValueError, OverflowError) as exc:
        if isinstance(exc, SceneError):
            raise
        raise SceneError(f"settings.scene.placements: malformed entry ({exc!r})") from None


def apply_context(composed: Composed, settings: Mapping[str, Any] | None, base_dir=None) -> Composed:
    """What a project's settings change in its composed animation: its placements
    (``settings["scene"]``: composed again with them) and its calibration
    (``settings["calibration"]``); see the module docstring."""
    settings = dict(settings or {})
    cal = calibration_of(settings)
    placements = placements_of(settings)
    if not placements:
        if cal is None:
            return composed
        try:
            return replace(composed, motion=calibrate(composed.motion, cal))
        except CalibrationError as exc:
            raise SceneError(f"settings.calibration: {exc}") from None
    _check_blocks(placements, len(composed.timeline.blocks))
    if composed.motions is None:
        raise SceneError("placement: the composition does not keep its motions; compose it with "
                         "sketchanim.core.compose.compose")
    return _composed_in_context(composed.timeline, composed.motions, cal, placements, foot_lock=composed.foot_lock,
                                cache=composed.cache)


def compose_in_context(timeline, motions, settings: Mapping[str, Any] | None, *, foot_lock: bool = True,
                       cache: dict | None = None) -> Composed:
    """``compose(timeline, motions)`` with a project's placements and calibration (one
    composition; equal to ``apply_context(compose(timeline, motions), settings)``).

    Raises
    ------
    SceneError
        Bad settings (a placement of a missing block, an impossible calibration).
    TimelineError
        As :func:`sketchanim.core.compose.compose` (``RetrievedOnlyError`` included).
    """
    settings = dict(settings or {})
    return _composed_in_context(timeline, motions, calibration_of(settings), placements_of(settings),
                                foot_lock=foot_lock, cache=cache)


def apply_project_context(composed: Composed, project_path) -> Composed:
    """:func:`apply_context` with the settings of the project file ``project_path`` (what
    ``sketchanim export PROJECT.sketchanim`` applies); a sequence file is returned unchanged."""
    p = Path(project_path)
    if p.suffix.lower() != PROJECT_SUFFIX:
        return composed
    return apply_context(composed, load_project(p).settings, p.resolve().parent)
