"""Significant-frame selection ("snapshots") and body-frame normalisation.

The matcher does not compare a sketch with every frame of every clip: like Yoo et al. (2013,
section 4) it compares it with the frames where the pose has changed enough since the last one
kept. This module chooses those frames and expresses their poses in a body frame, so that
matching does not depend on where the actor stood, which way they faced or how tall they were.

Joint angle
-----------
"The joint angle change" between a frame ``f`` and the last kept frame ``k`` is measured per
joint as the angle of the rotation that takes the joint's orientation at ``k`` to the one at
``f`` (``2 acos |<q_k, q_f>|``, in [0, 180] degrees), over the joints of
:data:`ANGLE_JOINTS`:

* every non-root joint whose local rotation moves another canonical joint (spine_lower,
  spine_upper, collar, neck, shoulders, elbows, hips, knees). Local rotations (relative to the
  parent) are used, so that a joint counts as moved only when it moved itself, not when its
  parent carried it. Leaf joints (head, hands, feet) are left out: their rotations move no joint
  of the 18-joint skeleton, so they cannot change a snapshot's positions;
* the pelvis's *tilt*: its world rotation with the heading (rotation about +Y) removed. Turning
  in place therefore makes no new snapshot (the body frame removes the heading anyway), while
  bending over or lying down does.

A frame is kept when the mean of these angles exceeds ``mean_deg`` (default 15) or any single
one exceeds ``max_deg`` (default 45). The first frame is always kept. Clips without rotations
(positions only) use the same rule on bone directions instead (see
:func:`angle_quaternions_from_positions`).

Body frame
----------
A snapshot's positions are ``R_y(-yaw) (p - p_pelvis) / stature``: pelvis at the origin, facing
+Z, height 1. ``yaw`` is the heading of the frame from its hip line: facing ``=
(l_hip - r_hip) x up``, ``yaw = atan2(facing_x, facing_z)`` (the canonical rest pose has yaw 0).
``stature`` is a per-clip constant from bone lengths (:func:`stature`), not a per-frame height,
so crouching makes a snapshot shorter, as it should.
"""

from __future__ import annotations

import os

import numpy as np

from . import quat
from .skeleton import CANONICAL_INDEX, CANONICAL_PARENTS, N_CANONICAL, canonical_skeleton

try:  # numba is a declared dependency; the numpy reference is the fallback and the test oracle.
    import numba
except ImportError:  # pragma: no cover
    numba = None

DEFAULT_MEAN_DEG = 15.0
DEFAULT_MAX_DEG = 45.0

_LEAVES = {"head", "l_hand", "r_hand", "l_foot", "r_foot"}
ANGLE_JOINTS: tuple[str, ...] = ("pelvis",) + tuple(
    n for n in CANONICAL_INDEX if n != "pelvis" and n not in _LEAVES
)
"""Joints whose angle changes decide a snapshot (``pelvis`` stands for its tilt)."""
_ANGLE_IDX = np.array([CANONICAL_INDEX[n] for n in ANGLE_JOINTS[1:]], dtype=np.int64)

# Bones used for stature: the chain from the pelvis up to the head, and each leg.
_SPINE_CHAIN = ("spine_lower", "spine_upper", "collar", "neck", "head")
_LEG_CHAINS = (("l_knee", "l_foot"), ("r_knee", "r_foot"))

_Y = np.array([0.0, 1.0, 0.0])


# --------------------------------------------------------------------------- joint angles


def remove_yaw(q: np.ndarray) -> np.ndarray:
    """The tilt of world rotations ``q [..., 4]``: ``R_y(-yaw(q)) * q`` (unit quaternions)."""
    psi = quat.yaw(q)
    return quat.mul(quat.from_axis_angle(np.broadcast_to(_Y, psi.shape + (3,)), -psi), q)


def angle_quaternions(rotations: np.ndarray) -> np.ndarray:
    """The orientations whose changes are measured, ``[F, len(ANGLE_JOINTS), 4]``.

    Parameters
    ----------
    rotations : float array [F, 18, 4]
        Local rotations of a canonical motion (the pelvis's is its world rotation).
    """
    rot = np.asarray(rotations, dtype=np.float64)
    if rot.ndim != 3 or rot.shape[1:] != (N_CANONICAL, 4):
        raise ValueError(f"rotations must have shape (F, {N_CANONICAL}, 4), got {rot.shape}")
    out = np.empty((rot.shape[0], len(ANGLE_JOINTS), 4))
    out[:, 0] = remove_yaw(rot[:, 0])
    out[:, 1:] = rot[:, _ANGLE_IDX]
    return quat.normalize(out)


