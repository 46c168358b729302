"""core/cast.py: the scene clock, sampling characters on it, relative placement, and the
measurements between characters (distance, closing speed, contacts), on bodies whose distances
are known in closed form, and on a real composed CMU walk."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from sketchanim.core.cast import (ANY_JOINT, DEFAULT_CONTACT_M, FACINGS, CastError, CastMember, ComposedCast,
                                  MeasurementSpec, contact_runs, measure, relative_pose, root_pose)
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES

J = len(CANONICAL_NAMES)


@dataclass
class Body:
    """Stands in for a Composed: what ComposedCast reads (positions, fps, n_frames, root rotations)."""

    positions: np.ndarray
    fps: float = 120.0
    yaw_deg: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def motion(self):
        yaw = np.zeros(self.n_frames) if self.yaw_deg is None else np.radians(self.yaw_deg)
        rot = np.zeros((self.n_frames, J, 4))
        rot[..., 0] = 1.0
        rot[:, 0, 0], rot[:, 0, 2] = np.cos(yaw / 2), np.sin(yaw / 2)  # about +Y
        return SimpleNamespace(rotations=rot)


def column(root_xz: np.ndarray, dy: float = 0.1, y0: float = 0.0) -> np.ndarray:
    """``[T, 18, 3]``: joint j at the root's ground position, height ``y0 + dy * j``."""
    T = len(root_xz)
    p = np.zeros((T, J, 3))
    p[..., 0] = root_xz[:, None, 0]
    p[..., 2] = root_xz[:, None, 1]
    p[..., 1] = y0 + dy * np.arange(J)[None, :]
    return p


def still(x=0.0, z=0.0, n=181) -> np.ndarray:
    return np.tile([x, z], (n, 1)).astype(float)


def walker(x0, vx, n, fps=120.0) -> np.ndarray:
    t = np.arange(n) / fps
    return np.stack([x0 + vx * t, np.zeros(n)], axis=1)


def cast_of(*members) -> ComposedCast:
    return ComposedCast(tuple(CastMember(name, "#000000", body, start) for name, body, start in members))


# ----------------------------------------------------------------------------- the clock


def test_scene_clock_spans_every_character():
    a = Body(column(still(n=121)))
    b = Body(column(still(n=61)))
    cast = cast_of(("A", a, 0.25), ("B", b, 1.0))
    assert cast.names == ("A", "B") and cast.fps == 120.0
    assert cast.start_s == 0.25 and cast.end_s == 1.5
    assert cast.n_frames == 151
    t = cast.times()
    assert t[0] == 0.25 and abs(t[-1] - 1.5) < 1e-12 and np.allclose(np.diff(t), 1 / 120)
    assert np.allclose(cast.frame_of("B", [1.0, 1.5]), [0.0, 60.0])


def _brief_pass():
    """A (120 fps) stands at x = 0; B (120 fps) runs from x = 3.06 at -6 m/s: its pelvis passes
    A's at t = 0.51 s, under 0.1 m from 0.4933 s to 0.5267 s (scene frames 60-63 at 120 fps;
    a 30 fps clock would see only 0.5 s). P (30 fps) stands 50 m away."""
    a = ("A", Body(column(still(n=121))), 0.0)
    b = ("B", Body(column(walker(3.06, -6.0, 121))), 0.0)
    p = ("P", Body(column(still(50.0, 50.0, n=31)), fps=30.0), 0.0)
    return a, b, p


def _contacts(cast):
    it = measure(cast, MeasurementSpec("A", "pelvis", "B", "pelvis", 0.1))
    return [(c.start_s, c.end_s, c.min_distance_m) for c in it.contacts]


def test_scene_clock_is_the_finest_rate_whatever_the_order():
    """A bystander at 30 fps listed first, or the characters in either order, changes neither the
    clock nor the contacts between A and B (red team: lab/fps_bystander.py, lab/fps_order.py)."""
    a, b, p = _brief_pass()
    alone = _contacts(cast_of(a, b))
    assert len(alone) == 1
    (s, e, d), = alone
    assert s == pytest.approx(60 / 120) and e == pytest.approx(63 / 120) and d == pytest.approx(0.01, abs=1e-9)
    for order in ((p, a, b), (b, a), (p, b, a), (a, p, b)):
        cast = cast_of(*order)
        assert cast.fps == 120.0, [m.name for m in cast.members]
        got = _contacts(cast)
        assert len(got) == len(alone)
        for (s1, e1, d1), (s2, e2, d2) in zip(got, alone):
            assert abs(s1 - s2) <= 1 / 120 + 1e-9 and abs(e1 - e2) <= 1 / 120 + 1e-9
            assert d1 == pytest.approx(d2, abs=1e-9)
    # the 30 fps character alone keeps its own rate
    assert cast_of(p).fps == 30.0
    # a 30 fps A and a 120 fps B: 120 fps in either order, frames on the finer grid
    slow_a = ("A", Body(column(still(n=31)), fps=30.0), 0.0)
    ab, ba = cast_of(slow_a, b), cast_of(b, slow_a)
    assert ab.fps == ba.fps == 120.0 and ab.n_frames == ba.n_frames == 121
    assert _contacts(ab) == _contacts(ba) == alone


