"""glTF binary export: Khronos validator, deterministic bytes, and the file read back with numpy.

The read-back evaluates the glTF node hierarchy itself (TRS -> matrices with scipy's
scalar-last quaternions, as glTF stores them), independently of the writer's quaternion code,
and compares joint world positions with the motion's forward kinematics.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from _gltf_checks import khronos_validate
from scipy.spatial.transform import Rotation

from sketchanim.core import quat
from sketchanim.core.skeleton import CANONICAL_NAMES, CANONICAL_PARENTS, Motion, Skeleton, world_positions
from sketchanim.storage.gltf import GltfError, accessor_array, glb_bytes, read_glb, write_glb
from sketchanim.storage.loader import load_clip
from sketchanim.storage.starter import starter_clip

MOCAP_FILES = ("cmu-bvh-variants/animated-drawings/jumping_jacks.bvh", "cmu-asfamc/02/02_01.amc")


@pytest.fixture(scope="module")
def walk() -> Motion:
    return starter_clip("walk").motion


@pytest.fixture(scope="module")
def real_motions(mocap) -> dict[str, Motion]:
    return {p: load_clip(mocap / p).motion for p in MOCAP_FILES}


def _turned(motion: Motion, yaw_deg: float, shift) -> Motion:
    """``motion`` turned about +Y and moved: a root far from the origin, facing elsewhere."""
    q = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(yaw_deg))
    rot = np.array(motion.rotations)
    rot[:, 0] = quat.mul(q, rot[:, 0])
    root = quat.rotate(q, motion.root_positions) + np.asarray(shift)
    return Motion(motion.skeleton, rot, root, motion.fps)


# ----------------------------------------------------------------------------- reading back


def _local_matrices(node: dict) -> np.ndarray:
    m = np.eye(4)
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T
    r = node.get("rotation", [0.0, 0.0, 0.0, 1.0])
    s = node.get("scale", [1.0, 1.0, 1.0])
    m[:3, :3] = Rotation.from_quat(r).as_matrix() * np.asarray(s)
    m[:3, 3] = node.get("translation", [0.0, 0.0, 0.0])
    return m


def _sampled(doc: dict, bin_chunk: bytes) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]:
    """(node, path) -> (key times [K], values [K, width]) of the first animation."""
    anim = doc["animations"][0]
    out = {}
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        assert s["interpolation"] == "LINEAR"
        t = accessor_array(doc, bin_chunk, s["input"])[:, 0].astype(np.float64)
        v = accessor_array(doc, bin_chunk, s["output"]).astype(np.float64)
        out[(ch["target"]["node"], ch["target"]["path"])] = (t, v)
    return out


def _world_at(doc: dict, bin_chunk: bytes, frame: int) -> np.ndarray:
    """World matrices ``[N, 4, 4]`` of every node with the animation's key ``frame`` applied."""
    nodes = [dict(n) for n in doc["nodes"]]
    for (node, path), (_, values) in _sampled(doc, bin_chunk).items():
        nodes[node][path] = values[frame].tolist()
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    world: dict[int, np.ndarray] = {}

    def get(i: int) -> np.ndarray:
        if i not in world:
            local = _local_matrices(nodes[i])
            world[i] = local if i not in parent else get(parent[i]) @ local
        return world[i]

    return np.stack([get(i) for i in range(len(nodes))])


def _joint_nodes(doc: dict) -> list[int]:
    return doc["skins"][0]["joints"]


# ----------------------------------------------------------------------------- the validator


