"""Synthetic pen input for the window tests: a stylus device and QTabletEvents sent to a widget."""

from __future__ import annotations

import numpy as np
from PyQt6.QtCore import QEvent, QPointF, Qt
from PyQt6.QtGui import QInputDevice, QPointingDevice, QTabletEvent
from PyQt6.QtWidgets import QApplication

NO_MOD = Qt.KeyboardModifier.NoModifier
LEFT = Qt.MouseButton.LeftButton


def stylus_device(unique_id: int = 4343) -> QPointingDevice:
    """A pen with pressure and tilt, as a Wacom stylus reports itself."""
    caps = (QInputDevice.Capability.Position | QInputDevice.Capability.Pressure
            | QInputDevice.Capability.XTilt | QInputDevice.Capability.YTilt)
    return QPointingDevice("test pen", unique_id, QInputDevice.DeviceType.Stylus,
                           QPointingDevice.PointerType.Pen, caps, 1, 3)


def tablet(widget, kind, dev, xy, pressure, tilt=(0.0, 0.0)) -> QTabletEvent:
    """Send one tablet event at widget position ``xy`` (pixels) and return it."""
    buttons = Qt.MouseButton.NoButton if kind == QEvent.Type.TabletRelease else LEFT
    p = QPointF(float(xy[0]), float(xy[1]))
    ev = QTabletEvent(kind, dev, p, QPointF(widget.mapToGlobal(p)), float(pressure), float(tilt[0]),
                      float(tilt[1]), 0.0, 0.0, 0.0, NO_MOD, LEFT, buttons)
    QApplication.sendEvent(widget, ev)
    return ev


def draw_stroke(widget, dev, pts: np.ndarray) -> None:
    """Press, moves, release along ``pts`` [n, 4] (x, y, time, pressure), as a sketch stroke's points."""
    tablet(widget, QEvent.Type.TabletPress, dev, pts[0, :2], pts[0, 3])
    for p in pts[1:-1]:
        tablet(widget, QEvent.Type.TabletMove, dev, p[:2], p[3])
    tablet(widget, QEvent.Type.TabletRelease, dev, pts[-1, :2], pts[-1, 3])
