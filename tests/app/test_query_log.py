"""QueryLog: equal sketches stored once, query indices, block links, and a project round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sketchanim.app.models.query_log import QueryLog, QueryLogError
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.storage.results import MatchResult, QueryOutcome


def Query(docs) -> SketchQuery:
    """The real query of sketch documents (several: a multi-pose query)."""
    return SketchQuery.from_sketches(list(docs))


def sketch_doc(seed: int, time: float | None = None, curve: bool = False) -> dict:
    """A real sketch/1 document of the rest pose (drawn by core.sketchgen)."""
    from sketchanim.app.models.sketch_model import SketchModel
    from sketchanim.core.skeleton import CANONICAL
    from sketchanim.core.sketchgen import generate_sketch

    g = generate_sketch(CANONICAL.rest_positions(), np.random.default_rng(seed), canvas=(800, 600))
    m = SketchModel((800, 600))
    for s in g.sketch.strokes:
        m.add_stroke(s.points)
    if curve:
        m.set_curve_mode("motion")
        m.add_stroke(np.array([[300.0, 300, 0, 0.5], [340, 280, 0.05, 0.5], [380, 300, 0.1, 0.5]]))
    if time is not None:
        m.set_time(time)
    return m.to_dict(resolve_joints=True)


def outcome(n: int = 3, top: float = 0.9, query: SketchQuery | None = None) -> QueryOutcome:
    rs = tuple(MatchResult(rank=i, clip_id=7 + i, source=f"/data/take{i}.bvh", name=f"take{i}", frame=10 * i,
                           time=10 * i / 30.0, score=top - 0.1 * i, azimuth_deg=15.0, elevation_deg=5.0,
                           swap="none", fps=30.0, n_frames=300, stature=1.7) for i in range(n))
    return QueryOutcome(rs, 12.5, 1000, query)


def test_equal_sketches_are_stored_once_and_queries_name_them():
    a, b = sketch_doc(1, time=0.0), sketch_doc(2, time=1.5, curve=True)
    log = QueryLog()
    two = Query((a, b))
    assert two.n_curves == 1
    o1, o2, o3 = outcome(), outcome(2), outcome(1, query=two)
    assert log.record(Query((a,)), o1) == 0
    # the same drawing again (a copy, with its keys in another order): stored once
    again = dict(reversed(list(json.loads(json.dumps(a)).items())))
    assert log.record(Query((again,)), o2) == 1
    assert log.record(two, o3) == 2
    assert len(log.sketches) == 2 and log.sketches[0] == a and log.sketches[1] == b
    assert [q["sketches"] for q in log.queries] == [[0], [0], [0, 1]]
    assert [q["curves"] for q in log.queries] == [0, 0, 1]
    assert [q["matches"]["query_index"] for q in log.queries] == [0, 1, 2]
    assert log.queries[2]["matches"] == o3.document(2) and log.queries[2]["matches"]["poses"] == 2
    # recording the same answer twice is one query
    assert log.record(Query((a,)), o1) == 0 and len(log) == 3
    assert log.sketches_of(2) == [a, b]
    # what the log hands out is a copy: changing it changes nothing stored
    log.sketches_of(0)[0]["strokes"].clear()
    log.queries[0]["sketches"].append(5)
    assert log.sketches[0] == a and log.queries[0]["sketches"] == [0]


def test_link_names_the_query_and_rank_and_refuses_the_unknown():
    log = QueryLog()
    o = outcome(3)
    log.record(Query((sketch_doc(1),)), outcome(1))
    log.record(Query((sketch_doc(3),)), o)
    assert log.link(o, 2) == {"query": 1, "result": 2}
    with pytest.raises(QueryLogError, match="no result of rank 3"):
        log.link(o, 3)
    with pytest.raises(QueryLogError, match="no result of rank -1"):
        log.link(o, -1)
    with pytest.raises(QueryLogError, match="not recorded"):
        log.link(outcome(3), 0)  # an equal answer, but not the one recorded
    with pytest.raises(QueryLogError, match="there is no query 2"):
        log.sketches_of(2)


def test_a_value_that_cannot_be_saved_stores_nothing():
    log = QueryLog()
    q = Query((sketch_doc(1),))
    with pytest.raises(ValueError):
        log.record(q, QueryOutcome(outcome().results, float("nan"), 10, q))
    assert log.sketches == () and log.queries == ()


def test_project_round_trip_and_clear(tmp_path):
    from sketchanim.storage.project import Project, load_project, save_project

    a, b = sketch_doc(1, time=0.0), sketch_doc(2, time=1.5, curve=True)
    log = QueryLog()
    log.record(Query((a,)), outcome(2))
    o = outcome(3)
    log.record(Query((a, b)), o)
    path = tmp_path / "p.sketchanim"
    save_project(path, Project(sketches=log.sketches, queries=log.queries))
    back = load_project(path)  # Project.from_dict's validation of sketches and queries
    assert back.sketches == log.sketches and back.queries == log.queries

    again = QueryLog()
    again.load(back.sketches, back.queries)
    assert again.sketches == log.sketches and again.queries == log.queries
    assert again.sketches_of(1) == [a, b]
    # a sketch queried again after the reopen keeps its index; the next query follows the old ones
    assert again.record(Query((b,)), outcome(1)) == 2 and again.queries[2]["sketches"] == [1]
    with pytest.raises(QueryLogError, match="not recorded"):
        again.link(o, 0)  # answers of the earlier run are links already stored in the blocks
    again.clear()
    assert again.sketches == () and again.queries == () and len(again) == 0


def test_an_equal_answer_is_the_entry_already_there_even_after_a_reopen(tmp_path):
    """Reopening a project asks its restored canvas again: the same sketches answered with the
    same results (in another time) are the query already logged, and its results link to it."""
    from sketchanim.storage.project import Project, load_project, save_project

    a, b = sketch_doc(1, time=0.0), sketch_doc(2, time=1.5, curve=True)
    log = QueryLog()
    assert log.record(Query((a,)), outcome(3)) == 0
    assert log.record(Query((a, b)), outcome(2)) == 1
    path = tmp_path / "p.sketchanim"
    for _reopen in range(2):
        save_project(path, Project(sketches=log.sketches, queries=log.queries))
        back = load_project(path)
        log = QueryLog()
        log.load(back.sketches, back.queries)
        before = log.queries
        again = QueryOutcome(outcome(3).results, 99.75, 1000)  # another run: only the time differs
        assert log.record(Query((json.loads(json.dumps(a)),)), again) == 0
        assert log.queries == before and len(log.sketches) == 2
        assert log.link(again, 2) == {"query": 0, "result": 2}
        # the multi-pose query too (the entry with both sketches and the curve)
        two = QueryOutcome(outcome(2).results, 1.0, 1000)
        assert log.record(Query((a, b)), two) == 1 and log.link(two, 1) == {"query": 1, "result": 1}
        assert log.queries == before
    # another answer to the same sketch (other results, or other scores) is a new query
    other = QueryOutcome(outcome(3, top=0.8).results, 12.5, 1000)
    assert log.record(Query((a,)), other) == 2 and log.queries[2]["sketches"] == [0]
    # the same results for another sketch are another query as well
    assert log.record(Query((b,)), outcome(3)) == 3 and log.queries[3]["sketches"] == [1]
    assert log.record(Query((b,)), QueryOutcome(outcome(3).results, 0.5, 1000)) == 3 and len(log) == 4


def test_load_refuses_indices_out_of_range_and_keeps_what_it_had():
    log = QueryLog()
    log.record(Query((sketch_doc(1),)), outcome())
    before = (log.sketches, log.queries)
    with pytest.raises(QueryLogError, match=r"queries\[0\]\.sketches\[1\]: sketch index 1 is out of range"):
        log.load([sketch_doc(2)], [{"sketches": [0, 1], "matches": None}])
    with pytest.raises(QueryLogError, match=r"queries\[0\]\.sketches\[0\]: sketch index True"):
        log.load([sketch_doc(2)], [{"sketches": [True], "matches": None}])
    assert (log.sketches, log.queries) == before


def test_query_log_imports_no_qt():
    import subprocess
    import sys

    code = ("import sys, sketchanim.app.models.query_log; "
            "print(any(m.startswith('PyQt') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
