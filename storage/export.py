"""Export of a composed animation: BVH here, glTF binary through :mod:`sketchanim.storage.gltf`.

:func:`export` chooses the writer by the file's suffix (``.bvh``, ``.glb``). The BVH holds the
canonical skeleton with the composition's bone offsets (the first block's clip), canonical joint
names, Y up, the character facing +Z in its rest pose, lengths in metres or centimetres
(offsets, End Sites and root translation scaled alike), the root with six channels (position,
then rotation) and every other joint with three rotation channels in a per-joint order (ZYX
unless told otherwise); a composition with own bone lengths (``motion.translations``, see
:func:`sketchanim.core.compose.compose`) gives every joint three position channels before its
rotations, carrying each frame's own bone. The root's OFFSET is written as zero so that readers
which add the root position channels to the OFFSET and readers which replace it agree. ``End Site`` s mark the top
of the head, the hands' and the toes' ends. The text depends only on the input: the same
composition gives byte-identical files (written atomically by
:func:`sketchanim.storage.bvh.write_bvh`'s machinery).

Public API::

    export(path, composed, *, units="m", rotation_order="ZYX", precision=6) -> Path
    export_bvh(path, composed, *, units="m", rotation_order="ZYX", precision=6) -> Path
    bvh_text(composed, *, units="m", rotation_order="ZYX", precision=6) -> str
    export_skeleton(motion, units="m", rotation_order="ZYX") -> (Skeleton, end_sites)
    export_cast(path, cast, *, character=None, units="m", rotation_order="ZYX", precision=6) -> Path
    EXPORT_SUFFIXES, UNITS, ExportError(ValueError)

:func:`export_cast` writes several characters (a :class:`~sketchanim.core.cast.ComposedCast`):
a ``.glb`` holds all of them (:mod:`sketchanim.storage.gltf_cast`), a ``.bvh`` one of them,
byte-identical to :func:`export` of that character's composition alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Union

import numpy as np

from sketchanim.core import quat
from sketchanim.core.compose import Composed
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, N_CANONICAL, Motion, Skeleton
from sketchanim.core.snapshots import stature

from .bvh import format_bvh, write_bvh

__all__ = ["export", "export_bvh", "bvh_text", "export_skeleton", "export_cast", "ExportError", "EXPORT_SUFFIXES",
           "UNITS"]

EXPORT_SUFFIXES = (".bvh", ".glb")
UNITS = {"m": 1.0, "cm": 100.0}

RotationOrder = Union[str, Mapping[str, str]]

# End Sites as (joint, direction in the joint's rest frame or None for "along the bone",
# length as a fraction of stature). A figure of stature 1.4 m (CMU) gets a 12 cm head top,
# 8 cm hand ends and 13 cm feet.
_END_SITES = (
    ("head", None, 0.085),
    ("l_hand", None, 0.06),
    ("r_hand", None, 0.06),
    ("l_foot", (0.0, -0.35, 1.0), 0.095),
    ("r_foot", (0.0, -0.35, 1.0), 0.095),
)


class ExportError(ValueError):
    """An export that cannot be done (unknown suffix or unit, bad rotation order); names the file."""


def _motion_of(composed: Composed | Motion) -> Motion:
    m = composed.motion if isinstance(composed, Composed) else composed
    if not isinstance(m, Motion) or m.skeleton.n_joints != N_CANONICAL or tuple(m.skeleton.names) != CANONICAL_NAMES:
        raise ExportError("export needs a canonical motion (the 18 canonical joints)")
    return m


def _orders(rotation_order: RotationOrder) -> tuple[str, ...]:
    if isinstance(rotation_order, str):
        o = rotation_order.upper()
        if o not in quat.ORDERS:
            raise ExportError(f"rotation order must be one of {', '.join(quat.ORDERS)}, got {rotation_order!r}")
        return (o,) * N_CANONICAL
    orders = ["ZYX"] * N_CANONICAL
    for name, o in dict(rotation_order).items():
        if name not in CANONICAL_INDEX:
            raise ExportError(f"rotation order given for {name!r}, which is not a canonical joint")
        if str(o).upper() not in quat.ORDERS:
            raise ExportError(f"rotation order of {name} must be one of {', '.join(quat.ORDERS)}, got {o!r}")
        orders[CANONICAL_INDEX[name]] = str(o).upper()
    return tuple(orders)


def _scale(units: str) -> float:
    if units not in UNITS:
        raise ExportError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    return UNITS[units]


def export_skeleton(motion: Motion, units: str = "m", rotation_order: RotationOrder = "ZYX") -> tuple[Skeleton, dict]:
    """The skeleton written to BVH and its End Sites (joint index -> offset ``[3]``), in ``units``."""
    s = _scale(units)
    offsets = np.array(motion.skeleton.offsets, dtype=np.float64) * s
    offsets[0] = 0.0
    height = stature(offsets=motion.skeleton.offsets) * s
    ends = {}
    for name, direction, frac in _END_SITES:
        j = CANONICAL_INDEX[name]
        d = offsets[j] if direction is None else np.asarray(direction, dtype=np.float64)
        n = np.linalg.norm(d)
        d = d / n if n > 1e-12 else np.array([0.0, 1.0, 0.0])
        ends[j] = d * frac * height
    return Skeleton(CANONICAL_NAMES, motion.skeleton.parents, offsets, _orders(rotation_order)), ends


def bvh_text(composed: Composed | Motion, *, units: str = "m", rotation_order: RotationOrder = "ZYX",
             precision: int = 6) -> str:
    """The BVH text of a composition (or of a canonical motion).

    Parameters
    ----------
    composed : Composed or Motion
    units : ``"m"`` or ``"cm"``
    rotation_order : str or mapping joint name -> order
        One Euler order for every joint (``"ZYX"``: channels ``Zrotation Yrotation Xrotation``,
        ``R = Rz @ Ry @ Rx``), or per joint (joints not named get ZYX).
    precision : int
        Digits after the decimal point.
    """
    m = _motion_of(composed)
    sk, ends = export_skeleton(m, units, rotation_order)
    s = _scale(units)
    # per-frame joint translations ("own" bone lengths) become every joint's position channels
    motion = Motion(sk, m.rotations, m.root_positions * s, m.fps, None if m.translations is None else m.translations * s)
    return format_bvh(sk, motion, ends, None, precision)


def export_bvh(path, composed: Composed | Motion, *, units: str = "m", rotation_order: RotationOrder = "ZYX",
               precision: int = 6) -> Path:
    """Write :func:`bvh_text` to ``path`` atomically (:func:`sketchanim.storage.bvh.write_bvh`);
    returns the path."""
    p = Path(path)
    try:
        m = _motion_of(composed)
        sk, ends = export_skeleton(m, units, rotation_order)
    except ExportError as exc:
        raise ExportError(f"{p}: {exc}") from None
    s = _scale(units)
    write_bvh(p, sk, Motion(sk, m.rotations, m.root_positions * s, m.fps,
                            None if m.translations is None else m.translations * s), ends, None, precision)
    return p


def export(path, composed: Composed | Motion, *, units: str = "m", rotation_order: RotationOrder = "ZYX",
           precision: int = 6) -> Path:
    """Write a composition to ``path``, the format chosen by its suffix; returns the path.

    ``.bvh``: :func:`export_bvh`. ``.glb``: :func:`sketchanim.storage.gltf.write_glb` (glTF is
    always metres, Y up; ``units`` must be ``"m"`` and ``rotation_order`` does not apply).

    Raises
    ------
    ExportError
        An unknown suffix, unit or rotation order, or a composition with a ``refusal``
        (a retrieved-only sequence shown relaxed); the message names the file.
    OSError
        The file cannot be written.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if isinstance(composed, Composed) and composed.refusal:
        # a retrieved-only sequence composed relaxed to be shown is not evidence to export
        raise ExportError(f"{p}: not exported: {composed.refusal}")
    if suffix == ".bvh":
        return export_bvh(p, composed, units=units, rotation_order=rotation_order, precision=precision)
    if suffix == ".glb":
        if units != "m":
            raise ExportError(f"{p}: glTF files are in metres (got --units {units})")
        from . import gltf

        try:
            return Path(gltf.write_glb(p, _motion_of(composed)))
        except gltf.GltfError as exc:
            raise ExportError(str(exc)) from None
    raise ExportError(f"{p}: cannot export to {suffix or 'a file without a suffix'} (use one of {', '.join(EXPORT_SUFFIXES)})")


