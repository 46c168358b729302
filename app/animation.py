"""The animation panel: the chosen blocks played one after another in 3D.

The composition here is deliberately simple (the timeline editor of a later issue replaces it
with blends, gaps and facing alignment): the blocks of the
:class:`~sketchanim.app.models.sequence_model.SequenceModel` are concatenated in order at the
first block's frame rate (other rates resampled to the nearest frame), and every block after
the first is moved horizontally so that its first pelvis position continues where the previous
block's last one was (:func:`compose`).

Rendering is off screen (one :class:`~sketchanim.app.views3d.TileScene` viewport shown in a
:class:`~sketchanim.app.views3d.SceneLabel`) rather than in a ``pyvistaqt.QtInteractor``: it
works on every Qt platform including ``offscreen`` (no Xvfb in tests, no GL widget to fail on
a remote desktop), and costs one small render per frame. Orbit by dragging, zoom with the
wheel, and the Front / Side / Top buttons set the view; the camera follows the pelvis.
"""

from __future__ import annotations

import time

import numpy as np
from PyQt6.QtCore import Qt, QTimer, pyqtSignal
from PyQt6.QtWidgets import QCheckBox, QHBoxLayout, QLabel, QPushButton, QSlider, QVBoxLayout, QWidget

from sketchanim.app.models.sequence_model import Block, SequenceModel
from sketchanim.app.views3d import FIGURE_COLOUR, SceneLabel, TileScene, ViewCamera, camera_target, floor_height
from sketchanim.core.skeleton import CANONICAL_INDEX

SLOW_MOTION = 0.25
MAX_VIEW_PX = 720  # rendered at the label's size, up to this many pixels on the long side
_PELVIS = CANONICAL_INDEX["pelvis"]


def compose(blocks, positions_of) -> tuple[np.ndarray, float, np.ndarray]:
    """Concatenate blocks into one animation.

    Parameters
    ----------
    blocks : sequence of Block
    positions_of : callable clip_id -> array [F, 18, 3]
        World positions (metres) of a clip's frames.

    Returns
    -------
    positions : float32 array [N, 18, 3]
        World positions of the composition, at ``fps``.
    fps : float
        The first block's frame rate (0 when there are no blocks).
    owner : int array [N]
        Which block each frame comes from.
    """
    blocks = list(blocks)
    if not blocks:
        return np.zeros((0, 18, 3), np.float32), 0.0, np.zeros(0, np.int64)
    fps = float(blocks[0].fps)
    parts, owners = [], []
    last = None
    for k, b in enumerate(blocks):
        world = np.asarray(positions_of(b.clip_id), np.float32)
        hi = min(b.to_frame, len(world) - 1)
        if b.fps == fps:
            idx = np.arange(b.from_frame, hi + 1)
        else:  # nearest source frame at the composition's rate
            n = max(1, int(round((hi - b.from_frame + 1) * fps / b.fps)))
            idx = np.clip(np.round(b.from_frame + np.arange(n) * b.fps / fps).astype(np.int64), b.from_frame, hi)
        seg = world[idx].copy()
        if last is not None:
            shift = last[_PELVIS] - seg[0, _PELVIS]
            seg[..., 0] += shift[0]
            seg[..., 2] += shift[2]
        last = seg[-1]
        parts.append(seg)
        owners.append(np.full(len(seg), k, np.int64))
    return np.concatenate(parts), fps, np.concatenate(owners)


