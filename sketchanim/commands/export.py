"""``sketchanim export (PROJECT.sketchanim | SEQUENCE.json) [--db DB] --out FILE.bvh|FILE.glb``.

Composes the sequence (blends, interpolation, root alignment, foot locking) and writes it with
canonical joint names, Y up: BVH in metres or centimetres, or glTF binary (metres).

The mode is ``--bone-lengths`` when given, else the one the file states (a project's
``settings["bone_lengths"]``, a sequence file's ``"bone_lengths"``), else ``common``, so that
a file stating none exports as it always has
(:func:`sketchanim.storage.sequence.bone_lengths_of`).
``--bone-lengths common`` poses every block on the first block's bones: one
skeleton, rotation channels only (a block of another actor is re-proportioned; its root
translation scaled by the ratio of leg lengths). ``--bone-lengths own`` keeps each block's own
clip's bones: a BVH holds one set of OFFSETs (the first block's), so every joint also gets
``Xposition Yposition Zposition`` channels carrying that frame's own bone (a glTF, a
translation track per joint); every retrieved frame is then its source frame only moved and
turned. The command prints one line saying which, and which blocks were re-proportioned.

Several characters (a sequence or project in the ``characters`` form, FORMATS.md "Several
people") are composed with :func:`sketchanim.storage.cast.compose_cast_file`, each with its own
calibration and placements (relative ones resolved against the character they name), and
written with :func:`sketchanim.storage.export.export_cast`:

- ``.glb``: every character, each its own skeleton named for it, one animation on the scene
  clock. Printed: per character ``OUT: NAME: F frames at FPS fps from N blocks (kinds), from
  S s`` and ``OUT: NAME: bone lengths: ...``, then ``OUT: glTF of K characters (A, B): F scene
  frames at FPS fps from S s``.
- ``.bvh``: one character, chosen with ``--character NAME`` (needed when the scene has several;
  its frames are that character's composed frames, the same file as exporting its composition
  alone). Printed: that character's two lines, then ``OUT: BVH of character NAME (of A, B)``.
- a file in the ``characters`` form holding one character exports and prints exactly as a
  single-character file (``--character`` may name it).

``--character`` with a single-character file (today's ``blocks`` form): such a file holds one
character named ``A`` (the name :func:`sketchanim.storage.cast.characters_of` gives it), so
``--character A`` is accepted and changes nothing; any other name is an error. An unknown name,
or a ``.bvh`` of several characters without ``--character``, is one line listing the names
(exit 1).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sketchanim.cli import UserError, check_input_kind


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="PROJECT.sketchanim|SEQUENCE.json", help="a project file or a sketchanim.sequence/1 file")
    parser.add_argument("--db", default=None,
                        help="database the clips are in (default: the project's database, else library.sqlite in the user data folder)")
    parser.add_argument("--out", required=True, metavar="FILE.bvh|FILE.glb", help="file to write; the suffix picks the format")
    parser.add_argument("--units", choices=("m", "cm"), default="m", help="BVH length unit (default: m)")
    parser.add_argument("--rotation-order", default="ZYX", metavar="ORDER",
                        help="BVH Euler order of every joint's rotation channels, e.g. ZYX (default) or XYZ")
    parser.add_argument("--no-foot-lock", action="store_true", help="plain blending: do not hold planted feet through blends")
    parser.add_argument("--bone-lengths", choices=("common", "own"), default=None,
                        help="common: every block posed on the first block's bones; own: each block keeps its own "
                             "clip's bones (per-frame joint position channels in the BVH); default: the mode the "
                             "project or sequence file states, else common")
    parser.add_argument("--character", default=None, metavar="NAME",
                        help="the character to export (a .bvh holds one: needed when the scene has several; "
                             "a .glb holds only that one); a single-character file's character is A")


def _project_of(args):
    """The project ``args.input`` holds (None for a sequence file).

    A project that cannot be read is reported here, before any database is opened: otherwise a
    bad project without ``--db`` would be reported as a missing default database.
    """
    if Path(args.input).suffix.lower() != ".sketchanim":
        return None
    check_input_kind(args.input)
    # storage.project: part of the +0.7 s that `sketchanim export --help` does not wait for
    from sketchanim.storage.project import ProjectError, load_project

    try:
        return load_project(args.input)
    except ProjectError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"{args.input}: {exc.strerror or exc}") from None


def _database_path(args, ref) -> str | None:
    """``--db``, else the database a project file records, else None (the default database)."""
    if args.db is not None:
        return args.db
    if ref is not None and ref.path is not None:
        return str(ref.path)
    return None


def _open_database(args, ref):
    """The database the clips are in (:func:`_database_path`), opened read only; a warning on
    stderr when it is not the one the project (``ref``) recorded. One line (``UserError``) when
    it cannot be opened."""
    from sketchanim.storage.db import Database, DatabaseError

    try:
        db = Database.open(_database_path(args, ref), read_only=True)
    except DatabaseError as exc:
        raise UserError(str(exc)) from None
    try:
        warning = ref.mismatch(db) if ref is not None else None
    except BaseException:
        db.close()
        raise
    if warning:
        print(f"sketchanim export: warning: {warning}", file=sys.stderr)
    return db


# The name a single-character (``blocks`` form) file's character has (storage.cast.characters_of).
SINGLE_NAME = "A"


def _several_form(src: Path, project) -> bool:
    """Whether ``src`` (its ``project`` when a project file) is in the ``characters`` form
    (several people, FORMATS.md).

    A sequence file that cannot be read or parsed here is left to the single-character path,
    which reports it as it always has.
    """
    if project is not None:
        from sketchanim.storage.cast import is_several

        return is_several(project)
    from sketchanim.storage.jsonlimits import JsonInputError, load_json_file
    from sketchanim.storage.sequence import MAX_SEQUENCE_BYTES

    try:
        doc = load_json_file(src, max_bytes=MAX_SEQUENCE_BYTES, what="a sequence file", allow_nonfinite=True)
    except (JsonInputError, OSError):
        return False
    return isinstance(doc, dict) and "characters" in doc


def run(args: argparse.Namespace) -> int:
    # storage and core (numpy, scipy, numba, SQLite): +0.7 s that `sketchanim export --help` does not wait for
    from sketchanim.core.compose import KINDS
    from sketchanim.core.timeline import TimelineError
    from sketchanim.storage.export import EXPORT_SUFFIXES, ExportError, export
    from sketchanim.storage.scene import SceneError, apply_project_context
    from sketchanim.storage.projectsettings import EXPORT_BONE_LENGTHS
    from sketchanim.storage.sequence import SequenceError, bone_lengths_of, compose_sequence, load_timeline

    src = Path(args.input)
    if not src.is_file():
        raise UserError(f"{src}: no such file")
    check_input_kind(src)
    out = Path(args.out)
    if out.suffix.lower() not in EXPORT_SUFFIXES:
        raise UserError(f"{out}: unknown output format {out.suffix or '(no suffix)'} (use {' or '.join(EXPORT_SUFFIXES)})")
    project = _project_of(args)
    ref = project.database if project is not None else None
    if _several_form(src, project):
        return _run_cast(args, src, out, ref)
    if args.character is not None and args.character != SINGLE_NAME:
        raise UserError(f"{src}: no character named {args.character!r} (the file holds one character, {SINGLE_NAME!r})")
    with _open_database(args, ref) as db:
        try:
            timeline = load_timeline(src, db)
            bone_lengths = bone_lengths_of(src, args.bone_lengths, default=EXPORT_BONE_LENGTHS)
            composed = compose_sequence(timeline, db, foot_lock=not args.no_foot_lock, bone_lengths=bone_lengths)
            # A project's calibration and scene placement (storage/scene.py) belong to its export.
            composed = apply_project_context(composed, src)
        except (SequenceError, TimelineError, SceneError) as exc:
            raise UserError(str(exc) if str(src) in str(exc) else f"{src}: {exc}") from None
        except OSError as exc:
            raise UserError(f"{src}: {exc.strerror or exc}") from None
    try:
        export(out, composed, units=args.units, rotation_order=args.rotation_order)
    except ExportError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"{out}: cannot write ({exc.strerror or exc})") from None
    kinds = composed.provenance.kind
    counts = {k: int((kinds == i).sum()) for i, k in enumerate(KINDS)}
    print(
        f"{out}: {composed.n_frames} frames at {composed.fps:g} fps from {len(timeline)} blocks ("
        + ", ".join(f"{v} {k}" for k, v in counts.items() if v)
        + ")",
        file=sys.stdout,
    )
    print(f"{out}: {composed.bone_lengths_line()}", file=sys.stdout)
    return 0


def _frames_line(out: Path, composed, prefix: str = "") -> str:
    """``OUT: [NAME: ]F frames at FPS fps from N blocks (counts per kind)``, as the single path prints it."""
    from sketchanim.core.compose import KINDS

    kinds = composed.provenance.kind
    counts = {k: int((kinds == i).sum()) for i, k in enumerate(KINDS)}
    return (f"{out}: {prefix}{composed.n_frames} frames at {composed.fps:g} fps from {len(composed.timeline)} blocks ("
            + ", ".join(f"{v} {k}" for k, v in counts.items() if v) + ")")


def _run_cast(args: argparse.Namespace, src: Path, out: Path, ref) -> int:
    """Export a file in the ``characters`` form (see the module docstring)."""
    from sketchanim.core.cast import CastError
    from sketchanim.core.timeline import TimelineError
    from sketchanim.storage import cast as cast_files
    from sketchanim.storage.export import ExportError, export_cast
    from sketchanim.storage.project import ProjectError
    from sketchanim.storage.projectsettings import EXPORT_BONE_LENGTHS
    from sketchanim.storage.scene import SceneError
    from sketchanim.storage.sequence import SequenceError, bone_lengths_of

    errors = (SequenceError, TimelineError, SceneError, ProjectError, CastError,
              getattr(cast_files, "CastFileError", SequenceError))
    with _open_database(args, ref) as db:
        try:
            bone_lengths = bone_lengths_of(src, args.bone_lengths, default=EXPORT_BONE_LENGTHS)
            cast, _ = cast_files.compose_cast_file(src, db, foot_lock=not args.no_foot_lock, bone_lengths=bone_lengths)
        except errors as exc:
            raise UserError(str(exc) if str(src) in str(exc) else f"{src}: {exc}") from None
        except OSError as exc:
            raise UserError(f"{src}: {exc.strerror or exc}") from None
    names = cast.names
    listed = ", ".join(map(repr, names))
    if args.character is not None and args.character not in names:
        raise UserError(f"{src}: no character named {args.character!r} (the scene has {listed})")
    bvh = out.suffix.lower() == ".bvh"
    if bvh and args.character is None and len(names) > 1:
        raise UserError(f"{out}: a BVH holds one character and {src} has {len(names)} ({listed}): "
                        "choose one with --character NAME")
    try:
        export_cast(out, cast, character=args.character, units=args.units, rotation_order=args.rotation_order)
    except ExportError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"{out}: cannot write ({exc.strerror or exc})") from None
    if len(names) == 1:  # one character: the single path's lines
        composed = cast.members[0].composed
        print(_frames_line(out, composed), file=sys.stdout)
        print(f"{out}: {composed.bone_lengths_line()}", file=sys.stdout)
        return 0
    chosen = [cast.member(args.character)] if args.character is not None else list(cast.members)
    for m in chosen:
        print(_frames_line(out, m.composed, f"{m.name}: ") + f", from {m.start_s:.3f} s", file=sys.stdout)
        print(f"{out}: {m.name}: {m.composed.bone_lengths_line()}", file=sys.stdout)
    if bvh or len(chosen) == 1:
        fmt = "BVH" if bvh else "glTF"
        print(f"{out}: {fmt} of character {chosen[0].name} (of {', '.join(names)})", file=sys.stdout)
    else:
        print(f"{out}: glTF of {len(names)} characters ({', '.join(names)}): {cast.n_frames} scene frames at "
              f"{cast.fps:g} fps from {cast.start_s:.3f} s", file=sys.stdout)
    return 0
