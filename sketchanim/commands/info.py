"""``sketchanim info [--db DB] [--json]``: what the snapshot database holds.

Opens the database read-only (:meth:`Database.open` with ``read_only``): a file that is not this
program's, holds objects it did not create, needs a schema upgrade or has malformed rows is
refused with one line (exit 1) and left as it was.
"""

from __future__ import annotations

import argparse
import json
import sqlite3

from sketchanim.cli import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db", default=None,
        help="database file (default: library.sqlite in the user data folder; the bundled starter "
        "library while that has no clips)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object (integer clips, frames, snapshots, ...)")


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def run(args: argparse.Namespace) -> int:
    # storage (numpy, scipy, numba, SQLite): +0.8 s that `sketchanim info --help` does not wait for
    from sketchanim.storage.db import Database, DatabaseError

    path, starter_note = args.db, None
    if path is None:
        # As the window does: the user's database once it has clips, else the starter library.
        # library and starter (the matcher, the keyframe assets): needed only without --db
        from sketchanim.storage.library import LibraryError, choose_database
        from sketchanim.storage.starter import STARTER_LABEL

        try:
            choice = choose_database(None)
        except (LibraryError, OSError, ValueError) as exc:
            raise UserError(str(exc)) from None
        path = choice.path
        if choice.is_starter:
            starter_note = f"{STARTER_LABEL}: no motion imported yet into {choice.user_path}"
    try:
        # Read-only: the file is recognised (schema, then every row) and never changed, not
        # even switched to WAL or upgraded; a foreign or hostile file is refused in one line.
        db = Database.open(path, read_only=True)
    except DatabaseError as exc:
        raise UserError(str(exc)) from None
    with db:
        try:
            info = db.info()
        except DatabaseError as exc:  # a row this program would not have written
            raise UserError(str(exc)) from None
        except sqlite3.DatabaseError as exc:  # pages damaged after the header: found on reading
            raise UserError(f"{db.path}: damaged database ({exc})") from None
    info["starter_library"] = bool(starter_note) or info["clips"] == info["clips_starter"] > 0
    if args.json:
        print(json.dumps(info))
        return 0
    if starter_note:
        print(starter_note)
    ratio = info["frames_per_snapshot"]
    print(f"database   {info['path']} ({_size(info['size_bytes'])}, schema version {info['schema_version']})")
    formats = ", ".join(f"{k} {v:,}" for k, v in sorted(info["source_formats"].items()))
    print(f"sources    {info['sources']:,}" + (f" ({formats})" if formats else ""))
    print(f"clips      {info['clips']:,} (starter library {info['clips_starter']:,}, imported {info['clips_user']:,})")
    print(f"frames     {info['frames']:,} ({info['hours']:.2f} hours of motion)")
    print(
        f"snapshots  {info['snapshots']:,}"
        + (f" ({ratio:.1f} frames per snapshot)" if ratio else "")
        + f"; thresholds: mean {info['snapshot_mean_deg']:g} deg, any joint {info['snapshot_max_deg']:g} deg"
    )
    if info["sources_cmu"]:
        # the importer's worker pool and readers: only a database with CMU sources needs them
        from sketchanim.storage.importer import CMU_ACKNOWLEDGEMENT

        print(f"{info['sources_cmu']:,} sources are CMU motion capture: {CMU_ACKNOWLEDGEMENT}")
    return 0
