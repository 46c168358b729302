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


def _project_database(args):
    """The database reference a project file records (None for a sequence file or none).

    A project that cannot be read is reported here, before any database is opened: otherwise a
    bad project without ``--db`` would be reported as a missing default database.
    """
    if Path(args.input).suffix.lower() != ".sketchanim":
        return None
    check_input_kind(args.input)
    # storage.project: part of the +0.7 s that `sketchanim export --help` does not wait for
    from sketchanim.storage.project import ProjectError, load_project

    try:
        return load_project(args.input).database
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


def run(args: argparse.Namespace) -> int:
    # storage and core (numpy, scipy, numba, SQLite): +0.7 s that `sketchanim export --help` does not wait for
    from sketchanim.core.compose import KINDS
    from sketchanim.core.timeline import TimelineError
    from sketchanim.storage.db import Database, DatabaseError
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
    ref = _project_database(args)
    try:
        db = Database.open(_database_path(args, ref), read_only=True)
    except DatabaseError as exc:
        raise UserError(str(exc)) from None
    with db:
        warning = ref.mismatch(db) if ref is not None else None
        if warning:
            print(f"sketchanim export: warning: {warning}", file=sys.stderr)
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
