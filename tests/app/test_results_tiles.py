"""Result tiles: every key pose's matched frame on the time bar, each curve's joint trajectory
over the image, and the results model keeping the engine's outcome as it is.

A real clip (CMU 16_15, 471 frames at 120 fps) animates the tiles; the results are made by hand, so the test
knows which frames and joints the tiles must show. Screenshot: tests/screenshots/result_tiles.png.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtGui import QImage  # noqa: E402

from sketchanim.app.canvas import CURVE_COLOURS  # noqa: E402
from sketchanim.app.models.results_model import ResultsModel  # noqa: E402
from sketchanim.app.result_tiles import (  # noqa: E402
    ANCHOR_COLOUR,
    POSE_COLOUR,
    curve_tracks,
    pose_frames,
)
from sketchanim.app.results import ResultsPanel  # noqa: E402
from sketchanim.app.views3d import project_to_view  # noqa: E402
from sketchanim.core.curves import window as curve_window  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX  # noqa: E402
from sketchanim.core.sketchquery import SketchQuery  # noqa: E402
from sketchanim.storage.results import MatchResult, PoseHit, QueryOutcome  # noqa: E402

CLIP = "cmu-asfamc/16/16_15.amc"


def line(x0, y0, x1, y1, n=12):
    s = np.linspace(0.0, 1.0, n)
    return np.column_stack([x0 + (x1 - x0) * s, y0 + (y1 - y0) * s, 0.01 * np.arange(n), np.full(n, 0.6)]).tolist()


def sketch(arms, curve=None, time=0.0):
    strokes = [{"role": "spine", "points": line(400, 200, 400, 350)},
               {"role": "head", "points": line(385, 140, 415, 145)},
               {"role": "arm", "points": line(400, 200, *arms[0])},
               {"role": "arm", "points": line(400, 200, *arms[1])},
               {"role": "leg", "points": line(400, 350, 450, 500)},
               {"role": "leg", "points": line(400, 350, 350, 500)}]
    if curve is not None:
        strokes.append(curve)
    return {"format": "sketchanim.sketch/1", "canvas": [800, 600], "strokes": strokes, "time": time}


class ClipLibrary:
    """What the results panel asks a library for: one real clip's world positions."""

    def __init__(self, positions):
        self.positions = positions

    def clip_positions(self, clip_id):
        return self.positions


@pytest.fixture(scope="module")
def clip(mocap):
    from sketchanim.storage.loader import load_clip

    c = load_clip(mocap / CLIP)
    return np.asarray(c.positions, np.float32), float(c.fps)


def result(rank, world, fps, frame, poses=(), swap="none", score=0.9):
    return MatchResult(rank=rank, clip_id=1, source=CLIP, name="16_15", frame=frame, time=frame / fps,
                       score=score, azimuth_deg=30.0 * rank, elevation_deg=10.0, swap=swap, fps=fps,
                       n_frames=len(world), stature=1.7, poses=tuple(poses))


def two_pose_outcome(world, fps):
    """A two-pose query (pose 2 at +0.5 s) with a motion curve at the first pose's right-hand
    side and a rotation curve at the second's head, and three results."""
    motion = {"role": "motion", "joint": "l_hand", "points": line(520, 300, 600, 220, 20)}
    rotation = {"role": "rotation", "joint": "head",
                "points": [[400 + 40 * np.cos(a), 140 + 15 * np.sin(a), 0.01 * k, 0.6]
                           for k, a in enumerate(np.linspace(0, 1.6 * np.pi, 20))]}
    q = SketchQuery.from_sketches([sketch([(520, 300), (280, 300)], motion, 0.0),
                                   sketch([(500, 90), (300, 90)], rotation, 0.5)], top_k=3)
    half = int(round(0.5 * fps))
    hits = lambda f: (PoseHit(f, f / fps, 0.9, 1.0), PoseHit(f + half, (f + half) / fps, 0.8, 0.95))  # noqa: E731
    results = (result(0, world, fps, 150, hits(150), swap="arms"),
               result(1, world, fps, 300, hits(300)),
               result(2, world, fps, 400))  # an old-style result without poses: its frame alone
    return QueryOutcome(results, 12.5, 1000, q), half


@pytest.fixture
def panel(qtbot, clip):
    world, _ = clip
    model = ResultsModel()
    p = ResultsPanel(model, ClipLibrary(world), n_previews=3, cols=3)
    qtbot.addWidget(p)
    p.resize(640, 330)
    p.show()
    qtbot.waitExposed(p)
    p.set_playing(False)
    yield p
    p.close_scene()


def image_of(widget) -> np.ndarray:
    img = widget.grab().toImage().convertToFormat(QImage.Format.Format_RGB888)
    ptr = img.constBits()
    ptr.setsize(img.sizeInBytes())
    arr = np.frombuffer(ptr, np.uint8).reshape(img.height(), img.bytesPerLine())
    return arr[:, : img.width() * 3].reshape(img.height(), img.width(), 3).copy()


