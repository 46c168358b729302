"""Acclaim ASF (skeleton) and AMC (motion) files, as written by CMU's mocap database and others.

Reading an AMC needs its ASF: :func:`read_asf` parses the skeleton into an :class:`AsfSkeleton`,
:func:`read_amc` turns a motion file into an :class:`AmcDocument` holding a
:class:`~sketchanim.core.skeleton.Skeleton` and a :class:`~sketchanim.core.skeleton.Motion`
(the same shapes the BVH reader produces), and :func:`find_asf_for` pairs an AMC with the ASF
next to it. :func:`load_amc` does all three.

Conventions (checked against CMU takes that also exist as BVH conversions, see
tests/storage/test_asfamc.py):

* **Joints.** The skeleton has one joint per ASF bone, placed at the bone's *start*, which is
  the end of its parent bone (bones hanging from the root start at the root). Joint 0 is
  ``"root"``, joints ``1..B`` are the bones in :attr:`AsfSkeleton.names` order, and every leaf
  bone gets one more joint, an *end site* named ``"<bone>_end"``, at the leaf's end. So a
  bone's start is joint ``AmcDocument.bone_joint[b]`` and its end is joint
  ``AmcDocument.bone_end_joint[b]`` (a child's start, or the leaf's end site). The offset of a
  bone's joint is its parent bone's ``length * direction``; bones hanging from the root have a
  zero offset (e.g. CMU's ``lhipjoint`` coincides with ``root``; ``lfemur`` is the hip).
* **Rotations.** ``direction`` is given in the ASF's world frame; ``axis a b c XYZ`` is the
  bone's local frame ``C``; the AMC dof values make ``M`` about the local axes. The bone's
  rotation relative to its parent is ``L = C @ M @ C^-1`` and it turns the bone itself (its
  ``direction``), so it is the local rotation of the bone's joint. Angles listed in an order
  compose with the *first listed applied first*: dofs ``rx ry rz`` give ``M = Rz @ Ry @ Rx``
  and ``axis a b c XYZ`` gives ``C = Rz(c) @ Ry(b) @ Rx(a)`` (the numbers are the angles about
  the listed axes, in order). This is what CMU's own viewer does.
* **Root.** ``order`` lists the root's AMC values (``TX TY TZ RX RY RZ``, any case, any
  order). Its rotation is ``C_root @ M @ C_root^-1`` with ``C_root`` from ``orientation`` in the
  root's ``axis`` order, and its position is the AMC translation; a translation axis the
  ``order`` leaves out keeps the ASF ``position`` value. (Every file met so far has a zero
  ``position`` and ``orientation``, so these two rules are untested against real data.)
* **Translation dofs.** ``tx ty tz`` on a bone move its start by ``C @ t`` in its parent's
  frame (before the bone's own rotation); ``l`` adds to the bone's length. Both go to
  ``Motion.translations``; files without them leave it ``None``.
* **Units.** Lengths stay in the file's own units (the mapping module infers the real unit
  from the skeleton's size). The declared ``:units length`` value is kept in
  :attr:`AsfSkeleton.units` and :attr:`AmcDocument.length_unit`: file values divided by it
  give the exporter's base unit, which is inches for CMU (``length 0.45``: metres =
  value * 0.0254 / 0.45) but not for every exporter (NaturalMotion's ``length 0.01`` files
  hold values that are already metres). Angles follow ``:units angle`` (``deg`` or ``rad``)
  in the ASF and ``:DEGREES``/``:RADIANS`` in the AMC header.
* **Frames.** AMC frames are numbered from 1 and store no rate: ``fps`` defaults to 120 (CMU)
  and can be overridden. Motion row ``i`` is the ``i``-th frame block in the file;
  :attr:`AmcDocument.frame_ids` keeps the numbers as written.

``limits`` are read past and ignored. Lines may end in LF or CRLF; ``#`` starts a comment.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sketchanim.core import quat
from sketchanim.core._jit import Kernel
from sketchanim.core.skeleton import Motion, Skeleton, world_positions

from ._numscan import MAX_MOTION_CELLS, MAX_MOTION_VALUES, TextLimitError, read_bounded, scan_decimal

__all__ = [
    "AsfAmcError",
    "AsfSkeleton",
    "AmcDocument",
    "read_asf",
    "read_amc",
    "find_asf_for",
    "load_amc",
    "DEFAULT_FPS",
]

DEFAULT_FPS = 120.0
"""CMU captured at 120 frames per second; AMC files store no rate."""

_AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}
_ROT_DOFS = ("rx", "ry", "rz")
_TRANS_DOFS = ("tx", "ty", "tz")
_ALL_DOFS = _ROT_DOFS + _TRANS_DOFS + ("l",)
_INT_RE = re.compile(r"^[+-]?\d+$")
MAX_BONES = 10_000
"""Real skeletons have a few hundred bones at most; more is refused (memory and time bound)."""
# Digits of a frame number: 18 fit an int64 (the compiled scanner's bound too); AMC frames
# count from 1, so a longer number is damage, not a long take.
MAX_FRAME_DIGITS = 18
# An AMC line holds one bone's values (under 200 bytes in every file met), an ASF line one
# keyword's; 1 MiB is far beyond any, and keeps a hostile one-line file out of memory.
MAX_LINE_BYTES = 1 << 20
# The largest CMU AMC is 4 MB; 256 MiB is hours of capture (reading holds a few times that).
MAX_FILE_BYTES = 256 << 20
# MAX_MOTION_CELLS (frames x joints) and MAX_MOTION_VALUES (frames x dof values) are shared with
# the BVH reader (storage/_numscan.py says why their values): the frame lines are counted, and
# a file with more frames refused, before the body is parsed.
# Line ends as str.splitlines sees them in latin-1 text (the text _read_text gives).
_SEPARATORS = "\n\r\x0b\x0c\x1c\x1d\x1e\x85"
# A frame line as _parse_lines sees one (an integer alone, maybe a comment after it), matched
# from the line end before it.
_FRAME_LINE = re.compile(
    rf"[{_SEPARATORS}][^\S{_SEPARATORS}]*[+-]?\d+[^\S{_SEPARATORS}]*(?:#[^{_SEPARATORS}]*)?(?=[{_SEPARATORS}]|\Z)"
)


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


# ---------------------------------------------------------------------------------------------
# ASF


def _read_lines(path: Path) -> list[str]:
    return _read_text(path).splitlines()


def _read_text(path: Path) -> str:
    try:
        raw = read_bounded(path, max_bytes=MAX_FILE_BYTES, max_line_bytes=MAX_LINE_BYTES)
    except TextLimitError as e:  # refused as it is read: a hostile file is never held whole
        raise AsfAmcError(path, e.reason, e.line) from None
    except OSError as e:
        raise AsfAmcError(path, f"cannot read file ({e.strerror or e})") from None
    # latin-1 never fails; names and numbers are ASCII in every file met.
    return raw.decode("latin-1")


def _floats(path, lineno: int, tokens: list[str], n: int, what: str) -> np.ndarray:
    if len(tokens) < n:
        raise AsfAmcError(path, f"{what} needs {n} numbers, got {len(tokens)}", lineno)
    try:
        out = np.array([float(t) for t in tokens[:n]])
    except ValueError:
        raise AsfAmcError(path, f"{what}: not a number in {' '.join(tokens[:n])!r}", lineno) from None
    if not np.all(np.isfinite(out)):
        raise AsfAmcError(path, f"{what}: not a finite number in {' '.join(tokens[:n])!r}", lineno)
    return out


def _axis_order(path, lineno: int, token: str, what: str) -> str:
    o = token.upper()
    if len(o) != 3 or sorted(o) != ["X", "Y", "Z"]:
        raise AsfAmcError(path, f"{what}: axis order must be a permutation of XYZ, got {token!r}", lineno)
    return o


def read_asf(path) -> AsfSkeleton:
    """Read an Acclaim skeleton file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    AsfSkeleton

    Raises
    ------
    AsfAmcError
        Missing ``:bonedata`` or ``:hierarchy``, unknown bones, non-numeric values, unknown
        dof tokens, cycles; the message names the file and line.
    """
    path = Path(path)
    lines = _read_lines(path)
    warnings: list[str] = []
    units: dict = {}
    name = ""
    root = {"order": ("tx", "ty", "tz", "rx", "ry", "rz"), "axis": "XYZ",
            "position": np.zeros(3), "orientation": np.zeros(3)}
    bones: list[dict] = []
    hierarchy: list[tuple[int, list[str]]] = []
    section = None
    seen = set()
    bone = None
    in_limits = False
    for lineno, line in enumerate(lines, 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        tokens = s.split()
        key = tokens[0]
        if key.startswith(":"):
            section = key[1:].lower()
            seen.add(section)
            if section == "name":
                name = " ".join(tokens[1:])
            elif section == "units" and len(tokens) > 1:
                _unit_entry(units, tokens[1:])
            bone = None
            in_limits = False
            continue
        low = key.lower()
        if section == "units":
            _unit_entry(units, tokens)
        elif section == "root":
            if low == "order":
                order = tuple(t.lower() for t in tokens[1:])
                bad = [t for t in order if t not in _ROT_DOFS + _TRANS_DOFS]
                if bad or len(set(order)) != len(order):
                    raise AsfAmcError(path, f"root order: unknown or repeated entries in {' '.join(tokens[1:])!r}", lineno)
                root["order"] = order
            elif low == "axis":
                if len(tokens) < 2:
                    raise AsfAmcError(path, "root axis needs an axis order", lineno)
                root["axis"] = _axis_order(path, lineno, tokens[1], "root axis")
            elif low == "position":
                root["position"] = _floats(path, lineno, tokens[1:], 3, "root position")
            elif low == "orientation":
                root["orientation"] = _floats(path, lineno, tokens[1:], 3, "root orientation")
        elif section == "bonedata":
            if low == "begin":
                if bone is not None:
                    raise AsfAmcError(path, f"'begin' inside an open bone block (bone {bone['name']} lacks 'end')", lineno)
                bone = {"line": lineno, "name": None, "direction": np.zeros(3), "length": 0.0,
                        "axis": np.zeros(3), "axis_order": "XYZ", "dof": ()}
                in_limits = False
                continue
            if low == "end":
                if bone is None:
                    raise AsfAmcError(path, "'end' without 'begin' in :bonedata", lineno)
                if not bone["name"]:
                    raise AsfAmcError(path, "bone without a name", bone["line"])
                if len(bones) == MAX_BONES:
                    raise AsfAmcError(path, f"more than {MAX_BONES} bones: not a skeleton this program reads", lineno)
                bones.append(bone)
                bone = None
                continue
            if bone is None:
                raise AsfAmcError(path, f"{key!r} outside a begin/end block in :bonedata", lineno)
            if low == "limits":
                in_limits = True
            elif in_limits and key.startswith("("):
                pass  # continuation of limits: ignored
            else:
                in_limits = False
                if low == "name":
                    if len(tokens) < 2:
                        raise AsfAmcError(path, "'name' without a name", lineno)
                    bone["name"] = tokens[1]
                elif low == "direction":
                    bone["direction"] = _floats(path, lineno, tokens[1:], 3, f"bone {bone['name']} direction")
                elif low == "length":
                    bone["length"] = float(_floats(path, lineno, tokens[1:], 1, f"bone {bone['name']} length")[0])
                elif low == "axis":
                    bone["axis"] = _floats(path, lineno, tokens[1:], 3, f"bone {bone['name']} axis")
                    if len(tokens) > 4:
                        bone["axis_order"] = _axis_order(path, lineno, tokens[4], f"bone {bone['name']} axis")
                elif low == "dof":
                    dof = tuple(t.lower() for t in tokens[1:])
                    bad = [t for t in dof if t not in _ALL_DOFS]
                    if bad:
                        raise AsfAmcError(path, f"bone {bone['name']}: unknown dof {bad[0]!r}", lineno)
                    if len(set(dof)) != len(dof):
                        raise AsfAmcError(path, f"bone {bone['name']}: repeated dof in {' '.join(tokens[1:])!r}", lineno)
                    bone["dof"] = dof
                # id, bodymass, cofmass and other entries carry nothing we use.
        elif section == "hierarchy":
            if low in ("begin", "end"):
                continue
            hierarchy.append((lineno, tokens))
    if bone is not None:
        raise AsfAmcError(path, "bone block opened here is never closed with 'end'", bone["line"])
    if "bonedata" not in seen:
        raise AsfAmcError(path, "no :bonedata section")
    if "hierarchy" not in seen:
        raise AsfAmcError(path, "no :hierarchy section")
    if not bones:
        raise AsfAmcError(path, "no bones in :bonedata")
    angle = str(units.get("angle", "deg")).lower()
    if angle.startswith("rad"):
        to_deg = np.degrees
        units["angle"] = "rad"
    else:
        if not angle.startswith("deg"):
            warnings.append(f"{path}: unknown angle unit {angle!r}, reading degrees")
        to_deg = lambda a: a  # noqa: E731
        units["angle"] = "deg"

    index = {}
    for b in bones:
        if b["name"] in index or b["name"] == "root":
            raise AsfAmcError(path, f"bone name {b['name']!r} used twice", b["line"])
        index[b["name"]] = len(index)
    parent = {}
    for lineno, tokens in hierarchy:
        p = tokens[0]
        if p != "root" and p not in index:
            raise AsfAmcError(path, f":hierarchy names unknown bone {p!r}", lineno)
        for c in tokens[1:]:
            if c not in index:
                raise AsfAmcError(path, f":hierarchy names unknown bone {c!r}", lineno)
            if c in parent:
                raise AsfAmcError(path, f":hierarchy gives bone {c!r} a second parent {p!r}", lineno)
            parent[c] = p
    missing = [b["name"] for b in bones if b["name"] not in parent]
    if missing:
        raise AsfAmcError(path, f"bones missing from :hierarchy: {', '.join(missing)}")

    # Parents first, keeping the file's order where it already is (stable topological sort):
    # the order of repeated sweeps over the file placing each bone whose parent is placed. A
    # bone lands in its parent's sweep if it comes later in the file, else in the next one, so
    # the sweep numbers are computed walking up parent chains (O(B), not a sweep per level:
    # 5,000 bones listed leaf first took 10 s that way).
    sweep: dict[str, int] = {"root": 0}
    at = dict(index, root=-1)
    stuck: set[str] = set()
    for b in bones:
        chain, m = [], b["name"]
        on_chain: set[str] = set()
        while m not in sweep and m not in on_chain and m not in stuck:
            on_chain.add(m)
            chain.append(m)
            m = parent[m]
        if m in sweep:
            for c in reversed(chain):
                p = parent[c]
                sweep[c] = sweep[p] + (1 if at[p] > at[c] else 0)
        else:
            stuck.update(chain)
    if stuck:
        rest = [b["name"] for b in bones if b["name"] in stuck]
        raise AsfAmcError(path, f":hierarchy has a cycle through {', '.join(rest)}")
    order = sorted((b["name"] for b in bones), key=lambda n: (sweep[n], at[n]))
    pos = {n: k for k, n in enumerate(order)}
    sorted_bones = [bones[index[n]] for n in order]

    directions = np.array([b["direction"] for b in sorted_bones]).reshape(-1, 3)
    norms = np.linalg.norm(directions, axis=1)
    for b, n in zip(sorted_bones, norms):
        if n == 0 and b["length"] != 0:
            warnings.append(f"{path}: bone {b['name']} has length {b['length']} but a zero direction")
    directions = np.where(norms[:, None] > 0, directions / np.maximum(norms, 1e-300)[:, None], 0.0)
    return AsfSkeleton(
        names=tuple(order),
        parents=np.array([-1 if parent[n] == "root" else pos[parent[n]] for n in order], dtype=np.int64),
        directions=directions,
        lengths=np.array([b["length"] for b in sorted_bones], dtype=np.float64),
        axis_angles=to_deg(np.array([b["axis"] for b in sorted_bones]).reshape(-1, 3)),
        axis_orders=tuple(b["axis_order"] for b in sorted_bones),
        dofs=tuple(b["dof"] for b in sorted_bones),
        units=units,
        root_order=tuple(root["order"]),
        root_axis=root["axis"],
        root_position=root["position"],
        root_orientation=to_deg(root["orientation"]),
        source=str(path),
        name=name,
        warnings=tuple(warnings),
    )


def _unit_entry(units: dict, tokens: list[str]) -> None:
    key = tokens[0].lower()
    val = tokens[1] if len(tokens) > 1 else ""
    if key in ("mass", "length"):
        try:
            units[key] = float(val)
            return
        except ValueError:
            pass
    units[key] = val


# ---------------------------------------------------------------------------------------------
# AMC


def _amc_header(path: Path, lines: list[str]) -> tuple[int, bool | None]:
    """Index of the first frame line and the angle unit the header declares (None: not said)."""
    degrees = None
    for k, line in enumerate(lines):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith(":"):
            word = s.split()[0].upper()
            if word == ":DEGREES":
                degrees = True
            elif word == ":RADIANS":
                degrees = False
            continue
        if _INT_RE.match(s):
            return k, degrees
        raise AsfAmcError(path, f"expected a frame number before bone data, got {s[:40]!r}", k + 1)
    raise AsfAmcError(path, "no frames")


def _bone_counts(asf: AsfSkeleton) -> dict[str, int]:
    counts = {"root": len(asf.root_order)}
    for n, d in zip(asf.names, asf.dofs):
        counts[n] = len(d)
    return counts


def _parse_regular(lines: list[str], start: int, counts: dict[str, int]):
    """Parse for files whose every frame lists the same bones in the same order.

    Returns ``(frame_ids [F], {bone: [F, n]}, bone order)`` or None, like
    :func:`_parse_regular_py`, whose result it reproduces bit for bit: the compiled scanner
    (:func:`_amc_scan_py`) handles plain ASCII bodies without comments and hands anything it
    is not sure of back to the reference parser. About 10x faster than it on CMU files.
    """
    if _amc_scan.get() is None:
        return _parse_regular_py(lines, start, counts)
    fast = _parse_regular_fast(lines, start, counts)
    return _parse_regular_py(lines, start, counts) if fast is None else fast


def _parse_regular_fast(lines: list[str], start: int, counts: dict[str, int]):
    """The compiled path of :func:`_parse_regular`; None where the reference parser must decide."""
    return _parse_regular_text("\n".join(lines[start:]), counts)


# Line ends as str.splitlines sees them in latin-1 text.
_LINE_END = re.compile("\r\n|[\n\r\x0b\x0c\x1c\x1d\x1e\x85]")


class _LazyLines:
    """The lines of a text as ``text.splitlines()`` gives them, split only as far as iterated,
    with each line's start offset (the header of an AMC is a few lines of a large file)."""

    def __init__(self, text: str, pos: int = 0):
        self.text = text
        self.pos = pos
        self.starts: list[int] = []

    def __iter__(self):
        text, pos = self.text, self.pos
        for m in _LINE_END.finditer(text, pos):
            self.starts.append(pos)
            yield text[pos : m.start()]
            pos = m.end()
        if pos < len(text):
            self.starts.append(pos)
            yield text[pos:]


