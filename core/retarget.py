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

import math

import numpy as np

from . import quat
from ._jit import Kernel
from .skeleton import (CANONICAL, CANONICAL_INDEX, CANONICAL_PARENTS, N_CANONICAL, Motion, canonical_skeleton,
                       forward_kinematics, world_positions)

__all__ = ["Retargeted", "retarget", "fk_error", "with_positions"]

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
    horn = _horn.get()
    if horn is None:
        return _kabsch_svd(rest, vecs, weights)
    out = np.empty((len(vecs), 3, 3))
    horn(np.ascontiguousarray(rest, dtype=np.float64), np.ascontiguousarray(vecs, dtype=np.float64),
          np.ascontiguousarray(weights, dtype=np.float64), out)
    return out


def _horn_py(rest, vecs, weights, out):
    """Write to ``out [F, 3, 3]`` the rotations best turning ``rest [K, 3]`` onto each frame of
    ``vecs [F, K, 3]`` (least squares, ``weights [K]``): Horn's closed form, the unit quaternion
    of the largest eigenvalue of a symmetric 4x4 matrix, found by cyclic Jacobi rotations.

    The same minimiser as the SVD of :func:`_kabsch_svd` (agrees to ~1e-14), without LAPACK's
    per-matrix overhead: about 3x faster over the frames of a clip.
    """
    f_n = vecs.shape[0]
    kn = rest.shape[0]
    h = np.empty((3, 3))
    a = np.empty((4, 4))
    v = np.empty((4, 4))
    for f in range(f_n):
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(kn):
                    s += weights[k] * rest[k, i] * vecs[f, k, j]
                h[i, j] = s
        sxx, sxy, sxz = h[0, 0], h[0, 1], h[0, 2]
        syx, syy, syz = h[1, 0], h[1, 1], h[1, 2]
        szx, szy, szz = h[2, 0], h[2, 1], h[2, 2]
        a[0, 0] = sxx + syy + szz
        a[0, 1] = syz - szy
        a[0, 2] = szx - sxz
        a[0, 3] = sxy - syx
        a[1, 1] = sxx - syy - szz
        a[1, 2] = sxy + syx
        a[1, 3] = szx + sxz
        a[2, 2] = -sxx + syy - szz
        a[2, 3] = syz + szy
        a[3, 3] = -sxx - syy + szz
        for i in range(4):
            for j in range(i):
                a[i, j] = a[j, i]
        for i in range(4):
            for j in range(4):
                v[i, j] = 1.0 if i == j else 0.0
        # Cyclic Jacobi (converges quadratically: ~7 sweeps to machine precision): rotations zero each off-diagonal pair until none is left.
        for sweep in range(60):
            off = 0.0
            for p in range(3):
                for q in range(p + 1, 4):
                    off += a[p, q] * a[p, q]
            if off == 0.0:
                break
            for p in range(3):
                for q in range(p + 1, 4):
                    apq = a[p, q]
                    if apq == 0.0:
                        continue
                    # An element below rounding of both diagonal entries is zero (after two sweeps,
                    # when only such remnants are left: one sweep fewer than rotating them away).
                    g = 100.0 * abs(apq)
                    if sweep > 1 and abs(a[p, p]) + g == abs(a[p, p]) and abs(a[q, q]) + g == abs(a[q, q]):
                        a[p, q] = 0.0
                        a[q, p] = 0.0
                        continue
                    theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                    t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                    c = 1.0 / math.sqrt(t * t + 1.0)
                    s = t * c
                    for r in range(4):
                        arp = a[r, p]
                        arq = a[r, q]
                        a[r, p] = c * arp - s * arq
                        a[r, q] = s * arp + c * arq
                    for r in range(4):
                        apr = a[p, r]
                        aqr = a[q, r]
                        a[p, r] = c * apr - s * aqr
                        a[q, r] = s * apr + c * aqr
                    for r in range(4):
                        vrp = v[r, p]
                        vrq = v[r, q]
                        v[r, p] = c * vrp - s * vrq
                        v[r, q] = s * vrp + c * vrq
        best = 0
        for i in range(1, 4):
            if a[i, i] > a[best, best]:
                best = i
        w, x, y, z = v[0, best], v[1, best], v[2, best], v[3, best]
        n = math.sqrt(w * w + x * x + y * y + z * z)
        w /= n
        x /= n
        y /= n
        z /= n
        out[f, 0, 0] = 1 - 2 * (y * y + z * z)
        out[f, 0, 1] = 2 * (x * y - w * z)
        out[f, 0, 2] = 2 * (x * z + w * y)
        out[f, 1, 0] = 2 * (x * y + w * z)
        out[f, 1, 1] = 1 - 2 * (x * x + z * z)
        out[f, 1, 2] = 2 * (y * z - w * x)
        out[f, 2, 0] = 2 * (x * z - w * y)
        out[f, 2, 1] = 2 * (y * z + w * x)
        out[f, 2, 2] = 1 - 2 * (x * x + y * y)


