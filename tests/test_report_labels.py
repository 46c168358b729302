"""Honest labels and readable numbers in the report: what the database sha256s cover, numbers
rounded for reading (full precision in the JSON), foot sliding as numbers or "not applicable"
with the reason, and key frames / result tiles seen from above the floor when the matched
camera is below it."""

from __future__ import annotations

import hashlib
import io
import json
import re

import numpy as np
import pytest
from test_report_conversions import AMC, CM_BVH, INCH_BVH, _library


@pytest.fixture(scope="module")
def made(mocap, tmp_path_factory):
    from sketchanim.report import build_report

    folder = tmp_path_factory.mktemp("labels")
    db_path, seq = _library(mocap, folder, [mocap / AMC, mocap / CM_BVH, mocap / INCH_BVH])
    return build_report(seq, db_path, render=False, bone_lengths="common"), db_path


def test_database_hashes_say_what_they_cover(made):
    from sketchanim.storage.db import Database

    from sketchanim.report import render_html

    report, db_path = made
    d = report.document["database"]
    assert d["file_sha256"] == hashlib.sha256(db_path.read_bytes()).hexdigest()
    with Database.open(db_path, read_only=True) as db:
        joined = "\n".join(sorted(db.source_hashes()))
    assert d["sha256"] == hashlib.sha256(joined.encode("ascii")).hexdigest() != d["file_sha256"]
    assert "not the hash of the database file" in d["sha256_covers"]
    page = render_html(report)
    assert "database content sha256<br><span class=\"note\">of the imported sources' sha256s, not of the file" in page
    assert f"<th>database file sha256</th><td class=\"mono\">{d['file_sha256']}" in page


def test_an_unreadable_database_file_hash_is_stated_not_raised(tmp_path):
    from sketchanim.report.document import _database_identity

    out = _database_identity(tmp_path / "missing.sqlite")
    assert out["file_sha256"] is None and "missing.sqlite: cannot be read" in out["file_sha256_problem"]


def test_numbers_are_rounded_for_reading_and_exact_in_the_json(made):
    from sketchanim.report import render_html

    report, _ = made
    page = render_html(report)
    assert report.document["fps"] == 120.0
    assert "frames at 120.00 fps" in page
    # no long decimal in the page except the stated scales (metres per unit) and ratios
    long = set(re.findall(r"(?<![\w.])\d+\.\d{5,}", page))
    assert long <= {"0.0564444"}, long
    assert "59.998800023999515" not in page and "stature_m&quot;: 1.364" not in page.replace("&#61;", "=")
    assert json.dumps(report.document["sources"]["s2"]["fps"]) == "59.998800023999515"


def test_foot_sliding_is_numbers_or_not_applicable_with_the_reason(made):
    from sketchanim.report import render_html
    from sketchanim.report.html import _foot_sliding

    report, _ = made
    joins = report.document["joins"]
    overlap = next(j for j in joins if j["kind"] == "overlap")
    gap = next(j for j in joins if j["kind"] == "gap")
    assert overlap["foot_sliding_reason"] is None and overlap["foot_sliding_m_per_s"]["contact_frames"] == [0, 9]
    assert gap["foot_sliding_m_per_s"] is None and gap["foot_sliding_reason"].startswith(f"a gap of {gap['n_frames']}")
    page = render_html(report)
    assert "[None" not in page and "null" not in page.split("<h2>6.")[1].split("<h2>7.")[0]
    text = _foot_sliding(overlap)
    r_plain, r_locked = overlap["foot_sliding_m_per_s"]["plain"][1], overlap["foot_sliding_m_per_s"]["locked"][1]
    assert text == ("left foot: not applicable (not in contact in both blended motions at any frame); "
                    f"right foot: {r_plain:.2f} → {r_locked:.2f} m/s over 9 contact frames")
    assert _foot_sliding(gap).startswith("not applicable: a gap of")
    off = {"foot_sliding_m_per_s": {"plain": [0.123, 0.2], "locked": [0.123, 0.2], "contact_frames": [1, 4],
                                    "foot_lock": False}}
    assert _foot_sliding(off) == ("left foot: 0.12 m/s over 1 contact frame (foot locking off); "
                                  "right foot: 0.20 m/s over 4 contact frames (foot locking off)")


def _figure_pixels(png: bytes) -> tuple[int, int]:
    """Counts of pixels of the figure's red (left) and blue (right) bone colours."""
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    red = int(np.sum((r > 120) & (r - g > 60) & (r - b > 60)))
    blue = int(np.sum((b > 120) & (b - r > 60) & (b - g > 30)))
    return red, blue


