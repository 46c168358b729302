"""Quaternion algebra over ``[..., 4]`` arrays, scalar first ``(w, x, y, z)``.

Every function is vectorised over leading axes and broadcasts like numpy. Rotations are
active: ``rotate(q, v)`` turns the vector ``v`` by ``q``; ``mul(a, b)`` applies ``b`` first,
then ``a`` (as matrices: ``R(a) @ R(b)``).

Euler angles follow the BVH convention: an order string such as ``"ZYX"`` lists the axes as the
channels appear in the file, and the rotation is ``R = R_Z @ R_Y @ R_X`` (intrinsic), which is
scipy's upper-case order string. Conversions to and from Euler angles and matrices go through
``scipy.spatial.transform.Rotation`` (well tested, handles gimbal lock); the small algebra is
written out because scipy's object wrapper is slower than plain array arithmetic for it.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from ._jit import Kernel

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def identity(shape: tuple[int, ...] = (), dtype=np.float64) -> np.ndarray:
    """Identity quaternions of shape ``shape + (4,)``."""
    q = np.zeros(tuple(shape) + (4,), dtype=dtype)
    q[..., 0] = 1.0
    return q


def normalize(q: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Unit quaternions ``[..., 4]``."""
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), eps)


def conj(q: np.ndarray) -> np.ndarray:
    """Conjugate ``[..., 4]``: the inverse of a unit quaternion."""
    return q * np.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def inv(q: np.ndarray) -> np.ndarray:
    """Inverse ``[..., 4]`` of (not necessarily unit) quaternions."""
    return conj(q) / np.sum(q * q, axis=-1, keepdims=True)


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` ``[..., 4]``: rotation ``b`` then ``a``."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v [..., 3]`` by unit quaternions ``q [..., 4]``."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions ``[..., 4]`` from axes ``[..., 3]`` (any length) and angles (radians)."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)[..., None]
    n = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    return np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * n], axis=-1)


def to_axis_angle(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit axes ``[..., 3]`` and angles ``[...]`` in ``[0, pi]`` (radians)."""
    q = unroll_to_positive(q)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    axis = np.where(s[..., None] > 1e-12, q[..., 1:] / np.maximum(s, 1e-12)[..., None], [1.0, 0.0, 0.0])
    return axis, angle


def unroll_to_positive(q: np.ndarray) -> np.ndarray:
    """The representative with ``w >= 0`` of each quaternion ``[..., 4]``."""
    return np.where(q[..., :1] < 0, -q, q)


def log(q: np.ndarray) -> np.ndarray:
    """Logarithm of unit quaternions: rotation vectors ``[..., 3]`` divided by 2 (radians)."""
    w = np.clip(q[..., 0], -1.0, 1.0)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    half = np.arctan2(s, w)
    scale = np.where(s > 1e-12, half / np.maximum(s, 1e-12), 1.0)
    return q[..., 1:] * scale[..., None]


def exp(v: np.ndarray) -> np.ndarray:
    """Inverse of :func:`log`: unit quaternions ``[..., 4]`` from ``[..., 3]``."""
    half = np.linalg.norm(v, axis=-1)
    scale = np.where(half > 1e-12, np.sin(half) / np.maximum(half, 1e-12), 1.0)
    return np.concatenate([np.cos(half)[..., None], v * scale[..., None]], axis=-1)


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors ``[..., 3]`` (axis times angle in radians, angle in [0, pi])."""
    return 2.0 * log(unroll_to_positive(q))


def from_rotvec(v: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[..., 4]`` from rotation vectors ``[..., 3]`` (radians)."""
    return exp(np.asarray(v, dtype=np.float64) / 2.0)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical interpolation from ``a`` (t=0) to ``b`` (t=1) along the shorter arc.

    ``a``, ``b``: ``[..., 4]`` unit quaternions; ``t`` broadcasts against ``[...]``.
    """
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-6
    safe = np.where(near, 1.0, sin_t)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(near, t, np.sin(t * theta) / safe)
    return normalize(wa * a + wb * b)


def unroll(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so that consecutive quaternions stay in one hemisphere.

    ``q``: ``[..., 4]``; returns a copy where ``dot(q[i], q[i-1]) >= 0`` along ``axis``.
    """
    q = np.moveaxis(np.array(q, dtype=np.float64, copy=True), axis, 0)
    if len(q) > 1:
        d = np.sum(q[1:] * q[:-1], axis=-1)
        # Cumulative parity of sign flips: each negative dot flips every later quaternion.
        flips = np.cumsum(d < 0, axis=0) % 2
        q[1:] = np.where(flips[..., None] == 1, -q[1:], q[1:])
    return np.moveaxis(q, 0, axis)


def between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc unit quaternions ``[..., 4]`` turning direction ``u`` onto ``v`` ``[..., 3]``."""
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    d = np.sum(u * v, axis=-1, keepdims=True)
    c = np.cross(u, v)
    q = np.concatenate([1.0 + d, c], axis=-1)
    # Opposite vectors: any axis perpendicular to u.
    opposite = (1.0 + d[..., 0]) < 1e-9
    if np.any(opposite):
        alt = np.cross(u, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(alt, axis=-1, keepdims=True) < 1e-6
        alt = np.where(small, np.cross(u, np.array([0.0, 1.0, 0.0])), alt)
        q = np.where(opposite[..., None], np.concatenate([np.zeros_like(d), alt], axis=-1), q)
    return normalize(q)


def _check_order(order: str) -> str:
    order = order.upper()
    if order not in ORDERS:
        raise ValueError(f"rotation order must be one of {ORDERS}, got {order!r}")
    return order


def _to_scipy(q: np.ndarray) -> Rotation:
    flat = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    return Rotation.from_quat(flat[:, [1, 2, 3, 0]])


def _from_scipy(r: Rotation, shape: tuple[int, ...]) -> np.ndarray:
    xyzw = r.as_quat().reshape(shape + (4,))
    return xyzw[..., [3, 0, 1, 2]]


_AXIS = {"X": 1, "Y": 2, "Z": 3}


def from_euler(angles: np.ndarray, order: str, degrees: bool = True) -> np.ndarray:
    """Quaternions ``[..., 4]`` from Euler angles ``[..., 3]`` listed in ``order``.

    ``angles[..., k]`` is the angle about axis ``order[k]``; the rotation is the intrinsic
    product ``R_order[0] @ R_order[1] @ R_order[2]`` (the BVH channel convention).
    Built directly from one half-angle quaternion per axis: several times faster than
    scipy's ``Rotation.from_euler`` on the millions of rotations an import converts, and
    checked against it in the tests.
    """
    order = _check_order(order)
    angles = np.asarray(angles, dtype=np.float64)
    kernel = _euler_kernel.get() if angles.ndim >= 1 and angles.shape[-1] == 3 else None
    fast = kernel is not None
    if fast:  # one copy here rather than two of the cosines and sines (elementwise: same values)
        angles = np.ascontiguousarray(angles)
    half = np.radians(angles) * 0.5 if degrees else angles * 0.5
    c, s = np.cos(half), np.sin(half)
    if fast:
        # The same three-factor product, compiled (bit-identical: the same operations).
        out = np.empty(angles.shape[:-1] + (4,))
        axes = np.array([_AXIS[ax] for ax in order], dtype=np.int64)
        kernel(c.reshape(-1, 3), s.reshape(-1, 3), axes, out.reshape(-1, 4))
        return out
    out = None
    for k, ax in enumerate(order):
        q = np.zeros(angles.shape[:-1] + (4,))
        q[..., 0] = c[..., k]
        q[..., _AXIS[ax]] = s[..., k]
        out = q if out is None else mul(out, q)
    return out


def _euler_loop(c, s, axes, out):
    """``mul(mul(q0, q1), q2)`` per row, ``q_k`` the half-angle quaternion ``(c_k, s_k e_axes[k])``
    with zeros elsewhere: :func:`mul`'s arithmetic written out, zeros included (signed zeros
    and all, so the result is the numpy chain's bit for bit)."""
    for r in range(c.shape[0]):
        qw, qx, qy, qz = 0.0, 0.0, 0.0, 0.0
        for k in range(3):
            bw = c[r, k]
            bx = s[r, k] if axes[k] == 1 else 0.0
            by = s[r, k] if axes[k] == 2 else 0.0
            bz = s[r, k] if axes[k] == 3 else 0.0
            if k == 0:
                qw, qx, qy, qz = bw, bx, by, bz
                continue
            nw = qw * bw - qx * bx - qy * by - qz * bz
            nx = qw * bx + qx * bw + qy * bz - qz * by
            ny = qw * by - qx * bz + qy * bw + qz * bx
            nz = qw * bz + qx * by - qy * bx + qz * bw
            qw, qx, qy, qz = nw, nx, ny, nz
        out[r, 0] = qw
        out[r, 1] = qx
        out[r, 2] = qy
        out[r, 3] = qz


_euler_kernel = Kernel(_euler_loop)  # compiled on first use; None without numba


def to_euler(q: np.ndarray, order: str, degrees: bool = True) -> np.ndarray:
    """Euler angles ``[..., 3]`` in ``order`` (see :func:`from_euler`) of quaternions ``[..., 4]``."""
    order = _check_order(order)
    q = np.asarray(q, dtype=np.float64)
    shape = q.shape[:-1]
    if q.size == 0:
        return np.zeros(shape + (3,))
    with warnings.catch_warnings():
        # Gimbal lock is resolved by scipy (third angle set to zero): not an error for us.
        warnings.simplefilter("ignore", UserWarning)
        e = _to_scipy(q).as_euler(order, degrees=degrees)
    return e.reshape(shape + (3,))


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[..., 4]`` from rotation matrices ``[..., 3, 3]``."""
    m = np.asarray(m, dtype=np.float64)
    shape = m.shape[:-2]
    return _from_scipy(Rotation.from_matrix(m.reshape(-1, 3, 3)), shape)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` of unit quaternions ``[..., 4]``."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle ``[...]`` (radians, in [0, pi]) of ``inv(a) * b``."""
    d = np.abs(np.sum(a * b, axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def yaw(q: np.ndarray) -> np.ndarray:
    """Heading angle ``[...]`` (radians) about the vertical axis: where the rotated +Z points."""
    f = rotate(q, np.array([0.0, 0.0, 1.0]))
    return np.arctan2(f[..., 0], f[..., 2])