def near(img, xy, colour, r=2, tol=45):
    x, y = int(round(xy[0])), int(round(xy[1]))
    patch = img[max(y - r, 0):y + r + 1, max(x - r, 0):x + r + 1].reshape(-1, 3).astype(int)
    return bool((np.abs(patch - [colour.red(), colour.green(), colour.blue()]).max(axis=1) <= tol).any())


def test_set_outcome_keeps_the_outcome_and_drops_stale_answers(clip):
    world, fps = clip
    outcome, _ = two_pose_outcome(world, fps)
    m = ResultsModel()
    seen = []
    m.results_changed.connect(lambda: seen.append(len(m)))
    g1, g2 = m.next_generation(), m.next_generation()
    assert m.set_outcome(g2, outcome) is True
    assert m.outcome is outcome and m.results == outcome.results and m.elapsed_ms == 12.5
    assert m.query is outcome.query and m.selected == 0 and seen == [3]
    assert m.set_outcome(g1, QueryOutcome((), 1.0, 0)) is False  # older: nothing changes
    assert m.outcome is outcome and seen == [3]
    # the plain path still works and holds no outcome
    assert m.set_results(m.next_generation(), outcome.results[:1], 3.0) is True
    assert m.outcome is None and m.query is None and len(m) == 1
    m.clear()
    assert m.outcome is None and len(m) == 0


def test_curve_tracks_follow_the_swapped_joint_over_the_scored_window(clip):
    world, fps = clip
    outcome, half = two_pose_outcome(world, fps)
    q = outcome.query
    assert [c.joint for c in q.poses[0].motion] == ["l_hand"] and [c.joint for c in q.poses[1].rotation] == ["head"]
    r0, r1, r2 = outcome.results
    assert pose_frames(r0) == (150, 150 + half) and pose_frames(r2) == (400,)
    t = curve_tracks(q, r0, world)
    # the arms are swapped in this result: the sketch's l_hand is the clip's r_hand
    assert [(x.role, x.joint, x.pose) for x in t] == [("motion", "r_hand", 0), ("rotation", "head", 1)]
    lo, hi = curve_window(len(world), 150, fps)
    assert (t[0].lo, t[0].hi) == (lo, hi)
    np.testing.assert_array_equal(t[0].points, world[lo:hi, CANONICAL_INDEX["r_hand"]])
    lo2, hi2 = curve_window(len(world), 150 + half, fps)
    np.testing.assert_array_equal(t[1].points, world[lo2:hi2, CANONICAL_INDEX["head"]])
    assert [x.joint for x in curve_tracks(q, r1, world)] == ["l_hand", "head"]  # no swap
    # a result without key pose hits: the anchor's curves at its frame; later poses' unknown
    assert [(x.joint, x.lo) for x in curve_tracks(q, r2, world)] == [("l_hand", curve_window(len(world), 400, fps)[0])]
    assert curve_tracks(None, r0, world) == []
    # a pose not found in the clip (frame -1) has no trajectory and no mark
    lost = result(0, world, fps, 60, (PoseHit(60, 1.0, 0.9, 1.0), PoseHit(-1, -1.0, 0.0, 0.0)))
    assert [x.pose for x in curve_tracks(q, lost, world)] == [0] and pose_frames(lost) == (60,)


