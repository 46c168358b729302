"""One query path: the same query gives the same results through ``Library.query``, through
``sketchanim query --json`` and through the self-test, and the command line and the self-test
reach the engine only through ``Library.query``.

Queries: a real sketch file (six body strokes through the joints of a starter clip's frame and a
motion curve of its kicking foot, attached to that joint), and a list of two timed sketches of
one clip 1.17 s apart (a multi-pose query, Eq. 6).
"""

from __future__ import annotations

import contextlib
import io
import json

import pytest
from _sketch_docs import strokes_doc
from sketchanim.core import match as M
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.storage.library import Library

from sketchanim import cli, selftest


def _clip(starter_lib, name):
    return next(c for c in starter_lib.clips() if c.name == name)


@pytest.fixture(scope="module")
def curve_doc(starter_lib):
    kick = _clip(starter_lib, "kick")
    return strokes_doc(starter_lib.clip_positions(kick.id), 26, kick.fps, curve_joint="r_foot", attach="r_foot")


@pytest.fixture(scope="module")
def two_pose_docs(starter_lib):
    c = _clip(starter_lib, "reach_up")
    W = starter_lib.clip_positions(c.id)
    return [strokes_doc(W, 14, c.fps, time=2.0), strokes_doc(W, 49, c.fps, time=2.0 + 35 / c.fps)]


def _cli_json(path, db, top=5) -> list[dict]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = cli.main(["query", "--db", str(db), "--sketch", str(path), "--top", str(top), "--json"])
    assert rc == 0
    return [json.loads(line) for line in out.getvalue().splitlines()]


@pytest.mark.parametrize("which", ["curve", "two poses"])
def test_the_same_query_gives_the_same_results_on_every_path(which, starter_lib, starter_db, curve_doc, two_pose_docs, tmp_path):
    docs = [curve_doc] if which == "curve" else two_pose_docs
    f = tmp_path / "q.sketch.json"
    f.write_text(json.dumps(docs[0] if which == "curve" else docs))
    (printed,) = _cli_json(f, starter_db)
    query = SketchQuery.from_sketches(docs, top_k=5)
    direct = starter_lib.query(query).document()
    fresh = Library(starter_db)  # the self-test opens a library of its own
    try:
        via_selftest = selftest.answer(fresh, query).document()
    finally:
        fresh.close()
    assert len(printed["results"]) == 5
    assert printed["results"] == direct["results"] == via_selftest["results"]
    if which == "curve":
        assert printed["curves"] == direct["curves"] == {"motion": 1, "rotation": 0} and "poses" not in printed
        assert printed["results"][0]["source"] == "starter:kick"
    else:
        assert printed["poses"] == direct["poses"] == 2 and "curves" not in printed
        top = printed["results"][0]
        f1, f2 = (p["frame"] for p in top["poses"])
        # both poses, at the times asked (35 frames apart), within 0.1 s of the frames drawn
        assert top["source"] == "starter:reach_up" and f1 == top["frame"] and f2 - f1 == 35
        assert abs(f1 - 14) <= 3 and abs(f2 - 49) <= 3
    for key in ("format", "query_index"):
        assert printed[key] == direct[key] == via_selftest[key]


def test_the_command_line_and_the_selftest_go_through_library_query(starter_lib, starter_db, curve_doc, tmp_path, monkeypatch,
                                                                    capsys):
    calls = []
    real = Library.query

    def counted(self, query, *a, **k):
        calls.append(query)
        return real(self, query, *a, **k)

    monkeypatch.setattr(Library, "query", counted)
    f = tmp_path / "q.json"
    f.write_text(json.dumps(curve_doc))
    assert cli.main(["query", "--db", str(starter_db), "--sketch", str(f), "--json"]) == 0
    assert len(calls) == 1 and isinstance(calls[0], SketchQuery) and calls[0].n_curves == 1
    p = tmp_path / "p.jsonl"
    pose = SketchQuery.from_sketches([curve_doc]).anchor.pose
    line = json.dumps({"format": "sketchanim.pose2d/1", "joints": {n: list(xy) for n, xy in _joints(pose).items()}})
    p.write_text(line + "\n" + line + "\n")
    assert cli.main(["query", "--db", str(starter_db), "--poses", str(p), "--json"]) == 0
    assert len(calls) == 3 and all(isinstance(q, SketchQuery) and q.n_curves == 0 for q in calls[1:])
    detail = selftest.check_library()
    assert "ranked first" in detail and len(calls) == 5  # the self-test's query, twice
    capsys.readouterr()

    # and nothing else: with Library.query refusing, neither answers
    def refuse(self, query, *a, **k):
        raise M.MatchError("sentinel: Library.query was asked")

    monkeypatch.setattr(Library, "query", refuse)
    assert cli.main(["query", "--db", str(starter_db), "--sketch", str(f), "--json"]) == 1
    out = capsys.readouterr()
    # (the kernel cache's status line, printed when an earlier test in this process set one, is not the answer)
    err = [ln for ln in out.err.splitlines() if not ln.startswith("sketchanim: numba kernel cache")]
    assert out.out == "" and err == ["sketchanim query: query 0: sentinel: Library.query was asked"]
    with pytest.raises(M.MatchError, match="sentinel"):
        selftest.check_library()


