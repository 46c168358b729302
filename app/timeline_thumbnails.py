"""Small off-screen renders of timeline blocks (the thumbnails of :class:`~sketchanim.app.timeline_view.TimelineView`)."""

from __future__ import annotations

import numpy as np
from PyQt6.QtGui import QPixmap

from sketchanim.app.views3d import TileScene, ViewCamera, camera_target, floor_height, heading, to_qimage
from sketchanim.core.timeline import Block


class ThumbnailRenderer:
    """Small off-screen renders of a block's matched (else first) frame, cached per (clip, frame).

    Parameters
    ----------
    library : Library
        Gives the clips' world positions and statures.
    size : (int, int)
        Pixels of a thumbnail.
    """

    def __init__(self, library, size: tuple[int, int] = (52, 52)) -> None:
        self.library = library
        self.size = (int(size[0]), int(size[1]))
        self._scene = None
        self._cache: dict[tuple[int, int], QPixmap] = {}
        self.n_renders = 0

    @staticmethod
    def frame_of(block: Block) -> int:
        m = block.info.get("match_frame")
        if isinstance(m, (int, np.integer)) and block.from_frame <= int(m) <= block.to_frame:
            return int(m)
        return block.from_frame

    def set_library(self, library) -> None:
        self.library = library
        self._cache.clear()

    def __call__(self, block: Block) -> QPixmap | None:
        if block.clip_id is None or self.library is None:
            return None
        key = (block.clip_id, self.frame_of(block))
        pix = self._cache.get(key)
        if pix is None:
            try:
                pix = self._render(*key)
            except (KeyError, IndexError):
                return None
            self._cache[key] = pix
        return pix

    def _render(self, clip_id: int, frame: int) -> QPixmap:
        world = self.library.clip_positions(clip_id)
        pose = np.asarray(world[min(frame, len(world) - 1)], np.float64)
        stature = float(self.library.clip(clip_id).stature)
        floor = floor_height(world)
        if self._scene is None:
            self._scene = TileScene(1, 1, self.size, line_width=3.0, point_size=5.0)
        self._scene.set_pose(0, pose, floor=floor)
        self._scene.grounds[0].set_visible(False)  # at thumbnail size the grid is only noise
        cam = ViewCamera(25.0, 8.0, heading(pose), 1.0, stature)
        self._scene.set_camera(0, cam, camera_target(pose, stature, floor))
        img = np.ascontiguousarray(self._scene.render())
        self.n_renders += 1
        return QPixmap.fromImage(to_qimage(img).copy())

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None
