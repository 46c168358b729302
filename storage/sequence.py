"""``sketchanim.sequence/1`` files: read, validate, resolve against the database, compose.

A sequence document (FORMATS.md) lists blocks naming their clip by ``clip_id`` (in the
database given with ``--db``) or by ``source`` (the path as imported). :func:`resolve_timeline`
turns the document into a :class:`~sketchanim.core.timeline.Timeline`, every block checked
against its clip (frames in range, ``clip_id`` and ``source`` naming the same clip when both are
given), and :func:`compose_sequence` composes it with the clips' canonical motions from the
database. Validation of the JSON shape is :func:`sketchanim.storage.project.validate_sequence`
(the same checks a project's embedded sequence gets); every error names the file and the
JSON path of the field at fault, e.g. ``seq.json: $.blocks[1].to_frame: ...``. The file is read
by :func:`sketchanim.storage.jsonlimits.load_json_file` (at most :data:`MAX_SEQUENCE_BYTES`,
nesting, number and encoding limits), the block's numbers are bounded by the project's limits
(:data:`sketchanim.storage.project.MAX_CLIP_ID` and the others), and a sequence that would
compose into more than :data:`sketchanim.core.timeline.MAX_COMPOSED_FRAMES` frames is refused
naming the block, before anything is allocated, as is one listing more than
:data:`MAX_SEQUENCE_BLOCKS` blocks (``$.blocks``). Blocks naming the same clip, by id or by
source, look it up once.

A sequence of several characters (``"characters"`` instead of ``"blocks"``, FORMATS.md "Several
people") is read and validated by :func:`read_sequence` like any other, but holds no one
timeline: :func:`timeline_from_document` and :func:`load_timeline` refuse it
(``seq.json: $.characters: the sequence holds 2 characters, not one timeline: ...``), and
:mod:`sketchanim.storage.cast` reads and composes it.

A sequence file may state the bone-lengths mode its blocks are composed with, ``"bone_lengths":
"own" | "common"`` (a project states it in ``settings``); a reader that does not know the key
ignores it, this one checks it (``seq.json: $.bone_lengths: ...``) and
:func:`bone_lengths_of` resolves the mode a command composes with.

Public API::

    read_sequence(path) -> dict                          # validated, normalised document
    timeline_from_document(doc, db, file=...) -> Timeline
    load_timeline(path, db) -> Timeline                  # a SEQUENCE.json or a PROJECT.sketchanim
    timeline_to_document(timeline, include_info=True) -> dict   # back to sketchanim.sequence/1
    write_sequence(path, timeline) -> Path               # atomic
    clip_motions(timeline, db, bone_lengths="common") -> dict   # Block.key -> canonical Motion
    bone_lengths_of(source, flag=None, *, default) -> str   # "own" | "common": flag, file, default
    compose_sequence(timeline, db, foot_lock=True) -> Composed
    provenance(composed, db=None) -> dict                # sketchanim.provenance/1
    SequenceError(ValueError): .file, .pointer, .reason
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

from sketchanim import __version__
from sketchanim.core.compose import Composed, compose, provenance_document
from sketchanim.core.skeleton import Motion
from sketchanim.core.retarget import with_positions
from sketchanim.core.timeline import Block, CompositionTooLongError, Timeline, TimelineError

from .atomic import atomic_write_text
from .inputkind import InputKindError, check_project_or_sequence
from .jsonlimits import JsonInputError, load_json_file
from .project import (PROJECT_SUFFIX, SEQUENCE_FORMAT, ProjectError, database_sha256, load_project, sequence_fields,
                      validate_sequence)
from .projectchecks import MAX_SEQUENCE_BLOCKS
from .projectsettings import check_bone_lengths, resolve_bone_lengths

__all__ = [
    "SEQUENCE_FORMAT",
    "MAX_SEQUENCE_BYTES",
    "MAX_SEQUENCE_BLOCKS",
    "SequenceError",
    "read_sequence",
    "timeline_from_document",
    "load_timeline",
    "timeline_to_document",
    "write_sequence",
    "clip_motions",
    "bone_lengths_of",
    "compose_sequence",
    "provenance",
]


# Largest sequence file read: a block is about 150 bytes, so 16 MiB is some 100,000 blocks,
# far past any hand-written or scripted sequence (the decoded document takes about ten times
# its size in memory).
MAX_SEQUENCE_BYTES = 16 << 20

# MAX_SEQUENCE_BLOCKS (storage.projectchecks): most blocks a sequence may list, all its
# characters together.

# Block fields of the format (and "fps", "n_source_frames", which project files add: the
# database gives both here); others go to Block.info.
_KNOWN = ("clip_id", "source", "from_frame", "to_frame", "start", "duration", "yaw_deg", "fps", "n_source_frames")


class SequenceError(ValueError):
    """A sequence that cannot be used; the message names the file and the JSON path.

    Attributes
    ----------
    file : str
    pointer : str or None
        JSON path of the field at fault (``$.blocks[2].clip_id``), None for the whole file.
    reason : str
    """

    def __init__(self, file: str, pointer: str | None, reason: str):
        self.file, self.pointer, self.reason = str(file), pointer, reason
        super().__init__(f"{file}: {pointer}: {reason}" if pointer else f"{file}: {reason}")


def _check_block_count(doc, file: str) -> None:
    """Refuse a document listing more than :data:`MAX_SEQUENCE_BLOCKS` blocks (before the blocks
    are validated one by one)."""
    blocks = doc.get("blocks") if isinstance(doc, dict) else None
    if isinstance(blocks, list) and len(blocks) > MAX_SEQUENCE_BLOCKS:
        raise SequenceError(file, "$.blocks",
                            f"{len(blocks):,} blocks, more than the {MAX_SEQUENCE_BLOCKS:,} a sequence may hold")
    # several characters: validate_sequence_characters counts their blocks together


def _refuse_characters(doc, file: str, at: str = "$") -> None:
    """A document in the characters form holds no one timeline: say where to read it instead."""
    if isinstance(doc, dict) and "characters" in doc:
        n = len(doc["characters"]) if isinstance(doc["characters"], list) else "several"
        raise SequenceError(file, f"{at}.characters",
                            f"the sequence holds {n} characters, not one timeline: read it with "
                            "sketchanim.storage.cast (cast_entries, compose_cast_file)")


def read_sequence(path) -> dict:
    """Read and validate a ``sketchanim.sequence/1`` JSON file (not yet resolved).

    Raises
    ------
    SequenceError
        A file of another kind (a BVH or ASF/AMC motion file, an image, a database, empty:
        :func:`sketchanim.storage.inputkind.check_project_or_sequence`), not JSON (or over the
        limits of :mod:`sketchanim.storage.jsonlimits`: larger than
        :data:`MAX_SEQUENCE_BYTES`, nested too deeply, NaN, a huge number), not a sequence, or
        a malformed field (named by its JSON path).
    OSError
        The file cannot be read.
    """
    p = Path(path)
    try:
        check_project_or_sequence(p)  # a motion file, image or database: say what was expected
        doc = load_json_file(p, max_bytes=MAX_SEQUENCE_BYTES, what="a sequence file")
    except InputKindError as exc:
        raise SequenceError(exc.file, None, exc.reason) from None
    except JsonInputError as exc:  # a JSON path (a NaN's) is the pointer; a line and column part of the reason
        at_path = exc.place is not None and exc.place.startswith("$")
        raise SequenceError(exc.file, exc.place if at_path else None, exc.reason if at_path else exc.detail) from None
    if isinstance(doc, dict) and "format" not in doc:
        raise SequenceError(str(p), "$.format", f"missing (expected {SEQUENCE_FORMAT!r})")
    _check_block_count(doc, str(p))
    return _validated(doc, str(p))


def _validated(doc, file: str) -> dict:
    """``validate_sequence`` and the optional ``$.bone_lengths``, as :class:`SequenceError`."""
    try:
        d = validate_sequence(doc, "$", file)
        check_bone_lengths(d.get("bone_lengths"), "$.bone_lengths", file)
    except ProjectError as exc:
        raise SequenceError(exc.file, exc.pointer, exc.reason) from None
    return d


def _clip_info(clips: _Clips, b: dict, at: str, file: str):
    by_id = by_src = None
    if "clip_id" in b:
        try:
            by_id = clips.by_id(b["clip_id"])
        except KeyError:
            raise SequenceError(file, f"{at}.clip_id",
                                f"no clip {b['clip_id']} in the database {clips.db.path}") from None
    if "source" in b:
        by_src = clips.by_source(b["source"])
        if by_src is None and by_id is None:
            raise SequenceError(file, f"{at}.source",
                                f"no clip imported from {b['source']!r} in the database {clips.db.path}")
    if by_id is not None and by_src is not None and by_id.id != by_src.id:
        raise SequenceError(
            file, at, f"clip_id {by_id.id} is {by_id.source!r}, but source names {b['source']!r} (clip {by_src.id})"
        )
    return by_id if by_id is not None else by_src


class _Clips:
    """The clips of ``db`` by id and by source, each looked up once (for one timeline).

    A source is the path as imported, else the same absolute path as a ``sources`` row's
    ``abs_path`` (the first such row by id). The map from absolute paths is built from one read
    of the ``sources`` table when a block first needs it, so resolving ``n`` blocks against
    ``m`` sources costs ``O(n + m)`` lookups, not ``O(n * m)``.
    """

    def __init__(self, db):
        self.db = db
        self._by_id: dict[int, object] = {}
        self._by_source: dict[str, object] = {}
        self._by_abs_path: dict[str, str] | None = None

    def by_id(self, clip_id: int):
        """The clip's row (KeyError when absent)."""
        if clip_id not in self._by_id:
            self._by_id[clip_id] = self.db.clip(clip_id)
        return self._by_id[clip_id]

    def by_source(self, source: str):
        """The clip imported as ``source``, or None."""
        if source not in self._by_source:
            self._by_source[source] = self._find(source)
        return self._by_source[source]

    def _find(self, source: str):
        try:
            return self.db.clip_by_source(source)
        except KeyError:
            pass
        if self._by_abs_path is None:
            self._by_abs_path = {}
            for row in self.db.sources():
                if row.get("abs_path") is not None:
                    self._by_abs_path.setdefault(row["abs_path"], row["path"])
        path = self._by_abs_path.get(os.path.abspath(source))
        return None if path is None else self.db.clip_by_source(path)


