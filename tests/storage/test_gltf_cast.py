"""glTF of several characters (:mod:`sketchanim.storage.gltf_cast`) and :func:`export_cast`.

The cast: two CMU walks composed separately (``02/02_01.amc`` as A from 0 s; ``16/16_15.amc``
as B from 0.5 s, placed 1.2 m in front of A facing it, as ``tests/_two_people.py`` describes),
and a third character C (B's take with its own bone lengths, so per-joint translation tracks,
from 1.25 s at another place). The file is read back with :func:`read_glb` /
:func:`accessor_array` and the node hierarchy evaluated here at a scene time (each channel
sampled linearly at that time, scipy's scalar-last quaternions as glTF stores them), independently
of the writer: every character's joints must be its own ``composed.positions`` at its frames.
"""

from __future__ import annotations

from dataclasses import replace

import _blender
import numpy as np
import pytest
from _blender import glb_armatures
from _gltf_checks import khronos_validate
from scipy.spatial.transform import Rotation, Slerp

from sketchanim.core.cast import CastMember, ComposedCast, relative_pose, root_pose
from sketchanim.core.compose import compose
from sketchanim.core.composed import BlockPlacement
from sketchanim.core.skeleton import CANONICAL_NAMES, CANONICAL_PARENTS
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.export import ExportError, export, export_cast
from sketchanim.storage.gltf import accessor_array, read_glb
from sketchanim.storage.gltf_cast import GltfError, cast_glb_bytes, colour_rgb, side_colours, write_cast_glb
from sketchanim.storage.loader import load_clip

FILES = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/16/16_15.amc")
TOL_M = 1e-5
blender = _blender.blender  # the fixture


def _member(name, colour, clip, first, last, start, placement=None, bone_lengths=None) -> CastMember:
    block = Block(first, last, start, clip.fps, source=clip.source, n_source_frames=clip.n_frames)
    c = compose(Timeline((block,)), {clip.source: clip.motion}, placements=[placement] if placement else (),
                bone_lengths=bone_lengths)
    return CastMember(name, colour, c, start)


@pytest.fixture(scope="module")
def cast(mocap) -> ComposedCast:
    """A (02_01, 0 s) and B (16_15 from 0.5 s, 1.2 m in front of A, facing it)."""
    a_clip, b_clip = (load_clip(mocap / f) for f in FILES)
    a = _member("A", "#d62728", a_clip, 0, 342, 0.0)
    anchor = root_pose(ComposedCast((a,)), "A", 0.5)
    (x, z), facing = relative_pose(anchor, 1.2, 0.0, "toward")
    b = _member("B", "#1f77b4", b_clip, 0, 470, 0.5, BlockPlacement(0, (x, z), facing))
    return ComposedCast((a, b))


@pytest.fixture(scope="module")
def cast3(mocap, cast) -> ComposedCast:
    """``cast`` and C: 16_15 with own bone lengths, from 1.25 s, 3 m to A's left facing away."""
    b_clip = load_clip(mocap / FILES[1])
    c = _member("C", "#2ca02c", b_clip, 100, 300, 1.25, BlockPlacement(0, (-3.0, 2.0), -90.0), bone_lengths="own")
    assert c.composed.motion.translations is not None
    return ComposedCast(cast.members + (c,))


# ----------------------------------------------------------------------------- reading back


def _local(node: dict) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(node.get("rotation", [0.0, 0.0, 0.0, 1.0])).as_matrix() * np.asarray(
        node.get("scale", [1.0, 1.0, 1.0]))
    m[:3, 3] = node.get("translation", [0.0, 0.0, 0.0])
    return m


def _sample(t: np.ndarray, v: np.ndarray, path: str, at: float, step: bool = False) -> list[float]:
    """A LINEAR (or STEP) sampler at time ``at`` (held before the first key and after the last)."""
    if step:
        return v[max(int(np.searchsorted(t, at, side="right")) - 1, 0)].tolist()
    if at <= t[0]:
        return v[0].tolist()
    if at >= t[-1]:
        return v[-1].tolist()
    k = int(np.searchsorted(t, at, side="right")) - 1
    w = (at - t[k]) / (t[k + 1] - t[k])
    if path == "rotation":
        return Slerp([0.0, 1.0], Rotation.from_quat(v[k:k + 2]))([w]).as_quat()[0].tolist()
    return (v[k] * (1 - w) + v[k + 1] * w).tolist()


