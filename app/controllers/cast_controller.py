"""Several characters in the window: the others' states, swapping on select, the composed cast.

The window's single-character models (the canvas's key-pose pages, the query log, the results,
the timeline with its undo history, the calibration and the placements) always hold the
*selected* character. :class:`CastController` keeps every other character's state as a
:class:`~sketchanim.app.controllers.cast_project._Slot`: its
:class:`~sketchanim.storage.project.Project` (sketches, queries, blocks, edit log and its own
settings: ``calibration``, ``measurements``, ``scene.placements``, ``canvas``), its live
:class:`~sketchanim.storage.project.RecordingHistory` (so undo goes on where it stopped) and its
composition. :meth:`CastController.select` snapshots the selected character and puts the
chosen one's state into those models without marking the project edited.

A placement may be stated relative to another character (:meth:`CastController.place_relative`,
FORMATS.md ``relative_to``): it is kept in that form (and saved so) and resolved, each time the
scene is composed, against the other character's root at the placed block's start
(:class:`~sketchanim.app.controllers.cast_scene.CastScene`: the relative placements, the
composition and what the views are given).

:meth:`CastController.scene_cast` is every shown character with blocks, composed (the selected
one as the animation panel composed it; the others with the same clip motions, their own
calibration and placements), on one clock; :attr:`CastController.cast_changed` fires after it
changes. Saving and opening every character: :class:`~sketchanim.app.controllers.cast_project.CastProject`
(a scene with one character named ``"A"`` in the first colour is saved in the single form,
exactly as a project without characters).

Every cast edit (add, rename, colour, hide / show, remove, the two placements) and every
timeline edit of any character joins one undo order, :attr:`CastController.history`
(:mod:`~sketchanim.app.controllers.cast_history`): :meth:`CastController.undo` /
:meth:`CastController.redo` take the latest, whichever it is (Edit > Undo / Redo).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

from psygnal import Signal

from sketchanim.app.controllers.cast_history import CastHistory, CastUndo
from sketchanim.app.controllers.cast_project import CastProject, _Slot, split_placements
from sketchanim.app.controllers.cast_scene import CastScene
from sketchanim.app.controllers.project_controller import canvas_pages
from sketchanim.app.models.cast_model import CastModel, CastModelError, CharacterState
from sketchanim.core.cast import (
    DEFAULT_CONTACT_M,
    CastError,
    ComposedCast,
    MeasurementSpec,
    measure,
)
from sketchanim.storage.project import Project, RecordingHistory
from sketchanim.storage.scene import SceneError, calibration_of, placements_of

log = logging.getLogger("sketchanim.app")


@dataclass
class _Removed:
    """A removed character, as :meth:`CastController.undo_remove` puts it back."""

    index: int
    state: CharacterState
    slot: _Slot                      # its project and history (it is never the selected one)
    dropped: tuple                   # the MeasurementSpecs that named it
    converted: list = field(default_factory=list)  # (slot, block, relative_to, absolute dict or None)
    solo: bool = False

__all__ = ["CastController"]


class CastController(CastUndo, CastScene, CastProject):
    """The characters of the window's scene (see the module docstring).

    Parameters
    ----------
    window : MainWindow
        Its ``sequence``, ``keyposes``, ``query_log``, ``results_model``, ``forensic_ctl``,
        ``project_ctl`` and ``animation``.

    Signals (psygnal)
    -----------------
    cast_changed()
        After any character's composition or the list changed (:meth:`scene_cast`).
    message(str, int)
        A status line (a refused change says why) and how long to show it (ms).
    """

    cast_changed = Signal()
    message = Signal(str, int)

    def __init__(self, window, model: CastModel | None = None) -> None:
        self.w = window
        self.model = model if model is not None else CastModel()
        self.slots: list[_Slot] = [_Slot()]
        self._removed: list[_Removed] = []  # what undo_remove puts back, the last removal last
        self.history = CastHistory()  # the cast edits and every timeline edit, in order (cast_history)
        self.specs: tuple[MeasurementSpec, ...] | None = None  # None: one default spec per pair
        self._cast: ComposedCast | None = None
        self._stale = True
        self._composing = False
        self._pushed: dict[str, tuple] = {}  # what each view was last given (_push)
        self._measured = None  # (cast, specs, interactions) last measured
        self.model.changed.connect(self._list_changed)

    def connect_window(self) -> None:
        """Wire the window: the project saves and opens every character, the edit and audit
        logs name the selected one, the animation's compositions and a click on another
        character's track reach this controller, its messages the status bar."""
        w = self.w
        w.project_ctl.cast = self
        w.forensic_ctl.character = self.character
        w.forensic_ctl.cast = lambda: self.full_cast() if self.model.several else None
        w.animation.composed_changed.connect(self.recompose)
        self.message.connect(lambda msg, ms=5000: w.statusBar().showMessage(msg, ms))
        w.timeline_view.track_clicked.connect(self.select)
        w.sequence.recorded.connect(self._timeline_recorded)
        w.interaction_panel.specs_changed.connect(self._panel_specs)
        w.interaction_panel.time_clicked.connect(self._seek_scene_time)
        w.animation.frame_changed.connect(self._playhead)
        # what the views show before they are given anything: one character, no others
        self._pushed = {"tracks": ([], 0), "contacts": ([],), "others": ([],), "selected": (None, None),
                        "cast": (None,)}

    def _panel_specs(self) -> None:
        if self._quiet_specs:
            return
        self.specs = tuple(self.w.interaction_panel.specs()) or None
        self.w.project_ctl.mark_dirty()
        self._publish()

    def _playhead(self, frame: int) -> None:
        c = self.w.animation.composed
        if c is not None:
            self.w.interaction_panel.set_time(float(c.timeline.start) + frame / c.fps)

    def _seek_scene_time(self, t: float) -> None:
        c = self.w.animation.composed
        if c is not None:
            self.w.animation.seek(int(round((t - float(c.timeline.start)) * c.fps)))

    # -- what the views read ----------------------------------------------------------------------

    @property
    def several(self) -> bool:
        return self.model.several

    def character(self) -> str | None:
        """The selected character's name while the scene has several (what the edit log and
        the audit log record), else None."""
        return self.model.current.name if self.model.several else None

    def scene_cast(self) -> ComposedCast | None:
        """Every shown character with a composition, on one clock (None when none has)."""
        if self._stale:
            self._cast = self._build_cast()
            self._stale = False
        return self._cast

    def composed_of(self, i: int):
        """Character ``i``'s composition (None: no blocks, or it cannot be composed)."""
        return self.w.animation.composed if i == self.model.selected else self.slots[i].composed

    def timeline_of(self, i: int):
        if i == self.model.selected:
            return self.w.sequence.timeline
        s = self.slots[i]
        return s.history.current if s.history is not None else s.project.timeline()

    def measurement_specs(self) -> tuple[MeasurementSpec, ...]:
        """The stated measurements, else one default per pair of characters (listed order,
        nearest joints, :data:`~sketchanim.core.cast.DEFAULT_CONTACT_M`)."""
        if self.specs is not None:
            return self.specs
        names = self.model.names
        return tuple(MeasurementSpec(a, "any", b, "any", DEFAULT_CONTACT_M)
                     for k, a in enumerate(names) for b in names[k + 1:])

    def interactions(self) -> tuple:
        """:func:`~sketchanim.core.cast.measure` of every measurement whose two characters are
        in :meth:`scene_cast` (measured again only when the cast or the measurements change)."""
        cast = self.scene_cast()
        if cast is None:
            return ()
        specs = self.measurement_specs()
        if self._measured is not None and self._measured[0] is cast and self._measured[1] == specs:
            return self._measured[2]
        out = tuple(measure(cast, spec) for spec in specs if spec.a in cast.names and spec.b in cast.names)
        self._measured = (cast, specs, out)
        return out

    def set_specs(self, specs) -> None:
        """The measurements to follow (None or empty: the defaults); the project is edited."""
        self.specs = tuple(specs) or None if specs is not None else None
        self._specs_to_panel()
        self.w.project_ctl.mark_dirty()
        self._publish()

    def _specs_to_panel(self) -> None:
        self._quiet_specs = True
        try:
            self.w.interaction_panel.set_specs(self.specs or ())
        finally:
            self._quiet_specs = False

    # -- the list ---------------------------------------------------------------------------------

    def add(self, name: str | None = None, colour: str | None = None) -> int | None:
        """A new, empty character at the end of the list (not selected); its index, or None
        when refused (the reason in :attr:`message`)."""
        try:
            i = self._add_slot(name, colour)
        except CastModelError as exc:
            self.message.emit(str(exc), 8000)
            return None
        self._edited("cast.add", {"name": self.model.names[i], "colour": self.model.characters[i].colour})
        self._record_edit("cast.add", self.slots[i], f"add {self.model.names[i]}")
        return i

    def _add_slot(self, name, colour) -> int:
        self.slots.append(_Slot(project=Project(), history=RecordingHistory()))
        try:
            return self.model.add(name, colour)
        except CastModelError:
            self.slots.pop()
            raise

    def rename(self, i: int, name: str) -> bool:
        old = self.model.names[i] if 0 <= i < len(self.model) else None
        try:
            self.model.rename(i, name)
        except CastModelError as exc:
            self.message.emit(str(exc), 8000)
            return False
        new = self.model.names[i]
        if new != old:
            # every reference follows: the relative placements of every character (the live
            # ``relative`` and the stored settings they are saved from) and the measurements
            for j, slot in enumerate(self.slots + [r.slot for r in self._removed]):
                for rel in slot.relative.values():
                    if rel.get("character") == old:
                        rel["character"] = new
                self._store_placements(j if j < len(self.slots) else slot)
            for record in self._removed:  # an undone removal puts back placements naming ``new``
                record.converted = [(s_, b, {**r, "character": new} if r.get("character") == old else r, a)
                                    for s_, b, r, a in record.converted]
            if self.specs is not None:
                self.specs = tuple(replace(sp, a=new if sp.a == old else sp.a, b=new if sp.b == old else sp.b)
                                   for sp in self.specs)
                self._specs_to_panel()
            self._tag()
            self._edited("cast.rename", {"from": old, "to": new})
            self._record_edit("cast.rename", self.slots[i], f"rename {old} -> {new}", old, new)
        return True

    def set_colour(self, i: int, colour: str) -> bool:
        old = self.model.characters[i].colour if 0 <= i < len(self.model) else None
        try:
            self.model.set_colour(i, colour)
        except CastModelError as exc:
            self.message.emit(str(exc), 8000)
            return False
        new = self.model.characters[i].colour
        self._edited("cast.colour", {"name": self.model.names[i], "colour": new})
        if new != old:
            self._record_edit("cast.colour", self.slots[i], f"colour of {self.model.names[i]} {old} -> {new}", old, new)
        return True

    def set_hidden(self, i: int, hidden: bool) -> None:
        """Hide character ``i`` from the views (it is still saved and exported); an edit."""
        if bool(hidden) != self.model.characters[i].hidden:
            self.model.set_hidden(i, hidden)
            self._edited("cast.hide" if hidden else "cast.show", {"name": self.model.names[i]})
            self._record_edit("cast.hidden", self.slots[i], f"{'hide' if hidden else 'show'} {self.model.names[i]}",
                              not hidden, bool(hidden))

    def set_solo(self, i: int | None) -> None:
        self.model.set_solo(i)

    def remove(self, i: int) -> bool:
        """Remove character ``i`` and everything it holds (refused for the last one).

        Nothing else moves and the project stays saveable: the measurements naming it are
        dropped, and every placement relative to it becomes an absolute placement where it was
        composed (:func:`~sketchanim.core.cast.relative_pose` against its root at the block's
        start). :meth:`undo_remove` puts all of it back."""
        if len(self.model) <= 1:
            self.message.emit("a scene keeps at least one character", 8000)
            return False
        if not 0 <= i < len(self.model):
            return False
        name = self.model.names[i]
        if i == self.model.selected:
            self.select(i - 1 if i > 0 else 1)
        sel = self.model.selected
        composed = self.composed_of(i)
        members = {name: self._member(i, composed)} if composed is not None else {}
        converted, kept, lost = [], [], []
        for j, slot in enumerate(self.slots):
            blocks = sorted(b for b, r in slot.relative.items() if j != i and r.get("character") == name)
            for b in blocks:
                rel = slot.relative.pop(b)
                absolute = None
                if j == sel:  # its resolved placement is already the forensic context's
                    absolute = next(({"block": p.block, "position": list(p.position), "facing_deg": p.facing_deg}
                                     for p in self.w.forensic_ctl.scene_context.placements if p.block == b), None)
                else:
                    try:
                        absolute = self._resolve(j, self.timeline_of(j), members, {b: rel})[0]
                    except CastError:
                        absolute = None
                    if absolute is not None:
                        settings = dict(slot.project.settings)
                        scene = dict(settings.get("scene") or {})
                        scene["placements"] = [p for p in scene.get("placements") or []
                                               if int(p.get("block", -1)) != b] + [absolute]
                        settings["scene"] = scene
                        slot.project = replace(slot.project, settings=settings)
                converted.append((slot, b, rel, absolute))
                (kept if absolute is not None else lost).append(f"{self.model.names[j]} block {b + 1}")
            self._store_placements(j)
        dropped = ()
        if self.specs is not None:
            dropped = tuple(sp for sp in self.specs if name in (sp.a, sp.b))
            if dropped:
                self.specs = tuple(sp for sp in self.specs if name not in (sp.a, sp.b)) or None
                self._specs_to_panel()
        self._removed.append(_Removed(i, self.model.characters[i], self.slots[i], dropped, converted,
                                      self.model.solo == i))
        self._record_edit("cast.remove", self.slots[i], f"remove {name}", after=self._removed[-1])
        self._switching = True
        try:
            del self.slots[i]
            self.model.remove(i)
        finally:
            self._switching = False
        self._tag()
        self._edited("cast.remove", {"name": name})
        said = [f"Removed {name}"]
        if dropped:
            said.append(f"{len(dropped)} measurement{'s' if len(dropped) > 1 else ''} naming it dropped "
                        f"({'; '.join(sp.title for sp in dropped)})")
        if kept:
            said.append(f"{', '.join(kept)} kept where {'they' if len(kept) > 1 else 'it'} stood")
        if lost:
            said.append(f"{', '.join(lost)} no longer placed (nothing of {name} was composed)")
        self.message.emit("; ".join(said) + " (Undo remove puts it back)", 10000)
        return True

    @property
    def can_undo_remove(self) -> bool:
        """Whether a removed character can be put back (:meth:`undo_remove`)."""
        return bool(self._removed)

    def undo_remove(self) -> bool:
        """Put the last removed character back where it was in the list, with everything it
        held (sketches, queries, timeline and undo history, settings), the measurements that
        named it and the placements relative to it. False (and a message) when there is none,
        or when another character has taken its name meanwhile."""
        if not self._removed:
            self.message.emit("no removed character to put back", 5000)
            return False
        rec = self._removed[-1]
        entry = None if self._replaying else self.history.entry_of(rec)
        if entry is not None and self.history.done[-1] is entry:
            return self.undo()  # the latest edit: undone through the history, which can redo it
        if rec.state.name in self.model.names:
            self.message.emit(f"another character is named {rec.state.name!r}: rename it to put "
                              f"{rec.state.name} back", 8000)
            return False
        self._removed.pop()
        self._switching = True
        try:
            i = self.model.insert(rec.index, rec.state)
            self.slots.insert(i, rec.slot)
            if rec.solo:
                self.model.set_solo(i)
        finally:
            self._switching = False
        sel = self.model.selected
        for slot, b, rel, _absolute in rec.converted:
            j = next((k for k, s in enumerate(self.slots) if s is slot), None)
            if j is None:
                continue
            slot.relative[b] = dict(rel)
            if j != sel and slot.project is not None:
                self._store_placements(j)
        if rec.dropped:
            self.specs = tuple(self.specs or ()) + tuple(rec.dropped)
            self._specs_to_panel()
        self._tag()
        if entry is not None:  # put back out of order: that removal is no longer the history's
            self.history.drop(entry)
        self._edited("cast.undo_remove", {"name": rec.state.name})
        self.message.emit(f"{rec.state.name} is back", 5000)
        return True

    def select(self, i: int) -> None:
        """Make character ``i`` the one the canvas and the timeline edit."""
        cur = self.model.selected
        if i == cur or not 0 <= i < len(self.model):
            return
        slot = self.slots[cur]
        slot.project, slot.history = self.capture()
        slot.composed, slot.inputs = self.w.animation.composed, None
        slot.joints = dict(self.w.keyposes.current_model.pose or {})
        self.model.select(i)
        self._put(self.slots[i])
        self.slots[i].project = self.slots[i].history = None
        self._tag()
        self.message.emit(f"Editing {self.model.current.name}", 4000)
        self.recompose()

    # -- the selected character's state -----------------------------------------------------------

    def capture(self) -> tuple[Project, RecordingHistory]:
        """The selected character as a Project (its sketches, queries, timeline, edit log and
        own settings: calibration, placements with the relative ones in that form, canvas)
        and its live history."""
        w = self.w
        settings: dict = {}
        cal = w.forensic_ctl.calibration
        if cal is not None:
            settings["calibration"] = cal.to_dict()
        placements = self.placements_dicts(self.model.selected)
        if placements:
            settings["scene"] = {"placements": placements}
        if w.forensic_ctl.measurements:
            settings["measurements"] = [dict(m) for m in w.forensic_ctl.measurements]
        pages = w.keyposes.to_dicts()
        if any(p.get("strokes") for p in pages):
            settings["canvas"] = {"pages": pages, "current": int(w.keyposes.current)}
        history = w.sequence.history
        project = Project(sketches=w.query_log.sketches, queries=w.query_log.queries,
                          settings=settings).with_timeline(w.sequence.timeline, w.sequence.tagged_edits())
        return project, history

    def placements_dicts(self, i: int) -> list[dict]:
        """Character ``i``'s placements as saved: absolute ones, and relative ones in their form
        (``slot.relative``, which holds the truth: a block placed relative has no absolute one)."""
        slot = self.slots[i]
        if i == self.model.selected:
            absolute = [{"block": p.block, "position": list(p.position), "facing_deg": p.facing_deg}
                        for p in self.w.forensic_ctl.scene_context.placements if p.block not in slot.relative]
        else:
            absolute = self._absolute_of(slot)
        out = [dict(p) for p in absolute] + [{"block": b, "relative_to": dict(r)} for b, r in slot.relative.items()]
        return sorted(out, key=lambda p: p["block"])

    @staticmethod
    def _absolute_of(slot: _Slot) -> list[dict]:
        """A stored character's absolute placements (of the blocks not placed relative)."""
        absolute, _ = split_placements(slot.project.settings if slot.project is not None else {})
        return [p for p in absolute if not (isinstance(p, dict) and p.get("block") in slot.relative)]

    def _store_placements(self, i: int | _Slot) -> None:
        """Write the placements of character ``i`` (or of a removed character's slot) into its
        stored settings, what saving and selecting it read (nothing while it is the selected
        one: the window's models hold its state)."""
        slot = self.slots[i] if isinstance(i, int) else i
        if slot.project is None or (isinstance(i, int) and i == self.model.selected):
            return
        settings = dict(slot.project.settings)
        scene = dict(settings.get("scene") or {})
        placements = sorted([dict(p) for p in self._absolute_of(slot)]
                            + [{"block": b, "relative_to": dict(r)} for b, r in slot.relative.items()],
                            key=lambda p: p["block"])
        if placements:
            scene["placements"] = placements
        else:
            scene.pop("placements", None)
        if scene:
            settings["scene"] = scene
        else:
            settings.pop("scene", None)
        if settings != slot.project.settings:
            slot.project = replace(slot.project, settings=settings)

    def _put(self, slot: _Slot) -> None:
        """Put ``slot``'s state into the window's models (not an edit)."""
        w, project = self.w, slot.project
        pc = w.project_ctl
        pc.loading, self._composing = True, True
        try:
            try:
                w.query_log.load(project.sketches, project.queries)
            except ValueError as exc:
                w.query_log.clear()
                self.message.emit(f"{self.model.current.name}: {exc} (the queries are not shown)", 10000)
            pages, current = canvas_pages(project)
            try:
                w.keyposes.load_dicts(pages)
                w.keyposes.select(current)
            except ValueError as exc:
                w.keyposes.clear()
                self.message.emit(f"{self.model.current.name}: settings.canvas: {exc}", 10000)
            w.results_model.clear(f"{self.model.current.name}: draw a sketch to search the library for it.")
            absolute, relative = split_placements(project.settings)
            slot.relative = relative
            try:
                cal = calibration_of(project)
                placements = placements_of({"scene": {"placements": absolute}})
            except SceneError as exc:
                self.message.emit(f"{self.model.current.name}: {exc}", 10000)
                cal, placements = None, ()
            f = w.forensic_ctl
            f.calibration = cal
            f.measurements = list(project.settings.get("measurements") or [])
            f.scene_context = replace(f.scene_context, placements=tuple(placements))
            w.sequence.reset(slot.history if slot.history is not None else RecordingHistory(project.timeline()))
            f.changed.emit(False)
        finally:
            pc.loading, self._composing = False, False
        w.pages.forget()

    def _tag(self) -> None:
        """The edit log names the selected character while the scene has several."""
        self.w.sequence.character = self.character()

    # -- the list changed ------------------------------------------------------------------------

    _switching = False
    _quiet_specs = False

    def _list_changed(self) -> None:
        if not self._switching:
            self._publish()

    def _edited(self, action: str, params: dict) -> None:
        if not self._replaying:  # an undo / redo is audited as one (CastUndo)
            self.w.forensic_ctl.record(action, params)
        self.w.project_ctl.mark_dirty()
        self.recompose()

    # -- placements (CastScene's), undoable ------------------------------------------------------

    def place_relative(self, block: int, other: str, distance_m: float, bearing_deg: float = 0.0,
                       facing: str = "toward") -> bool:
        """:meth:`CastScene.place_relative`, recorded in :attr:`history` (undo puts the
        selected character's placements back as they were)."""
        sel = self.model.selected
        slot, before = self.slots[sel], self.placements_dicts(sel)
        if not super().place_relative(block, other, distance_m, bearing_deg, facing):
            return False
        self._record_edit("scene.place_relative", slot, f"place {self.model.names[sel]}'s block {int(block) + 1} "
                          f"relative to {other}", before, self.placements_dicts(sel))
        return True

    def place_from_photo(self, i: int) -> bool:
        """:meth:`CastScene.place_from_photo`, recorded in :attr:`history` (undo puts character
        ``i``'s placements back as they were)."""
        ok_index = isinstance(i, int) and 0 <= i < len(self.model)
        before = self.placements_dicts(i) if ok_index else None
        if not super().place_from_photo(i):
            return False
        self._record_edit("scene.place_from_photo", self.slots[i], f"place {self.model.names[i]} where the photo "
                          "shows it", before, self.placements_dicts(i))
        return True

    # -- a new or opened project: a new history ---------------------------------------------------

    def view_project(self, project: Project) -> Project:
        self.history.clear()
        return super().view_project(project)

    def reset(self) -> None:
        self.history.clear()
        super().reset()
