"""The report states how every source was converted (FORMATS.md ``sources.*.conversion``):
units and scale, up axis, frame rate, the joint mapping with its interpolated joints, and the
retargeting, for an ASF/AMC source (CMU length units), a centimetre BVH and an inch BVH read
again from the shared motion capture when the report is made."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

# (file under the shared mocap, the conversion the report must state)
AMC = "cmu-asfamc/02/02_01.amc"  # CMU ASF/AMC: :units length 0.45
CM_BVH = "cmu-iclone/002_03.bvh"  # CMU take on the Character Creator skeleton, centimetres, 60 fps
INCH_BVH = "bvh-other/pymo/AV_8Walk_Meredith_HVHA_Rep1.bvh"  # inches, 120 fps


def _library(mocap: Path, folder: Path, files) -> tuple[Path, Path]:
    """Import ``files`` into ``folder/conv.sqlite`` and write a three-block sequence (an
    overlap, then a gap) ``folder/conv.json``."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    db_path = folder / "conv.sqlite"
    with Database.open(db_path) as db:
        report = import_paths(db, [Path(f) for f in files], jobs=1, progress=False)
        assert report.ok, [o.reason for o in report.failed]
        ids = {Path(c.source).name: c.id for c in db.clips()}
    names = [Path(f).name for f in files]
    doc = {"format": "sketchanim.sequence/1", "retrieved_only": False, "blocks": [
        {"clip_id": ids[names[0]], "from_frame": 50, "to_frame": 250, "start": 0.0},
        {"clip_id": ids[names[1]], "from_frame": 5, "to_frame": 80, "start": 1.5},
        {"clip_id": ids[names[2]], "from_frame": 100, "to_frame": 340, "start": 3.3}]}
    seq = folder / "conv.json"
    seq.write_text(json.dumps(doc))
    return db_path, seq


@pytest.fixture(scope="module")
def made(mocap, tmp_path_factory):
    from sketchanim.report import build_report

    folder = tmp_path_factory.mktemp("conversions")
    db_path, seq = _library(mocap, folder, [mocap / AMC, mocap / CM_BVH, mocap / INCH_BVH])
    # export's default skeleton: later blocks posed on the first block's bones
    return build_report(seq, db_path, render=False, bone_lengths="common")


def test_each_source_states_units_scale_up_axis_and_rate(made):
    src = made.document["sources"]
    amc, cm, inch = (src[k]["conversion"] for k in ("s1", "s2", "s3"))
    assert (amc["kind"], amc["units"], amc["up_axis"]) == ("amc", "cmu", "y")
    assert amc["scale_to_m"] == pytest.approx(0.0254 / 0.45, rel=1e-12)
    assert "0.45" in amc["units_text"] and "ASF" in amc["units_text"]
    assert amc["fps"] == 120.0 and "AMC stores no frame rate" in amc["fps_from"]
    assert (cm["kind"], cm["units"], cm["scale_to_m"]) == ("bvh", "cm", 0.01)
    assert cm["units_text"] == "centimetres × 0.01"
    assert cm["fps"] == pytest.approx(60.0, abs=0.01)
    assert (inch["units"], inch["scale_to_m"]) == ("inch", 0.0254)
    assert inch["units_text"] == "inches × 0.0254"
    for c in (amc, cm, inch):
        assert c["read_from"].startswith("the source file, read again")
        assert set(c["mapping"]) >= {"pelvis", "collar", "l_hand", "r_foot"}


def test_interpolated_joints_are_marked(made):
    src = made.document["sources"]
    cm = src["s2"]["conversion"]
    # the Character Creator skeleton has no joint at the collar: a point between two
    assert cm["interpolated"] == ["collar"]
    assert re.fullmatch(r"CC_Base_Spine02\.\.CC_Base_NeckTwist01@0\.\d\d", cm["mapping"]["collar"])
    assert src["s3"]["conversion"]["interpolated"] == ["spine_upper", "collar", "neck"]
    assert src["s1"]["conversion"]["interpolated"] == []
    assert src["s1"]["conversion"]["mapping"]["l_hand"] == "lwrist"


def test_retargeting_says_later_blocks_are_posed_on_the_first_blocks_bones(made):
    rt = made.document["retargeting"]
    assert rt["bone_lengths"] == "common" and rt["skeleton_from"] == "s1"
    assert "first block" in rt["description"]
    s1, s2 = rt["sources"]["s1"], rt["sources"]["s2"]
    assert s1["own_offsets"] is True and s1["root_scale"] == 1.0
    assert s2["own_offsets"] is False and s2["posed_on"] == "s1"
    assert s2["max_offset_difference_mm"] > 10.0 and s2["root_scale"] != pytest.approx(1.0, abs=1e-3)
    assert made.document["sources"]["s2"]["conversion"]["retargeting"] == s2


