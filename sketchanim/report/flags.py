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
    blend, no interpolation), except a block that continues the block before it (same clip,
    the next source frame, both retrieved) whose pelvis step across the join is within
    :data:`CONTINUATION_M` of the step the frame before. ``frames`` are the last frame before
    the join and the block's first frame; the message gives the pelvis
    jump over that one frame (metres and m/s), the pelvis speed the frame before, and the
    fastest joint across the cut.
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
    "CONTINUATION_M",
    "GAP_SPEED_MARGIN_M_S",
    "GAP_SPEED_RATIO",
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
# A block that continues its clip's previous block: its pelvis step across the join within 1 cm
# of the step the frame before.
CONTINUATION_M = 0.01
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


def _source_speeds(composed: Composed) -> Callable[[int], tuple[np.ndarray, float] | None]:
    """``source index -> (joint speeds [n, 18] m/s at the clip's rate, the clip's fps)``, the clip
    posed on the composition's skeleton with its root scaled by the ratio of leg lengths."""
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
                cache[n] = (joint_speeds(forward_kinematics(posed)[1], m.fps), float(m.fps))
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
    prov = composed.provenance
    fps = float(composed.fps)
    out = []
    for j in lay.joins:
        if j.kind != "adjacent":
            continue
        f0 = int(lay.first[j.b])
        if f0 < 1 or f0 >= composed.n_frames:
            continue
        step = pos[f0] - pos[f0 - 1]
        dist = np.linalg.norm(step, axis=-1)  # [J] metres in one frame
        jump = float(dist[0])
        before = float(np.linalg.norm(pos[f0 - 1, 0] - pos[f0 - 2, 0])) if f0 >= 2 else None
        if _continues(prov, f0) and before is not None and abs(jump - before) <= CONTINUATION_M:
            continue
        k = int(np.argmax(dist))
        msg = (f"hard cut between block {j.a} and block {j.b} (frames {f0 - 1}–{f0}): pelvis jumps {jump:.2f} m in "
               f"one frame ({jump * fps:.1f} m/s")
        msg += f"; {before * fps:.1f} m/s the frame before)" if before is not None else ")"
        msg += f"; fastest joint {CANONICAL_NAMES[k]} {dist[k] * fps:.1f} m/s across the cut"
        out.append({"frames": [f0 - 1, f0], "kind": "cut", "message": msg})
    return out


def _continues(prov, f0: int) -> bool:
    """Frame ``f0`` is the source frame after frame ``f0 - 1``'s, both retrieved, same source."""
    if prov.kind[f0] != RETRIEVED or prov.kind[f0 - 1] != RETRIEVED:
        return False
    a, b = prov.inputs(f0 - 1), prov.inputs(f0)
    return len(a) == len(b) == 1 and a[0][0] == b[0][0] and b[0][1] == a[0][1] + 1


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
    f"interpolation; placement: a placement the join before it cannot honour without synthesised frames (beyond "
    f"1 cm or 1°); gap: a gap whose pelvis distance needs a mean speed above min({GAP_SPEED_RATIO:g}× the faster "
    f"bordering speed + {GAP_SPEED_MARGIN_M_S:g} m/s, {RUN_CEILING_M_S:g} m/s), or longer than {LONG_GAP_S:g} s "
    f"(an interpolation between two poses makes no steps)"
)
