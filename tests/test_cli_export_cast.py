"""``sketchanim export`` of a two-character scene (``tests/_two_people.py``: two CMU walks, B
placed 1.2 m in front of A facing it, from 0.5 s): the ``.glb`` of both, the ``.bvh`` of one,
a one-character ``characters`` file exporting as today's, and clean refusals."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _gltf_checks import khronos_validate
from _two_people import B_START_S, DISTANCE_M, build_two_people, two_people_document

from sketchanim.cli import main
from sketchanim.core.skeleton import CANONICAL_NAMES, world_positions
from sketchanim.storage.bvh import read_bvh
from sketchanim.storage.db import Database
from sketchanim.storage.gltf import accessor_array, read_glb

REPO = Path(__file__).resolve().parents[1]
cast_files = pytest.importorskip("sketchanim.storage.cast", reason="storage/cast.py (compose_cast_file) is missing")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """``(db path, sequence path, ComposedCast)`` of the two-people scene."""
    db, seq = build_two_people(tmp_path_factory.mktemp("two_people"))
    with Database.open(db, read_only=True) as opened:
        cast, _ = cast_files.compose_cast_file(seq, opened, foot_lock=True, bone_lengths="common")
    assert cast.names == ("A", "B")
    return db, seq, cast


def _export(*argv, capsys):
    code = main(["export", *map(str, argv)])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _sample(doc, bin_chunk, sampler, frame):
    s = doc["animations"][0]["samplers"][sampler]
    return (accessor_array(doc, bin_chunk, s["input"])[frame, 0],
            accessor_array(doc, bin_chunk, s["output"])[frame].astype(np.float64))


def _glb_joint_positions(doc, bin_chunk, skin, frame):
    """World positions [18, 3] of one skin's joints at its key ``frame`` (quaternion FK here)."""
    from scipy.spatial.transform import Rotation

    nodes = [dict(n) for n in doc["nodes"]]
    anim = doc["animations"][0]
    for ch in anim["channels"]:
        if ch["target"]["node"] in skin["joints"]:
            _, v = _sample(doc, bin_chunk, ch["sampler"], frame)
            nodes[ch["target"]["node"]][ch["target"]["path"]] = v.tolist()
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}

    def world(i):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(nodes[i].get("rotation", [0, 0, 0, 1])).as_matrix()
        m[:3, 3] = nodes[i].get("translation", [0, 0, 0])
        return m if i not in parent else world(parent[i]) @ m

    return np.array([world(j)[:3, 3] for j in skin["joints"]])


