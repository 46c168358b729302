"""How long a blend between two motions should be, from how fast they move (no Qt, no files).

When a result is added after the last block of a sequence, the window starts it a *blend
length* before that block ends, so the two overlap and :func:`sketchanim.core.compose.compose`
blends them instead of cutting. The rule (:func:`blend_length`):

1. Each side's speed is the mean joint speed relative to the pelvis (m/s, every joint, the
   positions less joint 0's, central differences) over the frames next to the join: the last
   :data:`SPEED_WINDOW_S` seconds of the previous motion and the first :data:`SPEED_WINDOW_S`
   seconds of the next one. The faster of the two sides decides. Relative to the pelvis,
   because a blend averages poses: how fast the pose changes is what a long blend smears,
   while travel (a run's 3.7 m/s) is carried by the root's lerp whatever the length.
   Measured on CMU takes: walks 0.3-0.4 m/s, a run 0.8, dances 0.6, a backflip up to 4.9.
2. At or below :data:`SLOW_M_S` the blend is :data:`BLEND_MAX_S` long; at or above
   :data:`FAST_M_S` it is :data:`BLEND_MIN_S`; in between it falls linearly. A long blend of
   fast motion averages two poses that move apart quickly (limbs shrink and feet slide), so
   fast motion gets the short blend; slow motion (standing, walking) hides a long one.

3. :func:`fitted_blend_length` then lengthens that blend where needed: a blend's weight ramp
   adds ``w' (p_next - p_prev)`` to every joint's velocity, so two poses far apart blended
   quickly make joints faster than either motion moves. It simulates the blend on the joint
   positions (the next motion turned about +Y and moved on the ground so that its pelvis and
   hip line meet the previous one's at the blend's first frame, as the composition aligns an
   overlap; weights ``smoothstep((j + 1) / (L + 1))``) and takes the shortest length, from the
   speed rule's up to :data:`LONGEST_S`, whose peak joint speed stays within
   :data:`HEADROOM` of the two motions' peaks (every joint, over the frames the blend uses and
   :data:`SPEED_WINDOW_S` either side); where none does, the length of the lowest peak.

:func:`speed_window` cuts the frames of step 1 out of a clip's positions.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "BLEND_MAX_S",
    "BLEND_MIN_S",
    "FAST_M_S",
    "SLOW_M_S",
    "SPEED_WINDOW_S",
    "HEADROOM",
    "LONGEST_S",
    "blend_length",
    "fitted_blend_length",
    "mean_joint_speed",
    "speed_window",
]

BLEND_MAX_S = 0.5  # seconds of blend for slow motion (mean joint speed <= SLOW_M_S)
BLEND_MIN_S = 0.2  # seconds of blend for fast motion (mean joint speed >= FAST_M_S)
SLOW_M_S = 0.3  # mean pose speed (m/s, joints relative to the pelvis) of standing and walking
FAST_M_S = 1.5  # mean pose speed (m/s) of kicks, flips and fast dance
SPEED_WINDOW_S = BLEND_MAX_S  # seconds each side of the join whose speed counts (the longest blend)
LONGEST_S = 1.0  # the longest blend fitted_blend_length gives (two poses far apart)
HEADROOM = 0.95  # the simulated blend's peak speed is kept below this fraction of the inputs'
_HIPS = (12, 15)  # l_hip, r_hip of the canonical skeleton: the hip line gives the heading


def mean_joint_speed(positions: np.ndarray, fps: float) -> float:
    """Mean joint speed relative to the pelvis (m/s) of ``positions [F, J, 3]`` (metres; joint 0
    the pelvis) at ``fps`` frames per second: each frame's positions less its joint 0, central
    differences inside, one-sided at the ends, averaged over frames and joints; 0 for fewer
    than two frames. Non-finite positions raise ``ValueError``."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[-1] != 3:
        raise ValueError(f"positions must be [frames, joints, 3], got shape {pos.shape}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if len(pos) < 2 or pos.shape[1] == 0:
        return 0.0
    if not np.all(np.isfinite(pos)):
        raise ValueError("positions hold non-finite values")
    rel = pos - pos[:, :1]
    return float(np.linalg.norm(np.gradient(rel, axis=0), axis=-1).mean() * fps)


def speed_window(positions: np.ndarray, frame: int, fps: float, *, before: bool) -> np.ndarray:
    """The frames of ``positions [F, J, 3]`` whose speed counts at a join at ``frame``: with
    ``before``, the :data:`SPEED_WINDOW_S` seconds ending at ``frame`` (inclusive; the end of the
    previous motion), else those starting at ``frame`` (the start of the next one). Clipped to
    the clip."""
    n = max(1, int(round(SPEED_WINDOW_S * fps)))
    f = int(np.clip(frame, 0, len(positions) - 1))
    return positions[max(0, f - n): f + 1] if before else positions[f: f + n + 1]


def blend_length(prev_positions: np.ndarray, next_positions: np.ndarray, fps: float,
                 next_fps: float | None = None) -> float:
    """Seconds of blend between a motion ending with ``prev_positions`` and one starting with
    ``next_positions`` (both ``[F, J, 3]`` metres: the frames next to the join, e.g. from
    :func:`speed_window`), by the rule of the module docstring: between :data:`BLEND_MIN_S` and
    :data:`BLEND_MAX_S`, shorter the faster the faster side moves.

    ``fps`` is the rate ``prev_positions`` play at (frames per second: a block played faster
    than its source plays at its source rate times its speed); ``next_fps`` that of
    ``next_positions`` (None: ``fps``).
    """
    v = max(mean_joint_speed(prev_positions, fps), mean_joint_speed(next_positions, fps if next_fps is None else next_fps))
    u = min(1.0, max(0.0, (v - SLOW_M_S) / (FAST_M_S - SLOW_M_S)))
    return BLEND_MAX_S - u * (BLEND_MAX_S - BLEND_MIN_S)


def _peak_speed(pos: np.ndarray, fps: float) -> float:
    """Peak joint speed (m/s, world) of ``pos [F, J, 3]``; 0 for fewer than two frames."""
    if len(pos) < 2:
        return 0.0
    return float(np.linalg.norm(np.gradient(pos, axis=0), axis=-1).max() * fps)


def _aligned(nxt: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``nxt [F, J, 3]`` turned about +Y and moved on the ground so that its first frame's pelvis
    (x, z) and hip-line heading equal those of pose ``ref [J, 3]``."""
    def angle(p):
        v = p[_HIPS[0]] - p[_HIPS[1]]
        return math.atan2(v[0], v[2])

    th = angle(ref) - angle(nxt[0])
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])  # row vectors: x' = c x + s z
    out = nxt @ rot
    d = ref[0] - out[0, 0]
    out[..., 0] += d[0]
    out[..., 2] += d[2]
    return out


def fitted_blend_length(prev_clip: np.ndarray, prev_end: int, next_clip: np.ndarray, next_start: int,
                        fps: float, *, longest_s: float = LONGEST_S) -> float:
    """Seconds of blend for a join of ``prev_clip`` (``[F, J, 3]`` world positions, metres,
    canonical joints, at ``fps``) ending at frame ``prev_end`` (inclusive) and ``next_clip``
    (same rate) starting at ``next_start``, by the rule of the module docstring (steps 1 to 3):
    at least :func:`blend_length`'s and at most ``longest_s``, but never more than the frames
    each clip has on its side of the join (``prev_end + 1`` before, ``len(next_clip) -
    next_start`` after)."""
    a = np.asarray(prev_clip, dtype=np.float64)
    b = np.asarray(next_clip, dtype=np.float64)
    for name, x, f in (("prev_clip", a, prev_end), ("next_clip", b, next_start)):
        if x.ndim != 3 or x.shape[1] <= max(_HIPS) or x.shape[2] != 3:
            raise ValueError(f"{name} must be [frames, 18 canonical joints, 3], got shape {x.shape}")
        if not 0 <= int(f) < len(x):
            raise ValueError(f"{name}: frame {f} is outside its {len(x)} frames")
    prev_end, next_start = int(prev_end), int(next_start)
    base = blend_length(speed_window(a, prev_end, fps, before=True), speed_window(b, next_start, fps, before=False), fps)
    room = min(prev_end + 1, len(b) - next_start)
    lo = min(max(1, int(round(base * fps))), room)
    hi = max(lo, min(int(round(longest_s * fps)), room))
    pad = int(round(SPEED_WINDOW_S * fps))
    best: tuple[float, int] | None = None
    for L in range(lo, hi + 1):
        pa = a[max(0, prev_end - L + 1 - pad): prev_end + 1]
        pb = b[next_start: next_start + L + pad]
        ceiling = HEADROOM * max(_peak_speed(pa, fps), _peak_speed(pb, fps))
        # The blended stretch with a frame of each motion either side (their steps into it count).
        before = a[max(0, prev_end - L): prev_end - L + 1]
        ends = a[prev_end - L + 1: prev_end + 1]
        nb = _aligned(b[next_start: next_start + L + 1], ends[0])
        u = np.arange(1, L + 1) / (L + 1)
        w = (u * u * (3.0 - 2.0 * u))[:, None, None]
        blend = (1.0 - w) * ends[:L] + w * nb[:L]
        peak = _peak_speed(np.concatenate([before, blend, nb[L: L + 1]]), fps)
        if best is None or peak < best[0]:
            best = (peak, L)
        if peak <= ceiling:
            return min(max(base, L / fps), room / fps)
    return min(max(base, best[1] / fps), room / fps)