def export_cast(path, cast, *, character: str | None = None, units: str = "m", rotation_order: RotationOrder = "ZYX",
                precision: int = 6) -> Path:
    """Write the characters of a :class:`~sketchanim.core.cast.ComposedCast` to ``path``; returns the path.

    ``character`` narrows the cast to that character. A cast of one character (or narrowed to
    one) is written by :func:`export` from its composition alone: the same bytes as a
    single-character export (the BVH frames are its composed frames; a ``.glb`` keys them from
    0 s). Several characters go to ``.glb`` only
    (:func:`sketchanim.storage.gltf_cast.write_cast_glb`: each its own skeleton named for it,
    one animation on the scene clock).

    Raises
    ------
    ExportError
        An unknown character name, a ``.bvh`` of several characters with no ``character``
        (both list the names), an unknown suffix, unit or rotation order, or a character whose
        composition has a ``refusal``; the message names the file.
    OSError
        The file cannot be written.
    """
    from sketchanim.core.cast import CastError, ComposedCast

    p = Path(path)
    suffix = p.suffix.lower()
    if not isinstance(cast, ComposedCast):
        raise ExportError(f"{p}: expected a ComposedCast, got {type(cast).__name__}")
    if suffix not in EXPORT_SUFFIXES:
        raise ExportError(f"{p}: cannot export to {suffix or 'a file without a suffix'} (use one of {', '.join(EXPORT_SUFFIXES)})")
    members = cast.members
    if character is not None:
        try:
            members = (cast.member(character),)
        except CastError as exc:
            raise ExportError(f"{p}: {exc}") from None
    for m in members:
        if isinstance(m.composed, Composed) and m.composed.refusal:
            raise ExportError(f"{p}: character {m.name} not exported: {m.composed.refusal}")
    if len(members) == 1:
        return export(p, members[0].composed, units=units, rotation_order=rotation_order, precision=precision)
    if suffix == ".bvh":
        raise ExportError(f"{p}: a BVH holds one character and the scene has {len(members)} "
                          f"({', '.join(m.name for m in members)}): name the one to export")
    if units != "m":
        raise ExportError(f"{p}: glTF files are in metres (got --units {units})")
    from . import gltf, gltf_cast

    try:
        return Path(gltf_cast.write_cast_glb(p, ComposedCast(tuple(members))))
    except gltf.GltfError as exc:
        raise ExportError(str(exc)) from None
