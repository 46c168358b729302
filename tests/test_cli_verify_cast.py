"""``sketchanim verify`` of a scene of several characters: every character's sources re-hashed,
stored motion, links into its own queries, placements and retrieved-only, each problem naming
the character (``B: s2: ... changed since import``); a take two characters share checked once
and named for both; a signed project of two characters; exit 0 when all holds, 3 when not."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from _forensic import SKETCH
from _two_people import B_START_S, DISTANCE_M, FILES
from sketchanim.storage.db import Database

from sketchanim.cli import main

pytest.importorskip("sketchanim.storage.cast", reason="storage/cast.py is missing")


@pytest.fixture
def copied(mocap, tmp_path):
    """The two takes (and their ASF skeletons) copied under tmp_path and imported from there, so
    a test may change them: ``(db path, {"A": (clip id, file), "B": (clip id, file)})``."""
    from sketchanim.storage.importer import import_paths

    root = tmp_path / "mocap"
    paths = []
    for rel in FILES:
        src, dst = mocap / rel, root / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
        for asf in src.parent.glob("*.asf"):
            shutil.copy2(asf, dst.parent / asf.name)
        paths.append(dst)
    db = tmp_path / "lib.sqlite"
    with Database.open(db) as opened:
        assert import_paths(opened, paths, jobs=1, progress=False).ok
        ids = {Path(c.source).name: c.id for c in opened.clips()}
    return db, {"A": (ids[paths[0].name], paths[0]), "B": (ids[paths[1].name], paths[1])}


def _scene(clips, *, b_take="B", b_start=B_START_S, retrieved_only=False) -> dict:
    a, b = clips["A"][0], clips[b_take][0]
    return {"format": "sketchanim.sequence/1",
            "characters": [
                {"name": "A", "blocks": [{"clip_id": a, "from_frame": 0, "to_frame": 342, "start": 0.0}]},
                {"name": "B", "blocks": [{"clip_id": b, "from_frame": 0, "to_frame": 300, "start": b_start}],
                 "placements": [{"block": 0, "relative_to": {"character": "A", "distance_m": DISTANCE_M,
                                                             "facing": "toward"}}]}],
            "retrieved_only": retrieved_only}


def _verify(path, db, capsys, *extra):
    code = main(["verify", str(path), "--db", str(db), *extra])
    out = capsys.readouterr()
    assert "Traceback" not in out.out + out.err
    return code, out.out


def test_every_character_verified_then_bs_source_changed(copied, tmp_path, capsys):
    db, clips = copied
    seq = tmp_path / "scene.json"
    seq.write_text(json.dumps(_scene(clips)))
    code, out = _verify(seq, db, capsys)
    assert code == 0, out
    assert "character A: sources s1; verified" in out and "character B: sources s2; verified" in out
    # B's take changed after the import: a problem of B, named with its scene key and file
    with open(clips["B"][1], "a") as f:
        f.write("\n")
    code, out = _verify(seq, db, capsys)
    assert code == 3
    problems = [line.strip()[len("problem: "):] for line in out.splitlines() if line.strip().startswith("problem: ")]
    assert problems and all(p.startswith("B: s2: ") for p in problems), problems
    assert f"B: s2: {clips['B'][1]} changed since import" in problems[0]
    assert "character A: sources s1; verified" in out and "character B: sources s2; 1 problem" in out
    code, text = _verify(seq, db, capsys, "--json")
    v = json.loads(text)
    assert code == 3 and v["ok"] is False
    assert [c["name"] for c in v["characters"]] == ["A", "B"]
    assert v["characters"][0]["problems"] == [] and v["characters"][1]["problems"] == v["problems"]
    assert v["sources"]["s2"]["characters"] == ["B"] and v["sources"]["s2"]["file_verified"] is False
    assert v["sources"]["s1"]["verified"] is True
    # and the report states it, failures first, exit 3
    html = tmp_path / "r.html"
    assert main(["report", str(seq), "--db", str(db), "--out", str(html), "--no-render"]) == 3
    page = html.read_text(encoding="utf-8")
    assert page.index("VERIFICATION FAILED") < page.index("1. Interactions") and "B: s2: " in page


def test_a_take_both_characters_use_is_checked_once_and_names_both(copied, tmp_path, capsys):
    db, clips = copied
    seq = tmp_path / "same.json"
    seq.write_text(json.dumps(_scene(clips, b_take="A")))
    code, text = _verify(seq, db, capsys, "--json")
    v = json.loads(text)
    assert code == 0 and list(v["sources"]) == ["s1"] and v["sources"]["s1"]["characters"] == ["A", "B"]
    clips["A"][1].write_bytes(clips["A"][1].read_bytes()[:-40])  # truncated
    code, out = _verify(seq, db, capsys)
    assert code == 3
    changed = [line for line in out.splitlines() if "changed since import" in line]
    assert len(changed) == 1 and changed[0].strip().startswith("problem: A, B: s1: "), changed


def test_a_placement_whose_anchor_is_gone_is_a_problem_of_b(copied, tmp_path, capsys):
    db, clips = copied
    seq = tmp_path / "late.json"
    seq.write_text(json.dumps(_scene(clips, b_start=3.5)))  # A's take ends at 2.85 s
    code, out = _verify(seq, db, capsys)
    assert code == 3
    problem = next(line.strip() for line in out.splitlines() if line.strip().startswith("problem: "))
    assert problem.startswith("problem: B: ") and "late.json" in problem and "A" in problem, problem


def test_problems_are_attributed_by_identity_not_by_the_text(copied, tmp_path, capsys):
    """Characters "A", "B" and "A, B"; only the take "A, B" uses changes: A and B stay verified
    (red team: lab/comma_name.py; the line "A, B: s2: ..." once blamed all three)."""
    db, clips = copied
    a, b = clips["A"][0], clips["B"][0]
    doc = {"format": "sketchanim.sequence/1", "characters": [
        {"name": "A", "blocks": [{"clip_id": a, "from_frame": 0, "to_frame": 100, "start": 0.0}]},
        {"name": "B", "blocks": [{"clip_id": a, "from_frame": 0, "to_frame": 100, "start": 0.0}],
         "placements": [{"block": 0, "position": [3.0, 0.0]}]},
        {"name": "A, B", "blocks": [{"clip_id": b, "from_frame": 0, "to_frame": 100, "start": 0.0}],
         "placements": [{"block": 0, "position": [-3.0, 0.0]}]}]}
    seq = tmp_path / "comma.json"
    seq.write_text(json.dumps(doc))
    assert _verify(seq, db, capsys)[0] == 0
    with open(clips["B"][1], "a") as f:
        f.write("\n")
    code, out = _verify(seq, db, capsys)
    assert code == 3
    assert "character A: sources s1; verified" in out and "character B: sources s1; verified" in out
    assert "character A, B: sources s2; 1 problem" in out
    code, text = _verify(seq, db, capsys, "--json")
    v = json.loads(text)
    got = {c["name"]: c["problems"] for c in v["characters"]}
    assert got["A"] == [] and got["B"] == [] and got["A, B"] == v["problems"]
    assert len(v["problems"]) == 1 and v["problems"][0].startswith("A, B: s2: ")


def test_a_placement_problem_after_a_character_without_blocks_names_its_character(copied, tmp_path, capsys):
    """A character with no blocks listed first (not in the cast): a placement problem of B, named
    by its file path $.characters[2], is still B's."""
    db, clips = copied
    doc = _scene(clips, b_start=3.5)  # A's take ends at 2.85 s
    doc["characters"].insert(0, {"name": "E", "blocks": []})
    doc["characters"][2]["placements"][0]["relative_to"]["character"] = "A"
    seq = tmp_path / "late.json"
    seq.write_text(json.dumps(doc))
    code, text = _verify(seq, db, capsys, "--json")
    v = json.loads(text)
    assert code == 3 and len(v["problems"]) == 1 and "$.characters[2]" in v["problems"][0]
    got = {c["name"]: c["problems"] for c in v["characters"]}
    assert got == {"A": [], "B": v["problems"]} and v["problems"][0].startswith("B: "), v["problems"]


