"""How a block was found: ``blocks[].query`` / ``blocks[].result`` and ``queries[i].curves`` of a
project, written from a block's ``info``, read back into it (reopen, save, undo), and hostile
values refused by their JSON path, by the real reader and the real command line."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest

from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.project import (
    Project,
    ProjectError,
    RecordingHistory,
    load_project,
    save_project,
)

SKETCH = {"format": "sketchanim.sketch/1", "canvas": [1200, 900], "strokes": [
    {"role": "spine", "points": [[600, 300, 0.0, 1.0], [600, 500, 0.2, 1.0]]},
    {"role": "motion", "points": [[700, 400], [760, 380]], "joint": "r_hand"}]}


def _matches(n: int, qi: int = 0) -> dict:
    return {"format": "sketchanim.matches/1", "query_index": qi, "elapsed_ms": 3.0,
            "results": [{"clip_id": 2, "source": "starter:walk", "frame": 10 + k, "score": 0.9 - 0.1 * k}
                        for k in range(n)]}


QUERIES = ({"sketches": [0], "curves": 1, "matches": _matches(3)},
           {"sketches": [0, 1], "curves": 0, "matches": _matches(2, 1)})


def _linked(q: int | None, r: int | None, start: float = 0.0) -> Block:
    info = {"match_frame": 12}
    if q is not None:
        info.update(query=q, result=r)
    return Block(0, 40, start, 30.0, clip_id=2, source="starter:walk", n_source_frames=79, info=info)


def _project() -> tuple[Project, RecordingHistory]:
    h = RecordingHistory()
    h.do("add", _linked(0, 2))
    h.do("add", _linked(None, None, 2.0))  # placed by hand
    h.do("add", _linked(1, 1, 4.0))
    h.undo()
    h.redo()
    base = Project(sketches=(SKETCH, SKETCH), queries=QUERIES)
    return base.with_timeline(h.current, h.edits), h


def test_links_are_written_as_block_fields_and_survive_reopen_save_and_undo(tmp_path):
    proj, h = _project()
    path = save_project(tmp_path / "p.sketchanim", proj)
    doc = json.loads(path.read_text(encoding="utf-8"))
    blocks = doc["sequence"]["blocks"]
    assert [(b.get("query"), b.get("result")) for b in blocks] == [(0, 2), (None, None), (1, 1)]
    assert "query" not in blocks[1] and "result" not in blocks[1]
    assert [q["curves"] for q in doc["queries"]] == [1, 0]

    back = load_project(path)
    tl = back.timeline(str(path))
    assert [(b.info.get("query"), b.info.get("result")) for b in tl.blocks] == [(0, 2), (None, None), (1, 1)]
    assert [q["curves"] for q in back.queries] == [1, 0]
    # The edit log replays to the same links, undo states included.
    hist = back.history(str(path))
    assert [dict(b.info) for b in hist.current.blocks] == [dict(b.info) for b in h.current.blocks]
    hist.undo()
    assert [(b.info.get("query"), b.info.get("result")) for b in hist.current.blocks] == [(0, 2), (None, None)]
    hist.redo()
    # Saving what was read (its replayed timeline and log) gives the same bytes.
    replayed = back.history(str(path))
    again = save_project(tmp_path / "again.sketchanim", back.with_timeline(replayed.current, replayed.edits))
    assert again.read_bytes() == path.read_bytes()


def test_float_links_are_normalised_to_ints(tmp_path):
    proj, _ = _project()
    doc = copy.deepcopy(proj.to_dict())
    doc["sequence"]["blocks"][0].update(query=0.0, result=2.0)
    back = Project.from_dict(doc)
    assert back.blocks[0]["query"] == 0 and type(back.blocks[0]["query"]) is int
    assert type(back.timeline().blocks[0].info["result"]) is int


def test_old_projects_without_links_round_trip_byte_identically(tmp_path):
    old = {"format": "sketchanim.project/1", "software": {"name": "sketchanim", "version": "0.1.0"},
           "sketches": [SKETCH], "queries": [{"sketches": [0], "matches": _matches(2)}],
           "sequence": {"format": "sketchanim.sequence/1", "blocks": [
               {"clip_id": 2, "source": "starter:walk", "from_frame": 0, "to_frame": 40, "start": 0.0,
                "fps": 30.0, "n_source_frames": 79, "match_frame": 12}], "retrieved_only": False},
           "edits": [], "settings": {}}
    p = tmp_path / "old.sketchanim"
    save_project(p, Project.from_dict(old))
    first = p.read_bytes()
    back = load_project(p)
    assert "curves" not in back.queries[0] and "query" not in back.blocks[0]
    save_project(p, back)
    assert p.read_bytes() == first
    save_project(p, load_project(p).with_timeline(load_project(p).timeline()))
    assert p.read_bytes() == first


HOSTILE = [
    # (where, value, JSON path named, reason)
    (("sequence", 0, "query"), "0", r"\$\.sequence\.blocks\[0\]\.query: must be an integer", None),
    (("sequence", 0, "query"), True, r"\$\.sequence\.blocks\[0\]\.query: must be an integer", None),
    (("sequence", 0, "query"), -1, r"\$\.sequence\.blocks\[0\]\.query: must be >= 0", None),
    (("sequence", 0, "query"), 2, r"\$\.sequence\.blocks\[0\]\.query: query index 2 is out of range "
                                  r"\(the project has 2 queries\)", None),
    (("sequence", 0, "query"), 10**400, r"\$\.sequence\.blocks\[0\]\.query: must be <= 1,000,000,000", None),
    (("sequence", 0, "result"), 3, r"\$\.sequence\.blocks\[0\]\.result: result 3 is out of range "
                                   r"\(query 0 has 3 results\)", None),
    (("sequence", 0, "result"), 0.5, r"\$\.sequence\.blocks\[0\]\.result: must be an integer", None),
    (("sequence", 0, "result"), [1], r"\$\.sequence\.blocks\[0\]\.result: must be an integer", None),
    (("sequence", 2, "result"), None, r"\$\.sequence\.blocks\[2\]\.result: must be an integer", None),
    (("queries", 0, "curves"), -2, r"\$\.queries\[0\]\.curves: must be >= 0", None),
    (("queries", 1, "curves"), "1", r"\$\.queries\[1\]\.curves: must be an integer", None),
]


def _hostile_doc(where, value):
    proj, _ = _project()
    doc = copy.deepcopy(proj.to_dict())
    part, i, key = where
    target = doc["sequence"]["blocks"][i] if part == "sequence" else doc["queries"][i]
    target[key] = value
    return doc


@pytest.mark.parametrize("where,value,message,_", HOSTILE)
def test_hostile_links_are_refused_by_their_json_path(tmp_path, where, value, message, _):
    doc = _hostile_doc(where, value)
    with pytest.raises(ProjectError, match=message):
        Project.from_dict(doc, "evil.sketchanim")


def test_a_link_without_its_pair_or_to_an_unanswered_query_is_refused():
    proj, _ = _project()
    doc = copy.deepcopy(proj.to_dict())
    del doc["sequence"]["blocks"][0]["result"]
    with pytest.raises(ProjectError, match=r"\$\.sequence\.blocks\[0\]\.result: missing: a block found by a query "
                                           r"names both query and result \(query is 0\)"):
        Project.from_dict(doc)
    doc = copy.deepcopy(proj.to_dict())
    doc["queries"][1]["matches"] = None
    with pytest.raises(ProjectError, match=r"\$\.sequence\.blocks\[2\]\.result: result 1 is out of range "
                                           r"\(query 1 has no answer\)"):
        Project.from_dict(doc)


def test_hostile_links_inside_the_edit_log_are_refused_on_reading():
    proj, _ = _project()
    doc = copy.deepcopy(proj.to_dict())
    # The block the first "add" logged now points at a query the project lacks: an undo would
    # otherwise bring back a block whose next save could not be opened.
    doc["edits"][0]["params"]["args"][0]["sketchanim.block"]["query"] = 7
    with pytest.raises(ProjectError, match=r"\$\.edits\[0\]\.params\.args\[0\]\.sketchanim\.block\.query: "
                                           r"query index 7 is out of range"):
        Project.from_dict(doc)
    doc = copy.deepcopy(proj.to_dict())
    doc["edits"].append({"op": "push", "params": {"args": [{"sketchanim.timeline": {"blocks": [
        dict(doc["sequence"]["blocks"][0], result="x")]}}]}})
    with pytest.raises(ProjectError, match=r"\$\.edits\[5\]\.params\.args\[0\]\.sketchanim\.timeline\.blocks\[0\]"
                                           r"\.result: must be an integer"):
        Project.from_dict(doc)


def test_with_timeline_refuses_a_link_to_a_query_the_project_lacks():
    tl = Timeline((_linked(5, 0),))
    with pytest.raises(ProjectError, match=r"<project>: \$\.sequence\.blocks\[0\]\.query: query index 5 is out of range "
                                           r"\(the project has 0 queries\)"):
        Project().with_timeline(tl)
    h = RecordingHistory()
    h.do("add", _linked(0, 0))
    h.do("remove", 0)
    with pytest.raises(ProjectError, match=r"\$\.edits\[0\]\.params\.args\[0\]\.sketchanim\.block\.query"):
        Project().with_timeline(h.current, h.edits)


def test_the_command_line_names_the_bad_link_in_one_line(tmp_path):
    doc = _hostile_doc(("sequence", 0, "result"), 99)
    p = tmp_path / "evil.sketchanim"
    p.write_text(json.dumps(doc), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "sketchanim", "export", str(p), "--db", str(tmp_path / "none.sqlite"),
                           "--out", str(tmp_path / "out.bvh")], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert "$.sequence.blocks[0].result: result 99 is out of range (query 0 has 3 results)" in proc.stderr
    assert not (tmp_path / "out.bvh").exists()
