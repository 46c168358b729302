"""``sketchanim inspect --mapping`` and ``sketchanim import --mapping``: a file no name or shape
settles shows its joints and a mapping to start from; filled in, that mapping imports it, and
applies only to files that have its joints."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from sketchanim.cli import main

HERE = Path(__file__).resolve().parent
FIXTURES = HERE / "data" / "synthetic" / "conventions"
FILL = {"l_hand": "forearm_hand_l", "r_hand": "forearm_hand_r", "l_foot": "shin_foot_l", "r_foot": "shin_foot_r",
        "head": "chest_head"}


def _generator():
    spec = importlib.util.spec_from_file_location("make_convention_fixtures", HERE / "make_convention_fixtures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def sword(tmp_path) -> Path:
    """The compound-names rig holding a 1 m sword in its right hand: not mappable as it is."""
    gen = _generator()
    joints, roles = gen.conventions()["compound_segments"]
    x, y, z = next(at for n, _, at in joints if n == "forearm_hand_r")
    joints = list(joints) + [("sword_1", "forearm_hand_r", (x - 5, y, z + 10)), ("sword_2", "sword_1", (x - 5, y, z + 60)),
                             ("sword_3", "sword_2", (x - 5, y, z + 110))]
    path = tmp_path / "sword.bvh"
    gen.write_bvh(path, joints, gen.motion(joints, roles))
    return path


def _template(err: str) -> dict:
    """The mapping file printed after a failure (its JSON lines, indented)."""
    lines = err.splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == "{")
    end = next(i for i in range(start, len(lines)) if lines[i].strip() == "}")
    return json.loads("\n".join(lines[start:end + 1]))


def test_inspect_unmappable_shows_joints_and_mapping(sword, capsys):
    assert main(["inspect", str(sword)]) == 1
    err = capsys.readouterr().err
    first = err.splitlines()[0]
    assert first.startswith(f"sketchanim inspect: {sword}: cannot map onto the canonical skeleton: no joint found for")
    assert "joints of the file (25):" in err and "      spine_chest" in err and "sword_3" in err
    assert "--mapping M.json" in err and "Traceback" not in err
    tmpl = _template(err)
    assert tmpl["l_hand"] == "?" and len(tmpl) == 18


def test_inspect_with_the_filled_template_maps(sword, tmp_path, capsys):
    main(["inspect", str(sword)])
    tmpl = _template(capsys.readouterr().err)
    mfile = tmp_path / "M.json"
    mfile.write_text(json.dumps({k: FILL.get(k, v) for k, v in tmpl.items() if FILL.get(k, v) != "?"}))
    assert main(["inspect", str(sword), "--json", "--mapping", str(mfile)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["mapping"]["r_elbow"] == "upperarm_forearm_r" and doc["mapping"]["head"] == "chest_head"
    head = doc["positions"]["0"]["head"]
    assert head == pytest.approx([0.0, 1.58, 0.02], abs=1e-4)


def test_inspect_template_left_with_question_marks_is_refused(sword, tmp_path, capsys):
    main(["inspect", str(sword)])
    mfile = tmp_path / "M.json"
    mfile.write_text(json.dumps(_template(capsys.readouterr().err)))
    assert main(["inspect", str(sword), "--mapping", str(mfile)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and 'as "?"' in err and str(mfile) in err


def test_import_mapping_applies_to_files_with_its_joints(sword, tmp_path, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "sword.bvh").write_bytes(sword.read_bytes())
    (folder / "mixamo.bvh").write_bytes((FIXTURES / "mixamo.bvh").read_bytes())
    db = tmp_path / "lib.sqlite"
    # Without the mapping: the sword rig fails, listed with its joints and a mapping to start from.
    assert main(["import", str(folder), "--db", str(db), "--jobs", "1", "--no-progress"]) == 1
    out = capsys.readouterr().out
    assert "1 imported" in out and "1 failed" in out
    assert "to map" in out and "sword_1" in out and "--mapping M.json" in out
    mfile = tmp_path / "M.json"
    mfile.write_text(json.dumps({"mapping": FILL}))
    # With it: the sword rig imports; the Mixamo file, which lacks those joints, maps as before.
    assert main(["import", str(folder), "--db", str(db), "--jobs", "1", "--no-progress", "--mapping", str(mfile)]) == 0
    out = capsys.readouterr().out
    assert "1 imported, 1 skipped as already present, 0 failed" in out


def test_import_bad_mapping_file_is_one_line(tmp_path):
    mfile = tmp_path / "M.json"
    mfile.write_text('{"elbow_of_doom": "x"}')
    r = subprocess.run([sys.executable, "-m", "sketchanim", "import", str(FIXTURES / "mixamo.bvh"), "--db",
                        str(tmp_path / "db.sqlite"), "--mapping", str(mfile), "--no-progress"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and "unknown canonical joint(s) elbow_of_doom" in r.stderr
    assert not (tmp_path / "db.sqlite").exists()


def test_a_report_reads_a_mapped_source_again_with_its_mapping(sword, tmp_path, capsys):
    """The deviation check re-reads a block's source as verify does, with the joints the import
    mapped: a rig that only imports with ``--mapping`` is compared, not called unreadable."""
    from sketchanim.storage.db import Database

    db = tmp_path / "lib.sqlite"
    mfile = tmp_path / "M.json"
    mfile.write_text(json.dumps({"mapping": FILL}))
    assert main(["import", str(sword), "--db", str(db), "--jobs", "1", "--no-progress", "--mapping", str(mfile)]) == 0
    with Database.open(db, read_only=True) as d:
        (clip,) = d.clips()
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({"format": "sketchanim.sequence/1", "blocks": [
        {"clip_id": clip.id, "from_frame": 0, "to_frame": clip.n_frames - 1, "start": 0.0}]}))
    out = tmp_path / "report.json"
    capsys.readouterr()
    main(["report", str(seq), "--db", str(db), "--out", str(out)])
    capsys.readouterr()
    (block,) = json.loads(out.read_text())["blocks"]
    dev = block["deviation_mm"]
    assert "reason" not in dev and dev["frames"] == clip.n_frames and dev["max"] < 0.01, dev
