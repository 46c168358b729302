"""One verification of everything a forensic report states: ``sketchanim verify`` and ``report`` both run it.

:func:`verify_input` takes a project (``.sketchanim``) or a ``sketchanim.sequence/1`` file and
checks, without writing anything:

- **the sources**: every source file the composition uses is re-hashed now (``sha256_now``,
  the file at the absolute path recorded at import; an AMC's ASF skeleton file too). A file
  missing, unreadable or with another sha256 than the one in the database's ``sources`` table
  is not verified;
- **the stored motion**: every clip the input uses must still hold the arrays that were
  imported (``Database.motion_problem``: the arrays validate and hash to the sha256 recorded at
  import);
- **the clips of a project**: the signed ``project.save`` entry records what each block's clip
  was in the database when the project was saved (:data:`IDENTITY_FIELDS`: source path, its
  sha256 and its ASF's, ``motion_sha256``, fps, frame count, take); each must be the same now,
  so that a database edited to name other files, other motion or another frame rate fails;
- **the audit log** of a project (:func:`sketchanim.storage.audit.verify` with the project's
  anchor and file): anything but ``"verified"`` (``"unsigned"``, ``"failed"``, ``"absent"``) is
  a problem. A sequence file has no log;
- **the database**: opened read-only; a file this program did not make (foreign or hostile
  schema, not SQLite) is refused at opening, and the refusal is a problem;
- **the scene files** of a project (meshes and images, with the sha256 recorded when they were
  added) re-hashed now;
- **the queries behind the blocks** of a project: a block's link (``query`` / ``result``) must
  name a result of the block's own clip (a matched frame outside its window is a warning);
  every result of a linked query must name a clip of the database with that source, its
  ``curves`` must be its sketches' motion and rotation strokes, and the query asked again
  (``Library.query``, read-only) must give the recorded ranks up to the one chosen (clip,
  frame, score within :data:`SCORE_TOLERANCE`): a problem when the database has the content
  the project was saved with, a warning that the library changed otherwise. That content is
  the ``database_sha256`` the last verified signed ``project.save`` records (the project's
  ``database.sha256`` must be the same, else a problem; a recorded None means it is not known
  to have changed, so a query that does not reproduce is a problem); only a save written
  before saves recorded it leaves the decision to the project's own ``database.sha256``.

The source keys (``"s1"``, ``"s2"``, ...) are those of the provenance document: sources in the
order of their first block in time (:func:`sketchanim.core.compose.compose`).

A project or sequence of several characters is checked for every character by
:func:`sketchanim.storage.verify_cast.check_cast` (sources keyed over the scene, query links
into each character's own queries, placements, retrieved-only), each problem naming the
character; :attr:`Verification.characters` lists them.

Public API (Qt-free)::

    verify_input(input_path, db=None) -> Verification
    Verification.ok, .problems, .warnings, .sources, .audit, .database, .scene_files, .input
    Verification.to_dict() -> {"ok": bool, "problems": [str], ...}   # FORMATS.md's "verification"
    Verification.protected_paths() -> tuple[Path, ...]   # what an output must never overwrite
    open_database_read_only(path) -> Database
    source_keys(timeline) -> dict[int | str, str]        # Block.key -> "s1", ...
    clip_identities(database, clip_ids) -> dict          # what a project.save records per clip
    project_clip_identities(project) -> dict | None      # the same from the project's database
    block_link(info) -> (query, result) | None           # a block's link to the result it was added from
    link_problem(block, query, result, rec) -> str | None   # the result names another clip
    link_notes(block, rec) -> [str]                      # matched frames outside the block's window
    link_frames(rec) -> [int]                            # a result's frame and its key poses' frames
    VerifyError(ValueError)                              # unusable input (one line, names the file)
"""

from __future__ import annotations

import copy
import datetime as _dt
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from sketchanim.core.skeleton import CANONICAL_NAMES
from sketchanim.core.timeline import TimelineError

from .db import Database, DatabaseError, DatabaseNotFoundError, clip_motion_digest, default_path
from .filehash import file_sha256
from .loader import conversion, load_clip
from .mapping import is_interpolated_name
from .project import PROJECT_SUFFIX, ProjectError, load_project
from .sequence import SequenceError, load_timeline
from .starter import starter_clip, starter_source_sha256
from .verify_files import _check_audit, _check_scene, _hash_now
from .verify_queries import (  # noqa: F401  (re-exported: the report reads the links through verify)
    _UNBOUND, SCORE_TOLERANCE, _brief, _check_queries, _short, _signed_database, block_link, link_frames,
    link_notes, link_problem)

