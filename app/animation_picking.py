"""Measuring by picking in the animation panel: a joint, then a second joint or the ground.

:class:`AnimationPicking` is the part of :class:`~sketchanim.app.animation.AnimationPanel`
that turns clicks on the view into picks (a mixin: it uses the panel's scene, shown frame and
info line). The joints are projected through the view's camera and the nearest within
:data:`PICK_RADIUS_PX` is taken, which works off screen.
"""

from __future__ import annotations

import numpy as np

from sketchanim.app.views3d import GROUND_SIZE, project_to_view, view_ray
from sketchanim.core.skeleton import CANONICAL_NAMES

PICK_RADIUS_PX = 14.0  # a click this close (rendered pixels) to a joint's centre picks it


class AnimationPicking:
    """The picking methods of :class:`~sketchanim.app.animation.AnimationPanel`."""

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
