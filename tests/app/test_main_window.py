"""The application window on a real motion-capture library, driven by QTabletEvents.

A small library (8 short CMU takes from the shared mocap folder) is imported once per session
with the project's importer. A stick figure is drawn on the canvas with tablet events from the
projection of a real frame of one of those clips; the window must answer with ranked results
that include that clip near the top, add the chosen window (+-1 s) to the sequence and play it,
with every 3D view showing a figure on a non-blank image. Screenshots of each step go to
tests/screenshots/window_*.png.

Runs on Qt's offscreen platform: every 3D view renders off screen (EGL), no Xvfb needed.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QSettings, Qt  # noqa: E402

from _pen import draw_stroke, stylus_device  # noqa: E402  (tests/app is on sys.path)
from _window import show_window  # noqa: E402
from sketchanim.core.sketchgen import Camera, figure_height, generate_sketch  # noqa: E402

TARGET = "backflip.amc"  # the clip the sketch is drawn from
TARGET_FRAME = 120


@pytest.fixture
def settings(tmp_path):
    return QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)


@pytest.fixture
def stylus():
    return stylus_device()


def make_window(qtbot, library, settings, choice=None):
    from sketchanim.app.main_window import MainWindow

    return show_window(qtbot, MainWindow(library, choice=choice, settings=settings), synthetic_clock=True)


@pytest.fixture
def window(qtbot, mocap_db, data_dir, settings):
    from sketchanim.app.main_window import setup_logging
    from sketchanim.storage.library import Library

    setup_logging()
    lib = Library(mocap_db)
    w = make_window(qtbot, lib, settings)
    yield w
    w.close()


def sketch_of(world_pose: np.ndarray, width: int, height: int, seed: int = 3):
    """A hand-drawn-looking sketch of a world pose [18, 3], seen from 30 deg right of its front,
    filling about 70% of a width x height canvas."""
    from sketchanim.app.views3d import heading

    yaw = np.degrees(heading(world_pose))
    scale = 0.7 * height / figure_height(world_pose)
    cam = Camera(float(yaw - 30.0), 8.0, float(scale), (0.0, 0.0))
    centre = cam.project(world_pose).mean(axis=0)
    cam = Camera(cam.azimuth_deg, cam.elevation_deg, cam.scale, tuple(np.array([width * 0.55, height / 2]) - centre))
    return generate_sketch(world_pose, np.random.default_rng(seed), camera=cam, canvas=(width, height))


def image_checks(img: np.ndarray, label: str) -> None:
    """Not blank, and the figure's blue differs from the background."""
    from sketchanim.app.views3d import BACKGROUND, FIGURE_COLOUR, MATCH_COLOUR

    assert img is not None and img.size, label
    f = img.reshape(-1, 3).astype(float)
    assert f.std(axis=0).max() > 10.0, f"{label}: the image is (nearly) uniform"
    bg = np.array(BACKGROUND) * 255
    figure = np.array(FIGURE_COLOUR) * 255
    match = np.array(MATCH_COLOUR) * 255
    near_fig = (np.abs(f - figure).max(axis=1) < 40) | (np.abs(f - match).max(axis=1) < 40)
    assert near_fig.sum() > 30, f"{label}: no figure pixels ({near_fig.sum()})"
    assert np.abs(f[near_fig].mean(axis=0) - bg).max() > 80, f"{label}: figure pixels look like the background"