__all__ = ["Verification", "VerifyError", "verify_input", "open_database_read_only", "source_keys", "load_source",
           "clip_identities",
           "project_clip_identities", "IDENTITY_FIELDS", "SCORE_TOLERANCE", "block_link", "link_problem",
           "link_notes", "link_frames"]

class VerifyError(ValueError):
    """Input that cannot be verified at all (no such file, not a project or sequence, clips the
    database does not hold); the message is one line naming the file."""


@dataclass(frozen=True)
class Verification:
    """What :func:`verify_input` found.

    Attributes
    ----------
    ok : bool
        True when every check held (``problems`` is empty).
    problems : tuple of str
        One line each, naming the file (or source key and file) and what failed.
    warnings : tuple of str
        What a reader should know that does not make a statement of the report false (a
        database whose content differs from when the project was saved, a torn audit tail
        recovered, ...).
    sources : dict str -> dict
        Per provenance key (``"s1"``, ...): ``path`` (as imported), ``abs_path``, ``clip_id``,
        ``take``, ``format``, ``sha256`` (recorded at import), ``sha256_now`` (None when missing
        or unreadable), ``file_verified``, ``motion_verified``, ``motion_problem`` (str or
        None), ``skeleton_file`` (an AMC's ASF: ``path``, ``abs_path``, ``sha256``,
        ``sha256_now``, ``verified``; None otherwise), ``conversion``
        (:func:`sketchanim.storage.loader.conversion` of the file as read again, with
        ``read_from``; the database's record of the import when the file was not read again)
        and ``verified`` (the file, its skeleton file and its stored motion all hold).
    audit : dict or None
        The audit log's verification (:class:`sketchanim.storage.audit.AuditVerification` as a
        dict, with ``path`` and ``description``); None for a sequence file.
    database : dict
        ``path`` (absolute), ``recognised`` (opened as this program's database), ``problems``
        (list of str), ``read_only`` (True), ``mismatch`` (a project's database whose content
        differs from when it was saved: the message, else None).
    scene_files : tuple of dict
        A project's meshes and images: ``path``, ``kind`` ("mesh"|"image"), ``sha256``,
        ``sha256_now``, ``verified``.
    input : dict
        ``path`` (absolute), ``kind`` ("project"|"sequence"), ``sha256``.
    checked_at : str
        When the checks ran (UTC, ISO 8601).
    project : Project or None
        The project as read for these checks (None for a sequence file): what a report
        composes, so that it states what was verified, not a second reading of the file.
    characters : tuple of dict
        A scene of several characters (:mod:`sketchanim.storage.verify_cast`): per character
        ``{"name", "colour", "sources": [keys], "problems": [lines]}``; empty for one.
    """

    ok: bool
    problems: tuple[str, ...]
    warnings: tuple[str, ...] = ()
    sources: Mapping[str, dict] = field(default_factory=dict)
    audit: dict | None = None
    database: dict = field(default_factory=dict)
    scene_files: tuple[dict, ...] = ()
    input: dict = field(default_factory=dict)
    checked_at: str = ""
    project: object = field(default=None, compare=False, repr=False)
    characters: tuple[dict, ...] = ()

    def to_dict(self) -> dict:
        """FORMATS.md's ``verification`` object (``ok``, ``problems``) with the other fields
        beside it (JSON values, deep-copied); ``characters`` only for a scene of several."""
        out = {"ok": self.ok, "problems": list(self.problems), "warnings": list(self.warnings),
               "checked_at": self.checked_at, "input": copy.deepcopy(self.input), "database": copy.deepcopy(self.database),
               "sources": copy.deepcopy(dict(self.sources)), "audit": copy.deepcopy(self.audit),
               "scene_files": copy.deepcopy(list(self.scene_files))}
        if self.characters:
            out["characters"] = copy.deepcopy(list(self.characters))
        return out

    @property
    def motion_ok(self) -> bool:
        """The database was recognised and every clip's stored motion is the imported one."""
        return bool(self.database.get("recognised")) and all(s.get("motion_verified") for s in self.sources.values())

    def protected_paths(self) -> tuple[Path, ...]:
        """Every file this verification read: the input, the database (and its WAL files), the
        audit log, the source and skeleton files, the scene files. A report must not be
        written over any of them."""
        out: list[str] = []
        if self.input.get("path"):
            out.append(self.input["path"])
        db = self.database.get("path")
        if db:
            out += [db, db + "-wal", db + "-shm", db + "-journal"]
        if self.audit and self.audit.get("path"):
            out.append(self.audit["path"])
        for s in self.sources.values():
            out += [p for p in (s.get("abs_path"), s.get("path")) if p]
            sk = s.get("skeleton_file") or {}
            out += [p for p in (sk.get("abs_path"), sk.get("path")) if p]
        out += [f["path"] for f in self.scene_files if f.get("path")]
        seen: list[Path] = []
        for p in out:
            q = Path(p)
            if q not in seen:
                seen.append(q)
        return tuple(seen)


