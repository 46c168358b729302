"""A conversion states the units a file declared, whether they were used, and otherwise the
figure height the unit was inferred from; the unit chosen at import is the same either way.

Attacks: a CMU ASF whose ``:units length`` is edited to 0.90 (ignored: the figure it implies
is under 1 m), one with no ``:units length`` line, one declaring 0 or a negative length, the
honest CMU ASF (0.45, used), NaturalMotion's 0.01 over metres (ignored), and BVH files in
centimetres and inches (never declared: inferred from the height)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CMU = 0.0254 / 0.45
AMC_DIR = "cmu-asfamc/02"
CM_BVH = "cmu-iclone/002_03.bvh"
INCH_BVH = "bvh-other/pymo/AV_8Walk_Meredith_HVHA_Rep1.bvh"
NM_AMC = "asfamc-other/naturalmotion-endorphin/walking.amc"


def _subject(mocap: Path, folder: Path, edit=None) -> Path:
    """A copy of CMU subject 02 (``02.asf`` and the first take) with ``edit(asf_text)`` applied."""
    dst = folder / "02"
    dst.mkdir(parents=True)
    asf = (mocap / AMC_DIR / "02.asf").read_text()
    (dst / "02.asf").write_text(edit(asf) if edit else asf)
    shutil.copy2(mocap / AMC_DIR / "02_01.amc", dst / "02_01.amc")
    return dst / "02_01.amc"


def _length_as(value: str):
    def edit(text: str) -> str:
        out, n = re.subn(r"(?m)^(\s*length\s+)0\.45(\s*)$", rf"\g<1>{value}\g<2>", text, count=1)
        assert n == 1
        return out
    return edit


def _no_length(text: str) -> str:
    out, n = re.subn(r"(?m)^\s*length\s+0\.45\s*\n", "", text, count=1)
    assert n == 1
    return out


def _conv(path):
    from sketchanim.storage.loader import conversion, load_clip

    clip = load_clip(path)
    return clip, conversion(clip)


def test_the_edited_asf_via_the_cli_report_states_the_ignored_declaration(mocap, tmp_path):
    """The attack, end to end: import the folder, report a one-block sequence."""
    amc = _subject(mocap, tmp_path / "data", _length_as("0.90"))
    db = tmp_path / "d.sqlite"
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    run = subprocess.run([sys.executable, "-m", "sketchanim", "import", str(amc.parent), "--db", str(db)],
                         capture_output=True, text=True, env=env, timeout=600, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Traceback" not in run.stdout + run.stderr
    from sketchanim.storage.db import Database

    with Database.open(db, read_only=True) as d:
        (clip_id,) = [c.id for c in d.clips()]
    seq = tmp_path / "one.json"
    seq.write_text(json.dumps({"format": "sketchanim.sequence/1", "retrieved_only": False, "blocks": [
        {"clip_id": clip_id, "from_frame": 10, "to_frame": 130, "start": 0.0}]}))
    out = tmp_path / "r.json"
    run = subprocess.run([sys.executable, "-m", "sketchanim", "report", str(seq), "--db", str(db), "--out", str(out),
                          "--no-render"], capture_output=True, text=True, env=env, timeout=600, check=False)
    assert "Traceback" not in run.stdout + run.stderr
    assert run.returncode == 0, run.stdout + run.stderr
    conv = json.loads(out.read_text())["sources"]["s1"]["conversion"]
    # the unit actually used is unchanged: CMU units, from the figure's height
    assert (conv["units"], conv["units_declared"], conv["units_inferred"]) == ("cmu", 0.9, True)
    assert conv["scale_to_m"] == pytest.approx(CMU, rel=1e-12)
    assert ":units length 0.45" not in conv["units_text"] + conv["units_from"]
    assert "declared :units length 0.9 ignored" in conv["units_text"]
    m = re.search(r"declared :units length 0\.9 was ignored \(it gives a (\d\.\d\d) m figure, outside 1\.0-2\.6 m\)",
                  conv["units_from"])
    assert m, conv["units_from"]
    assert 0.7 < float(m.group(1)) < 1.0
    assert conv["units_from"].startswith("the figure's height")
    assert "read as CMU units (× 0.0254 / 0.45) give a 1." in conv["units_from"]


def test_the_honest_cmu_asf_states_its_declaration_was_used(mocap):
    clip, conv = _conv(mocap / AMC_DIR / "02_01.amc")
    assert (clip.units, conv["units_declared"], conv["units_inferred"]) == ("cmu", 0.45, False)
    assert conv["units_text"] == "CMU ASF length units (:units length 0.45): × 0.0254 / 0.45"
    m = re.fullmatch(r"the ASF's declared :units length 0\.45, used: it gives a (\d\.\d\d) m figure", conv["units_from"])
    assert m, conv["units_from"]
    assert 1.5 < float(m.group(1)) < 1.9
    assert "ignored" not in conv["units_from"]


def test_edited_declarations_change_only_the_statement_not_the_unit(mocap, tmp_path):
    """0.90, 0 and -0.45 are each ignored and the same CMU scale is used, byte for byte the same
    positions as the honest file; the statement names each declared value and why."""
    import numpy as np

    honest, _ = _conv(mocap / AMC_DIR / "02_01.amc")
    for i, (value, why) in enumerate([("0.90", r"it gives a 0\.\d\d m figure, outside 1\.0-2\.6 m"),
                                      ("0", "it is not a positive length"),
                                      ("-0.45", "it is not a positive length")]):
        clip, conv = _conv(_subject(mocap, tmp_path / str(i), _length_as(value)))
        assert (clip.units, clip.scale_to_m) == ("cmu", honest.scale_to_m), value
        assert np.array_equal(clip.positions, honest.positions), value
        assert conv["units_declared"] == float(value) and conv["units_inferred"] is True
        v = f"{float(value):g}"
        assert re.search(rf"declared :units length {re.escape(v)} was ignored \({why}\)", conv["units_from"]), conv["units_from"]
        assert f"declared :units length {v} ignored" in conv["units_text"]


def test_an_asf_without_units_length_says_none_was_declared(mocap, tmp_path):
    """No ``:units length`` line: the reader's default 1 is tried (a 0.7 m figure), ignored, and
    nothing is called declared."""
    clip, conv = _conv(_subject(mocap, tmp_path, _no_length))
    assert (clip.units, conv["units_declared"], conv["units_inferred"]) == ("cmu", None, True)
    assert "declares no :units length; its default 1 was ignored (it gives a 0." in conv["units_from"]
    assert "no :units length declared; default 1 ignored" in conv["units_text"]
    assert "declared :units length" not in conv["units_from"]


def test_an_asf_without_units_length_whose_default_fits_says_default_not_declared(mocap, tmp_path):
    """Bones 2.5 times longer and no ``:units length``: the default 1 (inches) gives a human
    stature and is used, stated as the default, never as declared."""

    def edit(text: str) -> str:
        text = _no_length(text)
        return re.sub(r"(?m)^(\s+length\s+)([\d.]+)", lambda m: f"{m.group(1)}{2.5 * float(m.group(2)):.5f}", text)

    clip, conv = _conv(_subject(mocap, tmp_path, edit))
    assert (clip.units, clip.scale_to_m, conv["units_declared"], conv["units_inferred"]) == ("inch/1", 0.0254, None, False)
    assert conv["units_text"] == "ASF default length units (no :units length declared, read as 1): × 0.0254 / 1"
    assert re.fullmatch(r"the ASF's default :units length 1 \(the file declares none\): it gives a 1\.\d\d m figure",
                        conv["units_from"]), conv["units_from"]


def test_naturalmotion_declares_001_over_metres_and_says_so(mocap):
    clip, conv = _conv(mocap / NM_AMC)
    assert (clip.units, clip.scale_to_m, conv["units_declared"], conv["units_inferred"]) == ("m", 1.0, 0.01, True)
    assert re.search(r"declared :units length 0\.01 was ignored \(it gives a [3-6]\.\d\d m figure, outside", conv["units_from"])
    assert "read as metres × 1 give a 1." in conv["units_from"]


@pytest.mark.parametrize("rel, unit, words, scale", [(CM_BVH, "cm", "centimetres", 0.01),
                                                     (INCH_BVH, "inch", "inches", 0.0254)])
def test_bvh_units_are_stated_as_inferred_from_the_height(mocap, rel, unit, words, scale):
    clip, conv = _conv(mocap / rel)
    assert (clip.units, clip.scale_to_m, conv["units_declared"], conv["units_inferred"]) == (unit, scale, None, True)
    assert conv["units_text"] == f"{words} × {scale:g}"
    m = re.fullmatch(rf"the figure's height \(a BVH declares no units\): ([\d.]+) file units read as {words} × "
                     rf"{re.escape(f'{scale:g}')} give a (\d\.\d\d) m figure, the candidate nearest a typical 1\.7 m stature",
                     conv["units_from"])
    assert m, conv["units_from"]
    assert float(m.group(1)) * scale == pytest.approx(float(m.group(2)), abs=0.01)
    assert 1.4 < float(m.group(2)) < 2.0


def test_a_clip_not_made_by_the_loader_claims_no_declaration(mocap):
    """A copy of a clip (another object) has no recorded choice: the wording names only the
    unit and says it is not recorded, never a declared 0.45."""
    from sketchanim.storage.loader import conversion, units_choice

    clip, _ = _conv(mocap / AMC_DIR / "02_01.amc")
    copy = dataclasses.replace(clip)
    assert units_choice(copy) is None and units_choice(clip) is not None
    conv = conversion(copy)
    assert conv["units_from"] == "not recorded with this clip (the unit is named 'cmu')"
    assert (conv["units_declared"], conv["units_inferred"]) == (None, None)
    assert "0.45)" in conv["units_text"] and ":units length" not in conv["units_text"]


@pytest.mark.parametrize("height", [0.3, 1.0, 1.72, 5.6, 28.9, 30.0, 38.0, 40.0, 46.0, 67.0, 172.0, 1720.0, 1e5])
@pytest.mark.parametrize("hint", [None, 0.0, -0.45, 0.01, 0.45, 0.9, 1.0, float("nan"), float("inf")])
def test_choose_units_picks_what_detect_units_always_picked(height, hint):
    """The record never changes the choice: the unit is the hint's when its stature is in
    1.0-2.6 m, else the log-nearest candidate to 1.7 m (the rule ``detect_units`` applies)."""
    from sketchanim.storage.mapping import UNIT_SCALES, detect_units
    from sketchanim.storage.mapping_figure import choose_units

    for declared in (True, False):
        c = choose_units(height, hint, length_declared=declared)
        assert (c.units, c.scale_to_m) == detect_units(height, hint)
        assert c.length_declared is (declared and hint is not None)
    if hint and 1.0 <= height * 0.0254 / hint <= 2.6:
        expected = ("cmu", CMU) if hint == 0.45 else (f"inch/{hint:g}", 0.0254 / hint)
        assert c.hint_used and c.hint_stature_m == pytest.approx(height * 0.0254 / hint)
    else:
        name = min(UNIT_SCALES, key=lambda u: abs(math.log(height * UNIT_SCALES[u] / 1.7)))
        expected = (name, UNIT_SCALES[name])
        assert not c.hint_used
    assert (c.units, c.scale_to_m) == expected
    assert c.stature_m == pytest.approx(height * expected[1])
