"""The bundled starter library: contract, plausibility of every frame, and what each motion does."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import (
    CANONICAL_INDEX as I,
    CANONICAL_NAMES,
    CANONICAL_PARENTS,
    MIRROR_INDEX,
    canonical_skeleton,
    forward_kinematics,
    world_positions,
)
from sketchanim.storage import starter
from sketchanim.storage.starter import (
    STARTER_LABEL,
    StarterError,
    ease,
    load_spec,
    parse_spec,
    starter_clips,
    starter_names,
    starter_sha256,
)

REQUIRED = {"walk", "run", "jump", "sit_down", "stand_up", "wave", "punch", "kick", "bow", "crouch", "turn", "fall"}
FEET = [I["l_foot"], I["r_foot"]]


@pytest.fixture(scope="module")
def clips() -> dict[str, CanonicalClip]:
    return {c.source.split(":", 1)[1]: c for c in starter_clips()}


def _facing(p: np.ndarray) -> np.ndarray:
    """Heading angles [...] (radians, 0 = +Z, positive towards +X) from the hips of ``p [..., 18, 3]``."""
    lat = p[..., I["l_hip"], :] - p[..., I["r_hip"], :]
    # Facing is lateral turned by -90 degrees about +Y: (lx, lz) -> (-lz, lx)... atan2(x, z) of it.
    return np.arctan2(-lat[..., 2], lat[..., 0])


def _to_frame(q: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Rotate ``q [..., 3]`` by ``-heading`` about +Y, so that the heading becomes +Z."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([q[..., 0] * c - q[..., 2] * s, q[..., 1], q[..., 0] * s + q[..., 2] * c], axis=-1)


def body_frame(p: np.ndarray) -> np.ndarray:
    """Every frame of ``p [F, 18, 3]`` with the pelvis above the origin and facing +Z."""
    q = p - p[:, :1] * np.array([1.0, 0.0, 1.0])
    return _to_frame(q, _facing(p)[:, None])


def clip_frame(p: np.ndarray) -> np.ndarray:
    """``p [F, 18, 3]`` moved and turned once, so that its first frame stands at the origin facing +Z."""
    q = p - p[0, 0] * np.array([1.0, 0.0, 1.0])
    return _to_frame(q, _facing(p[0]))


# ---------------------------------------------------------------------------- the contract


def test_library_names_and_contract(clips):
    assert STARTER_LABEL == "Starter library (bundled)"
    assert len(clips) >= 12 and REQUIRED <= set(clips)
    assert list(clips) == starter_names()
    sources = [c.source for c in clips.values()]
    assert len(set(sources)) == len(sources)
    for name, c in clips.items():
        assert c.source == f"starter:{name}" and c.kind == "starter"
        assert (c.units, c.scale_to_m, c.up_axis, c.fps) == ("m", 1.0, "y", 30.0)
        assert c.mapping == {n: n for n in CANONICAL_NAMES}
        assert c.n_frames >= 30, name
        assert np.array_equal(c.motion.skeleton.offsets, canonical_skeleton().offsets)
        np.testing.assert_allclose(world_positions(c.motion), c.positions, atol=1e-12)
        assert np.all(np.isfinite(c.positions))


def test_deterministic_bytes_and_hash(clips):
    again = starter_clips()
    for c in again:
        ref = clips[c.source.split(":", 1)[1]]
        assert c.positions.tobytes() == ref.positions.tobytes()
        assert c.motion.rotations.tobytes() == ref.motion.rotations.tobytes()
    h = starter_sha256()
    assert len(h) == 64 and int(h, 16) >= 0 and h == starter_sha256()


def test_assets_are_package_data():
    from importlib.resources import files

    folder = files("sketchanim.assets").joinpath("starter")
    assert sorted(p.name for p in folder.iterdir() if p.name.endswith(".json")) == sorted(
        f"{n}.json" for n in starter_names()
    )
    for n in starter_names():
        assert json.loads(folder.joinpath(f"{n}.json").read_text())["format"] == starter.FORMAT


# ---------------------------------------------------------------------------- every frame


def test_bone_lengths_are_the_skeletons(clips):
    rest = np.linalg.norm(canonical_skeleton().offsets[1:], axis=-1)
    for name, c in clips.items():
        p = c.positions
        bones = np.linalg.norm(p[:, 1:] - p[:, CANONICAL_PARENTS[1:]], axis=-1)
        np.testing.assert_allclose(bones, np.broadcast_to(rest, bones.shape), atol=1e-9, err_msg=name)


def test_nothing_below_the_ground(clips):
    for name, c in clips.items():
        assert c.positions[:, FEET, 1].min() > -0.02, name
        assert c.positions[..., 1].min() > -0.02, name
        # Something touches the ground at the start and end (no floating figures); lying, the
        # joints (the body's centre line) are a few centimetres up.
        for f in (0, -1):
            lowest = c.positions[f, :, 1].min()
            assert lowest < (0.1 if name == "fall" else 0.02) or (name == "climb_step" and f == -1), (name, f, lowest)
    # ...and the climber ends standing on the 30 cm step.
    np.testing.assert_allclose(clips["climb_step"].positions[-1, FEET, 1], 0.3, atol=0.02)


def test_head_above_pelvis(clips):
    for name, c in clips.items():
        head, pelvis = c.positions[:, I["head"], 1], c.positions[:, 0, 1]
        if name == "fall":
            # Upright while staggering; lying at the end, head and pelvis at one height.
            assert np.all(head[:20] > pelvis[:20] + 0.5)
            assert abs(head[-1] - pelvis[-1]) < 0.1
        else:
            # Bowing, crouching and picking up bend the trunk a lot, still the head stays above the pelvis.
            margin = 0.15 if name in ("bow", "crouch", "pick_up") else 0.4
            assert np.all(head > pelvis + margin), (name, (head - pelvis).min())


def _local_dir(c: CanonicalClip, joint: str, child: str) -> np.ndarray:
    """Direction ``[F, 3]`` of the bone joint->child in the frame of joint's parent."""
    off = canonical_skeleton().offsets[I[child]]
    return quat.rotate(c.motion.rotations[:, I[joint]], off / np.linalg.norm(off))


