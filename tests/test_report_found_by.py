"""The report's "found by" checked against the block it describes, tried as an attacker would:
a signed project whose block links a result of another clip must fail (exit 3, red banner,
``verification.ok`` false, the link not stated as how the block was found); a block trimmed
so the matched frame is outside its window gets a stated note; a block placed by hand in a
project that records links says so first; and a query's sketches can neither repeat nor make
the page grow with the number of blocks or the points of a stroke."""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest
from _sketch_docs import strokes_doc
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.audit import save_project_logged
from sketchanim.storage.library import Library, build_starter_database
from sketchanim.storage.project import DatabaseRef, Project, load_project, save_project

from sketchanim import cli
from sketchanim.report.html import MAX_DRAWN_POINTS


def _added(result, start, rank=0, **kw) -> Block:
    lo, hi = kw.pop("window", result.window())
    return Block(lo, hi, start, result.fps, clip_id=result.clip_id, source=result.source,
                 n_source_frames=result.n_frames, info={"match_frame": result.frame, "query": 0, "result": rank})


@pytest.fixture(scope="module")
def lib_case(tmp_path_factory):
    folder = tmp_path_factory.mktemp("found-by")
    db = build_starter_database(folder / "starter.sqlite")
    lib = Library(db, read_only=True)
    clips = {c.name: c for c in lib.clips()}
    yield folder, db, lib, clips
    lib.close()


@pytest.fixture(scope="module")
def base(lib_case):
    """A project document: block 0 added from query 0's best result (kick), block 1 an idle take
    placed by hand, block 2 the kick's window placed by hand (a result lies in it)."""
    folder, db, lib, clips = lib_case
    kick, idle = clips["kick"], clips["idle"]
    d0 = strokes_doc(lib.clip_positions(kick.id), 26, kick.fps, curve_joint="r_foot", attach="r_foot")
    o0 = lib.query(SketchQuery.from_sketches([d0], top_k=5))
    r = o0.results[0]
    b0 = _added(r, 0.0)
    b1 = Block(0, 40, b0.end + 0.3, idle.fps, clip_id=idle.id, source=idle.source, n_source_frames=idle.n_frames)
    b2 = Block(b0.from_frame, b0.to_frame, b1.end + 0.3, r.fps, clip_id=r.clip_id, source=r.source,
               n_source_frames=r.n_frames)
    proj = Project(sketches=(d0,), queries=({"sketches": [0], "curves": 1, "matches": o0.document(0)},),
                   database=DatabaseRef.of(db))
    path = save_project(folder / "base.sketchanim", proj.with_timeline(Timeline((b0, b1, b2))))
    return json.loads(path.read_text(encoding="utf-8")), db, r, kick, idle


def _signed(tmp_path, doc, name="p.sketchanim"):
    path = tmp_path / name
    path.write_text(json.dumps(doc), encoding="utf-8")
    save_project_logged(path, load_project(path))
    return path


def _report(path, db, out, capsys, *extra):
    code = cli.main(["report", str(path), "--db", str(db), "--out", str(out), "--no-render", *extra])
    cap = capsys.readouterr()
    text = cap.out + cap.err
    assert "Traceback" not in text
    return code, text


def test_an_honest_project_is_verified_and_a_hand_placed_block_says_so_first(base, tmp_path, capsys):
    doc, db, r, *_ = base
    path = _signed(tmp_path, doc)
    code, text = _report(path, db, tmp_path / "r.json", capsys)
    assert code == 0, text
    d = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))
    assert d["verification"]["ok"] is True
    fb = d["blocks"][0]["found_by"]
    assert (fb["clip_id"], fb["frame"], fb["rank"]) == (r.clip_id, r.frame, 0) and "notes" not in fb
    code, text = _report(path, db, tmp_path / "r.html", capsys)
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert code == 0 and 'class="banner banner-ok"' in page
    assert "placed by hand (a result of query 0, rank 0, lies in its window: S = " in page
    assert "not recorded; best match" not in page


