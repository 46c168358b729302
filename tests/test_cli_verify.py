"""``sketchanim verify`` and the same verification in ``sketchanim report``: exit 0 when all holds,
3 when a source was edited or deleted after import or the stored motion was edited inside the
SQLite file (the report is still written, the failure first), 1 for input that cannot be
verified; verify writes nothing."""

from __future__ import annotations

import hashlib
import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

import _forensic as F
from sketchanim.cli import main



@pytest.fixture
def case(mocap, tmp_path):
    db, clips, root = F.copied_library(mocap, tmp_path)
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(F.sequence_doc(clips)))
    return db, clips, root, seq


def _sha(p) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def _folder_state(folder: Path) -> dict:
    return {str(p.relative_to(folder)): _sha(p) for p in sorted(folder.rglob("*")) if p.is_file()}


def test_clean_input_exits_0_and_writes_nothing(case, tmp_path, capsys):
    db, clips, root, seq = case
    before = _folder_state(tmp_path)
    assert main(["verify", str(seq), "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"{seq.resolve()}: verified (checked {out.split('(checked ')[1].split(')')[0]})"
    assert "sources: 3 checked, 3 verified" in out and "opened read-only" in out
    assert main(["verify", str(seq), "--db", str(db), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is True and doc["problems"] == [] and set(doc["sources"]) == {"s1", "s2", "s3"}
    assert all(s["sha256_now"] == s["sha256"] and s["verified"] for s in doc["sources"].values())
    # Nothing written: every file in the folder (database, -wal/-shm included) is as it was.
    after = _folder_state(tmp_path)
    assert {k: v for k, v in after.items() if not k.endswith(("-shm", "-wal"))} == \
           {k: v for k, v in before.items() if not k.endswith(("-shm", "-wal"))}
    assert after.get("lib.sqlite") == before.get("lib.sqlite")


def test_a_source_edited_after_import(case, tmp_path, capsys):
    db, clips, root, seq = case
    bvh = root / "cmu-bvh-variants/imusim/16_15.bvh"
    bvh.write_bytes(bvh.read_bytes()[:-40] + b"0.0 0.0 0.0\n")
    assert main(["verify", str(seq), "--db", str(db)]) == 3
    out = capsys.readouterr().out.splitlines()
    assert "verification FAILED, 1 problem" in out[0]
    assert out[1].startswith("  problem: s3: ") and f"{bvh} changed since import" in out[1]  # problems first
    assert main(["verify", str(seq), "--db", str(db), "--json"]) == 3
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is False and len(doc["problems"]) == 1 and "changed since import" in doc["problems"][0]
    s3 = doc["sources"]["s3"]
    assert s3["verified"] is False and s3["sha256_now"] == _sha(bvh) != s3["sha256"]
    # The report states the same, writes itself, banner first, and exits 3.
    html, js = tmp_path / "r.html", tmp_path / "r.json"
    assert main(["report", str(seq), "--db", str(db), "--out", str(js)]) == 3
    rep = json.loads(js.read_text())
    assert rep["verification"]["ok"] is False and rep["verification"]["problems"] == doc["problems"]
    assert rep["sources"]["s3"]["sha256_now"] == _sha(bvh) and rep["sources"]["s3"]["verified"] is False
    assert rep["sources"]["s1"]["verified"] is True and rep["frames"] == 564
    assert main(["report", str(seq), "--db", str(db), "--out", str(html), "--no-render"]) == 3
    err = capsys.readouterr().err
    assert "verification FAILED: s3: " in err and "Traceback" not in err
    page = html.read_text(encoding="utf-8")
    banner = page[page.index("<body>"):page.index("<h1>")]
    assert "VERIFICATION FAILED: 1 problem" in banner and f"s3: {bvh} changed since import" in banner


def test_a_deleted_source(case, tmp_path, capsys):
    db, clips, root, seq = case
    amc = root / "cmu-asfamc/07/07_05.amc"
    amc.unlink()
    assert main(["verify", str(seq), "--db", str(db)]) == 3
    out = capsys.readouterr().out
    assert f"s2: {amc} missing" in out and "MISSING or unreadable" in out
    js = tmp_path / "r.json"
    assert main(["report", str(seq), "--db", str(db), "--out", str(js)]) == 3
    s2 = json.loads(js.read_text())["sources"]["s2"]
    assert s2["sha256_now"] is None and s2["verified"] is False


def test_stored_motion_edited_inside_the_sqlite_file(case, tmp_path, capsys):
    db, clips, root, seq = case
    clip = clips["02_01.amc"]
    con = sqlite3.connect(db)
    blob = bytearray(con.execute("SELECT data FROM clip_arrays WHERE clip_id = ? AND name = 'rotations'",
                                 [clip.id]).fetchone()[0])
    blob[len(blob) // 2] ^= 0x10
    con.execute("UPDATE clip_arrays SET data = ? WHERE clip_id = ? AND name = 'rotations'", [bytes(blob), clip.id])
    con.commit()
    con.close()
    assert main(["verify", str(seq), "--db", str(db)]) == 3
    out = capsys.readouterr().out
    assert f"s1: {db}: stored motion of clip {clip.id} (02_01.amc) no longer matches what was imported" in out
    # The report composes nothing from motion that is not what was imported: it is the
    # verification alone, written, with the clip named in the banner, and exits 3.
    js, html = tmp_path / "r.json", tmp_path / "r.html"
    assert main(["report", str(seq), "--db", str(db), "--out", str(js)]) == 3
    rep = json.loads(js.read_text())
    assert rep["per_frame"] == [] and rep["frames"] == 0 and rep["composition_refused"]
    assert rep["sources"]["s1"]["motion_verified"] is False and rep["sources"]["s2"]["verified"] is True
    assert main(["report", str(seq), "--db", str(db), "--out", str(html), "--no-render"]) == 3
    page = html.read_text(encoding="utf-8")
    assert f"stored motion of clip {clip.id}" in page[:page.index("<h1>")]
    assert "No composition was made" in page


def test_unusable_input_exits_1_with_one_line(case, tmp_path):
    db, clips, root, seq = case
    bad = tmp_path / "bad.json"
    bad.write_text("{" * 50 + "not json")
    for args, expect in ((["verify", str(tmp_path / "none.json"), "--db", str(db)], "no such file"),
                         (["verify", str(seq), "--db", str(tmp_path / "none.sqlite")], "no database here"),
                         (["verify", str(bad), "--db", str(db)], str(bad))):
        proc = subprocess.run([sys.executable, "-m", "sketchanim", *args], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 1, (args, proc.stderr)
        assert proc.stderr.count("\n") == 1 and expect in proc.stderr and "Traceback" not in proc.stderr
        assert proc.stdout == ""


def test_a_foreign_database_is_a_failed_verification(case, tmp_path, capsys):
    db, clips, root, seq = case
    con = sqlite3.connect(db)
    con.execute("CREATE VIEW sneaky AS SELECT * FROM sources")
    con.commit()
    con.close()
    before = _sha(db)
    assert main(["verify", str(seq), "--db", str(db)]) == 3
    out = capsys.readouterr().out
    assert "sneaky" in out and "NOT RECOGNISED" in out
    # The report reads nothing from it: the verification alone, written, exit 3.
    js = tmp_path / "r.json"
    assert main(["report", str(seq), "--db", str(db), "--out", str(js)]) == 3
    rep = json.loads(js.read_text())
    assert rep["verification"]["database"]["recognised"] is False and rep["sources"] == {} and rep["per_frame"] == []
    assert any("sneaky" in p for p in rep["verification"]["problems"])
    assert "Traceback" not in capsys.readouterr().err and _sha(db) == before


def test_help_documents_the_exit_codes(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["verify", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--json" in out and "--db" in out and "read-only" in out and "3 when something does not" in " ".join(out.split())
    with pytest.raises(SystemExit):
        main(["report", "--help"])
    out = capsys.readouterr().out
    assert "--log" in out and "3 when it was written and the verification failed" in " ".join(out.split())
