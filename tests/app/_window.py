"""Showing the application window in a test (every window test opens it the same way)."""

from __future__ import annotations

import itertools

from PyQt6.QtWidgets import QApplication


def show_window(qtbot, w, *, synthetic_clock: bool = False, unsaved: str | None = "discard"):
    """Show MainWindow ``w`` for a test and return it.

    Errors go to the status bar instead of modal dialogs, the window closes with the test, and
    it is 1500 x 1000 px, exposed and active before this returns (under Xvfb without a window
    manager nothing activates a window by itself, and key focus needs an active window).
    ``synthetic_clock``: the canvas stamps its points 8 ms apart, since QTabletEvents made by
    tests carry no timestamps. ``unsaved``: what closing with unsaved changes answers
    (``"save"``, ``"discard"``, ``"cancel"``); None keeps the window's own question box.
    """
    w.show_error_dialogs = False
    if unsaved is not None:
        w.ask_unsaved = lambda name: unsaved
    qtbot.addWidget(w)
    w.resize(1500, 1000)
    w.show()
    qtbot.waitExposed(w)
    activate(qtbot, w)
    if synthetic_clock:
        ticks = itertools.count()
        w.canvas.clock = lambda: 1000.0 + 0.008 * next(ticks)
    return w


def activate(qtbot, w) -> None:
    """Make ``w`` the active window (what a window manager does on a click)."""
    w.raise_()
    w.activateWindow()
    QApplication.setActiveWindow(w)
    qtbot.waitUntil(w.isActiveWindow, timeout=5000)
