"""The first-run guide on the empty canvas: shown until the first stroke, on every start, until
"Don't show again" (kept in QSettings). Screenshot: tests/screenshots/first_run_guide.png.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QSettings  # noqa: E402

from _pen import draw_stroke, stylus_device  # noqa: E402  (tests/app is on sys.path)
from sketchanim.app.canvas import SketchCanvas  # noqa: E402
from sketchanim.app.first_run_banner import GUIDE_DISMISSED_KEY, GUIDE_LINES, GUIDE_TITLE  # noqa: E402


def open_canvas(qtbot, settings):
    c = SketchCanvas(settings=settings)
    qtbot.addWidget(c)
    c.resize(900, 640)
    c.show()
    qtbot.waitExposed(c)
    return c


def settings_at(path) -> QSettings:
    return QSettings(str(path), QSettings.Format.IniFormat)


def test_guide_text_says_what_a_new_person_needs():
    text = " ".join((GUIDE_TITLE, *GUIDE_LINES)).lower()
    for word in ("six strokes", "spine", "head", "arm", "leg", "either direction", "left one does not matter",
                 "m, then", "motion curve", "r, then", "rotation curve"):
        assert word in text, word
    assert GUIDE_LINES[0].index("spine") < GUIDE_LINES[0].index("head") < GUIDE_LINES[0].index("arm") \
        < GUIDE_LINES[0].index("leg")


def test_shown_until_the_first_stroke_and_on_every_start(qtbot, tmp_path, screenshots):
    path = tmp_path / "settings.ini"
    c = open_canvas(qtbot, settings_at(path))
    g = c.guide
    assert g.isVisible() and not g.box.isEmpty()
    # The box lies inside the canvas, clear of the legend in the top left.
    assert c.rect().toRectF().contains(g.box) and g.box.top() > 200
    img = c.grab()
    img.save(str(screenshots / "first_run_guide.png"))
    # The guide's cream box is painted where it says (the canvas is white there otherwise).
    p = img.toImage().pixelColor(int(g.box.left()) + 6, int(g.box.center().y()))
    assert (p.red(), p.green(), p.blue()) != (255, 255, 255) and p.blue() < 235
    # A pen stroke drawn right over the guide's text reaches the canvas and hides the guide.
    stylus = stylus_device()
    x0, y0 = g.box.left() + 40, g.box.top() + 40
    pts = np.array([[x0 + 3 * i, y0 + 2 * i, 0.008 * i, 0.6] for i in range(30)])
    draw_stroke(c, stylus, pts)
    assert c.model.body[0] is not None
    assert not g.isVisible()
    c.model.clear()  # empty again: the guide stays hidden for this run
    assert not g.isVisible()
    c.close()
    # The next start shows it again (not dismissed).
    c2 = open_canvas(qtbot, settings_at(path))
    assert c2.guide.isVisible()
    c2.guide.hide_button.click()
    assert not c2.guide.isVisible()
    c2.close()
    assert open_canvas(qtbot, settings_at(path)).guide.isVisible()


def test_dont_show_again_is_kept(qtbot, tmp_path):
    path = tmp_path / "settings.ini"
    c = open_canvas(qtbot, settings_at(path))
    c.guide.never_button.click()
    assert not c.guide.isVisible()
    assert settings_at(path).value(GUIDE_DISMISSED_KEY) in (True, "true")
    c.close()
    assert not open_canvas(qtbot, settings_at(path)).guide.isVisible()


def test_no_settings_no_guide(qtbot):
    """A canvas outside the window (no settings to remember a dismissal in) shows no guide."""
    c = open_canvas(qtbot, None)
    assert not c.guide.isVisible()


def test_the_window_shows_the_guide_on_its_canvas(qtbot, tmp_path, mocap_db, screenshots):
    from _window import show_window
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    settings = settings_at(tmp_path / "settings.ini")
    w = show_window(qtbot, MainWindow(Library(mocap_db), settings=settings))
    assert w.canvas.guide.settings is settings and w.canvas.guide.isVisible()
    w.grab().save(str(screenshots / "first_run_guide_window.png"))
    w.close()
