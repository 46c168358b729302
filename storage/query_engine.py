"""Which engine function answers a :class:`~sketchanim.core.sketchquery.SketchQuery`, and the
index restricted to the clips a query names.

:meth:`sketchanim.storage.library.Library.query` is the one caller: it supplies the clip data
sources and turns the engine's records into :class:`~sketchanim.storage.results.MatchResult`.
"""

from __future__ import annotations

import numpy as np
from sketchanim.core import match as _match
from sketchanim.core import multipose as _mp
from sketchanim.core import rerank as _rerank
from sketchanim.core.sketchquery import KeyPose, SketchQuery

__all__ = ["as_query", "clip_subset", "run_engine"]


def as_query(query, top_k: int | None, default_top_k: int, curves=None) -> SketchQuery:
    """``query`` as a :class:`SketchQuery`: a SketchQuery (``top_k``, when given, replaces its
    own), or a :class:`Pose2D` / joints ``{name: (x, y)}`` with ``curves``
    ``(motion_curves, rotation_curves)`` when given and ``top_k`` (default ``default_top_k``)."""
    if isinstance(query, SketchQuery):
        if curves:
            raise TypeError("curves= goes with a pose; a SketchQuery carries its curves in its key poses")
        return query if top_k is None or top_k == query.top_k else query.with_top_k(int(top_k))
    k = default_top_k if top_k is None else int(top_k)
    q = SketchQuery.of_pose(query, k)
    if curves:
        motion, rotation = tuple(curves[0]), tuple(curves[1])
        if motion or rotation:
            q = SketchQuery((KeyPose(q.anchor.pose, 0.0, motion, rotation),), k)
    return q


def run_engine(index: _match.SnapshotIndex, query: SketchQuery, *, world, frames, fps, **search_kw):
    """The engine's answer to ``query`` on ``index``: an object with ``records()``.

    Several key poses: :func:`core.multipose.search_multipose` (Eq. 6); one with curves:
    :func:`core.rerank.search_curves` (Eq. 5); else :func:`core.match.search`. ``world`` and
    ``frames`` are callables ``clip_id -> [F, 18, 3]`` (world metres, body frame), ``fps``
    ``clip_id -> float``; ``search_kw`` go to the engine function (and override these).
    """
    kp = query.anchor
    if query.is_multipose:
        items = [_mp.PoseItem(p.pose, p.time, p.motion, p.rotation) for p in query.poses]
        search_kw.setdefault("world", world)
        search_kw.setdefault("fps", fps)
        return _mp.search_multipose(index, items, query.top_k, **search_kw)
    search_kw.setdefault("frames", frames)
    search_kw.setdefault("fps", fps)
    if kp.n_curves:
        search_kw.setdefault("world", world)
        return _rerank.search_curves(index, kp.pose, query.top_k, motion=kp.motion, rotation=kp.rotation,
                                     **search_kw)
    return _match.search(index, kp.pose, query.top_k, **search_kw)


def clip_subset(index: _match.SnapshotIndex, clip_ids) -> _match.SnapshotIndex | None:
    """The snapshots of ``clip_ids`` as an index of their own (bone vectors and start-view codes
    gathered, so that the staged search runs on them as on the whole); None when none of the
    clips has a snapshot. Built once per distinct clip set by the caller's cache."""
    ids = np.flatnonzero(np.isin(index.clip_ids, np.asarray(clip_ids, np.int64)))
    if len(ids) == 0:
        return None
    if len(ids) == index.n:
        return index
    vec = _match.gather_blocks(index.vectors, ids)
    codes = None if index.codes is None else _match.gather_blocks(index.codes, ids)
    return _match.SnapshotIndex(vec, len(ids), index.clip_ids[ids], index.frames[ids], index.times[ids], codes,
                                index.code_views)
