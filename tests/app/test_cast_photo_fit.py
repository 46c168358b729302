"""Over a background photo, each character is fitted to its own sketched figure in one camera.

The window holds A (``02_01.amc``, a walk whose block keeps a matcher camera: 25 deg azimuth,
20 deg elevation), B (``16_15.amc``, placed 1.2 m in front of A facing it) and C (``16_15.amc``
again, no sketch). A's sketch is A's pose at the matched frame through an orthographic camera
of 150 px/m; B's sketch is B's pose at that scene time moved on the ground by (0.4, -0.3) m,
through the same camera; both are drawn into a synthetic photo. The Sketch view over the photo
must fit the camera to A, recover B's move within 1 cm (RMS under 1 px), draw B there, say so
for B and say that C has no sketch; *Place B where it is drawn* must write an absolute
placement after which B's composed root at its block's first frame has moved by that amount.
Screenshot: tests/screenshots/cast_photo_fit.png.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pytestqt")

import test_cast_window  # noqa: E402  (tests/app is on sys.path)
from test_cast_window import add_block, clip, wait_idle  # noqa: E402

window = test_cast_window.window  # the main window's fixture

MOVE = (0.4, -0.3)
CANVAS = (900, 675)


class FakeSketch:
    """What the Sketch view reads of a sketch canvas: its photo, opacity and sketched joints."""

    def __init__(self, image, opacity: float, joints: dict, size=CANVAS):
        self.image, self.opacity = image, opacity
        self.model = SimpleNamespace(pose=joints, canvas_size=size)

    def background_image(self):
        return self.image

    def background_opacity(self):
        return self.opacity


def photo_of(figures) -> np.ndarray:
    """A synthetic photo (canvas-sized): a graded backdrop with each sketched figure
    (canonical name -> canvas px) drawn in dark ink."""
    from sketchanim.app.views3d import BONES
    from sketchanim.core.skeleton import CANONICAL_NAMES

    w, h = CANVAS
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([150 + 60 * xx / w, 170 + 40 * yy / h, np.full_like(xx, 140.0)], axis=-1)
    for joints in figures:
        for a, b in BONES:
            pa, pb = np.asarray(joints[CANONICAL_NAMES[a]]), np.asarray(joints[CANONICAL_NAMES[b]])
            for s in np.linspace(0.0, 1.0, 60):
                x, y = (pa + s * (pb - pa)).round().astype(int)
                img[max(y - 2, 0):y + 3, max(x - 2, 0):x + 3] = (40, 40, 50)
    return np.ascontiguousarray(img.astype(np.uint8))


def qimage(rgb: np.ndarray):
    from PyQt6.QtGui import QImage

    h, w = rgb.shape[:2]
    return QImage(rgb.data, w, h, 3 * w, QImage.Format.Format_RGB888).copy()


def test_each_character_fitted_to_its_own_sketch_then_placed(qtbot, window, screenshots):
    from sketchanim.app.views3d import SketchProjection, camera_vectors
    from sketchanim.core.skeleton import CANONICAL_NAMES

    w = window
    c = clip(w, "02/02_01.amc")
    w.sequence.append(c.id, c.source, 0, 299, c.fps, 150, n_source_frames=c.n_frames,
                      camera={"azimuth_deg": 25.0, "elevation_deg": 20.0, "yaw_deg": 0.0})
    assert w.cast_ctl.add() == 1
    w.cast_ctl.select(1)
    add_block(w, "16/16_15.amc", 0.5, 400)
    assert w.cast_ctl.place_relative(0, "A", 1.2, 0.0, "toward")
    assert w.cast_ctl.add() == 2
    w.cast_ctl.select(2)
    add_block(w, "16/16_15.amc", 0.3, 400)
    w.cast_ctl.select(0)
    wait_idle(qtbot, w)
    a = w.animation
    assert a.composed is not None and w.cast_ctl.scene_cast().names == ("A", "B", "C")

    # the camera the Sketch view turns to (no photo yet: the view only turns)
    a.set_sketch_source(FakeSketch(None, 0.0, {}))
    assert a.sketch_view() and a.photo_view is None
    frame = a.frame
    d, up = camera_vectors(a.camera.azimuth_deg, a.camera.elevation_deg, a.camera.yaw)
    pa = np.asarray(a.positions[frame], np.float64)
    pr = SketchProjection(tuple(np.cross(up, d)), tuple(up), tuple(d), 150.0, (0.0, 0.0), CANVAS, 0.0, 0.0, 18,
                          "none")
    off = np.array([330.0, 330.0]) - pr.project(pa[0])
    pr = SketchProjection(pr.right, pr.up, pr.direction, pr.scale, tuple(off), CANVAS, 0.0, 0.0, 18, "none")
    t = a.scene_time(frame)
    cast = w.cast_ctl.scene_cast()
    pb = cast.positions_at("B", [t])[0]
    assert np.isfinite(pb).all(), "B is in the scene at the matched frame"
    moved = pb + np.array([MOVE[0], 0.0, MOVE[1]])
    joints_a = {n: tuple(pr.project(pa[k])) for k, n in enumerate(CANONICAL_NAMES)}
    joints_b = {n: tuple(pr.project(moved[k])) for k, n in enumerate(CANONICAL_NAMES)}
    w.cast_ctl.slots[1].joints = joints_b  # B's own sketch (its canvas page)
    w.cast_ctl.recompose()

    a.set_sketch_source(FakeSketch(qimage(photo_of([joints_a, joints_b])), 0.8, joints_a))
    assert a.sketch_view()
    pv_ = a.photo_view
    assert pv_ is not None and pv_.projection.rms_px < 0.5 and a.frame == frame
    fit = pv_.fits["B"]
    assert (fit.dx, fit.dz) == pytest.approx(MOVE, abs=0.01)
    assert fit.turn_deg == 0.0 and fit.depth_seen and fit.n_joints == 18
    assert fit.rms_before > 20.0 and fit.rms_after < 1.0
    assert "C" not in pv_.fits
    info = a.info.text()
    assert f"B drawn where its sketch puts it: 18 sketched joints, {fit.rms_before:.1f} -> " in info
    assert "moved +0.40 m X -0.30 m Z" in info
    assert "C has no sketched figure: drawn where it is composed" in info
    # B drawn at its fitted place, C where it is composed
    names = [o[0] for o in a.others]
    assert np.allclose(a.other_figures[names.index("B")]._xyz, moved, atol=0.01)
    assert np.allclose(a.other_figures[names.index("C")]._xyz, cast.positions_at("C", [t])[0], atol=1e-4)
    dock = w.docks["animation"]
    dock.setFloating(True)  # a larger view for the screenshot (the camera stays fitted to the canvas)
    dock.resize(900, 820)
    qtbot.wait(100)
    a.seek(frame)
    a.grab().save(str(screenshots / "cast_photo_fit.png"))
    dock.setFloating(False)

    # refused: the selected character (its fit is the camera), one with no sketch
    assert not w.cast_ctl.place_from_photo(0) and "camera is fitted to" in w.cast_panel.info.text()
    c_before = [dict(p) for p in w.cast_ctl.placements_dicts(2)]
    assert not w.cast_ctl.place_from_photo(2) and "C has no fit" in w.cast_panel.info.text()
    assert w.cast_ctl.placements_dicts(2) == c_before

    # "Place B where it is drawn" (the Characters panel's From photo menu)
    b_old = w.cast_ctl.slots[1].composed
    first = int(b_old.layout.first[0])
    root_before = b_old.positions[first, 0].copy()
    acts = {act.text(): act for act in w.cast_panel.photo_actions}
    assert set(acts) == {"Place B where it is drawn", "Place C where it is drawn"}
    acts["Place B where it is drawn"].trigger()
    assert "B block 1 placed where the photo shows it" in w.cast_panel.info.text()
    (pl,) = w.cast_ctl.placements_dicts(1)
    assert "relative_to" not in pl and pl["block"] == 0
    b_new = w.cast_ctl.slots[1].composed
    assert b_new is not b_old
    root_after = b_new.positions[int(b_new.layout.first[0]), 0]
    assert root_after[[0, 2]] - root_before[[0, 2]] == pytest.approx(MOVE, abs=0.01)
    assert pl["position"] == pytest.approx(root_after[[0, 2]].tolist(), abs=1e-6)
    # the composed scene has B on its sketch now; drawn there without a fit
    pb2 = w.cast_ctl.scene_cast().positions_at("B", [t])[0]
    assert np.allclose(pb2, moved, atol=0.01)
    assert "B" not in a.photo_view.fits
    assert np.allclose(a.other_figures[names.index("B")]._xyz, moved, atol=0.01)
    assert w.dirty


def test_fit_ground_offset_pure():
    """The pure fit: a level camera sees no move along the view (only the move across it is
    fitted); a turn is found when the sketch is turned; too few joints is a clear error."""
    from sketchanim.app.animation_cast import fit_ground_offset, ground_move
    from sketchanim.app.views3d import SketchProjection, camera_vectors
    from sketchanim.core.skeleton import CANONICAL_NAMES

    rng = np.random.default_rng(0)
    pose = np.zeros((18, 3))
    pose[:, 0], pose[:, 1], pose[:, 2] = rng.uniform(-0.3, 0.3, 18), rng.uniform(0.0, 1.7, 18), rng.uniform(-0.3, 0.3, 18)

    def proj(el):
        d, up = camera_vectors(30.0, el, 0.0)
        return SketchProjection(tuple(np.cross(up, d)), tuple(up), tuple(d), 200.0, (400.0, 500.0), CANVAS,
                                0.0, 0.0, 18, "none")

    def sketch(pr, pts):
        return {n: tuple(pr.project(pts[k])) for k, n in enumerate(CANONICAL_NAMES)}

    level = proj(0.0)
    fit = fit_ground_offset(level, pose, sketch(level, ground_move(pose, 0.4, -0.3)))
    assert not fit.depth_seen and fit.rms_after < 1e-6
    r = np.asarray(level.right)
    assert fit.dx * r[0] + fit.dz * r[2] == pytest.approx(0.4 * r[0] - 0.3 * r[2], abs=1e-9)
    assert fit.dx * r[2] - fit.dz * r[0] == pytest.approx(0.0, abs=1e-9)  # nothing along the view
    high = proj(25.0)
    turned = ground_move(pose, 0.2, 0.1, 12.0, (0.0, 0.0))
    fit = fit_ground_offset(high, pose, sketch(high, turned), max_turn_deg=30.0, pivot=(0.0, 0.0))
    assert fit.turn_deg == pytest.approx(12.0, abs=0.06) and (fit.dx, fit.dz) == pytest.approx((0.2, 0.1), abs=0.01)
    assert fit.rms_after < 1.0 < fit.rms_before
    with pytest.raises(ValueError, match="at least 3"):
        fit_ground_offset(high, pose, {"head": (1.0, 2.0), "pelvis": (3.0, 4.0)})
