"""``sketchanim import PATH... [--db DB] [--jobs N] [--units cm|inch|cmu|m] [--mapping M.json]``: motion files into the snapshot database."""

from __future__ import annotations

import argparse
import os
import sqlite3
import sys

from sketchanim.cli import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH", help="BVH or AMC files, or folders searched recursively")
    parser.add_argument("--db", default=None, help="database file (default: library.sqlite in the user data folder)")
    parser.add_argument(
        "--jobs", "-j", type=int, default=None, help="worker processes for loading (default: the number of CPU cores)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--mapping", metavar="M.json", default=None,
                        help="JSON object canonical joint -> source joint name, applied to every file whose "
                             "skeleton has those joints (joints it leaves out are found as without it)")
    parser.add_argument("--units", choices=("cm", "inch", "cmu", "m"), default=None,
                        help="source unit of every file, instead of the one decided per skeleton from the figures' "
                             "height (recorded for their skeletons: later imports reuse it)")


def _fmt_ratio(r: float | None) -> str:
    return f"{r:6.1f}x" if r is not None else "      -"


def print_summary(report, out=None) -> None:
    """The end-of-import summary: counts, per-source frames/snapshots ratio, failures."""
    out = sys.stdout if out is None else out
    imported, present, failed = report.imported, report.present, report.failed
    total = len(report.outcomes)
    w = out.write
    if imported:
        w("imported sources (frames, snapshots, frames per snapshot):\n")
        for o in sorted(imported, key=lambda o: o.path):
            saved = getattr(o, "saved_mapping", "")
            how = f": mapped with the mapping saved for this skeleton ({saved})" if saved else ""
            w(f"  {o.n_frames:8d} {o.n_snapshots:7d} {_fmt_ratio(o.ratio)}  {o.path}{how}\n")
            for warning in o.warnings:
                w(f"           warning: {warning}\n")
    folders: dict[str, list[int]] = {}
    for o in imported:
        acc = folders.setdefault(os.path.dirname(o.path) or ".", [0, 0])
        acc[0] += o.n_frames
        acc[1] += o.n_snapshots
    if len(folders) > 1:
        w("by folder (frames, snapshots, frames per snapshot):\n")
        for folder, (f, s) in sorted(folders.items()):
            w(f"  {f:8d} {s:7d} {_fmt_ratio(f / s if s else None)}  {folder}\n")
    for note in report.notes:
        w(f"note: {note}\n")
    if failed:
        w(f"failed ({len(failed)}):\n")
        for o in sorted(failed, key=lambda o: o.path):
            # Loader errors name the file already.
            w(f"  {o.reason}\n" if o.path in o.reason else f"  {o.path}: {o.reason}\n")
        # Files that could not be mapped: the joints and a mapping file to start from, once per
        # skeleton (the same detail), with the files it is for.
        details: dict[str, list[str]] = {}
        for o in sorted(failed, key=lambda o: o.path):
            if getattr(o, "detail", ""):
                details.setdefault(o.detail, []).append(o.path)
        for detail, paths in details.items():
            more = f" (and {len(paths) - 1} more with the same skeleton)" if len(paths) > 1 else ""
            w(f"  to map {paths[0]}{more}:\n")
            w("".join(f"    {line}\n" for line in detail.splitlines()))
    if any(o.licence for o in imported):
        # storage.importer: +0.7 s for `sketchanim import --help`; run() has loaded it by now
        from sketchanim.storage.importer import CMU_ACKNOWLEDGEMENT

        n = sum(1 for o in imported if o.licence)
        w(f"CMU motion capture ({n} files; do not redistribute the data): {CMU_ACKNOWLEDGEMENT}\n")
    secs = max(report.seconds, 1e-9)
    ratio = report.frames / report.snapshots if report.snapshots else None
    w(
        f"{total} files: {len(imported)} imported, {len(present)} skipped as already present, {len(failed)} failed\n"
        f"{report.frames:,} frames -> {report.snapshots:,} snapshots"
        + (f" ({ratio:.1f} frames per snapshot)" if ratio else "")
        + f" in {report.seconds:.1f} s ({report.frames / secs:,.0f} frames/s, {report.bytes_read / secs / 1e6:.1f} MB/s)\n"
    )


def run(args: argparse.Namespace) -> int:
    # storage (numpy, scipy, numba, SQLite): +0.7 s that `sketchanim import --help` does not wait for
    from sketchanim.storage.db import Database, DatabaseError
    from sketchanim.storage.importer import ImportUsageError, discover, import_paths

    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    if jobs < 1:
        print("sketchanim import: --jobs must be at least 1", file=sys.stderr)
        return 2
    mapping = None
    if getattr(args, "mapping", None) is not None:
        from sketchanim.storage.mapping import MappingError, read_mapping_file

        try:
            mapping = read_mapping_file(args.mapping)
        except MappingError as exc:
            raise UserError(str(exc)) from None
    try:
        discover(args.paths)  # usage errors (a missing path) before the database is touched
    except ImportUsageError as exc:
        print(f"sketchanim import: {exc}", file=sys.stderr)
        return 2
    try:
        # An explicit import: the one command that may upgrade the file's schema. A file that is
        # not this program's (a trigger, a view, a foreign table) is refused before anything is
        # written, and so is one whose rows this program would not have written.
        db = Database.open(args.db, migrate=True)
    except DatabaseError as exc:
        raise UserError(str(exc)) from None
    with db:
        try:
            db.check_content()
        except DatabaseError as exc:
            raise UserError(f"{exc}; nothing was imported") from None
        try:
            report = import_paths(db, args.paths, jobs=jobs, progress=False if args.no_progress else None,
                                  units=getattr(args, "units", None), mapping=mapping)
        except ImportUsageError as exc:  # a path vanished since the check above
            print(f"sketchanim import: {exc}", file=sys.stderr)
            return 2
        except DatabaseError as exc:  # disk full, read-only: the files committed so far stay
            raise UserError(f"{exc} (files imported before it stay; run the import again to finish)") from None
        except sqlite3.DatabaseError as exc:  # pages damaged after the header: found on reading
            raise UserError(f"{db.path}: damaged database ({exc})") from None
        print_summary(report)
        print(f"database: {db.path}")
    return 0 if report.ok else 1
