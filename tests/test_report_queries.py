"""The report's "blocks and the queries that led to them" for a project whose blocks were added
from real query results (the starter library, ``Library.query``): each block's query, its
sketches drawn inline, the chosen result's rank and score, and the candidates it was chosen
over, in the JSON provenance and the HTML page (checked in a headless browser's screenshot);
hostile text in a result reaches the page escaped."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest
from _sketch_docs import strokes_doc

from sketchanim import cli
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.core.timeline import Block, Timeline
from sketchanim.report import build_report, find_browser, found_by, html_to_png, render_html, write_report
from sketchanim.storage.library import Library, build_starter_database
from sketchanim.storage.project import DatabaseRef, Project, load_project, save_project

HOSTILE = 'starter:fake"><svg onload=alert(1)><script>alert(2)</script>'


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """A saved project: three sketches, two queries (a sketch with a motion curve; two timed
    poses), block 0 added from query 0's SECOND result, block 1 placed by hand, block 2 added
    from query 1's best result. Returns ``(path, outcomes, database path)``."""
    folder = tmp_path_factory.mktemp("report-queries")
    db = build_starter_database(folder / "starter.sqlite")
    lib = Library(db, read_only=True)
    try:
        clips = {c.name: c for c in lib.clips()}
        kick, reach, idle = clips["kick"], clips["reach_up"], clips["idle"]
        d0 = strokes_doc(lib.clip_positions(kick.id), 26, kick.fps, curve_joint="r_foot", attach="r_foot")
        w = lib.clip_positions(reach.id)
        d1 = strokes_doc(w, 14, reach.fps, time=2.0)
        d2 = strokes_doc(w, 49, reach.fps, time=2.0 + 35 / reach.fps)
        o0 = lib.query(SketchQuery.from_sketches([d0], top_k=5))
        o1 = lib.query(SketchQuery.from_sketches([d1, d2], top_k=4))
    finally:
        lib.close()
    queries = ({"sketches": [0], "curves": 1, "matches": o0.document(0)},
               {"sketches": [1, 2], "curves": 0, "matches": o1.document(1)})

    def added(result, q, rank, start):
        lo, hi = result.window()
        return Block(lo, hi, start, result.fps, clip_id=result.clip_id, source=result.source,
                     n_source_frames=result.n_frames, info={"match_frame": result.frame, "query": q, "result": rank})

    b0 = added(o0.results[1], 0, 1, 0.0)
    b1 = Block(0, 40, b0.end + 0.3, idle.fps, clip_id=idle.id, source=idle.source, n_source_frames=idle.n_frames)
    b2 = added(o1.results[0], 1, 0, b1.end + 0.3)
    proj = Project(sketches=(d0, d1, d2), queries=queries, database=DatabaseRef.of(db))
    path = save_project(folder / "case.sketchanim", proj.with_timeline(Timeline((b0, b1, b2))))
    return path, (o0, o1), db


@pytest.fixture(scope="module")
def report(case):
    return build_report(case[0], render=False)


def test_each_block_names_its_query_rank_score_and_the_candidates_it_was_chosen_over(case, report):
    _, (o0, o1), _ = case
    blocks = report.document["blocks"]
    fb = blocks[0]["found_by"]
    r = o0.results[1]
    assert (fb["query"], fb["result"], fb["rank"], fb["n_results"], fb["sketches"], fb["curves"]) == (0, 1, 1, 5, [0], 1)
    assert (fb["clip_id"], fb["source"], fb["name"], fb["frame"]) == (r.clip_id, r.source, r.name, r.frame)
    assert fb["score"] == pytest.approx(r.score, abs=1e-12) and fb["swap"] == r.swap
    assert fb["camera"] == {"azimuth_deg": pytest.approx(r.azimuth_deg), "elevation_deg": pytest.approx(r.elevation_deg)}
    # The other four results, best first, with the chosen one left out: one of them scored higher.
    others = [x for k, x in enumerate(o0.results) if k != 1]
    assert [c["rank"] for c in fb["candidates"]] == [0, 2, 3, 4]
    assert [(c["clip_id"], c["name"], c["frame"]) for c in fb["candidates"]] == [(x.clip_id, x.name, x.frame) for x in others]
    assert [c["score"] for c in fb["candidates"]] == pytest.approx([x.score for x in others], abs=1e-12)
    assert fb["candidates"][0]["score"] > fb["score"]
    # Placed by hand: no link; the fallback (results in its window) stays.
    assert blocks[1]["found_by"] is None and "query" not in blocks[1]["info"]
    # The multi-pose block: both sketches, both key poses' frames.
    fb2 = blocks[2]["found_by"]
    best = o1.results[0]
    assert (fb2["query"], fb2["rank"], fb2["sketches"], fb2["curves"], fb2["n_results"]) == (1, 0, [1, 2], 0, 4)
    assert [p["frame"] for p in fb2["poses"]] == [p.frame for p in best.poses] and len(best.poses) == 2
    assert len(fb2["candidates"]) == 3
    assert "2 queries over 3 sketches in the project; 2 of 3 blocks were added from a query's result" in \
        report.document["queries_note"]


