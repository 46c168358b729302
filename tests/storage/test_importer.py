"""The importer (storage/importer.py) with an injected loader: synthetic "files" whose text
names a seed and a frame count, so that these tests need neither real data nor the parsers."""

import os
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import Motion, canonical_skeleton, world_positions
from sketchanim.storage import importer
from sketchanim.storage.db import Database


def fake_load(path):
    """``seed N frames M`` -> a random-walk clip; anything else is a bad file (ValueError)."""
    words = Path(path).read_text().split()
    if len(words) != 4 or words[0] != "seed" or words[2] != "frames":
        raise ValueError(f"{path}: line 1: not a synthetic clip")
    seed, n = int(words[1]), int(words[3])
    rng = np.random.default_rng(seed)
    rot = quat.from_rotvec(np.cumsum(rng.normal(0.0, 0.03, (n, 18, 3)), axis=0))
    root = np.cumsum(rng.normal(0.0, 0.01, (n, 3)), axis=0) + [0.0, 0.95, 0.0]
    m = Motion(canonical_skeleton(), rot, root, 60.0)
    return CanonicalClip(world_positions(m), 60.0, str(path), Path(path).suffix[1:], m, {"pelvis": "Hips"})


def exploding_load(path):
    raise RuntimeError("boom")


def crashing_load(path):
    """Like fake_load, but a file saying "crash" kills its worker process outright."""
    if Path(path).read_text().strip() == "crash":
        os._exit(3)
    return fake_load(path)


def make_tree(root: Path, n=6, frames=150):
    (root / "a" / "b").mkdir(parents=True)
    paths = []
    for i in range(n):
        folder = root / ("a" if i % 2 else "a/b")
        p = folder / f"take_{i:02d}.{'amc' if i % 3 == 0 else 'bvh'}"
        p.write_text(f"seed {i} frames {frames + 10 * i}\n")
        paths.append(p)
    (root / "a" / "01.asf").write_text("skeleton")  # found in a folder: silently not a clip
    (root / "a" / "notes.txt").write_text("ignored")
    (root / "a" / "._take_01.bvh").write_text("macOS fork")  # hidden: not motion
    (root / ".trash").mkdir()
    (root / ".trash" / "old.bvh").write_text("seed 1 frames 10")
    return paths


@pytest.fixture
def db(tmp_path):
    with Database.open(tmp_path / "lib.sqlite") as d:
        yield d


def test_discover_walks_folders_and_rejects_missing_paths(tmp_path):
    paths = make_tree(tmp_path / "data")
    items, notes = importer.discover([tmp_path / "data", paths[0]])
    assert sorted(i.path for i in items) == sorted(str(p) for p in paths)  # the repeat counted once
    assert {i.kind for i in items} == {"bvh", "amc"}
    assert notes == []
    _, notes = importer.discover([tmp_path / "data" / "a" / "01.asf"])
    assert "skeleton, not a clip" in notes[0]
    with pytest.raises(importer.ImportUsageError, match="nope: no such file"):
        importer.discover([tmp_path / "nope"])


def test_import_then_rerun_skips_everything(db, tmp_path):
    paths = make_tree(tmp_path / "data")
    seen = []
    report = importer.import_paths(db, [tmp_path / "data"], load=fake_load, on_outcome=seen.append)
    assert len(report.imported) == 6 and not report.failed and report.ok
    assert [o.path for o in seen] == [o.path for o in report.outcomes]
    frames = sum(150 + 10 * i for i in range(6))
    info = db.info()
    assert (info["clips"], info["sources"], info["frames"]) == (6, 6, frames)
    assert info["snapshots"] == report.snapshots == sum(o.n_snapshots for o in report.imported)
    assert all(o.ratio and o.ratio > 1 for o in report.imported)
    assert len(db.load_snapshots()) == info["snapshots"]
    assert report.bytes_read == sum(p.stat().st_size for p in paths)

    again = importer.import_paths(db, [tmp_path / "data"], load=fake_load)
    assert len(again.present) == 6 and not again.imported and again.ok
    assert db.info()["clips"] == 6


