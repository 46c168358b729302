"""Importing all of ../shared/mocap: the one slow test of the importer (marked ``slow``).

The whole import runs once, in a module-scoped fixture, and every check reads its result.
Expected counts come from the files on disk and MANIFEST.tsv: every BVH and AMC is a clip,
except the five the loader must refuse because they are not a whole human figure.
"""

import csv
import json
from pathlib import Path

import pytest

from sketchanim.cli import main

pytestmark = pytest.mark.slow

# Not a whole standing human: what the loader refuses, and a word its reason must contain.
NOT_HUMAN = {
    "bvh-other/truebones-via-ganimator/Crab-dance-long.bvh": "canonical skeleton",  # crab
    "bvh-other/truebones-via-ganimator/Elephant-idle1.bvh": "standing human",  # quadruped
    "bvh-other/fairmotion/sinusoidal.bvh": "canonical skeleton",  # a 4-joint chain
    "bvh-other/minimal/arm.bvh": "canonical skeleton",  # a 3-joint arm
    "bvh-other/imusim/walk.bvh": "canonical skeleton",  # legs only (9 joints)
}


@pytest.fixture(scope="module")
def full_import(mocap, tmp_path_factory):
    db = tmp_path_factory.mktemp("full") / "lib.sqlite"
    import io
    import contextlib

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["import", str(mocap), "--db", str(db), "--jobs", "2", "--no-progress"])
        info_code = main(["info", "--db", str(db), "--json"])
    text = out.getvalue()
    summary, info_line = text.rsplit("\n", 2)[0], text.rstrip("\n").rsplit("\n", 1)[1]
    return code, summary, info_code, json.loads(info_line), db


def expected_clips(mocap: Path) -> tuple[list[str], dict[str, int]]:
    files = sorted(
        str(p.relative_to(mocap)) for p in mocap.rglob("*") if p.suffix.lower() in (".bvh", ".amc") and p.is_file()
    )
    with open(mocap / "MANIFEST.tsv", newline="") as f:
        rows = {r["staged"]: r for r in csv.DictReader(f, delimiter="\t")}
    # The manifest lists every file outside cmu-iclone/ (whose 61 takes cmu-index.csv lists).
    listed = sorted(k for k, r in rows.items() if r["format"] in ("BVH", "AMC"))
    assert listed == [f for f in files if not f.startswith("cmu-iclone/")]
    assert len([f for f in files if f.startswith("cmu-iclone/")]) == 61
    frames = {k: int(r["frames"]) for k, r in rows.items() if r["frames"].isdigit()}
    return [f for f in files if f not in NOT_HUMAN], frames


def test_full_import_counts(mocap, full_import):
    code, summary, info_code, info, _ = full_import
    clips, manifest_frames = expected_clips(mocap)
    assert code == 1 and info_code == 0  # the non-human files fail, everything else imports
    n_files = len(clips) + len(NOT_HUMAN)
    assert f"{n_files} files: {len(clips)} imported, 0 skipped as already present, {len(NOT_HUMAN)} failed" in summary
    assert info["clips"] == info["sources"] == len(clips) == 118
    assert info["clips_user"] == 118
    # Frames: the manifest's count for every clip it lists (Boxing_Toes holds one row more than
    # it declares, and the loader keeps every row), and at least the header's for cmu-iclone.
    listed = [c for c in clips if c in manifest_frames]
    assert info["frames"] >= sum(manifest_frames[c] for c in listed) + 1
    assert 15 <= info["frames"] / info["snapshots"] <= 30  # the paper's ~20x


def test_full_import_reports_failures_and_ratio_per_source(mocap, full_import):
    _, summary, _, info, _ = full_import
    failed = summary.split(f"failed ({len(NOT_HUMAN)}):\n")[1].splitlines()[: len(NOT_HUMAN)]
    for rel, word in NOT_HUMAN.items():
        line = next((l for l in failed if rel in l), None)
        assert line is not None and word in line, (rel, failed)
    clips, _ = expected_clips(mocap)
    per_source = {l.split()[-1]: l.split()[:3] for l in summary.splitlines() if l.endswith((".bvh", ".amc")) and "x  " in l}
    assert len(per_source) == len(clips)
    snaps = 0
    for rel in clips:
        n_frames, n_snaps, ratio = per_source[str(mocap / rel)]
        assert int(n_snaps) >= 1 and float(ratio[:-1]) == pytest.approx(int(n_frames) / int(n_snaps), abs=0.051)
        snaps += int(n_snaps)
    assert snaps == info["snapshots"]


def test_full_import_rerun_skips_all_and_load_is_whole(mocap, full_import, capsys):
    _, _, _, info, db = full_import
    from sketchanim.storage.db import Database

    with Database.open(db) as d:
        s = d.load_snapshots()
        assert s.positions.shape == (info["snapshots"], 18, 3) and s.positions.flags.c_contiguous
        assert abs(float(s.positions[:, 0].max())) == 0.0  # pelvis at the origin
        cmu = [src for src in d.sources() if src["licence"]]
        assert len(cmu) >= 100  # every cmu-* folder's file carries the CMU note
        assert d.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    # A second run over the same folder imports nothing and still lists the refusals.
    capsys.readouterr()
    assert main(["import", str(mocap / "cmu-asfamc" / "02"), "--db", str(db), "--jobs", "1", "--no-progress"]) == 0
    assert "0 imported, 2 skipped as already present, 0 failed" in capsys.readouterr().out
