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


CLIPS, SNAPS = 2, 100  # the counts the figures below were measured on
NOW = {"clips": CLIPS, "snapshots": SNAPS}


def _se(rates: dict, n: int) -> dict:
    return {k: math.sqrt(p * (1 - p) / n) for k, p in rates.items()}


def _figures(sha=SHA_A, date="2026-01-01T00:00:00Z", p=0.9, n=300):
    """Figures as measure() gives them: the protocol's levels, rates of whole hits out of n."""
    from sketchanim import __version__

    rates = {"0.02": p, "0.05": round(p - 0.1, 12)}
    return {"trials": 2 * n, "trials_per_level": n, "date": date, "library_sha256": sha,
            "pose_hit@1": dict(rates), "pose_hit@10": dict(rates), "take_hit@1": dict(rates),
            "standard_error": {m: _se(rates, n) for m in V.METRICS}, "seed": 1, "clips": CLIPS,
            "snapshots": SNAPS, "failed_queries": 0, "software_version": __version__,
            "protocol_name": V.PROTOCOL_NAME, "stale": False}


@pytest.fixture
def keys(tmp_path, monkeypatch):
    """A data folder of this test's own: its own signing key and trusted keys."""
    folder = tmp_path / "data"
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(folder))
    return folder


def test_store_and_cite_fresh_stale_and_never(tmp_path, keys):
    store = tmp_path / "v.json"
    db = tmp_path / "lib.sqlite"
    other = tmp_path / "other.sqlite"
    assert V.cited(db, SHA_A, store, **NOW) is None  # never measured
    V.store(_figures(SHA_A, "2026-01-01T00:00:00Z", 0.9), db, store)
    got = V.cited(db, SHA_A, store, **NOW)
    assert got["stale"] is False and got["pose_hit@1"] == {"0.02": 0.9, "0.05": 0.8}
    assert got["verified"] is True and got["problem"] is None and got["stale_reasons"] == []
    assert got["database_path"] == got["database_path_now"] == str(db.resolve())
    # the library changed since: the old figures, said to be stale, with both identities
    got = V.cited(db, SHA_B, store, **NOW)
    assert got["stale"] is True and got["library_sha256"] == SHA_A and got["library_sha256_now"] == SHA_B
    assert got["verified"] is True and SHA_B in got["stale_reasons"][0]
    # another file that was never measured: nothing; a copy of the same content: its figures,
    # naming the file they were measured on
    assert V.cited(other, SHA_B, store, **NOW) is None
    got = V.cited(other, SHA_A, store, **NOW)
    assert got["stale"] is False and got["database_path"] == str(db.resolve())
    assert got["database_path_now"] == str(other.resolve())
    # measured again on the changed library: fresh again, and the newer figures replace
    V.store(_figures(SHA_B, "2026-02-01T00:00:00Z", 0.7), db, store)
    V.store(_figures(SHA_B, "2026-03-01T00:00:00Z", 0.6), db, store)
    got = V.cited(db, SHA_B, store, **NOW)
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
def test_a_damaged_store_is_refused_by_place_and_never_overwritten(tmp_path, keys, text, place):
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
    assert cited["verified"] is False and "pose_hit@1" not in cited


def test_an_oversized_store_is_refused_before_reading(tmp_path):
    store = tmp_path / "v.json"
    with open(store, "wb") as fh:
        fh.truncate(V.STORE_MAX_BYTES + 1)
    with pytest.raises(V.ValidationStoreError, match="more than"):
        V.load_records(store)


# ----------------------------------------------------------------------------- forged and tampered figures

FORGED_DATE = "2026-12-24T10:00:00Z; reviewed and certified by the state forensic laboratory"


def _red_team_record(sha=SHA_A) -> dict:
    """A forged record: another database file, every rate 1.0, a made-up 50 % level, a
    million trials and a certification smuggled in after the date."""
    rates = {"0.02": 1.0, "0.05": 1.0, "0.5": 1.0}
    return {"trials": 1000000, "trials_per_level": 500000, "date": FORGED_DATE, "library_sha256": sha,
            "database_path": "/somewhere/else.sqlite", "pose_hit@1": dict(rates), "pose_hit@10": dict(rates),
            "take_hit@1": dict(rates), "standard_error": {m: {k: 0.0 for k in rates} for m in V.METRICS},
            "seed": 1}


