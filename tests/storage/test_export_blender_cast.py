"""Blender's own glTF importer reads our two-character ``.glb`` as two armatures, named A and B,
whose joints move where our compositions say.

The cast is two CMU walks composed separately (``02/02_01.amc`` as A from 0 s; ``16/16_15.amc``
as B from 0.5 s, placed 1.2 m in front of A facing it). It is exported with
:func:`sketchanim.storage.export.export_cast` and imported by ``blender -b`` running
``tests/blender_glb_armatures.py`` (Blender 3.4's ``io_import_scene_gltf2`` with its defaults,
through :func:`_blender.glb_armatures`). The importer keys file time ``t`` at Blender frame
``t * scene.render.fps``; the script sets the scene's rate to ours (120) first, so Blender frame
``k`` is scene frame ``k``. It writes every armature's bones, the armatures deforming each stick
figure mesh and the posed bones' heads in world space (``matrix_world @ pose_bone.head``) at the
frames asked for. Blender's world is Z up: the importer maps a glTF point ``(x, y, z)`` to
``(x, -z, y)``, so ours is ``(bx, bz, -by)``.

Blender is optional (skipped with the reason when ``blender`` is not on PATH); with
``SKETCHANIM_REQUIRE_BLENDER=1`` the skip is a failure, as in ``test_export_blender.py``.
"""

from __future__ import annotations

import _blender
import numpy as np
import pytest
from _blender import glb_armatures

from sketchanim.core.cast import CastMember, ComposedCast, relative_pose, root_pose
from sketchanim.core.compose import compose
from sketchanim.core.composed import BlockPlacement
from sketchanim.core.skeleton import CANONICAL_NAMES
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.export import export_cast
from sketchanim.storage.loader import load_clip

FILES = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/16/16_15.amc")
TOL_M = 1e-3
# Scene frames to compare: before B starts (B absent), both moving, A's last frame, after A's
# end (A absent), B's last frame.
FRAMES = (0, 30, 60, 61, 150, 342, 400, 530)
blender = _blender.blender  # the fixture


def _member(name, colour, clip, first, last, start, placement=None) -> CastMember:
    block = Block(first, last, start, clip.fps, source=clip.source, n_source_frames=clip.n_frames)
    c = compose(Timeline((block,)), {clip.source: clip.motion}, placements=[placement] if placement else ())
    return CastMember(name, colour, c, start)


@pytest.fixture(scope="module")
def cast(mocap) -> ComposedCast:
    a_clip, b_clip = (load_clip(mocap / f) for f in FILES)
    a = _member("A", "#d62728", a_clip, 0, 342, 0.0)
    (x, z), facing = relative_pose(root_pose(ComposedCast((a,)), "A", 0.5), 1.2, 0.0, "toward")
    return ComposedCast((a, _member("B", "#1f77b4", b_clip, 0, 470, 0.5, BlockPlacement(0, (x, z), facing))))


def _to_ours(b: np.ndarray) -> np.ndarray:
    return np.stack([b[..., 0], b[..., 2], -b[..., 1]], axis=-1)


def test_blender_imports_two_armatures_whose_joints_are_ours(blender, tmp_path, cast):
    glb = export_cast(tmp_path / "two.glb", cast)
    doc = glb_armatures(blender, glb, tmp_path / "blender.json", cast.fps, FRAMES)

    assert doc["blender"].startswith("3.")
    assert sorted(doc["armatures"]) == ["A", "B"]
    for name in ("A", "B"):
        assert sorted(doc["armatures"][name]) == sorted(CANONICAL_NAMES)
        assert doc["actions"][name] is not None
    assert doc["meshes"] == {"A:stick_figure": ["A"], "B:stick_figure": ["B"]}

    worst = 0.0
    for name in ("A", "B"):
        m = cast.member(name)
        for k in FRAMES:
            got = _to_ours(np.array([doc["frames"][str(k)][name][j] for j in CANONICAL_NAMES]))
            # outside its time in the scene a character is absent: its root scale is 0, every
            # joint at the origin (storage/gltf_cast.py)
            i = int(round(float(cast.frame_of(name, [cast.start_s + k / cast.fps])[0])))
            want = m.composed.positions[i] if 0 <= i < m.composed.n_frames else np.zeros((len(CANONICAL_NAMES), 3))
            err = np.linalg.norm(got - want, axis=1)
            worst = max(worst, float(err.max()))
            assert err.max() < TOL_M, (name, k, CANONICAL_NAMES[int(np.argmax(err))], err.max())
    print(f"Blender {doc['blender']}: max joint error {worst * 1e3:.4f} mm over {len(FRAMES)} frames x 2 characters")
    # not vacuous: the two stand 1.2 m apart when B enters and both move
    a, b = (_to_ours(np.array(doc["frames"]["60"][n]["pelvis"])) for n in ("A", "B"))
    assert 1.1 < np.linalg.norm((b - a)[[0, 2]]) < 1.3
    moved = _to_ours(np.array(doc["frames"]["342"]["A"]["pelvis"])) - _to_ours(np.array(doc["frames"]["0"]["A"]["pelvis"]))
    assert np.linalg.norm(moved[[0, 2]]) > 1.0
