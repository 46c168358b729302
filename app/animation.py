"""The animation panel: the sequence's timeline composed and played in 3D.

The composition is :func:`sketchanim.core.compose.compose` of the
:class:`~sketchanim.app.models.sequence_model.SequenceModel`'s timeline with the clips'
canonical motions from the library (:class:`ClipMotions`, cached per clip): overlaps are
blended, gaps interpolated, resampled blocks retimed and every block after the first aligned
("match pivot") to the one before, as :mod:`sketchanim.core.compose` describes. The result
(:attr:`AnimationPanel.composed`, with the provenance of every frame) plays at its frame rate,
the first block's source rate; :attr:`AnimationPanel.frame_changed` carries the frame shown
so that the timeline's playhead follows, and :meth:`AnimationPanel.seek` is what the
playhead's scrubbing calls.

Rendering is off screen (one :class:`~sketchanim.app.views3d.TileScene` viewport shown in a
:class:`~sketchanim.app.views3d.SceneLabel`) rather than in a ``pyvistaqt.QtInteractor``: it
works on every Qt platform including ``offscreen`` (no Xvfb in tests, no GL widget to fail on
a remote desktop), and costs one small render per frame. Orbit by dragging, zoom with the
wheel, and the Front / Side / Top buttons set the view; the camera follows the pelvis.
*Sketch view* (:meth:`AnimationPanel.sketch_view`, V in the window) shows the block under the
playhead at its matched frame from the camera the matcher estimated for the sketch
(``block.info["camera"]``, kept when the result was chosen); when the sketch was drawn over a
photo (the canvas's background image), the photo is shown behind the figure, aligned so that the
figure's joints lie on the sketched ones (:class:`PhotoView`).

Measuring by picking (:meth:`AnimationPanel.set_pick_mode`, the Measure panel's *Pick in 3D
view*): a click near a joint's dot picks it (the joints are projected through the view's camera
and the nearest within :data:`PICK_RADIUS_PX` taken, which works off screen), a second click on
another joint or on the drawn ground completes it (:attr:`AnimationPanel.joints_picked`).

Forensic context (:meth:`AnimationPanel.set_context`): the project's calibration and block
placements are applied to the composition (:func:`sketchanim.storage.scene.compose_in_context`,
what an export of the project applies: every placed block lands where it is placed, the joins
into placed blocks absorb the difference), so :attr:`AnimationPanel.composed` is what is exported
and measured; an adjacent join that jumps to a placement is named in the info line, and in
retrieved-frames-only mode a placement that would need synthesised frames is shown relaxed with
the reason (:attr:`AnimationPanel.refusal`; :func:`sketchanim.storage.export.export` refuses
such a composition); the scene's floor plans / photos (textured on ``y = 0``) and meshes are drawn around the
figure. With :attr:`AnimationPanel.retrieved_only` on, synthesised frames (blends,
interpolation, resampling) are not shown: the figure is hidden and the view says which frames
are missing.
"""

from __future__ import annotations

import math
import time

import numpy as np
from PyQt6.QtCore import Qt, QTimer, pyqtSignal
from PyQt6.QtWidgets import QCheckBox, QHBoxLayout, QLabel, QPushButton, QSlider, QVBoxLayout, QWidget

from sketchanim.app.models.sequence_model import SequenceModel
from sketchanim.app.views3d import (FIGURE_COLOUR, GROUND_SIZE, SceneLabel, SketchProjection, TileScene, ViewCamera,
                                    camera_target, fit_sketch_projection, floor_height, project_to_view,
                                    sketch_backdrop, view_ray)
from sketchanim.core import quat
from sketchanim.core.compose import KINDS, Composed, compose
from sketchanim.core.skeleton import CANONICAL_NAMES, Motion
from sketchanim.core.timeline import Block, TimelineError

SLOW_MOTION = 0.25
MAX_VIEW_PX = 720  # rendered at the label's size, up to this many pixels on the long side
PICK_RADIUS_PX = 14.0  # a click this close (rendered pixels) to a joint's centre picks it
PICK_COLOUR = (0.86, 0.08, 0.24)


