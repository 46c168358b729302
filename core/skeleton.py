"""Skeletons, motions and forward kinematics; the canonical 18-joint skeleton.

A :class:`Skeleton` is a joint hierarchy in parent-before-child order; a :class:`Motion` holds
local rotations per frame. Both are frozen dataclasses over plain arrays, checked on creation,
so that a wrong shape fails where it is made rather than deep inside a kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat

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


def forward_kinematics(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """World rotations ``[F, J, 4]`` and positions ``[F, J, 3]`` of every joint.

    One pass over joints in hierarchy order; each step is vectorised over frames.
    """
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


def world_positions(motion: Motion) -> np.ndarray:
    """World positions ``[F, J, 3]`` of every joint (see :func:`forward_kinematics`)."""
    return forward_kinematics(motion)[1]


def canonical_skeleton(offsets: np.ndarray | None = None) -> Skeleton:
    """The canonical 18-joint skeleton (metres, Y up, facing +Z).

    ``offsets [18, 3]`` replaces the default adult proportions (a clip's own bone vectors).
    """
    if offsets is None:
        offsets = np.array([_CANONICAL_REST[n] for n in CANONICAL_NAMES])
    return Skeleton(CANONICAL_NAMES, CANONICAL_PARENTS, offsets, ("ZYX",) * N_CANONICAL)


CANONICAL = canonical_skeleton()
