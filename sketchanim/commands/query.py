"""``sketchanim query [--db DB] (--pose F | --poses F.jsonl | --sketch F) [--top K] [--json]``.

Prints the clips that contain the pose, best first, with frame, score, camera and left/right
swap: a readable table per query (:mod:`sketchanim.commands.query_table`), or with ``--json``
one ``sketchanim.matches/1`` document per query (one line each with ``--poses``). The command
is a thin caller: the file becomes a :class:`~sketchanim.core.sketchquery.SketchQuery`, which
:meth:`sketchanim.storage.library.Library.query` answers (the window's and the self-test's
path), and the document is :meth:`~sketchanim.storage.results.QueryOutcome.document`.

With ``--sketch``, the sketch's ``motion`` and ``rotation`` strokes rerank the pose matches
(:func:`sketchanim.core.rerank.search_curves`, Eq. 5, w = 0.25; the document then carries
``"curves": {"motion": n, "rotation": m}``), and a JSON list of two or more sketch documents,
each with a ``time``, is ONE multi-pose query (:func:`sketchanim.core.multipose.search_multipose`,
Eq. 6): its results are anchored at the first pose's frame and each lists every pose's matched
``frame``, ``time``, ``score`` and time ``weight`` under ``poses``; the document carries
``"poses": R``.

With ``--poses`` the file is read one line at a time and every non-blank line gets exactly one
answer line, in order, so that the answers can be zipped with the input: each document also
carries ``"line"`` (the 1-based line number in the file). A line that cannot be answered (not
JSON, not UTF-8, a pose that fails validation, a pose with no bone to match) is answered with
``"error": "<message naming the file and line>"`` and empty ``results``, the same message goes to
stderr, and the stream carries on with the next line. Exit status (as ``import``): 0 when every
line was answered, 1 when some lines failed (each reported) or the file held no poses, 2 on a
usage error.

Every input is read with the limits of :mod:`sketchanim.storage.jsonlimits` (size, nesting,
encoding, NaN, huge numbers), a ``--poses`` line at most :data:`MAX_LINE_BYTES`; messages name
the file and the place (line and column, byte offset or JSON path). The output is strict JSON:
a result whose score, time or camera is not a finite number (a clip whose stored motion is
damaged) is left out (:attr:`QueryOutcome.dropped`) with one stderr warning naming the clip and
frame, rather than failing the query, so that the other results, which are sound, still arrive.

On the first run after an installation the matcher's numba kernels are not compiled yet (about
40 s on 2 cores): a one-pose query without curves on a library of up to
:data:`~sketchanim.storage.query_engine.REFERENCE_MAX_SNAPSHOTS` snapshots is then answered by the
numpy reference at once (the same results; one stderr line says so) rather than waiting for a
compile the command would not use again; the window compiles them in the background as it opens.
Other queries wait for the kernels (a terminal is told why after a few seconds).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import threading
import time

from sketchanim.cli import UserError
from sketchanim.commands.query_table import render as table
from sketchanim.numba_cache import cache_status


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", default=None, help="database file (default: library.sqlite in the user data folder)")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--pose", help="a sketchanim.pose2d/1 JSON file")
    src.add_argument("--poses", help="a file of sketchanim.pose2d/1 documents, one JSON object per line")
    src.add_argument("--sketch", help="a sketchanim.sketch/1 JSON file (its body strokes are reconstructed)")
    parser.add_argument("--top", type=int, default=10, help="number of results (default 10)")
    parser.add_argument("--json", action="store_true",
                        help="print sketchanim.matches/1 JSON, one line per query, instead of the table")


def _read_json(path: str, UserError):
    # storage (numpy, ...): part of the +0.7 s that `sketchanim query --help` does not wait for
    from sketchanim.storage.jsonlimits import JsonInputError, load_json_file
    from sketchanim.storage.sketchfile import MAX_POSE2D_BYTES

    try:
        return load_json_file(path, max_bytes=MAX_POSE2D_BYTES, what="a pose2d file")
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except JsonInputError as exc:  # too large, not UTF-8, too deep, NaN, a huge number, not JSON
        raise UserError(str(exc)) from None


MAX_MESSAGE_CHARS = 500  # a validation message quotes the bad value: a line-long quote at most


def _one_line(message: str) -> str:
    """``message`` on one line of at most :data:`MAX_MESSAGE_CHARS` characters (a pose's message
    quotes the value at fault, which a hostile line makes as long as the line)."""
    message = " ".join(message.split())
    if len(message) <= MAX_MESSAGE_CHARS:
        return message
    return f"{message[:MAX_MESSAGE_CHARS - 60]} ... {message[-40:]} ({len(message):,} characters)"


def _dumps(doc, indent=None) -> str:
    # allow_nan=False: json.dumps would write NaN / Infinity, which is not JSON; Library.query
    # leaves out any result carrying one, so this never raises on what run() prints.
    return json.dumps(doc, indent=indent, allow_nan=False)


def _queries(args, UserError):
    """The file's queries: ``[SketchQuery]`` (a list of sketches is one multi-pose query)."""
    # core and storage: part of the +0.7 s that `sketchanim query --help` does not wait for
    from sketchanim.core.pose2d import Pose2D, Pose2DError
    from sketchanim.core.sketchquery import SketchQuery, SketchQueryError

    try:
        if args.pose:
            return [SketchQuery.of_pose(Pose2D.from_dict(_read_json(args.pose, UserError), where=args.pose), args.top)]
    except Pose2DError as exc:
        raise UserError(_one_line(str(exc))) from None
    from sketchanim.storage.sketchfile import (
        SketchFileError,
        load_sketches,
        sketch_to_dict,
    )

    try:  # the file reader's validation (finite points, increasing times, roles, joints...)
        docs = [sketch_to_dict(d) for d in load_sketches(args.sketch)]
    except SketchFileError as exc:
        raise UserError(str(exc)) from None
    try:
        return [SketchQuery.from_sketches(docs, args.top)]
    except SketchQueryError as exc:
        raise UserError(f"{args.sketch}: {exc}") from None


