"""The query model (core/sketchquery.py), the answer (storage/results.py) and Library.query on
the starter library: building from sketch documents (times, joint override, errors naming the
sketch), curve and two-pose queries, the clip filter, the matches/1 document."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _sketch_docs import strokes_doc
from sketchanim.core import match as M
from sketchanim.core import rerank as rr
from sketchanim.core.pose2d import Pose2D, Pose2DError
from sketchanim.core.sketchquery import KeyPose, SketchQuery, SketchQueryError
from sketchanim.storage.library import Library, LibraryError, build_starter_database
from sketchanim.storage.results import (
    MatchResult,
    PoseHit,
    QueryOutcome,
    results_from_records,
)

# -------------------------------------------------------------------------- documents by hand


def _line(a, b, n=10):
    return [[a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, 0.01 * k, 1.0]
            for k, t in enumerate(np.linspace(0, 1, n))]


def figure(dx: float = 0.0, time=None, curves=()) -> dict:
    """A stick figure standing at x = 400 + dx, arms down and out; ``curves``: extra strokes."""
    def P(x, y):
        return (400.0 + dx + x, y)
    head = [[400 + dx + 15 * math.cos(a), 100 + 15 * math.sin(a), 0.0, 1.0] for a in np.linspace(0, 2 * math.pi, 20)]
    strokes = [{"role": "spine", "points": _line(P(0, 300), P(0, 150))},
               {"role": "head", "points": head},
               {"role": "arm", "points": _line(P(0, 150), P(60, 260))},
               {"role": "arm", "points": _line(P(0, 150), P(-60, 260))},
               {"role": "leg", "points": _line(P(0, 300), P(40, 460))},
               {"role": "leg", "points": _line(P(0, 300), P(-40, 460))}, *curves]
    doc = {"format": "sketchanim.sketch/1", "canvas": [800, 600], "strokes": strokes}
    if time is not None:
        doc["time"] = time
    return doc


def near_left_hand(joint=None, dx=0.0) -> dict:
    """A motion curve drawn around the first arm's hand (x 460, y 260)."""
    s = {"role": "motion", "points": _line((440 + dx, 250), (500 + dx, 270), 30)}
    if joint:
        s["joint"] = joint
    return s


def test_one_sketch_is_one_key_pose_at_time_zero():
    doc = figure()
    q = SketchQuery.from_sketches([doc], top_k=7)
    assert len(q.poses) == 1 and not q.is_multipose and q.top_k == 7 and q.clip_ids is None
    kp = q.poses[0]
    assert isinstance(kp.pose, Pose2D) and kp.time == 0.0 and kp.sketch == 0 and kp.motion == kp.rotation == ()
    assert kp.pose.present.sum() >= 15 and q.n_curves == 0
    assert q.sketches == (doc,) and q.sketches[0] is not doc  # a copy: the caller's dict may change later
    json.dumps(q.sketches, allow_nan=False)
    # one mapping is one document too, and a lone sketch's time is kept
    assert SketchQuery.from_sketches(figure(time=4.25)).poses[0].time == 4.25


def test_several_sketches_are_one_multipose_query_with_their_times():
    q = SketchQuery.from_sketches([figure(time=2.0), figure(30, time=3.5), figure(60, time=5.0)])
    assert q.is_multipose and [p.time for p in q.poses] == [2.0, 3.5, 5.0]
    assert [p.sketch for p in q.poses] == [0, 1, 2] and q.anchor is q.poses[0]
    assert q.poses[1].pose.points[0, 0] == pytest.approx(430.0)  # each pose is its own sketch


def test_curves_take_the_joint_they_were_attached_to_else_the_nearest():
    plain = SketchQuery.from_sketches([figure(curves=[near_left_hand()])])
    (m,) = plain.anchor.motion
    assert m.joint == "l_hand" and not m.joint_given  # the joint nearest the curve
    over = SketchQuery.from_sketches([figure(curves=[near_left_hand("r_foot")])])
    (m,) = over.anchor.motion
    assert m.joint == "r_foot" and m.joint_given  # the person's choice wins, wherever it is drawn
    assert over.n_curves == over.n_motion == 1 and over.n_rotation == 0


