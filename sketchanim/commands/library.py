"""``sketchanim library download-cmu [--db DB] [--url URL] [--dest DIR] [--jobs N]``.

Downloads CMU's complete ASF/AMC collection (one zip) with a progress bar, resuming an
interrupted download, verifies it, unpacks it below ``DEST/cmu-asfamc/`` and imports that folder
into the snapshot database with the same importer as ``sketchanim import``. Every step skips
what an earlier run finished, so running it again after an interruption (or a second time)
is cheap: nothing is downloaded, unpacked or imported twice.

Exit codes: 0 done, 1 the download, the archive or some files failed (each reported), 2 usage.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from sketchanim.cli import UserError
from sketchanim.commands.importcmd import print_summary
from sketchanim.storage import download as dl
from sketchanim.storage.download import CMU_ACKNOWLEDGEMENT, CMU_TERMS, CMU_URL


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.set_defaults(_library_parser=parser)
    sub = parser.add_subparsers(dest="library_command", metavar="SUBCOMMAND")
    p = sub.add_parser(
        "download-cmu",
        help="download, verify and import CMU's ASF/AMC collection (resumable)",
        description=(
            "Download CMU's complete ASF/AMC motion-capture collection (about 1 GB) with resume, "
            "verify it, unpack it to DEST/cmu-asfamc and import it into the snapshot database. "
            "Run it again to continue an interrupted download; finished steps are skipped. "
            "A zip fetched by other means can be placed at DEST/allasfamc.zip (or given as a file:// --url)."
        ),
    )
    p.add_argument("--db", default=None, help="database file (default: library.sqlite in the user data folder)")
    p.add_argument("--url", default=CMU_URL, help=f"where to download the zip from (default: {CMU_URL})")
    p.add_argument("--dest", default=None, help="folder for the zip and the unpacked files (default: the user data folder's downloads/)")
    p.add_argument("--jobs", "-j", type=int, default=None, help="worker processes for importing (default: the number of CPU cores)")
    p.add_argument("--sha256", default=None, metavar="HEX", help="known sha256 of the zip, checked after downloading")
    p.add_argument("--retries", type=int, default=4, help="tries after a dropped or refused connection, with backoff (default: 4)")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds without data before a connection counts as dropped (default: 60)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def acknowledgement_text() -> str:
    """CMU's acknowledgement and usage terms, as printed before importing and in the summary."""
    return f"Acknowledgement: {CMU_ACKNOWLEDGEMENT}\n{CMU_TERMS}\n"


def _size(n: int) -> str:
    return f"{n / (1 << 20):,.1f} MiB"


def run(args: argparse.Namespace) -> int:
    if getattr(args, "library_command", None) is None:
        args._library_parser.print_usage(sys.stderr)
        print("sketchanim library: choose a subcommand (download-cmu)", file=sys.stderr)
        return 2
    return _download_cmu(args)


def _download_cmu(args: argparse.Namespace) -> int:
    # storage (numpy, scipy, numba, SQLite): +0.7 s that `sketchanim library --help` does not wait for
    from sketchanim.storage.db import Database, DatabaseError
    from sketchanim.storage.importer import ImportUsageError, import_paths

    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    if jobs < 1 or args.retries < 0 or args.timeout <= 0:
        print("sketchanim library download-cmu: --jobs must be at least 1, --retries at least 0, "
              "--timeout positive", file=sys.stderr)
        return 2
    progress = False if args.no_progress else None
    dest = Path(args.dest) if args.dest else dl.default_dest()
    archive = dest / dl.CMU_ARCHIVE
    folder = dest / dl.CMU_FOLDER

    print(f"CMU motion-capture collection: {args.url}")
    print(f"archive: {archive}")
    part = dl.part_path(archive)
    if not archive.is_file() and part.is_file():
        print(f"resuming: {_size(part.stat().st_size)} already in {part}")
    sys.stdout.flush()
    try:
        check, fetched = dl.ensure_archive(
            args.url, archive, sha256=args.sha256, retries=args.retries, timeout=args.timeout, progress=progress,
            log=lambda line: print(line, flush=True),
        )
    except dl.DownloadError as exc:
        raise UserError(str(exc)) from None
    if fetched is None:
        print("already downloaded and verified: nothing to download")
    else:
        resumed = f", resumed after {_size(fetched.resumed_from)}" if fetched.resumed_from else ""
        print(f"downloaded {_size(fetched.transferred)}{resumed}")
    print(
        f"verified: {_size(check.size)}, sha256 {check.sha256}, {check.asf} ASF and {check.amc} AMC files "
        f"({_size(check.uncompressed_bytes)} unpacked)"
    )
    sys.stdout.flush()
    try:
        ex = dl.extract_archive(archive, folder, progress=progress)
    except dl.DownloadError as exc:
        raise UserError(str(exc)) from None
    print(f"unpacked to {folder}: {ex.extracted} files written, {ex.skipped} already there")
    unpaired = [amc for amc, asf in dl.asfamc_pairs(folder) if asf is None]
    if unpaired:
        print(f"warning: {len(unpaired)} AMC files have no ASF in their subject folder (they will fail), e.g. {unpaired[0]}")
    print()
    print(acknowledgement_text())
    sys.stdout.flush()

    try:
        db = Database.open(args.db)
    except DatabaseError as exc:
        raise UserError(str(exc)) from None
    with db:
        try:
            report = import_paths(db, [folder], jobs=jobs, progress=progress)
        except ImportUsageError as exc:  # the folder vanished since it was written
            raise UserError(str(exc)) from None
        print_summary(report)
        print(f"database: {db.path}")
    print()
    print(acknowledgement_text(), end="")
    return 0 if report.ok else 1
