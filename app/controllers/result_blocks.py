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

A block added after the last one starts a blend over that block's end by default
(:attr:`ResultBlocks.join`: ``"blend"``): it is placed to overlap the last block by
:func:`join_blend_s` (:mod:`sketchanim.core.joins`: 0.2 to 0.5 s from the two motions' speeds,
shorter for fast motion, lengthened up to 1 s where two poses far apart would otherwise make
joints faster than either motion), so the composition blends them; with ``"cut"`` (Sequence >
Join added results with a hard cut) it starts where the last block ends. Either way the block can be
dragged in the timeline afterwards.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
from PyQt6.QtCore import QObject, pyqtSignal

from sketchanim.app.views3d import heading
from sketchanim.core.camera import world_azimuth_deg
from sketchanim.core.joins import blend_length, fitted_blend_length, speed_window
from sketchanim.core.timeline import same_rate

__all__ = ["JOIN_MODES", "RENDER_DISTANCE_M", "ResultBlocks", "estimated_camera", "join_blend_s"]

JOIN_MODES = ("blend", "cut")  # how an added result meets the last block (ResultBlocks.join)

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


def join_blend_s(library, sequence, clip_id: int, from_frame: int, fps: float) -> float:
    """Seconds of blend for a block of clip ``clip_id`` starting at ``from_frame`` appended to
    ``sequence`` after its last block (``library``'s clip positions): 0 for an empty sequence
    and for a block that plays the last block's clip on from its next frame (end to end, the
    composition continues it exactly);
    :func:`~sketchanim.core.joins.fitted_blend_length` of the two clips when the last block plays
    its clip at its own rate and both run at ``fps``; else the speed rule
    (:func:`~sketchanim.core.joins.blend_length`, each side at the rate it plays). A clip the
    library does not hold (another library was opened) counts with the other side's speed."""
    if not len(sequence):
        return 0.0
    last = max(sequence.blocks, key=lambda b: b.end)
    if last.clip_id == clip_id and from_frame == last.to_frame + 1 and last.speed == 1.0 and same_rate(last.fps, fps):
        return 0.0  # the clip played on: end to end it continues exactly (core.compose, a split)

    def clip(cid):
        try:
            pos = library.clip_positions(cid)
        except (KeyError, IndexError, TypeError):
            return None
        return pos if len(pos) else None

    pa, pb = clip(last.clip_id), clip(clip_id)
    if pa is not None and pb is not None and last.speed == 1.0 and same_rate(last.fps, fps) \
            and last.to_frame < len(pa) and from_frame < len(pb):
        return fitted_blend_length(pa, last.to_frame, pb, from_frame, fps)
    prev = None if pa is None else speed_window(pa, last.to_frame, last.fps, before=True)
    nxt = None if pb is None else speed_window(pb, from_frame, fps, before=False)
    played = last.fps * last.speed  # a block played faster than its source moves faster
    if prev is None and nxt is None:
        return blend_length(np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), fps)
    if prev is None:
        prev, played = nxt, fps
    if nxt is None:
        nxt, fps = prev, played
    return blend_length(prev, nxt, played, fps)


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

    Attributes
    ----------
    join : {"blend", "cut"}
        How an added result meets the last block (see the module docstring); ``"blend"``.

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
        self.join = "blend"

    def set_join(self, mode: str) -> None:
        """How results added from now on meet the last block: ``"blend"`` or ``"cut"``."""
        if mode not in JOIN_MODES:
            raise ValueError(f"join must be one of {', '.join(JOIN_MODES)}, got {mode!r}")
        self.join = mode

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
        library = self.library()
        camera = estimated_camera(library, result)
        blend = join_blend_s(library, self.sequence, result.clip_id, lo, result.fps) if self.join == "blend" else 0.0
        b = self.sequence.append(result.clip_id, result.source, lo, hi, result.fps, result.frame,
                                 n_source_frames=result.n_frames, camera=camera, link=link, blend_s=blend)
        if camera is not None:
            self.forensic.kept_settings["camera"] = {
                "azimuth_deg": world_azimuth_deg(camera["azimuth_deg"], camera["yaw_deg"]),
                "elevation_deg": camera["elevation_deg"], "distance_m": RENDER_DISTANCE_M}
        joined = ""
        if len(self.sequence) > 1:
            end = max((x.end for x in self.sequence.blocks[:-1]), default=b.start)
            joined = f", blended over {end - b.start:.2f} s" if b.start < end - 1e-9 else ", hard cut"
        self.message.emit(f"Added {Path(b.source).name} frames {lo}..{hi} to the sequence{joined}", 5000)
        if not self.animation.playing:
            self.animation.set_playing(True)