def test_positions_at_interpolates_and_is_nan_outside():
    xz = walker(0.0, 1.2, 121)  # 1.2 m/s along +X
    cast = cast_of(("A", Body(column(xz)), 0.0), ("B", Body(column(still(n=10))), 0.0))
    # half way between frames 10 and 11
    p = cast.positions_at("A", [10.5 / 120])
    assert np.allclose(p[0, :, 0], 1.2 * 10.5 / 120)
    assert np.isnan(cast.positions_at("A", [-0.01, 1.01])).all()
    assert np.isfinite(cast.positions_at("A", [0.0, 1.0])).all()  # both ends are in the scene
    assert np.isnan(cast.positions_at("B", [10 / 120])).all()  # B's last frame is 9


def test_a_cast_refuses_nothing_and_twins():
    with pytest.raises(CastError, match="at least one character"):
        ComposedCast(())
    b = Body(column(still(n=3)))
    with pytest.raises(CastError, match="two characters are named 'A'"):
        cast_of(("A", b, 0.0), ("A", b, 0.0))
    with pytest.raises(CastError, match=r"no character named 'C' \(the scene has 'A', 'B'\)"):
        cast_of(("A", b, 0.0), ("B", b, 0.0)).member("C")


# ----------------------------------------------------------------------------- poses


def test_root_pose_is_the_nearest_frame_and_refuses_outside():
    yaw = np.linspace(0.0, 90.0, 121)
    cast = cast_of(("A", Body(column(walker(1.0, 0.6, 121)), yaw_deg=yaw), 2.0))
    x, z, h = root_pose(cast, "A", 2.0 + 60.2 / 120)  # nearest: frame 60
    assert (x, z) == pytest.approx((1.0 + 0.6 * 60 / 120, 0.0)) and h == pytest.approx(45.0)
    assert root_pose(cast, "A", 2.0 - 0.4 / 120)[2] == pytest.approx(0.0)  # within half a frame
    with pytest.raises(CastError, match=r"A is not in the scene at 1\.000 s \(it is from 2\.000 s to 3\.000 s\)"):
        root_pose(cast, "A", 1.0)


@pytest.mark.parametrize("heading,bearing,facing,pos,face", [
    (0.0, 0.0, "toward", (0.0, 1.2), 180.0),     # in front, facing back at the anchor
    (0.0, 0.0, "away", (0.0, 1.2), 0.0),
    (0.0, 90.0, "toward", (1.2, 0.0), -90.0),    # to its left (+X when it faces +Z)
    (0.0, -90.0, "same", (-1.2, 0.0), 0.0),      # to its right, facing the way it faces
    (90.0, 0.0, "toward", (1.2, 0.0), -90.0),    # it faces +X: in front is +X
    (90.0, 180.0, "opposite", (-1.2, 0.0), -90.0),
    (170.0, 0.0, "opposite", (1.2 * math.sin(math.radians(170)), 1.2 * math.cos(math.radians(170))), -10.0),
    (-90.0, 0.0, "toward", (-1.2, 0.0), 90.0),
])
def test_relative_pose(heading, bearing, facing, pos, face):
    (x, z), f = relative_pose((0.0, 0.0, heading), 1.2, bearing, facing)
    assert (x, z) == pytest.approx(pos, abs=1e-12)
    assert f == pytest.approx(face, abs=1e-9)
    assert -180.0 < f <= 180.0


def test_relative_pose_from_an_anchor_off_the_origin():
    (x, z), f = relative_pose((3.0, -2.0, 30.0), 2.0, 0.0, "toward")
    assert (x, z) == pytest.approx((3.0 + 2.0 * math.sin(math.radians(30)), -2.0 + 2.0 * math.cos(math.radians(30))))
    # facing the anchor: the anchor lies along the new heading
    assert math.degrees(math.atan2(3.0 - x, -2.0 - z)) == pytest.approx(f)
    assert relative_pose((0, 0, 180.0), 1.0, 0.0, "same")[1] == 180.0  # (-180, 180]