def knee_faults(c: CanonicalClip) -> list[str]:
    """What is wrong with the knees of ``c`` (empty when they bend as knees do)."""
    faults = []
    p = c.positions
    grot, _ = forward_kinematics(c.motion)
    lateral = quat.rotate(grot[:, 0], np.array([1.0, 0.0, 0.0]))  # the pelvis's left
    for side in "lr":
        hip, knee, foot = (I[f"{side}_{j}"] for j in ("hip", "knee", "foot"))
        # The shin, in the thigh's frame: a hinge about the thigh's X, flexing backwards.
        d = _local_dir(c, f"{side}_knee", f"{side}_foot")
        if np.abs(d[:, 0]).max() > np.sin(np.radians(3.0)):
            faults.append(f"{side} knee leaves its hinge")
        if d[:, 2].max() > np.sin(np.radians(3.0)):
            faults.append(f"{side} knee hyperextends")
        # In world positions, in the pelvis's sagittal plane: the foot behind the hip-knee line.
        t, s = p[:, knee] - p[:, hip], p[:, foot] - p[:, knee]
        side_of = np.einsum("fi,fi->f", np.cross(t, s), lateral) / (
            np.linalg.norm(t, axis=-1) * np.linalg.norm(s, axis=-1))
        if side_of.min() < -np.sin(np.radians(4.0)):
            faults.append(f"{side} foot in front of the hip-knee line")
    return faults


def elbow_faults(c: CanonicalClip) -> list[str]:
    """What is wrong with the elbows of ``c`` (empty when they bend as elbows do)."""
    faults = []
    for side in "lr":
        # The forearm, in the upper arm's frame: a hinge about the upper arm's Y whose flexion
        # brings the hand to the front (+Z) of the T-pose; behind would be hyperextension.
        d = _local_dir(c, f"{side}_elbow", f"{side}_hand")
        if np.abs(d[:, 1]).max() > np.sin(np.radians(5.0)):
            faults.append(f"{side} elbow leaves its hinge")
        if d[:, 2].min() < -np.sin(np.radians(5.0)):
            faults.append(f"{side} elbow hyperextends")
    return faults


def test_knees_and_elbows_bend_the_right_way(clips):
    for name, c in clips.items():
        assert knee_faults(c) == [], name
        assert elbow_faults(c) == [], name


