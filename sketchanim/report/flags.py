"""What a reviewer should look at in a composition: the report's ``flags`` (FORMATS.md, Provenance).

:func:`flags` measures a :class:`~sketchanim.core.composed.Composed` and returns one
``{"frames": [first, last], "kind": ..., "message": ...}`` per finding, in composed-frame
order (``frames`` is the composed range, inclusive). The rules and their thresholds:

``speed``
    A synthesised frame (blend, interpolated, resampled) where a joint moves faster than it
    does anywhere near the source frames the frame was made from. Joint speed is the central
    difference of the joint's world position (m/s); in the composition at its rate, in each
    input clip at the clip's own rate, posed on the composition's skeleton with its root
    scaled as :func:`~sketchanim.core.compose.compose` scales it (the ratio of leg lengths), so
    bone lengths do not count as speed. An input's neighbourhood is its source frame
    ±:data:`NEIGHBOURHOOD_S`; the reference of a frame is the largest speed of the joint over
    the neighbourhoods of all its inputs. A frame exceeds it when its speed is above
    :data:`SPEED_RATIO` times the reference *and* more than :data:`SPEED_MARGIN_M_S` above it
    (small excesses, such as a blend of two phases of one gait, are not flagged). One flag per
    run of synthesised frames of one kind and origin (a join's blend or interpolation, a
    resampled block): its message names the joint with the largest excess first (its peak
    speed, that frame, its inputs' figure), then every other exceeding joint with its own
    figures, fastest excess first; ``frames`` spans the exceeding frames of all of them.
``cut``
    An ``adjacent`` join (the next block's first frame follows the last frame before it: no
    blend, no interpolation) is a cut unless the block *continues* the frame before it: both
    frames retrieved from one source, the block's first frame the source frame after the one
    before (retrieved frames play their source at its own rate, one source frame per composed
    frame), and the two blocks' recorded alignments
    (:attr:`~sketchanim.core.composed.Composed.alignments`) equal: turns within
    :data:`CONTINUATION_DEG` and, applied to the block's first frame, every joint within
    :data:`CONTINUATION_M` of where the previous block's alignment puts it. A join that
    continues is still a cut when a joint's step across it (metres in one frame, every joint)
    is implausible: faster than :data:`JOINT_CEILING_M_S`, or above :data:`CUT_STEP_RATIO`
    times *and* more than :data:`CUT_STEP_MARGIN_M_S` above the larger of its steps the frame
    before and the frame after; unless the source itself makes that step between those two
    frames (within :data:`CONTINUATION_M`: a glitch of the capture, not of the composition).
    ``frames`` are the last frame before the join and the block's first frame; the message
    gives the pelvis jump over that one frame (metres and m/s), the pelvis speed the frame
    before, the fastest joint across the cut, the body's turn in that frame (the root heading,
    degrees), why the block does not continue (or the joints whose steps are implausible,
    with their steps either side).
``placement``
    A placement (:class:`~sketchanim.core.composed.PlacementReport`) that
    :attr:`~sketchanim.core.composed.PlacementReport.needs_synthesis`: ``frames`` are the
    frames that absorb it, or the two frames either side of the jump of an adjacent join.
``gap``
    A gap of ``G`` frames bridges ``T = (G + 1) / fps`` seconds between the last frame before
    and the first frame after it. It is flagged when the horizontal pelvis distance ``D``
    between those two frames needs a mean speed ``D / T`` above what the bordering motion can
    plausibly cover: ``min(GAP_SPEED_RATIO * v + GAP_SPEED_MARGIN_M_S, RUN_CEILING_M_S)``, ``v``
    the larger mean horizontal pelvis speed over :data:`BORDER_WINDOW_S` on either side; or
    when it lasts more than :data:`LONG_GAP_S`: an interpolation between two poses makes no
    steps, so over a long gap nothing moves as a person would (the message gives the feet's
    mean horizontal speed over it: how far they slide).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from sketchanim.core import quat
from sketchanim.core.compose import KINDS, Composed
from sketchanim.core.composed import BLEND, INTERPOLATED, RESAMPLED, RETRIEVED
from sketchanim.core.skeleton import (
    CANONICAL_NAMES,
    Motion,
    Skeleton,
    forward_kinematics,
)

__all__ = [
    "BORDER_WINDOW_S",
    "CONTINUATION_DEG",
    "CONTINUATION_M",
    "CUT_STEP_MARGIN_M_S",
    "CUT_STEP_RATIO",
    "GAP_SPEED_MARGIN_M_S",
    "GAP_SPEED_RATIO",
    "JOINT_CEILING_M_S",
    "LONG_GAP_S",
    "NEIGHBOURHOOD_S",
    "RULES",
    "RUN_CEILING_M_S",
    "SPEED_MARGIN_M_S",
    "SPEED_RATIO",
    "flags",
    "joint_speeds",
]

# Source frames within this many seconds either side of an input frame are its neighbourhood:
# about half a walking step, so a hand's swing through the used frames is in it.
NEIGHBOURHOOD_S = 0.25
# A synthesised joint speed is flagged above 1.2 x its inputs' and more than 0.5 m/s over them:
# either test alone flags a slow joint's noise (ratio) or a fast run's ordinary variation (margin).
SPEED_RATIO = 1.2
SPEED_MARGIN_M_S = 0.5
# A block continues the block before it when the two alignments agree within 1 degree and, at
# the block's first frame, 1 cm at every joint: the tolerance of a placement
# (core.composed.PLACEMENT_TOLERANCE_M / _DEG).
CONTINUATION_M = 0.01
CONTINUATION_DEG = 1.0
# A joint's step across a continuing join is implausible above 15 m/s (beyond a thrown ball's
# hand in the bundled and CMU captures, whose fastest clean joints move below 11 m/s), or above
# 3 x and 0.5 m/s over its larger step either side (a smooth motion's step lies near its
# neighbours'; the margin keeps a still joint's noise out).
JOINT_CEILING_M_S = 15.0
CUT_STEP_RATIO = 3.0
CUT_STEP_MARGIN_M_S = 0.5
# A gap's mean pelvis speed is plausible up to 1.5 x the faster bordering speed + 0.5 m/s (a walk
# that speeds up), never above a fast run's 7 m/s.
GAP_SPEED_RATIO = 1.5
GAP_SPEED_MARGIN_M_S = 0.5
RUN_CEILING_M_S = 7.0
BORDER_WINDOW_S = 0.25
# Interpolated between two poses for longer than this, a figure makes no step for over a stride.
LONG_GAP_S = 1.0

_KIND_WORDS = {BLEND: "in a blend", INTERPOLATED: "in interpolated frames", RESAMPLED: "in resampled frames"}
_FEET = (CANONICAL_NAMES.index("l_foot"), CANONICAL_NAMES.index("r_foot"))


def joint_speeds(positions: np.ndarray, fps: float) -> np.ndarray:
    """Joint speeds ``[F, J]`` (m/s) of ``positions [F, J, 3]`` (metres) at ``fps``: central
    differences inside, one-sided at the ends (:func:`numpy.gradient`); zeros for one frame."""
    pos = np.asarray(positions, dtype=np.float64)
    if len(pos) < 2:
        return np.zeros(pos.shape[:-1])
    return np.linalg.norm(np.gradient(pos, axis=0), axis=-1) * float(fps)


def flags(composed: Composed) -> list[dict]:
    """The flags of ``composed`` (see the module docstring for every rule).

    Parameters
    ----------
    composed : Composed
        With the motions it was composed from (``composed.motions``, as
        :func:`~sketchanim.core.compose.compose` keeps them); without them the speed rule is
        skipped (nothing to compare with).

    Returns
    -------
    list of dict
        ``{"frames": [first, last], "kind": "speed"|"cut"|"placement"|"gap", "message": str}``,
        sorted by first frame, then kind.
    """
    if composed is None or composed.n_frames == 0:
        return []
    pos = np.asarray(composed.positions, dtype=np.float64)
    fps = float(composed.fps)
    speed = joint_speeds(pos, fps)
    out = _speed_flags(composed, speed) + _cut_flags(composed, pos) + _placement_flags(composed)
    out += _gap_flags(composed, pos)
    order = {"speed": 0, "cut": 1, "placement": 2, "gap": 3}
    out.sort(key=lambda f: (f["frames"][0], order[f["kind"]], f["frames"][1], f["message"]))
    return out


# --------------------------------------------------------------------------------------------
# speed


def _leg_height(sk: Skeleton) -> float:
    # As core.compose scales a clip's root onto the composition's skeleton.
    rest = sk.rest_positions()
    return float(rest[0, 1] - min(rest[14, 1], rest[17, 1]))


def _motion_of(composed: Composed) -> Callable[[int], Motion | None]:
    """``source index -> the clip's canonical Motion`` (None when the composition does not keep it)."""
    motions = composed.motions
    blocks_by_source: dict[int, Any] = {}
    for b in composed.timeline.blocks:
        for n, s in enumerate(composed.sources):
            if (s.clip_id, s.path) == (b.clip_id, b.source):
                blocks_by_source.setdefault(n, b)
    cache: dict[int, Motion | None] = {}

    def get(n: int) -> Motion | None:
        if n not in cache:
            b = blocks_by_source.get(n)
            m = None
            if motions is not None and b is not None:
                try:
                    m = motions(b) if callable(motions) and not isinstance(motions, Mapping) else motions[b.key]
                except (KeyError, TypeError):
                    m = None
            cache[n] = m if isinstance(m, Motion) else None
        return cache[n]

    return get


