"""The other characters of a scene in the animation panel, at the playhead's scene time.

:class:`AnimationCast` is the part of :class:`~sketchanim.app.animation.AnimationPanel` that
draws every character besides the one being edited (a mixin: it uses the panel's scene, shown
frame and camera). :meth:`AnimationCast.set_others` gives them as ``(name, colour, positions,
start_s, fps)`` (optionally a sixth item: the character's sketched joints, canonical name ->
canvas pixels); each is a stick figure in its colour, slightly dimmed and thinner, posed at the
scene time of the panel's shown frame (:meth:`AnimationCast.scene_time`: the selected
character's timeline start plus ``frame / fps``), linearly between its own composed frames as
:meth:`sketchanim.core.cast.ComposedCast.positions_at` samples them, and hidden where that time
is outside its composed frames (not in the scene). The selected character is drawn in its own
colour (:meth:`AnimationCast.set_selected_character`), full strength and thicker.

While others are shown the following camera keeps every figure in view
(:func:`sketchanim.app.views3d.cast_view`); over the sketch's photo (the Sketch view's
:class:`~sketchanim.app.animation_sketch_view.PhotoView`) they are drawn through the same camera,
each fitted to its own sketched figure (:meth:`AnimationCast.fit_others`,
:func:`fit_ground_offset`: the ground move, and a turn about +Y when it helps, that puts its
pose at the shown scene time on its sketched joints, the camera's direction and scale kept) and
drawn at that place; the info line gives each one's RMS before -> after. While the selected character has nothing
composed (a character just added), the others are shown alone at :attr:`AnimationCast.cast_time`
(:meth:`AnimationCast.set_scene_time`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from sketchanim.app.views3d import (
    BACKGROUND,
    FIGURE_COLOUR,
    StickFigure,
    _limb_swaps,
    cast_view,
    hex_rgb,
    projection_rms,
)
from sketchanim.core.skeleton import CANONICAL_INDEX

__all__ = [
    "OTHER_DIM",
    "OTHER_WIDTHS",
    "SELECTED_WIDTHS",
    "AnimationCast",
    "GroundFit",
    "dimmed",
    "fit_ground_offset",
    "ground_move",
    "pose_at",
]

OTHER_DIM = 0.3  # others' colours move this far toward the background: the selected one stands out
OTHER_WIDTHS = (4.0, 8.0)  # bone line width, joint dot size (pixels) of the others
SELECTED_WIDTHS = (7.0, 12.0)  # of the selected character while others are shown


def dimmed(colour: str) -> tuple[float, float, float]:
    """The RGB (0..1) a non-selected character ``colour`` (``"#rrggbb"``) is drawn in."""
    c = np.asarray(hex_rgb(colour))
    return tuple(float(v) for v in c + OTHER_DIM * (np.asarray(BACKGROUND) - c))


@dataclass(frozen=True)
class GroundFit:
    """A character's ground move that puts its pose on its own sketched figure through another
    character's camera (:func:`fit_ground_offset`).

    Attributes
    ----------
    dx, dz : float
        The move along world +X and +Z, metres.
    rms_before, rms_after : float
        RMS distance (canvas pixels) between the sketched and the projected joints, unmoved
        and moved.
    turn_deg : float
        The turn about +Y (degrees, about ``pivot``) applied before the move; 0 when a turn did
        not help.
    n_joints : int
        Sketched joints fitted.
    pivot : (float, float)
        World ``(x, z)`` the turn is about.
    depth_seen : bool
        False when the camera is (nearly) level: a move along the view does not show in the
        image, so only the move across it is fitted (the other part is 0).
    """

    dx: float
    dz: float
    rms_before: float
    rms_after: float
    turn_deg: float = 0.0
    n_joints: int = 0
    pivot: tuple[float, float] = (0.0, 0.0)
    depth_seen: bool = True

    def apply(self, points: np.ndarray) -> np.ndarray:
        """World points ``[..., 3]`` turned and moved by this fit."""
        return ground_move(points, self.dx, self.dz, self.turn_deg, self.pivot)


def ground_move(points: np.ndarray, dx: float, dz: float, turn_deg: float = 0.0, pivot=(0.0, 0.0)) -> np.ndarray:
    """World points ``[..., 3]`` turned by ``turn_deg`` about +Y through ``pivot`` ``(x, z)``
    (a heading ``h`` becomes ``h + turn_deg``) and moved by ``(dx, dz)`` metres."""
    p = np.array(points, np.float64, copy=True)
    if turn_deg:
        a = np.radians(turn_deg)
        c, s = np.cos(a), np.sin(a)
        x, z = p[..., 0] - pivot[0], p[..., 2] - pivot[1]
        p[..., 0], p[..., 2] = c * x + s * z + pivot[0], -s * x + c * z + pivot[1]
    p[..., 0] += dx
    p[..., 2] += dz
    return p


_LEVEL = float(np.sin(np.radians(2.0)))  # below 2 deg of elevation a move along the view is not seen


def _fit_move(projection, positions: np.ndarray, joints) -> tuple[float, float, float, bool]:
    """``(dx, dz, rms, depth_seen)`` of the least-squares ground move (limb labels as fit best)."""
    pr = projection
    r, u = np.asarray(pr.right), np.asarray(pr.up)
    # a ground move (dx, dz) moves every projected joint by M @ (dx, dz) (orthographic camera)
    m = pr.scale * np.array([[r[0], r[2]], [-u[0], -u[2]]])
    names = [n for n in joints if n in CANONICAL_INDEX]
    xy = np.array([joints[n] for n in names], np.float64)
    depth_seen = bool(np.linalg.svd(m, compute_uv=False)[-1] >= _LEVEL * pr.scale)
    best = None
    for *_, swap in _limb_swaps():
        idx = np.array([CANONICAL_INDEX[swap.get(n, n)] for n in names])
        res = xy - pr.project(positions[idx])
        a = np.tile(m, (len(names), 1))
        (dx, dz), *_ = np.linalg.lstsq(a, res.reshape(-1), rcond=None if depth_seen else 2 * _LEVEL)
        rms = float(np.sqrt(np.mean(np.sum((res - m @ np.array([dx, dz])) ** 2, axis=1))))
        if best is None or rms < best[2]:
            best = (float(dx), float(dz), rms, depth_seen)
    return best


def fit_ground_offset(projection, positions: np.ndarray, joints, *, max_turn_deg: float = 0.0,
                      pivot=None) -> GroundFit:
    """The ground move (and, with ``max_turn_deg`` above 0, a turn about +Y) of a character whose
    pose ``positions [18, 3]`` (world, metres) best meets its own sketched ``joints``
    (canonical name -> canvas ``(x, y)``) through ``projection`` (a
    :class:`~sketchanim.app.views3d.SketchProjection` fitted to another character: its
    direction and scale are the photo's camera and are kept).

    The camera is orthographic, so the move is linear least squares over the sketched joints
    (each projected joint moves by a fixed 2x2 map of ``(dx, dz)``), for every assignment of the
    sketch's left / right limb labels (the best kept, as :func:`~sketchanim.app.views3d.projection_rms`).
    A turn is searched over whole degrees within ``+-max_turn_deg`` about ``pivot`` (world
    ``(x, z)``; default the pelvis), then refined to 0.1 deg, the move fitted at each; it is kept
    only when it lowers the RMS by more than 1 px and 10 %.

    Raises
    ------
    ValueError
        Fewer than three sketched joints.
    """
    pos = np.asarray(positions, np.float64).reshape(18, 3)
    n = sum(1 for k in joints if k in CANONICAL_INDEX)
    if n < 3:
        raise ValueError(f"the sketch has {n} joints; at least 3 are needed to fit it")
    before, _ = projection_rms(projection, pos, joints)
    pel = pos[CANONICAL_INDEX["pelvis"]]
    c = (float(pel[0]), float(pel[2])) if pivot is None else (float(pivot[0]), float(pivot[1]))
    dx, dz, rms, seen = _fit_move(projection, pos, joints)
    turn = 0.0
    if max_turn_deg > 0:
        def at(a):
            return _fit_move(projection, ground_move(pos, 0.0, 0.0, a, c), joints)

        grid = np.arange(-np.floor(max_turn_deg), np.floor(max_turn_deg) + 0.5, 1.0)
        a0 = float(min(grid, key=lambda a: at(a)[2]))
        a1 = float(min(np.arange(a0 - 1.0, a0 + 1.05, 0.1), key=lambda a: at(a)[2]))
        got = at(a1)
        if got[2] < rms - 1.0 and got[2] < 0.9 * rms:
            turn, (dx, dz, rms, seen) = a1, got
    return GroundFit(dx, dz, before, rms, turn, n, c, seen)


def pose_at(positions: np.ndarray, start_s: float, fps: float, t: float) -> np.ndarray | None:
    """Joints ``[18, 3]`` of a character composed as ``positions [F, 18, 3]`` from scene time
    ``start_s`` at ``fps``, at scene time ``t``: linear between its two frames around ``t``
    (as :meth:`sketchanim.core.cast.ComposedCast.positions_at`); None outside its frames."""
    n = len(positions)
    if n == 0 or fps <= 0:
        return None
    f = (float(t) - float(start_s)) * float(fps)
    if not -1e-6 <= f <= n - 1 + 1e-6:
        return None
    f = min(max(f, 0.0), n - 1)
    lo = int(np.floor(f))
    hi = min(lo + 1, n - 1)
    w = f - lo
    return np.asarray(positions[lo], np.float64) * (1.0 - w) + np.asarray(positions[hi], np.float64) * w


class AnimationCast:
    """The other characters' methods of :class:`~sketchanim.app.animation.AnimationPanel`."""

    def _init_cast(self) -> None:
        self.others: list[tuple] = []
        self.other_figures: list[StickFigure] = []
        self.others_shown: list[str] = []  # names of the others drawn in the last frame
        self.selected_name: str | None = None
        self.selected_colour: str | None = None
        self.cast_time: float | None = None  # scene time shown while the selected character has no frames

    def set_others(self, others: Sequence[tuple]) -> None:
        """The other characters: ``(name, colour "#rrggbb", positions [F, 18, 3] metres, start_s,
        fps[, joints])``; ``joints`` (optional): the character's sketched joints, canonical name
        -> canvas ``(x, y)``, for the Sketch view's fit report. An empty list: one character."""
        out = []
        for o in others:
            name, colour, pos, start, fps = o[:5]
            joints = o[5] if len(o) > 5 else None
            out.append((str(name), str(colour), np.asarray(pos, np.float64).reshape(-1, 18, 3), float(start),
                        float(fps), dict(joints) if joints else None))
        self.others = out
        pl = self.scene.plotter
        pl.subplot(0, 0)
        while len(self.other_figures) < len(out):
            self.other_figures.append(StickFigure(pl, line_width=OTHER_WIDTHS[0], point_size=OTHER_WIDTHS[1]))
        for k, fig in enumerate(self.other_figures):
            if k < len(out):
                fig.set_colour(dimmed(out[k][1]))
            fig.set_visible(False)
        w = SELECTED_WIDTHS if out else (6.0, 11.0)  # the panel's own figure widths (TileScene arguments)
        self.scene.figures[0].set_widths(*w)
        self.draw()

    def set_scene_time(self, t: float) -> None:
        """Show the scene at time ``t`` (seconds): the composed frame there when the selected
        character has one (clipped to its frames), else the others alone at ``t``."""
        self.cast_time = float(t)
        if self.n_frames:
            self.seek(int(round((float(t) - self.scene_time(0)) * self.fps)))
        else:
            self.draw()

    def _draw_others_only(self) -> None:
        """The others at :attr:`cast_time` (default: the earliest start) while the selected
        character has nothing composed; the view is cleared when none is in the scene then."""
        t = self.cast_time if self.cast_time is not None else min(o[3] for o in self.others)
        pts = self._pose_others(t)
        if not len(pts):
            self.view.clear()
            return
        self.scene.set_tile_visible(0, True)
        self.scene.figures[0].set_visible(False)
        self.scene.set_backdrop(0, None)
        floor = float(np.nanmin(pts[:, 1]))
        cam = replace(self.camera, stature=self.stature)
        centre = np.nanmean(pts, axis=0)
        focal, eye, up, scale = cast_view(cam, centre, pts, self.scene.tile_w / max(self.scene.tile_h, 1))
        self.scene.set_view_camera(0, focal, eye, up, scale)
        self.scene.grounds[0].follow(focal[0], focal[2], floor)
        self.last_image = self.scene.render()
        self.n_renders += 1
        self.view.set_image(self.last_image)
        self.rendered.emit()

    def set_selected_character(self, name: str | None, colour: str | None) -> None:
        """Name and colour (``"#rrggbb"``) of the character the panel composes; None: the
        single-character figure colour."""
        self.selected_name = name
        self.selected_colour = colour
        self.draw()

    def figure_colour(self) -> tuple[float, float, float]:
        """The colour the selected (edited) character is drawn in."""
        return hex_rgb(self.selected_colour) if self.selected_colour else FIGURE_COLOUR

    def scene_time(self, frame: int | None = None) -> float:
        """Scene time (seconds) of the panel's composed ``frame`` (default: the shown one)."""
        c = self.composed
        f = self.frame if frame is None else frame
        if c is None or not self.fps:
            return 0.0
        return float(c.layout.t0) + f / self.fps

    def others_at(self, t: float) -> list[tuple[int, np.ndarray]]:
        """``(index, joints [18, 3])`` of every other character in the scene at time ``t``."""
        out = []
        for k, (_n, _c, pos, start, fps, _j) in enumerate(self.others):
            p = pose_at(pos, start, fps, t)
            if p is not None:
                out.append((k, p))
        return out

    def _pose_others(self, t: float | None = None) -> np.ndarray:
        """Pose the others' figures at scene time ``t`` (default: the shown frame's); the joints
        ``[N, 3]`` of those in the scene."""
        if not self.others:
            self.others_shown = []
            return np.zeros((0, 3))
        at = self.others_at(self.scene_time() if t is None else t)
        shown = {k for k, _ in at}
        for k, fig in enumerate(self.other_figures):
            fig.set_visible(k in shown)
        fits = getattr(getattr(self, "photo_view", None), "fits", None) or {}
        if fits:  # over the photo: each at the place its own sketched figure puts it
            at = [(k, fits[self.others[k][0]].apply(p) if self.others[k][0] in fits else p) for k, p in at]
        for k, p in at:
            self.other_figures[k].set_positions(p)
        self.others_shown = [self.others[k][0] for k, _ in at]
        return np.concatenate([p for _, p in at]) if at else np.zeros((0, 3))

    def others_fit_note(self, frame: int) -> str:
        """The Sketch view's report of every other character's distance to its own sketched
        figure at ``frame`` (through :attr:`photo_view`'s camera); empty when none has joints."""
        pv_ = self.photo_view
        if pv_ is None:
            return ""
        parts = []
        for _k, p in self.others_at(self.scene_time(frame)):
            name, _c, _pos, _s, _f, joints = self.others[_k]
            if not joints:
                continue
            rms, n = projection_rms(pv_.projection, p, joints)
            parts.append(f"{name} fits its {n} sketched joints to {rms:.1f} px RMS")
        missing = [o[0] for o in self.others if o[5] and o[0] not in {self.others[k][0] for k, _ in
                                                                      self.others_at(self.scene_time(frame))}]
        parts += [f"{n} is not in the scene at this time" for n in missing]
        return ("; " + "; ".join(parts)) if parts else ""

    def fit_others(self, frame: int, max_turn_deg: float = 30.0) -> str:
        """Fit every other character to its own sketched figure through :attr:`photo_view`'s
        camera at the scene time of ``frame`` (:func:`fit_ground_offset`: a ground move, and a
        turn when it helps) and keep the fits in ``photo_view.fits`` (name ->
        :class:`GroundFit`; the figures are drawn there while the view lasts). The info line's
        part for them: each one's RMS before -> after and its move; empty without others."""
        pv_ = self.photo_view
        if pv_ is None or not self.others:
            return ""
        pv_.fits = {}
        t = self.scene_time(frame)
        here = dict(self.others_at(t))
        parts = []
        for k, (name, _c, _pos, _s, _f, joints) in enumerate(self.others):
            if k not in here:
                parts.append(f"{name} is not in the scene at this time")
                continue
            if not joints:
                parts.append(f"{name} has no sketched figure: drawn where it is composed")
                continue
            try:
                fit = fit_ground_offset(pv_.projection, here[k], joints, max_turn_deg=max_turn_deg)
            except ValueError as exc:
                parts.append(f"{name}: {exc}; drawn where it is composed")
                continue
            pv_.fits[name] = fit
            turn = f", turned {fit.turn_deg:+.1f} deg" if fit.turn_deg else ""
            level = "" if fit.depth_seen else " (a level camera does not see a move along the view)"
            parts.append(f"{name} drawn where its sketch puts it: {fit.n_joints} sketched joints, "
                         f"{fit.rms_before:.1f} -> {fit.rms_after:.1f} px RMS, moved {fit.dx:+.2f} m X "
                         f"{fit.dz:+.2f} m Z{turn}{level}")
        return ("; " + "; ".join(parts)) if parts else ""
