"""Sequence files: validation naming file and JSON path, resolution against the database,
round trips, project files, composition and provenance."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sketchanim.core.compose import KINDS
from sketchanim.core.timeline import RetrievedOnlyError
from sketchanim.storage.db import Database
from sketchanim.storage.sequence import (
    SequenceError,
    compose_sequence,
    load_timeline,
    provenance,
    read_sequence,
    timeline_from_document,
    timeline_to_document,
    write_sequence,
)

FILES = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/16/16_15.amc")


@pytest.fixture(scope="module")
def db(mocap, tmp_path_factory):
    from sketchanim.storage.importer import import_paths

    path = tmp_path_factory.mktemp("seqdb") / "lib.sqlite"
    d = Database.open(path)
    report = import_paths(d, [mocap / f for f in FILES], jobs=1, progress=False)
    assert report.ok and len(report.imported) == 2
    yield d
    d.close()


def _ids(db):
    return {c.source.rsplit("/", 1)[-1]: c for c in db.clips()}


def seq(*blocks, retrieved_only=False) -> dict:
    return {"format": "sketchanim.sequence/1", "blocks": list(blocks), "retrieved_only": retrieved_only}


def test_resolves_by_clip_id_and_by_source(db):
    walk, other = _ids(db)["02_01.amc"], _ids(db)["16_15.amc"]
    doc = seq(
        {"clip_id": walk.id, "from_frame": 10, "to_frame": 130, "start": 0.0},
        {"source": other.source, "from_frame": 0, "to_frame": 99, "start": 0.9, "duration": 1.5, "yaw_deg": 90.0},
    )
    tl = timeline_from_document(doc, db, "s.json")
    a, b = tl.blocks
    assert (a.clip_id, a.source, a.fps, a.n_source_frames) == (walk.id, walk.source, 120.0, walk.n_frames)
    assert (b.clip_id, b.duration, b.yaw_deg) == (other.id, 1.5, 90.0)
    back = timeline_to_document(tl)
    assert back["blocks"][1] == {"clip_id": other.id, "source": other.source, "from_frame": 0, "to_frame": 99,
                                 "start": 0.9, "duration": 1.5, "yaw_deg": 90.0}
    assert timeline_from_document(back, db) == tl
    # Fields the format does not define ride along in the block's info, and are written back.
    doc["blocks"][0]["match"] = {"frame": 60, "score": 0.9}
    tl = timeline_from_document(doc, db, "s.json")
    assert tl[0].info == {"match": {"frame": 60, "score": 0.9}}
    assert timeline_to_document(tl)["blocks"][0]["match"] == {"frame": 60, "score": 0.9}
    assert "match" not in timeline_to_document(tl, include_info=False)["blocks"][0]
    assert timeline_from_document(timeline_to_document(tl), db) == tl


@pytest.mark.parametrize(
    "block,pointer,message",
    [
        ({"clip_id": 999, "from_frame": 0, "to_frame": 5, "start": 0}, "$.blocks[0].clip_id", "no clip 999"),
        ({"source": "nowhere.bvh", "from_frame": 0, "to_frame": 5, "start": 0}, "$.blocks[0].source", "no clip imported from 'nowhere.bvh'"),
        ({"clip_id": 1, "from_frame": 0, "to_frame": 5000, "start": 0}, "$.blocks[0].to_frame", "is 5000, past the last frame"),
        ({"clip_id": 1, "from_frame": 9, "to_frame": 5, "start": 0}, "$.blocks[0].to_frame", "must be >= from_frame"),
        ({"clip_id": 1, "from_frame": 0, "to_frame": 5}, "$.blocks[0].start", "missing"),
        ({"from_frame": 0, "to_frame": 5, "start": 0}, "$.blocks[0]", "needs a clip_id or a source"),
        ({"clip_id": 1, "from_frame": 0, "to_frame": 5, "start": 0, "duration": -2}, "$.blocks[0].duration", "must be > 0"),
    ],
)
def test_bad_blocks_are_named(db, block, pointer, message):
    with pytest.raises(SequenceError) as e:
        timeline_from_document(seq(block), db, "my.json")
    assert e.value.file == "my.json" and e.value.pointer == pointer and message in e.value.reason
    assert str(e.value).startswith(f"my.json: {pointer}: ")


def test_clip_id_and_source_must_agree(db):
    walk, other = _ids(db)["02_01.amc"], _ids(db)["16_15.amc"]
    with pytest.raises(SequenceError, match=rf"\$\.blocks\[0\]: clip_id {walk.id} is .*02_01.amc.*but source names .*16_15"):
        timeline_from_document(seq({"clip_id": walk.id, "source": other.source, "from_frame": 0, "to_frame": 5, "start": 0}), db, "f")
    with pytest.raises(SequenceError, match=r"\$\.blocks: the sequence has no blocks"):
        timeline_from_document(seq(), db, "f")


def test_read_sequence_errors(tmp_path):
    p = tmp_path / "s.json"
    p.write_text("{not json")
    with pytest.raises(SequenceError, match=r"s\.json: line 1, column 2: not valid JSON"):
        read_sequence(p)
    p.write_text(json.dumps({"blocks": []}))
    with pytest.raises(SequenceError, match=r"s\.json: \$\.format: missing"):
        read_sequence(p)
    p.write_text(json.dumps({"format": "sketchanim.sequence/2", "blocks": []}))
    with pytest.raises(SequenceError, match=r"\$\.format: is 'sketchanim.sequence/2'"):
        read_sequence(p)
    p.write_text(json.dumps(seq({"clip_id": "x", "from_frame": 0, "to_frame": 1, "start": 0})))
    with pytest.raises(SequenceError, match=r"\$\.blocks\[0\]\.clip_id: must be an integer"):
        read_sequence(p)


def test_write_and_load_sequence_and_project(db, tmp_path):
    from sketchanim.storage.project import DatabaseRef, Project, save_project

    walk = _ids(db)["02_01.amc"]
    tl = timeline_from_document(seq({"clip_id": walk.id, "from_frame": 0, "to_frame": 59, "start": 0.0}), db)
    p = write_sequence(tmp_path / "out.json", tl)
    assert load_timeline(p, db) == tl
    proj = Project(blocks=tuple(timeline_to_document(tl)["blocks"]), database=DatabaseRef.of(db))
    pp = save_project(tmp_path / "p.sketchanim", proj)
    assert load_timeline(pp, db) == tl
    bad = Project(blocks=({"clip_id": 999, "from_frame": 0, "to_frame": 5, "start": 0.0},))
    bp = save_project(tmp_path / "bad.sketchanim", bad)
    with pytest.raises(SequenceError, match=r"bad\.sketchanim: \$\.sequence\.blocks\[0\]\.clip_id: no clip 999"):
        load_timeline(bp, db)


def test_compose_and_provenance(db):
    walk, other = _ids(db)["02_01.amc"], _ids(db)["16_15.amc"]
    doc = seq(
        {"clip_id": walk.id, "from_frame": 100, "to_frame": 219, "start": 0.0},
        {"clip_id": other.id, "from_frame": 50, "to_frame": 169, "start": 0.75},
    )
    comp = compose_sequence(timeline_from_document(doc, db), db)
    assert comp.n_frames == 120 + 120 - 30
    prov = provenance(comp, db)
    assert prov["format"] == "sketchanim.provenance/1" and prov["software"]["name"] == "sketchanim"
    assert prov["database"]["path"] == str(db.path) and len(prov["database"]["sha256"]) == 64
    assert prov["sources"]["s1"] == {"path": walk.source, "sha256": walk.sha256, "clip_id": walk.id}
    assert prov["sources"]["s2"]["sha256"] == other.sha256
    assert [e["kind"] for e in prov["per_frame"]].count("blend") == 30
    assert np.all(comp.provenance.kind[:90] == KINDS.index("retrieved"))
    json.dumps(prov)
    with pytest.raises(RetrievedOnlyError, match="join block 0 -> block 1"):
        compose_sequence(timeline_from_document(dict(doc, retrieved_only=True), db), db)