def test_the_engine_is_called_from_one_place(monkeypatch, starter_lib, two_pose_docs, curve_doc):
    """Library.query picks the engine function in storage/query_engine.py: curves -> search_curves,
    several poses -> search_multipose, else match.search."""
    from sketchanim.storage import query_engine as qe

    seen = []
    for name, mod in (("search", qe._match), ("search_curves", qe._rerank), ("search_multipose", qe._mp)):
        real = getattr(mod, name)
        monkeypatch.setattr(mod, name, lambda *a, _n=name, _r=real, **k: (seen.append(_n), _r(*a, **k))[1])
    starter_lib.query(SketchQuery.from_sketches([curve_doc], 3))
    starter_lib.query(SketchQuery.from_sketches(two_pose_docs, 3))
    starter_lib.query(SketchQuery.from_sketches([{**curve_doc, "strokes": curve_doc["strokes"][:6]}], 3))
    assert seen == ["search_curves", "search_multipose", "search"]


def test_without_json_the_command_prints_a_table(starter_db, two_pose_docs, tmp_path, capsys):
    f = tmp_path / "two.json"
    f.write_text(json.dumps(two_pose_docs))
    assert cli.main(["query", "--db", str(starter_db), "--sketch", str(f), "--top", "3"]) == 0
    out = capsys.readouterr().out
    head, cols, *rows = out.strip().splitlines()
    assert head.startswith("query 0: 3 results in ") and head.endswith(" ms (2 key poses)")
    assert cols.split() == ["rank", "score", "clip", "name", "frame", "time", "s", "camera", "az", "/", "el", "swap",
                            "poses", "at", "frames"]
    assert len(rows) == 3 and rows[0].split()[0] == "1" and "reach_up" in rows[0]
    frame = int(rows[0].split()[4])
    assert rows[0].split()[-2:] == [f"{frame},", str(frame + 35)]  # both key poses' frames
    assert "{" not in out  # not JSON


def _joints(pose):
    from sketchanim.core.skeleton import CANONICAL_NAMES

    return {n: (float(pose.points[i, 0]), float(pose.points[i, 1]))
            for i, n in enumerate(CANONICAL_NAMES) if pose.present[i]}


def test_a_poses_stream_without_json_is_one_table_per_line(starter_db, curve_doc, tmp_path, capsys):
    pose = SketchQuery.from_sketches([curve_doc]).anchor.pose
    good = json.dumps({"format": "sketchanim.pose2d/1", "joints": {n: list(xy) for n, xy in _joints(pose).items()}})
    f = tmp_path / "p.jsonl"
    f.write_text(good + "\n\n" + '{"format": "sketchanim.pose2d/1", "joints": {"l_hand": [1, 2]}}\n')
    assert cli.main(["query", "--db", str(starter_db), "--poses", str(f), "--top", "2"]) == 1
    cap = capsys.readouterr()
    lines = cap.out.strip().splitlines()
    assert lines[0].startswith("query 0 (line 1): 2 results in ") and len(lines) == 5
    assert lines[1].split()[:2] == ["rank", "score"] and "kick" in lines[2]
    assert lines[4] == f"query 1 (line 3): not answered: {f}: line 3: query 1: the pose has no bone to match " \
                       "(need at least two connected joints)"
    assert f"sketchanim query: {f}: line 3: query 1: the pose has no bone" in cap.err and "Traceback" not in cap.err
