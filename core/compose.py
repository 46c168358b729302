"""A timeline evaluated into one canonical motion, with where every frame came from.

:func:`compose` walks the blocks of a :class:`~sketchanim.core.timeline.Timeline` in time order
on the grid of :meth:`~sketchanim.core.timeline.Timeline.layout` (the first block's frame rate):

1. **Realise** each block at the composition rate: its window played over its frame count.
   A block at its natural speed and the composition's rate copies its source frames
   (``retrieved``); any other is ``resampled``: composed frame ``k`` of ``m`` shows source
   position ``from + k (n - 1) / (m - 1)``, joint rotations slerped and the root lerped
   between the two source frames around it. Bones (``bone_lengths``): with ``"common"``
   every block is posed on the composition's skeleton (the first block's clip offsets); a
   clip with other bone lengths has its root translation scaled by the ratio of leg lengths,
   so its feet stay on the floor. With ``"own"`` every block keeps its own clip's bones as
   per-frame local joint translations (lerped where rotations are slerped) and its root
   unscaled: a retrieved frame is then its clip's frame only moved and turned, and the
   composition's ``motion.translations`` carry every frame's bones.
2. **Align** ("match pivot"): the first block keeps its root (turned by its ``yaw_deg`` about
   its first frame's root). Every later block is turned about the vertical axis and moved in
   the horizontal plane (its height stays the source's) so that at the join its root heading
   (:func:`sketchanim.core.quat.yaw` of the root rotation) plus its ``yaw_deg`` and its
   horizontal root position equal the previous motion's: at the first frame of an overlap,
   the stream's frame at that time; across a gap (or between adjacent blocks), the stream's
   last frame carried on by the mean of the two ends' velocities (root velocity and heading
   rate, each averaged over :data:`VELOCITY_WINDOW_S`) for the gap's duration. A *split*
   (an adjacent block that plays the previous block's source on from the next source frame,
   both at their own rate, with no turn of its own (``yaw_deg`` 0 or whole turns) and no
   placement) keeps the previous block's turn and move, so it continues its source exactly.

   **Placements** (``placements``: where the subject stood in a scene) override the pivot. A
   placement refers to the block's *first frame* (source frame ``from_frame``, the block's
   first sample): the block is turned about +Y and moved on the ground, rigidly, so that at
   that frame its root is at the stated ``(x, z)`` and its heading is ``facing_deg`` (its
   ``yaw_deg`` is then not used; its height stays the source's). The earliest placed block in
   time is the *anchor*: every frame composed before it (the unplaced blocks leading to it and
   their joins) is turned and moved rigidly with it, so nothing before it jumps. Any later
   placed block lands where it is placed whatever the stream before it did: the join into it
   absorbs the difference between the placement and where the pivot would have put it
   (:class:`PlacementReport` ``offset_m`` / ``offset_deg``): a gap is interpolated towards the
   placed block (step 3; its frames are ``interpolated``), an overlap is blended (``blend``),
   and an adjacent join has no frame to absorb it, so the animation jumps there (reported, and
   with ``timeline.retrieved_only`` an offset above :data:`PLACEMENT_TOLERANCE_M` /
   :data:`PLACEMENT_TOLERANCE_DEG` raises :class:`RetrievedOnlyError`: honouring it would need
   synthesised frames). Blocks after a placed one follow it by the pivot.
3. **Join**: an overlap is blended frame by frame, ``w = smoothstep((j + 1) / (L + 1))`` over its
   ``L`` frames, slerp per joint and lerp of the root; a block lying inside the stream is
   blended in and out (``w`` rises to the middle and falls); a gap of ``G`` frames is
   interpolated between the stream's last frame and the block's first: slerp per joint at
   ``s = g / (G + 1)``, root by a cubic Hermite curve with the two ends' velocities.
4. **Foot locking** (:mod:`sketchanim.core.footlock`, on by default): in each blend, where a foot
   is in contact in both inputs it is held still by two-bone IK; foot sliding is measured
   with and without it (:class:`BlendReport`).

The turn and move given to each block are kept (:class:`BlockAlignment`, in
:attr:`Composed.alignments`), so that a block's frames can be compared with its source.

Provenance is kept per composed frame (:class:`FrameProvenance`); :func:`provenance_document`
turns it into the ``sketchanim.provenance/1`` document of FORMATS.md. The result types
(:class:`Composed`, the provenance and the reports) are in :mod:`sketchanim.core.composed`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from . import footlock, quat
from .composed import (
    BLEND,
    BONE_LENGTHS,
    INTERPOLATED,
    KINDS,
    PLACEMENT_TOLERANCE_DEG,
    PLACEMENT_TOLERANCE_M,
    PROVENANCE_FORMAT,
    RESAMPLED,
    RETRIEVED,
    BlendReport,
    BlockAlignment,
    BlockPlacement,
    Composed,
    FrameProvenance,
    PlacementReport,
    PlacementSynthesisError,
    SourceRef,
    provenance_document,
)
from .skeleton import N_CANONICAL, Motion, Skeleton, forward_kinematics
from .snapshots import stature as _stature
from .timeline import Block, Timeline, TimelineError, plays_retrieved, same_rate

__all__ = [
    "compose",
    "Composed",
    "FrameProvenance",
    "SourceRef",
    "BlendReport",
    "BlockAlignment",
    "BlockPlacement",
    "BONE_LENGTHS",
    "PlacementReport",
    "PlacementSynthesisError",
    "PLACEMENT_TOLERANCE_M",
    "PLACEMENT_TOLERANCE_DEG",
    "KINDS",
    "PROVENANCE_FORMAT",
    "VELOCITY_WINDOW_S",
    "provenance_document",
    "smoothstep",
]

# Root velocity and heading rate at a join are averaged over this long: a walk's pelvis sways
# about +-8 degrees per step, so an instantaneous rate would turn a long gap into a curve.
VELOCITY_WINDOW_S = 0.25


def smoothstep(u):
    """``3u^2 - 2u^3`` of ``u`` clipped to [0, 1] (the blend's ease curve)."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


# --------------------------------------------------------------------------------------------
# Composition


@dataclass
class _Piece:
    """A block realised at the composition rate (before alignment)."""

    rot: np.ndarray  # [m, 18, 4]
    root: np.ndarray  # [m, 3]
    kind: int
    src: int
    frames: np.ndarray  # [m, 2] source frames around each composed frame
    weights: np.ndarray  # [m, 2]
    contacts: np.ndarray  # [m, 2]
    floor: float
    trans: np.ndarray | None = None  # [m, 18, 3] local joint translations ("own" bone lengths)


def _leg_height(sk: Skeleton) -> float:
    """Rest height of the pelvis above the lower foot joint."""
    rest = sk.rest_positions()
    return float(rest[0, 1] - min(rest[14, 1], rest[17, 1]))


def _qy(theta) -> np.ndarray:
    """Rotation(s) about +Y by ``theta`` radians ``[..., 4]``."""
    theta = np.asarray(theta, dtype=np.float64)
    out = np.zeros(theta.shape + (4,))
    out[..., 0] = np.cos(theta / 2)
    out[..., 2] = np.sin(theta / 2)
    return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class _Resolver:
    def __init__(self, motions):
        self.motions = motions
        self.cache: dict[Any, Motion] = {}

    def __call__(self, block: Block) -> Motion:
        key = block.key
        if key not in self.cache:
            if callable(self.motions) and not isinstance(self.motions, Mapping):
                m = self.motions(block)
            else:
                try:
                    m = self.motions[key]
                except KeyError:
                    raise TimelineError(f"no motion given for {block.describe()}") from None
            if not isinstance(m, Motion) or m.skeleton.n_joints != N_CANONICAL:
                raise TimelineError(f"{block.describe()}: needs a canonical Motion (18 joints)")
            self.cache[key] = m
        m = self.cache[key]
        if not same_rate(m.fps, block.fps):
            raise TimelineError(f"{block.describe()}: the block says {block.fps:g} fps but its clip runs at {m.fps:g} fps")
        if block.to_frame >= m.n_frames:
            raise TimelineError(
                f"{block.describe()}: to_frame {block.to_frame} is past the clip's last frame {m.n_frames - 1}"
            )
        return m


def compose(
    timeline: Timeline,
    motions: Mapping[int | str, Motion] | Callable[[Block], Motion],
    *,
    foot_lock: bool = True,
    cache: dict | None = None,
    placements: Iterable[Any] = (),
    bone_lengths: str | None = None,
) -> Composed:
    """Evaluate ``timeline`` into one motion (see the module docstring for the method).

    Parameters
    ----------
    timeline : Timeline
    motions : mapping or callable
        The canonical :class:`Motion` of each block's clip, keyed by :attr:`Block.key`
        (``clip_id``, else ``source``), or a function ``block -> Motion``.
    foot_lock : bool
        Hold planted feet still through blends (two-bone IK).
    cache : dict, optional
        Keeps per-clip results (each clip's floor height, from the forward kinematics of the
        whole clip) between calls: pass the same dict when composing again after an edit.
    placements : iterable of BlockPlacement (or objects with ``block``, ``position``, ``facing_deg``)
        Where blocks start in the scene (see the module docstring, step 2); at most one per block.
    bone_lengths : {"common", "own"} or None
        None: ``"own"`` when the first block's clip Motion carries ``translations`` (as
        :func:`sketchanim.storage.sequence.clip_motions` gives them for ``"own"``, so that a
        composition composed again from its ``motions`` keeps its mode), else ``"common"``.
        ``"common"``: every block is posed on the first block's bone offsets (its root
        translation scaled by the ratio of leg lengths). ``"own"``: every block keeps its own
        clip's bones as per-frame local joint translations (the clip Motion's
        ``translations`` when it carries them, e.g. from
        :func:`sketchanim.core.retarget.with_positions`, else its skeleton's offsets), and its
        root is not scaled: a retrieved frame is its source frame only moved and turned.

    Raises
    ------
    RetrievedOnlyError
        ``timeline.retrieved_only`` and a join or block needs synthesised frames, or (its
        subclass :class:`PlacementSynthesisError`) a placement lies beyond the tolerance from
        where the pivot puts its block (:attr:`PlacementReport.needs_synthesis`).
    TimelineError
        An empty timeline, a missing motion, a window past its clip's end, a placement of a
        block the timeline does not have (or two of one block).
    """
    if bone_lengths is not None and bone_lengths not in BONE_LENGTHS:
        raise TimelineError(f"bone_lengths must be one of {', '.join(BONE_LENGTHS)}, got {bone_lengths!r}")
    timeline.check()
    lay = timeline.layout()
    placed = _placements(placements, len(timeline.blocks))
    fps = lay.fps
    resolve = _Resolver(motions)
    blocks = timeline.blocks
    first = blocks[lay.order[0]]
    skel = resolve(first).skeleton
    if bone_lengths is None:
        bone_lengths = "own" if resolve(first).translations is not None else "common"
    own = bone_lengths == "own"
    height = _stature(offsets=skel.offsets)
    leg = _leg_height(skel)

    # Sources in order of first use in time.
    src_index: dict[tuple, int] = {}
    sources: list[SourceRef] = []
    for k in lay.order:
        b = blocks[k]
        ident = (b.clip_id, b.source)
        if ident not in src_index:
            src_index[ident] = len(sources)
            sources.append(SourceRef(f"s{len(sources) + 1}", b.clip_id, b.source))

    floors: dict[Any, tuple[float, float]] = {} if cache is None else cache.setdefault("floors", {})
    skel_id = b"own" if own else skel.offsets.tobytes()
    ratios: dict[int, float] = {}

    def clip_translations(m: Motion, idx) -> np.ndarray:
        """Local joint translations ``[len(idx), 18, 3]`` of clip ``m`` at frames ``idx``."""
        if m.translations is not None:
            return np.array(m.translations[idx])
        return np.broadcast_to(np.asarray(m.skeleton.offsets, dtype=np.float64), (len(idx), N_CANONICAL, 3)).copy()

    def realise(k: int, count: int) -> _Piece:
        b = blocks[k]
        m = resolve(b)
        ratio = 1.0
        if not own and not np.array_equal(m.skeleton.offsets[1:], skel.offsets[1:]):
            ratio = leg / max(_leg_height(m.skeleton), 1e-9)
        ratios[k] = ratio
        fkey = (b.key, m.n_frames, skel_id)
        if fkey not in floors:
            full = m if own else Motion(skel, m.rotations, m.root_positions * ratio, m.fps)
            floors[fkey] = (footlock.floor_height(forward_kinematics(full)[1]), ratio)
        n = b.n_frames
        retrieved = plays_retrieved(b, count, fps)
        if retrieved:
            idx = np.arange(b.from_frame, b.to_frame + 1)
            rot = quat.normalize(np.array(m.rotations[idx]))
            root = np.array(m.root_positions[idx]) * ratio
            frames = np.stack([idx, idx], axis=1)
            weights = np.stack([np.ones(n), np.zeros(n)], axis=1)
            kind = RETRIEVED
            trans = clip_translations(m, idx) if own else None
        else:
            u = b.from_frame + (np.arange(count) * ((n - 1) / (count - 1)) if count > 1 else np.zeros(1))
            lo = np.minimum(np.floor(u + 1e-9).astype(np.int64), b.to_frame)
            hi = np.minimum(lo + 1, b.to_frame)
            f = np.clip(u - lo, 0.0, 1.0)
            f = np.where(f < 1e-9, 0.0, f)
            ra = quat.normalize(np.asarray(m.rotations[lo]))
            rb = quat.normalize(np.asarray(m.rotations[hi]))
            rot = quat.slerp(ra, rb, f[:, None])
            root = (m.root_positions[lo] * (1 - f)[:, None] + m.root_positions[hi] * f[:, None]) * ratio
            frames = np.stack([lo, hi], axis=1)
            weights = np.stack([1 - f, f], axis=1)
            kind = RESAMPLED
            trans = None
            if own:
                trans = clip_translations(m, lo) * (1 - f)[:, None, None] + clip_translations(m, hi) * f[:, None, None]
        # Motion freezes the arrays it is given: hand it copies, the piece is turned in place.
        pos = forward_kinematics(Motion(skel, rot.copy(), root.copy(), fps, None if trans is None else trans.copy()))[1]
        floor = floors[fkey][0]
        contacts = footlock.detect_contacts(pos, fps, height, floor)
        return _Piece(rot, root, kind, src_index[(b.clip_id, b.source)], frames, weights, contacts, floor, trans)

    F = lay.n_frames
    rot = np.zeros((F, N_CANONICAL, 4))
    root = np.zeros((F, 3))
    trans = np.zeros((F, N_CANONICAL, 3)) if own else None
    contacts = np.zeros((F, 2), dtype=bool)
    floor = np.zeros(F)
    kind = np.zeros(F, dtype=np.int8)
    inputs: list[list[tuple[int, int, float]]] = [[] for _ in range(F)]
    blends: list[BlendReport] = []

    def place(piece: _Piece, f0: int, j0: int = 0) -> None:
        m = len(piece.rot)
        sl = slice(f0, f0 + m - j0)
        rot[sl] = piece.rot[j0:]
        root[sl] = piece.root[j0:]
        if own:
            trans[sl] = piece.trans[j0:]
        contacts[sl] = piece.contacts[j0:]
        floor[sl] = piece.floor
        kind[sl] = piece.kind
        for j in range(j0, m):
            inputs[f0 + j - j0] = [
                (piece.src, int(piece.frames[j, c]), float(piece.weights[j, c])) for c in range(2) if piece.weights[j, c] > 0
            ]

    def rate(rt: np.ndarray, rr: np.ndarray, at_end: bool) -> tuple[np.ndarray, float]:
        """Root velocity [3] (m/s) and heading rate (rad/s) at one end of a run of frames."""
        w = min(len(rr) - 1, max(1, int(round(VELOCITY_WINDOW_S * fps))))
        if w < 1:
            return np.zeros(3), 0.0
        a, b = (len(rr) - 1 - w, len(rr) - 1) if at_end else (0, w)
        yaws = np.unwrap(quat.yaw(rt[a : b + 1, 0]))
        return (rr[b] - rr[a]) * fps / w, float(yaws[-1] - yaws[0]) * fps / w

    def turn(piece: _Piece, theta: float, d: np.ndarray) -> None:
        q = _qy(theta)
        piece.rot[:, 0] = quat.mul(np.broadcast_to(q, piece.rot[:, 0].shape), piece.rot[:, 0])
        piece.root = quat.rotate(np.broadcast_to(q, piece.root.shape[:-1] + (4,)), piece.root) + d

    reports: list[PlacementReport] = []
    anchored = False
    # Per block (listed order): the turn about +Y (radians) and the move (metres) that took its
    # realised root to the composition's, as [theta, d].
    align: dict[int, list] = {}

    def placement_turn(piece: _Piece, p) -> tuple[float, np.ndarray]:
        """(theta, d) that put ``piece``'s first frame at placement ``p``."""
        theta_q = math.radians(p.facing_deg) - float(quat.yaw(piece.rot[0, 0]))
        r0 = quat.rotate(_qy(theta_q), piece.root[0])
        return theta_q, np.array([p.position[0] - r0[0], 0.0, p.position[1] - r0[2]])

    def report(k: int, p, piece: _Piece, join: str, anchor: bool, pivot, absorbed) -> None:
        """After ``piece`` was turned by its placement ``p``."""
        achieved = (float(piece.root[0, 0]), float(piece.root[0, 2]))
        facing = math.degrees(float(quat.yaw(piece.rot[0, 0])))
        if pivot is None or anchor:
            off_m, off_deg = 0.0, 0.0
        else:
            off_m = math.hypot(p.position[0] - pivot[0][0], p.position[1] - pivot[0][1])
            off_deg = (p.facing_deg - pivot[1] + 180.0) % 360.0 - 180.0
        reports.append(PlacementReport(
            k, int(lay.first[k]), join, anchor, (float(p.position[0]), float(p.position[1])), float(p.facing_deg),
            achieved, facing, None if pivot is None else pivot[0], None if pivot is None else pivot[1],
            off_m, off_deg, absorbed))

    # The first block keeps its root, turned by its yaw_deg about its first frame's root (or
    # goes where it is placed).
    k0 = lay.order[0]
    piece = realise(k0, lay.count[k0])
    if k0 in placed:
        theta0, d0 = placement_turn(piece, placed[k0])
        turn(piece, theta0, d0)
        align[k0] = [theta0, d0]
        report(k0, placed[k0], piece, "first", True, None, None)
        anchored = True
    else:
        theta = math.radians(first.yaw_deg)
        c = np.array([piece.root[0, 0], 0.0, piece.root[0, 2]])
        turn(piece, theta, c - quat.rotate(_qy(theta), c))
        align[k0] = [theta, c - quat.rotate(_qy(theta), c)]
    place(piece, lay.first[k0])
    stream_end = lay.first[k0] + lay.count[k0] - 1

    for join in lay.joins:
        b = blocks[join.b]
        f0, m = lay.first[join.b], lay.count[join.b]
        piece = realise(join.b, m)
        yaw_n = float(quat.yaw(piece.rot[0, 0]))
        if _continues(join, blocks, lay, fps) and join.b not in placed and join.a in align:
            # A split: the same source on from the next frame at its own rate, not turned, not
            # placed. The previous block's alignment plays it on exactly (estimating one from
            # the two ends' velocities would turn and move it by the velocity noise).
            theta, d = float(align[join.a][0]), np.array(align[join.a][1], dtype=np.float64)
        elif join.kind in ("overlap", "nested"):
            ref_rot, ref_root = rot[f0, 0], root[f0]
            theta = float(quat.yaw(ref_rot)) - yaw_n + math.radians(b.yaw_deg)
            q = _qy(theta)
            d = ref_root - quat.rotate(q, piece.root[0])
        else:
            s0 = max(0, stream_end - int(round(VELOCITY_WINDOW_S * fps)))
            v_s, w_s = rate(rot[s0 : stream_end + 1], root[s0 : stream_end + 1], True)
            v_n, w_n = rate(piece.rot, piece.root, False)
            T = (f0 - stream_end) / fps
            theta = float(quat.yaw(rot[stream_end, 0])) + T * (w_s + w_n) / 2 - yaw_n + math.radians(b.yaw_deg)
            q = _qy(theta)
            target = root[stream_end] + T * (v_s + quat.rotate(q, v_n)) / 2
            d = target - quat.rotate(q, piece.root[0])
        d[1] = 0.0  # the height stays the source's
        p = placed.get(join.b)
        if p is not None:
            # A placement overrides the pivot (see the module docstring, step 2).
            r0 = quat.rotate(_qy(theta), piece.root[0]) + d
            pivot = ((float(r0[0]), float(r0[2])), math.degrees(float(_wrap(yaw_n + theta))))
            theta_q, d_q = placement_turn(piece, p)
            anchor = not anchored
            if anchor:
                # Everything composed so far moves with the anchor: turned by the difference
                # of the two turns about the pivot's first frame, then onto the placement.
                alpha = theta_q - theta
                qa = _qy(alpha)
                e = np.array([p.position[0], 0.0, p.position[1]]) - quat.rotate(qa, r0)
                e[1] = 0.0
                sl = slice(0, stream_end + 1)
                rot[sl, 0] = quat.mul(np.broadcast_to(qa, rot[sl, 0].shape), rot[sl, 0])
                root[sl] = quat.rotate(np.broadcast_to(qa, root[sl].shape[:-1] + (4,)), root[sl]) + e
                for a in align.values():  # the blocks composed so far moved with it
                    a[0], a[1] = a[0] + alpha, quat.rotate(qa, a[1]) + e
                anchored = True
            theta, d = theta_q, d_q
            turn(piece, _wrap(theta), d)
            align[join.b] = [_wrap(theta), d]
            absorbed = tuple(int(x) for x in join.frames) if join.kind != "adjacent" and not anchor else None
            report(join.b, p, piece, join.kind, anchor, pivot, absorbed)
            pr = reports[-1]
            if timeline.retrieved_only and pr.needs_synthesis:
                raise PlacementSynthesisError(
                    f"retrieved_only: block {join.b} is placed {pr.offset_m:.3f} m and {pr.offset_deg:+.1f} deg from "
                    f"where the match pivot puts it after block {join.a} ({join.describe()}, adjacent): honouring "
                    f"the placement needs synthesised frames to join them; remove block {join.b}'s placement "
                    "or allow synthesised frames", pr)
        else:
            turn(piece, _wrap(theta), d)
            align[join.b] = [_wrap(theta), d]

        if join.kind == "adjacent":
            place(piece, f0)
        elif join.kind == "gap":
            g0, g1 = join.frames
            G = g1 - g0 + 1
            T = (G + 1) / fps
            v_s, _ = rate(rot[max(0, stream_end - 1) : stream_end + 1], root[max(0, stream_end - 1) : stream_end + 1], True)
            v_n, _ = rate(piece.rot[:2], piece.root[:2], False)
            s = np.arange(1, G + 1) / (G + 1)
            rot[g0 : g1 + 1] = quat.slerp(rot[stream_end][None], piece.rot[0][None], s[:, None])
            if own:
                trans[g0 : g1 + 1] = (1 - s)[:, None, None] * trans[stream_end] + s[:, None, None] * piece.trans[0]
            p0, p1 = root[stream_end], piece.root[0]
            h00 = 2 * s**3 - 3 * s**2 + 1
            h10 = s**3 - 2 * s**2 + s
            h01 = -2 * s**3 + 3 * s**2
            h11 = s**3 - s**2
            root[g0 : g1 + 1] = h00[:, None] * p0 + h10[:, None] * T * v_s + h01[:, None] * p1 + h11[:, None] * T * v_n
            floor[g0 : g1 + 1] = (1 - s) * floor[stream_end] + s * piece.floor
            contacts[g0 : g1 + 1] = False
            kind[g0 : g1 + 1] = INTERPOLATED
            last_in = inputs[stream_end]
            first_in = [(piece.src, int(piece.frames[0, c]), float(piece.weights[0, c])) for c in range(2) if piece.weights[0, c] > 0]
            for g in range(G):
                inputs[g0 + g] = [(a, f, w * (1 - s[g])) for a, f, w in last_in] + [(a, f, w * s[g]) for a, f, w in first_in]
            place(piece, f0)
        else:
            a0, a1 = join.frames
            L = a1 - a0 + 1
            x = np.arange(1, L + 1) / (L + 1)
            w = smoothstep(x) if join.kind == "overlap" else smoothstep(1.0 - np.abs(2.0 * x - 1.0))
            sl = slice(a0, a1 + 1)
            b_rot = quat.slerp(rot[sl], piece.rot[:L], w[:, None])
            b_root = root[sl] * (1 - w)[:, None] + piece.root[:L] * w[:, None]
            b_trans = None
            if own:
                b_trans = trans[sl] * (1 - w)[:, None, None] + piece.trans[:L] * w[:, None, None]
            both = contacts[sl] & piece.contacts[:L]
            blended = Motion(skel, b_rot, b_root, fps, b_trans)
            plain_pos = forward_kinematics(blended)[1]
            sliding_plain = footlock.foot_sliding(plain_pos, both, fps)
            sliding_locked = sliding_plain
            if foot_lock and np.any(both):
                feet = plain_pos[:, list(footlock.FEET)]
                corr = footlock.lock_targets(feet, both, fps)
                active = np.any(np.abs(corr) > 1e-9, axis=-1)
                if np.any(active):
                    targets = feet.copy()
                    targets[..., 0] += corr[..., 0]
                    targets[..., 2] += corr[..., 1]
                    blended = footlock.apply_foot_targets(blended, targets, active)
                    sliding_locked = footlock.foot_sliding(forward_kinematics(blended)[1], both, fps)
            blends.append(BlendReport(join, (a0, a1), both.sum(axis=0), sliding_plain, sliding_locked))
            new_in = []
            for j in range(L):
                pin = [(piece.src, int(piece.frames[j, c]), float(piece.weights[j, c])) for c in range(2) if piece.weights[j, c] > 0]
                new_in.append([(a, f, v * (1 - w[j])) for a, f, v in inputs[a0 + j]] + [(a, f, v * w[j]) for a, f, v in pin])
            rot[sl] = blended.rotations
            root[sl] = b_root
            if own:
                trans[sl] = b_trans
            floor[sl] = (1 - w) * floor[sl] + w * piece.floor
            contacts[sl] = both
            kind[sl] = BLEND
            inputs[a0 : a1 + 1] = new_in
            if join.kind == "overlap" and m > L:
                place(piece, a1 + 1, L)
        stream_end = max(stream_end, f0 + m - 1)

    motion = Motion(skel, quat.normalize(rot), root, fps, trans)
    K = max(1, max(len(x) for x in inputs))
    src = np.full((F, K), -1, dtype=np.int32)
    frm = np.zeros((F, K), dtype=np.int32)
    wts = np.zeros((F, K))
    for i, ins in enumerate(inputs):
        for c, (a, f, w) in enumerate(ins):
            src[i, c], frm[i, c], wts[i, c] = a, f, w
    prov = FrameProvenance(kind, src, frm, wts)
    alignments = tuple(BlockAlignment(k, float(align[k][0]), tuple(float(v) for v in align[k][1]), float(ratios[k]))
                       for k in sorted(align))
    return Composed(motion, prov, tuple(sources), timeline, lay, contacts, tuple(blends), tuple(reports),
                    motions, bool(foot_lock), cache, bone_lengths=bone_lengths, alignments=alignments)


def _continues(join, blocks, lay, fps: float) -> bool:
    """True when ``join`` is adjacent and its block ``b`` plays block ``a``'s source on from
    the frame after ``a``'s last at ``a``'s rate, with no turn of its own (``yaw_deg`` a whole
    number of turns: 0, 360, ...):
    both blocks retrieved (their source at its own rate, one source frame per composed frame)
    and ``a`` the stream's last block."""
    if join.kind != "adjacent":
        return False
    a, b = blocks[join.a], blocks[join.b]
    if (a.clip_id, a.source) != (b.clip_id, b.source) or b.from_frame != a.to_frame + 1:
        return False
    if abs((b.yaw_deg + 180.0) % 360.0 - 180.0) > 1e-9:
        return False
    if lay.first[join.a] + lay.count[join.a] != lay.first[join.b]:
        return False
    return plays_retrieved(a, lay.count[join.a], fps) and plays_retrieved(b, lay.count[join.b], fps)


def _placements(placements: Iterable[Any], n_blocks: int) -> dict[int, BlockPlacement]:
    """Placements by block index, checked (finite numbers, an existing block, one per block)."""
    out: dict[int, BlockPlacement] = {}
    for p in placements or ():
        try:
            k = p.block
            pos = (float(p.position[0]), float(p.position[1]))
            facing = float(p.facing_deg)
        except (AttributeError, TypeError, IndexError, ValueError):
            raise TimelineError(f"a placement needs block, position (x, z) and facing_deg, got {p!r}") from None
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= int(k) < n_blocks:
            raise TimelineError(f"placement of block {k!r}: the timeline has {n_blocks} blocks")
        if not all(math.isfinite(v) for v in (*pos, facing)):
            raise TimelineError(f"placement of block {k}: position and facing must be finite numbers")
        if int(k) in out:
            raise TimelineError(f"block {k} is placed twice")
        out[int(k)] = BlockPlacement(int(k), pos, facing)
    return out