def test_khronos_validator_reports_no_errors_or_warnings(tmp_path, walk, real_motions):
    paths = []
    motions = {"walk": walk, "walk_turned": _turned(walk, 135.0, [40.0, 0.0, -25.0]),
               "single_frame": walk.slice(10, 11)}
    motions.update({Path(p).stem: m for p, m in real_motions.items()})
    for name, m in motions.items():
        p = tmp_path / f"{name}.glb"
        write_glb(p, m, extras={"source": name})
        paths.append(p)
    reports = khronos_validate(paths)
    assert len(reports) == len(paths)
    for p, rep in zip(paths, reports):
        issues = rep["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (p.name, issues["messages"])
        assert rep["mimeType"] == "model/gltf-binary"
        assert rep["info"]["hasSkins"] and rep["info"]["animationCount"] == 1


# ----------------------------------------------------------------------------- content


def test_same_motion_gives_identical_bytes(tmp_path, walk):
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    write_glb(a, walk, extras={"k": [1, 2]})
    write_glb(b, starter_clip("walk").motion, extras={"k": [1, 2]})  # rebuilt from the keyframes
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() == glb_bytes(walk, extras={"k": [1, 2]})
    assert glb_bytes(walk) != glb_bytes(walk.slice(0, walk.n_frames - 1))


def test_glb_layout_and_canonical_hierarchy(walk):
    data = glb_bytes(walk, name="take", extras={"provenance": "x"})
    assert data[:4] == b"glTF" and int.from_bytes(data[8:12], "little") == len(data)
    assert len(data) % 4 == 0
    doc, bin_chunk = read_glb(data)
    assert doc["asset"]["version"] == "2.0" and doc["asset"]["extras"] == {"provenance": "x"}
    assert doc["scenes"][0]["extras"] == {"fps": 30.0, "frames": walk.n_frames}
    joints = _joint_nodes(doc)
    assert [doc["nodes"][j]["name"] for j in joints] == list(CANONICAL_NAMES)
    parent = {c: i for i, n in enumerate(doc["nodes"]) for c in n.get("children", [])}
    for k, j in enumerate(joints):
        want = CANONICAL_PARENTS[k]
        assert (parent.get(j) is None) if want < 0 else parent[j] == joints[want]
    # The skinned mesh sits at the scene root beside the joints, with no transform of its own.
    mesh_nodes = [i for i, n in enumerate(doc["nodes"]) if "mesh" in n]
    assert len(mesh_nodes) == 1 and mesh_nodes[0] in doc["scenes"][0]["nodes"]
    assert mesh_nodes[0] not in parent and doc["nodes"][mesh_nodes[0]]["skin"] == 0
    assert not {"translation", "rotation", "scale", "matrix"} & set(doc["nodes"][mesh_nodes[0]])
    # Inverse bind matrices undo the rest-pose world transform of each joint.
    rest_world = _world_at({**doc, "animations": [{"channels": [], "samplers": []}]}, bin_chunk, 0)
    ibm = accessor_array(doc, bin_chunk, doc["skins"][0]["inverseBindMatrices"]).astype(np.float64)
    np.testing.assert_allclose(rest_world[joints] @ ibm, np.tile(np.eye(4), (18, 1, 1)), atol=1e-6)
    np.testing.assert_allclose(rest_world[joints][:, :3, 3], walk.skeleton.rest_positions(), atol=1e-6)


def test_mesh_is_rigidly_skinned_and_faces_point_outwards(walk):
    doc, bin_chunk = read_glb(glb_bytes(walk))
    prim = doc["meshes"][0]["primitives"][0]
    attr = {k: accessor_array(doc, bin_chunk, v) for k, v in prim["attributes"].items()}
    idx = accessor_array(doc, bin_chunk, prim["indices"])[:, 0].reshape(-1, 3)
    w, j = attr["WEIGHTS_0"], attr["JOINTS_0"]
    np.testing.assert_array_equal(w, np.tile([1.0, 0.0, 0.0, 0.0], (len(w), 1)))
    assert set(np.unique(j[:, 0])) <= set(range(18)) and not j[:, 1:].any()
    # Counter-clockwise winding seen from outside: each triangle's geometric normal agrees with
    # the NORMAL attribute of its vertices.
    p = attr["POSITION"].astype(np.float64)
    geo = np.cross(p[idx[:, 1]] - p[idx[:, 0]], p[idx[:, 2]] - p[idx[:, 0]])
    geo /= np.linalg.norm(geo, axis=1, keepdims=True)
    np.testing.assert_allclose(geo, attr["NORMAL"][idx[:, 0]], atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(attr["NORMAL"], axis=1), 1.0, atol=1e-6)
    # Every box vertex follows the joint at the start of its bone: 17 bones and the head cube.
    assert len(p) == 24 * 18


def _check_fk(motion: Motion, frames, tol_m: float = 1e-3) -> float:
    doc, bin_chunk = read_glb(glb_bytes(motion))
    joints = _joint_nodes(doc)
    fk = world_positions(motion)
    worst = 0.0
    for f in frames:
        got = _world_at(doc, bin_chunk, f)[joints][:, :3, 3]
        err = float(np.max(np.linalg.norm(got - fk[f], axis=1)))
        worst = max(worst, err)
        assert err < tol_m, (f, err)
    return worst


def test_animated_joints_follow_forward_kinematics(walk, real_motions):
    for m in (walk, _turned(walk, -70.0, [12.0, 0.3, 30.0]), *real_motions.values()):
        frames = sorted({0, 1, m.n_frames // 3, m.n_frames // 2, m.n_frames - 1})
        worst = _check_fk(m, frames)
        assert worst < 1e-4  # float32 storage of metres-scale values: well under a millimetre


def test_key_times_quaternions_and_channels(real_motions):
    m = real_motions[MOCAP_FILES[1]]
    doc, bin_chunk = read_glb(glb_bytes(m))
    sampled = _sampled(doc, bin_chunk)
    joints = _joint_nodes(doc)
    assert set(sampled) == {(joints[0], "translation")} | {(j, "rotation") for j in joints}
    t, root = sampled[(joints[0], "translation")]
    np.testing.assert_allclose(t, np.arange(m.n_frames) / 120.0, atol=1e-6)
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(root, m.root_positions, atol=1e-5)
    for k, j in enumerate(joints):
        _, q = sampled[(j, "rotation")]
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
        # Same rotation as the motion's (w, x, y, z), up to sign, and no sign flips between keys
        # (LINEAR slerps between neighbours; a flip would spin the joint the long way round).
        want = np.concatenate([m.rotations[:, k, 1:], m.rotations[:, k, :1]], axis=1)
        np.testing.assert_allclose(np.abs(np.sum(q * want, axis=1)), 1.0, atol=1e-5)
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0)


def test_skinned_boxes_follow_their_bones(walk):
    motion = _turned(walk, 40.0, [3.0, 0.0, 1.0])
    doc, bin_chunk = read_glb(glb_bytes(motion))
    prim = doc["meshes"][0]["primitives"][0]
    pos = accessor_array(doc, bin_chunk, prim["attributes"]["POSITION"]).astype(np.float64)
    jnt = accessor_array(doc, bin_chunk, prim["attributes"]["JOINTS_0"])[:, 0]
    ibm = accessor_array(doc, bin_chunk, doc["skins"][0]["inverseBindMatrices"]).astype(np.float64)
    joints = _joint_nodes(doc)
    rest = motion.skeleton.rest_positions()
    fk = world_positions(motion)
    for f in (0, motion.n_frames // 2):
        world = _world_at(doc, bin_chunk, f)[joints]
        skin = world @ ibm  # glTF joint matrices
        hom = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
        skinned = np.einsum("vij,vj->vi", skin[jnt], hom)[:, :3]
        for box in range(len(pos) // 24):
            sl = slice(24 * box, 24 * box + 24)
            p = int(jnt[sl][0])
            # A box's bind-pose centre is its bone's midpoint (or, for the head cube, the head):
            # find which, then the skinned centre must be that point of the animated skeleton.
            kids = [c for c in range(18) if CANONICAL_PARENTS[c] == p]
            cands = {c: (rest[p] + rest[c]) / 2 for c in kids}
            cands[-1] = rest[p]
            bind_c = pos[sl].mean(axis=0)
            c = min(cands, key=lambda k: np.linalg.norm(cands[k] - bind_c))
            assert np.linalg.norm(cands[c] - bind_c) < 1e-5
            want = fk[f, p] if c < 0 else (fk[f, p] + fk[f, c]) / 2
            np.testing.assert_allclose(skinned[sl].mean(axis=0), want, atol=1e-4)


def test_per_joint_translations_get_channels(walk):
    m = walk.slice(0, 20)
    rng = np.random.default_rng(3)
    tr = np.broadcast_to(m.skeleton.offsets, (m.n_frames, 18, 3)) * (1 + 0.05 * rng.standard_normal((m.n_frames, 18, 1)))
    mt = Motion(m.skeleton, m.rotations, m.root_positions, m.fps, tr)
    doc, _ = read_glb(glb_bytes(mt))
    paths = [c["target"]["path"] for c in doc["animations"][0]["channels"]]
    assert paths.count("translation") == 18 and paths.count("rotation") == 18
    _check_fk(mt, range(mt.n_frames))


# ----------------------------------------------------------------------------- errors


def test_refuses_non_canonical_motion_naming_the_file(tmp_path, walk):
    names = ("root",) + CANONICAL_NAMES[1:]
    sk = Skeleton(names, CANONICAL_PARENTS, walk.skeleton.offsets)
    odd = Motion(sk, walk.rotations, walk.root_positions, walk.fps)
    out = tmp_path / "odd.glb"
    with pytest.raises(GltfError, match=r"odd\.glb: .*canonical 18-joint skeleton"):
        write_glb(out, odd)
    assert not out.exists() and not list(tmp_path.iterdir())
    bad = np.array(walk.root_positions)
    bad[3, 1] = np.nan
    with pytest.raises(GltfError, match="non-finite values in root_positions"):
        glb_bytes(Motion(walk.skeleton, walk.rotations, bad, walk.fps))
    with pytest.raises(GltfError, match="extras cannot be written as JSON"):
        glb_bytes(walk, extras={"x": object()})


def test_read_glb_errors_name_the_file(tmp_path, walk):
    p = tmp_path / "broken.glb"
    p.write_bytes(b"not a glb file at all, sorry")
    with pytest.raises(GltfError, match=r"broken\.glb: not a glTF binary"):
        read_glb(p)
    data = glb_bytes(walk)
    p.write_bytes(data[:-8])
    with pytest.raises(GltfError, match=r"broken\.glb: header says"):
        read_glb(p)
    with pytest.raises(GltfError, match=r"missing\.glb: cannot read"):
        read_glb(tmp_path / "missing.glb")


def test_write_failure_leaves_previous_file(tmp_path, walk, monkeypatch):
    out = tmp_path / "keep.glb"
    write_glb(out, walk)
    before = out.read_bytes()

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="No space"):
        write_glb(out, walk.slice(0, 5))
    assert out.read_bytes() == before
    assert [q.name for q in tmp_path.iterdir()] == ["keep.glb"]