def _parse_regular_text(text: str, counts: dict[str, int]):
    """:func:`_parse_regular_fast` on the body text from the first frame line on (any line
    ends: the scanner treats them as the whitespace they are)."""
    if "#" in text:  # comment lines: the reference parser drops them
        return None
    # The first frame block sets the pattern (as in the reference parser).
    it = (ln for ln in _LazyLines(text) if ln.strip())
    if next(it, None) is None:
        return None
    seq = []
    for ln in it:
        t = ln.split()
        if _INT_RE.match(t[0]) and len(t) == 1:
            break
        if t[0] not in counts or len(t) - 1 != counts[t[0]] or t[0] in seq:
            return None
        seq.append(t[0])
    if not seq:
        return None
    try:
        buf = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    except UnicodeEncodeError:  # non-ASCII bytes: str.split's idea of whitespace is wider
        return None
    width = 1 + sum(1 + counts[n] for n in seq)
    slot = np.full(width, -1, np.int64)
    slot[0] = -2
    col = 1
    for k, n in enumerate(seq):
        slot[col] = k
        col += 1 + counts[n]
    enc = [n.encode("ascii") for n in seq]
    names = np.frombuffer(b"".join(enc), dtype=np.uint8)
    name_off = np.cumsum([0] + [len(e) for e in enc]).astype(np.int64)
    n_num = width - 1 - len(seq)
    cap_tok = (buf.size + 1) // 2 + 1
    ids = np.empty(cap_tok // width + 1, np.int64)
    vals = np.empty(cap_tok // width * n_num + n_num)
    slow = np.zeros((_AMC_SLOW_CAPACITY, 3), np.int64)
    n_tok, n_slow, ok = _amc_scan.get()(buf, slot, names, name_off, ids, vals, slow)
    if not ok or n_tok == 0 or n_tok % width or n_slow > _AMC_SLOW_CAPACITY:
        return None
    f = n_tok // width
    for idx, a, b in slow[:n_slow]:
        try:
            vals[idx] = float(text[a:b])
        except ValueError:
            return None
    grid = vals[: f * n_num].reshape(f, n_num)
    values = {}
    col = 0
    for n in seq:
        values[n] = grid[:, col : col + counts[n]].copy()
        col += counts[n]
    return ids[:f].copy(), values, seq


def _parse_regular_py(lines: list[str], start: int, counts: dict[str, int]):
    """Vectorised parse for files whose every frame lists the same bones in the same order.

    Returns ``(frame_ids [F], {bone: [F, n]}, bone order)`` or None when the file is not
    regular or something in it is wrong (the line-by-line parser then finds and names it).
    """
    body = [ln for ln in lines[start:] if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        return None
    # The first frame block sets the pattern.
    seq = []
    for ln in body[1:]:
        t = ln.split()
        if _INT_RE.match(t[0]) and len(t) == 1:
            break
        if t[0] not in counts or len(t) - 1 != counts[t[0]] or t[0] in seq:
            return None
        seq.append(t[0])
    width = 1 + sum(1 + counts[n] for n in seq)
    tokens = " ".join(body).split()
    if not seq or len(tokens) % width:
        return None
    grid = np.array(tokens, dtype=object).reshape(-1, width)
    name_cols = []
    col = 1
    for n in seq:
        name_cols.append(col)
        col += 1 + counts[n]
    if not all(np.all(grid[:, c] == n) for c, n in zip(name_cols, seq)):
        return None
    try:
        ids = grid[:, 0].astype(np.int64)
        values = {}
        for c, n in zip(name_cols, seq):
            values[n] = grid[:, c + 1 : c + 1 + counts[n]].astype(np.float64)
    except (ValueError, TypeError, OverflowError):  # a frame number past int64: the line parser names it
        return None
    # A bone line holding another frame's number (a truncated frame) would be caught by the
    # name check; a frame line must be one integer token, which the width check ensures.
    return ids, values, seq


_AMC_SLOW_CAPACITY = 4096  # values left to Python's float per file; beyond that the reference parser


def _amc_scan_py(buf, slot, names, name_off, ids, vals, slow):
    """Scan a regular AMC body ``buf`` (ASCII bytes) token by token.

    Token ``t`` sits in column ``t % width`` of its frame (``width = slot.size``):
    ``slot[c] == -2`` a frame number (written to ``ids``), ``-1`` a value (to ``vals``),
    ``k >= 0`` the name of bone ``k`` (bytes ``names[name_off[k]:name_off[k + 1]]``), which must
    match. Returns ``(tokens, slow tokens, ok)``; ``ok`` is False on anything the reference
    parser must judge (a wrong name, a frame number that is not a plain integer, a byte other
    than printable ASCII and ``\\t \\n \\v \\f \\r``, a ``#``). A value is computed here only on
    the exact fast path of :func:`storage._numscan.scan_decimal` (bit-identical to Python's
    ``float``); others are listed in ``slow`` as (value index, start, end) for Python to parse.
    """
    n = buf.size
    width = slot.size
    cap = slow.shape[0]
    i = 0
    ntok = 0
    nval = 0
    nslow = 0
    while i < n:
        c = buf[i]
        if c == 32 or (c >= 9 and c <= 13):
            i += 1
            continue
        k = i
        while k < n:
            b = buf[k]
            if b == 32 or (b >= 9 and b <= 13):
                break
            if b < 33 or b > 126 or b == 35:
                return ntok, nslow, False
            k += 1
        s = slot[ntok % width]
        if s == -2:
            j = i
            neg = False
            if buf[j] == 45 or buf[j] == 43:
                neg = buf[j] == 45
                j += 1
            if k - j < 1 or k - j > 18:
                return ntok, nslow, False
            iv = 0
            while j < k:
                d = buf[j] - 48
                if d < 0 or d > 9:
                    return ntok, nslow, False
                iv = iv * 10 + d
                j += 1
            ids[ntok // width] = -iv if neg else iv
        elif s >= 0:
            a = name_off[s]
            ln = name_off[s + 1] - a
            if k - i != ln:
                return ntok, nslow, False
            for q in range(ln):
                if buf[i + q] != names[a + q]:
                    return ntok, nslow, False
        else:
            v, _ = scan_decimal(buf, i, k)
            vals[nval] = v
            if v != v:  # NaN: a token for Python's float to parse (or the reference parser to refuse)
                if nslow < cap:
                    slow[nslow, 0] = nval
                    slow[nslow, 1] = i
                    slow[nslow, 2] = k
                nslow += 1
            nval += 1
        ntok += 1
        if ntok // width >= ids.size:  # more tokens than the buffers were sized for
            return ntok, nslow, False
        i = k
    return ntok, nslow, True


_amc_scan = Kernel(_amc_scan_py)  # compiled on first use; None without numba (reference parser)


def _parse_lines(path: Path, lines: list[str], start: int, counts: dict[str, int], asf_source: str, warnings: list[str]):
    """Line-by-line parse: tolerant of bones in any order or missing, exact about errors."""
    ids: list[int] = []
    rows: dict[str, list[tuple[int, list[float]]]] = {}
    in_frame: set[str] = set()
    for lineno in range(start + 1, len(lines) + 1):
        s = lines[lineno - 1].split("#", 1)[0].strip()
        if not s:
            continue
        t = s.split()
        if len(t) == 1 and _INT_RE.match(t[0]):
            if len(t[0].lstrip("+-")) > MAX_FRAME_DIGITS:
                raise AsfAmcError(path, f"frame number {t[0][:24]}{'...' if len(t[0]) > 24 else ''} has "
                                  f"{len(t[0].lstrip('+-'))} digits (at most {MAX_FRAME_DIGITS})", lineno)
            ids.append(int(t[0]))
            in_frame = set()
            continue
        if s.startswith(":"):
            raise AsfAmcError(path, f"header keyword {t[0]!r} after the first frame", lineno)
        bone = t[0]
        if bone not in counts:
            raise AsfAmcError(path, f"unknown bone {bone!r} (not in {asf_source})", lineno)
        if bone in in_frame:
            raise AsfAmcError(path, f"bone {bone!r} appears twice in frame {ids[-1]}", lineno)
        in_frame.add(bone)
        n = counts[bone]
        if len(t) - 1 != n:
            raise AsfAmcError(path, f"bone {bone!r} needs {n} values, got {len(t) - 1}", lineno)
        try:
            vals = [float(v) for v in t[1:]]
        except ValueError:
            bad = next(v for v in t[1:] if not _is_float(v))
            raise AsfAmcError(path, f"bone {bone!r}: not a number: {bad!r}", lineno) from None
        if not all(math.isfinite(v) for v in vals):  # NaN also marks missing frames below
            bad = next(v for v in t[1:] if not math.isfinite(float(v)))
            raise AsfAmcError(path, f"bone {bone!r}: not a finite number: {bad!r}", lineno)
        rows.setdefault(bone, []).append((len(ids) - 1, vals))
    f = len(ids)
    if f == 0:
        raise AsfAmcError(path, "no frames")
    values = {}
    for bone, r in rows.items():
        arr = np.full((f, counts[bone]), np.nan)
        idx = np.array([i for i, _ in r])
        arr[idx] = np.array([v for _, v in r]).reshape(len(r), counts[bone])
        missing = f - len(np.unique(idx))
        if missing:
            warnings.append(f"{path}: bone {bone} is missing from {missing} of {f} frames; holding its last values")
            arr = _hold_last(arr)
        values[bone] = arr
    return np.array(ids, dtype=np.int64), values, list(rows)


def _is_float(v: str) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False


def _hold_last(arr: np.ndarray) -> np.ndarray:
    """Forward-fill NaN rows of ``arr [F, n]`` (leading gaps take the first known row, else 0)."""
    ok = ~np.isnan(arr[:, 0]) if arr.shape[1] else np.ones(len(arr), dtype=bool)
    if not ok.any():
        return np.zeros_like(arr)
    idx = np.where(ok, np.arange(len(arr)), 0)
    np.maximum.accumulate(idx, out=idx)
    idx[: np.argmax(ok)] = np.argmax(ok)
    return arr[idx]


def _max_frames(n_joints: int, n_values: int) -> int:
    """Most frames a motion of ``n_joints`` joints and ``n_values`` dof values a frame may hold
    (:data:`MAX_MOTION_CELLS`, :data:`MAX_MOTION_VALUES`)."""
    cap = MAX_MOTION_CELLS // max(n_joints, 1)
    return min(cap, MAX_MOTION_VALUES // n_values) if n_values else cap


def _budget_reason(max_frames: int, n_joints: int, n_values: int) -> str:
    return (f"more than {max_frames:,} frames of {n_joints} joints and {n_values} values: over the "
            f"{MAX_MOTION_CELLS:,} joint poses or {MAX_MOTION_VALUES:,} values this reader holds")


def _check_frame_count(path, text: str, body: int, max_frames: int, n_joints: int, n_values: int) -> None:
    """Refuse ``text`` when it holds more than ``max_frames`` frame lines from offset ``body``
    (the first frame line), naming the first line past the budget. Real files have fewer lines
    than the budget allows frames and are never searched."""
    n_ends = sum(text.count(c, body) for c in _SEPARATORS)
    if n_ends < max_frames:  # at most n_ends + 1 lines, hence frames
        return
    seen = 1  # the first frame line, found by the header scan
    for m in _FRAME_LINE.finditer(text, body):
        seen += 1
        if seen > max_frames:
            q = m.start() + 1  # the frame line starts after the separator matched
            line = sum(text.count(c, 0, q) for c in _SEPARATORS) - text.count("\r\n", 0, q) + 1
            raise AsfAmcError(path, _budget_reason(max_frames, n_joints, n_values), line)


def read_amc(path, asf, fps: float = DEFAULT_FPS) -> AmcDocument:
    """Read an AMC motion with its skeleton.

    Parameters
    ----------
    path : str or Path
        The ``.amc`` file.
    asf : AsfSkeleton or str or Path
        Its skeleton, or the path of its ASF (see :func:`find_asf_for` to pair them).
    fps : float
        Frame rate; AMC files store none (CMU: 120).

    Returns
    -------
    AmcDocument
        Skeleton, motion (``F`` frames), frame numbers, warnings and the declared length unit.

    Raises
    ------
    AsfAmcError
        Unknown bone, wrong number of values, non-numeric value, no frames, more frames than
        :data:`MAX_MOTION_CELLS` / :data:`MAX_MOTION_VALUES` allow (refused before the body
        is parsed); the message names the file and line.
    """
    path = Path(path)
    if not isinstance(asf, AsfSkeleton):
        asf = read_asf(asf)
    if not (np.isfinite(fps) and fps > 0):
        raise AsfAmcError(path, f"fps must be a positive number, got {fps}")
    text = _read_text(path)
    head = _LazyLines(text)
    start, degrees = _amc_header(path, head)
    warnings = list(asf.warnings)
    counts = _bone_counts(asf)
    sk, bone_joint, bone_end_joint = asf.skeleton()
    n_joints, n_values = sk.n_joints, sum(counts.values())
    max_frames = _max_frames(n_joints, n_values)
    _check_frame_count(path, text, head.starts[start], max_frames, n_joints, n_values)
    # The compiled scanner reads the body straight from the text; only a file it is unsure of
    # is split into lines for the reference parsers.
    lines = None
    parsed = None if _amc_scan.get() is None else _parse_regular_text(text[head.starts[start]:], counts)
    if parsed is None:
        lines = text.splitlines()
        parsed = _parse_regular_py(lines, start, counts)
    if parsed is not None and not all(np.isfinite(v).all() for v in parsed[1].values()):
        parsed = None  # nan/inf: the line parser names the line
    if parsed is None:
        parsed = _parse_lines(path, text.splitlines() if lines is None else lines, start, counts, asf.source, warnings)
    ids, values, _ = parsed
    f = len(ids)
    if f > max_frames:  # frame lines the count missed (odd line ends): still before the arrays
        raise AsfAmcError(path, _budget_reason(max_frames, n_joints, n_values) + f" (frame {ids[max_frames]})")
    if f > 1 and not np.all(np.diff(ids) == 1):
        warnings.append(f"{path}: frame numbers are not consecutive ({ids[0]}..{ids[-1]} over {f} frames)")
    if degrees is None:
        degrees = asf.units.get("angle", "deg") == "deg"
    to_rad = np.radians if degrees else (lambda a: a)

    absent = [n for n, d in zip(asf.names, asf.dofs) if d and n not in values]
    if absent:
        warnings.append(f"{path}: bones with dofs never given, held at rest: {', '.join(absent)}")
    if "root" not in values:
        warnings.append(f"{path}: no root values, root held at its ASF position")

    j = sk.n_joints
    rot = quat.identity((f, j))
    # Root: translation from its t* values, rotation from its r* values in order.
    rv = values.get("root", np.zeros((f, len(asf.root_order))))
    root_pos = np.broadcast_to(asf.root_position, (f, 3)).copy()
    raxes, rcols = [], []
    for k, tok in enumerate(asf.root_order):
        if tok in _TRANS_DOFS:
            root_pos[:, _TRANS_DOFS.index(tok)] = rv[:, k]
        else:
            raxes.append(tok[1])
            rcols.append(k)
    rot[:, 0] = _bone_rotations(asf.root_rotation(), "".join(raxes), to_rad(rv[:, rcols]))

    frames_c = asf.axis_rotations()
    translations = None
    for b, (name, dof) in enumerate(zip(asf.names, asf.dofs)):
        v = values.get(name)
        if v is None or not dof:
            continue
        axes = "".join(d[1] for d in dof if d in _ROT_DOFS)
        cols = [k for k, d in enumerate(dof) if d in _ROT_DOFS]
        if axes:
            rot[:, bone_joint[b]] = _bone_rotations(frames_c[b], axes, to_rad(v[:, cols]))
        tcols = [k for k, d in enumerate(dof) if d in _TRANS_DOFS]
        if tcols or "l" in dof:
            if translations is None:
                translations = np.broadcast_to(sk.offsets, (f, j, 3)).copy()
            if tcols:
                t = np.zeros((f, 3))
                for k in tcols:
                    t[:, _TRANS_DOFS.index(dof[k])] = v[:, k]
                translations[:, bone_joint[b]] += quat.rotate(frames_c[b], t)
            if "l" in dof:
                dl = v[:, dof.index("l")][:, None] * asf.directions[b]
                # Every joint hanging off this bone's end moves along its direction.
                for c in np.nonzero(sk.parents == bone_joint[b])[0]:
                    translations[:, c] += dl
    motion = Motion(sk, rot, root_pos, fps, translations)
    return AmcDocument(
        skeleton=sk,
        motion=motion,
        frame_ids=ids,
        warnings=tuple(warnings),
        source=str(path),
        length_unit=asf.length_unit,
        asf=asf,
        bone_joint=bone_joint,
        bone_end_joint=bone_end_joint,
        values=values,
    )


# ---------------------------------------------------------------------------------------------
# Pairing and loading


def find_asf_for(amc_path) -> Path:
    """The ASF that goes with an AMC, looked for in the AMC's folder.

    Rules, first match wins (names compared case-insensitively):

    1. the same stem: ``walk.amc`` -> ``walk.asf``;
    2. the subject prefix before the first ``_``: ``02_01.amc`` -> ``02.asf``,
       ``walk_01.amc`` -> ``walk.asf``;
    3. the stem without trailing digits (and a trailing ``_`` or ``-``):
       ``charleston1.amc`` -> ``charleston.asf``;
    4. the only ``.asf`` in the folder.

    Every CMU subject has the same bone names, so an AMC loads on a wrong subject's ASF
    without an error; rule 4 is the last resort for that reason.

    Raises
    ------
    AsfAmcError
        No rule matched (the message names the AMC and the ASF files seen).
    """
    amc = Path(amc_path)
    folder = amc.parent
    try:
        asfs = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    except OSError as e:
        raise AsfAmcError(amc, f"cannot list its folder ({e.strerror or e})") from None
    by_stem = {p.stem.lower(): p for p in asfs}
    stem = amc.stem.lower()
    candidates = [stem]
    if "_" in stem:
        candidates.append(stem.split("_", 1)[0])
    candidates.append(re.sub(r"[_-]?\d+$", "", stem))
    for c in candidates:
        if c and c in by_stem:
            return by_stem[c]
    if len(asfs) == 1:
        return asfs[0]
    seen = ", ".join(p.name for p in asfs) or "none"
    raise AsfAmcError(amc, f"cannot tell which skeleton file goes with it (ASF files in its folder: {seen})")


def load_amc(path, asf_path=None, fps: float = DEFAULT_FPS) -> AmcDocument:
    """Read an AMC and its ASF (found with :func:`find_asf_for` unless ``asf_path`` is given)."""
    asf = read_asf(find_asf_for(path) if asf_path is None else asf_path)
    return read_amc(path, asf, fps=fps)
