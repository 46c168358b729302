"""Limits with clear messages: hostile sizes, depths and numbers get one line, never a traceback.

Each input below is crafted as an attacker would and run through the real command line
(``sketchanim.cli.main`` in this process): the command must exit 1 and write exactly one stderr
line naming the file and the place (JSON path, line and column, byte offset, or line), with no
"Traceback", in bounded time and memory where the input is large. The limits are the named
constants of storage/jsonlimits.py, storage/sequence.py, storage/project.py,
storage/sketchfile.py, storage/bvh.py, storage/asfamc.py and core/timeline.py. The valid cases
beside them still work.
"""

from __future__ import annotations

import json
import math
import time
import tracemalloc
from pathlib import Path

import pytest

from sketchanim.cli import main
from sketchanim.core.timeline import MAX_COMPOSED_FRAMES
from sketchanim.storage import bvh as bvh_mod
from sketchanim.storage.jsonlimits import MAX_DEPTH, JsonInputError, loads_json
from sketchanim.storage.project import MAX_PROJECT_BYTES
from sketchanim.storage.sequence import MAX_SEQUENCE_BYTES
from sketchanim.storage.sketchfile import (MAX_POINTS_PER_STROKE, MAX_POSE2D_BYTES, MAX_SKETCH_FILE_BYTES,
                                           MAX_SKETCHES_PER_FILE, MAX_STROKES_PER_SKETCH, load_sketches)

from _mutate import POSE2D_DOC, SKETCH_DOC  # noqa: E402  (tests/hardening on sys.path)
from _oracles import bounded  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SYNTHETIC = REPO / "tests" / "data" / "synthetic"
DEEP = b"[" * 100_000 + b"]" * 100_000
DIGITS = "9" * 5000


def run(capsys, *args) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_refused(rc: int, err: str, file, *needles: str) -> str:
    """Exit 1, one stderr line, naming ``file`` and every needle; returns the line."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert rc == 1 and len(lines) == 1, (rc, err)
    assert str(file) in lines[0], lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def db(mocap, tmp_path_factory) -> tuple[Path, int]:
    """``(database path, clip id)`` of a database imported from one real AMC take (343 frames)."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    path = tmp_path_factory.mktemp("limitsdb") / "lib.sqlite"
    with Database.open(path) as d:
        report = import_paths(d, [mocap / "cmu-asfamc/02/02_01.amc"], jobs=1, progress=False)
        assert report.ok, [o.reason for o in report.failed]
        (clip,) = d.clips()
    assert clip.id == 1  # the sequences below name it
    return path, clip.id


def _sequence(clip_id: int, **block) -> dict:
    b = {"clip_id": clip_id, "from_frame": 10, "to_frame": 100, "start": 0.0}
    b.update(block)
    return {"format": "sketchanim.sequence/1", "blocks": [b], "retrieved_only": False}


# ----------------------------------------------------------------------------- sequences

# (id, block fields or a text transform, needles: the place and the reason)
SEQUENCES = [
    ("clip_id 10**30", {"clip_id": 10**30}, ("$.blocks[0].clip_id", "must be <= 9,223,372,036,854,775,807")),
    ("clip_id negative", {"clip_id": -1}, ("$.blocks[0].clip_id", "must be >= 0")),
    ("clip_id 5000 digits", lambda t: t.replace('"clip_id": 1,', f'"clip_id": {DIGITS},'),
     ("line 1, column", "an integer of 5,000 digits")),
    ("duration 1e9 (62 TiB)", {"duration": 1e9}, ("$.blocks[0].duration", "must be <= 86400")),
    ("duration a day at 120 fps", {"duration": 80000.0}, ("$.blocks[0]:", f"more than the {MAX_COMPOSED_FRAMES:,}")),
    ("start 1e9", {"start": 1e9}, ("$.blocks[0].start", "must be <= 86400")),
    ("start -1e300", {"start": -1e300}, ("$.blocks[0].start", "must be >= -86400")),
    ("start NaN", lambda t: t.replace('"start": 0.0', '"start": NaN'), ("$.blocks[0].start", "NaN is not JSON")),
    ("start Infinity", lambda t: t.replace('"start": 0.0', '"start": -Infinity'),
     ("$.blocks[0].start", "-Infinity is not JSON")),
    ("start 1e400", lambda t: t.replace('"start": 0.0', '"start": 1e400'), ("line 1, column", "beyond float range")),
    ("from_frame 10**30", {"from_frame": 10**30, "to_frame": 10**30 + 1}, ("$.blocks[0].from_frame", "must be <=")),
    ("to_frame 10**25", {"to_frame": 10**25}, ("$.blocks[0].to_frame", "must be <= 100,000,000")),
    ("to_frame NaN", lambda t: t.replace('"to_frame": 100', '"to_frame": NaN'), ("$.blocks[0].to_frame", "NaN")),
    ("yaw_deg 1e308", {"yaw_deg": 1e308}, ("$.blocks[0].yaw_deg", "must be <= 1e+06")),
    ("yaw_deg NaN", lambda t: t.replace('"start": 0.0', '"start": 0.0, "yaw_deg": NaN'),
     ("$.blocks[0].yaw_deg", "NaN is not JSON")),
    ("100k deep", lambda t: DEEP.decode(), ("line 1, column 65", f"nested deeper than {MAX_DEPTH} levels")),
    ("100k deep in a block", lambda t: t.replace('"start": 0.0', '"start": 0.0, "x": ' + DEEP.decode()),
     ("line 1, column", "nested deeper")),
    ("lone surrogate", lambda t: t.replace('"start": 0.0', '"start": 0.0, "source": "\\ud800"'),
     ("$.blocks[0].source", "lone surrogate")),
    ("NUL in source", {"source": "a\u0000b"}, ("$.blocks[0].source", "NUL")),
]