@pytest.mark.parametrize("docs, message", [
    ([figure(time=1.0), figure(time=None)],
     "sketch 1: a multi-pose query (a list of sketches) needs a numeric 'time' in every sketch"),
    ([figure(time=1.0), {**figure(time=2.0), "strokes": figure()["strokes"][1:]}],
     "sketch 1: stroke 0 (spine) is missing"),
    ([figure(time=1.0), [1, 2]], "sketch 1: a sketch document must be a JSON object, got list"),
    ([{"format": "sketchanim.sketch/1"}], "sketch 0: 'strokes' must be a list"),
    ([figure(curves=[{"role": "tail", "points": [[1, 2]]}])], "sketch 0: stroke 6 has role 'tail'"),
    ([figure(curves=[{"role": "motion", "points": [[1, 2], [3, float("nan")]]}])], "sketch 0: stroke 6 (motion)"),
    ([figure(curves=[near_left_hand("elbow")])], "sketch 0: stroke 6 (motion): unknown joint 'elbow'"),
    ([figure(time=float("inf"))], "sketch 0: time must be a number of seconds, got inf"),
    ([figure(time=True)], "sketch 0: time must be a number of seconds, got True"),
    ([], "no sketches"),
])
def test_bad_documents_are_refused_naming_the_sketch(docs, message):
    with pytest.raises(SketchQueryError) as err:
        SketchQuery.from_sketches(docs)
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


def test_a_document_that_is_not_json_is_refused():
    doc = figure()
    doc["extra"] = {1, 2}
    with pytest.raises(SketchQueryError, match=r"^sketch 0: not a JSON document"):
        SketchQuery.from_sketches([doc])
    arr = figure()
    arr["strokes"][0]["points"] = np.asarray(arr["strokes"][0]["points"])  # arrays become lists
    assert isinstance(SketchQuery.from_sketches([arr]).sketches[0]["strokes"][0]["points"], list)


def test_of_pose_and_the_fields_checks():
    q = SketchQuery.of_pose({"pelvis": (0, 0), "collar": (0, -100), "head": (0, -140)}, top_k=3, clip_ids=[5, 2, 5])
    assert q.top_k == 3 and q.clip_ids == (2, 5) and q.sketches == () and q.anchor.sketch is None
    with pytest.raises(Pose2DError):
        SketchQuery.of_pose({"elbow": (0, 0)})
    for bad in (0, -1, 2.5, True):
        with pytest.raises(SketchQueryError, match="top_k"):
            SketchQuery(q.poses, top_k=bad)
    with pytest.raises(SketchQueryError, match="at least one key pose"):
        SketchQuery(())
    with pytest.raises(SketchQueryError, match="clip_ids"):
        SketchQuery(q.poses, clip_ids=["a"])
    with pytest.raises(SketchQueryError, match="Pose2D"):
        KeyPose({"pelvis": (0, 0)})
    with pytest.raises(SketchQueryError, match="finite"):
        KeyPose(q.anchor.pose, time=float("nan"))
    assert q.with_top_k(9).top_k == 9 and q.with_top_k(9).clip_ids == (2, 5)


# -------------------------------------------------------------------------- the answer


def _result(rank=0, frame=30, poses=()):
    return MatchResult(rank, 4, "starter:walk", "walk", frame, frame / 30.0, 0.9, 10.0, 5.0, "none", 30.0, 100, 1.7,
                       poses)