def test_retrieved_only_applies_to_every_character(copied, tmp_path, capsys):
    db, clips = copied
    doc = _scene(clips, retrieved_only=True)
    b = clips["B"][0]
    doc["characters"][1]["blocks"] = [{"clip_id": b, "from_frame": 0, "to_frame": 200, "start": B_START_S},
                                      {"clip_id": b, "from_frame": 240, "to_frame": 470, "start": 2.5}]
    seq = tmp_path / "ro.json"
    seq.write_text(json.dumps(doc))
    code, out = _verify(seq, db, capsys)
    assert code == 3
    problems = [line.strip() for line in out.splitlines() if line.strip().startswith("problem: ")]
    assert problems == [p for p in problems if p.startswith("problem: B: retrieved_only is set, but join block 0 -> block 1")]
    assert len(problems) == 1 and "gap" in problems[0]
    # without retrieved_only the same scene verifies
    doc["retrieved_only"] = False
    seq.write_text(json.dumps(doc))
    assert _verify(seq, db, capsys)[0] == 0


def _project(folder: Path, db, clips, *, b_link_clip=None) -> Path:
    """A signed project of two characters, each with one sketch and its query's result linked from
    its block (B's result naming ``b_link_clip``, default its own clip)."""
    from sketchanim.storage.audit import save_project_logged
    from sketchanim.storage.cast_files import Character, with_characters
    from sketchanim.storage.project import DatabaseRef, Project, blocks_from_timeline
    from sketchanim.storage.sequence import timeline_from_document

    doc = _scene(clips)
    people = []
    with Database.open(db, create=False) as opened:
        ref = DatabaseRef.of(opened)
        for c, colour in zip(doc["characters"], ("#d62728", "#1f77b4")):
            tl = timeline_from_document({"format": "sketchanim.sequence/1", "blocks": c["blocks"]}, opened)
            cid = tl.blocks[0].clip_id if c["name"] == "A" or b_link_clip is None else b_link_clip
            info = opened.clip(cid)
            result = {"clip_id": cid, "source": info.source, "frame": 100, "time": 0.83, "score": 0.9,
                      "camera": {"azimuth_deg": 0.0, "elevation_deg": 10.0}, "swap": "none"}
            blocks = [{**blocks_from_timeline(tl)[0], "query": 0, "result": 0}]
            settings = {"scene": {"placements": c["placements"]}} if "placements" in c else {}
            part = Project(sketches=(SKETCH,), queries=({"sketches": [0], "matches": {
                "format": "sketchanim.matches/1", "query_index": 0, "elapsed_ms": 1.0, "results": [result]}},),
                blocks=tuple(blocks), settings=settings)
            people.append(Character(c["name"], colour, part))
    project = with_characters(Project(database=ref), people)
    path = folder / "scene.sketchanim"
    save_project_logged(path, project)
    return path


