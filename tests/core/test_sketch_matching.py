"""Matching from synthetic pen sketches (a small, fixed-seed version of bench/sketch_matching.py).

The bench queries 400 random frames of all cmu-iclone takes and asks pose hit@1 from
reconstructed sketches >= 0.90 x pose hit@1 from the exact 2D poses at 2 % jitter. Here 30
queries on a 10-take database must meet a looser bound, so that a regression in the generator,
the reconstruction or their hand-over to the matcher shows without a long test.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core import match as M

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import _devdata  # noqa: E402
import sketch_matching  # noqa: E402

TAKES = ("001_01", "002_01", "002_05", "003_01", "005_01", "005_10", "006_01", "006_08", "007_01", "007_05")


@pytest.fixture(scope="module")
def db(mocap):
    from sketchanim.storage.loader import load_clip

    paths = [mocap / "cmu-iclone" / f"{t}.bvh" for t in TAKES]
    paths = [p for p in paths if p.is_file()]
    if len(paths) < 8:
        pytest.skip("cmu-iclone takes not found")
    full, fps, pos, cid, frm = [], [], [], [], []
    for k, p in enumerate(paths):
        clip = load_clip(p)
        world = np.asarray(clip.positions, np.float64)[1:]  # frame 0 is the prepended T-pose
        n, _ = _devdata.normalise(world, _devdata.stature(world))
        full.append(n)
        fps.append(float(clip.fps))
        idx = np.arange(0, len(n), 4)
        pos.append(n[idx]); cid.append(np.full(len(idx), k)); frm.append(idx)
    fps = np.array(fps)
    cid = np.concatenate(cid)
    index = M.SnapshotIndex.build(np.concatenate(pos), cid, np.concatenate(frm), fps[cid])
    return full, fps, index


def test_sketch_queries_match_nearly_as_well_as_jittered_exact_poses(db):
    full, fps, index = db
    r = sketch_matching.run(full, fps, index, n=30, seed=3, jitter=0.02)
    h = {k: v.mean(0) for k, v in r["hits"].items()}
    assert not r["failures"]
    assert h["c"][2] >= 0.9  # exact projections: the protocol itself works
    assert h["a"][2] >= 0.7
    # the goal is 0.90 x (a) on 400 queries; 30 queries carry about +-0.07 of noise
    assert h["b"][2] >= 0.8 * h["a"][2]
    assert h["b"][3] >= 0.9  # pose hit@10
    rec = r["rec_err"]
    assert np.median(rec) <= 0.02  # reconstruction: median 2D joint error, figure heights