def test_tiles_mark_both_poses_and_draw_the_trajectories(panel, clip, qtbot, screenshots):
    world, fps = clip
    outcome, half = two_pose_outcome(world, fps)
    m = panel.model
    assert m.set_outcome(m.next_generation(), outcome)
    panel.tick(force=True)
    tiles = panel.tiles
    # the time bar: the anchor and the second pose's frames; the window holds both
    assert (tiles[0].timeline.match, tiles[0].timeline.marks) == (150, (150 + half,))
    assert (tiles[1].timeline.match, tiles[1].timeline.marks) == (300, (300 + half,))
    assert (tiles[2].timeline.match, tiles[2].timeline.marks) == (400, ())
    lo, hi = tiles[0].timeline.window
    assert lo <= 150 - fps * 0.9 and hi >= 150 + half + fps * 0.9
    assert "2 poses" in tiles[0].caption.text() and "poses" not in tiles[2].caption.text()
    assert "motion curve of pose 1: r_hand" in tiles[0].toolTip()
    bar = image_of(tiles[0].timeline)
    x_anchor, x_second = tiles[0].timeline.x_of(150), tiles[0].timeline.x_of(150 + half)
    assert near(bar, (x_anchor, 6), ANCHOR_COLOUR, 1) and near(bar, (x_second, 6), POSE_COLOUR, 1)
    assert not near(bar, (x_second, 6), ANCHOR_COLOUR, 0, tol=30)
    # the trajectories: the clip's joint through the tile's camera, painted over the image
    p = panel._previews[0]
    ren = panel.scene.renderer(0)
    motion_px = project_to_view(ren, p.tracks[0].points)
    colour, xy, at = tiles[0].image.tracks[0]
    assert colour == CURVE_COLOURS["motion"]
    np.testing.assert_allclose(xy, motion_px, atol=1e-6)
    assert at == p.frame - p.tracks[0].lo  # the dot: the joint at the frame shown (the match)
    img = image_of(tiles[0].image)
    inside = [pt for pt in motion_px if 3 <= pt[0] < img.shape[1] - 3 and 3 <= pt[1] < img.shape[0] - 3]
    assert len(inside) >= 0.8 * len(motion_px)
    hits = sum(near(img, pt, CURVE_COLOURS["motion"]) for pt in inside)
    assert hits >= 0.8 * len(inside), (hits, len(inside))
    rot = [pt for pt in tiles[0].image.tracks[1][1]]
    assert sum(near(img, pt, CURVE_COLOURS["rotation"]) for pt in rot) >= 0.8 * len(rot)
    # the joint at the frame shown is where the dot is: the hand of the figure drawn
    hand = project_to_view(ren, world[p.frame, CANONICAL_INDEX["r_hand"]][None])[0]
    np.testing.assert_allclose(xy[at], hand, atol=1e-6)
    # the third tile (no curves' poses hit beyond the anchor) still draws the anchor's curve
    assert [c for c, _, _ in tiles[2].image.tracks] == [CURVE_COLOURS["motion"]]
    path = screenshots / "result_tiles.png"
    assert panel.grab().save(str(path))
    # the camera follows the figure: later frames move the trajectory on the image with it
    panel._paused_t = 0.3
    panel.tick(force=True)
    assert p.frame != 150
    np.testing.assert_allclose(tiles[0].image.tracks[0][1], project_to_view(ren, p.tracks[0].points), atol=1e-6)
    # the large view of the selected result marks both poses too
    from sketchanim.app.results import PosePanel

    pose_panel = PosePanel(ClipLibrary(world), size=(200, 200))
    qtbot.addWidget(pose_panel)
    try:
        pose_panel.show_result(outcome.results[0])
        assert (pose_panel.timeline.match, pose_panel.timeline.marks) == (150, (150 + half,))
        lo, hi = pose_panel.window()
        assert lo == 150 - int(fps) and hi == 150 + half + int(fps)
    finally:
        pose_panel.close_scene()
    # results without their query: no trajectories
    assert m.set_results(m.next_generation(), outcome.results)
    panel.tick(force=True)
    assert all(t.image.tracks == [] for t in tiles)


def test_a_real_two_pose_query_with_a_curve_shows_on_the_tiles(qtbot, mocap_db, screenshots):
    """The engine's own answer (Library.query of a KeyPoseSet's query) drawn as it is."""
    from sketchanim.app.models.keypose_model import KeyPoseSet
    from sketchanim.app.models.sketch_model import SketchModel
    from sketchanim.storage.library import Library

    ks = KeyPoseSet(SketchModel((800, 600)))
    ks.pages[0].load_dict(sketch([(520, 300), (280, 300)], {"role": "motion", "points": line(520, 300, 600, 220, 20)}))
    ks.add_pose(0.5)
    ks.pages[1].load_dict(sketch([(500, 90), (300, 90)]))
    q = ks.query(top_k=3)
    assert q.is_multipose and q.n_curves == 1
    lib = Library(mocap_db)
    model = ResultsModel()
    panel = ResultsPanel(model, lib, n_previews=3, cols=3)
    qtbot.addWidget(panel)
    try:
        panel.resize(640, 330)
        panel.show()
        qtbot.waitExposed(panel)
        panel.set_playing(False)
        outcome = lib.query(q)
        assert outcome.query is q and len(outcome.results) >= 1
        assert model.set_outcome(model.next_generation(), outcome)
        panel.tick(force=True)
        for r, tile, p in zip(outcome.results, panel.tiles, panel._previews):
            frames = [h.frame for h in r.poses if h.frame >= 0]
            assert len(r.poses) == 2 and frames[0] == r.frame
            assert (tile.timeline.match, list(tile.timeline.marks)) == (frames[0], frames[1:])
            lo, hi = tile.timeline.window
            assert lo <= min(frames) and hi >= max(frames)
            # the anchor's curve follows the clip's joint that the result's swap gives
            assert q.poses[0].motion[0].joint == "l_hand"
            assert [(t.role, t.pose) for t in p.tracks] == [("motion", 0)]
            assert p.tracks[0].joint == ("r_hand" if r.swap in ("arms", "both") else "l_hand"), r.swap
            assert len(tile.image.tracks) == 1 and len(tile.image.tracks[0][1]) == p.tracks[0].hi - p.tracks[0].lo
        assert panel.grab().save(str(screenshots / "result_tiles_real_two_pose.png"))
    finally:
        panel.close_scene()
        lib.close()