def _source_positions(composed: Composed) -> Callable[[int], tuple[np.ndarray, float] | None]:
    """``source index -> (joint positions [n, 18, 3] metres, the clip's fps)``: the clip posed on
    the composition's skeleton with its root scaled by the ratio of leg lengths (None when the
    composition does not keep the clip)."""
    motion_of = _motion_of(composed)
    skel = composed.motion.skeleton
    leg = _leg_height(skel)
    cache: dict[int, tuple[np.ndarray, float] | None] = {}

    def get(n: int):
        if n not in cache:
            m = motion_of(n)
            if m is None:
                cache[n] = None
            else:
                ratio = leg / max(_leg_height(m.skeleton), 1e-9)
                posed = Motion(skel, np.asarray(m.rotations), np.asarray(m.root_positions) * ratio, m.fps)
                cache[n] = (np.asarray(forward_kinematics(posed)[1], dtype=np.float64), float(m.fps))
        return cache[n]

    return get


def _source_speeds(composed: Composed) -> Callable[[int], tuple[np.ndarray, float] | None]:
    """``source index -> (joint speeds [n, 18] m/s at the clip's rate, the clip's fps)``, the clip
    posed as :func:`_source_positions` poses it."""
    positions_of = _source_positions(composed)
    cache: dict[int, tuple[np.ndarray, float] | None] = {}

    def get(n: int):
        if n not in cache:
            got = positions_of(n)
            cache[n] = None if got is None else (joint_speeds(got[0], got[1]), got[1])
        return cache[n]

    return get


