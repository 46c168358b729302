"""Composing several characters from files (storage/cast.py) with real CMU takes: one placed
relative to the other, the approach and the contact, checked with independent numpy; a file of
one character composes exactly as ``sketchanim export`` composes it; bad scenes are refused
with one line naming the file and the JSON path."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from _two_people import (B_START_S, DISTANCE_M, two_people_clip_ids, two_people_db, two_people_document,
                         two_people_project)
from make_legacy_project import build_database
from sketchanim.core.cast import ANY_JOINT, DEFAULT_CONTACT_M, MeasurementSpec, contact_runs
from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.storage.cast import (CastFileError, cast_entries, characters_of, compose_cast, compose_cast_file,
                                     interactions, with_characters)
from sketchanim.storage.db import Database
from sketchanim.storage.project import load_project, save_project
from sketchanim.storage.scene import apply_project_context
from sketchanim.storage.sequence import (SequenceError, bone_lengths_of, compose_sequence, load_timeline,
                                         read_sequence)

CM, DEG = 0.01, 1.0
LEGACY_PROJECT = Path(__file__).resolve().parents[1] / "data" / "legacy" / "one_character.sketchanim"


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = two_people_db(tmp_path_factory.mktemp("two") / "two.sqlite")
    with Database.open(path, read_only=True) as d:
        yield d


@pytest.fixture(scope="module")
def legacy_db(mocap, tmp_path_factory):
    path = tmp_path_factory.mktemp("legacy") / "lib.sqlite"
    build_database(mocap, path)
    with Database.open(path, read_only=True) as d:
        yield d


def write(tmp_path, doc, name="scene.json"):
    p = tmp_path / name
    p.write_text(json.dumps(doc, indent=1))
    return p


def heading(q) -> float:
    """Where the rotated +Z points, degrees (0 = +Z, 90 = +X): v' = v + 2w(u x v) + 2u x (u x v)."""
    w, u = float(q[0]), np.asarray(q[1:], dtype=float)
    v = np.array([0.0, 0.0, 1.0])
    t = 2.0 * np.cross(u, v)
    f = v + w * t + np.cross(u, t)
    return math.degrees(math.atan2(f[0], f[2]))


def wrap(d: float) -> float:
    return (d + 180.0) % 360.0 - 180.0


def scene_track(cast, name) -> np.ndarray:
    """``[n_frames, 18, 3]`` joint positions of ``name`` on the scene clock (NaN outside), by
    index arithmetic alone: both characters play at the scene rate on its frame grid."""
    m = cast.member(name)
    out = np.full((cast.n_frames, 18, 3), np.nan)
    k0 = int(round((m.start_s - cast.start_s) * cast.fps))
    out[k0:k0 + m.composed.n_frames] = m.composed.positions
    return out


# ----------------------------------------------------------------------------- the two people


def test_b_is_placed_in_front_of_a_facing_a(tmp_path, db):
    cast, specs = compose_cast_file(write(tmp_path, two_people_document(db)), db)
    assert cast.names == ("A", "B") and [m.colour for m in cast.members] == ["#d62728", "#1f77b4"]
    a, b = cast.member("A"), cast.member("B")
    assert a.start_s == 0.0 and b.start_s == B_START_S and cast.fps == 120.0
    k = int(round(B_START_S * a.fps))  # A's frame at B's first frame
    ra, rb = a.composed.motion.root_positions[k], b.composed.motion.root_positions[0]
    ha = heading(a.composed.motion.rotations[k, 0])
    want = ra[[0, 2]] + DISTANCE_M * np.array([math.sin(math.radians(ha)), math.cos(math.radians(ha))])
    assert np.linalg.norm(rb[[0, 2]] - want) < CM
    toward_a = math.degrees(math.atan2(ra[0] - rb[0], ra[2] - rb[2]))
    assert abs(wrap(heading(b.composed.motion.rotations[0, 0]) - toward_a)) < DEG
    # the roots' ground distance is the stated one
    assert abs(np.hypot(*(rb - ra)[[0, 2]]) - DISTANCE_M) < CM


