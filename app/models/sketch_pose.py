"""The 2D pose of a sketch's body strokes, and the bones to draw for it (no Qt)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, CANONICAL_PARENTS
from sketchanim.core.sketch import SketchError
from sketchanim.core.sketchquery import reconstruct_strokes


def reconstruct_pose(strokes: Sequence[Mapping[str, Any]]) -> tuple[dict | None, str | None]:
    """Reconstruct the 2D pose from ``sketchanim.sketch/1`` stroke dicts (body strokes only).

    Returns ``(pose, error)``: ``pose`` maps canonical joint names to ``(x, y)`` pixels (the
    joints the strokes define, partial while drawing) or is ``None``; ``error`` is the
    reconstruction's ``SketchError`` message (it names the stroke) when it refused the strokes.
    The reconstruction is :func:`sketchanim.core.sketchquery.reconstruct_strokes`, the one
    :meth:`SketchQuery.from_sketches <sketchanim.core.sketchquery.SketchQuery.from_sketches>`
    uses: it keeps the body it reconstructed, so the query that follows a stroke finds it.
    """
    strokes = list(strokes)
    first_error = None
    while any(s.get("role") == "spine" for s in strokes):
        try:
            result = reconstruct_strokes(strokes)
        except SketchError as exc:
            first_error = first_error or str(exc)
            if exc.index is None or not 0 <= exc.index < len(strokes) or exc.role == "spine":
                return None, first_error
            # show what the other strokes give while the faulty one waits to be redrawn
            strokes = strokes[: exc.index] + strokes[exc.index + 1:]
            continue
        return (result.joints or None), first_error
    return None, first_error  # no spine yet: nothing to reconstruct from, not an error


def bones_of(pose: Mapping[str, Sequence[float]]) -> list[tuple[str, str]]:
    """Bones ``(parent, child)`` to draw for a (partial) pose.

    Each present joint is joined to its nearest present ancestor in the canonical hierarchy,
    so a pose without spine_lower/spine_upper still draws pelvis-collar.
    """
    bones = []
    for name in pose:
        if name not in CANONICAL_INDEX:
            continue
        p = int(CANONICAL_PARENTS[CANONICAL_INDEX[name]])
        while p >= 0 and CANONICAL_NAMES[p] not in pose:
            p = int(CANONICAL_PARENTS[p])
        if p >= 0:
            bones.append((CANONICAL_NAMES[p], name))
    return bones
