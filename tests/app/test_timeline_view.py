"""The sequence editor in the window, driven with the mouse, on a real motion-capture library.

Two blocks of real CMU takes (the session library of tests/app/conftest.py) are put on the
timeline; their edges are dragged to trim and stretch them and the second block's body is dragged
into the first to make a blend. Every edit must change the Timeline by what the drag distance
means (``px_per_s / fps`` pixels per source frame), show up in the composition's provenance
(blend / resampled frames) and be undone and redone. A project saved and reopened gives the
same timeline and edit log; an autosave is recovered; the composition exports as a BVH.
Screenshots go to tests/screenshots/timeline_*.png.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QPoint, QSettings, Qt  # noqa: E402
from PyQt6.QtGui import QColor  # noqa: E402

from _window import show_window  # noqa: E402  (tests/app is on sys.path)

LEFT = Qt.MouseButton.LeftButton
NO_MOD = Qt.KeyboardModifier.NoModifier


def open_window(qtbot, mocap_db, tmp_path, **kw):
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    settings = QSettings(str(tmp_path / f"settings{next(_n)}.ini"), QSettings.Format.IniFormat)
    w = show_window(qtbot, MainWindow(Library(mocap_db), settings=settings, **kw))
    w.docks["animation"].hide()  # the whole bottom row for the timeline: more pixels per frame
    w.docks["results"].hide()
    w.docks["pose"].hide()
    qtbot.wait(50)
    return w


_n = itertools.count()


@pytest.fixture
def window(qtbot, mocap_db, data_dir, tmp_path):
    w = open_window(qtbot, mocap_db, tmp_path)
    yield w
    w.close()


def add_blocks(w, seconds: float = 2.0):
    """Blocks of the two longest clips at one frame rate, ``seconds`` long each from the middle of
    their clip, the matched frame in the middle of the window."""
    clips = sorted(w.library.clips(), key=lambda c: -c.n_frames)
    pair = next((a, b) for a in clips for b in clips if a.id != b.id and a.fps == b.fps)
    for c in pair:
        n = int(round(seconds * c.fps))
        assert c.n_frames >= n, f"{c.source}: {c.n_frames} frames, need {n}"
        lo = (c.n_frames - n) // 2
        w.sequence.append(c.id, c.source, lo, lo + n - 1, c.fps, lo + n // 2, n_source_frames=c.n_frames)
    w.timeline_view.fit()
    return pair


def drag(qtbot, widget, a, b, mod=NO_MOD, steps: int = 6):
    a, b = QPoint(int(round(a[0])), int(round(a[1]))), QPoint(int(round(b[0])), int(round(b[1])))
    qtbot.mousePress(widget, LEFT, mod, a)
    for k in range(1, steps + 1):
        qtbot.mouseMove(widget, a + (b - a) * (k / steps))
    qtbot.mouseRelease(widget, LEFT, mod, b)


def kinds(w) -> np.ndarray:
    c = w.animation.composed
    assert c is not None, w.animation.error
    return np.bincount(c.provenance.kind, minlength=4)  # retrieved, blend, interpolated, resampled


def test_trim_move_blend_stretch_with_the_mouse_and_undo(qtbot, window, screenshots):
    w = window
    view = w.timeline_view
    add_blocks(w)
    tl0 = w.sequence.timeline
    fps = tl0.fps
    pps = view.px_per_s
    assert pps / fps > 0.3  # a frame is a fraction of a pixel: drags below are many frames
    assert [j.kind for j in tl0.joins()] == ["adjacent"]
    assert kinds(w)[1:].sum() == 0  # end to end at the source rate: every frame retrieved
    view.grab().save(str(screenshots / "timeline_start.png"))

    # 1. trim the end of block 0: drag its right edge 60 px left
    r = view.block_rect(0)
    y = r.center().y()
    drag(qtbot, view, (r.right() - 2, y), (r.right() - 62, y))
    tl1 = w.sequence.timeline
    expect = round(-60 / pps * fps)
    assert tl1[0].to_frame - tl0[0].to_frame == pytest.approx(expect, abs=1)
    assert tl1[0].from_frame == tl0[0].from_frame and tl1[0].start == tl0[0].start
    assert tl1[1] == tl0[1]
    assert [j.kind for j in tl1.joins()] == ["gap"]  # block 1 did not move: interpolated bridge
    assert kinds(w)[2] > 0
    view.grab().save(str(screenshots / "timeline_trim_gap.png"))

    # 2. trim the start of block 1: drag its left edge 40 px right; the kept frames stay put
    r = view.block_rect(1)
    y1 = r.center().y()
    drag(qtbot, view, (r.left() + 2, y1), (r.left() + 42, y1))
    tl2 = w.sequence.timeline
    n = tl2[1].from_frame - tl1[1].from_frame
    assert n == pytest.approx(round(40 / pps * fps), abs=1) and n > 0
    assert tl2[1].start == pytest.approx(tl1[1].start + n / fps)
    assert tl2[1].to_frame == tl1[1].to_frame

    # 3. move block 1 into block 0 by its body: 0.6 s of overlap -> a blend
    r = view.block_rect(1)
    dx = -((tl2[1].start - tl2[0].end) + 0.6) * pps
    drag(qtbot, view, (r.center().x(), y1), (r.center().x() + dx, y1))
    tl3 = w.sequence.timeline
    assert tl3[1].start == pytest.approx(tl2[1].start + dx / pps, abs=1.5 / fps)
    assert (tl3[1].from_frame, tl3[1].to_frame) == (tl2[1].from_frame, tl2[1].to_frame)
    (j,) = tl3.joins()
    assert j.kind == "overlap" and j.n_frames == pytest.approx(0.6 * fps, abs=2)
    k = kinds(w)
    assert k[1] == j.n_frames and k[2] == 0  # the overlap's frames are blended, nothing interpolated
    c = w.animation.composed
    assert c.n_frames == c.layout.n_frames and len(c.blends) == 1
    view.grab().save(str(screenshots / "timeline_blend.png"))

    # 4. Alt+drag the right edge of block 1: stretched by 0.5 s (resampled, same frames)
    r = view.block_rect(1)
    drag(qtbot, view, (r.right() - 2, y1), (r.right() - 2 + 0.5 * pps, y1), Qt.KeyboardModifier.AltModifier)
    tl4 = w.sequence.timeline
    b = tl4[1]
    assert (b.from_frame, b.to_frame, b.start) == (tl3[1].from_frame, tl3[1].to_frame, tl3[1].start)
    assert b.play_duration == pytest.approx(tl3[1].play_duration + 0.5, abs=1.5 / fps)
    assert b.speed < 1.0 and kinds(w)[3] > 0
    w.grab().save(str(screenshots / "timeline_window.png"))
    view.grab().save(str(screenshots / "timeline_stretch.png"))

    # rotate block 1 (align facing) through the view's API the dialog calls
    assert view.rotate_block(1, 90.0)
    tl5 = w.sequence.timeline
    assert tl5[1].yaw_deg == 90.0 and tl5[0] == tl4[0]

    # undo with Ctrl+Z while the timeline has the focus, back to the start; redo all of it
    view.setFocus()
    qtbot.waitUntil(view.hasFocus)
    for want in (tl4, tl3, tl2, tl1, tl0):
        qtbot.keyClick(view, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
        assert w.sequence.timeline == want
    qtbot.keyClick(view, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)  # adding a block is an edit too
    assert len(w.sequence.timeline) == 1
    qtbot.keyClick(view, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.ShiftModifier)
    assert w.sequence.timeline == tl0
    for want in (tl1, tl2, tl3, tl4, tl5):
        w.act_redo.trigger()  # the window's Redo goes to the timeline while it has the focus
        assert w.sequence.timeline == want
    assert kinds(w)[1] > 0 and kinds(w)[3] > 0
    assert w.sketch.is_empty  # the sketch's undo was not touched


def test_playhead_scrubs_the_animation(qtbot, window, screenshots):
    w = window
    w.docks["animation"].show()
    add_blocks(w)
    view = w.timeline_view
    view.fit()
    anim = w.animation
    anim.set_playing(False)
    c = anim.composed
    target = 150
    x = view.frame_to_x(target + 0.5)
    drag(qtbot, view, (view.frame_to_x(10.5), 8), (x, 8))
    assert anim.frame == target and view.playhead == target
    assert anim.fps == pytest.approx(c.fps) and anim.n_frames == c.n_frames
    # playing moves the playhead with the animation
    anim.set_playing(True)
    qtbot.waitUntil(lambda: view.playhead != target, timeout=5000)
    anim.set_playing(False)
    assert view.playhead == anim.frame
    w.grab().save(str(screenshots / "timeline_playhead.png"))


def test_thumbnails_are_rendered_once(window):
    w = window
    add_blocks(w)
    th = w.thumbnails
    w.timeline_view.grab()
    n = th.n_renders
    assert n == 2
    pix = th(w.sequence.timeline[0])
    assert th.n_renders == n and pix is not None and pix.width() == th.size[0]
    img = pix.toImage()
    from sketchanim.app.views3d import BACKGROUND, FIGURE_COLOUR

    rgb = np.array([[QColor(img.pixel(x, y)).getRgb()[:3] for x in range(pix.width())] for y in range(pix.height())])
    fig = (np.abs(rgb - np.array(FIGURE_COLOUR) * 255).max(axis=2) < 60).sum()
    bg = (np.abs(rgb - np.array(BACKGROUND) * 255).max(axis=2) < 10).sum()
    assert fig > 40 and bg > rgb.shape[0] * rgb.shape[1] / 2, (fig, bg)  # a figure on the background


def test_project_save_reopen_recover_and_export(qtbot, window, mocap_db, data_dir, tmp_path, screenshots):
    from sketchanim.storage.bvh import read_bvh

    w = window
    add_blocks(w)
    view = w.timeline_view
    r = view.block_rect(1)
    drag(qtbot, view, (r.center().x(), r.center().y()), (r.center().x() - 0.5 * view.px_per_s, r.center().y()))
    assert [j.kind for j in w.sequence.timeline.joins()] == ["overlap"]
    assert w.windowTitle().startswith("Untitled*")
    path = w.save_project(tmp_path / "walk_run")
    assert path.name == "walk_run.sketchanim" and path.is_file()
    assert w.windowTitle().startswith("walk_run - ") and not w.dirty
    saved_tl, saved_edits = w.sequence.timeline, w.sequence.history.edits

    # the composition exports as a BVH with every composed frame
    bvh = w.export_animation(tmp_path / "out.bvh")
    doc = read_bvh(bvh)
    assert doc.motion.n_frames == w.animation.composed.n_frames
    assert doc.frame_time == pytest.approx(1.0 / w.animation.composed.fps, rel=1e-4)

    # reopen in another window: the same timeline, edit log and undo states
    w2 = open_window(qtbot, mocap_db, tmp_path)
    w2.open_project(path)
    assert w2.sequence.timeline == saved_tl
    assert w2.sequence.history.edits[: len(saved_edits)] == saved_edits
    assert w2.windowTitle().startswith("walk_run - ") and not w2.dirty
    assert w2.animation.composed.n_frames == w.animation.composed.n_frames
    assert w2.sequence.undo() and w2.sequence.timeline[1].start != saved_tl[1].start
    w2.grab().save(str(screenshots / "timeline_reopened.png"))
    w2.close()

    # an unsaved edit is autosaved; opening the project again offers (here: accepts) recovery
    w.sequence.do("rotate", 0, 45.0)
    assert w.dirty and w.windowTitle().startswith("walk_run*")
    assert w.autosaver.save_now() is not None
    edited = w.sequence.timeline
    w3 = open_window(qtbot, mocap_db, tmp_path, ask_recovery=lambda p: p == path)
    w3.open_project(path)
    assert w3.sequence.timeline == edited and w3.dirty
    w3.new_project()
    assert len(w3.sequence) == 0 and w3.windowTitle().startswith("Untitled - ")
    w3.open_project(path, recover_autosave=False)  # declined: the saved file, autosave dropped
    assert w3.sequence.timeline == saved_tl and not w3.dirty
    w3.close()


def test_menu_rotate_and_retrieved_only(qtbot, window):
    w = window
    add_blocks(w)
    view = w.timeline_view
    panel = w.sequence_panel
    menu = view.context_menu(view.block_rect(1).center())
    assert view.selected == 1
    acts = {a.text(): a for a in menu.actions()}
    acts["Turn +90\N{DEGREE SIGN}"].trigger()
    assert w.sequence.timeline[1].yaw_deg == 90.0
    assert w.sequence.undo_label == "turn block 2 by 90 deg"
    # the composition turns block 1 by the extra 90 degrees about the vertical at its join
    from sketchanim.core import quat

    c = w.animation.composed
    f = c.layout.first[1] + 5
    yaw_turned = quat.yaw(c.motion.rotations[f, 0])
    w.sequence.undo()
    yaw_plain = quat.yaw(w.animation.composed.motion.rotations[f, 0])
    d = np.degrees(np.angle(np.exp(1j * (yaw_turned - yaw_plain))))
    assert abs(d - 90.0) < 1.0, d

    # retrieved-only: allowed while the blocks butt; a gap made afterwards is refused
    panel.retrieved_only.setChecked(True)
    assert w.sequence.retrieved_only and w.act_retrieved_only.isChecked()
    r = view.block_rect(1)
    before = w.sequence.timeline
    drag(qtbot, view, (r.center().x(), r.center().y()), (r.center().x() + 0.5 * view.px_per_s, r.center().y()))
    assert w.sequence.timeline == before
    assert "retrieved_only" in w.statusBar().currentMessage()
    panel.retrieved_only.setChecked(False)
    drag(qtbot, view, (r.center().x(), r.center().y()), (r.center().x() + 0.5 * view.px_per_s, r.center().y()))
    assert [j.kind for j in w.sequence.timeline.joins()] == ["gap"]
    panel.retrieved_only.setChecked(True)  # refused now: the checkbox goes back
    assert not w.sequence.retrieved_only and not panel.retrieved_only.isChecked()
    w.act_retrieved_only.trigger()
    assert not w.sequence.retrieved_only and not w.act_retrieved_only.isChecked()
    # keys on the focused timeline: Right nudges the selected block one frame, Delete removes it
    view.setFocus()
    qtbot.waitUntil(view.hasFocus)
    view.select(1)
    t = w.sequence.timeline[1].start
    qtbot.keyClick(view, Qt.Key.Key_Right)
    assert w.sequence.timeline[1].start == pytest.approx(t + 1 / w.sequence.timeline[1].fps)
    qtbot.keyClick(view, Qt.Key.Key_Delete)
    assert len(w.sequence) == 1 and view.selected == 0


def test_autosave_timer_and_untitled_recovery(qtbot, mocap_db, data_dir, tmp_path):
    from sketchanim.storage.project import untitled_recoveries

    from sketchanim.core.calibrate import Calibration

    w = open_window(qtbot, mocap_db, tmp_path, autosave_s=0.2)
    add_blocks(w)
    # the forensic context comes back too: calibration, measurements, other settings kept
    w.set_calibration(Calibration(height_m=1.8))
    w.measurements = [{"kind": "distance", "a": "l_hand", "b": "r_hand", "frame": 3}]
    w.kept_settings = {"case_note": "scene 4"}
    w.autosaver.mark_dirty()
    assert w.dirty
    qtbot.waitUntil(lambda: w.autosaver.last_saved is not None and w.autosaver.last_saved.is_file(), timeout=5000)
    (saved,) = untitled_recoveries()
    assert saved == w.autosaver.last_saved
    tl = w.sequence.timeline
    # the session ends abnormally (a crash: the window never closes), its autosave stays; a
    # normal close would have asked and left none (tests/app/test_document_habits.py)
    w.hide()
    w2 = open_window(qtbot, mocap_db, tmp_path)
    assert w2.calibration is None and w2.measurements == []
    assert w2.recover_untitled() == saved
    assert w2.sequence.timeline == tl and w2.dirty and w2.project_path is None
    assert w2.calibration is not None and w2.calibration.height_m == pytest.approx(1.8)
    assert w2.measurements == [{"kind": "distance", "a": "l_hand", "b": "r_hand", "frame": 3}]
    assert w2.kept_settings == {"case_note": "scene 4"}
    assert "calibrated to 1.800 m" in w2.units_label.text()
    w2.save_project(tmp_path / "kept.sketchanim")
    assert untitled_recoveries() == [] and not w2.dirty
    w2.close()


def test_forensic_report_of_the_saved_project(qtbot, window, tmp_path):
    report = pytest.importorskip("sketchanim.report")
    import json

    w = window
    add_blocks(w)
    with pytest.raises(ValueError, match="Save the project first"):
        w.write_report(tmp_path / "r.json", render=False)
    w.save_project(tmp_path / "rep.sketchanim")
    out = w.write_report(tmp_path / "r.json", render=False)
    doc = json.loads(out.read_text())
    assert doc["format"] == "sketchanim.provenance/1" and len(doc["per_frame"]) == w.animation.composed.n_frames
    assert report is not None