def timeline_from_document(doc: dict, db, file: str = "<sequence>") -> Timeline:
    """A validated sequence document resolved against ``db`` into a Timeline.

    Each block gets its clip's id, source path, frame rate and length from the database; fields
    the format does not define are kept in the block's ``info``.

    Raises
    ------
    SequenceError
        A clip that is not in the database, frames past its end, ``clip_id`` and ``source``
        naming different clips, an empty sequence, or blocks that would compose into more
        than :data:`~sketchanim.core.timeline.MAX_COMPOSED_FRAMES` frames; a document of
        several characters (``$.characters``: :mod:`sketchanim.storage.cast` reads it).
    """
    _check_block_count(doc, file)
    _refuse_characters(doc, file)
    doc = _validated(doc, file)
    if not doc["blocks"]:
        raise SequenceError(file, "$.blocks", "the sequence has no blocks")
    clips = _Clips(db)
    blocks = []
    for i, b in enumerate(doc["blocks"]):
        at = f"$.blocks[{i}]"
        info = _clip_info(clips, b, at, file)
        if b["to_frame"] >= info.n_frames:
            raise SequenceError(
                file, f"{at}.to_frame", f"is {b['to_frame']}, past the last frame {info.n_frames - 1} of {info.source!r}"
            )
        try:
            blocks.append(
                Block(
                    from_frame=b["from_frame"],
                    to_frame=b["to_frame"],
                    start=b["start"],
                    fps=info.fps,
                    clip_id=info.id,
                    source=info.source,
                    duration=b.get("duration"),
                    yaw_deg=b.get("yaw_deg") or 0.0,
                    n_source_frames=info.n_frames,
                    info={k: v for k, v in b.items() if k not in _KNOWN},
                )
            )
        except TimelineError as exc:
            raise SequenceError(file, at, str(exc)) from None
    timeline = Timeline(tuple(blocks), retrieved_only=doc["retrieved_only"])
    try:  # the composed length, from the numbers alone: refused here before compose allocates it
        timeline.layout()
    except CompositionTooLongError as exc:
        raise SequenceError(file, f"$.blocks[{exc.block}]", str(exc)) from None
    return timeline