def test_records_windows_and_documents():
    one = _result()
    assert one.record() == {"clip_id": 4, "source": "starter:walk", "frame": 30, "time": 1.0, "score": 0.9,
                            "camera": {"azimuth_deg": 10.0, "elevation_deg": 5.0}, "swap": "none"}
    assert one.window(1.0, 0.5) == (0, 45)
    multi = _result(poses=(PoseHit(30, 1.0, 0.95, 1.0), PoseHit(75, 2.5, 0.9, 0.8)))
    assert multi.record()["poses"] == [{"frame": 30, "time": 1.0, "score": 0.95, "weight": 1.0},
                                       {"frame": 75, "time": 2.5, "score": 0.9, "weight": 0.8}]
    assert multi.window(0.5, 1.0) == (15, 99)  # every matched pose, clamped to the clip's 100 frames
    assert _result(poses=(PoseHit(30, 1.0, 0.9, 1.0), PoseHit(-1, -1 / 30, 0.0, 0.0))).window(0.0, 0.0) == (30, 30)
    # a record read back (a project's matches) is the same result
    assert MatchResult.from_record(multi.record(), 0) == MatchResult(
        0, 4, "starter:walk", "starter:walk", 30, 1.0, 0.9, 10.0, 5.0, "none", 30.0, 76, 1.0, multi.poses)
    assert MatchResult.from_record({**multi.record(), "source": "/data/cmu/02_01.amc"}, 0).name == "02_01.amc"
    with pytest.raises(ValueError, match="result 3: no 'camera'"):
        MatchResult.from_record({"clip_id": 1, "frame": 2, "time": 0.1, "score": 0.5, "swap": "none"}, 3)
    pose_q = SketchQuery.of_pose({"pelvis": (0, 0), "collar": (0, -100)})
    doc = QueryOutcome((one,), 12.3456, 1000, pose_q).document(4)
    assert doc == {"format": "sketchanim.matches/1", "query_index": 4, "elapsed_ms": 12.35,
                   "results": [one.record()]}
    two = SketchQuery.from_sketches([figure(time=0.0), figure(time=1.5)])
    assert QueryOutcome((multi,), 1.0, 10, two).document()["poses"] == 2
    curve = SketchQuery.from_sketches([figure(curves=[near_left_hand()])])
    assert QueryOutcome((), 1.0, 10, curve).document()["curves"] == {"motion": 1, "rotation": 0}


def test_results_with_a_number_that_is_not_finite_are_left_out():
    class Clip:
        source, name, fps, n_frames, stature = "starter:walk", "walk", 30.0, 100, 1.7

    cam = {"azimuth_deg": 1.0, "elevation_deg": 2.0}
    recs = [{"clip_id": 4, "frame": 3, "time": 0.1, "score": math.nan, "camera": cam, "swap": "none"},
            {"clip_id": 4, "frame": 9, "time": 0.3, "score": 0.8, "camera": {**cam, "azimuth_deg": math.inf},
             "swap": "none"},
            {"clip_id": 4, "frame": 5, "time": 5 / 30, "score": 0.5, "camera": cam, "swap": "arms"}]
    results, dropped = results_from_records(recs, {4: Clip()})
    assert [(r.rank, r.frame, r.swap) for r in results] == [(0, 5, "arms")] and dropped == ((4, 3), (4, 9))


# -------------------------------------------------------------------------- through Library.query


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    lib = Library(build_starter_database(tmp_path_factory.mktemp("sq") / "starter.sqlite"), read_only=True)
    yield lib
    lib.close()


def _clip(lib, name):
    return next(c for c in lib.clips() if c.name == name)


def test_a_curve_query_reranks_by_the_curve(lib):
    kick = _clip(lib, "kick")
    W = lib.clip_positions(kick.id)
    doc = strokes_doc(W, 26, kick.fps, curve_joint="r_foot", attach="r_foot")
    q = SketchQuery.from_sketches([doc], top_k=5)
    assert q.anchor.motion[0].joint == "r_foot"
    with_curve = lib.query(q)
    plain = lib.query(SketchQuery.from_sketches([{**doc, "strokes": doc["strokes"][:6]}], top_k=5))
    assert with_curve.query is q and with_curve.document()["curves"] == {"motion": 1, "rotation": 0}
    assert "curves" not in plain.document()
    assert with_curve.results[0].name == plain.results[0].name == "kick"
    # the ranking is the engine's own Eq. 5 (w = 0.25: 0.75 S_p + 0.25 S_m, so no score rises)
    want = rr.search_curves(lib.index, q.anchor.pose, 5, world=lib.clip_positions, fps=lambda c: lib.clip(c).fps,
                            motion=q.anchor.motion, frames=lib.body_positions).records()
    assert [r.record() for r in with_curve.results] == [{**w, "source": lib.clip(w["clip_id"]).source} for w in want]
    assert [r.record()["clip_id"] for r in with_curve.results] != [r.record()["clip_id"] for r in plain.results]
    # Eq. 5 weighs the pose score S_p, not the joint-fit score the plain query ranks by: no
    # score rises above the plain query's best S_p (the joint fit off)
    plain_sp = lib.query(SketchQuery.from_sketches([{**doc, "strokes": doc["strokes"][:6]}], top_k=5), fit_beta=0)
    assert with_curve.results[0].score <= plain_sp.results[0].score + 1e-9
    # the same curve as curves= of a pose (the older call) answers the same
    old = lib.query(q.anchor.pose, 5, curves=(q.anchor.motion, q.anchor.rotation))
    assert [r.record() for r in old.results] == [r.record() for r in with_curve.results]


