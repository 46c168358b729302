"""``sketchanim report`` of a scene of two people (``tests/_two_people.py``: two CMU walks, B
placed 1.2 m in front of A facing it, from 0.5 s): the document per character, shared sources,
the interactions; the HTML's interaction section (looked at: tests/screenshots/report_interactions.png);
the contact interval against a distance computed from the exported BVHs alone; retrieved-only
refusing one character; a one-character file's document as it always was."""

from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path

import numpy as np
import pytest
from _two_people import (
    B_START_S,
    INTERACTIONS,
    build_two_people,
    two_people_clip_ids,
    two_people_document,
)
from sketchanim.core.skeleton import CANONICAL_NAMES, world_positions
from sketchanim.storage.bvh import read_bvh

from sketchanim.cli import main

pytest.importorskip("sketchanim.storage.cast", reason="storage/cast.py is missing")

#: The top-level keys of a one-character report document (what it has always held).
SINGLE_KEYS = {"format", "fps", "frames", "software", "database", "sources", "per_frame", "validation",
               "verification", "input", "settings", "retargeting", "render_camera", "export", "blocks",
               "queries_note", "sketches", "joins", "resampling", "ranges", "counts", "retrieved_only",
               "measurements", "placements", "flags", "scene_files", "audit"}


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """``(folder, db path, sequence path, report document)`` of the two-people scene."""
    folder = tmp_path_factory.mktemp("two_people_report")
    db, seq = build_two_people(folder)
    out = folder / "report.json"
    assert main(["report", str(seq), "--db", str(db), "--out", str(out)]) == 0
    return folder, db, seq, json.loads(out.read_text())


def _sha(p) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def test_document_per_character_shared_sources_and_interactions(scene, capsys):
    folder, db, seq, doc = scene
    assert doc["format"] == "sketchanim.provenance/1" and "per_frame" not in doc
    assert [c["name"] for c in doc["characters"]] == ["A", "B"]
    a, b = doc["characters"]
    assert (a["colour"], b["colour"]) == ("#d62728", "#1f77b4")
    # A: 02_01 frames 0-342 from 0 s; B: 16_15 frames 0-470 from 0.5 s, both at 120 fps
    assert (a["fps"], a["frames"], a["start_s"]) == (120.0, 343, 0.0)
    assert (b["fps"], b["frames"], b["start_s"]) == (120.0, 471, B_START_S)
    assert len(a["per_frame"]) == 343 and len(b["per_frame"]) == 471
    assert [p["i"] for p in b["per_frame"]] == list(range(471))
    assert all(p["kind"] == "retrieved" for c in doc["characters"] for p in c["per_frame"])
    # each retrieved frame is its take's own frame (frames 0.. of the window), keyed scene-wide
    assert [p["frame"] for p in b["per_frame"]][:3] == [0, 1, 2] and {p["source"] for p in b["per_frame"]} == {"s2"}
    assert {p["source"] for p in a["per_frame"]} == {"s1"}
    ids = two_people_clip_ids(db)
    assert sorted(doc["sources"]) == ["s1", "s2"]
    assert doc["sources"]["s1"]["clip_id"] == ids[0] and doc["sources"]["s2"]["clip_id"] == ids[1]
    assert doc["sources"]["s1"]["characters"] == ["A"] and doc["sources"]["s2"]["characters"] == ["B"]
    assert all(s["verified"] and s["sha256_now"] == s["sha256"] for s in doc["sources"].values())
    assert [(x["character"], x["block"], x["source"]) for x in doc["blocks"]] == [("A", 0, "s1"), ("B", 0, "s2")]
    assert all("character" in f for f in doc["flags"])
    # the scene clock: 0 s to B's end (0.5 + 470 / 120 s) at A's rate
    assert doc["scene_clock"] == {"fps": 120.0, "start_s": 0.0, "frames": 531}
    assert (doc["fps"], doc["frames"]) == (120.0, 531)
    assert [i["label"] for i in doc["interactions"]] == [s["label"] for s in INTERACTIONS]
    pelvis = doc["interactions"][0]
    assert pelvis["a"] == "A" and pelvis["joint_b"] == "pelvis" and pelvis["threshold_m"] == 0.3
    # they walk toward each other, meet and pass through: one pelvis contact, closing speed ~ two walks
    assert len(pelvis["contacts"]) == 1
    c = pelvis["contacts"][0]
    assert c["min_distance_m"] < 0.3 and c["frames"][0] <= c["min_frame"] <= c["frames"][1]
    assert 1.5 < pelvis["max_closing_speed_m_s"] < 3.5
    assert doc["interactions"][1]["contacts"], "the nearest joints touch"
    # B is placed 1.2 m in front of A (relative_to) and the document says so
    (pl,) = b["placements"]
    assert pl["relative_to"]["character"] == "A" and pl["relative_to"]["distance_m"] == 1.2
    assert pl["distance_m"] < 1e-6
    assert doc["verification"]["ok"] is True