def test_the_joint_checks_catch_wrong_bends():
    """The checks above are not vacuous: a backwards knee and elbow are reported."""
    spec = parse_spec({"format": starter.FORMAT, "name": "bad", "keys": [
        {"t": 0.0}, {"t": 1.0, "rot": {"l_knee": {"x": -20}, "r_elbow": {"y": -30}, "l_elbow": {"z": 20}}}]}, "bad")
    m = starter.build_motion(spec)
    bad = CanonicalClip(world_positions(m), m.fps, "bad", "starter", m)
    assert knee_faults(bad) == ["l knee hyperextends", "l foot in front of the hip-knee line"]
    assert elbow_faults(bad) == ["l elbow leaves its hinge", "r elbow hyperextends"]


def test_distinct_motions(clips):
    """Every motion differs from every other, in body-frame poses and as a whole take."""
    n = 40
    seq = {k: clip_frame(c.positions)[np.linspace(0, c.n_frames - 1, n).round().astype(int)] for k, c in clips.items()}
    for a, b in itertools.combinations(clips, 2):
        per_frame = np.linalg.norm(seq[a] - seq[b], axis=-1).mean(axis=-1)  # [n] metres
        assert per_frame.mean() > 0.07, (a, b, per_frame.mean())
        assert per_frame.max() > 0.1, (a, b, per_frame.max())
    # Pose sets, each frame in its own body frame: the characteristic motions hold poses that
    # no other motion reaches (idle, turn and the time-reversed pair sit/stand share theirs).
    body = {k: body_frame(c.positions) for k, c in clips.items()}
    for a in REQUIRED - {"turn", "stand_up", "sit_down"}:
        for b in clips:
            if b != a:
                d = np.linalg.norm(body[a][:, None] - body[b][None], axis=-1).mean(axis=-1)
                assert d.min(axis=1).max() > 0.08, (a, b, d.min(axis=1).max())


# ---------------------------------------------------------------------------- each motion


@pytest.mark.parametrize("name, lo, hi", [("walk", 0.8, 1.8), ("run", 2.0, 5.0)])
def test_locomotion_travels_forward(clips, name, lo, hi):
    c = clips[name]
    p = clip_frame(c.positions)
    travel = p[-1, 0] - p[0, 0]
    speed = travel[2] / c.duration
    assert lo <= speed <= hi, speed
    assert abs(travel[0]) < 0.05 * travel[2]
    assert np.degrees(np.abs(_facing(c.positions) - _facing(c.positions[0])).max()) < 15
    # Two or more cycles: the mean speed over each second is steady.
    per_second = np.diff(p[:: int(c.fps), 0, 2])
    assert len(per_second) >= 2 and np.all(per_second > 0.8 * lo)
    # Feet alternate: each foot is the forward one about half the time.
    ahead = (p[:, I["l_foot"], 2] > p[:, I["r_foot"], 2]).mean()
    assert 0.35 < ahead < 0.65


@pytest.mark.parametrize("name", ["walk", "run"])
def test_cycles_close(clips, name):
    """The last frame is the first pose again, moved on by the cycles' advance."""
    spec = json.loads(starter._asset_dir().joinpath(f"{name}.json").read_text())["cycle"]
    p = clips[name].positions
    assert clips[name].duration == pytest.approx(spec["period"] * spec["count"])
    np.testing.assert_allclose(p[-1] - p[0], np.broadcast_to(np.array(spec["advance"]) * spec["count"], p[0].shape),
                               atol=1e-9)


def test_run_has_flight_walk_does_not(clips):
    lowest = {k: clips[k].positions[:, FEET, 1].min(axis=1) for k in ("walk", "run")}
    assert lowest["walk"].max() < 0.03
    assert (lowest["run"] > 0.04).mean() > 0.1


def test_jump_leaves_the_ground(clips):
    p = clips["jump"].positions
    feet = p[:, FEET, 1].min(axis=1)
    apex = int(np.argmax(p[:, 0, 1]))
    assert feet[apex] > 0.05 and p[apex, 0, 1] > p[0, 0, 1] + 0.2
    assert feet[0] < 0.01 and feet[-1] < 0.01
    assert p[-1, 0, 2] - p[0, 0, 2] > 0.3  # a jump forward


