"""The window asks what the engine answers: a motion curve re-ranks, two key poses find both.

Drawn with QTabletEvents on the window's canvas (tests/app/_pen.py) over the session's library
of 8 CMU takes. Every answer the window shows is compared with ``Library.query`` of the same
SketchQuery (the one query path), and the answer is kept in the window's query log; a result
added to the sequence names that query. Screenshots: tests/screenshots/window_curve*.png and
window_two_poses.png.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QSettings, Qt  # noqa: E402

from _pen import draw_stroke, stylus_device  # noqa: E402  (tests/app is on sys.path)
from _window import show_window  # noqa: E402
from sketchanim.core.multipose import SIGMA_S  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX  # noqa: E402
from sketchanim.core.sketchgen import Camera, figure_height, generate_sketch  # noqa: E402
from sketchanim.core.sketchquery import SketchQuery  # noqa: E402


@pytest.fixture
def window(qtbot, mocap_db, data_dir, tmp_path):
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)
    lib = Library(mocap_db)
    w = show_window(qtbot, MainWindow(lib, settings=settings), synthetic_clock=True)
    yield w
    w.close()


def camera_for(world_pose: np.ndarray, width: int, height: int) -> Camera:
    """30 deg right of the figure's front, 8 deg up, the figure about 70% of the canvas high."""
    from sketchanim.app.views3d import heading

    yaw = np.degrees(heading(world_pose))
    scale = 0.7 * height / figure_height(world_pose)
    cam = Camera(float(yaw - 30.0), 8.0, float(scale), (0.0, 0.0))
    centre = cam.project(world_pose).mean(axis=0)
    return Camera(cam.azimuth_deg, cam.elevation_deg, cam.scale, tuple(np.array([width * 0.55, height / 2]) - centre))


def draw_figure(w, stylus, world_pose, cam, seed):
    canvas = w.canvas
    g = generate_sketch(world_pose, np.random.default_rng(seed), camera=cam, canvas=(canvas.width(), canvas.height()))
    for stroke in g.sketch.strokes:
        draw_stroke(canvas, stylus, stroke.points)


def wait_answer(qtbot, w):
    """Wait for the newest query's answer on screen; returns the outcome shown."""
    gen = w.results_model.generation
    qtbot.waitUntil(lambda: w.results_model.shown_generation == gen and not w.runner.busy
                    and w.live.outcome is not None, timeout=30000)
    return w.live.outcome


def ranking(results):
    return [(r.clip_id, r.frame) for r in results]


def same_answer(shown, engine):
    assert ranking(shown.results) == ranking(engine.results)
    assert [r.score for r in shown.results] == pytest.approx([r.score for r in engine.results], abs=1e-9)
    assert [[(p.frame, p.time) for p in r.poses] for r in shown.results] == \
        [[(p.frame, p.time) for p in r.poses] for r in engine.results]


