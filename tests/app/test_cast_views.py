"""What the window shows of two characters: a track each on the timeline, both figures in 3D.

The scene is tests/_two_people.py's (two CMU walks, B placed 1.2 m in front of A facing it,
starting 0.5 s later; tests/app/_cast_scene.py composes it). The timeline must draw B's block
read-only on its own track at its scene time and report a click on it; the animation panel
must draw B in its (dimmed) colour at the playhead's scene time, not before B enters the
scene, and not at all once B is removed. Screenshots: tests/screenshots/cast_timeline.png,
cast_3d.png.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QPoint, Qt  # noqa: E402

from _cast_scene import COLOURS, two_people_cast  # noqa: E402  (tests/app is on sys.path)


@pytest.fixture(scope="module")
def two_people(tmp_path_factory):
    from _two_people import two_people_db

    d = tmp_path_factory.mktemp("two_people")
    db = two_people_db(d / "two_people.sqlite")
    cast, timelines, specs = two_people_cast(db, d)
    return db, cast, timelines, specs


def colour_pixels(img: np.ndarray, rgb, tol: int = 10) -> int:
    """Pixels of ``img [h, w, 3]`` within ``tol`` levels of ``rgb`` (0..1 or 0..255)."""
    c = np.asarray(rgb, np.float64)
    c = np.round(c * 255.0) if c.max() <= 1.0 else c
    return int((np.abs(img.reshape(-1, 3).astype(int) - c.astype(int)).max(axis=1) <= tol).sum())


def qimage_rgb(qimg) -> np.ndarray:
    from sketchanim.app.animation_sketch_view import _qimage_rgb

    return _qimage_rgb(qimg)


def test_timeline_shows_a_track_per_character(qtbot, two_people, screenshots):
    from sketchanim.app.models.sequence_model import SequenceModel
    from sketchanim.app.timeline_view import TimelineView

    _db, cast, tls, _specs = two_people
    view = TimelineView(SequenceModel(tls["A"]))
    qtbot.addWidget(view)
    view.resize(900, view.sizeHint().height())
    view.show()
    single = (view.lane_y(0), view.strip_y(), view.x0(), view.total_height(), view.time_to_x(1.0))
    assert single[:3] == (view.RULER_H + 4, view.lane_y(1) + view.LANE_H + 6, view.MARGIN)

    tracks = [("A", COLOURS["A"], tls["A"]), ("B", COLOURS["B"], tls["B"])]
    view.set_cast_tracks(tracks, 0)
    view.fit()
    assert view.several and len(view.cast_tracks) == 2
    assert view.x0() == view.MARGIN + view.HEADER_W
    assert view.total_height() > single[3] and view.minimumHeight() == view.total_height()
    # A's track first and editable (its lanes), B's below it, read-only
    assert view.lane_y(0) == view.track_top(0) == view.RULER_H + 4
    assert view.track_top(1) == view.track_rect(0).bottom() + view.TRACK_GAP
    # B's block at its scene time: starts 0.5 s, plays its frames at 120 fps
    b = tls["B"][0]
    r = view.other_block_rect(1, 0)
    assert r.left() == pytest.approx(view.time_to_x(0.5))
    assert r.width() == pytest.approx((b.end - b.start) * view.px_per_s)
    assert b.end == pytest.approx(cast.member("B").end_s + 1 / 120.0)
    assert view.track_rect(1).contains(r.center())
    # the fit shows both characters' blocks
    assert view.time_to_x(max(tls["A"].end, tls["B"].end)) <= view.width()

    # a click on B's track reports B; a click on A's block selects it, no track change
    with qtbot.waitSignal(view.track_clicked, timeout=1000) as sig:
        qtbot.mouseClick(view, Qt.MouseButton.LeftButton, pos=r.center().toPoint())
    assert sig.args == [1]
    clicked = []
    view.track_clicked.connect(clicked.append)
    qtbot.mouseClick(view, Qt.MouseButton.LeftButton, pos=view.block_rect(0).center().toPoint())
    assert clicked == [] and view.selected == 0

    # contact intervals on the ruler, at their scene times
    from sketchanim.core.cast import measure

    contacts = [(c.start_s, c.end_s) for c in measure(cast, _specs[0]).contacts]
    assert contacts
    view.set_contacts(contacts)
    (cr,) = view.contact_rects()
    assert cr.left() == pytest.approx(view.time_to_x(contacts[0][0]))
    assert cr.right() == pytest.approx(view.time_to_x(contacts[0][1]))

    view.set_composed(cast.member("A").composed)  # A's provenance strip and the playhead
    view.set_playhead(110)
    view.resize(900, view.total_height())
    qtbot.wait(20)
    shot = view.grab()
    shot.save(str(screenshots / "cast_timeline.png"))
    img = qimage_rgb(shot.toImage())
    band = img[int(r.top()) + 2:int(r.bottom()) - 2, int(r.left()) + 2:int(r.right()) - 2]
    # B's block is filled with B's colour (translucent over the track)
    assert np.abs(band.reshape(-1, 3).astype(int).mean(axis=0) - np.array([31, 119, 180])).max() < 90
    assert band[..., 2].mean() > band[..., 0].mean() + 40

    # B selected: A's track becomes the read-only one and a click on it reports 0
    view.set_cast_tracks(tracks, 1)
    assert view.lane_y(0) == view.track_top(1) > view.track_top(0)
    ra = view.other_block_rect(0, 0)
    with qtbot.waitSignal(view.track_clicked, timeout=1000) as sig:
        qtbot.mouseClick(view, Qt.MouseButton.LeftButton, pos=QPoint(int(ra.center().x()), int(ra.center().y())))
    assert sig.args == [0]

    # one character again: today's geometry exactly
    view.set_cast_tracks([], 0)
    assert (view.lane_y(0), view.strip_y(), view.x0(), view.total_height()) == single[:4]


@pytest.fixture
def panel(qtbot, two_people):
    from sketchanim.app.animation import AnimationPanel
    from sketchanim.app.models.sequence_model import SequenceModel
    from sketchanim.storage.library import Library

    db, _cast, tls, _ = two_people
    lib = Library(db)
    p = AnimationPanel(SequenceModel(tls["A"]), lib, size=(480, 360))
    qtbot.addWidget(p)
    p.resize(560, 520)
    p.show()
    qtbot.wait(50)
    p.rebuild()  # the sequence model started with A's blocks: no change event composed them
    yield p
    p.close_scene()
    lib.close()


def test_animation_panel_draws_every_character(qtbot, panel, two_people, screenshots):
    from sketchanim.app.animation_cast import dimmed
    from sketchanim.app.views3d import hex_rgb, project_to_view

    _db, cast, _tls, _ = two_people
    assert panel.composed is not None, panel.error
    b = cast.member("B")
    b_rgb = dimmed(COLOURS["B"])
    panel.set_selected_character("A", COLOURS["A"])
    panel.seek(60)  # 0.5 s: B enters the scene at 0.5 s
    assert colour_pixels(panel.last_image, b_rgb) == 0
    single_a = colour_pixels(panel.last_image, hex_rgb(COLOURS["A"]))
    assert single_a > 200

    panel.set_others([("B", COLOURS["B"], b.composed.positions, b.start_s, b.fps)])
    counts = {}
    for f in (30, 84, 180, 300):
        panel.seek(f)
        t = panel.scene_time()
        assert t == pytest.approx(f / 120.0)
        counts[f] = colour_pixels(panel.last_image, b_rgb)
        assert colour_pixels(panel.last_image, hex_rgb(COLOURS["A"])) > 150
        if t < b.start_s:
            assert counts[f] == 0 and panel.others_shown == []
        else:
            assert counts[f] > 150, (f, counts[f])
            assert panel.others_shown == ["B"]
            # B where the cast says it is, and in view (the camera keeps both characters)
            want = cast.positions_at("B", [t])[0]
            got = panel.other_figures[0]._xyz
            assert np.allclose(got, want, atol=1e-4)
            xy = project_to_view(panel.scene.renderer(0), want)
            h, w = panel.last_image.shape[:2]
            assert (xy[:, 0] > 0).all() and (xy[:, 0] < w).all() and (xy[:, 1] > 0).all() and (xy[:, 1] < h).all()
    assert counts[84] != counts[180] != counts[300]  # B moves (and turns) as the playhead moves

    panel.seek(72)  # 0.6 s: B has entered, 1 m in front of A, walking toward it
    panel.grab().save(str(screenshots / "cast_3d.png"))

    # B after its last frame: not drawn; B removed: not drawn
    late = b.composed.positions[:120]
    panel.set_others([("B", COLOURS["B"], late, b.start_s, b.fps)])
    panel.seek(300)
    assert colour_pixels(panel.last_image, b_rgb) == 0 and panel.others_shown == []
    panel.set_others([])
    panel.seek(180)
    assert colour_pixels(panel.last_image, b_rgb) == 0
    assert not panel.other_figures[0].bone_actor.GetVisibility()


def test_others_over_the_photo_and_alone(qtbot, panel, two_people):
    """Over the sketch's photo the others are drawn through the same fixed camera and each is
    measured against its own sketched figure; with nothing composed for the selected character
    the others still show, at the scene time asked."""
    from sketchanim.app.animation_cast import dimmed
    from sketchanim.app.animation_sketch_view import PhotoView
    from sketchanim.app.views3d import SketchProjection, camera_vectors
    from sketchanim.core.skeleton import CANONICAL_NAMES

    _db, cast, _tls, _ = two_people
    b = cast.member("B")
    b_rgb = dimmed(COLOURS["B"])
    frame = 110
    panel.set_others([("B", COLOURS["B"], b.composed.positions, b.start_s, b.fps)])
    panel.seek(frame)
    t = panel.scene_time()
    d, up = camera_vectors(0.0, 5.0, 0.0)
    pa = np.asarray(panel.positions[frame], np.float64)
    pr = SketchProjection(tuple(np.cross(up, d)), tuple(up), tuple(d), 120.0, (0.0, 0.0), (800, 600),
                          float(pa[0] @ d), 0.0, 18, "none")
    centre = pr.project(pa[0])
    pr = SketchProjection(pr.right, pr.up, pr.direction, pr.scale, (400.0 - centre[0], 300.0 - centre[1]),
                          pr.canvas, pr.depth, 0.0, 18, "none")
    pb = cast.positions_at("B", [t])[0]
    # B's sketch: its pose through the same camera, 3 px to the right
    joints_b = {n: tuple(pr.project(pb[k]) + np.array([3.0, 0.0])) for k, n in enumerate(CANONICAL_NAMES)}
    panel.set_others([("B", COLOURS["B"], b.composed.positions, b.start_s, b.fps, joints_b)])
    panel.photo_view = PhotoView(pr, np.full((600, 800, 3), 200, np.uint8), 1.0, 0, frame)
    panel.seek(frame)
    assert colour_pixels(panel.last_image, b_rgb) > 100
    note = panel.others_fit_note(frame)
    assert note == "; B fits its 18 sketched joints to 3.0 px RMS"
    # B's sketch with its left and right labels swapped fits as well (labels only group limbs)
    swapped = dict(joints_b)
    for j in ("shoulder", "elbow", "hand"):
        swapped[f"l_{j}"], swapped[f"r_{j}"] = joints_b[f"r_{j}"], joints_b[f"l_{j}"]
    panel.set_others([("B", COLOURS["B"], b.composed.positions, b.start_s, b.fps, swapped)])
    assert panel.others_fit_note(frame) == note
    # before B enters the scene there is nothing to fit
    assert panel.others_fit_note(10) == "; B is not in the scene at this time"
    panel.photo_view = None

    # A with no blocks (a character just added): B alone, at the time asked
    panel.sequence.do("remove", 0)
    assert panel.n_frames == 0
    panel.set_scene_time(1.5)
    assert panel.others_shown == ["B"] and colour_pixels(panel.last_image, b_rgb) > 150
    assert np.allclose(panel.other_figures[0]._xyz, cast.positions_at("B", [1.5])[0], atol=1e-4)
    panel.set_scene_time(0.2)
    assert panel.others_shown == []
