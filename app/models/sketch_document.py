"""Reading ``sketchanim.sketch/1`` documents into the sketch model's immutable state (no Qt)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sketchanim.app.models.sketch_stroke import (
    ALL_ROLES,
    BODY_ROLES,
    CURVE_ROLES,
    DEFAULT_CANVAS,
    FORMAT,
    N_BODY,
    SketchModelError,
    Stroke,
)
from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.storage.sketchfile import SketchFileError, load_sketches


@dataclass(frozen=True)
class SketchState:
    """An immutable snapshot of the document, one undo-stack entry."""

    body: tuple[Stroke | None, ...] = (None,) * N_BODY
    curves: tuple[Stroke, ...] = ()
    time: float | None = None


def read_sketch_dict(path, index: int = 0) -> dict[str, Any]:
    """The raw ``index``-th ``sketchanim.sketch/1`` dict of a file, validated by the storage layer.

    The raw dict (not the storage's ``Sketch``) is returned so that extra per-stroke fields
    such as ``tilt`` survive.
    """
    sketches = load_sketches(path)  # validates the whole file, errors name file/document/stroke
    if not 0 <= index < len(sketches):
        raise SketchFileError(f"{path}: holds {len(sketches)} sketches, no document {index}")
    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    return data[index] if isinstance(data, list) else data


def as_points(points) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 2 and pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts)), np.ones(len(pts))])
    return pts


def state_from_dict(doc: Mapping[str, Any]) -> tuple[SketchState, tuple[int, int]]:
    """Validate a ``sketchanim.sketch/1`` dict; returns the model state and canvas size."""
    if not isinstance(doc, Mapping):
        raise SketchModelError(f"a sketch document must be a JSON object, got {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise SketchModelError(f"not a {FORMAT} document (format = {doc.get('format')!r})")
    canvas = doc.get("canvas", DEFAULT_CANVAS)
    try:
        cw, ch = (int(canvas[0]), int(canvas[1]))
    except (TypeError, ValueError, IndexError):
        raise SketchModelError(f"canvas must be [width, height], got {canvas!r}") from None
    raw = doc.get("strokes", [])
    if not isinstance(raw, list):
        raise SketchModelError("strokes must be a list")
    body: list[Stroke | None] = [None] * N_BODY
    curves: list[Stroke] = []
    for i, s in enumerate(raw):
        if not isinstance(s, Mapping):
            raise SketchModelError(f"stroke {i}: must be an object")
        role = s.get("role")
        where = f"stroke {i} ({role})"
        if role not in ALL_ROLES:
            raise SketchModelError(f"stroke {i}: unknown role {role!r}")
        try:
            pts = np.asarray(s.get("points", []), dtype=np.float64)
        except (TypeError, ValueError):
            raise SketchModelError(f"{where}: points must be numbers [x, y, t, pressure]") from None
        if pts.ndim != 2 or pts.shape[1] not in (2, 3, 4) or len(pts) == 0:
            raise SketchModelError(f"{where}: points must be a non-empty list of [x, y, t, pressure]")
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        if pts.shape[1] == 3:
            pts = np.column_stack([pts, np.ones(len(pts))])
        joint = s.get("joint")
        if joint is not None and joint not in CANONICAL_INDEX:
            raise SketchModelError(f"{where}: unknown joint {joint!r}")
        try:
            stroke = Stroke(role, pts, s.get("tilt"), joint if role in CURVE_ROLES else None)
        except SketchModelError as exc:
            raise SketchModelError(f"stroke {i}: {exc}") from None
        if role in CURVE_ROLES:
            curves.append(stroke)
            continue
        free = [k for k, r in enumerate(BODY_ROLES) if r == role and body[k] is None]
        if not free:
            raise SketchModelError(f"{where}: more {role} strokes than a figure has")
        if any(body[k] is not None for k in range(free[0] + 1, N_BODY)):
            raise SketchModelError(f"{where}: body strokes must come in the order {', '.join(BODY_ROLES)}")
        body[free[0]] = stroke
    t = doc.get("time")
    if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t)):
        raise SketchModelError(f"time must be a number of seconds, got {t!r}")
    return SketchState(tuple(body), tuple(curves), None if t is None else float(t)), (cw, ch)

