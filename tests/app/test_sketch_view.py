"""Sketch view: the reconstruction seen from the camera the matcher estimated for the sketch.

A stick figure is drawn on the canvas (tablet events, as tests/app/test_main_window.py does)
from a real frame of a CMU take of the session library (tests/app/conftest.py); the drawn clip's
result is chosen, so its block keeps the matcher's camera (``info["camera"]``) and the project
its render camera (``settings["camera"]``, world azimuth). Sketch view (V) must put the
animation's (orthographic) camera at that estimated direction, at the matched frame.
Screenshot: tests/screenshots/forensic_sketch_view.png (the sketch, left; the sketch view, right).
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QEvent, QPointF, QSettings, Qt  # noqa: E402
from PyQt6.QtGui import QImage, QInputDevice, QPainter, QPointingDevice, QTabletEvent  # noqa: E402
from PyQt6.QtWidgets import QApplication  # noqa: E402

from sketchanim.core.sketchgen import Camera, figure_height, generate_sketch  # noqa: E402

TARGET = "backflip.amc"
TARGET_FRAME = 120
SKETCH_AZ_OFFSET = -30.0  # the sketch is seen from 30 deg right of the figure's front
NO_MOD = Qt.KeyboardModifier.NoModifier
LEFT = Qt.MouseButton.LeftButton


@pytest.fixture
def window(qtbot, mocap_db, tmp_path, monkeypatch):
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("SKETCHANIM_DB", str(tmp_path / "user" / "library.sqlite"))
    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)
    w = MainWindow(Library(mocap_db), settings=settings)
    w.show_error_dialogs = False
    qtbot.addWidget(w)
    w.resize(1500, 1000)
    w.show()
    qtbot.waitExposed(w)
    ticks = itertools.count()
    w.canvas.clock = lambda: 1000.0 + 0.008 * next(ticks)  # synthetic events carry no timestamps
    yield w
    w.close()


def _tablet(widget, kind, dev, xy, pressure):
    buttons = Qt.MouseButton.NoButton if kind == QEvent.Type.TabletRelease else LEFT
    p = QPointF(float(xy[0]), float(xy[1]))
    ev = QTabletEvent(kind, dev, p, QPointF(widget.mapToGlobal(p)), float(pressure), 0.0, 0.0, 0.0, 0.0, 0.0,
                      NO_MOD, LEFT, buttons)
    QApplication.sendEvent(widget, ev)


def _draw(widget, pts) -> None:
    caps = (QInputDevice.Capability.Position | QInputDevice.Capability.Pressure
            | QInputDevice.Capability.XTilt | QInputDevice.Capability.YTilt)
    dev = QPointingDevice("test pen", 4343, QInputDevice.DeviceType.Stylus,
                          QPointingDevice.PointerType.Pen, caps, 1, 3)
    _tablet(widget, QEvent.Type.TabletPress, dev, pts[0, :2], pts[0, 3])
    for p in pts[1:-1]:
        _tablet(widget, QEvent.Type.TabletMove, dev, p[:2], p[3])
    _tablet(widget, QEvent.Type.TabletRelease, dev, pts[-1, :2], pts[-1, 3])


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
    cam = Camera(sketch_az, 8.0, 0.7 * canvas.height() / figure_height(pose), (0.0, 0.0))
    centre = cam.project(pose).mean(axis=0)
    cam = Camera(cam.azimuth_deg, cam.elevation_deg, cam.scale,
                 tuple(np.array([canvas.width() * 0.55, canvas.height() / 2]) - centre))
    g = generate_sketch(pose, np.random.default_rng(3), camera=cam, canvas=(canvas.width(), canvas.height()))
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
    sketch = canvas.grab().toImage()
    h = 480
    left, right = sketch.scaledToHeight(h, Qt.TransformationMode.SmoothTransformation), \
        render.scaledToHeight(h, Qt.TransformationMode.SmoothTransformation)
    out = QImage(left.width() + right.width(), h, QImage.Format.Format_RGB888)
    out.fill(Qt.GlobalColor.white)
    p = QPainter(out)
    p.drawImage(0, 0, left)
    p.drawImage(left.width(), 0, right)
    p.end()
    assert out.save(str(screenshots / "forensic_sketch_view.png"))

    # the saved project keeps the block's camera and the render camera (world azimuth)
    path = w.save_project(tmp_path / "scene.sketchanim")
    doc = json.loads(path.read_text())
    assert doc["settings"]["camera"]["azimuth_deg"] == pytest.approx(_wrap(hit.azimuth_deg + yaw_deg), abs=1e-6)
    assert doc["settings"]["camera"]["elevation_deg"] == pytest.approx(hit.elevation_deg, abs=1e-9)
    assert doc["sequence"]["blocks"][0]["camera"] == pytest.approx(dict(b.info["camera"]), abs=1e-9)
    w2_block = w.sequence.blocks[0]
    w.open_project(path)
    assert dict(w.sequence.blocks[0].info["camera"]) == pytest.approx(dict(w2_block.info["camera"]), abs=1e-9)
    assert w.kept_settings["camera"] == doc["settings"]["camera"]