def test_they_approach_and_touch(tmp_path, db):
    cast, specs = compose_cast_file(write(tmp_path, two_people_document(db)), db)
    pelvis, nearest = interactions(cast, specs)
    assert pelvis.spec.title == "pelvis - pelvis" and nearest.spec.joint_a == ANY_JOINT
    pa, pb = scene_track(cast, "A"), scene_track(cast, "B")
    # independent distance: pelvis to pelvis at every scene frame
    d = np.linalg.norm(pa[:, 0] - pb[:, 0], axis=-1)
    both = np.isfinite(d)
    assert np.allclose(pelvis.distance[both], d[both], atol=1e-9) and np.isnan(pelvis.distance[~both]).all()
    k0 = int(round(B_START_S * cast.fps))
    assert both[k0] and not both[k0 - 1]
    assert abs(d[k0] - DISTANCE_M) < 0.05  # 1.2 m on the ground, pelvis heights differ by centimetres
    kmin = int(np.nanargmin(d))
    assert d[kmin] < 0.1 and kmin > k0 + 30
    # it falls from B's entrance to the closest approach (on a 0.1 s grid: no gait wobble), then rises
    falling = d[k0:kmin + 1:12]
    assert (np.diff(falling) < 0).all()
    assert d[min(kmin + 60, len(d) - 1)] > d[kmin] + 0.5 or not np.isfinite(d[min(kmin + 60, len(d) - 1)])
    # closing speed: two walkers at about 1.1 m/s each
    cs = pelvis.closing_speed[k0 + 5:kmin - 5]
    assert 1.5 < np.median(cs) < 3.5
    assert np.allclose(pelvis.closing_speed[k0 + 5:kmin - 5], -np.gradient(d[k0:kmin])[5:-5] * cast.fps)
    # a contact: the nearest joints of the two come under 10 cm while they pass
    pair = np.linalg.norm(pa[:, :, None, :] - pb[:, None, :, :], axis=-1).reshape(len(d), -1)
    with np.errstate(invalid="ignore"):
        dmin = np.where(both, np.nanmin(np.where(np.isfinite(pair), pair, np.inf), axis=1), np.nan)
    assert np.allclose(nearest.distance[both], dmin[both], atol=1e-9)
    runs = contact_runs(dmin, 0.1)
    assert runs and [(c.first_frame, c.last_frame) for c in nearest.contacts] == runs
    main = min(nearest.contacts, key=lambda c: c.min_distance_m)
    assert main.first_frame <= kmin + 12 and main.last_frame >= kmin - 12  # at the closest approach
    assert abs(main.start_s - main.first_frame / cast.fps) < 1e-9
    s = nearest.summary()
    assert s["contacts"] and s["min_distance_m"] < 0.1 and s["max_closing_speed_m_s"] > 1.5


def test_the_same_scene_as_a_project_composes_the_same(tmp_path, db):
    """The sequence file and a two-character project (placement in B's settings) agree."""
    seq = write(tmp_path, two_people_document(db))
    from_seq, specs = compose_cast_file(seq, db)
    doc = two_people_document(db)
    project = _project_of(doc, db)
    project = replace(project, settings={"interactions": doc["interactions"]})
    path = save_project(tmp_path / "two.sketchanim", project)
    from_project, specs2 = compose_cast_file(path, db)
    assert specs2 == specs
    for m, n in zip(from_seq.members, from_project.members):
        assert (m.name, m.colour, m.start_s) == (n.name, n.colour, n.start_s)
        assert np.array_equal(m.composed.positions, n.composed.positions)