def load_timeline(path, db) -> Timeline:
    """The timeline of a ``SEQUENCE.json`` or of a ``PROJECT.sketchanim`` (its sequence).

    Raises
    ------
    SequenceError
        See :func:`read_sequence` and :func:`timeline_from_document`; a project file's own
        errors are reported the same way.
    """
    p = Path(path)
    if p.suffix.lower() == PROJECT_SUFFIX:
        try:
            check_project_or_sequence(p)
        except InputKindError as exc:
            raise SequenceError(exc.file, None, exc.reason) from None
        try:
            doc = load_project(p).sequence()
        except ProjectError as exc:
            raise SequenceError(exc.file, exc.pointer, exc.reason) from None
        try:
            return timeline_from_document(doc, db, str(p))
        except SequenceError as exc:
            # The sequence lives under "$.sequence" in a project file.
            pointer = None if exc.pointer is None else "$.sequence" + exc.pointer[1:]
            raise SequenceError(exc.file, pointer, exc.reason) from None
    return timeline_from_document(read_sequence(p), db, str(p))


def timeline_to_document(timeline: Timeline, *, include_info: bool = True) -> dict:
    """The ``sketchanim.sequence/1`` document of a timeline (blocks in their listed order).

    Each block is written with its ``clip_id`` and ``source`` when known; ``duration`` and
    ``yaw_deg`` only when set. With ``include_info`` the entries of a block's ``info`` (JSON
    values; the format allows added fields) are written beside them, so that reading the
    document back (:func:`timeline_from_document`, which keeps unknown fields in ``info``)
    loses nothing; entries named like a format field are left out.
    """
    out = []
    for b in timeline.blocks:
        d = sequence_fields(b)
        if include_info:
            d.update({k: v for k, v in b.info.items() if k not in _KNOWN})
        out.append(d)
    return {"format": SEQUENCE_FORMAT, "blocks": out, "retrieved_only": timeline.retrieved_only}


