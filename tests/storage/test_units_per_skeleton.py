"""Units per skeleton, not per file: files with one hierarchy and rest offsets get one unit, in
one import (their median stature) and across imports (the decision stored in the database)."""

from __future__ import annotations

import json
import math
import re
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.storage import importer, loader
from sketchanim.storage.db import Database
from sketchanim.storage.db_errors import DatabaseContentError
from sketchanim.storage.mapping_figure import UNIT_SCALES, skeleton_signature

# (name, parent, rest offset) of a figure about 1 unit tall before scaling.
JOINTS = [
    ("Hips", None, (0, 0, 0)),
    ("Spine", "Hips", (0, 0.06, 0)),
    ("Chest", "Spine", (0, 0.12, 0)),
    ("Neck", "Chest", (0, 0.12, 0)),
    ("Head", "Neck", (0, 0.06, 0)),
    ("LeftShoulder", "Chest", (0.03, 0.10, 0)),
    ("LeftArm", "LeftShoulder", (0.09, 0, 0)),
    ("LeftForeArm", "LeftArm", (0.17, 0, 0)),
    ("LeftHand", "LeftForeArm", (0.15, 0, 0)),
    ("RightShoulder", "Chest", (-0.03, 0.10, 0)),
    ("RightArm", "RightShoulder", (-0.09, 0, 0)),
    ("RightForeArm", "RightArm", (-0.17, 0, 0)),
    ("RightHand", "RightForeArm", (-0.15, 0, 0)),
    ("LeftUpLeg", "Hips", (0.06, -0.03, 0)),
    ("LeftLeg", "LeftUpLeg", (0, -0.24, 0)),
    ("LeftFoot", "LeftLeg", (0, -0.24, 0)),
    ("RightUpLeg", "Hips", (-0.06, -0.03, 0)),
    ("RightLeg", "RightUpLeg", (0, -0.24, 0)),
    ("RightFoot", "RightLeg", (0, -0.24, 0)),
]
SCALE = 42.0  # file units per figure unit: about 44-51 units tall, where inch and CMU units meet
# Spine's Y translation channel (file units) beyond its OFFSET: the taller the trunk, the
# taller the take; the hierarchy and OFFSETs are the same in every take.
STRETCH = (2.0, 4.0, 6.0, 8.0)


