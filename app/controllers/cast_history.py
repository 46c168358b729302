"""One undo order for the scene: the cast edits and every character's timeline edits.

Each character's timeline keeps its own undo states
(:class:`~sketchanim.storage.project.RecordingHistory`); the cast edits (add, rename, colour,
hide / show, remove, :meth:`place_relative`, :meth:`place_from_photo`) have none of their own.
:class:`CastHistory` lists both kinds in the order they were made, each as an :class:`Edit`
naming the character it touched (its :class:`~sketchanim.app.controllers.cast_project._Slot`,
which stays the same object through renames, selection and removal) and what to restore.
:class:`CastUndo` (a mixin of
:class:`~sketchanim.app.controllers.cast_controller.CastController`) undoes and redoes the
latest one: a timeline edit of another character than the selected one selects that character
first and undoes there. Every undo / redo says what it undid in :attr:`message` ("Undo rename B
-> Bob", "Undo trim B on B's timeline"); a cast one appends a ``cast.undo`` / ``cast.redo``
audit entry naming the character (``params["character"]``), a timeline one is audited as the
timeline's own undo (``timeline.undo``, naming the selected character).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from typing import Any

from sketchanim.storage.scene import SceneError, placements_of

__all__ = ["CastHistory", "CastUndo", "Edit"]


@dataclass
class Edit:
    """One undoable edit.

    Attributes
    ----------
    action : str
        ``"cast.add"``, ``"cast.rename"``, ``"cast.colour"``, ``"cast.hidden"``, ``"cast.remove"``,
        ``"scene.place_relative"``, ``"scene.place_from_photo"`` or ``"timeline"``.
    slot : _Slot
        The character it touched.
    label : str
        What it did, as the status line names it ("rename B -> Bob").
    before, after : object
        The touched value before and after (a name, a colour, a hidden flag, the character's
        placement dicts as saved); for ``cast.add`` / ``cast.remove`` ``after`` is the
        ``_Removed`` record that puts the character back; unused for ``timeline``.
    seq : int
        Its place in the order of edits (1, 2, ...).
    """

    action: str
    slot: Any
    label: str
    before: Any = None
    after: Any = None
    seq: int = 0


class CastHistory:
    """The edits made (:attr:`done`, the latest last) and undone (:attr:`undone`, the next
    redo last)."""

    def __init__(self) -> None:
        self.done: list[Edit] = []
        self.undone: list[Edit] = []
        self._seq = itertools.count(1)

    def push(self, edit: Edit) -> Edit:
        """A new edit: numbered, latest; nothing is left to redo."""
        edit.seq = next(self._seq)
        self.done.append(edit)
        self.undone.clear()
        return edit

    def clear(self) -> None:
        self.done.clear()
        self.undone.clear()

    def drop(self, edit: Edit) -> None:
        """Forget ``edit`` (it was undone some other way)."""
        for stack in (self.done, self.undone):
            if edit in stack:
                stack.remove(edit)

    def entry_of(self, record) -> Edit | None:
        """The ``cast.remove`` edit whose ``after`` is ``record``."""
        return next((e for e in self.done if e.action == "cast.remove" and e.after is record), None)

    def moved(self, slot, undone: bool) -> None:
        """A timeline edit of ``slot`` undone (or redone) on its own timeline, not through
        this history: its latest edit moves to the other stack, so the order stays true."""
        src, dst = (self.done, self.undone) if undone else (self.undone, self.done)
        e = next((e for e in reversed(src) if e.action == "timeline" and e.slot is slot), None)
        if e is not None:
            src.remove(e)
            dst.append(e)

    def forget_timeline(self, slot) -> None:
        """``slot``'s timeline forgot its states: its timeline edits can no longer be undone."""
        self.done[:] = [e for e in self.done if not (e.action == "timeline" and e.slot is slot)]
        self.undone[:] = [e for e in self.undone if not (e.action == "timeline" and e.slot is slot)]


