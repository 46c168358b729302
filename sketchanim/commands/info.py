"""``sketchanim info [--db DB] [--json]``: what the snapshot database holds."""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", default=None, help="database file (default: library.sqlite in the user data folder)")
    parser.add_argument("--json", action="store_true", help="print one JSON object (integer clips, frames, snapshots, ...)")


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def run(args: argparse.Namespace) -> int:
    from sketchanim.cli import UserError
    from sketchanim.storage.db import Database, DatabaseError

    try:
        db = Database.open(args.db, create=False)
    except DatabaseError as exc:
        raise UserError(str(exc)) from None
    import sqlite3

    with db:
        try:
            info = db.info()
        except sqlite3.DatabaseError as exc:  # pages damaged after the header: found on reading
            raise UserError(f"{db.path}: damaged database ({exc})") from None
    if args.json:
        print(json.dumps(info))
        return 0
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
    if info["sources_with_licence_note"]:
        from sketchanim.storage.importer import CMU_ACKNOWLEDGEMENT

        print(f"{info['sources_with_licence_note']:,} sources are CMU motion capture: {CMU_ACKNOWLEDGEMENT}")
    return 0
