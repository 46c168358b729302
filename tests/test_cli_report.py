"""``sketchanim report``: JSON and HTML out, the byte-identical rebuild its report states, a
calibrated export's exact scale, the signed audit log's verification (exit 3 when it fails, an
entry appended only with --log), PDF without a browser, an output that is one of the inputs."""

from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path

import pytest

import _forensic as F
from sketchanim.cli import main
from sketchanim.core.snapshots import stature
from sketchanim.storage.audit import AuditLog, audit_path, canonical_json, key_fingerprint, read_entries
from sketchanim.storage.bvh import read_bvh


@pytest.fixture(scope="module")
def lib(mocap, tmp_path_factory):
    return F.library(mocap, tmp_path_factory)


def _sha(p: Path) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def signed_project(folder: Path, db, clips, **kw) -> Path:
    """:func:`_forensic.make_project`, saved again with its signed audit log (``project.save``)."""
    from sketchanim.storage.audit import save_project_logged
    from sketchanim.storage.project import load_project

    path = F.make_project(folder, db, clips, **kw)
    save_project_logged(path, load_project(path))
    return path


def test_json_report_and_byte_identical_rebuild(lib, tmp_path, monkeypatch, capsys):
    db, clips = lib
    proj = signed_project(tmp_path, db, clips)
    out = tmp_path / "prov.json"
    assert main(["report", str(proj), "--out", str(out)]) == 0
    assert "564 frames" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["verification"]["ok"] is True and doc["verification"]["problems"] == []
    assert all(s["verified"] and s["sha256_now"] == s["sha256"] for s in doc["sources"].values())
    assert doc["format"] == "sketchanim.provenance/1" and len(doc["per_frame"]) == doc["frames"] == 564
    ex = doc["export"]
    # Exporting twice from the project file gives identical bytes, equal to the report's sha256.
    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    # the report composes with each block's own bone lengths (its forensic default) and says so
    assert "--bone-lengths own" in ex["command"]
    assert main(["export", str(proj), "--bone-lengths", "own", "--out", str(a)]) == 0
    assert main(["export", str(proj), "--bone-lengths", "own", "--out", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    assert _sha(a) == ex["bvh_sha256"] and a.stat().st_size == ex["bvh_bytes"]
    # The exact command the report prints does it too.
    args = shlex.split(ex["command"])
    assert args[:2] == ["sketchanim", "export"] and args[-1] == "rebuilt.bvh"
    monkeypatch.chdir(tmp_path)
    assert main(args[1:]) == 0
    assert _sha(tmp_path / "rebuilt.bvh") == ex["bvh_sha256"]
    # --db given explicitly is the same database; centimetres give another, stated file.
    cm = tmp_path / "cm.json"
    assert main(["report", str(proj), "--db", str(db), "--units", "cm", "--out", str(cm)]) == 0
    ex_cm = json.loads(cm.read_text())["export"]
    assert "--units cm" in ex_cm["command"] and ex_cm["bvh_sha256"] != ex["bvh_sha256"]
    assert main(shlex.split(ex_cm["command"])[1:]) == 0 and _sha(tmp_path / "rebuilt.bvh") == ex_cm["bvh_sha256"]


def test_calibration_sets_the_exported_stature_exactly(lib, tmp_path):
    db, clips = lib
    proj = signed_project(tmp_path, db, clips, settings={"calibration": {"height_m": 1.80}})
    out = tmp_path / "prov.json"
    assert main(["report", str(proj), "--units", "cm", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["settings"]["stature_m"] == pytest.approx(1.80, rel=1e-12)
    assert doc["settings"]["calibration"] == {"height_m": 1.8, "limbs_m": {}}
    cm, m = tmp_path / "cm.bvh", tmp_path / "m.bvh"
    assert main(["export", str(proj), "--units", "cm", "--bone-lengths", "own", "--out", str(cm)]) == 0
    assert _sha(cm) == doc["export"]["bvh_sha256"]
    assert main(["export", str(proj), "--out", str(m)]) == 0
    # The stature read back from the BVH's OFFSETs (the definition of core.calibrate).
    h_cm = stature(offsets=read_bvh(cm).skeleton.offsets) / 100.0
    h_m = stature(offsets=read_bvh(m).skeleton.offsets)
    assert abs(h_cm - 1.80) / 1.80 < 1e-6
    # Metres are written with 6 decimals: 11 bone lengths rounded to 1e-6 m at most.
    assert abs(h_m - 1.80) < 11 * 1e-6
    # Uncalibrated, the same clips are a 1.36 m figure: the calibration changed the scale.
    plain = F.make_project(tmp_path, db, clips, name="plain.sketchanim")
    p = tmp_path / "plain.bvh"
    assert main(["export", str(plain), "--out", str(p)]) == 0
    h0 = stature(offsets=read_bvh(p).skeleton.offsets)
    assert h0 == pytest.approx(1.364, abs=0.01)
    pos_p, pos_m = read_bvh(p).motion.root_positions, read_bvh(m).motion.root_positions
    assert abs(pos_m[:, 1].mean() / pos_p[:, 1].mean() - 1.80 / h0) < 1e-3


def test_audit_log_is_verified_and_tampering_shown(lib, tmp_path, capsys):
    db, clips = lib
    proj = signed_project(tmp_path, db, clips)
    log = AuditLog.open(audit_path(proj))
    log.append("timeline.add", {"args": [{"clip_id": 1}], "kwargs": {}})
    log.append("timeline.move", {"args": [1, 1.2], "kwargs": {}})
    html = tmp_path / "r.html"
    n0 = len(read_entries(audit_path(proj)))
    # Signed entries after the signed save of the file on disk: everything verifies.
    assert main(["report", str(proj), "--out", str(html), "--no-render"]) == 0
    page = html.read_text(encoding="utf-8")
    assert "<span class='ok'>verified</span>: 3 entries" in page and "timeline.move" in page
    assert "audit log verified" in page and key_fingerprint() in page  # who signed it
    assert len(read_entries(audit_path(proj))) == n0  # without --log nothing is appended
    assert main(["report", str(proj), "--out", str(html), "--no-render", "--log"]) == 0
    entries = read_entries(audit_path(proj))
    assert len(entries) == n0 + 1 and entries[-1]["action"] == "report"  # logged when asked...
    assert entries[-1]["params"]["sha256"] == _sha(html)  # ...with the file it wrote
    assert entries[-1]["params"]["verification_ok"] is True
    # Change one entry's parameters: the report shows where it fails, and exits 3.
    lines = audit_path(proj).read_text().splitlines()
    e = json.loads(lines[2])
    e["params"]["args"][1] = 9.9
    lines[2] = canonical_json(e)
    audit_path(proj).write_text("\n".join(lines) + "\n")
    out = tmp_path / "r.json"
    capsys.readouterr()
    assert main(["report", str(proj), "--out", str(out), "--log"]) == 3
    doc = json.loads(out.read_text())
    au = doc["audit"]
    assert au["ok"] is False and au["status"] == "failed" and au["first_bad_index"] == 2
    assert doc["verification"]["ok"] is False
    assert any("audit log" in p and "entry 2" in p for p in doc["verification"]["problems"])
    err = capsys.readouterr().err
    assert "verification FAILED" in err and "nothing appended" in err and "Traceback" not in err
    assert len(read_entries(audit_path(proj))) == n0 + 1  # nothing appended to a broken log
    assert main(["report", str(proj), "--out", str(html), "--no-render"]) == 3
    page = html.read_text(encoding="utf-8")
    assert "<span class='bad'>FAILED</span> at entry 2" in page
    assert "audit log verified" not in page and "<span class='ok'>verified</span>" not in page
    assert page.index("VERIFICATION FAILED") < page.index("<h1>")  # the banner comes first


def test_unsigned_or_absent_log_is_not_verified(lib, tmp_path, capsys):
    db, clips = lib
    proj = F.make_project(tmp_path, db, clips)
    html = tmp_path / "r.html"
    assert main(["report", str(proj), "--out", str(html), "--no-render", "--log"]) == 3
    assert not audit_path(proj).exists()  # --log does not create a log for a project without one
    page = html.read_text(encoding="utf-8")
    assert "ABSENT" in page and "audit log verified" not in page
    # A legacy log: hash-chained but unsigned.
    legacy = []
    prev = "0" * 64
    for n, action in enumerate(["project.create", "timeline.add"]):
        entry = {"n": n, "time": f"2026-01-01T00:00:0{n}.000000Z", "action": action, "params": {}, "prev": prev}
        entry["hash"] = hashlib.sha256(canonical_json(entry).encode()).hexdigest()
        prev = entry["hash"]
        legacy.append(canonical_json(entry))
    audit_path(proj).write_text("\n".join(legacy) + "\n")
    out = tmp_path / "r.json"
    capsys.readouterr()
    assert main(["report", str(proj), "--out", str(out)]) == 3
    doc = json.loads(out.read_text())
    assert doc["audit"]["status"] == "unsigned" and doc["audit"]["ok"] is False
    assert any("unsigned" in p for p in doc["verification"]["problems"])
    assert "audit log UNSIGNED" in capsys.readouterr().out
    assert main(["report", str(proj), "--out", str(html), "--no-render"]) == 3
    page = html.read_text(encoding="utf-8")
    assert "UNSIGNED" in page and "audit log verified" not in page


def test_truncated_log_is_caught_by_the_projects_anchor(lib, tmp_path):
    from sketchanim.storage.audit import save_project_logged
    from sketchanim.storage.project import load_project

    db, clips = lib
    proj = signed_project(tmp_path, db, clips)
    log = AuditLog.open(audit_path(proj))
    for k in range(3):
        log.append("timeline.move", {"args": [0, k], "kwargs": {}})
    save_project_logged(proj, load_project(proj), log)
    lines = audit_path(proj).read_text().splitlines()
    audit_path(proj).write_text("\n".join(lines[:-2]) + "\n")  # the last move and the save removed
    out = tmp_path / "r.json"
    assert main(["report", str(proj), "--out", str(out)]) == 3
    au = json.loads(out.read_text())["audit"]
    assert au["ok"] is False and au["status"] == "failed"
    assert any("removed from the end" in p for p in au["problems"])


def test_errors(lib, tmp_path, monkeypatch, capsys):
    db, clips = lib
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(F.sequence_doc(clips)))
    assert main(["report", str(seq), "--db", str(db), "--out", str(tmp_path / "r.txt")]) == 1
    assert "unknown report format .txt" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "none.json"), "--db", str(db), "--out", str(tmp_path / "r.json")]) == 1
    assert "no such file" in capsys.readouterr().err
    monkeypatch.setenv("SKETCHANIM_BROWSER", str(tmp_path / "no-browser"))
    assert main(["report", str(seq), "--db", str(db), "--out", str(tmp_path / "r.pdf")]) == 1
    assert "no headless browser found" in capsys.readouterr().err
    assert main(["report", str(seq), "--db", str(db), "--out", str(tmp_path / "r.html"), "--pdf"]) == 1
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "sketchanim.sequence/1", "blocks": [{"clip_id": 999, "from_frame": 0, "to_frame": 5, "start": 0}]}')
    assert main(["report", str(bad), "--db", str(db), "--out", str(tmp_path / "r.json")]) == 1
    assert "no clip 999" in capsys.readouterr().err