# ----------------------------------------------------------------------------- pieces


def open_database_read_only(path):
    """Open the database at ``path`` read-only, refusing a file this program did not make.

    Raises
    ------
    DatabaseError
        Not this program's database (the message names the file and the objects);
        ``DatabaseNotFoundError`` when there is no file.
    """
    return Database.open(path, create=False, read_only=True)


def source_keys(timeline) -> dict:
    """``Block.key -> "s1", ...``: the provenance document's source keys, sources in the order
    of their first block in time (as :func:`sketchanim.core.compose.compose` names them)."""
    out: dict = {}
    lay = timeline.layout()
    for k in lay.order:
        b = timeline.blocks[k]
        if b.key not in out:
            out[b.key] = f"s{len(out) + 1}"
    return out


def _skeleton_abs(row: Mapping) -> str | None:
    """The ASF's absolute path: ``asf_path`` as recorded, resolved like the AMC's own path
    (against the folder the import ran in, which ``abs_path`` minus ``path`` gives)."""
    asf = row.get("asf_path")
    if not asf:
        return None
    if os.path.isabs(asf):
        return asf
    path, absolute = row.get("path") or "", row.get("abs_path") or ""
    norm = os.path.normpath(path)
    if absolute and absolute.endswith(norm) and not os.path.isabs(path):
        return os.path.normpath(os.path.join(absolute[: len(absolute) - len(norm)], asf))
    if absolute:
        return os.path.join(os.path.dirname(absolute), os.path.basename(asf))
    return os.path.abspath(asf)


def _rederived_problem(database, info, abs_path: str, mapping=None,
                       skeleton_units=None) -> tuple[str | None, dict | None]:
    """``(problem, conversion)``: problem None when reading the source file now gives exactly
    the motion stored for clip ``info`` (:func:`~sketchanim.storage.db.clip_motion_digest`
    equals ``motion_sha256``), else one line; conversion :func:`~sketchanim.storage.loader.conversion`
    of the file as read now (None when it no longer reads)."""
    try:
        clip = load_source(info, abs_path, skeleton_units() if skeleton_units is not None else None, mapping)
        digest = clip_motion_digest(clip)
        conv = {**conversion(clip), "read_from": "the source file, read again when this was checked"}
    except Exception as exc:  # noqa: BLE001 - a file that no longer reads is a failed check, not a crash
        return f"{abs_path} can no longer be read as motion ({type(exc).__name__}: {str(exc)[:200]})", None
    if clip.fps != info.fps or clip.n_frames != info.n_frames:
        # the arrays' hash does not cover the clips row, whose fps times every exported frame
        return (f"{database.path}: clip {info.id} ({info.source}) is recorded at {info.fps!r} fps with "
                f"{info.n_frames} frames, but its source file gives {clip.fps!r} fps and {clip.n_frames} frames"), conv
    stored = database.motion_sha256(info.id)
    if digest == stored:
        return None, conv
    return (f"{database.path}: stored motion of clip {info.id} ({info.source}) is not what its source file gives "
            f"when read again (sha256 {_short(digest)} from the file, {_short(stored)} stored): the database's "
            "arrays and their recorded hash were both changed, or the file was imported by another reader version"), conv


def _recorded_conversion(row: Mapping, info) -> dict:
    """The conversion the database's ``sources`` row records from the import (for a file that
    was not read again): ``units``, ``scale_to_m``, ``up_axis``, ``mapping``, ``fps``."""
    mapping = row.get("mapping") if isinstance(row.get("mapping"), Mapping) else {}
    return {"units": row.get("units"), "scale_to_m": row.get("scale_to_m"), "up_axis": row.get("up_axis"),
            "mapping": dict(mapping), "kind": info.format, "fps": float(info.fps),
            "interpolated": [k for k in CANONICAL_NAMES if is_interpolated_name(mapping.get(k))],
            "read_from": "the database's record of the import (the source file did not verify: not read again)"}


