"""What every reader must do with any input: a document that makes sense, or its typed error.

Each ``check_*`` reads one file and returns ``"ok"`` or ``"refused"``; anything else (another
exception, a document with non-finite numbers or more frames than the file has lines, an
error that does not name the file, or an allocation far beyond the input's size) is an
AssertionError naming what went wrong.
"""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import numpy as np

# Peak Python/numpy allocation allowed for one parse: generous for the seeds (a few KB to a few
# tens of KB) and far below what a "Frames: 999999999999" allocation would take.
MEMORY_BASE = 64 << 20
MEMORY_PER_BYTE = 400


def _lines(data: bytes) -> int:
    return data.count(b"\n") + data.count(b"\r") + 1


def bounded(fn, size: int):
    """``fn()`` under tracemalloc; AssertionError when its peak exceeds the bound for ``size``."""
    limit = MEMORY_BASE + MEMORY_PER_BYTE * size
    tracemalloc.start()
    try:
        return fn()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak <= limit, f"peak allocation {peak / 1e6:.0f} MB for a {size} byte input"


def _names_file(exc: Exception, path: Path) -> None:
    msg = str(exc)
    assert str(path) in msg or path.name in msg, f"error does not name the file: {msg!r}"
    assert "\n" not in msg.strip() or len(msg) < 100_000, "error message is unbounded"


def _finite_motion(motion, n_lines: int) -> None:
    assert motion.n_frames <= n_lines + 1, f"{motion.n_frames} frames from a file of {n_lines} lines"
    assert np.isfinite(motion.rotations).all(), "non-finite rotations"
    assert np.allclose(np.linalg.norm(motion.rotations, axis=-1), 1.0, atol=1e-6), "rotations not unit"
    assert np.isfinite(motion.root_positions).all(), "non-finite root positions"
    assert np.isfinite(motion.skeleton.offsets).all(), "non-finite offsets"
    if motion.translations is not None:
        assert np.isfinite(motion.translations).all(), "non-finite translations"
    assert math.isfinite(motion.fps) and motion.fps > 0


def check_bvh(path: Path, data: bytes) -> str:
    from sketchanim.storage.bvh import BvhError, read_bvh

    try:
        doc = bounded(lambda: read_bvh(path), len(data))
    except BvhError as exc:
        _names_file(exc, path)
        assert exc.line is None or 1 <= exc.line <= _lines(data) + 1, f"line {exc.line} outside the file: {exc}"
        return "refused"
    assert np.isfinite(doc.values).all()
    assert doc.values.shape == (doc.n_frames, sum(len(c) for c in doc.channels))
    _finite_motion(doc.motion, _lines(data))
    return "ok"


def check_asf(path: Path, data: bytes):
    """``("ok", AsfSkeleton)`` or ``("refused", None)``."""
    from sketchanim.storage.asfamc import AsfAmcError, read_asf

    try:
        asf = bounded(lambda: read_asf(path), len(data))
    except AsfAmcError as exc:
        _names_file(exc, path)
        assert exc.line is None or 1 <= exc.line <= _lines(data) + 1, str(exc)
        return "refused", None
    assert np.isfinite(asf.directions).all() and np.isfinite(asf.lengths).all()
    assert np.isfinite(asf.axis_angles).all()
    p = asf.parents
    assert np.all(p < np.arange(len(p))), "a parent after its child"
    return "ok", asf


def check_amc(path: Path, data: bytes, asf) -> str:
    from sketchanim.storage.asfamc import AsfAmcError, read_amc

    try:
        doc = bounded(lambda: read_amc(path, asf), len(data))
    except AsfAmcError as exc:
        msg = str(exc)
        assert str(path) in msg or str(getattr(asf, "source", asf)) in msg, f"error names neither file: {msg!r}"
        return "refused"
    _finite_motion(doc.motion, _lines(data))
    assert len(doc.frame_ids) == doc.n_frames
    return "ok"


def check_load(path: Path, data: bytes) -> str:
    """The whole loader (read, map, units, retarget), as the importer's workers run it."""
    from sketchanim.storage.loader import load_clip

    try:
        clip = bounded(lambda: load_clip(path), len(data))
    except ValueError as exc:  # BvhError, AsfAmcError, MappingError, LoadError
        _names_file(exc, path)
        return "refused"
    assert np.isfinite(clip.positions).all(), "non-finite canonical positions"
    assert clip.positions.shape[1:] == (18, 3)
    return "ok"