def test_sketch_query_choose_and_play(qtbot, window, stylus, screenshots, mocap_db):
    w = window
    lib = w.library
    target = next(c for c in lib.clips() if c.source.endswith(TARGET))
    world = lib.clip_positions(target.id)
    canvas = w.canvas
    g = sketch_of(world[TARGET_FRAME], canvas.width(), canvas.height())
    w.grab().save(str(screenshots / "window_empty.png"))

    # Draw stroke by stroke: partial poses query too, and every stroke supersedes the last query.
    for k, stroke in enumerate(g.sketch.strokes):
        draw_stroke(canvas, stylus, stroke.points)
        assert w.sketch.stroke(k) is not None, f"stroke {k} ({stroke.role}) was not recorded"
        if k == 2:  # spine, head and one arm: a partial pose already gives results
            qtbot.waitUntil(lambda: w.results_model.shown_generation == w.results_model.generation
                            and len(w.results_model) > 0, timeout=30000)
            w.grab().save(str(screenshots / "window_partial.png"))
    assert w.sketch.is_body_complete
    gen = w.results_model.generation
    qtbot.waitUntil(lambda: w.results_model.shown_generation == gen and len(w.results_model) == 12, timeout=30000)
    qtbot.waitUntil(lambda: w.last_latency_ms is not None and w.results.n_renders > 3, timeout=10000)

    results = w.results_model.results
    scores = [r.score for r in results]
    assert len(results) == 12
    assert scores == sorted(scores, reverse=True)
    assert all(0.0 <= s <= 1.0 for s in scores)
    top = [r.clip_id for r in results[:3]]
    assert target.id in top, f"the drawn clip {target.name} is not in the top 3: {[(r.name, r.score) for r in results]}"
    hit = next(r for r in results if r.clip_id == target.id)
    assert abs(hit.frame - TARGET_FRAME) <= 0.25 * target.fps, f"matched frame {hit.frame}, drawn {TARGET_FRAME}"
    # every shown result is a visible preview with an image of a figure
    for i in range(len(results)):
        assert w.results.tiles[i].isVisible()
        image_checks(w.results.tile_image(i), f"preview {i}")
    qtbot.wait(400)  # let the previews animate a little
    w.grab().save(str(screenshots / "window_results.png"))

    # choose the expected clip: select it (as the arrow key would) and press Enter
    row = results.index(hit)
    w.results_model.select(row)
    qtbot.waitUntil(lambda: w.pose_panel.result == hit, timeout=5000)
    image_checks(w.pose_panel.last_image, "pose panel")
    w.docks["pose"].raise_()
    w.grab().save(str(screenshots / "window_pose.png"))
    w.docks["results"].raise_()
    w.act_add.trigger()
    blocks = w.sequence.blocks
    assert len(blocks) == 1
    b = blocks[0]
    fps = target.fps
    assert (b.clip_id, b.source) == (target.id, target.source)
    assert b.from_frame == max(0, hit.frame - round(fps)) and b.to_frame == min(target.n_frames - 1, hit.frame + round(fps))
    assert b.start == 0.0 and b.info["match_frame"] == hit.frame
    doc = w.sequence.to_dict()
    assert doc["format"] == "sketchanim.sequence/1" and doc["blocks"][0]["from_frame"] == b.from_frame
    json.dumps(doc)
    assert len(w.sequence_panel.view.shown) == 1 and w.sequence_panel.view.block_rect(0).width() > 10

    # a second block (the best result) follows the first on the timeline
    w.results_model.select(0 if row != 0 else 1)
    w.add_selected()
    b2 = w.sequence.blocks[1]
    overlap = b.end - b2.start  # a result added after the last block blends over its end
    assert 0.2 - 1e-9 <= overlap <= 1.0 + 1e-9

    # the animation plays the composition at the source rate
    anim = w.animation
    assert anim.playing
    assert anim.n_frames == w.sequence.timeline.layout().n_frames and anim.n_frames > b.n_frames
    n0 = anim.n_renders
    f0 = anim.frame
    qtbot.waitUntil(lambda: anim.n_renders > n0 + 5, timeout=10000)
    assert anim.frame != f0
    image_checks(anim.last_image, "animation")
    w.grab().save(str(screenshots / "window_animation.png"))
    # play / stop from the keyboard action
    w.act_play.trigger()
    assert not anim.playing and not w.results.playing
    w.act_play.trigger()
    assert anim.playing and w.results.playing


def test_stale_results_are_dropped(window, qtbot):
    from sketchanim.storage.library import MatchResult

    m = window.results_model
    g1, g2 = m.next_generation(), m.next_generation()
    r = MatchResult(0, 1, "x.bvh", "x", 0, 0.0, 0.5, 0.0, 0.0, "none", 30.0, 10, 1.7)
    assert m.set_results(g2, [r]) is True
    assert m.set_results(g1, [r, r]) is False  # an older query finishing late
    assert len(m) == 1 and m.shown_generation == g2


