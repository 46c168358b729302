"""The results grid: animated 3D previews of the top matches.

The tiles themselves (time bar, curve trajectories, playback state) are in
:mod:`sketchanim.app.result_tiles`, the large view of the selected result in
:mod:`sketchanim.app.pose_panel`; both are importable from here too.

Previews
--------
Every result plays its clip around the matched frame (``window_s`` seconds either side, and
every key pose's matched frame for a multi-pose query) at the source frame rate (or a quarter
of it in slow motion), seen from the camera the matcher estimated, with the matched pose drawn
as a translucent ghost and the figure turning orange while it passes a matched frame. A small
timeline under each preview shows the whole clip, the window, the matched frames (the anchor
orange, later key poses purple) and the playhead. When the query had motion or rotation
curves (``ResultsModel.query``), each curve's joint trajectory is drawn over the image.

All previews are viewports of ONE off-screen render window (:class:`~sketchanim.app.views3d.TileScene`):
a tick of the preview timer updates the figures' points in place, renders once, reads the
image back once and cuts it into the tiles' pixmaps. Only the previews inside the scroll area's
viewport are drawn (the render's cost grows with the tiles drawn: 16 ms for 12, 7 ms for 3 on
the 2-core machine); scrolling brings the others in at the next tick.
:attr:`ResultsPanel.measured_fps` is the frame rate actually achieved (renders per second over
the last second).

While a query runs the window holds the animation (:meth:`ResultsPanel.hold`): the previews
are about to be replaced, and their renders would take CPU (and the answer's delivery to the
UI thread would wait for the render in progress) from the query the person is waiting for.

Mouse on a preview: click selects, double-click chooses (adds to the sequence), drag orbits,
wheel zooms (the orbit and zoom belong to that result until new results arrive).

Distinct answers: the tiles follow :attr:`ResultsModel.rows`, the model's grid of distinct
answers (the panel gives the model the library's body-frame positions to group with):
near-identical results are one tile badged "×3, expand" (a click on the badge or the tile's
context action shows the members after it, badged "like #1"; again hides them), and the top
result's depth-flipped alternative, when the library holds it, is in the first row (its tile
says so; when the library does not hold it, the first tile's tooltip says so, not the status
line: that holds for most queries).

Forensic scene
--------------
:meth:`ResultsPanel.set_context` and :meth:`PosePanel.set_context` draw the project's scene
(:class:`~sketchanim.storage.scene.Scene`: floor plans / photos on the ground, meshes) in the
previews and the pose view. A result is not placed in the scene yet (only sequence blocks are,
by the animation's placements), so the scene is shown relative to the ground under the figure:
its origin is put at the matched frame's pelvis ``(x, z)`` on the clip's floor height, a pure
translation (no turn), fixed while the window plays: "this pose, standing at the scene's origin"
in the clip's own heading. Where a chosen block really stands is the animation view's business
(its placements, :func:`~sketchanim.storage.scene.apply_context`).
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from PyQt6.QtCore import QSize, Qt, QTimer, pyqtSignal
from PyQt6.QtWidgets import QGridLayout, QLabel, QScrollArea, QVBoxLayout, QWidget

from sketchanim.app.models.results_model import ResultsModel, score_caption
from sketchanim.app.pose_panel import DEFAULT_WINDOW_S, MAX_VIEW_PX, PosePanel
from sketchanim.app.result_tiles import (
    HIGHLIGHT_S,
    TILE_SIZE,
    ClipTimeline,
    CurveTrack,
    Preview,
    ResultTile,
    TrackLabel,
    curve_tracks,
    pose_frames,
    scene_origin,
)
from sketchanim.app.views3d import (
    FIGURE_COLOUR,
    MATCH_COLOUR,
    TileScene,
    camera_target,
    floor_height,
    project_to_view,
)

__all__ = [
    "DEFAULT_WINDOW_S", "GRID_COLS", "HIGHLIGHT_S", "MAX_VIEW_PX", "N_PREVIEWS", "TILE_SIZE", "ClipTimeline",
    "CurveTrack", "PosePanel", "Preview", "ResultTile", "ResultsPanel", "TrackLabel", "curve_tracks",
    "pose_frames", "scene_origin",
]

N_PREVIEWS = 12
GRID_COLS = 3
PREVIEW_INTERVAL_MS = 30
SLOW_MOTION = 0.25


class ResultsPanel(QWidget):
    """The scrolling grid of animated previews over a :class:`ResultsModel`.

    Signals
    -------
    chosen(object)
        A :class:`MatchResult` the user chose (double-click on a preview).
    rendered()
        After every preview frame (tests wait on it).
    """

    chosen = pyqtSignal(object)
    rendered = pyqtSignal()

    def __init__(self, model: ResultsModel, library, parent: QWidget | None = None, *,
                 n_previews: int = N_PREVIEWS, cols: int = GRID_COLS) -> None:
        super().__init__(parent)
        self.model = model
        self.library = library
        self.window_s = DEFAULT_WINDOW_S
        self.speed = 1.0
        self.playing = True
        self.n_previews = int(n_previews)
        rows = -(-self.n_previews // 4)
        self.scene = TileScene(rows, 4, TILE_SIZE, ghost=True)
        self._previews: list[Preview | None] = [None] * self.n_previews
        self._t0 = time.monotonic()
        self._paused_t = 0.0
        self._dirty = True
        self._render_times: deque[float] = deque(maxlen=240)
        self.render_ms: deque[float] = deque(maxlen=240)
        self.last_image: np.ndarray | None = None
        self.n_renders = 0
        self.held = False
        self._drawn: set[int] = set()  # tiles drawn by the last render
        self._floors: dict[int, float] = {}
        self._in_scene = [False] * self.n_previews  # tiles whose actors are visible in the scene

        self.status = QLabel("Draw a stick figure: results appear after every stroke.", self)
        self.status.setWordWrap(True)
        grid_host = QWidget(self)
        self.grid = QGridLayout(grid_host)
        self.grid.setContentsMargins(2, 2, 2, 2)
        self.grid.setSpacing(4)
        self.tiles: list[ResultTile] = []
        self._rows: tuple = ()  # the model's rows the tiles show (ResultsModel.rows)
        for i in range(self.n_previews):
            t = ResultTile(i, grid_host)
            t.image.clicked.connect(lambda i=i: self._select_tile(i))
            t.image.double_clicked.connect(lambda i=i: self._choose(i))
            t.group_toggled.connect(lambda i=i: self._toggle_group(i))
            t.image.orbit.connect(lambda a, e, i=i: self._orbit(i, a, e))
            t.image.zoom.connect(lambda f, i=i: self._zoom(i, f))
            t.setVisible(False)
            self.tiles.append(t)
            self.grid.addWidget(t, i // cols, i % cols)
        self.grid.setRowStretch(self.n_previews // cols + 1, 1)
        self.scroll = QScrollArea(self)
        self.scroll.setWidget(grid_host)
        self.scroll.setWidgetResizable(True)
        self.scroll.verticalScrollBar().valueChanged.connect(self._viewport_moved)
        self.scroll.horizontalScrollBar().valueChanged.connect(self._viewport_moved)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.status)
        lay.addWidget(self.scroll, 1)

        self.timer = QTimer(self)
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.setInterval(PREVIEW_INTERVAL_MS)
        self.timer.timeout.connect(self.tick)
        self.timer.start()
        model.results_changed.connect(self._on_results)
        model.rows_changed.connect(self._on_rows)
        model.selection_changed.connect(self._on_selection)
        self._group_with(library)
        for i in range(self.scene.n_tiles):
            self.scene.set_tile_visible(i, False)

    def _show_in_scene(self, i: int, on: bool) -> None:
        if self._in_scene[i] != on:
            self._in_scene[i] = on
            self.scene.set_tile_visible(i, on)

    def sizeHint(self) -> QSize:
        return QSize(GRID_COLS * (TILE_SIZE[0] + 12) + 30, 700)

    # -- model events ---------------------------------------------------------------------------

    def set_library(self, library) -> None:
        self.library = library
        self._floors.clear()
        self._group_with(library)

    def _group_with(self, library) -> None:
        # the model groups near-identical results by their body-frame poses (a library without
        # them, as a test's stand-in: results ungrouped)
        self.model.positions = getattr(library, "body_positions", None)

    def _floor(self, clip_id: int, world: np.ndarray) -> float:
        # a percentile over the whole clip (~0.2 ms, 12 a query): once per clip (a clip's frames
        # never change; another library clears this in set_library)
        f = self._floors.get(clip_id)
        if f is None:
            if len(self._floors) > 4096:
                self._floors.clear()
            f = self._floors[clip_id] = floor_height(world)
        return f

    def set_context(self, scene=None) -> None:
        """Draw ``scene`` (:class:`~sketchanim.storage.scene.Scene`, None or empty: nothing) in
        every preview, under each result's figure (see the module docstring)."""
        self.scene.set_context_scene(scene)
        for i, p in enumerate(self._previews):
            self._in_scene[i] = p is not None
            self.scene.set_tile_visible(i, p is not None)
            if p is not None:
                self.scene.place_context(i, p.origin)
        self._dirty = True
        self.tick(force=True)

    def _select_tile(self, i: int) -> None:
        if i < len(self._rows):
            self.model.select(self._rows[i].result)

    def _toggle_group(self, i: int) -> None:
        if i < len(self._rows):
            self.model.toggle_group(self._rows[i].group)

    def _on_rows(self) -> None:
        # a group expanded or collapsed: the same results in other tiles, playback goes on
        self._on_results(restart=False)

    def _on_results(self, restart: bool = True) -> None:
        self._rows = rows = self.model.rows[: self.n_previews]
        groups = self.model.groups
        query = self.model.query  # the curves' joints (None: results without their query)
        for i in range(self.n_previews):
            row = rows[i] if i < len(rows) else None
            r = self.model.results[row.result] if row is not None else None
            tile = self.tiles[i]
            if r is None:
                self._previews[i] = None
                tile.setVisible(False)
                self._show_in_scene(i, False)
                continue
            old = self._previews[i]
            world = self.library.clip_positions(r.clip_id)
            p = Preview(r, world, self.window_s, self._floor(r.clip_id, world), query)
            if not restart and old is not None and old.result is r:  # the same result: its orbit stays
                p.camera = old.camera
            self._previews[i] = p
            rep = groups[row.group][0] if row.member else None
            tile.set_group(row.count, self.model.is_expanded(row.group), None if rep is None else rep + 1)
            notes = [p.camera_note] if p.camera_note else []  # a below-floor camera is shown mirrored: say so
            if row.flipped:
                notes.append(f"the depth-flipped reading of #{groups[0][0] + 1}: the same drawing, depth reversed")
            tile.set_note("\n".join(notes) or None)
            src = r.source.replace("\\", "/").rsplit("/", 1)[-1]
            poses = f"  {len(p.frames)} poses" if len(p.frames) > 1 else ""
            tile.caption.setText(f"#{row.result + 1}  {score_caption(r)}{poses}\n{src}  frame {r.frame} ({r.time:.2f} s)")
            more = "".join(f"\npose {k + 1} at frame {f} ({f / r.fps:.2f} s)" for k, f in enumerate(p.frames)
                           if len(p.frames) > 1)
            curves = "".join(f"\n{t.role} curve of pose {t.pose + 1}: {t.joint}, frames {t.lo}..{t.hi - 1}"
                             for t in p.tracks)
            # what the grouping says (the top result's depth flip is not in the library) is
            # there for whoever asks, on the first tile's tooltip: it holds for most queries
            said = f"\nThe {self.model.note}." if i == 0 and self.model.note else ""
            why = self.model.reason(r)  # expected-hit order: why this result stands here
            said = (f"\n{why}" if why else "") + said
            tile.setToolTip(f"{r.source}\nframe {r.frame} of {r.n_frames} at {r.fps:g} fps, "
                            f"camera az {r.azimuth_deg:.0f} deg, el {r.elevation_deg:.0f} deg, swap {r.swap}"
                            + more + curves + said)
            tile.timeline.set_clip(r.n_frames, (p.lo, p.hi), p.frames[0], p.frames[1:])
            tile.image.set_tracks([])
            tile.setVisible(True)
            self._show_in_scene(i, True)
            self.scene.set_ghost(i, world[r.frame])
            self.scene.place_context(i, p.origin)
        n = len(self.model)
        if n:
            ms = f" in {self.model.elapsed_ms:.0f} ms" if self.model.elapsed_ms is not None else ""
            distinct = f" ({len(groups)} distinct poses)" if 0 < len(groups) < n else ""
            order = (" Ordered by agreement of the close matches, not by best fit: the drawing fits loosely "
                     "(each tile shows its own fit S; hover for why it stands there)."
                     if self.model.ranking == "expected_hits" else "")
            self.status.setText(f"{n} results{ms}{distinct}: double-click (or Enter) adds the selected one "
                                f"to the sequence.{order}")
        else:
            self.status.setText(self.model.message or "No results.")
        if restart:
            self._t0 = time.monotonic()
            self._paused_t = 0.0
        self._on_selection(self.model.selected)
        self._dirty = True
        self.tick(force=True)

    def _viewport_moved(self, *_) -> None:
        self._dirty = True
        if not self.playing or self.held:
            self.tick(force=True)

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        self._viewport_moved()

    def hold(self, on: bool) -> None:
        """Stop (True) or resume (False) the timer's renders; :meth:`tick` with ``force`` still
        renders (new results are drawn at once)."""
        self.held = bool(on)

    def on_screen(self) -> list[int]:
        """Previews with results inside the scroll area's viewport (all of them while the panel
        is not shown: nothing to clip against)."""
        active = [i for i, p in enumerate(self._previews) if p is not None]
        if not self.isVisible():
            return active
        vp = self.scroll.viewport()
        area = vp.rect()
        out = []
        for i in active:
            img = self.tiles[i].image
            if img.isVisible():
                top_left = img.mapTo(vp, img.rect().topLeft())
                if area.intersects(img.rect().translated(top_left)):
                    out.append(i)
        return out

    def _on_selection(self, row: int) -> None:
        # ``row`` indexes the model's results: the tile showing it (or its collapsed group)
        at = self.model.row_of(row) if row >= 0 else -1
        for i, t in enumerate(self.tiles):
            t.set_selected(i == at)
        if 0 <= at < len(self.tiles) and self.tiles[at].isVisible():
            self.scroll.ensureWidgetVisible(self.tiles[at])

    def _choose(self, i: int) -> None:
        if self._previews[i] is not None:
            self._select_tile(i)
            self.chosen.emit(self._previews[i].result)

    def _orbit(self, i: int, d_az: float, d_el: float) -> None:
        p = self._previews[i]
        if p is not None:
            self._select_tile(i)
            p.camera = p.camera.orbited(d_az, d_el)
            self._dirty = True
            if not self.playing:
                self.tick(force=True)

    def _zoom(self, i: int, factor: float) -> None:
        p = self._previews[i]
        if p is not None:
            p.camera = p.camera.zoomed(factor)
            self._dirty = True
            if not self.playing:
                self.tick(force=True)

    # -- playback -------------------------------------------------------------------------------

    def clock(self) -> float:
        """Playback time in seconds (scaled by the speed, frozen while stopped)."""
        if not self.playing:
            return self._paused_t
        return self._paused_t + (time.monotonic() - self._t0) * self.speed

    def set_playing(self, on: bool) -> None:
        if on == self.playing:
            return
        if on:
            self._t0 = time.monotonic()
        else:
            self._paused_t = self.clock()
        self.playing = on
        self._dirty = True

    def set_slow_motion(self, on: bool) -> None:
        t = self.clock()
        self._paused_t, self._t0 = t, time.monotonic()
        self.speed = SLOW_MOTION if on else 1.0

    @property
    def measured_fps(self) -> float:
        """Preview frames rendered per second over the last second (0 when idle)."""
        now = time.monotonic()
        recent = [t for t in self._render_times if now - t <= 1.0]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)

    def tick(self, force: bool = False, every_tile: bool = False) -> None:
        """Advance the previews on screen to the playback clock and render them (one render).

        ``force`` renders even when stopped, held or hidden; ``every_tile`` draws the previews
        scrolled out of view too.
        """
        active = [i for i, p in enumerate(self._previews) if p is not None]
        if not active or not force and (self.held or not (self.playing or self._dirty) or not self.isVisible()):
            return
        drawn = active if every_tile else self.on_screen()
        t = self.clock()
        keep = set(drawn)
        for i in active:
            self._show_in_scene(i, i in keep)
        for i in drawn:
            p = self._previews[i]
            f = p.frame_at(t)
            p.frame = f
            pos = p.world[f]
            self.scene.set_pose(i, pos, colour=MATCH_COLOUR if p.near_match(f) else FIGURE_COLOUR, floor=p.floor)
            self.scene.set_camera(i, p.camera, camera_target(pos, p.result.stature, p.floor))
            self.tiles[i].timeline.set_playhead(f)
            if p.tracks:  # the camera follows the figure: the trajectories move on the image
                ren = self.scene.renderer(i)
                self.tiles[i].image.set_tracks(p.track_pixels(lambda pts, ren=ren: project_to_view(ren, pts)))
        t0 = time.perf_counter()
        img = self.scene.render()
        self.render_ms.append((time.perf_counter() - t0) * 1e3)
        self._render_times.append(time.monotonic())
        self.last_image = img
        self.n_renders += 1
        self._drawn = keep
        for i in drawn:
            self.tiles[i].image.set_image(self.scene.tile_image(img, i))
        self._dirty = False
        self.rendered.emit()

    def tile_image(self, i: int) -> np.ndarray | None:
        """The last rendered image ``[h, w, 3]`` of preview ``i`` (None before any render); a
        preview the last render skipped (scrolled out of view) is rendered first."""
        if self.last_image is None:
            return None
        if self._previews[i] is not None and i not in self._drawn:
            self.tick(force=True, every_tile=True)
        return self.scene.tile_image(self.last_image, i)

    def close_scene(self) -> None:
        self.timer.stop()
        self.scene.close()
