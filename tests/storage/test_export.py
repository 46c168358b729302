"""BVH export of composed animations, read back by storage.bvh and by bvhio (test-only)."""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core.compose import compose
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, world_positions
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.bvh import read_bvh
from sketchanim.storage.export import ExportError, bvh_text, export, export_bvh


def block(clip, a, z, start, **kw) -> Block:
    return Block(a, z, start, clip.fps, source=clip.source, n_source_frames=clip.n_frames, **kw)


@pytest.fixture(scope="module")
def composed_real(mocap):
    from sketchanim.storage.loader import load_clip

    a = load_clip(mocap / "cmu-asfamc/02/02_01.amc")
    b = load_clip(mocap / "cmu-asfamc/09/09_06.amc")  # a run
    ba = block(a, 100, 220, 0.0)
    tl = Timeline((ba, block(b, 10, 130, ba.end - 0.4, yaw_deg=-30.0)))
    return compose(tl, {a.source: a.motion, b.source: b.motion})


@pytest.fixture(scope="module")
def composed_starter():
    from sketchanim.storage.starter import starter_clip

    w, k = starter_clip("walk"), starter_clip("kick")
    bw = block(w, 0, 59, 0.0, yaw_deg=45.0)
    tl = Timeline((bw, block(k, 0, 40, bw.end + 0.3, duration=1.0)))
    return compose(tl, {w.source: w.motion, k.source: k.motion})


def _bvhio_positions(path, frames) -> np.ndarray:
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(path))
    joints = [j for j, _, _ in root.layout()]
    assert [j.Name for j in joints] == list(CANONICAL_NAMES)
    out = np.empty((len(frames), len(joints), 3))
    for k, f in enumerate(frames):
        root.loadPose(int(f))
        out[k] = [tuple(j.PositionWorld) for j in joints]
    return out


@pytest.mark.parametrize("units,scale", [("m", 1.0), ("cm", 100.0)])
@pytest.mark.parametrize("which", ["composed_real", "composed_starter"])
def test_read_back_gives_the_composed_positions(which, units, scale, tmp_path, request):
    comp = request.getfixturevalue(which)
    path = export(tmp_path / f"out_{units}.bvh", comp, units=units)
    doc = read_bvh(path)
    assert doc.warnings == () and doc.skeleton.names == CANONICAL_NAMES
    assert doc.n_frames == comp.n_frames and doc.frame_time == pytest.approx(1.0 / comp.fps)
    ours = world_positions(doc.motion) / scale
    err = np.abs(ours - comp.positions).max()
    assert err < 1e-3, err  # measured: below 1e-6 m
    frames = np.arange(0, comp.n_frames, 7)
    theirs = _bvhio_positions(path, frames) / scale
    err = np.abs(theirs - comp.positions[frames]).max()
    assert err < 1e-3, err  # measured: about 1e-6 m (bvhio computes in float32)


def test_layout_of_the_file(composed_starter, tmp_path):
    text = bvh_text(composed_starter)
    lines = text.splitlines()
    assert lines[:5] == ["HIERARCHY", "ROOT pelvis", "{", "\tOFFSET 0.000000 0.000000 0.000000",
                         "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"]
    assert sum(1 for ln in lines if ln.strip() == "End Site") == 5
    doc = read_bvh(export(tmp_path / "x.bvh", composed_starter))
    assert set(doc.end_sites) == {CANONICAL_INDEX[n] for n in ("head", "l_hand", "r_hand", "l_foot", "r_foot")}
    # The skeleton is the composition's (first block's clip offsets), Y up.
    np.testing.assert_allclose(doc.skeleton.offsets[1:], composed_starter.motion.skeleton.offsets[1:], atol=5e-7)
    assert doc.skeleton.offsets[CANONICAL_INDEX["head"], 1] > 0.1
    cm = read_bvh(export(tmp_path / "x_cm.bvh", composed_starter, units="cm"))
    np.testing.assert_allclose(cm.skeleton.offsets, doc.skeleton.offsets * 100, atol=1e-4)
    np.testing.assert_allclose(cm.end_sites[CANONICAL_INDEX["head"]], doc.end_sites[CANONICAL_INDEX["head"]] * 100, atol=1e-4)


def test_rotation_orders(composed_real, tmp_path):
    doc = read_bvh(export(tmp_path / "xyz.bvh", composed_real, rotation_order="XYZ"))
    assert doc.skeleton.orders == ("XYZ",) * 18
    np.testing.assert_allclose(world_positions(doc.motion), composed_real.positions, atol=1e-5)
    per_joint = {"pelvis": "YXZ", "l_knee": "xzy"}
    path = export_bvh(tmp_path / "mixed.bvh", composed_real, rotation_order=per_joint)
    doc = read_bvh(path)
    assert doc.skeleton.orders[0] == "YXZ" and doc.skeleton.orders[CANONICAL_INDEX["l_knee"]] == "XZY"
    assert doc.skeleton.orders[CANONICAL_INDEX["r_knee"]] == "ZYX"
    assert doc.channels[0][3:] == ("Yrotation", "Xrotation", "Zrotation")
    np.testing.assert_allclose(world_positions(doc.motion), composed_real.positions, atol=1e-5)
    with pytest.raises(ExportError, match="rotation order must be one of"):
        bvh_text(composed_real, rotation_order="ABC")
    with pytest.raises(ExportError, match="'toe', which is not a canonical joint"):
        bvh_text(composed_real, rotation_order={"toe": "XYZ"})


def test_deterministic_bytes(composed_real, tmp_path, mocap):
    a = export(tmp_path / "a.bvh", composed_real)
    b = export(tmp_path / "b.bvh", composed_real)
    assert a.read_bytes() == b.read_bytes()
    # Composing again from the same timeline gives the same bytes too.
    from sketchanim.storage.loader import load_clip

    clips = {s.path: load_clip(s.path).motion for s in composed_real.sources}
    again = compose(composed_real.timeline, clips)
    assert bvh_text(again) == a.read_text()


def test_dispatch_by_suffix(composed_starter, tmp_path):
    with pytest.raises(ExportError, match=r"x\.fbx: cannot export to \.fbx"):
        export(tmp_path / "x.fbx", composed_starter)
    with pytest.raises(ExportError, match="units must be one of"):
        export(tmp_path / "x.bvh", composed_starter, units="inch")
    with pytest.raises(ExportError, match="glTF files are in metres"):
        export(tmp_path / "x.glb", composed_starter, units="cm")
    gltf = pytest.importorskip("sketchanim.storage.gltf")
    p = export(tmp_path / "x.glb", composed_starter)
    doc, _ = gltf.read_glb(p)
    assert [n["name"] for n in doc["nodes"] if n.get("name") in CANONICAL_NAMES] == list(CANONICAL_NAMES)