def test_a_two_pose_query_finds_both_poses_at_their_times(lib):
    c = _clip(lib, "reach_up")
    W = lib.clip_positions(c.id)
    q = SketchQuery.from_sketches([strokes_doc(W, 14, c.fps, time=2.0), strokes_doc(W, 49, c.fps, time=2.0 + 35 / c.fps)],
                                  top_k=4)
    out = lib.query(q)
    assert out.query is q and out.document()["poses"] == 2 and len(out.results) == 4
    top = out.results[0]
    assert top.name == "reach_up" and len(top.poses) == 2 and top.poses[0].frame == top.frame
    assert top.poses[1].frame - top.poses[0].frame == 35 and abs(top.frame - 14) <= 3
    assert all(h.weight == pytest.approx(1.0) for h in top.poses) and top.score > 0.95
    lo, hi = top.window(0.0, 0.0)
    assert (lo, hi) == (top.poses[0].frame, top.poses[1].frame)
    assert all(len(r.poses) == 2 for r in out.results)


def test_the_clip_filter_searches_only_those_clips_and_keeps_its_index(lib):
    walk, run = _clip(lib, "walk"), _clip(lib, "run")
    world = lib.clip_positions(walk.id)
    pose = SketchQuery.from_sketches([strokes_doc(world, 40, walk.fps)]).anchor.pose
    everything = lib.query(SketchQuery((KeyPose(pose),), 10))
    assert everything.n_snapshots == lib.n_snapshots and len({r.clip_id for r in everything.results}) > 2
    only = SketchQuery((KeyPose(pose),), 10, clip_ids=(run.id, walk.id))
    out = lib.query(only)
    assert {r.clip_id for r in out.results} <= {walk.id, run.id} and out.results[0].clip_id == walk.id
    assert out.n_snapshots == walk.n_snapshots + run.n_snapshots
    assert only.clip_ids == tuple(sorted((walk.id, run.id)))
    sub = lib._subsets[(id(lib.index), only.clip_ids)]
    lib.query(only)
    assert lib._subsets[(id(lib.index), only.clip_ids)] is sub  # built once per clip set
    # the walk's own results are those of the whole search restricted to it
    walk_only = lib.query(SketchQuery((KeyPose(pose),), 3, clip_ids=(walk.id,)))
    assert [r.clip_id for r in walk_only.results] == [walk.id] * len(walk_only.results)
    # clips that are not in the library: no results, no error
    none = lib.query(SketchQuery((KeyPose(pose),), 3, clip_ids=(9999,)))
    assert none.results == () and none.n_snapshots == 0


def test_pose_errors_and_a_library_that_writes_are_refused(lib, tmp_path):
    with pytest.raises(M.MatchError, match="no bone"):
        lib.query(SketchQuery.of_pose({"pelvis": (0, 0)}))
    with pytest.raises(LibraryError, match="only reads"):
        Library(lib.path, read_only=False)
    with pytest.raises(TypeError, match="curves= goes with a pose"):
        lib.query(SketchQuery.of_pose({"pelvis": (0, 0), "collar": (0, -100)}), curves=((1,), ()))
    out = lib.query({"pelvis": (400, 300), "collar": (400, 160), "head": (400, 110)})
    assert out.query.top_k == 12 == len(out.results)  # a bare pose: the library's DEFAULT_TOP_K
    assert len(lib.query(out.query, top_k=2).results) == 2