def _world_at(doc: dict, bin_chunk: bytes, at: float) -> np.ndarray:
    """World matrices ``[N, 4, 4]`` of every node at file time ``at`` (seconds)."""
    nodes = [dict(n) for n in doc["nodes"]]
    anim = doc["animations"][0]
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        # STEP: only the root nodes' scale (a character absent outside its span)
        assert s["interpolation"] == ("STEP" if ch["target"]["path"] == "scale" else "LINEAR")
        t = accessor_array(doc, bin_chunk, s["input"])[:, 0].astype(np.float64)
        v = accessor_array(doc, bin_chunk, s["output"]).astype(np.float64)
        nodes[ch["target"]["node"]][ch["target"]["path"]] = _sample(t, v, ch["target"]["path"], at,
                                                                     s["interpolation"] == "STEP")
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    world: dict[int, np.ndarray] = {}

    def get(i):
        if i not in world:
            world[i] = _local(nodes[i]) if i not in parent else get(parent[i]) @ _local(nodes[i])
        return world[i]

    return np.stack([get(i) for i in range(len(nodes))])


def _joints_of(doc: dict) -> dict[str, list[int]]:
    return {s["name"]: s["joints"] for s in doc["skins"]}


# ----------------------------------------------------------------------------- tests


def test_khronos_validator_reports_no_errors(tmp_path, cast, cast3):
    paths = [write_cast_glb(tmp_path / "two.glb", cast, extras={"scene": "two people"}),
             write_cast_glb(tmp_path / "three.glb", cast3)]
    for p, rep in zip(paths, khronos_validate(paths)):
        issues = rep["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (p.name, issues["messages"])
        assert rep["mimeType"] == "model/gltf-binary"
        assert rep["info"]["hasSkins"] and rep["info"]["animationCount"] == 1


def test_every_character_has_its_own_skeleton_skin_and_mesh(cast):
    doc, bin_chunk = read_glb(cast_glb_bytes(cast, name="duet"))
    nodes = doc["nodes"]
    scene = doc["scenes"][0]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    roots = [i for i in scene["nodes"] if "mesh" not in nodes[i]]
    assert [nodes[i]["name"] for i in roots] == ["A", "B"]
    assert [s["name"] for s in doc["skins"]] == ["A", "B"]
    for root, skin, m in zip(roots, doc["skins"], cast.members):
        assert root not in parent and not {"translation", "rotation", "scale", "matrix"} & set(nodes[root])
        joints = skin["joints"]
        assert [nodes[j]["name"] for j in joints] == list(CANONICAL_NAMES)
        assert nodes[root]["children"] == [joints[0]] and skin["skeleton"] == joints[0]
        for k, j in enumerate(joints):
            want = CANONICAL_PARENTS[k]
            assert parent[j] == (root if want < 0 else joints[want])
        assert nodes[root]["extras"] == {"character": m.name, "colour": m.colour, "start_s": m.start_s}
    # one skinned mesh per character at the scene root, no transform, its own skin
    mesh_nodes = [i for i in scene["nodes"] if "mesh" in nodes[i]]
    assert [nodes[i]["name"] for i in mesh_nodes] == ["A:stick_figure", "B:stick_figure"]
    assert [nodes[i]["skin"] for i in mesh_nodes] == [0, 1] and [nodes[i]["mesh"] for i in mesh_nodes] == [0, 1]
    assert not any(i in parent for i in mesh_nodes)
    # the skins' inverse bind matrices undo each rest pose (the root nodes are identity)
    for skin, m in zip(doc["skins"], cast.members):
        ibm = accessor_array(doc, bin_chunk, skin["inverseBindMatrices"]).astype(np.float64)
        np.testing.assert_allclose(ibm[:, :3, 3], -m.composed.motion.skeleton.rest_positions(), atol=1e-6)
    # one animation, named, on the scene clock
    assert [a["name"] for a in doc["animations"]] == ["duet"]
    ex = doc["scenes"][0]["extras"]
    assert ex["fps"] == 120.0 and ex["start_s"] == 0.0 and ex["frames"] == cast.n_frames == 60 + 471
    assert ex["characters"] == [
        {"name": "A", "colour": "#d62728", "start_s": 0.0, "offset_s": 0.0, "fps": 120.0, "frames": 343,
         "span_s": [0.0, 342 / 120]},
        {"name": "B", "colour": "#1f77b4", "start_s": 0.5, "offset_s": 0.5, "fps": 120.0, "frames": 471,
         "span_s": [0.5, 0.5 + 470 / 120]}]


def test_key_times_are_on_the_scene_clock(cast3):
    doc, bin_chunk = read_glb(cast_glb_bytes(cast3))
    anim = doc["animations"][0]
    joints = _joints_of(doc)
    inputs = {}
    for ch in anim["channels"]:
        if ch["target"]["path"] == "scale":  # a root node's presence keys (test_absent_outside_its_span)
            continue
        owner = next(n for n, js in joints.items() if ch["target"]["node"] in js)
        inputs.setdefault(owner, set()).add(anim["samplers"][ch["sampler"]]["input"])
    assert sorted(inputs) == ["A", "B", "C"] and all(len(v) == 1 for v in inputs.values())
    for m in cast3.members:
        t = accessor_array(doc, bin_chunk, inputs[m.name].pop())[:, 0].astype(np.float64)
        np.testing.assert_allclose(t, m.start_s + np.arange(m.composed.n_frames) / m.fps, atol=1e-6)
    paths = [c["target"]["path"] for c in anim["channels"]]
    # 18 rotations each; one root translation for A and B; C (own bones) a translation per joint
    assert paths.count("rotation") == 54 and paths.count("translation") == 1 + 1 + 18
    assert paths.count("scale") == 3  # A ends before the others, B and C start after A


@pytest.mark.parametrize("which", ["cast", "cast3"])
def test_joints_read_back_equal_each_characters_composed_positions(request, which):
    c = request.getfixturevalue(which)
    doc, bin_chunk = read_glb(cast_glb_bytes(c))
    joints = _joints_of(doc)
    worst = 0.0
    for m in c.members:
        n = m.composed.n_frames
        for i in sorted({0, 1, n // 3, n // 2, n - 2, n - 1}):
            got = _world_at(doc, bin_chunk, m.start_s - c.start_s + i / m.fps)[joints[m.name]][:, :3, 3]
            err = float(np.max(np.linalg.norm(got - m.composed.positions[i], axis=1)))
            worst = max(worst, err)
            assert err < TOL_M, (m.name, i, err)
        # before its first key the character is absent: collapsed to the origin
        if m.start_s > c.start_s:
            got = _world_at(doc, bin_chunk, 0.0)[joints[m.name]][:, :3, 3]
            assert np.max(np.linalg.norm(got, axis=1)) < TOL_M
    # not vacuous: at one scene time the characters stand apart, and B is where it was placed
    t = 0.5
    at = _world_at(doc, bin_chunk, t)
    pa, pb = at[joints["A"][0], :3, 3], at[joints["B"][0], :3, 3]
    np.testing.assert_allclose(pa, c.positions_at("A", [t])[0, 0], atol=TOL_M)
    np.testing.assert_allclose(pb, c.positions_at("B", [t])[0, 0], atol=TOL_M)
    assert 1.1 < np.linalg.norm((pb - pa)[[0, 2]]) < 1.3
    print(f"{which}: worst joint error {worst * 1e6:.2f} um")


def test_colours_are_the_characters_with_left_and_right_apart(cast):
    doc, bin_chunk = read_glb(cast_glb_bytes(cast))
    for mesh, m in zip(doc["meshes"], cast.members):
        col = accessor_array(doc, bin_chunk, mesh["primitives"][0]["attributes"]["COLOR_0"]).astype(np.float64)
        pal = side_colours(m.colour)
        assert {tuple(np.round(r, 6)) for r in col} == {tuple(np.round(pal[k], 6)) for k in "lrc"}
        np.testing.assert_allclose(pal["c"], colour_rgb(m.colour))
        assert sum(pal["l"]) > sum(pal["c"]) > sum(pal["r"]) + 0.1
    # sRGB to linear: #1f77b4 -> about (0.0137, 0.184, 0.456)
    np.testing.assert_allclose(colour_rgb("#1f77b4"), (0.01370, 0.18447, 0.45641), atol=1e-4)


def test_bytes_are_deterministic_and_one_character_is_todays_file(tmp_path, cast):
    assert cast_glb_bytes(cast) == cast_glb_bytes(ComposedCast(tuple(cast.members)))
    two = export_cast(tmp_path / "two.glb", cast)
    assert two.read_bytes() == cast_glb_bytes(cast)
    b = cast.member("B")
    # a character's BVH (and a one-character glb) is what export() writes for its composition alone
    for suffix in (".bvh", ".glb"):
        mine = export_cast(tmp_path / f"b{suffix}", cast, character="B")
        alone = export(tmp_path / f"alone{suffix}", b.composed)
        assert mine.read_bytes() == alone.read_bytes()
    one = export_cast(tmp_path / "one.bvh", ComposedCast((cast.member("A"),)), units="cm", rotation_order="XYZ")
    assert one.read_bytes() == export(tmp_path / "a.bvh", cast.member("A").composed, units="cm",
                                      rotation_order="XYZ").read_bytes()
    lines = [ln for ln in (tmp_path / "b.bvh").read_text().splitlines() if ln.startswith("Frames:")]
    assert lines == [f"Frames: {b.composed.n_frames}"]


def test_refusals_name_the_file_and_the_characters(tmp_path, cast):
    out = tmp_path / "x.bvh"
    with pytest.raises(ExportError, match=r"x\.bvh: a BVH holds one character .* 2 \(A, B\)") as e:
        export_cast(out, cast)
    assert "\n" not in str(e.value)
    with pytest.raises(ExportError, match=r"x\.bvh: no character named 'Z' \(the scene has 'A', 'B'\)"):
        export_cast(out, cast, character="Z")
    with pytest.raises(ExportError, match=r"y\.glb: no character named 'a'"):
        export_cast(tmp_path / "y.glb", cast, character="a")
    with pytest.raises(ExportError, match=r"y\.glb: glTF files are in metres"):
        export_cast(tmp_path / "y.glb", cast, units="cm")
    with pytest.raises(ExportError, match=r"y\.fbx: cannot export to \.fbx"):
        export_cast(tmp_path / "y.fbx", cast)
    refused = ComposedCast((cast.members[0], replace(cast.members[1], composed=replace(
        cast.members[1].composed, refusal="retrieved-only: block 0 needs synthesis"))))
    with pytest.raises(ExportError, match=r"y\.glb: character B not exported: retrieved-only"):
        export_cast(tmp_path / "y.glb", refused)
    bad = ComposedCast((cast.members[0], replace(cast.members[1], colour="blue")))
    with pytest.raises(ExportError, match=r"y\.glb: a character colour must be '#rrggbb', got 'blue'"):
        export_cast(tmp_path / "y.glb", bad)
    nan = np.array(cast.members[1].composed.motion.root_positions)
    nan[7, 1] = np.nan
    broken = replace(cast.members[1].composed, motion=replace(cast.members[1].composed.motion, root_positions=nan))
    with pytest.raises(GltfError, match=r"character B: the motion holds non-finite values in root_positions"):
        cast_glb_bytes(ComposedCast((cast.members[0], replace(cast.members[1], composed=broken))))
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- absent outside its span


@pytest.fixture(scope="module")
def behind(mocap) -> ComposedCast:
    """The red team's frozen.py scene: A (02_01 from 0 s); B (16_15 from 1.5 s) placed 0.5 m
    behind A, facing the same way. A walks through the spot where B will stand well before B
    enters the scene, so a B frozen in its first pose before 1.5 s shows a contact that never was."""
    a_clip, b_clip = (load_clip(mocap / f) for f in FILES)
    a = _member("A", "#d62728", a_clip, 0, 342, 0.0)
    (x, z), facing = relative_pose(root_pose(ComposedCast((a,)), "A", 1.5), 0.5, 180.0, "same")
    b = _member("B", "#1f77b4", b_clip, 0, 470, 1.5, BlockPlacement(0, (x, z), facing))
    return ComposedCast((a, b))


def _present(world: np.ndarray, root: int) -> bool:
    s = np.linalg.norm(world[root, :3, :3], axis=0)
    assert np.allclose(s, 1.0, atol=1e-6) or np.allclose(s, 0.0, atol=1e-12), s
    return bool(s[0] > 0.5)


def test_a_character_is_absent_outside_its_span(behind, cast3):
    """Before its first frame and after its last a character's root scale is 0 (STEP): its joints
    (and the skinned stick figure they carry) collapse to the origin; on every scene frame of its
    span it stands where its composition says. Red team: blender/frozen.py."""
    for c in (behind, cast3):
        doc, bin_chunk = read_glb(cast_glb_bytes(c))
        joints = _joints_of(doc)
        roots = {n["name"]: i for i, n in enumerate(doc["nodes"]) if "extras" in n}
        scale_ch = {ch["target"]["node"]: doc["animations"][0]["samplers"][ch["sampler"]]
                    for ch in doc["animations"][0]["channels"] if ch["target"]["path"] == "scale"}
        assert set(scale_ch) <= set(roots.values())
        for s in scale_ch.values():
            assert s["interpolation"] == "STEP"
        for m in c.members:
            n = m.composed.n_frames
            first = round((m.start_s - c.start_s) * c.fps)
            last = first + round((n - 1) * c.fps / m.fps)
            frames = {0, first - 1, first, first + 1, (first + last) // 2, last - 1, last, last + 1, c.n_frames - 1}
            for k in sorted(f for f in frames if 0 <= f < c.n_frames):
                at = k / c.fps
                world = _world_at(doc, bin_chunk, at)
                got = world[joints[m.name]][:, :3, 3]
                want = c.positions_at(m.name, [c.start_s + at])[0]
                if np.isnan(want).any():
                    assert not _present(world, roots[m.name]), (m.name, k)
                    assert np.max(np.abs(world[joints[m.name]][:, :3, :])) < 1e-12, (m.name, k)
                else:
                    assert _present(world, roots[m.name]), (m.name, k)
                    assert np.max(np.linalg.norm(got - want, axis=1)) < TOL_M, (m.name, k)
    doc, _ = read_glb(cast_glb_bytes(behind))
    assert doc["scenes"][0]["extras"]["characters"][1]["span_s"] == [1.5, 1.5 + 470 / 120]


def _nearest(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)))


def test_the_glb_shows_no_contact_the_report_does_not(behind):
    """Nearest joints of A and B read from the file at every scene frame where both are shown,
    against :func:`measure`: the same distances, and no frame where the file shows them under
    the threshold while the measurement has B out of the scene."""
    from sketchanim.core.cast import MeasurementSpec, measure

    it = measure(behind, MeasurementSpec("A", "any", "B", "any", 0.1))
    doc, bin_chunk = read_glb(cast_glb_bytes(behind))
    joints = _joints_of(doc)
    roots = {n["name"]: i for i, n in enumerate(doc["nodes"]) if "extras" in n}
    shown_close = []
    for k in range(0, behind.n_frames, 3):
        world = _world_at(doc, bin_chunk, k / behind.fps)
        if not (_present(world, roots["A"]) and _present(world, roots["B"])):
            assert np.isnan(it.distance[k]), k
            continue
        d = _nearest(world[joints["A"]][:, :3, 3], world[joints["B"]][:, :3, 3])
        assert d == pytest.approx(it.distance[k], abs=1e-4), k
        if d < 0.1:
            shown_close.append(k)
    in_contact = {k for c in it.contacts for k in range(c.first_frame, c.last_frame + 1)}
    assert set(shown_close) <= in_contact
    # not vacuous: B's first pose stands where A walks before B enters
    b0 = behind.member("B").composed.positions[0]
    a = behind.member("A").composed.positions[:180]
    assert min(_nearest(p, b0) for p in a) < 0.1


def test_blender_shows_no_false_contact(tmp_path, blender, behind):
    """Blender's own importer (tests/blender_glb_armatures.py): before B enters its armature is
    collapsed to one point, and where both are shown their nearest joints are the measurement's."""
    from sketchanim.core.cast import MeasurementSpec, measure

    glb = write_cast_glb(tmp_path / "behind.glb", behind)
    frames = list(range(0, 360, 6)) + [179, 180, 181, 342, 343, 350]
    doc = glb_armatures(blender, glb, tmp_path / "blender.json", behind.fps, frames)
    assert sorted(doc["armatures"]) == ["A", "B"]
    it = measure(behind, MeasurementSpec("A", "any", "B", "any", 0.1))
    for f in frames:
        pts = {n: np.array(list(doc["frames"][str(f)][n].values())) for n in ("A", "B")}
        shown = {n: float(np.ptp(p, axis=0).max()) > 1e-4 for n, p in pts.items()}
        assert shown["B"] == (f >= 180), f  # B's first frame is scene frame 180 (1.5 s)
        assert shown["A"] == (f <= 342), f  # A's last is scene frame 342
        if shown["A"] and shown["B"]:
            assert _nearest(pts["A"], pts["B"]) == pytest.approx(it.distance[f], abs=1e-3), f