def _speed_flags(composed: Composed, speed: np.ndarray) -> list[dict]:
    prov = composed.provenance
    kinds = np.asarray(prov.kind)
    synth = np.flatnonzero(kinds != RETRIEVED)
    if synth.size == 0:
        return []
    speeds_of = _source_speeds(composed)
    J = speed.shape[1]
    ref = np.full((composed.n_frames, J), np.nan)
    for i in synth:
        best = np.full(J, -np.inf)
        for s, f, _w in prov.inputs(int(i)):
            got = speeds_of(s)
            if got is None:
                continue
            sp, sfps = got
            r = max(1, round(NEIGHBOURHOOD_S * sfps))
            lo, hi = max(0, f - r), min(len(sp), f + r + 1)
            if hi > lo:
                best = np.maximum(best, sp[lo:hi].max(axis=0))
        if np.all(np.isfinite(best)):
            ref[i] = best
    with np.errstate(invalid="ignore"):
        over = (speed > SPEED_RATIO * ref) & (speed - ref > SPEED_MARGIN_M_S)
    over &= np.isfinite(ref)
    out = []
    for seg in _segments(composed):
        hits = []  # (excess m/s, joint, peak frame, speed, inputs' max, first, last)
        for j in range(J):
            frames = seg[over[seg, j]]
            if frames.size == 0:
                continue
            peak = int(frames[np.argmax(speed[frames, j])])
            top = float(np.max(ref[frames, j]))
            hits.append((float(speed[peak, j]) - top, j, peak, float(speed[peak, j]), top,
                         int(frames[0]), int(frames[-1])))
        if not hits:
            continue
        hits.sort(key=lambda h: (-h[0], h[1]))
        _, j, peak, v, top, _, _ = hits[0]
        word = _KIND_WORDS.get(int(kinds[seg[0]]), f"in {KINDS[int(kinds[seg[0]])]} frames")
        msg = f"{CANONICAL_NAMES[j]} {v:.1f} m/s {word} (frame {peak}); inputs at most {top:.1f} m/s"
        if len(hits) > 1:
            msg += f"; {len(hits) - 1} more joint{'s' if len(hits) > 2 else ''} faster than their inputs: " + ", ".join(
                f"{CANONICAL_NAMES[h[1]]} {h[3]:.1f} m/s at frame {h[2]} (inputs at most {h[4]:.1f})" for h in hits[1:])
        out.append({"frames": [min(h[5] for h in hits), max(h[6] for h in hits)], "kind": "speed", "message": msg})
    return out


