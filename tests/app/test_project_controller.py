"""ProjectController without a window: what a project saves and restores (the query log, the
canvas's key poses, block -> query links, the forensic context), the dirty state, autosave,
recovery, and hostile files (one line naming the file and the place, nothing changed)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from sketchanim.app.controllers.forensic_controller import ForensicController
from sketchanim.app.controllers.project_controller import ProjectController, canvas_pages
from sketchanim.app.controllers.sketch_pages import SketchPages
from sketchanim.app.models.keypose_model import KeyPoseSet
from sketchanim.app.models.query_log import QueryLog
from sketchanim.app.models.sequence_model import SequenceModel
from sketchanim.app.models.sketch_model import SketchModel
from sketchanim.core.skeleton import CANONICAL
from sketchanim.core.sketchgen import generate_sketch
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.storage.db import Database
from sketchanim.storage.project import ProjectError, autosave_path, load_project, recovery_available
from sketchanim.storage.results import MatchResult, QueryOutcome


def sketch_doc(seed: int, time: float | None = None, curve: bool = False) -> dict:
    """A real sketch/1 document of the rest pose (drawn by core.sketchgen), with a motion curve."""
    g = generate_sketch(CANONICAL.rest_positions(), np.random.default_rng(seed), canvas=(800, 600))
    m = SketchModel((800, 600))
    for st in g.sketch.strokes:
        m.add_stroke(st.points)
    if curve:
        m.set_curve_mode("motion")
        m.add_stroke(np.array([[300.0, 300, 0, 0.5], [340, 280, 0.05, 0.5], [380, 300, 0.1, 0.5]]))
    if time is not None:
        m.set_time(time)
    return m.to_dict(resolve_joints=True)


def Query(docs) -> SketchQuery:
    return SketchQuery.from_sketches(list(docs))


def outcome(n: int, query: SketchQuery | None = None) -> QueryOutcome:
    rs = tuple(MatchResult(rank=i, clip_id=7 + i, source=f"/data/take{i}.bvh", name=f"take{i}", frame=10 * i,
                           time=10 * i / 30.0, score=0.9 - 0.1 * i, azimuth_deg=15.0, elevation_deg=5.0,
                           swap="none", fps=30.0, n_frames=300, stature=1.7) for i in range(n))
    return QueryOutcome(rs, 12.5, 1000, query)


class Animation:
    """What ForensicController reads of the animation panel."""

    composed = None
    frame = 0
    error = None


class Lib:
    def __init__(self, path: Path):
        self.path = path

    def db(self):
        return self.path


@pytest.fixture
def lib(tmp_path):
    p = tmp_path / "lib.sqlite"
    Database.open(p).close()
    return Lib(p)


def controller(lib, qapp=None, **kw):
    seq, log, kp = SequenceModel(), QueryLog(), KeyPoseSet()
    forensic = ForensicController(seq, Animation(), lambda: lib.path)
    seen: dict = {"view": [], "errors": [], "messages": [], "states": 0, "audit": []}
    ctl = ProjectController(sequence=seq, query_log=log, keyposes=kp, forensic=forensic, library=lambda: lib,
                            view_settings=lambda: {"top_k": 12}, apply_view_settings=seen["view"].append,
                            ask_recovery=kw.pop("ask_recovery", lambda p: pytest.fail("asked to recover")), **kw)
    ctl.error.connect(lambda m, d: seen["errors"].append(m))
    ctl.message.connect(lambda m, ms: seen["messages"].append(m))
    ctl.state_changed.connect(lambda: seen.__setitem__("states", seen["states"] + 1))
    ctl.audit_checked.connect(seen["audit"].append)
    return ctl, seen


def fill(ctl):
    """Two key poses drawn, their query answered, block 0 from its result of rank 1."""
    a, b = sketch_doc(1), sketch_doc(2, time=1.5, curve=True)
    ctl.keyposes.load_dicts([a, b])
    docs = ctl.keyposes.to_dicts(posed_only=True)
    query = ctl.keyposes.query()
    assert query.n_curves == 1 and len(query.poses) == 2
    o = outcome(3, query)
    q = ctl.query_log.record(query, o)
    r = o.results[1]
    ctl.sequence.append(r.clip_id, r.source, 0, 59, r.fps, r.frame, link=ctl.query_log.link(o, 1))
    ctl.sequence.append(99, "/data/by_hand.bvh", 0, 29, 30.0)  # a block placed by hand
    return q, docs


def test_save_writes_the_log_the_canvas_and_the_links_and_open_restores_them(qapp, lib, tmp_path):
    ctl, seen = controller(lib)
    q, docs = fill(ctl)
    ctl.keyposes.select(1)
    ctl.mark_dirty()
    assert ctl.dirty and seen["states"] == 1
    path = ctl.save(tmp_path / "case")
    assert path == tmp_path / "case.sketchanim" and not ctl.dirty and ctl.name == "case"
    doc = json.loads(path.read_text())
    assert doc["sketches"] == docs and len(doc["queries"]) == 1
    assert doc["queries"][0]["sketches"] == [0, 1] and doc["queries"][0]["curves"] == 1
    assert doc["queries"][0]["matches"]["results"][1]["clip_id"] == 8
    blocks = doc["sequence"]["blocks"]
    assert (blocks[0]["query"], blocks[0]["result"]) == (q, 1)
    assert "query" not in blocks[1] and "result" not in blocks[1]
    assert doc["settings"]["canvas"] == {"pages": ctl.keyposes.to_dicts(), "current": 1}
    assert doc["settings"]["top_k"] == 12

    other, seen2 = controller(lib)
    project = other.open(path)
    assert other.path == path and not other.dirty
    assert other.query_log.sketches == ctl.query_log.sketches
    assert other.query_log.queries == ctl.query_log.queries
    assert other.keyposes.to_dicts() == ctl.keyposes.to_dicts() and other.keyposes.current == 1
    assert other.keyposes.times == (0.0, 1.5)
    assert [(b.info.get("query"), b.info.get("result")) for b in other.sequence.blocks] == [(q, 1), (None, None)]
    assert other.sketches_of_block(0) == (q, docs)
    assert other.sketches_of_block(1) is None and other.sketches_of_block(5) is None
    assert seen2["view"] == [dict(project.settings)] and seen2["errors"] == []
    assert seen2["audit"] and "no audit log" not in seen2["audit"][0]  # the log saved beside it verifies
    # a new query after reopening names the same sketches by their stored indices
    assert other.query_log.record(Query(tuple(docs)), outcome(2)) == 1
    assert other.query_log.queries[1]["sketches"] == [0, 1]


def test_a_project_without_a_canvas_shows_its_last_query(qapp, lib, tmp_path):
    ctl, _ = controller(lib)
    _, docs = fill(ctl)
    ctl.query_log.record(Query((docs[0],)), outcome(2))  # the last query: the first pose alone
    path = ctl.save(tmp_path / "c.sketchanim")
    doc = json.loads(path.read_text())
    del doc["settings"]["canvas"]
    path.write_text(json.dumps(doc))
    pages, current = canvas_pages(load_project(path))
    assert pages == [docs[0]] and current == 0
    other, _ = controller(lib)
    other.open(path)
    assert other.keyposes.to_dicts(posed_only=True) == [docs[0]]


def test_a_canvas_page_that_cannot_be_drawn_is_reported_and_the_rest_opens(qapp, lib, tmp_path):
    ctl, _ = controller(lib)
    fill(ctl)
    path = ctl.save(tmp_path / "c.sketchanim")
    doc = json.loads(path.read_text())
    doc["settings"]["canvas"]["pages"][1]["strokes"] = "not strokes"
    path.write_text(json.dumps(doc))
    other, seen = controller(lib)
    other.open(path)
    (err,) = seen["errors"]
    assert err.startswith("c.sketchanim: settings.canvas: sketch 1") and "\n" not in err and "Traceback" not in err
    assert other.keyposes.to_dicts(posed_only=True) == []  # the canvas starts empty...
    assert len(other.query_log) == 1 and len(other.sequence) == 2  # ...everything else is there


def test_a_hostile_link_is_refused_naming_the_place_and_nothing_changes(qapp, lib, tmp_path):
    ctl, _ = controller(lib)
    fill(ctl)
    path = ctl.save(tmp_path / "c.sketchanim")
    doc = json.loads(path.read_text())
    doc["sequence"]["blocks"][0]["query"] = 7  # names no query
    path.write_text(json.dumps(doc))
    other, _ = controller(lib)
    other.keyposes.load_dicts([sketch_doc(3)])
    before = other.keyposes.to_dicts()
    with pytest.raises(ProjectError) as err:
        other.open(path)
    msg = str(err.value)
    assert "c.sketchanim" in msg and "blocks[0]" in msg and "\n" not in msg
    assert other.path is None and other.keyposes.to_dicts() == before and len(other.sequence) == 0


def test_dirty_state_autosave_and_discard(qapp, lib, tmp_path):
    clock = [0.0]
    ctl, seen = controller(lib, autosave_s=5.0)
    ctl.autosaver._clock = lambda: clock[0]
    path = ctl.save(tmp_path / "d.sketchanim")
    ctl.loading = True
    ctl.mark_dirty()  # a project being put in place is not an edit
    assert not ctl.dirty
    ctl.loading = False
    ctl.mark_dirty()
    ctl.mark_dirty()
    assert ctl.dirty and seen["states"] == 2  # clean after the save, dirty once
    clock[0] = 6.0
    ctl.autosave_tick(busy=True)  # the person waits for a query: put off once...
    assert not autosave_path(path).exists()
    ctl.autosave_tick(busy=True)  # ...never twice in a row
    assert autosave_path(path).is_file() and recovery_available(path)
    ctl.discard_changes()  # Discard on quit: nothing is left to be taken for a crash
    assert not ctl.dirty and not autosave_path(path).exists() and not recovery_available(path)


def test_recovery_asks_and_a_recovered_project_is_dirty(qapp, lib, tmp_path):
    ctl, _ = controller(lib)
    path = ctl.save(tmp_path / "r.sketchanim")
    fill(ctl)
    ctl.mark_dirty()
    assert ctl.autosaver.save_now() is not None
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns - 10**9))  # the autosave is the newer
    asked = []
    other, _ = controller(lib, ask_recovery=lambda p: asked.append(p) or True)
    other.open(path)
    assert asked == [path] and other.dirty and len(other.sequence) == 2 and len(other.query_log) == 1
    other.new()
    assert other.path is None and not other.dirty and len(other.sequence) == 0
    assert len(other.query_log) == 0 and other.keyposes.to_dicts(posed_only=True) == []
    assert not autosave_path(path).exists()  # New dropped the recovered changes


def test_save_without_a_file_asks_for_one(qapp, lib):
    ctl, _ = controller(lib)
    with pytest.raises(ValueError, match="no file yet"):
        ctl.save()


def test_picking_a_block_shows_the_sketches_that_found_it(qapp, lib, tmp_path):
    ctl, _ = controller(lib)
    q, docs = fill(ctl)
    pages = SketchPages(ctl.keyposes, ctl)
    said, back = [], []
    pages.message.connect(lambda m, ms: said.append(m))
    pages.can_go_back.connect(back.append)
    assert pages.show_block(0) and said[-1] == f"Block 1 was found by query {q}: the sketch shown"
    mine = [sketch_doc(5)]
    ctl.keyposes.load_dicts(mine)
    assert pages.show_block(0) and ctl.keyposes.to_dicts(posed_only=True) == docs and back == [True]
    assert not ctl.dirty  # shown, not drawn
    assert not pages.show_block(1)  # placed by hand: nothing to show
    pages.back()
    assert ctl.keyposes.to_dicts(posed_only=True) == [dict(mine[0], time=0.0)] and back == [True, False]
    # a stored sketch that cannot be drawn: one line, the pages stay as they are
    ctl.query_log.load([{"format": "sketchanim.sketch/1", "canvas": [800, 600], "strokes": "bad"}],
                       [{"sketches": [0], "curves": 0, "matches": ctl.query_log.queries[0]["matches"]}])
    before = ctl.keyposes.to_dicts()
    assert pages.show_block(0)
    assert said[-1].startswith(f"Block 1: the sketch of query {q} cannot be shown: ") and "\n" not in said[-1]
    assert ctl.keyposes.to_dicts() == before and pages.stashed is None
    ctl.new()
    assert back[-1] is False
