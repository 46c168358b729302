"""The project's forensic context and its audit log: calibration, scene, measurements, report.

:class:`ForensicController` holds what :mod:`sketchanim.storage.scene` stores in a project's
settings (``calibration``, ``scene``, ``measurements``, the audit log's ``audit_anchor``, and
other settings of an opened project kept as they were: ``kept_settings``), appends every action
to the project's audit log (:class:`~sketchanim.app.forensic.ProjectAudit`) and writes the
exports and the report. It knows nothing of widgets: the window shows the context when
:attr:`ForensicController.changed` fires.
"""

from __future__ import annotations

import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from PyQt6.QtCore import QObject, pyqtSignal

from sketchanim import report as _report
from sketchanim.app.errors import readable
from sketchanim.app.forensic import ProjectAudit
from sketchanim.core.measure import measure as measure_motion
from sketchanim.storage.audit import with_audit_anchor
from sketchanim.storage.export import export
from sketchanim.storage.project import Project
from sketchanim.storage.scene import (
    Placement,
    Scene,
    SceneError,
    add_measurement,
    calibration_of,
    import_image,
    import_mesh,
    scene_of,
    with_calibration,
    with_scene,
)

# settings of a project this controller or the window writes itself (the rest are kept)
OWN_SETTINGS = ("scene", "calibration", "measurements", "audit_anchor", "animation", "top_k", "canvas")

__all__ = ["ForensicController", "OWN_SETTINGS"]