def _segments(composed: Composed) -> list[np.ndarray]:
    """Runs of synthesised composed frames of one kind and one origin (the join of a blend or
    an interpolation, the block of a resampled run), as arrays of frame indices."""
    kinds = np.asarray(composed.provenance.kind)
    lay = composed.layout
    origin = np.full(composed.n_frames, -1)
    for k in lay.order:
        origin[lay.first[k]:lay.first[k] + lay.count[k]] = k
    for n, j in enumerate(lay.joins):
        if j.n_frames:
            # a join's frames belong to the join, also where they lie over a resampled block
            origin[j.frames[0]:j.frames[1] + 1] = len(lay.first) + n
    key = kinds.astype(np.int64) * (len(lay.first) + len(lay.joins) + 1) + origin
    synth = np.flatnonzero(kinds != RETRIEVED)
    if synth.size == 0:
        return []
    cuts = np.flatnonzero((np.diff(synth) != 1) | (key[synth[1:]] != key[synth[:-1]])) + 1
    return np.split(synth, cuts)


# --------------------------------------------------------------------------------------------
# cut, placement, gap


def _cut_flags(composed: Composed, pos: np.ndarray) -> list[dict]:
    lay = composed.layout
    fps = float(composed.fps)
    rot = np.asarray(composed.motion.rotations, dtype=np.float64)
    out = []
    for j in lay.joins:
        if j.kind != "adjacent":
            continue
        f0 = int(lay.first[j.b])
        if f0 < 1 or f0 >= composed.n_frames:
            continue
        dist = np.linalg.norm(pos[f0] - pos[f0 - 1], axis=-1)  # [J] metres in one frame
        jump = float(dist[0])
        before = float(np.linalg.norm(pos[f0 - 1, 0] - pos[f0 - 2, 0])) if f0 >= 2 else None
        why = _not_continued(composed, j, f0)
        steps = _implausible_steps(composed, pos, f0)
        if why is None and not steps:
            continue
        k = int(np.argmax(dist))
        turn = _wrap_deg(math.degrees(float(quat.yaw(rot[f0, 0]) - quat.yaw(rot[f0 - 1, 0]))))
        msg = (f"hard cut between block {j.a} and block {j.b} (frames {f0 - 1}–{f0}): pelvis jumps {jump:.2f} m in "
               f"one frame ({jump * fps:.1f} m/s")
        msg += f"; {before * fps:.1f} m/s the frame before)" if before is not None else ")"
        msg += f"; fastest joint {CANONICAL_NAMES[k]} {dist[k] * fps:.1f} m/s across the cut"
        msg += f"; the body turns {turn:+.1f}° in that frame"
        if why is not None:
            msg += f"; {why}"
        if steps:
            shown = steps[:4]
            msg += "; implausible steps: " + ", ".join(
                f"{CANONICAL_NAMES[i]} {v:.1f} m/s ({_either_side(b, a)})" for i, v, b, a in shown)
            if len(steps) > len(shown):
                msg += f" and {len(steps) - len(shown)} more joint{'s' if len(steps) - len(shown) > 1 else ''}"
        out.append({"frames": [f0 - 1, f0], "kind": "cut", "message": msg})
    return out


