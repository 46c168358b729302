"""``sketchanim report (PROJECT.sketchanim | SEQUENCE.json) [--db DB] --out FILE.html|FILE.json|FILE.pdf [--log]``.

The forensic report of a composition (:mod:`sketchanim.report`): first the verification
``sketchanim verify`` runs (:func:`sketchanim.storage.verify.verify_input`: sources re-hashed,
stored motion, audit log, database), its failures in a banner at the top; then every frame
traced to its source file (sha256), take and frame, or to the inputs and weights it was
synthesised from; the exact ``sketchanim export`` command that rebuilds the BVH and that BVH's
sha256; key frames rendered off screen; match scores and joint speeds; measurements; the audit
log and its signers. ``.json`` writes the ``sketchanim.provenance/1`` document; ``.html`` one
self-contained page; ``.pdf`` (or ``--pdf``) prints it with a headless Chromium, JavaScript off
(exit 1 with a message where there is none).

The database is opened read-only. An output that is one of the inputs (the input file, the
database, the audit log, a source or scene file) is refused. Nothing is written into the
project's evidence folder unless ``--log`` is given: then the report's writing is appended to
the audit log (action ``report``, with the output's sha256) when the log verifies.

Exit 0 when the report was written and everything verified; 3 when it was written and the
verification failed (the problems are also printed on stderr); 1 when no report could be made.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

from sketchanim.cli import UserError, check_input_kind
from sketchanim.report import ReportError, build_report, find_browser, write_report
from sketchanim.storage.audit import AuditError, AuditLog


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="PROJECT.sketchanim|SEQUENCE.json", help="a project file or a sketchanim.sequence/1 file")
    parser.add_argument("--db", default=None,
                        help="database the clips are in (default: the project's database, else library.sqlite in the user data folder); opened read-only")
    parser.add_argument("--out", required=True, metavar="FILE.html|FILE.json|FILE.pdf", help="file to write; the suffix picks the format")
    parser.add_argument("--pdf", action="store_true", help="also print the HTML report to PDF (beside --out) with a headless browser")
    parser.add_argument("--units", choices=("m", "cm"), default="m", help="units of the BVH export the report hashes (default: m)")
    parser.add_argument("--no-foot-lock", action="store_true", help="compose as 'sketchanim export --no-foot-lock'")
    parser.add_argument("--bone-lengths", choices=("own", "common"), default=None,
                        help="own: every block keeps its own clip's bone lengths, retrieved frames are their source "
                             "frames; common: posed on the first block's skeleton; default: the mode the project or "
                             "sequence file states, else own")
    parser.add_argument("--no-render", action="store_true", help="no key-frame renders or plots (no OpenGL needed)")
    parser.add_argument("--log", action="store_true",
                        help="append the report (its file and sha256) to the project's audit log, when the log verifies")
    parser.epilog = ("The report states the verification 'sketchanim verify' makes, failures first. Exit 0 when it was "
                     "written and everything verified, 3 when it was written and the verification failed, 1 when no "
                     "report could be made. An output that is one of the inputs is refused.")


def run(args: argparse.Namespace) -> int:
    check_input_kind(args.input)  # a motion file or image: say what was expected
    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in (".html", ".htm", ".json", ".pdf"):
        raise UserError(f"{out}: unknown report format {suffix or '(no suffix)'} (use .html, .json or .pdf)")
    if (args.pdf or suffix == ".pdf"):
        if find_browser() is None:
            raise UserError(f"{out}: no headless browser found to print a PDF (install Chromium, e.g. "
                            "'apt-get install chromium', or set SKETCHANIM_BROWSER); write --out FILE.html instead")
    render = not args.no_render and suffix != ".json"
    try:
        report = build_report(args.input, args.db, foot_lock=not args.no_foot_lock, units=args.units, render=render,
                              bone_lengths=args.bone_lengths)
        written = write_report(report, out, pdf=args.pdf)
    except ReportError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"{out}: cannot write ({exc.strerror or exc})") from None
    d = report.document
    v = d["verification"]
    if args.log:
        _log_report(d, written)
    au = d["audit"]
    audit = ("none (a sequence file)" if au["path"] is None else
             "verified, signed by " + ", ".join(au.get("signers") or []) if au.get("status") == "verified" else
             str(au.get("status") or "failed").upper())
    if d.get("composition_refused"):
        print(f"{written}: nothing composed ({d['composition_refused']}); audit log {audit}")
    elif "scene_clock" in d:
        # a scene of several characters: one line for the scene, each character's frames and BVH
        n_contacts = sum(len(i["contacts"]) for i in d["interactions"])
        print(f"{written}: {len(d['characters'])} characters, {d['frames']} scene frames, {len(d['interactions'])} "
              f"interactions with {n_contacts} contacts; audit log {audit}")
        for c in d["characters"]:
            print(f"  {c['name']}: {c['frames']} frames, " + ", ".join(f"{n} {k}" for k, n in c["counts"].items() if n)
                  + f"; export sha256 {c['export']['bvh_sha256'] or '(none: retrieved_only refused)'}")
    else:
        print(f"{written}: {d['frames']} frames, " + ", ".join(f"{n} {k}" for k, n in d["counts"].items() if n)
              + f"; export sha256 {d['export']['bvh_sha256'] or '(none: retrieved_only refused)'}; audit log {audit}")
    if not v["ok"]:
        for problem in v["problems"]:
            print(f"sketchanim report: verification FAILED: {problem}", file=sys.stderr)
        return 3
    return 0


def _log_report(doc: dict, written: Path) -> None:
    """Append the report to a project's audit log (``--log``), only when the log verifies."""
    au = doc["audit"]
    if au["path"] is None:
        print("sketchanim report: warning: --log: a sequence file has no audit log; nothing appended", file=sys.stderr)
        return
    if au.get("status") != "verified":
        print(f"sketchanim report: warning: --log: the audit log {au['path']} is {au.get('status')}, not verified; "
              "nothing appended", file=sys.stderr)
        return
    try:
        log = AuditLog.open(au["path"], create=False, anchor=au.get("anchor"))
        log.append("report", {"out": str(Path(written).resolve()),
                              "sha256": hashlib.sha256(Path(written).read_bytes()).hexdigest(),
                              "export_sha256": doc.get("export", {}).get("bvh_sha256"), "db": doc["database"]["path"],
                              "verification_ok": bool(doc["verification"]["ok"])})
    except (AuditError, OSError) as exc:
        print(f"sketchanim report: warning: --log: {exc}", file=sys.stderr)
