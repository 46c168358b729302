"""The queries behind a project's blocks, as ``sketchanim verify`` checks them, tried as an attacker
would: a signed project whose recorded score was raised, whose results name a clip the database
does not hold or another clip's source, whose ``curves`` count was changed, or whose link names a
result of another clip, or whose ``database.sha256`` was rewritten and the project re-signed so
that a forged score would read as a changed library; the real command line must exit 3 naming the
field, and an honest project must verify (exit 0), also after its library grew (a warning)."""

from __future__ import annotations

import copy
import hashlib
import json
import shutil
import time

import pytest
from _sketch_docs import strokes_doc
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.audit import AuditLog, audit_path, read_entries, save_project_logged, with_audit_anchor
from sketchanim.storage.db import Database
from sketchanim.storage.library import Library, build_starter_database
from sketchanim.storage.project import DatabaseRef, Project, database_sha256, load_project, save_project
from sketchanim.storage.starter import starter_clip
from sketchanim.storage.verify import project_clip_identities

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
    doc = json.loads(path.read_text(encoding="utf-8"))
    doc["database"]["path"] = str(db)  # absolute: the copies are written in other folders
    return doc, db, kick, idle, o0.results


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


def _grown(tmp_path, db):
    """A copy of ``db`` with one more clip (a copy of the kick take under another source): the
    library an honest user has after an import, whose content identity differs."""
    grown = tmp_path / "grown.sqlite"
    shutil.copyfile(db, grown)
    with Database.open(grown, create=False) as d:
        d.add_clip(starter_clip("kick"), sha256="e" * 64, path="starter:kick_copy", name="kick_copy",
                   library="starter", licence="test")
    return grown


def _old_format_save(path, project):
    """``project`` saved and logged as a save entry written before saves recorded the database
    identity: ``{"sha256", "path", "clips"}`` without ``database_sha256``, signed by the key."""
    log = AuditLog.open(audit_path(path))
    saved = save_project(path, with_audit_anchor(project, log))
    params = {"sha256": hashlib.sha256(saved.read_bytes()).hexdigest(), "path": saved.name,
              "clips": project_clip_identities(project)}
    log.append("project.save", params)
    return saved


def test_a_re_signed_project_whose_database_sha256_and_score_were_rewritten_fails(base, tmp_path, capsys):
    """The attacker raises a score, rewrites ``database.sha256`` so that the non-reproduction
    would read as a changed library, and re-signs: the signed save records the database's real
    identity, so the score that does not reproduce is a problem (exit 3)."""
    doc, db, _, _, results = base
    evil = copy.deepcopy(doc)
    evil["database"]["sha256"] = "0" * 64
    evil["queries"][0]["matches"]["results"][0]["score"] = 0.999
    path = _signed(tmp_path, evil)
    entry = read_entries(audit_path(path))[-1]
    assert entry["params"]["database_sha256"] == doc["database"]["sha256"] != "0" * 64
    assert json.loads(path.read_text())["database"]["sha256"] == doc["database"]["sha256"]
    code, text = _verify(path, db, capsys)
    assert code == 3, text
    assert f"query 0 does not reproduce: rank 0 was clip {results[0].clip_id} frame {results[0].frame} S=0.999" in text
    assert "the database content the project was saved with" in text
    assert "the library changed" not in text


def test_a_save_entry_whose_database_identity_is_not_the_projects_fails(base, tmp_path, capsys):
    """A save entry written with the key by hand, binding the file, but recording another
    database identity than the project states: a problem naming the field."""
    doc, db, *_ = base
    evil = copy.deepcopy(doc)
    evil["database"]["sha256"] = "0" * 64
    evil["queries"][0]["matches"]["results"][0]["score"] = 0.999
    path = tmp_path / "p.sketchanim"
    log = AuditLog.open(audit_path(path))
    path.write_text(json.dumps(evil), encoding="utf-8")
    project = load_project(path)
    saved = save_project(path, with_audit_anchor(project, log))
    log.append("project.save", {"sha256": hashlib.sha256(saved.read_bytes()).hexdigest(), "path": saved.name,
                                "clips": project_clip_identities(project),
                                "database_sha256": doc["database"]["sha256"]})
    code, text = _verify(path, db, capsys)
    assert code == 3, text
    assert (f"$.database.sha256: the project's database sha256 was changed after its last signed save (the project "
            f"states {'0' * 16}…, the save signed in p.sketchanim.audit.jsonl recorded "
            f"{doc['database']['sha256'][:16]}…)") in text
    assert "query 0 does not reproduce" in text and "the database content the project was saved with" in text


