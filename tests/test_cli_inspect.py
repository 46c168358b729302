"""``sketchanim inspect``: the text report, the sketchanim.inspect/1 document, clean refusals."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sketchanim.cli import main
from sketchanim.core.skeleton import CANONICAL_NAMES

DAZ = "cmu-bvh-variants/cgspeed-daz/standard.bvh"


def test_json_document(mocap, capsys):
    path = str(mocap / DAZ)
    assert main(["inspect", path, "--json", "--frames", "0:2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "sketchanim.inspect/1"
    assert doc["source"] == path and doc["kind"] == "bvh"
    assert doc["fps"] == pytest.approx(30.003, rel=1e-4) and doc["frames"] == 3
    assert (doc["units"], doc["scale_to_m"], doc["up_axis"]) == ("cm", 0.01, "y")
    assert list(doc["mapping"]) == list(CANONICAL_NAMES) and doc["mapping"]["pelvis"] == "hip"
    assert doc["warnings"] == []
    assert list(doc["positions"]) == ["0", "1"]
    head, foot = doc["positions"]["0"]["head"], doc["positions"]["0"]["l_foot"]
    assert 1.3 < head[1] - foot[1] < 1.7  # metres, Y up


def test_default_is_frame_zero_and_text_lists_everything(mocap, capsys):
    assert main(["inspect", str(mocap / "bvh-other/assimp/Boxing_Toes.bvh")]) == 0
    out = capsys.readouterr().out
    for word in ("format:    bvh", "fps:       100", "frames:    3070", "units:     cm", "up axis:   y",
                 "l_elbow      LeftElbow", "declares 3069 frames but holds 3070 rows", "frame 0"):
        assert word in out
    assert "frame 1\n" not in out


def test_amc_with_its_asf(mocap, capsys):
    assert main(["inspect", str(mocap / "cmu-asfamc/16/16_15.amc"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert (doc["kind"], doc["units"], doc["fps"], doc["frames"]) == ("amc", "cmu", 120.0, 471)
    assert doc["mapping"]["l_elbow"] == "lradius" and doc["mapping"]["l_knee"] == "ltibia"


def test_elephant_is_refused_with_exit_1(mocap):
    path = mocap / "bvh-other/truebones-via-ganimator/Elephant-idle1.bvh"
    r = subprocess.run([sys.executable, "-m", "sketchanim", "inspect", str(path), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stdout == ""
    assert "Elephant-idle1.bvh" in r.stderr and "standing human" in r.stderr
    assert "Traceback" not in r.stderr


def test_partial_skeleton_lists_missing_joints(mocap, capsys):
    assert main(["inspect", str(mocap / "bvh-other/minimal/arm.bvh")]) == 1
    err = capsys.readouterr().err
    assert "arm.bvh" in err and "l_hand" in err and "pelvis" in err


def test_mapping_option_and_bad_frames(mocap, tmp_path, capsys):
    m = tmp_path / "map.json"
    m.write_text(json.dumps({"head": "neck"}))
    assert main(["inspect", str(mocap / DAZ), "--json", "--mapping", str(m)]) == 0
    assert json.loads(capsys.readouterr().out)["mapping"]["head"] == "neck"
    m.write_text(json.dumps({"skull": "head"}))
    assert main(["inspect", str(mocap / DAZ), "--mapping", str(m)]) == 1
    assert "skull" in capsys.readouterr().err
    assert main(["inspect", str(mocap / DAZ), "--frames", "7:9"]) == 1
    assert "--frames" in capsys.readouterr().err


def test_unreadable_and_unknown_files(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "missing.bvh")]) == 1
    assert "missing.bvh" in capsys.readouterr().err
    other = tmp_path / "clip.fbx"
    other.write_text("x")
    assert main(["inspect", str(other)]) == 1
    assert "clip.fbx" in capsys.readouterr().err
