"""Projects of several characters (storage/cast_files.py, the project side of issue 18): the
round trip of both forms, the single form kept byte for byte, and hostile files refused with
one line naming the file and the JSON path."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from sketchanim.storage.cast import (DEFAULT_COLOURS, Character, characters_of, default_colour, is_several,
                                     with_characters)
from sketchanim.storage.project import Project, ProjectError, load_project, save_project

LEGACY = Path(__file__).resolve().parents[1] / "data" / "legacy" / "one_character.sketchanim"


def matches(*clip_frames) -> dict:
    return {"format": "sketchanim.matches/1",
            "results": [{"clip_id": c, "frame": f, "score": 0.9 - 0.1 * i} for i, (c, f) in enumerate(clip_frames)]}


def block(clip_id=1, a=0, b=99, start=0.0, **kw) -> dict:
    return {"clip_id": clip_id, "from_frame": a, "to_frame": b, "start": start, "fps": 120.0,
            "n_source_frames": 400, **kw}


def person(blocks=(), queries=(), settings=None, edits=()) -> Project:
    return Project(queries=tuple(queries), blocks=tuple(blocks), edits=tuple(edits), settings=dict(settings or {}))


def two_character_doc() -> dict:
    """A valid project document of two characters, B's block found by B's query 0."""
    return {
        "format": "sketchanim.project/1", "sketches": [], "queries": [], "edits": [],
        "sequence": {"format": "sketchanim.sequence/1", "retrieved_only": False,
                     "characters": [{"name": "A", "blocks": [block(1, 0, 99, 0.0)]},
                                    {"name": "B", "blocks": [block(2, 10, 110, 0.5, query=0, result=1)]}]},
        "settings": {"bone_lengths": "own", "scene": {"meshes": [], "images": []},
                     "interactions": [{"a": "A", "joint_a": "r_hand", "b": "B", "joint_b": "head",
                                       "threshold_m": 0.1}]},
        "characters": [
            {"name": "A", "colour": "#d62728", "hidden": False, "sketches": [], "queries": [], "edits": [],
             "settings": {"calibration": {"height_m": 1.8}}},
            {"name": "B", "colour": "#1f77b4", "hidden": True, "sketches": [],
             "queries": [{"sketches": [], "matches": matches((2, 40), (2, 60))}], "edits": [],
             "settings": {"scene": {"placements": [{"block": 0, "relative_to": {
                 "character": "A", "distance_m": 1.2, "bearing_deg": 0.0, "facing": "toward"}}]}}},
        ],
    }


def write(tmp_path, doc, name="p.sketchanim") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def refused(tmp_path, doc, pointer: str, words: str):
    p = write(tmp_path, doc)
    with pytest.raises(ProjectError) as e:
        load_project(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: {pointer}: "), msg
    assert words in msg, msg
    assert "\n" not in msg and "Traceback" not in msg
    return msg


# ----------------------------------------------------------------------------- the single form


def test_legacy_project_round_trips_through_characters_unchanged(tmp_path):
    original = load_project(LEGACY)
    assert not is_several(original)
    (a,) = characters_of(original)
    assert (a.name, a.colour, a.hidden) == ("A", DEFAULT_COLOURS[0], False)
    # the character holds its own part: blocks, edits, calibration and placement; not bone_lengths
    assert a.project.blocks == original.blocks and a.project.edits == original.edits
    assert a.project.settings == {"calibration": {"height_m": 1.74}, "scene": {"placements": [
        {"block": 1, "position": [0.8, 1.5], "facing_deg": 45.0}]}}
    assert a.project.database is None
    back = with_characters(original, characters_of(original))
    assert back == original and list(back.settings) == list(original.settings)
    # saved again: the same bytes as the file written by the version without characters
    copy = tmp_path / LEGACY.name
    save_project(copy, back)
    assert copy.read_bytes() == LEGACY.read_bytes()


def test_one_default_character_in_the_characters_form_reads_and_writes_as_the_single_form(tmp_path):
    doc = two_character_doc()
    doc["characters"] = doc["characters"][:1]
    doc["sequence"]["characters"] = doc["sequence"]["characters"][:1]
    doc["settings"].pop("interactions")
    p = load_project(write(tmp_path, doc))
    assert not is_several(p)
    assert p.blocks == (block(1, 0, 99, 0.0),)
    assert p.settings == {"bone_lengths": "own", "scene": {"meshes": [], "images": []},
                          "calibration": {"height_m": 1.8}}
    assert "characters" not in p.to_dict() and "blocks" in p.to_dict()["sequence"]


@pytest.mark.parametrize("change", [{"name": "Z"}, {"colour": "#000000"}, {"hidden": True}])
def test_one_character_that_is_not_the_default_stays_in_the_characters_form(tmp_path, change):
    base = Project(settings={"bone_lengths": "own"})
    (a,) = characters_of(base)
    p = with_characters(base, [replace(a, **change)])
    assert is_several(p)
    d = p.to_dict()
    assert d["characters"][0] | change == d["characters"][0] and d["sequence"]["characters"][0]["blocks"] == []
    save_project(tmp_path / "x.sketchanim", p)
    assert load_project(tmp_path / "x.sketchanim") == p


# ----------------------------------------------------------------------------- several characters


def test_two_characters_save_and_load_back_equal(tmp_path):
    p = load_project(write(tmp_path, two_character_doc()))
    assert is_several(p)
    a, b = characters_of(p)
    assert (a.name, a.colour, a.hidden, b.name, b.colour, b.hidden) == ("A", "#d62728", False, "B", "#1f77b4", True)
    assert b.project.blocks[0]["query"] == 0 and b.project.blocks[0]["result"] == 1
    assert b.project.queries[0]["matches"]["results"][1]["frame"] == 60
    assert a.project.settings == {"calibration": {"height_m": 1.8}}
    assert b.project.settings["scene"]["placements"][0]["relative_to"]["character"] == "A"
    # the shared settings stay at the top; top-level per-person lists are empty
    assert p.settings["bone_lengths"] == "own" and p.settings["interactions"][0]["joint_b"] == "head"
    assert (p.sketches, p.queries, p.blocks, p.edits) == ((), (), (), ())
    saved = save_project(tmp_path / "again.sketchanim", p)
    assert load_project(saved) == p
    d = json.loads(saved.read_text())
    assert [c["name"] for c in d["characters"]] == [c["name"] for c in d["sequence"]["characters"]] == ["A", "B"]
    assert "blocks" not in d["sequence"] and d["queries"] == [] and d["sketches"] == []
    # saving twice gives the same text
    again = save_project(tmp_path / "again2.sketchanim", load_project(saved))
    assert again.read_text() == saved.read_text()


def test_a_single_project_given_a_second_character_splits_its_settings(tmp_path):
    single = load_project(LEGACY)
    (a,) = characters_of(single)
    b = Character("B", default_colour(1), person([block(2, 0, 50, 1.0)]))
    p = with_characters(single, [a, b])
    assert is_several(p)
    # shared: bone_lengths and the scene's meshes/images; A's calibration and placement are A's
    assert p.settings == {"bone_lengths": "own", "scene": {"meshes": [], "images": []}}
    assert characters_of(p)[0].project.settings["calibration"] == {"height_m": 1.74}
    assert characters_of(p)[1].project.blocks == (block(2, 0, 50, 1.0),)
    saved = save_project(tmp_path / "two.sketchanim", p)
    assert load_project(saved) == p
    # back to A alone: the original project (its settings in another key order: the shared
    # ones first, then A's own; byte-identity holds while a project stays in the single form)
    one = with_characters(load_project(saved), characters_of(load_project(saved))[:1])
    assert one == single
    assert load_project(save_project(tmp_path / "one.sketchanim", one)) == single


def test_retrieved_only_applies_to_every_character():
    a = Character("A", "#d62728", person([block()]))
    b = Character("B", "#1f77b4", replace(person([block(2)]), retrieved_only=True))
    p = with_characters(Project(), [a, b])
    assert p.retrieved_only and all(c.project.retrieved_only for c in characters_of(p))
    assert p.to_dict()["sequence"]["retrieved_only"] is True


def test_default_colours():
    assert DEFAULT_COLOURS[:6] == ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b")
    assert default_colour(0) == "#d62728" and default_colour(len(DEFAULT_COLOURS) + 1) == "#1f77b4"
    assert len(set(DEFAULT_COLOURS)) == len(DEFAULT_COLOURS)


def test_a_colour_left_out_gets_the_default_of_its_place(tmp_path):
    doc = two_character_doc()
    del doc["characters"][1]["colour"]
    assert characters_of(load_project(write(tmp_path, doc)))[1].colour == DEFAULT_COLOURS[1]


def test_a_character_without_blocks_is_kept(tmp_path):
    doc = two_character_doc()
    doc["sequence"]["characters"].append({"name": "C", "blocks": []})
    doc["characters"].append({"name": "C", "sketches": [], "queries": [], "edits": [], "settings": {}})
    p = load_project(write(tmp_path, doc))
    assert [c.name for c in characters_of(p)] == ["A", "B", "C"] and characters_of(p)[2].project.blocks == ()
    assert load_project(save_project(tmp_path / "c.sketchanim", p)) == p


def test_unknown_fields_of_a_character_survive(tmp_path):
    doc = two_character_doc()
    doc["characters"][0]["future"] = {"x": 1}
    doc["later"] = [1, 2]
    p = load_project(write(tmp_path, doc))
    assert characters_of(p)[0].project.extra == {"future": {"x": 1}} and p.extra == {"later": [1, 2]}
    d = json.loads(save_project(tmp_path / "u.sketchanim", p).read_text())
    assert d["characters"][0]["future"] == {"x": 1} and d["later"] == [1, 2]


# ----------------------------------------------------------------------------- links


def test_a_link_to_a_query_the_character_does_not_hold_is_refused(tmp_path):
    doc = two_character_doc()
    # A holds no queries: B's query 0 is not A's
    doc["sequence"]["characters"][0]["blocks"][0].update(query=0, result=0)
    refused(tmp_path, doc, "$.sequence.characters[0].blocks[0].query", "out of range (the project has 0 queries)")
    doc = two_character_doc()
    doc["sequence"]["characters"][1]["blocks"][0]["result"] = 2
    refused(tmp_path, doc, "$.sequence.characters[1].blocks[0].result", "result 2 is out of range")
    doc = two_character_doc()
    doc["sequence"]["characters"][1]["blocks"][0]["query"] = 1
    refused(tmp_path, doc, "$.sequence.characters[1].blocks[0].query", "query index 1 is out of range")


def test_with_characters_refuses_a_link_the_file_could_not_hold():
    b = Character("B", "#1f77b4", person([block(2, query=0, result=0)]))
    a = Character("A", "#d62728", person([block()], queries=[{"sketches": [], "matches": matches((1, 5))}]))
    with pytest.raises(ProjectError, match=r"^<project>: \$\.sequence\.characters\[1\]\.blocks\[0\]\.query: "):
        with_characters(Project(), [a, b])


def test_an_edit_log_links_into_its_own_characters_queries(tmp_path):
    doc = two_character_doc()
    doc["characters"][0]["edits"] = [{"op": "add", "params": {"args": [{"sketchanim.block": block(query=0, result=0)}]}}]
    refused(tmp_path, doc, "$.characters[0].edits[0].params.args[0].sketchanim.block.query", "out of range")


# ----------------------------------------------------------------------------- hostile files


def _set(doc, path, value):
    *head, last = path
    node = doc
    for k in head:
        node = node[k]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value


HOSTILE = [
    # names
    ((("characters", 1, "name"), "A"), "$.characters[1].name", "same name"),
    ((("characters", 1, "name"), "a"), "$.characters[1].name", "differs only in case"),
    ((("characters", 1, "name"), ""), "$.characters[1].name", "non-empty string"),
    ((("characters", 1, "name"), "B" * 64), "$.characters[1].name",
     ("64 bytes long in UTF-8 (64 characters); a name holds at most 63 bytes")),
    # 40 characters but 80 bytes: Blender would cut it to 31 of them (red team: blender/names.py)
    ((("characters", 1, "name"), "\u00e9" * 40), "$.characters[1].name", "80 bytes long in UTF-8 (40 characters)"),
    ((("characters", 1, "name"), "A:stick_figure"), "$.characters[1].name", "must not hold ':'"),
    ((("characters", 1, "name"), "B:"), "$.characters[1].name", "must not hold ':'"),
    ((("characters", 1, "name"), "B\nC"), "$.characters[1].name", "U+000A"),
    ((("characters", 1, "name"), "B\u202eC"), "$.characters[1].name", "U+202E"),
    ((("characters", 1, "name"), "B\u200b"), "$.characters[1].name", "U+200B"),
    ((("characters", 1, "name"), " B"), "$.characters[1].name", "white space"),
    ((("characters", 1, "name"), 7), "$.characters[1].name", "non-empty string"),
    ((("characters", 1, "name"), KeyError), "$.characters[1].name", "missing"),
    # colours and flags
    ((("characters", 0, "colour"), "red"), "$.characters[0].colour", "#rrggbb"),
    ((("characters", 0, "colour"), "#12345g"), "$.characters[0].colour", "#rrggbb"),
    ((("characters", 0, "colour"), "#1234567"), "$.characters[0].colour", "#rrggbb"),
    ((("characters", 0, "hidden"), "no"), "$.characters[0].hidden", "true or false"),
    # the two lists of characters
    ((("sequence", "characters", 1, "name"), "C"), "$.sequence.characters[1].name", "the same characters in the same order"),
    ((("sequence", "characters"), [{"name": "A", "blocks": []}]), "$.sequence.characters", "lists 1 characters"),
    ((("sequence", "blocks"), []), "$.sequence.blocks", "either blocks or characters, not both"),
    ((("characters",), []), "$.characters", "empty"),
    ((("characters",), {"A": 1}), "$.characters", "must be a JSON list"),
    ((("sequence", "characters"), []), "$.sequence.characters", "empty"),
    ((("queries",), [{"sketches": []}]), "$.queries", "keeps its queries in $.characters[i].queries"),
    ((("sequence", "characters", 0, "placements"), []), "$.sequence.characters[0].placements",
     "$.characters[0].settings.scene.placements"),
    # shared settings hold no character's own
    ((("settings", "calibration"), {"height_m": 1.7}), "$.settings.calibration", "per character"),
    ((("settings", "scene", "placements"), [{"block": 0, "position": [0, 0]}]), "$.settings.scene.placements",
     "per character"),
    # placements
    ((("characters", 1, "settings", "scene", "placements", 0, "relative_to", "character"), "C"),
     "$.characters[1].settings.scene.placements[0].relative_to.character", "no character named 'C'"),
    ((("characters", 1, "settings", "scene", "placements", 0, "relative_to", "character"), "B"),
     "$.characters[1].settings.scene.placements[0].relative_to.character", "relative to itself"),
    ((("characters", 1, "settings", "scene", "placements", 0, "relative_to", "facing"), "sideways"),
     "$.characters[1].settings.scene.placements[0].relative_to.facing", "must be one of toward, away, same, opposite"),
    ((("characters", 1, "settings", "scene", "placements", 0, "relative_to", "distance_m"), -1),
     "$.characters[1].settings.scene.placements[0].relative_to.distance_m", "must be >= 0"),
    ((("characters", 1, "settings", "scene", "placements", 0, "relative_to", "distance_m"), 0),
     "$.characters[1].settings.scene.placements[0].relative_to.distance_m", "needs a distance above 0"),
    ((("characters", 1, "settings", "scene", "placements", 0, "relative_to", "distance_m"), KeyError),
     "$.characters[1].settings.scene.placements[0].relative_to.distance_m", "missing"),
    ((("characters", 1, "settings", "scene", "placements", 0, "position"), [1, 2]),
     "$.characters[1].settings.scene.placements[0].position", "relative_to gives it"),
    ((("characters", 0, "settings", "scene"), {"placements": [{"block": 0}]}),
     "$.characters[0].settings.scene.placements[0].position", "missing"),
    ((("characters", 0, "settings", "scene"), {"placements": [{"block": 0, "position": [0, 0]},
                                                              {"block": 0, "position": [1, 0]}]}),
     "$.characters[0].settings.scene.placements[1].block", "placed twice"),
    ((("characters", 0, "settings", "calibration"), {"height_m": "tall"}),
     "$.characters[0].settings.calibration.height_m", "finite number"),
    # interactions
    ((("settings", "interactions", 0, "b"), "C"), "$.settings.interactions[0].b", "no character named 'C'"),
    ((("settings", "interactions", 0, "joint_b"), "tail"), "$.settings.interactions[0].joint_b", "unknown joint 'tail'"),
    ((("settings", "interactions", 0, "joint_a"), 3), "$.settings.interactions[0].joint_a", "unknown joint 3"),
    ((("settings", "interactions", 0), {"a": "A", "b": "A", "joint_a": "head", "joint_b": "head"}),
     "$.settings.interactions[0]", "to itself"),
    ((("settings", "interactions", 0, "label"), 5), "$.settings.interactions[0].label", "string"),
    ((("settings", "interactions", 0, "threshold_m"), 0), "$.settings.interactions[0].threshold_m", "must be > 0"),
    ((("settings", "interactions"), {"a": "A"}), "$.settings.interactions", "must be a JSON list"),
]


@pytest.mark.parametrize("change,pointer,words", HOSTILE, ids=[h[1] + ":" + h[2] for h in HOSTILE])
def test_hostile_project_is_refused_naming_the_place(tmp_path, change, pointer, words):
    doc = two_character_doc()
    _set(doc, *change)
    refused(tmp_path, doc, pointer, words)


def test_top_level_characters_without_a_characters_sequence_is_refused(tmp_path):
    doc = two_character_doc()
    doc["sequence"] = {"format": "sketchanim.sequence/1", "blocks": []}
    refused(tmp_path, doc, "$.sequence.characters", "missing")
    doc = two_character_doc()
    del doc["characters"]
    refused(tmp_path, doc, "$.characters", "missing")


def test_huge_lists_are_refused_before_their_entries_are_read(tmp_path):
    doc = two_character_doc()
    doc["characters"] = [{"name": f"P{i}"} for i in range(1001)]
    refused(tmp_path, doc, "$.characters", "1,001 characters, more than the 1,000")
    doc = two_character_doc()
    doc["sequence"]["characters"][0]["blocks"] = [block()] * 6000
    doc["sequence"]["characters"][1]["blocks"] = [block(2)] * 4001
    refused(tmp_path, doc, "$.sequence.characters", "10,001 blocks in all, more than the 10,000")


@pytest.mark.parametrize("bad", [
    dict(name="B\x00"), dict(name="A"), dict(colour="blue"), dict(hidden="yes"),
])
def test_with_characters_refuses_what_could_not_be_read_back(bad):
    a = Character("A", "#d62728", person([block()]))
    b = replace(Character("B", "#1f77b4", person([block(2)])), **bad)
    with pytest.raises(ProjectError, match=r"^<project>: \$\.characters\[1\]\.(name|colour|hidden): "):
        with_characters(Project(), [a, b])
    with pytest.raises(ProjectError, match=r"^<project>: \$\.characters: "):
        with_characters(Project(), [])


def test_with_characters_refuses_a_dangling_relative_placement():
    a = Character("A", "#d62728", person([block()]))
    b = Character("B", "#1f77b4", person([block(2)], settings={"scene": {"placements": [
        {"block": 0, "relative_to": {"character": "Gone", "distance_m": 1.0}}]}}))
    with pytest.raises(ProjectError, match=r"relative_to\.character: no character named 'Gone'"):
        with_characters(Project(), [a, b])


def test_the_command_line_names_the_place_without_a_traceback(tmp_path):
    doc = two_character_doc()
    doc["characters"][1]["name"] = "A"
    p = write(tmp_path, doc)
    r = subprocess.run([sys.executable, "-m", "sketchanim", "export", str(p), "--out", str(tmp_path / "x.glb")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    assert "$.characters[1].name" in r.stderr + r.stdout and "Traceback" not in r.stderr + r.stdout


# ----------------------------------------------------------------------------- red team 18 (F1)


def _named_doc(a: str, b: str) -> dict:
    doc = two_character_doc()
    for where in (doc["characters"], doc["sequence"]["characters"]):
        where[0]["name"], where[1]["name"] = a, b
    doc["characters"][1]["settings"]["scene"]["placements"][0]["relative_to"]["character"] = a
    doc["settings"]["interactions"] = [{"a": a, "b": b}]
    return doc


@pytest.mark.parametrize("a,b,words", [
    ("\u00e9", "e\u0301", ("'e\u0301' and '\u00e9' (character 0, $.sequence.characters[0].name) are the same "
                           "name after Unicode normalisation (written 'e\\u0301' and '\\xe9')")),
    ("\u00c9", "e\u0301", "are the same name after Unicode normalisation and case folding"),
    ("Anna", "ANNA", "differs only in case ('Anna')"),
])
def test_names_one_after_normalisation_or_case_folding_are_refused_saying_which(tmp_path, a, b, words):
    refused(tmp_path, _named_doc(a, b), "$.sequence.characters[1].name", words)


def test_names_up_to_63_bytes_and_without_a_colon_are_kept(tmp_path):
    a, b = "x" * 63, "\u00e9" * 31 + "e"  # 63 bytes each
    p = load_project(write(tmp_path, _named_doc(a, b)))
    assert [c.name for c in characters_of(p)] == [a, b]
    with pytest.raises(ProjectError, match=r"\$\.characters\[1\]\.name: is 64 bytes long"):
        with_characters(p, [characters_of(p)[0], replace(characters_of(p)[1], name=b + "e")])
    with pytest.raises(ProjectError, match=r"\$\.characters\[1\]\.name: must not hold ':'"):
        with_characters(p, [characters_of(p)[0], replace(characters_of(p)[1], name="X:Y")])


@pytest.mark.parametrize("key,value,pointer,where", [
    ("bone_lengths", "own", "$.characters[1].settings.bone_lengths", "$.settings.bone_lengths"),
    ("camera", {"azimuth_deg": 10.0}, "$.characters[1].settings.camera", "$.settings.camera"),
    ("interactions", [], "$.characters[1].settings.interactions", "$.settings.interactions"),
    ("audit_anchor", {"entries": 1}, "$.characters[1].settings.audit_anchor", "$.settings.audit_anchor"),
])
def test_a_shared_setting_in_a_characters_settings_is_refused(tmp_path, key, value, pointer, where):
    """Red team: lab/char_shared_setting.py (B's bone_lengths "own" was read and ignored)."""
    doc = two_character_doc()
    doc["characters"][1]["settings"][key] = value
    msg = refused(tmp_path, doc, pointer, "is shared by every character")
    assert where in msg
    # with_characters refuses what the file could not hold
    p = load_project(write(tmp_path, two_character_doc(), "ok.sketchanim"))
    a, b = characters_of(p)
    bad = replace(b, project=replace(b.project, settings={**b.project.settings, key: value}))
    with pytest.raises(ProjectError, match=r"^<project>: " + pointer.replace("$", r"\$").replace("[", r"\[")
                       .replace("]", r"\]").replace(".", r"\.")):
        with_characters(p, [a, bad])


def test_scene_meshes_in_a_characters_settings_are_refused(tmp_path):
    doc = two_character_doc()
    doc["characters"][0]["settings"]["scene"] = {"meshes": []}
    refused(tmp_path, doc, "$.characters[0].settings.scene.meshes", "$.settings.scene.meshes")


def test_a_characters_own_unknown_setting_is_still_kept(tmp_path):
    doc = two_character_doc()
    doc["characters"][1]["settings"]["note"] = "kept"
    p = load_project(write(tmp_path, doc))
    d = json.loads(save_project(tmp_path / "o.sketchanim", p).read_text())
    assert d["characters"][1]["settings"]["note"] == "kept"


def test_retrieved_only_of_one_character_is_refused_naming_the_scenes_flag(tmp_path):
    """Red team: lab/ro_char.py (sequence.characters[1].retrieved_only was accepted and ignored)."""
    doc = two_character_doc()
    doc["sequence"]["characters"][1]["retrieved_only"] = True
    refused(tmp_path, doc, "$.sequence.characters[1].retrieved_only", "state it once as $.sequence.retrieved_only")
    doc = two_character_doc()
    doc["sequence"]["characters"][0]["bone_lengths"] = "own"
    refused(tmp_path, doc, "$.sequence.characters[0].bone_lengths", "state it once as $.settings.bone_lengths")


def test_unknown_fields_of_a_sequence_character_survive_a_save(tmp_path):
    """Red team: lab/roundtrip.py (sequence.characters[i]'s own fields were dropped on save)."""
    doc = two_character_doc()
    doc["sequence"]["characters"][1]["note"] = {"kept": True}
    doc["sequence"]["characters"][1]["blocks"][0]["note_block"] = "kept"
    p = load_project(write(tmp_path, doc))
    assert characters_of(p)[1].sequence_extra == {"note": {"kept": True}}
    assert characters_of(p)[0].sequence_extra == {}
    out = save_project(tmp_path / "o.sketchanim", p)
    d = json.loads(out.read_text())
    assert d["sequence"]["characters"][1] == {**doc["sequence"]["characters"][1],
                                              "blocks": d["sequence"]["characters"][1]["blocks"]}
    assert d["sequence"]["characters"][1]["note"] == {"kept": True}
    assert d["sequence"]["characters"][1]["blocks"][0]["note_block"] == "kept"
    assert load_project(out) == p
    # a lone default "A" with such a field stays in the characters form, so the field is kept
    one = two_character_doc()
    one["sequence"]["characters"] = [dict(one["sequence"]["characters"][0], note=1)]
    one["characters"] = [dict(one["characters"][0], settings={})]
    one["settings"].pop("interactions")
    q = load_project(write(tmp_path, one, "one.sketchanim"))
    assert is_several(q)
    assert json.loads(save_project(tmp_path / "one_out.sketchanim", q).read_text())["sequence"]["characters"][0]["note"] == 1
