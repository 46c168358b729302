"""One result's preview: the tile, its clip time bar, and the curves' joint trajectories.

A tile shows its clip playing around the matched frame (:class:`Preview` holds the playback
state), a time bar (:class:`ClipTimeline`) with the window taken, every key pose's matched
frame (the anchor in orange, the later poses in purple) and the playhead, and, when the query
had motion or rotation curves, the trajectory of each curve's joint over the frames the engine
scored the curve on (:func:`curve_tracks`): the joint as the result's left/right ``swap`` maps
it (``core.curves.matched_joint``), its world positions from the clip the tile animates,
projected through the tile's camera each frame (:class:`TrackLabel` paints them over the
rendered image, with a dot where the joint is at the frame shown).

A result whose matched camera is below the floor (negative elevation) would be seen from under
the ground: its tile is viewed from the mirrored elevation
(:func:`tile_elevation`) and says so (:attr:`Preview.camera_note`, :meth:`ResultTile.set_note`).

A tile can stand for a group of near-identical results (``core.distinct``): a badge over its
image says "×3, expand" (a click, or the tile's context action, asks for the group's members:
:attr:`ResultTile.group_toggled`), "×3, collapse" while they are shown; a member's tile says
whose group it is in (:meth:`ResultTile.set_group`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PyQt6.QtCore import QPointF, QRectF, Qt, pyqtSignal
from PyQt6.QtGui import QAction, QColor, QPainter, QPen, QPolygonF
from PyQt6.QtWidgets import QFrame, QLabel, QSizePolicy, QToolButton, QVBoxLayout, QWidget

from sketchanim.app.canvas import CURVE_COLOURS
from sketchanim.app.views3d import SceneLabel, ViewCamera, floor_height, heading
from sketchanim.core.curves import matched_joint
from sketchanim.core.curves import window as curve_window
from sketchanim.core.match import SWAP_NAMES
from sketchanim.core.skeleton import CANONICAL_INDEX

TILE_SIZE = (190, 190)
HIGHLIGHT_S = 0.06  # the figure is orange within this many seconds of the matched frame
ANCHOR_COLOUR = QColor(240, 115, 0)  # the first key pose's matched frame (and the only one)
POSE_COLOUR = QColor(150, 40, 190)  # the later key poses' matched frames


def pose_frames(result) -> tuple[int, ...]:
    """Every key pose's matched frame of a result, the anchor first (``(frame,)`` for one pose;
    a pose not found near its time, frame -1, is left out)."""
    hits = getattr(result, "poses", ()) or ()
    frames = tuple(int(p.frame) for p in hits if int(p.frame) >= 0)
    return frames if frames else (int(result.frame),)


class ClipTimeline(QWidget):
    """A thin bar: the whole clip, the window taken, the matched frame(s) and the playhead."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.n_frames = 1
        self.window = (0, 0)
        self.match = 0
        self.marks: tuple[int, ...] = ()
        self.playhead = 0
        self.setFixedHeight(12)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)

    def set_clip(self, n_frames: int, window: tuple[int, int], match: int, marks=()) -> None:
        """Show a clip of ``n_frames``: the inclusive ``window``, the (anchor) ``match`` frame and
        the other key poses' matched frames ``marks``."""
        self.n_frames, self.window, self.match = max(1, int(n_frames)), tuple(window), int(match)
        self.marks = tuple(int(f) for f in marks if int(f) != self.match)
        self.update()

    def set_playhead(self, frame: int) -> None:
        if frame != self.playhead:
            self.playhead = int(frame)
            self.update()

    def x_of(self, frame: float) -> float:
        """Widget x (pixels) of a frame."""
        return 2 + (self.width() - 4) * frame / max(self.n_frames - 1, 1)

    def paintEvent(self, event) -> None:
        qp = QPainter(self)
        w, h = self.width(), self.height()
        x = self.x_of
        qp.fillRect(QRectF(2, 3, w - 4, h - 6), QColor(200, 200, 195))
        a, b = self.window
        qp.fillRect(QRectF(x(a), 2, max(x(b) - x(a), 2), h - 4), QColor(120, 150, 215))
        qp.setPen(QPen(POSE_COLOUR, 3))
        for f in self.marks:
            qp.drawLine(int(x(f)), 0, int(x(f)), h)
        qp.setPen(QPen(ANCHOR_COLOUR, 3))
        qp.drawLine(int(x(self.match)), 0, int(x(self.match)), h)
        qp.setPen(QPen(QColor(20, 20, 20), 1))
        qp.drawLine(int(x(self.playhead)), 0, int(x(self.playhead)), h)
        qp.end()


