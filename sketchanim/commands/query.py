"""``sketchanim query [--db DB] (--pose F | --poses F.jsonl | --sketch F) [--top K] [--json]``.

Prints one ``sketchanim.matches/1`` document per query (one line each with ``--poses``): the
clips that contain the pose, best first, with frame, score, camera and left/right swap.
Single-pose matching only (motion/rotation curves and multi-pose scoring are not used yet).
"""

from __future__ import annotations

import argparse
import json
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
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None


def _queries(args, UserError):
    from sketchanim.core.pose2d import Pose2D, Pose2DError

    try:
        if args.pose:
            return [Pose2D.from_dict(_read_json(args.pose, UserError), where=args.pose)]
        if args.poses:
            out = []
            try:
                lines = open(args.poses, encoding="utf-8").read().splitlines()
            except OSError as exc:
                raise UserError(f"{args.poses}: cannot read ({exc.strerror or exc})") from None
            for n, line in enumerate(lines, 1):
                if not line.strip():
                    continue
                try:
                    doc = json.loads(line)
                except json.JSONDecodeError as exc:
                    raise UserError(f"{args.poses}: line {n}: not valid JSON ({exc.msg})") from None
                out.append(Pose2D.from_dict(doc, where=f"{args.poses}: line {n}"))
            if not out:
                raise UserError(f"{args.poses}: no poses")
            return out
    except Pose2DError as exc:
        raise UserError(str(exc)) from None
    from sketchanim.core import sketch as sk

    doc = _read_json(args.sketch, UserError)
    docs = doc if isinstance(doc, list) else [doc]
    out = []
    for i, d in enumerate(docs):
        try:
            strokes = [(s["role"], s["points"]) + ((s["joint"],) if "joint" in s else ()) for s in d["strokes"]]
            pose = sk.reconstruct(strokes, allow_partial=True).to_pose2d()
        except (KeyError, TypeError) as exc:
            raise UserError(f"{args.sketch}: sketch {i}: not a sketchanim.sketch/1 document ({exc})") from None
        except ValueError as exc:
            raise UserError(f"{args.sketch}: sketch {i}: {exc}") from None
        out.append(pose)
    return out


def run(args: argparse.Namespace) -> int:
    from sketchanim.cli import UserError
    from sketchanim.core import match as M
    from sketchanim.core import snapshots as snap
    from sketchanim.storage.db import Database, DatabaseError

    if args.top < 1:
        raise UserError("--top must be at least 1")
    queries = _queries(args, UserError)
    try:
        db = Database.open(args.db, create=False)
    except DatabaseError as exc:
        raise UserError(str(exc)) from None
    with db:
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

        for qi, pose in enumerate(queries):
            t0 = time.perf_counter()
            try:
                res = M.search(index, pose, args.top, frames=frames, fps=lambda c: fps[int(c)])
            except M.MatchError as exc:
                raise UserError(f"query {qi}: {exc}") from None
            elapsed = (time.perf_counter() - t0) * 1e3
            results = []
            for rec in res.records():
                info = clips[rec["clip_id"]]
                rec = {"clip_id": rec["clip_id"], "source": info.source, **{k: v for k, v in rec.items() if k != "clip_id"}}
                results.append(rec)
            doc = {"format": "sketchanim.matches/1", "query_index": qi, "elapsed_ms": round(elapsed, 2),
                   "results": results}
            print(json.dumps(doc) if (args.json or args.poses) else json.dumps(doc, indent=1))
    return 0