def _qimage_rgb(image) -> np.ndarray:
    """``uint8 [h, w, 3]`` of a QImage (any format)."""
    from PyQt6.QtGui import QImage

    img = image.convertToFormat(QImage.Format.Format_RGB888)
    w, h, bpl = img.width(), img.height(), img.bytesPerLine()
    buf = np.frombuffer(img.constBits().asstring(bpl * h), np.uint8).reshape(h, bpl)
    return buf[:, : 3 * w].reshape(h, w, 3).copy()


def _ancestor_attr(widget, name: str):
    """``name`` of the nearest parent that has it (the window: a floating dock is its own
    top-level window but still the window's child), or None."""
    w = widget.parent()
    while w is not None:
        if hasattr(w, name):
            return getattr(w, name)
        w = w.parent()
    return None


class PhotoView:
    """The Sketch view over the sketch's photo: a fixed orthographic camera that puts the
    composed pose at the matched frame on the sketched joints (:class:`SketchProjection`), with
    the canvas's photo (at its opacity, over the canvas's paper) as the view's background."""

    def __init__(self, projection: SketchProjection, photo: np.ndarray, opacity: float, block: int, frame: int):
        self.projection = projection
        self.photo = photo
        self.opacity = float(opacity)
        self.block, self.frame = int(block), int(frame)
        self._backdrop: tuple[tuple[int, int], np.ndarray] | None = None

    def backdrop(self, width: int, height: int) -> np.ndarray:
        if self._backdrop is None or self._backdrop[0] != (width, height):
            from sketchanim.app.views3d import BACKGROUND

            self._backdrop = ((width, height), sketch_backdrop(self.photo, self.opacity, self.projection.canvas,
                                                               width, height, BACKGROUND))
        return self._backdrop[1]

    def camera(self, width: int, height: int, stature: float):
        """``(focal, position, up, parallel_scale)`` for a ``width x height`` viewport."""
        pr = self.projection
        k, _, _ = pr.canvas_rect(width, height)
        focal = pr.unproject((pr.canvas[0] / 2.0, pr.canvas[1] / 2.0))
        dist = 6.0 * max(stature, 0.5)
        return focal, focal + dist * np.asarray(pr.direction), pr.up, height / (2.0 * k * pr.scale)


class ClipMotions:
    """The canonical :class:`~sketchanim.core.skeleton.Motion` of a library's clips, cached.

    Called with a :class:`~sketchanim.core.timeline.Block` (what :func:`compose` accepts as
    ``motions``). ``cache`` is the dict :func:`compose` keeps per-clip results in between calls.
    """

    def __init__(self, library) -> None:
        self.library = library
        self._motions: dict[int, Motion] = {}
        self.cache: dict = {}

    def __call__(self, block: Block) -> Motion:
        if block.clip_id is None:
            raise TimelineError(f"{block.describe()}: a block of the window names its clip by id")
        m = self._motions.get(block.clip_id)
        if m is None:
            self.library.clip(block.clip_id)  # KeyError naming the database when absent
            clip = self.library.db().clip_motion(block.clip_id)
            if clip.motion is None:
                raise TimelineError(f"clip {block.clip_id} ({clip.source}) has no rotations stored; import it again")
            m = self._motions[block.clip_id] = clip.motion
        return m

    def compose(self, timeline, *, foot_lock: bool = True) -> Composed:
        return compose(timeline, self, foot_lock=foot_lock, cache=self.cache)


