"""Run inside Blender: import a BVH with Blender's own importer and write joint positions to JSON.

Usage::

    blender -b --factory-startup --python-exit-code 1 --python tests/blender_bvh_positions.py -- \\
        IN.bvh OUT.json [--scale S] FRAME [FRAME ...]

``FRAME`` are 0-based BVH frame indices. Blender's importer (``io_anim_bvh``) keys BVH frame
``i`` at scene frame ``frame_start + i`` (``frame_start`` = 1 here, its default), so the script
calls ``scene.frame_set(1 + i)``.

The BVH is imported with the importer's own defaults for the axes (``axis_forward='-Z'``,
``axis_up='Y'``: a Y-up file whose character faces +Z becomes Blender's Z up, facing -Y), so a
point ``(x, y, z)`` of the file lands at Blender world ``(x, -z, y)``; the script writes
Blender's world coordinates unchanged and leaves the inverse mapping to the caller. Lengths are
the file's times ``--scale`` (the importer's ``global_scale``, default 1).

The JSON written::

    {"blender": "3.4.1", "python": "3.11.2", "frame_start": 1, "bones": [names in file order],
     "frames": {"<bvh frame>": {"heads": {bone: [x, y, z]}, "tails": {bone: [x, y, z]}}}}

``heads`` are the posed bones' heads in world space (``matrix_world @ pose_bone.head``): the
BVH joints' positions. ``tails`` are given only for bones without children, whose tail the
importer places at the joint's ``End Site``.

Only Blender's bundled Python, ``bpy`` and ``mathutils`` are used (Blender's Python has no numpy).
"""

import builtins
import json
import sys

import bpy

_REAL_OPEN = builtins.open


def _open_without_U(file, mode="r", *args, **kwargs):
    # Blender 3.4's importer opens the file with mode 'rU', which Python 3.11 rejects
    # ("invalid mode"); 'r' already reads universal newlines.
    if mode == "rU":
        mode = "r"
    return _REAL_OPEN(file, mode, *args, **kwargs)


def _args(argv):
    argv = argv[argv.index("--") + 1:] if "--" in argv else []
    scale = 1.0
    rest = []
    i = 0
    while i < len(argv):
        if argv[i] == "--scale":
            scale = float(argv[i + 1])
            i += 2
            continue
        rest.append(argv[i])
        i += 1
    if len(rest) < 3:
        raise SystemExit("usage: blender -b --python blender_bvh_positions.py -- IN.bvh OUT.json [--scale S] FRAME ...")
    return rest[0], rest[1], scale, [int(f) for f in rest[2:]]


def main():
    src, out, scale, frames = _args(sys.argv)
    frame_start = 1
    builtins.open = _open_without_U
    try:
        result = bpy.ops.import_anim.bvh(
            filepath=src,
            target="ARMATURE",
            axis_forward="-Z",
            axis_up="Y",
            global_scale=scale,
            frame_start=frame_start,
            rotate_mode="NATIVE",
            use_fps_scale=False,
            update_scene_fps=False,
            update_scene_duration=True,
        )
    finally:
        builtins.open = _REAL_OPEN
    if "FINISHED" not in result:
        raise RuntimeError(f"Blender's BVH importer returned {result} for {src}")
    scene = bpy.context.scene
    arm = bpy.context.view_layer.objects.active
    if arm is None or arm.type != "ARMATURE":
        raise RuntimeError(f"Blender's BVH importer made no armature from {src}")
    bones = [b.name for b in arm.data.bones]
    leaves = [b.name for b in arm.data.bones if not b.children]
    doc = {
        "blender": bpy.app.version_string,
        "python": sys.version.split()[0],
        "frame_start": frame_start,
        "bones": bones,
        "frames": {},
    }
    for f in frames:
        scene.frame_set(frame_start + f)
        ob = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mw = ob.matrix_world
        pb = ob.pose.bones
        doc["frames"][str(f)] = {
            "heads": {n: list(mw @ pb[n].head) for n in bones},
            "tails": {n: list(mw @ pb[n].tail) for n in leaves},
        }
    with _REAL_OPEN(out, "w") as fh:
        json.dump(doc, fh)


main()
