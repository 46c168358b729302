"""``sketchanim verify (PROJECT.sketchanim | SEQUENCE.json) [--db DB] [--json]``.

Checks everything a forensic report of the input would state, with the code ``sketchanim
report`` runs (:func:`sketchanim.storage.verify.verify_input`), and writes nothing: every
source file re-hashed (``sha256_now`` against the sha256 recorded at import; an AMC's ASF too),
the stored motion of every clip the input uses, a project's audit log (signed, chained, tied to
the project file), the database being this program's (opened read-only), a project's scene
files. Prints the problems first, then what was checked; ``--json`` prints the verification
object (FORMATS.md: ``{"ok": ..., "problems": [...]}`` with the details beside them).

Exit 0 when everything holds, 3 when something does not, 1 when the input cannot be verified at
all (no such file, not a project or sequence, no database, clips the database lacks).

A project or sequence of several characters is checked for every character (its sources, its
stored motion, its blocks' links into its own queries, its placements, retrieved-only); each
problem names the character (``B: s2: ... changed since import``).
"""

from __future__ import annotations

import argparse
import json

from sketchanim.cli import UserError, check_input_kind
from sketchanim.storage.jsonvalues import json_default


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="PROJECT.sketchanim|SEQUENCE.json", help="a project file or a sketchanim.sequence/1 file")
    parser.add_argument("--db", default=None,
                        help="database the clips are in (default: the project's database, else library.sqlite in the user data folder); opened read-only")
    parser.add_argument("--json", action="store_true", help="print the verification as JSON")
    parser.epilog = ("Writes nothing. Exit 0 when everything holds, 3 when something does not (each problem printed), "
                     "1 when the input cannot be verified at all.")


def _state(ok: bool | None, good: str = "verified", bad: str = "NOT VERIFIED") -> str:
    return good if ok else bad


def summary(v) -> list[str]:
    """The readable lines of a :class:`~sketchanim.storage.verify.Verification`, problems first."""
    lines = []
    name = v.input.get("path", "")
    if v.ok:
        lines.append(f"{name}: verified (checked {v.checked_at})")
    else:
        n = len(v.problems)
        lines.append(f"{name}: verification FAILED, {n} problem{'s' if n != 1 else ''} (checked {v.checked_at})")
        lines += [f"  problem: {p}" for p in v.problems]
    lines += [f"  warning: {w}" for w in v.warnings]
    db = v.database
    lines.append(f"database: {db.get('path')} " + ("(this program's, opened read-only)" if db.get("recognised")
                                                   else "NOT RECOGNISED: nothing in it was read"))
    for c in v.characters:  # a scene of several characters
        n = len(c.get("problems") or [])
        lines.append(f"character {c['name']}: sources {', '.join(c.get('sources') or []) or 'none'}; "
                     + (f"{n} problem{'s' if n != 1 else ''}" if n else "verified"))
    srcs = v.sources
    lines.append(f"sources: {len(srcs)} checked, {sum(1 for s in srcs.values() if s.get('verified'))} verified")
    for key, s in srcs.items():
        if s.get("sha256_now") is None:
            file_state = "MISSING or unreadable"
        else:
            file_state = "unchanged" if s.get("file_verified") else "CHANGED"
        motion = "stored motion as imported" if s.get("motion_verified") else f"stored motion: {s.get('motion_problem')}"
        lines.append(f"  {key} {_state(s.get('verified'))}: {s.get('abs_path')} {file_state}, {motion} "
                     f"(clip {s.get('clip_id')}, take {s.get('take')})")
        sk = s.get("skeleton_file")
        if sk:
            sk_state = ("MISSING or unreadable" if sk.get("sha256_now") is None else
                        "unchanged" if sk.get("verified") else "CHANGED")
            lines.append(f"     skeleton file {sk.get('abs_path')} {sk_state}")
    if v.audit is None:
        lines.append("audit log: none (a sequence file has no audit log)")
    else:
        lines.append(f"audit log: {v.audit.get('path')}: {v.audit.get('description')}")
        if v.audit.get("signers"):
            lines.append(f"  signed by: {', '.join(v.audit['signers'])}")
    if v.scene_files:
        ok = sum(1 for f in v.scene_files if f.get("verified"))
        lines.append(f"scene files: {len(v.scene_files)} checked, {ok} unchanged")
    return lines


def run(args: argparse.Namespace) -> int:
    # storage.verify (numpy, scipy, numba, SQLite): +0.8 s that `sketchanim verify --help` does not wait for
    from sketchanim.storage.verify import VerifyError, verify_input

    check_input_kind(args.input)  # a motion file or image: say what was expected
    try:
        v = verify_input(args.input, args.db)
    except VerifyError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps(v.to_dict(), indent=1, ensure_ascii=False, allow_nan=False, default=json_default))
    else:
        print("\n".join(summary(v)))
    return 0 if v.ok else 3