@pytest.mark.parametrize("change, needles", [c[1:] for c in SEQUENCES], ids=[c[0] for c in SEQUENCES])
def test_hostile_sequence_values_are_refused(db, tmp_path, capsys, change, needles):
    path, clip_id = db
    doc = _sequence(clip_id)
    if callable(change):
        text = change(json.dumps(doc))
    else:
        doc["blocks"][0].update(change)
        text = json.dumps(doc)
    seq = tmp_path / "seq.json"
    seq.write_text(text, encoding="utf-8", errors="surrogatepass")
    out = tmp_path / "o.bvh"
    t0 = time.perf_counter()
    rc, _, err = run(capsys, "export", seq, "--db", path, "--out", out)
    assert time.perf_counter() - t0 < 20
    assert_refused(rc, err, seq, *needles)
    assert not out.exists()


def test_sequence_not_utf8_names_the_byte(db, tmp_path, capsys):
    path, clip_id = db
    seq = tmp_path / "seq.json"
    seq.write_bytes(json.dumps(_sequence(clip_id)).encode()[:20] + b"\xff\xfe" + b"}")
    rc, _, err = run(capsys, "export", seq, "--db", path, "--out", tmp_path / "o.bvh")
    assert_refused(rc, err, seq, "byte offset 20 (line 1)", "not UTF-8")


def test_sequence_file_over_the_size_limit_is_not_read(db, tmp_path, capsys):
    path, _ = db
    seq = tmp_path / "seq.json"
    with open(seq, "wb") as fh:  # sparse: the size is checked before a byte is read
        fh.truncate(MAX_SEQUENCE_BYTES + 1)
    rc, _, err = run(capsys, "export", seq, "--db", path, "--out", tmp_path / "o.bvh")
    assert_refused(rc, err, seq, f"{MAX_SEQUENCE_BYTES + 1:,} bytes, more than")


def test_valid_sequence_still_exports(db, tmp_path, capsys):
    path, clip_id = db
    seq = tmp_path / "seq.json"
    doc = _sequence(clip_id, yaw_deg=30.0)
    doc["blocks"].append({"clip_id": clip_id, "from_frame": 0, "to_frame": 50, "start": 1.0, "duration": 0.5})
    seq.write_text(json.dumps(doc))
    out = tmp_path / "o.bvh"
    rc, stdout, err = run(capsys, "export", seq, "--db", path, "--out", out)
    assert rc == 0, err
    assert out.is_file() and "frames at 120 fps from 2 blocks" in stdout


# ----------------------------------------------------------------------------- project settings

# (id, settings, needles). Settings that reach the report's renderer, measurements and audit
# check: a wrong type there used to be a TypeError / AttributeError / ValueError traceback.
SETTINGS = [
    ("camera a string", {"camera": "x"}, ("$.settings.camera", "must be a JSON object")),
    ("camera a list", {"camera": [1, 2]}, ("$.settings.camera", "must be a JSON object")),
    ("camera azimuth a string", {"camera": {"azimuth_deg": "x"}}, ("$.settings.camera.azimuth_deg", "finite number")),
    ("camera elevation 95", {"camera": {"elevation_deg": 95}}, ("$.settings.camera.elevation_deg", "must be <= 90")),
    ("camera distance 0", {"camera": {"distance_m": 0}}, ("$.settings.camera.distance_m", "must be > 0")),
    ("camera NaN", {"camera": {"azimuth_deg": math.nan}}, ("$.settings.camera.azimuth_deg", "finite number")),
    ("measurements a string", {"measurements": "x"}, ("$.settings.measurements", "must be a JSON list")),
    ("measurements of numbers", {"measurements": [1]}, ("$.settings.measurements[0]", "must be a JSON object")),
    ("measurement frame a string", {"measurements": [{"frame": "x", "a": "head"}]},
     ("$.settings.measurements[0].frame", "must be an integer")),
    ("measurement without frame", {"measurements": [{"a": "head"}]}, ("$.settings.measurements[0].frame", "missing")),
    ("measurement joint a number", {"measurements": [{"frame": 0, "a": 3}]},
     ("$.settings.measurements[0].a", "must be a non-empty string")),
    ("measurement ground NaN", {"measurements": [{"frame": 0, "a": "head", "ground_y": math.nan}]},
     ("$.settings.measurements[0].ground_y", "finite number")),
    ("audit_anchor a string", {"audit_anchor": "x"}, ("$.settings.audit_anchor", "must be a JSON object")),
    ("audit_anchor entries a string", {"audit_anchor": {"entries": "x"}},
     ("$.settings.audit_anchor.entries", "must be an integer")),
    ("audit_anchor entries negative", {"audit_anchor": {"entries": -5}},
     ("$.settings.audit_anchor.entries", "must be >= 0")),
    ("audit_anchor entries huge", {"audit_anchor": {"entries": 10**30}},
     ("$.settings.audit_anchor.entries", "must be <= 1,000,000,000")),
    ("audit_anchor head a number", {"audit_anchor": {"entries": 1, "head": 5}},
     ("$.settings.audit_anchor.head", "must be a string")),
    ("scene a string", {"scene": "x"}, ("$.settings.scene", "must be a JSON object")),
    ("scene meshes a string", {"scene": {"meshes": "abc"}}, ("$.settings.scene.meshes", "must be a JSON list")),
    ("scene mesh sha256 markup", {"scene": {"meshes": [{"path": "m.obj", "sha256": "<script>alert(1)</script>"}]}},
     ("$.settings.scene.meshes[0].sha256", "64 lower-case hex digits")),
    ("scene image without size", {"scene": {"images": [{"path": "p.png", "sha256": "0" * 64, "metres_per_pixel": 0.01}]}},
     ("$.settings.scene.images[0].size_px", "must be a JSON list")),
    ("scene placement position a string", {"scene": {"placements": [{"block": 0, "position": "ab"}]}},
     ("$.settings.scene.placements[0].position", "must be a JSON list")),
    ("scene placement block 10**30", {"scene": {"placements": [{"block": 10**30, "position": [0, 0]}]}},
     ("$.settings.scene.placements[0].block", "must be <=")),
    ("scene placement NaN", {"scene": {"placements": [{"block": 0, "position": [math.nan, 0]}]}},
     ("$.settings.scene.placements[0].position[0]", "finite number")),
    ("calibration a string", {"calibration": "x"}, ("$.settings.calibration", "must be a JSON object")),
    ("calibration limbs a string", {"calibration": {"height_m": 1.7, "limbs_m": "x"}},
     ("$.settings.calibration.limbs_m", "must be a JSON object")),
    ("NaN in a free setting", {"view": {"zoom": math.nan}}, ("$.settings.view.zoom", "NaN is not JSON")),
    ("Infinity in a block's info", None, ("$.sequence.blocks[0].note", "Infinity is not JSON")),
    ("settings a list", [1, 2], ("$.settings", "must be a JSON object")),
]