def test_a_calibrated_character_still_lands_where_it_is_placed(tmp_path, db):
    p = save_project(tmp_path / "x.sketchanim", _project_of(two_people_document(db), db))
    project = load_project(p)
    a, b = characters_of(project)
    b = replace(b, project=replace(b.project, settings={**b.project.settings, "calibration": {"height_m": 1.95}}))
    a = replace(a, project=replace(a.project, settings={"calibration": {"height_m": 1.55}}))
    save_project(p, with_characters(project, [a, b]))
    cast, _ = compose_cast_file(p, db)
    ma, mb = cast.member("A"), cast.member("B")
    k = int(round(B_START_S * 120))
    ra, rb = ma.composed.motion.root_positions[k], mb.composed.motion.root_positions[0]
    assert abs(np.hypot(*(rb - ra)[[0, 2]]) - DISTANCE_M) < CM
    # the calibration took: B is taller than A by about the stated 40 cm
    ha = ma.composed.positions[k, CANONICAL_INDEX["head"], 1]
    hb = mb.composed.positions[0, CANONICAL_INDEX["head"], 1]
    assert 0.25 < hb - ha < 0.55


def test_the_shared_project_builder_matches_the_sequence(tmp_path, db):
    path = two_people_project(tmp_path, db)
    project = load_project(path)
    assert project.database.sha256 is not None and [c.name for c in characters_of(project)] == ["A", "B"]
    from_project, specs = compose_cast_file(path, db)
    from_seq, specs2 = compose_cast_file(write(tmp_path, two_people_document(db)), db)
    assert specs == specs2 and len(specs) == 2
    for m, n in zip(from_seq.members, from_project.members):
        assert np.array_equal(m.composed.positions, n.composed.positions)


def _project_of(doc, db):
    from sketchanim.storage.cast import Character
    from sketchanim.storage.project import Project

    chars = []
    for ch in doc["characters"]:
        blocks = tuple({**b, "fps": 120.0, "n_source_frames": db.clip(b["clip_id"]).n_frames} for b in ch["blocks"])
        settings = {"scene": {"placements": ch["placements"]}} if "placements" in ch else {}
        chars.append(Character(ch["name"], ch["colour"], Project(blocks=blocks, settings=settings)))
    return with_characters(Project(), chars)


def test_default_interactions_blockless_and_hidden_characters(tmp_path, db):
    doc = two_people_document(db, interactions=None)
    doc["characters"][1]["hidden"] = True
    doc["characters"].append({"name": "C", "blocks": []})
    del doc["characters"][0]["colour"]
    entries, specs = cast_entries(write(tmp_path, doc), db)
    assert [e.name for e in entries] == ["A", "B"] and entries[1].hidden and entries[0].colour == "#d62728"
    assert specs == (MeasurementSpec("A", "any", "B", "any", DEFAULT_CONTACT_M),)
    doc["interactions"] = []
    assert cast_entries(write(tmp_path, doc), db)[1] == ()
    doc["interactions"] = [{"a": "A", "b": "C"}, {"a": "B", "joint_a": "head", "b": "A", "joint_b": "r_hand"}]
    assert cast_entries(write(tmp_path, doc), db)[1] == (MeasurementSpec("B", "head", "A", "r_hand"),)
    cast = compose_cast(entries, db)
    assert cast.names == ("A", "B")


def test_bone_lengths_follow_the_flag_then_the_file_then_the_default(tmp_path, db):
    doc = two_people_document(db)
    p = write(tmp_path, doc)
    assert {m.composed.bone_lengths for m in compose_cast_file(p, db)[0].members} == {"common"}
    assert {m.composed.bone_lengths for m in compose_cast_file(p, db, default_bone_lengths="own")[0].members} == {"own"}
    doc["bone_lengths"] = "own"
    p = write(tmp_path, doc)
    assert bone_lengths_of(p, default="common") == "own"
    assert {m.composed.bone_lengths for m in compose_cast_file(p, db)[0].members} == {"own"}
    assert {m.composed.bone_lengths for m in compose_cast_file(p, db, bone_lengths="common")[0].members} == {"common"}


