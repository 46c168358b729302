"""The window's document: a ``.sketchanim`` project opened, saved, autosaved and recovered.

:class:`ProjectController` builds the project from the window's models
(:meth:`ProjectController.snapshot`): every sketch queried and every query with its answer
(the :class:`~sketchanim.app.models.query_log.QueryLog`'s ``sketches`` / ``queries``), the
canvas's key-pose pages (``settings["canvas"]``: ``{"pages": [sketch/1...], "current": i}``),
the timeline with its edit log (blocks chosen from a result carry ``query`` / ``result``), the
database's identity, the bone-lengths mode (``settings["bone_lengths"]``, :attr:`ProjectController.bone_lengths`)
and the forensic context. Opening puts all of it back: the log, the canvas (its saved pages,
else the last query's sketches), the timeline and the bone-lengths mode (the project's, else
``"own"`` as ``sketchanim report`` reads it), without marking the project edited. A new project
composes with ``"own"`` (:data:`~sketchanim.storage.projectsettings.FORENSIC_BONE_LENGTHS`).

Several characters: the window's models hold the selected one; :attr:`ProjectController.cast`
(the window's :class:`~sketchanim.app.controllers.cast_controller.CastController`) adds the
others to every snapshot (the characters form, :func:`sketchanim.storage.cast_files.with_characters`;
one default character ``"A"`` stays the single form, byte for byte) and, on opening, puts the
first character in the models and keeps the others.

Dirty state: :meth:`mark_dirty` on every change, :meth:`set_clean` after a save or open; an
:class:`~sketchanim.storage.project.Autosaver` writes ``<name>.sketchanim.autosave`` (or an
untitled one in the recovery folder) while there are unsaved changes. A session that ends
normally never leaves one behind: the window either saves or :meth:`discard_changes` (Discard
on quit), so an autosave found later always means the last session did not end normally.
"""

from __future__ import annotations

import logging
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Callable

from PyQt6.QtCore import QObject, pyqtSignal

from sketchanim.app.errors import readable
from sketchanim.storage.projectsettings import FORENSIC_BONE_LENGTHS, resolve_bone_lengths
from sketchanim.storage.sequence import bone_lengths_of
from sketchanim.storage.project import (
    DEFAULT_AUTOSAVE_S,
    PROJECT_SUFFIX,
    Autosaver,
    DatabaseRef,
    Project,
    RecordingHistory,
    discard_autosave,
    load_project,
    recover,
    recovery_available,
    untitled_recoveries,
)

log = logging.getLogger("sketchanim.app")

__all__ = ["ProjectController", "canvas_pages"]


def canvas_pages(project: Project) -> tuple[list[dict], int]:
    """The key-pose pages to show for ``project`` and the page to select: its saved canvas
    (``settings["canvas"]``), else the sketches of its last query, else none."""
    st = project.settings if isinstance(project.settings, dict) else {}
    canvas = st.get("canvas")
    if isinstance(canvas, dict) and isinstance(canvas.get("pages"), list) and canvas["pages"]:
        current = canvas.get("current", 0)
        ok = isinstance(current, int) and not isinstance(current, bool) and 0 <= current < len(canvas["pages"])
        return [dict(p) for p in canvas["pages"] if isinstance(p, dict)], current if ok else 0
    if project.queries:
        idx = project.queries[-1].get("sketches", [])
        return [dict(project.sketches[i]) for i in idx if isinstance(i, int) and 0 <= i < len(project.sketches)], 0
    return [], 0


def _without_bone_lengths(project: Project) -> Project:
    """``project`` without ``settings["bone_lengths"]``: the controller restores and saves that
    setting itself, so the forensic controller does not keep it among the other settings."""
    st = project.settings if isinstance(project.settings, dict) else {}
    if "bone_lengths" not in st:
        return project
    return replace(project, settings={k: v for k, v in st.items() if k != "bone_lengths"})