def _project(path: Path, clip_id: int, settings) -> dict:
    block = {"clip_id": clip_id, "from_frame": 10, "to_frame": 100, "start": 0.0, "fps": 120.0,
             "n_source_frames": 343}
    if settings is None:
        block["note"] = math.inf
        settings = {}
    return {"format": "sketchanim.project/1", "database": {"path": str(path)},
            "sequence": {"format": "sketchanim.sequence/1", "blocks": [block]}, "settings": settings}


@pytest.mark.parametrize("settings, needles", [c[1:] for c in SETTINGS], ids=[c[0] for c in SETTINGS])
def test_hostile_project_settings_are_refused(db, tmp_path, capsys, settings, needles):
    path, clip_id = db
    proj = tmp_path / "p.sketchanim"
    proj.write_text(json.dumps(_project(path, clip_id, settings), allow_nan=True))
    out = tmp_path / "o.bvh"
    rc, _, err = run(capsys, "export", proj, "--out", out)
    assert_refused(rc, err, proj, *needles)
    assert not out.exists()


def test_project_limits_without_a_database(tmp_path, capsys):
    """A bad project is reported as itself, not as a missing default database."""
    proj = tmp_path / "p.sketchanim"
    proj.write_bytes(b'{"format": "sketchanim.project/1", "settings": ' + DEEP + b"}")
    rc, _, err = run(capsys, "export", proj, "--out", tmp_path / "o.bvh")
    assert_refused(rc, err, proj, "line 1, column", "nested deeper")
    with open(proj, "wb") as fh:
        fh.truncate(MAX_PROJECT_BYTES + 1)
    rc, _, err = run(capsys, "export", proj, "--out", tmp_path / "o.bvh")
    assert_refused(rc, err, proj, "more than the")


def test_valid_project_settings_still_export(db, tmp_path, capsys):
    path, clip_id = db
    settings = {"camera": {"azimuth_deg": 35.0, "elevation_deg": 12.0, "distance_m": 5.0},
                "measurements": [{"frame": 3, "a": "head", "b": None, "label": "", "ground_y": 0.0}],
                "audit_anchor": {"entries": 2, "head": "ab" * 32, "key": "fingerprint"},
                "scene": {"meshes": [], "images": [], "placements": [{"block": 0, "position": [1.0, 2.0],
                                                                      "facing_deg": 90.0}]},
                "calibration": {"height_m": 1.8, "limbs_m": {}}, "view": {"yaw": 30.0}}
    proj = tmp_path / "p.sketchanim"
    proj.write_text(json.dumps(_project(path, clip_id, settings)))
    out = tmp_path / "o.bvh"
    rc, stdout, err = run(capsys, "export", proj, "--out", out)
    assert rc == 0, err
    assert out.is_file() and "91 frames" in stdout


# ----------------------------------------------------------------------------- query inputs

