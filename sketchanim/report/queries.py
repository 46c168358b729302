"""Blocks and the queries that led to them: what the report states about how each block was found.

A block added from a result names it (``query``: index into the project's ``queries``,
``result``: 0-based rank in that query's ``matches.results``; kept in the block's ``info``).
:func:`found_by` gathers, for such a block, the query's sketches, the chosen result's rank and
score, and the other results of that query: the candidates it was chosen over. A block
without a link (placed by hand, a sequence file, a project written before links were kept)
falls back to :func:`block_matches`: the project's results that name its clip and a frame
inside its window. A link whose result is another clip than the block's is a problem, not how
the block was found; the verification (:func:`sketchanim.storage.verify.verify_input`) lists it
and asks every linked query again.
"""

from __future__ import annotations

import json
from typing import Callable, Mapping

from sketchanim.core.timeline import Timeline
from sketchanim.storage.verify import block_link as _block_link
from sketchanim.storage.verify import link_frames, link_notes, link_problem

__all__ = ["block_matches", "block_link", "found_by", "block_entries", "fit_of", "link_problem", "link_notes",
           "link_frames"]


def block_matches(project, timeline: Timeline) -> list[list[dict]]:
    """Per block (listed order): the query results of ``project`` that name its clip and a
    frame inside its window, best first: ``{"query", "sketches", "rank", "frame", "score",
    "camera", "swap"}``, with ``fit_score`` (the result's own fit, :func:`fit_of`) where the
    record holds one. Best first means by that fit. A sequence file (``project`` None) gives
    empty lists."""
    out: list[list[dict]] = [[] for _ in timeline.blocks]
    if project is None:
        return out
    for qi, q in enumerate(project.queries):
        m = q.get("matches")
        if not m:
            continue
        for rank, r in enumerate(m.get("results", [])):
            for k, b in enumerate(timeline.blocks):
                if r.get("clip_id") == b.clip_id and b.from_frame <= r.get("frame", -1) <= b.to_frame:
                    hit = {"query": qi, "sketches": list(q.get("sketches", [])), "rank": rank,
                           "frame": int(r["frame"]), "score": float(r["score"]),
                           "camera": r.get("camera"), "swap": r.get("swap", "none")}
                    if "fit_score" in r:
                        hit["fit_score"] = float(r["fit_score"])
                    out[k].append(hit)
    for hits in out:
        hits.sort(key=lambda h: (-fit_of(h), h["query"], h["rank"]))
    return out


def fit_of(rec: Mapping) -> float:
    """The fit score S(p, r) of a result record: its ``fit_score`` where it has one (its shown
    ``score`` is then capped by the result ranked above it), else its ``score``."""
    v = rec.get("fit_score")
    return float(rec["score"] if v is None else v)


def block_link(info: Mapping) -> tuple[int, int] | None:
    """``(query, result)`` a block's ``info`` names, or None (a block placed by hand).

    Only integers (not booleans) count: the project reader checked them against its queries.
    """
    return _block_link(info)


def _candidate(rank: int, rec: Mapping, clip_name: Callable[[int], str | None]) -> dict:
    clip_id = rec.get("clip_id")
    out = {"rank": rank, "clip_id": clip_id, "source": rec.get("source"),
           "name": clip_name(clip_id) if isinstance(clip_id, int) and not isinstance(clip_id, bool) else None,
           "frame": rec.get("frame"), "time": rec.get("time"), "score": rec.get("score")}
    if "fit_score" in rec:
        out["fit_score"] = rec["fit_score"]
    return out


def found_by(project, info: Mapping, clip_name: Callable[[int], str | None] = lambda _id: None,
             block=None) -> dict | None:
    """How a block with ``info`` was found, or None when it names no query.

    With ``block`` (a :class:`~sketchanim.core.timeline.Block`) the chosen result is checked
    against it (:func:`sketchanim.storage.verify.link_problem` and ``link_notes``, as the
    verification checks it): a result of another clip is a ``problem`` (what the link claims
    is kept as ``claimed``, not stated as how the block was found); a matched frame outside
    the block's window is a ``notes`` entry.

    Returns
    -------
    dict or None
        ``{"query": q, "result": r, "sketches": [int], "curves": int or None, "rank": r,
        "n_results": N, "score", "frame", "time", "clip_id", "source", "name", "camera",
        "swap", "poses" (multi-pose: every key pose's match), "candidates": [{"rank",
        "clip_id", "source", "name", "frame", "time", "score"}, ...]}``: the candidates are
        the query's other results, in rank order. The chosen result and every candidate carry
        ``fit_score`` where the record holds one (the shown ``score`` is then capped by the
        result above it); ``"ranking": "expected_hits"`` is present when the query's results
        are in expected-hit order (:mod:`sketchanim.core.expected_hits`). A link that does not fit the project's
        queries, or that names another clip than ``block``'s, gives ``{"query": q, "result":
        r, "problem": str}`` (with ``claimed``: the result it names). ``notes``: list of str,
        present when the matched frames lie outside ``block``'s window. ``clip_name(clip_id)``
        names a clip's take (None when unknown).
    """
    link = block_link(info)
    if link is None:
        return None
    q, r = link
    queries = project.queries if project is not None else ()
    if not 0 <= q < len(queries):
        return {"query": q, "result": r, "problem": f"query {q} is not in the project ({len(queries)} queries)"}
    query = queries[q]
    matches = query.get("matches") or {}
    results = matches.get("results") or []
    if not 0 <= r < len(results):
        return {"query": q, "result": r, "problem": f"result {r} is not among query {q}'s {len(results)} results"}
    chosen = _candidate(r, results[r], clip_name)
    curves = query.get("curves")
    out = {"query": q, "result": r, "sketches": [int(s) for s in query.get("sketches") or []],
           "curves": curves if isinstance(curves, int) and not isinstance(curves, bool) else None,
           "n_results": len(results), **chosen,
           "camera": results[r].get("camera"), "swap": results[r].get("swap", "none"),
           "candidates": [_candidate(k, rec, clip_name) for k, rec in enumerate(results) if k != r]}
    if results[r].get("poses"):
        out["poses"] = results[r]["poses"]
    if matches.get("ranking") == "expected_hits":
        out["ranking"] = "expected_hits"
    if block is not None:
        problem = link_problem(block, q, r, results[r])
        if problem is not None:
            return {"query": q, "result": r, "problem": problem, "claimed": chosen}
        notes = link_notes(block, results[r])
        if notes:
            out["notes"] = notes
    return out


def block_entries(project, timeline: Timeline, layout, clip_name: Callable[[int], str | None]) -> list[dict]:
    """The document's ``blocks``: per block its window, placement, ``info``, ``found_by``
    (:func:`found_by`), and the fallback ``matches`` / ``best_match`` (:func:`block_matches`)."""
    hits = block_matches(project, timeline)
    blocks = []
    for k, b in enumerate(timeline.blocks):
        blocks.append({"index": k, "clip_id": b.clip_id, "source": b.source, "from_frame": b.from_frame,
                       "to_frame": b.to_frame, "start": b.start, "end": b.end, "duration": b.duration,
                       "yaw_deg": b.yaw_deg, "fps": b.fps, "speed": b.speed,
                       "composed_frames": [layout.first[k], layout.first[k] + layout.count[k] - 1],
                       "info": json.loads(json.dumps(dict(b.info), default=str)),
                       "found_by": found_by(project, b.info, clip_name, b),
                       "matches": hits[k], "best_match": hits[k][0] if hits[k] else None})
    return blocks
