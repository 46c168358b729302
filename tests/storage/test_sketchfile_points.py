"""Stroke points in sketch files: finite coordinates, times and pressures (and pen tilts), times
that never decrease. Every reader of sketches refuses the same points with a typed error that
names the stroke and the point: the sketch file reader (storage/sketchfile.py), the project
reader (storage/project.py, through the same function), ``sketchanim query --sketch`` (through
the file reader) and reconstruction from arrays (core/strokes.py, finite values only).
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from sketchanim.core.sketch import SketchError, Stroke, reconstruct
from sketchanim.core.strokes import StrokeError, as_stroke_array, point_problem
from sketchanim.storage.sketchfile import SketchFileError, load_sketches, sketch_from_dict


def _doc():
    pts = [[400.0, 300.0 - 10 * k, 0.01 * k, 0.8] for k in range(15)]
    return {"format": "sketchanim.sketch/1",
            "strokes": [{"role": "spine", "points": pts},
                        {"role": "head", "points": [[400.0 + 5 * k, 100.0, 0.01 * k, 1.0] for k in range(8)],
                         "tilt": [[12.0, -3.0]] * 8}]}


@pytest.mark.parametrize("stroke, point, field, value, needle", [
    (0, 4, 2, math.nan, "point 4 has a non-finite time nan"),
    (0, 0, 2, math.inf, "point 0 has a non-finite time inf"),
    (1, 7, 2, -math.inf, "point 7 has a non-finite time -inf"),
    (0, 9, 3, math.nan, "point 9 has a non-finite pressure nan"),
    (1, 2, 3, math.inf, "point 2 has a non-finite pressure inf"),
    (0, 3, 3, 1.5, "point 3 pressure 1.5 is outside 0..1"),
    (0, 5, 0, math.nan, "point 5 has a non-finite coordinate"),
    (1, 1, 1, 1e308, "point 1 has a coordinate beyond 1e+09 px"),
    (0, 6, 2, 0.01, "point 6 has time 0.01 s, before point 5's 0.05 s (times in a stroke must not decrease)"),
    (0, 14, 2, -1.0, "point 14 has time -1 s, before point 13's 0.13 s"),
])
def test_bad_point_is_refused_naming_stroke_and_point(tmp_path, stroke, point, field, value, needle):
    d = _doc()
    d["strokes"][stroke]["points"][point][field] = value
    role = d["strokes"][stroke]["role"]
    f = tmp_path / "s.json"
    f.write_text(json.dumps(d, allow_nan=True))
    with pytest.raises(SketchFileError) as info:
        load_sketches(f)
    assert str(info.value) == f"{f}: stroke {stroke} ({role}): {needle}" or \
        str(info.value).startswith(f"{f}: stroke {stroke} ({role}): {needle}"), str(info.value)
    assert (info.value.index, info.value.role) == (stroke, role)


def test_equal_times_and_points_without_times_are_accepted():
    d = _doc()
    for p in d["strokes"][0]["points"][3:6]:
        p[2] = 0.03  # several tablet events in one millisecond
    d["strokes"][1]["points"] = [p[:2] for p in d["strokes"][1]["points"]]  # [x, y]: t = 0 for all
    sk = sketch_from_dict(d)
    assert np.all(np.diff(sk.strokes[0].points[:, 2]) >= 0) and np.all(sk.strokes[1].points[:, 2] == 0)


@pytest.mark.parametrize("tilt, needle", [
    ([[12.0, -3.0]] * 7, "'tilt' must be one [x_tilt, y_tilt] pair of numbers per point (8)"),
    ([[12.0, -3.0]] * 7 + [[math.nan, 0.0]], "point 7 has a non-finite tilt [nan, 0.0]"),
    ([[12.0, "x"]] * 8, "'tilt' must be one"),
    ("up", "'tilt' must be one"),
])
def test_bad_tilt_is_refused(tilt, needle):
    d = _doc()
    d["strokes"][1]["tilt"] = tilt
    with pytest.raises(SketchFileError, match=r"sk\.json: stroke 1 \(head\): ") as info:
        sketch_from_dict(d, "sk.json")
    assert needle in str(info.value)


def test_first_bad_point_is_the_one_reported():
    """Two faults in one stroke: the earlier point is named, whatever the kinds."""
    d = _doc()
    pts = d["strokes"][0]["points"]
    pts[8][0] = math.nan
    pts[3][2] = -5.0  # decreasing at 3
    pts[1][3] = 2.0  # pressure out of range at 1
    with pytest.raises(SketchFileError, match=r"stroke 0 \(spine\): point 1 pressure 2.0"):
        sketch_from_dict(d)
    pts[1][3] = 0.5
    with pytest.raises(SketchFileError, match=r"stroke 0 \(spine\): point 3 has time -5 s"):
        sketch_from_dict(d)


def test_project_reader_refuses_the_same_points(tmp_path):
    from sketchanim.storage.project import ProjectError, load_project

    doc = {"format": "sketchanim.project/1"}  # the minimal project: every other field defaults
    sketch = _doc()
    sketch["strokes"][0]["points"][4][2] = math.nan
    doc["sketches"] = [_doc(), sketch]
    f = tmp_path / "p.sketchanim"
    f.write_text(json.dumps(doc, allow_nan=True))
    with pytest.raises(ProjectError) as info:
        load_project(f)
    msg = str(info.value)
    assert "p.sketchanim" in msg and "$.sketches[1]" in msg and "stroke 0 (spine): point 4 has a non-finite time" in msg


def test_core_reconstruction_refuses_non_finite_times_and_pressures():
    """Arrays from code: a NaN time or pressure used to be repaired silently; now refused,
    naming the stroke and point. Decreasing times stay allowed there (generated and reversed
    strokes carry synthetic times): only files are held to them."""
    pts = np.array([[0, 0, 0, 1], [5, 5, 0.1, 1], [10, 0, math.nan, 1]], float)
    with pytest.raises(StrokeError, match=r"stroke 2 \(arm\): point 2 has a non-finite time nan"):
        as_stroke_array(pts, "stroke 2 (arm)")
    pts[2, 2], pts[1, 3] = 0.2, math.inf
    with pytest.raises(StrokeError, match=r"point 1 has a non-finite pressure inf"):
        as_stroke_array(pts, "s")
    pts[1, 3] = 3.0  # a finite pressure beyond 0..1: clipped
    assert as_stroke_array(pts, "s")[1, 3] == 1.0
    assert as_stroke_array(pts[::-1], "s").shape == (3, 4)  # reversed: times decrease, accepted
    assert point_problem(np.ascontiguousarray(pts[::-1])) == (
        1, "has time 0.1 s, before point 0's 0.2 s (times in a stroke must not decrease)")

    d = _doc()
    strokes = [Stroke(s["role"], np.array(s["points"])) for s in d["strokes"]]
    bad = np.array(d["strokes"][1]["points"])
    bad[3, 2] = math.inf
    with pytest.raises(SketchError, match=r"stroke 1 \(head\): point 3 has a non-finite time inf") as info:
        reconstruct([strokes[0], Stroke("head", bad)], allow_partial=True)
    assert (info.value.index, info.value.role) == (1, "head")


def test_query_sketch_reads_through_the_file_reader(tmp_path):
    """``sketchanim query --sketch``: a decreasing time is refused before the database is opened."""
    import subprocess
    import sys

    d = _doc()
    d["strokes"][0]["points"][6][2] = 0.0
    f = tmp_path / "q.json"
    f.write_text(json.dumps(d))
    proc = subprocess.run([sys.executable, "-m", "sketchanim", "query", "--db", str(tmp_path / "none.sqlite"),
                           "--sketch", str(f)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stdout == "" and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == (f"sketchanim query: {f}: stroke 0 (spine): point 6 has time 0 s, before point "
                                   f"5's 0.05 s (times in a stroke must not decrease)")


def test_copies_are_not_changed_by_validation():
    d = _doc()
    before = copy.deepcopy(d)
    sketch_from_dict(d)
    assert d == before
