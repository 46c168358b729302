"""Several people in one scene, from files: characters, what composing each needs, the cast.

A project or a sequence file holds one character (the single form: today's ``blocks``) or
several (FORMATS.md "Several people": ``characters``). :func:`cast_entries` reads either into
one :class:`CastEntry` per character that has blocks (its name, colour, resolved
:class:`~sketchanim.core.timeline.Timeline` and own settings: calibration and placements) and
the measurements between them (:class:`~sketchanim.core.cast.MeasurementSpec`);
:func:`compose_cast` composes every character exactly as ``sketchanim export`` composes one
(:func:`sketchanim.storage.sequence.clip_motions`, then
:func:`sketchanim.storage.scene.compose_in_context` with its calibration and placements),
frame 0 of each at its timeline's start on the scene clock, into a
:class:`~sketchanim.core.cast.ComposedCast`.

- A sequence file's character may state its ``calibration`` (an extension: as a project's
  ``settings.calibration``) beside its ``placements``.
- **Single form**: one entry ``"A"`` with the first default colour; its settings are the
  project's settings (a sequence file's: ``{}``); its measurements are those the file states
  (``interactions``, naming ``"A"`` only), none otherwise.
- **Characters form**: a character with no blocks (a person not yet animated) is kept in the
  file but is not in the cast, and a stated measurement naming it is left out (it has
  nothing to measure). When the file states no ``interactions`` and the cast holds two or
  more characters, there is one measurement per pair ``(a, b)`` in listed order, between
  their nearest joints (``"any"``), threshold :data:`~sketchanim.core.cast.DEFAULT_CONTACT_M`.
- **Relative placements** (``relative_to``: "B 1.2 m in front of A, facing A") are resolved in
  dependency order: the anchor character is composed first, its root pose at the placed
  block's ``start`` (:func:`~sketchanim.core.cast.root_pose`) gives the absolute placement
  (:func:`~sketchanim.core.cast.relative_pose`), and the placed character is composed with it.

Every error is one line naming the file and the JSON path
(``scene.json: $.characters[1].placements[0].relative_to.character: no character named 'C'``):
:class:`CastFileError`, a :class:`~sketchanim.storage.sequence.SequenceError`.

Public API::

    DEFAULT_COLOURS, default_colour(i), Character, characters_of, with_characters, is_several
    CastEntry(name, colour, timeline, settings, hidden=False, at="$", placements_at=...)
    cast_entries(path, db) -> (entries, specs)
    project_entries(project, db, file="<project>") -> (entries, specs)
    sequence_entries(doc, db, file="<sequence>") -> (entries, specs)
    compose_cast(entries, db, *, foot_lock=True, bone_lengths="common", base_dir=None, file="<scene>") -> ComposedCast
    compose_cast_file(path, db, *, foot_lock=True, bone_lengths=None,
                      default_bone_lengths=EXPORT_BONE_LENGTHS) -> (ComposedCast, specs)
    compose_project_cast(project, db, *, foot_lock=True, bone_lengths=None,
                         default_bone_lengths=FORENSIC_BONE_LENGTHS, file="<project>") -> (ComposedCast, specs)
    interactions(cast, specs) -> tuple[Interaction, ...]
    CastFileError(SequenceError)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from sketchanim.core.cast import (ANY_JOINT, DEFAULT_CONTACT_M, CastError, CastMember, ComposedCast, Interaction,
                                  MeasurementSpec, measure, relative_pose, root_pose)
from sketchanim.core.timeline import Timeline, TimelineError

from .cast_files import (CHARACTER_SETTINGS, DEFAULT_COLOURS, Character, characters_of, default_colour, is_several,
                         with_characters)
from .inputkind import InputKindError, check_project_or_sequence
from .project import PROJECT_SUFFIX, SEQUENCE_FORMAT, Project, ProjectError, load_project
from .projectchecks import MAX_SEQUENCE_BLOCKS, validate_interactions, validate_placements
from .projectsettings import EXPORT_BONE_LENGTHS, FORENSIC_BONE_LENGTHS
from .scene import SceneError, compose_in_context
from .sequence import SequenceError, bone_lengths_of, clip_motions, read_sequence, timeline_from_document

__all__ = [
    "DEFAULT_COLOURS",
    "CHARACTER_SETTINGS",
    "default_colour",
    "Character",
    "characters_of",
    "with_characters",
    "is_several",
    "CastEntry",
    "CastFileError",
    "cast_entries",
    "project_entries",
    "sequence_entries",
    "compose_cast",
    "compose_cast_file",
    "compose_project_cast",
    "interactions",
]


class CastFileError(SequenceError):
    """A scene that cannot be read or composed; the message names the file and the JSON path."""


@dataclass(frozen=True)
class CastEntry:
    """What composing one character needs.

    Attributes
    ----------
    name, colour : str
    timeline : Timeline
        Resolved against the database (every block's clip, rate and length known).
    settings : dict
        Its own settings: ``calibration`` and ``scene.placements`` (absolute, or relative to
        another character: ``relative_to``); a single-form project's whole settings.
    hidden : bool
    at : str
        JSON path of its entry in the file (``"$.characters[1]"``; ``"$"`` for the single form).
    placements_at : str
        JSON path of its placements list, named in placement errors.
    """

    name: str
    colour: str
    timeline: Timeline
    settings: dict = field(default_factory=dict)
    hidden: bool = False
    at: str = "$"
    placements_at: str = "$.settings.scene.placements"


# ----------------------------------------------------------------------------- reading


def _timeline(blocks, retrieved_only: bool, db, file: str, at: str) -> Timeline:
    """``timeline_from_document`` of one character's blocks; errors name ``at`` (its ``blocks``'s path)."""
    doc = {"format": SEQUENCE_FORMAT, "blocks": [dict(b) for b in blocks], "retrieved_only": bool(retrieved_only)}
    try:
        return timeline_from_document(doc, db, file)
    except SequenceError as exc:
        pointer = None if exc.pointer is None else at + exc.pointer[len("$.blocks"):]
        raise CastFileError(exc.file, pointer, exc.reason) from None


def _specs(stated, at: str, file: str, names: Sequence[str], cast_names: Sequence[str]) -> tuple[MeasurementSpec, ...]:
    """The measurements a file states (checked against ``names``, kept when both characters
    are in the cast), or the default ones when it states none."""
    if stated is None:
        return tuple(MeasurementSpec(a, ANY_JOINT, b, ANY_JOINT, DEFAULT_CONTACT_M)
                     for i, a in enumerate(cast_names) for b in cast_names[i + 1:])
    try:
        specs = validate_interactions(stated, at, file, list(names))
    except ProjectError as exc:
        raise CastFileError(exc.file, exc.pointer, exc.reason) from None
    return tuple(MeasurementSpec(s["a"], s["joint_a"], s["b"], s["joint_b"], s["threshold_m"], s.get("label", ""))
                 for s in specs if s["a"] in cast_names and s["b"] in cast_names)


def _no_blocks(file: str, at: str):
    return CastFileError(file, at, "no character has any blocks: the scene is empty")


def project_entries(project: Project, db, file: str = "<project>") -> tuple[tuple[CastEntry, ...], tuple[MeasurementSpec, ...]]:
    """:func:`cast_entries` of a project already read (the window's, or ``load_project``'s)."""
    stated = project.settings.get("interactions")
    if not project.characters:
        timeline = _timeline(project.blocks, project.retrieved_only, db, file, "$.sequence.blocks")
        entry = CastEntry("A", DEFAULT_COLOURS[0], timeline, dict(project.settings))
        specs = () if stated is None else _specs(stated, "$.settings.interactions", file, ["A"], ["A"])
        return (entry,), specs
    total = sum(len(ch.project.blocks) for ch in project.characters)
    if total > MAX_SEQUENCE_BLOCKS:
        raise CastFileError(file, "$.sequence.characters",
                            f"{total:,} blocks in all, more than the {MAX_SEQUENCE_BLOCKS:,} a sequence may hold")
    entries = []
    for i, ch in enumerate(project.characters):
        if not ch.project.blocks:
            continue
        timeline = _timeline(ch.project.blocks, project.retrieved_only, db, file, f"$.sequence.characters[{i}].blocks")
        entries.append(CastEntry(ch.name, ch.colour, timeline, dict(ch.project.settings), bool(ch.hidden),
                                 f"$.characters[{i}]", f"$.characters[{i}].settings.scene.placements"))
    if not entries:
        raise _no_blocks(file, "$.sequence.characters")
    names = [ch.name for ch in project.characters]
    return tuple(entries), _specs(stated, "$.settings.interactions", file, names, [e.name for e in entries])


def sequence_entries(doc: Mapping[str, Any], db, file: str = "<sequence>") -> tuple[tuple[CastEntry, ...], tuple[MeasurementSpec, ...]]:
    """:func:`cast_entries` of a sequence document already read (:func:`read_sequence`: validated)."""
    stated = doc.get("interactions")
    if "characters" not in doc:
        timeline = _timeline(doc.get("blocks", []), doc.get("retrieved_only", False), db, file, "$.blocks")
        specs = () if stated is None else _specs(stated, "$.interactions", file, ["A"], ["A"])
        return (CastEntry("A", DEFAULT_COLOURS[0], timeline, {}, False, "$", "$.placements"),), specs
    entries = []
    for i, ch in enumerate(doc["characters"]):
        if not ch.get("blocks"):
            continue
        timeline = _timeline(ch["blocks"], doc.get("retrieved_only", False), db, file, f"$.characters[{i}].blocks")
        settings = {"scene": {"placements": [dict(p) for p in ch["placements"]]}} if ch.get("placements") else {}
        if ch.get("calibration") is not None:
            settings["calibration"] = ch["calibration"]
        entries.append(CastEntry(ch["name"], ch.get("colour") or default_colour(i), timeline, settings,
                                 bool(ch.get("hidden", False)), f"$.characters[{i}]", f"$.characters[{i}].placements"))
    if not entries:
        raise _no_blocks(file, "$.characters")
    names = [ch["name"] for ch in doc["characters"]]
    return tuple(entries), _specs(stated, "$.interactions", file, names, [e.name for e in entries])


def cast_entries(path, db) -> tuple[tuple[CastEntry, ...], tuple[MeasurementSpec, ...]]:
    """The characters of a ``PROJECT.sketchanim`` or a ``SEQUENCE.json`` (either form), each
    resolved against ``db``, and the measurements between them (see the module docstring).

    Raises
    ------
    CastFileError
        The file cannot be read, or a field is wrong (named by its JSON path).
    OSError
        The file cannot be read.
    """
    p = Path(path)
    file = str(p)
    try:
        check_project_or_sequence(p)
    except InputKindError as exc:
        raise CastFileError(exc.file, None, exc.reason) from None
    if p.suffix.lower() == PROJECT_SUFFIX:
        try:
            project = load_project(p)
        except ProjectError as exc:
            raise CastFileError(exc.file, exc.pointer, exc.reason) from None
        return project_entries(project, db, file)
    try:
        doc = read_sequence(p)
    except SequenceError as exc:
        raise CastFileError(exc.file, exc.pointer, exc.reason) from None
    return sequence_entries(doc, db, file)


# ----------------------------------------------------------------------------- composing


def _placements(entry: CastEntry) -> list:
    scene = entry.settings.get("scene") if isinstance(entry.settings, Mapping) else None
    pls = scene.get("placements") if isinstance(scene, Mapping) else None
    return list(pls) if isinstance(pls, list) else []


def _check_placements(entry: CastEntry, file: str) -> None:
    """The entry's placements as a file would hold them (an entry may be made in memory), each
    of a block it has; the anchors are :func:`_order`'s."""
    scene = entry.settings.get("scene") if isinstance(entry.settings, Mapping) else None
    if not isinstance(scene, Mapping) or scene.get("placements") is None:
        return
    try:
        validate_placements(scene["placements"], entry.placements_at, file, n_blocks=len(entry.timeline.blocks))
    except ProjectError as exc:
        raise CastFileError(exc.file, exc.pointer, exc.reason) from None


