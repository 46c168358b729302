"""Multi-pose queries (Eq. 6) on a real dance take, and the query command with curves / pose lists."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sketchanim.core import camera as cam
from sketchanim.core import match as M
from sketchanim.core import multipose as mp
from sketchanim.core import snapshots as snap
from sketchanim.core.pose2d import from_points

FPS = 120.0
PX, OFF = 400.0, 500.0
P_FRAME, Q_FRAME = 240, 420  # 2.0 s and 3.5 s into CMU 05_10 (modern dance)


@pytest.fixture(scope="session")
def dance(mocap):
    from sketchanim.storage.loader import load_clip

    return np.asarray(load_clip(mocap / "cmu-asfamc" / "05" / "05_10.amc").positions, np.float64)


def _pose(W, f, az_deg=30.0, el_deg=10.0, time=None):
    body, _, _ = snap.normalise(W, [f], snap.stature(positions=W))
    return from_points(cam.project(body[0], np.radians(az_deg), np.radians(el_deg)) * PX + OFF, time=time)


@pytest.fixture(scope="session")
def takes(dance):
    """The full take, its first 2.5 s (only the first pose) and the rest from 3.0 s (only the second)."""
    worlds = {1: dance, 2: dance[:300].copy(), 3: dance[360:].copy()}
    pos, cid, fr = [], [], []
    for c, W in worlds.items():
        f = snap.select_frames(positions=W)
        body, _, _ = snap.normalise(W, f, snap.stature(positions=W))
        pos.append(body), cid.append(np.full(len(f), c)), fr.append(f)
    idx = M.SnapshotIndex.build(np.concatenate(pos), np.concatenate(cid), np.concatenate(fr), FPS)
    return worlds, idx


def test_two_poses_1_5_s_apart_rank_their_take_first(dance, takes):
    worlds, idx = takes
    items = [mp.PoseItem(_pose(dance, P_FRAME), 0.0), mp.PoseItem(_pose(dance, Q_FRAME, az_deg=50), 1.5)]
    res = mp.search_multipose(idx, items, 5, world=lambda c: worlds[int(c)], fps=FPS)
    m = res.matches
    assert int(m.clip_id[0]) == 1
    assert abs(int(m.frame[0]) - P_FRAME) <= 3          # the anchor: where the first pose is
    assert abs(int(res.pose_frame[0, 1]) - Q_FRAME) <= 3  # the second pose 1.5 s later
    assert m.score[0] > 0.97
    # takes holding only one of the two poses fall well behind (pose scores of unrelated
    # poses are 0.7-0.95, not 0: the angle error is normalised by pi)
    for c in (2, 3):
        best = m.score[m.clip_id == c]
        assert len(best) == 0 or best.max() < m.score[0] - 0.05
    rec = res.records()[0]
    assert rec["clip_id"] == 1 and len(rec["poses"]) == 2
    assert rec["poses"][1]["weight"] > 0.95


def test_single_pose_queries_cannot_tell_the_takes_apart(dance, takes):
    worlds, idx = takes
    res = mp.search_multipose(idx, [mp.PoseItem(_pose(dance, P_FRAME), 0.0)], 5,
                              world=lambda c: worlds[int(c)], fps=FPS)
    top: dict[int, float] = {}
    for c, s in zip(res.matches.clip_id, res.matches.score):
        top[int(c)] = max(top.get(int(c), 0.0), float(s))
    # the full take and its first part hold the same frame: equal scores
    assert top[1] == pytest.approx(top[2], abs=1e-6)
    assert top[1] > 0.99


def test_timing_is_weighted_by_the_gaussian(dance, takes):
    worlds, idx = takes
    kw = dict(world=lambda c: worlds[int(c)], fps=FPS)
    p, q = _pose(dance, P_FRAME), _pose(dance, Q_FRAME, az_deg=50)
    on = mp.search_multipose(idx, [mp.PoseItem(p, 0.0), mp.PoseItem(q, 1.5)], 3, **kw)
    late = mp.search_multipose(idx, [mp.PoseItem(p, 0.0), mp.PoseItem(q, 1.8)], 3, **kw)
    i_on = int(np.flatnonzero(on.matches.clip_id == 1)[0])
    i_late = int(np.flatnonzero(late.matches.clip_id == 1)[0])
    # asked 0.3 s late (one sigma): the second pose is still found, the score is lower (the
    # anchor moves to split the difference, the first pose then sits off its best frame)
    assert late.matches.score[i_late] < on.matches.score[i_on] - 0.005
    assert abs(int(late.pose_frame[i_late, 1]) - Q_FRAME) <= 0.3 * FPS
    assert mp.gaussian(mp.SIGMA_S) == pytest.approx(np.exp(-0.5))
    with pytest.raises(mp.MultiPoseError):
        mp.search_multipose(idx, [], 3, **kw)


def test_anchor_strategy_agrees_with_searching_every_pose(dance, takes):
    """The default strategy searches one pose over the index and the others only where its
    candidates expect them: the same best window, frames and score as searching every pose."""
    worlds, idx = takes
    kw = dict(world=lambda c: worlds[int(c)], fps=FPS)
    for times, azs in (((0.0, 1.5), (30, 50)), ((0.0, 0.75, 1.5), (30, 40, 50))):
        frames = [P_FRAME + int(round(t * FPS)) for t in times]
        items = [mp.PoseItem(_pose(dance, f, az_deg=a), t) for f, a, t in zip(frames, azs, times)]
        a = mp.search_multipose(idx, items, 5, **kw)
        b = mp.search_multipose(idx, items, 5, strategy="every_pose", **kw)
        assert int(a.matches.clip_id[0]) == int(b.matches.clip_id[0]) == 1
        assert np.array_equal(a.pose_frame[0], b.pose_frame[0])
        assert a.matches.score[0] == pytest.approx(b.matches.score[0], abs=1e-9)
        assert np.all(np.abs(a.pose_frame[0] - frames) <= 3)
    with pytest.raises(mp.MultiPoseError, match="strategy"):
        mp.search_multipose(idx, items, 3, strategy="bogus", **kw)


def test_timeline_thins_snapshots_per_clip(takes):
    _, idx = takes
    keys, ids = mp._timeline(idx, 0.25)
    assert np.all(np.diff(keys) > 0)
    c, t = idx.clip_ids[ids], idx.times[ids]
    for cl in np.unique(c):
        b = np.floor(t[c == cl] / 0.25)
        assert np.all(np.diff(b) >= 1)  # one per quarter second at most
        # and every quarter second holding a snapshot is represented
        assert set(b) == set(np.floor(idx.times[idx.clip_ids == cl] / 0.25))


# --------------------------------------------------------------------------- the command line


@pytest.fixture(scope="session")
def small_db(mocap, tmp_path_factory):
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    path = tmp_path_factory.mktemp("mpdb") / "lib.sqlite"
    files = [mocap / "cmu-asfamc" / "05" / "05_10.amc", mocap / "cmu-asfamc" / "02" / "02_01.amc",
             mocap / "cmu-asfamc" / "16" / "16_15.amc"]
    with Database.open(path) as db:
        rep = import_paths(db, files)
        assert len(rep.imported) == 3
        ids = {c.source.rsplit("/", 1)[-1]: c.id for c in db.clips()}
        world = {k: np.asarray(db.clip_positions(v), np.float64) for k, v in ids.items()}
    return path, ids, world


def _strokes_doc(W, f, az_deg, el_deg, time=None, curve_joint=None):
    """A sketchanim.sketch/1 document drawn through the joints of frame f (plus a motion curve)."""
    from sketchanim.core import curves as cv
    from sketchanim.core.skeleton import CANONICAL_INDEX as CI

    body, _, _ = snap.normalise(W, [f], snap.stature(positions=W))
    az, el = np.radians(az_deg), np.radians(el_deg)
    p = cam.project(body[0], az, el) * PX + OFF
    J = lambda n: p[CI[n]].tolist()  # noqa: E731

    def stroke(role, names, **kw):
        pts = []
        for a, b in zip(names[:-1], names[1:]):
            for t in np.linspace(0, 1, 12, endpoint=False):
                pts.append([*(np.array(J(a)) * (1 - t) + np.array(J(b)) * t).tolist(), 0.0, 1.0])
        pts.append([*J(names[-1]), 0.0, 1.0])
        return {"role": role, "points": pts, **kw}

    hc = np.array(J("head"))
    head = [[*(hc + 12 * np.array([np.cos(a), np.sin(a)])).tolist(), 0.0, 1.0] for a in np.linspace(0, 2 * np.pi, 24)]
    strokes = [stroke("spine", ["pelvis", "spine_lower", "spine_upper", "collar"]),
               {"role": "head", "points": head},
               stroke("arm", ["l_shoulder", "l_elbow", "l_hand"]), stroke("arm", ["r_shoulder", "r_elbow", "r_hand"]),
               stroke("leg", ["l_hip", "l_knee", "l_foot"]), stroke("leg", ["r_hip", "r_knee", "r_foot"])]
    if curve_joint:
        bw = cv.body_window(W, f, FPS)
        xy = cv.project_trajectory(bw, CI[curve_joint], az, el) * PX + OFF
        strokes.append({"role": "motion", "joint": curve_joint,
                        "points": [[float(x), float(y), 0.0, 1.0] for x, y in xy]})
    doc = {"format": "sketchanim.sketch/1", "canvas": [1200, 900], "strokes": strokes}
    if time is not None:
        doc["time"] = time
    return doc


def _query(tmp_path, doc, db, top=5):
    from sketchanim import cli

    f = tmp_path / "q.json"
    f.write_text(json.dumps(doc))
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["query", "--db", str(db), "--sketch", str(f), "--top", str(top), "--json"])
    assert rc == 0
    return [json.loads(line) for line in buf.getvalue().splitlines() if line.strip()]


def test_cli_sketch_with_a_motion_curve(small_db, tmp_path):
    path, ids, world = small_db
    W = world["02_01.amc"]
    doc = _strokes_doc(W, 190, 80, 10, curve_joint="r_hand")
    out = _query(tmp_path, doc, path)
    assert len(out) == 1 and out[0]["format"] == "sketchanim.matches/1"
    r0 = out[0]["results"][0]
    assert r0["clip_id"] == ids["02_01.amc"] and r0["source"].endswith("02_01.amc")
    assert out[0]["curves"] == {"motion": 1, "rotation": 0}
    # the same sketch without its curve: the curve only adds to the walk's lead
    plain = _query(tmp_path, {**doc, "strokes": doc["strokes"][:6]}, path)
    assert "curves" not in plain[0]
    assert plain[0]["results"][0]["clip_id"] == ids["02_01.amc"]


def test_cli_list_of_timed_sketches_is_a_multipose_query(small_db, tmp_path):
    path, ids, world = small_db
    W = world["05_10.amc"]
    docs = [_strokes_doc(W, P_FRAME, 30, 10, time=2.0), _strokes_doc(W, Q_FRAME, 50, 10, time=3.5)]
    out = _query(tmp_path, docs, path)
    assert len(out) == 1
    r0 = out[0]["results"][0]
    assert r0["clip_id"] == ids["05_10.amc"]
    # drawn strokes are rounder than the truth: within 0.2 s of the frames drawn
    assert abs(r0["frame"] - P_FRAME) <= 24 and abs(r0["poses"][1]["frame"] - Q_FRAME) <= 24
    assert abs((r0["poses"][1]["frame"] - r0["frame"]) / 120.0 - 1.5) < 0.3
    assert out[0]["poses"] == 2


def test_library_query_with_curves(small_db):
    from sketchanim.core import sketch as sk
    from sketchanim.storage.library import Library

    path, ids, world = small_db
    doc = _strokes_doc(world["02_01.amc"], 190, 80, 10, curve_joint="r_hand")
    sp = sk.reconstruct([(s["role"], s["points"]) + ((s["joint"],) if "joint" in s else ()) for s in doc["strokes"]])
    lib = Library(path)
    try:
        plain = lib.query(sp.to_pose2d(), 5)
        with_c = lib.query(sp.to_pose2d(), 5, curves=(sp.motion_curves, sp.rotation_curves))
        same = lib.query(sp.to_pose2d(), 5, curves=((), ()))
    finally:
        lib.close()
    assert [r.record() for r in same.results] == [r.record() for r in plain.results]
    assert with_c.results[0].clip_id == ids["02_01.amc"]
    # Eq. 5 lowers scores without a matching curve by w = 0.25: the walk's lead grows
    lead = lambda o: o.results[0].score - max((r.score for r in o.results if r.clip_id != ids["02_01.amc"]), default=0)  # noqa: E731
    assert lead(with_c) > lead(plain)


def test_ranges_and_anchor_scores_equal_their_plain_definitions():
    # the vectorised helpers of the anchor stage against loops that say what they compute
    rng = np.random.default_rng(5)
    for _ in range(60):
        n = int(rng.integers(0, 60))
        lo = rng.integers(0, 300, n)
        hi = np.maximum(0, lo + rng.integers(-3, 25, n))
        want = sorted({v for a, b in zip(lo, hi) for v in range(a, b)})
        assert mp._ranges(lo, hi).tolist() == want
        keys = np.sort(rng.uniform(0, 20, int(rng.integers(1, 200))))
        scores = rng.uniform(-0.2, 1.0, len(keys))
        anchors = rng.uniform(-2, 22, int(rng.integers(0, 40)))
        sigma, d = 0.3, 0.4
        got = mp._anchor_scores(keys, scores, anchors, d, sigma)
        for a, g in zip(anchors, got):
            near = np.abs(keys - (a + d)) <= mp.REACH * sigma
            best = max([0.0] + [s * mp.gaussian(k - (a + d), sigma) for k, s in zip(keys[near], scores[near])])
            assert g == pytest.approx(best, abs=1e-12)
