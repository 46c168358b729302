"""``sketchanim query [--db DB] (--pose F | --poses F.jsonl | --sketch F) [--top K] [--json]``.

Prints one ``sketchanim.matches/1`` document per query (one line each with ``--poses``): the
clips that contain the pose, best first, with frame, score, camera and left/right swap.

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
damaged) is left out with one stderr warning naming the clip and frame, rather than failing
the query, so that the other results, which are sound, still arrive.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import threading
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", default=None, help="database file (default: library.sqlite in the user data folder)")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--pose", help="a sketchanim.pose2d/1 JSON file")
    src.add_argument("--poses", help="a file of sketchanim.pose2d/1 documents, one JSON object per line")
    src.add_argument("--sketch", help="a sketchanim.sketch/1 JSON file (its body strokes are reconstructed)")
    parser.add_argument("--top", type=int, default=10, help="number of results (default 10)")
    parser.add_argument("--json", action="store_true", help="compact JSON (one line per document)")


def _read_json(path: str, UserError):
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


def _finite(v) -> bool:
    """Whether every number in the JSON-like value ``v`` is finite."""
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, dict):
        return all(_finite(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return all(_finite(x) for x in v)
    return True


def _dumps(doc, indent=None) -> str:
    # allow_nan=False: json.dumps would write NaN / Infinity, which is not JSON; records()
    # drops any result carrying one, so this never raises on what run() prints.
    return json.dumps(doc, indent=indent, allow_nan=False)


def _queries(args, UserError):
    from sketchanim.core.pose2d import Pose2D, Pose2DError

    try:
        if args.pose:
            return [Pose2D.from_dict(_read_json(args.pose, UserError), where=args.pose)]
    except Pose2DError as exc:
        raise UserError(_one_line(str(exc))) from None
    from sketchanim.core import sketch as sk
    from sketchanim.storage.sketchfile import SketchFileError, load_sketches

    try:  # the file reader's validation (finite points, increasing times, roles, joints...)
        docs = load_sketches(args.sketch)
    except SketchFileError as exc:
        raise UserError(str(exc)) from None
    out = []
    for i, d in enumerate(docs):
        try:
            sp = sk.reconstruct(d.strokes, allow_partial=True)
        except ValueError as exc:
            raise UserError(f"{args.sketch}: sketch {i}: {exc}") from None
        if len(docs) > 1 and d.time is None:
            raise UserError(f"{args.sketch}: sketch {i}: a multi-pose query (a list of sketches) needs a "
                            f"numeric 'time' in every sketch")
        out.append(_SketchQuery(sp.to_pose2d(), float(d.time or 0.0), tuple(sp.motion_curves),
                                tuple(sp.rotation_curves)))
    return [out] if len(out) > 1 else out


class _SketchQuery:
    """A reconstructed sketch: its pose, time and curves."""

    def __init__(self, pose, time, motion, rotation):
        self.pose, self.time, self.motion, self.rotation = pose, time, motion, rotation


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

    def __enter__(self) -> "_FirstUseNotice":
        return self

    def __exit__(self, *exc) -> None:
        self.done()  # whatever ends the command (an error included) ends the wait


def run(args: argparse.Namespace) -> int:
    from sketchanim.cli import UserError
    from sketchanim.core import match as M
    from sketchanim.core import multipose as mp
    from sketchanim.core import rerank as rr
    from sketchanim.core import snapshots as snap
    from sketchanim.numba_cache import cache_status
    from sketchanim.storage.db import Database, DatabaseError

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
        queries = _queries(args, UserError)
    try:
        db = Database.open(args.db, read_only=True)
    except DatabaseError as exc:
        if stream is not None:
            stream.close()
        raise UserError(str(exc)) from None
    with db, (stream or contextlib.nullcontext()), _FirstUseNotice(FIRST_USE_NOTICE_S) as notice:
        arrays = db.load_snapshots()
        if len(arrays) == 0:
            raise UserError(f"{db.path}: the database holds no snapshots (import some motion first)")
        clips = {c.id: c for c in db.clips()}
        fps = {c.id: c.fps for c in clips.values()}
        index = M.SnapshotIndex.build(arrays.positions, arrays.clip_ids, arrays.frames,
                                      fps=[fps[int(c)] for c in arrays.clip_ids])
        cache: dict[int, object] = {}

        def frames(clip_id: int):
            # full-rate frames of a clip in the same body frame as its snapshots
            if clip_id not in cache:
                world = db.clip_positions(clip_id)
                body, _, _ = snap.normalise(world, range(len(world)), clips[clip_id].stature)
                cache[clip_id] = body
            return cache[clip_id]

        def world(clip_id: int):
            key = ("world", int(clip_id))
            if key not in cache:
                cache[key] = db.clip_positions(int(clip_id))
            return cache[key]

        def answer(q):
            """(extra fields, MatchResult) of one query; raises MatchError / MultiPoseError."""
            try:
                return _answer(q)
            finally:
                notice.done()  # the kernels this query needed are compiled now

        def _answer(q):
            if isinstance(q, list):  # multi-pose (Eq. 6)
                items = [mp.PoseItem(s.pose, s.time, s.motion, s.rotation) for s in q]
                res = mp.search_multipose(index, items, args.top, world=world, fps=lambda c: fps[int(c)])
                return {"poses": len(items)}, res
            if isinstance(q, _SketchQuery) and (q.motion or q.rotation):  # Eq. 5
                res = rr.search_curves(index, q.pose, args.top, world=world, fps=lambda c: fps[int(c)],
                                       motion=q.motion, rotation=q.rotation, frames=frames)
                return {"curves": {"motion": len(q.motion), "rotation": len(q.rotation)}}, res
            pose = q.pose if isinstance(q, _SketchQuery) else q
            return {}, M.search(index, pose, args.top, frames=frames, fps=lambda c: fps[int(c)])

        def records(res, where: str):
            """The results as matches/1 records; one whose score, time or camera is not a finite
            number (a clip whose stored motion is broken) is left out with a stderr warning:
            NaN is not JSON, and a NaN score has no place in a ranking."""
            out, dropped = [], []
            for rec in res.records():
                if not _finite(rec):
                    dropped.append(f"clip {rec.get('clip_id')} frame {rec.get('frame')}")
                    continue
                info = clips[rec["clip_id"]]
                out.append({"clip_id": rec["clip_id"], "source": info.source,
                            **{k: v for k, v in rec.items() if k != "clip_id"}})
            if dropped:
                print(f"sketchanim query: warning: {where}: {len(dropped)} result(s) left out, their score or time "
                      f"is not a number ({', '.join(dropped[:5])}{', ...' if len(dropped) > 5 else ''}); "
                      f"the clip's stored motion may be damaged", file=sys.stderr, flush=True)
            return out

        if stream is not None:
            return _run_stream(args.poses, stream, answer, records, UserError)

        for qi, q in enumerate(queries):
            t0 = time.perf_counter()
            try:
                extra, res = answer(q)
            except (M.MatchError, mp.MultiPoseError) as exc:
                raise UserError(f"query {qi}: {exc}") from None
            elapsed = (time.perf_counter() - t0) * 1e3
            where = args.pose or args.sketch
            doc = {"format": "sketchanim.matches/1", "query_index": qi, "elapsed_ms": round(elapsed, 2),
                   **extra, "results": records(res, f"{where}: query {qi}")}
            print(_dumps(doc) if args.json else _dumps(doc, indent=1))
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
    from sketchanim.core.pose2d import Pose2DError
    from sketchanim.storage.jsonlimits import JsonInputError, loads_json

    try:
        return loads_json(raw, source=where, max_bytes=MAX_LINE_BYTES, what="a --poses line",
                          line_numbers=False)
    except JsonInputError as exc:
        raise Pose2DError(str(exc)) from None


def _run_stream(path: str, stream, answer, records, UserError) -> int:
    """Answer every non-blank line of the ``--poses`` file ``stream`` (opened binary), one
    compact matches/1 line each, flushed as it is made; a bad line gets an ``error`` answer and
    a stderr line, and the run goes on. Returns the exit status (1 when any line failed).

    Nothing is kept per line (the input is read lazily, answers are written out), so memory
    stays flat however long the stream is.
    """
    from sketchanim.core import match as M
    from sketchanim.core import multipose as mp
    from sketchanim.core.pose2d import Pose2D, Pose2DError

    qi = failed = 0
    for n, raw in enumerate(_lines(stream), 1):
        if raw is not None and not raw.strip():
            continue
        where = f"{path}: line {n}"
        t0 = time.perf_counter()
        extra, results, error = {}, [], None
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
        print(_dumps(out), flush=True)
        qi += 1
    if qi == 0:
        raise UserError(f"{path}: no poses")
    if failed:
        print(f"sketchanim query: {path}: {failed} of {qi} lines failed (each answered with an 'error')",
              file=sys.stderr, flush=True)
        return 1
    return 0
