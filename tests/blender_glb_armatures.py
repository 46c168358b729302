"""Run inside Blender: import a ``.glb`` with Blender's own glTF importer and write its armatures to JSON.

Usage::

    blender -b --factory-startup -noaudio --python-exit-code 1 --python tests/blender_glb_armatures.py -- \\
        IN.glb OUT.json FPS FRAME [FRAME ...]

The importer (Blender 3.4's ``io_import_scene_gltf2``, its defaults) keys file time ``t`` at
Blender frame ``t * scene.render.fps``; the script sets the scene's rate to ``FPS`` first, so
Blender frame ``k`` is the file's animation time ``k / FPS``. ``FRAME`` are those Blender
frames. Blender's world is Z up: the importer maps a glTF point ``(x, y, z)`` to ``(x, -z, y)``;
the script writes Blender's world coordinates unchanged and leaves the inverse to the caller.

The JSON written::

    {"blender": "3.4.1", "armatures": {object name: [bone names]},
     "actions": {object name: action name or null},
     "meshes": {stick figure mesh object name: [names of the armatures deforming it]},
     "frames": {"<frame>": {object name: {bone: [x, y, z]}}}}

``meshes`` covers the mesh objects whose name ends ``stick_figure``. ``frames`` holds the posed bones' heads in world space (``matrix_world @ pose_bone.head``): the
joints' positions. Only Blender's bundled Python and ``bpy`` are used (no numpy there).
"""

import json
import sys

import bpy

argv = sys.argv[sys.argv.index("--") + 1:]
src, out, fps, frames = argv[0], argv[1], int(argv[2]), [int(f) for f in argv[3:]]
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = fps, 1.0
result = bpy.ops.import_scene.gltf(filepath=src)
if "FINISHED" not in result:
    raise RuntimeError(f"Blender's glTF importer returned {result} for {src}")
arms = sorted((o for o in bpy.data.objects if o.type == "ARMATURE"), key=lambda o: o.name)
doc = {"blender": bpy.app.version_string,
       "armatures": {o.name: [b.name for b in o.data.bones] for o in arms},
       "actions": {o.name: (o.animation_data.action.name if o.animation_data and o.animation_data.action else None)
                   for o in arms},
       "meshes": {o.name: [m.object.name for m in o.modifiers if m.type == "ARMATURE" and m.object]
                  for o in bpy.data.objects if o.type == "MESH" and o.name.endswith("stick_figure")},
       "frames": {}}
for f in frames:
    scene.frame_set(f)
    dg = bpy.context.evaluated_depsgraph_get()
    doc["frames"][str(f)] = {}
    for o in arms:
        ob = o.evaluated_get(dg)
        doc["frames"][str(f)][o.name] = {b.name: list(ob.matrix_world @ b.head) for b in ob.pose.bones}
with open(out, "w") as fh:
    json.dump(doc, fh)
