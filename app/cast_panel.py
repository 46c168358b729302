"""The character list: one row per character of the scene (colour swatch, name, hidden, solo).

A thin widget over :class:`~sketchanim.app.models.cast_model.CastModel`; what it asks for goes
through the :class:`~sketchanim.app.controllers.cast_controller.CastController` (``add``,
``rename``, ``set_colour``, ``set_hidden``, ``set_solo``, ``select``, ``remove``,
``undo_remove``), which
refuses a bad change with a message. *Undo remove* puts the last removed character back (Edit >
Undo does too while the removal is the latest edit, and can redo it). Selecting a row selects the character: the canvas and
the timeline then edit it. A name is edited in place (double-click); *Colour...* opens a
:class:`QColorDialog`; *Place...* asks where the selected character's selected block stands
relative to another character; *From photo* lists the other characters ("Place B where it is
drawn": where the Sketch view over the photo fits B to its own sketched figure,
``CastController.place_from_photo``).
"""

from __future__ import annotations

from PyQt6.QtCore import Qt
from PyQt6.QtGui import QAction, QColor, QIcon, QPixmap
from PyQt6.QtWidgets import (
    QCheckBox,
    QColorDialog,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QMenu,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from sketchanim.core.cast import FACINGS

__all__ = ["CastPanel", "PlaceRelativeDialog"]


def swatch(colour: str, size: int = 14) -> QIcon:
    pm = QPixmap(size, size)
    pm.fill(QColor(colour))
    return QIcon(pm)


class CastPanel(QWidget):
    """The scene's characters, with add / colour / hide / solo / remove / place buttons.

    Parameters
    ----------
    controller : CastController
    """

    def __init__(self, controller, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.ctl = controller
        self.model = controller.model
        self._filling = False
        self.list = QListWidget(self)
        self.list.setObjectName("cast_list")
        self.add_button = QPushButton("Add", self)
        self.colour_button = QPushButton("Colour...", self)
        self.remove_button = QPushButton("Remove", self)
        self.undo_remove_button = QPushButton("Undo remove", self)
        self.undo_remove_button.setToolTip("Put the last removed character back, with everything it held")
        self.hidden_box = QCheckBox("Hide", self)
        self.solo_button = QPushButton("Solo", self)
        self.solo_button.setCheckable(True)
        self.place_button = QPushButton("Place...", self)
        self.place_button.setToolTip("Place the selected block relative to another character")
        self.photo_button = QPushButton("From photo", self)
        self.photo_button.setToolTip("Place another character where the Sketch view over the photo draws it "
                                     "(fitted to its own sketched figure)")
        self.photo_menu = QMenu(self.photo_button)
        self.photo_button.setMenu(self.photo_menu)
        self.photo_actions: list[QAction] = []
        self.info = QLabel(self)
        self.info.setWordWrap(True)
        row1, row2 = QHBoxLayout(), QHBoxLayout()
        for b in (self.add_button, self.remove_button, self.undo_remove_button, self.colour_button):
            row1.addWidget(b)
        for b in (self.hidden_box, self.solo_button, self.place_button, self.photo_button):
            row2.addWidget(b)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addWidget(self.list, 1)
        lay.addLayout(row1)
        lay.addLayout(row2)
        lay.addWidget(self.info)
        self.add_button.clicked.connect(lambda: self.ctl.add())
        self.remove_button.clicked.connect(lambda: self.ctl.remove(self.model.selected))
        self.undo_remove_button.clicked.connect(lambda: self.ctl.undo_remove())
        self.colour_button.clicked.connect(self.choose_colour)
        self.hidden_box.toggled.connect(lambda on: None if self._filling else self.ctl.set_hidden(self.model.selected, on))
        self.solo_button.toggled.connect(lambda on: None if self._filling else self.ctl.set_solo(
            self.model.selected if on else None))
        self.place_button.clicked.connect(self.place_dialog)
        self.list.currentRowChanged.connect(self._row_changed)
        self.list.itemChanged.connect(self._item_changed)
        self.model.changed.connect(self.refresh)
        self.model.selection_changed.connect(lambda _i: self.refresh())
        self.ctl.message.connect(self._said)
        self.refresh()

    def refresh(self) -> None:
        """Show the model's characters (rows, swatches, the selected row and its flags)."""
        self._filling = True
        try:
            self.list.clear()
            for i, c in enumerate(self.model.characters):
                shown = self.model.visible(i)
                it = QListWidgetItem(swatch(c.colour), c.name)
                it.setFlags(it.flags() | Qt.ItemFlag.ItemIsEditable)
                if not shown:
                    it.setForeground(QColor("#999999"))
                    it.setToolTip("hidden" if c.hidden else "not shown: another character is solo")
                self.list.addItem(it)
            sel = self.model.selected
            self.list.setCurrentRow(sel)
            self.hidden_box.setChecked(self.model.current.hidden)
            self.solo_button.setChecked(self.model.solo == sel)
            self.remove_button.setEnabled(len(self.model) > 1)
            self.undo_remove_button.setEnabled(bool(getattr(self.ctl, "can_undo_remove", False)))
            self.place_button.setEnabled(len(self.model) > 1)
            self.photo_menu.clear()
            self.photo_actions = []
            for i, c in enumerate(self.model.characters):
                if i != sel:
                    act = self.photo_menu.addAction(f"Place {c.name} where it is drawn")
                    act.triggered.connect(lambda _=False, k=i: self.ctl.place_from_photo(k))
                    self.photo_actions.append(act)
            self.photo_button.setEnabled(bool(self.photo_actions) and hasattr(self.ctl, "place_from_photo"))
        finally:
            self._filling = False

    def _said(self, msg: str, *_) -> None:
        self.info.setText(msg)
        # an undo or redo through the scene's history may take a removal back without a list change
        self.undo_remove_button.setEnabled(bool(getattr(self.ctl, "can_undo_remove", False)))

    def _row_changed(self, row: int) -> None:
        if not self._filling and 0 <= row < len(self.model):
            self.ctl.select(row)

    def _item_changed(self, item: QListWidgetItem) -> None:
        if self._filling:
            return
        row = self.list.row(item)
        if not self.ctl.rename(row, item.text()):
            self.refresh()  # refused: the old name back

    def choose_colour(self) -> None:
        i = self.model.selected
        c = QColorDialog.getColor(QColor(self.model.characters[i].colour), self, "Character colour")
        if c.isValid():
            self.ctl.set_colour(i, c.name())

    def place_dialog(self) -> None:
        d = PlaceRelativeDialog(self.model, self.ctl.selected_block(), self.ctl.n_blocks(), self)
        if d.exec() == QDialog.DialogCode.Accepted:
            self.ctl.place_relative(*d.values())


class PlaceRelativeDialog(QDialog):
    """Block, other character, distance, bearing and facing of a relative placement."""

    def __init__(self, model, block: int, n_blocks: int, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle(f"Place {model.current.name} relative to another character")
        self.block = QSpinBox(self)
        self.block.setRange(1, max(n_blocks, 1))
        self.block.setValue(block + 1)
        self.other = QComboBox(self)
        self.other.addItems([n for i, n in enumerate(model.names) if i != model.selected])
        self.distance = QDoubleSpinBox(self)
        self.distance.setRange(0.0, 100.0)
        self.distance.setDecimals(2)
        self.distance.setValue(1.2)
        self.distance.setSuffix(" m")
        self.bearing = QDoubleSpinBox(self)
        self.bearing.setRange(-180.0, 180.0)
        self.bearing.setSuffix(" deg")
        self.facing = QComboBox(self)
        self.facing.addItems(list(FACINGS))
        form = QFormLayout(self)
        form.addRow("Block", self.block)
        form.addRow("Relative to", self.other)
        form.addRow("Distance", self.distance)
        form.addRow("Bearing (0 in front, 90 left)", self.bearing)
        form.addRow("Facing", self.facing)
        bb = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel, self)
        bb.accepted.connect(self.accept)
        bb.rejected.connect(self.reject)
        form.addRow(bb)

    def values(self) -> tuple[int, str, float, float, str]:
        return (self.block.value() - 1, self.other.currentText(), self.distance.value(), self.bearing.value(),
                self.facing.currentText())
