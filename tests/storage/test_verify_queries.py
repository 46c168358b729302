"""The queries behind a project's blocks, as ``sketchanim verify`` checks them, tried as an attacker
would: a signed project whose recorded score was raised, whose results name a clip the database
does not hold or another clip's source, whose ``curves`` count was changed, or whose link names a
result of another clip; the real command line must exit 3 naming the field, and an honest
project must verify (exit 0)."""

from __future__ import annotations

import copy
import json
import time

import pytest
from _sketch_docs import strokes_doc
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.audit import save_project_logged
from sketchanim.storage.library import Library, build_starter_database
from sketchanim.storage.project import DatabaseRef, Project, load_project, save_project

from sketchanim import cli


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """``(project document, database path, kick clip, idle clip, results)``: block 0 added from
    query 0's best result (a kick sketch with a motion curve), block 1 an idle take by hand."""
    folder = tmp_path_factory.mktemp("verify-queries")
    db = build_starter_database(folder / "starter.sqlite")
    lib = Library(db, read_only=True)
    try:
        clips = {c.name: c for c in lib.clips()}
        kick, idle = clips["kick"], clips["idle"]
        d0 = strokes_doc(lib.clip_positions(kick.id), 26, kick.fps, curve_joint="r_foot", attach="r_foot")
        o0 = lib.query(SketchQuery.from_sketches([d0], top_k=5))
    finally:
        lib.close()
    r = o0.results[0]
    lo, hi = r.window()
    b0 = Block(lo, hi, 0.0, r.fps, clip_id=r.clip_id, source=r.source, n_source_frames=r.n_frames,
               info={"match_frame": r.frame, "query": 0, "result": 0})
    b1 = Block(0, 40, b0.end + 0.3, idle.fps, clip_id=idle.id, source=idle.source, n_source_frames=idle.n_frames)
    proj = Project(sketches=(d0,), queries=({"sketches": [0], "curves": 1, "matches": o0.document(0)},),
                   database=DatabaseRef.of(db))
    path = save_project(folder / "base.sketchanim", proj.with_timeline(Timeline((b0, b1))))
    return json.loads(path.read_text(encoding="utf-8")), db, kick, idle, o0.results


def _signed(tmp_path, doc, name="p.sketchanim"):
    """``doc`` written and signed (a ``project.save`` entry in its audit log), as whoever holds
    the key can make any file verify as far as its signature goes."""
    path = tmp_path / name
    path.write_text(json.dumps(doc), encoding="utf-8")
    save_project_logged(path, load_project(path))
    return path


def _verify(path, db, capsys):
    code = cli.main(["verify", str(path), "--db", str(db)])
    out = capsys.readouterr()
    text = out.out + out.err
    assert "Traceback" not in text
    return code, text


def test_an_honest_project_verifies_and_asking_its_query_again_is_cheap(base, tmp_path, capsys):
    doc, db, *_ = base
    path = _signed(tmp_path, doc)
    _verify(path, db, capsys)  # kernels compiled and the library read once
    t0 = time.perf_counter()
    code, text = _verify(path, db, capsys)
    elapsed = time.perf_counter() - t0
    assert code == 0, text
    assert "does not reproduce" not in text
    assert elapsed < 5.0, f"sketchanim verify took {elapsed:.2f} s on the starter library"


def test_a_raised_score_does_not_reproduce(base, tmp_path, capsys):
    doc, db, _, _, results = base
    evil = copy.deepcopy(doc)
    evil["queries"][0]["matches"]["results"][0]["score"] = 0.999
    code, text = _verify(_signed(tmp_path, evil), db, capsys)
    r = results[0]
    assert code == 3
    assert (f"query 0 does not reproduce: rank 0 was clip {r.clip_id} frame {r.frame} S=0.999, "
            f"now S={r.score:.3f}") in text


def test_a_result_naming_a_clip_not_in_the_database_or_another_source_fails(base, tmp_path, capsys):
    doc, db, _, _, results = base
    evil = copy.deepcopy(doc)
    res = evil["queries"][0]["matches"]["results"]
    res[1]["clip_id"] = 999
    res[2]["source"] = "starter:walk" if results[2].source != "starter:walk" else "starter:idle"
    code, text = _verify(_signed(tmp_path, evil), db, capsys)
    assert code == 3
    assert "$.queries[0].matches.results[1]: clip 999 is not in the database" in text
    assert (f"$.queries[0].matches.results[2]: source '{res[2]['source']}' is not clip {results[2].clip_id}'s "
            f"source in") in text


def test_a_curves_count_that_is_not_its_sketches_fails(base, tmp_path, capsys):
    doc, db, *_ = base
    evil = copy.deepcopy(doc)
    evil["queries"][0]["curves"] = 3
    code, text = _verify(_signed(tmp_path, evil), db, capsys)
    assert code == 3
    assert "$.queries[0].curves: 3 curves, but its sketches hold 1 motion and rotation strokes" in text


def test_a_link_to_another_clips_result_fails(base, tmp_path, capsys):
    doc, db, kick, idle, _ = base
    evil = copy.deepcopy(doc)
    evil["sequence"]["blocks"][1].update(query=0, result=0)  # the idle block claims the kick result
    code, text = _verify(_signed(tmp_path, evil), db, capsys)
    assert code == 3
    assert f"block 1: its link names result 0 of query 0, which is clip {kick.id} (starter:kick)" in text
    assert f"not the block's clip {idle.id} (starter:idle)" in text


def test_a_library_that_changed_is_a_warning_not_a_failure(base, tmp_path, capsys):
    """A project saved against other database content: its queries are not expected to give
    the same results, and saying so is a warning (the content mismatch is stated beside it)."""
    doc, db, *_ = base
    other = copy.deepcopy(doc)
    other["database"]["sha256"] = "0" * 64
    other["queries"][0]["matches"]["results"][0]["score"] = 0.999
    code, text = _verify(_signed(tmp_path, other), db, capsys)
    assert code == 0, text
    assert "query 0 does not reproduce" in text and "the library changed since the project was saved" in text


def test_a_query_asked_for_three_results_reproduces_at_its_own_top_k(base, tmp_path, capsys):
    """The engine's ranking depends on top_k (its candidate pool grows with it): the check asks
    with the recorded answer's count, so an honest answer to top_k=3 verifies."""
    doc, db, *_ = base
    lib = Library(db, read_only=True)
    try:
        o3 = lib.query(SketchQuery.from_sketches(doc["sketches"], top_k=3))
    finally:
        lib.close()
    r = o3.results[2]
    lo, hi = r.window()
    honest = copy.deepcopy(doc)
    honest["queries"][0]["matches"] = o3.document(0)
    honest["sequence"]["blocks"][0].update(clip_id=r.clip_id, source=r.source, from_frame=lo, to_frame=hi,
                                           fps=r.fps, n_source_frames=r.n_frames, query=0, result=2)
    code, text = _verify(_signed(tmp_path, honest), db, capsys)
    assert code == 0, text