@pytest.mark.parametrize("args,words", [
    ((-1.0, 0.0, "toward"), "finite number >= 0"),
    ((float("nan"), 0.0, "toward"), "finite number >= 0"),
    ((0.0, 0.0, "toward"), "needs a distance above 0"),
    ((0.0, 0.0, "away"), "needs a distance above 0"),
    ((1.0, 0.0, "sideways"), "facing must be one of"),
])
def test_relative_pose_refuses(args, words):
    with pytest.raises(CastError, match=words):
        relative_pose((0.0, 0.0, 0.0), *args)
    assert relative_pose((0.0, 0.0, 10.0), 0.0, 0.0, "same") == ((0.0, 0.0), 10.0)
    assert FACINGS == ("toward", "away", "same", "opposite")


# ----------------------------------------------------------------------------- measurements


def approach():
    """A stands at x = 0; B walks from x = 2 at -2 m/s for 1.5 s (181 frames at 120 fps)."""
    return cast_of(("A", Body(column(still())), 0.0), ("B", Body(column(walker(2.0, -2.0, 181))), 0.0))


def test_pelvis_distance_closing_speed_and_contact():
    cast = approach()
    it = measure(cast, MeasurementSpec("A", "pelvis", "B", "pelvis", 0.105))
    t = cast.times()
    assert np.allclose(it.distance, np.abs(2.0 - 2.0 * t), atol=1e-12)
    assert np.allclose(it.closing_speed[1:119], 2.0) and np.allclose(it.closing_speed[122:-1], -2.0)
    assert it.closing_speed[0] == pytest.approx(2.0) and it.closing_speed[-1] == pytest.approx(-2.0)
    (c,) = it.contacts
    # |2 - 2t| < 0.105  <=>  |k - 120| < 6.3 frames
    assert (c.first_frame, c.last_frame, c.min_frame) == (114, 126, 120)
    assert c.start_s == pytest.approx(0.95) and c.end_s == pytest.approx(1.05) and c.duration_s == pytest.approx(0.1)
    assert c.min_distance_m == pytest.approx(0.0, abs=1e-12) and c.joints == ("pelvis", "pelvis")
    assert (it.nearest == [0, 0]).all() and it.min_distance_m == pytest.approx(0.0, abs=1e-12)
    s = it.summary()
    assert s["min_frame"] == 120 and s["max_closing_speed_m_s"] == pytest.approx(2.0)
    assert s["contacts"] == [c.to_dict()] and s["title"] == "A pelvis - B pelvis"
    json.dumps(s, allow_nan=False)


def test_any_joint_finds_the_nearest_pair():
    a = Body(column(still()))                               # joint j at height 0.1 j
    pb = column(walker(2.0, -2.0, 181), dy=0.0, y0=10.0)    # every joint of B high up ...
    pb[:, CANONICAL_INDEX["r_hand"], 1] = 1.0               # ... but its right hand, at 1 m
    cast = cast_of(("A", a, 0.0), ("B", Body(pb), 0.0))
    it = measure(cast, MeasurementSpec("A", ANY_JOINT, "B", ANY_JOINT))
    assert (it.nearest == [CANONICAL_INDEX["r_elbow"], CANONICAL_INDEX["r_hand"]]).all()  # A's r_elbow is at 1.0 m
    assert np.allclose(it.distance, np.abs(2.0 - 2.0 * cast.times()), atol=1e-12)
    assert it.contacts[0].joints == ("r_elbow", "r_hand")
    assert it.spec.threshold_m == DEFAULT_CONTACT_M


def test_a_distance_within_one_body():
    cast = approach()
    it = measure(cast, MeasurementSpec("A", "r_hand", "A", "head"))
    gap = 0.1 * abs(CANONICAL_INDEX["r_hand"] - CANONICAL_INDEX["head"])
    assert np.allclose(it.distance, gap) and np.allclose(it.closing_speed, 0.0)
    # the nearest other joint to the head, never the head itself: a neighbour in the column
    it = measure(cast, MeasurementSpec("A", ANY_JOINT, "A", "head", threshold_m=0.2))
    assert np.allclose(it.distance, 0.1) and (it.nearest[:, 1] == CANONICAL_INDEX["head"]).all()
    assert np.isin(it.nearest[:, 0], [CANONICAL_INDEX["neck"], CANONICAL_INDEX["l_shoulder"]]).all()
    assert len(it.contacts) == 1 and it.contacts[0].first_frame == 0 and it.contacts[0].last_frame == 180
    with pytest.raises(CastError, match="to itself"):
        MeasurementSpec("A", ANY_JOINT, "A", ANY_JOINT)


