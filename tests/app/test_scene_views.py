"""The forensic scene shows in every 3D view: after a floor plan is imported in the window, the
pose view and every result preview show the plan's colour on the ground under the figure
(app/results.py's module docstring: the scene's origin on the floor under the matched pose), and
removing the scene removes it. Screenshot: tests/screenshots/forensic_scene_views.png.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from test_forensic_ui import PLAN_RGB, _floor_plan, open_window  # noqa: E402  (tests/app is on sys.path)


def plan_share(img: np.ndarray) -> float:
    """Fraction of an image's pixels within 30 levels of the plan's magenta."""
    f = img.reshape(-1, 3).astype(int)
    return float((np.abs(f - np.array(PLAN_RGB)).max(axis=1) < 30).mean())


def save_side_by_side(qtbot, w, path) -> None:
    """The Results and Pose docks (tabbed in one place) grabbed one after the other, side by side."""
    from PyQt6.QtGui import QPainter, QPixmap

    shots = []
    for key, panel in (("results", w.results), ("pose", w.pose_panel)):
        w.docks[key].raise_()
        qtbot.wait(50)
        if key == "results":
            panel.tick(force=True)
        else:
            panel.render()
        shots.append(w.docks[key].grab())
    out = QPixmap(sum(s.width() for s in shots), max(s.height() for s in shots))
    out.fill()
    qp = QPainter(out)
    x = 0
    for s in shots:
        qp.drawPixmap(x, 0, s)
        x += s.width()
    qp.end()
    out.save(str(path))


def fake_results(library, n: int = 3):
    """``n`` results at the middle frames of the longest clips, seen from above at 35 deg (so
    the ground shows)."""
    from sketchanim.storage.library import MatchResult

    clips = sorted(library.clips(), key=lambda c: -c.n_frames)[:n]
    return [MatchResult(rank=k, clip_id=c.id, source=c.source, name=c.name, frame=c.n_frames // 2,
                        time=(c.n_frames // 2) / c.fps, score=0.9 - 0.1 * k, azimuth_deg=30.0,
                        elevation_deg=35.0, swap="none", fps=c.fps, n_frames=c.n_frames, stature=c.stature)
            for k, c in enumerate(clips)]


def test_floor_plan_shows_in_the_pose_view_and_the_previews(qtbot, mocap_db, data_dir, tmp_path, screenshots):
    from sketchanim.app.results import scene_origin
    from sketchanim.core.skeleton import CANONICAL_INDEX

    w = open_window(qtbot, mocap_db, tmp_path)
    try:
        results = fake_results(w.library)
        m = w.results_model
        assert m.set_results(m.next_generation(), results)
        qtbot.waitUntil(lambda: w.pose_panel.result == results[0] and w.pose_panel.last_image is not None,
                        timeout=5000)
        w.results.tick(force=True)
        assert plan_share(w.pose_panel.last_image) == 0.0
        assert all(plan_share(w.results.tile_image(i)) == 0.0 for i in range(len(results)))

        # a 3 m plan centred on the scene origin: it lies under every figure
        w.import_floor_plan(_floor_plan(tmp_path / "plan.png"), 0.01, origin_px=(150, 150))
        w.results.tick(force=True)
        pose_share = plan_share(w.pose_panel.last_image)
        assert pose_share > 0.05, f"floor plan pixels in the pose view: {pose_share:.3f}"
        for i in range(len(results)):
            share = plan_share(w.results.tile_image(i))
            assert share > 0.05, f"floor plan pixels in preview {i}: {share:.3f}"
        # the scene's origin is on the clip's floor under the matched frame's pelvis
        world = w.library.clip_positions(results[0].clip_id)
        pel = world[results[0].frame, CANONICAL_INDEX["pelvis"]]
        actor = w.pose_panel.scene._context_actors[0][0]
        assert np.allclose(actor.GetPosition(), scene_origin(world[results[0].frame], w.pose_panel.floor))
        assert actor.GetPosition()[0] == pytest.approx(pel[0], abs=1e-5)
        assert actor.GetPosition()[2] == pytest.approx(pel[2], abs=1e-5)

        # another result selected: the plan follows it
        m.select(1)
        qtbot.waitUntil(lambda: w.pose_panel.result == results[1], timeout=5000)
        assert plan_share(w.pose_panel.last_image) > 0.05
        save_side_by_side(qtbot, w, screenshots / "forensic_scene_views.png")

        # no scene (a new project): gone from both
        w.results.set_context(None)
        w.pose_panel.set_context(None)
        assert plan_share(w.pose_panel.last_image) == 0.0
        assert all(plan_share(w.results.tile_image(i)) == 0.0 for i in range(len(results)))
        assert w.pose_panel.scene._context_actors == [[]]
    finally:
        w.close()