def load_source(info, abs_path: str, skeleton_units=None, mapping=None):
    """The clip as an import of its source reads it now: the bundled starter clip for the starter
    library, else the file at its recorded absolute path, in the unit the database decided for
    its skeleton (``skeleton_units``: the import's per-skeleton rule, ``Database.skeleton_units``) and with the
    source joints the import mapped (its ``sources.mapping``: a file imported with
    ``--mapping`` or the mapping dialog reads as it did; interpolated joints are placed again)."""
    if info.library == "starter" and info.source.startswith("starter:"):
        return starter_clip(info.source.split(":", 1)[1])
    override = ({k: v for k, v in mapping.items() if isinstance(v, str) and not is_interpolated_name(v)}
                if isinstance(mapping, Mapping) and mapping else None)
    return load_clip(abs_path, mapping_override=override or None,
                     skeleton_units=skeleton_units)


def _check_sources(database, timeline, problems: list[str], keys=None) -> dict[str, dict]:
    """Every source ``timeline``'s blocks use, checked once (``keys``: ``Block.key -> "s1"...``,
    default :func:`source_keys`; a scene gives its own, :mod:`sketchanim.storage.verify_cast`)."""
    rows = {r["id"]: r for r in database.sources()}
    keys = source_keys(timeline) if keys is None else keys
    out: dict[str, dict] = {}
    read: dict[str, dict] = {}

    def skeleton_units() -> dict:
        # the database's per-skeleton unit records, read once for every source re-read below
        # (a record that does not read raises at each re-read, inside its own check)
        if "units" not in read:
            read["units"] = database.skeleton_units()
        return read["units"]

    for b in timeline.blocks:
        key = keys[b.key]
        if key in out:
            continue
        info = database.clip(b.clip_id)
        row = rows.get(info.source_id, {})
        abs_path = row.get("abs_path") or row.get("path")
        if info.library == "starter" and info.source.startswith("starter:"):
            # The bundled starter library has no file: its clips are built from the installed
            # keyframe assets, whose identity is what the library recorded as each clip's sha256.
            abs_path = info.source
            now, why = starter_source_sha256(info.source), None
        else:
            now, why = _hash_now(abs_path)
        recorded = row.get("sha256")
        file_ok = now is not None and now == recorded
        label = f"{key}: {abs_path}"
        if why is not None:
            problems.append(f"{label} {why} (recorded at import with sha256 {_short(recorded)})")
        elif not file_ok:
            problems.append(f"{label} changed since import (sha256 {_short(recorded)} at import, now {_short(now)})")
        skeleton = None
        if row.get("asf_path"):
            sk_abs = _skeleton_abs(row)
            sk_now, sk_why = _hash_now(sk_abs)
            sk_ok = sk_now is not None and sk_now == row.get("asf_sha256")
            skeleton = {"path": row["asf_path"], "abs_path": sk_abs, "sha256": row.get("asf_sha256"),
                        "sha256_now": sk_now, "verified": sk_ok}
            if sk_why is not None:
                problems.append(f"{key}: skeleton file {sk_abs} {sk_why} (recorded at import with sha256 "
                                f"{_short(row.get('asf_sha256'))})")
            elif not sk_ok:
                problems.append(f"{key}: skeleton file {sk_abs} changed since import (sha256 "
                                f"{_short(row.get('asf_sha256'))} at import, now {_short(sk_now)})")
        conv = None
        try:
            motion = database.motion_problem(info.id)
        except Exception as exc:  # noqa: BLE001 - whatever a hostile blob raises is a failed check
            motion = f"cannot be read ({type(exc).__name__}: {exc})"
        if motion is not None:
            # motion_problem's line names the database and the clip itself.
            problems.append(f"{key}: {motion}" if "stored motion" in motion else
                            f"{key}: stored motion of clip {info.id} ({info.source}) in {database.path}: {motion}")
        elif file_ok and (skeleton is None or skeleton["verified"]):
            # The recorded hash lives in the same file as the arrays: whoever rewrites both passes
            # motion_problem. Reading the (verified) source again and comparing what an import
            # of it stores binds the stored motion to the file itself.
            motion, conv = _rederived_problem(database, info, abs_path, row.get("mapping"), skeleton_units)
            if motion is not None:
                problems.append(f"{key}: {motion}")
        out[key] = {"path": row.get("path", info.source), "abs_path": abs_path, "clip_id": info.id,
                    "take": info.name, "format": info.format, "sha256": recorded, "sha256_now": now,
                    "file_verified": file_ok, "motion_verified": motion is None, "motion_problem": motion,
                    "skeleton_file": skeleton,
                    "conversion": conv if conv is not None else _recorded_conversion(row, info),
                    "verified": file_ok and motion is None and (skeleton is None or skeleton["verified"])}
    return out


