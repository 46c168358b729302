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

Several characters (:meth:`AnimationPanel.set_others`, :mod:`sketchanim.app.animation_cast`):
the other characters are drawn in their colours at the shown frame's scene time, the one
composed here highlighted, and the following camera keeps them all in view.

Bone lengths (:meth:`AnimationPanel.set_bone_lengths`, the project's ``settings["bone_lengths"]``):
``"own"`` (a new project's, and what ``sketchanim report`` composes with when the project
states none) keeps every block on its own clip's bones, so a measurement taken here is the
report's; ``"common"`` poses every block on the first block's bones, as ``sketchanim export
--bone-lengths common``.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from PyQt6.QtCore import Qt, QTimer, pyqtSignal
from PyQt6.QtWidgets import QCheckBox, QHBoxLayout, QLabel, QPushButton, QSlider, QVBoxLayout, QWidget

from sketchanim.app.animation_cast import AnimationCast
from sketchanim.app.animation_picking import PICK_RADIUS_PX, AnimationPicking
from sketchanim.app.animation_sketch_view import AnimationSketchView, PhotoView
from sketchanim.app.models.sequence_model import SequenceModel
from sketchanim.app.views3d import SceneLabel, TileScene, ViewCamera, camera_target, cast_view, floor_height
from sketchanim.core.compose import KINDS, Composed, PlacementSynthesisError, compose
from sketchanim.core.retarget import with_positions
from sketchanim.core.skeleton import Motion
from sketchanim.core.timeline import Block, TimelineError
from sketchanim.storage.projectsettings import FORENSIC_BONE_LENGTHS, resolve_bone_lengths
from sketchanim.storage.scene import compose_in_context, image_plane, mesh_polydata

# After sketchanim.app.views3d, which chooses VTK's render-window backend before pyvista loads.
import pyvista as pv  # noqa: I001

__all__ = ["AnimationPanel", "ClipMotions", "PhotoView", "PICK_RADIUS_PX", "PICK_COLOUR", "SLOW_MOTION", "MAX_VIEW_PX"]

SLOW_MOTION = 0.25
MAX_VIEW_PX = 720  # rendered at the label's size, up to this many pixels on the long side
PICK_COLOUR = (0.86, 0.08, 0.24)


class ClipMotions:
    """The canonical :class:`~sketchanim.core.skeleton.Motion` of a library's clips, cached.

    Called with a :class:`~sketchanim.core.timeline.Block` (what :func:`compose` accepts as
    ``motions``). ``cache`` is the dict :func:`compose` keeps per-clip results in between calls.

    :attr:`bone_lengths` is the mode the motions are for, as
    :func:`sketchanim.storage.sequence.clip_motions` gives them (and with its default):
    ``"common"``, the stored motion (every block posed on the first block's bones); ``"own"``
    (what :class:`AnimationPanel` composes a new project with), each clip's motion with
    per-frame joint translations reproducing its stored positions
    (:func:`sketchanim.core.retarget.with_positions`), which :func:`compose` then composes with
    every block on its own bones. Both kinds are cached per clip.
    """

    def __init__(self, library, bone_lengths: str = "common") -> None:
        self.library = library
        self.bone_lengths = resolve_bone_lengths(bone_lengths, None, FORENSIC_BONE_LENGTHS)
        self._motions: dict[tuple[int, str], Motion] = {}
        self.cache: dict = {}

    def __call__(self, block: Block) -> Motion:
        if block.clip_id is None:
            raise TimelineError(f"{block.describe()}: a block of the window names its clip by id")
        key = (block.clip_id, self.bone_lengths)
        m = self._motions.get(key)
        if m is None:
            self.library.clip(block.clip_id)  # KeyError naming the database when absent
            clip = self.library.db().clip_motion(block.clip_id)
            if clip.motion is None:
                raise TimelineError(f"clip {block.clip_id} ({clip.source}) has no rotations stored; import it again")
            m = clip.motion if self.bone_lengths == "common" else with_positions(clip.motion, clip.positions)
            self._motions[key] = m
        return m

    def compose(self, timeline, *, foot_lock: bool = True) -> Composed:
        return compose(timeline, self, foot_lock=foot_lock, cache=self.cache, bone_lengths=self.bone_lengths)


class AnimationPanel(AnimationCast, AnimationSketchView, AnimationPicking, QWidget):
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
        self.motions = ClipMotions(library, FORENSIC_BONE_LENGTHS)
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
        self._init_cast()

        self.scene = TileScene(1, 1, size, line_width=6.0, point_size=11.0)
        self.scene.set_tile_visible(0, False)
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
        self.motions = ClipMotions(library, self.motions.bone_lengths)
        self.rebuild()

    @property
    def bone_lengths(self) -> str:
        """The bone-lengths mode the sequence is composed with (``"own"`` or ``"common"``)."""
        return self.motions.bone_lengths

    def set_bone_lengths(self, mode: str) -> None:
        """Compose with bone-lengths ``mode`` (``"own"``: every block keeps its own clip's bones,
        what ``sketchanim report`` composes with by default; ``"common"``: every block posed on
        the first block's bones); recomposes when it changes. ValueError for another mode."""
        mode = resolve_bone_lengths(mode, None, FORENSIC_BONE_LENGTHS)
        if mode != self.motions.bone_lengths:
            self.motions.bone_lengths = mode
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
            if self.others:
                self._draw_others_only()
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

    def tick(self) -> None:
        if not self.playing or not self.n_frames:
            return
        self.frame = int(self.clock() * self.fps) % self.n_frames
        self.slider.blockSignals(True)
        self.slider.setValue(self.frame)
        self.slider.blockSignals(False)
        self.draw()

    def draw(self) -> None:
        if self.scene.closed:
            return
        if not self.n_frames:
            if self.others:
                self._draw_others_only()
            return
        pos = self.positions[self.frame]
        self.scene.set_pose(0, pos, colour=self.figure_colour(), floor=self.floor)
        kind = self.composed.provenance.kind_name(self.frame) if self.composed is not None else "retrieved"
        self.showing_gap = self.retrieved_only and kind != "retrieved"
        # retrieved frames only: a synthesised frame is a gap in the evidence, not a pose to show
        self.scene.figures[0].set_visible(not self.showing_gap)
        others = self._pose_others()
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
            target = camera_target(pos, self.stature, self.floor)
            if len(others):  # several characters: every one in view
                focal, eye, up, scale = cast_view(cam, target, np.concatenate([pos, others]),
                                                  self.scene.tile_w / max(self.scene.tile_h, 1))
                self.scene.set_view_camera(0, focal, eye, up, scale)
                self.scene.grounds[0].follow(focal[0], focal[2], self.floor)
            else:
                self.scene.set_camera(0, cam, target)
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
