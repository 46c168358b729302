"""``sketchanim export`` on a database imported (by the project's importer) from three real
files: BVH and glTF out, byte-identical reruns, projects, and clean errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sketchanim.cli import main
from sketchanim.core.skeleton import CANONICAL_NAMES, world_positions
from sketchanim.storage.bvh import read_bvh
from sketchanim.storage.db import Database

FILES = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/07/07_05.amc", "cmu-bvh-variants/imusim/16_15.bvh")


@pytest.fixture(scope="module")
def library(mocap, tmp_path_factory):
    """``(db path, {file name: ClipInfo})`` of a database imported from FILES."""
    from sketchanim.storage.importer import import_paths

    path = tmp_path_factory.mktemp("exportdb") / "lib.sqlite"
    with Database.open(path) as db:
        report = import_paths(db, [mocap / f for f in FILES], jobs=1, progress=False)
        assert report.ok, [o.reason for o in report.failed]
        clips = {c.source.rsplit("/", 1)[-1]: c for c in db.clips()}
    assert set(clips) == {"02_01.amc", "07_05.amc", "16_15.bvh"}
    return path, clips


def _sequence(clips, **extra) -> dict:
    a, b, c = clips["02_01.amc"], clips["07_05.amc"], clips["16_15.bvh"]
    doc = {
        "format": "sketchanim.sequence/1",
        "blocks": [
            {"clip_id": a.id, "from_frame": 50, "to_frame": 250, "start": 0.0},
            {"source": b.source, "from_frame": 30, "to_frame": 230, "start": 1.2, "yaw_deg": 20.0},
            {"clip_id": c.id, "from_frame": 10, "to_frame": 130, "start": 3.2, "duration": 1.5},
        ],
        "retrieved_only": False,
    }
    doc.update(extra)
    return doc


def test_export_bvh_twice_gives_identical_bytes(library, tmp_path, capsys):
    db, clips = library
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(_sequence(clips)))
    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    assert main(["export", str(seq), "--db", str(db), "--out", str(a)]) == 0
    out = capsys.readouterr().out
    assert main(["export", str(seq), "--db", str(db), "--out", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    doc = read_bvh(a)
    assert doc.skeleton.names == CANONICAL_NAMES and doc.frame_time == pytest.approx(1 / 120)
    # 201 frames, 201 overlapping the first by 0.475 s (57 frames), a gap from 2.875 s to 3.2 s
    # (39 frames), 121 frames resampled to 1.5 s (180): 201 + 144 + 39 + 180.
    assert doc.n_frames == 564
    assert "564 frames at 120 fps from 3 blocks (" in out
    assert "blend" in out and "interpolated" in out and "resampled" in out
    p = world_positions(doc.motion)
    assert np.isfinite(p).all()
    # Feet near the floor, head above: Y up, metres.
    assert 1.2 < np.median(p[:, CANONICAL_NAMES.index("head"), 1]) < 1.8
    assert np.median(p[:, CANONICAL_NAMES.index("l_foot"), 1]) < 0.2
    # Centimetres: the same figure 100 times larger.
    cm = tmp_path / "cm.bvh"
    assert main(["export", str(seq), "--db", str(db), "--out", str(cm), "--units", "cm"]) == 0
    np.testing.assert_allclose(world_positions(read_bvh(cm).motion) / 100, p, atol=1e-5)


def test_export_glb_and_rotation_order(library, tmp_path):
    db, clips = library
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(_sequence(clips)))
    glb = tmp_path / "x.glb"
    assert main(["export", str(seq), "--db", str(db), "--out", str(glb)]) == 0
    assert glb.read_bytes()[:4] == b"glTF"
    xyz = tmp_path / "xyz.bvh"
    assert main(["export", str(seq), "--db", str(db), "--out", str(xyz), "--rotation-order", "XYZ"]) == 0
    assert "CHANNELS 3 Xrotation Yrotation Zrotation" in xyz.read_text()


def test_export_a_project_uses_its_database(library, tmp_path, capsys):
    from sketchanim.storage.project import DatabaseRef, Project, save_project

    db, clips = library
    proj = Project(blocks=tuple(_sequence(clips)["blocks"]), database=DatabaseRef.of(db))
    pp = save_project(tmp_path / "walks.sketchanim", proj)
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(_sequence(clips)))
    a, b = tmp_path / "p.bvh", tmp_path / "s.bvh"
    assert main(["export", str(pp), "--out", str(a)]) == 0  # no --db: the project's
    assert main(["export", str(seq), "--db", str(db), "--out", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    # A project saved against other database content still exports, with a warning.
    other = Project(blocks=proj.blocks, database=DatabaseRef(Path(db), "0" * 64, 7))
    op = save_project(tmp_path / "other.sketchanim", other)
    capsys.readouterr()
    assert main(["export", str(op), "--out", str(tmp_path / "o.bvh")]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "differs from when the project was saved (7 clips then, 3 now)" in err


def test_errors_are_clean(library, tmp_path, capsys):
    db, clips = library
    seq = tmp_path / "seq.json"

    def run(doc, *more) -> str:
        seq.write_text(json.dumps(doc))
        capsys.readouterr()
        rc = main(["export", str(seq), "--db", str(db), "--out", str(tmp_path / "o.bvh"), *more])
        err = capsys.readouterr().err
        assert rc == 1, err
        assert "Traceback" not in err
        return err

    err = run(_sequence(clips, retrieved_only=True))
    assert "retrieved_only" in err and "join block 0 -> block 1" in err and "starts at 1.200 s" in err
    bad = _sequence(clips)
    bad["blocks"][0]["clip_id"] = 12345
    assert "$.blocks[0].clip_id: no clip 12345" in run(bad)
    bad = _sequence(clips)
    bad["blocks"][2]["to_frame"] = 99999
    assert f"{seq}: $.blocks[2].to_frame: is 99999, past the last frame" in run(bad)
    capsys.readouterr()
    assert main(["export", str(seq), "--db", str(db), "--out", str(tmp_path / "x.fbx")]) == 1
    assert "unknown output format .fbx" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "missing.json"), "--db", str(db), "--out", str(tmp_path / "o.bvh")]) == 1
    assert "missing.json: no such file" in capsys.readouterr().err
    seq.write_text(json.dumps(_sequence(clips)))
    assert main(["export", str(seq), "--db", str(tmp_path / "none.sqlite"), "--out", str(tmp_path / "o.bvh")]) == 1
    assert "no database here" in capsys.readouterr().err
    assert not (tmp_path / "o.bvh").exists()


def _export(args, capsys) -> tuple[bytes, str]:
    """``sketchanim export ARGS`` (exit 0): the file written (the last argument) and stdout."""
    capsys.readouterr()
    assert main(["export", *args]) == 0
    return Path(args[-1]).read_bytes(), capsys.readouterr().out


def test_bone_lengths_come_from_the_flag_else_the_file_else_common(library, tmp_path, capsys):
    """A file stating no mode exports byte for byte as ``--bone-lengths common`` (what export did
    before files could state one: the same bytes as the code before that change, checked on
    this data); a sequence's ``bone_lengths`` or a project's ``settings.bone_lengths`` is used
    when no flag is given, and the flag wins over it."""
    from sketchanim.storage.project import DatabaseRef, Project, save_project

    db, clips = library
    plain, own_seq = tmp_path / "plain.json", tmp_path / "own.json"
    plain.write_text(json.dumps(_sequence(clips)))
    own_seq.write_text(json.dumps(_sequence(clips, bone_lengths="own")))
    out = str(tmp_path / "o.bvh")
    default, said = _export([str(plain), "--db", str(db), "--out", out], capsys)
    assert "bone lengths: common" in said
    common, _ = _export([str(plain), "--db", str(db), "--bone-lengths", "common", "--out", out], capsys)
    own, _ = _export([str(plain), "--db", str(db), "--bone-lengths", "own", "--out", out], capsys)
    assert default == common != own
    stated, said = _export([str(own_seq), "--db", str(db), "--out", out], capsys)
    assert stated == own and "bone lengths: own" in said
    assert _export([str(own_seq), "--db", str(db), "--bone-lengths", "common", "--out", out], capsys)[0] == common
    # a project: settings.bone_lengths, else common; the flag wins
    ref = DatabaseRef.of(db)
    blocks = tuple(_sequence(clips)["blocks"])
    pp = save_project(tmp_path / "p.sketchanim", Project(blocks=blocks, database=ref))
    po = save_project(tmp_path / "po.sketchanim",
                      Project(blocks=blocks, database=ref, settings={"bone_lengths": "own"}))
    assert _export([str(pp), "--out", out], capsys)[0] == common
    assert _export([str(po), "--out", out], capsys)[0] == own
    assert _export([str(po), "--bone-lengths", "common", "--out", out], capsys)[0] == common
    # glTF follows the same mode
    glb = str(tmp_path / "o.glb")
    assert (_export([str(own_seq), "--db", str(db), "--out", glb], capsys)[0]
            == _export([str(plain), "--db", str(db), "--bone-lengths", "own", "--out", glb], capsys)[0])


@pytest.mark.parametrize("value, shown", [("mine", "'mine'"), (True, "True"), (3, "3"), (["own"], "['own']"),
                                          ("OWN", "'OWN'"), ("", "''")])
def test_a_bad_bone_lengths_in_a_file_is_one_line(library, tmp_path, capsys, value, shown):
    """A sequence's ``$.bone_lengths`` or a project's ``$.settings.bone_lengths`` that is not a
    mode: exit 1, one line naming the file and the JSON path, nothing written."""
    from sketchanim.storage.project import DatabaseRef, Project, save_project

    db, clips = library
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(_sequence(clips, bone_lengths=value)))
    proj = tmp_path / "p.sketchanim"
    save_project(proj, Project(blocks=tuple(_sequence(clips)["blocks"]), database=DatabaseRef.of(db)))
    doc = json.loads(proj.read_text())
    doc["settings"]["bone_lengths"] = value
    proj.write_text(json.dumps(doc))
    out = tmp_path / "o.bvh"
    for path, at in ((seq, "$.bone_lengths"), (proj, "$.settings.bone_lengths")):
        capsys.readouterr()
        assert main(["export", str(path), "--db", str(db), "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert err.strip() == (f"sketchanim export: {path}: {at}: must be one of 'own', 'common', got {shown}"), err
        assert "Traceback" not in err and not out.exists()


def test_a_bad_bone_lengths_through_the_real_command(library, tmp_path):
    import subprocess
    import sys

    db, clips = library
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(_sequence(clips, bone_lengths={"mode": "own"})))
    r = subprocess.run([sys.executable, "-m", "sketchanim", "export", str(seq), "--db", str(db), "--out",
                        str(tmp_path / "o.bvh")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        f"sketchanim export: {seq}: $.bone_lengths: must be one of 'own', 'common', got {{'mode': 'own'}}"]