def _either_side(before: float | None, after: float | None) -> str:
    parts = []
    if before is not None:
        parts.append(f"{before:.2f} m/s before")
    if after is not None:
        parts.append(f"{after:.2f} m/s after")
    return ", ".join(parts) or "no frame either side"


def _wrap_deg(x: float) -> float:
    """``x`` degrees in ``[-180, 180)``."""
    return (x + 180.0) % 360.0 - 180.0


def _source_name(composed: Composed, n: int) -> str:
    s = composed.sources[n]
    return f"clip {s.clip_id}" if s.clip_id is not None else str(s.path)


def _not_continued(composed: Composed, join, f0: int) -> str | None:
    """None when block ``join.b`` continues the frame before it (the cut rule of the module
    docstring); otherwise why not, as a clause of the flag's message."""
    prov = composed.provenance
    b = join.b
    if prov.kind[f0] != RETRIEVED or prov.kind[f0 - 1] != RETRIEVED:
        kinds = f"{KINDS[int(prov.kind[f0 - 1])]} then {KINDS[int(prov.kind[f0])]}"
        return f"block {b} does not continue the frame before ({kinds} frames, not one source at its own rate)"
    x, y = prov.inputs(f0 - 1), prov.inputs(f0)
    if not (len(x) == len(y) == 1 and x[0][0] == y[0][0] and y[0][1] == x[0][1] + 1):
        def say(ins):
            return " + ".join(f"{_source_name(composed, s)} frame {f}" for s, f, _w in ins) or "no source"
        return f"block {b} does not continue the frame before ({say(y)} after {say(x)})"
    gap = _alignment_gap(composed, join, f0)
    if gap is None:
        return f"the composition records no alignment of block {join.a} and block {b} to show that one continues the other"
    dturn, move = gap
    if abs(dturn) <= CONTINUATION_DEG and move <= CONTINUATION_M:
        return None
    return (f"block {b} plays {_source_name(composed, y[0][0])} on from the next source frame but its alignment is "
            f"turned {dturn:+.1f}° and moves a joint {move * 100:.1f} cm from block {join.a}'s (one motion within "
            f"{CONTINUATION_DEG:g}° and {CONTINUATION_M * 100:g} cm)")


def _alignment_gap(composed: Composed, join, f0: int) -> tuple[float, float] | None:
    """``(turn degrees, largest joint distance metres)`` between block ``join.b``'s recorded
    alignment and block ``join.a``'s at frame ``f0`` (block ``join.b``'s first): the turn
    ``yaw_b - yaw_a`` wrapped to ``[-180, 180)``, and how far each joint of frame ``f0`` lies
    from where ``join.a``'s alignment would put that frame of the clip. None when either is
    not recorded."""
    al = {a.block: a for a in (composed.alignments or ())}
    A, B = al.get(join.a), al.get(join.b)
    if A is None or B is None:
        return None
    p = np.asarray(composed.positions[f0], dtype=np.float64)  # [J, 3]
    root = np.asarray(composed.motion.root_positions[f0], dtype=np.float64)
    c, s = math.cos(B.yaw_rad), math.sin(B.yaw_rad)
    rb = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    tb = np.asarray(B.translation, dtype=np.float64)
    # Undo B (BlockAlignment.apply: R (q + (scale - 1) r) + t; at the root R scale r + t): the
    # clip's frame, then place it by A.
    r = (root - tb) @ rb / max(float(B.root_scale), 1e-9)
    q = (p - tb) @ rb - (float(B.root_scale) - 1.0) * r
    pa = A.apply(q[None], r[None])[0]
    return _wrap_deg(math.degrees(B.yaw_rad - A.yaw_rad)), float(np.linalg.norm(pa - p, axis=-1).max())