def test_fall_ends_lying(clips):
    p = clips["fall"].positions
    assert p[0, 0, 1] > 0.8
    assert p[-1, 0, 1] < 0.3 and p[-1, I["head"], 1] < 0.3
    # Lying means stretched out along the ground, not curled up on the spot.
    assert np.linalg.norm((p[-1, I["head"]] - p[-1, 0])[[0, 2]]) > 0.5
    assert p[-1, :, 1].max() < 0.45


def test_sit_down_ends_on_a_chair(clips):
    p = clips["sit_down"].positions
    assert p[0, 0, 1] > 0.85
    assert 0.45 <= p[-1, 0, 1] <= 0.6
    for side in "lr":
        thigh = p[-1, I[f"{side}_knee"]] - p[-1, I[f"{side}_hip"]]
        tilt = np.degrees(np.arctan2(abs(thigh[1]), np.linalg.norm(thigh[[0, 2]])))
        assert tilt < 20, (side, tilt)
    assert p[-1, FEET, 1].max() < 0.02
    # stand_up is the other way round.
    q = clips["stand_up"].positions
    assert 0.45 <= q[0, 0, 1] <= 0.6 and q[-1, 0, 1] > 0.85


def test_wave_raises_a_hand_above_the_head(clips):
    p = body_frame(clips["wave"].positions)
    above = p[:, I["r_hand"], 1] - p[:, I["head"], 1]
    assert above.max() > 0.1
    up = above > 0.1
    # The raised hand waves from side to side.
    assert np.ptp(p[up, I["r_hand"], 0]) > 0.15


def test_punch_extends_a_hand_forward(clips):
    p = body_frame(clips["punch"].positions)
    for hand in ("r_hand", "l_hand"):
        reach = p[:, I[hand], 2]
        f = int(np.argmax(reach))
        assert reach[f] > 0.55, (hand, reach[f])
        assert abs(p[f, I[hand], 1] - p[f, I["collar"], 1]) < 0.25
    assert p[0, I["r_hand"], 2] < 0.2


def test_kick_raises_a_foot_forward(clips):
    p = body_frame(clips["kick"].positions)
    f = int(np.argmax(p[:, I["r_foot"], 1]))
    assert p[f, I["r_foot"], 2] > 0.5
    assert p[f, I["r_foot"], 1] > p[f, I["r_knee"], 1]
    assert p[f, I["r_foot"], 1] > p[f, I["l_knee"], 1] + 0.3
    assert p[:, I["l_foot"], 1].max() < 0.02  # the standing foot stays down


def test_turn_changes_facing(clips):
    p = clips["turn"].positions
    turned = np.degrees(np.angle(np.exp(1j * (_facing(p[-1]) - _facing(p[0])))))
    assert 90 <= abs(turned) <= 181
    assert np.linalg.norm(p[-1, 0, [0, 2]] - p[0, 0, [0, 2]]) < 0.2  # on the spot


def test_bow_and_crouch(clips):
    p = body_frame(clips["bow"].positions)
    deep = int(np.argmin(p[:, I["head"], 1]))
    assert p[0, I["head"], 1] - p[deep, I["head"], 1] > 0.25
    assert p[deep, I["head"], 2] > 0.3
    q = clips["crouch"].positions
    assert q[:, 0, 1].min() < 0.5 and q[0, 0, 1] > 0.85
    assert q[:, FEET, 1].max() < 0.02


def test_kneel_puts_a_knee_on_the_ground(clips):
    p = clips["kneel"].positions
    low = int(np.argmin(p[:, 0, 1]))
    assert p[low, I["r_knee"], 1] < 0.03 and p[low, I["l_foot"], 1] < 0.03
    assert p[low, I["l_knee"], 1] > 0.35  # the other knee up, its foot planted in front
    assert p[0, 0, 1] > 0.85 and p[-1, 0, 1] > 0.85


def test_pick_up_reaches_the_floor(clips):
    p = clips["pick_up"].positions
    hands = p[:, [I["l_hand"], I["r_hand"]], 1].max(axis=1)
    assert hands.min() < 0.3
    assert p[-1, [I["l_hand"], I["r_hand"]], 1].min() > 1.0  # carried at the chest at the end


