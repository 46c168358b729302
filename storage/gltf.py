"""glTF 2.0 binary (``.glb``) export of a canonical motion as a skinned stick figure.

What the file holds
-------------------
- 18 joint nodes named with the canonical joint names (``CANONICAL_NAMES``), nested in the
  canonical hierarchy (``pelvis`` at the top). Their rest transforms are the skeleton's bone
  offsets with identity rotations: the canonical rest pose (T-pose, facing +Z).
- One skinned mesh node ``stick_figure`` beside the hierarchy at the scene root (glTF asks for
  skinned meshes to sit outside the joints and carry no transform): a box per bone, from joint
  to child, plus a cube at the head. Every vertex follows exactly one joint with weight 1 (the
  bone's parent joint, which is what turns the bone); ``COLOR_0`` paints the character's left
  side red, the right side blue, the middle grey.
- A skin over the 18 joints with ``inverseBindMatrices`` of the rest pose.
- One animation: a rotation channel per joint (unit quaternions, glTF order ``x, y, z, w``,
  kept in one hemisphere frame to frame so LINEAR slerps the short way) and a translation
  channel on ``pelvis`` (the root positions); LINEAR interpolation, key times ``i / fps``
  seconds. Motions with per-joint translations (:attr:`Motion.translations`) also get
  translation channels on the other joints.

Units are metres with Y up, which is both glTF's convention and the project's canonical world,
so positions are written as they are. The bytes depend only on the motion and the arguments
(no time stamps), so the same input gives an identical file.

Reading back (:func:`read_glb`, :func:`accessor_array`) covers what this writer produces
(tightly packed accessors in one binary chunk), for tests and tools.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from sketchanim import __version__
from sketchanim.core import quat
from sketchanim.core.skeleton import CANONICAL_NAMES, Motion

from .atomic import atomic_write_bytes

GLB_MAGIC = 0x46546C67  # b"glTF"
CHUNK_JSON = 0x4E4F534A  # b"JSON"
CHUNK_BIN = 0x004E4942  # b"BIN\0"

FLOAT, UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT = 5126, 5121, 5123, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
_COMPONENT_DTYPE = {FLOAT: "<f4", UNSIGNED_BYTE: "u1", UNSIGNED_SHORT: "<u2", UNSIGNED_INT: "<u4",
                    5120: "i1", 5122: "<i2"}
_TYPE_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}

MESH_NODE_NAME = "stick_figure"

# Box cross-section (metres) as a share of the bone's length, clamped: thin limbs, a thick torso.
_WIDTH_SHARE, _WIDTH_MIN, _WIDTH_MAX = 0.3, 0.03, 0.08
_TORSO_WIDTH = 0.1  # spine_lower, spine_upper, collar: the trunk reads as one block
_TORSO = ("spine_lower", "spine_upper", "collar")
_HEAD_SIZE = 0.18
_MIN_BONE = 1e-4  # bones shorter than this (coincident joints) get no box
_COLOURS = {"l": (0.85, 0.25, 0.2), "r": (0.2, 0.4, 0.85), "c": (0.75, 0.75, 0.75)}


class GltfError(ValueError):
    """A motion that cannot be exported, or a .glb that cannot be read; names the file."""


# ----------------------------------------------------------------------------- geometry


def _side(name: str) -> str:
    return name[0] if name[:2] in ("l_", "r_") else "c"


def _cuboid(centre, axes, half) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """24 vertices ``[24, 3]``, normals ``[24, 3]`` and triangles ``[12, 3]`` of a box.

    ``axes [3, 3]``: a right-handed orthonormal frame (rows); ``half [3]``: half-extents along
    them. Faces wind counter-clockwise seen from outside (glTF's front face).
    """
    pos, nrm, tri = [], [], []
    for k in range(3):
        a, b = axes[(k + 1) % 3] * half[(k + 1) % 3], axes[(k + 2) % 3] * half[(k + 2) % 3]
        for s in (1.0, -1.0):
            n = s * axes[k]
            c = centre + n * half[k]
            quad = [c - a - b, c + a - b, c + a + b, c - a + b]  # CCW about +axes[k]
            if s < 0:
                quad = quad[::-1]
            base = len(pos)
            pos.extend(quad)
            nrm.extend([n] * 4)
            tri.extend([(base, base + 1, base + 2), (base, base + 2, base + 3)])
    return np.array(pos), np.array(nrm), np.array(tri)


def _frame(direction: np.ndarray) -> np.ndarray:
    """Right-handed orthonormal rows ``[3, 3]`` whose first row is ``direction`` (unit)."""
    ref = np.array([0.0, 0.0, 1.0]) if abs(direction[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(direction, ref)
    u /= np.linalg.norm(u)
    return np.stack([direction, u, np.cross(direction, u)])


def stick_figure_mesh(motion: Motion, colours: dict | None = None) -> dict[str, np.ndarray]:
    """The bind-pose stick figure of ``motion``'s skeleton.

    Parameters
    ----------
    motion : Motion
    colours : dict, optional
        Linear RGB ``(r, g, b)`` of the left (``"l"``), right (``"r"``) and middle (``"c"``)
        parts; default red, blue and grey.

    Returns
    -------
    dict
        ``positions`` float32 [V, 3] (metres, rest pose world), ``normals`` float32 [V, 3],
        ``colours`` float32 [V, 3] (linear RGB), ``joints`` uint8 [V, 4] (first column the
        joint each vertex follows, the rest 0), ``weights`` float32 [V, 4] (``[1, 0, 0, 0]``)
        and ``indices`` uint16 [T * 3] (triangles).
    """
    sk = motion.skeleton
    rest = sk.rest_positions()
    palette = _COLOURS if colours is None else colours
    pos, nrm, col, jnt, tri = [], [], [], [], []

    def add(p, n, t, joint, colour):
        tri.append(t + sum(len(x) for x in pos))
        pos.append(p)
        nrm.append(n)
        col.append(np.tile(colour, (len(p), 1)))
        jnt.append(np.full(len(p), joint))

    for j in range(1, sk.n_joints):
        p = int(sk.parents[j])
        bone = rest[j] - rest[p]
        length = float(np.linalg.norm(bone))
        if length < _MIN_BONE:
            continue
        width = (_TORSO_WIDTH if sk.names[j] in _TORSO
                 else float(np.clip(_WIDTH_SHARE * length, _WIDTH_MIN, _WIDTH_MAX)))
        # Bones leaving the torso sideways (collar -> shoulder, pelvis -> hip) take the colour of
        # the side they lead to.
        colour = palette[_side(sk.names[j])]
        add(*_cuboid((rest[p] + rest[j]) / 2, _frame(bone / length), (length / 2, width / 2, width / 2)),
            p, colour)
    head = sk.names.index("head")
    neck = int(sk.parents[head])
    up = rest[head] - rest[neck]
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > _MIN_BONE else np.array([0.0, 1.0, 0.0])
    add(*_cuboid(rest[head], _frame(up), np.full(3, _HEAD_SIZE / 2)), head, palette["c"])

    positions = np.concatenate(pos).astype(np.float32)
    normals = np.concatenate(nrm)
    normals = (normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(np.float32)
    joints = np.zeros((len(positions), 4), dtype=np.uint8)
    joints[:, 0] = np.concatenate(jnt)
    weights = np.zeros((len(positions), 4), dtype=np.float32)
    weights[:, 0] = 1.0
    return {
        "positions": positions,
        "normals": normals,
        "colours": np.concatenate(col).astype(np.float32),
        "joints": joints,
        "weights": weights,
        "indices": np.concatenate(tri).reshape(-1).astype(np.uint16),
    }


# ----------------------------------------------------------------------------- writing


class _Buffer:
    """One binary buffer: each array gets its own 4-byte aligned buffer view and accessor."""

    def __init__(self):
        self.chunks: list[bytes] = []
        self.length = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, component: int, kind: str, *, target: int | None = None,
            min_max: bool = False, normalized: bool = False) -> int:
        """Append ``array`` (rows of ``kind``) and return its accessor index."""
        data = np.ascontiguousarray(array, dtype=_COMPONENT_DTYPE[component])
        raw = data.tobytes()
        view = {"buffer": 0, "byteOffset": self.length, "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        pad = (-len(raw)) % 4
        self.chunks.append(raw + b"\0" * pad)
        self.length += len(raw) + pad
        width = _TYPE_WIDTH[kind]
        rows = data.reshape(-1, width)
        acc = {"bufferView": len(self.views) - 1, "componentType": component,
               "count": int(rows.shape[0]), "type": kind}
        if normalized:
            acc["normalized"] = True
        if min_max:
            cast = float if component == FLOAT else int
            acc["min"] = [cast(v) for v in rows.min(axis=0)]
            acc["max"] = [cast(v) for v in rows.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def data(self) -> bytes:
        return b"".join(self.chunks)


def _vec(v) -> list[float]:
    return [float(x) for x in v]


def _check_motion(motion: Motion) -> None:
    if not isinstance(motion, Motion):
        raise GltfError(f"expected a Motion, got {type(motion).__name__}")
    names = motion.skeleton.names
    if tuple(names) != CANONICAL_NAMES:
        raise GltfError("glTF export needs a motion on the canonical 18-joint skeleton "
                        f"(joints {', '.join(CANONICAL_NAMES)}); got joints {', '.join(names)}")
    if motion.n_frames < 1:
        raise GltfError("the motion has no frames")
    bad = [a for a, v in (("rotations", motion.rotations), ("root_positions", motion.root_positions),
                          ("offsets", motion.skeleton.offsets)) if not np.all(np.isfinite(v))]
    if motion.translations is not None and not np.all(np.isfinite(motion.translations)):
        bad.append("translations")
    if bad:
        raise GltfError(f"the motion holds non-finite values in {', '.join(bad)}")


def glb_bytes(motion: Motion, *, name: str = "sketchanim", extras: dict | None = None,
              generator: str | None = None) -> bytes:
    """The ``.glb`` file of ``motion`` as bytes (see the module docstring for its content).

    Parameters
    ----------
    motion : Motion
        On the canonical skeleton (joint names and order ``CANONICAL_NAMES``): local rotations
        ``[F, 18, 4]`` (w, x, y, z), root positions ``[F, 3]`` in metres, Y up, at ``fps``.
    name : str
        Name of the scene and of the animation.
    extras : dict, optional
        JSON-serialisable application data stored as ``asset.extras`` (e.g. where the frames
        came from); ``fps`` and ``frames`` are always stored under ``scene.extras``.
    generator : str, optional
        ``asset.generator``; default ``"sketchanim <version>"``.

    Raises
    ------
    GltfError
        The motion is not on the canonical skeleton, has no frames or non-finite values, or
        ``extras`` cannot be written as JSON.
    """
    _check_motion(motion)
    buf = _Buffer()
    attributes, indices, ibm_acc = _add_mesh_and_skin(buf, motion, stick_figure_mesh(motion))
    times = np.arange(motion.n_frames, dtype=np.float64) / motion.fps
    t_acc = buf.add(times.astype(np.float32), FLOAT, "SCALAR", min_max=True)
    samplers, channels = [], []
    _add_joint_channels(buf, samplers, channels, motion, 0, t_acc)
    # Nodes: joints 0..17 in canonical order, then the mesh node.
    nodes = _joint_nodes(motion.skeleton, 0)
    mesh_node = len(nodes)
    nodes.append({"name": MESH_NODE_NAME, "mesh": 0, "skin": 0})
    scene = {"name": name, "nodes": [0, mesh_node], "extras": {"fps": motion.fps, "frames": motion.n_frames}}
    meshes = [_mesh(MESH_NODE_NAME, attributes, indices)]
    skins = [{"name": "canonical", "inverseBindMatrices": ibm_acc, "skeleton": 0,
              "joints": list(range(motion.skeleton.n_joints))}]
    return _glb_document(buf, scene=scene, nodes=nodes, meshes=meshes, skins=skins, samplers=samplers,
                         channels=channels, name=name, extras=extras, generator=generator)


def _add_mesh_and_skin(buf: _Buffer, motion: Motion, mesh: dict[str, np.ndarray]) -> tuple[dict, int, int]:
    """Add a stick figure ``mesh`` (:func:`stick_figure_mesh` of ``motion``) and its skin's
    inverse bind matrices to ``buf``; returns ``(attributes, indices accessor, matrices accessor)``.
    """
    attributes = {
        "POSITION": buf.add(mesh["positions"], FLOAT, "VEC3", target=ARRAY_BUFFER, min_max=True),
        "NORMAL": buf.add(mesh["normals"], FLOAT, "VEC3", target=ARRAY_BUFFER),
        "COLOR_0": buf.add(mesh["colours"], FLOAT, "VEC3", target=ARRAY_BUFFER),
        "JOINTS_0": buf.add(mesh["joints"], UNSIGNED_BYTE, "VEC4", target=ARRAY_BUFFER),
        "WEIGHTS_0": buf.add(mesh["weights"], FLOAT, "VEC4", target=ARRAY_BUFFER),
    }
    indices = buf.add(mesh["indices"], UNSIGNED_SHORT, "SCALAR", target=ELEMENT_ARRAY_BUFFER)
    n_joints = motion.skeleton.n_joints
    ibm = np.tile(np.eye(4), (n_joints, 1, 1))
    ibm[:, :3, 3] = -motion.skeleton.rest_positions()  # rest rotations are identity: the inverse bind is a translation
    # glTF matrices are column-major: write each matrix transposed, row by row.
    ibm_acc = buf.add(np.transpose(ibm, (0, 2, 1)).reshape(n_joints, 16), FLOAT, "MAT4")
    return attributes, indices, ibm_acc


def _add_joint_channels(buf: _Buffer, samplers: list, channels: list, motion: Motion, first: int,
                        t_acc: int) -> None:
    """Append ``motion``'s LINEAR channels keyed at accessor ``t_acc`` to ``samplers`` and
    ``channels``: the root translation, a rotation per joint (``x, y, z, w``, kept in one hemisphere
    frame to frame) and, with :attr:`Motion.translations`, the other joints' translations. Joint
    ``j`` is node ``first + j``."""
    rot = quat.normalize(quat.unroll(motion.rotations, axis=0))
    rot_xyzw = np.concatenate([rot[..., 1:], rot[..., :1]], axis=-1).astype(np.float32)

    def channel(node: int, path: str, values: np.ndarray, kind: str) -> None:
        out = buf.add(values, FLOAT, kind)
        samplers.append({"input": t_acc, "output": out, "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})

    channel(first, "translation", motion.root_positions.astype(np.float32), "VEC3")
    for j in range(motion.skeleton.n_joints):
        channel(first + j, "rotation", np.ascontiguousarray(rot_xyzw[:, j]), "VEC4")
        if j > 0 and motion.translations is not None:
            channel(first + j, "translation", motion.translations[:, j].astype(np.float32), "VEC3")


def _joint_nodes(sk, first: int) -> list[dict]:
    """The joint nodes of skeleton ``sk`` at rest (bone offsets, identity rotations), joint ``j``
    being node ``first + j``."""
    nodes = []
    for j in range(sk.n_joints):
        node = {"name": sk.names[j], "translation": _vec(sk.offsets[j])}
        kids = sk.children(j)
        if kids:
            node["children"] = [first + k for k in kids]
        nodes.append(node)
    return nodes


def _mesh(name: str, attributes: dict, indices: int) -> dict:
    """A glTF mesh of one triangle primitive with material 0."""
    return {"name": name, "primitives": [{"attributes": attributes, "indices": indices, "material": 0, "mode": 4}]}


def _glb_document(buf: _Buffer, *, scene: dict, nodes: list, meshes: list, skins: list, samplers: list,
                  channels: list, name: str, extras: dict | None, generator: str | None) -> bytes:
    """The ``.glb`` bytes of one scene, one stick-figure material and one animation ``name``.

    Raises :class:`GltfError` when ``extras`` cannot be written as JSON.
    """
    doc = {
        "asset": {"version": "2.0", "generator": generator or _default_generator()},
        "scene": 0,
        "scenes": [scene],
        "nodes": nodes,
        "meshes": meshes,
        "materials": [{"name": "stick_figure", "pbrMetallicRoughness": {
            "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.8}}],
        "skins": skins,
        "animations": [{"name": name, "samplers": samplers, "channels": channels}],
        "accessors": buf.accessors,
        "bufferViews": buf.views,
        "buffers": [{"byteLength": buf.length}],
    }
    if extras is not None:
        doc["asset"]["extras"] = extras
    try:
        text = json.dumps(doc, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    except (TypeError, ValueError) as exc:
        raise GltfError(f"extras cannot be written as JSON: {exc}") from None
    return _pack_glb(text.encode("utf-8"), buf.data())


def _default_generator() -> str:
    return f"sketchanim {__version__}"


def _pack_glb(json_bytes: bytes, bin_bytes: bytes) -> bytes:
    json_bytes += b" " * ((-len(json_bytes)) % 4)
    bin_bytes += b"\0" * ((-len(bin_bytes)) % 4)
    total = 12 + 8 + len(json_bytes) + 8 + len(bin_bytes)
    return b"".join([
        struct.pack("<III", GLB_MAGIC, 2, total),
        struct.pack("<II", len(json_bytes), CHUNK_JSON), json_bytes,
        struct.pack("<II", len(bin_bytes), CHUNK_BIN), bin_bytes,
    ])


def write_glb(path, motion: Motion, *, name: str = "sketchanim", extras: dict | None = None,
              generator: str | None = None) -> Path:
    """Write ``motion`` to ``path`` as glTF binary, atomically; returns the path.

    Same arguments as :func:`glb_bytes`. Raises :class:`GltfError` naming ``path`` for a motion
    that cannot be exported, and ``OSError`` when the file cannot be written.
    """
    return _write_glb_file(path, lambda: glb_bytes(motion, name=name, extras=extras, generator=generator))


def _write_glb_file(path, make) -> Path:
    """Write the bytes ``make()`` returns to ``path`` atomically; returns the path. A
    :class:`GltfError` from ``make`` is raised again naming ``path``."""
    p = Path(path)
    try:
        data = make()
    except GltfError as exc:
        raise GltfError(f"{p}: {exc}") from None
    return atomic_write_bytes(p, data)


# ----------------------------------------------------------------------------- reading


def read_glb(source) -> tuple[dict, bytes]:
    """The JSON document and the binary chunk of a ``.glb`` (a path or the file's bytes).

    Raises
    ------
    GltfError
        Not a glTF 2.0 binary, or its chunks are truncated; names the file.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        data, where = bytes(source), "<glb bytes>"
    else:
        where = str(source)
        try:
            data = Path(source).read_bytes()
        except OSError as exc:
            raise GltfError(f"{where}: cannot read ({exc.strerror or exc})") from None
    if len(data) < 20:
        raise GltfError(f"{where}: too short for a glTF binary ({len(data)} bytes)")
    magic, version, total = struct.unpack_from("<III", data, 0)
    if magic != GLB_MAGIC:
        raise GltfError(f"{where}: not a glTF binary (no 'glTF' magic)")
    if version != 2:
        raise GltfError(f"{where}: glTF binary version {version}, expected 2")
    if total != len(data):
        raise GltfError(f"{where}: header says {total} bytes, file holds {len(data)}")
    doc, bin_chunk, off = None, b"", 12
    while off + 8 <= len(data):
        length, kind = struct.unpack_from("<II", data, off)
        body = data[off + 8: off + 8 + length]
        if len(body) != length:
            raise GltfError(f"{where}: chunk at byte {off} is truncated")
        if kind == CHUNK_JSON and doc is None:
            try:
                doc = json.loads(body.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise GltfError(f"{where}: JSON chunk is not valid JSON ({exc})") from None
        elif kind == CHUNK_BIN and not bin_chunk:
            bin_chunk = body
        off += 8 + length
    if doc is None:
        raise GltfError(f"{where}: no JSON chunk")
    return doc, bin_chunk


def accessor_array(doc: dict, bin_chunk: bytes, index: int) -> np.ndarray:
    """Accessor ``index`` as an array ``[count, width]`` (``[count, 4, 4]`` row-major for MAT4).

    Covers tightly packed accessors in the first buffer (what :func:`glb_bytes` writes).
    """
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = np.dtype(_COMPONENT_DTYPE[acc["componentType"]])
    width = _TYPE_WIDTH[acc["type"]]
    if view.get("byteStride", dtype.itemsize * width) != dtype.itemsize * width:
        raise GltfError(f"accessor {index}: interleaved buffer views are not supported")
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    n = acc["count"] * width
    arr = np.frombuffer(bin_chunk, dtype=dtype, count=n, offset=start).reshape(acc["count"], width)
    if acc["type"] == "MAT4":
        return np.transpose(arr.reshape(-1, 4, 4), (0, 2, 1))  # stored column-major
    return arr