def test_a_signed_project_of_two_characters(copied, tmp_path, capsys):
    db, clips = copied
    path = _project(tmp_path, db, clips)
    code, text = _verify(path, db, capsys, "--json")
    v = json.loads(text)
    assert [c["name"] for c in v["characters"]] == ["A", "B"] and v["audit"]["status"] == "verified"
    # every character's clips are in the signed save; the only problems are the queries asked again
    # (the recorded results are made up here, so they do not reproduce), each naming its character
    assert not [p for p in v["problems"] if "not the clip the project was saved with" in p]
    assert v["problems"] and all(p.startswith(("A: ", "B: ")) and "does not reproduce" in p for p in v["problems"])
    assert {p.split(":")[0] for p in v["problems"]} == {"A", "B"}
    # B's block linked to a result naming A's take: a problem of B, not of A
    other = tmp_path / "other"
    other.mkdir()
    path = _project(other, db, clips, b_link_clip=clips["A"][0])
    code, text = _verify(path, db, capsys, "--json")
    v = json.loads(text)
    assert code == 3
    link = [p for p in v["problems"] if "its link names result 0 of query 0" in p]
    assert len(link) == 1 and link[0].startswith(f"B: {path}: block 0: its link names result 0 of query 0, "
                                                 f"which is clip {clips['A'][0]}"), link


def test_subprocess_exit_codes_and_one_line_errors(copied, tmp_path):
    db, clips = copied
    seq = tmp_path / "scene.json"
    seq.write_text(json.dumps(_scene(clips)))
    run = subprocess.run([sys.executable, "-m", "sketchanim", "verify", str(seq), "--db", str(db)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and "character B" in run.stdout
    # an unknown anchor: the file cannot be verified at all, one line naming the JSON path
    doc = _scene(clips)
    doc["characters"][1]["placements"][0]["relative_to"]["character"] = "C"
    seq.write_text(json.dumps(doc))
    run = subprocess.run([sys.executable, "-m", "sketchanim", "verify", str(seq), "--db", str(db)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode in (1, 3) and "Traceback" not in run.stderr + run.stdout
    msg = (run.stderr + run.stdout).strip().splitlines()
    assert any("$.characters[1].placements[0].relative_to.character" in line for line in msg), msg


def test_retrieved_only_on_one_character_is_refused_by_every_command(copied, tmp_path):
    """Red team: lab/ro_char.py (characters[1].retrieved_only was accepted and ignored by verify,
    export and report): one line naming the JSON path and the scene's flag, exit 1."""
    db, clips = copied
    doc = _scene(clips)
    doc["characters"][1]["retrieved_only"] = True
    seq = tmp_path / "ro_char.json"
    seq.write_text(json.dumps(doc))
    for cmd in (["verify"], ["export", "--out", str(tmp_path / "x.glb")],
                ["report", "--no-render", "--out", str(tmp_path / "r.json")]):
        run = subprocess.run([sys.executable, "-m", "sketchanim", *cmd, str(seq), "--db", str(db)],
                             capture_output=True, text=True, timeout=300, check=False)
        text = run.stdout + run.stderr
        assert run.returncode == 1 and "Traceback" not in text, (cmd, text)
        lines = [ln for ln in text.splitlines() if "$.characters[1].retrieved_only" in ln]
        assert len(lines) == 1 and "state it once as $.retrieved_only" in lines[0], (cmd, text)
    assert not (tmp_path / "x.glb").exists() and not (tmp_path / "r.json").exists()
