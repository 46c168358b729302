"""``sketchanim report (PROJECT.sketchanim | SEQUENCE.json) [--db DB] --out FILE.html|FILE.json|FILE.pdf``.

The forensic report of a composition (:mod:`sketchanim.storage.report`): every frame traced to
its source file (sha256), take and frame, or to the inputs and weights it was synthesised
from; the exact ``sketchanim export`` command that rebuilds the BVH and that BVH's sha256; key
frames rendered off screen; match scores and joint speeds; measurements; the audit log and its
verification. ``.json`` writes the ``sketchanim.provenance/1`` document; ``.html`` one
self-contained page; ``.pdf`` (or ``--pdf``) prints it with a headless Chromium (exit 1 with a
message where there is none). For a project whose audit log verifies, the report's writing is
appended to the log (action ``report``, with the output's sha256).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="PROJECT.sketchanim|SEQUENCE.json", help="a project file or a sketchanim.sequence/1 file")
    parser.add_argument("--db", default=None,
                        help="database the clips are in (default: the project's database, else library.sqlite in the user data folder)")
    parser.add_argument("--out", required=True, metavar="FILE.html|FILE.json|FILE.pdf", help="file to write; the suffix picks the format")
    parser.add_argument("--pdf", action="store_true", help="also print the HTML report to PDF (beside --out) with a headless browser")
    parser.add_argument("--units", choices=("m", "cm"), default="m", help="units of the BVH export the report hashes (default: m)")
    parser.add_argument("--no-foot-lock", action="store_true", help="compose as 'sketchanim export --no-foot-lock'")
    parser.add_argument("--no-render", action="store_true", help="no key-frame renders or plots (no OpenGL needed)")


def run(args: argparse.Namespace) -> int:
    from sketchanim.cli import UserError
    from sketchanim.storage.report import ReportError, build_report, write_report

    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in (".html", ".htm", ".json", ".pdf"):
        raise UserError(f"{out}: unknown report format {suffix or '(no suffix)'} (use .html, .json or .pdf)")
    if (args.pdf or suffix == ".pdf"):
        from sketchanim.storage.report import find_browser

        if find_browser() is None:
            raise UserError(f"{out}: no headless browser found to print a PDF (install Chromium, e.g. "
                            "'apt-get install chromium', or set SKETCHANIM_BROWSER); write --out FILE.html instead")
    render = not args.no_render and suffix != ".json"
    try:
        report = build_report(args.input, args.db, foot_lock=not args.no_foot_lock, units=args.units, render=render)
        written = write_report(report, out, pdf=args.pdf)
    except ReportError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"{out}: cannot write ({exc.strerror or exc})") from None
    d = report.document
    _log_report(args, d, written)
    print(f"{written}: {d['frames']} frames, " + ", ".join(f"{v} {k}" for k, v in d["counts"].items() if v)
          + f"; export sha256 {d['export']['bvh_sha256'] or '(none: retrieved_only refused)'}; audit log "
          + ("verified" if d["audit"]["ok"] else "absent" if d["audit"]["ok"] is None or not d["audit"]["exists"]
             else f"FAILED at entry {d['audit']['first_bad_index']}"))
    if d["audit"]["exists"] and d["audit"]["ok"] is False:
        print(f"sketchanim report: warning: audit log {d['audit']['path']}: {d['audit']['reason']}", file=sys.stderr)
    return 0


def _log_report(args, doc: dict, written: Path) -> None:
    """Append the report to a project's audit log when one exists and verifies."""
    if doc["audit"]["path"] is None or not doc["audit"]["exists"] or not doc["audit"]["ok"]:
        return
    from sketchanim.storage.audit import AuditError, AuditLog

    try:
        log = AuditLog.open(doc["audit"]["path"])
        log.append("report", {"out": str(Path(written).resolve()),
                              "sha256": hashlib.sha256(Path(written).read_bytes()).hexdigest(),
                              "export_sha256": doc["export"]["bvh_sha256"], "db": doc["database"]["path"]})
    except AuditError as exc:
        print(f"sketchanim report: warning: {exc}", file=sys.stderr)