# ----------------------------------------------------------------------------- one character: today's output


@pytest.mark.parametrize("mode", ["own", "common"])
def test_a_single_project_composes_exactly_as_export(legacy_db, tmp_path, mode):
    """The legacy project (calibration, a placement, three blocks): the one member's composed
    arrays equal those of ``compose_sequence`` + ``apply_project_context``."""
    src = LEGACY_PROJECT
    timeline = load_timeline(src, legacy_db)
    want = apply_project_context(compose_sequence(timeline, legacy_db, bone_lengths=mode), src)
    cast, specs = compose_cast_file(src, legacy_db, bone_lengths=mode)
    assert cast.names == ("A",) and specs == () and cast.member("A").start_s == timeline.start
    got = cast.member("A").composed
    assert got.timeline == want.timeline and got.bone_lengths == want.bone_lengths
    for attr in ("positions",):
        assert np.array_equal(getattr(got, attr), getattr(want, attr))
    assert np.array_equal(got.motion.rotations, want.motion.rotations)
    assert np.array_equal(got.motion.root_positions, want.motion.root_positions)
    assert (got.motion.translations is None) == (want.motion.translations is None)
    if want.motion.translations is not None:
        assert np.array_equal(got.motion.translations, want.motion.translations)
    assert np.array_equal(got.provenance.kind, want.provenance.kind)
    assert got.placements == want.placements


def test_a_single_sequence_composes_exactly_as_export(db, tmp_path):
    a, b = two_people_clip_ids(db)
    doc = {"format": "sketchanim.sequence/1", "blocks": [
        {"clip_id": a, "from_frame": 10, "to_frame": 200, "start": 0.0},
        {"clip_id": b, "from_frame": 30, "to_frame": 300, "start": 1.4, "yaw_deg": 30.0}]}
    p = write(tmp_path, doc)
    want = apply_project_context(compose_sequence(load_timeline(p, db), db), p)
    (entry,), specs = cast_entries(p, db)
    assert (entry.name, entry.settings, specs) == ("A", {}, ())
    got = compose_cast_file(p, db)[0].member("A").composed
    assert np.array_equal(got.positions, want.positions)
    assert np.array_equal(got.motion.rotations, want.motion.rotations)


def test_the_single_timeline_readers_refuse_the_characters_form_pointing_to_the_cast(tmp_path, db):
    p = write(tmp_path, two_people_document(db))
    for call in (lambda: load_timeline(p, db),):
        with pytest.raises(SequenceError) as e:
            call()
        assert str(e.value).startswith(f"{p}: $.characters: the sequence holds 2 characters")
        assert "sketchanim.storage.cast" in str(e.value)
    assert read_sequence(p)["characters"][1]["placements"][0]["relative_to"]["facing"] == "toward"
    proj = save_project(tmp_path / "two.sketchanim", _project_of(two_people_document(db), db))
    with pytest.raises(SequenceError, match=r"two\.sketchanim: \$\.sequence\.characters: the sequence holds 2"):
        load_timeline(proj, db)


# ----------------------------------------------------------------------------- bad scenes


def bad(tmp_path, db, doc, pointer, words):
    p = write(tmp_path, doc)
    with pytest.raises(CastFileError) as e:
        compose_cast_file(p, db)
    msg = str(e.value)
    assert msg.startswith(f"{p}: {pointer}: ") and words in msg, msg
    assert "\n" not in msg
    return msg


def test_a_cycle_of_relative_placements_is_refused(tmp_path, db):
    doc = two_people_document(db)
    doc["characters"][0]["placements"] = [{"block": 0, "relative_to": {"character": "B", "distance_m": 2.0}}]
    msg = bad(tmp_path, db, doc, "$.characters[1].placements[0].relative_to.character", "cycle")
    assert "A -> B -> A" in msg or "B -> A -> B" in msg


