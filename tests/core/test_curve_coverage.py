"""The curve search (Eq. 5) refines the gaps between snapshots as the pose search does.

A clip indexed with snapshots 150 frames (1.25 s) apart: the frame a sketch is drawn from lies
in the middle of a gap, 75 frames from both snapshots, beyond the +-0.5 s (60 frame) windows
around them. The covered refinement (``SearchPlan.refine_margin``) searches the whole gap.
"""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core import camera as cam
from sketchanim.core import curves as cv
from sketchanim.core import match as M
from sketchanim.core import rerank as rr
from sketchanim.core import sketch as sk
from sketchanim.core import snapshots as snap
from sketchanim.core.pose2d import from_points
from sketchanim.core.skeleton import CANONICAL_INDEX

FPS = 120.0
SPARSE = np.array([0, 150, 300, 450])  # the source clip's snapshot frames
WINDOWS = M.SearchPlan(refine_margin=None)


@pytest.fixture(scope="module")
def library(mocap):
    from sketchanim.storage.loader import load_clip

    worlds = {2: np.asarray(load_clip(mocap / "cmu-asfamc" / "02" / "02_01.amc").positions, np.float64),
              5: np.asarray(load_clip(mocap / "cmu-asfamc" / "16" / "16_15.amc").positions, np.float64)}
    chosen = {2: snap.select_frames(positions=worlds[2]), 5: SPARSE}
    pos, cid, fr = [], [], []
    for c, W in worlds.items():
        body, _, _ = snap.normalise(W, chosen[c], snap.stature(positions=W))
        pos.append(body), cid.append(np.full(len(chosen[c]), c)), fr.append(chosen[c])
    idx = M.SnapshotIndex.build(np.concatenate(pos), np.concatenate(cid), np.concatenate(fr), FPS)
    body = {c: snap.normalise(W, np.arange(len(W)), snap.stature(positions=W))[0] for c, W in worlds.items()}
    return worlds, body, idx


def _sketch_of(W, f, az, el, joint="r_hand"):
    """A pose and a motion curve of ``joint`` drawn exactly from frame ``f`` of ``W``."""
    pose_px = cam.project(snap.normalise(W, [f], snap.stature(positions=W))[0][0], az, el) * 400.0 + 500.0
    traj = cv.project_trajectory(cv.body_window(W, f, FPS), CANONICAL_INDEX[joint], az, el) * 400.0 + 500.0
    return from_points(pose_px), sk.motion_curve(traj, pose_px, np.ones(18, bool), joint=joint)


@pytest.mark.parametrize("f, az_deg", [(225, 80.0), (375, -40.0)])
def test_the_source_frame_in_an_unwindowed_gap_comes_back_first(library, f, az_deg):
    worlds, body, idx = library
    pose, mc = _sketch_of(worlds[5], f, np.radians(az_deg), np.radians(10.0))
    kw = dict(world=lambda c: worlds[int(c)], fps=FPS, motion=[mc], frames=lambda c: body[int(c)])
    lo, hi = SPARSE[SPARSE < f].max() + 60, SPARSE[SPARSE > f].min() - 60  # beyond every window

    # the windows never reach the frame: no result of the source clip lies between them
    for w in (0.0, rr.DEFAULT_W):
        old = rr.search_curves(idx, pose, 10, w=w, plan=WINDOWS, **kw)
        inside = (old.clip_id == 5) & (old.frame > lo) & (old.frame < hi)
        assert not inside.any(), (w, old.frame.tolist())

    # the covered gaps hold it: first at w = 0, as the plain pose search finds it ...
    m0 = rr.search_curves(idx, pose, 10, w=0.0, **kw)
    assert int(m0.clip_id[0]) == 5 and abs(int(m0.frame[0]) - f) <= 2 and m0.snapshot[0] in np.flatnonzero(
        idx.clip_ids == 5)
    assert m0.score[0] > 0.999 and m0.score[1] < m0.score[0]
    plain = M.search(idx, pose, 10, frames=lambda c: body[int(c)], fps=FPS, fit_beta=0)
    assert m0.frame.tolist() == plain.frame.tolist() and m0.clip_id.tolist() == plain.clip_id.tolist()
    np.testing.assert_allclose(m0.score, plain.score, atol=1e-6)

    # ... and first with the true curve, ahead of every other moment
    m = rr.search_curves(idx, pose, 10, **kw)
    assert int(m.clip_id[0]) == 5 and abs(int(m.frame[0]) - f) <= 2, list(zip(m.clip_id, m.frame, m.score))
    assert m.score[0] > 0.94 and m.score[0] - m.score[1] > 0.01
