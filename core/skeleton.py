"""Skeletons, motions and forward kinematics; the canonical 18-joint skeleton.

A :class:`Skeleton` is a joint hierarchy in parent-before-child order; a :class:`Motion` holds
local rotations per frame. Both are frozen dataclasses over plain arrays, checked on creation,
so that a wrong shape fails where it is made rather than deep inside a kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat
from ._jit import Kernel

# The canonical skeleton of shared/spec/FORMATS.md: (name, parent). Order is fixed: array
# indices in every stored blob refer to it, so only ever append.
CANONICAL_JOINTS: tuple[tuple[str, str | None], ...] = (
    ("pelvis", None),
    ("spine_lower", "pelvis"),
    ("spine_upper", "spine_lower"),
    ("collar", "spine_upper"),
    ("neck", "collar"),
    ("head", "neck"),
    ("l_shoulder", "collar"),
    ("l_elbow", "l_shoulder"),
    ("l_hand", "l_elbow"),
    ("r_shoulder", "collar"),
    ("r_elbow", "r_shoulder"),
    ("r_hand", "r_elbow"),
    ("l_hip", "pelvis"),
    ("l_knee", "l_hip"),
    ("l_foot", "l_knee"),
    ("r_hip", "pelvis"),
    ("r_knee", "r_hip"),
    ("r_foot", "r_knee"),
)
CANONICAL_NAMES: tuple[str, ...] = tuple(n for n, _ in CANONICAL_JOINTS)
CANONICAL_INDEX: dict[str, int] = {n: i for i, n in enumerate(CANONICAL_NAMES)}
CANONICAL_PARENTS: np.ndarray = np.array(
    [-1 if p is None else CANONICAL_INDEX[p] for _, p in CANONICAL_JOINTS], dtype=np.int64
)
N_CANONICAL = len(CANONICAL_NAMES)

# Left/right mirror permutation of the canonical joints (the character's own sides).
MIRROR_INDEX: np.ndarray = np.array(
    [
        CANONICAL_INDEX[n.replace("l_", "#").replace("r_", "l_").replace("#", "r_")]
        if n[:2] in ("l_", "r_")
        else CANONICAL_INDEX[n]
        for n in CANONICAL_NAMES
    ],
    dtype=np.int64,
)

# Rest pose of the canonical skeleton: metres, Y up, facing +Z, so the character's left is +X.
# Proportions of an adult of 1.75 m; an imported clip carries its own offsets.
_CANONICAL_REST = {
    "pelvis": (0.0, 0.95, 0.0),
    "spine_lower": (0.0, 0.12, 0.0),
    "spine_upper": (0.0, 0.14, 0.0),
    "collar": (0.0, 0.17, 0.0),
    "neck": (0.0, 0.08, 0.0),
    "head": (0.0, 0.17, 0.0),
    "l_shoulder": (0.18, 0.0, 0.0),
    "l_elbow": (0.29, 0.0, 0.0),
    "l_hand": (0.26, 0.0, 0.0),
    "r_shoulder": (-0.18, 0.0, 0.0),
    "r_elbow": (-0.29, 0.0, 0.0),
    "r_hand": (-0.26, 0.0, 0.0),
    "l_hip": (0.09, -0.03, 0.0),
    "l_knee": (0.0, -0.44, 0.0),
    "l_foot": (0.0, -0.43, 0.0),
    "r_hip": (-0.09, -0.03, 0.0),
    "r_knee": (0.0, -0.44, 0.0),
    "r_foot": (0.0, -0.43, 0.0),
}


def _as_array(a, dtype, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(a, dtype=dtype))
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy.

    Attributes
    ----------
    names : tuple of str, length J
        Joint names, unique.
    parents : int array [J]
        Parent index of each joint, -1 for the root (index 0); parents come before children.
    offsets : float array [J, 3]
        Rest translation of each joint in its parent's frame (the root's: its rest position),
        in the skeleton's own units.
    orders : tuple of str, length J
        Euler order of each joint's rotation channels as listed in its source file
        (``"ZYX"`` means ``R = Rz @ Ry @ Rx``); used when reading and writing Euler angles.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    orders: tuple[str, ...] = ()

    def __post_init__(self):
        names = tuple(self.names)
        parents = _as_array(self.parents, np.int64, "parents")
        offsets = _as_array(self.offsets, np.float64, "offsets")
        orders = tuple(self.orders) if self.orders else ("ZYX",) * len(names)
        j = len(names)
        if j == 0:
            raise ValueError("a skeleton needs at least one joint")
        if len(set(names)) != j:
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"duplicate joint names: {dup}")
        if parents.shape != (j,):
            raise ValueError(f"parents must have shape ({j},), got {parents.shape}")
        if offsets.shape != (j, 3):
            raise ValueError(f"offsets must have shape ({j}, 3), got {offsets.shape}")
        if len(orders) != j:
            raise ValueError(f"orders must have {j} entries, got {len(orders)}")
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, j)):
            raise ValueError("parents must list the root first (-1) and every parent before its child")
        for o in orders:
            if o.upper() not in quat.ORDERS:
                raise ValueError(f"unknown rotation order {o!r}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "orders", tuple(o.upper() for o in orders))

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of joint ``name`` (KeyError naming it when absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r}") from None

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def rest_positions(self) -> np.ndarray:
        """World positions ``[J, 3]`` of the rest pose (all rotations identity)."""
        pos = np.zeros((self.n_joints, 3))
        for j in range(self.n_joints):
            p = self.parents[j]
            pos[j] = self.offsets[j] if p < 0 else pos[p] + self.offsets[j]
        return pos


@dataclass(frozen=True, eq=False)
class Motion:
    """Animation of a skeleton.

    Attributes
    ----------
    skeleton : Skeleton
    rotations : float array [F, J, 4]
        Local joint rotations, unit quaternions (w, x, y, z).
    root_positions : float array [F, 3]
        Root translation per frame, in the skeleton's units (metres for canonical motion).
    fps : float
        Frames per second.
    translations : float array [F, J, 3] or None
        Per-frame local translations overriding ``skeleton.offsets`` for non-root joints
        (BVH files with position channels on joints). None: the offsets hold.
    """

    skeleton: Skeleton
    rotations: np.ndarray
    root_positions: np.ndarray
    fps: float
    translations: np.ndarray | None = field(default=None)

    def __post_init__(self):
        rot = _as_array(self.rotations, np.float64, "rotations")
        root = _as_array(self.root_positions, np.float64, "root_positions")
        j = self.skeleton.n_joints
        if rot.ndim != 3 or rot.shape[1:] != (j, 4):
            raise ValueError(f"rotations must have shape (F, {j}, 4), got {rot.shape}")
        f = rot.shape[0]
        if root.shape != (f, 3):
            raise ValueError(f"root_positions must have shape ({f}, 3), got {root.shape}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a positive number, got {self.fps}")
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "root_positions", root)
        object.__setattr__(self, "fps", float(self.fps))
        if self.translations is not None:
            tr = _as_array(self.translations, np.float64, "translations")
            if tr.shape != (f, j, 3):
                raise ValueError(f"translations must have shape ({f}, {j}, 3), got {tr.shape}")
            object.__setattr__(self, "translations", tr)

    @property
    def n_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def frame_time(self) -> float:
        return 1.0 / self.fps

    def slice(self, start: int, stop: int) -> "Motion":
        """Frames ``start:stop`` as a new Motion."""
        tr = None if self.translations is None else self.translations[start:stop]
        return Motion(self.skeleton, self.rotations[start:stop], self.root_positions[start:stop], self.fps, tr)


def forward_kinematics(motion: Motion, joints=None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations ``[F, J, 4]`` and positions ``[F, J, 3]`` of every joint.

    ``joints`` (indices, optional) restricts the work to those joints and their ancestors;
    the arrays then hold ``[F, len(joints), ...]`` in the order given. Each joint's values are
    the same, bit for bit, whichever joints are asked for.

    One pass over joints in hierarchy order (parents before children); compiled with numba
    (the same arithmetic as :func:`sketchanim.core.quat.mul` and
    :func:`~sketchanim.core.quat.rotate`, so the results are identical to the numpy
    reference :func:`_forward_kinematics_np`, which runs without numba).
    """
    sk = motion.skeleton
    sel = None if joints is None else np.asarray(joints, dtype=np.int64).reshape(-1)
    kernel = _fk_kernel.get()
    if kernel is None:
        grot, gpos = _forward_kinematics_np(motion)
        return (grot, gpos) if sel is None else (grot[:, sel], gpos[:, sel])
    j = sk.n_joints
    parents = np.asarray(sk.parents, dtype=np.int64)  # parents before children (Skeleton checks)
    if sel is not None and sel.size and (sel.min() < 0 or sel.max() >= j):
        raise IndexError(f"joint indices must lie in 0..{j - 1}, got {sel.tolist()}")
    need = np.ones(j, dtype=np.bool_)
    if sel is not None:
        need[:] = False
        for k in sel:
            while k >= 0 and not need[k]:
                need[k] = True
                k = parents[k]
    tr = motion.translations
    has_tr = tr is not None
    offs = np.ascontiguousarray(tr if has_tr else np.asarray(sk.offsets, dtype=np.float64)[None], dtype=np.float64)
    f = motion.n_frames
    grot = np.empty((f, j, 4))
    gpos = np.empty((f, j, 3))
    kernel(np.ascontiguousarray(motion.rotations), np.ascontiguousarray(motion.root_positions), offs, has_tr,
               parents, need, grot, gpos)
    return (grot, gpos) if sel is None else (grot[:, sel], gpos[:, sel])


