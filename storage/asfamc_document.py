"""An ASF skeleton (:class:`AsfSkeleton`) and an AMC motion on it (:class:`AmcDocument`), as
read, and the error that names the file and line (:class:`AsfAmcError`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sketchanim.core.skeleton import Motion, Skeleton, world_positions

from .asfamc_rotations import _compose

_ROT_DOFS = ("rx", "ry", "rz")
_TRANS_DOFS = ("tx", "ty", "tz")
_ALL_DOFS = _ROT_DOFS + _TRANS_DOFS + ("l",)


class AsfAmcError(ValueError):
    """An ASF or AMC file that cannot be read; the message names the file and, where known, the line."""

    def __init__(self, path, message: str, line: int | None = None):
        self.path = str(path)
        self.line = line
        where = self.path if line is None else f"{self.path}, line {line}"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True, eq=False)
class AsfSkeleton:
    """An Acclaim skeleton file.

    Bones are listed parents first (the file's order when it already is). Lengths are in the
    file's own units; angles in degrees whatever the file declared.

    Attributes
    ----------
    names : tuple of str, length B
        Bone names (the root is not a bone).
    parents : int array [B]
        Parent bone index of each bone, -1 for bones hanging from the root.
    directions : float array [B, 3]
        Unit direction of each bone in the ASF world frame, rest pose.
    lengths : float array [B]
        Bone lengths, file units.
    axis_angles : float array [B, 3]
        The ``axis`` angles (degrees) about the axes of ``axis_orders``, in that order.
    axis_orders : tuple of str, length B
        Axis letters of each bone's ``axis`` line, e.g. ``"XYZ"``.
    dofs : tuple of tuple of str, length B
        Each bone's ``dof`` tokens, lower case, in file order (e.g. ``("rx", "rz")``); empty
        for bones that never appear in an AMC.
    units : dict
        ``:units`` entries: ``"length"`` and ``"mass"`` as floats, ``"angle"`` as ``"deg"`` or
        ``"rad"``, anything else as written.
    root_order : tuple of str
        The root's AMC value order, lower case (e.g. ``("tx", "ty", "tz", "rx", "ry", "rz")``).
    root_axis : str
        Axis order of the root ``orientation``, upper case.
    root_position : float array [3]
        ASF root position, file units.
    root_orientation : float array [3]
        ASF root orientation angles (degrees) about the axes of ``root_axis``.
    source : str
        The path as given.
    name : str
        The ``:name`` entry (empty when absent).
    warnings : tuple of str
        Non-fatal problems, each naming the file.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    directions: np.ndarray
    lengths: np.ndarray
    axis_angles: np.ndarray
    axis_orders: tuple[str, ...]
    dofs: tuple[tuple[str, ...], ...]
    units: dict
    root_order: tuple[str, ...]
    root_axis: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    source: str
    name: str = ""
    warnings: tuple[str, ...] = field(default=())

    @property
    def n_bones(self) -> int:
        return len(self.names)

    @property
    def length_unit(self) -> float:
        """The declared ``:units length`` value (1.0 when absent)."""
        return float(self.units.get("length", 1.0))

    def index(self, name: str) -> int:
        """Index of bone ``name`` (KeyError naming it when absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"{self.source}: no bone named {name!r}") from None

    def axis_rotations(self) -> np.ndarray:
        """Quaternions ``[B, 4]`` of the bone frames ``C`` (see the module notes)."""
        return np.stack([_compose(o.lower(), np.radians(a)) for o, a in zip(self.axis_orders, self.axis_angles)])

    def root_rotation(self) -> np.ndarray:
        """Quaternion ``[4]`` of the root frame ``C_root`` from ``orientation``."""
        return _compose(self.root_axis.lower(), np.radians(self.root_orientation))

    def leaves(self) -> np.ndarray:
        """Indices of bones without children."""
        has_child = np.zeros(self.n_bones, dtype=bool)
        has_child[self.parents[self.parents >= 0]] = True
        return np.nonzero(~has_child)[0]

    def skeleton(self) -> tuple[Skeleton, np.ndarray, np.ndarray]:
        """The joint skeleton of the module notes.

        Returns
        -------
        skeleton : Skeleton
            ``1 + B + n_leaves`` joints: root, bone starts, leaf end sites; offsets in file units.
        bone_joint : int array [B]
            Joint index of each bone's start (``1 + b``).
        bone_end_joint : int array [B]
            Joint index of each bone's end (its first child's start, or its end site).
        """
        b = self.n_bones
        vec = self.lengths[:, None] * self.directions
        leaves = self.leaves()
        taken = {"root", *self.names}
        end_names = []
        for k in leaves:
            n = f"{self.names[k]}_end"
            while n in taken:
                n += "_"
            taken.add(n)
            end_names.append(n)
        names = ("root",) + self.names + tuple(end_names)
        parents = np.concatenate([[-1], np.where(self.parents < 0, 0, self.parents + 1), leaves + 1])
        offsets = np.zeros((len(names), 3))
        offsets[0] = self.root_position
        has_parent = self.parents >= 0
        offsets[1 : 1 + b][has_parent] = vec[self.parents[has_parent]]
        offsets[1 + b :] = vec[leaves]
        # ZYX is the BVH spelling of Acclaim's "rx ry rz" (M = Rz @ Ry @ Rx): a sensible order
        # for writing these rotations back out as Euler angles.
        sk = Skeleton(names, parents, offsets, ("ZYX",) * len(names))
        bone_joint = np.arange(1, b + 1)
        bone_end_joint = np.empty(b, dtype=np.int64)
        bone_end_joint[leaves] = np.arange(1 + b, 1 + b + len(leaves))
        for k in range(b - 1, -1, -1):  # reverse, so the first child listed wins
            p = self.parents[k]
            if p >= 0:
                bone_end_joint[p] = 1 + k
        return sk, bone_joint, bone_end_joint


@dataclass(frozen=True, eq=False)
class AmcDocument:
    """An AMC motion on the joint skeleton of its ASF.

    Attributes
    ----------
    skeleton : Skeleton
        Root, one joint per bone at the bone's start, one end site per leaf (file units).
    motion : Motion
        ``F`` frames of local rotations; ``world_positions(motion)`` gives ``[F, J, 3]``.
    frame_ids : int array [F]
        Frame numbers as written in the file (1-based in CMU files).
    warnings : tuple of str
        Non-fatal problems, each naming the file.
    source : str
        The AMC path as given.
    length_unit : float
        The ASF's declared ``:units length`` value (0.45 for CMU).
    asf : AsfSkeleton
        The skeleton file it was read with.
    bone_joint : int array [B]
        Joint index of each ASF bone's start.
    bone_end_joint : int array [B]
        Joint index of each ASF bone's end.
    values : dict of str -> float array [F, n]
        The raw AMC values per bone (``"root"`` included), in dof order, as written.
    """

    skeleton: Skeleton
    motion: Motion
    frame_ids: np.ndarray
    warnings: tuple[str, ...]
    source: str
    length_unit: float
    asf: AsfSkeleton
    bone_joint: np.ndarray
    bone_end_joint: np.ndarray
    values: dict = field(default_factory=dict)

    @property
    def fps(self) -> float:
        return self.motion.fps

    @property
    def n_frames(self) -> int:
        return self.motion.n_frames

    @property
    def bone_names(self) -> tuple[str, ...]:
        return self.asf.names

    def world_positions(self) -> np.ndarray:
        """World positions ``[F, J, 3]`` of every joint (file units)."""
        return world_positions(self.motion)

    def bone_start_positions(self, positions: np.ndarray | None = None) -> np.ndarray:
        """World positions ``[F, B, 3]`` of each bone's start (pass ``positions`` to reuse FK)."""
        pos = self.world_positions() if positions is None else positions
        return pos[:, self.bone_joint]

    def bone_end_positions(self, positions: np.ndarray | None = None) -> np.ndarray:
        """World positions ``[F, B, 3]`` of each bone's end (pass ``positions`` to reuse FK)."""
        pos = self.world_positions() if positions is None else positions
        return pos[:, self.bone_end_joint]
