"""``.sketchanim`` project files: format, validation, atomic save, autosave and crash recovery.

The document (JSON, UTF-8)
--------------------------
::

    {"format": "sketchanim.project/1",
     "software": {"name": "sketchanim", "version": "0.1.0"},
     "database": {"path": "library.sqlite", "sha256": "...", "clips": 20},
     "sketches": [{"format": "sketchanim.sketch/1", ...}, ...],
     "queries": [{"sketches": [0], "matches": {"format": "sketchanim.matches/1", ...}}],
     "sequence": {"format": "sketchanim.sequence/1", "blocks": [...], "retrieved_only": false},
     "edits": [{"op": "add_block", "params": {...}}, ...],
     "settings": {"...": "..."}}

- ``sketches``: the drawings, ``sketchanim.sketch/1`` documents (FORMATS.md).
- ``queries``: each names the sketches it was asked with (indices into ``sketches``; several
  make one multi-pose query) and holds its ``sketchanim.matches/1`` result, or null when it
  has not been answered.
- ``sequence``: the resulting timeline, a ``sketchanim.sequence/1`` document, so that
  ``sketchanim export PROJECT.sketchanim`` reads it like a sequence file.
- ``edits``: the edit log, every operation applied to the timeline in order (``op``, its
  ``params``, optional ``label``), from which the timeline and its undo/redo states are
  rebuilt by replaying them on an empty one (:meth:`Project.history`).
- ``database``: which snapshot database the clip ids refer to: its path and a content hash
  (:func:`database_sha256`). The path is stored relative to the project's folder when the
  database lies inside it (a portable project folder), absolute otherwise (the user's data
  folder). A relative path is always resolved against the project file's folder and may not
  climb out of it.
- ``settings``: JSON values of the window (view, camera, query options); those this program
  reads back (``camera``, ``measurements``, ``audit_anchor``, ``calibration``, ``scene``) are
  checked on reading by :func:`validate_settings`.

Every field but ``format`` is optional on reading. Fields this version does not know are kept
(``Project.extra``) and written back, so a file from a newer 1.x writer survives a round trip;
a newer major version (``sketchanim.project/2``) is refused with :class:`ProjectVersionError`.
Validation errors are :class:`ProjectError` naming the file and the JSON path of the field at
fault, e.g. ``proj.sketchanim: $.queries[1].matches.results[0].score: must be in [0, 1]``.
The file is read by :func:`sketchanim.storage.jsonlimits.load_json_file` (at most
:data:`MAX_PROJECT_BYTES`, nesting, number and encoding limits; a NaN or infinity anywhere is
refused by its JSON path), and a block's numbers are bounded before anything is allocated from
them (:data:`MAX_CLIP_ID`, :data:`MAX_SOURCE_FRAME`, :data:`MAX_TIME_S`, :data:`MAX_YAW_DEG`,
:data:`MAX_FPS`).

Timeline and edit log
---------------------
Blocks are written by :func:`block_to_dict` (the sequence/1 fields plus the editor's ``fps`` and
``n_source_frames``, with the block's ``info`` entries as further fields), so :meth:`Project.timeline` rebuilds the
:class:`~sketchanim.core.timeline.Timeline` without a database. :class:`RecordingHistory` is the
timeline's :class:`~sketchanim.core.timeline.History` that logs every operation
(:func:`edit_record`: a ``Timeline`` method name with its arguments, or ``undo``, ``redo``,
``push``, ``clear``); :meth:`Project.history` replays a saved log into the same current
timeline with the same undo and redo states.

Saving and recovery
-------------------
:func:`save_project` writes atomically (temporary file in the same folder, fsync, ``os.replace``,
fsync of the folder) and then removes the autosave. :class:`Autosaver` (no Qt: the window calls
:meth:`Autosaver.maybe_save` from a timer) writes ``<name>.sketchanim.autosave`` beside the
project, or ``untitled-<id>.sketchanim.autosave`` in :func:`recovery_dir` for a project never
saved, at most every ``interval_s`` seconds while there are unsaved changes. After a crash,
:func:`recovery_available` says whether an autosave newer than the project exists and
:func:`recover` loads it.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import Any, Callable

from sketchanim.core.sketch import SketchError
from sketchanim.core.timeline import MAX_COMPOSED_FRAMES, Block, History, Timeline, TimelineError

from .atomic import atomic_write_text
from .jsonlimits import JsonInputError, find_nonfinite, load_json_file
from .jsonvalues import json_default
from .sketchfile import SketchFileError, sketch_from_dict

PROJECT_FORMAT = "sketchanim.project/1"
PROJECT_FAMILY = "sketchanim.project/"
PROJECT_VERSION = 1
PROJECT_SUFFIX = ".sketchanim"
AUTOSAVE_SUFFIX = ".autosave"
SEQUENCE_FORMAT = "sketchanim.sequence/1"
MATCHES_FORMAT = "sketchanim.matches/1"
SWAPS = ("none", "arms", "legs", "both")
DEFAULT_AUTOSAVE_S = 60.0

# Bounds of the numbers a block holds, checked on reading, before the database is asked or
# anything is allocated from them.
MAX_CLIP_ID = 2**63 - 1  # SQLite's INTEGER is 64-bit: a larger id raises OverflowError in sqlite3
MAX_SOURCE_FRAME = 10**8  # a source frame index: 10^8 frames are 230 hours at 120 fps
MAX_TIME_S = 24 * 3600.0  # |start| and duration, seconds: a day (a composition holds hours at most)
MAX_YAW_DEG = 1e6  # |yaw_deg|: some 2,800 turns, far inside the range where degrees stay exact
MAX_FPS = 100_000.0  # a block's source rate (the fastest capture systems record a few thousand)
# Largest project file read: sketches of 100,000-point strokes, long edit logs and their
# timelines fit; the decoded document takes about ten times its size in memory.
MAX_PROJECT_BYTES = 64 << 20

_KNOWN_KEYS = ("format", "software", "database", "sketches", "queries", "sequence", "edits", "settings")


class ProjectError(ValueError):
    """A project file that cannot be used. The message names the file and the JSON path.

    Attributes
    ----------
    file : str
        The project file (or ``"<project>"`` for a document not read from a file).
    pointer : str or None
        JSON path of the bad field (``$.sequence.blocks[2].to_frame``), None for the whole file.
    """

    def __init__(self, file: str, pointer: str | None, message: str):
        self.file, self.pointer, self.reason = str(file), pointer, message
        super().__init__(f"{file}: {pointer}: {message}" if pointer else f"{file}: {message}")


class ProjectVersionError(ProjectError):
    """The file is a sketchanim project of a version this sketchanim cannot read."""


# ----------------------------------------------------------------------------- validation helpers


class _Check:
    """Type checks that raise :class:`ProjectError` with the file and a JSON path."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, at: str, msg: str):
        raise ProjectError(self.file, at, msg)

    def obj(self, v, at: str) -> dict:
        if not isinstance(v, dict):
            self.fail(at, f"must be a JSON object, got {_kind(v)}")
        return v

    def arr(self, v, at: str) -> list:
        if not isinstance(v, list):
            self.fail(at, f"must be a JSON list, got {_kind(v)}")
        return v

    def integer(self, v, at: str, lo: int | None = 0, hi: int | None = None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            if isinstance(v, float) and v.is_integer():
                v = int(v)
            else:
                self.fail(at, f"must be an integer, got {_short(v)}")
        if lo is not None and v < lo:
            self.fail(at, f"must be >= {lo}, got {_short(v)}")
        if hi is not None and v > hi:
            self.fail(at, f"must be <= {hi:,}, got {_short(v)}")
        return int(v)

    def number(self, v, at: str, lo: float | None = None, hi: float | None = None, *,
               strict_lo: bool = False) -> float:
        if (isinstance(v, bool) or not isinstance(v, (int, float))
                or (isinstance(v, int) and not -1e308 <= v <= 1e308) or not math.isfinite(v)):
            self.fail(at, f"must be a finite number, got {_short(v)}")
        v = float(v)
        if lo is not None and (v <= lo if strict_lo else v < lo):
            self.fail(at, f"must be {'>' if strict_lo else '>='} {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            self.fail(at, f"must be <= {hi:g}, got {v:g}")
        return v

    def string(self, v, at: str, *, empty: bool = False) -> str:
        if not isinstance(v, str) or (not empty and not v):
            self.fail(at, f"must be a {'' if empty else 'non-empty '}string, got {_short(v)}")
        return v

    def optional(self, d: dict, key: str, at: str, check, *args, **kwargs):
        """``check(d[key], f"{at}.{key}", ...)`` when ``key`` is present and not null; None otherwise."""
        return None if d.get(key) is None else check(d[key], f"{at}.{key}", *args, **kwargs)

    def boolean(self, v, at: str) -> bool:
        if not isinstance(v, bool):
            self.fail(at, f"must be true or false, got {v!r}")
        return v


def _short(v) -> str:
    """``repr(v)`` cut to 60 characters (a 300-digit number or a long list in a message)."""
    r = repr(v)
    return r if len(r) <= 60 else f"{r[:40]}...{r[-12:]} ({_kind(v)} of {len(r):,} characters)"


def _kind(v) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(v), "a number" if isinstance(v, (int, float)) else type(v).__name__)


def validate_block(block, at: str = "$", file: str = "<sequence>") -> dict:
    """Check one ``sketchanim.sequence/1`` block; returns it (a dict) with ints and floats normalised.

    A block names its clip by ``clip_id`` (int) or ``source`` (the path as imported), or both;
    ``from_frame <= to_frame`` (inclusive source frames, >= 0); ``start`` (seconds);
    optional ``duration`` (seconds, > 0) and ``yaw_deg``; what the editor keeps beside them
    when present: ``fps`` (> 0, the source's rate) and ``n_source_frames`` (> ``to_frame``).
    Other fields (a block's ``info`` entries) are kept as they are.
    """
    c = _Check(file)
    b = dict(c.obj(block, at))
    if "clip_id" not in b and "source" not in b:
        c.fail(at, "a block needs a clip_id or a source")
    if "clip_id" in b:
        b["clip_id"] = c.integer(b["clip_id"], f"{at}.clip_id", lo=0, hi=MAX_CLIP_ID)
    if "source" in b:
        b["source"] = c.string(b["source"], f"{at}.source")
        if "\0" in b["source"]:
            c.fail(f"{at}.source", "must not hold a NUL character")
    for k in ("from_frame", "to_frame", "start"):
        if k not in b:
            c.fail(f"{at}.{k}", "missing")
    b["from_frame"] = c.integer(b["from_frame"], f"{at}.from_frame", lo=0, hi=MAX_SOURCE_FRAME)
    b["to_frame"] = c.integer(b["to_frame"], f"{at}.to_frame", lo=0, hi=MAX_SOURCE_FRAME)
    if b["to_frame"] < b["from_frame"]:
        c.fail(f"{at}.to_frame", f"must be >= from_frame ({b['from_frame']}), got {b['to_frame']}")
    b["start"] = c.number(b["start"], f"{at}.start", lo=-MAX_TIME_S, hi=MAX_TIME_S)
    if b.get("duration") is not None:
        b["duration"] = c.number(b["duration"], f"{at}.duration", lo=0.0, hi=MAX_TIME_S, strict_lo=True)
    if b.get("yaw_deg") is not None:
        b["yaw_deg"] = c.number(b["yaw_deg"], f"{at}.yaw_deg", lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
    if b.get("fps") is not None:
        b["fps"] = c.number(b["fps"], f"{at}.fps", lo=0.0, hi=MAX_FPS, strict_lo=True)
    if b.get("n_source_frames") is not None:
        n = b["n_source_frames"] = c.integer(b["n_source_frames"], f"{at}.n_source_frames", lo=1,
                                             hi=MAX_SOURCE_FRAME + 1)
        if b["to_frame"] >= n:
            c.fail(f"{at}.to_frame", f"{b['to_frame']} is past the clip's last frame {n - 1}")
    return b


def validate_sequence(doc, at: str = "$", file: str = "<sequence>") -> dict:
    """Check a ``sketchanim.sequence/1`` document; returns a normalised copy.

    Raises :class:`ProjectError` naming ``file`` and the JSON path of the bad field.
    """
    c = _Check(file)
    d = dict(c.obj(doc, at))
    fmt = d.get("format", SEQUENCE_FORMAT)
    if fmt != SEQUENCE_FORMAT:
        c.fail(f"{at}.format", f"is {fmt!r}, expected {SEQUENCE_FORMAT!r}")
    d["format"] = SEQUENCE_FORMAT
    blocks = c.arr(d.get("blocks", []), f"{at}.blocks")
    d["blocks"] = [validate_block(b, f"{at}.blocks[{i}]", file) for i, b in enumerate(blocks)]
    d["retrieved_only"] = c.boolean(d.get("retrieved_only", False), f"{at}.retrieved_only")
    return d


def validate_matches(doc, at: str = "$", file: str = "<matches>") -> dict:
    """Check a ``sketchanim.matches/1`` document (results sorted by score, fields typed)."""
    c = _Check(file)
    d = c.obj(doc, at)
    if d.get("format") != MATCHES_FORMAT:
        c.fail(f"{at}.format", f"is {d.get('format')!r}, expected {MATCHES_FORMAT!r}")
    if "query_index" in d:
        c.integer(d["query_index"], f"{at}.query_index")
    if "elapsed_ms" in d:
        c.number(d["elapsed_ms"], f"{at}.elapsed_ms", lo=0.0)
    results = c.arr(d.get("results", []), f"{at}.results")
    prev = math.inf
    for i, r in enumerate(results):
        ra = f"{at}.results[{i}]"
        c.obj(r, ra)
        for k in ("clip_id", "frame", "score"):
            if k not in r:
                c.fail(f"{ra}.{k}", "missing")
        c.integer(r["clip_id"], f"{ra}.clip_id", hi=MAX_CLIP_ID)
        c.integer(r["frame"], f"{ra}.frame", hi=MAX_SOURCE_FRAME)
        score = c.number(r["score"], f"{ra}.score")
        if not 0.0 <= score <= 1.0:
            c.fail(f"{ra}.score", f"must be in [0, 1], got {score:g}")
        if score > prev + 1e-12:
            c.fail(f"{ra}.score", f"results must be sorted by score, best first ({score:g} after {prev:g})")
        prev = score
        if "source" in r:
            c.string(r["source"], f"{ra}.source")
        if "time" in r:
            c.number(r["time"], f"{ra}.time", lo=0.0)
        if "camera" in r:
            cam = c.obj(r["camera"], f"{ra}.camera")
            for k in ("azimuth_deg", "elevation_deg"):
                if k in cam:
                    c.number(cam[k], f"{ra}.camera.{k}")
        if "swap" in r and r["swap"] not in SWAPS:
            c.fail(f"{ra}.swap", f"must be one of {', '.join(SWAPS)}, got {r['swap']!r}")
    return d


_HEX = frozenset("0123456789abcdef")
MAX_COORD_M = 1e6  # a scene position or ground height, metres (1000 km)
MAX_SIZE_PX = 1_000_000  # an image side, pixels


def _sha256(c: _Check, v, at: str) -> str:
    if not isinstance(v, str) or len(v) != 64 or not set(v) <= _HEX:
        c.fail(at, f"must be 64 lower-case hex digits, got {_short(v)}")
    return v


def _vector(c: _Check, v, at: str, n: int, bound: float) -> list:
    c.arr(v, at)
    if len(v) != n:
        c.fail(at, f"must be a list of {n} numbers, got {_short(v)}")
    return [c.number(x, f"{at}[{i}]", lo=-bound, hi=bound) for i, x in enumerate(v)]


def _strings(c: _Check, d: dict, at: str, keys) -> None:
    for k in keys:
        if d.get(k) is not None:
            c.string(d[k], f"{at}.{k}", empty=True)


def validate_settings(settings, at: str = "$.settings", file: str = "<project>") -> dict:
    """Check the settings this program reads back; returns a copy (other keys kept as they are).

    Checked, each only when present and not null (types, finite numbers within bounds, the
    fields the readers need):

    - ``camera`` (the report's render camera): ``azimuth_deg``, ``elevation_deg`` (-90..90),
      ``distance_m`` (> 0);
    - ``measurements``: a list of ``{"frame": int, "a": joint, "b": joint or null,
      "label": str, "ground_y": m}``;
    - ``audit_anchor``: ``{"entries": int >= 0, "head": str or null, ...}`` (the audit log's
      anchor, :mod:`sketchanim.storage.audit`; further string fields such as ``key`` kept);
    - ``calibration``: ``{"height_m": m, "limbs_m": {limb: m}}`` (its ranges are
      :class:`sketchanim.core.calibrate.Calibration`'s);
    - ``scene`` (:mod:`sketchanim.storage.scene`): ``meshes``, ``images``, ``placements`` with
      their fields (paths non-empty strings, ``sha256`` 64 hex digits, positions, scales).

    Raises :class:`ProjectError` naming ``file`` and the JSON path (``$.settings.camera.azimuth_deg``).
    """
    c = _Check(file)
    d = dict(c.obj(settings, at))
    if d.get("camera") is not None:
        ca = f"{at}.camera"
        cam = c.obj(d["camera"], ca)
        c.optional(cam, "azimuth_deg", ca, c.number, lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
        c.optional(cam, "elevation_deg", ca, c.number, lo=-90.0, hi=90.0)
        c.optional(cam, "distance_m", ca, c.number, lo=0.0, hi=MAX_COORD_M, strict_lo=True)
    if d.get("measurements") is not None:
        for i, m in enumerate(c.arr(d["measurements"], f"{at}.measurements")):
            ma = f"{at}.measurements[{i}]"
            c.obj(m, ma)
            for k in ("frame", "a"):
                if k not in m:
                    c.fail(f"{ma}.{k}", "missing")
            c.integer(m["frame"], f"{ma}.frame", hi=MAX_COMPOSED_FRAMES)
            c.string(m["a"], f"{ma}.a")
            if m.get("b") is not None:
                c.string(m["b"], f"{ma}.b")
            _strings(c, m, ma, ("label",))
            c.optional(m, "ground_y", ma, c.number, lo=-MAX_COORD_M, hi=MAX_COORD_M)
    if d.get("audit_anchor") is not None:
        aa = f"{at}.audit_anchor"
        anchor = c.obj(d["audit_anchor"], aa)
        c.optional(anchor, "entries", aa, c.integer, hi=MAX_AUDIT_ENTRIES)
        _strings(c, anchor, aa, ("head", "key"))
    if d.get("calibration") is not None:
        ka = f"{at}.calibration"
        cal = c.obj(d["calibration"], ka)
        if "height_m" not in cal:
            c.fail(f"{ka}.height_m", "missing")
        c.number(cal["height_m"], f"{ka}.height_m")
        if cal.get("limbs_m") is not None:
            for k, v in c.obj(cal["limbs_m"], f"{ka}.limbs_m").items():
                c.number(v, f"{ka}.limbs_m.{k}")
    if d.get("scene") is not None:
        _validate_scene(c, d["scene"], f"{at}.scene")
    return d


MAX_AUDIT_ENTRIES = 10**9  # an anchor's entry count (a log appends a few entries per save)


def _validate_scene(c: _Check, scene, at: str) -> None:
    sc = c.obj(scene, at)
    for i, m in enumerate(c.arr(sc.get("meshes") or [], f"{at}.meshes")):
        ma = f"{at}.meshes[{i}]"
        c.obj(m, ma)
        c.string(m.get("path"), f"{ma}.path")
        _sha256(c, m.get("sha256"), f"{ma}.sha256")
        c.optional(m, "scale", ma, c.number, lo=0.0, hi=MAX_COORD_M, strict_lo=True)
        if m.get("up_axis") is not None and m["up_axis"] not in ("y", "z"):
            c.fail(f"{ma}.up_axis", f"must be 'y' or 'z', got {_short(m['up_axis'])}")
        if m.get("position") is not None:
            _vector(c, m["position"], f"{ma}.position", 3, MAX_COORD_M)
        c.optional(m, "yaw_deg", ma, c.number, lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
        _strings(c, m, ma, ("label",))
    for i, im in enumerate(c.arr(sc.get("images") or [], f"{at}.images")):
        ia = f"{at}.images[{i}]"
        c.obj(im, ia)
        c.string(im.get("path"), f"{ia}.path")
        _sha256(c, im.get("sha256"), f"{ia}.sha256")
        if "metres_per_pixel" not in im:
            c.fail(f"{ia}.metres_per_pixel", "missing")
        c.number(im["metres_per_pixel"], f"{ia}.metres_per_pixel", lo=0.0, hi=MAX_COORD_M, strict_lo=True)
        size = c.arr(im.get("size_px"), f"{ia}.size_px")
        if len(size) != 2:
            c.fail(f"{ia}.size_px", f"must be [width, height] in pixels, got {_short(size)}")
        for k, v in enumerate(size):
            c.integer(v, f"{ia}.size_px[{k}]", lo=1, hi=MAX_SIZE_PX)
        if im.get("origin_px") is not None:
            _vector(c, im["origin_px"], f"{ia}.origin_px", 2, MAX_COORD_M)
        if im.get("position") is not None:
            _vector(c, im["position"], f"{ia}.position", 2, MAX_COORD_M)
        c.optional(im, "yaw_deg", ia, c.number, lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)
        _strings(c, im, ia, ("label",))
    for i, pl in enumerate(c.arr(sc.get("placements") or [], f"{at}.placements")):
        pa = f"{at}.placements[{i}]"
        c.obj(pl, pa)
        if "block" not in pl:
            c.fail(f"{pa}.block", "missing")
        c.integer(pl["block"], f"{pa}.block", hi=MAX_SOURCE_FRAME)
        if "position" not in pl:
            c.fail(f"{pa}.position", "missing")
        _vector(c, pl["position"], f"{pa}.position", 2, MAX_COORD_M)
        c.optional(pl, "facing_deg", pa, c.number, lo=-MAX_YAW_DEG, hi=MAX_YAW_DEG)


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
    from .db import Database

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
        from .db import Database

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
    from sketchanim import __version__

    return {"name": "sketchanim", "version": __version__}


@dataclass(frozen=True)
class Project:
    """The content of a project file (plain JSON-like values, validated on reading).

    Attributes
    ----------
    sketches : tuple of dict
        ``sketchanim.sketch/1`` documents.
    queries : tuple of dict
        ``{"sketches": [int, ...], "matches": <sketchanim.matches/1> or None, ...}``.
    blocks : tuple of dict
        The timeline's blocks (``sketchanim.sequence/1`` blocks; extra fields kept).
    retrieved_only : bool
        The sequence's ``retrieved_only`` flag.
    edits : tuple of dict
        The edit log: ``{"op": str, "params": dict, ...}`` in the order applied.
    database : DatabaseRef or None
    settings : dict
        JSON values.
    extra : dict
        Top-level fields this version does not know, written back unchanged.
    """

    sketches: tuple = ()
    queries: tuple = ()
    blocks: tuple = ()
    retrieved_only: bool = False
    edits: tuple = ()
    database: DatabaseRef | None = None
    settings: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def sequence(self) -> dict:
        """The timeline as a ``sketchanim.sequence/1`` document (what export composes)."""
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
        """A copy holding ``timeline``'s blocks (and ``edits``, e.g. ``RecordingHistory.edits``)."""
        return replace(self, blocks=blocks_from_timeline(timeline), retrieved_only=timeline.retrieved_only,
                       edits=self.edits if edits is None else tuple(dict(e) for e in edits))

    def history(self, file: str = "<project>") -> "RecordingHistory":
        """The edit log replayed (:meth:`RecordingHistory.replay`): the timeline with its undo
        and redo states as they were when the project was saved."""
        return RecordingHistory.replay(self.edits, file=file)

    # ------------------------------------------------------------------ to and from JSON

    def to_dict(self, base_dir=None) -> dict:
        """The ``sketchanim.project/1`` document; paths relative to ``base_dir`` where inside it."""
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
        d["sketches"] = [dict(s) for s in self.sketches]
        d["queries"] = [dict(q) for q in self.queries]
        d["sequence"] = self.sequence()
        d["edits"] = [dict(e) for e in self.edits]
        d["settings"] = dict(self.settings)
        for k, v in self.extra.items():
            d.setdefault(k, v)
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

        sketches = c.arr(doc.get("sketches", []), "$.sketches")
        for i, s in enumerate(sketches):
            try:
                sketch_from_dict(s, "sketch")
            except (SketchFileError, SketchError) as exc:
                c.fail(f"$.sketches[{i}]", str(exc).removeprefix("sketch: "))

        queries = []
        for i, q in enumerate(c.arr(doc.get("queries", []), "$.queries")):
            at = f"$.queries[{i}]"
            q = dict(c.obj(q, at))
            idx = c.arr(q.get("sketches", []), f"{at}.sketches")
            for k, v in enumerate(idx):
                c.integer(v, f"{at}.sketches[{k}]")
                if v >= len(sketches):
                    c.fail(f"{at}.sketches[{k}]", f"sketch index {v} is out of range (the project has "
                           f"{len(sketches)} sketches)")
            q["sketches"] = [int(v) for v in idx]
            if q.get("matches") is not None:
                validate_matches(q["matches"], f"{at}.matches", file)
            q.setdefault("matches", None)
            queries.append(q)

        seq = validate_sequence(doc.get("sequence", {}), "$.sequence", file)

        edits = []
        for i, e in enumerate(c.arr(doc.get("edits", []), "$.edits")):
            at = f"$.edits[{i}]"
            e = dict(c.obj(e, at))
            c.string(e.get("op"), f"{at}.op")
            e["params"] = dict(c.obj(e.get("params", {}), f"{at}.params"))
            edits.append(e)

        settings = validate_settings(doc.get("settings", {}), "$.settings", file)
        extra = {k: v for k, v in doc.items() if k not in _KNOWN_KEYS}
        return cls(tuple(sketches), tuple(queries), tuple(seq["blocks"]), seq["retrieved_only"],
                   tuple(edits), database, settings, extra)


# ----------------------------------------------------------------------------- timeline and edit log

# Fields of a project block; any other field is an entry of the block's info (the convention of
# sketchanim.storage.sequence, so both read each other's blocks the same way).
BLOCK_FIELDS = ("clip_id", "source", "from_frame", "to_frame", "start", "duration", "yaw_deg", "fps",
                "n_source_frames")
_BLOCK_TAG = "sketchanim.block"
_TIMELINE_TAG = "sketchanim.timeline"
_EDIT_OPS = ("add", "append", "remove", "replace_block", "trim_start", "trim_end", "trim", "resample",
             "rotate", "move", "set_info", "with_retrieved_only")
HISTORY_OPS = _EDIT_OPS + ("undo", "redo", "push", "clear")


def sequence_fields(block: Block) -> dict:
    """The ``sketchanim.sequence/1`` fields of a timeline block (optional ones only when set)."""
    d: dict[str, Any] = {}
    if block.clip_id is not None:
        d["clip_id"] = block.clip_id
    if block.source is not None:
        d["source"] = block.source
    d.update(from_frame=block.from_frame, to_frame=block.to_frame, start=block.start)
    if block.duration is not None:
        d["duration"] = block.duration
    if block.yaw_deg:
        d["yaw_deg"] = block.yaw_deg
    return d


def block_to_dict(block: Block) -> dict:
    """A timeline block as a project block: the ``sketchanim.sequence/1`` fields, plus ``fps`` and
    ``n_source_frames`` so that it is rebuilt without a database, and the entries of ``info``
    (JSON values) beside them (entries named like a block field are left out)."""
    d = sequence_fields(block)
    d["fps"] = block.fps
    if block.n_source_frames is not None:
        d["n_source_frames"] = block.n_source_frames
    d.update({str(k): v for k, v in block.info.items() if k not in BLOCK_FIELDS})
    return d


def block_from_dict(d, at: str = "$", file: str = "<project>") -> Block:
    """Inverse of :func:`block_to_dict` (validated; ``fps`` required)."""
    b = validate_block(d, at, file)
    if b.get("fps") is None:
        raise ProjectError(file, f"{at}.fps", "missing: a block needs its source's frame rate to be rebuilt "
                           "without the database")
    try:
        return Block(from_frame=b["from_frame"], to_frame=b["to_frame"], start=b["start"], fps=b["fps"],
                     clip_id=b.get("clip_id"), source=b.get("source"), duration=b.get("duration"),
                     yaw_deg=b.get("yaw_deg") or 0.0, n_source_frames=b.get("n_source_frames"),
                     info={k: v for k, v in b.items() if k not in BLOCK_FIELDS})
    except TimelineError as exc:
        raise ProjectError(file, at, str(exc)) from None


def blocks_from_timeline(timeline: Timeline) -> tuple[dict, ...]:
    """Every block of ``timeline`` (in index order) as :func:`block_to_dict`."""
    return tuple(block_to_dict(b) for b in timeline.blocks)


def timeline_from_blocks(blocks, retrieved_only: bool = False, file: str = "<project>",
                         at: str = "$.sequence.blocks") -> Timeline:
    """A Timeline from project blocks (each with ``fps``); errors name ``file`` and ``at[i]``."""
    return Timeline(tuple(block_from_dict(b, f"{at}[{i}]", file) for i, b in enumerate(blocks)),
                    retrieved_only=bool(retrieved_only))


def _encode(v):
    if isinstance(v, Block):
        return {_BLOCK_TAG: block_to_dict(v)}
    if isinstance(v, Timeline):
        return {_TIMELINE_TAG: {"blocks": list(blocks_from_timeline(v)), "retrieved_only": v.retrieved_only}}
    if isinstance(v, (list, tuple)):
        return [_encode(x) for x in v]
    if hasattr(v, "items"):
        return {str(k): _encode(x) for k, x in v.items()}
    return v


def _decode(v, at: str, file: str):
    if isinstance(v, dict):
        if set(v) == {_BLOCK_TAG}:
            return block_from_dict(v[_BLOCK_TAG], f"{at}.{_BLOCK_TAG}", file)
        if set(v) == {_TIMELINE_TAG}:
            t = _Check(file).obj(v[_TIMELINE_TAG], f"{at}.{_TIMELINE_TAG}")
            return timeline_from_blocks(_Check(file).arr(t.get("blocks", []), f"{at}.{_TIMELINE_TAG}.blocks"),
                                        t.get("retrieved_only", False), file, f"{at}.{_TIMELINE_TAG}.blocks")
        return {k: _decode(x, f"{at}.{k}", file) for k, x in v.items()}
    if isinstance(v, list):
        return [_decode(x, f"{at}[{i}]", file) for i, x in enumerate(v)]
    return v


def edit_record(op: str, *args, label: str | None = None, **kwargs) -> dict:
    """The edit-log entry of one operation: ``{"op": op, "params": {"args": [...], "kwargs": {...}}}``.

    ``op`` is a :class:`~sketchanim.core.timeline.Timeline` edit method (``add``, ``trim_start``,
    ``rotate``, ...) called with ``args``/``kwargs``, or ``undo``, ``redo``, ``push`` (a timeline
    made elsewhere, the argument), ``clear``. Blocks and timelines among the arguments are
    written as ``{"sketchanim.block": {...}}`` / ``{"sketchanim.timeline": {...}}``.
    """
    if op not in HISTORY_OPS:
        raise ValueError(f"unknown timeline operation {op!r} (one of {', '.join(HISTORY_OPS)})")
    e: dict[str, Any] = {"op": op, "params": {"args": _encode(list(args)), "kwargs": _encode(dict(kwargs))}}
    if label is not None:
        e["label"] = str(label)
    return e


class RecordingHistory(History):
    """:class:`~sketchanim.core.timeline.History` that also keeps the edit log of a project.

    Every :meth:`do`, :meth:`undo`, :meth:`redo`, :meth:`push` and :meth:`clear` appends its
    :func:`edit_record` to :attr:`edits`; :meth:`replay` rebuilds the same history (current
    timeline, undo and redo states) from a saved log.
    """

    def __init__(self, timeline: Timeline | None = None, *, limit: int = 500, on_change=None):
        self._log: list[dict] = []
        self._quiet = False
        super().__init__(timeline, limit=limit, on_change=on_change)
        if timeline is not None:
            # The starting state is not an undoable step: replayed as clear(timeline).
            self._log.append(edit_record("clear", timeline))

    @property
    def edits(self) -> tuple[dict, ...]:
        return tuple(self._log)

    def do(self, operation: str, *args, label: str | None = None, **kwargs) -> Timeline:
        if operation not in _EDIT_OPS:
            raise TimelineError(f"timeline operation {operation!r} cannot be recorded (one of {', '.join(_EDIT_OPS)})")
        entry = edit_record(operation, *args, label=label, **kwargs)
        self._quiet = True
        try:
            out = super().do(operation, *args, label=label, **kwargs)
        finally:
            self._quiet = False
        self._log.append(entry)
        return out

    def push(self, timeline: Timeline, label: str = "edit") -> Timeline:
        out = super().push(timeline, label)
        if not self._quiet:
            self._log.append(edit_record("push", timeline, label=label))
        return out

    def undo(self) -> Timeline:
        out = super().undo()
        self._log.append({"op": "undo", "params": {}})
        return out

    def redo(self) -> Timeline:
        out = super().redo()
        self._log.append({"op": "redo", "params": {}})
        return out

    def clear(self, timeline: Timeline | None = None) -> None:
        super().clear(timeline)
        self._log.append(edit_record("clear", *(() if timeline is None else (timeline,))))

    @classmethod
    def replay(cls, edits, *, limit: int = 500, file: str = "<project>", at: str = "$.edits") -> "RecordingHistory":
        """The history an edit log describes, replayed on an empty timeline.

        Raises
        ------
        ProjectError
            Naming ``file`` and ``$.edits[i]`` for an unknown operation, bad parameters or an
            edit that fails on the replayed timeline (a log that does not fit its project).
        """
        h = cls(limit=limit)
        for i, e in enumerate(edits):
            ea = f"{at}[{i}]"
            e = _Check(file).obj(e, ea)
            op = e.get("op")
            if op not in HISTORY_OPS:
                raise ProjectError(file, f"{ea}.op", f"unknown timeline operation {op!r} "
                                   f"(one of {', '.join(HISTORY_OPS)})")
            params = _Check(file).obj(e.get("params", {}), f"{ea}.params")
            args = _decode(_Check(file).arr(params.get("args", []), f"{ea}.params.args"), f"{ea}.params.args", file)
            kwargs = _decode(_Check(file).obj(params.get("kwargs", {}), f"{ea}.params.kwargs"),
                             f"{ea}.params.kwargs", file)
            label = e.get("label")
            try:
                if op == "undo":
                    h.undo()
                elif op == "redo":
                    h.redo()
                elif op == "clear":
                    h.clear(*args)
                elif op == "push":
                    h.push(*args, **({} if label is None else {"label": label}))
                else:
                    h.do(op, *args, label=label, **kwargs)
            except (TimelineError, TypeError) as exc:
                raise ProjectError(file, ea, f"{op} cannot be replayed: {exc}") from None
        return h


# ----------------------------------------------------------------------------- files


def _dumps(project: Project, base_dir, file: str) -> str:
    try:
        return json.dumps(project.to_dict(base_dir), indent=1, ensure_ascii=False, allow_nan=False,
                          default=json_default) + "\n"
    except (TypeError, ValueError) as exc:
        raise ProjectError(file, None, f"cannot be written as JSON: {exc}") from None


def _read(path: Path, base_dir: Path) -> Project:
    try:
        # NaN is let through the decoder so that the fields' own checks name it first (a sketch's
        # "stroke 0 (spine): point 4 has a non-finite time"); any left after them is refused below.
        doc = load_json_file(path, max_bytes=MAX_PROJECT_BYTES, what="a project file", allow_nonfinite=True)
    except FileNotFoundError:
        raise ProjectError(str(path), None, "no such file") from None
    except OSError as exc:
        raise ProjectError(str(path), None, f"cannot read ({exc.strerror or exc})") from None
    except JsonInputError as exc:  # too large, not UTF-8, too deep, huge numbers, not JSON
        raise ProjectError(exc.file, exc.place if exc.place and exc.place.startswith("$") else None,
                           exc.reason if exc.place and exc.place.startswith("$") else exc.detail) from None
    project = Project.from_dict(doc, str(path), base_dir)
    bad = find_nonfinite(doc)
    if bad is not None:  # in a free-form field (settings, a block's info): not JSON, not writable
        raise ProjectError(str(path), *bad)
    return project


def load_project(path) -> Project:
    """Read and validate a ``.sketchanim`` file (relative paths resolved against its folder).

    Raises :class:`ProjectError` (or :class:`ProjectVersionError`) naming the file and the JSON
    path of the bad field.
    """
    p = Path(path)
    return _read(p, p.resolve().parent)


def save_project(path, project: Project) -> Path:
    """Write ``project`` to ``path`` atomically, then remove its now stale autosave.

    Raises :class:`ProjectError` when a value cannot be written as JSON (nothing is written),
    ``OSError`` when the file cannot be written (the previous file is left intact).
    """
    p = Path(path)
    text = _dumps(project, p.resolve().parent, str(p))
    atomic_write_text(p, text)
    discard_autosave(p)
    return p


def autosave_path(path) -> Path:
    """``<name>.sketchanim.autosave`` beside the project file ``path``."""
    p = Path(path)
    return p.with_name(p.name + AUTOSAVE_SUFFIX)


def recovery_dir() -> Path:
    """Where autosaves of never-saved projects go: ``<data dir>/recovery``.

    The data dir is :func:`sketchanim.storage.paths.data_dir`.
    """
    from .paths import data_dir

    return data_dir() / "recovery"


def recovery_available(path) -> bool:
    """True when an autosave of the project ``path`` exists and is newer than the project
    (or the project file is gone): the last session ended with unsaved changes."""
    a = autosave_path(path)
    try:
        at = a.stat().st_mtime_ns
    except OSError:
        return False
    try:
        return at > Path(path).stat().st_mtime_ns
    except OSError:
        return True


def recover(path) -> Project:
    """The project ``path`` as its autosave holds it (relative paths resolved against the
    project's folder). Raises :class:`ProjectError` naming the autosave when there is none or it
    is unreadable. The autosave stays until the project is saved or :func:`discard_autosave`."""
    p = Path(path)
    a = autosave_path(p)
    if not a.exists():
        raise ProjectError(str(a), None, f"no autosave to recover {p.name} from")
    return _read(a, p.resolve().parent)


def discard_autosave(path) -> bool:
    """Remove the autosave of project ``path``; True when there was one."""
    try:
        autosave_path(path).unlink()
        return True
    except FileNotFoundError:
        return False


def untitled_recoveries(folder=None) -> list[Path]:
    """Autosaves of never-saved projects in ``folder`` (default :func:`recovery_dir`), newest
    first; open one with :func:`load_project` (its paths are absolute)."""
    d = Path(folder) if folder is not None else recovery_dir()
    if not d.is_dir():
        return []
    found = [p for p in d.glob(f"*{PROJECT_SUFFIX}{AUTOSAVE_SUFFIX}") if p.is_file()]
    return sorted(found, key=lambda p: (p.stat().st_mtime_ns, p.name), reverse=True)


class Autosaver:
    """Periodic autosave of a project while it has unsaved changes (no Qt, no threads).

    The window calls :meth:`mark_dirty` on every change, :meth:`maybe_save` from a timer (every
    few seconds) and :meth:`mark_saved` after an explicit save. An autosave is written once the
    oldest unsaved change is ``interval_s`` old, so at most that much work is lost in a crash.

    Parameters
    ----------
    snapshot : callable () -> Project
        Builds the project's current content (called only when an autosave is written).
    project_path : path, optional
        The project file; None for a project never saved (autosaves then go to
        ``recovery_dir / "untitled-<id>.sketchanim.autosave"``).
    interval_s : float
        Seconds between an unsaved change and its autosave.
    recovery_dir : path, optional
        Folder for untitled autosaves (default :func:`recovery_dir`).
    clock : callable () -> float
        Seconds (``time.monotonic``); ``now`` arguments use the same clock.

    Attributes
    ----------
    last_error : OSError or None
        Why the last autosave failed (disk full, folder gone); the changes stay dirty and the
        next :meth:`maybe_save` tries again. A failed autosave never raises into the window's
        timer.
    """

    def __init__(self, snapshot: Callable[[], Project], project_path=None, *,
                 interval_s: float = DEFAULT_AUTOSAVE_S, recovery_dir=None,
                 clock: Callable[[], float] = time.monotonic):
        if not interval_s > 0:
            raise ValueError(f"interval_s must be positive, got {interval_s}")
        self._snapshot = snapshot
        self._path = None if project_path is None else Path(project_path)
        self.interval_s = float(interval_s)
        self._recovery_dir = None if recovery_dir is None else Path(recovery_dir)
        self._clock = clock
        self._token = uuid.uuid4().hex[:12]
        self._dirty_since: float | None = None
        self.last_error: OSError | None = None
        self.last_saved: Path | None = None

    @property
    def project_path(self) -> Path | None:
        return self._path

    @property
    def dirty(self) -> bool:
        return self._dirty_since is not None

    @property
    def autosave_path(self) -> Path:
        """Where the next autosave goes."""
        if self._path is not None:
            return autosave_path(self._path)
        folder = self._recovery_dir if self._recovery_dir is not None else recovery_dir()
        return folder / f"untitled-{self._token}{PROJECT_SUFFIX}{AUTOSAVE_SUFFIX}"

    def mark_dirty(self, now: float | None = None) -> None:
        """Record an unsaved change (the first one since the last save starts the countdown)."""
        if self._dirty_since is None:
            self._dirty_since = self._clock() if now is None else float(now)

    def mark_saved(self, project_path=None) -> None:
        """The project was saved explicitly (to ``project_path`` when given: Save As).

        Clears the dirty state and removes the autosave this helper wrote for the old name
        (an untitled one in the recovery folder, or the previous name's).
        """
        old = self.autosave_path
        if project_path is not None:
            self._path = Path(project_path)
        if old != self.autosave_path:
            try:
                old.unlink()
            except OSError:
                pass
        self._dirty_since = None
        self.last_error = None

    def maybe_save(self, now: float | None = None) -> Path | None:
        """Write the autosave when due; returns its path, or None when nothing was written."""
        now = self._clock() if now is None else float(now)
        if self._dirty_since is None or now - self._dirty_since < self.interval_s:
            return None
        return self.save_now(now)

    def save_now(self, now: float | None = None) -> Path | None:
        """Write the autosave now (if there are changes); None when nothing was written or it failed."""
        if self._dirty_since is None:
            return None
        target = self.autosave_path
        base = None if self._path is None else self._path.resolve().parent
        text = _dumps(self._snapshot(), base, str(target))
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(target, text)
        except OSError as exc:
            self.last_error = exc
            return None
        self.last_error = None
        self.last_saved = target
        self._dirty_since = None
        return target

    def discard(self) -> None:
        """Remove the current autosave (the user chose not to keep the changes)."""
        try:
            self.autosave_path.unlink()
        except OSError:
            pass
        self._dirty_since = None