class ForensicController(QObject):
    """Calibration, scene, measurements and the audit log of the window's project.

    Parameters
    ----------
    sequence : SequenceModel
        The timeline (its history is audited; placements name its blocks).
    animation : object
        The composition shown: ``composed`` (Composed or None), ``frame`` (int) and ``error``
        (str or None), as :class:`~sketchanim.app.animation.AnimationPanel` has them.
    library_path : callable () -> Path
        The open library's database file (the report re-reads its sources there).

    Signals
    -------
    changed(bool)
        The context changed; True when the person changed it (the project is edited), False
        when a project's context was put in place (open, new).
    message(str, int)
        A status line and how long to show it (ms).
    error(str, str)
        A failure for the person, and its detail for the log.
    """

    changed = pyqtSignal(bool)
    message = pyqtSignal(str, int)
    error = pyqtSignal(str, str)

    def __init__(self, sequence, animation, library_path: Callable[[], Path],
                 parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.sequence = sequence
        self.animation = animation
        self.library_path = library_path
        self.audit = ProjectAudit()
        self.calibration = None
        self.scene_context = Scene()
        self.measurements: list[dict] = []
        self.kept_settings: dict[str, Any] = {}
        self.opened_anchor: dict | None = None
        #: The selected character's name while the scene has several, else None: every audit
        #: entry recorded then carries it as ``params["character"]``.
        self.character: Callable[[], str | None] = lambda: None
        #: Every character of a scene of several, composed (a ComposedCast, hidden ones too),
        #: else None: what :meth:`export_animation` writes then.
        self.cast: Callable[[], Any] = lambda: None
        self._history = sequence.history
        self._seen = len(sequence.history.edits)
        # connected after the window's own: a new history resets the counts before any record
        sequence.changed.connect(self.audit_timeline)
        sequence.recorded.connect(self.audit_timeline)

    # -- the audit log --------------------------------------------------------------------------

    def record(self, action: str, params: dict | None = None) -> None:
        """Append ``action`` to the audit log (buffered before the first save); a failure to
        write is reported through :attr:`error`, never raised into the action. While the
        scene has several characters the entry names the selected one (``"character"``)."""
        name = self.character()
        if name is not None:
            params = {**(params or {}), "character": name}
        try:
            self.audit.record(action, params)
        except Exception as exc:
            self.error.emit(f"Audit log: {readable(exc)}", traceback.format_exc())

    def audit_timeline(self) -> None:
        """Record the timeline edits made since the last call (a new history starts again)."""
        h = self.sequence.history
        if h is not self._history or len(h.edits) < self._seen:
            # a new history (open, new project, library change): its replayed edits are not new
            self._history, self._seen = h, len(h.edits)
            return
        for e in h.edits[self._seen:]:
            params = dict(e.get("params", {}))
            if "label" in e:
                params["label"] = e["label"]
            self.record(f"timeline.{e['op']}", params)
        self._seen = len(h.edits)

    def save(self, path: Path, project: Project) -> Path:
        """Save ``project`` to ``path`` through the audit log (the log's anchor replaces the
        snapshot's, then a ``project.save`` entry records the sha256 of the bytes written)."""
        self.audit.attach(path)
        path, unlogged = self.audit.save(path, project)
        if unlogged:
            self.error.emit(f"Audit log: {unlogged}", "")
        return Path(path)

    def open_audit(self, path: Path, anchor: dict | None, recovered: bool) -> tuple[str, str | None]:
        """Verify the opened project's audit log; returns the status text and, when the log does
        not verify, is unsigned or absent, the warning to show (and log)."""
        verification = self.audit.open(path, anchor)
        self.opened_anchor = anchor
        self.record("project.open", {"path": str(path), "recovered": recovered,
                                     "audit": verification.describe()})
        if verification.ok:
            return f"audit log {verification.describe()}", None
        if verification.status == "unsigned":
            warning = (f"The audit log of {path.name} is not signed: {verification.describe()}. "
                       "New entries are signed with your key.")
        elif verification.status == "absent":
            warning = (f"{path.name} has no audit log: its history is not on record. A new log starts "
                       "with this opening.")
        elif self.audit.writable:  # the log is intact, the project is not what it recorded
            warning = (f"The audit log of {path.name} does not verify: {verification.describe()}. "
                       "This finding is recorded in the log.")
        else:
            warning = (f"The audit log of {path.name} does not verify: {verification.describe()}. "
                       "It is not written to any more; new actions are kept in memory only.")
        return f"AUDIT LOG {verification.describe()}", warning

    # -- the context in a project -----------------------------------------------------------------

    def into(self, project: Project, base_dir=None) -> Project:
        """``project`` with this context in its settings (scene image paths relative to
        ``base_dir``; measurements; calibration; the audit log's anchor as it is now, or the
        opened one when the log does not verify; ``kept_settings`` under the project's own)."""
        settings = {**self.kept_settings, **dict(project.settings)}
        if self.measurements:
            settings["measurements"] = [dict(m) for m in self.measurements]
        project = replace(project, settings=settings)
        if not self.scene_context.empty:
            project = with_scene(project, self.scene_context, base_dir)
        project = with_calibration(project, self.calibration)
        if self.audit.log is not None and self.audit.writable:
            project = with_audit_anchor(project, self.audit.log)
        elif self.opened_anchor is not None:  # a log that does not verify: keep what was recorded
            project = replace(project, settings={**project.settings, "audit_anchor": self.opened_anchor})
        return project

    def context_of(self, project: Project, base_dir, name: str) -> Callable[[], None]:
        """What restores an opened project's context: a callable setting its scene (image paths
        relative to ``base_dir``), calibration, measurements and the other settings kept as
        they were. A scene or calibration that cannot be used is reported (naming ``name``) and
        left out."""
        st = dict(project.settings) if isinstance(project.settings, dict) else {}
        try:
            scene = scene_of(project, base_dir)
            calibration = calibration_of(project)
        except ValueError as exc:
            self.error.emit(f"{name}: {exc} (scene / calibration not used)", "")
            scene, calibration = None, None
        kept = {k: v for k, v in st.items() if k not in OWN_SETTINGS}
        return lambda: self.set_context(calibration, scene, list(st.get("measurements") or []), kept)

    def set_context(self, calibration, scene, measurements, kept) -> None:
        """Put a project's context in place (not an edit)."""
        self.calibration = calibration
        self.scene_context = scene if scene is not None else Scene()
        self.measurements = list(measurements)
        self.kept_settings = dict(kept)
        self.changed.emit(False)

    def reset(self) -> None:
        """A new project: no context, a fresh audit log."""
        self.audit.reset()
        self.opened_anchor = None
        self.set_context(None, None, [], {})

    def units_text(self) -> str:
        """The status bar's line on units and calibration."""
        c = self.calibration
        if c is None:
            return "units: metres; subject uncalibrated"
        return f"units: metres; subject calibrated to {c.height_m:.3f} m" + (
            f" ({len(c.limbs_m)} limbs stated)" if c.limbs_m else "")

    def scene_text(self) -> str:
        """One line naming every scene item and placement ("No scene imported." for none)."""
        sc = self.scene_context
        parts = [f"{i.label or i.path.name} ({i.size_px[0]}x{i.size_px[1]} px at {i.metres_per_pixel:g} m/px)"
                 for i in sc.images] + [f"{m.label or m.path.name} (mesh, x{m.scale:g})" for m in sc.meshes]
        parts += [f"block {p.block} at ({p.position[0]:.2f}, {p.position[1]:.2f}) m facing {p.facing_deg:g} deg"
                  for p in sc.placements]
        return "; ".join(parts) if parts else "No scene imported."

    # -- what the person does -------------------------------------------------------------------

    def set_calibration(self, calibration) -> None:
        """Use ``calibration`` (:class:`~sketchanim.core.calibrate.Calibration`, None removes it)
        for the animation, exports and the report."""
        self.calibration = calibration
        self.record("calibration.set", {"calibration": None if calibration is None else calibration.to_dict()})
        self.changed.emit(True)
        self.message.emit("Calibration removed" if calibration is None
                          else f"Subject calibrated to {calibration.height_m:.3f} m", 5000)

    def import_floor_plan(self, path, metres_per_pixel: float, *, position=(0.0, 0.0), yaw_deg: float = 0.0,
                          origin_px=None, label: str = ""):
        """Lay a floor plan / photo on the ground (:func:`sketchanim.storage.scene.import_image`);
        returns the item."""
        item = import_image(path, metres_per_pixel, origin_px=origin_px, position=position, yaw_deg=yaw_deg,
                            label=label)
        self.scene_context = replace(self.scene_context, images=self.scene_context.images + (item,))
        self.record("scene.import_image", {"path": str(item.path), "sha256": item.sha256,
                                           "metres_per_pixel": item.metres_per_pixel, "size_px": list(item.size_px),
                                           "position": list(item.position), "yaw_deg": item.yaw_deg})
        self.changed.emit(True)
        return item

    def import_scene_mesh(self, path, *, scale: float = 1.0, up_axis: str = "y", position=(0.0, 0.0, 0.0),
                          yaw_deg: float = 0.0, label: str = ""):
        """Add a mesh to the scene (:func:`sketchanim.storage.scene.import_mesh`); returns the item."""
        item = import_mesh(path, scale=scale, up_axis=up_axis, position=position, yaw_deg=yaw_deg, label=label)
        self.scene_context = replace(self.scene_context, meshes=self.scene_context.meshes + (item,))
        self.record("scene.import_mesh", {"path": str(item.path), "sha256": item.sha256, "scale": item.scale,
                                          "up_axis": item.up_axis, "position": list(item.position),
                                          "yaw_deg": item.yaw_deg})
        self.changed.emit(True)
        return item

    def place_block(self, block: int, position, facing_deg: float) -> Placement:
        """State where block ``block``'s subject is at its first frame (root ``(x, z)`` metres)
        and where it faces (degrees about +Y, 0 = +Z); replaces that block's placement."""
        if not 0 <= int(block) < len(self.sequence):
            raise SceneError(f"placement: there is no block {block} (the sequence has {len(self.sequence)})")
        p = Placement(int(block), position, float(facing_deg))
        others = tuple(q for q in self.scene_context.placements if q.block != p.block)
        self.scene_context = replace(self.scene_context, placements=others + (p,))
        self.record("scene.place", {"block": p.block, "position": list(p.position), "facing_deg": p.facing_deg})
        self.changed.emit(True)
        return p

    def _composed(self, nothing: str):
        composed = self.animation.composed
        if composed is None:
            raise ValueError(self.animation.error or nothing)
        return composed

    def measure(self, a: str, b: str | None = None, label: str = "", *, frame: int | None = None,
                ground_y: float = 0.0):
        """Measure joint ``a`` to ``b`` (or to the ground ``y = ground_y``) at ``frame`` (default
        the animation's) of the composed, calibrated, placed animation
        (:func:`sketchanim.core.measure.measure`); the request joins the project's measurements
        (the report measures it again on its export). Returns the Measurement."""
        composed = self._composed("Nothing to measure: add results to the sequence first")
        frame = self.animation.frame if frame is None else int(frame)
        m = measure_motion(composed.motion, frame, a, b, ground_y=ground_y, label=label)
        req = add_measurement(Project(settings={}), frame, a, b, label=label, ground_y=ground_y).settings
        self.measurements.extend(req["measurements"])
        self.record("measurement.add", {**req["measurements"][0], "distance_m": m.distance_m})
        self.changed.emit(True)
        self.message.emit(f"{a} to {b or 'ground'} at frame {frame}: {m.distance_m:.4f} m", 8000)
        return m

    def export_animation(self, path, units: str = "m", character: str | None = None) -> Path:
        """Write the composed animation to ``path`` (``.bvh`` or ``.glb``); returns the path.

        A scene of several characters (:attr:`cast`): a ``.glb`` holds every character
        (:func:`~sketchanim.storage.export.export_cast`), a ``.bvh`` one: ``character``,
        default the selected one."""
        cast = self.cast()
        if cast is not None:
            return self._export_cast(Path(path), cast, units, character)
        composed = self._composed("Nothing to export: add results to the sequence first")
        out = Path(export(path, composed, units=units))
        self.record("export", {"path": str(out.resolve()), "units": units, "n_frames": int(composed.n_frames),
                               "calibration": None if self.calibration is None else self.calibration.to_dict()})
        self.message.emit(f"Exported {composed.n_frames} frames to {out}", 8000)
        return out

    def _export_cast(self, path: Path, cast, units: str, character: str | None) -> Path:
        from sketchanim.storage.export import export_cast

        if character is None and path.suffix.lower() == ".bvh":
            character = self.character()
        out = Path(export_cast(path, cast, character=character, units=units))
        members = cast.members if character is None else (cast.member(character),)
        self.record("export", {"path": str(out.resolve()), "units": units, "characters": [
            {"name": m.name, "n_frames": int(m.composed.n_frames)} for m in members]})
        self.message.emit(f"Exported {', '.join(m.name for m in members)} to {out}", 8000)
        return out

    def write_report(self, out, project_path: Path | None, saved: bool, *, render: bool = True) -> Path:
        """The forensic report of the saved project ``project_path`` written to ``out``
        (``.html``, ``.json`` or ``.pdf``). It is built from the project file: ``saved`` must
        say that the file holds every change."""
        if project_path is None or not saved:
            raise ValueError("Save the project first: the report is built from the project file")
        rep = _report.build_report(project_path, self.library_path(), render=render)
        path = Path(_report.write_report(rep, out))
        self.record("report", {"path": str(path.resolve()), "project": str(project_path)})
        self.message.emit(f"Report written to {path}", 8000)
        return path
