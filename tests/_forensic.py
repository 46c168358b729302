"""A real project for the forensic tests: three clips from ../shared/mocap imported into a temp
database, composed with an overlap (blend), a gap (interpolation) and a resampled block."""

from __future__ import annotations

import shutil
from pathlib import Path

FILES = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/07/07_05.amc", "cmu-bvh-variants/imusim/16_15.bvh")


def stroke(role, pts):
    return {"role": role, "points": [[float(x), float(y), 0.01 * k, 1.0] for k, (x, y) in enumerate(pts)]}


SKETCH = {
    "format": "sketchanim.sketch/1",
    "canvas": [1200, 900],
    "strokes": [
        stroke("spine", [(600, 300), (600, 400), (600, 500)]),
        stroke("head", [(600, 240), (630, 270), (600, 300), (570, 270), (600, 240)]),
        stroke("arm", [(600, 320), (520, 400), (480, 480)]),
        stroke("arm", [(600, 320), (680, 400), (720, 480)]),
        stroke("leg", [(600, 500), (560, 620), (540, 740)]),
        stroke("leg", [(600, 500), (640, 620), (680, 740)]),
    ],
}


def make_library(mocap: Path, folder: Path):
    """``(db path, {file name: ClipInfo})``."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    path = folder / "lib.sqlite"
    with Database.open(path) as db:
        report = import_paths(db, [mocap / f for f in FILES], jobs=1, progress=False)
        assert report.ok, [o.reason for o in report.failed]
        clips = {c.source.rsplit("/", 1)[-1]: c for c in db.clips()}
    return path, clips


def sequence_doc(clips, retrieved_only=False) -> dict:
    a, b, c = clips["02_01.amc"], clips["07_05.amc"], clips["16_15.bvh"]
    return {
        "format": "sketchanim.sequence/1",
        "blocks": [
            {"clip_id": a.id, "from_frame": 50, "to_frame": 250, "start": 0.0},
            {"clip_id": b.id, "from_frame": 30, "to_frame": 230, "start": 1.2, "yaw_deg": 20.0},
            {"clip_id": c.id, "from_frame": 10, "to_frame": 130, "start": 3.2, "duration": 1.5},
        ],
        "retrieved_only": retrieved_only,
    }


def make_project(folder: Path, db_path: Path, clips, *, settings=None, name="case.sketchanim") -> Path:
    """A saved project with the sequence, one sketch and its query's matches."""
    from sketchanim.storage.project import DatabaseRef, Project, save_project
    from sketchanim.storage.sequence import timeline_from_document
    from sketchanim.storage.db import Database

    a, b, c = clips["02_01.amc"], clips["07_05.amc"], clips["16_15.bvh"]
    with Database.open(db_path, create=False) as db:
        tl = timeline_from_document(sequence_doc(clips), db)
        ref = DatabaseRef.of(db)
    matches = {"format": "sketchanim.matches/1", "query_index": 0, "elapsed_ms": 12.0, "results": [
        {"clip_id": a.id, "source": a.source, "frame": 120, "time": 1.0, "score": 0.91,
         "camera": {"azimuth_deg": 30.0, "elevation_deg": 10.0}, "swap": "none"},
        {"clip_id": b.id, "source": b.source, "frame": 100, "time": 0.83, "score": 0.84,
         "camera": {"azimuth_deg": 0.0, "elevation_deg": 10.0}, "swap": "arms"},
        {"clip_id": c.id, "source": c.source, "frame": 400, "time": 3.3, "score": 0.5,
         "camera": {"azimuth_deg": 0.0, "elevation_deg": 0.0}, "swap": "none"},
    ]}
    from sketchanim.storage.project import blocks_from_timeline

    proj = Project(sketches=(SKETCH,), queries=({"sketches": [0], "matches": matches},),
                   blocks=blocks_from_timeline(tl), database=ref, settings=dict(settings or {}))
    path = folder / name
    save_project(path, proj)
    return path


_CACHE: dict = {}


def library(mocap: Path, tmp_path_factory):
    """The imported database, made once per test session (shared by the report test modules)."""
    if "lib" not in _CACHE:
        _CACHE["lib"] = make_library(mocap, tmp_path_factory.mktemp("forensic-lib"))
    return _CACHE["lib"]


def copied_library(mocap: Path, folder: Path):
    """The forensic library imported from *copies* of its files (so that tests may change them):
    ``(db, clips, root)``."""
    root = folder / "mocap"
    for rel in FILES:
        src = mocap / rel
        dst = root / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
        if src.suffix == ".amc":
            for asf in src.parent.glob("*.asf"):
                shutil.copy2(asf, dst.parent / asf.name)
    db, clips = make_library(root, folder)
    return db, clips, root