class CastUndo:
    """Undo / redo over :class:`CastHistory` (a mixin of CastController: its ``history``,
    ``slots``, ``model``, ``w``, ``message`` and its edit methods, which record nothing while
    ``_replaying``)."""

    _replaying = False

    @property
    def can_undo(self) -> bool:
        return bool(self.history.done)

    @property
    def can_redo(self) -> bool:
        return bool(self.history.undone)

    def undo(self) -> bool:
        """Undo the latest edit, cast or timeline; False when there is none."""
        return self._step(undo=True)

    def redo(self) -> bool:
        """Redo the latest undone edit; False when there is none."""
        return self._step(undo=False)

    def _step(self, undo: bool) -> bool:
        src, dst = (self.history.done, self.history.undone) if undo else (self.history.undone, self.history.done)
        word = "Undo" if undo else "Redo"
        while src:
            e = src[-1]
            i = self._index(e.slot)
            if i is None and e.action not in ("cast.add", "cast.remove"):
                src.pop()  # its character is gone some other way: nothing to restore
                continue
            self._replaying = True
            try:
                if e.action == "timeline":
                    done, label = self._timeline_step(i, undo)
                else:
                    done, label = self._cast_step(e, i, undo), e.label
            finally:
                self._replaying = False
            if done is None:  # that timeline has nothing left to undo there
                src.pop()
                continue
            if not done:
                return False  # refused; the reason is in the message
            dst.append(src.pop())
            if e.action != "timeline":
                self._audit(f"cast.{word.lower()}", self._name_of(e), {"edit": e.action, "label": e.label})
                self.w.project_ctl.mark_dirty()
                self.recompose()
            self.message.emit(f"{word} {label}", 6000)
            return True
        self.message.emit(f"nothing to {word.lower()}", 4000)
        return False

    def _timeline_step(self, i: int, undo: bool):
        self.select(i)
        seq = self.w.sequence
        label = seq.undo_label if undo else seq.redo_label
        if not (seq.can_undo if undo else seq.can_redo):
            return None, None
        (seq.undo if undo else seq.redo)()
        return True, f"{label} on {self.model.names[self.model.selected]}'s timeline"

    def _cast_step(self, e: Edit, i: int | None, undo: bool) -> bool:
        value = e.before if undo else e.after
        a = e.action
        if a == "cast.rename":
            return self.rename(i, value)
        if a == "cast.colour":
            return self.set_colour(i, value)
        if a == "cast.hidden":
            self.set_hidden(i, value)
            return True
        if a in ("scene.place_relative", "scene.place_from_photo"):
            return self._set_placements(i, value)
        # add and remove: taking the character out keeps everything it held in a _Removed record
        take_out = (a == "cast.add") == undo
        if take_out:
            if i is None or not self.remove(i):
                return False
            e.after = self._removed.pop() if a == "cast.add" else self._removed[-1]
            return True
        rec = e.after
        if rec in self._removed:
            self._removed.remove(rec)
        self._removed.append(rec)
        if self.undo_remove():
            return True
        self._removed.remove(rec)
        if a == "cast.remove":
            self._removed.append(rec)
        return False

    def _set_placements(self, i: int, dicts: list[dict]) -> bool:
        """Character ``i``'s placements as saved (absolute and relative dicts) put in place."""
        slot = self.slots[i]
        absolute = [dict(p) for p in dicts if "relative_to" not in p]
        slot.relative = {int(p["block"]): dict(p["relative_to"]) for p in dicts if "relative_to" in p}
        if i == self.model.selected:
            try:
                placed = tuple(placements_of({"scene": {"placements": absolute}}))
            except SceneError as exc:
                self.message.emit(str(exc), 10000)
                return False
            f = self.w.forensic_ctl
            f.scene_context = replace(f.scene_context, placements=placed)
            f.changed.emit(False)
            self._resolve_selected()
        elif slot.project is not None:
            settings = dict(slot.project.settings)
            scene = dict(settings.get("scene") or {})
            scene["placements"] = absolute
            settings["scene"] = scene
            slot.project = replace(slot.project, settings=settings)
            self._store_placements(i)
        return True

    def _index(self, slot) -> int | None:
        return next((k for k, s in enumerate(self.slots) if s is slot), None)

    def _name_of(self, e: Edit) -> str:
        i = self._index(e.slot)
        if i is not None:
            return self.model.names[i]
        rec = e.after
        return rec.state.name if rec is not None and hasattr(rec, "state") else "?"

    def _audit(self, action: str, name: str, params: dict) -> None:
        """An audit entry naming character ``name`` (the audit log names the selected one)."""
        f = self.w.forensic_ctl
        was = f.character
        f.character = lambda: name
        try:
            f.record(action, params)
        finally:
            f.character = was

    def _record_edit(self, action: str, slot, label: str, before=None, after=None) -> None:
        if not self._replaying:
            self.history.push(Edit(action, slot, label, before, after))

    def _timeline_recorded(self) -> None:
        """The selected character's timeline recorded an edit: a new one joins the order; an
        undo / redo made on that timeline directly moves its edit across."""
        if self._replaying:
            return
        h = self.w.sequence.history
        op = h.edits[-1].get("op") if h.edits else None
        slot = self.slots[self.model.selected]
        if op in ("undo", "redo"):
            self.history.moved(slot, undone=op == "undo")
        elif op == "clear":
            self.history.forget_timeline(slot)
        else:
            self.history.push(Edit("timeline", slot, h.undo_label or "timeline edit"))