def test_shortcuts_undo_redo_clear(window, qtbot, stylus):
    w = window
    lib = w.library
    world = lib.clip_positions(lib.clips()[0].id)
    g = sketch_of(world[10], w.canvas.width(), w.canvas.height())
    for stroke in g.sketch.strokes[:2]:
        draw_stroke(w.canvas, stylus, stroke.points)
    keys = {a.text(): [s.toString() for s in a.shortcuts()] for a in w.findChildren(type(w.act_undo))}
    assert "Ctrl+Z" in keys["&Undo"] and "Ctrl+Shift+Z" in keys["&Redo"]
    assert "Space" in keys["&Play / stop"] and "Return" in keys["&Add selected result to sequence"]
    assert "Ctrl+I" in keys["&Import folder..."] and "Ctrl+O" in keys["&Open project..."]
    assert "Ctrl+S" in keys["&Save project"] and "Ctrl+Shift+S" in keys["Save project &as..."]
    assert "Ctrl+E" in keys["&Export animation (BVH, glTF)..."]
    every = [k for ks in keys.values() for k in ks]
    assert len(every) == len(set(every)), f"a shortcut is on two actions: {sorted(every)}"
    w.act_undo.trigger()
    assert w.sketch.stroke(1) is None and w.sketch.stroke(0) is not None
    w.act_redo.trigger()
    assert w.sketch.stroke(1) is not None
    w.act_clear.trigger()
    assert w.sketch.is_empty
    qtbot.waitUntil(lambda: len(w.results_model) == 0)


def test_window_state_is_remembered(qtbot, mocap_db, data_dir, settings):
    from sketchanim.storage.library import Library

    w = make_window(qtbot, Library(mocap_db), settings)
    w.docks["sequence"].hide()
    w.close()
    assert settings.value("window/state") is not None
    w2 = make_window(qtbot, Library(mocap_db), settings)
    assert w2.docks["sequence"].isHidden()
    assert w2.docks["results"].isVisible()
    w2.close()


def test_errors_reach_the_user_and_the_log(window, tmp_path, data_dir):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    window._guarded(lambda: window.open_sketch(bad))
    assert window.last_error and "bad.json" in window.last_error
    assert "Traceback" not in window.last_error
    assert window.statusBar().currentMessage() == window.last_error
    for h in logging.getLogger("sketchanim").handlers:
        h.flush()
    log = (data_dir / "logs" / "sketchanim.log").read_text()
    assert "bad.json" in log and "Traceback" in log


def test_starter_library_first_run_and_import(qtbot, data_dir, settings, mocap, mocap_subset, monkeypatch):
    """No user database: the starter library opens with the first-run banner; importing a file
    (in the background, with progress) switches the window to the user's new database."""
    from sketchanim.storage.library import STARTER_TITLE, Library

    lib, choice = Library.open_default()
    assert choice.is_starter and choice.first_run and lib.n_clips >= 10
    assert (data_dir / "starter.sqlite").is_file()
    w = make_window(qtbot, lib, settings, choice)
    assert STARTER_TITLE in w.windowTitle() and STARTER_TITLE in w.library_label.text()
    assert w.banner.isVisible()
    w.grab().save(str(__import__("pathlib").Path(__file__).parents[1] / "screenshots" / "window_first_run.png"))
    worker = w.start_import([str(mocap / mocap_subset[0]), str(mocap / mocap_subset[1])])
    qtbot.waitUntil(lambda: worker.isFinished() and w.library is not lib, timeout=60000)
    assert w.library.path == choice.user_path
    assert w.library.n_clips == 2 and not w.library.is_starter
    assert not w.banner.isVisible()
    assert STARTER_TITLE not in w.windowTitle()
    w.close()


