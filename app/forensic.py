"""Forensic reconstruction in the window: the audit log, calibration, measurements, scene context.

- :class:`ProjectAudit` is the window's side of :mod:`sketchanim.storage.audit`: every action
  (timeline edits, queries, chosen results, imports, saves, exports, reports, calibration,
  scene and measurement changes) is :meth:`ProjectAudit.record`-ed with its parameters.
  **Before the project has a file** the entries are buffered in memory (each keeps the time it
  was recorded as ``params["recorded_at"]``) and written, in order, to the new project's log
  on its first save (:meth:`ProjectAudit.attach`); the log file's own ``time`` is the time of
  writing. Every entry is signed with the user's key (:mod:`sketchanim.storage.signing`).
  Saving goes through :meth:`ProjectAudit.save` (:func:`~sketchanim.storage.audit.save_project_logged`:
  the project with the anchor of the log before the save, then a ``project.save`` entry with the
  sha256 of the bytes written). Opening a project verifies its log against the anchor saved in
  the project (``settings["audit_anchor"]``) and against the project file's content; a log that
  fails is opened read-only (appends would sign over the damage), what the window records from
  then on stays buffered, and the window shows a warning banner. An unsigned (legacy) or absent
  log stays writable: the signed entries written after it cover it.
- :class:`AuditBanner`: the non-blocking warning shown when a log does not verify.
- :class:`CalibrationDialog`: subject height and optional limb lengths (non-modal).
- :class:`MeasurePanel`: two joints (or a joint and the ground) at the animation's frame.
- :class:`ScenePanel`: floor plan / mesh import buttons and the selected block's placement.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Callable

from PyQt6.QtWidgets import (
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QDoubleSpinBox,
    QFormLayout,
    QFrame,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from sketchanim.core.calibrate import LIMBS, Calibration
from sketchanim.core.skeleton import CANONICAL_NAMES
from sketchanim.storage.atomic import atomic_write_bytes
from sketchanim.storage.audit import (AuditError, AuditLog, AuditTamperedError, AuditVerification, audit_path,
                                      save_project_logged, verify)

GROUND = "ground"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class ProjectAudit:
    """The audit log of the window's project, or a buffer while it has none (see the module
    docstring).

    Attributes
    ----------
    log : AuditLog or None
        The open log (None before the first save).
    verification : AuditVerification or None
        The last verification of an opened project's log, with its anchor and the project
        file's content (None for a new project).
    pending : list of (action, params)
        Entries not written yet (no file, or a log that did not verify).
    """

    def __init__(self) -> None:
        self.log: AuditLog | None = None
        self.verification: AuditVerification | None = None
        self.pending: list[tuple[str, dict]] = []

    @property
    def writable(self) -> bool:
        """Whether actions are written to the log (it exists and nothing in it failed)."""
        return self.log is not None and self.log.appendable

    def record(self, action: str, params: dict | None = None) -> None:
        """Append ``action`` (written at once when the log is writable, else buffered)."""
        params = dict(params or {})
        if self.writable:
            self.log.append(action, params)
        else:
            params.setdefault("recorded_at", _now())
            self.pending.append((action, params))

    def reset(self) -> None:
        """A new, untitled project: no log, nothing pending."""
        self.log, self.verification, self.pending = None, None, []

    def open(self, project_path, anchor: dict | None) -> AuditVerification:
        """Open and verify the log of an opened project (anything pending is dropped: it
        belonged to the project that was open before).

        The returned verification also checks the project file against the last
        ``project.save`` entry; the log stays writable when only that fails (the log itself is
        intact: what the user does next, including the opening with its finding, is recorded)."""
        self.pending = []
        p = audit_path(project_path)
        self.log = AuditLog.open(p, strict=False, anchor=anchor)
        self.verification = verify(p, anchor=anchor, project_path=project_path) if self.log.appendable \
            else self.log.verification
        return self.verification

    def save(self, path, project) -> tuple[Path, str | None]:
        """Save ``project`` to ``path`` and log it (:func:`save_project_logged`) when the log is
        writable; otherwise save it as it is (its anchor unchanged) and keep the ``project.save``
        pending. Call :meth:`attach` first.

        Returns
        -------
        (Path, str or None)
            The saved path, and why the save could not be logged (the project is saved).
        """
        import hashlib

        from sketchanim.storage.project import save_project

        if self.writable:
            try:
                return save_project_logged(path, project, self.log)[0], None
            except AuditTamperedError as exc:  # broken by another writer since it was opened
                self.verification = self.log.verification
                problem = str(exc)
            except AuditError as exc:  # saved, but the entry could not be written
                return Path(path), str(exc)
        else:
            problem = None
        saved = save_project(path, project)
        self.record("project.save", {"sha256": hashlib.sha256(Path(saved).read_bytes()).hexdigest(),
                                     "path": Path(saved).name})
        return saved, problem

    def attach(self, project_path) -> None:
        """Write to ``project_path``'s log from now on (Save / Save As): the pending entries are
        written first. A log that does not verify keeps them pending."""
        p = audit_path(project_path)
        if self.log is None or self.log.path != p:
            old = self.log
            if old is not None and old.appendable and Path(old.path).is_file():
                # Save As: the project's history goes with it (a copy, so the hash chain runs on
                # unbroken and replaces whatever log was at the new place).
                p.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(p, Path(old.path).read_bytes())
            self.log = AuditLog.open(p, strict=False)
            self.verification = self.log.verification
        if not self.log.appendable:
            return
        while self.pending:
            action, params = self.pending[0]
            try:
                self.log.append(action, params)
            except AuditTamperedError:
                return
            self.pending.pop(0)

    @property
    def entries(self) -> tuple[dict, ...]:
        """Written entries (the log's), then the pending ones as ``{"action", "params"}``."""
        written = self.log.entries if self.log is not None else ()
        return tuple(written) + tuple({"action": a, "params": p} for a, p in self.pending)


class AuditBanner(QFrame):
    """A red warning strip (non-blocking) with the verification's description."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("audit_banner")
        self.setStyleSheet("#audit_banner { background: #f9d6d5; border-bottom: 1px solid #c0392b; }")
        self.text = QLabel(self)
        self.text.setWordWrap(True)
        close = QPushButton("Dismiss", self)
        close.clicked.connect(self.hide)
        lay = QHBoxLayout(self)
        lay.addWidget(self.text, 1)
        lay.addWidget(close)
        self.hide()

    def show_message(self, message: str) -> None:
        self.text.setText(message)
        self.show()


class CalibrationDialog(QDialog):
    """Subject height (metres) and optional limb lengths (0 = not stated); Apply calls
    ``apply(Calibration | None)`` (Clear passes None). Shown non-modal."""

    def __init__(self, apply: Callable[[Calibration | None], None], current: Calibration | None = None,
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Calibrate subject")
        self.setModal(False)
        self._apply = apply
        form = QFormLayout()
        self.height = QDoubleSpinBox(self)
        self.height.setRange(0.5, 2.6)
        self.height.setDecimals(3)
        self.height.setSingleStep(0.01)
        self.height.setSuffix(" m")
        self.height.setValue(current.height_m if current is not None else 1.75)
        self.height.setToolTip("Stature: head joint above the ankle joints standing straight")
        form.addRow("Subject height", self.height)
        self.limbs: dict[str, QDoubleSpinBox] = {}
        for name in LIMBS:
            s = QDoubleSpinBox(self)
            s.setRange(0.0, 1.5)
            s.setDecimals(3)
            s.setSingleStep(0.01)
            s.setSuffix(" m")
            s.setSpecialValueText("not stated")
            if current is not None and name in current.limbs_m:
                s.setValue(float(current.limbs_m[name]))
            form.addRow(name.replace("_", " "), s)
            self.limbs[name] = s
        buttons = QDialogButtonBox(self)
        self.apply_button = buttons.addButton("Apply", QDialogButtonBox.ButtonRole.AcceptRole)
        self.clear_button = buttons.addButton("Remove calibration", QDialogButtonBox.ButtonRole.ResetRole)
        close = buttons.addButton(QDialogButtonBox.StandardButton.Close)
        self.apply_button.clicked.connect(self.apply)
        self.clear_button.clicked.connect(lambda: self._apply(None))
        close.clicked.connect(self.close)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(buttons)

    def calibration(self) -> Calibration:
        limbs = {k: float(s.value()) for k, s in self.limbs.items() if s.value() > 0}
        return Calibration(float(self.height.value()), limbs)

    def apply(self) -> None:
        self._apply(self.calibration())


class MeasurePanel(QWidget):
    """Joint ``a`` to joint ``b`` (or the ground) at the animation's current frame; the
    *Measure* button calls ``measure(a, b_or_None, label)`` which returns the Measurement.

    *Pick in 3D view* is the other way to choose them: while it is on, the animation view
    (:meth:`attach_view`, default the window's ``animation``) takes clicks: a joint, then a
    second joint or the ground (:meth:`sketchanim.app.animation.AnimationPanel.pick_at`); each
    completed pick is measured by the same ``measure`` call (so it goes into the project's
    measurements and the report) and the combo boxes show what was picked.
    """

    def __init__(self, measure: Callable, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._measure = measure
        self._view = None
        self.last = None  # the last Measurement made
        self.a = QComboBox(self)
        self.b = QComboBox(self)
        self.a.addItems(CANONICAL_NAMES)
        self.b.addItems(list(CANONICAL_NAMES) + [GROUND])
        self.a.setCurrentText("l_hand")
        self.b.setCurrentText("r_hand")
        self.label = QLineEdit(self)
        self.label.setPlaceholderText("label (optional)")
        self.button = QPushButton("Measure", self)
        self.button.clicked.connect(self.measure)
        self.pick_button = QPushButton("Pick in 3D view", self)
        self.pick_button.setCheckable(True)
        self.pick_button.setToolTip("Click a joint in the animation view, then a second joint or the ground")
        self.pick_button.toggled.connect(self.set_picking)
        self.result = QLabel("Pick two joints (or a joint and the ground) and press Measure, or pick them in the "
                             "3D view.", self)
        self.result.setWordWrap(True)
        row = QHBoxLayout()
        row.addWidget(QLabel("from", self))
        row.addWidget(self.a)
        row.addWidget(QLabel("to", self))
        row.addWidget(self.b)
        row.addWidget(self.label, 1)
        row.addWidget(self.button)
        row.addWidget(self.pick_button)
        lay = QVBoxLayout(self)
        lay.addLayout(row)
        lay.addWidget(self.result)
        lay.addStretch(1)

    def measure(self):
        b = self.b.currentText()
        return self._show(self._measure(self.a.currentText(), None if b == GROUND else b, self.label.text()))

    def _show(self, m, how: str = ""):
        if m is not None:
            self.last = m
            to = m.b if m.b is not None else f"the ground (y = {m.ground_y:g} m)"
            self.result.setText(f"frame {m.frame} ({m.time_s:.3f} s): {m.a} to {to} = {m.distance_m:.4f} m "
                                f"{how}(added to the project's measurements)")
        return m

    def attach_view(self, view) -> None:
        """The :class:`~sketchanim.app.animation.AnimationPanel` whose clicks pick joints."""
        if self._view is view:
            return
        if self._view is not None:
            try:
                self._view.joints_picked.disconnect(self.picked)
            except (TypeError, RuntimeError):
                pass
        self._view = view
        if view is not None:
            view.joints_picked.connect(self.picked)

    def view(self):
        if self._view is None:
            w = self.parent()
            while w is not None and not hasattr(w, "animation"):
                w = w.parent()
            self.attach_view(None if w is None else w.animation)
        return self._view

    def set_picking(self, on: bool) -> None:
        """Turn picking in the 3D view on / off."""
        view = self.view()
        if view is None:
            self.result.setText("No 3D view to pick in.")
            on = False
        else:
            view.set_pick_mode(on)
            if on:
                self.result.setText("Click a joint in the animation view, then a second joint or the ground.")
        if self.pick_button.isChecked() != bool(on):
            self.pick_button.blockSignals(True)
            self.pick_button.setChecked(bool(on))
            self.pick_button.blockSignals(False)

    def picked(self, a: str, b) -> object:
        """A completed pick: measured like the combo boxes (``measure(a, b_or_None, label)``)."""
        self.a.setCurrentText(a)
        self.b.setCurrentText(GROUND if b is None else b)
        try:
            m = self._measure(a, b, self.label.text())
        except (ValueError, KeyError) as exc:  # a slot must not raise: say it
            self.result.setText(f"Cannot measure: {exc}")
            return None
        return self._show(m, "picked in the 3D view ")


class ScenePanel(QWidget):
    """Scene import buttons and the placement of a block (root position on the ground at the
    block's first frame, facing about +Y); *Place* calls ``place(block, (x, z), facing_deg)``."""

    def __init__(self, place: Callable, import_plan: Callable, import_mesh: Callable,
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._place = place
        self.block = QSpinBox(self)
        self.block.setRange(0, 9999)
        self.x = QDoubleSpinBox(self)
        self.z = QDoubleSpinBox(self)
        for s in (self.x, self.z):
            s.setRange(-1000.0, 1000.0)
            s.setDecimals(3)
            s.setSingleStep(0.1)
            s.setSuffix(" m")
        self.facing = QDoubleSpinBox(self)
        self.facing.setRange(-360.0, 360.0)
        self.facing.setDecimals(1)
        self.facing.setSuffix(" deg")
        self.facing.setToolTip("Heading about +Y: 0 faces +Z, 90 faces +X")
        self.button = QPushButton("Place block", self)
        self.button.clicked.connect(self.place)
        plan = QPushButton("Import floor plan...", self)
        mesh = QPushButton("Import scene mesh...", self)
        plan.clicked.connect(lambda: import_plan())
        mesh.clicked.connect(lambda: import_mesh())
        self.info = QLabel("No scene imported.", self)
        self.info.setWordWrap(True)
        row = QHBoxLayout()
        for w in (QLabel("block", self), self.block, QLabel("x", self), self.x, QLabel("z", self), self.z,
                  QLabel("facing", self), self.facing, self.button):
            row.addWidget(w)
        imports = QHBoxLayout()
        imports.addWidget(plan)
        imports.addWidget(mesh)
        imports.addStretch(1)
        lay = QVBoxLayout(self)
        lay.addLayout(imports)
        lay.addLayout(row)
        lay.addWidget(self.info)
        lay.addStretch(1)

    def place(self) -> None:
        self._place(int(self.block.value()), (float(self.x.value()), float(self.z.value())),
                    float(self.facing.value()))


def floor_plan_dialog(parent: QWidget) -> tuple[str, float] | None:
    """Ask for a floor plan image and its metres per pixel; None when cancelled."""
    from PyQt6.QtWidgets import QFileDialog, QInputDialog

    path, _ = QFileDialog.getOpenFileName(parent, "Import floor plan / photo", "",
                                          "Images (*.png *.jpg *.jpeg *.bmp *.tif *.tiff);;All files (*)")
    if not path:
        return None
    m, ok = QInputDialog.getDouble(parent, "Floor plan scale", f"Metres per pixel of {Path(path).name}:",
                                   0.01, 1e-6, 100.0, 6)
    return (path, float(m)) if ok else None


def mesh_dialog(parent: QWidget) -> tuple[str, float, str] | None:
    """Ask for a mesh file, its scale to metres and up axis; None when cancelled."""
    from PyQt6.QtWidgets import QFileDialog, QInputDialog

    path, _ = QFileDialog.getOpenFileName(parent, "Import scene mesh", "",
                                          "Meshes (*.obj *.ply *.stl *.vtk *.vtp *.glb *.gltf);;All files (*)")
    if not path:
        return None
    scale, ok = QInputDialog.getDouble(parent, "Mesh scale", "Metres per mesh unit:", 1.0, 1e-9, 1e6, 6)
    if not ok:
        return None
    up, ok = QInputDialog.getItem(parent, "Mesh up axis", "Up axis of the file:", ["y", "z"], 0, False)
    return (path, float(scale), str(up)) if ok else None


__all__ = ["ProjectAudit", "AuditBanner", "CalibrationDialog", "MeasurePanel", "ScenePanel", "GROUND",
           "floor_plan_dialog", "mesh_dialog"]
