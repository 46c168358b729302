"""The selected result's matched pose, large, with the window to take around it."""

from __future__ import annotations

import numpy as np
from PyQt6.QtCore import Qt, pyqtSignal
from PyQt6.QtWidgets import (
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from sketchanim.app.result_tiles import ClipTimeline, pose_frames, scene_origin
from sketchanim.app.views3d import (
    FIGURE_COLOUR,
    MATCH_COLOUR,
    SceneLabel,
    TileScene,
    ViewCamera,
    camera_target,
    floor_height,
    heading,
)
from sketchanim.app.models.results_model import score_caption
from sketchanim.storage.library import MatchResult

DEFAULT_WINDOW_S = 1.0
MAX_VIEW_PX = 720  # the large view renders at its label's size, up to this


class PosePanel(QWidget):
    """The selected result's matched pose, large, with the window to take around it.

    A frame slider scrubs the clip (the figure is orange at the matched frame); the two
    spin boxes set the seconds taken before and after the matched frame (default 1 s each).

    Signals
    -------
    add_requested(object, int, int)
        ``(MatchResult, from_frame, to_frame)``: the user asked to add this window.
    """

    add_requested = pyqtSignal(object, int, int)

    def __init__(self, library, parent: QWidget | None = None, size: tuple[int, int] = (360, 360)) -> None:
        super().__init__(parent)
        self.library = library
        self.result: MatchResult | None = None
        self.world: np.ndarray | None = None
        self.camera = ViewCamera()
        self.floor = 0.0
        self.scene = TileScene(1, 1, size)
        self.scene.set_tile_visible(0, False)
        self.view = SceneLabel(self)
        self.view.setMinimumSize(200, 200)
        self.view.orbit.connect(self._orbit)
        self.view.zoom.connect(self._zoom)
        self.view.resized.connect(self._resized)
        self.title = QLabel("No result selected", self)
        self.title.setWordWrap(True)
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        self.slider.setEnabled(False)
        self.slider.valueChanged.connect(lambda _: self.render())
        self.before = QDoubleSpinBox(self)
        self.after = QDoubleSpinBox(self)
        for sb in (self.before, self.after):
            sb.setRange(0.0, 30.0)
            sb.setSingleStep(0.25)
            sb.setDecimals(2)
            sb.setSuffix(" s")
            sb.setValue(DEFAULT_WINDOW_S)
            sb.valueChanged.connect(self._window_changed)
        self.timeline = ClipTimeline(self)
        self.add_button = QPushButton("Add to sequence", self)
        self.add_button.setEnabled(False)
        self.add_button.clicked.connect(self.request_add)
        self.window_label = QLabel(self)
        form = QFormLayout()
        form.addRow("Frame", self.slider)
        row = QHBoxLayout()
        row.addWidget(QLabel("before"))
        row.addWidget(self.before)
        row.addWidget(QLabel("after"))
        row.addWidget(self.after)
        form.addRow("Window", row)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.title)
        lay.addWidget(self.view, 1)
        lay.addWidget(self.timeline)
        lay.addLayout(form)
        lay.addWidget(self.window_label)
        lay.addWidget(self.add_button)
        self.last_image: np.ndarray | None = None

    def set_library(self, library) -> None:
        self.library = library
        self.show_result(None)

    def set_context(self, scene=None) -> None:
        """Draw ``scene`` (:class:`~sketchanim.storage.scene.Scene`, None or empty: nothing)
        around the figure, its origin on the floor under the matched pose (module docstring)."""
        self.scene.set_context_scene(scene)
        self.scene.set_tile_visible(0, self.result is not None)
        if self.result is not None:
            self.scene.place_context(0, scene_origin(self.world[self.result.frame], self.floor))
        self.render()

    def window(self) -> tuple[int, int]:
        """Inclusive frames ``(from, to)`` of the window around the matched frame."""
        if self.result is None:
            return (0, 0)
        return self.result.window(self.before.value(), self.after.value())

    def show_result(self, result: MatchResult | None) -> None:
        self.result = result
        if result is None:
            self.world = None
            self.title.setText("No result selected")
            self.slider.setEnabled(False)
            self.add_button.setEnabled(False)
            self.scene.set_tile_visible(0, False)
            self.view.clear()
            return
        self.world = self.library.clip_positions(result.clip_id)
        self.floor = floor_height(self.world)
        self.camera = ViewCamera(result.azimuth_deg, result.elevation_deg, heading(self.world[result.frame]),
                                 1.0, result.stature)
        self.title.setText(f"#{result.rank + 1}  {score_caption(result)}\n{result.source}\n"
                           f"frame {result.frame} ({result.time:.2f} s of {result.n_frames / result.fps:.1f} s,"
                           f" {result.fps:g} fps)")
        self.slider.blockSignals(True)
        self.slider.setRange(0, result.n_frames - 1)
        self.slider.setValue(result.frame)
        self.slider.blockSignals(False)
        self.slider.setEnabled(True)
        self.add_button.setEnabled(True)
        self.scene.set_tile_visible(0, True)
        self.scene.place_context(0, scene_origin(self.world[result.frame], self.floor))
        self._window_changed()

    def _window_changed(self, *_) -> None:
        if self.result is None:
            return
        lo, hi = self.window()
        frames = pose_frames(self.result)
        self.timeline.set_clip(self.result.n_frames, (lo, hi), frames[0], frames[1:])
        self.window_label.setText(f"frames {lo}..{hi} ({(hi - lo + 1) / self.result.fps:.2f} s)")
        self.render()

    def _resized(self, w: int, h: int) -> None:
        side = min(w, h, MAX_VIEW_PX)  # square: the figure is about as tall as wide
        self.scene.resize_tiles(side, side)
        self.render()

    def _orbit(self, d_az: float, d_el: float) -> None:
        self.camera = self.camera.orbited(d_az, d_el)
        self.render()

    def _zoom(self, factor: float) -> None:
        self.camera = self.camera.zoomed(factor)
        self.render()

    def render(self) -> None:
        if self.result is None or self.world is None:
            return
        f = int(self.slider.value())
        pos = self.world[f]
        self.scene.set_pose(0, pos, colour=MATCH_COLOUR if f in pose_frames(self.result) else FIGURE_COLOUR,
                            floor=self.floor)
        self.scene.set_camera(0, self.camera, camera_target(pos, self.result.stature, self.floor))
        self.timeline.set_playhead(f)
        img = self.scene.render()
        self.last_image = img
        self.view.set_image(img)

    def request_add(self) -> None:
        if self.result is not None:
            lo, hi = self.window()
            self.add_requested.emit(self.result, lo, hi)

    def close_scene(self) -> None:
        self.scene.close()
