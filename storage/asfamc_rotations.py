"""Acclaim bone rotations: the ASF axis frame composed with an AMC frame's Euler angles, as
quaternions (a compiled loop over every frame and bone where numba is present)."""

from __future__ import annotations

import numpy as np

from sketchanim.core import quat
from sketchanim.core._jit import Kernel

_AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


# ---------------------------------------------------------------------------------------------
# Rotations


def _compose(order: str, angles: np.ndarray) -> np.ndarray:
    """Quaternions ``[..., 4]`` of rotations about the axes in ``order`` (letters ``x y z``),
    the first applied first, by ``angles [..., len(order)]`` (radians)."""
    angles = np.asarray(angles, dtype=np.float64)
    q = quat.identity(angles.shape[:-1])
    for k, a in enumerate(order):
        q = quat.mul(quat.from_axis_angle(_AXES[a], angles[..., k]), q)
    return q


def _conjugate(c: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``C @ M @ C^-1`` for a frame quaternion ``c [4]`` and rotations ``m [..., 4]``."""
    return quat.normalize(quat.mul(quat.mul(c, m), quat.conj(c)))


def _bone_rotations(c: np.ndarray, order: str, angles: np.ndarray) -> np.ndarray:
    """``_conjugate(c, _compose(order, angles))`` for ``angles [F, len(order)]``: ``[F, 4]``.

    Compiled (numba) where available: the same products in the same order, the cosines and
    sines from numpy as before; only the final normalisation's sum of squares may round
    differently (within 1 ulp). About 10x faster than the numpy chain on CMU takes.
    """
    angles = np.asarray(angles, dtype=np.float64)
    kernel = _bone_kernel.get() if angles.ndim == 2 else None
    if kernel is None:
        return _conjugate(c, _compose(order, angles))
    half = angles / 2
    axes = np.array(["xyz".index(a) + 1 for a in order], dtype=np.int64)
    out = np.empty((len(angles), 4))
    kernel(np.asarray(c, dtype=np.float64), np.cos(half), np.sin(half), axes, out)
    return out


def _bone_loop(c, cs, sn, axes, out):
    """Per frame: ``q = R_axes[-1] ... R_axes[0]`` from half-angle cosines/sines, then
    ``normalize(c q conj(c))`` (the products of :func:`quat.mul`, written out)."""
    cw, cx, cy, cz = c[0], c[1], c[2], c[3]
    for f in range(cs.shape[0]):
        qw, qx, qy, qz = 1.0, 0.0, 0.0, 0.0
        for k in range(axes.size):
            co = cs[f, k]
            si = sn[f, k]
            aw = co
            ax = si if axes[k] == 1 else si * 0.0
            ay = si if axes[k] == 2 else si * 0.0
            az = si if axes[k] == 3 else si * 0.0
            nw = aw * qw - ax * qx - ay * qy - az * qz
            nx = aw * qx + ax * qw + ay * qz - az * qy
            ny = aw * qy - ax * qz + ay * qw + az * qx
            nz = aw * qz + ax * qy - ay * qx + az * qw
            qw, qx, qy, qz = nw, nx, ny, nz
        # t = c * q
        tw = cw * qw - cx * qx - cy * qy - cz * qz
        tx = cw * qx + cx * qw + cy * qz - cz * qy
        ty = cw * qy - cx * qz + cy * qw + cz * qx
        tz = cw * qz + cx * qy - cy * qx + cz * qw
        # r = t * conj(c)
        bw, bx, by, bz = cw, -cx, -cy, -cz
        rw = tw * bw - tx * bx - ty * by - tz * bz
        rx = tw * bx + tx * bw + ty * bz - tz * by
        ry = tw * by - tx * bz + ty * bw + tz * bx
        rz = tw * bz + tx * by - ty * bx + tz * bw
        n = max((rw * rw + rx * rx) + (ry * ry + rz * rz), 0.0) ** 0.5
        n = max(n, 1e-12)
        out[f, 0] = rw / n
        out[f, 1] = rx / n
        out[f, 2] = ry / n
        out[f, 3] = rz / n


_bone_kernel = Kernel(_bone_loop)  # compiled on first use; None without numba
