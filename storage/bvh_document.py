"""A BVH file as read: its skeleton, motion and channels (:class:`BvhDocument`), the error that
names the file and line (:class:`BvhError`), and the document built from a parsed header and
MOTION block."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..core import quat
from ..core.skeleton import Motion, Skeleton

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
# Channel names are matched without regard to case (Blender does the same); stored as above.
_CHANNEL_NAMES = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}
_AXIS = {"X": 0, "Y": 1, "Z": 2}


class BvhError(ValueError):
    """A BVH file that cannot be read.

    Attributes
    ----------
    source : str
        The file (or the ``source`` name given to :func:`parse_bvh`).
    line : int or None
        1-based line number of the problem, None when it concerns the whole file.
    reason : str
        The problem without the location.
    """

    def __init__(self, reason: str, source: str = "<string>", line: int | None = None):
        self.reason = reason
        self.source = source
        self.line = line
        where = f"{source}, line {line}" if line is not None else source
        super().__init__(f"{where}: {reason}")


@dataclass(frozen=True, eq=False)
class BvhDocument:
    """Everything a BVH file holds, in the file's own units and axes.

    Attributes
    ----------
    skeleton : Skeleton
        Joints in file order (depth first, parents before children). ``offsets [J, 3]`` are the
        OFFSETs as written; ``orders`` the per-joint rotation order of the channels (joints with
        fewer than three rotation channels get the missing axes appended, whose angles are 0;
        joints with none get the file's most common order).
    motion : Motion
        ``rotations [F, J, 4]`` unit quaternions (w, x, y, z); ``root_positions [F, 3]`` the
        root's OFFSET with its position channels substituted; ``translations [F, J, 3]`` only
        when a non-root joint has position channels (OFFSETs with the channels substituted,
        row 0 equal to ``root_positions``), else None. ``fps = 1 / frame_time``.
    end_sites : dict int -> float array [3]
        Joint index -> End Site offset, for the joints that have one.
    channels : tuple of tuple of str, length J
        Each joint's channels as listed, names normalised to ``Xposition`` ... ``Zrotation``.
    values : float array [F, C]
        The MOTION block as read, C the total channel count, columns in file order.
    frame_time : float
        Seconds per frame as written in the file.
    warnings : tuple of str
        What was forgiven while reading; each message names the file.
    source : str
        The path as given (or the name given to :func:`parse_bvh`).
    """

    skeleton: Skeleton
    motion: Motion
    end_sites: dict
    channels: tuple
    values: np.ndarray
    frame_time: float
    warnings: tuple = ()
    source: str = "<string>"

    @property
    def n_frames(self) -> int:
        return self.motion.n_frames

    @property
    def names(self) -> tuple[str, ...]:
        return self.skeleton.names


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    offset: tuple[float, float, float] | None = None
    channels: tuple[str, ...] = ()
    end_site: tuple[float, float, float] | None = None


@dataclass
class _Header:
    joints: list
    declared_frames: int
    frame_time: float
    data_start: int  # character offset where the MOTION rows begin
    data_line: int  # 1-based line number of the first character at data_start


def _rotation_order(channels: Sequence[str]) -> str | None:
    """Order of the rotation channels as listed, missing axes appended; None without any."""
    axes = [c[0] for c in channels if c in ROTATION_CHANNELS]
    if not axes:
        return None
    return "".join(axes) + "".join(a for a in "XYZ" if a not in axes)


# Frames x joints turned into quaternions at a time by _build_document (tens of MB of temporaries).
_BUILD_CELLS = 1 << 18


def _build_document(header: _Header, values: np.ndarray, source: str, warns: list[str]) -> BvhDocument:
    joints = header.joints
    n_j = len(joints)
    n_f = values.shape[0]
    offsets = np.array([j.offset for j in joints], dtype=np.float64)
    orders = [_rotation_order(j.channels) for j in joints]
    present = [o for o in orders if o]
    default = max(set(present), key=present.count) if present else "ZYX"
    orders = [o or default for o in orders]

    # Column bookkeeping: (column, joint, axis) for positions, (column, joint, slot) for angles.
    pos_cols, pos_j, pos_ax = [], [], []
    rot_cols, rot_j, rot_slot = [], [], []
    col = 0
    for j, jt in enumerate(joints):
        for c in jt.channels:
            if c in POSITION_CHANNELS:
                pos_cols.append(col), pos_j.append(j), pos_ax.append(_AXIS[c[0]])
            else:
                rot_cols.append(col), rot_j.append(j), rot_slot.append(orders[j].index(c[0]))
            col += 1

    rotations = np.empty((n_f, n_j, 4))
    order_arr = np.array(orders)
    by_order = [(o, np.flatnonzero(order_arr == o)) for o in sorted(set(orders))]
    # In blocks of frames: the angles and from_euler's temporaries are several times the
    # quaternions' size, and each frame's quaternions depend on its own angles only.
    step = max(1, _BUILD_CELLS // max(n_j, 1))
    for a in range(0, n_f, step):
        v = values[a : a + step]
        angles = np.zeros((v.shape[0], n_j, 3))
        angles[:, rot_j, rot_slot] = v[:, rot_cols]
        for o, idx in by_order:
            rotations[a : a + step, idx] = quat.from_euler(angles[:, idx], o)

    if any(j > 0 for j in pos_j):
        local = np.broadcast_to(offsets, (n_f, n_j, 3)).copy()
        local[:, pos_j, pos_ax] = values[:, pos_cols]
        root_positions = local[:, 0].copy()
        translations = local
    else:  # only the root moves: no [F, J, 3] positions to hold
        root_positions = np.broadcast_to(offsets[0], (n_f, 3)).copy()
        root_positions[:, pos_ax] = values[:, pos_cols]
        translations = None

    skeleton = Skeleton(tuple(j.name for j in joints), [j.parent for j in joints], offsets, tuple(orders))
    fps = 1.0 / header.frame_time
    motion = Motion(skeleton, rotations, root_positions, fps, translations)
    end_sites = {}
    for j, jt in enumerate(joints):
        if jt.end_site is not None:
            e = np.array(jt.end_site, dtype=np.float64)
            e.setflags(write=False)
            end_sites[j] = e
    values = np.ascontiguousarray(values)
    values.setflags(write=False)
    return BvhDocument(
        skeleton=skeleton,
        motion=motion,
        end_sites=end_sites,
        channels=tuple(j.channels for j in joints),
        values=values,
        frame_time=header.frame_time,
        warnings=tuple(warns),
        source=source,
    )