def test_bad_file_is_reported_and_the_rest_imported(db, tmp_path):
    make_tree(tmp_path / "data", n=4)
    bad = tmp_path / "data" / "a" / "broken.bvh"
    bad.write_text("HIERARCHY garbage")
    report = importer.import_paths(db, [tmp_path / "data"], load=fake_load)
    assert len(report.imported) == 4 and not report.ok
    [failed] = report.failed
    assert failed.path == str(bad) and "broken.bvh: line 1: not a synthetic clip" in failed.reason
    assert db.count("clips") == 4
    # An unexpected exception in the loader is contained the same way.
    other = tmp_path / "x.bvh"
    other.write_text("seed 1 frames 10")
    report = importer.import_paths(db, [other], load=exploding_load)
    assert report.failed[0].reason == f"{other}: unexpected RuntimeError: boom"


def test_explicit_unknown_suffix_fails_with_reason(db, tmp_path):
    p = tmp_path / "motion.fbx"
    p.write_text("seed 1 frames 10")
    report = importer.import_paths(db, [p], load=fake_load)
    assert report.failed[0].reason == f"{p}: not a BVH or AMC file"


def test_same_content_twice_in_one_run(db, tmp_path):
    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    a.write_text("seed 3 frames 40")
    b.write_text("seed 3 frames 40")
    report = importer.import_paths(db, [a, b], load=fake_load)
    assert report.imported[0].path == str(a)
    assert report.present[0].path == str(b) and report.present[0].reason == f"same content as {a}"
    assert db.count("sources") == 1


def test_two_workers_same_database_and_a_dying_worker_fails_its_file_only(tmp_path):
    make_tree(tmp_path / "data", n=4)

    def content(d, skip=()):
        clips = [c for c in d.clips() if Path(c.source).name not in skip]
        s = d.load_snapshots()
        keep = np.isin(s.clip_ids, [c.id for c in clips])
        return sorted((c.source, c.n_frames, c.n_snapshots) for c in clips), float(s.positions[keep].sum())

    with Database.open(tmp_path / "j1.sqlite") as d:
        assert len(importer.import_paths(d, [tmp_path / "data"], jobs=1, load=fake_load).imported) == 4
        one = content(d)
    # A worker dying (os._exit) fails that file only; the rest import in the same run.
    (tmp_path / "data" / "a" / "00_crash.bvh").write_text("crash")
    (tmp_path / "data" / "a" / "01_fine.bvh").write_text("seed 77 frames 50")
    with Database.open(tmp_path / "j2.sqlite") as d:
        report = importer.import_paths(d, [tmp_path / "data"], jobs=2, load=crashing_load)
        [failed] = report.failed
        assert failed.path.endswith("00_crash.bvh") and "worker process loading it died" in failed.reason
        assert len(report.imported) == 5 and d.count("clips") == 5
        two = content(d, skip=("01_fine.bvh",))
    assert one[0] == two[0]
    assert one[1] == pytest.approx(two[1], rel=1e-6)


def test_on_outcome_raising_cancels_after_the_committed_file(db, tmp_path):
    make_tree(tmp_path / "data", n=5)

    class Stop(Exception):
        pass

    def stop_after_two(o):
        if len(seen) == 1:
            raise Stop
        seen.append(o)

    seen = []
    with pytest.raises(Stop):
        importer.import_paths(db, [tmp_path / "data"], load=fake_load, on_outcome=stop_after_two)
    assert db.count("clips") == 2  # the second file was committed before it was reported
    report = importer.import_paths(db, [tmp_path / "data"], load=fake_load)
    assert (len(report.present), len(report.imported)) == (2, 3)


def test_licence_note_for_cmu_looking_sources():
    assert importer.licence_for("/data/cmu-asfamc/01/01_01.amc") == importer.CMU_LICENCE
    assert importer.licence_for("/x/02_01.bvh") == importer.CMU_LICENCE
    assert importer.licence_for("/x/take.bvh", {"l_hip": "LHipJoint", "spine_lower": "LowerBack"}) == importer.CMU_LICENCE
    assert importer.licence_for("/x/mixamo_walk.bvh", {"pelvis": "mixamorig:Hips"}) is None
    assert "NSF EIA-0196217" in importer.CMU_LICENCE and "do not redistribute" in importer.CMU_LICENCE