def test_a_save_that_recorded_no_database_identity_does_not_excuse_a_forged_score(base, tmp_path, capsys):
    """A project re-signed naming a database that cannot be read (its signed save records
    None), then verified on the real one: a score that does not reproduce is a problem."""
    doc, db, *_ = base
    evil = copy.deepcopy(doc)
    evil["database"].update(path=str(tmp_path / "gone.sqlite"), sha256="0" * 64)
    evil["queries"][0]["matches"]["results"][0]["score"] = 0.999
    path = _signed(tmp_path, evil)
    assert read_entries(audit_path(path))[-1]["params"]["database_sha256"] is None
    assert json.loads(path.read_text())["database"].get("sha256") is None
    code, text = _verify(path, db, capsys)
    assert code == 3, text
    assert "query 0 does not reproduce" in text
    assert "the last signed save recorded no database identity" in text


def test_a_library_that_changed_since_the_signed_save_is_a_warning_not_a_failure(base, tmp_path, capsys):
    """An honest project signed against the starter library, verified on that library after an
    import: its query is not expected to give the same results, and saying so is a warning."""
    doc, db, _, _, results = base
    honest = copy.deepcopy(doc)
    r = results[1]  # the second block is the second result: the added kick copy ties the first
    lo, hi = r.window()
    honest["sequence"]["blocks"][1].update(clip_id=r.clip_id, source=r.source, from_frame=lo, to_frame=hi,
                                           fps=r.fps, n_source_frames=r.n_frames, query=0, result=1)
    path = _signed(tmp_path, honest)
    code, text = _verify(path, db, capsys)
    assert code == 0 and "does not reproduce" not in text, text
    grown = _grown(tmp_path, db)
    assert database_sha256(grown) != doc["database"]["sha256"]
    code, text = _verify(path, grown, capsys)
    assert code == 0, text
    assert "the database's content differs from when the project was saved" in text
    assert "query 0 does not reproduce: rank 1 was" in text
    assert ("the library changed since the project was saved (its content sha256 differs from the one its signed "
            "save recorded)") in text


def test_an_old_format_save_entry_still_verifies_and_says_what_it_lacks(base, tmp_path, capsys):
    """A log whose save entry predates the database identity: the project verifies as before
    (exit 0), and the report's audit section says the save did not record it."""
    doc, db, *_ = base
    path = tmp_path / "old.sketchanim"
    path.write_text(json.dumps(doc), encoding="utf-8")
    _old_format_save(path, load_project(path))
    assert "database_sha256" not in read_entries(audit_path(path))[-1]["params"]
    code, text = _verify(path, db, capsys)
    assert code == 0, text
    assert "this save did not record the database identity" in text
    out = tmp_path / "old.json"
    assert cli.main(["report", str(path), "--db", str(db), "--out", str(out)]) == 0
    capsys.readouterr()
    report = json.loads(out.read_text(encoding="utf-8"))
    assert report["audit"]["status"] == "verified"
    assert any("this save did not record the database identity" in w for w in report["audit"]["warnings"])


def test_an_old_format_save_leaves_the_decision_to_the_projects_own_sha256(base, tmp_path, capsys):
    """What an old log cannot bind: with its save entry predating the database identity, a
    rewritten ``database.sha256`` still turns a raised score into a warning (and the audit
    section says that save did not record the identity)."""
    doc, db, *_ = base
    evil = copy.deepcopy(doc)
    evil["database"]["sha256"] = "0" * 64
    evil["queries"][0]["matches"]["results"][0]["score"] = 0.999
    path = tmp_path / "old.sketchanim"
    path.write_text(json.dumps(evil), encoding="utf-8")
    _old_format_save(path, load_project(path))
    code, text = _verify(path, db, capsys)
    assert code == 0, text
    assert "query 0 does not reproduce" in text and "differs from the one recorded" in text
    assert "this save did not record the database identity" in text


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