_horn = Kernel(_horn_py)  # compiled on first use; None without numba (the SVD runs)


def _kabsch_svd(rest: np.ndarray, vecs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """:func:`_kabsch` by the SVD (the reference, and the path without numba)."""
    h = np.einsum("k,ki,fkj->fij", weights, rest, vecs)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("fij,fjk->fik", u, vt)))
    fix = np.ones((len(vecs), 3))
    fix[:, 2] = d
    return np.einsum("fji,fj,fkj->fik", vt, fix, u)


def fk_error(motion: Motion, positions: np.ndarray) -> np.ndarray:
    """Per-frame, per-joint distance ``[F, J]`` between FK of ``motion`` and ``positions``."""
    return np.linalg.norm(world_positions(motion) - np.asarray(positions), axis=-1)


def with_positions(motion: Motion, positions: np.ndarray) -> Motion:
    """``motion`` with per-frame local joint translations that make its forward kinematics
    reproduce ``positions`` exactly (to float rounding).

    The rotations are kept; each non-root joint's translation is its observed bone
    ``positions[:, j] - positions[:, parent]`` in its parent's world frame, and the root
    follows ``positions[:, 0]``. The bones then have the clip's own, per-frame lengths (a
    non-rigid source's too), which :func:`retarget`'s fixed offsets can only approximate.

    Parameters
    ----------
    motion : Motion
        Canonical (18 joints), e.g. :attr:`Retargeted.motion` or a stored clip's motion.
    positions : float array [F, 18, 3]
        The same frames' canonical world positions (metres).
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.shape != (motion.n_frames, N_CANONICAL, 3):
        raise ValueError(f"positions must have shape ({motion.n_frames}, {N_CANONICAL}, 3), got {p.shape}")
    grot = forward_kinematics(Motion(motion.skeleton, motion.rotations, p[:, 0], motion.fps))[0]
    par = CANONICAL_PARENTS
    tr = np.empty_like(p)
    tr[:, 0] = motion.skeleton.offsets[0]
    kids = np.flatnonzero(par >= 0)
    tr[:, kids] = quat.rotate(quat.inv(grot[:, par[kids]]), p[:, kids] - p[:, par[kids]])
    return Motion(motion.skeleton, motion.rotations, p[:, 0], motion.fps, tr)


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
            rest = np.median(vecs @ rot, axis=0)  # rows R^T v, [3, 3]
            rot = _kabsch(rest, vecs, weights)
        grot[:, j] = quat.from_matrix(rot)
        dirs = _unit(np.median(_unit(vecs @ rot), axis=0))
        offsets[kids] = dirs * lengths[kids, None]
    # Hierarchy order: every parent's world rotation is known before its children need it.
    lrot = np.empty((f, N_CANONICAL, 4))
    local = _local_kernel.get()
    if local is not None:
        local(np.ascontiguousarray(p), grot, offsets, _KIND, _AIM_CHILD, par.astype(np.int64), lrot)
    else:
        _local_rotations_np(p, grot, offsets, lrot)
    lrot = quat.unroll(quat.normalize(lrot), axis=0)
    motion = Motion(canonical_skeleton(offsets), lrot, p[:, 0], fps)
    err = fk_error(motion, p)
    return Retargeted(motion, float(err.mean()), float(err.max()), err.mean(axis=0))


# Per canonical joint: 0 the root, 1 the collar (a Kabsch frame below the pelvis' chain),
# 2 a joint aiming at its one child, 3 a leaf; and the aimed-at child (-1: none).
_KIND = np.array([0 if CANONICAL_PARENTS[j] < 0 else 1 if n == "collar" else 2 if n in _AIM else 3
                  for j, n in enumerate(CANONICAL.names)], dtype=np.int64)
_AIM_CHILD = np.array([_I[_AIM[n]] if n in _AIM else -1 for n in CANONICAL.names], dtype=np.int64)


def _local_rotations_np(p: np.ndarray, grot: np.ndarray, offsets: np.ndarray, lrot: np.ndarray) -> None:
    """Local rotations ``lrot [F, 18, 4]`` (and the world ones of the aimed and leaf joints in
    ``grot``) from the Kabsch frames already in ``grot``: the numpy reference of
    :func:`_local_loop`."""
    f = len(p)
    par = CANONICAL_PARENTS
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


def _local_loop(p, grot, offsets, kind, aim_child, parents, lrot):
    """:func:`_local_rotations_np` per frame, compiled: the arithmetic of ``quat.inv``,
    ``quat.rotate``, ``quat.between`` and ``quat.mul`` written out (sums of squares may round
    differently, within an ulp)."""
    f_n = p.shape[0]
    j_n = kind.size
    for f in range(f_n):
        for j in range(j_n):
            pj = parents[j]
            kd = kind[j]
            if kd == 0:
                for c in range(4):
                    lrot[f, j, c] = grot[f, j, c]
                continue
            gw, gx, gy, gz = grot[f, pj, 0], grot[f, pj, 1], grot[f, pj, 2], grot[f, pj, 3]
            if kd == 1 or kd == 2:
                # inv(parent) = conj / |q|^2
                n2 = ((gw * gw + gx * gx) + gy * gy) + gz * gz
                iw, ix, iy, iz = gw / n2, -gx / n2, -gy / n2, -gz / n2
            if kd == 1:
                bw, bx, by, bz = grot[f, j, 0], grot[f, j, 1], grot[f, j, 2], grot[f, j, 3]
                lrot[f, j, 0] = iw * bw - ix * bx - iy * by - iz * bz
                lrot[f, j, 1] = iw * bx + ix * bw + iy * bz - iz * by
                lrot[f, j, 2] = iw * by - ix * bz + iy * bw + iz * bx
                lrot[f, j, 3] = iw * bz + ix * by - iy * bx + iz * bw
                continue
            if kd == 2:
                ch = aim_child[j]
                vx = p[f, ch, 0] - p[f, j, 0]
                vy = p[f, ch, 1] - p[f, j, 1]
                vz = p[f, ch, 2] - p[f, j, 2]
                # target = rotate(inv(parent), v)
                tx = 2.0 * (iy * vz - iz * vy)
                ty = 2.0 * (iz * vx - ix * vz)
                tz = 2.0 * (ix * vy - iy * vx)
                wx = (vx + iw * tx) + (iy * tz - iz * ty)
                wy = (vy + iw * ty) + (iz * tx - ix * tz)
                wz = (vz + iw * tz) + (ix * ty - iy * tx)
                # between(offsets[child], target)
                ux, uy, uz = offsets[ch, 0], offsets[ch, 1], offsets[ch, 2]
                nu = max(((ux * ux + uy * uy) + uz * uz) ** 0.5, 1e-12)
                ux, uy, uz = ux / nu, uy / nu, uz / nu
                nw = max(((wx * wx + wy * wy) + wz * wz) ** 0.5, 1e-12)
                wx, wy, wz = wx / nw, wy / nw, wz / nw
                d = (ux * wx + uy * wy) + uz * wz
                qw = 1.0 + d
                qx = uy * wz - uz * wy
                qy = uz * wx - ux * wz
                qz = ux * wy - uy * wx
                if qw < 1e-9:  # opposite: any axis perpendicular to u
                    ax, ay, az = 0.0, uz, -uy  # u x (1, 0, 0)
                    if ((ax * ax + ay * ay) + az * az) ** 0.5 < 1e-6:
                        ax, ay, az = -uz, 0.0, ux  # u x (0, 1, 0)
                    qw, qx, qy, qz = 0.0, ax, ay, az
                nq = max((((qw * qw + qx * qx) + qy * qy) + qz * qz) ** 0.5, 1e-12)
                lw, lx, ly, lz = qw / nq, qx / nq, qy / nq, qz / nq
            else:
                lw, lx, ly, lz = 1.0, 0.0, 0.0, 0.0
            lrot[f, j, 0] = lw
            lrot[f, j, 1] = lx
            lrot[f, j, 2] = ly
            lrot[f, j, 3] = lz
            grot[f, j, 0] = gw * lw - gx * lx - gy * ly - gz * lz
            grot[f, j, 1] = gw * lx + gx * lw + gy * lz - gz * ly
            grot[f, j, 2] = gw * ly - gx * lz + gy * lw + gz * lx
            grot[f, j, 3] = gw * lz + gx * ly - gy * lx + gz * lw


_local_kernel = Kernel(_local_loop)  # compiled on first use; None without numba