def angle_quaternions_from_positions(positions: np.ndarray) -> np.ndarray:
    """Positions-only stand-in for :func:`angle_quaternions`, ``[F, len(ANGLE_JOINTS), 4]``.

    For clips without rotations. Each measured joint's "orientation" is the shortest-arc
    rotation taking its first child's bone from the canonical rest direction to its direction
    in this frame, in the body's heading-free frame (the pelvis's bone: pelvis->spine_lower).
    Near the rest pose the angle between two such rotations is the angle the bone turned; far
    from it a twist term is added, so this is an approximation of the rotation rule, and it
    measures directions in the body frame rather than relative to the parent bone (bending the
    whole body over counts for every bone).
    """
    pos = np.asarray(positions, dtype=np.float64)
    yaw = body_yaw(pos)
    local = _rotate_y(pos - pos[:, :1], -yaw)
    rest = canonical_skeleton().offsets
    out = np.empty((pos.shape[0], len(ANGLE_JOINTS), 4))
    for a, name in enumerate(ANGLE_JOINTS):
        j = CANONICAL_INDEX[name]
        child = int(np.nonzero(CANONICAL_PARENTS == j)[0][0])
        bone = local[:, child] - local[:, j]
        n = np.linalg.norm(bone, axis=-1, keepdims=True)
        ref = np.broadcast_to(rest[child], bone.shape)
        bone = np.where(n > 1e-9, bone, ref)
        out[:, a] = quat.between(ref, bone)
    return quat.normalize(out)


def _select_reference(q: np.ndarray, mean_rad: float, max_rad: float) -> np.ndarray:
    """Numpy reference of :func:`_select_kernel` (the test oracle): kept frame indices."""
    keep = [0]
    k = 0
    for f in range(1, q.shape[0]):
        a = 2.0 * np.arccos(np.clip(np.abs(np.sum(q[k] * q[f], axis=-1)), 0.0, 1.0))
        if a.mean() > mean_rad or a.max() > max_rad:
            keep.append(f)
            k = f
    return np.array(keep, dtype=np.int64)


def _select_loop(q, mean_rad, max_rad):
    # The choice is sequential (each frame is compared with the last *kept* one), so it is one
    # pass in compiled code rather than a numpy expression.
    n_frames, n_joints = q.shape[0], q.shape[1]
    keep = np.empty(n_frames, np.int64)
    keep[0] = 0
    n = 1
    k = 0
    for f in range(1, n_frames):
        total = 0.0
        worst = 0.0
        for j in range(n_joints):
            d = abs(q[k, j, 0] * q[f, j, 0] + q[k, j, 1] * q[f, j, 1] + q[k, j, 2] * q[f, j, 2] + q[k, j, 3] * q[f, j, 3])
            if d > 1.0:
                d = 1.0
            a = 2.0 * np.arccos(d)
            total += a
            if a > worst:
                worst = a
        if total / n_joints > mean_rad or worst > max_rad:
            keep[n] = f
            n += 1
            k = f
    return keep[:n]


def _compile(fn):
    if numba is None:  # pragma: no cover
        return fn
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # no writable cache location (a frozen build): compile per process
        return numba.njit(nogil=True)(fn)


_select_kernel = _compile(_select_loop)


def select_frames_from_quaternions(q: np.ndarray, mean_deg: float = DEFAULT_MEAN_DEG, max_deg: float = DEFAULT_MAX_DEG) -> np.ndarray:
    """Kept frame indices ``[S]`` (int64, ascending, starting at 0) from orientations ``q [F, J, 4]``."""
    q = np.ascontiguousarray(q, dtype=np.float64)
    if q.ndim != 3 or q.shape[-1] != 4 or q.shape[0] == 0:
        raise ValueError(f"orientations must have shape (F>0, J, 4), got {q.shape}")
    if not (mean_deg > 0 and max_deg > 0):
        raise ValueError(f"thresholds must be positive, got mean {mean_deg}, max {max_deg}")
    return _select_kernel(q, float(np.radians(mean_deg)), float(np.radians(max_deg)))