FIRST_USE_NOTICE_S = 3.0
"""Seconds into the index build and first answer after which the command says why it is slow."""


def _stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed
        return False


class _FirstUseNotice:
    """One stderr line when the index build and first answer take long: on the first run after
    installation numba compiles the matcher's kernels (about 45 s on 2 cores; later
    runs load them from its cache at once), and a silent command looks hung. Only for a person
    at a terminal: a script reading stderr gets the errors alone, whatever the timing."""

    def __init__(self, delay_s: float) -> None:
        self._timer = threading.Timer(delay_s, self._say)
        self._timer.daemon = True
        if _stderr_is_terminal():
            self._timer.start()

    @staticmethod
    def _say() -> None:
        print("sketchanim: compiling the matcher's kernels (once per installation, under a minute; "
              "later runs load them at once) ...", file=sys.stderr, flush=True)

    def done(self) -> None:
        self._timer.cancel()

    def __enter__(self) -> _FirstUseNotice:
        return self

    def __exit__(self, *exc) -> None:
        self.done()  # whatever ends the command (an error included) ends the wait


def _say_reference() -> None:
    """The one stderr line of a command answered by the numpy reference.

    A one-shot command does not compile the kernels for later: on a library the reference
    answers (:data:`sketchanim.storage.query_engine.REFERENCE_MAX_SNAPSHOTS`) it answers at once
    instead of waiting about 40 s, and the window compiles them in the background as it opens.
    """
    from sketchanim.storage.query_engine import COMPILE_NOTE

    print(f"sketchanim query: answered by the numpy reference while the fast kernels are not compiled "
          f"({COMPILE_NOTE}: the window compiles them as it opens; the results are the same)",
          file=sys.stderr, flush=True)