def test_import_cancel_keeps_what_was_imported(qtbot, mocap_db, data_dir, settings, mocap, mocap_subset, tmp_path):
    """Cancelling an import stops after the file in progress; the files done stay imported and
    the window switches to (or reloads) the user's database."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.library import Library

    w = make_window(qtbot, Library(mocap_db), settings)
    n0 = w.library.n_clips
    assert w.import_target == w.library.path  # no choice given: imports go to the open library
    target = tmp_path / "own.sqlite"
    from sketchanim.storage.library import DatabaseChoice

    w.choice = DatabaseChoice(w.library.path, False, False, target)
    worker = w.start_import([str(mocap / f) for f in mocap_subset[:4]])
    # cancel from the worker thread right after the first file's outcome (deterministic)
    worker.file_done.connect(lambda *a: worker.cancel(), Qt.ConnectionType.DirectConnection)
    qtbot.waitUntil(lambda: worker.isFinished() and w.library.path == target, timeout=60000)
    assert worker.report is not None and len(worker.report.outcomes) == 1
    with Database.open(target) as db:
        assert db.count("clips") == 1
    assert w.library.n_clips == 1 and n0 == len(mocap_subset)
    assert "Imported 1 files" in w.last_import_message and "cancelled" in w.last_import_message
    w.close()


def test_download_failure_is_reported(qtbot, window, monkeypatch):
    """The CMU download runs as a child process; a failure reaches the user with its last line."""
    from sketchanim.app import workers

    w = window
    monkeypatch.setattr(workers.CommandWorker, "start",
                        lambda self: self.proc.start(workers.sys.executable,
                                                     ["-c", "import sys; print('no network here'); sys.exit(3)"]))
    w.download_cmu()
    qtbot.waitUntil(lambda: w.last_error is not None, timeout=30000)
    assert "exit code 3" in w.last_error and "no network here" in w.last_error
    assert not w.library_ctl.downloading


def test_plain_sketchanim_opens_the_window(monkeypatch):
    import sketchanim.commands.app as appcmd
    from sketchanim import cli

    calls = []
    monkeypatch.setattr(appcmd, "run_app", lambda *a, **k: calls.append((a, k)) or 0)
    assert cli.main([]) == 0 and len(calls) == 1


def _answer_once(qtbot, w):
    """Sketch a frame of the target clip (through the model, a query per stroke) and wait for
    the last query's previews."""
    if not len(w.sketch.strokes):
        target = next(c for c in w.library.clips() if c.source.endswith(TARGET))
        g = sketch_of(w.library.clip_positions(target.id)[TARGET_FRAME], w.canvas.width(), w.canvas.height())
        for st in g.sketch.strokes:
            w.sketch.add_stroke(st.points)
    else:
        w.request_query()
    gen = w.results_model.generation
    qtbot.waitUntil(lambda: w.results_model.shown_generation == gen and len(w.results_model) > 0, timeout=30000)
    return gen


def test_previews_hold_while_a_query_runs(qtbot, window):
    """The previews stop rendering while the query thread works (the CPU is the query's), then
    show the new answer at once; only the previews in the scroll area's view are drawn."""
    import threading

    w = window
    _answer_once(qtbot, w)
    qtbot.waitUntil(lambda: w.results.n_renders > 2 and not w.results.held, timeout=10000)
    gate = threading.Event()
    real = w.library.query

    def slow_query(*a, **k):
        gate.wait(10)
        return real(*a, **k)

    w.library.query = slow_query
    try:
        shown = []
        w.results_shown.connect(lambda g, ms: shown.append(g))
        w.request_query()
        gen = w.results_model.generation
        assert w.runner.busy and w.results.held
        n = w.results.n_renders
        qtbot.wait(300)  # ten preview intervals
        assert w.results.n_renders == n, "the previews rendered while the query ran"
        gate.set()
        qtbot.waitUntil(lambda: gen in shown, timeout=30000)
        assert not w.results.held
        stamps = w.last_latency_stamps
        assert stamps["submitted"] <= stamps["answered"] <= stamps["shown"]
        qtbot.waitUntil(lambda: w.results.n_renders > n + 2, timeout=10000)  # playing again
    finally:
        w.library.query = real
    drawn, on = w.results._drawn, set(w.results.on_screen())
    assert drawn == on and on, (drawn, on)
    vp = w.results.scroll.viewport().rect()
    for i in range(len(w.results_model)):
        img = w.results.tiles[i].image
        r = img.rect().translated(img.mapTo(w.results.scroll.viewport(), img.rect().topLeft()))
        assert (i in on) == vp.intersects(r)
        image_checks(w.results.tile_image(i), f"preview {i}")  # drawn on demand when out of view


def test_reload_after_import_runs_beside_the_window(qtbot, window, monkeypatch):
    """The library is read on a worker thread: the window answers queries on the current state
    meanwhile and swaps the complete new state in at the end (no half-built library)."""
    import threading

    from sketchanim.storage.library import Library

    w = window
    lib = w.library
    gate, reading = threading.Event(), threading.Event()
    real = Library.load_state

    def slow_load_state(self):
        reading.set()
        gate.wait(30)
        return real(self)

    monkeypatch.setattr(Library, "load_state", slow_load_state)
    assert w.import_target == lib.path  # no choice given: the window's library is reloaded in place
    old_index = lib.index
    w.library_ctl.switch_to_user_library()
    assert w.library_loading and reading.wait(10)
    _answer_once(qtbot, w)  # the UI and queries go on, on the state shown
    assert lib.index is old_index and w.library_loading
    gate.set()
    qtbot.waitUntil(lambda: not w.library_loading, timeout=60000)
    assert w.library is lib and lib.index is not old_index and lib.n_snapshots == old_index.n
    assert "reloading" not in w.library_label.text()
