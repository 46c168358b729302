"""The mapping dialog: the person assigns canonical joints for a file the import could not map.

A thin Qt view over :class:`~sketchanim.app.models.mapping_model.MappingModel`: the file's joint
tree (:class:`QTreeWidget`), one combo per canonical joint (automatic, interpolate where the
trunk allows it, or a source joint) with what it resolves to beside it, a stick-figure preview
of the file's first pose under the current choices (the file's bones grey, the canonical figure
in colour, drawn with :class:`QPainter` into a :class:`QLabel`), the reason the choices do not
map yet, and OK (enabled once all 18 joints are placed).
"""

from __future__ import annotations

import numpy as np
from PyQt6.QtCore import QPointF
from PyQt6.QtGui import QColor, QImage, QPainter, QPen, QPixmap
from PyQt6.QtWidgets import (
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QScrollArea,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)
from sketchanim.app.models.mapping_model import MappingModel
from sketchanim.core.skeleton import CANONICAL_NAMES

__all__ = ["PREVIEW_SIZE", "MappingDialog"]

PREVIEW_SIZE = 260  # pixels, square


class MappingDialog(QDialog):
    """Canonical joints of one file's skeleton, chosen by the person.

    Parameters
    ----------
    model : MappingModel
    files : int
        How many files of the import have this skeleton (said in the heading).
    parent : QWidget, optional

    Attributes
    ----------
    tree : QTreeWidget
        The file's joints.
    combos : dict str -> QComboBox
        One per canonical joint; item data are :meth:`MappingModel.options` values.
    resolved : dict str -> QLabel
        What each canonical joint resolves to.
    preview : QLabel
        The stick figure (:meth:`preview_image`).
    status : QLabel
        Why the choices do not map yet, or that they do.
    """

    def __init__(self, model: MappingModel, files: int = 1, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.model = model
        self.setWindowTitle("Map the skeleton's joints")
        self.setObjectName("MappingDialog")
        name = model.source.replace("\\", "/").rsplit("/", 1)[-1]
        more = f" (and {files - 1} more file{'s' if files > 2 else ''} with this skeleton)" if files > 1 else ""
        heading = QLabel(f"<b>{name}</b>{more}: its joints could not all be recognised. Choose the file's "
                         "joint for each body joint; joints left on automatic are found from the others. "
                         "The mapping is saved and used again for files with the same skeleton.")
        heading.setWordWrap(True)
        self.tree = QTreeWidget()
        self.tree.setHeaderLabels(["Joints in the file"])
        items: dict[int, QTreeWidgetItem] = {}
        for j, n, p in model.tree():
            item = QTreeWidgetItem([n])
            if p >= 0 and p in items:
                items[p].addChild(item)
            else:
                self.tree.addTopLevelItem(item)
            items[j] = item
        self.tree.expandAll()
        self.tree.setMinimumWidth(180)

        grid = QGridLayout()
        self.combos: dict[str, QComboBox] = {}
        self.resolved: dict[str, QLabel] = {}
        for row, canon in enumerate(CANONICAL_NAMES):
            combo = QComboBox()
            combo.setObjectName(f"map_{canon}")
            combo.setMaximumWidth(270)  # the long interpolate label must not push the resolution out of view
            for label, value in model.options(canon):
                combo.addItem(label, value)
            combo.setCurrentIndex(max(0, combo.findData(model.choices[canon])))
            combo.currentIndexChanged.connect(lambda _, c=canon: self._chosen(c))
            shown = QLabel()
            shown.setStyleSheet("color: gray")
            grid.addWidget(QLabel(canon), row, 0)
            grid.addWidget(combo, row, 1)
            grid.addWidget(shown, row, 2)
            self.combos[canon], self.resolved[canon] = combo, shown
        grid.setColumnStretch(2, 1)
        joints = QWidget()
        joints.setLayout(grid)
        scroll = QScrollArea()
        scroll.setWidget(joints)
        scroll.setWidgetResizable(True)
        scroll.setMinimumWidth(520)

        self.preview = QLabel()
        self.preview.setFixedSize(PREVIEW_SIZE, PREVIEW_SIZE)
        self.status = QLabel()
        self.status.setWordWrap(True)
        self.buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel)
        self.buttons.accepted.connect(self.accept)
        self.buttons.rejected.connect(self.reject)

        side = QVBoxLayout()
        side.addWidget(self.preview)
        side.addWidget(self.status)
        side.addStretch(1)
        body = QHBoxLayout()
        body.addWidget(self.tree)
        body.addWidget(scroll, 1)
        body.addLayout(side)
        top = QVBoxLayout(self)
        top.addWidget(heading)
        top.addLayout(body, 1)
        top.addWidget(self.buttons)
        self.resize(1120, 600)
        self.refresh()

    @property
    def ok_button(self):
        return self.buttons.button(QDialogButtonBox.StandardButton.Ok)

    def _chosen(self, canonical: str) -> None:
        self.model.set(canonical, self.combos[canonical].currentData())
        self.refresh()

    def refresh(self) -> None:
        """Show the model's current resolution: labels, status, preview, OK."""
        r = self.model.resolve()
        for canon, label in self.resolved.items():
            label.setText(f"→ {r.shown[canon]}" if canon in r.shown else "not placed")
        self.status.setText("All 18 joints are placed." if r.ok else r.error)
        self.status.setStyleSheet("" if r.ok else "color: #a33")
        self.ok_button.setEnabled(r.ok)
        self.preview.setPixmap(QPixmap.fromImage(self.preview_image()))

    def preview_image(self) -> QImage:
        """The stick figure of the current choices, :data:`PREVIEW_SIZE` pixels square."""
        img = QImage(PREVIEW_SIZE, PREVIEW_SIZE, QImage.Format.Format_RGB32)
        img.fill(QColor("white"))
        source, canonical, joints = self.model.preview_segments()
        pts = source.reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) == 0:
            return img
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        scale = 0.85 * PREVIEW_SIZE / max(float(np.max(hi - lo)), 1e-9)
        mid = 0.5 * (lo + hi)

        def px(p) -> QPointF:  # figure frame (y up) -> image (y down), centred
            return QPointF(PREVIEW_SIZE / 2 + (p[0] - mid[0]) * scale, PREVIEW_SIZE / 2 - (p[1] - mid[1]) * scale)

        painter = QPainter(img)
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        painter.setPen(QPen(QColor(190, 190, 190), 1.5))
        for a, b in source:
            painter.drawLine(px(a), px(b))
        painter.setPen(QPen(QColor(30, 90, 200), 3.0))
        for a, b in canonical:
            painter.drawLine(px(a), px(b))
        painter.setPen(QPen(QColor(200, 60, 30), 6.0))
        for p in joints:
            if np.all(np.isfinite(p)):
                painter.drawPoint(px(p))
        painter.end()
        return img
