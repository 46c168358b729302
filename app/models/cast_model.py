"""The characters of the window's scene: names, colours, hidden / solo and the selected one (no Qt).

A scene holds one or more characters; the window shows one of them, the *selected* one, on its
canvas and timeline (:class:`~sketchanim.app.controllers.cast_controller.CastController` swaps
the window's models when the selection changes). Every character has a unique, non-empty name
(at most 64 characters, no control characters: what FORMATS.md allows), an ``"#rrggbb"``
colour and a *hidden* flag; at most one character is *solo*: while one is, only it is shown.

Events (psygnal)
----------------
``changed()``
    a character was added, removed, renamed, recoloured, hidden or shown, or solo changed.
``selection_changed(int)``
    another character became the selected one (its index).
"""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass, field, replace
from typing import Mapping

from psygnal import Signal

from sketchanim.storage.projectchecks import MAX_NAME_BYTES, ProjectError, validate_name

__all__ = ["CastModel", "CastModelError", "CharacterState", "MAX_NAME", "PALETTE", "check_name"]

#: The longest character name, bytes of UTF-8 (what a project file accepts: Blender cuts names there).
MAX_NAME = MAX_NAME_BYTES
#: Colours given to new characters in turn (storage.cast.DEFAULT_COLOURS' order).
PALETTE = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf")
_COLOUR = re.compile(r"^#[0-9a-fA-F]{6}$")


class CastModelError(ValueError):
    """A refused change (a name taken or empty, a bad colour, the last character removed)."""


@dataclass(frozen=True)
class CharacterState:
    """What the character list shows of one character."""

    name: str
    colour: str
    hidden: bool = False
    #: fields of the character's ``sequence.characters[i]`` entry this version does not know,
    #: written back on saving (not part of what the list shows, so not compared)
    extra: Mapping = field(default_factory=dict, compare=False)


def check_name(name) -> str:
    """``name`` stripped, or :class:`CastModelError` saying why it cannot name a character (the
    rules of a project file: :func:`sketchanim.storage.projectchecks.validate_name`)."""
    if not isinstance(name, str):
        raise CastModelError(f"a character's name must be text, got {type(name).__name__}")
    name = name.strip()
    if not name:
        raise CastModelError("a character needs a name")
    try:
        return validate_name(name, "name", "<character>")
    except ProjectError as exc:
        raise CastModelError(f"a character's name {exc.reason}") from None


def name_key(name: str) -> str:
    """What makes two names one: equal after Unicode normalisation (NFC) and case folding."""
    return unicodedata.normalize("NFC", name).casefold()


def _check_colour(colour) -> str:
    if not isinstance(colour, str) or not _COLOUR.match(colour):
        raise CastModelError(f"a colour is written #rrggbb, got {colour!r}")
    return colour.lower()


