"""The ``sketchanim`` command line (argparse), thin over storage and core.

Each subcommand lives in ``sketchanim.commands.<name>`` with ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only for the command being run, so that
``sketchanim --help`` stays fast and a broken optional dependency affects one command only.
Exit codes: 0 success, 1 some inputs failed (each reported), 2 usage error, 3 a verification
failed (``verify``, and ``report``, which still writes the report with the problems first).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sqlite3
import sys

from sketchanim import __version__

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "inspect": ("sketchanim.commands.inspect", "show how a motion file is read and mapped"),
    "import": ("sketchanim.commands.importcmd", "import BVH and ASF/AMC files or folders into the snapshot database"),
    "info": ("sketchanim.commands.info", "clips, frames, snapshots, sources and size of the snapshot database"),
    "library": ("sketchanim.commands.library", "motion libraries: download-cmu downloads and imports CMU's collection"),
    "export": ("sketchanim.commands.export", "compose a project or sequence file and write it as BVH or glTF binary"),
    "query": ("sketchanim.commands.query", "find the clips that contain a sketched 2D pose (sketchanim.matches/1)"),
    "report": ("sketchanim.commands.report", "forensic report of a project or sequence: provenance of every frame, renders, audit log"),
    "verify": ("sketchanim.commands.verify", "check everything a report would state (sources, stored motion, audit log, database); exit 3 when something fails"),
    "validate": ("sketchanim.commands.validate", "measure the method's error rates on this library (pose and take hit rates), store them for reports"),
}


class UserError(Exception):
    """An error with a message meant for the user (no traceback); exit code 1."""


_CONTROL = {c: f"\\x{c:02x}" for c in (*range(0x00, 0x20), 0x7F)}


def one_line(message) -> str:
    """``message`` as one line of plain text: control characters (a newline or a terminal escape
    in a file name the message quotes) written as ``\\xNN``."""
    return str(message).translate(_CONTROL)


def check_input_kind(path) -> None:
    """Refuse a motion file, image or database given where a project or sequence file is
    expected (``export``, ``report``, ``verify``), before any database is opened.

    Raises
    ------
    UserError
        ``"<file>: expected a project (.sketchanim) or a sequence file (sketchanim.sequence/1
        JSON), not a BVH motion file"`` (:func:`sketchanim.storage.inputkind.sniff_kind`).
    """
    from sketchanim.storage.inputkind import InputKindError, check_project_or_sequence

    try:
        check_project_or_sequence(path)
    except InputKindError as exc:
        raise UserError(str(exc)) from None


def build_parser(load_all: bool = True) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sketchanim",
        description="Sketch a stick figure and retrieve motion-capture sequences containing the pose.",
    )
    parser.add_argument("--version", action="version", version=f"sketchanim {__version__}")
    parser.add_argument("--selftest", action="store_true",
                        help="check this installation (rendering, Qt, a starter-library query, numba) and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if load_all:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # Only the chosen command's module is imported.
    chosen = next((a for a in argv if not a.startswith("-")), None)
    if chosen in COMMANDS:
        parser = build_parser(load_all=False)
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        importlib.import_module(COMMANDS[chosen][0]).add_arguments(sub.choices[chosen])
    else:
        parser = build_parser(load_all=False)
    args, extra = parser.parse_known_args(argv)
    if extra:
        # A flag the chosen subcommand does not know: that subcommand's usage, not the top-level one.
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        where = sub.choices.get(args.command, parser) if args.command else parser
        where.error(f"unrecognized arguments: {' '.join(extra)}")
    if args.selftest:
        # the self-test's checks: 55 ms that the commands do not need (read at call time, so replaceable)
        from sketchanim.selftest import main as selftest

        return selftest()
    if args.command is None:
        if not argv:  # plain `sketchanim`: the application window
            # Qt, the window and the library: 1.0 s that no command needs (read at call time, so replaceable)
            from sketchanim.commands.app import run_app

            return run_app()
        parser.print_help()
        return 0
    module = importlib.import_module(COMMANDS[args.command][0])
    try:
        status = int(module.run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not as an error at interpreter exit
        return status
    except BrokenPipeError:
        # The reader of stdout went away (`sketchanim verify X | head -1`): nothing more to say.
        # stdout now points at the null device so that Python's final flush does not fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except UserError as exc:
        print(f"sketchanim {args.command}: {one_line(exc)}", file=sys.stderr)
        return 1
    except Exception as exc:
        # A database refused while being read (a hostile row or blob, stored motion that is not
        # what was imported): its message names the file, table and clip. Imported here so that
        # --help does not load the storage layer (numpy, scipy, numba, SQLite: +0.8 s).
        from sketchanim.storage.db import DatabaseError, default_path

        if isinstance(exc, DatabaseError):
            print(f"sketchanim {args.command}: {one_line(exc)}", file=sys.stderr)
            return 1
        if isinstance(exc, sqlite3.DatabaseError):
            # SQLite's own error from a page read after the file was recognised ("malformed",
            # "not a database", an I/O error): the file is damaged there (sqlite3 names no file).
            db = getattr(args, "db", None) or default_path()
            print(one_line(f"sketchanim {args.command}: {db}: the database file cannot be read ({exc})"), file=sys.stderr)
            return 1
        raise
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