def test_jumping_jacks(clips):
    p = body_frame(clips["jumping_jacks"].positions)
    spread = p[:, I["l_foot"], 0] - p[:, I["r_foot"], 0]
    hands_up = np.minimum(p[:, I["l_hand"], 1], p[:, I["r_hand"], 1]) > p[:, I["head"], 1]
    airborne = p[:, FEET, 1].min(axis=1) > 0.05
    assert spread.max() > spread.min() + 0.3
    assert hands_up.any() and airborne.any()
    # three jumps out and back: the spread crosses its midpoint six times
    mid = 0.5 * (spread.max() + spread.min())
    assert np.count_nonzero(np.diff(np.sign(spread - mid)) != 0) >= 5


def test_push_extends_both_hands(clips):
    p = body_frame(clips["push"].positions)
    both = np.minimum(p[:, I["l_hand"], 2], p[:, I["r_hand"], 2])
    assert both.max() > 0.55


# ---------------------------------------------------------------------------- interpolation


@pytest.mark.parametrize("name, joint", [("walk", "l_knee"), ("sit_down", "r_hip"), ("turn", "pelvis")])
def test_frames_between_keys_lie_on_the_slerp_arc(clips, name, joint):
    spec = load_spec(name)
    c = clips[name]
    j = I[joint]
    for k in range(0, len(spec.keys) - 1, 2):
        a, b = spec.keys[k], spec.keys[k + 1]
        f = int(np.floor((a.t + b.t) / 2 * c.fps))
        if not a.t < f / c.fps < b.t:
            continue
        u = (f / c.fps - a.t) / (b.t - a.t)
        want = quat.slerp(a.rotations[j], b.rotations[j], ease(u, a.ease))
        got = c.motion.rotations[f, j]
        assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-9
        # and at the key itself, the key's own rotation
        fk = int(round(a.t * c.fps))
        if abs(fk / c.fps - a.t) < 1e-9:
            assert abs(abs(np.dot(c.motion.rotations[fk, j], a.rotations[j])) - 1) < 1e-9


def test_mirrored_keys_are_mirror_poses(clips):
    """idle's key at 3.6 s is authored as the mirror of the one at 1.2 s: sides swapped."""
    p = clips["idle"].positions
    a = p[36] - p[36, 0]
    b = p[108] - p[108, 0]
    np.testing.assert_allclose(b[MIRROR_INDEX] * [-1, 1, 1], a, atol=1e-9)


def test_easings():
    u = np.linspace(0, 1, 11)
    for kind in starter.EASINGS:
        s = ease(u, kind)
        assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    assert ease(0.5, "ease") == 0.5 and ease(0.5, "in") == 0.25 and ease(0.5, "out") == 0.75


# ---------------------------------------------------------------------------- bad files


def _doc(**over):
    doc = {"format": starter.FORMAT, "name": "x", "keys": [
        {"t": 0.0, "rot": {"l_knee": {"x": 10}}}, {"t": 1.0, "rot": {"l_knee": {"x": 20}}}]}
    doc.update(over)
    return doc


@pytest.mark.parametrize("doc, match", [
    (_doc(format="nope/1"), "not a sketchanim.starter/1"),
    (_doc(keys=[{"t": 0.0, "rot": {"l_kneee": {"x": 1}}}, {"t": 1.0}]), r"keys\[0\]: unknown joint 'l_kneee'"),
    (_doc(keys=[{"t": 0.0}, {"t": 0.0}]), r"keys\[1\] t=0.0 must be later"),
    (_doc(keys=[{"t": 0.0}, {"t": 1.0, "yaw": 180}]), r"pelvis turns 180 degrees between keys\[0\] and keys\[1\]"),
    (_doc(keys=[{"t": 0.0}, {"t": 1.0, "rot": {"head": {"x": "ten"}}}]), r"keys\[1\]\.rot\.head\.x: expected a number"),
    (_doc(keys=[{"t": 0.0}, {"t": 1.0, "base": 3}]), r"keys\[1\]: 'base' must be the index of an earlier key"),
    (_doc(keys=[{"t": 0.0}, {"t": 1.0, "ease": "bouncy"}]), r"keys\[1\]: 'ease' must be one of"),
    (_doc(plant="hands"), "'plant' must be one of"),
])
def test_bad_documents_name_file_and_key(doc, match):
    with pytest.raises(StarterError, match=match) as e:
        parse_spec(doc, "assets/starter/x.json")
    assert str(e.value).startswith("assets/starter/x.json")


def test_unknown_motion_name():
    with pytest.raises(KeyError, match="no starter motion named 'moonwalk'"):
        load_spec("moonwalk")