class AnimationPanel(QWidget):
    """Plays the sequence in 3D with a ground plane and camera controls.

    Signals
    -------
    rendered()
        After every frame drawn.
    """

    rendered = pyqtSignal()

    def __init__(self, sequence: SequenceModel, library, parent: QWidget | None = None,
                 size: tuple[int, int] = (480, 360)) -> None:
        super().__init__(parent)
        self.sequence = sequence
        self.library = library
        self.positions = np.zeros((0, 18, 3), np.float32)
        self.owner = np.zeros(0, np.int64)
        self.fps = 0.0
        self.stature = 1.7
        self.floor = 0.0
        self.camera = ViewCamera(30.0, 12.0, 0.0, 0.8, 1.7)
        self.playing = False
        self.speed = 1.0
        self._t0 = time.monotonic()
        self._paused_t = 0.0
        self.frame = 0
        self.last_image: np.ndarray | None = None
        self.n_renders = 0

        self.scene = TileScene(1, 1, size, line_width=6.0, point_size=11.0)
        self.scene.set_tile_visible(0, False)
        self.view = SceneLabel(self)
        self.view.setMinimumSize(240, 180)
        self.view.orbit.connect(self._orbit)
        self.view.zoom.connect(self._zoom)
        self.view.resized.connect(self._resized)
        self.info = QLabel("Add results to the sequence to see them played here.", self)
        self.info.setWordWrap(True)
        self.play_button = QPushButton("Play", self)
        self.play_button.setCheckable(True)
        self.play_button.toggled.connect(self.set_playing)
        self.slow = QCheckBox("Slow motion", self)
        self.slow.toggled.connect(self.set_slow_motion)
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        self.slider.setEnabled(False)
        self.slider.sliderMoved.connect(self.seek)
        views = QHBoxLayout()
        for name, az, el in (("Front", 0.0, 5.0), ("Side", 90.0, 5.0), ("Top", 0.0, 85.0), ("3/4", 30.0, 12.0)):
            b = QPushButton(name, self)
            b.clicked.connect(lambda _=False, az=az, el=el: self.set_view(az, el))
            views.addWidget(b)
        controls = QHBoxLayout()
        controls.addWidget(self.play_button)
        controls.addWidget(self.slow)
        controls.addWidget(self.slider, 1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.view, 1)
        lay.addLayout(controls)
        lay.addLayout(views)
        lay.addWidget(self.info)

        self.timer = QTimer(self)
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.setInterval(30)
        self.timer.timeout.connect(self.tick)
        sequence.changed.connect(self.rebuild)

    def set_library(self, library) -> None:
        self.library = library
        self.rebuild()

    @property
    def n_frames(self) -> int:
        return int(len(self.positions))

    def rebuild(self) -> None:
        """Recompose from the sequence (after any change of it)."""
        blocks = self.sequence.blocks
        try:
            self.positions, self.fps, self.owner = compose(blocks, self.library.clip_positions)
        except KeyError as exc:  # a block of a clip that is not in this library
            self.positions, self.fps, self.owner = np.zeros((0, 18, 3), np.float32), 0.0, np.zeros(0, np.int64)
            self.info.setText(f"Cannot play the sequence: {exc.args[0] if exc.args else exc}")
            raise
        if blocks:
            self.stature = float(np.mean([self.library.clip(b.clip_id).stature for b in blocks]))
            self.floor = floor_height(self.positions)
        n = self.n_frames
        self.slider.setEnabled(n > 0)
        self.slider.setRange(0, max(n - 1, 0))
        self.scene.set_tile_visible(0, n > 0)
        if n == 0:
            self.info.setText("Add results to the sequence to see them played here.")
            self.set_playing(False)
            self.view.clear()
            return
        self.info.setText(f"{len(blocks)} blocks, {n} frames at {self.fps:g} fps ({n / self.fps:.2f} s)")
        self.frame = min(self.frame, n - 1)
        self.draw()

    # -- playback -------------------------------------------------------------------------------

    def clock(self) -> float:
        if not self.playing:
            return self._paused_t
        return self._paused_t + (time.monotonic() - self._t0) * self.speed

    def set_playing(self, on: bool) -> None:
        on = bool(on) and self.n_frames > 0
        if on != self.playing:
            if on:
                self._t0 = time.monotonic()
                self.timer.start()
            else:
                self._paused_t = self.clock()
                self.timer.stop()
            self.playing = on
        if self.play_button.isChecked() != on:
            self.play_button.blockSignals(True)
            self.play_button.setChecked(on)
            self.play_button.blockSignals(False)
        self.play_button.setText("Stop" if on else "Play")

    def toggle_playing(self) -> None:
        self.set_playing(not self.playing)

    def set_slow_motion(self, on: bool) -> None:
        t = self.clock()
        self._paused_t, self._t0 = t, time.monotonic()
        self.speed = SLOW_MOTION if on else 1.0
        if self.slow.isChecked() != bool(on):
            self.slow.blockSignals(True)
            self.slow.setChecked(bool(on))
            self.slow.blockSignals(False)

    def seek(self, frame: int) -> None:
        if self.n_frames:
            self.frame = int(np.clip(frame, 0, self.n_frames - 1))
            self._paused_t = self.frame / self.fps
            self._t0 = time.monotonic()
            self.draw()

    def set_view(self, az: float, el: float) -> None:
        from dataclasses import replace

        self.camera = replace(self.camera, azimuth_deg=az, elevation_deg=el)
        self.draw()

    def _resized(self, w: int, h: int) -> None:
        scale = min(1.0, MAX_VIEW_PX / max(w, h, 1))
        self.scene.resize_tiles(int(w * scale), int(h * scale))
        self.draw()

    def _orbit(self, d_az: float, d_el: float) -> None:
        self.camera = self.camera.orbited(d_az, d_el)
        self.draw()

    def _zoom(self, factor: float) -> None:
        self.camera = self.camera.zoomed(factor)
        self.draw()

    def tick(self) -> None:
        if not self.playing or not self.n_frames:
            return
        self.frame = int(self.clock() * self.fps) % self.n_frames
        self.slider.blockSignals(True)
        self.slider.setValue(self.frame)
        self.slider.blockSignals(False)
        self.draw()

    def draw(self) -> None:
        if not self.n_frames:
            return
        from dataclasses import replace

        pos = self.positions[self.frame]
        self.scene.set_pose(0, pos, colour=FIGURE_COLOUR, floor=self.floor)
        cam = replace(self.camera, stature=self.stature)
        self.scene.set_camera(0, cam, camera_target(pos, self.stature, self.floor))
        img = self.scene.render()
        self.last_image = img
        self.n_renders += 1
        self.view.set_image(img)
        b: Block = self.sequence.blocks[int(self.owner[self.frame])]
        self.view.setToolTip(f"block {int(self.owner[self.frame]) + 1}: {b.source} frames {b.from_frame}..{b.to_frame}")
        self.rendered.emit()

    def close_scene(self) -> None:
        self.timer.stop()
        self.scene.close()