def _forward_kinematics_np(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """:func:`forward_kinematics` in numpy, vectorised over frames (the reference)."""
    sk = motion.skeleton
    f, j = motion.n_frames, sk.n_joints
    grot = np.empty((f, j, 4))
    gpos = np.empty((f, j, 3))
    lrot = motion.rotations
    for k in range(j):
        p = sk.parents[k]
        if p < 0:
            grot[:, k] = lrot[:, k]
            gpos[:, k] = motion.root_positions
            continue
        off = sk.offsets[k] if motion.translations is None else motion.translations[:, k]
        gpos[:, k] = gpos[:, p] + quat.rotate(grot[:, p], np.broadcast_to(off, (f, 3)))
        grot[:, k] = quat.mul(grot[:, p], lrot[:, k])
    return grot, gpos


def _fk_loop(lrot, root, offs, has_tr, parents, need, grot, gpos):
    """Forward kinematics per frame over the joints marked in ``need`` (parents first)."""
    f_n = lrot.shape[0]
    j_n = lrot.shape[1]
    for f in range(f_n):
        fo = f if has_tr else 0
        for k in range(j_n):
            if not need[k]:
                continue
            p = parents[k]
            if p < 0:
                for c in range(4):
                    grot[f, k, c] = lrot[f, k, c]
                for c in range(3):
                    gpos[f, k, c] = root[f, c]
                continue
            aw, ax, ay, az = grot[f, p, 0], grot[f, p, 1], grot[f, p, 2], grot[f, p, 3]
            # quat.rotate: v + w * t + u x t with t = 2 u x v
            vx, vy, vz = offs[fo, k, 0], offs[fo, k, 1], offs[fo, k, 2]
            tx = 2.0 * (ay * vz - az * vy)
            ty = 2.0 * (az * vx - ax * vz)
            tz = 2.0 * (ax * vy - ay * vx)
            gpos[f, k, 0] = gpos[f, p, 0] + ((vx + aw * tx) + (ay * tz - az * ty))
            gpos[f, k, 1] = gpos[f, p, 1] + ((vy + aw * ty) + (az * tx - ax * tz))
            gpos[f, k, 2] = gpos[f, p, 2] + ((vz + aw * tz) + (ax * ty - ay * tx))
            # quat.mul(parent, local)
            bw, bx, by, bz = lrot[f, k, 0], lrot[f, k, 1], lrot[f, k, 2], lrot[f, k, 3]
            grot[f, k, 0] = aw * bw - ax * bx - ay * by - az * bz
            grot[f, k, 1] = aw * bx + ax * bw + ay * bz - az * by
            grot[f, k, 2] = aw * by - ax * bz + ay * bw + az * bx
            grot[f, k, 3] = aw * bz + ax * by - ay * bx + az * bw


_fk_kernel = Kernel(_fk_loop)  # compiled on first use; None without numba


def world_positions(motion: Motion, joints=None) -> np.ndarray:
    """World positions ``[F, J, 3]`` of every joint (see :func:`forward_kinematics`;
    ``joints`` restricts them to those indices, ``[F, len(joints), 3]``)."""
    return forward_kinematics(motion, joints)[1]


def canonical_skeleton(offsets: np.ndarray | None = None) -> Skeleton:
    """The canonical 18-joint skeleton (metres, Y up, facing +Z).

    ``offsets [18, 3]`` replaces the default adult proportions (a clip's own bone vectors).
    """
    if offsets is None:
        offsets = np.array([_CANONICAL_REST[n] for n in CANONICAL_NAMES])
    return Skeleton(CANONICAL_NAMES, CANONICAL_PARENTS, offsets, ("ZYX",) * N_CANONICAL)


CANONICAL = canonical_skeleton()