def test_characters_never_in_the_scene_together():
    cast = cast_of(("A", Body(column(still(n=60))), 0.0), ("B", Body(column(still(n=60))), 2.0))
    it = measure(cast, MeasurementSpec("A", "pelvis", "B", "pelvis"))
    assert np.isnan(it.distance).all() and np.isnan(it.closing_speed).all() and (it.nearest == -1).all()
    assert it.contacts == () and math.isnan(it.min_distance_m)
    s = it.summary()
    assert s["min_distance_m"] is None and s["max_closing_speed_m_s"] is None and s["contacts"] == []
    json.dumps(s, allow_nan=False)


def test_a_long_scene_is_measured_in_chunks_with_the_same_numbers():
    n = 3 * 4096 + 17
    cast = cast_of(("A", Body(column(still(n=n))), 0.0), ("B", Body(column(walker(5.0, -0.001, n))), 0.0))
    it = measure(cast, MeasurementSpec("A", ANY_JOINT, "B", ANY_JOINT))
    assert np.allclose(it.distance, np.abs(5.0 - 0.001 * cast.times()), atol=1e-12)
    assert (it.nearest[:, 0] == it.nearest[:, 1]).all()


def test_measuring_an_unknown_character():
    with pytest.raises(CastError, match="no character named 'C'"):
        measure(approach(), MeasurementSpec("A", "head", "C", "head"))


def test_contact_runs():
    nan = float("nan")
    assert contact_runs(np.array([]), 0.1) == []
    assert contact_runs(np.array([0.0, 0.0, 0.0]), 0.1) == [(0, 2)]
    assert contact_runs(np.array([0.05, 0.2, 0.05, nan, 0.05, 0.1]), 0.1) == [(0, 0), (2, 2), (4, 4)]
    assert contact_runs(np.array([0.2, 0.09999, 0.1, 0.05]), 0.1) == [(1, 1), (3, 3)]  # strictly under


@pytest.mark.parametrize("kw,words", [
    (dict(joint_a="tail"), "unknown joint 'tail'"),
    (dict(joint_b=["head"]), "unknown joint"),
    (dict(threshold_m=0), "above 0"),
    (dict(threshold_m=-0.1), "above 0"),
    (dict(threshold_m=float("nan")), "above 0"),
    (dict(threshold_m=float("inf")), "above 0"),
    (dict(threshold_m=True), "above 0"),
    (dict(threshold_m="0.1"), "above 0"),
    (dict(b="A", joint_b="head", joint_a="head"), "to itself"),
])
def test_measurement_spec_refuses(kw, words):
    args = dict(a="A", joint_a="r_hand", b="B", joint_b="head") | kw
    with pytest.raises(CastError, match=words):
        MeasurementSpec(**args)


def test_measurement_spec_title_and_dict():
    s = MeasurementSpec("A", "r_hand", "B", "head", 0.1)
    assert s.title == "A r_hand - B head"
    assert s.to_dict() == {"a": "A", "joint_a": "r_hand", "b": "B", "joint_b": "head", "threshold_m": 0.1}
    s = MeasurementSpec("A", "any", "B", "any", 1, "hit")
    assert s.title == "hit" and s.to_dict()["label"] == "hit" and isinstance(s.to_dict()["threshold_m"], float)


# ----------------------------------------------------------------------------- a real walk


def test_root_pose_of_a_real_composed_walk(mocap):
    from sketchanim.core import quat
    from sketchanim.core.compose import compose
    from sketchanim.core.timeline import Block, Timeline
    from sketchanim.storage.loader import load_clip

    clip = load_clip(mocap / "cmu-asfamc/02/02_01.amc")
    c = compose(Timeline((Block(0, 300, 1.5, clip.fps, source=clip.source, n_source_frames=clip.n_frames),)),
                {clip.source: clip.motion})
    cast = ComposedCast((CastMember("A", "#d62728", c, 1.5),))
    x, z, h = root_pose(cast, "A", 1.5 + 100 / clip.fps)
    r = c.motion.root_positions[100]
    assert (x, z) == (float(r[0]), float(r[2]))
    assert h == pytest.approx(math.degrees(float(quat.yaw(c.motion.rotations[100, 0]))))
    # the walk goes forward: the root 1 s later lies about along the heading
    ahead = c.motion.root_positions[220] - r
    assert abs(((math.degrees(math.atan2(ahead[0], ahead[2])) - h) + 180) % 360 - 180) < 20
    assert np.allclose(cast.positions_at("A", [1.5 + 100 / clip.fps])[0], c.positions[100])