def select_frames(
    rotations: np.ndarray | None = None,
    positions: np.ndarray | None = None,
    mean_deg: float = DEFAULT_MEAN_DEG,
    max_deg: float = DEFAULT_MAX_DEG,
) -> np.ndarray:
    """Indices ``[S]`` (int64) of a clip's significant frames; frame 0 is always among them.

    Parameters
    ----------
    rotations : float array [F, 18, 4], optional
        Canonical local rotations (preferred; see the module docstring for the angle used).
    positions : float array [F, 18, 3], optional
        World positions, used only when ``rotations`` is None.
    mean_deg, max_deg : float
        A frame is kept when the mean joint angle change since the last kept frame exceeds
        ``mean_deg`` degrees, or any single joint's exceeds ``max_deg``.
    """
    if rotations is not None:
        q = angle_quaternions(rotations)
    elif positions is not None:
        q = angle_quaternions_from_positions(positions)
    else:
        raise ValueError("select_frames needs rotations or positions")
    return select_frames_from_quaternions(q, mean_deg, max_deg)


# --------------------------------------------------------------------------- body frame


def _rotate_y(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v [F, ..., 3]`` about +Y by ``angle [F]`` radians (right-handed)."""
    c = np.cos(angle).reshape(angle.shape + (1,) * (v.ndim - 1 - angle.ndim))
    s = np.sin(angle).reshape(c.shape)
    out = np.empty_like(v, dtype=np.result_type(v, np.float64))
    out[..., 0] = c * v[..., 0] + s * v[..., 2]
    out[..., 1] = v[..., 1]
    out[..., 2] = -s * v[..., 0] + c * v[..., 2]
    return out


def _own_heading(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's heading from its own hip (else shoulder) line, float64 [F] radians (0 where
    it has none), and whether it has one, bool [F]: a frame's values depend on that frame only."""
    ok = np.zeros(pos.shape[0], dtype=bool)
    out = np.zeros(pos.shape[0])
    for left, right in (("l_hip", "r_hip"), ("l_shoulder", "r_shoulder")):
        side = pos[:, CANONICAL_INDEX[left]] - pos[:, CANONICAL_INDEX[right]]
        # facing = side x Y = (-side_z, 0, side_x)
        fx, fz = -side[:, 2], side[:, 0]
        # A side line within ~6 degrees of vertical gives no reliable heading.
        good = ~ok & (np.hypot(fx, fz) > 0.1 * np.linalg.norm(side, axis=-1)) & (np.hypot(fx, fz) > 1e-9)
        out[good] = np.arctan2(fx[good], fz[good])
        ok |= good
    return out, ok


def body_yaw(positions: np.ndarray) -> np.ndarray:
    """Heading ``[F]`` (radians) of each frame from its hip line.

    ``facing = (l_hip - r_hip) x (0, 1, 0)``, ``yaw = atan2(facing_x, facing_z)``; the canonical
    rest pose (left = +X) faces +Z, yaw 0. Where the hip line is (nearly) vertical or
    degenerate the shoulder line is used, and failing that the previous frame's heading.
    """
    out, ok = _own_heading(np.asarray(positions, dtype=np.float64))
    if not ok.all():
        # Carry the last good heading forward (and the first good one backward).
        idx = np.where(ok, np.arange(len(ok)), -1)
        idx = np.maximum.accumulate(idx)
        first = int(np.argmax(ok)) if ok.any() else -1
        idx[idx < 0] = first
        out = out[idx] if first >= 0 else np.zeros_like(out)
    return out


def stature(offsets: np.ndarray | None = None, positions: np.ndarray | None = None) -> float:
    """A clip's height (metres) from its bone lengths: a per-clip constant.

    The length of the bone chain pelvis -> spine_lower -> spine_upper -> collar -> neck -> head
    plus the mean over both legs of hip -> knee -> foot: the head joint's height above the foot
    joints when standing straight. Taken from the canonical ``offsets [18, 3]`` when given,
    else from the median bone lengths over the frames of ``positions [F, 18, 3]``.
    """
    if offsets is not None:
        lengths = np.linalg.norm(np.asarray(offsets, dtype=np.float64), axis=-1)
    elif positions is not None:
        pos = np.asarray(positions, dtype=np.float64)
        bones = pos[:, 1:] - pos[:, CANONICAL_PARENTS[1:]]
        lengths = np.concatenate([[0.0], np.median(np.linalg.norm(bones, axis=-1), axis=0)])
    else:
        raise ValueError("stature needs offsets or positions")
    spine = sum(lengths[CANONICAL_INDEX[n]] for n in _SPINE_CHAIN)
    legs = np.mean([sum(lengths[CANONICAL_INDEX[n]] for n in chain) for chain in _LEG_CHAINS])
    h = float(spine + legs)
    if not (np.isfinite(h) and h > 1e-6):
        raise ValueError(f"cannot compute a stature from these bone lengths (got {h})")
    return h


def normalise(positions: np.ndarray, frames: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body-frame poses of ``frames`` of a clip.

    Parameters
    ----------
    positions : float array [F, 18, 3]
        World positions, metres, Y up.
    frames : int array [S]
        Frames to normalise.
    height : float
        The clip's stature (metres), see :func:`stature`.

    Returns
    -------
    body : float32 array [S, 18, 3]
        ``R_y(-yaw) (p - p_pelvis) / height``: pelvis at the origin, facing +Z, height 1.
    yaw : float32 array [S]
        The heading removed (radians); ``p = R_y(yaw) body * height + pelvis``.
    pelvis : float32 array [S, 3]
        World pelvis position (metres).
    """
    pos = np.asarray(positions, dtype=np.float64)[np.asarray(frames, dtype=np.int64)]
    pelvis = pos[:, 0].copy()
    yaw = body_yaw(pos)
    body = _rotate_y(pos - pelvis[:, None], -yaw) / float(height)
    return body.astype(np.float32), yaw.astype(np.float32), pelvis.astype(np.float32)


def normalise_frames(positions: np.ndarray, frames: np.ndarray, height: float) -> np.ndarray:
    """Body-frame poses of some ``frames`` of a clip, the same float32 values as the rows
    ``frames`` of ``normalise(positions, np.arange(len(positions)), height)[0]``.

    Every step of :func:`normalise` is per frame except :func:`body_yaw`'s heading of a frame
    with no hip or shoulder line of its own (carried from a neighbouring frame): when one of
    ``frames`` is such a frame, the headings come from the whole clip.

    Parameters
    ----------
    positions : float array [F, 18, 3]
        World positions of the whole clip, metres, Y up.
    frames : int array [S]
        Frames to normalise (within ``[0, F)``).
    height : float
        The clip's stature (metres).

    Returns
    -------
    body : float32 array [S, 18, 3]
    """
    return normalise_frames_many([(positions, frames, height)])[0]


def normalise_frames_many(items) -> list[np.ndarray]:
    """:func:`normalise_frames` of several clips in one pass (the same values; one set of numpy
    calls for all the frames instead of one per clip).

    Parameters
    ----------
    items : sequence of (positions [F, 18, 3], frames [S], height)
        Each clip's world positions, the frames wanted and its stature.

    Returns
    -------
    list of float32 arrays [S, 18, 3]
    """
    if not items:
        return []
    idx = [np.asarray(f, dtype=np.int64) for _, f, _ in items]
    counts = [len(f) for f in idx]
    # the frames taken first, then widened (exact): not the whole clip converted
    pos = np.concatenate([np.asarray(p)[f] for (p, _, _), f in zip(items, idx)]).astype(np.float64)
    heights = np.repeat(np.array([float(h) for _, _, h in items], np.float64), counts)
    pelvis = pos[:, 0].copy()
    yaw, ok = _own_heading(pos)
    if not ok.all():
        starts = np.cumsum([0] + counts)
        for k, ((p, _, _), f) in enumerate(zip(items, idx)):
            if not ok[starts[k]:starts[k + 1]].all():
                yaw[starts[k]:starts[k + 1]] = body_yaw(p)[f]
    body = (_rotate_y(pos - pelvis[:, None], -yaw) / heights[:, None, None]).astype(np.float32)
    return np.split(body, np.cumsum(counts)[:-1]) if len(items) > 1 else [body]


def denormalise(body: np.ndarray, yaw: np.ndarray, pelvis: np.ndarray, height: float) -> np.ndarray:
    """World positions ``[S, 18, 3]`` back from :func:`normalise`'s outputs."""
    return _rotate_y(np.asarray(body, dtype=np.float64) * float(height), np.asarray(yaw, dtype=np.float64)) + np.asarray(
        pelvis, dtype=np.float64
    )[:, None]


def jit_enabled() -> bool:
    """Whether the selection kernel is compiled (False under ``NUMBA_DISABLE_JIT=1``)."""
    return numba is not None and os.environ.get("NUMBA_DISABLE_JIT", "0") in ("", "0")
