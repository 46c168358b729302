"""Foot contacts, foot sliding, and locking planted feet through a blend (two-bone IK).

Blending two motions that each have a foot planted, but in different places, makes the blended
foot slide from one place to the other. Where a foot is in contact in *both* inputs, this module
holds it still instead: the foot's horizontal target is fixed over each run of such frames, the
correction is faded in and out over the neighbouring swing frames (never past the blend's
ends, so the frames around the blend are untouched), and the leg reaches the target with an
analytic two-bone IK on hip -> knee -> foot that keeps the knee in its plane and the foot's
world orientation. The lock never makes a foot jump: the correction changes by at most
``CONTACT["max_correction_speed"]`` per second (a hold that would need more is given up in
part), and IK leaves the leg ``CONTACT["reach_margin"]`` short of full stretch.

Contacts come from foot height above the floor and horizontal foot speed, with thresholds
relative to the figure's stature (all in :data:`CONTACT`).
"""

from __future__ import annotations

import numpy as np

from . import quat
from .skeleton import CANONICAL_INDEX, Motion, forward_kinematics

__all__ = [
    "CONTACT",
    "FEET",
    "LEGS",
    "floor_height",
    "detect_contacts",
    "foot_sliding",
    "clean_runs",
    "lock_targets",
    "limit_rate",
    "two_bone_ik",
    "apply_foot_targets",
]

# The one place for contact thresholds, as fractions of stature (head joint height, ~1.4 m for
# CMU subjects): a foot joint (the ankle) within 5% of stature of the floor (~7 cm) and moving
# horizontally slower than 25% of stature per second (~0.35 m/s) is in contact. Measured on
# CMU walks 02_01, 07_05, 16_15: stance ankles sit 4-9 cm up and move below 0.2 m/s.
CONTACT = {
    "height": 0.05,  # x stature, above the floor
    "speed": 0.25,  # x stature per second, horizontal
    "floor_percentile": 5.0,  # the floor: this percentile of the lower foot's height over a clip
    "fade_s": 0.2,  # seconds over which a lock correction fades in and out (at least)
    # Metres per second (absolute: the blend has no stature): the fastest a lock correction may
    # change, the contact speed of a ~1.4 m figure, so a held foot never outruns its blend by more.
    "max_correction_speed": 0.35,
    # Fraction of a leg's length (hip to knee plus knee to foot) that IK leaves unstretched.
    "reach_margin": 0.02,
    "min_gap_s": 0.1,  # contact runs closer than this are one run (contact flicker)
    "min_run_s": 0.05,  # shorter runs are not locked
}

FEET = (CANONICAL_INDEX["l_foot"], CANONICAL_INDEX["r_foot"])
# (hip, knee, foot) joints of each leg; the thigh is the hip joint's rotation.
LEGS = (
    (CANONICAL_INDEX["l_hip"], CANONICAL_INDEX["l_knee"], CANONICAL_INDEX["l_foot"]),
    (CANONICAL_INDEX["r_hip"], CANONICAL_INDEX["r_knee"], CANONICAL_INDEX["r_foot"]),
)


def floor_height(positions: np.ndarray) -> float:
    """Floor height (metres) of a clip: a low percentile of the lower foot's height.

    ``positions [F, 18, 3]`` world, Y up.
    """
    low = np.min(np.asarray(positions)[:, list(FEET), 1], axis=1)
    return float(np.percentile(low, CONTACT["floor_percentile"]))


def _horizontal_speed(feet: np.ndarray, fps: float) -> np.ndarray:
    """Horizontal speed ``[F, 2]`` (m/s) of foot positions ``[F, 2, 3]`` (central differences)."""
    xz = feet[..., [0, 2]]
    if len(xz) < 2:
        return np.zeros(xz.shape[:2])
    return np.linalg.norm(np.gradient(xz, axis=0), axis=-1) * fps


