"""``sketchanim import`` and ``sketchanim info`` on a small subset of the real motion capture:
exit codes, the summary, bad files among good ones, re-runs, and kill -9 in the middle."""

import csv
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sketchanim.cli import main
from sketchanim.storage.importer import CMU_LICENCE

# (file, its skeleton when it is an AMC): 5 clips, 2 ASF/AMC and 3 BVH conventions.
SUBSET = [
    ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/02/02.asf"),
    ("cmu-asfamc/16/16_15.amc", "cmu-asfamc/16/16.asf"),
    ("bvh-other/xia-style-via-deep-motion-editing/angry_13_000.bvh", None),
    ("cmu-bvh-variants/animated-drawings/jumping_jacks.bvh", None),
    ("bvh-other/fairmotion/pfnn_hierarchy.bvh", None),
]


def manifest_frames(mocap: Path) -> dict[str, int]:
    with open(mocap / "MANIFEST.tsv", newline="") as f:
        return {r["staged"]: int(r["frames"]) for r in csv.DictReader(f, delimiter="\t") if r["frames"].isdigit()}


def link_subset(mocap: Path, dest: Path, files) -> list[Path]:
    """Symlink ``files`` (and their ASFs) under ``dest``, keeping one folder per source folder."""
    out = []
    for rel, asf in files:
        for r in (rel, asf):
            if r is None:
                continue
            target = dest / r.replace("/", "__", r.count("/") - 1)
            target.parent.mkdir(parents=True, exist_ok=True)
            if not target.exists():
                target.symlink_to(mocap / r)
        out.append(dest / rel.replace("/", "__", rel.count("/") - 1))
    return out


def info_json(db: Path, capsys) -> dict:
    capsys.readouterr()
    assert main(["info", "--db", str(db), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture
def subset(mocap, tmp_path):
    return link_subset(mocap, tmp_path / "subset", SUBSET)


def test_import_subset_summary_info_and_rerun(mocap, subset, tmp_path, capsys):
    db = tmp_path / "lib.sqlite"
    assert main(["import", str(tmp_path / "subset"), "--db", str(db), "--jobs", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "5 files: 5 imported, 0 skipped as already present, 0 failed" in out
    frames = manifest_frames(mocap)
    expected_frames = sum(frames[rel] for rel, _ in SUBSET)
    for path in subset:  # one line per source: frames, snapshots, ratio
        line = next(l for l in out.splitlines() if l.endswith(str(path)))
        n_frames, n_snaps, ratio = line.split()[:3]
        assert int(n_frames) / int(n_snaps) == pytest.approx(float(ratio[:-1]), abs=0.051)

    # CMU data imported: the acknowledgement its terms ask for.
    assert "CMU motion capture (3 files; do not redistribute the data): The data used in this project was obtained from mocap.cs.cmu.edu" in out
    assert "NSF EIA-0196217" in out

    info = info_json(db, capsys)
    assert (info["clips"], info["sources"], info["frames"]) == (5, 5, expected_frames)
    assert info["source_formats"] == {"amc": 2, "bvh": 3} and info["sources_with_licence_note"] == 3
    assert isinstance(info["snapshots"], int) and 5 <= info["snapshots"] < expected_frames
    assert info["clips_user"] == 5 and info["clips_starter"] == 0

    # The human-readable form says the same.
    assert main(["info", "--db", str(db)]) == 0
    text = capsys.readouterr().out
    assert f"clips      5 " in text and f"frames     {expected_frames:,}" in text
    assert "3 sources are CMU motion capture" in text

    from sketchanim.storage.db import Database

    with Database.open(db) as d:
        by_name = {Path(s["path"]).name: s for s in d.sources()}
    amc = by_name["02_01.amc"]
    assert amc["asf_path"].endswith("02.asf") and len(amc["asf_sha256"]) == 64 and amc["format"] == "amc"
    assert amc["licence"] == CMU_LICENCE and by_name["jumping_jacks.bvh"]["licence"] == CMU_LICENCE
    assert by_name["angry_13_000.bvh"]["licence"] is None

    assert main(["import", str(tmp_path / "subset"), "--db", str(db), "--jobs", "1", "--no-progress"]) == 0
    assert "0 imported, 5 skipped as already present, 0 failed" in capsys.readouterr().out
    assert info_json(db, capsys)["clips"] == 5


def test_bad_files_are_listed_and_the_rest_imported(mocap, subset, tmp_path, capsys):
    folder = tmp_path / "subset"
    good = (mocap / "bvh-other/xia-style-via-deep-motion-editing/neutral_01_000.bvh").read_bytes()
    (folder / "truncated.bvh").write_bytes(good[: len(good) // 10])
    (folder / "garbage.bvh").write_bytes(bytes(range(256)) * 20)
    link_subset(mocap, folder, [("bvh-other/truebones-via-ganimator/Crab-dance-long.bvh", None)])
    db = tmp_path / "lib.sqlite"
    assert main(["import", str(folder), "--db", str(db), "--jobs", "1", "--no-progress"]) == 1
    out = capsys.readouterr().out
    assert "8 files: 5 imported, 0 skipped as already present, 3 failed" in out
    failed = out.split("failed (3):\n")[1].splitlines()[:3]
    assert any("truncated.bvh" in l and "line" in l for l in failed), failed
    assert any("garbage.bvh" in l and "not a BVH file" in l for l in failed), failed
    assert any("Crab-dance-long.bvh" in l and "canonical skeleton" in l for l in failed), failed
    assert info_json(db, capsys)["clips"] == 5


def test_usage_errors(tmp_path, capsys):
    db = tmp_path / "lib.sqlite"
    assert main(["import", str(tmp_path / "nope"), "--db", str(db)]) == 2
    assert "nope: no such file or folder" in capsys.readouterr().err
    assert not db.exists()
    assert main(["info", "--db", str(db)]) == 1
    assert "no database here" in capsys.readouterr().err


def _run_import(folder: Path, db: Path, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "sketchanim", "import", str(folder), "--db", str(db), "--jobs", "1", "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _counts(db: Path) -> tuple:
    con = sqlite3.connect(db)
    try:
        return tuple(con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in ("sources", "clips", "snapshots", "clip_arrays"))
    finally:
        con.close()


def test_kill_9_mid_import_then_rerun_finishes(mocap, tmp_path):
    # Nine of the larger files (about 0.2 s each to load), so that the kill lands mid-way.
    files = [(f"cmu-iclone/{p.name}", None) for p in sorted((mocap / "cmu-iclone").glob("*.bvh"))[:9]]
    folder = tmp_path / "big"
    link_subset(mocap, folder, files)

    reference = tmp_path / "reference.sqlite"
    proc = _run_import(folder, reference)
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    expected = _counts(reference)
    assert expected[0] == 9

    db = tmp_path / "killed.sqlite"
    proc = _run_import(folder, db)
    committed = 0
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if db.exists():
            try:
                committed = _counts(db)[0]
            except sqlite3.DatabaseError:  # tables not created yet
                committed = 0
        if committed >= 3:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the import finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    # Every committed source is whole: its clip, its four arrays and its snapshots.
    sources, clips, snaps, arrays = _counts(db)
    assert 3 <= sources < 9 and clips == sources and arrays == 4 * clips
    assert snaps == con.execute("SELECT COALESCE(SUM(n_snapshots), 0) FROM clips").fetchone()[0]
    con.close()

    proc = _run_import(folder, db)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"{9 - sources} imported, {sources} skipped as already present, 0 failed" in out
    assert _counts(db) == expected
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