@dataclass(frozen=True)
class CurveTrack:
    """One curve's joint over the frames its curve is scored on.

    Attributes
    ----------
    role : str
        ``"motion"`` or ``"rotation"``.
    joint : str
        The clip's joint (the sketched joint through the result's swap).
    pose : int
        Index of the key pose the curve was drawn with.
    lo, hi : int
        Frames ``[lo, hi)`` (``core.curves.window`` around that pose's matched frame).
    points : numpy.ndarray
        ``[hi - lo, 3]`` world positions of the joint, metres.
    """

    role: str
    joint: str
    pose: int
    lo: int
    hi: int
    points: np.ndarray


def curve_tracks(query, result, world: np.ndarray) -> list[CurveTrack]:
    """The joint trajectories of ``query``'s curves (a ``SketchQuery``; None: none) in
    ``result``'s clip ``world`` ``[F, 18, 3]``, one per motion/rotation curve."""
    if query is None:
        return []
    hits = getattr(result, "poses", ()) or ()
    swap = SWAP_NAMES.index(result.swap) if result.swap in SWAP_NAMES else 0
    out = []
    for k, kp in enumerate(query.poses):
        frame = int(hits[k].frame) if k < len(hits) else (int(result.frame) if k == 0 else -1)
        if frame < 0:  # this key pose was not found in the clip: nothing to follow
            continue
        lo, hi = curve_window(len(world), frame, result.fps)
        for role, curves in (("motion", kp.motion), ("rotation", kp.rotation)):
            for c in curves:
                joint = matched_joint(c.joint, swap)
                pts = np.asarray(world[lo:hi, CANONICAL_INDEX[joint]], np.float64)
                out.append(CurveTrack(role, joint, k, lo, hi, pts))
    return out


class TrackLabel(SceneLabel):
    """A :class:`SceneLabel` that paints curve trajectories over its image.

    :meth:`set_tracks` takes ``(colour, [N, 2] image pixels, index or None)`` per trajectory: a
    polyline, and a dot at the index (the joint at the frame shown).
    """

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.tracks: list[tuple[QColor, np.ndarray, int | None]] = []

    def set_tracks(self, tracks) -> None:
        self.tracks = list(tracks)
        self.update()

    def image_to_widget(self, xy: np.ndarray) -> np.ndarray:
        """Image pixels (what :meth:`set_image` was given) -> label pixels (the pixmap is
        centred and may be scaled down)."""
        if self._image_size is None or self._shown_size is None:
            return np.asarray(xy, np.float64)
        iw = self._image_size[0]
        sw, sh = self._shown_size
        cr = self.contentsRect()
        k = sw / max(iw, 1)
        ox = cr.x() + (cr.width() - sw) / 2.0
        oy = cr.y() + (cr.height() - sh) / 2.0
        return np.asarray(xy, np.float64) * k + [ox, oy]

    def paintEvent(self, event) -> None:
        super().paintEvent(event)
        if not self.tracks or self.pixmap() is None or self.pixmap().isNull():
            return
        qp = QPainter(self)
        qp.setRenderHint(QPainter.RenderHint.Antialiasing)
        for colour, xy, at in self.tracks:
            pts = self.image_to_widget(xy)
            if len(pts) >= 2:
                line = QPolygonF([QPointF(float(x), float(y)) for x, y in pts])
                qp.setBrush(Qt.BrushStyle.NoBrush)
                for c, w in ((QColor(255, 255, 255, 170), 4.5), (colour, 2.0)):  # a halo: seen over the figure
                    pen = QPen(c, w)
                    pen.setCapStyle(Qt.PenCapStyle.RoundCap)
                    pen.setJoinStyle(Qt.PenJoinStyle.RoundJoin)
                    qp.setPen(pen)
                    qp.drawPolyline(line)
            if at is not None and 0 <= at < len(pts):
                qp.setPen(QPen(QColor(255, 255, 255), 1.5))
                qp.setBrush(colour)
                qp.drawEllipse(QPointF(float(pts[at, 0]), float(pts[at, 1])), 4.0, 4.0)
        qp.end()


