"""A chosen result becomes a block of the sequence, with its camera and how it was found.

:meth:`ResultBlocks.add_result` adds the window of a result (the pose panel's before / after
when the panel shows that result, else :meth:`MatchResult.window
<sketchanim.storage.results.MatchResult.window>`) to the
:class:`~sketchanim.app.models.sequence_model.SequenceModel`. The block keeps

- the query and rank that found it (:meth:`LiveQuery.link
  <sketchanim.app.controllers.live_query.LiveQuery.link>`: ``{"query": i, "result": rank}``, None
  for a result of no logged query), and the audit log records the choice (``result.chosen``);
- the matcher's camera with the heading of the matched frame (:func:`estimated_camera`, the
  convention of the results' previews, :class:`~sketchanim.app.views3d.ViewCamera`); the
  project's render camera (``kept_settings["camera"]``, world azimuth about +Y from +Z:
  :func:`~sketchanim.core.camera.world_view`) becomes that view, so the report shows the
  sketch's viewpoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from PyQt6.QtCore import QObject, pyqtSignal

from sketchanim.app.views3d import heading
from sketchanim.core.camera import world_azimuth_deg

__all__ = ["RENDER_DISTANCE_M", "ResultBlocks", "estimated_camera"]

RENDER_DISTANCE_M = 5.0  # the render camera's distance for a view taken from a result


def estimated_camera(library, result) -> dict | None:
    """``{"azimuth_deg", "elevation_deg", "yaw_deg"}``: the matcher's camera of ``result``
    (degrees) with the heading of its matched frame in ``library``; None when the library has
    no such clip or frame (another library was opened meanwhile)."""
    try:
        ref = library.clip_positions(result.clip_id)[result.frame]
    except (KeyError, IndexError):
        return None
    return {"azimuth_deg": float(result.azimuth_deg), "elevation_deg": float(result.elevation_deg),
            "yaw_deg": math.degrees(heading(ref))}


class ResultBlocks(QObject):
    """Adds chosen results to the sequence.

    Parameters
    ----------
    results_model : ResultsModel
        Where the selected result is (:meth:`add_selected`).
    pose_panel : PosePanel
        Its ``result`` and ``window()`` (the before / after the person set) are used when it
        shows the result added.
    sequence : SequenceModel
    animation : AnimationPanel
        Starts playing when a block is added.
    live : LiveQuery
        ``link(result)``: the query and rank that found a result.
    forensic : ForensicController
        Its ``kept_settings["camera"]`` is the project's render camera.
    library : callable () -> Library
        The library shown (the window may switch it).
    audit : callable (action: str, params: dict) -> None
    parent : QObject, optional

    Signals
    -------
    message(str, int)
        A status line and how long to show it (ms).
    """

    message = pyqtSignal(str, int)

    def __init__(self, *, results_model, pose_panel, sequence, animation, live, forensic,
                 library: Callable[[], object], audit: Callable[[str, dict], None],
                 parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.results_model = results_model
        self.pose_panel = pose_panel
        self.sequence = sequence
        self.animation = animation
        self.live = live
        self.forensic = forensic
        self.library = library
        self.audit = audit

    def add_selected(self) -> None:
        """Add the selected result's window (the pose panel's before / after) to the sequence."""
        r = self.results_model.selected_result
        if r is None:
            self.message.emit("No result selected", 5000)
            return
        self.add_result(r)

    def add_result(self, result) -> None:
        """Add ``result``'s window: the pose panel's when it shows this result, else the result's own."""
        shown = self.pose_panel.result
        if shown is not None and shown.clip_id == result.clip_id and shown.frame == result.frame:
            lo, hi = self.pose_panel.window()
        else:
            lo, hi = result.window()
        self.add_window(result, lo, hi)

    def add_window(self, result, lo: int, hi: int) -> None:
        """Add frames ``lo..hi`` of ``result``'s clip as a block (its link and camera kept)."""
        link = self.live.link(result)
        self.audit("result.chosen", {"result": result.record(), "from_frame": int(lo), "to_frame": int(hi),
                                     "link": link})
        camera = estimated_camera(self.library(), result)
        b = self.sequence.append(result.clip_id, result.source, lo, hi, result.fps, result.frame,
                                 n_source_frames=result.n_frames, camera=camera, link=link)
        if camera is not None:
            self.forensic.kept_settings["camera"] = {
                "azimuth_deg": world_azimuth_deg(camera["azimuth_deg"], camera["yaw_deg"]),
                "elevation_deg": camera["elevation_deg"], "distance_m": RENDER_DISTANCE_M}
        self.message.emit(f"Added {Path(b.source).name} frames {lo}..{hi} to the sequence", 5000)
        if not self.animation.playing:
            self.animation.set_playing(True)
