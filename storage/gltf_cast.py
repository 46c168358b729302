"""glTF 2.0 binary (``.glb``) of several characters on one clock (a :class:`ComposedCast`).

What the file holds, per character (in the cast's order)
--------------------------------------------------------
- A root node named the character (``"A"``), at the scene root with no transform, whose child
  is the 18 joint nodes named with the canonical joint names (``pelvis`` at the top), nested and
  at rest as in :mod:`sketchanim.storage.gltf`. Blender's importer makes of each root node an
  armature object named the character, holding bones with the canonical names.
  ``extras``: ``{"character", "colour", "start_s"}``.
- A skin named the character over its 18 joints (``skeleton``: its pelvis), with the
  ``inverseBindMatrices`` of its rest pose.
- A skinned mesh node ``"<name>:stick_figure"`` at the scene root (no transform): the stick
  figure of :func:`~sketchanim.storage.gltf.stick_figure_mesh` painted in the character's
  colour (:func:`side_colours`: its middle in the colour itself, its left side lighter, its right
  side darker, so that left and right stay readable).

One animation (named ``name``) holds every character's channels (rotation per joint, the pelvis
translation, and per-joint translations for compositions with own bone lengths), LINEAR. Key
times are on the **scene clock**: character ``c``'s composed frame ``i`` is keyed at
``c.start_s - cast.start_s + i / c.fps`` seconds, so the file's time 0 is scene frame 0.

A character is **absent outside its span** (as the report's measurements see it: not in the
scene before its first composed frame or after its last): its root node's ``scale`` is keyed,
STEP, to 0 before its first key and after its last, and to 1 between them (each change half-way
between that key and the neighbouring scene frame), so that on every scene frame outside its
span its joints and its skinned stick figure collapse to a point at the scene origin instead of
standing frozen in its first or last pose. A character whose span is the whole scene has no
scale channel.

``scene.extras``: ``{"fps", "frames", "start_s"}`` of the scene clock
(:attr:`ComposedCast.fps`, :attr:`~ComposedCast.n_frames`, :attr:`~ComposedCast.start_s`) and
``"characters": [{"name", "colour", "start_s", "offset_s", "fps", "frames", "span_s"}]``
(``offset_s``: the character's first key time in the file; ``span_s``: ``[first, last]`` key
times, outside which its root's scale is 0). Metres, Y up. The bytes depend only
on the cast and the arguments.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sketchanim.core.cast import ComposedCast
from sketchanim.core.composed import Composed

from .gltf import (FLOAT, MESH_NODE_NAME, GltfError, _add_joint_channels, _add_mesh_and_skin, _Buffer, _check_motion,
                   _glb_document, _joint_nodes, _mesh, _write_glb_file, stick_figure_mesh)

__all__ = ["cast_glb_bytes", "write_cast_glb", "side_colours", "colour_rgb"]

_HEX = re.compile(r"#[0-9a-fA-F]{6}")
# Left side: the colour mixed this far toward white; right side: the colour scaled by this.
_LIGHTER, _DARKER = 0.45, 0.55


def colour_rgb(colour: str) -> tuple[float, float, float]:
    """Linear RGB ``(r, g, b)`` in [0, 1] of an sRGB ``"#rrggbb"`` (``COLOR_0`` is linear)."""
    if not isinstance(colour, str) or not _HEX.fullmatch(colour):
        raise GltfError(f"a character colour must be '#rrggbb', got {colour!r}")
    srgb = np.array([int(colour[k:k + 2], 16) for k in (1, 3, 5)], dtype=np.float64) / 255.0
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    return tuple(float(v) for v in lin)


def side_colours(colour: str) -> dict[str, tuple[float, float, float]]:
    """The stick figure's ``{"l", "r", "c"}`` linear RGB for a character of ``colour``.

    The middle is the colour, the left side the colour mixed 45 % toward white, the right side
    the colour at 55 % brightness.
    """
    c = np.array(colour_rgb(colour))
    return {"c": tuple(float(v) for v in c),
            "l": tuple(float(v) for v in c + (1.0 - c) * _LIGHTER),
            "r": tuple(float(v) for v in c * _DARKER)}


def _members(cast: ComposedCast):
    if not isinstance(cast, ComposedCast):
        raise GltfError(f"expected a ComposedCast, got {type(cast).__name__}")
    for m in cast.members:
        motion = m.composed.motion if isinstance(m.composed, Composed) else m.composed
        try:
            _check_motion(motion)
        except GltfError as exc:
            raise GltfError(f"character {m.name}: {exc}") from None
        yield m, motion


def _presence_keys(first: float, last: float, cast: ComposedCast) -> tuple[np.ndarray, np.ndarray] | None:
    """STEP keys ``(times [K] float32, scales [K, 3] float32)`` of a character's root node that
    make it absent (scale 0) before file time ``first`` and after ``last`` (its first and last
    key times, seconds), or None when it is in the scene from frame 0 to the last scene frame.

    Each change of scale is keyed half-way between the character's first (last) key and the
    scene frame before (after) it, so that float32 key times and a viewer's rounding of them
    cannot move it onto a scene frame: every scene frame shows the character exactly where
    :meth:`ComposedCast.positions_at` has it in the scene (1e-6 frames of tolerance).
    """
    fps = cast.fps
    keys, scales = [], []
    k_before = int(np.ceil(float(first) * fps - 1e-6)) - 1  # the last scene frame before its first key
    if k_before >= 0:
        keys += [0.0, 0.5 * (k_before / fps + float(first))]
        scales += [0.0, 1.0]
    else:
        keys.append(0.0), scales.append(1.0)
    k_after = int(np.floor(float(last) * fps + 1e-6)) + 1  # the first scene frame after its last key
    if k_after <= cast.n_frames - 1:
        keys.append(0.5 * (float(last) + k_after / fps)), scales.append(0.0)
    if len(keys) == 1:
        return None
    return (np.array(keys, dtype=np.float32),
            np.repeat(np.array(scales, dtype=np.float32)[:, None], 3, axis=1))


def cast_glb_bytes(cast: ComposedCast, *, name: str = "sketchanim", extras: dict | None = None,
                   generator: str | None = None) -> bytes:
    """The ``.glb`` file of every character of ``cast`` as bytes (see the module docstring).

    Parameters
    ----------
    cast : ComposedCast
        Its members' compositions on the canonical skeleton (metres, Y up).
    name : str
        Name of the scene and of the animation.
    extras : dict, optional
        JSON-serialisable application data stored as ``asset.extras``.
    generator : str, optional
        ``asset.generator``; default ``"sketchanim <version>"``.

    Raises
    ------
    GltfError
        A character whose motion is not on the canonical skeleton, has no frames or non-finite
        values (naming the character), a colour that is not ``#rrggbb``, or ``extras`` that
        cannot be written as JSON.
    """
    members = list(_members(cast))
    buf = _Buffer()
    nodes, scene_nodes, meshes, skins, samplers, channels, chars = [], [], [], [], [], [], []
    t0 = cast.start_s
    for m, motion in members:
        sk = motion.skeleton
        n_joints = sk.n_joints
        base = len(nodes)  # the character's root node; its joints follow in canonical order
        attributes, indices, ibm_acc = _add_mesh_and_skin(buf, motion, stick_figure_mesh(motion, side_colours(m.colour)))

        offset_s = m.start_s - t0
        times = offset_s + np.arange(motion.n_frames, dtype=np.float64) / motion.fps
        t_acc = buf.add(times.astype(np.float32), FLOAT, "SCALAR", min_max=True)

        span = _presence_keys(offset_s, times[-1], cast)
        if span is not None:
            keys, scales = span
            samplers.append({"input": buf.add(keys, FLOAT, "SCALAR", min_max=True),
                             "output": buf.add(scales, FLOAT, "VEC3"), "interpolation": "STEP"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": base, "path": "scale"}})
        _add_joint_channels(buf, samplers, channels, motion, base + 1, t_acc)

        nodes.append({"name": m.name, "children": [base + 1],
                      "extras": {"character": m.name, "colour": m.colour, "start_s": float(m.start_s)}})
        nodes += _joint_nodes(sk, base + 1)
        mesh_name = f"{m.name}:{MESH_NODE_NAME}"
        nodes.append({"name": mesh_name, "mesh": len(meshes), "skin": len(skins)})
        scene_nodes += [base, len(nodes) - 1]
        meshes.append(_mesh(mesh_name, attributes, indices))
        skins.append({"name": m.name, "inverseBindMatrices": ibm_acc, "skeleton": base + 1,
                      "joints": list(range(base + 1, base + 1 + n_joints))})
        chars.append({"name": m.name, "colour": m.colour, "start_s": float(m.start_s),
                      "offset_s": float(offset_s), "fps": float(motion.fps), "frames": int(motion.n_frames),
                      "span_s": [float(times[0]), float(times[-1])]})

    scene = {"name": name, "nodes": scene_nodes,
             "extras": {"fps": float(cast.fps), "frames": int(cast.n_frames), "start_s": float(t0),
                        "characters": chars}}
    return _glb_document(buf, scene=scene, nodes=nodes, meshes=meshes, skins=skins, samplers=samplers,
                         channels=channels, name=name, extras=extras, generator=generator)


def write_cast_glb(path, cast: ComposedCast, *, name: str = "sketchanim", extras: dict | None = None,
                   generator: str | None = None) -> Path:
    """Write :func:`cast_glb_bytes` to ``path`` atomically; returns the path.

    Raises :class:`GltfError` naming ``path`` for a cast that cannot be exported, and
    ``OSError`` when the file cannot be written.
    """
    return _write_glb_file(path, lambda: cast_glb_bytes(cast, name=name, extras=extras, generator=generator))