def test_a_key_frame_camera_below_the_floor_is_mirrored_and_shows_the_figure(made, monkeypatch):
    from sketchanim.report import render as render_module
    from sketchanim.report.render import camera_above_floor, render_keyframes

    report, _ = made
    # 12 m away at -8.4°, the eye is about 0.9 m under the floor: the ground plane hides the figure
    cam = {"azimuth_deg": 30.0, "elevation_deg": -8.4, "distance_m": 12.0}
    c = camera_above_floor(cam)
    assert c["mirrored"] and c["used"]["elevation_deg"] == 8.4 and c["requested"]["elevation_deg"] == -8.4
    assert "below the floor (elevation -8.4°)" in c["note"] and "mirrored elevation 8.4°" in c["note"]
    assert camera_above_floor({"elevation_deg": 5.0})["note"] is None
    pos = report.composed.positions
    png, = render_keyframes(pos, [10], camera=cam, size=(480, 360))
    red, blue = _figure_pixels(png)
    assert red > 40 and blue > 40, (red, blue)
    # the same render without the mirroring: the floor alone, no pixel of the figure
    monkeypatch.setattr(render_module, "camera_above_floor", lambda c: {"used": dict(c)})
    raw, = render_keyframes(pos, [10], camera=cam, size=(480, 360))
    assert _figure_pixels(raw) == (0, 0)


def test_the_report_says_the_key_frames_camera_was_mirrored(mocap, tmp_path):
    """A project whose camera is below the floor: its key frames are rendered from above, show
    the figure, and the page says so above them and under each."""
    from sketchanim.report import build_report, render_html
    from sketchanim.storage.db import Database
    from sketchanim.storage.project import DatabaseRef, Project, blocks_from_timeline, save_project
    from sketchanim.storage.sequence import timeline_from_document

    db_path, seq = _library(mocap, tmp_path, [mocap / AMC, mocap / CM_BVH, mocap / INCH_BVH])
    with Database.open(db_path, create=False) as db:
        tl = timeline_from_document(json.loads(seq.read_text()), db)
        ref = DatabaseRef.of(db)
    path = tmp_path / "below.sketchanim"
    save_project(path, Project(sketches=(), queries=(), blocks=blocks_from_timeline(tl), database=ref,
                               settings={"camera": {"azimuth_deg": 30.0, "elevation_deg": -8.4, "distance_m": 12.0}}))
    report = build_report(path, db_path, max_keyframes=2, size=(480, 360))
    rc = report.document["render_camera"]
    assert rc["mirrored"] and rc["used"]["elevation_deg"] == 8.4 and rc["requested"]["elevation_deg"] == -8.4
    frames = [k for k in report.images if k.startswith("keyframe:")]
    assert len(frames) == 2 and all(min(_figure_pixels(report.images[k])) > 40 for k in frames)
    page = render_html(report)
    assert "elevation -8.4°, 12.00 m" in page
    assert "The camera is below the floor (elevation -8.4°)" in page
    assert page.count("<br>from 8.4° elevation (mirrored)</figcaption>") == 2


def test_a_result_tile_below_the_floor_is_seen_from_above_and_says_so(made, qtbot):
    from sketchanim.app.result_tiles import ResultTile, tile_elevation
    from sketchanim.app.view_geometry import camera_target
    from sketchanim.app.views3d import FIGURE_COLOUR, TileScene, ViewCamera

    assert tile_elevation(12.0) == (12.0, None)
    el, note = tile_elevation(-8.4)
    assert el == 8.4 and note == "matched camera -8.4° is below the floor: shown from 8.4°"
    tile = ResultTile(0)
    qtbot.addWidget(tile)
    tile.set_note(note)
    assert not tile.note.isHidden() and tile.note.text() == note and tile.image.toolTip() == note
    tile.set_note(None)
    assert tile.note.isHidden()

    report, _ = made
    pose = report.composed.positions[10]
    scene = TileScene(1, 2, (160, 160))
    try:
        for i, elevation in enumerate((-8.4, el)):
            scene.set_pose(i, pose, floor=0.0)
            scene.set_camera(i, ViewCamera(30.0, elevation, 0.0, 1.0, 1.7), camera_target(pose, 1.7, 0.0))
        img = scene.render()
        counts = []
        for i in range(2):
            t = scene.tile_image(img, i).astype(int)
            colour = np.array(FIGURE_COLOUR) * 255
            counts.append(int(np.sum(np.abs(t - colour).max(axis=-1) < 40)))
    finally:
        scene.close()
    # the tile's ground is back-face culled (views3d.Ground), so from under the floor the figure
    # shows through it; the mirrored camera sees it from above the floor
    assert counts[1] > 30, counts