def test_glb_holds_both_characters_on_the_scene_clock(scene, tmp_path, capsys):
    db, seq, cast = scene
    out = tmp_path / "two.glb"
    code, stdout, err = _export(seq, "--db", db, "--out", out, capsys=capsys)
    assert code == 0, err
    lines = stdout.splitlines()
    assert lines == [
        f"{out}: A: 343 frames at 120 fps from 1 blocks (343 retrieved), from 0.000 s",
        f"{out}: A: {cast.member('A').composed.bone_lengths_line()}",
        f"{out}: B: 471 frames at 120 fps from 1 blocks (471 retrieved), from 0.500 s",
        f"{out}: B: {cast.member('B').composed.bone_lengths_line()}",
        f"{out}: glTF of 2 characters (A, B): {cast.n_frames} scene frames at 120 fps from 0.000 s",
    ]
    # the same file as export_cast of the cast compose_cast_file gives, twice the same bytes
    again = tmp_path / "again.glb"
    assert _export(seq, "--db", db, "--out", again, capsys=capsys)[0] == 0
    assert again.read_bytes() == out.read_bytes()

    doc, bin_chunk = read_glb(out)
    skins = {s["name"]: s for s in doc["skins"]}
    assert sorted(skins) == ["A", "B"]
    for name, skin in skins.items():
        m = cast.member(name)
        assert [doc["nodes"][j]["name"] for j in skin["joints"]] == list(CANONICAL_NAMES)
        rot = next(c for c in doc["animations"][0]["channels"] if c["target"] == {"node": skin["joints"][3], "path": "rotation"})
        for i in (0, m.composed.n_frames // 2, m.composed.n_frames - 1):
            t, _ = _sample(doc, bin_chunk, rot["sampler"], i)
            assert t == pytest.approx(m.start_s - cast.start_s + i / m.fps, abs=1e-6)
            got = _glb_joint_positions(doc, bin_chunk, skin, i)
            np.testing.assert_allclose(got, m.composed.positions[i], atol=1e-5)
    # B stands where the sequence put it: 1.2 m in front of A when it enters
    a0 = cast.positions_at("A", [B_START_S])[0, 0]
    b0 = _glb_joint_positions(doc, bin_chunk, skins["B"], 0)[0]
    assert np.linalg.norm((b0 - a0)[[0, 2]]) == pytest.approx(DISTANCE_M, abs=1e-3)

    (report,) = khronos_validate([out])
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["info"]["animationCount"] == 1 and report["info"]["hasSkins"]


def test_bvh_of_one_character_is_its_composition(scene, tmp_path, capsys):
    db, seq, cast = scene
    from sketchanim.storage.export import export

    out = tmp_path / "b.bvh"
    code, stdout, err = _export(seq, "--db", db, "--out", out, "--character", "B", "--units", "cm", capsys=capsys)
    assert code == 0, err
    b = cast.member("B").composed
    assert stdout.splitlines() == [
        f"{out}: B: 471 frames at 120 fps from 1 blocks (471 retrieved), from 0.500 s",
        f"{out}: B: {b.bone_lengths_line()}",
        f"{out}: BVH of character B (of A, B)",
    ]
    # byte-identical to exporting B's composition alone; its frames are B's provenance
    assert out.read_bytes() == export(tmp_path / "alone.bvh", b, units="cm").read_bytes()
    doc = read_bvh(out)
    per_frame = b.per_frame()
    assert doc.n_frames == len(per_frame) == b.n_frames == 471
    assert [p["i"] for p in per_frame] == list(range(471))
    np.testing.assert_allclose(world_positions(doc.motion) / 100.0, b.positions, atol=1e-5)
    # and not A's: A has other frames and another place
    a = tmp_path / "a.bvh"
    assert _export(seq, "--db", db, "--out", a, "--character", "A", capsys=capsys)[0] == 0
    assert read_bvh(a).n_frames == cast.member("A").composed.n_frames == 343


def test_a_project_of_two_characters_exports_as_its_sequence(scene, tmp_path, capsys):
    from sketchanim.storage.project import DatabaseRef, Project, load_project, save_project

    db, seq, _ = scene
    doc = two_people_document(db, interactions=None)
    a = Project(blocks=tuple(doc["characters"][0]["blocks"]))
    b = Project(blocks=tuple(doc["characters"][1]["blocks"]),
                settings={"scene": {"placements": doc["characters"][1]["placements"]}})
    proj = cast_files.with_characters(Project(database=DatabaseRef.of(db)), [
        cast_files.Character("A", "#d62728", a), cast_files.Character("B", "#1f77b4", b)])
    pp = save_project(tmp_path / "two.sketchanim", proj)
    assert cast_files.is_several(load_project(pp))
    (tmp_path / "p").mkdir()
    (tmp_path / "s").mkdir()
    for name, extra in (("x.glb", ()), ("x.bvh", ("--character", "B"))):
        code, p_out, err = _export(pp, "--out", tmp_path / "p" / name, *extra, capsys=capsys)  # no --db: the project's
        assert code == 0, err
        code, s_out, err = _export(seq, "--db", db, "--out", tmp_path / "s" / name, *extra, capsys=capsys)
        assert code == 0, err
        assert (tmp_path / "p" / name).read_bytes() == (tmp_path / "s" / name).read_bytes()
        assert p_out.replace(str(tmp_path / "p"), "") == s_out.replace(str(tmp_path / "s"), "")
    code, _, err = _export(pp, "--out", tmp_path / "p" / "y.bvh", capsys=capsys)
    assert code == 1 and "a BVH holds one character" in err and "2 ('A', 'B')" in err


def test_one_character_in_the_characters_form_exports_as_today(scene, tmp_path, capsys):
    db, _, _ = scene
    doc = two_people_document(db, interactions=None)
    one = dict(doc, characters=[dict(doc["characters"][0], colour="#d62728")])
    single = {"format": doc["format"], "blocks": doc["characters"][0]["blocks"], "retrieved_only": False}
    (tmp_path / "one.json").write_text(json.dumps(one))
    (tmp_path / "single.json").write_text(json.dumps(single))
    for suffix in (".bvh", ".glb"):
        out = tmp_path / f"x{suffix}"
        results = []
        for src, extra in (("single.json", ()), ("single.json", ("--character", "A")),
                           ("one.json", ()), ("one.json", ("--character", "A"))):
            code, stdout, err = _export(tmp_path / src, "--db", db, "--out", out, *extra, capsys=capsys)
            assert code == 0, err
            results.append((out.read_bytes(), stdout))
        assert all(r == results[0] for r in results)
        assert results[0][1].splitlines()[0] == f"{out}: 343 frames at 120 fps from 1 blocks (343 retrieved)"


def _refused(capsys, *argv) -> str:
    code, stdout, err = _export(*argv, capsys=capsys)
    assert code == 1 and stdout == ""
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err.strip()


def test_hostile_choices_are_one_line_errors(scene, tmp_path, capsys):
    db, seq, _ = scene
    out = tmp_path / "x.bvh"
    err = _refused(capsys, seq, "--db", db, "--out", out)
    assert err == (f"sketchanim export: {out}: a BVH holds one character and {seq} has 2 ('A', 'B'): "
                   "choose one with --character NAME")
    err = _refused(capsys, seq, "--db", db, "--out", out, "--character", "C")
    assert err == f"sketchanim export: {seq}: no character named 'C' (the scene has 'A', 'B')"
    err = _refused(capsys, seq, "--db", db, "--out", tmp_path / "x.glb", "--character", "b")
    assert "no character named 'b' (the scene has 'A', 'B')" in err
    # a single-character file holds only A
    single = tmp_path / "single.json"
    doc = two_people_document(db, interactions=None)
    single.write_text(json.dumps({"format": doc["format"], "blocks": doc["characters"][0]["blocks"]}))
    err = _refused(capsys, single, "--db", db, "--out", out, "--character", "B")
    assert err == f"sketchanim export: {single}: no character named 'B' (the file holds one character, 'A')"
    assert not list(tmp_path.glob("x.*"))


@pytest.mark.parametrize("where", ["relative_to", "interactions"])
def test_a_sequence_naming_a_missing_character_is_refused(scene, tmp_path, where):
    db, _, _ = scene
    doc = two_people_document(db)
    if where == "relative_to":
        doc["characters"][1]["placements"][0]["relative_to"]["character"] = "Carol"
    else:
        doc["interactions"][1]["b"] = "Carol"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    out = tmp_path / "x.glb"
    proc = subprocess.run([sys.executable, "-m", "sketchanim", "export", str(bad), "--db", str(db), "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 1 and proc.stdout == ""
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith(f"sketchanim export: {bad}: ") and "Carol" in proc.stderr
    path = "$.characters[1].placements[0]" if where == "relative_to" else "$.interactions[1]"
    assert path in proc.stderr, proc.stderr
    assert not out.exists()
