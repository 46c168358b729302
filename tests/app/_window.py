"""Showing the application window in a test (every window test opens it the same way)."""

from __future__ import annotations

import itertools


def show_window(qtbot, w, *, synthetic_clock: bool = False):
    """Show MainWindow ``w`` for a test and return it.

    Errors go to the status bar instead of modal dialogs, the window closes with the test, and
    it is 1500 x 1000 px and exposed before this returns. ``synthetic_clock``: the canvas stamps
    its points 8 ms apart, since QTabletEvents made by tests carry no timestamps.
    """
    w.show_error_dialogs = False
    qtbot.addWidget(w)
    w.resize(1500, 1000)
    w.show()
    qtbot.waitExposed(w)
    if synthetic_clock:
        ticks = itertools.count()
        w.canvas.clock = lambda: 1000.0 + 0.008 * next(ticks)
    return w
