"""The robustness protocol of storage.validation (frames, cameras, drawing error, hits) and the
stored figures: kept per database file and content identity, cited fresh, stale or not at all,
and a damaged store refused with its file and JSON path, never overwritten."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from sketchanim.core import camera as cam
from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.storage import validation as V

SHA_A = "a" * 64
SHA_B = "b" * 64


# ----------------------------------------------------------------------------- the protocol


def test_eligible_frames_keep_half_a_second_from_both_ends():
    # 30 fps: 15 frames of margin each side; 31 frames leave only frame 15; 30 leave none
    takes, frames = V.eligible_frames([31, 30, 100], [30.0, 30.0, 30.0])
    assert frames[takes == 0].tolist() == [15]
    assert not (takes == 1).any()
    assert frames[takes == 2].tolist() == list(range(15, 85))
    # 120 fps: 60 frames each side
    takes, frames = V.eligible_frames([500], [120.0])
    assert frames.min() == 60 and frames.max() == 439


def test_tune_and_test_halves_split_the_eligible_frames():
    lengths, fps = [400, 333, 90], [30.0, 120.0, 60.0]
    t_all, f_all = V.eligible_frames(lengths, fps)
    halves = [set(zip(*(a.tolist() for a in V.eligible_frames(lengths, fps, s)))) for s in ("tune", "test")]
    assert not halves[0] & halves[1]
    assert halves[0] | halves[1] == set(zip(t_all.tolist(), f_all.tolist()))
    # whole one-second blocks go to one half: frames 30-59 of the first take are together
    assert all(((0, f) in halves[0]) == ((0, 30) in halves[0]) for f in range(30, 60))


def test_queries_are_distinct_eligible_and_capped():
    rng = np.random.default_rng(0)
    q = V.make_queries([100, 100], [30.0, 30.0], 50, rng)
    assert len(set(q)) == 50 and all(15 <= f < 85 for _, f in q)
    # fewer eligible frames than asked: every one, once
    q = V.make_queries([40], [30.0], 300, np.random.default_rng(0))
    assert sorted(q) == [(0, f) for f in range(15, 25)]


def test_cameras_stay_within_the_protocols_elevations():
    rng = np.random.default_rng(5)
    cams = np.array([V.random_camera(rng) for _ in range(4000)])
    assert cams[:, 0].min() >= -math.pi and cams[:, 0].max() < math.pi
    el = np.degrees(cams[:, 1])
    assert el.min() >= -30.0 and el.max() <= 60.0
    # uniform on the sphere: sin(el) uniform, so the mean of sin(el) is midway
    mid = (math.sin(math.radians(-30)) + math.sin(math.radians(60))) / 2
    assert abs(np.sin(cams[:, 1]).mean() - mid) < 0.03


def _pose():
    from sketchanim.core.skeleton import CANONICAL

    rest = CANONICAL.rest_positions().astype(np.float64)
    return (rest - rest[0]) / np.ptp(rest[:, 1])  # body frame: units of stature


def test_drawing_error_is_bounded_by_the_level_and_labels_are_shuffled():
    pose = _pose()
    az, el = 0.7, 0.2
    exact = cam.project(pose, az, el) * V.CANVAS_HEIGHT + 500.0
    codes = []
    for seed in range(200):
        drawn, code = V.sketch_of(pose, az, el, 0.05, np.random.default_rng(seed))
        codes.append(code)
        back = drawn.swapped(code in (1, 3), code in (2, 3))  # undo the shuffle
        for j in V.QUERY_JOINTS:
            assert np.hypot(*(back.points[j] - exact[j])) <= 0.05 * V.CANVAS_HEIGHT + 1e-9
    assert set(codes) == {0, 1, 2, 3}
    # level 0: the exact projection, only labels exchanged
    drawn, code = V.sketch_of(pose, az, el, 0.0, np.random.default_rng(1))
    back = drawn.swapped(code in (1, 3), code in (2, 3))
    assert np.allclose(back.points[V.QUERY_JOINTS], exact[V.QUERY_JOINTS])


def test_hits_follow_the_definitions():
    pose = _pose()
    off = pose.copy()
    off[CANONICAL_INDEX["l_hand"]] += [0.0, 0.5, 0.0]  # one joint of 18 raised 0.5 stature: mean 0.028 < 0.05
    far = pose * 0.5  # mean distance well over 0.05
    # results: a far pose in the true take 0.4 s away, then a close pose in another take
    h = V.score_results(np.array([3, 1]), np.array([112, 40]), np.stack([far, off]), 3, 100, 30.0, pose)
    assert h.tolist() == [1.0, 1.0, 0.0, 1.0]  # take@1, take@10, pose@1 (far), pose@10 (second)
    # one joint raised a whole stature: mean 1/18 = 0.056 of stature, just over the radius
    over = pose.copy()
    over[CANONICAL_INDEX["l_hand"]] += [0.0, 1.0, 0.0]
    assert V.score_results(np.array([0]), np.array([0]), over[None], 1, 0, 30.0, pose)[2] == 0.0
    # 0.6 s away is not the take
    h = V.score_results(np.array([3]), np.array([118]), np.stack([off]), 3, 100, 30.0, pose)
    assert h.tolist() == [0.0, 0.0, 1.0, 1.0]
    # a mirrored (left/right exchanged) pose is the same pose
    from sketchanim.core.skeleton import MIRROR_INDEX

    mirrored = pose[MIRROR_INDEX] * np.array([-1.0, 1.0, 1.0])
    assert V.score_results(np.array([0]), np.array([0]), mirrored[None], 1, 0, 30.0, pose)[2] == 1.0
    # no results: all misses
    assert V.score_results(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 18, 3)), 0, 0, 30.0, pose).tolist() == [0] * 4


# ----------------------------------------------------------------------------- measured on a real library


@pytest.fixture(scope="module")
def small_library(mocap, tmp_path_factory):
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    path = tmp_path_factory.mktemp("validation-lib") / "lib.sqlite"
    with Database.open(path) as db:
        rep = import_paths(db, [mocap / "cmu-asfamc/02/02_01.amc", mocap / "cmu-asfamc/07/07_05.amc"], jobs=1)
        assert rep.ok
    return path


def test_measure_on_real_takes_is_reproducible_and_sensible(small_library):
    from sketchanim.storage.library import Library
    from sketchanim.storage.projectdoc import database_sha256

    lib = Library(small_library)
    try:
        seen = []
        a = V.measure(lib, 25, seed=4, progress=seen.append)
        b = V.measure(lib, 25, seed=4)
    finally:
        lib.close()
    assert a["trials"] == 50 and a["trials_per_level"] == 25 and len(seen) == 50
    assert [t.level for t in seen] == [0.02] * 25 + [0.05] * 25
    # both levels ask about the same frames from the same cameras
    assert [(t.take, t.frame, t.azimuth) for t in seen[:25]] == [(t.take, t.frame, t.azimuth) for t in seen[25:]]
    for m in ("pose_hit@1", "pose_hit@10", "take_hit@1"):
        assert a[m] == b[m] and set(a[m]) == {"0.02", "0.05"}
        for k, p in a[m].items():
            assert a["standard_error"][m][k] == pytest.approx(math.sqrt(p * (1 - p) / 25))
    # hit@10 covers hit@1, and the rates are the trials' means
    assert all(a["pose_hit@10"][k] >= a["pose_hit@1"][k] for k in a["pose_hit@1"])
    assert a["pose_hit@1"]["0.02"] == pytest.approx(np.mean([t.hits[2] for t in seen[:25]]))
    # two walking/running takes, 2 % drawing error: nearly always the right pose among ten
    assert a["pose_hit@10"]["0.02"] >= 0.9
    assert a["library_sha256"] == database_sha256(small_library) and a["stale"] is False
    assert a["snapshots"] > 0 and a["clips"] == 2 and a["failed_queries"] == 0
    lib = Library(small_library)
    try:
        with pytest.raises(ValueError, match="at least 1"):
            V.measure(lib, 0)
    finally:
        lib.close()


# ----------------------------------------------------------------------------- the stored figures


def _figures(sha=SHA_A, date="2026-01-01T00:00:00Z", p=0.9):
    rates = {"0.02": p, "0.05": p - 0.1}
    return {"trials": 600, "trials_per_level": 300, "date": date, "library_sha256": sha,
            "pose_hit@1": dict(rates), "pose_hit@10": dict(rates), "take_hit@1": dict(rates),
            "standard_error": {}, "seed": 1, "stale": False}


def test_store_and_cite_fresh_stale_and_never(tmp_path):
    store = tmp_path / "v.json"
    db = tmp_path / "lib.sqlite"
    other = tmp_path / "other.sqlite"
    assert V.cited(db, SHA_A, store) is None  # never measured
    V.store(_figures(SHA_A, "2026-01-01T00:00:00Z", 0.9), db, store)
    got = V.cited(db, SHA_A, store)
    assert got["stale"] is False and got["pose_hit@1"] == {"0.02": 0.9, "0.05": 0.8}
    assert got["database_path"] == str(db.resolve())
    # the library changed since: the old figures, said to be stale, with both identities
    got = V.cited(db, SHA_B, store)
    assert got["stale"] is True and got["library_sha256"] == SHA_A and got["library_sha256_now"] == SHA_B
    # another file that was never measured: nothing; a copy of the same content: its figures
    assert V.cited(other, SHA_B, store) is None
    assert V.cited(other, SHA_A, store)["stale"] is False
    # measured again on the changed library: fresh again, and the newer figures replace
    V.store(_figures(SHA_B, "2026-02-01T00:00:00Z", 0.7), db, store)
    V.store(_figures(SHA_B, "2026-03-01T00:00:00Z", 0.6), db, store)
    got = V.cited(db, SHA_B, store)
    assert got["stale"] is False and got["pose_hit@1"]["0.02"] == 0.6
    recs = V.load_records(store)
    assert [(r["library_sha256"], r["date"]) for r in recs] == [(SHA_A, "2026-01-01T00:00:00Z"),
                                                                 (SHA_B, "2026-03-01T00:00:00Z")]
    assert json.loads(store.read_text())["format"] == V.STORE_FORMAT


@pytest.mark.parametrize("text, place", [
    ("{not json", "line 1, column 2"),
    ('{"format": "something/1", "records": []}', "$.format"),
    ('{"format": "sketchanim.validation-store/1"}', "$.records"),
    ('[1, 2]', "$: not an object"),
    ('{"format": "sketchanim.validation-store/1", "records": [7]}', "$.records[0]: not an object"),
    ('{"format": "sketchanim.validation-store/1", "records": [REC]}', "$.records[0].pose_hit@1.0.02"),
    ('{"format": "sketchanim.validation-store/1", "records": [REC_NAN]}', "$.records[0].take_hit@1.0.02: NaN"),
    ('{"format": "sketchanim.validation-store/1", "records": [REC_SHA]}', "$.records[0].library_sha256"),
    ('{"format": "sketchanim.validation-store/1", "records": [REC_TRIALS]}', "$.records[0].trials"),
])
def test_a_damaged_store_is_refused_by_place_and_never_overwritten(tmp_path, text, place):
    good = dict(_figures(), database_path="/x.sqlite")
    good.pop("stale")
    rec = json.dumps(dict(good, **{"pose_hit@1": {"0.02": 1.5, "0.05": 0.5}}))
    text = text.replace("REC_NAN", json.dumps({**good, "take_hit@1": {"0.02": "NaN"}}).replace('"NaN"', "NaN"))
    text = text.replace("REC_SHA", json.dumps(dict(good, library_sha256="../../etc")))
    text = text.replace("REC_TRIALS", json.dumps(dict(good, trials=True)))
    text = text.replace("REC", rec)
    store = tmp_path / "v.json"
    store.write_text(text)
    before = hashlib.sha256(store.read_bytes()).hexdigest()
    with pytest.raises(V.ValidationStoreError) as err:
        V.load_records(store)
    msg = str(err.value)
    assert str(store) in msg and place in msg and "\n" not in msg
    with pytest.raises(V.ValidationStoreError):
        V.store(_figures(), tmp_path / "lib.sqlite", store)
    assert hashlib.sha256(store.read_bytes()).hexdigest() == before  # nothing stored is lost
    # a report states the problem instead of failing
    cited = V.cited(tmp_path / "lib.sqlite", SHA_A, store)
    assert cited["stale"] is None and str(store) in cited["error"]


def test_an_oversized_store_is_refused_before_reading(tmp_path):
    store = tmp_path / "v.json"
    with open(store, "wb") as fh:
        fh.truncate(V.STORE_MAX_BYTES + 1)
    with pytest.raises(V.ValidationStoreError, match="more than"):
        V.load_records(store)