def test_an_output_that_is_an_input_is_refused(lib, tmp_path, capsys):
    db, clips = lib
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(F.sequence_doc(clips)))
    before = seq.read_bytes()
    db_before = _sha(db)
    assert main(["report", str(seq), "--db", str(db), "--out", str(seq)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is one of the report's inputs" in err and "Traceback" not in err
    assert seq.read_bytes() == before
    # The same file by another name: a symbolic link and a hard link to the input.
    (tmp_path / "link.json").symlink_to(seq)
    __import__("os").link(seq, tmp_path / "hard.json")
    for other in ("link.json", "hard.json"):
        assert main(["report", str(seq), "--db", str(db), "--out", str(tmp_path / other)]) == 1
        assert "is one of the report's inputs" in capsys.readouterr().err
    assert seq.read_bytes() == before
    # An --out that is a link to the database, the audit log, the project or a source file.
    proj = signed_project(tmp_path, db, clips)
    source = Path(clips["16_15.bvh"].source)
    for k, target in enumerate((db, audit_path(proj), proj, source)):
        keep = _sha(target)
        evil = tmp_path / f"evil{k}.html"
        evil.symlink_to(target)
        assert main(["report", str(proj), "--out", str(evil), "--no-render"]) == 1
        assert "is one of the report's inputs" in capsys.readouterr().err
        assert _sha(target) == keep and evil.is_symlink()
    # --pdf writes FILE.pdf beside FILE.html: that path is checked too.
    (tmp_path / "seq.pdf").symlink_to(seq)
    assert main(["report", str(seq), "--db", str(db), "--out", str(tmp_path / "seq.html"), "--pdf"]) == 1
    assert "is one of the report's inputs" in capsys.readouterr().err
    assert seq.read_bytes() == before and not (tmp_path / "seq.html").exists()
    assert _sha(db) == db_before


def _rebuild(cmd: str, folder: Path, monkeypatch) -> str:
    """Run the report's stated ``sketchanim export`` command in ``folder``; the sha256 it wrote."""
    args = shlex.split(cmd)
    assert args[:2] == ["sketchanim", "export"] and args[-2:] == ["--out", "rebuilt.bvh"]
    monkeypatch.chdir(folder)
    assert main(args[1:]) == 0
    return _sha(folder / "rebuilt.bvh")


@pytest.mark.parametrize("stated, flag, mode, in_command", [
    ("common", None, "common", None),        # the project's mode, which export picks by itself
    ("own", None, "own", "own"),             # own is always stated for a reader
    ("own", "common", "common", "common"),   # the flag over the project's: stated, or export picks own
    ("common", "own", "own", "own"),
    (None, None, "own", "own"),              # the report's default over export's
    (None, "common", "common", None),
])
def test_the_mode_is_the_flag_else_the_projects_else_own_and_the_rebuild_reproduces_it(
        lib, tmp_path, monkeypatch, capsys, stated, flag, mode, in_command):
    """``sketchanim report`` composes with ``--bone-lengths`` when given, else the project's
    ``settings.bone_lengths``, else own; the rebuild command it states reproduces that
    composition's BVH byte for byte, and ``sketchanim export PROJECT`` with no flag does when
    the mode is the project's (or common for a project stating none)."""
    db, clips = lib
    proj = signed_project(tmp_path, db, clips, settings={} if stated is None else {"bone_lengths": stated})
    out = tmp_path / "r.json"
    assert main(["report", str(proj), "--out", str(out), *(["--bone-lengths", flag] if flag else [])]) == 0
    doc = json.loads(out.read_text())
    assert doc["retargeting"]["bone_lengths"] == mode
    assert {b["deviation_mm"]["bone_lengths"] for b in doc["blocks"]} == {mode}
    cmd = doc["export"]["command"]
    if in_command is None:
        assert "--bone-lengths" not in cmd
    else:
        assert f"--bone-lengths {in_command}" in cmd
    assert _rebuild(cmd, tmp_path, monkeypatch) == doc["export"]["bvh_sha256"]
    plain = tmp_path / "plain.bvh"
    assert main(["export", str(proj), "--out", str(plain)]) == 0
    assert (_sha(plain) == doc["export"]["bvh_sha256"]) == (mode == (stated or "common"))


def test_a_sequence_file_states_its_mode_for_the_report(lib, tmp_path, monkeypatch):
    db, clips = lib
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({**F.sequence_doc(clips), "bone_lengths": "common"}))
    out = tmp_path / "r.json"
    assert main(["report", str(seq), "--db", str(db), "--no-render", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["retargeting"]["bone_lengths"] == "common" and "--bone-lengths" not in doc["export"]["command"]
    assert _rebuild(doc["export"]["command"], tmp_path, monkeypatch) == doc["export"]["bvh_sha256"]


def test_a_bad_bone_lengths_is_one_line_and_no_report(lib, tmp_path, capsys):
    db, clips = lib
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({**F.sequence_doc(clips), "bone_lengths": "each"}))
    proj = F.make_project(tmp_path, db, clips)
    doc = json.loads(proj.read_text())
    doc["settings"]["bone_lengths"] = 1
    proj.write_text(json.dumps(doc))
    for path, at, shown in ((seq, "$.bone_lengths", "'each'"), (proj, "$.settings.bone_lengths", "1")):
        out = tmp_path / "r.json"
        capsys.readouterr()
        rc = main(["report", str(path), "--db", str(db), "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 1 and "Traceback" not in err and err.count("\n") == 1, err
        assert f"{path}: {at}: must be one of 'own', 'common', got {shown}" in err
        assert not out.exists()