def write_sequence(path, timeline: Timeline) -> Path:
    """Write the timeline as a ``sketchanim.sequence/1`` file, atomically; returns the path."""
    text = json.dumps(timeline_to_document(timeline), indent=1) + "\n"
    return atomic_write_text(Path(path), text)


def clip_motions(timeline: Timeline, db, *, bone_lengths: str = "common") -> dict[int | str, Motion]:
    """Canonical motions of every clip the timeline uses, by :attr:`Block.key`.

    With ``bone_lengths="own"`` each motion carries per-frame joint translations that
    reproduce the clip's stored positions exactly
    (:func:`sketchanim.core.retarget.with_positions`), for ``compose(..., bone_lengths="own")``.

    Raises
    ------
    SequenceError
        A clip stored without rotations (imported by an old version: re-import it).
    """
    out: dict[int | str, Motion] = {}
    clips = _Clips(db)
    for i, b in enumerate(timeline.blocks):
        if b.key in out:
            continue
        clip_id = b.clip_id if b.clip_id is not None else clips.by_source(b.source).id
        clip = db.clip_motion(clip_id)
        if clip.motion is None:
            raise SequenceError(
                str(db.path), None, f"clip {clip_id} ({clip.source}) has no rotations stored; import it again"
            )
        out[b.key] = with_positions(clip.motion, clip.positions) if bone_lengths == "own" else clip.motion
    return out


def bone_lengths_of(source, flag: str | None = None, *, default: str) -> str:
    """The bone-lengths mode (``"own"`` or ``"common"``) to compose ``source`` with.

    The order is :func:`sketchanim.storage.projectsettings.resolve_bone_lengths`'s: ``flag``
    (``--bone-lengths``) when given, else the mode ``source`` states, else ``default``
    (``sketchanim export``: :data:`~sketchanim.storage.projectsettings.EXPORT_BONE_LENGTHS`;
    ``sketchanim report`` and the window:
    :data:`~sketchanim.storage.projectsettings.FORENSIC_BONE_LENGTHS`).

    Parameters
    ----------
    source : path or mapping
        A ``PROJECT.sketchanim`` (its ``settings["bone_lengths"]``) or a ``SEQUENCE.json``
        (its top-level ``"bone_lengths"``), read only when ``flag`` is None; or the validated
        mapping already read (a project's settings, a sequence document).
    flag : {"own", "common"} or None
    default : {"own", "common"}

    Raises
    ------
    SequenceError
        The file cannot be used (as :func:`load_timeline`), or states a bad mode (its JSON path).
    ValueError
        ``flag`` or ``default`` is not a mode.
    """
    if flag is not None:
        return resolve_bone_lengths(flag, None, default)
    if isinstance(source, Mapping):
        stated = source.get("bone_lengths")
    else:
        p = Path(source)
        if p.suffix.lower() == PROJECT_SUFFIX:
            try:  # load_project checks $.settings.bone_lengths
                stated = load_project(p).settings.get("bone_lengths")
            except ProjectError as exc:
                raise SequenceError(exc.file, exc.pointer, exc.reason) from None
        else:
            stated = read_sequence(p).get("bone_lengths")
    return resolve_bone_lengths(None, stated, default)


def compose_sequence(timeline: Timeline, db, *, foot_lock: bool = True, bone_lengths: str = "common") -> Composed:
    """Compose ``timeline`` with its clips from ``db`` (see :func:`sketchanim.core.compose.compose`).

    Raises :class:`~sketchanim.core.timeline.TimelineError` (``RetrievedOnlyError`` for a
    ``retrieved_only`` sequence with a gap or an overlap; the message names the join).
    """
    return compose(timeline, clip_motions(timeline, db, bone_lengths=bone_lengths), foot_lock=foot_lock,
                   bone_lengths=bone_lengths)


def provenance(composed: Composed, db=None) -> dict:
    """The ``sketchanim.provenance/1`` document of a composition.

    With ``db``, ``database`` holds its path and content identity
    (:func:`sketchanim.storage.project.database_sha256`) and every source its file's sha256.
    """
    database = None
    info: dict[str, dict] = {}
    if db is not None:
        database = {"path": str(db.path), "sha256": database_sha256(db)}
        clips = _Clips(db)
        for s in composed.sources:
            try:
                row = db.clip(s.clip_id) if s.clip_id is not None else clips.by_source(s.path)
            except KeyError:
                row = None
            if row is not None:
                info[s.key] = {"sha256": row.sha256, "clip_id": row.id, "path": row.source}
    return provenance_document(
        composed, software={"name": "sketchanim", "version": __version__}, database=database, source_info=info
    )