def bvh_text(stretch: float, *, sway: float = 5.0, frames: int = 12, rename: dict | None = None,
             offset_noise: float = 0.0, root_offset=(0.0, 0.0, 0.0)) -> str:
    """A BVH of :data:`JOINTS` scaled by :data:`SCALE` whose Spine joint has position channels."""
    rename = rename or {}
    kids: dict = {}
    for n, p, _ in JOINTS:
        kids.setdefault(p, []).append(n)
    rest = {n: o for n, _, o in JOINTS}
    lines, chans = ["HIERARCHY"], []

    def emit(n: str, depth: int) -> None:
        ind = "  " * depth
        o = root_offset if depth == 0 else [v * SCALE + offset_noise for v in rest[n]]
        lines.append(f"{ind}{'ROOT' if depth == 0 else 'JOINT'} {rename.get(n, n)}")
        lines.append(ind + "{")
        lines.append(f"{ind}  OFFSET {o[0]:.4f} {o[1]:.4f} {o[2]:.4f}")
        if n in ("Hips", "Spine"):
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{ind}  CHANNELS 3 Zrotation Xrotation Yrotation")
        chans.append(n)
        for k in kids.get(n, []):
            emit(k, depth + 1)
        if n not in kids:
            lines.extend([f"{ind}  End Site", ind + "{", f"{ind}    OFFSET 0 {0.05 * SCALE:.4f} 0", ind + "}"])
        lines.append(ind + "}")

    emit("Hips", 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.033333"]
    for f in range(frames):
        row: list[float] = []
        for n in chans:
            if n == "Hips":
                row += [0.1 * f * SCALE, 0.51 * SCALE, 0.0]
            elif n == "Spine":
                row += [0.0, 0.06 * SCALE + stretch, 0.0]
            row += [sway * math.sin(f / 3.0) if n in ("LeftArm", "RightArm") else 0.0, 0.0, 0.0]
        lines.append(" ".join(f"{v:.4f}" for v in row))
    return "\n".join(lines) + "\n"


def write_takes(folder: Path, stretches=STRETCH) -> list[Path]:
    """Takes of one skeleton at different heights and poses, ``take<i>.bvh`` in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, s in enumerate(stretches):
        p = folder / f"take{i}.bvh"
        p.write_text(bvh_text(s, sway=5.0 + 3.0 * s))
        paths.append(p)
    return paths


def _units_by_file(db: Database) -> dict[str, str]:
    return {Path(r["path"]).name: r["units"] for r in db.sources()}


def test_four_takes_of_one_skeleton_split_alone_and_share_one_unit_in_an_import(tmp_path):
    paths = write_takes(tmp_path / "folder")
    alone = [loader.load_clip(p) for p in paths]
    # the bug as reported: read one at a time, one take is CMU units, the others inches
    assert [c.units for c in alone] == ["cmu", "inch", "inch", "inch"]
    head = CANONICAL_INDEX["head"]
    assert float(alone[0].positions[0, head, 1]) > 1.9 > float(alone[1].positions[0, head, 1])
    evidence = [loader.unit_evidence(p) for p in paths]
    assert len({e.signature for e in evidence}) == 1
    heights = sorted(e.height for e in evidence)
    assert heights[0] < heights[-1] - 6  # different statures, one skeleton

    with Database.open(tmp_path / "lib.sqlite") as db:
        report = importer.import_paths(db, [tmp_path / "folder"], jobs=1)
        assert report.ok and len(report.imported) == 4
        assert _units_by_file(db) == {f"take{i}.bvh": "inch" for i in range(4)}
        (sig, rec), = db.skeleton_units().items()
        assert sig == evidence[0].signature
        assert rec["units"] == "inch" and rec["rule"] == "import" and rec["n_files"] == 4
        assert rec["stature"] == pytest.approx(float(np.median(heights)))
        # the take read as CMU units alone now stands as tall as the others
        tops = [float(db.clip_positions(c.id)[0, head, 1]) for c in db.clips()]
        assert max(tops) - min(tops) < 0.25 and max(tops) < 1.4


def test_one_decision_with_worker_processes_too(tmp_path):
    write_takes(tmp_path / "folder")
    with Database.open(tmp_path / "lib.sqlite") as db:
        report = importer.import_paths(db, [tmp_path / "folder"], jobs=2)
        assert report.ok, [o.reason for o in report.failed]
        assert set(_units_by_file(db).values()) == {"inch"}


def test_a_fifth_take_in_a_later_import_reuses_the_stored_decision(tmp_path):
    write_takes(tmp_path / "folder")
    fifth = tmp_path / "later" / "take4.bvh"
    fifth.parent.mkdir()
    fifth.write_text(bvh_text(0.0, sway=2.0))
    assert loader.load_clip(fifth).units == "cmu"  # alone it would be CMU units
    with Database.open(tmp_path / "lib.sqlite") as db:
        importer.import_paths(db, [tmp_path / "folder"], jobs=1)
        stored = db.skeleton_units()
        report = importer.import_paths(db, [fifth], jobs=1)
        assert report.ok
        assert _units_by_file(db)["take4.bvh"] == "inch"
        (rec,) = db.skeleton_units().values()
        assert rec["n_files"] == 5 and rec["rule"] == "import" and rec["units"] == "inch"
    # what the import's loader states for the file, and what a re-read with the record states
    (sig, decision, _), = importer.decide_units(Database.open(tmp_path / "lib.sqlite"), [str(fifth)]).values()
    assert decision.rule == "stored" and decision.group_files == 5
    conv = loader.conversion(loader.load_clip(fifth, skeleton_units=stored))
    assert conv["units"] == "inch" and conv["units_inferred"] is True
    assert re.match(r"same skeleton as 4 files imported before: inch \(this file's figure is 4\d\.\d\d file units, "
                    r"1\.\d\d m; decided on a 4\d\.\d+ file-unit stature, 1\.\d\d m\)$", conv["units_from"]), conv["units_from"]


def test_conversion_states_the_import_rule(tmp_path):
    paths = write_takes(tmp_path / "folder")
    with Database.open(tmp_path / "lib.sqlite") as db:
        decided = importer.decide_units(db, [str(p) for p in paths])
    _, decision, _ = decided[str(paths[0])]
    assert decision.rule == "import" and decision.units == "inch" and decision.group_files == 4
    conv = loader.conversion(importer.DecidedLoad({str(paths[0]): decision})(str(paths[0])))
    assert conv["units_from"].startswith("same skeleton as the 4 files of this import: inch, the unit of their median stature")
    # a take whose own evidence gives the same unit keeps its own reason
    own = loader.conversion(importer.DecidedLoad({str(paths[1]): decision})(str(paths[1])))
    assert own["units_from"].startswith("the figure's height (a BVH declares no units)")


def test_units_override_wins_is_recorded_and_later_imports_follow_it(tmp_path):
    paths = write_takes(tmp_path / "folder", stretches=(0.0, 1.0, 2.0))
    assert {loader.load_clip(p).units for p in paths} == {"cmu"}  # short takes: CMU units alone
    with Database.open(tmp_path / "lib.sqlite") as db:
        report = importer.import_paths(db, [tmp_path / "folder"], jobs=1, units="inch")
        assert report.ok, [o.reason for o in report.failed]
        assert set(_units_by_file(db).values()) == {"inch"}
        (rec,) = db.skeleton_units().values()
        assert rec["rule"] == "override" and rec["units"] == "inch" and rec["n_files"] == 3
        assert rec["scale_to_m"] == UNIT_SCALES["inch"]
        extra = tmp_path / "extra.bvh"
        extra.write_text(bvh_text(1.5, sway=11.0))
        assert importer.import_paths(db, [extra], jobs=1).ok
        assert _units_by_file(db)["extra.bvh"] == "inch"
        assert db.skeleton_units()[rec_sig(paths[0])]["n_files"] == 4
    conv = loader.conversion(loader.load_clip(paths[1], units="inch"))
    assert conv["units_from"].startswith("given by the user (--units inch): this file's figure is ")
    assert conv["units_inferred"] is False


def test_an_override_that_makes_no_human_is_refused_in_one_line(tmp_path):
    paths = write_takes(tmp_path / "folder")
    with Database.open(tmp_path / "lib.sqlite") as db:
        report = importer.import_paths(db, [paths[3]], jobs=1, units="m")
        (o,) = report.failed
        assert str(paths[3]) in o.reason and "stature" in o.reason and "\n" not in o.reason
        assert db.skeleton_units() == {}


def rec_sig(path) -> str:
    return loader.unit_evidence(path).signature


def test_signature_names_hierarchy_and_offsets_not_noise_or_placement(tmp_path):
    def sig(text):
        p = tmp_path / "s.bvh"
        p.write_text(text)
        return loader.unit_evidence(p).signature

    base = sig(bvh_text(2.0))
    assert re.fullmatch(r"[0-9a-f]{64}", base)
    assert sig(bvh_text(8.0, sway=30.0)) == base  # another take
    assert sig(bvh_text(2.0, offset_noise=0.001)) == base  # float noise in the OFFSETs
    assert sig(bvh_text(2.0, root_offset=(5.0, 40.0, -3.0))) == base  # where the figure stands
    assert sig(bvh_text(2.0, offset_noise=0.5)) != base
    assert sig(bvh_text(2.0, rename={"Chest": "Spine1"})) != base
    sk = loader.read_source(tmp_path / "s.bvh").skeleton
    assert skeleton_signature(sk, 0.45) != skeleton_signature(sk)


@pytest.mark.parametrize("value, field", [
    ('{"units": "furlong", "scale_to_m": 1.0, "stature": 40, "n_files": 1, "rule": "file"}', "'units'"),
    ('{"units": "inch", "scale_to_m": 0.5, "stature": 40, "n_files": 1, "rule": "file"}', "'scale_to_m'"),
    ('{"units": "inch", "scale_to_m": 0.0254, "stature": -1, "n_files": 1, "rule": "file"}', "'stature'"),
    ('{"units": "inch", "scale_to_m": 0.0254, "stature": 40, "n_files": true, "rule": "file"}', "'n_files'"),
    ('{"units": "inch", "scale_to_m": 0.0254, "stature": 40, "n_files": 1, "rule": "guess"}', "'rule'"),
    ('[1, 2]', "not a skeleton unit record"),
])
def test_a_hostile_stored_decision_stops_the_import_in_one_line(tmp_path, value, field):
    paths = write_takes(tmp_path / "folder")
    sig = loader.unit_evidence(paths[0]).signature
    path = tmp_path / "lib.sqlite"
    Database.open(path).close()
    con = sqlite3.connect(path)
    con.execute("INSERT INTO settings (key, value) VALUES (?, ?)", [f"skeleton_units:{sig}", value])
    con.commit()
    con.close()
    with Database.open(path) as db:
        with pytest.raises(DatabaseContentError) as err:
            importer.import_paths(db, [tmp_path / "folder"], jobs=1)
        msg = str(err.value)
        assert "\n" not in msg and "lib.sqlite: table settings, key 'skeleton_units:" in msg and field in msg
        assert db.count("sources") == 0


def test_a_hostile_key_is_named(tmp_path):
    path = tmp_path / "lib.sqlite"
    Database.open(path).close()
    con = sqlite3.connect(path)
    rec = json.dumps({"units": "inch", "scale_to_m": 0.0254, "stature": 40, "n_files": 1, "rule": "file"})
    con.execute("INSERT INTO settings (key, value) VALUES ('skeleton_units:../../etc', ?)", [rec])
    con.commit()
    con.close()
    with Database.open(path) as db, pytest.raises(DatabaseContentError, match=r"key 'skeleton_units:\.\./\.\./etc'.*64 hex"):
        db.skeleton_units()
