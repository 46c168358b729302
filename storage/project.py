"""``.sketchanim`` project files: format, validation, atomic save, autosave and crash recovery.

The document (JSON, UTF-8)
--------------------------
::

    {"format": "sketchanim.project/1",
     "software": {"name": "sketchanim", "version": "0.1.0"},
     "database": {"path": "library.sqlite", "sha256": "...", "clips": 20},
     "sketches": [{"format": "sketchanim.sketch/1", ...}, ...],
     "queries": [{"sketches": [0], "curves": 1, "matches": {"format": "sketchanim.matches/1", ...}}],
     "sequence": {"format": "sketchanim.sequence/1", "retrieved_only": false,
                  "blocks": [{"clip_id": 17, "from_frame": 780, ..., "query": 0, "result": 2}, ...]},
     "edits": [{"op": "add_block", "params": {...}}, ...],
     "settings": {"...": "..."}}

- ``sketches``: the drawings, ``sketchanim.sketch/1`` documents (FORMATS.md).
- ``queries``: each names the sketches it was asked with (indices into ``sketches``; several
  make one multi-pose query), how many ``curves`` it used, and holds its
  ``sketchanim.matches/1`` result, or null when it has not been answered.
- ``sequence``: the resulting timeline, a ``sketchanim.sequence/1`` document, so that
  ``sketchanim export PROJECT.sketchanim`` reads it like a sequence file. A block added from a
  result names how it was found: ``query`` (index into ``queries``) and ``result`` (0-based
  rank in that query's ``matches.results``), kept in the block's ``info`` on reading
  (:func:`validate_link`); a block placed by hand has neither.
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

The code lives in modules by what they hold, all re-exported here: :mod:`.projectchecks`
(errors, block / sequence / matches / query / link checks), :mod:`.projectsettings` (settings),
:mod:`.projectdoc` (:class:`Project`, :class:`DatabaseRef`, paths), :mod:`.projectedits`
(blocks as JSON, the edit log) and :mod:`.projectfiles` (reading, saving, autosave, recovery).
"""

from __future__ import annotations

from .projectchecks import (
    MATCHES_FORMAT,
    MAX_CLIP_ID,
    MAX_FPS,
    MAX_SOURCE_FRAME,
    MAX_TIME_S,
    MAX_YAW_DEG,
    PROJECT_FAMILY,
    PROJECT_FORMAT,
    PROJECT_VERSION,
    SEQUENCE_FORMAT,
    SWAPS,
    ProjectError,
    ProjectVersionError,
    validate_block,
    validate_link,
    validate_links,
    validate_matches,
    validate_query,
    validate_sequence,
)
from .projectdoc import DatabaseRef, Project, database_sha256, resolve_path
from .projectedits import (
    BLOCK_FIELDS,
    HISTORY_OPS,
    RecordingHistory,
    block_from_dict,
    block_to_dict,
    blocks_from_timeline,
    edit_record,
    logged_blocks,
    sequence_fields,
    timeline_from_blocks,
)
from .projectfiles import (
    AUTOSAVE_SUFFIX,
    DEFAULT_AUTOSAVE_S,
    MAX_PROJECT_BYTES,
    PROJECT_SUFFIX,
    Autosaver,
    autosave_path,
    discard_autosave,
    load_project,
    recover,
    recovery_available,
    recovery_dir,
    save_project,
    untitled_recoveries,
)
from .projectsettings import MAX_AUDIT_ENTRIES, MAX_COORD_M, MAX_SIZE_PX, validate_settings

__all__ = [
    "AUTOSAVE_SUFFIX", "BLOCK_FIELDS", "DEFAULT_AUTOSAVE_S", "HISTORY_OPS", "MATCHES_FORMAT", "MAX_AUDIT_ENTRIES",
    "MAX_CLIP_ID", "MAX_COORD_M", "MAX_FPS", "MAX_PROJECT_BYTES", "MAX_SIZE_PX", "MAX_SOURCE_FRAME", "MAX_TIME_S",
    "MAX_YAW_DEG", "PROJECT_FAMILY", "PROJECT_FORMAT", "PROJECT_SUFFIX", "PROJECT_VERSION", "SEQUENCE_FORMAT",
    "SWAPS", "Autosaver", "DatabaseRef", "Project", "ProjectError", "ProjectVersionError", "RecordingHistory",
    "autosave_path", "block_from_dict", "block_to_dict", "blocks_from_timeline", "database_sha256",
    "discard_autosave", "edit_record", "load_project", "logged_blocks", "recover", "recovery_available", "recovery_dir",
    "resolve_path", "save_project", "sequence_fields", "timeline_from_blocks", "untitled_recoveries",
    "validate_block", "validate_link", "validate_links", "validate_matches", "validate_query", "validate_sequence",
    "validate_settings",
]
