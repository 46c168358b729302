"""The animation panel's *Sketch view*: the block under the playhead seen as it was sketched.

:class:`AnimationSketchView` is the part of :class:`~sketchanim.app.animation.AnimationPanel`
that turns the camera to the matcher's estimate for the block's sketch (a mixin: it uses the
panel's composition, camera, playhead and info line); over the sketch's photo it shows a
:class:`PhotoView` (the photo behind the figure, the joints fitted onto the sketched ones).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from PyQt6.QtGui import QImage

from sketchanim.app.views3d import (
    BACKGROUND,
    SketchProjection,
    fit_sketch_projection,
    sketch_backdrop,
)
from sketchanim.core import quat
from sketchanim.core.timeline import TimelineError


def _qimage_rgb(image) -> np.ndarray:
    """``uint8 [h, w, 3]`` of a QImage (any format)."""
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
        #: other characters' fits to their own sketched figures (name -> GroundFit), drawn there
        self.fits: dict = {}

    def backdrop(self, width: int, height: int) -> np.ndarray:
        if self._backdrop is None or self._backdrop[0] != (width, height):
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


class AnimationSketchView:
    """The Sketch view methods of :class:`~sketchanim.app.animation.AnimationPanel`."""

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
        RMS distance between the sketched and the projected joints (canvas pixels). Every other
        character given its sketched joints (:meth:`set_others`) is fitted to them in the same
        camera (:meth:`~sketchanim.app.animation_cast.AnimationCast.fit_others`: a ground move,
        and a turn about +Y when it helps) and drawn there while the view lasts; the info line
        gives its RMS before -> after and the move (one without a sketch is drawn where it is
        composed, and the line says so).
        """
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
        others = self.fit_others(frame) if hasattr(self, "fit_others") else ""
        return (f"Sketch view over the sketch's photo: block {block} at frame {frame}; the figure fits the "
                f"{pr.n_joints} sketched joints to {pr.rms_px:.1f} px RMS (canvas pixels){others}. "
                "Orbit or zoom to leave it.")