def _implausible_steps(composed: Composed, pos: np.ndarray, f0: int) -> list[tuple[int, float, float | None, float | None]]:
    """Joints whose step from frame ``f0 - 1`` to ``f0`` is implausible (the cut rule of the
    module docstring), as ``(joint, step m/s, step the frame before, step the frame after)``
    (None where there is no such frame), largest step first."""
    fps = float(composed.fps)
    F = len(pos)
    v = np.linalg.norm(pos[f0] - pos[f0 - 1], axis=-1) * fps  # [J] m/s
    vb = np.linalg.norm(pos[f0 - 1] - pos[f0 - 2], axis=-1) * fps if f0 >= 2 else None
    va = np.linalg.norm(pos[f0 + 1] - pos[f0], axis=-1) * fps if f0 + 1 < F else None
    bad = v > JOINT_CEILING_M_S
    near = [x for x in (vb, va) if x is not None]
    if near:
        nb = np.max(near, axis=0)
        bad |= (v > CUT_STEP_RATIO * nb) & (v - nb > CUT_STEP_MARGIN_M_S)
    if not bad.any():
        return []
    src = _source_step(composed, f0)
    if src is not None:
        # the source's own step between the same two frames: its glitch, not the composition's
        bad &= ~(np.abs(v / fps - src) <= CONTINUATION_M)
    return [(int(i), float(v[i]), None if vb is None else float(vb[i]), None if va is None else float(va[i]))
            for i in sorted(np.flatnonzero(bad), key=lambda i: -v[i])]


def _source_step(composed: Composed, f0: int) -> np.ndarray | None:
    """Each joint's step ``[J]`` (metres) in the source between the source frames of composed
    frames ``f0 - 1`` and ``f0``, posed as the composition poses a retrieved frame (its own
    bones with ``bone_lengths="own"``, else the composition's skeleton with the root scaled by
    the ratio of leg lengths); None unless both frames are retrieved from one source the
    composition keeps."""
    prov = composed.provenance
    if prov.kind[f0] != RETRIEVED or prov.kind[f0 - 1] != RETRIEVED:
        return None
    x, y = prov.inputs(f0 - 1), prov.inputs(f0)
    if not (len(x) == len(y) == 1 and x[0][0] == y[0][0]):
        return None
    m = _motion_of(composed)(x[0][0])
    fa, fb = x[0][1], y[0][1]
    if m is None or not (0 <= fa < m.n_frames and 0 <= fb < m.n_frames):
        return None
    idx = [fa, fb]
    rots, roots = np.asarray(m.rotations)[idx], np.asarray(m.root_positions)[idx]
    if composed.bone_lengths == "own":
        tr = None if m.translations is None else np.asarray(m.translations)[idx]
        posed = Motion(m.skeleton, rots, roots, m.fps, tr)
    else:
        skel = composed.motion.skeleton
        ratio = _leg_height(skel) / max(_leg_height(m.skeleton), 1e-9)
        posed = Motion(skel, rots, roots * ratio, m.fps)
    two = forward_kinematics(posed)[1]
    return np.linalg.norm(two[1] - two[0], axis=-1)


def _placement_flags(composed: Composed) -> list[dict]:
    out = []
    for r in composed.placements:
        if not r.needs_synthesis:
            continue
        if r.absorbed_by is not None:
            frames = [int(r.absorbed_by[0]), int(r.absorbed_by[1])]
        else:
            frames = [max(0, int(r.frame) - 1), int(r.frame)]
        out.append({"frames": frames, "kind": "placement",
                    "message": f"placement needs synthesised frames: {r.describe()}"})
    return out


