"""Canonical world positions -> local rotations on the canonical skeleton.

Importers map a source onto the 18 canonical joints as *positions*; export and blending need
*rotations*. :func:`retarget` builds a :class:`~sketchanim.core.skeleton.Motion` on a canonical
skeleton carrying this clip's own bone lengths, whose forward kinematics reproduces the
positions:

* joints with one child (spine, neck, shoulders, elbows, hips, knees) get the shortest swing,
  in their parent's frame, that turns the rest bone onto the observed bone (no twist: the
  positions hold none);
* the pelvis and the collar, with three children each (spine_lower or neck, and the two hips
  or shoulders), get a full frame: first from two vectors (up = towards spine_lower / neck,
  side = right to left hip / shoulder), then refined by alternating the children's median
  vectors in that frame with the per-frame rotation that best fits them (Kabsch, each child
  weighed by the joints it carries), so the error of a non-rigid source is shared instead of
  all landing on one child;
* the leaves (head, hands, feet) keep their parent's rotation.

Bone offsets are the clip's median bone lengths; single-child chains point along the rest
directions of the default canonical skeleton (a T-pose, Y up, facing +Z), and the children of
the pelvis and collar along their median direction in that joint's frame (the angle of the
hips below the pelvis differs between sources). Exact reproduction is impossible where the
source is not rigid at the pelvis or collar (CMU's lowerback, the clavicles and the neck move
between the root, the hips and the spine; the skipped joints make the three children of those
frames drift relative to each other): :attr:`Retargeted.mean_error` measures it. On the shared
test data the mean FK error is 0.0-1.9 cm per file (median about 0.5 cm; modern dance, where
the shoulders shrug most, is the worst).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .skeleton import CANONICAL, CANONICAL_INDEX, CANONICAL_PARENTS, N_CANONICAL, Motion, canonical_skeleton, world_positions

__all__ = ["Retargeted", "retarget", "fk_error"]

_I = CANONICAL_INDEX
# The single child that a joint's swing aims at.
_AIM = {
    "spine_lower": "spine_upper",
    "spine_upper": "collar",
    "neck": "head",
    "l_shoulder": "l_elbow",
    "l_elbow": "l_hand",
    "r_shoulder": "r_elbow",
    "r_elbow": "r_hand",
    "l_hip": "l_knee",
    "l_knee": "l_foot",
    "r_hip": "r_knee",
    "r_knee": "r_foot",
}
# Joints with a frame from two vectors: (joint, up child, left child, right child).
_FRAMES = (("pelvis", "spine_lower", "l_hip", "r_hip"), ("collar", "neck", "l_shoulder", "r_shoulder"))


@dataclass(frozen=True, eq=False)
class Retargeted:
    """A canonical motion and how well it reproduces the positions it came from.

    Attributes
    ----------
    motion : Motion
        On ``canonical_skeleton(offsets)``, metres; ``fps`` as given.
    mean_error : float
        Mean over frames and joints of the FK position error, metres.
    max_error : float
        Largest FK position error, metres.
    joint_mean_error : float array [18]
        Mean FK error per canonical joint, metres.
    """

    motion: Motion
    mean_error: float
    max_error: float
    joint_mean_error: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _frame(up: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Rotations ``[F, 4]`` taking rest (+Y up, +X side) onto the given vectors ``[F, 3]``."""
    y = _unit(up)
    x = side - np.sum(side * y, axis=-1, keepdims=True) * y
    # A side vector along the spine (degenerate pose): fall back on any perpendicular.
    bad = np.linalg.norm(x, axis=-1) < 1e-9
    if np.any(bad):
        alt = np.cross(y[bad], np.array([0.0, 0.0, 1.0]))
        x[bad] = alt
    x = _unit(x)
    z = np.cross(x, y)
    return quat.from_matrix(np.stack([x, y, z], axis=-1))


def _subtree_size(j: int) -> int:
    return 1 + sum(_subtree_size(int(c)) for c in np.nonzero(CANONICAL_PARENTS == j)[0])


