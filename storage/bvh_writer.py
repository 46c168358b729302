"""Writing BVH files: the channels written, the MOTION block as numbers and the exact, atomic
text of a file."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..core import quat
from ..core.skeleton import Motion, Skeleton
from .atomic import atomic_write_text
from .bvh_document import _AXIS, _CHANNEL_NAMES, POSITION_CHANNELS, ROTATION_CHANNELS, BvhDocument, _rotation_order


# --------------------------------------------------------------------------------------------
# Writing


def default_channels(skeleton: Skeleton, with_translations: bool = False) -> tuple[tuple[str, ...], ...]:
    """The channels :func:`write_bvh` writes when given none.

    The root gets ``Xposition Yposition Zposition`` and its three rotations in
    ``skeleton.orders[0]``; other joints their rotations in their order, preceded by the three
    position channels when ``with_translations``.
    """
    out = []
    for j, o in enumerate(skeleton.orders):
        rot = tuple(f"{a}rotation" for a in o)
        out.append(POSITION_CHANNELS + rot if (j == 0 or with_translations) else rot)
    return tuple(out)


def channel_values(motion: Motion, channels: Sequence[Sequence[str]] | None = None, tol: float = 1e-6) -> np.ndarray:
    """The MOTION block ``[F, C]`` that represents ``motion`` with ``channels``.

    Angles are in degrees, Euler order per joint as its rotation channels are listed; positions
    are ``root_positions`` for the root and ``translations`` (or the OFFSETs) for other joints.

    Parameters
    ----------
    motion : Motion
    channels : per joint sequence of channel names, or None for :func:`default_channels`.
    tol : float
        Largest value (degrees or length units) a rotation axis or position left out of
        ``channels`` may hold: more would be silently lost, so it raises ValueError.
    """
    sk = motion.skeleton
    if channels is None:
        channels = default_channels(sk, motion.translations is not None)
    channels = _check_channels(channels, sk.n_joints)
    n_f, n_j = motion.n_frames, sk.n_joints
    orders = [_rotation_order(c) or sk.orders[j] for j, c in enumerate(channels)]
    angles = np.empty((n_f, n_j, 3))
    order_arr = np.array(orders)
    for o in sorted(set(orders)):
        idx = np.flatnonzero(order_arr == o)
        angles[:, idx] = quat.to_euler(motion.rotations[:, idx], o)
    if motion.translations is not None:
        local = np.array(motion.translations)
    else:
        local = np.broadcast_to(sk.offsets, (n_f, n_j, 3)).copy()
    local[:, 0] = motion.root_positions

    cols = []
    for j, chans in enumerate(channels):
        axes = [c[0] for c in chans if c in ROTATION_CHANNELS]
        for k in range(len(axes), 3):  # rotation axes that are not written must be zero
            a = orders[j][k]
            if n_f and np.max(np.abs(angles[:, j, k])) > tol:
                raise ValueError(
                    f"joint {sk.names[j]!r} rotates about {a} (up to {np.max(np.abs(angles[:, j, k])):.6g} deg) "
                    f"but its channels {tuple(chans)} have no {a}rotation"
                )
        for a in "XYZ":
            if f"{a}position" not in chans and n_f:
                dev = np.max(np.abs(local[:, j, _AXIS[a]] - sk.offsets[j, _AXIS[a]]))
                if dev > tol:
                    raise ValueError(
                        f"joint {sk.names[j]!r} moves along {a} (by up to {dev:.6g}) "
                        f"but its channels {tuple(chans)} have no {a}position"
                    )
        for c in chans:
            if c in POSITION_CHANNELS:
                cols.append(local[:, j, _AXIS[c[0]]])
            else:
                cols.append(angles[:, j, orders[j].index(c[0])])
    if not cols:
        return np.zeros((n_f, 0))
    return np.stack(cols, axis=1)


def _check_channels(channels, n_j: int) -> tuple[tuple[str, ...], ...]:
    if len(channels) != n_j:
        raise ValueError(f"channels must list {n_j} joints, got {len(channels)}")
    out = []
    for j, chans in enumerate(channels):
        norm = []
        for c in chans:
            if c.lower() not in _CHANNEL_NAMES:
                raise ValueError(f"unknown channel {c!r} for joint {j}")
            norm.append(_CHANNEL_NAMES[c.lower()])
        if len(set(norm)) != len(norm):
            raise ValueError(f"joint {j} lists a channel twice: {tuple(chans)}")
        out.append(tuple(norm))
    return tuple(out)


def format_bvh(
    skeleton: Skeleton,
    motion: Motion,
    end_sites: Mapping[int, np.ndarray] | None = None,
    channels: Sequence[Sequence[str]] | None = None,
    precision: int = 6,
    frame_time: float | None = None,
) -> str:
    """BVH text for ``motion`` (see :func:`write_bvh` for the parameters)."""
    if motion.skeleton is not skeleton and (
        motion.skeleton.n_joints != skeleton.n_joints
        or not np.array_equal(motion.skeleton.parents, skeleton.parents)
    ):
        raise ValueError("motion is for a different skeleton")
    motion = Motion(skeleton, motion.rotations, motion.root_positions, motion.fps, motion.translations)
    if channels is None:
        channels = default_channels(skeleton, motion.translations is not None)
    channels = _check_channels(channels, skeleton.n_joints)
    values = channel_values(motion, channels, tol=0.5 * 10.0 ** (-precision))
    end_sites = dict(end_sites or {})
    for name in skeleton.names:
        if not name.strip() or any(ch in name for ch in "{}\r\n") or name != name.strip():
            raise ValueError(f"joint name {name!r} cannot be written to BVH")
    p = int(precision)
    num = f"%.{p}f"

    def vec(v) -> str:
        v = np.where(np.abs(v) < 0.5 * 10.0**-p, 0.0, v)  # no "-0.000000"
        return " ".join(num % x for x in v)

    out = ["HIERARCHY"]
    children = [[] for _ in range(skeleton.n_joints)]
    for j in range(1, skeleton.n_joints):
        children[int(skeleton.parents[j])].append(j)

    # Iterative depth-first walk; the file order must be the skeleton order for the columns.
    order_seen = []
    todo: list[tuple[int, int, bool]] = [(0, 0, False)]
    while todo:
        j, depth, closing = todo.pop()
        ind = "\t" * depth
        if closing:
            if j in end_sites:
                out += [f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {vec(np.asarray(end_sites[j], float))}", f"{ind}\t}}"]
            out.append(f"{ind}}}")
            continue
        order_seen.append(j)
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {skeleton.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {vec(skeleton.offsets[j])}")
        ch = channels[j]
        out.append(f"{ind}\tCHANNELS {len(ch)}" + "".join(" " + c for c in ch))
        todo.append((j, depth, True))
        for c in reversed(children[j]):
            todo.append((c, depth + 1, False))
    if order_seen != list(range(skeleton.n_joints)):
        raise ValueError("skeleton joints must be in depth-first order to be written as BVH")
    ft = (1.0 / motion.fps) if frame_time is None else float(frame_time)
    # repr: the shortest text that reads back as the same float (0.0083333 stays 0.0083333).
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {ft!r}"]
    head = "\n".join(out) + "\n"
    if values.shape[1] == 0:
        return head + "\n" * motion.n_frames
    values = np.where(np.abs(values) < 0.5 * 10.0**-p, 0.0, values)
    row = " ".join([num] * values.shape[1])
    # C-level %-formatting per row; the text is the slow part of writing.
    body = "\n".join([row % tuple(r) for r in values.tolist()])
    return head + body + ("\n" if motion.n_frames else "")


def write_bvh(
    path: str | os.PathLike,
    skeleton: Skeleton,
    motion: Motion,
    end_sites: Mapping[int, np.ndarray] | None = None,
    channels: Sequence[Sequence[str]] | None = None,
    precision: int = 6,
    frame_time: float | None = None,
) -> None:
    """Write a BVH file atomically (temporary file in the same folder, fsync, rename).

    Parameters
    ----------
    path : str or path-like
    skeleton : Skeleton
        Joints in depth-first order (as :func:`read_bvh` gives them); ``orders`` gives each
        joint's Euler order when ``channels`` is None.
    motion : Motion
        Its ``rotations`` become Euler angles in degrees; ``root_positions`` the root's
        position channels; ``translations`` (if not None) the other joints' position channels.
    end_sites : dict int -> array [3], optional
        End Site offsets to write, by joint index (leaves without one get none).
    channels : per joint sequence of channel names, optional
        Channels to write, e.g. a document's ``channels`` to re-emit a file as it was. Default:
        :func:`default_channels` (root 6, others 3, plus 3 positions each when
        ``motion.translations`` is given).
    precision : int
        Digits after the decimal point (``%.6f``).
    frame_time : float, optional
        Seconds per frame to write; default ``1 / motion.fps``.

    Raises
    ------
    ValueError
        Channels that cannot hold the motion (a rotation about an axis with no channel), names
        that BVH cannot hold, joints not in depth-first order.
    """
    text = format_bvh(skeleton, motion, end_sites, channels, precision, frame_time)
    atomic_write_text(Path(path), text)


def write_document(path: str | os.PathLike, doc: BvhDocument, precision: int = 6) -> None:
    """Write a :class:`BvhDocument` back with its own channels, End Sites and frame time."""
    write_bvh(path, doc.skeleton, doc.motion, doc.end_sites, doc.channels, precision, doc.frame_time)