def test_each_characters_export_command_rebuilds_its_bvh(scene, monkeypatch):
    folder, db, seq, doc = scene
    monkeypatch.chdir(folder)
    for c in doc["characters"]:
        ex = c["export"]
        args = shlex.split(ex["command"])
        assert args[:2] == ["sketchanim", "export"] and args[args.index("--character") + 1] == c["name"]
        assert main(args[1:]) == 0
        out = folder / args[-1]
        assert _sha(out) == ex["bvh_sha256"] and out.stat().st_size == ex["bvh_bytes"]
        assert read_bvh(out).n_frames == c["frames"]
    assert doc["characters"][0]["export"]["bvh_sha256"] != doc["characters"][1]["export"]["bvh_sha256"]


def _runs(under: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``(first, last)`` of True in ``under``."""
    padded = np.r_[False, under, False].astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(s), int(e) - 1) for s, e in zip(edges[0::2], edges[1::2])]


def test_contact_intervals_agree_with_the_exported_joints(scene, tmp_path):
    """Independent of the report's code: the joints of each exported BVH, sampled at the scene
    times from the sequence file's starts, their distances in numpy, the runs under each threshold."""
    folder, db, seq, doc = scene
    joints = {}
    for name in ("A", "B"):
        out = tmp_path / f"{name}.bvh"
        assert main(["export", str(seq), "--db", str(db), "--bone-lengths", "own", "--character", name,
                     "--out", str(out)]) == 0
        bvh = read_bvh(out)
        order = [list(bvh.skeleton.names).index(j) for j in CANONICAL_NAMES]
        joints[name] = (world_positions(bvh.motion)[:, order], 1.0 / bvh.frame_time)
    stated = json.loads(seq.read_text())
    starts = {c["name"]: c["blocks"][0]["start"] for c in stated["characters"]}
    fps = joints["A"][1]
    t = np.arange(0, round((starts["B"] + (len(joints["B"][0]) - 1) / joints["B"][1]) * fps) + 1) / fps
    assert len(t) == doc["scene_clock"]["frames"]

    def at(name):  # [T, 18, 3] at the scene times, NaN where the character is not in the scene
        pos, rate = joints[name]
        f = np.round((t - starts[name]) * rate).astype(int)
        out = np.full((len(t), 18, 3), np.nan)
        ok = (f >= 0) & (f < len(pos))
        out[ok] = pos[f[ok]]
        return out

    pa, pb = at("A"), at("B")
    for spec, got in zip(INTERACTIONS, doc["interactions"]):
        ia = slice(None) if spec["joint_a"] == "any" else [CANONICAL_NAMES.index(spec["joint_a"])]
        ib = slice(None) if spec["joint_b"] == "any" else [CANONICAL_NAMES.index(spec["joint_b"])]
        d = np.linalg.norm(pa[:, ia, None, :] - pb[:, None, ib, :], axis=-1).reshape(len(t), -1)
        with np.errstate(invalid="ignore"):
            dist = np.where(np.isfinite(d).all(axis=1), np.nanmin(np.where(np.isfinite(d), d, np.inf), axis=1), np.nan)
            runs = _runs(dist < spec["threshold_m"])
        stated_runs = [tuple(c["frames"]) for c in got["contacts"]]
        assert len(runs) == len(stated_runs) >= 1, (spec["label"], runs, stated_runs)
        for (a0, a1), (b0, b1) in zip(runs, stated_runs):
            assert abs(a0 - b0) <= 1 and abs(a1 - b1) <= 1, (spec["label"], runs, stated_runs)
        for c in got["contacts"]:  # the times are the scene frames' times
            assert c["start_s"] == pytest.approx(c["frames"][0] / fps, abs=1e-6)
            assert c["end_s"] == pytest.approx(c["frames"][1] / fps, abs=1e-6)
            assert np.nanmin(dist[c["frames"][0]:c["frames"][1] + 1]) == pytest.approx(c["min_distance_m"], abs=2e-3)


def test_html_interaction_section_and_screenshot(scene, screenshots):
    from PIL import Image

    from sketchanim.report import build_report, find_browser, html_to_png, render_html

    folder, db, seq, doc = scene
    report = build_report(seq, db, size=(320, 240))
    assert report.cast is not None and len(report.interactions) == 2
    page = render_html(report)
    assert "Traceback" not in page and "<script" not in page.lower()
    assert '<h2 id="interactions">1. Interactions</h2>' in page
    assert "Character A" in page and "Character B" in page
    for n, it in enumerate(report.document["interactions"], start=1):
        assert f'id="interaction-{n}"' in page and it["label"] in page
        for k, c in enumerate(it["contacts"], start=1):
            # the contact table: scene frames, times, duration
            row = page[page.index(f'id="contact-{n}-{k}"'):]
            row = row[:row.index("</tr>")]
            assert f"{c['frames'][0]}–{c['frames'][1]}" in row
            assert f"{c['start_s']:.3f}–{c['end_s']:.3f}" in row and f"{c['end_s'] - c['start_s']:.3f} s" in row
    assert page.count('alt="distance and closing speed') == 2
    for k in ("interaction:0", "interaction:1", "speeds:0", "speeds:1"):
        assert report.images[k][:8] == b"\x89PNG\r\n\x1a\n"
    assert any(k.startswith("scene:") for k in report.images)
    html = folder / "report.html"
    html.write_text(page, encoding="utf-8")
    if find_browser() is None:
        pytest.skip("no headless browser for the screenshot")
    png = html_to_png(html, folder / "report.png", window_size=(1200, 2000))
    shot = np.asarray(Image.open(png).convert("RGB")).astype(int)
    # the contacts shaded (#c62828 at 22 % over white) on both panels of both plots, the B-blue swatch
    shaded = np.all(np.abs(shot - (242, 208, 208)) <= 6, axis=-1).sum()
    blue = np.all(np.abs(shot - (31, 119, 180)) <= 6, axis=-1).sum()
    assert shaded > 5000 and blue > 50, (shaded, blue)
    Image.fromarray(shot.astype(np.uint8)).save(screenshots / "report_interactions.png")


def test_retrieved_only_applies_to_every_character(scene, tmp_path, capsys):
    folder, db, seq, _ = scene
    doc = two_people_document(db)
    doc["retrieved_only"] = True
    ids = two_people_clip_ids(db)
    # B's take in two blocks with a gap between them: synthesis only B needs
    doc["characters"][1]["blocks"] = [{"clip_id": ids[1], "from_frame": 0, "to_frame": 200, "start": B_START_S},
                                      {"clip_id": ids[1], "from_frame": 240, "to_frame": 470, "start": 2.5}]
    path = tmp_path / "ro.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "ro-report.json"
    code = main(["report", str(path), "--db", str(db), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 3 and "Traceback" not in err
    assert "B: retrieved_only is set, but" in err and "A: retrieved_only" not in err
    rep = json.loads(out.read_text())
    a, b = rep["characters"]
    assert a["retrieved_only"] == {"set": True, "refused": False, "needs_synthesis": []}
    assert b["retrieved_only"]["refused"] is True and b["retrieved_only"]["needs_synthesis"][0]["kind"] == "gap"
    assert [x["character"] for x in rep["retrieved_only"]["needs_synthesis"]] == ["B"]
    # sketchanim export composes the scene: it refuses it for either character, naming B, as the report says
    for c in (a, b):
        assert c["export"]["bvh_sha256"] is None and "the joins of B" in c["export"]["refused"]
        assert main(["export", str(path), "--db", str(db), "--character", c["name"],
                     "--out", str(tmp_path / "x.bvh")]) == 1
        err = capsys.readouterr().err
        assert "B: retrieved_only" in err and "Traceback" not in err
    assert not (tmp_path / "x.bvh").exists()


def test_one_character_file_gives_the_document_as_it_always_was(scene, tmp_path):
    folder, db, seq, _ = scene
    ids = two_people_clip_ids(db)
    single = tmp_path / "single.json"
    single.write_text(json.dumps({"format": "sketchanim.sequence/1",
                                  "blocks": [{"clip_id": ids[0], "from_frame": 0, "to_frame": 342, "start": 0.0}]}))
    out = tmp_path / "single-report.json"
    assert main(["report", str(single), "--db", str(db), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc) == SINGLE_KEYS
    assert len(doc["per_frame"]) == doc["frames"] == 343
    assert all("character" not in b for b in doc["blocks"]) and all("character" not in f for f in doc["flags"])
    assert all("characters" not in s for s in doc["sources"].values())
    assert "characters" not in doc["verification"]
    # the same take as character A of the scene: the same frames and the same BVH bytes
    scene_a = json.loads((folder / "report.json").read_text())["characters"][0]
    assert doc["per_frame"] == scene_a["per_frame"]
    assert doc["export"]["bvh_sha256"] == scene_a["export"]["bvh_sha256"]
    page = tmp_path / "single.html"
    assert main(["report", str(single), "--db", str(db), "--out", str(page), "--no-render"]) == 0
    text = page.read_text(encoding="utf-8")
    assert "7. Provenance of every frame" in text and "Interactions" not in text


def test_hostile_names_are_text_on_the_page_and_in_the_plots(scene, tmp_path):
    from sketchanim.report import build_report, render_html

    folder, db, seq, _ = scene
    doc = two_people_document(db, interactions=None)
    evil = ["<script>alert(1)</script>", "$\\undefined{$ x=\"1\""]
    doc["characters"][0]["name"] = evil[0]
    doc["characters"][1]["name"] = evil[1]
    doc["characters"][1]["placements"][0]["relative_to"]["character"] = evil[0]
    path = tmp_path / "evil.json"
    path.write_text(json.dumps(doc))
    report = build_report(path, db, size=(160, 120), max_keyframes=2)
    assert [c["name"] for c in report.document["characters"]] == evil
    # the default measurement between the two (nearest joints) is drawn, its title as text
    assert report.document["interactions"][0]["title"] == f"{evil[0]} any - {evil[1]} any"
    assert report.images["interaction:0"][:4] == b"\x89PNG"
    page = render_html(report)
    assert "<script" not in page.lower() and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert 'x="1"' not in page and "x&#61;" in page
    # each rebuild command names its character, quoted for the shell
    ex = report.document["characters"][1]["export"]
    assert shlex.split(ex["command"])[shlex.split(ex["command"]).index("--character") + 1] == evil[1]
    assert ex["command"].endswith("--out rebuilt-2.bvh")


def test_a_take_both_characters_use_is_one_source(scene, tmp_path):
    _, db, _, _ = scene
    ids = two_people_clip_ids(db)
    doc = two_people_document(db)
    doc["characters"][1]["blocks"] = [{"clip_id": ids[0], "from_frame": 20, "to_frame": 300, "start": B_START_S}]
    path = tmp_path / "same.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "same-report.json"
    assert main(["report", str(path), "--db", str(db), "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert list(rep["sources"]) == ["s1"] and rep["sources"]["s1"]["characters"] == ["A", "B"]
    assert rep["sources"]["s1"]["clip_id"] == ids[0] and rep["sources"]["s1"]["verified"] is True
    assert [b["source"] for b in rep["blocks"]] == ["s1", "s1"]
    a, b = rep["characters"]
    assert {p["source"] for p in a["per_frame"]} == {p["source"] for p in b["per_frame"]} == {"s1"}
    # B plays the same take from its frame 20
    assert [p["frame"] for p in b["per_frame"][:2]] == [20, 21] and len(b["per_frame"]) == 281


def test_a_project_of_two_characters(scene, tmp_path, capsys):
    from test_cli_verify_cast import _project

    _, db, _, _ = scene
    ids = two_people_clip_ids(db)
    path = _project(tmp_path, db, {"A": (ids[0], None), "B": (ids[1], None)})
    out = tmp_path / "project.json"
    # the project's query results are made up: asked again they do not reproduce (a problem of each)
    assert main(["report", str(path), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "verification FAILED: A: " in err and "verification FAILED: B: " in err and "Traceback" not in err
    rep = json.loads(out.read_text())
    assert rep["input"]["kind"] == "project" and rep["audit"]["status"] == "verified"
    assert [(b["character"], b["found_by"]["query"], b["found_by"]["rank"]) for b in rep["blocks"]] == [
        ("A", 0, 0), ("B", 0, 0)]
    assert [len(c["sketches"]) for c in rep["characters"]] == [1, 1]
    # no interactions stated: one default measurement, the nearest joints of A and B
    assert [(i["a"], i["joint_a"], i["b"], i["joint_b"]) for i in rep["interactions"]] == [("A", "any", "B", "any")]
    assert rep["characters"][1]["placements"][0]["relative_to"]["character"] == "A"


BYSTANDER = "cmu-bvh-variants/animated-drawings/jumping_jacks.bvh"  # 125 frames at 30.003 fps


def test_contacts_do_not_depend_on_a_30_fps_bystander_or_the_order(tmp_path, mocap):
    """The two-people scene reported alone, with a 30 fps bystander P (20 m away) listed first,
    and in other orders: the scene clock is the finest rate (120 fps) and A-B's contacts are the
    same (red team: lab/fps_bystander.py, lab/fps_order.py: P first made the clock 30 fps and
    dropped a contact)."""
    from _two_people import two_people_db
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    if not (mocap / BYSTANDER).is_file():
        pytest.skip(f"{BYSTANDER} not in the shared data")
    db = two_people_db(tmp_path / "lib.sqlite")
    with Database.open(db) as opened:
        assert import_paths(opened, [mocap / BYSTANDER], jobs=1, progress=False).ok
        p_clip = next(c for c in opened.clips() if c.source.endswith("jumping_jacks.bvh"))
        assert abs(p_clip.fps - 30.0) < 0.01
    base = two_people_document(db)
    a, b = base["characters"]
    p = {"name": "P", "blocks": [{"clip_id": p_clip.id, "from_frame": 0, "to_frame": p_clip.n_frames - 1,
                                  "start": 0.0}], "placements": [{"block": 0, "position": [20.0, 20.0]}]}
    got = {}
    for tag, chars in (("AB", [a, b]), ("PAB", [p, a, b]), ("BA", [b, a]), ("BPA", [b, p, a])):
        seq = tmp_path / f"{tag}.json"
        seq.write_text(json.dumps({**base, "characters": chars}))
        out = tmp_path / f"{tag}_report.json"
        assert main(["report", str(seq), "--db", str(db), "--out", str(out), "--no-render"]) == 0
        doc = json.loads(out.read_text())
        assert doc["scene_clock"]["fps"] == 120.0, (tag, doc["scene_clock"])
        got[tag] = doc["interactions"]
    alone = got["AB"]
    assert sum(len(i["contacts"]) for i in alone) >= 2  # not vacuous: both measurements touch
    for tag, its in got.items():
        assert [i["title"] for i in its] == [i["title"] for i in alone]
        for mine, want in zip(its, alone):
            assert len(mine["contacts"]) == len(want["contacts"]), (tag, mine["title"])
            for c, w in zip(mine["contacts"], want["contacts"]):
                assert abs(c["start_s"] - w["start_s"]) <= 1 / 120 + 1e-6, (tag, c, w)
                assert abs(c["end_s"] - w["end_s"]) <= 1 / 120 + 1e-6, (tag, c, w)
                assert c["min_distance_m"] == pytest.approx(w["min_distance_m"], abs=1e-6)