def _kabsch(rest: np.ndarray, vecs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Rotations ``[F, 3, 3]`` best turning the rows of ``rest [K, 3]`` onto ``vecs [F, K, 3]``
    (least squares with per-row ``weights [K]``)."""
    h = np.einsum("k,ki,fkj->fij", weights, rest, vecs)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("fij,fjk->fik", u, vt)))
    fix = np.ones((len(vecs), 3))
    fix[:, 2] = d
    return np.einsum("fji,fj,fkj->fik", vt, fix, u)


def fk_error(motion: Motion, positions: np.ndarray) -> np.ndarray:
    """Per-frame, per-joint distance ``[F, J]`` between FK of ``motion`` and ``positions``."""
    return np.linalg.norm(world_positions(motion) - np.asarray(positions), axis=-1)


def retarget(positions: np.ndarray, fps: float) -> Retargeted:
    """Local rotations on the canonical skeleton reproducing world positions.

    Parameters
    ----------
    positions : float array [F, 18, 3]
        Canonical joint positions, metres, Y up, ``CANONICAL_NAMES`` order.
    fps : float
        Frame rate of the motion.

    Returns
    -------
    Retargeted
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (N_CANONICAL, 3) or len(p) == 0:
        raise ValueError(f"positions must have shape (F, {N_CANONICAL}, 3) with F > 0, got {p.shape}")
    f = len(p)
    par = CANONICAL_PARENTS
    bones = p - p[:, np.maximum(par, 0)]
    lengths = np.median(np.linalg.norm(bones, axis=-1), axis=0)
    rest_dir = _unit(CANONICAL.offsets)
    grot = np.empty((f, N_CANONICAL, 4))
    offsets = rest_dir * lengths[:, None]
    offsets[0] = p[0, 0]  # the root's rest position (FK uses root_positions anyway)
    for name, up, left, right in _FRAMES:
        j = _I[name]
        kids = [_I[up], _I[left], _I[right]]
        vecs = bones[:, kids]  # [F, 3, 3]
        # A child's error moves its whole subtree: weigh it by the joints it carries.
        weights = np.array([_subtree_size(k) for k in kids], dtype=np.float64)
        rot = quat.to_matrix(_frame(vecs[:, 0], vecs[:, 1] - vecs[:, 2]))
        # Alternate: the children's median local vectors, then the rotation that best fits
        # them in each frame (Kabsch), so the error is shared rather than put on the limbs.
        for _ in range(3):
            rest = np.median(np.einsum("fji,fkj->fki", rot, vecs), axis=0)  # R^T v, [3, 3]
            rot = _kabsch(rest, vecs, weights)
        grot[:, j] = quat.from_matrix(rot)
        dirs = _unit(np.median(_unit(np.einsum("fji,fkj->fki", rot, vecs)), axis=0))
        offsets[kids] = dirs * lengths[kids, None]
    # Hierarchy order: every parent's world rotation is known before its children need it.
    lrot = np.empty((f, N_CANONICAL, 4))
    names = CANONICAL.names
    for j in range(N_CANONICAL):
        n = names[j]
        pj = par[j]
        if pj < 0:
            lrot[:, j] = grot[:, j]
            continue
        if n in ("collar",):
            lrot[:, j] = quat.mul(quat.inv(grot[:, pj]), grot[:, j])
            continue
        if n in _AIM:
            c = _I[_AIM[n]]
            target = quat.rotate(quat.inv(grot[:, pj]), p[:, c] - p[:, j])
            lrot[:, j] = quat.between(np.broadcast_to(offsets[c], target.shape), target)
        else:  # leaves
            lrot[:, j] = quat.identity((f,))
        grot[:, j] = quat.mul(grot[:, pj], lrot[:, j])
    lrot = quat.unroll(quat.normalize(lrot), axis=0)
    motion = Motion(canonical_skeleton(offsets), lrot, p[:, 0], fps)
    err = fk_error(motion, p)
    return Retargeted(motion, float(err.mean()), float(err.max()), err.mean(axis=0))