def _warn_dropped(outcome, where: str) -> None:
    """One stderr line naming the results :meth:`Library.query` left out (not a number)."""
    dropped = [f"clip {c} frame {f}" for c, f in getattr(outcome, "dropped", ())]
    if dropped:
        print(f"sketchanim query: warning: {where}: {len(dropped)} result(s) left out, their score or time "
              f"is not a number ({', '.join(dropped[:5])}{', ...' if len(dropped) > 5 else ''}); "
              f"the clip's stored motion may be damaged", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    # the engine and storage (numpy, scipy, numba, SQLite): +0.7 s that `sketchanim query --help` does not wait for
    from sketchanim.core import match as M
    from sketchanim.core import multipose as mp
    from sketchanim.core.sketchquery import SketchQuery
    from sketchanim.storage.library import Library, LibraryError, choose_database

    if args.top < 1:
        raise UserError("--top must be at least 1")
    status = cache_status()  # known once the kernels are decorated (importing match)
    if status is not None:
        print(f"sketchanim: {status}", file=sys.stderr, flush=True)
    if args.poses:
        try:  # binary: each line is decoded on its own, so a bad byte fails that line only
            stream = open(args.poses, "rb")
        except OSError as exc:
            raise UserError(f"{args.poses}: cannot read ({exc.strerror or exc})") from None
        queries = None
    else:
        stream = None
        queries = _queries(args, UserError)  # the file is refused before the database is opened
    with (stream or contextlib.nullcontext()), _FirstUseNotice(FIRST_USE_NOTICE_S) as notice:
        try:
            choice = None if args.db else choose_database(None)  # as the window and `info` choose
            lib = Library(args.db or choice.path, read_only=True)
        except (LibraryError, OSError, ValueError) as exc:
            raise UserError(str(exc)) from None
        if choice is not None and choice.is_starter:
            print(f"sketchanim query: no library imported yet: answering from the bundled starter library "
                  f"({lib.n_clips} clips)", file=sys.stderr, flush=True)
        try:
            if lib.index is None:
                raise UserError(f"{lib.path}: the database holds no snapshots (import some motion first)")

            said_reference = []

            def answer(q):
                """(document fields, QueryOutcome) of one query; raises MatchError / MultiPoseError."""
                try:
                    if not isinstance(q, SketchQuery):
                        q = SketchQuery.of_pose(q, args.top)
                    outcome = lib.query(q)
                finally:
                    notice.done()  # the kernels this query needed are compiled now
                if outcome.engine == "reference" and not said_reference:
                    said_reference.append(True)
                    _say_reference()
                return outcome.extra(), outcome

            def records(outcome, where: str):
                """The document's results; the ones left out are named on stderr."""
                _warn_dropped(outcome, where)
                return [r.record() for r in outcome.results]

            def render(doc, outcome) -> str:
                return _dumps(doc) if args.json else table(doc, outcome)

            if stream is not None:
                return _run_stream(args.poses, stream, answer, records, UserError, render=render)
            where = args.pose or args.sketch
            for qi, q in enumerate(queries):
                try:
                    _, outcome = answer(q)
                except (M.MatchError, mp.MultiPoseError) as exc:
                    raise UserError(f"query {qi}: {exc}") from None
                _warn_dropped(outcome, f"{where}: query {qi}")
                print(render(outcome.document(qi), outcome))
        finally:
            lib.close()
    return 0


MAX_LINE_BYTES = 1 << 20  # a pose line is well under 2 KB; a longer one is not read into memory


def _lines(stream, limit: int = MAX_LINE_BYTES):
    """The lines of binary ``stream``, each with at most ``limit`` bytes held in memory: a longer
    line is consumed in ``limit``-sized pieces and yielded as ``None``."""
    while True:
        line = stream.readline(limit + 1)
        if not line:
            return
        if len(line) > limit and not line.endswith(b"\n"):
            while line and not line.endswith(b"\n"):
                line = stream.readline(limit)
            yield None
        else:
            yield line


def parse_line(raw: bytes, where: str):
    """One ``--poses`` line (bytes, at most :data:`MAX_LINE_BYTES`) parsed as JSON, with the
    limits of :func:`sketchanim.storage.jsonlimits.loads_json` (UTF-8, depth, NaN, huge
    numbers); a byte-order mark is skipped. Raises ``Pose2DError`` naming ``where`` (the file
    and line) and the column or byte offset."""
    # core and storage: loaded by run() before any line is read; not at the top for `query --help`
    from sketchanim.core.pose2d import Pose2DError
    from sketchanim.storage.jsonlimits import JsonInputError, loads_json

    try:
        return loads_json(raw, source=where, max_bytes=MAX_LINE_BYTES, what="a --poses line",
                          line_numbers=False)
    except JsonInputError as exc:
        raise Pose2DError(str(exc)) from None


def _run_stream(path: str, stream, answer, records, UserError, render=None) -> int:
    """Answer every non-blank line of the ``--poses`` file ``stream`` (opened binary), one
    answer each (``render(doc, result)``, default: the compact matches/1 line), flushed as it
    is made; a bad line gets an ``error`` answer and a stderr line, and the run goes on.
    ``answer(pose) -> (document fields, result)`` and ``records(result, where) -> [record]``
    answer one pose. Returns the exit status (1 when any line failed).

    Nothing is kept per line (the input is read lazily, answers are written out), so memory
    stays flat however long the stream is.
    """
    # the engine: loaded by run() already; not at the top for `query --help` (+0.7 s)
    from sketchanim.core import match as M
    from sketchanim.core import multipose as mp
    from sketchanim.core.pose2d import Pose2D, Pose2DError

    qi = failed = 0
    for n, raw in enumerate(_lines(stream), 1):
        if raw is not None and not raw.strip():
            continue
        where = f"{path}: line {n}"
        t0 = time.perf_counter()
        extra, results, error, res = {}, [], None, None
        try:
            if raw is None:
                raise Pose2DError(f"{where}: longer than {MAX_LINE_BYTES:,} bytes (not a pose; skipped)")
            doc = parse_line(raw, where)
            pose = Pose2D.from_dict(doc, where=where)
            try:
                extra, res = answer(pose)
            except (M.MatchError, mp.MultiPoseError) as exc:
                raise Pose2DError(f"{where}: query {qi}: {exc}") from None
            results = records(res, f"{where}: query {qi}")
        except Pose2DError as exc:
            error = _one_line(str(exc))
            failed += 1
        out = {"format": "sketchanim.matches/1", "query_index": qi, "line": n,
               "elapsed_ms": round((time.perf_counter() - t0) * 1e3, 2), **extra, "results": results}
        if error is not None:
            out["error"] = error
            print(f"sketchanim query: {error}", file=sys.stderr, flush=True)
        print(_dumps(out) if render is None else render(out, res), flush=True)
        qi += 1
    if qi == 0:
        raise UserError(f"{path}: no poses")
    if failed:
        print(f"sketchanim query: {path}: {failed} of {qi} lines failed (each answered with an 'error')",
              file=sys.stderr, flush=True)
        return 1
    return 0