class AnimationPanel(QWidget):
    """Plays the sequence in 3D with a ground plane and camera controls.

    Signals
    -------
    rendered()
        After every frame drawn.
    frame_changed(int)
        The composed frame now shown (playback, seeking).
    composed_changed()
        After every recomposition (:attr:`composed` is None when the timeline is empty or
        cannot be composed; :attr:`error` says why).
    joints_picked(str, object)
        In pick mode (:meth:`set_pick_mode`): the first joint clicked and the second one, or
        None when the second click was on the ground (canonical joint names).
    """

    rendered = pyqtSignal()
    frame_changed = pyqtSignal(int)
    composed_changed = pyqtSignal()
    joints_picked = pyqtSignal(str, object)

    def __init__(self, sequence: SequenceModel, library, parent: QWidget | None = None,
                 size: tuple[int, int] = (480, 360)) -> None:
        super().__init__(parent)
        self.sequence = sequence
        self.library = library
        self.positions = np.zeros((0, 18, 3), np.float32)
        self.motions = ClipMotions(library)
        self.composed: Composed | None = None
        self.refusal: str | None = None
        self.calibration = None
        self.scene_context = None
        self.retrieved_only = False
        self.showing_gap = False
        self.summary = ""
        self._scene_actors: list = []
        self.error: str | None = None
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
        self.sketch_source = None  # the SketchCanvas whose photo and joints the Sketch view uses
        self.photo_view: PhotoView | None = None
        self.pick_mode = False
        self.picked: int | None = None  # first joint of a pick in progress
        self._scene_image_actors: list = []

        self.scene = TileScene(1, 1, size, line_width=6.0, point_size=11.0)
        self.scene.set_tile_visible(0, False)
        import pyvista as pv

        self._pick_points = pv.PolyData(np.zeros((1, 3), np.float32))
        self.scene.plotter.subplot(0, 0)
        self._pick_actor = self.scene.plotter.add_mesh(self._pick_points, color=PICK_COLOUR, point_size=20.0,
                                                       render_points_as_spheres=True, lighting=False,
                                                       reset_camera=False)
        self._pick_actor.SetVisibility(False)
        self.view = SceneLabel(self)
        self.view.setMinimumSize(240, 180)
        self.view.orbit.connect(self._orbit)
        self.view.clicked_at.connect(self._clicked_at)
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
        self.sketch_button = QPushButton("Sketch view", self)
        self.sketch_button.setToolTip("The block under the playhead at its matched frame, seen from the camera "
                                      "the matcher estimated for its sketch (V)")
        self.sketch_button.clicked.connect(lambda _=False: self.sketch_view())
        views.addWidget(self.sketch_button)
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
        self.motions = ClipMotions(library)
        self.rebuild()

    def set_context(self, calibration=None, scene=None) -> None:
        """Use ``calibration`` (:class:`~sketchanim.core.calibrate.Calibration` or None) and
        ``scene`` (:class:`~sketchanim.storage.scene.Scene` or None): recomposes and redraws."""
        self.calibration = calibration
        self.scene_context = scene
        self._build_scene_actors()
        self.rebuild()

    def set_retrieved_only(self, on: bool) -> None:
        """Refuse to show synthesised frames (see the module docstring)."""
        if bool(on) != self.retrieved_only:
            self.retrieved_only = bool(on)
            self.draw()

    def _build_scene_actors(self) -> None:
        from sketchanim.storage.scene import image_plane, mesh_polydata

        pl = self.scene.plotter
        for a in self._scene_actors:
            pl.remove_actor(a, render=False)
        self._scene_actors = []
        self._scene_image_actors = []
        sc = self.scene_context
        if sc is None:
            return
        pl.subplot(0, 0)
        for item in sc.images:
            quad, tex = image_plane(item)
            # just above the ground plane and its grid, which lie at y = 0 too
            quad.points[:, 1] += 0.003
            self._scene_actors.append(pl.add_mesh(quad, texture=tex, lighting=False, reset_camera=False))
            self._scene_image_actors.append(self._scene_actors[-1])
        for item in sc.meshes:
            self._scene_actors.append(pl.add_mesh(mesh_polydata(item), color=(0.62, 0.66, 0.72), opacity=0.55,
                                                  smooth_shading=True, reset_camera=False))

    def _context_settings(self) -> dict:
        s: dict = {}
        if self.calibration is not None:
            s["calibration"] = self.calibration.to_dict()
        if self.scene_context is not None:
            s["scene"] = self.scene_context.to_dict()
        return s

    @property
    def n_frames(self) -> int:
        return int(len(self.positions))

    def rebuild(self) -> None:
        """Recompose from the sequence's timeline (after any change of it).

        A timeline that cannot be composed (a clip missing from the library, a clip stored
        without rotations) leaves the panel empty with the reason in :attr:`error` and the
        info line; it never raises into the edit that triggered it.
        """
        timeline = self.sequence.timeline
        self.error = None
        self.composed = None
        self.refusal = None
        if len(timeline):
            from dataclasses import replace

            from sketchanim.core.compose import PlacementSynthesisError
            from sketchanim.storage.scene import compose_in_context

            settings = self._context_settings()
            try:
                try:
                    self.composed = compose_in_context(timeline, self.motions, settings, cache=self.motions.cache)
                except PlacementSynthesisError as exc:
                    # A placement that retrieved frames cannot join: shown (relaxed) so the
                    # investigator sees where it jumps, refused for export, said in the info line.
                    self.refusal = str(exc)
                    self.composed = replace(compose_in_context(timeline.with_retrieved_only(False), self.motions,
                                                               settings, cache=self.motions.cache),
                                            refusal=self.refusal)
            except (TimelineError, KeyError, ValueError) as exc:
                self.composed = None
                self.error = f"Cannot play the sequence: {exc.args[0] if isinstance(exc, KeyError) and exc.args else exc}"
        if self.composed is not None:
            self.positions = np.asarray(self.composed.positions, np.float32)
            self.fps = float(self.composed.fps)
            statures = [self.library.clip(b.clip_id).stature for b in timeline.blocks if b.clip_id is not None]
            self.stature = float(np.mean(statures)) if statures else 1.7
            if self.calibration is not None:
                self.stature = float(self.calibration.height_m)
            self.floor = floor_height(self.positions)
            if self.scene_context is not None and self.scene_context.images:
                self.floor = min(self.floor, 0.0)  # floor plans lie on y = 0: the ground must not hide them
        else:
            self.positions, self.fps = np.zeros((0, 18, 3), np.float32), 0.0
        n = self.n_frames
        self.slider.setEnabled(n > 0)
        self.slider.setRange(0, max(n - 1, 0))
        self.scene.set_tile_visible(0, n > 0)
        if n == 0:
            self.photo_view = None
            self.info.setText(self.error or "Add results to the sequence to see them played here.")
            self.set_playing(False)
            self.view.clear()
            self.composed_changed.emit()
            return
        kinds = np.bincount(self.composed.provenance.kind, minlength=len(KINDS))
        synth = ", ".join(f"{int(c)} {k}" for k, c in zip(KINDS[1:], kinds[1:]) if c)
        units = (f"; calibrated: subject {self.calibration.height_m:.3f} m, units metres"
                 if self.calibration is not None else "; uncalibrated (source skeleton), units metres")
        jumps = [r for r in self.composed.placements if r.jumps]
        self.summary = (f"{len(timeline)} blocks, {n} frames at {self.fps:g} fps ({n / self.fps:.2f} s)"
                        + (f"; synthesised: {synth}" if synth else "") + units
                        + (f"; {len(self.composed.placements)} placed" if self.composed.placements else ""))
        if self.refusal:
            self.summary += f". NOT EXPORTABLE in retrieved-frames-only mode: {self.refusal}"
        elif jumps:
            self.summary += ". " + "; ".join(r.describe() for r in jumps)
        self.info.setText(self.summary)
        self.frame = min(self.frame, n - 1)
        self.composed_changed.emit()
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
            self.slider.blockSignals(True)
            self.slider.setValue(self.frame)
            self.slider.blockSignals(False)
            self.draw()

    def set_view(self, az: float, el: float) -> None:
        """A view in the composition's world frame (yaw 0: azimuth 0 looks along -Z at +Z)."""
        from dataclasses import replace

        self.photo_view = None
        self.camera = replace(self.camera, azimuth_deg=az, elevation_deg=el, yaw=0.0)
        self.draw()

    def block_at(self, frame: int) -> int | None:
        """Index (listed order) of the block playing at composed ``frame``: the latest starting
        one whose frames hold it (an overlap shows the later block), else the nearest; None
        when nothing is composed."""
        if self.composed is None or not len(self.composed.timeline):
            return None
        lay = self.composed.layout
        best, best_d = None, None
        for i in lay.order:
            lo, hi = lay.first[i], lay.first[i] + lay.count[i] - 1
            d = 0 if lo <= frame <= hi else min(abs(frame - lo), abs(frame - hi))
            if best_d is None or d <= best_d:
                best, best_d = i, d
        return best

    def sketch_view(self) -> bool:
        """View the block under the playhead as it was sketched; False (reason in the info line)
        when that block has no estimated camera.

        The playhead goes to the block's matched frame and playback stops; the camera is the
        matcher's ``info["camera"]`` (azimuth / elevation in the body frame of the matched
        frame) turned by the heading of that frame *as composed* (the composition may turn a
        block to align it, from the root rotations; for a first, unturned block it is the stored
        ``yaw_deg`` exactly).
        The projection stays orthographic, as the sketch was matched.

        **Over the photo.** When the sketch (:attr:`sketch_source`, a
        :class:`~sketchanim.app.canvas.SketchCanvas`; by default the window's ``canvas``) has a
        background photo shown (opacity above 0) and a reconstructed 2D pose, the view becomes a
        :class:`PhotoView`: the canvas's scale and offset are fitted to the sketched joints
        (:func:`~sketchanim.app.views3d.fit_sketch_projection`: the matcher estimates the view
        direction only), the camera is fixed there (it no longer follows the pelvis, so playing
        shows the motion against the photo), the canvas is fitted into the view as the canvas
        widget fits it and the photo, at its opacity over the paper, is the view's background.
        The ground, its grid and floor plans are hidden there (they would cover the photo);
        meshes stay. Orbiting, zooming or a view button leaves it. The info line gives the fit's
        RMS distance between the sketched and the projected joints (canvas pixels).
        """
        from dataclasses import replace

        self.photo_view = None
        i = self.block_at(self.frame)
        if i is None:
            self.info.setText("Sketch view: the sequence is empty")
            return False
        block = self.composed.timeline.blocks[i]
        cam = block.info.get("camera")
        if not cam:
            self.info.setText(f"Sketch view: {block.describe()} has no camera estimated by the matcher")
            return False
        lay = self.composed.layout
        frame = self.frame
        mf = block.info.get("match_frame")
        if mf is not None:
            span = max(block.to_frame - block.from_frame, 1)
            u = float(np.clip((int(mf) - block.from_frame) / span, 0.0, 1.0))
            frame = lay.first[i] + int(round(u * (lay.count[i] - 1)))
        frame = int(np.clip(frame, 0, self.n_frames - 1))
        yaw = math.radians(float(cam.get("yaw_deg", 0.0)))
        if mf is not None:
            # the turn the composition (alignment, block yaw, placement) gave the block at its
            # matched frame, from the root rotations: the stored heading is the clip's own
            try:
                src = self.motions(block)
                yaw += float(quat.yaw(self.composed.motion.rotations[frame, 0])) \
                    - float(quat.yaw(src.rotations[int(np.clip(mf, 0, src.n_frames - 1)), 0]))
            except (TimelineError, KeyError):
                pass
        self.set_playing(False)
        self.camera = replace(self.camera, azimuth_deg=float(cam["azimuth_deg"]),
                              elevation_deg=float(cam["elevation_deg"]), yaw=float(yaw), zoom=1.0)
        note = self._enter_photo_view(i, frame)
        self.seek(frame)  # draws
        if note:
            self.info.setText(note)
        return True

    def set_sketch_source(self, canvas) -> None:
        """The sketch canvas whose background photo and sketched joints the Sketch view uses
        (default: the window's ``canvas`` attribute, when there is one)."""
        self.sketch_source = canvas

    def _sketch_reference(self):
        """``(photo QImage, opacity, joints, canvas size)`` of the sketch, or None."""
        canvas = self.sketch_source if self.sketch_source is not None else _ancestor_attr(self, "canvas")
        try:
            img, opacity, model = canvas.background_image(), canvas.background_opacity(), canvas.model
            return img, float(opacity), model.pose, tuple(model.canvas_size)
        except AttributeError:
            return None

    def _enter_photo_view(self, block: int, frame: int) -> str | None:
        """Set :attr:`photo_view` for ``block`` at composed ``frame`` when the sketch has a photo
        shown and joints (see :meth:`sketch_view`); the info line's text, or None."""
        ref = self._sketch_reference()
        if ref is None:
            return None
        img, opacity, joints, canvas = ref
        if img is None or img.isNull() or opacity <= 0.0:
            return None
        if not joints:
            return "Sketch view: the sketch has no joints to fit the photo to (draw the figure first)"
        try:
            pr = fit_sketch_projection(self.positions[frame], joints, canvas, self.camera.azimuth_deg,
                                       self.camera.elevation_deg, self.camera.yaw)
        except ValueError as exc:
            return f"Sketch view: {exc}"
        self.photo_view = PhotoView(pr, _qimage_rgb(img), opacity, block, frame)
        return (f"Sketch view over the sketch's photo: block {block} at frame {frame}; the figure fits the "
                f"{pr.n_joints} sketched joints to {pr.rms_px:.1f} px RMS (canvas pixels). Orbit or zoom to leave it.")

    def _resized(self, w: int, h: int) -> None:
        if self.scene.closed:
            return
        scale = min(1.0, MAX_VIEW_PX / max(w, h, 1))
        self.scene.resize_tiles(int(w * scale), int(h * scale))
        self.draw()

    def _orbit(self, d_az: float, d_el: float) -> None:
        self.photo_view = None
        self.camera = self.camera.orbited(d_az, d_el)
        self.draw()

    def _zoom(self, factor: float) -> None:
        self.photo_view = None
        self.camera = self.camera.zoomed(factor)
        self.draw()

    # -- picking (measurements in the 3D view) ---------------------------------------------------

    def set_pick_mode(self, on: bool) -> None:
        """Clicks on the view pick joints (see :meth:`pick_at`); playback stops while on."""
        self.pick_mode = bool(on)
        self.picked = None
        if on:
            self.set_playing(False)
            self.info.setText("Measure: click a joint, then a second joint or the ground")
        elif self.composed is not None:
            self.info.setText(self.summary)
        self.draw()

    def joints_in_view(self) -> np.ndarray:
        """Rendered-image pixels ``[18, 2]`` (x right, y down) of the shown frame's joints, by
        the view's camera (the image :attr:`last_image` holds)."""
        return project_to_view(self.scene.renderer(0), np.asarray(self.positions[self.frame], np.float64))

    def nearest_joint(self, x: float, y: float, radius_px: float = PICK_RADIUS_PX) -> int | None:
        """Index of the joint drawn nearest to image pixel ``(x, y)``, if within ``radius_px``."""
        if not self.n_frames or self.showing_gap:
            return None
        d = np.hypot(*(self.joints_in_view() - np.array([x, y])).T)
        j = int(np.argmin(d))
        return j if d[j] <= radius_px else None

    def ground_at(self, x: float, y: float) -> np.ndarray | None:
        """World point ``[3]`` of the drawn ground (``y = floor``) under image pixel ``(x, y)``, or
        None when the ray misses it (above the horizon, off the ground's square)."""
        o, d = view_ray(self.scene.renderer(0), x, y)
        if abs(d[1]) < 1e-9:
            return None
        t = (self.floor - o[1]) / d[1]
        if t <= 0:
            return None
        p = o + t * d
        pel = self.positions[self.frame][0]
        if max(abs(p[0] - round(float(pel[0]))), abs(p[2] - round(float(pel[2])))) > GROUND_SIZE / 2:
            return None
        return p

    def pick_at(self, x: float, y: float) -> str:
        """One pick click at image pixel ``(x, y)``: the first click takes the joint under it; the
        second a joint (emits :attr:`joints_picked` ``(a, b)``) or the ground
        (``(a, None)``). Returns what happened (also the info line)."""
        if not self.pick_mode or not self.n_frames:
            return ""
        j = self.nearest_joint(x, y)
        if self.picked is None:
            if j is None:
                msg = "Measure: no joint there; click nearer a joint's dot"
            else:
                self.picked = j
                msg = f"Measure: {CANONICAL_NAMES[j]} picked; click a second joint or the ground"
        elif j is not None and j != self.picked:
            a, self.picked = CANONICAL_NAMES[self.picked], None
            msg = f"Measure: {a} to {CANONICAL_NAMES[j]} at frame {self.frame}"
            self.info.setText(msg)
            self.draw()
            self.joints_picked.emit(a, CANONICAL_NAMES[j])
            return msg
        elif j is None and self.ground_at(x, y) is not None:
            a, self.picked = CANONICAL_NAMES[self.picked], None
            msg = f"Measure: {a} to the ground at frame {self.frame}"
            self.info.setText(msg)
            self.draw()
            self.joints_picked.emit(a, None)
            return msg
        else:
            msg = f"Measure: {CANONICAL_NAMES[self.picked]} picked; click a second joint or the ground"
        self.info.setText(msg)
        self.draw()
        return msg

    def _clicked_at(self, x: float, y: float) -> None:
        if self.pick_mode:
            self.pick_at(x, y)

    def tick(self) -> None:
        if not self.playing or not self.n_frames:
            return
        self.frame = int(self.clock() * self.fps) % self.n_frames
        self.slider.blockSignals(True)
        self.slider.setValue(self.frame)
        self.slider.blockSignals(False)
        self.draw()

    def draw(self) -> None:
        if not self.n_frames or self.scene.closed:
            return
        from dataclasses import replace

        pos = self.positions[self.frame]
        self.scene.set_pose(0, pos, colour=FIGURE_COLOUR, floor=self.floor)
        kind = self.composed.provenance.kind_name(self.frame) if self.composed is not None else "retrieved"
        self.showing_gap = self.retrieved_only and kind != "retrieved"
        # retrieved frames only: a synthesised frame is a gap in the evidence, not a pose to show
        self.scene.figures[0].set_visible(not self.showing_gap)
        pv_ = self.photo_view
        # over the photo: no ground, grid or floor plan in front of it
        self.scene.grounds[0].set_visible(pv_ is None)
        for a in self._scene_image_actors:
            a.SetVisibility(pv_ is None)
        if pv_ is not None:
            w, h = self.scene.tile_w, self.scene.tile_h
            self.scene.set_backdrop(0, pv_.backdrop(w, h))
            self.scene.set_view_camera(0, *pv_.camera(w, h, self.stature))
        else:
            self.scene.set_backdrop(0, None)
            cam = replace(self.camera, stature=self.stature)
            self.scene.set_camera(0, cam, camera_target(pos, self.stature, self.floor))
        if self.pick_mode and self.picked is not None:
            self._pick_points.points[0] = pos[self.picked]
            self._pick_points.GetPoints().Modified()
            self._pick_actor.SetVisibility(True)
        else:
            self._pick_actor.SetVisibility(False)
        img = self.scene.render()
        self.last_image = img
        self.n_renders += 1
        self.view.set_image(img)
        if self.showing_gap:
            self.view.setToolTip(f"frame {self.frame}: {kind}: not shown (retrieved frames only)")
            self.info.setText(f"Frame {self.frame} would be synthesised ({kind}): not shown in "
                              "retrieved-frames-only mode")
        elif self.composed is not None:
            if self.info.text() != self.summary and not self.pick_mode and self.photo_view is None:
                self.info.setText(self.summary)
            p = self.composed.provenance
            ins = p.inputs(self.frame)
            srcs = self.composed.sources
            what = ", ".join(f"{srcs[s].path or srcs[s].clip_id} frame {f} ({w:.0%})" for s, f, w in ins[:2])
            self.view.setToolTip(f"frame {self.frame}: {p.kind_name(self.frame)} from {what}")
        self.frame_changed.emit(self.frame)
        self.rendered.emit()

    def close_scene(self) -> None:
        self.timer.stop()
        self.scene.close()