def test_a_longer_cycle_is_refused(tmp_path, db):
    a, b = two_people_clip_ids(db)
    blocks = [{"clip_id": a, "from_frame": 0, "to_frame": 100, "start": 0.0}]

    def rel(who):
        return [{"block": 0, "relative_to": {"character": who, "distance_m": 1.0}}]

    doc = {"format": "sketchanim.sequence/1", "characters": [
        {"name": "A", "blocks": blocks, "placements": rel("C")}, {"name": "B", "blocks": blocks, "placements": rel("A")},
        {"name": "C", "blocks": blocks, "placements": rel("B")}]}
    msg = bad(tmp_path, db, doc, "$.characters[1].placements[0].relative_to.character", "cycle")
    assert msg.endswith("relative placements form a cycle: A -> C -> B -> A")


def test_an_unknown_anchor_is_refused_with_its_path(tmp_path, db):
    doc = two_people_document(db)
    doc["characters"][1]["placements"][0]["relative_to"]["character"] = "C"
    bad(tmp_path, db, doc, "$.characters[1].placements[0].relative_to.character", "no character named 'C'")


def test_an_anchor_without_blocks_is_refused(tmp_path, db):
    doc = two_people_document(db)
    doc["characters"].append({"name": "C", "blocks": []})
    doc["characters"][1]["placements"][0]["relative_to"]["character"] = "C"
    bad(tmp_path, db, doc, "$.characters[1].placements[0].relative_to.character",
        "a character without blocks is not in it")


def test_an_anchor_not_in_the_scene_then_is_refused(tmp_path, db):
    doc = two_people_document(db, b_start_s=10.0)  # A has left by 2.85 s
    bad(tmp_path, db, doc, "$.characters[1].placements[0].relative_to", "A is not in the scene at 10.000 s")


@pytest.mark.parametrize("change,pointer,words", [
    ({"facing": "up"}, "$.characters[1].placements[0].relative_to.facing", "must be one of toward"),
    ({"distance_m": "far"}, "$.characters[1].placements[0].relative_to.distance_m", "finite number"),
    ({"character": "B"}, "$.characters[1].placements[0].relative_to.character", "relative to itself"),
    ({"bearing_deg": float("1e300")}, "$.characters[1].placements[0].relative_to.bearing_deg", "must be <="),
])
def test_bad_relative_placements_are_refused(tmp_path, db, change, pointer, words):
    doc = two_people_document(db)
    doc["characters"][1]["placements"][0]["relative_to"].update(change)
    bad(tmp_path, db, doc, pointer, words)


@pytest.mark.parametrize("edit,pointer,words", [
    (lambda d: d.update(blocks=[]), "$.blocks", "either blocks or characters, not both"),
    (lambda d: d["characters"][1].update(name="A"), "$.characters[1].name", "same name"),
    (lambda d: d["characters"][1].update(colour="#12"), "$.characters[1].colour", "#rrggbb"),
    (lambda d: d["characters"][1]["placements"][0].update(block=3), "$.characters[1].placements[0].block",
     "out of range (the character has 1 blocks)"),
    (lambda d: d["characters"][1]["blocks"][0].update(clip_id=999), "$.characters[1].blocks[0].clip_id", "no clip 999"),
    (lambda d: d["characters"][0]["blocks"][0].update(to_frame=5000), "$.characters[0].blocks[0].to_frame",
     "past the last frame"),
    (lambda d: d["interactions"][0].update(b="Z"), "$.interactions[0].b", "no character named 'Z'"),
    (lambda d: d["interactions"][0].update(joint_a="tail"), "$.interactions[0].joint_a", "unknown joint 'tail'"),
    (lambda d: d.update(characters=[{"name": "A", "blocks": []}], interactions=[]), "$.characters",
     "no character has any blocks"),
    (lambda d: d.update(characters=[]), "$.characters", "empty"),
    # red team 18: a flag or setting of the scene stated on one character (lab/ro_char.py)
    (lambda d: d["characters"][1].update(retrieved_only=True), "$.characters[1].retrieved_only",
     "the scene's, not one character's: state it once as $.retrieved_only"),
    (lambda d: d["characters"][1].update(retrieved_only=False), "$.characters[1].retrieved_only", "$.retrieved_only"),
    (lambda d: d["characters"][0].update(bone_lengths="own"), "$.characters[0].bone_lengths",
     "state it once as $.bone_lengths"),
    # names Blender would cut or that read as a mesh node's (blender/names.py)
    (lambda d: d["characters"][1].update(name="\u00e9" * 32), "$.characters[1].name", "64 bytes long in UTF-8"),
    (lambda d: d["characters"][1].update(name="A:stick_figure"), "$.characters[1].name", "must not hold ':'"),
    (lambda d: d["characters"][0]["blocks"].extend([d["characters"][0]["blocks"][0]] * 10_000), "$.characters",
     "10,002 blocks in all"),
])
def test_bad_sequence_files_are_refused(tmp_path, db, edit, pointer, words):
    doc = two_people_document(db)
    edit(doc)
    bad(tmp_path, db, doc, pointer, words)