def detect_contacts(positions: np.ndarray, fps: float, stature: float, floor: float | np.ndarray = 0.0) -> np.ndarray:
    """Foot contacts ``bool [F, 2]`` (left, right).

    Parameters
    ----------
    positions : float array [F, 18, 3]
        World positions, metres, Y up.
    fps : float
    stature : float
        Metres (see :func:`sketchanim.core.snapshots.stature`).
    floor : float or float array [F]
        Floor height per frame (metres).
    """
    feet = np.asarray(positions)[:, list(FEET)]
    height = feet[..., 1] - np.asarray(floor, dtype=np.float64).reshape(-1, 1)
    speed = _horizontal_speed(feet, fps)
    return (height < CONTACT["height"] * stature) & (speed < CONTACT["speed"] * stature)


def foot_sliding(positions: np.ndarray, mask: np.ndarray, fps: float) -> np.ndarray:
    """Mean horizontal foot speed (m/s) over the frames of ``mask``, per foot ``[2]``.

    ``positions [F, 18, 3]``; ``mask bool [F, 2]``; speed by central differences. A foot with
    no masked frame gives NaN.
    """
    speed = _horizontal_speed(np.asarray(positions)[:, list(FEET)], fps)
    out = np.full(2, np.nan)
    for k in range(2):
        if np.any(mask[:, k]):
            out[k] = float(np.mean(speed[mask[:, k], k]))
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``(first, last)`` of True in a 1-D bool array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def _smooth(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def clean_runs(mask: np.ndarray, fps: float) -> np.ndarray:
    """``mask [L, 2]`` with holes shorter than ``CONTACT["min_gap_s"]`` filled and runs shorter
    than ``CONTACT["min_run_s"]`` dropped (a flickering contact would leave a lock no swing
    frames to fade out in)."""
    out = np.array(mask, dtype=bool)
    gap = int(round(CONTACT["min_gap_s"] * fps))
    short = int(round(CONTACT["min_run_s"] * fps))
    for k in range(out.shape[1]):
        runs = _runs(out[:, k])
        for (a0, a1), (b0, _) in zip(runs[:-1], runs[1:]):
            if b0 - a1 - 1 < gap:
                out[a1 + 1 : b0, k] = True
        for r0, r1 in _runs(out[:, k]):
            if r1 - r0 + 1 < short:
                out[r0 : r1 + 1, k] = False
    return out


def lock_targets(feet: np.ndarray, both: np.ndarray, fps: float) -> np.ndarray:
    """Horizontal corrections ``[L, 2, 2]`` (x, z; metres) holding planted feet still.

    Parameters
    ----------
    feet : float array [L, 2, 3]
        Blended foot positions over the blend (left, right).
    both : bool array [L, 2]
        Frames where the foot is in contact in both inputs.
    fps : float

    For each run of ``both`` (cleaned by :func:`clean_runs`) the foot is held at one point: where the blended foot is at the
    run's middle frame, or, for a run that touches an end of the blend, where it is at that end
    (so the frames outside the blend meet it); a run touching both ends moves at constant
    speed from one end to the other. Outside the runs the correction fades to zero over at
    least ``CONTACT["fade_s"]`` (smoothstep), longer where a correction is too large to fade
    that fast, within the swing frames, and is zero one frame beyond each end of the blend.

    The correction never changes by more than ``CONTACT["max_correction_speed"] / fps`` metres
    from one frame to the next, counting the zeros one frame beyond each end of the blend (see
    :func:`limit_rate`): where holding a foot would need a faster move (a run that starts or ends
    too close to an end of the blend, or swing frames too few to fade in), the hold is given up
    in part, so the foot slides rather than jumps. The locked foot thus moves at most that much
    faster than the blended foot.
    """
    n = len(feet)
    both = clean_runs(both, fps)
    corr = np.zeros((n, 2, 2))
    fade = max(1, int(round(CONTACT["fade_s"] * fps)))
    step = CONTACT["max_correction_speed"] / fps

    def fade_len(c: np.ndarray, room: int) -> int:
        # A smoothstep over w frames changes c by at most 1.5 |c| / (w + 1) per frame.
        want = max(fade, int(np.ceil(1.5 * float(np.linalg.norm(c)) / step)))
        return min(want, room)

    xz = feet[..., [0, 2]]
    for k in range(2):
        runs = _runs(both[:, k])
        for r, (r0, r1) in enumerate(runs):
            left_free = (runs[r - 1][1] + 1) if r > 0 else 0  # first swing frame before the run
            right_free = (runs[r + 1][0] - 1) if r + 1 < len(runs) else n - 1
            idx = np.arange(r0, r1 + 1)
            if r0 == 0 and r1 == n - 1:
                u = (idx - r0) / max(1, r1 - r0)
                target = xz[r0, k] + u[:, None] * (xz[r1, k] - xz[r0, k])
            elif r0 == 0:
                target = np.broadcast_to(xz[r0, k], (len(idx), 2))
            elif r1 == n - 1:
                target = np.broadcast_to(xz[r1, k], (len(idx), 2))
            else:
                target = np.broadcast_to(xz[(r0 + r1) // 2, k], (len(idx), 2))
            corr[idx, k] = target - xz[idx, k]
            # Fade out after the run (within the swing frames; zero one frame past the blend).
            if r1 < n - 1:
                w_len = fade_len(corr[r1, k], right_free - r1 if r + 1 < len(runs) else n - 1 - r1)
                for j in range(1, w_len + 1):
                    corr[r1 + j, k] += corr[r1, k] * _smooth(1.0 - j / (w_len + 1))
            if r0 > 0:
                w_len = fade_len(corr[r0, k], r0 - left_free if r > 0 else r0)
                for j in range(1, w_len + 1):
                    corr[r0 - j, k] += corr[r0, k] * _smooth(1.0 - j / (w_len + 1))
    for k in range(2):
        corr[:, k] = limit_rate(corr[:, k], step)
    return corr


def limit_rate(corr: np.ndarray, step: float, max_passes: int = 50) -> np.ndarray:
    """``corr [L, D]`` changed as little as a sweep allows so that no two consecutive rows, nor
    the first or last row and a zero row beyond it, differ by more than ``step`` (norm).

    Alternate forward and backward sweeps move each row at most ``step`` from its neighbour
    (the zero beyond the end the sweep starts from fixed); should they not meet both ends within
    ``max_passes`` the result is zero (no correction at all is the one that never jumps).
    """
    out = np.array(corr, dtype=np.float64)
    n = len(out)
    if n == 0:
        return out
    zero = np.zeros(out.shape[1:])

    def ok(x: np.ndarray) -> bool:
        padded = np.concatenate([zero[None], x, zero[None]])
        return bool(np.all(np.linalg.norm(np.diff(padded, axis=0), axis=-1) <= step * (1 + 1e-9)))

    def toward(prev: np.ndarray, want: np.ndarray) -> np.ndarray:
        d = want - prev
        nd = float(np.linalg.norm(d))
        return want if nd <= step else prev + d * (step / nd)

    for p in range(max_passes):
        if ok(out):
            return out
        prev = zero
        order = range(n) if p % 2 == 0 else range(n - 1, -1, -1)
        for i in order:
            out[i] = prev = toward(prev, out[i])
    return out if ok(out) else np.zeros_like(out)


def two_bone_ik(hip: np.ndarray, knee: np.ndarray, foot: np.ndarray, target: np.ndarray,
                pole: np.ndarray, eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """World-space corrections for a two-bone chain reaching ``target``.

    Parameters
    ----------
    hip, knee, foot, target : float arrays [N, 3]
        Joint positions and the foot's target (world).
    pole : float array [N, 3]
        Fallback bending axis for a straight leg (e.g. the thigh's lateral axis).

    Returns
    -------
    (q_hip, q_knee) : float arrays [N, 4]
        World rotations to pre-multiply onto the hip's and the knee's global rotations: the
        knee bends about the normal of the hip-knee-foot plane (so the knee stays in that
        plane), then the whole leg turns by the shortest arc onto the target. A target out of
        reach is approached as far as the bone lengths allow.
    """
    a = np.linalg.norm(knee - hip, axis=-1)
    b = np.linalg.norm(foot - knee, axis=-1)
    d = np.linalg.norm(target - hip, axis=-1)
    d = np.clip(d, np.abs(a - b) + eps, a + b - eps)

    def angle(u, v):
        nu = np.linalg.norm(u, axis=-1)
        nv = np.linalg.norm(v, axis=-1)
        c = np.sum(u * v, axis=-1) / np.maximum(nu * nv, 1e-12)
        return np.arccos(np.clip(c, -1.0, 1.0))

    # Interior knee angle now and wanted (law of cosines).
    knee_now = angle(hip - knee, foot - knee)
    knee_want = np.arccos(np.clip((a * a + b * b - d * d) / np.maximum(2 * a * b, 1e-12), -1.0, 1.0))
    normal = np.cross(knee - hip, foot - knee)
    nn = np.linalg.norm(normal, axis=-1, keepdims=True)
    normal = np.where(nn > 1e-8, normal / np.maximum(nn, 1e-12), pole)
    # Opening the interior angle by delta turns the shin about -normal... sign from geometry:
    # rotating (foot - knee) about ``normal`` by +x closes the bend (see cross product order).
    q_knee = quat.from_axis_angle(normal, knee_now - knee_want)
    new_foot = knee + quat.rotate(q_knee, foot - knee)
    q_hip = quat.between(new_foot - hip, target - hip)
    return q_hip, q_knee


def apply_foot_targets(motion: Motion, targets: np.ndarray, active: np.ndarray) -> Motion:
    """Motion with each active foot moved to its target by two-bone IK on its leg.

    Parameters
    ----------
    motion : Motion
        Canonical motion (18 joints).
    targets : float array [F, 2, 3]
        World foot targets (left, right).
    active : bool array [F, 2]
        Frames and feet to solve; the others are unchanged.

    The hip and knee local rotations change; the foot's local rotation is recomputed so that
    its world orientation stays what it was. A target further from the hip than
    ``1 - CONTACT["reach_margin"]`` of the leg's length (or than the foot already is, if that
    is further) is brought in to that distance along its direction from the hip, so the knee
    never snaps through full stretch as a target crosses the leg's reach.
    """
    grot, gpos = forward_kinematics(motion)
    lrot = np.array(motion.rotations)
    par = motion.skeleton.parents
    for k, (h, kn, ft) in enumerate(LEGS):
        sel = np.flatnonzero(active[:, k])
        if len(sel) == 0:
            continue
        pole = quat.rotate(grot[sel, h], np.array([1.0, 0.0, 0.0]))
        hip, knee, foot = gpos[sel, h], gpos[sel, kn], gpos[sel, ft]
        # Near full stretch the knee angle changes without bound per metre of reach, so a
        # target crossing in or out of reach would flick the knee: a target is brought in to
        # (1 - reach_margin) of the leg's length, or to where the foot already is if further.
        reach = np.linalg.norm(knee - hip, axis=-1) + np.linalg.norm(foot - knee, axis=-1)
        cap = np.maximum(np.linalg.norm(foot - hip, axis=-1), (1.0 - CONTACT["reach_margin"]) * reach)
        off = targets[sel, k] - hip
        dist = np.linalg.norm(off, axis=-1)
        scale = np.where(dist > cap, cap / np.maximum(dist, 1e-12), 1.0)
        q_hip, q_knee = two_bone_ik(hip, knee, foot, hip + off * scale[:, None], pole)
        g_hip = quat.mul(q_hip, grot[sel, h])
        # The knee's world rotation: the hip turn carries it, the bend is applied before that.
        g_knee = quat.mul(q_hip, quat.mul(q_knee, grot[sel, kn]))
        g_par = grot[sel, par[h]]
        lrot[sel, h] = quat.normalize(quat.mul(quat.conj(g_par), g_hip))
        lrot[sel, kn] = quat.normalize(quat.mul(quat.conj(g_hip), g_knee))
        lrot[sel, ft] = quat.normalize(quat.mul(quat.conj(g_knee), grot[sel, ft]))
    return Motion(motion.skeleton, lrot, motion.root_positions, motion.fps, motion.translations)
