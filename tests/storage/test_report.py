"""The forensic report of a real project (three CMU clips, a blend, a gap, a resampled block):
per-frame provenance complete and correct, the queries behind each block, retrieved-only gaps,
and the HTML page as a headless browser shows it."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

import _forensic as F
from sketchanim.report import build_report, collapse_ranges, find_browser, html_to_png, render_html, write_report

FPS = 120.0


@pytest.fixture(scope="module")
def lib(mocap, tmp_path_factory):
    return F.library(mocap, tmp_path_factory)


@pytest.fixture(scope="module")
def project(lib, tmp_path_factory):
    db, clips = lib
    folder = tmp_path_factory.mktemp("case")
    return F.make_project(folder, db, clips, settings={
        "measurements": [{"frame": 100, "a": "l_hand", "b": "r_hand", "label": "hand span"},
                         {"frame": 100, "a": "r_foot", "label": "right ankle height"}],
        "camera": {"azimuth_deg": 40.0, "elevation_deg": 12.0}})


@pytest.fixture(scope="module")
def report(project):
    return build_report(project, render=False)


def test_every_frame_has_an_entry(report):
    d = report.document
    assert d["format"] == "sketchanim.provenance/1" and d["frames"] == 564 and d["fps"] == pytest.approx(FPS)
    assert [p["i"] for p in d["per_frame"]] == list(range(564))
    assert d["counts"] == {"retrieved": 288, "blend": 57, "interpolated": 39, "resampled": 180}
    assert set(p["kind"] for p in d["per_frame"]) == {"retrieved", "blend", "interpolated", "resampled"}


def test_retrieved_frames_match_the_timeline(report, lib):
    _, clips = lib
    d = report.document
    key = {s["clip_id"]: k for k, s in d["sources"].items()}
    a, b, c = clips["02_01.amc"], clips["07_05.amc"], clips["16_15.bvh"]
    # From the sequence: block 0 (frames 50..250) at 0 s, block 1 (30..230) at 1.2 s = composed
    # frame 144, overlapping block 0's last 57 frames; block 1 ends at frame 344; a gap to 3.2 s
    # (frame 384); block 2 (10..130) resampled to 1.5 s = 180 frames.
    for p in d["per_frame"]:
        i = p["i"]
        if i < 144:
            assert (p["kind"], p["source"], p["frame"], p["block"]) == ("retrieved", key[a.id], 50 + i, 0)
        elif i <= 200:
            assert p["kind"] == "blend" and p["join"] == 0
            src = {s: (f, w) for s, f, w in p["inputs"]}
            assert set(src) == {key[a.id], key[b.id]}
            assert src[key[a.id]][0] == 50 + i and src[key[b.id]][0] == 30 + (i - 144)
        elif i <= 344:
            assert (p["kind"], p["source"], p["frame"], p["block"]) == ("retrieved", key[b.id], 30 + i - 144, 1)
        elif i < 384:
            assert p["kind"] == "interpolated" and p["join"] == 1
            assert {(s, f) for s, f, _ in p["inputs"]} == {(key[b.id], 230), (key[c.id], 10)}
        else:
            assert p["kind"] == "resampled" and p["block"] == 2
            assert all(s == key[c.id] and 10 <= f <= 130 for s, f, _ in p["inputs"])
    last = d["per_frame"][-1]
    assert {f for _, f, w in last["inputs"] if w > 0} == {130}


def test_synthesised_weights_sum_to_one_and_follow_the_ease_curve(report):
    d = report.document
    for p in d["per_frame"]:
        if p["kind"] != "retrieved":
            assert sum(w for _, _, w in p["inputs"]) == pytest.approx(1.0, abs=1e-12)
            assert all(w > 0 for _, _, w in p["inputs"])
    # Blend: the incoming block's weight is smoothstep((j + 1) / (L + 1)) over the L = 57 frames.
    s2 = d["blocks"][1]["clip_id"]
    k2 = next(k for k, s in d["sources"].items() if s["clip_id"] == s2)
    w = np.array([dict((s, w) for s, _, w in p["inputs"])[k2] for p in d["per_frame"][144:201]])
    u = np.arange(1, 58) / 58
    np.testing.assert_allclose(w, 3 * u**2 - 2 * u**3, atol=1e-12)
    joins = d["joins"]
    assert [j["kind"] for j in joins] == ["overlap", "gap"]
    assert "smoothstep" in joins[0]["method"] and "Hermite" in joins[1]["method"]
    assert joins[0]["frames"] == [144, 200] and joins[1]["frames"] == [345, 383]


def test_sources_are_the_imported_files(report, mocap):
    d = report.document
    for s in d["sources"].values():
        # The sha256 recorded at import is the file's (as MANIFEST.tsv lists it), re-hashed now.
        assert s["sha256"] == hashlib.sha256(Path(s["path"]).read_bytes()).hexdigest()
        assert s["sha256_now"] == s["sha256"] and s["verified"] is True and s["motion_verified"] is True
        assert s["take"] and s["fps"] == pytest.approx(FPS, rel=1e-6)
    amc = [s for s in d["sources"].values() if s["path"].endswith(".amc")]
    assert amc and all(s["skeleton_file"]["path"].endswith(".asf") for s in amc)
    assert len(d["database"]["sha256"]) == 64 and Path(d["database"]["path"]).is_file()
    assert d["input"]["kind"] == "project" and len(d["input"]["sha256"]) == 64
    assert d["software"]["name"] == "sketchanim" and d["software"]["version"]


def test_the_verification_comes_first(report):
    d = report.document
    # The module's project has no audit log: the report says so, first, and nothing else failed.
    v = d["verification"]
    assert v["ok"] is False and len(v["problems"]) == 1 and "absent" in v["problems"][0]
    assert v["database"]["recognised"] and v["database"]["read_only"]
    assert d["audit"]["status"] == "absent" and d["audit"]["ok"] is False
    page = render_html(report)
    assert page.index('<meta http-equiv="Content-Security-Policy"') < page.index("<style>") < page.index("<body>")
    body = page[page.index("<body>"):]
    assert body.index("VERIFICATION FAILED: 1 problem.") < body.index("<h1>")
    assert "<script" not in page.lower() and "audit log verified" not in page and "ABSENT" in page


def test_blocks_carry_the_queries_that_chose_them(report):
    b = report.document["blocks"]
    assert b[0]["best_match"]["score"] == pytest.approx(0.91) and b[0]["best_match"]["sketches"] == [0]
    assert b[1]["best_match"]["score"] == pytest.approx(0.84) and b[1]["best_match"]["swap"] == "arms"
    assert b[2]["best_match"] is None  # the query's result for clip 3 is at frame 400, outside 10..130
    assert "1 queries over 1 sketches" in report.document["queries_note"]


def test_ranges_collapse_runs(report):
    r = report.document["ranges"]
    assert [(x["kind"], x["from"], x["to"]) for x in r] == [
        ("retrieved", 0, 143), ("blend", 144, 200), ("retrieved", 201, 344), ("interpolated", 345, 383),
        ("resampled", 384, 563)]
    assert (r[0]["source_from"], r[0]["source_to"]) == (50, 193)
    assert (r[2]["source_from"], r[2]["source_to"]) == (87, 230)
    # A jump in source frames starts a new range.
    per = [{"i": 0, "kind": "retrieved", "source": "s1", "frame": 5}, {"i": 1, "kind": "retrieved", "source": "s1", "frame": 9}]
    assert len(collapse_ranges(per)) == 2


def test_measurements_and_json(report, tmp_path):
    m = report.document["measurements"]
    assert [x["kind"] for x in m] == ["joint_joint", "joint_ground"]
    pos = report.composed.positions
    assert m[0]["distance_m"] == pytest.approx(float(np.linalg.norm(pos[100, 8] - pos[100, 11])))
    assert m[1]["distance_m"] == pytest.approx(float(pos[100, 17, 1]))
    out = write_report(report, tmp_path / "p.json")
    doc = json.loads(out.read_text())
    assert doc["format"] == "sketchanim.provenance/1" and len(doc["per_frame"]) == 564


def test_retrieved_only_lists_the_joins_that_need_synthesis(lib, tmp_path):
    from sketchanim.cli import main

    db, clips = lib
    seq = tmp_path / "strict.json"
    seq.write_text(json.dumps(F.sequence_doc(clips, retrieved_only=True)))
    rep = build_report(seq, db, render=False)
    ro = rep.document["retrieved_only"]
    assert ro["set"] and ro["refused"]
    assert [(v["kind"], v["a"], v["b"]) for v in ro["needs_synthesis"]] == [("overlap", 0, 1), ("gap", 1, 2),
                                                                             ("resampled", 2, 2)]
    assert ro["needs_synthesis"][1]["frames"] == [345, 383]
    assert rep.document["export"]["command"] is None and "refuses" in rep.document["export"]["refused"]
    page = render_html(rep)
    assert "Retrieved-only mode is set" in page and "block 1 ends at 2.875 s" in page
    # ... and export itself refuses it, naming the join (core/compose).
    assert main(["export", str(seq), "--db", str(db), "--out", str(tmp_path / "x.bvh")]) == 1
    # A sequence file has no sketches, queries or audit log: the report says so.
    assert "records no sketches or queries" in rep.document["queries_note"]
    assert rep.document["audit"]["path"] is None
    # Adjacent blocks at their own rate: nothing synthesised, nothing listed.
    a = clips["02_01.amc"]
    ok = {"format": "sketchanim.sequence/1", "retrieved_only": True, "blocks": [
        {"clip_id": a.id, "from_frame": 0, "to_frame": 99, "start": 0.0},
        {"clip_id": a.id, "from_frame": 200, "to_frame": 299, "start": 100 / a.fps}]}
    seq.write_text(json.dumps(ok))
    rep = build_report(seq, db, render=False)
    assert rep.document["retrieved_only"]["needs_synthesis"] == [] and rep.document["counts"]["retrieved"] == 200
    assert rep.document["export"]["bvh_sha256"]


def _saturated(img: np.ndarray, channel: int) -> int:
    c = img[..., :3].astype(int)
    others = [k for k in range(3) if k != channel]
    return int(np.sum((c[..., channel] > 140) & (c[..., others[0]] < 110) & (c[..., others[1]] < 110)))


def _yellow(img: np.ndarray) -> int:
    c = img[..., :3].astype(int)
    return int(np.sum((c[..., 0] > 200) & (c[..., 1] > 180) & (c[..., 2] < 80)))


def test_html_is_self_contained_and_shows_its_images(lib, tmp_path, screenshots):
    from PIL import Image, ImageDraw

    from sketchanim.storage.project import load_project, save_project
    from sketchanim.storage.scene import Placement, Scene, import_image, import_mesh, with_scene

    db, clips = lib
    project = F.make_project(tmp_path, db, clips, settings={"camera": {"azimuth_deg": 40.0, "elevation_deg": 12.0}})
    # A floor plan (a yellow room on white, 5 cm per pixel) and a table-sized box on it.
    plan = Image.new("RGB", (240, 200), (255, 255, 255))
    ImageDraw.Draw(plan).rectangle([20, 20, 220, 180], fill=(255, 220, 0), outline=(0, 0, 0), width=4)
    plan.save(tmp_path / "plan.png")
    (tmp_path / "table.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 0.8 0\nv 0 0.8 0\nv 0 0 1\nv 1 0 1\nv 1 0.8 1\n"
                                         "v 0 0.8 1\nf 1 2 3 4\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n")
    scene = Scene((import_mesh(tmp_path / "table.obj", position=(1.0, 0.0, 1.0)),),
                  (import_image(tmp_path / "plan.png", 0.05),), (Placement(0, (-2.0, -2.0), 45.0),))
    save_project(project, with_scene(load_project(project), scene, tmp_path))
    rep = build_report(project)
    assert rep.document["placements"][0]["distance_m"] == pytest.approx(0.0, abs=1e-9)
    assert [f["kind"] for f in rep.document["scene_files"]] == ["mesh", "image"]
    # The floor plan shows in the renders (lit flat: its own colour).
    assert _yellow(np.asarray(Image.open(__import__("io").BytesIO(rep.images["overview"])).convert("RGB"))) > 5000
    assert _yellow(np.asarray(Image.open(__import__("io").BytesIO(rep.images["keyframe:0"])).convert("RGB"))) > 1000
    keys = [k for k in rep.images if k.startswith("keyframe:")]
    assert 4 <= len(keys) <= 8 and {"overview", "scores", "speeds"} <= set(rep.images)
    for k, png in rep.images.items():
        img = np.asarray(Image.open(__import__("io").BytesIO(png)).convert("RGB"))
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50, k  # not a blank image
    shown = []
    for k in keys:
        img = np.asarray(Image.open(__import__("io").BytesIO(rep.images[k])).convert("RGB"))
        assert _saturated(img, 0) > 100 and _saturated(img, 2) > 100, k  # red left side, blue right side
        shown.append(img.astype(int))
    # Each key frame shows its own pose (not the same picture again).
    for i in range(len(shown) - 1):
        changed = np.mean(np.any(shown[i] != shown[i + 1], axis=-1))
        assert changed > 0.01, (keys[i], keys[i + 1], changed)
    path = write_report(rep, tmp_path / "report.html")
    page = path.read_text(encoding="utf-8")
    # One file: every image a data URI, nothing fetched from elsewhere.
    assert len(re.findall(r'src="data:image/png;base64,', page)) == len(rep.images)
    assert not re.search(r'(src|href)="(?!data:|#)', page) and "http://" not in page and "https://" not in page
    assert "<details>" in page and page.count("<tr class='kind-") >= 564
    browser = find_browser()
    if browser is None:
        pytest.skip("no headless Chromium installed (CI installs Debian's chromium)")
    png = html_to_png(path, tmp_path / "report.png", browser, window_size=(1200, 2000))
    shot = np.asarray(Image.open(png).convert("RGB"))
    Image.fromarray(shot).save(screenshots / "forensic_report.png")
    assert shot.shape[:2] == (2000, 1200)
    # The key frames are near the top: the first screenful shows rendered figures (saturated red
    # and blue bones), not empty boxes, and the page is not a uniform colour.
    top = shot[:900]
    assert _saturated(top, 0) > 300 and _saturated(top, 2) > 300 and _yellow(top) > 5000
    assert len(np.unique(shot.reshape(-1, 3), axis=0)) > 2000
    pdf = write_report(rep, tmp_path / "report.pdf", browser=browser)
    assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 50_000
    # The printed copy has the full per-frame table open (564 rows: many pages).
    assert len(re.findall(rb"/Type\s*/Page[^s]", pdf.read_bytes())) >= 10
    assert "<details open>" in render_html(rep, expand=True) and "<details open>" not in page


def _placed_project(lib, folder, placements, *, timeline=None):
    from sketchanim.storage.project import load_project, save_project
    from sketchanim.storage.scene import Placement, Scene, with_scene

    db, clips = lib
    path = F.make_project(folder, db, clips)
    proj = load_project(path)
    if timeline is not None:
        proj = proj.with_timeline(timeline)
    save_project(path, with_scene(proj, Scene(placements=tuple(Placement(*p) for p in placements)), folder))
    return path


def test_two_placed_blocks_in_the_report_and_the_rebuilt_export(lib, tmp_path, screenshots):
    from sketchanim.cli import main
    from sketchanim.report.render import render_overview as _render_overview
    from sketchanim.storage.scene import Placement

    db, _ = lib
    placed = [(0, (-2.0, -2.0), 45.0), (2, (3.0, 1.0), -90.0)]
    path = _placed_project(lib, tmp_path, placed)
    rep = build_report(path, db, render=False)
    d = rep.document
    got = d["placements"]
    assert [g["block"] for g in got] == [0, 2] and all(g["applied"] for g in got)
    for g in got:
        assert g["distance_m"] < 1e-9 and abs(g["facing_error_deg"]) < 1e-9
        # block 0 starts with a retrieved frame, block 2 (resampled) with its source frame 10 unchanged
        assert g["composed_distance_m"] < 1e-3 and abs(g["composed_facing_error_deg"]) < 0.1
    assert got[0]["anchor"] and got[1]["join"] == "gap" and got[1]["absorbed_by"] == [345, 383]
    assert got[1]["offset_m"] > 0.5 and d["joins"][1]["placement"]["block"] == 2
    # the provenance stays complete: every frame once, the same kinds as unplaced, weights sum to 1
    assert [p["i"] for p in d["per_frame"]] == list(range(564))
    assert d["counts"] == {"retrieved": 288, "blend": 57, "interpolated": 39, "resampled": 180}
    assert all(sum(w for _, _, w in p["inputs"]) == pytest.approx(1.0, abs=1e-12)
               for p in d["per_frame"] if p["kind"] != "retrieved")
    page = render_html(rep)
    assert "absorbed by the gap frames 345-383" in page and "0.0 mm" in page
    # sketchanim export of the project (compose, then apply_project_context) rebuilds the same file
    out = tmp_path / "rebuilt.bvh"
    assert main(["export", str(path), "--db", str(db), "--bone-lengths", "own", "--out", str(out)]) == 0
    assert hashlib.sha256(out.read_bytes()).hexdigest() == d["export"]["bvh_sha256"]
    # the top view: the root's path starts at the first green arrow and passes through the second
    png = _render_overview(rep.composed.positions, None, [Placement(*p) for p in placed])
    (screenshots / "forensic_placements.png").write_bytes(png)


def test_retrieved_only_placement_that_needs_synthesis_is_listed(lib, tmp_path):
    from sketchanim.cli import main
    from sketchanim.core.timeline import Block, Timeline

    db, clips = lib
    a, b = clips["02_01.amc"], clips["07_05.amc"]
    tl = Timeline((Block(0, 99, 0.0, a.fps, clip_id=a.id, source=a.source),
                   Block(30, 129, 100 / a.fps, b.fps, clip_id=b.id, source=b.source)), retrieved_only=True)
    path = _placed_project(lib, tmp_path, [(0, (0.0, 0.0), 0.0), (1, (2.0, 3.0), 90.0)], timeline=tl)
    rep = build_report(path, db, render=False)
    ro = rep.document["retrieved_only"]
    assert ro["set"] and ro["refused"]
    assert [(v["what"], v["b"]) for v in ro["needs_synthesis"]] == [("placement", 1)]
    assert "needs synthesised frames" in ro["needs_synthesis"][0]["description"]
    assert rep.document["export"]["command"] is None
    assert rep.document["placements"][1]["jumps"] and rep.document["placements"][1]["distance_m"] < 1e-9
    assert "placement: block 1 placed at (2.000, 3.000) m" in render_html(rep)
    assert main(["export", str(path), "--db", str(db), "--out", str(tmp_path / "x.bvh")]) == 1


def test_a_verified_log_with_a_legacy_unsigned_prefix_says_so(lib, tmp_path):
    """A log written before signing (hash-chained, unsigned) and then saved by this program is
    verified through the signed save that chains over it; the page must not claim that every
    entry is signed."""
    from sketchanim.storage.audit import GENESIS, audit_path, canonical_json, entry_hash, save_project_logged
    from sketchanim.storage.project import load_project, save_project
    from dataclasses import replace

    db, clips = lib
    path = F.make_project(tmp_path, db, clips)
    rows, prev = [], GENESIS
    for i, action in enumerate(["timeline.add_block", "timeline.trim_start"]):
        e = {"n": i, "time": f"2026-01-0{i + 1}T10:00:00.000000Z", "action": action, "params": {}, "prev": prev}
        e["hash"] = entry_hash(e)
        rows.append(canonical_json(e))
        prev = e["hash"]
    audit_path(path).write_text("\n".join(rows) + "\n")
    project = load_project(path)
    save_project(path, replace(project, settings={**project.settings, "audit_anchor": {"entries": 2, "head": prev}}))
    save_project_logged(path, load_project(path))
    report = build_report(path, db, render=False)
    au = report.document["audit"]
    assert report.document["verification"]["ok"] and au["status"] == "verified" and au["unsigned_entries"] == 2
    page = render_html(report)
    assert "every entry signed" not in page
    assert "the 2 earliest unsigned (written before signing), covered by the signed entries after them" in page
    assert "(2 earliest unsigned, covered by the signed chain)" in page