def test_a_placement_of_a_missing_block_in_a_project_is_refused_when_composing(tmp_path, db):
    project = _project_of(two_people_document(db), db)
    a, b = characters_of(project)
    b = replace(b, project=replace(b.project, settings={"scene": {"placements": [
        {"block": 4, "relative_to": {"character": "A", "distance_m": 1.0}}]}}))
    p = save_project(tmp_path / "p.sketchanim", with_characters(project, [a, b]))
    with pytest.raises(CastFileError, match=r"p\.sketchanim: \$\.characters\[1\]\.settings\.scene\.placements\[0\]"
                                            r"\.block: block 4 is out of range \(the character has 1 blocks\)"):
        compose_cast_file(p, db)


def test_retrieved_only_refusal_names_the_character(tmp_path, db):
    doc = two_people_document(db)
    a, _ = two_people_clip_ids(db)
    doc["characters"][0]["blocks"].append({"clip_id": a, "from_frame": 0, "to_frame": 50, "start": 3.5})
    doc["retrieved_only"] = True
    msg = bad(tmp_path, db, doc, "$.characters[0]", "A: ")
    assert "retrieved" in msg.lower() or "gap" in msg.lower()


def test_a_project_in_memory_composes_as_its_file(tmp_path, db):
    from sketchanim.storage.cast import compose_project_cast

    project = _project_of(two_people_document(db), db)
    path = save_project(tmp_path / "mem.sketchanim", project)
    mem, specs = compose_project_cast(project, db)  # the window's default: own bones
    disk, specs2 = compose_cast_file(path, db, default_bone_lengths="own")
    assert specs == specs2 == (MeasurementSpec("A", "any", "B", "any"),)
    assert {m.composed.bone_lengths for m in mem.members} == {"own"}
    for m, n in zip(mem.members, disk.members):
        assert np.array_equal(m.composed.positions, n.composed.positions)


def test_a_chain_of_relative_placements_is_composed_in_dependency_order(tmp_path, db):
    """C (listed first) is placed 1 m to the left of B, facing the way B faces; B in front of A."""
    doc = two_people_document(db)
    a_id, _ = two_people_clip_ids(db)
    doc["characters"].insert(0, {"name": "C", "blocks": [
        {"clip_id": a_id, "from_frame": 0, "to_frame": 200, "start": 0.75}],
        "placements": [{"block": 0, "relative_to": {"character": "B", "distance_m": 1.0, "bearing_deg": 90.0,
                                                    "facing": "same"}}]})
    cast, specs = compose_cast_file(write(tmp_path, doc), db)
    assert cast.names == ("C", "A", "B")
    b, c = cast.member("B"), cast.member("C")
    k = int(round((0.75 - B_START_S) * 120))
    rb, hb = b.composed.motion.root_positions[k], heading(b.composed.motion.rotations[k, 0])
    rc, hc = c.composed.motion.root_positions[0], heading(c.composed.motion.rotations[0, 0])
    left = math.radians(hb + 90.0)
    assert np.linalg.norm(rc[[0, 2]] - (rb[[0, 2]] + [math.sin(left), math.cos(left)])) < CM
    assert abs(wrap(hc - hb)) < DEG


