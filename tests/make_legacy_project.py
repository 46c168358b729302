"""Writes ``tests/data/legacy/``: a single-character project saved by a sketchanim without
characters, and the sha256 of what that version exported from it (``expected.json``).

Run with the version whose files are to be kept (a checkout of it, its package importable)::

    SKETCHANIM_TEST_DATA=../shared/mocap python tests/make_legacy_project.py tests/data/legacy

The database is imported from :data:`FILES` in this order with one job, so clip ids are the
same wherever the test rebuilds it (``tests/storage/test_legacy_project.py``).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

FILES = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/07/07_05.amc", "cmu-bvh-variants/imusim/16_15.bvh")
EXPORTS = (("own.bvh", ()), ("common.bvh", ("--bone-lengths", "common")), ("scene.glb", ()),
           ("cm_xyz.bvh", ("--units", "cm", "--rotation-order", "XYZ")))


def build_database(mocap: Path, path: Path) -> dict:
    """Imports :data:`FILES` into ``path``; ``{file name: ClipInfo}``."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    with Database.open(path) as db:
        report = import_paths(db, [mocap / f for f in FILES], jobs=1, progress=False)
        assert report.ok, [o.reason for o in report.failed]
        return {c.source.rsplit("/", 1)[-1]: c for c in db.clips()}


def legacy_project(clips: dict):
    """A project as the window saves one: three blocks (edit log included), a calibration, a
    placement of the second block, ``own`` bone lengths."""
    from sketchanim.core.timeline import Block
    from sketchanim.storage.project import Project
    from sketchanim.storage.projectedits import RecordingHistory

    def block(name, a, b, start, **kw):
        c = clips[name]
        return Block(a, b, start, c.fps, clip_id=c.id, n_source_frames=c.n_frames, **kw)

    h = RecordingHistory()
    h.do("add", block("02_01.amc", 50, 250, 0.0))
    h.do("add", block("07_05.amc", 30, 230, 1.2, yaw_deg=20.0))
    h.do("add", block("16_15.bvh", 10, 130, 3.2, duration=1.5))
    h.do("trim_end", 0, 240)
    settings = {"bone_lengths": "own", "calibration": {"height_m": 1.74},
                "scene": {"meshes": [], "images": [],
                          "placements": [{"block": 1, "position": [0.8, 1.5], "facing_deg": 45.0}]}}
    return Project(settings=settings).with_timeline(h.current, h.edits)


def main(out: Path) -> None:
    from sketchanim.cli import main as cli
    from sketchanim.storage.project import save_project

    mocap = Path(os.environ.get("SKETCHANIM_TEST_DATA", "../shared/mocap"))
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "_work"
    tmp.mkdir(exist_ok=True)
    db = tmp / "lib.sqlite"
    db.unlink(missing_ok=True)
    clips = build_database(mocap, db)
    project = save_project(out / "one_character.sketchanim", legacy_project(clips))
    expected = {}
    for name, extra in EXPORTS:
        target = tmp / name
        assert cli(["export", str(project), "--db", str(db), "--out", str(target), *extra]) == 0
        expected[name] = {"args": list(extra), "sha256": hashlib.sha256(target.read_bytes()).hexdigest()}
    (out / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    for p in tmp.iterdir():
        p.unlink()
    tmp.rmdir()


if __name__ == "__main__":
    main(Path(sys.argv[1]))
