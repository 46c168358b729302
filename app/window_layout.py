"""Where the window's widgets go: the canvas in the middle, the panels docked around it.

The central widget holds, top to bottom, the audit banner (a tampered project), the first-run
banner (an empty library: import or download), the sketch canvas and the key poses' time
strip. *Results*, *Pose*, *Forensic* and *Interactions* (distances between characters) are
tabbed docks on the right; *Characters* (the scene's character list), *Sequence* and
*Animation* lie side by side at the bottom, so the canvas keeps the whole width above them. The
status bar's right end shows the units, the library and the previews' frame rate. The layout a
person changes is kept by the window in
:class:`QSettings` (``window/state``).
"""

from __future__ import annotations

from PyQt6.QtCore import Qt
from PyQt6.QtWidgets import QDockWidget, QLabel, QScrollArea, QTabWidget, QVBoxLayout, QWidget

from sketchanim.app.first_run_banner import FirstRunBanner
from sketchanim.app.forensic import AuditBanner
from sketchanim.app.time_strip import TimeStrip

__all__ = ["DOCKS", "WINDOW_SIZE", "make_layout"]

#: The window's size before any saved geometry is restored, px.
WINDOW_SIZE = (1500, 980)
#: The docks: key (``w.docks[key]``, object name ``dock_<key>``), title, window attribute, area.
DOCKS = (
    ("cast", "Characters", "cast_panel", Qt.DockWidgetArea.BottomDockWidgetArea),
    ("results", "Results", "results", Qt.DockWidgetArea.RightDockWidgetArea),
    ("pose", "Pose", "pose_panel", Qt.DockWidgetArea.RightDockWidgetArea),
    ("sequence", "Sequence", "sequence_panel", Qt.DockWidgetArea.BottomDockWidgetArea),
    ("animation", "Animation", "animation", Qt.DockWidgetArea.BottomDockWidgetArea),
    ("forensic", "Forensic", "forensic", Qt.DockWidgetArea.RightDockWidgetArea),
    ("interactions", "Interactions", "interaction_panel", Qt.DockWidgetArea.RightDockWidgetArea),
)

#: Docks whose panel scrolls when the dock is narrower than the panel's minimum width.
SCROLLED = ("interactions",)


def _scrolled(widget: QWidget, parent) -> QScrollArea:
    # the measurement picker's row is wide: scrolled, it does not widen the whole window
    area = QScrollArea(parent)
    area.setWidgetResizable(True)
    area.setWidget(widget)
    return area


def make_layout(w) -> None:
    """Lay out MainWindow ``w``'s widgets; sets ``w.forensic`` (the Measure / Scene tabs),
    ``w.banner``, ``w.audit_banner``, ``w.warn_tampered``, ``w.time_strip``, ``w.docks`` and
    the status bar's ``w.units_label``, ``w.library_label`` and ``w.fps_label``."""
    w.forensic = QTabWidget(w)
    w.forensic.addTab(w.measure_panel, "Measure")
    w.forensic.addTab(w.scene_panel, "Scene")
    central = QWidget(w)
    w.banner = FirstRunBanner(w.library.n_clips, central)
    w.banner.import_button.clicked.connect(w.import_folder_dialog)
    w.banner.download_button.clicked.connect(w.library_ctl.download_cmu)
    w.banner.setVisible(bool(w.choice and w.choice.first_run))
    w.audit_banner = AuditBanner(central)
    w.warn_tampered = w.audit_banner.show_message
    cl = QVBoxLayout(central)
    cl.setContentsMargins(0, 0, 0, 0)
    cl.setSpacing(0)
    cl.addWidget(w.audit_banner)
    cl.addWidget(w.banner)
    cl.addWidget(w.canvas, 1)
    w.time_strip = TimeStrip(w.keyposes, central)
    cl.addWidget(w.time_strip)
    w.setCentralWidget(central)
    w.docks = {}
    for key, title, attr, area in DOCKS:
        d = QDockWidget(title, w)
        d.setObjectName(f"dock_{key}")
        widget = getattr(w, attr)
        if key in SCROLLED:
            widget = _scrolled(widget, w)
        d.setWidget(widget)
        w.addDockWidget(area, d)
        w.docks[key] = d
    w.splitDockWidget(w.docks["cast"], w.docks["sequence"], Qt.Orientation.Horizontal)
    w.splitDockWidget(w.docks["sequence"], w.docks["animation"], Qt.Orientation.Horizontal)
    w.tabifyDockWidget(w.docks["results"], w.docks["pose"])
    w.tabifyDockWidget(w.docks["pose"], w.docks["forensic"])
    w.tabifyDockWidget(w.docks["forensic"], w.docks["interactions"])
    w.docks["results"].raise_()
    w.resize(*WINDOW_SIZE)
    # the timeline's two lanes and the animation need more than the docks' minimum height
    bottom = [w.docks["cast"], w.docks["sequence"], w.docks["animation"]]
    w.resizeDocks(bottom, [330, 330, 330], Qt.Orientation.Vertical)
    w.resizeDocks(bottom, [180, 760, 560], Qt.Orientation.Horizontal)
    w.units_label, w.library_label, w.fps_label = QLabel(w), QLabel(w), QLabel(w)
    for label in (w.units_label, w.library_label, w.fps_label):
        w.statusBar().addPermanentWidget(label)