def test_the_json_provenance_carries_the_same_and_the_sketches(case, report, tmp_path):
    out = write_report(report, tmp_path / "p.json")
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert [b["found_by"] for b in doc["blocks"]] == json.loads(json.dumps([b["found_by"] for b in report.document["blocks"]]))
    assert doc["sketches"] == list(load_project(case[0]).sketches) and len(doc["sketches"]) == 3


def _svgs(page: str) -> list[str]:
    return re.findall(r"<svg class=\"sketch\"[^>]*>.*?</svg>", page, flags=re.S)


def test_the_page_draws_each_blocks_sketches_and_lists_its_candidates(report):
    page = render_html(report)
    section = page[page.index("<h2>5. Blocks"):page.index("<h2>6. Joins")]
    # Thumbnails: one for block 0, two for block 2, then the gallery of all three sketches.
    assert len(_svgs(section)) == 6
    thumb = _svgs(section)[0]
    assert thumb.count("<polyline") == 7 and 'stroke="#e65100"' in thumb  # six body strokes and the motion curve
    assert "query 0 (sketches [0], 1 curve): result rank 1 of 5 (0 = best), S = 0.7" in section
    assert "— (placed by hand: no query)" in section
    assert "key poses at frames" in section
    for k in (0, 2):
        table = section[section.index(f'id="block-{k}-candidates"'):]
        table = table[:table.index("</table>")]
        rows = re.findall(r"<tr class=\"(chosen|)\">", table)
        assert rows.count("chosen") == 1 and len(rows) == (5 if k == 0 else 4)
    assert "<script" not in page.lower()


def test_hostile_result_text_reaches_the_page_escaped(case, tmp_path):
    path, _, db = case
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    evil = copy.deepcopy(doc)
    evil["queries"][0]["matches"]["results"][3]["source"] = HOSTILE
    evil["queries"][0]["note"] = "<b>unknown field</b>"
    p = tmp_path / "evil.sketchanim"
    p.write_text(json.dumps(evil), encoding="utf-8")
    out = tmp_path / "evil.html"
    assert cli.main(["report", str(p), "--db", str(db), "--out", str(out), "--no-render"]) == 3  # no audit log
    page = out.read_text(encoding="utf-8")
    assert "<svg onload" not in page and "<script" not in page.lower()
    assert "starter:fake&#34;&gt;&lt;svg onload&#61;alert(1)&gt;&lt;script&gt;alert(2)&lt;/script&gt;" in page


def test_a_link_that_does_not_fit_is_stated_not_trusted():
    proj = Project(queries=({"sketches": [], "matches": {"format": "sketchanim.matches/1", "results": [
        {"clip_id": 1, "frame": 3, "score": 0.5}]}},))
    assert found_by(proj, {"query": 0, "result": 4})["problem"] == "result 4 is not among query 0's 1 results"
    assert found_by(proj, {"query": 2, "result": 0})["problem"] == "query 2 is not in the project (1 queries)"
    assert found_by(None, {"query": 0, "result": 0})["problem"] == "query 0 is not in the project (0 queries)"
    assert found_by(proj, {"query": True, "result": 0}) is None and found_by(proj, {"match_frame": 3}) is None
    ok = found_by(proj, {"query": 0, "result": 0})
    assert (ok["rank"], ok["candidates"], ok["name"], ok["curves"]) == (0, [], None, None)


def test_screenshot_of_the_section(report, tmp_path, screenshots):
    from PIL import Image

    browser = find_browser()
    if browser is None:
        pytest.skip("no headless Chromium installed (CI installs Debian's chromium)")
    html = write_report(report, tmp_path / "r.html")
    png = html_to_png(html, tmp_path / "r.png", browser, window_size=(1200, 3200))
    shot = np.asarray(Image.open(png).convert("RGB")).astype(int)
    # The chosen rows' highlight (#e3f2fd) and, above them, the thumbnails' arm strokes (#1565c0).
    chosen = np.where(np.all(np.abs(shot - (227, 242, 253)) <= 2, axis=-1).sum(axis=1) > 300)[0]
    assert len(chosen) > 20, "no highlighted candidate row on the page"
    top = max(0, chosen[0] - 700)
    section = shot[top:chosen[-1] + 60]
    arms = np.all(np.abs(section - (21, 101, 192)) <= 40, axis=-1).sum()
    curve = np.all(np.abs(section - (230, 81, 0)) <= 40, axis=-1).sum()
    assert arms > 100 and curve > 30, (arms, curve)
    Image.fromarray(section.astype(np.uint8)).save(screenshots / "report_blocks_queries.png")