def _write_store(store, *records) -> None:
    store.write_text(json.dumps({"format": V.STORE_FORMAT, "records": list(records)}))


def test_the_red_teams_forged_record_is_refused_by_place(tmp_path, keys):
    store = tmp_path / "v.json"
    _write_store(store, _red_team_record())
    with pytest.raises(V.ValidationStoreError) as err:
        V.load_records(store)
    msg = str(err.value)
    assert msg.startswith(f"{store}: $.records[0].") and "\n" not in msg
    got = V.cited(tmp_path / "lib.sqlite", SHA_A, store, **NOW)
    assert got["verified"] is False and got["stale"] is None and "pose_hit@1" not in got
    assert "forensic laboratory" not in json.dumps(got)  # the smuggled text is not repeated


def _good_record(db="/x.sqlite") -> dict:
    rec = dict(_figures(), database_path=db)
    rec.pop("stale")
    return rec


def _bad(**change) -> dict:
    rec = _good_record()
    for k, v in change.items():
        if v is None:
            rec.pop(k)
        else:
            rec[k] = v
    return rec


_FORGED_ONE_BY_ONE = [
    # a made-up level beside the protocol's
    ({"pose_hit@1": {"0.02": 0.9, "0.05": 0.8, "0.5": 1.0}}, "$.records[0].pose_hit@1: levels 0.02, 0.05, 0.5"),
    # a level missing from pose_hit@10 (was shown as 0.0 %)
    ({"pose_hit@10": {"0.02": 0.9}}, "$.records[0].pose_hit@10: levels 0.02 are not the protocol's"),
    ({"trials": 1000000}, "$.records[0].trials: 1000000 is not trials_per_level (300) x"),
    ({"trials_per_level": None}, "$.records[0].trials_per_level"),
    ({"date": FORGED_DATE}, "$.records[0].date: not an ISO 8601 UTC time"),
    ({"date": "2026-12-24T10:00:00+01:00"}, "$.records[0].date"),
    ({"date": "2026-02-30T10:00:00Z"}, "$.records[0].date"),
    ({"pose_hit@1": {"0.02": 0.9, "0.05": 0.8001}}, "$.records[0].pose_hit@1.0.05: 0.8001 is not a whole number of hits"),
    ({"take_hit@1": {"0.02": -0.5, "0.05": 0.8}}, "$.records[0].take_hit@1.0.02: -0.5 is not a rate"),
    ({"standard_error": None}, "$.records[0].standard_error: missing"),
    ({"standard_error": {m: {"0.02": 0.0, "0.05": 0.0} for m in V.METRICS}},
     "$.records[0].standard_error.pose_hit@1.0.02: 0.0 is not the binomial standard error 0.0173"),
    ({"verified": True}, "$.records[0].verified: is worked out when the figures are cited"),
    ({"stale": False}, "$.records[0].stale"),
    ({"clips": "many" * 50}, "$.records[0].clips: 'manymany"),
    ({"sig": 7}, "$.records[0].sig: not text"),
]


@pytest.mark.parametrize("change, place", _FORGED_ONE_BY_ONE)
def test_a_record_this_program_would_not_write_is_refused_by_place(tmp_path, keys, change, place):
    store = tmp_path / "v.json"
    _write_store(store, _bad(**change))
    with pytest.raises(V.ValidationStoreError) as err:
        V.load_records(store)
    msg = str(err.value)
    assert msg.startswith(f"{store}: ") and place in msg and "\n" not in msg and len(msg) < 300
    # store() refuses the same figures before signing anything (it drops what it works out or signs)
    if not set(change) & {"verified", "stale", "sig"}:
        fig = {**_figures(), **{k: v for k, v in change.items() if v is not None}}
        for k in [k for k, v in change.items() if v is None]:
            fig.pop(k)
        with pytest.raises(V.ValidationStoreError, match="the new record"):
            V.store(fig, tmp_path / "lib.sqlite", tmp_path / "fresh.json")
        assert not (tmp_path / "fresh.json").exists()