QUERY_FILES = [  # (id, option, bytes, needles)
    ("pose 100k deep", "--pose", DEEP, ("line 1, column 65", "nested deeper")),
    ("pose not UTF-8", "--pose", b'{"format": "\xff\xfe"}', ("byte offset 12 (line 1)", "not UTF-8")),
    ("pose 5000 digits", "--pose", json.dumps(POSE2D_DOC).replace("400", DIGITS, 1).encode(),
     ("line 1, column", "5,000 digits")),
    ("pose NaN", "--pose", json.dumps(POSE2D_DOC).replace("400", "NaN", 1).encode(),
     ("$.joints.pelvis[0]", "NaN is not JSON")),
    ("sketch 100k deep", "--sketch", DEEP, ("line 1, column 65", "nested deeper")),
    ("sketch not UTF-8", "--sketch", b'{"format":\n "\xc3\x28"}', ("byte offset 13 (line 2)", "not UTF-8")),
    ("sketch 5000 digits", "--sketch", json.dumps(SKETCH_DOC).replace("400", DIGITS, 1).encode(),
     ("line 1, column", "5,000 digits")),
    ("sketch points per stroke", "--sketch",
     json.dumps({**SKETCH_DOC, "strokes": [{"role": "spine", "points": [[1.0, float(i)] for i in
                                                                        range(MAX_POINTS_PER_STROKE + 1)]}]}).encode(),
     ("stroke 0 (spine)", f"{MAX_POINTS_PER_STROKE + 1:,} points, more than the {MAX_POINTS_PER_STROKE:,}")),
    ("sketch strokes per sketch", "--sketch",
     json.dumps({**SKETCH_DOC, "strokes": [{"role": "motion", "points": [[1, 2]]}] * (MAX_STROKES_PER_SKETCH + 1)}).encode(),
     (f"{MAX_STROKES_PER_SKETCH + 1:,} strokes, more than",)),
    ("sketches per file", "--sketch", json.dumps([SKETCH_DOC] * (MAX_SKETCHES_PER_FILE + 1)).encode(),
     (f"a list of {MAX_SKETCHES_PER_FILE + 1:,} sketches",)),
    ("sketch NaN in an unread field", "--sketch", json.dumps({**SKETCH_DOC, "extra": [math.nan]}).encode(),
     ("$.extra[0]", "NaN is not JSON")),
]


@pytest.mark.parametrize("option, data, needles", [c[1:] for c in QUERY_FILES], ids=[c[0] for c in QUERY_FILES])
def test_hostile_query_files_are_refused(tmp_path, capsys, option, data, needles):
    f = tmp_path / "q.json"
    f.write_bytes(data)
    t0 = time.perf_counter()
    # the file is refused before any database is opened
    rc, out, err = run(capsys, "query", option, f, "--db", tmp_path / "none.sqlite", "--json")
    assert time.perf_counter() - t0 < 20
    assert_refused(rc, err, f, *needles)
    assert out == ""


@pytest.mark.parametrize("option, limit", [("--pose", MAX_POSE2D_BYTES), ("--sketch", MAX_SKETCH_FILE_BYTES)])
def test_query_files_over_the_size_limit_are_not_read(tmp_path, capsys, option, limit):
    f = tmp_path / "q.json"
    with open(f, "wb") as fh:
        fh.truncate(limit + 1)
    rc, _, err = run(capsys, "query", option, f, "--db", tmp_path / "none.sqlite")
    assert_refused(rc, err, f, f"{limit + 1:,} bytes, more than")


def test_sketch_at_the_point_limit_is_accepted(tmp_path):
    pts = [[100.0 + i * 1e-3, 200.0, i * 1e-4, 1.0] for i in range(MAX_POINTS_PER_STROKE)]
    f = tmp_path / "s.json"
    f.write_text(json.dumps({**SKETCH_DOC, "strokes": SKETCH_DOC["strokes"][:1] + [{"role": "spine", "points": pts}]}))
    (sk,) = load_sketches(f)
    assert len(sk.strokes[1].points) == MAX_POINTS_PER_STROKE


POSES_LINES = [  # (id, bad line, needles beside "f.jsonl: line 2")
    ("huge", b'{"pad": "' + b"x" * (2 << 20) + b'"}', ("longer than 1,048,576 bytes",)),
    ("100k deep", DEEP, ("column 65", "nested deeper")),
    ("not UTF-8", b'{"format": "\xff"}', ("byte offset 12", "not UTF-8")),
    ("5000 digits", json.dumps(POSE2D_DOC).replace("400", DIGITS, 1).encode(), ("column", "5,000 digits")),
    ("NaN", json.dumps(POSE2D_DOC).replace("400", "NaN", 1).encode(), ("$.joints.pelvis[0]", "NaN is not JSON")),
    ("1e400", json.dumps(POSE2D_DOC).replace("400", "1e400", 1).encode(), ("column", "beyond float range")),
]