def test_the_forensic_default_keeps_every_blocks_own_bones(mocap, tmp_path):
    from sketchanim.report import build_report

    db_path, seq = _library(mocap, tmp_path, [mocap / AMC, mocap / CM_BVH, mocap / INCH_BVH])
    rt = build_report(seq, db_path, render=False).document["retargeting"]
    assert rt["bone_lengths"] == "own"
    assert all(s["own_offsets"] is True for s in rt["sources"].values()), rt["sources"]


def test_html_shows_the_conversions_readably(made):
    from sketchanim.report import render_html

    page = render_html(made)
    assert 'id="conversions"' in page
    for text in ("centimetres × 0.01", "inches × 0.0254", "CMU ASF length units (:units length 0.45)",
                 "(interpolated)", "posed on s1&#39;s bone offsets", "leg-length ratio 0.942"):
        assert text in page, text
    # frame rates for reading (60.00, 120.00), the full value only in the JSON
    assert "59.9988" not in page and "120.0048" not in page
    assert "60.00 fps" in page and "120.00 fps" in page
    assert json.dumps(made.document["sources"]["s3"]["conversion"]["fps"]) == "120.00480019200768"


def test_a_changed_source_falls_back_to_the_import_record(mocap, tmp_path):
    """A source file edited after import is not read again: its conversion is the database's
    record, said so; the report is still written, problems first, exit 3, no traceback."""
    from sketchanim.cli import main

    files = []
    for rel in (AMC, CM_BVH, INCH_BVH):
        dst = tmp_path / "data" / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(mocap / rel, dst)
        if dst.suffix == ".amc":
            shutil.copy2((mocap / rel).parent / "02.asf", dst.parent / "02.asf")
        files.append(dst)
    db_path, seq = _library(mocap, tmp_path, files)
    with open(files[2], "ab") as fh:  # the inch BVH changes after its import
        fh.write(b"\n")
    out = tmp_path / "r.json"
    rc = main(["report", str(seq), "--db", str(db_path), "--out", str(out), "--no-render"])
    assert rc == 3
    doc = json.loads(out.read_text())
    conv = doc["sources"]["s3"]["conversion"]
    assert conv["read_from"].startswith("the database's record of the import")
    assert (conv["units"], conv["scale_to_m"], conv["up_axis"]) == ("inch", 0.0254, "y")
    assert conv["interpolated"] == ["spine_upper", "collar", "neck"]
    assert doc["sources"]["s1"]["conversion"]["read_from"].startswith("the source file")


def test_retargeting_with_each_blocks_own_bones(made):
    """Composed with ``bone_lengths="own"``, every source is stated as on its own bones."""
    import copy

    from sketchanim.report.document import _retargeting
    from sketchanim.storage.db import Database
    from sketchanim.storage.sequence import clip_motions, compose_sequence

    db_path = made.document["database"]["path"]
    doc = copy.deepcopy(made.document)
    with Database.open(db_path, read_only=True) as db:
        own = compose_sequence(made.timeline, db, bone_lengths="own")
        motions = clip_motions(made.timeline, db, bone_lengths="own")
    rt = _retargeting(own, made.timeline, motions, doc)
    assert rt["bone_lengths"] == "own" and "keeps its own clip's bones" in rt["description"]
    for key in ("s1", "s2", "s3"):
        e = rt["sources"][key]
        assert (e["posed_on"], e["own_offsets"], e["root_scale"]) == (key, True, 1.0)
        assert doc["sources"][key]["conversion"]["retargeting"] == e


def test_each_source_states_whether_its_units_were_declared_or_inferred(made):
    """The AMC's ASF declares 0.45 and it was used; the BVH files declare nothing: their units
    were inferred from the figure's height, which the statement gives in file units and metres."""
    from sketchanim.report import render_html

    src = made.document["sources"]
    amc, cm, inch = (src[k]["conversion"] for k in ("s1", "s2", "s3"))
    assert (amc["units_declared"], amc["units_inferred"]) == (0.45, False)
    assert re.fullmatch(r"the ASF's declared :units length 0\.45, used: it gives a 1\.\d\d m figure", amc["units_from"])
    for c, words in ((cm, "centimetres × 0.01"), (inch, "inches × 0.0254")):
        assert (c["units_declared"], c["units_inferred"]) == (None, True)
        assert c["units_from"].startswith("the figure's height (a BVH declares no units): ")
        assert f"file units read as {words} give a 1." in c["units_from"]
    page = render_html(made)
    assert "from the ASF&#39;s declared :units length 0.45, used" in page
    assert "from the figure&#39;s height (a BVH declares no units)" in page
