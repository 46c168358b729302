"""Scene context: meshes read by pyvista (OBJ, PLY, STL), images on the ground at a scale, block
placement, storage in a project's settings, and what an export applies."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from sketchanim.core import quat
from sketchanim.core.compose import compose
from sketchanim.core.skeleton import Motion, canonical_skeleton
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.project import Project, load_project, save_project
from sketchanim.storage.scene import (ImageItem, Placement, Scene, SceneError, apply_context, calibration_of,
                                      file_sha256, image_plane, import_image, import_mesh, mesh_polydata, place,
                                      placement_residuals, scene_of, with_calibration, with_scene)

OBJ = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 2\nv 1 0 2\nv 1 1 2\nv 0 1 2\nf 1 2 3 4\nf 5 6 7 8\nf 1 2 6 5\n"


def test_meshes_of_several_formats(tmp_path):
    import pyvista as pv

    (tmp_path / "box.obj").write_text(OBJ)
    pv.Cube(center=(0, 0.5, 0), x_length=2, y_length=1, z_length=4).save(tmp_path / "cube.ply")
    pv.Cube(center=(0, 0.5, 0), x_length=2, y_length=1, z_length=4).save(tmp_path / "cube.stl")
    m = import_mesh(tmp_path / "box.obj", scale=0.5, position=(10, 0, 0))
    assert m.sha256 == file_sha256(tmp_path / "box.obj") and m.label == "box.obj"
    np.testing.assert_allclose(mesh_polydata(m).bounds, (10, 10.5, 0, 0.5, 0, 1.0), atol=1e-9)
    # Z up: the file's z (2 units) becomes the height, its y becomes -z.
    zup = import_mesh(tmp_path / "box.obj", up_axis="z")
    np.testing.assert_allclose(zup and mesh_polydata(zup).bounds, (0, 1, 0, 2, -1, 0), atol=1e-9)
    # A quarter turn about +Y sends +Z to +X.
    turned = import_mesh(tmp_path / "box.obj", yaw_deg=90)
    np.testing.assert_allclose(mesh_polydata(turned).bounds, (0, 2, 0, 1, -1, 0), atol=1e-9)
    for name in ("cube.ply", "cube.stl"):
        b = mesh_polydata(import_mesh(tmp_path / name)).bounds
        np.testing.assert_allclose(b, (-1, 1, 0, 1, -2, 2), atol=1e-6)
    # glTF (a MultiBlock in pyvista): a unit cube written by pyvista's exporter.
    import os

    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    pl = pv.Plotter(off_screen=True)
    pl.add_mesh(pv.Cube())
    pl.export_gltf(str(tmp_path / "cube.gltf"))
    pl.close()
    b = np.asarray(mesh_polydata(import_mesh(tmp_path / "cube.gltf", scale=2.0)).bounds)
    np.testing.assert_allclose(b[1::2] - b[::2], [2.0, 2.0, 2.0], atol=1e-6)
    (tmp_path / "bad.obj").write_text("not a mesh at all\n")
    with pytest.raises(SceneError, match="bad.obj"):
        import_mesh(tmp_path / "bad.obj")
    with pytest.raises(SceneError, match="no such file"):
        import_mesh(tmp_path / "missing.stl")


def test_image_on_the_ground_at_scale(tmp_path):
    Image.new("RGB", (200, 100), (200, 30, 30)).save(tmp_path / "plan.png")
    im = import_image(tmp_path / "plan.png", 0.05)
    assert im.size_px == (200, 100)
    # 200 x 100 px at 5 cm: 10 m x 5 m centred on the origin, flat on y = 0.
    c = im.corners()
    np.testing.assert_allclose(c, [[-5, 0, -2.5], [5, 0, -2.5], [5, 0, 2.5], [-5, 0, 2.5]])
    # Pixel (0, 100) (bottom-left) put at world (1, 2), the image turned a quarter turn.
    im2 = import_image(tmp_path / "plan.png", 0.05, origin_px=(0, 100), position=(1, 2), yaw_deg=90)
    np.testing.assert_allclose(im2.corners()[3], [1, 0, 2], atol=1e-12)
    np.testing.assert_allclose(im2.corners()[2], [1, 0, 2 - 10], atol=1e-12)  # +X (image right) turned to -Z
    quad, tex = image_plane(im)
    assert quad.n_points == 4 and tex is not None
    (tmp_path / "x.png").write_text("no image")
    with pytest.raises(SceneError, match="x.png: not an image"):
        import_image(tmp_path / "x.png", 0.01)
    with pytest.raises(SceneError, match="metres_per_pixel"):
        ImageItem(tmp_path / "plan.png", "0" * 64, 0.0, (2, 2))


def _walk(frames=60, fps=30.0, speed=1.0):
    sk = canonical_skeleton()
    rot = np.zeros((frames, 18, 4))
    rot[..., 0] = 1.0
    root = np.c_[np.zeros(frames), np.full(frames, 0.95), np.arange(frames) * speed / fps]
    return Motion(sk, rot, root, fps)


def _composed():
    tl = Timeline((Block(0, 29, 0.0, 30.0, clip_id=1), Block(0, 29, 1.0, 30.0, clip_id=1)))
    return compose(tl, {1: _walk()}, foot_lock=False)


def test_placement_moves_and_turns_the_composition_rigidly():
    c = _composed()
    scene = Scene(placements=(Placement(0, (2.0, -3.0), 90.0),))
    p = place(c, scene)
    assert p.motion.root_positions[0, [0, 2]] == pytest.approx([2.0, -3.0])
    assert math.degrees(float(quat.yaw(p.motion.rotations[0, 0]))) == pytest.approx(90.0)
    # Rigid: distances between frames are kept; the walk (+Z) now goes along +X.
    d0 = np.linalg.norm(np.diff(c.positions, axis=0), axis=-1)
    np.testing.assert_allclose(np.linalg.norm(np.diff(p.positions, axis=0), axis=-1), d0, atol=1e-9)
    assert p.motion.root_positions[-1, 0] > 3.5 and abs(p.motion.root_positions[-1, 2] + 3.0) < 1e-6
    np.testing.assert_allclose(p.positions[:, :, 1], c.positions[:, :, 1], atol=1e-9)
    r = placement_residuals(p, Scene(placements=(Placement(0, (2.0, -3.0), 90.0), Placement(1, (3.0, -3.0), 0.0))))
    assert r[0]["distance_m"] == pytest.approx(0.0, abs=1e-9)
    # Block 1 follows block 0 (the walk went 1 m along +X): 0 m off in position, 90 degrees in facing.
    assert r[1]["distance_m"] == pytest.approx(0.0, abs=0.05) and r[1]["facing_error_deg"] == pytest.approx(90.0)
    assert place(c, Scene()) is c
    with pytest.raises(SceneError, match="block 5"):
        placement_residuals(c, Scene(placements=(Placement(5, (0, 0), 0),)))


def test_scene_in_project_settings_round_trip(tmp_path):
    (tmp_path / "room.obj").write_text(OBJ)
    Image.new("RGB", (40, 20)).save(tmp_path / "plan.png")
    scene = Scene((import_mesh(tmp_path / "room.obj", scale=2.0),), (import_image(tmp_path / "plan.png", 0.1),),
                  (Placement(0, (1.0, 2.0), 45.0),))
    proj = with_calibration(with_scene(Project(settings={"view": 1}), scene, tmp_path), None)
    d = proj.settings["scene"]
    assert d["meshes"][0]["path"] == "room.obj" and d["images"][0]["path"] == "plan.png"  # relative: portable
    path = save_project(tmp_path / "p.sketchanim", proj)
    back = scene_of(load_project(path), tmp_path)
    assert back == Scene(tuple(m for m in scene.meshes), scene.images, scene.placements)
    assert load_project(path).settings["view"] == 1
    from sketchanim.core.calibrate import Calibration

    proj2 = with_calibration(proj, Calibration(1.8))
    assert calibration_of(proj2) == Calibration(1.8) and calibration_of(proj) is None
    # apply_context: calibration, then placement.
    c = _composed()
    out = apply_context(c, proj2.settings, tmp_path)
    from sketchanim.core.snapshots import stature

    assert stature(offsets=out.motion.skeleton.offsets) == pytest.approx(1.8, rel=1e-12)
    assert out.motion.root_positions[0, [0, 2]] == pytest.approx([1.0, 2.0])
    with pytest.raises(SceneError, match="escapes"):
        Scene.from_dict({"meshes": [{"path": "../x.obj", "sha256": "0"}]}, tmp_path)
    with pytest.raises(SceneError, match="calibration"):
        calibration_of({"calibration": {"height_m": 99}})



def test_measurement_requests_in_settings():
    from sketchanim.storage.scene import add_measurement

    p = add_measurement(add_measurement(Project(), 10, "l_hand", "r_hand", label="span"), 12, "head", ground_y=0.1)
    assert p.settings["measurements"] == [{"frame": 10, "a": "l_hand", "b": "r_hand", "label": "span"},
                                          {"frame": 12, "a": "head", "b": None, "label": "", "ground_y": 0.1}]
    with pytest.raises(SceneError, match="unknown joint 'toe'"):
        add_measurement(p, 1, "toe")
    with pytest.raises(SceneError, match="frame"):
        add_measurement(p, -1, "head")


def _two_walks():
    """Two walk blocks with a half-second gap, a third adjacent to the second (synthetic clips
    on the canonical skeleton, walking +Z at 1 m/s)."""
    tl = Timeline((Block(0, 29, 0.0, 30.0, clip_id=1), Block(0, 29, 1.5, 30.0, clip_id=1),
                   Block(0, 29, 2.5, 30.0, clip_id=1)))
    return tl, {1: _walk()}


def test_every_placed_block_lands_where_placed_after_calibration(tmp_path):
    from sketchanim.core.calibrate import Calibration
    from sketchanim.core.snapshots import stature
    from sketchanim.storage.scene import compose_in_context

    tl, ms = _two_walks()
    scene = Scene(placements=(Placement(0, (1.0, 2.0), 90.0), Placement(1, (-2.0, 4.0), 200.0)))
    proj = with_calibration(with_scene(Project(), scene, tmp_path), Calibration(1.9))
    c = compose_in_context(tl, ms, proj.settings, foot_lock=False)
    assert stature(offsets=c.motion.skeleton.offsets) == pytest.approx(1.9, rel=1e-12)
    r = placement_residuals(c, scene)
    for e, p in zip(r, scene.placements):
        assert e["applied"] and e["frame_kind"] == "retrieved"
        assert e["distance_m"] < 1e-9 and abs(e["facing_error_deg"]) < 1e-9  # the block's own first frame
        assert e["composed_distance_m"] < 1e-3 and abs(e["composed_facing_error_deg"]) < 0.1  # composed frame
        root = c.motion.root_positions[e["frame"]]
        assert math.hypot(root[0] - p.position[0], root[2] - p.position[1]) < 1e-9
    assert r[0]["anchor"] and not r[1]["anchor"] and r[1]["join"] == "gap" and r[1]["absorbed_by"] == [30, 44]
    # the pivot and the offset are in calibrated metres too (the offset is stated - pivot)
    assert math.hypot(*np.subtract(r[1]["pivot_position"], r[1]["stated_position"])) == pytest.approx(r[1]["offset_m"])
    # block 2 (unplaced, adjacent) follows block 1
    f2 = c.layout.first[2]
    assert np.linalg.norm(np.diff(c.motion.root_positions[f2 - 1 : f2 + 1, [0, 2]], axis=0)) < 0.06
    # the export's path (compose, then apply_context) gives the same composition
    again = apply_context(compose(tl, ms, foot_lock=False), proj.settings, tmp_path)
    np.testing.assert_array_equal(again.motion.root_positions, c.motion.root_positions)
    np.testing.assert_array_equal(again.motion.rotations, c.motion.rotations)
    # a placement of a block the timeline lacks names it
    with pytest.raises(SceneError, match="block 7"):
        compose_in_context(tl, ms, {"scene": {"placements": [{"block": 7, "position": [0, 0]}]}})


def test_retrieved_only_placement_is_refused_and_not_exported(tmp_path):
    from sketchanim.core.timeline import RetrievedOnlyError
    from sketchanim.storage.export import ExportError, export
    from sketchanim.storage.scene import compose_in_context

    tl = Timeline((Block(0, 29, 0.0, 30.0, clip_id=1), Block(0, 29, 1.0, 30.0, clip_id=1)), retrieved_only=True)
    settings = {"scene": {"placements": [{"block": 0, "position": [0, 0], "facing_deg": 0},
                                         {"block": 1, "position": [2.0, 0.0], "facing_deg": 0}]}}
    with pytest.raises(RetrievedOnlyError, match="block 1 is placed 2.236 m"):
        compose_in_context(tl, {1: _walk()}, settings)
    shown = compose_in_context(tl.with_retrieved_only(False), {1: _walk()}, settings)
    from dataclasses import replace

    shown = replace(shown, refusal="retrieved_only: block 1's placement needs synthesised frames")
    with pytest.raises(ExportError, match="out.bvh: not exported: retrieved_only"):
        export(tmp_path / "out.bvh", shown)
    assert not (tmp_path / "out.bvh").exists()