def group_badge(count: int, expanded: bool) -> str:
    """The badge of a tile standing for ``count`` near-identical results (``""`` for one)."""
    if count < 2:
        return ""
    return f"\u00d7{count}, {'collapse' if expanded else 'expand'}"


class ResultTile(QFrame):
    """One preview: the image (with curve trajectories), a caption (rank, score, source) and
    the clip timeline; for a group of near-identical results a badge over the image.

    Signals
    -------
    group_toggled()
        The badge was clicked, or the context action "Expand" / "Collapse" chosen.
    """

    group_toggled = pyqtSignal()

    def __init__(self, index: int, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.index = index
        self.image = TrackLabel(self)
        self.image.setSizePolicy(QSizePolicy.Policy.Fixed, QSizePolicy.Policy.Fixed)
        self.image.setFixedSize(*TILE_SIZE)
        # over the image's top-left corner: seen at once, and no height taken from the grid
        self.badge = QToolButton(self.image)
        self.badge.setCursor(Qt.CursorShape.PointingHandCursor)
        self.badge.setStyleSheet("QToolButton { background: #f07300; color: white; font-weight: bold; "
                                 "border-radius: 4px; padding: 1px 5px; }"
                                 "QToolButton:disabled { background: #8d6e63; color: white; }")
        self.badge.move(4, 4)
        self.badge.clicked.connect(self.group_toggled)
        self.badge.hide()
        self.group_action = QAction("Expand group", self)
        self.group_action.triggered.connect(self.group_toggled)
        self.group_action.setVisible(False)
        self.addAction(self.group_action)
        self.setContextMenuPolicy(Qt.ContextMenuPolicy.ActionsContextMenu)
        self.group_count = 1
        self.group_expanded = False
        self.caption = QLabel(self)
        self.caption.setWordWrap(False)
        self.caption.setMaximumHeight(2 * self.caption.fontMetrics().height() + 4)
        self.caption.setTextFormat(Qt.TextFormat.PlainText)
        self.caption.setFixedWidth(TILE_SIZE[0])
        # what the tile's view differs in from the match (a camera below the floor, mirrored)
        self.note = QLabel(self)
        self.note.setTextFormat(Qt.TextFormat.PlainText)
        self.note.setWordWrap(True)
        self.note.setFixedWidth(TILE_SIZE[0])
        self.note.setStyleSheet("QLabel { color: #b71c1c; font-size: 10px; }")
        self.note.hide()
        self.timeline = ClipTimeline(self)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(3, 3, 3, 3)
        lay.setSpacing(2)
        lay.addWidget(self.image)
        lay.addWidget(self.timeline)
        lay.addWidget(self.caption)
        lay.addWidget(self.note)
        self.setFrameShape(QFrame.Shape.Box)
        self.selected: bool | None = None
        self.set_selected(False)

    def set_group(self, count: int, expanded: bool = False, member_of: int | None = None) -> None:
        """Badge the tile: the representative of ``count`` near-identical results (its members
        shown when ``expanded``), or, with ``member_of`` (the representative's number in the
        ranking, from 1), a member of that group; ``count`` 1 and no ``member_of``: no badge."""
        self.group_count, self.group_expanded = int(count), bool(expanded)
        if member_of is not None:
            self.badge.setText(f"like #{member_of}")
            self.badge.setEnabled(False)
            self.badge.setToolTip(f"one of the {count} near-identical results of #{member_of}'s group")
            self.group_action.setVisible(False)
        elif count >= 2:
            self.badge.setText(group_badge(count, expanded))
            self.badge.setEnabled(True)
            self.badge.setToolTip(f"{count} near-identical poses: click to "
                                  + ("hide the others" if expanded else "show them all"))
            self.group_action.setText(f"Collapse group ({count})" if expanded else f"Expand group ({count})")
            self.group_action.setVisible(True)
        else:
            self.badge.setText("")
            self.group_action.setVisible(False)
        self.badge.setVisible(bool(self.badge.text()))
        self.badge.adjustSize()

    def set_note(self, text: str | None) -> None:
        """Show ``text`` under the caption (and as the image's tooltip); None hides it."""
        self.note.setText(text or "")
        self.note.setVisible(bool(text))
        self.image.setToolTip(text or "")

    def set_selected(self, on: bool) -> None:
        if on != self.selected:  # a style sheet costs ~0.5 ms to apply: only on a change
            self.selected = bool(on)
            self.setStyleSheet("ResultTile { border: 3px solid #f07300; }" if on
                               else "ResultTile { border: 3px solid transparent; }")


def tile_elevation(elevation_deg: float) -> tuple[float, str | None]:
    """The elevation (degrees) a tile views a result from, and a note when it is not the
    matched one: a camera below the floor (negative elevation) is mirrored above it (same
    azimuth), so that the figure is seen standing on the floor, not through it."""
    el = float(elevation_deg)
    if el < 0.0:
        return -el, f"matched camera {el:.1f}° is below the floor: shown from {-el:.1f}°"
    return el, None


def scene_origin(pose: np.ndarray, floor: float) -> np.ndarray:
    """Where a result's view puts the scene's origin: on the floor (height ``floor``, metres)
    under the pelvis of ``pose`` ``[18, 3]``; ``[3]`` metres (see ``app/results.py``)."""
    pel = np.asarray(pose, np.float64)[CANONICAL_INDEX["pelvis"]]
    return np.array([pel[0], float(floor), pel[2]])


class Preview:
    """Per-result playback state: the window played, the camera, the curve trajectories.

    ``camera_note`` is None, or one line when the tile's camera is not the matched one
    (:func:`tile_elevation`: a camera below the floor, mirrored)."""

    def __init__(self, result, world: np.ndarray, window_s: float, floor: float | None = None,
                 query=None) -> None:
        self.result = result
        self.world = world
        self.frames = pose_frames(result)
        lo, hi = result.window(window_s, window_s)
        # every matched pose plays (MatchResult.window spans them; a result without poses too)
        self.lo, self.hi = min(lo, *self.frames), max(hi, *self.frames)
        ref = world[result.frame]
        elevation, self.camera_note = tile_elevation(result.elevation_deg)
        self.camera = ViewCamera(result.azimuth_deg, elevation, heading(ref), 1.0, result.stature)
        self.highlight = max(1, int(round(HIGHLIGHT_S * result.fps)))
        self.frame = result.frame
        self.floor = floor_height(world) if floor is None else float(floor)
        self.origin = scene_origin(ref, self.floor)
        self.tracks = curve_tracks(query, result, world)

    def frame_at(self, t: float) -> int:
        n = self.hi - self.lo + 1
        # start at the matched frame so the first image shown is the match
        k = int(t * self.result.fps) + (self.result.frame - self.lo)
        return self.lo + k % n

    def near_match(self, frame: int) -> bool:
        """True within the highlight of any key pose's matched frame (the figure turns orange)."""
        return any(abs(frame - f) <= self.highlight for f in self.frames)

    def track_pixels(self, project) -> list[tuple[QColor, np.ndarray, int | None]]:
        """The trajectories as :meth:`TrackLabel.set_tracks` takes them; ``project`` maps world
        points ``[N, 3]`` to image pixels ``[N, 2]`` (the tile's camera as just set)."""
        out = []
        for tr in self.tracks:
            at = self.frame - tr.lo if tr.lo <= self.frame < tr.hi else None
            out.append((CURVE_COLOURS[tr.role], project(tr.points), at))
        return out