def test_entries_made_in_memory_are_checked_like_a_file(db):
    from sketchanim.storage.cast import CastEntry

    a, _ = two_people_clip_ids(db)
    from sketchanim.storage.sequence import timeline_from_document

    tl = timeline_from_document({"format": "sketchanim.sequence/1", "blocks": [
        {"clip_id": a, "from_frame": 0, "to_frame": 100, "start": 0.0}]}, db)
    for settings, pointer, words in [
        ({"scene": {"placements": [{"block": 0, "relative_to": "A"}]}}, "$.characters[1].placements[0].relative_to",
         "must be a JSON object"),
        ({"scene": {"placements": {"block": 0}}}, "$.characters[1].placements", "must be a JSON list"),
        ({"scene": {"placements": [{"block": 0, "position": [0, "x"]}]}}, "$.characters[1].placements[0].position[1]",
         "finite number"),
    ]:
        entries = (CastEntry("A", "#d62728", tl), CastEntry("B", "#1f77b4", tl, settings, at="$.characters[1]",
                                                              placements_at="$.characters[1].placements"))
        with pytest.raises(CastFileError) as e:
            compose_cast(entries, db, file="mem")
        assert str(e.value).startswith(f"mem: {pointer}: ") and words in str(e.value), str(e.value)
    with pytest.raises(CastFileError, match="two characters are named 'A'"):
        compose_cast((CastEntry("A", "#d62728", tl), CastEntry("A", "#d62728", tl)), db)
    with pytest.raises(CastFileError, match="the scene is empty"):
        compose_cast((), db)


def test_a_single_sequence_may_state_measurements_within_its_one_body(tmp_path, db):
    a, _ = two_people_clip_ids(db)
    doc = {"format": "sketchanim.sequence/1", "blocks": [{"clip_id": a, "from_frame": 0, "to_frame": 100, "start": 0}],
           "interactions": [{"a": "A", "joint_a": "r_hand", "b": "A", "joint_b": "l_hand"}]}
    cast, specs = compose_cast_file(write(tmp_path, doc), db)
    (it,) = interactions(cast, specs)
    p = cast.member("A").composed.positions
    want = np.linalg.norm(p[:, CANONICAL_INDEX["r_hand"]] - p[:, CANONICAL_INDEX["l_hand"]], axis=-1)
    assert np.allclose(it.distance, want)
    doc["interactions"][0]["b"] = "B"
    bad(tmp_path, db, doc, "$.interactions[0].b", "no character named 'B' (the scene has 'A')")


def test_a_sequence_character_may_state_its_calibration(tmp_path, db):
    doc = two_people_document(db)
    plain, _ = compose_cast_file(write(tmp_path, doc), db)
    doc["characters"][1]["calibration"] = {"height_m": 2.1}
    tall, _ = compose_cast_file(write(tmp_path, doc), db)
    head = CANONICAL_INDEX["head"]
    assert np.array_equal(plain.member("A").composed.positions, tall.member("A").composed.positions)
    grown = tall.member("B").composed.positions[0, head, 1] - plain.member("B").composed.positions[0, head, 1]
    assert grown > 0.1
    # still placed where stated
    rb = tall.member("B").composed.motion.root_positions[0]
    ra = tall.member("A").composed.motion.root_positions[int(round(B_START_S * 120))]
    assert abs(np.hypot(*(rb - ra)[[0, 2]]) - DISTANCE_M) < CM
    doc["characters"][1]["calibration"] = {"height_m": "tall"}
    bad(tmp_path, db, doc, "$.characters[1].calibration.height_m", "finite number")
