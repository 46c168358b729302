"""The verification of a scene of several characters: every character's sources, stored motion,
query links and placements, each problem naming the character.

A project or sequence in the characters form (FORMATS.md "Several people") is verified as
:func:`sketchanim.storage.verify.verify_input` verifies one character, for every character:

- **sources** re-hashed and **stored motion** checked once per source of the scene (a take two
  characters use is checked once; its problems name both characters);
- a project's **clips** against its signed last ``project.save`` (every character's blocks);
- a project's **query links**: each character's blocks against that character's own queries;
- **placements**: every character composed with its placements (relative ones resolved
  against the composed anchors, :func:`sketchanim.storage.cast.compose_cast`); a placement that
  cannot be resolved is a problem of its character;
- **retrieved-only** applies to every character: a join or block of any character that needs
  synthesised frames in a ``retrieved_only`` scene is a problem naming that character.

Each problem is one line starting with the character's name: ``"B: s2: /data/walk.amc changed
since import (...)"`` (a source several characters use: ``"A, B: s1: ..."``); each
character's own list (``characters[i].problems``) holds the problems found for it, kept with
the characters they concern as they are found (never read back from that text: a name may
itself hold ``", "``). The source keys are the scene's (:func:`scene_source_keys`): ``s1``,
``s2``, ... over the characters in their listed order, each character's sources in the order
of their first block in time, a source used by several characters keyed once: the keys of the
report's ``sources``.

Public API (Qt-free)::

    scene_source_keys(timelines) -> dict[int | str, str]    # Block.key -> "s1", ... over the scene
    character_sources(names, timelines, keys) -> {key: [names]}
    is_cast_input(path, project=None) -> bool                # a file in the characters form
    check_cast(src, project, database, db_path, problems, warnings, signed, audit) -> (sources, characters)
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import SimpleNamespace

from sketchanim.core.timeline import Timeline, TimelineError, plays_retrieved

from .db import DatabaseError
from .verify import VerifyError, _check_identities, _check_queries, _check_sources, source_keys

__all__ = ["character_sources", "check_cast", "is_cast_input", "scene_source_keys"]

_KEY = re.compile(r"^(s\d+): ")
_CHARACTER_AT = re.compile(r"\$\.(?:sequence\.)?characters\[(\d+)\]")  # a JSON path, not the file's name


def scene_source_keys(timelines: Sequence[Timeline]) -> dict:
    """``Block.key -> "s1", ...`` over a scene: the characters' ``timelines`` in their listed
    order, each one's sources in the order of their first block in time
    (:func:`sketchanim.storage.verify.source_keys`), a source already keyed keeping its key."""
    out: dict = {}
    for tl in timelines:
        if not tl.blocks:
            continue
        for key in source_keys(tl):  # its sources in the order of their first block in time
            if key not in out:
                out[key] = f"s{len(out) + 1}"
    return out


def character_sources(names: Sequence[str], timelines: Sequence[Timeline], keys: dict) -> dict[str, list[str]]:
    """``{scene source key: [names of the characters whose blocks use it]}`` (listed order)."""
    out: dict[str, list[str]] = {}
    for name, tl in zip(names, timelines):
        for b in tl.blocks:
            users = out.setdefault(keys[b.key], [])
            if name not in users:
                users.append(name)
    return out


def is_cast_input(path, project=None) -> bool:
    """True when ``path`` is in the characters form: a project (``project``, as read) with
    characters (:func:`sketchanim.storage.cast_files.is_several`), or a sequence file with
    ``characters``. A sequence that does not read is not (its reader says why later)."""
    if project is not None:
        return bool(getattr(project, "characters", ()))
    from .sequence import SequenceError, read_sequence

    try:
        doc = read_sequence(path)
    except (SequenceError, OSError, ValueError):
        return False
    return isinstance(doc, Mapping) and isinstance(doc.get("characters"), list) and bool(doc["characters"])


def _named(lines: Sequence[str], users: Mapping[str, list[str]]) -> list[tuple[tuple[str, ...], str]]:
    """Each line of a source check (``"s2: ..."``) as ``(characters using that source, the line
    prefixed with their names)``; a line naming no source key concerns no one character."""
    out = []
    for line in lines:
        m = _KEY.match(line)
        who = tuple(users.get(m.group(1)) or ()) if m else ()
        out.append((who, f"{', '.join(who)}: {line}" if who else line))
    return out


def _synthesis_needed(timeline: Timeline) -> list[str]:
    """The joins and blocks of ``timeline`` that need synthesised frames (described)."""
    lay = timeline.layout()
    out = [f"{j.describe()} is a {j.kind} join of {j.n_frames} frames" for j in lay.joins if j.kind != "adjacent"]
    for k in lay.order:
        b = timeline.blocks[k]
        if not plays_retrieved(b, lay.count[k], lay.fps):
            out.append(f"block {k} ({b.describe()}) is resampled (played at another speed or frame rate)")
    return out


def _at_character(message: str, by_index: Mapping[int, str]) -> tuple[tuple[str, ...], str]:
    """``(the character, message prefixed with its name)`` for the character its JSON path names
    (``$.characters[1]...``: ``by_index`` maps the file's character index to its name); ``((),
    message)`` when it names none."""
    m = _CHARACTER_AT.search(message)
    name = by_index.get(int(m.group(1))) if m else None
    if name is None:
        return (), message
    return (name,), message if message.startswith(f"{name}: ") or f": {name}: " in message else f"{name}: {message}"


def check_cast(src: Path, project, database, db_path, problems: list[str], warnings: list[str], signed,
               audit: Mapping | None) -> tuple[dict, tuple[dict, ...]]:
    """Every character's checks (see the module docstring), appended to ``problems`` and
    ``warnings`` with the character named.

    Returns
    -------
    sources : dict
        Per scene source key, as :func:`sketchanim.storage.verify.verify_input` gives them,
        with ``characters`` (who uses it).
    characters : tuple of dict
        Per character ``{"name", "colour", "sources": [keys], "problems": [lines]}``.

    Raises
    ------
    VerifyError
        The scene cannot be read (one line naming the file and the place).
    """
    from .cast import cast_entries, compose_cast
    from .cast_files import characters_of

    try:
        entries, _specs = cast_entries(src, database)
    except DatabaseError as exc:
        raise VerifyError(str(exc)) from None
    except (ValueError, TimelineError) as exc:
        raise VerifyError(str(exc) if str(src) in str(exc) else f"{src}: {exc}") from None
    names = [e.name for e in entries]
    timelines = [e.timeline for e in entries]
    keys = scene_source_keys(timelines)
    users = character_sources(names, timelines, keys)
    scene = SimpleNamespace(blocks=[b for tl in timelines for b in tl.blocks])
    # every problem with the characters it concerns, by identity (a name may hold ", " or ": ")
    found: list[tuple[tuple[str, ...], str]] = []
    own: list[str] = []
    sources = _check_sources(database, scene, own, keys=keys)
    for key, s in sources.items():
        s["characters"] = list(users.get(key, []))
    if audit is not None and audit.get("status") == "verified":
        clips = (audit.get("last_save") or {}).get("clips")
        _check_identities(database, scene, sources, clips if isinstance(clips, Mapping) else None,
                          Path(audit["path"]), own, warnings, keys=keys)
    found += _named(own, users)
    if project is not None:
        by_name = {ch.name: ch for ch in characters_of(project)}
        for e in entries:
            ch = by_name.get(e.name)
            if ch is None:
                continue
            # its own queries and sketches, the project's database (the save's identity decides)
            part = dataclasses.replace(ch.project, database=project.database)
            p_q, w_q = [], []
            try:
                _check_queries(src, part, e.timeline, database, db_path, p_q, w_q, signed)
            except DatabaseError as exc:
                p_q.append(str(exc))
            found += [((e.name,), f"{e.name}: {line}") for line in p_q]
            warnings += [f"{e.name}: {line}" for line in w_q]
    for e in entries:
        if e.timeline.retrieved_only:
            found += [((e.name,), f"{e.name}: retrieved_only is set, but {what}: it needs synthesised frames")
                      for what in _synthesis_needed(e.timeline)]
    # placements: every character composed with its own (relative ones against their anchors);
    # relaxed, so that a retrieved-only join is reported above and not here again
    relaxed = [dataclasses.replace(e, timeline=e.timeline.with_retrieved_only(False)) for e in entries]
    by_index = {int(m.group(1)): e.name for e in entries if (m := _CHARACTER_AT.search(e.at))}
    try:
        cast = compose_cast(relaxed, database, base_dir=Path(src).resolve().parent, file=str(src))
    except DatabaseError as exc:
        found.append(((), str(exc)))
    except (ValueError, TimelineError) as exc:
        found.append(_at_character(str(exc), by_index))
    else:
        for e in entries:
            if not e.timeline.retrieved_only:
                continue
            for r in cast.member(e.name).composed.placements:
                if r.needs_synthesis:
                    found.append(((e.name,), (f"{e.name}: retrieved_only is set, but {r.describe()}: "
                                              "honouring it needs synthesised frames")))
    problems += [line for _, line in found]
    characters = tuple({"name": e.name, "colour": e.colour, "sources": [k for k, u in users.items() if e.name in u],
                        "problems": [line for who, line in found if e.name in who]}
                       for e in entries)
    return sources, characters