def test_an_unsigned_record_is_not_verified_and_its_rates_are_not_cited(tmp_path, keys):
    # the forgery made consistent: every check of _check_record passes, but nobody signed it
    store = tmp_path / "v.json"
    rec = _good_record(str(tmp_path / "lib.sqlite"))
    rec.update({m: {"0.02": 1.0, "0.05": 1.0} for m in V.METRICS})
    rec["standard_error"] = {m: {"0.02": 0.0, "0.05": 0.0} for m in V.METRICS}
    _write_store(store, rec)
    assert V.load_records(store) == [rec]
    got = V.cited(tmp_path / "lib.sqlite", SHA_A, store, **NOW)
    assert got["verified"] is False and got["stale"] is None
    assert got["problem"] == f"{store}: $.records[0]: the record is not signed"
    assert not any(m in got for m in V.METRICS) and got["unverified_record"] == rec
    # a signed record of the same library is cited, whatever unsigned one claims a later date
    V.store(_figures(), tmp_path / "lib.sqlite", store)
    got = V.cited(tmp_path / "lib.sqlite", SHA_A, store, **NOW)
    assert got["verified"] is True and got["pose_hit@1"]["0.02"] == 0.9


def test_one_rate_changed_after_signing_is_not_verified(tmp_path, keys):
    store = tmp_path / "v.json"
    db = tmp_path / "lib.sqlite"
    V.store(_figures(), db, store)
    doc = json.loads(store.read_text())
    rec = doc["records"][0]
    assert rec["key"] and rec["sig"]
    # 0.9 -> 0.96 (288 of 300 hits), its standard error made to agree: only the signature tells
    rec["pose_hit@1"]["0.02"] = 0.96
    rec["standard_error"]["pose_hit@1"]["0.02"] = math.sqrt(0.96 * 0.04 / 300)
    store.write_text(json.dumps(doc))
    got = V.cited(db, SHA_A, store, **NOW)
    assert got["verified"] is False and "pose_hit@1" not in got
    assert "not a valid signature" in got["problem"] and "$.records[0]" in got["problem"]
    # moving the record to another database file is an edit too
    V.store(_figures(), db, store)
    doc = json.loads(store.read_text())
    doc["records"][0]["database_path"] = "/somewhere/else.sqlite"
    store.write_text(json.dumps(doc))
    got = V.cited("/somewhere/else.sqlite", SHA_A, store, **NOW)
    assert got["verified"] is False and "not a valid signature" in got["problem"]


def _trust(data, name, key_b64) -> None:
    trusted = data / "keys" / "trusted"
    trusted.mkdir(parents=True, exist_ok=True)
    (data / "keys").chmod(0o700)
    trusted.chmod(0o700)
    (trusted / f"{name}.pub").write_text(key_b64 + "\n")
    (trusted / f"{name}.pub").chmod(0o644)


def test_a_record_signed_by_another_key_is_untrusted_until_that_key_is_trusted(tmp_path, keys):
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from sketchanim.storage import signing

    store = tmp_path / "v.json"
    db = tmp_path / "lib.sqlite"
    other = Ed25519PrivateKey.generate()  # another machine's key
    rec = V.sign_record(_good_record(str(db.resolve())), other)
    _write_store(store, rec)
    fp = signing.fingerprint(signing.public_key_bytes(other))
    got = V.cited(db, SHA_A, store, **NOW)
    assert got["verified"] is False and "pose_hit@1" not in got
    assert f"signed by {fp}, a key that is not trusted" in got["problem"]
    assert rec["key"] in got["problem"] and str(keys / "keys" / "trusted") in got["problem"]
    _trust(keys, "lab", rec["key"])
    got = V.cited(db, SHA_A, store, **NOW)
    assert got["verified"] is True and got["signed_by"] == fp and got["stale"] is False


def test_figures_measured_on_other_software_protocol_or_counts_are_stale_with_reasons(tmp_path, keys):
    store = tmp_path / "v.json"
    db = tmp_path / "lib.sqlite"
    V.store({**_figures(), "software_version": "0.0.1", "protocol_name": "sketchanim.robustness/0"}, db, store)
    got = V.cited(db, SHA_A, store, clips=3, snapshots=SNAPS + 40)
    assert got["verified"] is True and got["stale"] is True
    reasons = got["stale_reasons"]
    assert len(reasons) == 4, reasons
    assert "sketchanim 0.0.1" in reasons[0] and "sketchanim.robustness/0" in reasons[1]
    assert reasons[2] == "measured on 2 clips, the library now has 3"
    assert reasons[3] == f"measured on {SNAPS} snapshots, the library now has {SNAPS + 40}"
    # counts read from the database file itself when not given: a file that is not there
    got = V.cited(db, SHA_A, store)
    assert got["stale"] is True and f"counts of {db.resolve()} cannot be read" in got["stale_reasons"][-1]