def _order(entries: Sequence[CastEntry], file: str) -> list[CastEntry]:
    """``entries`` with every anchor of a relative placement before the characters placed
    relative to it (listed order otherwise); an unknown anchor or a cycle is an error."""
    by_name = {e.name: e for e in entries}
    names = ", ".join(map(repr, by_name))
    deps: dict[str, list[tuple[str, str]]] = {}
    for e in entries:
        deps[e.name] = []
        for k, pl in enumerate(_placements(e)):
            rel = pl.get("relative_to") if isinstance(pl, Mapping) else None
            if rel is None:
                continue
            at = f"{e.placements_at}[{k}].relative_to.character"
            who = rel.get("character") if isinstance(rel, Mapping) else None
            if who not in by_name:
                raise CastFileError(file, at, f"no character named {who!r} in the scene (it has {names}; "
                                    "a character without blocks is not in it)")
            if who == e.name:
                raise CastFileError(file, at, f"{who!r} cannot be placed relative to itself")
            deps[e.name].append((who, at))
    out: list[CastEntry] = []
    state: dict[str, int] = {}  # 1: being visited, 2: done

    def visit(name: str, path: list[str]):
        state[name] = 1
        for who, at in deps[name]:
            if state.get(who) == 1:
                cycle = path[path.index(who):] + [name, who] if who in path else [name, who]
                raise CastFileError(file, at, "relative placements form a cycle: " + " -> ".join(cycle))
            if state.get(who) is None:
                visit(who, path + [name])
        state[name] = 2
        out.append(by_name[name])

    for e in entries:
        if state.get(e.name) is None:
            visit(e.name, [])
    return out