#: What a signed ``project.save`` entry records of each clip the project's blocks use
#: (``params["clips"]``, keyed by clip id): the clip as the database held it when the project
#: was saved. The database can be edited by whoever has the file; the signed record cannot.
IDENTITY_FIELDS = ("source", "sha256", "asf_sha256", "motion_sha256", "fps", "n_frames", "take")


def clip_identities(database, clip_ids) -> dict[str, dict]:
    """``{str(clip id): {field: value}}`` (:data:`IDENTITY_FIELDS`) of ``clip_ids`` in ``database``.

    Raises
    ------
    KeyError
        A clip the database does not hold.
    DatabaseError
        A row or hash the database cannot give.
    """
    rows = {r["id"]: r for r in database.sources()}
    out: dict[str, dict] = {}
    for cid in sorted({int(c) for c in clip_ids}):
        info = database.clip(cid)
        row = rows.get(info.source_id, {})
        out[str(cid)] = {"source": info.source, "sha256": row.get("sha256"), "asf_sha256": row.get("asf_sha256"),
                         "motion_sha256": database.motion_sha256(cid), "fps": float(info.fps),
                         "n_frames": int(info.n_frames), "take": info.name}
    return out


def project_clip_identities(project) -> dict[str, dict] | None:
    """:func:`clip_identities` of the clips ``project``'s blocks use, from the database it records;
    None when it records none or that database cannot give them (the save then records none,
    and a verification says so)."""
    ref = project.database
    if ref is None or ref.path is None:
        return None
    try:
        if getattr(project, "characters", ()):
            # a scene: every character's blocks (the project's own list is empty)
            ids = [b.clip_id for ch in project.characters for b in ch.project.timeline().blocks
                   if b.clip_id is not None]
        else:
            ids = [b.clip_id for b in project.timeline().blocks if b.clip_id is not None]
        with open_database_read_only(ref.path) as database:
            return clip_identities(database, ids)
    except (DatabaseError, KeyError, OSError, ValueError):
        return None


def _check_identities(database, timeline, sources: dict, recorded, log_path: Path, problems: list[str],
                      warnings: list[str], keys=None) -> None:
    """Each block's clip in ``database`` must be the clip the signed save recorded (every field
    of :data:`IDENTITY_FIELDS`); ``sources[key]["bound_to_save"]`` says whether it is."""
    if recorded is None:
        warnings.append(f"audit log {log_path}: its last project.save records no clip identities (saved without "
                        "its database): the clips are checked against the database alone")
        return
    keys = source_keys(timeline) if keys is None else keys
    try:
        now = clip_identities(database, [b.clip_id for b in timeline.blocks])
    except (KeyError, ValueError) as exc:
        problems.append(f"{database.path}: the clips of the project cannot be read ({exc})")
        return
    for b in timeline.blocks:
        key = keys[b.key]
        was, cur = recorded.get(str(b.clip_id)), now.get(str(b.clip_id))
        if key in sources and "bound_to_save" in sources[key]:
            continue
        if not isinstance(was, Mapping):
            diff = ["the clip is not among those the save recorded"]
        else:
            diff = [f"{f} is {_brief(cur.get(f))} in the database, {_brief(was.get(f))} at the save"
                    for f in IDENTITY_FIELDS if cur.get(f) != was.get(f)]
        if key in sources:
            sources[key]["bound_to_save"] = not diff
            sources[key]["verified"] = sources[key]["verified"] and not diff
        if diff:
            problems.append(f"{key}: clip {b.clip_id} in {database.path} is not the clip the project was saved with "
                            f"(signed in {log_path.name}): " + "; ".join(diff))