def test_a_motion_curve_re_ranks_as_the_engine_scores_it(qtbot, window, screenshots):
    """A figure of 16_15 frame 390, then its left foot's true trajectory over the second
    around it drawn as a motion curve (M, then the pen): the results change to exactly what the
    engine's curve scoring (Eq. 5) gives for the same strokes. Another moment of the clip has a
    similar pose (frame 246); the curve, whose foot moves as drawn only at the drawn moment,
    puts the drawn moment first, further ahead of every other moment than the pose alone did."""
    w = window
    lib = w.library
    stylus = stylus_device()
    target = next(c for c in lib.clips() if c.source.endswith("16_15.amc"))
    world = lib.clip_positions(target.id)
    frame, joint = 390, "l_foot"
    cam = camera_for(world[frame], w.canvas.width(), w.canvas.height())
    draw_figure(w, stylus, world[frame], cam, seed=3)
    before = wait_answer(qtbot, w)
    strokes = w.keyposes.to_dicts(posed_only=True)
    assert len(strokes) == 1 and len(strokes[0]["strokes"]) == 6
    plain = lib.query(SketchQuery.from_sketches(strokes, w.top_k))
    same_answer(before, plain)
    near = 0.1 * target.fps  # the drawn moment, give or take 0.1 s

    def lead(outcome) -> float:
        """The drawn moment's score (0 when absent) less the best other result's."""
        drawn = [r.score for r in outcome.results if r.clip_id == target.id and abs(r.frame - frame) <= near]
        others = [r.score for r in outcome.results if not (r.clip_id == target.id and abs(r.frame - frame) <= near)]
        return (max(drawn) if drawn else 0.0) - (max(others) if others else 0.0)

    w.grab().save(str(screenshots / "window_curve_before.png"))

    half = round(0.5 * target.fps)
    xy = np.array([cam.project(world[k])[CANONICAL_INDEX[joint]] for k in range(frame - half, frame + half + 1)])
    t = np.linspace(0.0, 0.6, len(xy))
    qtbot.keyClick(w.canvas, Qt.Key.Key_M)
    assert w.sketch.curve_mode == "motion"
    n_before = len(w.query_log)
    draw_stroke(w.canvas, stylus, np.c_[xy, t, np.full(len(t), 0.6)])
    assert len(w.sketch.curves) == 1 and w.sketch.curve_joint(0) == joint
    after = wait_answer(qtbot, w)
    w.grab().save(str(screenshots / "window_curve.png"))

    asked = w.keyposes.to_dicts(posed_only=True)
    assert [s["role"] for s in asked[0]["strokes"]][-1] == "motion" and asked[0]["strokes"][-1]["joint"] == joint
    query = SketchQuery.from_sketches(asked, w.top_k)
    assert query.n_curves == 1
    with_curve = lib.query(query)
    same_answer(after, with_curve)  # the window shows the engine's curve ranking...
    assert ranking(with_curve.results) != ranking(plain.results)  # ...which is not the pose's alone
    assert after.query is not None and after.query.n_curves == 1
    assert after.results[0].clip_id == target.id and abs(after.results[0].frame - frame) <= near, \
        ranking(after.results)[:3]
    assert lead(after) > lead(before), (lead(before), lead(after), ranking(before.results)[:3])

    # the log holds the curve query with its answer, and a block added from it names them
    i = len(w.query_log) - 1
    assert i >= n_before
    q = w.query_log.queries[i]
    assert q["curves"] == 1 and q["matches"]["results"] == [r.record() for r in after.results]
    assert w.query_log.sketches_of(i) == asked
    w.results_model.select(1)
    w.add_selected()
    b = w.sequence.blocks[-1]
    assert (b.clip_id, b.info["query"], b.info["result"]) == (after.results[1].clip_id, i, 1)


def test_two_key_poses_find_the_window_holding_both(qtbot, window, screenshots):
    """Pose 1 at 05_03 frame 60, pose 2 (added at +1.5 s, drawn on its own page) at the frame
    1.5 s later: the top result holds both poses 1.5 s apart, each matched frame scoring well,
    and the answer is the engine's for the same SketchQuery (eq. 6)."""
    w = window
    lib = w.library
    stylus = stylus_device()
    target = next(c for c in lib.clips() if c.source.endswith("05_03.amc"))
    world = lib.clip_positions(target.id)
    f1 = 60
    f2 = f1 + round(1.5 * target.fps)
    cam = camera_for(world[f1], w.canvas.width(), w.canvas.height())
    draw_figure(w, stylus, world[f1], cam, seed=3)
    wait_answer(qtbot, w)
    first_page = w.keyposes.current_model

    qtbot.mouseClick(w.time_strip.add_button, Qt.MouseButton.LeftButton)  # "+ pose": 1.5 s after the last
    assert w.keyposes.times == (0.0, 1.5) and w.keyposes.current == 1
    page = w.keyposes.current_model
    assert page is not first_page and w.canvas.model is page, "the canvas draws on the new key pose's page"
    draw_figure(w, stylus, world[f2], cam, seed=4)
    assert len(page.body) == 6 and all(s is not None for s in page.body)
    shown = wait_answer(qtbot, w)
    w.grab().save(str(screenshots / "window_two_poses.png"))

    query = w.keyposes.query(w.top_k)
    assert query.is_multipose and [k.time for k in query.poses] == [0.0, 1.5]
    same_answer(shown, lib.query(query))
    assert shown.query is not None and shown.query.is_multipose

    top = shown.results[0]
    assert top.clip_id == target.id
    p1, p2 = top.poses
    assert abs((p2.time - p1.time) - 1.5) <= SIGMA_S, (p1, p2)
    assert min(p1.score, p2.score) >= 0.9 and min(p1.weight, p2.weight) >= 0.5, (p1, p2)
    # the frames found are the ones drawn (a quarter of a second at most)
    assert abs(p1.frame - f1) <= 0.25 * target.fps and abs(p2.frame - f2) <= 0.25 * target.fps, (p1, p2)
    i = len(w.query_log) - 1
    assert [d["time"] for d in w.query_log.sketches_of(i)] == [0.0, 1.5]
