"""Read and write ``sketchanim.sketch/1`` and ``sketchanim.pose2d/1`` JSON documents.

See shared/spec/FORMATS.md. A sketch file holds one document or a JSON list of them (a
multi-pose query); a pose2d file holds one document. Validation is strict about what the
reconstruction needs and names the file, the document and the stroke (index and role) at
fault. Files are read through :func:`sketchanim.storage.jsonlimits.load_json_file` (size,
depth, NaN and number limits) and their content is bounded by :data:`MAX_POINTS_PER_STROKE`,
:data:`MAX_STROKES_PER_SKETCH` and :data:`MAX_SKETCHES_PER_FILE`; writing is atomic (temporary file in the same folder, fsync, ``os.replace``), so a
crash never leaves half a file behind.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from sketchanim.core.sketch import POSE2D_JOINTS, ROLES, Sketch, SketchError, SketchPose, Stroke
from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.core.strokes import point_problem

# The project's crash-safe write (temp file beside the target, fsync, os.replace, fsync dir);
# re-exported here because the canvas saves sketches through this module.
from .atomic import atomic_write_text
from .jsonlimits import JsonInputError, find_nonfinite, load_json_file

__all__ = [
    "SKETCH_FORMAT", "POSE2D_FORMAT", "MAX_POINTS_PER_STROKE", "MAX_STROKES_PER_SKETCH", "MAX_SKETCHES_PER_FILE",
    "MAX_SKETCH_FILE_BYTES", "MAX_POSE2D_BYTES", "SketchFileError", "sketch_from_dict", "sketch_to_dict",
    "pose2d_from_dict", "load_sketches", "load_sketch", "load_pose2d", "save_sketches",
    "save_pose2d", "atomic_write_text",
]

SKETCH_FORMAT = "sketchanim.sketch/1"
POSE2D_FORMAT = "sketchanim.pose2d/1"

# Limits of what a sketch may hold, checked before the points become arrays. A pen samples at
# about 200 Hz, so a stroke of 100,000 points is over eight minutes of drawing (and its
# reconstruction some seconds); a figure is 6 body strokes plus a few curves.
MAX_POINTS_PER_STROKE = 100_000
MAX_STROKES_PER_SKETCH = 1_000
MAX_SKETCHES_PER_FILE = 1_000  # documents in one multi-pose list
# A point is written in 20-40 bytes: 32 MiB holds several strokes at the point limit.
MAX_SKETCH_FILE_BYTES = 32 << 20
# A pose2d document is under 2 KB.
MAX_POSE2D_BYTES = 1 << 20


class SketchFileError(SketchError):
    """A sketch or pose2d file that cannot be read; the message names file, document, stroke."""


# ----------------------------------------------------------------------------- parsing


def _short(v) -> str:
    """``repr(v)`` of a value from the file, cut to 60 characters: a message stays one short line
    whatever the file holds (a point that is a list of 10,000 lists)."""
    r = repr(v)
    return r if len(r) <= 60 else f"{r[:40]}...{r[-12:]} ({len(r):,} characters)"


def _where(source: str, doc: int | None) -> str:
    return source if doc is None else f"{source} [document {doc}]"


def _number(v) -> bool:
    # JSON integers are unbounded: one beyond float range (1 and 400 zeros) would overflow later.
    return isinstance(v, (int, float)) and not isinstance(v, bool) and (isinstance(v, float) or -1e308 <= v <= 1e308)


def sketch_from_dict(d, source: str = "<sketch>", doc: int | None = None) -> Sketch:
    """Validate a ``sketchanim.sketch/1`` document (parsed JSON) and build a :class:`Sketch`.

    Raises
    ------
    SketchFileError
        Naming ``source``, the document index (in a list) and the stroke index and role.
    """
    w = _where(source, doc)
    if not isinstance(d, dict):
        raise SketchFileError(f"{w}: a sketch document must be a JSON object, got {type(d).__name__}")
    fmt = d.get("format")
    if fmt != SKETCH_FORMAT:
        raise SketchFileError(f"{w}: format is {_short(fmt)}, expected {SKETCH_FORMAT!r}")
    canvas = d.get("canvas")
    if canvas is not None:
        if (not isinstance(canvas, list) or len(canvas) != 2 or not all(_number(c) for c in canvas)
                or not all(math.isfinite(c) for c in canvas) or min(canvas) <= 0):
            raise SketchFileError(f"{w}: canvas must be [width, height] in pixels, got {_short(canvas)}")
        canvas = (int(canvas[0]), int(canvas[1]))
    time = d.get("time")
    if time is not None and (not _number(time) or not math.isfinite(time)):
        raise SketchFileError(f"{w}: time must be a number of seconds, got {_short(time)}")
    strokes = d.get("strokes")
    if not isinstance(strokes, list):
        raise SketchFileError(f"{w}: 'strokes' must be a list")
    if len(strokes) > MAX_STROKES_PER_SKETCH:
        raise SketchFileError(f"{w}: {len(strokes):,} strokes, more than the {MAX_STROKES_PER_SKETCH:,} "
                              "a sketch may hold")
    out = []
    for i, s in enumerate(strokes):
        if not isinstance(s, dict):
            raise SketchFileError(f"{w}: stroke {i} must be an object with 'role' and 'points'",
                                  i, None)
        role = s.get("role")
        lab = f"{w}: stroke {i} ({role})"
        if role not in ROLES:
            raise SketchFileError(f"{w}: stroke {i} has role {_short(role)}, expected one of "
                                  f"{', '.join(ROLES)}", i, role if isinstance(role, str) else None)
        pts = s.get("points")
        if not isinstance(pts, list) or not pts:
            raise SketchFileError(f"{lab}: 'points' must be a non-empty list of [x, y, t, pressure]",
                                  i, role)
        if len(pts) > MAX_POINTS_PER_STROKE:
            raise SketchFileError(f"{lab}: {len(pts):,} points, more than the {MAX_POINTS_PER_STROKE:,} "
                                  "a stroke may hold", i, role)
        for k, p in enumerate(pts):
            if (not isinstance(p, list) or len(p) not in (2, 3, 4)
                    or not all(_number(v) for v in p)):
                raise SketchFileError(f"{lab}: point {k} must be [x, y, t, pressure] numbers, "
                                      f"got {_short(p)}", i, role)
        # [x, y] -> t 0, pressure 1; [x, y, t] -> pressure 1.
        arr = np.array([list(p) + [0.0, 1.0][len(p) - 2:] for p in pts], dtype=np.float64)
        # finite x, y, t and pressure, times that never decrease (the rule reconstruction
        # shares), pressure in 0..1: the first point that breaks any of them is reported
        problems = [point_problem(arr)]
        with np.errstate(invalid="ignore"):
            out_of_range = np.flatnonzero(np.isfinite(arr[:, 3]) & ~((arr[:, 3] >= 0.0) & (arr[:, 3] <= 1.0)))
        if len(out_of_range):
            k = int(out_of_range[0])
            problems.append((k, f"pressure {pts[k][3]} is outside 0..1"))
        problem = min((q for q in problems if q is not None), default=None)
        if problem is not None:
            raise SketchFileError(f"{lab}: point {problem[0]} {problem[1]}", i, role)
        tilt = s.get("tilt")  # optional pen tilt the canvas records: [[x_tilt, y_tilt], ...] degrees
        if tilt is not None:
            if (not isinstance(tilt, list) or len(tilt) != len(pts)
                    or not all(isinstance(v, list) and len(v) == 2 and all(_number(c) for c in v) for v in tilt)):
                raise SketchFileError(f"{lab}: 'tilt' must be one [x_tilt, y_tilt] pair of numbers per point "
                                      f"({len(pts)})", i, role)
            bad = next((k for k, v in enumerate(tilt) if not all(math.isfinite(c) for c in v)), None)
            if bad is not None:
                raise SketchFileError(f"{lab}: point {bad} has a non-finite tilt {_short(tilt[bad])}", i, role)
        joint = s.get("joint")
        if joint is not None:
            if role not in ("motion", "rotation"):
                raise SketchFileError(f"{lab}: only motion and rotation strokes name a joint", i, role)
            if not isinstance(joint, str) or joint not in CANONICAL_INDEX:
                raise SketchFileError(f"{lab}: unknown joint {_short(joint)}", i, role)
        out.append(Stroke(role, arr, joint))
    return Sketch(tuple(out), canvas=canvas, time=None if time is None else float(time))


def sketch_to_dict(sketch: Sketch) -> dict:
    """The ``sketchanim.sketch/1`` document of a :class:`Sketch` (plain Python types)."""
    d: dict = {"format": SKETCH_FORMAT}
    if sketch.canvas is not None:
        d["canvas"] = [int(sketch.canvas[0]), int(sketch.canvas[1])]
    strokes = []
    for s in sketch.strokes:
        e = {"role": s.role, "points": np.asarray(s.points, dtype=np.float64).tolist()}
        if s.joint is not None:
            e["joint"] = s.joint
        strokes.append(e)
    d["strokes"] = strokes
    if sketch.time is not None:
        d["time"] = float(sketch.time)
    return d


def pose2d_from_dict(d, source: str = "<pose2d>") -> SketchPose:
    """Validate a ``sketchanim.pose2d/1`` document and build a :class:`SketchPose`.

    Joints other than the canonical ones are refused; missing ones are absent
    (``present`` False). ``lr_known`` defaults to False.
    """
    if not isinstance(d, dict):
        raise SketchFileError(f"{source}: a pose2d document must be a JSON object")
    if d.get("format") != POSE2D_FORMAT:
        raise SketchFileError(f"{source}: format is {_short(d.get('format'))}, expected {POSE2D_FORMAT!r}")
    joints = d.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise SketchFileError(f"{source}: 'joints' must be a non-empty object name -> [x, y]")
    pos = np.full((len(CANONICAL_INDEX), 2), np.nan)
    for name, xy in joints.items():
        if name not in CANONICAL_INDEX:
            raise SketchFileError(f"{source}: unknown joint {_short(name)} (expected canonical names "
                                  f"such as {', '.join(POSE2D_JOINTS[:4])}, ...)")
        if (not isinstance(xy, list) or len(xy) != 2 or not all(_number(v) for v in xy)
                or not all(math.isfinite(v) for v in xy)):
            raise SketchFileError(f"{source}: joint {_short(name)} must be [x, y] finite numbers, got {_short(xy)}")
        pos[CANONICAL_INDEX[name]] = xy
    lr = d.get("lr_known", False)
    if not isinstance(lr, bool):
        raise SketchFileError(f"{source}: lr_known must be true or false, got {_short(lr)}")
    time = d.get("time")
    if time is not None and (not _number(time) or not math.isfinite(time)):
        raise SketchFileError(f"{source}: time must be a number of seconds, got {_short(time)}")
    return SketchPose(positions=pos, present=np.isfinite(pos).all(axis=1), lr_known=lr,
                      time=None if time is None else float(time))


# ----------------------------------------------------------------------------- files


def _read_json(path, max_bytes: int, what: str) -> object:
    """The file's JSON; NaN and infinities are let through for the validation to name by stroke
    and point (:func:`_no_nonfinite` then refuses any left in a field it does not read)."""
    p = Path(path)
    try:
        return load_json_file(p, max_bytes=max_bytes, what=what, allow_nonfinite=True)
    except OSError as e:
        raise SketchFileError(f"{p}: cannot read ({e.strerror or e})") from None
    except JsonInputError as e:  # too large, not UTF-8, too deep, a huge number, not JSON
        raise SketchFileError(str(e)) from None


def _no_nonfinite(data, source: str) -> None:
    bad = find_nonfinite(data)
    if bad is not None:
        raise SketchFileError(f"{source}: {bad[0]}: {bad[1]}")


def load_sketches(path) -> list[Sketch]:
    """Read a sketch file: one ``sketchanim.sketch/1`` document or a list of them.

    Files over :data:`MAX_SKETCH_FILE_BYTES`, lists of more than :data:`MAX_SKETCHES_PER_FILE`
    documents and the limits of :func:`sketch_from_dict` are refused (SketchFileError).
    """
    data = _read_json(path, MAX_SKETCH_FILE_BYTES, "a sketch file")
    src = str(path)
    if isinstance(data, list):
        if not data:
            raise SketchFileError(f"{src}: an empty list of sketches")
        if len(data) > MAX_SKETCHES_PER_FILE:
            raise SketchFileError(f"{src}: a list of {len(data):,} sketches, more than the "
                                  f"{MAX_SKETCHES_PER_FILE:,} a multi-pose query may hold")
        out = [sketch_from_dict(d, src, k) for k, d in enumerate(data)]
    else:
        out = [sketch_from_dict(data, src)]
    _no_nonfinite(data, src)
    return out


def load_sketch(path) -> Sketch:
    """Read a file holding exactly one sketch document."""
    sk = load_sketches(path)
    if len(sk) != 1:
        raise SketchFileError(f"{path}: holds {len(sk)} sketches, expected one")
    return sk[0]


def load_pose2d(path) -> SketchPose:
    """Read a ``sketchanim.pose2d/1`` file."""
    data = _read_json(path, MAX_POSE2D_BYTES, "a pose2d file")
    pose = pose2d_from_dict(data, str(path))
    _no_nonfinite(data, str(path))
    return pose


def save_sketches(path, sketches) -> None:
    """Write one Sketch (a document) or a sequence of them (a JSON list), atomically."""
    if isinstance(sketches, Sketch):
        payload = sketch_to_dict(sketches)
    else:
        payload = [sketch_to_dict(s) for s in sketches]
    atomic_write_text(path, json.dumps(payload, indent=1) + "\n")


def save_pose2d(path, pose: SketchPose) -> None:
    """Write a pose's ``sketchanim.pose2d/1`` document atomically."""
    atomic_write_text(path, json.dumps(pose.to_pose2d_dict(), indent=1) + "\n")