def _resolved_settings(entry: CastEntry, done: dict[str, CastMember], file: str) -> dict:
    """``entry.settings`` with every relative placement made absolute against the composed anchors."""
    pls = _placements(entry)
    if not any(isinstance(pl, Mapping) and pl.get("relative_to") is not None for pl in pls):
        return entry.settings
    cast_so_far = ComposedCast(tuple(done.values()))
    out = []
    for k, pl in enumerate(pls):
        rel = pl.get("relative_to")
        if rel is None:
            out.append(pl)
            continue
        at = f"{entry.placements_at}[{k}].relative_to"
        t = float(entry.timeline.blocks[pl["block"]].start)
        try:
            anchor = root_pose(cast_so_far, rel["character"], t)
            position, facing = relative_pose(anchor, float(rel["distance_m"]), float(rel.get("bearing_deg", 0.0)),
                                             rel.get("facing", "toward"))
        except CastError as exc:
            raise CastFileError(file, at, f"{exc} (block {pl['block']} of {entry.name} starts at {t:.3f} s)") from None
        out.append({"block": pl["block"], "position": list(position), "facing_deg": facing})
    scene = dict(entry.settings.get("scene") or {})
    scene["placements"] = out
    return {**entry.settings, "scene": scene}


def compose_cast(entries: Iterable[CastEntry], db, *, foot_lock: bool = True, bone_lengths: str = "common",
                 base_dir=None, file: str = "<scene>") -> ComposedCast:
    """Compose every character of ``entries`` into one cast (members in the listed order).

    Each character: ``clip_motions(timeline, db, bone_lengths=...)`` and
    ``compose_in_context(timeline, motions, settings, foot_lock=...)`` (its calibration and
    placements, relative ones resolved first; see the module docstring); frame 0 at
    ``timeline.start`` on the scene clock. ``base_dir`` is the file's folder (kept for paths a
    character's settings may name).

    Raises
    ------
    CastFileError
        No entries, repeated names, a relative placement naming a character not in the cast
        or itself, a cycle of relative placements (``A -> B -> A``), an anchor not in the scene
        at the placed block's start, a placement of a block the character does not have, or
        a composition that fails (a bad calibration, retrieved-only refusing synthesis): each
        naming ``file`` and the JSON path.
    """
    del base_dir  # no setting composing reads names a file
    entries = tuple(entries)
    if not entries:
        raise CastFileError(file, None, "no character has any blocks: the scene is empty")
    seen: dict[str, int] = {}
    for e in entries:
        if e.name in seen:
            raise CastFileError(file, f"{e.at}.name", f"two characters are named {e.name!r}")
        seen[e.name] = 1
        _check_placements(e, file)
    done: dict[str, CastMember] = {}
    for e in _order(entries, file):
        settings = _resolved_settings(e, done, file)
        try:
            motions = clip_motions(e.timeline, db, bone_lengths=bone_lengths)
            composed = compose_in_context(e.timeline, motions, settings, foot_lock=foot_lock)
        except (SceneError, TimelineError) as exc:
            raise CastFileError(file, e.at if e.at != "$" else None,
                                f"{e.name}: {exc}" if len(entries) > 1 else str(exc)) from None
        done[e.name] = CastMember(e.name, e.colour, composed, float(e.timeline.start))
    return ComposedCast(tuple(done[e.name] for e in entries))


