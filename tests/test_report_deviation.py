"""``blocks[].deviation_mm`` and ``sketchanim export --bone-lengths``, on three real blocks from two
actors (tests/_three_blocks.py: a cm BVH of subject 16, a CMU-unit BVH and an ASF/AMC of subject
131; an overlap between blocks 0 and 1, a gap between 1 and 2).

The figures asserted were measured on that data: with own bone lengths a retrieved frame is its
source frame to float32 storage rounding (about 1e-4 mm); with common bone lengths (every block
on subject 16's bones) subject 131's blocks are 30 to 74 mm off at the median.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from _testdata import mocap_root
from _three_blocks import build_three_blocks
from sketchanim.cli import main


@pytest.fixture(scope="module")
def three(mocap, tmp_path_factory):
    return build_three_blocks(tmp_path_factory.mktemp("three"))


@pytest.fixture(scope="module")
def report_doc(three, tmp_path_factory):
    db, seq = three
    out = tmp_path_factory.mktemp("rep") / "prov.json"
    assert main(["report", str(seq), "--db", str(db), "--out", str(out)]) == 0
    return json.loads(out.read_text())


def test_report_states_both_deviations(report_doc):
    devs = [b["deviation_mm"] for b in report_doc["blocks"]]
    assert len(devs) == 3
    for d in devs:
        # the report's forensic default: every block keeps its own bone lengths, so every
        # retrieved frame is its source frame, under 1 mm (in fact ~1e-4 mm)
        assert d["bone_lengths"] == "own" and d["alignment"] == "recorded"
        assert set(d) >= {"median", "max", "common", "frames", "worst_joint"}
        assert d["max"] < 1e-3 and d["median"] < 1e-3
    assert [d["frames"] for d in devs] == [216, 216, 240]  # 24 frames of 0 and 1 are blended
    common = [d["common"] for d in devs]
    # common bone lengths (export's default): subject 16's own block is off by the stored rotations' fit only ...
    assert common[0]["median"] == pytest.approx(3.06, abs=0.3) and common[0]["max"] == pytest.approx(10.0, abs=1.0)
    # ... subject 131 on subject 16's bones by several centimetres
    assert common[1]["median"] == pytest.approx(73.4, abs=2.0) and common[1]["max"] == pytest.approx(154.0, abs=4.0)
    assert common[2]["median"] == pytest.approx(30.0, abs=2.0)


def test_report_with_common_bone_lengths_measures_the_retargeting(three, tmp_path):
    db, seq = three
    out = tmp_path / "common.json"
    assert main(["report", str(seq), "--db", str(db), "--bone-lengths", "common", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    devs = [b["deviation_mm"] for b in doc["blocks"]]
    assert all(d["bone_lengths"] == "common" and d["own"]["max"] < 1e-3 for d in devs)
    assert devs[1]["median"] == pytest.approx(73.4, abs=2.0) and devs[1]["max"] == pytest.approx(154.0, abs=4.0)
    assert devs[1]["root_scale"] == pytest.approx(1.0466, abs=1e-3)
    assert "--bone-lengths" not in doc["export"]["command"]


def test_html_blocks_table_shows_the_figures(three, tmp_path):
    db, seq = three
    out = tmp_path / "x.html"
    assert main(["report", str(seq), "--db", str(db), "--out", str(out)]) == 0
    page = out.read_text()
    assert "deviation of retrieved frames from the source file, mm (median / max)" in page
    assert "common bone lengths: 73.4 / 154.0" in page
    assert page.count("own bone lengths (this composition): &lt; 0.001 / &lt; 0.001") == 3


def test_block_without_retrieved_frames_is_null_with_a_reason(three, tmp_path):
    db, seq = three
    doc = json.loads(seq.read_text())
    doc["blocks"][2]["duration"] = 3.0  # resampled: no frame is a source frame
    s2 = tmp_path / "resampled.json"
    s2.write_text(json.dumps(doc))
    out = tmp_path / "p.json"
    assert main(["report", str(s2), "--db", str(db), "--out", str(out)]) == 0
    d = json.loads(out.read_text())["blocks"][2]["deviation_mm"]
    assert d["median"] is None and d["max"] is None
    assert d["reason"] == "no retrieved frame: it is resampled (played at another speed or frame rate)"
    # a block lying inside block 1 is blended in and out over its whole length
    doc["blocks"][2].pop("duration")
    doc["blocks"][2].update({"from_frame": 100, "to_frame": 159, "start": 2.5})
    s2.write_text(json.dumps(doc))
    assert main(["report", str(s2), "--db", str(db), "--out", str(out)]) == 0
    d = json.loads(out.read_text())["blocks"][2]["deviation_mm"]
    assert d["median"] is None and d["reason"] == "no retrieved frame: every frame of it is blended or interpolated"


def test_source_that_cannot_be_read_again_is_stated(mocap, tmp_path, capsys):
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    src = tmp_path / "walk16.bvh"
    shutil.copy(mocap / "cmu-bvh-variants/imusim/16_15.bvh", src)
    db = tmp_path / "one.sqlite"
    with Database.open(db) as d:
        assert import_paths(d, [src], jobs=1, progress=False).ok
        cid = d.clips()[0].id
    seq = tmp_path / "one.json"
    seq.write_text(json.dumps({"format": "sketchanim.sequence/1",
                               "blocks": [{"clip_id": cid, "from_frame": 0, "to_frame": 99, "start": 0.0}]}))
    src.unlink()
    out = tmp_path / "p.json"
    assert main(["report", str(seq), "--db", str(db), "--out", str(out)]) == 3  # verification failed
    d = json.loads(out.read_text())["blocks"][0]["deviation_mm"]
    assert d["median"] is None and d["max"] is None
    assert d["reason"].startswith(f"its source {src} cannot be read again (FileNotFoundError")
    assert "Traceback" not in capsys.readouterr().err


def test_export_bone_lengths_own_and_common(three, tmp_path, capsys):
    from sketchanim.core.skeleton import world_positions
    from sketchanim.storage.bvh import read_bvh
    from sketchanim.storage.loader import load_clip
    from sketchanim.storage.db import Database
    from sketchanim.storage.sequence import compose_sequence, load_timeline

    db, seq = three
    default, common, own = tmp_path / "d.bvh", tmp_path / "c.bvh", tmp_path / "o.bvh"
    assert main(["export", str(seq), "--db", str(db), "--out", str(default)]) == 0
    out = capsys.readouterr().out
    assert (f"{default}: bone lengths: common (every block posed on block 0's bones; re-proportioned: "
            "block 1 x1.150 in stature (root translation x1.047), block 2 x1.053 in stature (root translation x1.050))") in out
    assert main(["export", str(seq), "--db", str(db), "--out", str(common), "--bone-lengths", "common"]) == 0
    assert default.read_bytes() == common.read_bytes()
    assert main(["export", str(seq), "--db", str(db), "--out", str(own), "--bone-lengths", "own"]) == 0
    assert (f"{own}: bone lengths: own (every block keeps its own clip's bones, as per-frame joint translations; "
            "no block re-proportioned)") in capsys.readouterr().out
    text = own.read_text()
    assert text.count("CHANNELS 6 Xposition Yposition Zposition") == 18  # every joint carries its bone
    assert default.read_text().count("CHANNELS 6 ") == 1  # common: the root alone
    # the own BVH read back: block 1's retrieved frames are its source file's frames moved and turned
    back = world_positions(read_bvh(own).motion)
    with Database.open(db, create=False, read_only=True) as d:
        c = compose_sequence(load_timeline(seq, d), d, bone_lengths="own")
    src = load_clip(mocap_root() / "cmu-bvh-variants/cgspeed-3dsmax/131_01.bvh").positions
    blk, f0 = c.timeline.blocks[1], c.layout.first[1]
    comp = np.arange(f0 + 24, f0 + blk.n_frames)  # after the 24 blended frames
    frames = blk.from_frame + 24 + np.arange(len(comp))
    placed = c.alignments[1].apply(src[frames], src[frames, 0])
    assert np.abs(back[comp] - placed).max() < 1e-5  # metres: the BVH's 6 decimals
    # a glTF holds the same as a translation track on every joint
    from sketchanim.storage.gltf import accessor_array, read_glb

    glb = tmp_path / "o.glb"
    assert main(["export", str(seq), "--db", str(db), "--out", str(glb), "--bone-lengths", "own"]) == 0
    gdoc, bin_chunk = read_glb(glb)
    tracks = {(c["target"]["node"], c["target"]["path"]): c["sampler"] for c in gdoc["animations"][0]["channels"]}
    assert all((j, "translation") in tracks for j in range(18))
    t = accessor_array(gdoc, bin_chunk, gdoc["animations"][0]["samplers"][tracks[(5, "translation")]]["output"])
    assert np.abs(t - c.motion.translations[:, 5]).max() < 1e-6  # float32


def test_export_bad_bone_lengths_is_a_usage_error(three, tmp_path, capsys):
    db, seq = three
    with pytest.raises(SystemExit) as e:
        main(["export", str(seq), "--db", str(db), "--out", str(tmp_path / "x.bvh"), "--bone-lengths", "mine"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--bone-lengths: invalid choice: 'mine' (choose from 'common', 'own')" in err
    assert "Traceback" not in err and not (tmp_path / "x.bvh").exists()


def test_blocks_carry_formats_fields(report_doc):
    # FORMATS.md: blocks[] {"block": 0, "source": "s1", "deviation_mm": {"median", "max"}}
    for k, b in enumerate(report_doc["blocks"]):
        assert b["block"] == k and b["source"] in report_doc["sources"]
        assert report_doc["sources"][b["source"]]["path"] == b["path"]
        assert b["deviation_mm"]["median"] <= b["deviation_mm"]["max"]
