"""What a composition produces: the composed motion, where every frame came from, and the reports.

:class:`Composed` is the result of :func:`sketchanim.core.compose.compose`: the canonical motion
with its :class:`FrameProvenance` (per frame: kind, sources, source frames, weights), the
:class:`SourceRef` of every clip used, a :class:`BlendReport` per blend and a
:class:`PlacementReport` per placement. :func:`provenance_document` writes the
``sketchanim.provenance/1`` document of FORMATS.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from dataclasses import replace as _replace
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from .skeleton import Motion, forward_kinematics
from .timeline import Join, Layout, RetrievedOnlyError, Timeline

PROVENANCE_FORMAT = "sketchanim.provenance/1"
KINDS = ("retrieved", "blend", "interpolated", "resampled")
RETRIEVED, BLEND, INTERPOLATED, RESAMPLED = range(4)
# How later blocks get their bones (:func:`sketchanim.core.compose.compose` ``bone_lengths``):
# posed on the first block's offsets, or each on its own clip's.
BONE_LENGTHS = ("common", "own")
# A placement this close to where the match pivot puts a block needs no synthesised frame to
# join it (about one frame of walking at 120 fps); further off, retrieved-only mode refuses it.
PLACEMENT_TOLERANCE_M = 0.01
PLACEMENT_TOLERANCE_DEG = 1.0


@dataclass(frozen=True)
class SourceRef:
    """One source of a composition: ``key`` is its name in the provenance (``"s1"``, ...)."""

    key: str
    clip_id: int | None
    path: str | None


@dataclass(frozen=True, eq=False)
class FrameProvenance:
    """Where each composed frame came from, as padded arrays.

    Attributes
    ----------
    kind : int8 array [F]
        Index into :data:`KINDS`.
    source : int32 array [F, K]
        Index into the composition's ``sources`` of each input, -1 for padding.
    frame : int32 array [F, K]
        0-based source frame of each input (its own rate).
    weight : float array [F, K]
        Weight of each input; the weights of a frame sum to 1.
    """

    kind: np.ndarray
    source: np.ndarray
    frame: np.ndarray
    weight: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    def kind_name(self, i: int) -> str:
        return KINDS[int(self.kind[i])]

    def inputs(self, i: int) -> list[tuple[int, int, float]]:
        """``[(source index, frame, weight), ...]`` of frame ``i``, duplicates merged, by weight."""
        acc: dict[tuple[int, int], float] = {}
        for s, f, w in zip(self.source[i], self.frame[i], self.weight[i]):
            if s >= 0 and w > 0:
                acc[(int(s), int(f))] = acc.get((int(s), int(f)), 0.0) + float(w)
        return sorted(((s, f, w) for (s, f), w in acc.items()), key=lambda t: (-t[2], t[0], t[1]))


@dataclass(frozen=True, eq=False)
class BlendReport:
    """One blend (an overlap or a nested block) and its foot sliding.

    Attributes
    ----------
    join : Join
    frames : tuple of int
        ``(first, last)`` composed frames blended.
    contact_frames : int array [2]
        Frames where the left / right foot is in contact in both inputs.
    sliding_plain, sliding_locked : float arrays [2]
        Mean horizontal foot speed (m/s) over those frames, plain blending vs with foot
        locking (NaN for a foot with none; equal when locking is off).
    """

    join: Join
    frames: tuple[int, int]
    contact_frames: np.ndarray
    sliding_plain: np.ndarray
    sliding_locked: np.ndarray


class PlacementSynthesisError(RetrievedOnlyError):
    """Retrieved-only and a placement the block before cannot reach without synthesised
    frames; ``report`` is its :class:`PlacementReport`."""

    def __init__(self, message: str, report: "PlacementReport"):
        super().__init__(message)
        self.report = report


@dataclass(frozen=True)
class BlockPlacement:
    """Where the subject is at the first frame of block ``block`` (listed order).

    Attributes
    ----------
    block : int
    position : (float, float)
        Root's horizontal position ``(x, z)``, metres.
    facing_deg : float
        Heading about +Y (0 faces +Z, 90 faces +X: :func:`sketchanim.core.quat.yaw`).

    Any object with these three attributes can be given to :func:`compose`
    (``sketchanim.storage.scene.Placement`` is one).
    """

    block: int
    position: tuple[float, float]
    facing_deg: float


@dataclass(frozen=True)
class PlacementReport:
    """How one placement was honoured by :func:`compose` (metres, degrees; world of the composition).

    Attributes
    ----------
    block, frame : int
        The placed block (listed order) and its first composed frame.
    join : str
        Kind of the join into the block (``adjacent``, ``gap``, ``overlap``, ``nested``), or
        ``first`` for the first block in time.
    anchor : bool
        The earliest placed block: the frames before it were moved and turned with it.
    stated_position, stated_facing_deg
        The placement.
    achieved_position, achieved_facing_deg
        The block's first frame as placed (root ``(x, z)``, heading).
    pivot_position, pivot_facing_deg : or None
        Where the match pivot would have put that frame (None for the first block in time).
    offset_m, offset_deg : float
        Stated minus pivot (distance, wrapped angle): what the join into the block absorbs
        (0 for an anchor: the frames before it move with it).
    absorbed_by : (int, int) or None
        Composed frames synthesised at the join that absorb the offset (gap or overlap);
        None when none (first block, anchor with nothing before, adjacent join).
    """

    block: int
    frame: int
    join: str
    anchor: bool
    stated_position: tuple[float, float]
    stated_facing_deg: float
    achieved_position: tuple[float, float]
    achieved_facing_deg: float
    pivot_position: tuple[float, float] | None
    pivot_facing_deg: float | None
    offset_m: float
    offset_deg: float
    absorbed_by: tuple[int, int] | None

    @property
    def needs_synthesis(self) -> bool:
        """Whether joining this placement to the block before it needs synthesised frames
        (beyond :data:`PLACEMENT_TOLERANCE_M` / :data:`PLACEMENT_TOLERANCE_DEG` of the pivot)."""
        return (not self.anchor and self.join != "first"
                and (self.offset_m > PLACEMENT_TOLERANCE_M or abs(self.offset_deg) > PLACEMENT_TOLERANCE_DEG))

    @property
    def jumps(self) -> bool:
        """An adjacent join that cannot absorb the offset: the animation jumps at ``frame``."""
        return self.join == "adjacent" and self.needs_synthesis

    def scaled(self, ratio: float) -> "PlacementReport":
        """Positions and distances times ``ratio`` (a calibration's root scale); angles kept."""
        def sc(p):
            return None if p is None else (float(p[0]) * ratio, float(p[1]) * ratio)

        return _replace(self, stated_position=sc(self.stated_position), achieved_position=sc(self.achieved_position),
                        pivot_position=sc(self.pivot_position), offset_m=self.offset_m * ratio)

    def describe(self) -> str:
        """One line for messages and the report."""
        s = (f"block {self.block} placed at ({self.stated_position[0]:.3f}, {self.stated_position[1]:.3f}) m "
             f"facing {self.stated_facing_deg:.1f} deg")
        if self.join == "first":
            return s + " (the first block)"
        if self.anchor:
            return s + " (the anchor: the frames before it are moved and turned with it)"
        s += (f", {self.offset_m:.3f} m and {self.offset_deg:+.1f} deg from where the match pivot puts it after "
              f"the block before")
        if self.absorbed_by is not None:
            return s + f"; absorbed by the {self.join} frames {self.absorbed_by[0]}-{self.absorbed_by[1]}"
        if self.jumps:
            return s + f"; the join is adjacent, so the animation jumps at frame {self.frame}"
        return s


@dataclass(frozen=True)
class BlockAlignment:
    """The root alignment :func:`~sketchanim.core.compose.compose` gave one block.

    A point ``p`` of the block's clip (canonical world, metres, ``root`` its frame's root
    position) lands at ``R_y(yaw_rad) (p + (root_scale - 1) root) + translation`` in the
    composition, before foot locking and any calibration: the clip's root translation is
    scaled by ``root_scale`` (1 with ``bone_lengths="own"``, the ratio of leg lengths to the
    first block's with ``"common"``), then the block is turned about +Y and moved.

    Attributes
    ----------
    block : int
        Listed order in the timeline.
    yaw_rad : float
        Turn about +Y, radians.
    translation : (float, float, float)
        Move after the turn, metres (its Y is 0 unless a placement's anchor moved it).
    root_scale : float
    """

    block: int
    yaw_rad: float
    translation: tuple[float, float, float]
    root_scale: float = 1.0

    def apply(self, points: np.ndarray, root: np.ndarray) -> np.ndarray:
        """``points [F, J, 3]`` of the clip (with their frames' ``root [F, 3]``) as the
        composition placed them (see the class docstring)."""
        p = np.asarray(points, dtype=np.float64) + (self.root_scale - 1.0) * np.asarray(root, dtype=np.float64)[:, None]
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        r = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        return p @ r.T + np.asarray(self.translation, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Composed:
    """A composed animation.

    Attributes
    ----------
    motion : Motion
        Canonical motion (18 joints, the first block's clip offsets, metres, Y up) at the
        composition's frame rate; with ``bone_lengths == "own"`` its ``translations`` carry
        every frame's own bones.
    provenance : FrameProvenance
        One entry per frame of ``motion``.
    sources : tuple of SourceRef
        In order of first use in time.
    timeline : Timeline
    layout : Layout
        Frames of every block and the joins.
    contacts : bool array [F, 2]
        Foot contacts (left, right) of the composed frames.
    blends : tuple of BlendReport
    placements : tuple of PlacementReport
        One per placement given, in time order of their blocks.
    motions, foot_lock, cache
        What it was composed with (so that it can be composed again with other placements:
        ``compose(c.timeline, c.motions, foot_lock=c.foot_lock, cache=c.cache, placements=...)``).
    refusal : str or None
        Set by a caller that composed a ``retrieved_only`` timeline relaxed, to show it: why
        it must not be exported (:func:`sketchanim.storage.export.export` refuses it).
    bone_lengths : str
        ``"common"`` or ``"own"`` (:data:`BONE_LENGTHS`): what it was composed with.
    alignments : tuple of BlockAlignment
        One per block, in listed order.
    """

    motion: Motion
    provenance: FrameProvenance
    sources: tuple[SourceRef, ...]
    timeline: Timeline
    layout: Layout
    contacts: np.ndarray
    blends: tuple[BlendReport, ...]
    placements: tuple[PlacementReport, ...] = ()
    motions: Any = field(default=None, repr=False)
    foot_lock: bool = True
    cache: dict | None = field(default=None, repr=False)
    refusal: str | None = None
    bone_lengths: str = "common"
    alignments: tuple[BlockAlignment, ...] = ()

    @property
    def fps(self) -> float:
        return self.motion.fps

    @property
    def n_frames(self) -> int:
        return self.motion.n_frames

    @cached_property
    def positions(self) -> np.ndarray:
        """World joint positions ``[F, 18, 3]`` (metres, Y up)."""
        return forward_kinematics(self.motion)[1]

    def bone_lengths_line(self) -> str:
        """One line on the bones the blocks were posed on (what ``sketchanim export`` prints):
        with ``"common"``, every block whose clip has other bone offsets than the first block's
        is named with its stature ratio and its root translation scale."""
        from .snapshots import stature

        first = self.layout.order[0]
        if self.bone_lengths == "own":
            return ("bone lengths: own (every block keeps its own clip's bones, as per-frame joint translations; "
                    "no block re-proportioned)")

        def skel(k):
            b = self.timeline.blocks[k]
            m = self.motions(b) if callable(self.motions) and not isinstance(self.motions, Mapping) else self.motions[b.key]
            return m.skeleton.offsets

        scale = {a.block: a.root_scale for a in self.alignments}
        changed = []
        try:
            base = skel(first)
            offs = [skel(k) for k in range(len(self.timeline.blocks))]
        except (KeyError, TypeError):  # composed without its motions: the root scales alone
            offs = None
        for k in range(len(self.timeline.blocks)):
            if offs is None:
                if abs(scale.get(k, 1.0) - 1.0) > 1e-12:
                    changed.append(f"block {k} (root translation x{scale[k]:.3f})")
                continue
            if k == first or np.array_equal(offs[k][1:], base[1:]):
                continue
            changed.append(f"block {k} x{stature(offsets=base) / stature(offsets=offs[k]):.3f} in stature"
                           f" (root translation x{scale.get(k, 1.0):.3f})")
        return (f"bone lengths: common (every block posed on block {first}'s bones; "
                + ("re-proportioned: " + ", ".join(changed) if changed else "no block re-proportioned") + ")")

    def per_frame(self) -> list[dict]:
        """The ``per_frame`` list of ``sketchanim.provenance/1``."""
        keys = [s.key for s in self.sources]
        out = []
        p = self.provenance
        for i in range(len(p)):
            kind = p.kind_name(i)
            ins = p.inputs(i)
            if kind == "retrieved":
                s, f, _ = ins[0]
                out.append({"i": i, "kind": kind, "source": keys[s], "frame": f})
            else:
                out.append({"i": i, "kind": kind, "inputs": [[keys[s], f, w] for s, f, w in ins]})
        return out


def provenance_document(
    composed: Composed,
    *,
    software: Mapping[str, str] | None = None,
    database: Mapping[str, Any] | None = None,
    source_info: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict:
    """The ``sketchanim.provenance/1`` document of a composition.

    Parameters
    ----------
    composed : Composed
    software : {"name": ..., "version": ...}
        What wrote it (core does not know the package version: the caller passes it).
    database : {"path": ..., "sha256": ...}, optional
    source_info : mapping source key (``"s1"``) -> extra fields (``"sha256"``, ...), optional
    """
    sources = {}
    for s in composed.sources:
        entry: dict[str, Any] = {"path": s.path, "sha256": None, "clip_id": s.clip_id}
        entry.update(dict((source_info or {}).get(s.key, {})))
        sources[s.key] = entry
    doc: dict[str, Any] = {
        "format": PROVENANCE_FORMAT,
        "fps": composed.fps,
        "frames": composed.n_frames,
        "software": dict(software) if software else {"name": "sketchanim", "version": "unknown"},
    }
    if database is not None:
        doc["database"] = dict(database)
    doc["sources"] = sources
    doc["per_frame"] = composed.per_frame()
    return doc