def check_json(kind: str, path: Path, data: bytes) -> str:
    """``kind``: "sketch", "pose2d" (file readers), "pose2d_dict" (Pose2D.from_dict) or "project"."""
    import json

    if kind == "sketch":
        from sketchanim.storage.sketchfile import SketchFileError as Err, load_sketches as read
    elif kind == "pose2d":
        from sketchanim.storage.sketchfile import SketchFileError as Err, load_pose2d as read
    elif kind == "project":
        from sketchanim.storage.project import ProjectError as Err, load_project as read
    elif kind == "pose2d_dict":
        from sketchanim.core.pose2d import Pose2D, Pose2DError as Err

        try:
            doc = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError):
            return "not JSON"  # the file readers' business, fuzzed with them
        try:
            Pose2D.from_dict(doc, where=str(path))
        except Err as exc:
            assert isinstance(exc, ValueError)
            _names_file(exc, path)
            return "refused"
        return "ok"
    else:
        raise ValueError(kind)
    try:
        doc = bounded(lambda: read(path), len(data))
    except Err as exc:
        assert isinstance(exc, ValueError)
        _names_file(exc, path)
        return "refused"
    if kind == "sketch":
        for sketch in doc:
            check_sketch_points(sketch)
    return "ok"


def check_sketch_points(sketch) -> None:
    """An accepted sketch: finite [n, 4] points, times that never decrease, pressure in 0..1."""
    for i, st in enumerate(sketch.strokes):
        p = np.asarray(st.points)
        assert p.ndim == 2 and p.shape[1] == 4 and len(p) > 0, f"stroke {i}: points of shape {p.shape}"
        assert np.isfinite(p).all(), f"stroke {i}: non-finite values accepted"
        assert (np.diff(p[:, 2]) >= 0).all(), f"stroke {i}: decreasing times accepted"
        assert ((p[:, 3] >= 0) & (p[:, 3] <= 1)).all(), f"stroke {i}: pressure outside 0..1 accepted"


def check_sketch_query(path: Path, data: bytes) -> str:
    """What ``sketchanim query --sketch`` does with a file before the database: read it
    (storage/sketchfile.py's limits and validation), then reconstruct every sketch as the
    command does. ``"ok"``, ``"refused"`` (the reader) or ``"refused (reconstruct)"``."""
    from sketchanim.core import sketch as sk
    from sketchanim.storage.sketchfile import (MAX_POINTS_PER_STROKE, MAX_STROKES_PER_SKETCH, SketchFileError,
                                               load_sketches)

    try:
        docs = bounded(lambda: load_sketches(path), len(data))
    except SketchFileError as exc:
        _names_file(exc, path)
        return "refused"
    outcome = "ok"
    for d in docs:
        assert len(d.strokes) <= MAX_STROKES_PER_SKETCH, f"{len(d.strokes)} strokes accepted"
        assert all(len(s.points) <= MAX_POINTS_PER_STROKE for s in d.strokes), "a stroke past the point limit accepted"
        check_sketch_points(d)
        try:
            sk.reconstruct(d.strokes, allow_partial=True)
        except ValueError:  # the command reports it as "<file>: sketch i: ..."
            outcome = "refused (reconstruct)"
    return outcome


def check_poses_stream(path: Path, data: bytes) -> str:
    """A ``--poses`` stream through the command's own code (sketchanim/commands/query.py
    ``_run_stream``: bounded line reading, the JSON limits, Pose2D validation), answered by a
    stub in place of the matcher. Every answer must be one strict-JSON line with an increasing
    1-based ``line``, an ``error`` naming the file and the line (also on stderr) or results,
    and exit 1 exactly when a line failed. ``"ok"``, ``"refused"`` (some lines failed) or
    ``"no poses"``."""
    import contextlib
    import io
    import json

    from sketchanim.cli import UserError
    from sketchanim.commands import query

    class _NoResults:
        def records(self):
            return []

    out, err = io.StringIO(), io.StringIO()

    def run():
        with open(path, "rb") as stream, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            return query._run_stream(str(path), stream, lambda pose: ({}, _NoResults()),
                                     lambda res, where: [], UserError)

    try:
        rc = bounded(run, len(data))
    except UserError as exc:
        assert str(path) in str(exc) and "no poses" in str(exc), str(exc)
        return "no poses"

    def strict(name):
        raise AssertionError(f"{name} in an answer: not JSON")

    answers = [json.loads(line, parse_constant=strict) for line in out.getvalue().splitlines()]
    assert answers, "no answer for a stream with poses"
    lines = [a["line"] for a in answers]
    assert lines == sorted(set(lines)) and lines[0] >= 1, f"answer lines out of order: {lines[:10]}"
    assert [a["query_index"] for a in answers] == list(range(len(answers)))
    errors = [a for a in answers if "error" in a]
    for a in errors:
        assert a["results"] == [] and a["error"].startswith(f"{path}: line {a['line']}: "), a["error"][:200]
        assert "\n" not in a["error"] and len(a["error"]) < 2000, "error message unbounded"
    stderr = err.getvalue()
    assert "Traceback" not in stderr
    assert len(stderr.splitlines()) == len(errors) + (1 if errors else 0), stderr[-500:]
    assert rc == (1 if errors else 0)
    return "refused" if errors else "ok"