@pytest.mark.parametrize("line, needles", [c[1:] for c in POSES_LINES], ids=[c[0] for c in POSES_LINES])
def test_hostile_poses_lines_are_answered_with_an_error(db, tmp_path, capsys, line, needles):
    path, _ = db
    f = tmp_path / "q.jsonl"
    f.write_bytes(b"\n" + line + b"\n")  # line 1 blank, line 2 the hostile one
    rc, out, err = run(capsys, "query", "--poses", f, "--db", path, "--json")
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert rc == 1 and len(lines) == 2, err  # the line's error, then the count of failed lines
    assert lines[0].startswith(f"sketchanim query: {f}: line 2: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert "1 of 1 lines failed" in lines[1]
    (answer,) = [json.loads(x) for x in out.splitlines()]
    assert answer["line"] == 2 and answer["results"] == [] and answer["error"] == lines[0].removeprefix("sketchanim query: ")


def _strict_json(text: str):
    def refuse(name):
        raise AssertionError(f"{name} in the output: not JSON")

    return json.loads(text, parse_constant=refuse)


def test_nan_scores_never_reach_the_output(db, tmp_path, capsys, monkeypatch):
    """A result whose score (or time) is not a number is left out with one warning line: the
    output stays valid JSON, and the other results keep their order."""
    from sketchanim.core import match as M

    path, clip_id = db

    class Broken:
        def records(self):
            return [{"clip_id": clip_id, "frame": 3, "time": 0.025, "score": math.nan, "swap": "none",
                     "camera": {"azimuth_deg": 1.0, "elevation_deg": 2.0}},
                    {"clip_id": clip_id, "frame": 9, "time": math.inf, "score": 0.7, "swap": "none",
                     "camera": {"azimuth_deg": 1.0, "elevation_deg": 2.0}},
                    {"clip_id": clip_id, "frame": 5, "time": 5 / 120, "score": 0.5, "swap": "arms",
                     "camera": {"azimuth_deg": 1.0, "elevation_deg": 2.0}}]

    monkeypatch.setattr(M, "search", lambda *a, **k: Broken())
    f = tmp_path / "p.json"
    f.write_text(json.dumps(POSE2D_DOC))
    for extra in ((), ("--json",)):
        rc, out, err = run(capsys, "query", "--pose", f, "--db", path, *extra)
        assert rc == 0 and "Traceback" not in err
        if extra:
            doc = _strict_json(out)
            assert [(r["frame"], r["score"]) for r in doc["results"]] == [(5, 0.5)]
        else:  # the table: its header, the column names and the one sound result
            head, cols, *rows = out.strip().splitlines()
            assert head.startswith("query 0: 1 result in ") and cols.split()[:3] == ["rank", "score", "clip"]
            assert len(rows) == 1 and rows[0].split()[:2] == ["1", "0.500"] and " 5 " in rows[0]
            assert "nan" not in out.lower() and "inf" not in out.lower()
        (warning,) = err.strip().splitlines()
        assert str(f) in warning and f"clip {clip_id} frame 3" in warning and f"clip {clip_id} frame 9" in warning
    g = tmp_path / "q.jsonl"
    g.write_text(json.dumps(POSE2D_DOC) + "\n")
    rc, out, err = run(capsys, "query", "--poses", g, "--db", path, "--json")
    assert rc == 0 and f"{g}: line 1" in err
    assert [r["frame"] for r in _strict_json(out)["results"]] == [5]


# ----------------------------------------------------------------------------- motion files

def _amc_pair(tmp_path: Path, amc: bytes) -> Path:
    (tmp_path / "tiny_chain.asf").write_bytes((SYNTHETIC / "tiny_chain.asf").read_bytes())
    p = tmp_path / "tiny_chain.amc"
    p.write_bytes(amc)
    return p


@pytest.mark.parametrize("jit", ["compiled", "reference"])
def test_amc_frame_number_with_23_digits(tmp_path, capsys, monkeypatch, jit):
    from sketchanim.storage import asfamc

    if jit == "reference":
        monkeypatch.setattr(asfamc, "_parse_regular_text", lambda text, counts: None)
    amc = (SYNTHETIC / "tiny_chain.amc").read_bytes().replace(b"\n2\n", b"\n" + b"1" * 23 + b"\n", 1)
    p = _amc_pair(tmp_path, amc)
    line = amc[: amc.index(b"1" * 23)].count(b"\n") + 1
    rc, _, err = run(capsys, "inspect", p)
    assert_refused(rc, err, p, f"line {line}", "23 digits")


def peak_of(fn) -> tuple[object, int]:
    """``(fn(), peak bytes traced by tracemalloc)``; an exception is re-raised after the stop."""
    tracemalloc.start()
    try:
        return fn(), tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_bvh_with_a_huge_line_is_refused_in_bounded_memory(tmp_path, capsys):
    """A 64 MB one-line MOTION row (the attack used 1 GB and peaked at 8 GB): refused at the
    first MiB past the line limit, with a few MB held, through the reader and the command."""
    head = (SYNTHETIC / "bvh_one_frame.bvh").read_bytes()
    head = head[: head.upper().index(b"MOTION")] + b"MOTION\nFrames: 1\nFrame Time: 0.0083333\n"
    p = tmp_path / "huge.bvh"
    with open(p, "wb") as fh:
        fh.write(head)
        row = b"0.25 " * (1 << 18)  # 1.25 MiB
        for _ in range(52):
            fh.write(row)
        fh.write(b"\n")
    assert p.stat().st_size > 64e6
    line = head.count(b"\n") + 1
    rc, _, err = run(capsys, "inspect", p)  # also imports what the command needs, before measuring
    assert_refused(rc, err, p, f"line {line}", "longer than the 1,048,576 bytes")

    def read():
        with pytest.raises(bvh_mod.BvhError, match=rf"line {line}: a line longer"):
            bvh_mod.read_bvh(p)

    t0 = time.perf_counter()
    _, peak = peak_of(read)
    assert peak < 8 << 20, f"{peak / 1e6:.1f} MB held for a refused line"
    _, peak = peak_of(lambda: run(capsys, "inspect", p))
    assert peak < 16 << 20, f"{peak / 1e6:.1f} MB held by the command"
    assert time.perf_counter() - t0 < 10


def test_amc_with_a_huge_line_is_refused(tmp_path, capsys):
    amc = (SYNTHETIC / "tiny_chain.amc").read_bytes() + b"upper " + b"1 " * (3 << 20) + b"\n"
    p = _amc_pair(tmp_path, amc)
    (_, peak) = peak_of(lambda: run(capsys, "inspect", p))
    assert peak < 16 << 20
    rc, _, err = run(capsys, "inspect", p)
    n_lines = amc.count(b"\n")  # the long line is the last one
    assert_refused(rc, err, p, f"line {n_lines}", "a line longer than")


def test_motion_files_over_the_size_limit_are_not_read(tmp_path, capsys):
    p = tmp_path / "big.bvh"
    with open(p, "wb") as fh:  # sparse
        fh.truncate(bvh_mod.MAX_BVH_BYTES + 1)
    rc, _, err = run(capsys, "inspect", p)
    assert_refused(rc, err, p, f"{bvh_mod.MAX_BVH_BYTES + 1:,} bytes, more than")


# ----------------------------------------------------------------------------- the JSON reader itself

LINE2 = '  "x\\"[[", "b":' + "[" * MAX_DEPTH + "]" * MAX_DEPTH + "}"


@pytest.mark.parametrize("text, place", [
    ('{"a": "' + "[" * 100 + '", "b": 1}', None),  # brackets in a string are not nesting
    ("[" * MAX_DEPTH + "]" * MAX_DEPTH, None),  # at the limit
    ('{"a":\n' + LINE2, f"line 2, column {LINE2.index('[' * MAX_DEPTH) + MAX_DEPTH}"),  # past an escaped quote
    ("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1), f"line 1, column {MAX_DEPTH + 1}"),
])
def test_depth_is_counted_outside_strings(text, place):
    if place is None:
        loads_json(text, source="f.json")
        return
    with pytest.raises(JsonInputError) as info:
        loads_json(text, source="f.json")
    assert info.value.place == place and str(info.value).startswith(f"f.json: {place}: JSON nested deeper")


def test_deep_input_never_reaches_the_decoder():
    t0 = time.perf_counter()
    with pytest.raises(JsonInputError, match="column 65"):
        loads_json(b"[" * 5_000_000, source="f.json")
    assert time.perf_counter() - t0 < 5


@pytest.mark.parametrize("text, needle", [
    ("[1, 2, " + "9" * 310 + "]", "line 1, column 8: an integer of 310 digits"),
    ("[" + "9" * 309 + "]", None),  # at the limit: the field's own check judges it
    ("[1e400]", "line 1, column 2: the number 1e400 is beyond float range"),
    ("[" + "9" * 300 + "e9]", "beyond float range"),
    ('{"k": "NaN", "v": [1, NaN]}', "$.v[1]: NaN is not JSON"),
    ('{"\\udc00": 1}', "$: a string with a lone surrogate"),
    ('{"a": "\\ud83d\\ude00"}', None),  # a surrogate pair is a character
    ("\ufeff{}", None),  # a byte-order mark is skipped
])
def test_numbers_and_strings(text, needle):
    if needle is None:
        loads_json(text, source="f.json")
        return
    with pytest.raises(JsonInputError) as info:
        loads_json(text, source="f.json")
    assert needle in str(info.value)


# ----------------------------------------------------------------------------- linear-time reading (F5, F8)

def _escaped_quotes(n_bytes: int) -> bytes:
    """More than MAX_DEPTH brackets, so the depth scan runs, then a string of escaped quotes
    that never closes (a regular expression retried from every quote: quadratic)."""
    prefix = b"[]" * (MAX_DEPTH + 1)
    return prefix + b'"' + b'\\"' * ((n_bytes - len(prefix)) // 2)


@pytest.mark.parametrize("name", ["seq.json", "p.sketchanim"])
def test_json_of_escaped_quotes_is_refused_in_linear_time(db, tmp_path, capsys, name):
    path, _ = db
    f = tmp_path / name
    f.write_bytes(_escaped_quotes(4 << 20))  # 4 MiB: days with a quadratic scan
    t0 = time.perf_counter()
    rc, _, err = run(capsys, "export", f, "--db", path, "--out", tmp_path / "o.bvh")
    assert time.perf_counter() - t0 < 5
    assert_refused(rc, err, f, "line 1, column 3", "not valid JSON (Extra data)")
    assert not (tmp_path / "o.bvh").exists()


def _blocks(clip_id: int, n: int, **extra) -> list[dict]:
    return [{"clip_id": clip_id, "from_frame": 0, "to_frame": 1, "start": i / 60.0, **extra} for i in range(n)]


def test_sequence_with_too_many_blocks_is_refused_at_once(db, tmp_path, capsys):
    from sketchanim.storage.sequence import MAX_SEQUENCE_BLOCKS, read_sequence

    path, clip_id = db
    seq = tmp_path / "seq.json"
    doc = {"format": "sketchanim.sequence/1", "blocks": _blocks(clip_id, MAX_SEQUENCE_BLOCKS)}
    seq.write_text(json.dumps(doc))
    assert len(read_sequence(seq)["blocks"]) == MAX_SEQUENCE_BLOCKS  # at the limit
    doc["blocks"] = _blocks(clip_id, 100_000)  # 7 MB, under MAX_SEQUENCE_BYTES: a minute to compose
    seq.write_text(json.dumps(doc))
    assert seq.stat().st_size < MAX_SEQUENCE_BYTES
    out = tmp_path / "o.bvh"
    t0 = time.perf_counter()
    rc, _, err = run(capsys, "export", seq, "--db", path, "--out", out)
    assert time.perf_counter() - t0 < 10
    line = assert_refused(rc, err, seq, "$.blocks:", f"100,000 blocks, more than the {MAX_SEQUENCE_BLOCKS:,}")
    assert "$.blocks[" not in line and not out.exists()


def test_project_with_too_many_blocks_is_refused(db, tmp_path, capsys):
    from sketchanim.storage.sequence import MAX_SEQUENCE_BLOCKS

    path, clip_id = db
    proj = tmp_path / "p.sketchanim"
    doc = _project(path, clip_id, {})
    doc["sequence"]["blocks"] = _blocks(clip_id, MAX_SEQUENCE_BLOCKS + 1, fps=120.0, n_source_frames=343)
    proj.write_text(json.dumps(doc))
    out = tmp_path / "o.bvh"
    rc, _, err = run(capsys, "export", proj, "--out", out)
    assert_refused(rc, err, proj, "$.sequence.blocks:", f"{MAX_SEQUENCE_BLOCKS + 1:,} blocks, more than the")
    assert not out.exists()


def test_blocks_naming_sources_by_absolute_path_read_the_sources_once(db, tmp_path, monkeypatch):
    """3000 blocks naming 1500 clips by absolute path: one read of the sources table (a scan
    of every source row per block took minutes), every block resolved to its own clip."""
    import shutil
    import sqlite3

    from sketchanim.storage.db import Database
    from sketchanim.storage.sequence import load_timeline

    src, clip_id = db
    copy = tmp_path / "many.sqlite"
    with Database.open(src):  # closing checkpoints the write-ahead log into the file copied
        pass
    shutil.copyfile(src, copy)
    n = 1500
    c = sqlite3.connect(copy)
    cols_s = [r[1] for r in c.execute("PRAGMA table_info(sources)")]
    cols_c = [r[1] for r in c.execute("PRAGMA table_info(clips)")]
    sel_s = ", ".join({"id": "1000+k", "path": "'rel/take_'||k||'.bvh'", "abs_path": "'/abs/take_'||k||'.bvh'",
                       "sha256": "printf('%064x', k)"}.get(col, col) for col in cols_s)
    sel_c = ", ".join({"id": "1000+k", "source_id": "1000+k", "name": "'take_'||k"}.get(col, col) for col in cols_c)
    cte = f"WITH RECURSIVE r(k) AS (SELECT 1 UNION ALL SELECT k+1 FROM r WHERE k<{n})"
    c.execute(f"INSERT INTO sources {cte} SELECT {sel_s} FROM sources, r WHERE sources.id={clip_id}")
    c.execute(f"INSERT INTO clips {cte} SELECT {sel_c} FROM clips, r WHERE clips.id={clip_id}")
    c.commit()
    c.close()
    blocks = [{"source": f"/abs/take_{i % n + 1}.bvh", "from_frame": 0, "to_frame": 1, "start": i / 60.0}
              for i in range(2 * n)]
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({"format": "sketchanim.sequence/1", "blocks": blocks}))
    reads = []
    real_sources = Database.sources
    monkeypatch.setattr(Database, "sources", lambda self: reads.append(1) or real_sources(self))
    with Database.open(copy) as d:
        t0 = time.perf_counter()
        timeline = load_timeline(seq, d)
        seconds = time.perf_counter() - t0
    assert len(reads) == 1
    assert [b.clip_id for b in timeline.blocks] == [1000 + i % n + 1 for i in range(2 * n)]
    assert {b.source for b in timeline.blocks[:n]} == {f"rel/take_{k}.bvh" for k in range(1, n + 1)}
    assert seconds < 10, seconds


# ----------------------------------------------------------------------------- motion budgets
# MAX_MOTION_CELLS (frames x joints) and MAX_MOTION_VALUES (frames x channels) bound what a few
# bytes a frame may become: a 2 MB file of blank BVH rows under 20 joints took 5 GB, one of bare
# AMC frame numbers 6.8 GB. The budgets are lowered here so that small files exceed them.

def _chain_bvh(n_joints: int, channels: str, rows: bytes, root: str | None = None,
               frames: int = 5) -> tuple[bytes, int]:
    """A chain of ``n_joints`` joints with ``channels`` each (e.g. ``"CHANNELS 0"``; the root
    ``root`` when given) and the MOTION rows ``rows``; also the line number of the first row."""
    head = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", root or channels]
    for k in range(1, n_joints):
        head += [f"JOINT j{k}", "{", "OFFSET 0 1 0", channels]
    head += ["}"] * n_joints + ["MOTION", f"Frames: {frames}", "Frame Time: 0.01"]
    return ("\n".join(head) + "\n").encode() + rows, len(head) + 1


@pytest.fixture(params=["compiled", "numpy"])
def bvh_scanner(request, monkeypatch):
    if request.param == "numpy":
        monkeypatch.setattr(bvh_mod, "_kernel_enabled", lambda: False)
    return request.param


def _refused_bvh(capsys, p: Path, data: bytes, line: int) -> None:
    def read():
        with pytest.raises(bvh_mod.BvhError) as exc:
            bvh_mod.read_bvh(p)
        return exc.value

    exc = bounded(read, len(data))
    assert exc.line == line and "more than" in exc.reason, str(exc)
    rc, _, err = run(capsys, "inspect", p)
    assert_refused(rc, err, p, f"line {line}", "joint poses or")


def test_bvh_blank_rows_count_toward_the_joint_budget(tmp_path, capsys, monkeypatch, bvh_scanner):
    """No channels: blank rows are the frames (what the writer emits), so they count."""
    monkeypatch.setattr(bvh_mod, "MAX_MOTION_CELLS", 1000)  # 50 frames of 20 joints
    data, first = _chain_bvh(20, "CHANNELS 0", b"\n" * 200_000, frames=200_000)
    p = tmp_path / "blank.bvh"
    p.write_bytes(data)
    _refused_bvh(capsys, p, data, first + 50)
    data, _ = _chain_bvh(20, "CHANNELS 0", b"\n" * 49, frames=200_000)  # 50 lines: at the budget
    p.write_bytes(data)
    assert bvh_mod.read_bvh(p).n_frames == 50  # the lines present, under the declared count


def test_bvh_rows_over_the_value_budget(tmp_path, capsys, monkeypatch, bvh_scanner):
    monkeypatch.setattr(bvh_mod, "MAX_MOTION_VALUES", 300)  # 100 frames of 3 channels
    data, first = _chain_bvh(1, "CHANNELS 3 Zrotation Xrotation Yrotation", b"0 0 0\n" * 100_000)
    p = tmp_path / "rows.bvh"
    p.write_bytes(data)
    _refused_bvh(capsys, p, data, first + 100)


def test_bvh_rows_over_the_joint_budget(tmp_path, capsys, monkeypatch, bvh_scanner):
    """One value a row under 10 joints: a 2-byte row is a frame of 10 joint poses."""
    monkeypatch.setattr(bvh_mod, "MAX_MOTION_CELLS", 400)  # 40 frames of 10 joints
    rows = b"\n\n".join([b"1"] * 10_000) + b"\n"  # a blank line between rows: not frames
    data, first = _chain_bvh(10, "CHANNELS 0", rows, root="CHANNELS 1 Zrotation")
    p = tmp_path / "joints.bvh"
    p.write_bytes(data)
    _refused_bvh(capsys, p, data, first + 2 * 40)  # the 41st row


def test_bvh_blank_lines_between_rows_are_not_frames(tmp_path, monkeypatch, bvh_scanner):
    monkeypatch.setattr(bvh_mod, "MAX_MOTION_VALUES", 300)  # 100 frames of 3 channels
    rows = b"0 0 0\n" + b"\n" * 10_000 + b"1 2 3\n" * 99
    data, _ = _chain_bvh(1, "CHANNELS 3 Zrotation Xrotation Yrotation", rows)
    p = tmp_path / "sparse.bvh"
    p.write_bytes(data)
    doc = bounded(lambda: bvh_mod.read_bvh(p), len(data))
    assert doc.n_frames == 100 and doc.values[-1].tolist() == [1.0, 2.0, 3.0]


def test_bvh_frame_errors_before_the_budget_keep_their_line(tmp_path, monkeypatch, bvh_scanner):
    monkeypatch.setattr(bvh_mod, "MAX_MOTION_VALUES", 300)
    rows = b"0 0 0\n" * 7 + b"0 0\n" + b"0 0 0\n" * 1000
    data, first = _chain_bvh(1, "CHANNELS 3 Zrotation Xrotation Yrotation", rows)
    p = tmp_path / "short.bvh"
    p.write_bytes(data)
    with pytest.raises(bvh_mod.BvhError, match=rf"line {first + 7}: frame 7 has 2 values, expected 3"):
        bvh_mod.read_bvh(p)


@pytest.mark.parametrize("jit", ["compiled", "reference"])
@pytest.mark.parametrize("budget", ["MAX_MOTION_CELLS", "MAX_MOTION_VALUES"])
def test_amc_of_bare_frame_numbers_is_refused(tmp_path, capsys, monkeypatch, jit, budget):
    """The hostile file: one frame, then only frame numbers (2 bytes a frame of every joint)."""
    from sketchanim.storage import asfamc

    if jit == "reference":
        monkeypatch.setattr(asfamc, "_parse_regular_text", lambda text, counts: None)
    monkeypatch.setattr(asfamc, budget, 64)
    head = b":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\nupper 0\nlower 0\n"
    amc = head + b"".join(b"%d\n" % k for k in range(2, 100_002))
    p = _amc_pair(tmp_path, amc)
    asf = asfamc.read_asf(p.with_suffix(".asf"))
    n_j = asf.skeleton()[0].n_joints
    cap = 64 // (n_j if budget == "MAX_MOTION_CELLS" else 8)  # 8 values: root 6, upper 1, lower 1
    line = head.count(b"\n") + cap  # frame cap + 1 (frame 1 is 4 lines)

    def read():
        with pytest.raises(asfamc.AsfAmcError) as exc:
            asfamc.read_amc(p, asf)
        return exc.value

    exc = bounded(read, len(amc))
    assert exc.line == line, str(exc)
    rc, _, err = run(capsys, "inspect", p)
    assert_refused(rc, err, p, f"line {line}", f"more than {cap:,} frames")
    # at the budget (and with CRLF line ends) it is read
    ok = head + b"".join(b"%d\n" % k for k in range(2, cap + 1))
    p.write_bytes(ok.replace(b"\n", b"\r\n"))
    assert asfamc.read_amc(p, asf).n_frames == cap
