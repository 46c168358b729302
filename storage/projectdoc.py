"""The project document: :class:`Project` (validated on reading), the database it refers to, its paths."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import Any

from sketchanim import __version__
from sketchanim.core.sketch import SketchError
from sketchanim.core.timeline import Timeline

from .db import Database
from .projectchecks import (PROJECT_FAMILY, PROJECT_FORMAT, SEQUENCE_FORMAT, ProjectError, ProjectVersionError,
                            _Check, _kind, validate_link, validate_links, validate_query, validate_sequence)
from .projectedits import RecordingHistory, blocks_from_timeline, logged_blocks, timeline_from_blocks
from .projectsettings import validate_settings
from .sketchfile import SketchFileError, sketch_from_dict

_KNOWN_KEYS = ("format", "software", "database", "sketches", "queries", "sequence", "edits", "settings")


# ----------------------------------------------------------------------------- database identity


def database_sha256(db) -> str:
    """Content identity of a snapshot database: sha256 (hex) over its sources' sha256s.

    The sources' content hashes (``Database.source_hashes``), sorted and joined with newlines,
    are hashed: the same imported files give the same identity whatever the import order,
    file location or snapshot thresholds; an empty database gives ``sha256(b"")``.

    Parameters
    ----------
    db : sketchanim.storage.db.Database or path
        An open database, or the path of one (opened without creating it).
    """
    if not isinstance(db, Database):
        with Database.open(db, read_only=True) as opened:
            return database_sha256(opened)
    joined = "\n".join(sorted(db.source_hashes()))
    return hashlib.sha256(joined.encode("ascii")).hexdigest()


@dataclass(frozen=True)
class DatabaseRef:
    """Which database a project's clip ids refer to.

    Attributes
    ----------
    path : Path or None
        Absolute path of the database file (relative paths in the file are resolved against
        the project's folder on reading). None: not recorded.
    sha256 : str or None
        :func:`database_sha256` when the project was saved.
    clips : int or None
        Number of clips then (shown to the user when the database has changed).
    """

    path: Path | None = None
    sha256: str | None = None
    clips: int | None = None

    @classmethod
    def of(cls, db) -> "DatabaseRef":
        """The reference of an open :class:`~sketchanim.storage.db.Database` (or a path to one)."""
        if not isinstance(db, Database):
            with Database.open(db, read_only=True) as opened:
                return cls.of(opened)
        return cls(Path(db.path).resolve(), database_sha256(db), db.count("clips"))

    def mismatch(self, db) -> str | None:
        """None when ``db`` (open Database or path) has this content, else a message for the user."""
        if self.sha256 is None:
            return None
        now = DatabaseRef.of(db)
        if now.sha256 == self.sha256:
            return None
        was = f" ({self.clips} clips then, {now.clips} now)" if self.clips is not None else ""
        return (f"{now.path}: the database's content differs from when the project was saved{was}; "
                "clip ids in the project may name other clips")


# ----------------------------------------------------------------------------- paths


def _portable(path: Path, base: Path | None) -> str:
    """``path`` relative to ``base`` (posix separators) when inside it, else absolute."""
    p = Path(path).resolve()
    if base is not None:
        try:
            return p.relative_to(Path(base).resolve()).as_posix()
        except ValueError:
            pass
    return str(p)


def resolve_path(stored: str, base: Path | None, file: str = "<project>", at: str = "$") -> Path:
    """The absolute path a project's stored path means.

    A relative path is taken from ``base`` (the project file's folder) and must stay inside it
    (``../x`` and links out are refused): a project from elsewhere cannot point the app at
    arbitrary files by a relative path. Absolute paths are used as written.

    Raises
    ------
    ProjectError
        Naming ``file`` and ``at`` for an empty path, a NUL byte, a relative path with no
        base, or one that escapes ``base``.
    """
    if not isinstance(stored, str) or not stored or "\0" in stored:
        raise ProjectError(file, at, f"must be a non-empty path, got {stored!r}")
    p = Path(stored)
    if p.is_absolute():
        return p
    if base is None:
        raise ProjectError(file, at, f"relative path {stored!r} but no project folder to resolve it from")
    root = Path(base).resolve()
    full = (root / PurePosixPath(stored)).resolve()
    if full != root and root not in full.parents:
        raise ProjectError(file, at, f"relative path {stored!r} escapes the project's folder {root}")
    return full


# ----------------------------------------------------------------------------- the project


def _software() -> dict:
    return {"name": "sketchanim", "version": __version__}


@dataclass(frozen=True)
class Project:
    """The content of a project file (plain JSON-like values, validated on reading).

    Attributes
    ----------
    sketches : tuple of dict
        ``sketchanim.sketch/1`` documents.
    queries : tuple of dict
        ``{"sketches": [int, ...], "curves": int (optional), "matches": <sketchanim.matches/1>
        or None, ...}``.
    blocks : tuple of dict
        The timeline's blocks (``sketchanim.sequence/1`` blocks; extra fields kept). A block
        added from a result carries ``query`` and ``result`` (:func:`validate_link`).
    retrieved_only : bool
        The sequence's ``retrieved_only`` flag.
    edits : tuple of dict
        The edit log: ``{"op": str, "params": dict, ...}`` in the order applied.
    database : DatabaseRef or None
    settings : dict
        JSON values.
    extra : dict
        Top-level fields this version does not know, written back unchanged.
    characters : tuple of sketchanim.storage.cast_files.Character
        Empty for a project of one character (the single form: everything above is that
        character's). Several: each character's sketches, queries, blocks, edits and own
        settings (:data:`~sketchanim.storage.cast_files.CHARACTER_SETTINGS`); then
        :attr:`sketches`, :attr:`queries`, :attr:`blocks` and :attr:`edits` are empty and
        :attr:`settings` holds the shared ones (:mod:`sketchanim.storage.cast_files`).
    """

    sketches: tuple = ()
    queries: tuple = ()
    blocks: tuple = ()
    retrieved_only: bool = False
    edits: tuple = ()
    database: DatabaseRef | None = None
    settings: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    characters: tuple = ()

    def sequence(self) -> dict:
        """The timeline as a ``sketchanim.sequence/1`` document (what export composes).

        Several characters: ``{"format", "characters": [{"name", "blocks", ...}, ...],
        "retrieved_only"}`` (no ``blocks``); each character's entry keeps the fields it was read
        with that this version does not know (``Character.sequence_extra``).
        """
        if self.characters:
            chars = []
            for ch in self.characters:
                e = {"name": ch.name, "blocks": [dict(b) for b in ch.project.blocks]}
                for k, v in (getattr(ch, "sequence_extra", None) or {}).items():
                    e.setdefault(k, v)
                chars.append(e)
            return {"format": SEQUENCE_FORMAT, "characters": chars, "retrieved_only": bool(self.retrieved_only)}
        return {"format": SEQUENCE_FORMAT, "blocks": [dict(b) for b in self.blocks],
                "retrieved_only": bool(self.retrieved_only)}

    def timeline(self, file: str = "<project>") -> Timeline:
        """The blocks as a :class:`~sketchanim.core.timeline.Timeline` (no database needed).

        Every block must carry its source's ``fps`` (written by :meth:`with_timeline`); a
        hand-written sequence without it is resolved with
        :func:`sketchanim.storage.sequence.timeline_from_document` and a database instead.
        """
        return timeline_from_blocks(self.blocks, self.retrieved_only, file)

    def with_timeline(self, timeline: Timeline, edits=None) -> "Project":
        """A copy holding ``timeline``'s blocks (and ``edits``, e.g. ``RecordingHistory.edits``).

        A block found by a query keeps ``info["query"]`` (index into :attr:`queries`) and
        ``info["result"]`` (rank in that query's ``matches.results``), written as the block's
        ``query`` and ``result``; a block placed by hand has neither. Set :attr:`queries` first.

        Raises
        ------
        ProjectError
            A block (of the timeline or of the edit log) names a query or result this
            project does not hold (``<project>: $.sequence.blocks[2].query: ...``): such a file
            could not be opened again, so none is made.
        """
        blocks = tuple(validate_links(blocks_from_timeline(timeline), self.queries, "$.sequence.blocks",
                                      "<project>"))
        edits = self.edits if edits is None else tuple(dict(e) for e in edits)
        for block, at in logged_blocks(edits, "$.edits"):
            validate_link(block, at, "<project>", self.queries)
        return replace(self, blocks=blocks, retrieved_only=timeline.retrieved_only, edits=edits)

    def history(self, file: str = "<project>") -> "RecordingHistory":
        """The edit log replayed (:meth:`RecordingHistory.replay`): the timeline with its undo
        and redo states as they were when the project was saved."""
        return RecordingHistory.replay(self.edits, file=file)

    # ------------------------------------------------------------------ to and from JSON

    def to_dict(self, base_dir=None) -> dict:
        """The ``sketchanim.project/1`` document; paths relative to ``base_dir`` where inside it.

        Several characters (:attr:`characters`): top-level ``sketches``, ``queries`` and
        ``edits`` are empty, ``sequence.characters`` holds their blocks and the top-level
        ``characters`` the rest (:mod:`sketchanim.storage.cast_files`); a project whose one
        character is the default ``"A"`` is written in the single form.
        """
        if self.characters:
            from .cast_files import several_to_dict  # it imports this module

            return several_to_dict(self, base_dir)
        d = self._header(base_dir)
        d["sketches"] = [dict(s) for s in self.sketches]
        d["queries"] = [dict(q) for q in self.queries]
        d["sequence"] = self.sequence()
        d["edits"] = [dict(e) for e in self.edits]
        d["settings"] = dict(self.settings)
        for k, v in self.extra.items():
            d.setdefault(k, v)
        return d

    def _header(self, base_dir=None) -> dict:
        """``format``, ``software`` and ``database`` of the document."""
        d: dict[str, Any] = {"format": PROJECT_FORMAT, "software": _software()}
        if self.database is not None:
            db: dict[str, Any] = {}
            if self.database.path is not None:
                db["path"] = _portable(self.database.path, None if base_dir is None else Path(base_dir))
            if self.database.sha256 is not None:
                db["sha256"] = self.database.sha256
            if self.database.clips is not None:
                db["clips"] = int(self.database.clips)
            d["database"] = db
        return d

    @classmethod
    def from_dict(cls, doc, file: str = "<project>", base_dir=None) -> "Project":
        """Validate a parsed project document.

        Parameters
        ----------
        doc : object
            Parsed JSON.
        file : str
            Named in error messages.
        base_dir : path, optional
            The project file's folder: relative paths are resolved against it.

        Raises
        ------
        ProjectVersionError
            A ``sketchanim.project/N`` of another version.
        ProjectError
            Anything else wrong, naming ``file`` and the JSON path.
        """
        c = _Check(file)
        if not isinstance(doc, dict):
            raise ProjectError(file, None, f"not a sketchanim project (the file holds {_kind(doc)}, not an object)")
        fmt = doc.get("format")
        if fmt != PROJECT_FORMAT:
            if isinstance(fmt, str) and fmt.startswith(PROJECT_FAMILY):
                raise ProjectVersionError(
                    file, "$.format", f"{fmt!r} is not a version this sketchanim reads ({PROJECT_FORMAT!r}); "
                    "it was probably written by a newer sketchanim: update sketchanim to open it")
            raise ProjectError(file, "$.format", f"is {fmt!r}: not a sketchanim project (expected {PROJECT_FORMAT!r})")

        database = None
        if doc.get("database") is not None:
            dbd = c.obj(doc["database"], "$.database")
            path = (resolve_path(dbd["path"], None if base_dir is None else Path(base_dir), file, "$.database.path")
                    if dbd.get("path") is not None else None)
            sha = dbd.get("sha256")
            if sha is not None and (not isinstance(sha, str) or len(sha) != 64
                                    or any(ch not in "0123456789abcdef" for ch in sha)):
                c.fail("$.database.sha256", f"must be 64 lower-case hex digits, got {sha!r}")
            clips = c.integer(dbd["clips"], "$.database.clips") if dbd.get("clips") is not None else None
            database = DatabaseRef(path, sha, clips)

        seq_doc = doc.get("sequence", {})
        if "characters" in doc or (isinstance(seq_doc, dict) and "characters" in seq_doc):
            from .cast_files import several_from_dict  # several characters (it imports this module)

            return several_from_dict(cls, doc, file, database)

        sketches = validate_sketches(doc.get("sketches", []), "$.sketches", file)
        queries = [validate_query(q, f"$.queries[{i}]", file, len(sketches))
                   for i, q in enumerate(c.arr(doc.get("queries", []), "$.queries"))]

        seq = validate_sequence(seq_doc, "$.sequence", file)
        seq["blocks"] = validate_links(seq["blocks"], queries, "$.sequence.blocks", file)

        edits = validate_edits(doc.get("edits", []), "$.edits", file, queries)
        settings = validate_settings(doc.get("settings", {}), "$.settings", file)
        extra = {k: v for k, v in doc.items() if k not in _KNOWN_KEYS}
        return cls(tuple(sketches), tuple(queries), tuple(seq["blocks"]), seq["retrieved_only"],
                   tuple(edits), database, settings, extra)


def validate_sketches(sketches, at: str, file: str) -> list:
    """A project's (or a character's) ``sketches``: every entry a ``sketchanim.sketch/1`` document."""
    c = _Check(file)
    sketches = c.arr(sketches, at)
    for i, s in enumerate(sketches):
        try:
            sketch_from_dict(s, "sketch")
        except (SketchFileError, SketchError) as exc:
            c.fail(f"{at}[{i}]", str(exc).removeprefix("sketch: "))
    return sketches


def validate_edits(edits, at: str, file: str, queries) -> list:
    """A project's (or a character's) edit log: ``{"op": str, "params": {...}}`` entries whose
    logged blocks link only into ``queries``; returns copies."""
    c = _Check(file)
    out = []
    for i, e in enumerate(c.arr(edits, at)):
        ea = f"{at}[{i}]"
        e = dict(c.obj(e, ea))
        c.string(e.get("op"), f"{ea}.op")
        e["params"] = dict(c.obj(e.get("params", {}), f"{ea}.params"))
        out.append(e)
    for block, ba in logged_blocks(out, at):
        validate_link(block, ba, file, queries)
    return out
