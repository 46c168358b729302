"""Measurements between characters, recomputed whenever the scene's composition changes.

:class:`InteractionModel` holds the measurement specs the investigator chose
(:class:`~sketchanim.core.cast.MeasurementSpec`: a joint of one character, a joint of another or
``"any"``, a contact threshold) and the composed cast they are measured on
(:class:`~sketchanim.core.cast.ComposedCast`). Each spec whose characters are both in the cast is
measured by :func:`sketchanim.core.cast.measure` (distance and closing speed at every scene
frame, and the contacts); a spec naming a character the cast lacks is kept (the character may be
hidden or have no blocks yet) and reported in :attr:`InteractionModel.skipped`.

With no spec stated and two characters or more, the model measures the **default** specs: one
per pair of characters in listed order, nearest joints (``"any"`` / ``"any"``) under
:data:`~sketchanim.core.cast.DEFAULT_CONTACT_M` (what a sequence file without ``interactions``
means, FORMATS.md).

Events (psygnal)
----------------
changed()
    After every recomputation (a new cast or new specs).
specs_changed()
    The stated specs changed (:attr:`InteractionModel.specs`).
contacts_changed(list)
    The contact intervals ``[(start_s, end_s), ...]`` (scene seconds, every measurement's, in
    time order) after a recomputation that changed them.
"""

from __future__ import annotations

from collections.abc import Iterable

from psygnal import Signal

from sketchanim.core.cast import (ANY_JOINT, DEFAULT_CONTACT_M, CastError, ComposedCast, Interaction, MeasurementSpec,
                                  measure)

__all__ = ["InteractionModel", "default_specs"]


def default_specs(names: Iterable[str]) -> tuple[MeasurementSpec, ...]:
    """One ``any`` / ``any`` spec under the default threshold per pair of ``names`` (listed order)."""
    names = list(names)
    return tuple(MeasurementSpec(a, ANY_JOINT, b, ANY_JOINT, DEFAULT_CONTACT_M)
                 for i, a in enumerate(names) for b in names[i + 1:])


class InteractionModel:
    """Measurement specs and their results on the current cast (see the module docstring).

    Attributes
    ----------
    cast : ComposedCast or None
    specs : tuple of MeasurementSpec
        The stated specs (empty: the defaults are measured).
    interactions : tuple of Interaction
        One per measured spec, in the order of :meth:`measured_specs`.
    skipped : tuple of (MeasurementSpec, str)
        Specs not measured and why.
    time : float
        The playhead's scene time (seconds).
    """

    changed = Signal()
    specs_changed = Signal()
    contacts_changed = Signal(list)

    def __init__(self) -> None:
        self.cast: ComposedCast | None = None
        self.specs: tuple[MeasurementSpec, ...] = ()
        self.interactions: tuple[Interaction, ...] = ()
        self.skipped: tuple[tuple[MeasurementSpec, str], ...] = ()
        self.time = 0.0
        self._contacts: list[tuple[float, float]] = []

    # -- inputs -----------------------------------------------------------------------------------

    def set_cast(self, cast: ComposedCast | None) -> None:
        """Measure on ``cast`` (None: nothing measured)."""
        self.cast = cast
        self._recompute()

    def set_specs(self, specs: Iterable[MeasurementSpec]) -> None:
        specs = tuple(specs)
        for s in specs:
            if not isinstance(s, MeasurementSpec):
                raise TypeError(f"a measurement spec is a MeasurementSpec, got {type(s).__name__}")
        if specs != self.specs:
            self.specs = specs
            self.specs_changed.emit()
            self._recompute()

    def add(self, spec: MeasurementSpec) -> int:
        """Add a stated spec (the defaults, when measured, stay out); its index. A spec equal to a
        stated one is not added twice (its index is returned)."""
        if spec in self.specs:
            return self.specs.index(spec)
        self.set_specs(self.specs + (spec,))
        return len(self.specs) - 1

    def remove(self, i: int) -> None:
        if 0 <= i < len(self.specs):
            self.set_specs(self.specs[:i] + self.specs[i + 1:])

    def set_time(self, t: float) -> None:
        self.time = float(t)

    # -- results ----------------------------------------------------------------------------------

    @property
    def names(self) -> tuple[str, ...]:
        return self.cast.names if self.cast is not None else ()

    def measured_specs(self) -> tuple[MeasurementSpec, ...]:
        """The specs the results are for: the stated ones, else the defaults of the cast."""
        return tuple(i.spec for i in self.interactions)

    @property
    def using_defaults(self) -> bool:
        return not self.specs

    def contacts(self) -> list[tuple[float, float]]:
        """Every contact interval ``(start_s, end_s)`` of every measurement, in time order."""
        return list(self._contacts)

    def _recompute(self) -> None:
        out, skipped = [], []
        cast = self.cast
        if cast is not None:
            specs = self.specs or default_specs(cast.names)
            for s in specs:
                missing = [n for n in (s.a, s.b) if n not in cast.names]
                if missing:
                    skipped.append((s, f"{missing[0]} is not in the scene (hidden or without blocks)"))
                    continue
                try:
                    out.append(measure(cast, s))
                except CastError as exc:  # pragma: no cover - measure checks only what is checked above
                    skipped.append((s, str(exc)))
        self.interactions, self.skipped = tuple(out), tuple(skipped)
        contacts = sorted((c.start_s, c.end_s) for i in self.interactions for c in i.contacts)
        self.changed.emit()
        if contacts != self._contacts:
            self._contacts = contacts
            self.contacts_changed.emit(list(contacts))