def test_a_link_to_another_clips_result_is_a_verification_failure(base, tmp_path, capsys):
    doc, db, r, kick, idle = base
    evil = copy.deepcopy(doc)
    evil["sequence"]["blocks"][1].update(query=0, result=0)  # the idle block claims the kick's result
    path = _signed(tmp_path, evil)
    code, text = _report(path, db, tmp_path / "r.json", capsys)
    assert code == 3
    line = (f"block 1: its link names result 0 of query 0, which is clip {kick.id} (starter:kick) frame {r.frame}, "
            f"not the block's clip {idle.id} (starter:idle)")
    assert line in text
    d = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))
    assert d["verification"]["ok"] is False and any(line in p for p in d["verification"]["problems"])
    fb = d["blocks"][1]["found_by"]
    assert "score" not in fb and fb["claimed"]["clip_id"] == kick.id and line.split(": ", 1)[1] in fb["problem"]
    assert "2 of 3 blocks" not in d["queries_note"] and "1 of 3 blocks were added" in d["queries_note"]
    code, _ = _report(path, db, tmp_path / "r.html", capsys)
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert code == 3 and 'class="banner banner-bad"' in page and 'class="banner banner-ok"' not in page
    banner = page[page.index('id="verification"'):page.index("</div>", page.index('id="verification"'))]
    assert "its link names result 0 of query 0" in banner
    assert '<span class="bad">query 0, result 0: its link names result 0 of query 0' in page


def test_a_block_trimmed_off_its_matched_frame_gets_a_note(base, tmp_path, capsys):
    doc, db, r, *_ = base
    p = load_project(_signed(tmp_path, doc, "src.sketchanim"))
    lo, hi = r.frame + 5, p.timeline().blocks[0].to_frame
    path = tmp_path / "trim.sketchanim"
    save_project_logged(path, p.with_timeline(p.timeline().trim(0, lo, hi)))  # trim keeps the block's info
    code, text = _report(path, db, tmp_path / "r.json", capsys)
    note = f"matched frame {r.frame} is outside frames {lo}-{hi}: the block was edited after it was added"
    assert code == 0, text
    d = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))
    assert d["blocks"][0]["found_by"]["notes"] == [note]
    assert any(note in w for w in d["verification"]["warnings"])
    _report(path, db, tmp_path / "r.html", capsys)
    assert f"<b>Note: {note}</b>" in (tmp_path / "r.html").read_text(encoding="utf-8")


@pytest.mark.parametrize("sketches, at, message", [
    ([0, 0], "$.queries[0].sketches[1]", "sketch index 0 is listed twice (sketches[0] names it)"),
    (list(range(17)), "$.queries[0].sketches", "17 sketches: a query holds at most 16 key poses"),
])
def test_a_query_whose_sketches_repeat_or_are_too_many_is_refused(base, tmp_path, capsys, sketches, at, message):
    doc, db, *_ = base
    evil = copy.deepcopy(doc)
    evil["sketches"] = evil["sketches"] * 17
    evil["queries"][0]["sketches"] = sketches
    path = tmp_path / "bomb.sketchanim"
    path.write_text(json.dumps(evil), encoding="utf-8")
    code, text = _report(path, db, tmp_path / "r.html", capsys)
    assert code == 1
    assert f"{path}: {at}: {message}" in text and len(text.strip().splitlines()) == 1
    assert not (tmp_path / "r.html").exists()


def test_a_sketch_is_drawn_once_with_its_strokes_thinned(lib_case, tmp_path, capsys):
    """Twelve blocks found by one query whose sketch has a stroke of 20,000 points: the page
    writes the sketch's strokes once, at most MAX_DRAWN_POINTS points each, and refers to them."""
    _, db, lib, clips = lib_case
    kick = clips["kick"]
    d0 = strokes_doc(lib.clip_positions(kick.id), 26, kick.fps)
    pts = np.asarray(d0["strokes"][0]["points"], float)
    s = np.linspace(0.0, len(pts) - 1.0, 20_000)
    dense = np.stack([np.interp(s, np.arange(len(pts)), pts[:, j]) for j in range(pts.shape[1])], axis=1)
    d0["strokes"][0]["points"] = dense.tolist()
    o0 = lib.query(SketchQuery.from_sketches([d0], top_k=3))
    r = o0.results[0]
    blocks, t = [], 0.0
    for _ in range(12):
        blocks.append(_added(r, t))
        t = blocks[-1].end + 0.1
    proj = Project(sketches=(d0,), queries=({"sketches": [0], "curves": 0, "matches": o0.document(0)},),
                   database=DatabaseRef.of(db))
    path = tmp_path / "dense.sketchanim"
    save_project_logged(path, proj.with_timeline(Timeline(tuple(blocks))))
    code, text = _report(path, db, tmp_path / "r.html", capsys)
    assert code == 0, text
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    n_strokes = len(d0["strokes"])
    assert page.count("<polyline") == n_strokes and page.count('id="sketch-0"') == 1
    assert page.count('<use href="#sketch-0"/>') == 12  # eleven more thumbnails and the gallery
    longest = max(len(p.split()) for p in re.findall(r'<polyline points="([^"]*)"', page))
    assert longest == MAX_DRAWN_POINTS
    assert len(page.encode("utf-8")) < 300_000, len(page)
