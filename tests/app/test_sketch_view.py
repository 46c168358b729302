"""Sketch view: the reconstruction seen from the camera the matcher estimated for the sketch.

A stick figure is drawn on the canvas (tablet events, as tests/app/test_main_window.py does)
from a real frame of a CMU take of the session library (tests/app/conftest.py); the drawn clip's
result is chosen, so its block keeps the matcher's camera (``info["camera"]``) and the project
its render camera (``settings["camera"]``, world azimuth). Sketch view (V) must put the
animation's (orthographic) camera at that estimated direction, at the matched frame. Reopening
the saved project (twice) asks the restored canvas again without logging that answer as a new
query, and a block added from it names the query the project holds.
Screenshot: tests/screenshots/forensic_sketch_view.png (the sketch, left; the sketch view, right).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QSettings, Qt  # noqa: E402
from PyQt6.QtGui import QImage, QPainter  # noqa: E402

from _pen import draw_stroke, stylus_device  # noqa: E402  (tests/app is on sys.path)
from _window import show_window  # noqa: E402
from sketchanim.core.sketchgen import Camera, figure_height, generate_sketch  # noqa: E402

TARGET = "backflip.amc"
TARGET_FRAME = 120
SKETCH_AZ_OFFSET = -30.0  # the sketch is seen from 30 deg right of the figure's front
FIGURE_HEIGHT_PX = 471.0  # the drawn figure's height on the canvas, px (see the first test)
FIGURE_CENTRE_PX = (430.0, 300.0)  # and where its projected joints' mean lies, px
LEFT = Qt.MouseButton.LeftButton


@pytest.fixture
def window(qtbot, mocap_db, tmp_path, monkeypatch):
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("SKETCHANIM_DB", str(tmp_path / "user" / "library.sqlite"))
    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)
    w = show_window(qtbot, MainWindow(Library(mocap_db), settings=settings), synthetic_clock=True)
    yield w
    w.close()


def _draw(widget, pts) -> None:
    draw_stroke(widget, stylus_device(), pts)


def _side_by_side(left: QImage, right: QImage, height: int) -> QImage:
    """A screenshot of two images scaled to ``height`` pixels, ``left`` then ``right``."""
    smooth = Qt.TransformationMode.SmoothTransformation
    left, right = (im if im.height() == height else im.scaledToHeight(height, smooth) for im in (left, right))
    out = QImage(left.width() + right.width(), height, QImage.Format.Format_RGB888)
    out.fill(Qt.GlobalColor.white)
    p = QPainter(out)
    p.drawImage(0, 0, left)
    p.drawImage(left.width(), 0, right)
    p.end()
    return out


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def test_sketch_view_uses_the_matched_camera(qtbot, window, tmp_path, screenshots):
    from sketchanim.app.views3d import camera_vectors, heading

    w = window
    target = next(c for c in w.library.clips() if c.source.endswith(TARGET))
    world = w.library.clip_positions(target.id)
    pose = world[TARGET_FRAME]
    sketch_az = float(np.degrees(heading(pose)) + SKETCH_AZ_OFFSET)
    canvas = w.canvas
    # The figure is drawn at a fixed size and place, whatever the canvas's size. An orthographic
    # view cannot tell a figure from its mirror image seen from behind (left and right swapped,
    # depth reversed): for this backflip frame the matcher's best view is either the drawn one or
    # that mirror (about 135 deg away with the legs swapped), and which one wins turns on a few
    # pixels of the figure's size (a canvas 44 px shorter flips it). Drawn at this size, the
    # drawn view wins, so the block's camera and the sketch view can be checked against it.
    cam = Camera(sketch_az, 8.0, FIGURE_HEIGHT_PX / figure_height(pose), (0.0, 0.0))
    centre = cam.project(pose).mean(axis=0)
    cam = Camera(cam.azimuth_deg, cam.elevation_deg, cam.scale, tuple(np.array(FIGURE_CENTRE_PX) - centre))
    g = generate_sketch(pose, np.random.default_rng(3), camera=cam, canvas=(canvas.width(), canvas.height()))
    drawn = np.concatenate([s.points[:, :2] for s in g.sketch.strokes])
    assert (drawn >= 0).all() and (drawn < (canvas.width(), canvas.height())).all(), "the figure is off the canvas"
    for stroke in g.sketch.strokes:
        _draw(canvas, stroke.points)
    gen = w.results_model.generation
    qtbot.waitUntil(lambda: w.results_model.shown_generation == gen and len(w.results_model) > 0, timeout=30000)
    hit = next(r for r in w.results_model.results if r.clip_id == target.id)

    # choose it: the block keeps the matcher's camera with the matched frame's heading
    w.results_model.select(w.results_model.results.index(hit))
    w.add_selected()
    b = w.sequence.blocks[0]
    yaw_deg = float(np.degrees(heading(world[hit.frame])))
    assert dict(b.info["camera"]) == pytest.approx(
        {"azimuth_deg": hit.azimuth_deg, "elevation_deg": hit.elevation_deg, "yaw_deg": yaw_deg}, abs=1e-9)
    # the estimated world view is the one the sketch was drawn from (the matched frame is near
    # the drawn one and the matcher's azimuth is coarse: tens of degrees are a wrong view)
    assert abs(_wrap(hit.azimuth_deg + yaw_deg - sketch_az)) < 25.0, (hit.azimuth_deg, yaw_deg, sketch_az)

    # Sketch view (V) from anywhere in the block: the matched frame from the estimated camera
    anim = w.animation
    qtbot.waitUntil(lambda: anim.n_frames > 0, timeout=10000)
    anim.seek(0)
    w.act_sketch_view.trigger()
    assert not anim.playing
    lay = anim.composed.layout
    assert anim.frame == lay.first[0] + (hit.frame - b.from_frame)
    vc = anim.scene.renderer(0).GetActiveCamera()
    assert vc.GetParallelProjection()  # orthographic, as the sketch was matched
    d = np.subtract(vc.GetPosition(), vc.GetFocalPoint())
    d /= np.linalg.norm(d)
    expected, up = camera_vectors(hit.azimuth_deg, hit.elevation_deg, math.radians(yaw_deg))
    angle = np.degrees(np.arccos(np.clip(d @ expected, -1.0, 1.0)))
    assert angle < 0.5, f"sketch view is {angle:.3f} deg off the estimated camera"
    assert np.degrees(np.arccos(np.clip(np.dot(vc.GetViewUp(), up), -1.0, 1.0))) < 0.5

    # the panel's button does the same after the view was moved
    anim.set_view(90.0, 5.0)
    qtbot.mouseClick(anim.sketch_button, LEFT)
    d2 = np.subtract(vc.GetPosition(), vc.GetFocalPoint())
    assert np.allclose(d2 / np.linalg.norm(d2), d, atol=1e-6)

    # screenshot: the sketch and the reconstruction from the sketch's viewpoint, side by side
    w.act_sketch_view.trigger()
    img = anim.last_image
    render = QImage(np.ascontiguousarray(img).data, img.shape[1], img.shape[0], 3 * img.shape[1],
                    QImage.Format.Format_RGB888).copy()
    assert _side_by_side(canvas.grab().toImage(), render, 480).save(str(screenshots / "forensic_sketch_view.png"))

    # with a photo behind the sketch, the window's Sketch view shows it (the panel finds the
    # window's canvas) and fits the figure to the drawn joints
    photo = QImage(640, 480, QImage.Format.Format_RGB888)
    photo.fill(Qt.GlobalColor.darkCyan)
    canvas.set_background_image(photo)
    w.act_sketch_view.trigger()
    # (the matcher's view direction is kept: coarse, so the fit is looser than with the exact
    # camera of test_sketch_view_over_the_photo; the info line says by how much)
    assert anim.photo_view is not None and "px RMS" in anim.info.text()
    assert anim.photo_view.projection.rms_px < 0.1 * canvas.model.canvas_size[1]
    assert not anim.scene.grounds[0].plane_actor.GetVisibility()
    canvas.set_background_image(None)

    # the saved project keeps the block's camera and the render camera (world azimuth)
    path = w.save_project(tmp_path / "scene.sketchanim")
    doc = json.loads(path.read_text())
    assert doc["settings"]["camera"]["azimuth_deg"] == pytest.approx(_wrap(hit.azimuth_deg + yaw_deg), abs=1e-6)
    assert doc["settings"]["camera"]["elevation_deg"] == pytest.approx(hit.elevation_deg, abs=1e-9)
    assert doc["sequence"]["blocks"][0]["camera"] == pytest.approx(dict(b.info["camera"]), abs=1e-9)
    w2_block = w.sequence.blocks[0]
    n_queries = len(doc["queries"])
    assert n_queries == len(w.query_log) and w2_block.info["query"] == n_queries - 1
    for _ in range(2):
        gen = w.results_model.generation
        w.open_project(path)
        assert dict(w.sequence.blocks[0].info["camera"]) == pytest.approx(dict(w2_block.info["camera"]), abs=1e-9)
        assert w.kept_settings["camera"] == doc["settings"]["camera"]
        # the restored canvas is asked again: its answer is the query the project holds (the
        # same sketch, the same results), not one more entry
        qtbot.waitUntil(lambda g=gen: w.results_model.shown_generation > g and not w.runner.busy, timeout=30000)
        assert len(w.query_log) == n_queries, [q["sketches"] for q in w.query_log.queries]
        assert w.query_log.queries == tuple(doc["queries"])
    # and a result shown after the reopen links its block to that query
    again = next(r for r in w.results_model.results if r.clip_id == target.id)
    w.results_model.select(w.results_model.results.index(again))
    w.add_selected()
    b2 = w.sequence.blocks[-1]
    assert len(w.sequence.blocks) == 2
    assert (b2.info["query"], b2.info["result"]) == (n_queries - 1, w.results_model.results.index(again))


PHOTO_BASE = (40, 150, 140)  # teal "photo" ...
PHOTO_MARK = (235, 30, 200)  # ... with magenta discs where the person's joints are (what the sketch traces)
PHOTO_OPACITY = 0.7


def _photo_of(pose2d: dict, canvas: tuple[int, int], size=(800, 520), radius=34):
    """A photo ``size`` px (another aspect than the canvas: the canvas fits it, centred) showing a
    gradient and a disc at every joint the sketch traced; returns (rgb array, canvas->photo map)."""
    from PIL import Image, ImageDraw

    w, h = size
    cw, ch = canvas
    kp = min(cw / w, ch / h)
    x0, y0 = (cw - kp * w) / 2, (ch - kp * h) / 2
    a = np.zeros((h, w, 3), np.uint8)
    a[:] = PHOTO_BASE
    a[..., 1] = np.linspace(110, 190, w).astype(np.uint8)[None, :]  # a gradient: misplacement shows
    im = Image.fromarray(a)
    d = ImageDraw.Draw(im)
    for name in ("head", "l_hand", "r_hand", "l_foot", "r_foot"):
        x, y = pose2d[name]
        u, v = (x - x0) / kp, (y - y0) / kp
        d.ellipse([u - radius, v - radius, u + radius, v + radius], fill=PHOTO_MARK)
    return np.asarray(im), lambda xy: ((np.asarray(xy) - (x0, y0)) / kp)


def test_sketch_view_over_the_photo(qtbot, mocap_db, screenshots):
    """The Sketch view of a sketch drawn over a photo shows the photo behind the figure, aligned
    so that the figure's projected joints land on the sketched joints (AnimationPanel alone, a
    sketch generated from a backflip frame from a known camera; the block keeps that camera)."""
    from sketchanim.app.animation import AnimationPanel
    from sketchanim.app.canvas import SketchCanvas
    from sketchanim.app.models.sequence_model import SequenceModel
    from sketchanim.app.models.sketch_model import SketchModel
    from sketchanim.app.views3d import FIGURE_COLOUR, heading
    from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES
    from sketchanim.storage.library import Library

    lib = Library(mocap_db)
    clip = next(c for c in lib.clips() if c.source.endswith(TARGET))
    pose = np.asarray(lib.clip_positions(clip.id)[TARGET_FRAME], np.float64)
    yaw_deg = float(np.degrees(heading(pose)))

    canvas = SketchCanvas(SketchModel())
    qtbot.addWidget(canvas)
    canvas.resize(900, 675)
    canvas.show()
    qtbot.waitExposed(canvas)
    cw, ch = canvas.model.canvas_size
    assert (cw, ch) == (900, 675)
    cam = Camera(yaw_deg + SKETCH_AZ_OFFSET, 8.0, 0.62 * ch / figure_height(pose), (0.0, 0.0))
    centre = cam.project(pose).mean(axis=0)
    cam = Camera(cam.azimuth_deg, cam.elevation_deg, cam.scale, tuple(np.array([cw * 0.45, ch * 0.5]) - centre))
    g = generate_sketch(pose, np.random.default_rng(5), camera=cam, canvas=(cw, ch))
    for stroke in g.sketch.strokes:
        canvas.model.add_stroke(stroke.points)
    joints = canvas.model.pose
    assert joints and len(joints) == 18
    photo, to_photo = _photo_of(joints, (cw, ch))
    from PyQt6.QtGui import QImage as _Q

    canvas.set_background_image(_Q(np.ascontiguousarray(photo).data, photo.shape[1], photo.shape[0],
                                   3 * photo.shape[1], _Q.Format.Format_RGB888).copy())
    canvas.set_background_opacity(PHOTO_OPACITY)

    seq = SequenceModel()
    anim = AnimationPanel(seq, lib, size=(560, 420))
    qtbot.addWidget(anim)
    anim.resize(600, 560)
    anim.show()
    qtbot.waitExposed(anim)
    anim.set_sketch_source(canvas)
    lo, hi = TARGET_FRAME - 40, TARGET_FRAME + 40
    seq.append(clip.id, clip.source, lo, hi, clip.fps, TARGET_FRAME, n_source_frames=clip.n_frames,
               camera={"azimuth_deg": SKETCH_AZ_OFFSET, "elevation_deg": 8.0, "yaw_deg": yaw_deg})
    qtbot.waitUntil(lambda: anim.n_frames > 0, timeout=10000)
    anim.seek(0)
    assert anim.sketch_view()
    pv_ = anim.photo_view
    assert pv_ is not None and anim.frame == TARGET_FRAME - lo
    assert "over the sketch's photo" in anim.info.text()
    img = anim.last_image.astype(int)
    H, W = img.shape[:2]
    pr = pv_.projection
    assert pr.swap == "none" or pr.swap in ("arms", "legs", "both")

    # 1. The figure's joints, projected by VTK's own camera, land on the sketched joints.
    ren = anim.scene.renderer(0)
    shown = anim.positions[anim.frame]
    got = []
    for p in shown:
        ren.SetWorldPoint(float(p[0]), float(p[1]), float(p[2]), 1.0)
        ren.WorldToDisplay()
        x, y, _ = ren.GetDisplayPoint()
        got.append((x, H - y))
    got = np.array(got)
    sw = {a: b for pair in (("l_shoulder", "r_shoulder"), ("l_elbow", "r_elbow"), ("l_hand", "r_hand"))
          for a, b in (pair, pair[::-1])} if pr.swap in ("arms", "both") else {}
    if pr.swap in ("legs", "both"):
        sw.update({a: b for pair in (("l_hip", "r_hip"), ("l_knee", "r_knee"), ("l_foot", "r_foot"))
                   for a, b in (pair, pair[::-1])})
    want = np.array([pr.to_view(joints[sw.get(n, n)], W, H) for n in CANONICAL_NAMES])
    err = np.hypot(*(got - want).T)
    k = pr.canvas_rect(W, H)[0]  # rendered pixels per canvas pixel
    ends = [CANONICAL_INDEX[n] for n in ("head", "l_hand", "r_hand", "l_foot", "r_foot", "pelvis")]
    # the joints the fit kept (a stick figure's hips and shoulders sit at its pelvis and collar,
    # and a bend it does not draw is a guess: those are left out as outliers) and the ends
    used = [CANONICAL_INDEX[sw.get(n, n)] for n in pr.used]
    assert len(used) >= 10 and {"head", "l_hand", "r_hand", "l_foot", "r_foot", "pelvis"} <= set(pr.used)
    # an end's distance to its sketched joint holds the generator's drawing error there too
    # (the sketched joint against the exact projection, g.truth), in rendered pixels
    drawn = np.array([k * np.hypot(*(np.asarray(joints[sw.get(n, n)]) - g.truth[CANONICAL_INDEX[sw.get(n, n)]]))
                      for n in CANONICAL_NAMES])
    assert np.median(err[used]) < 3.0, dict(zip(CANONICAL_NAMES, err.round(2)))
    assert (err[ends] < np.maximum(6.0, drawn[ends] + 3.0)).all(), (err[ends].round(2), drawn[ends].round(2))
    assert pr.rms_px * k < 4.0

    # 2. The photo is behind the figure, where the canvas shows it: away from the figure the
    # render shows the photo at its opacity over the paper, mapped through the same fit.
    rng = np.random.default_rng(1)
    fig_d = lambda x, y: np.min(np.hypot(got[:, 0] - x, got[:, 1] - y))  # noqa: E731
    checked = bad = 0
    for cx, cy in rng.uniform((0, 0), (cw, ch), size=(400, 2)):
        u, v = to_photo((cx, cy))
        if not (2 <= u < photo.shape[1] - 2 and 2 <= v < photo.shape[0] - 2):
            continue
        x, y = pr.to_view((cx, cy), W, H)
        if fig_d(x, y) < 25 or not (1 <= x < W - 1 and 1 <= y < H - 1):
            continue
        expect = PHOTO_OPACITY * photo[int(v), int(u)] + (1 - PHOTO_OPACITY) * 255.0
        checked += 1
        bad += int(np.abs(img[int(y), int(x)] - expect).max() > 25)
    assert checked > 150 and bad <= 0.05 * checked, (checked, bad)
    # The photo's discs (where the person's hands, feet and head are) surround the figure's joints.
    mark = PHOTO_OPACITY * np.array(PHOTO_MARK) + (1 - PHOTO_OPACITY) * 255.0
    is_mark = np.abs(img - mark).max(axis=-1) < 30
    yy, xx = np.mgrid[0:H, 0:W]
    for n in ("head", "l_hand", "r_hand", "l_foot", "r_foot"):
        j = CANONICAL_INDEX[sw.get(n, n)]
        near = np.hypot(xx - got[j, 0], yy - got[j, 1]) < 34 * k
        assert is_mark[near].mean() > 0.3, (n, is_mark[near].mean())
    # The figure is drawn over the photo at its joints.
    fig = np.array(FIGURE_COLOUR) * 255
    assert np.mean([np.abs(img[int(round(y)), int(round(x))] - fig).max() < 40 for x, y in got[ends]]) >= 0.8
    # Orbiting leaves the photo view; the ground is back.
    anim._orbit(10.0, 0.0)
    assert anim.photo_view is None and anim.scene.grounds[0].plane_actor.GetVisibility()

    # screenshot: the sketch over its photo (left) and the Sketch view (right)
    assert anim.sketch_view() and anim.photo_view is not None
    render = QImage(np.ascontiguousarray(anim.last_image).data, W, H, 3 * W, QImage.Format.Format_RGB888).copy()
    assert _side_by_side(canvas.grab().toImage(), render, H).save(str(screenshots / "forensic_sketch_photo.png"))
    anim.close_scene()
    lib.close()