class CastModel:
    """The characters of one scene, the selected one and the solo one.

    Parameters
    ----------
    characters : sequence of CharacterState, optional
        Default: one character ``"A"`` in ``PALETTE[0]``.
    """

    changed = Signal()
    selection_changed = Signal(int)

    def __init__(self, characters=None) -> None:
        self._chars: list[CharacterState] = []
        self._selected = 0
        self._solo: int | None = None
        self.reset(characters)

    # -- state ------------------------------------------------------------------------------------

    @property
    def characters(self) -> tuple[CharacterState, ...]:
        return tuple(self._chars)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self._chars)

    @property
    def selected(self) -> int:
        return self._selected

    @property
    def current(self) -> CharacterState:
        return self._chars[self._selected]

    @property
    def solo(self) -> int | None:
        return self._solo

    @property
    def several(self) -> bool:
        """More than one character."""
        return len(self._chars) > 1

    def __len__(self) -> int:
        return len(self._chars)

    def index(self, name: str) -> int:
        """Index of the character named ``name`` (CastModelError when none is)."""
        for i, c in enumerate(self._chars):
            if c.name == name:
                return i
        raise CastModelError(f"no character named {name!r} (the scene has {', '.join(self.names)})")

    def visible(self, i: int) -> bool:
        """Whether character ``i`` is shown: the solo one alone while one is solo, else every
        character that is not hidden."""
        self._check(i)
        if self._solo is not None:
            return i == self._solo
        return not self._chars[i].hidden

    def next_name(self) -> str:
        """The first free name of ``A``, ``B``, ... ``Z``, ``A2``, ``B2``, ..."""
        taken = {name_key(n) for n in self.names}
        k = 1
        while True:
            for letter in "ABCDEFGHIJKLMNOPQRSTUVWXYZ":
                name = letter if k == 1 else f"{letter}{k}"
                if name_key(name) not in taken:
                    return name
            k += 1

    def next_colour(self) -> str:
        used = {c.colour for c in self._chars}
        free = [c for c in PALETTE if c not in used]
        return free[0] if free else PALETTE[len(self._chars) % len(PALETTE)]

    # -- edits ------------------------------------------------------------------------------------

    def reset(self, characters=None) -> None:
        """Replace every character (a project put in place); the first one is selected."""
        chars = list(characters) if characters else [CharacterState("A", PALETTE[0])]
        seen: set[str] = set()
        out = []
        for c in chars:
            name = check_name(c.name)
            if name_key(name) in seen:
                raise CastModelError(f"two characters are named {name!r}")
            seen.add(name_key(name))
            out.append(CharacterState(name, _check_colour(c.colour), bool(c.hidden), dict(c.extra)))
        self._chars, self._selected, self._solo = out, 0, None
        self.changed.emit()
        self.selection_changed.emit(0)

    def add(self, name: str | None = None, colour: str | None = None) -> int:
        """A new character (default name :meth:`next_name`, colour :meth:`next_colour`) at the
        end of the list; returns its index (it is not selected)."""
        name = self.next_name() if name is None else self._free(name)
        colour = self.next_colour() if colour is None else _check_colour(colour)
        self._chars.append(CharacterState(name, colour))
        self.changed.emit()
        return len(self._chars) - 1

    def rename(self, i: int, name: str) -> None:
        """Rename character ``i`` (refused: a name another character has, or an empty one)."""
        self._check(i)
        name = check_name(name)
        if name == self._chars[i].name:
            return
        self._free(name, but=i)
        self._chars[i] = replace(self._chars[i], name=name)
        self.changed.emit()

    def set_colour(self, i: int, colour: str) -> None:
        self._check(i)
        colour = _check_colour(colour)
        if colour != self._chars[i].colour:
            self._chars[i] = replace(self._chars[i], colour=colour)
            self.changed.emit()

    def set_hidden(self, i: int, hidden: bool) -> None:
        self._check(i)
        if bool(hidden) != self._chars[i].hidden:
            self._chars[i] = replace(self._chars[i], hidden=bool(hidden))
            self.changed.emit()

    def set_solo(self, i: int | None) -> None:
        """Show character ``i`` alone (None: every character not hidden)."""
        if i is not None:
            self._check(i)
        if i != self._solo:
            self._solo = i
            self.changed.emit()

    def select(self, i: int) -> None:
        self._check(i)
        if i != self._selected:
            self._selected = i
            self.selection_changed.emit(i)

    def insert(self, i: int, state: CharacterState) -> int:
        """Put ``state`` back at index ``i`` (clipped to the list's length; a removal undone);
        the selected character stays the same one. Refused: a name another character has, a
        bad colour. Returns the index it got."""
        name = self._free(state.name)
        colour = _check_colour(state.colour)
        i = max(0, min(int(i), len(self._chars)))
        self._chars.insert(i, CharacterState(name, colour, bool(state.hidden), dict(state.extra)))
        moved = i <= self._selected
        if moved:
            self._selected += 1
        if self._solo is not None and i <= self._solo:
            self._solo += 1
        self.changed.emit()
        if moved:
            self.selection_changed.emit(self._selected)
        return i

    def remove(self, i: int) -> None:
        """Remove character ``i`` (refused for the last one); the selection stays on the same
        character, or moves to the one before when ``i`` was selected."""
        self._check(i)
        if len(self._chars) == 1:
            raise CastModelError("a scene keeps at least one character")
        del self._chars[i]
        if self._solo is not None:
            self._solo = None if self._solo == i else self._solo - (self._solo > i)
        moved = i <= self._selected
        if moved:
            self._selected = max(0, self._selected - 1) if i <= self._selected else self._selected
        self.changed.emit()
        if moved:
            self.selection_changed.emit(self._selected)

    # -- helpers ----------------------------------------------------------------------------------

    def _free(self, name: str, but: int | None = None) -> str:
        """``name`` checked and not another character's (after normalisation and case folding)."""
        name = check_name(name)
        key = name_key(name)
        for j, c in enumerate(self._chars):
            if j != but and name_key(c.name) == key:
                raise CastModelError(f"there is already a character named {c.name!r}")
        return name

    def _check(self, i) -> int:
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < len(self._chars):
            raise CastModelError(f"there is no character {i!r} (the scene has {len(self._chars)})")
        return i