def compose_cast_file(path, db, *, foot_lock: bool = True, bone_lengths: str | None = None,
                      default_bone_lengths: str = EXPORT_BONE_LENGTHS) -> tuple[ComposedCast, tuple[MeasurementSpec, ...]]:
    """:func:`cast_entries` and :func:`compose_cast` of a project or sequence file.

    The bone-lengths mode is :func:`sketchanim.storage.sequence.bone_lengths_of`'s:
    ``bone_lengths`` (the command line's) when given, else the file's, else
    ``default_bone_lengths``. A single-character file gives a one-member cast whose composed
    animation is the one ``sketchanim export`` writes for it.
    """
    p = Path(path)
    entries, specs = cast_entries(p, db)
    try:
        mode = bone_lengths_of(p, bone_lengths, default=default_bone_lengths)
    except SequenceError as exc:
        raise CastFileError(exc.file, exc.pointer, exc.reason) from None
    cast = compose_cast(entries, db, foot_lock=foot_lock, bone_lengths=mode, base_dir=p.resolve().parent, file=str(p))
    return cast, specs


def compose_project_cast(project: Project, db, *, foot_lock: bool = True, bone_lengths: str | None = None,
                         default_bone_lengths: str = FORENSIC_BONE_LENGTHS,
                         file: str = "<project>") -> tuple[ComposedCast, tuple[MeasurementSpec, ...]]:
    """:func:`project_entries` and :func:`compose_cast` of a project in memory (the window's):
    the mode is ``bone_lengths`` when given, else the project's ``settings["bone_lengths"]``,
    else ``default_bone_lengths`` (the window's and the report's: ``"own"``)."""
    entries, specs = project_entries(project, db, file)
    mode = bone_lengths_of(project.settings, bone_lengths, default=default_bone_lengths)
    return compose_cast(entries, db, foot_lock=foot_lock, bone_lengths=mode, file=file), specs


def interactions(cast: ComposedCast, specs: Iterable[MeasurementSpec]) -> tuple[Interaction, ...]:
    """:func:`~sketchanim.core.cast.measure` of every spec (:class:`~sketchanim.core.cast.CastError`
    for a character not in ``cast``)."""
    return tuple(measure(cast, s) for s in specs)