class ProjectController(QObject):
    """Open, save, save as, autosave, recovery and the dirty state of the window's project.

    Parameters
    ----------
    sequence : SequenceModel
        The timeline.
    query_log : QueryLog
        The sketches and queries of the project.
    keyposes : KeyPoseSet
        The canvas's key-pose pages.
    forensic : ForensicController
        The context and audit log (saving goes through its log).
    library : callable () -> Library
        The library shown (its database identity is saved).
    view_settings : callable () -> dict
        Settings the window saves as they are (the animation's camera, ``top_k``).
    apply_view_settings : callable (dict) -> None
        Gives an opened project's settings back to the window.
    autosave_s : float
        Seconds between an unsaved change and its autosave.
    ask_recovery : callable (Path) -> bool
        Asked when an opened project has a newer autosave: True recovers it.

    Attributes
    ----------
    path : Path or None
        The project file (None: untitled).
    dirty : bool
        There are changes not saved to :attr:`path`.
    loading : bool
        A project is being put in place (its changes are not edits).
    bone_lengths : {"own", "common"}
        The bone-lengths mode the project composes with (saved as ``settings["bone_lengths"]``).
    autosaver : Autosaver

    Signals
    -------
    state_changed()
        :attr:`path` or :attr:`dirty` changed (the window's title).
    replaced()
        The content was replaced by another project's (new, open, recover).
    audit_checked(str)
        An opened project's audit log was verified: the warning to show, "" when it verifies.
    bone_lengths_changed(str)
        :attr:`bone_lengths` changed (the person's choice, or a project put in place).
    message(str, int)
        A status line and how long to show it (ms).
    error(str, str)
        A failure for the person, and its detail for the log.
    """

    state_changed = pyqtSignal()
    replaced = pyqtSignal()
    audit_checked = pyqtSignal(str)
    bone_lengths_changed = pyqtSignal(str)
    message = pyqtSignal(str, int)
    error = pyqtSignal(str, str)

    def __init__(self, *, sequence, query_log, keyposes, forensic, library: Callable[[], object],
                 view_settings: Callable[[], dict], apply_view_settings: Callable[[dict], None],
                 autosave_s: float = DEFAULT_AUTOSAVE_S, ask_recovery: Callable[[Path], bool],
                 parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.sequence = sequence
        self.query_log = query_log
        self.keyposes = keyposes
        self.forensic = forensic
        self.library = library
        self.view_settings = view_settings
        self.apply_view_settings = apply_view_settings
        self.ask_recovery = ask_recovery
        self.path: Path | None = None
        self.dirty = False
        self.loading = False
        self.bone_lengths = FORENSIC_BONE_LENGTHS
        self._recovered_from: Path | None = None
        self._autosave_deferred = False
        #: The scene's characters (:class:`~sketchanim.app.controllers.cast_controller.CastController`),
        #: None for a window of one character: ``into(project)`` adds the others to a snapshot,
        #: ``view_project(project)`` / ``opened(file)`` / ``reset()`` follow open and new.
        self.cast = None
        self.autosaver = Autosaver(self.snapshot, None, interval_s=autosave_s)

    @property
    def name(self) -> str:
        """The project's name for the title ("Untitled" before the first save)."""
        return self.path.stem if self.path is not None else "Untitled"

    # -- dirty state ----------------------------------------------------------------------------

    def mark_dirty(self, *_) -> None:
        """An edit (ignored while a project is being put in place)."""
        if self.loading:
            return
        self.autosaver.mark_dirty()
        if not self.dirty:
            self.dirty = True
            self.state_changed.emit()

    def set_clean(self) -> None:
        self.dirty = False
        self.state_changed.emit()

    def _set_dirty(self) -> None:
        self.autosaver.mark_dirty()
        self.dirty = True
        self.state_changed.emit()

    def _drop_recovered(self) -> None:
        old, self._recovered_from = self._recovered_from, None
        if old is not None:
            try:
                old.unlink()
            except OSError:
                pass

    def _new_autosaver(self, path: Path | None) -> None:
        self.autosaver = Autosaver(self.snapshot, path, interval_s=self.autosaver.interval_s)

    # -- the document ---------------------------------------------------------------------------

    def snapshot(self, base_dir=None) -> Project:
        """The window's content as a :class:`~sketchanim.storage.project.Project` (see the
        module docstring); scene paths relative to ``base_dir`` (default the project's folder)."""
        if base_dir is None and self.path is not None:
            base_dir = self.path.resolve().parent
        lib = self.library()
        try:
            database = DatabaseRef.of(lib.db())
        except Exception:  # the identity is informative; a project is still worth saving without it
            database = DatabaseRef(Path(lib.path).resolve())
        settings = dict(self.view_settings())
        settings["bone_lengths"] = self.bone_lengths
        pages = self.keyposes.to_dicts()
        if any(p.get("strokes") for p in pages):
            settings["canvas"] = {"pages": pages, "current": int(self.keyposes.current)}
        project = Project(sketches=self.query_log.sketches, queries=self.query_log.queries, database=database,
                          settings=settings).with_timeline(self.sequence.timeline, self.sequence.tagged_edits())
        project = self.forensic.into(project, base_dir)
        return project if self.cast is None else self.cast.into(project)

    def set_bone_lengths(self, mode: str) -> None:
        """The person's choice of bone-lengths mode (``"own"`` or ``"common"``): an edit of the
        project (dirty, recorded in the audit log as ``settings.bone_lengths``) when it changes."""
        mode = resolve_bone_lengths(mode, None, FORENSIC_BONE_LENGTHS)
        if mode == self.bone_lengths:
            return
        self._put_bone_lengths(mode)
        self.forensic.record("settings.bone_lengths", {"bone_lengths": mode})
        self.mark_dirty()

    def _put_bone_lengths(self, mode: str) -> None:
        self.bone_lengths = mode
        self.bone_lengths_changed.emit(mode)

    def _bone_lengths_of(self, project: Project) -> None:
        """Put ``project``'s mode in place (its ``settings["bone_lengths"]``, checked on reading,
        else the report's default: :func:`sketchanim.storage.sequence.bone_lengths_of`), before
        its timeline so that it is composed once."""
        st = project.settings if isinstance(project.settings, dict) else {}
        self._put_bone_lengths(bone_lengths_of(st, default=FORENSIC_BONE_LENGTHS))

    def _show(self, project: Project, history, then: Callable[[], None] | None, name: str) -> None:
        """Put ``project`` in the window (the log, the canvas, the timeline ``history``, then
        ``then``: its forensic context) without marking it edited."""
        self.loading = True
        try:
            self._bone_lengths_of(project)
            try:
                self.query_log.load(project.sketches, project.queries)
            except ValueError as exc:
                self.query_log.clear()
                self.error.emit(f"{name}: {exc} (the queries are not shown)", "")
            pages, current = canvas_pages(project)
            try:
                self.keyposes.load_dicts(pages)
                self.keyposes.select(current)
            except ValueError as exc:  # SketchModelError: a page that cannot be drawn
                self.keyposes.clear()
                self.error.emit(f"{name}: settings.canvas: {exc} (the canvas starts empty)", "")
            self.sequence.reset(history)
            if then is not None:
                then()
        finally:
            self.loading = False
        self.replaced.emit()

    def _view(self, project: Project) -> Project:
        """What the window's models show of an opened ``project``: with several characters, the
        first one's content and the shared settings (the others go to :attr:`cast`)."""
        return project if self.cast is None else self.cast.view_project(project)

    @staticmethod
    def _history(project: Project, where: str) -> RecordingHistory:
        if project.edits:
            history = project.history(where)
            if history.current != project.timeline(where):
                log.warning("%s: the edit log does not end in the saved timeline; the timeline is used", where)
                history = RecordingHistory(project.timeline(where))
            return history
        return RecordingHistory(project.timeline(where))

    def new(self) -> None:
        """An empty, untitled project (log, canvas and sequence cleared; its autosave dropped)."""
        self.loading = True
        try:
            if self.cast is not None:
                self.cast.reset()
            self.query_log.clear()
            self.keyposes.clear()
            self._put_bone_lengths(FORENSIC_BONE_LENGTHS)
            self.sequence.reset()
            self.forensic.reset()
        finally:
            self.loading = False
        self.replaced.emit()
        if self.dirty:
            self.autosaver.discard()
        self.path = None
        self._new_autosaver(None)
        self.set_clean()

    def open(self, path, recover_autosave: bool | None = None) -> Project:
        """Open a ``.sketchanim`` project; returns what was loaded.

        When it has a newer autosave it is recovered if ``recover_autosave`` is True,
        discarded if False, and otherwise :attr:`ask_recovery` decides; a recovered project
        has unsaved changes.
        """
        path = Path(path)
        recovered = False
        if recovery_available(path):
            use = recover_autosave if recover_autosave is not None else bool(self.ask_recovery(path))
            if use:
                project, recovered = recover(path), True
            else:
                discard_autosave(path)
        if not recovered:
            project = load_project(path)
        project = self._view(project)
        st = dict(project.settings) if isinstance(project.settings, dict) else {}
        self._show(project, self._history(project, str(path)),
                   self.forensic.context_of(_without_bone_lengths(project), path.resolve().parent, path.name),
                   path.name)
        if self.cast is not None:
            self.cast.opened(str(path))
        status, warning = self.forensic.open_audit(path, st.get("audit_anchor"), recovered)
        self.apply_view_settings(st)
        self.path = path
        self._new_autosaver(path)
        if recovered:
            self._set_dirty()
        else:
            self.set_clean()
        if warning:
            log.warning("%s", warning)
        self.audit_checked.emit(warning or "")
        msg = f"Opened {path}" + (" (recovered unsaved changes)" if recovered else "") + f"; {status}"
        mismatch = project.database.mismatch(self.library().db()) if project.database is not None else None
        if mismatch:
            self.error.emit(f"{path.name}: {mismatch}", "")
        else:
            self.message.emit(msg, 5000)
        return project

    def recover_untitled(self) -> Path | None:
        """Open the newest autosave of a never-saved project (from the recovery folder) as an
        untitled project with unsaved changes; returns the autosave's path (None when none)."""
        found = untitled_recoveries()
        if not found:
            self.message.emit("No unsaved project to recover", 5000)
            return None
        project = self._view(load_project(found[0]))
        # an untitled project's autosave keeps scene paths absolute (it has no folder yet)
        self._show(project, self._history(project, str(found[0])),
                   self.forensic.context_of(_without_bone_lengths(project), None, found[0].name), found[0].name)
        if self.cast is not None:
            self.cast.opened(str(found[0]))
        self.path = None
        self._new_autosaver(None)
        self._set_dirty()
        self._recovered_from = found[0]  # removed once this content is saved or autosaved again
        self.message.emit(f"Recovered {found[0].name}", 5000)
        return found[0]

    def save(self, path=None) -> Path:
        """Save the project (to ``path``: Save As; default the current file); returns the path.

        Raises ValueError when the project is untitled and no ``path`` is given; the save's own
        errors (ProjectError, OSError) are raised with nothing changed in the window.
        """
        path = Path(path) if path is not None else self.path
        if path is None:
            raise ValueError("the project has no file yet: use Save project as")
        if path.suffix != PROJECT_SUFFIX:
            path = path.with_name(path.name + PROJECT_SUFFIX)
        path = self.forensic.save(path, self.snapshot(path.resolve().parent))
        self.autosaver.mark_saved(path)
        self._drop_recovered()
        self.path = path
        self.set_clean()
        self.message.emit(f"Saved {path}", 5000)
        return path

    def discard_changes(self) -> None:
        """The person chose not to keep the unsaved changes (Discard on quit): the autosave
        (and an untitled one this session recovered from) is removed, so the next start does
        not take the quit for a crash."""
        self.autosaver.discard()
        self._drop_recovered()
        self.dirty = False
        self.state_changed.emit()

    def autosave_tick(self, busy: bool = False) -> None:
        """The autosave timer: write the autosave when due. Not while the person waits for a
        query's answer (``busy``; the save runs on this thread): the next tick saves, and a
        save is never put off twice in a row."""
        if busy and not self._autosave_deferred:
            self._autosave_deferred = True
            return
        self._autosave_deferred = False
        try:
            if self.autosaver.maybe_save() is not None:
                self._drop_recovered()
        except Exception as exc:  # a value that cannot be written: tell once, never crash the timer
            self.error.emit(f"Autosave failed: {readable(exc)}", traceback.format_exc())
            self.autosaver.mark_saved()
        if self.autosaver.last_error is not None:
            self.message.emit(f"Autosave failed: {self.autosaver.last_error}", 10000)

    # -- how a block was found ------------------------------------------------------------------

    def sketches_of_block(self, index: int) -> tuple[int, list[dict]] | None:
        """The query that found block ``index`` and the sketches it was asked with, or None
        for a block placed by hand (or whose link names no recorded query)."""
        blocks = self.sequence.blocks
        if not 0 <= index < len(blocks):
            return None
        q = blocks[index].info.get("query")
        if isinstance(q, bool) or not isinstance(q, int):
            return None
        try:
            return q, self.query_log.sketches_of(q)
        except ValueError:
            return None
