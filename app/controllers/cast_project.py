"""Saving and opening the characters of the window's scene (a part of the cast controller).

:class:`CastProject` is the part of
:class:`~sketchanim.app.controllers.cast_controller.CastController` that the
:class:`~sketchanim.app.controllers.project_controller.ProjectController` calls: ``into`` adds
every character to the window's snapshot (the characters form of FORMATS.md through
:func:`sketchanim.storage.cast_files.with_characters`; one character named ``"A"`` in the first
colour, not hidden, is the single form, exactly as a project without characters), and
``view_project`` / ``opened`` / ``reset`` follow opening a project and starting a new one. In
the characters form every edit record of a character names it (``"character"``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from sketchanim.app.models.cast_model import PALETTE, CharacterState
from sketchanim.core.cast import CastError, MeasurementSpec
from sketchanim.storage.project import Project, RecordingHistory

__all__ = ["CastProject", "split_placements"]


def split_placements(settings) -> tuple[list[dict], dict[int, dict]]:
    """A character's ``settings.scene.placements`` as (absolute placement dicts, ``{block:
    relative_to}``)."""
    sd = dict(settings or {}).get("scene") or {}
    absolute, relative = [], {}
    for p in (sd.get("placements") or []) if isinstance(sd, dict) else []:
        if isinstance(p, dict) and isinstance(p.get("relative_to"), dict):
            relative[int(p["block"])] = dict(p["relative_to"])
        else:
            absolute.append(p)
    return absolute, relative


@dataclass
class _Slot:
    """One character's state while another one is selected (``project``/``history`` None
    while it is the selected one: the window's models hold it)."""

    project: Project | None = None
    history: RecordingHistory | None = None
    relative: dict[int, dict] = field(default_factory=dict)
    composed: object = None
    inputs: object = None  # what ``composed`` was composed from (recomposed when it differs)
    error: str | None = None
    joints: dict | None = None  # its sketched joints (canonical name -> canvas px), for the Sketch view


class CastProject:
    """Save / open of the cast (a mixin of CastController: its ``model``, ``slots``, ``w``,
    ``specs`` and ``message``)."""

    # -- save and open ----------------------------------------------------------------------------

    def into(self, project: Project) -> Project:
        """``project`` (the window's snapshot: the selected character's content with the
        shared settings) with every character, through
        :func:`~sketchanim.storage.cast_files.with_characters`; one default character ``"A"``
        gives ``project`` itself (the single form)."""
        chars = self.model.characters
        if len(chars) == 1 and chars[0] == CharacterState("A", PALETTE[0]) and not self.slots[0].relative:
            return project
        from sketchanim.storage import cast_files as scast

        sel = self.model.selected
        shared, own = scast.split_settings(project.settings)
        own.pop("scene", None)
        placements = self.placements_dicts(sel)
        if placements:
            own["scene"] = {"placements": placements}
        shared.pop("interactions", None)
        if self.specs is not None:
            shared["interactions"] = [sp.to_dict() for sp in self.specs]
        people = []
        for i, c in enumerate(chars):
            if i == sel:
                p = replace(project, settings=own, database=None, extra={})
            else:
                self._store_placements(i)  # its relative placements as they stand (renames followed)
                slot = self.slots[i]
                p = slot.project
                if slot.history is not None:
                    p = p.with_timeline(slot.history.current, slot.history.edits)
            p = replace(p, edits=_tagged(p.edits, c.name), database=None)
            people.append(scast.Character(c.name, c.colour, p, c.hidden, dict(c.extra)))
        return scast.with_characters(replace(project, settings=shared), people)

    def view_project(self, project: Project) -> Project:
        """What the window shows of an opened ``project``: the first character's content with
        the shared settings (placements: its absolute ones; the relative ones are kept here).
        The other characters are put in their slots; the list shows every character."""
        from sketchanim.storage import cast_files as scast

        people = scast.characters_of(project)
        self._switching = True
        try:
            self.model.reset([CharacterState(c.name, c.colour, c.hidden, c.sequence_extra) for c in people])
        finally:
            self._switching = False
        self.slots = [_Slot(project=c.project) for c in people]
        self._removed = []
        for s in self.slots:
            s.relative = split_placements(s.project.settings)[1]
        st = dict(project.settings) if isinstance(project.settings, dict) else {}
        specs = st.get("interactions")
        try:
            self.specs = None if not specs else tuple(MeasurementSpec(**sp) for sp in specs)
        except (TypeError, CastError) as exc:
            self.message.emit(f"settings.interactions: {exc} (the default measurements are used)", 10000)
            self.specs = None
        self._specs_to_panel()
        self._tag()
        if not scast.is_several(project):
            return project
        first = people[0].project
        own = dict(first.settings)
        absolute = split_placements(own)[0]
        own.pop("scene", None)
        if absolute:
            own["scene"] = {"placements": absolute}
        shared = {k: v for k, v in st.items() if k != "interactions"}
        view = replace(first, settings=scast.merge_settings(shared, own), database=project.database, extra={})
        return replace(view, characters=()) if hasattr(view, "characters") else view

    def history_of_opened(self, i: int, file: str) -> None:
        """Replay character ``i``'s edit log (after opening)."""
        s = self.slots[i]
        if s.project is not None and s.history is None:
            try:
                s.history = s.project.history(file) if s.project.edits else RecordingHistory(s.project.timeline(file))
            except ValueError as exc:
                self.message.emit(f"{self.model.names[i]}: {exc}", 10000)
                s.history = RecordingHistory(s.project.timeline(file))

    def opened(self, file: str) -> None:
        """After a project was put in place: the others' histories, compositions and the views."""
        for i in range(1, len(self.slots)):
            self.history_of_opened(i, file)
        self.slots[0].project = self.slots[0].history = None
        self.recompose()

    def reset(self) -> None:
        """A new project: one character "A"."""
        self._switching = True
        try:
            self.model.reset()
        finally:
            self._switching = False
        self.slots = [_Slot()]
        self._removed = []
        self.specs = None
        self._specs_to_panel()
        self._tag()
        self._publish()


def _tagged(edits, name: str) -> tuple[dict, ...]:
    return tuple({**e, "character": name} for e in edits)