def _horizontal_speed(pos: np.ndarray, a: int, b: int, fps: float) -> float | None:
    """Mean horizontal pelvis speed (m/s) from frame ``a`` to ``b`` (None when ``b <= a``)."""
    if b <= a:
        return None
    d = pos[b, 0, [0, 2]] - pos[a, 0, [0, 2]]
    return float(math.hypot(d[0], d[1])) * fps / (b - a)


def _gap_flags(composed: Composed, pos: np.ndarray) -> list[dict]:
    lay = composed.layout
    fps = float(composed.fps)
    F = composed.n_frames
    w = max(1, round(BORDER_WINDOW_S * fps))
    out = []
    for j in lay.joins:
        if j.kind != "gap" or j.n_frames == 0:
            continue
        g0, g1 = int(j.frames[0]), int(j.frames[1])
        before, after = g0 - 1, g1 + 1
        if before < 0 or after >= F:
            continue
        T = (after - before) / fps
        d = pos[after, 0, [0, 2]] - pos[before, 0, [0, 2]]
        D = float(math.hypot(d[0], d[1]))
        need = D / T
        vb = _horizontal_speed(pos, max(0, before - w), before, fps)
        va = _horizontal_speed(pos, after, min(F - 1, after + w), fps)
        border = max(v for v in (vb, va, 0.0) if v is not None)
        plausible = min(GAP_SPEED_RATIO * border + GAP_SPEED_MARGIN_M_S, RUN_CEILING_M_S)
        reasons = []
        if need > plausible:
            reasons.append(f"the pelvis must cover {D:.2f} m in {T:.2f} s ({need:.1f} m/s) but the motion either "
                           f"side moves at most {border:.1f} m/s (plausible up to {plausible:.1f} m/s)")
        if T > LONG_GAP_S:
            feet = pos[before:after + 1][:, list(_FEET)][..., [0, 2]]
            slide = np.linalg.norm(np.diff(feet, axis=0), axis=-1).sum(axis=0) / T  # [2] m/s
            reasons.append(f"{T:.2f} s interpolated between two poses: no steps are made over it (the pelvis moves "
                           f"{D:.2f} m, {need:.1f} m/s; the feet slide at {slide[0]:.1f} and {slide[1]:.1f} m/s)")
        if reasons:
            out.append({"frames": [g0, g1], "kind": "gap",
                        "message": f"gap between block {j.a} and block {j.b} ({j.n_frames} frames): "
                                   + "; ".join(reasons)})
    return out


#: The rules in one paragraph, for the report's page (the numbers are the constants above).
RULES = (
    f"speed: a synthesised frame where a joint is faster than {SPEED_RATIO:g}× and more than {SPEED_MARGIN_M_S:g} m/s "
    f"above the fastest that joint moves within {NEIGHBOURHOOD_S:g} s of the source frames it was made from (each "
    f"clip at its own rate, on the composition's skeleton); cut: blocks that meet end to end with no blend or "
    f"interpolation, unless the block plays the next source frame of the same clip at its own rate with the same "
    f"alignment (within {CONTINUATION_DEG:g}° and {CONTINUATION_M * 100:g} cm at every joint) and no joint steps "
    f"faster than {JOINT_CEILING_M_S:g} m/s or above {CUT_STEP_RATIO:g}× and {CUT_STEP_MARGIN_M_S:g} m/s over its "
    f"steps either side (unless the source makes the same step); placement: a placement the join before it cannot honour without synthesised frames (beyond "
    f"1 cm or 1°); gap: a gap whose pelvis distance needs a mean speed above min({GAP_SPEED_RATIO:g}× the faster "
    f"bordering speed + {GAP_SPEED_MARGIN_M_S:g} m/s, {RUN_CEILING_M_S:g} m/s), or longer than {LONG_GAP_S:g} s "
    f"(an interpolation between two poses makes no steps)"
)
