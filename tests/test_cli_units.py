"""``--units`` on ``sketchanim import`` and ``inspect``, and the unit evidence ``inspect`` shows."""

from __future__ import annotations

import importlib.util
import json
import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from sketchanim.cli import main
from sketchanim.storage.db import Database
from sketchanim.storage.mapping_figure import UNIT_SCALES


def _takes_module():
    spec = importlib.util.spec_from_file_location(
        "units_takes", Path(__file__).parent / "storage" / "test_units_per_skeleton.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


T = _takes_module()


def test_inspect_json_shows_the_stature_in_every_candidate_unit(tmp_path, capsys):
    (take,) = T.write_takes(tmp_path, stretches=(2.0,))
    assert main(["inspect", str(take), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    h = doc["stature_file_units"]
    assert 43 < h < 45
    assert doc["unit_candidates"] == {u: pytest.approx(h * s, abs=1e-4) for u, s in UNIT_SCALES.items()}
    assert doc["units"] == "cmu" and doc["units_rule"] == "file"
    assert doc["unit_candidates"]["cmu"] == pytest.approx(2.48, abs=0.01)
    assert doc["unit_candidates"]["inch"] == pytest.approx(1.12, abs=0.01)
    assert re.fullmatch(r"[0-9a-f]{64}", doc["skeleton_signature"])
    assert doc["units_from"].startswith("the figure's height (a BVH declares no units): 43.")


def test_inspect_text_marks_the_chosen_unit_and_units_overrides(tmp_path, capsys):
    (take,) = T.write_takes(tmp_path, stretches=(2.0,))
    assert main(["inspect", str(take), "--units", "inch"]) == 0
    out = capsys.readouterr().out
    assert "units:     inch (x 0.0254 -> metres)" in out
    assert re.search(r"^  inch +1\.117 m  <- chosen$", out, re.M)
    assert re.search(r"^  cmu +2\.482 m$", out, re.M)
    assert "units from: given by the user (--units inch)" in out


def test_inspect_units_that_make_no_human_is_one_line(tmp_path):
    (take,) = T.write_takes(tmp_path, stretches=(2.0,))
    r = subprocess.run([sys.executable, "-m", "sketchanim", "inspect", str(take), "--units", "m"],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert str(take) in r.stderr and "stature" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_unknown_units_is_a_usage_error(tmp_path):
    (take,) = T.write_takes(tmp_path, stretches=(2.0,))
    for cmd in ("inspect", "import"):
        r = subprocess.run([sys.executable, "-m", "sketchanim", cmd, str(take), "--units", "furlong"],
                           capture_output=True, text=True)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert "--units" in r.stderr and "furlong" in r.stderr


def test_import_units_overrides_and_is_recorded(tmp_path, capsys):
    paths = T.write_takes(tmp_path / "folder", stretches=(0.0, 1.0, 2.0))
    db_path = tmp_path / "lib.sqlite"
    assert main(["import", str(tmp_path / "folder"), "--db", str(db_path), "--jobs", "1", "--no-progress",
                 "--units", "inch"]) == 0
    assert "3 imported" in capsys.readouterr().out
    with Database.open(db_path) as db:
        assert {r["units"] for r in db.sources()} == {"inch"}
        (rec,) = db.skeleton_units().values()
        assert (rec["units"], rec["rule"], rec["n_files"]) == ("inch", "override", 3)
    # without --units the same folder's takes alone are CMU units: the next import follows the record
    extra = tmp_path / "extra.bvh"
    extra.write_text(T.bvh_text(1.5, sway=9.0))
    assert main(["import", str(extra), "--db", str(db_path), "--jobs", "1", "--no-progress"]) == 0
    with Database.open(db_path) as db:
        assert {Path(r["path"]).name: r["units"] for r in db.sources()}["extra.bvh"] == "inch"
    assert paths


def test_import_with_a_hostile_stored_decision_is_one_line_and_imports_nothing(tmp_path):
    (take,) = T.write_takes(tmp_path, stretches=(2.0,))
    db_path = tmp_path / "lib.sqlite"
    Database.open(db_path).close()
    from sketchanim.storage.loader import unit_evidence

    sig = unit_evidence(take).signature
    con = sqlite3.connect(db_path)
    con.execute("INSERT INTO settings (key, value) VALUES (?, ?)",
                [f"skeleton_units:{sig}", '{"units": "inch", "scale_to_m": 1e308, "stature": 40, "n_files": 1, "rule": "file"}'])
    con.commit()
    con.close()
    r = subprocess.run([sys.executable, "-m", "sketchanim", "import", str(take), "--db", str(db_path), "--no-progress"],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert f"table settings, key 'skeleton_units:{sig[:20]}" in line and "'scale_to_m'" in line and "nothing was imported" in line
    with Database.open(db_path) as db:
        assert db.count("sources") == 0