def verify_input(input_path, db=None) -> Verification:
    """Check everything a report of ``input_path`` would state (see the module docstring).

    Parameters
    ----------
    input_path : path
        A ``.sketchanim`` project or a ``sketchanim.sequence/1`` JSON file.
    db : path, optional
        The database; default the project's recorded database, else the user's default one.

    Returns
    -------
    Verification
        ``ok`` False with its problems when anything failed; nothing is written anywhere.

    Raises
    ------
    VerifyError
        The input cannot be verified at all: no such file, not a usable project or sequence,
        no database file, clips the database does not hold (one line naming the file).
    """
    checked_at = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    src = Path(input_path)
    if not src.is_file():
        raise VerifyError(f"{src}: no such file")
    is_project = src.suffix.lower() == PROJECT_SUFFIX
    project = None
    if is_project:
        try:
            project = load_project(src)
        except ProjectError as exc:
            raise VerifyError(str(exc)) from None
    try:
        input_sha = file_sha256(src)
    except OSError as exc:
        raise VerifyError(f"{src}: cannot be read ({exc.strerror or exc})") from None
    problems: list[str] = []
    warnings: list[str] = []
    db_path = db
    if db_path is None and project is not None and project.database is not None and project.database.path is not None:
        db_path = project.database.path
    db_path = Path(default_path() if db_path is None else db_path)
    database_info = {"path": str(db_path.resolve()), "recognised": False, "problems": [], "read_only": True,
                     "mismatch": None}
    sources: dict[str, dict] = {}
    try:
        database = open_database_read_only(db_path)
    except DatabaseNotFoundError as exc:
        raise VerifyError(str(exc)) from None
    except DatabaseError as exc:
        # Not this program's database: nothing in it is read, and what it would name is unchecked.
        database_info["problems"].append(str(exc))
        problems.append(str(exc) if str(db_path) in str(exc) else f"{db_path}: {exc}")
        database = None
    audit = None
    signed = _UNBOUND
    if project is not None:
        audit = _check_audit(src, project, problems, warnings)
        signed = _signed_database(src, project, audit, problems)
    from .verify_cast import check_cast, is_cast_input  # it imports this module

    several = is_cast_input(src, project) if project is not None else (not is_project and is_cast_input(src))
    characters: tuple[dict, ...] = ()
    if database is not None and several:
        with database:
            database_info["recognised"] = True
            try:
                sources, characters = check_cast(src, project, database, db_path, problems, warnings, signed, audit)
            except DatabaseError as exc:
                database_info["problems"].append(str(exc))
                problems.append(str(exc))
            _check_mismatch(project, database, database_info, warnings)
    elif database is not None:
        with database:
            database_info["recognised"] = True
            try:
                timeline = load_timeline(src, database)
            except (SequenceError, TimelineError) as exc:
                raise VerifyError(str(exc) if str(src) in str(exc) else f"{src}: {exc}") from None
            except DatabaseError as exc:
                raise VerifyError(str(exc)) from None
            try:
                sources = _check_sources(database, timeline, problems)
                if audit is not None and audit.get("status") == "verified":
                    clips = (audit.get("last_save") or {}).get("clips")
                    _check_identities(database, timeline, sources, clips if isinstance(clips, Mapping) else None,
                                      Path(audit["path"]), problems, warnings)
            except DatabaseError as exc:
                database_info["problems"].append(str(exc))
                problems.append(str(exc))
            if project is not None:
                try:
                    _check_queries(src, project, timeline, database, db_path, problems, warnings, signed)
                except DatabaseError as exc:
                    problems.append(str(exc))
            _check_mismatch(project, database, database_info, warnings)
    scene_files: tuple[dict, ...] = ()
    if project is not None:
        scene_files = _check_scene(src, project, problems)
    else:
        warnings.append(f"{src}: a sequence file is not signed: the clips it names are bound only by the database "
                        "and the source files")
    return Verification(
        ok=not problems, problems=tuple(problems), warnings=tuple(warnings), sources=sources, audit=audit,
        database=database_info, scene_files=scene_files,
        input={"path": str(src.resolve()), "kind": "project" if is_project else "sequence", "sha256": input_sha},
        checked_at=checked_at, project=project, characters=characters,
    )


def _check_mismatch(project, database, database_info: dict, warnings: list[str]) -> None:
    """A project's database whose content differs from when it was saved: a warning."""
    if project is None or project.database is None:
        return
    try:
        mismatch = project.database.mismatch(database)
    except DatabaseError as exc:
        mismatch = str(exc)
    if mismatch:
        database_info["mismatch"] = mismatch
        warnings.append(mismatch)
