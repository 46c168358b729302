"""Per-block placement in the composition (core/compose.py, step 2): every placed block lands at
its stated ground position and facing at its first frame; the earliest placed block carries the
frames before it rigidly; the join into a later placed block absorbs the difference (a gap is
interpolated, an overlap blended, an adjacent join jumps and is refused in retrieved-only mode).

Real clips: CMU walks ``02_01`` (343 frames), ``16_15`` (471) and ``07_05`` (517), 120 fps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.compose import KINDS, BlockPlacement, PlacementSynthesisError, compose
from sketchanim.core.skeleton import Motion, forward_kinematics
from sketchanim.core.timeline import Block, RetrievedOnlyError, Timeline, TimelineError

WALKS = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/16/16_15.amc", "cmu-asfamc/07/07_05.amc")
MM, DEG = 1e-3, 0.1  # the placement tolerance the issue asks for


@pytest.fixture(scope="module")
def clips(mocap):
    from sketchanim.storage.loader import load_clip

    return [load_clip(mocap / p) for p in WALKS]


def block(clip, a, z, start, **kw) -> Block:
    return Block(a, z, start, clip.fps, source=clip.source, n_source_frames=clip.n_frames, **kw)


def motions(*cs):
    return {c.source: c.motion for c in cs}


def at(c, frame):
    """Root ``(x, z)`` and heading (degrees) of composed ``frame``."""
    r = c.motion.root_positions[frame]
    return np.array([r[0], r[2]]), math.degrees(float(quat.yaw(c.motion.rotations[frame, 0])))


def wrap(d):
    return (d + 180.0) % 360.0 - 180.0


def _unturned(p: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Joint positions relative to the root, turned back by the root heading."""
    rel = p - p[:, :1]
    c, s = np.cos(-yaw)[:, None], np.sin(-yaw)[:, None]
    out = rel.copy()
    out[..., 0] = c * rel[..., 0] + s * rel[..., 2]
    out[..., 2] = -s * rel[..., 0] + c * rel[..., 2]
    return out


@pytest.fixture(scope="module")
def gap_timeline(clips):
    a, b, c = clips
    ba = block(a, 50, 300, 0.0)
    bb = block(b, 50, 280, ba.end + 0.5)  # a half-second gap
    bc = block(c, 20, 200, bb.end)  # adjacent, not placed: follows block 1
    return Timeline((ba, bb, bc))


PLACED = (BlockPlacement(0, (1.0, 2.0), 30.0), BlockPlacement(1, (-3.0, 5.0), 120.0))


@pytest.fixture(scope="module")
def gap_placed(gap_timeline, clips):
    return compose(gap_timeline, motions(*clips), placements=PLACED, foot_lock=False)


def test_two_placed_blocks_land_where_they_are_placed(gap_placed, gap_timeline, clips):
    c = gap_placed
    lay = c.layout
    for p in PLACED:
        xz, face = at(c, lay.first[p.block])
        assert np.linalg.norm(xz - p.position) < MM, (p, xz)
        assert abs(wrap(face - p.facing_deg)) < DEG, (p, face)
        assert c.provenance.kind_name(lay.first[p.block]) == "retrieved"
    r0, r1 = c.placements
    assert (r0.block, r0.join, r0.anchor) == (0, "first", True) and r0.offset_m == 0.0
    assert (r1.block, r1.join, r1.anchor) == (1, "gap", False)
    for r in c.placements:
        assert math.hypot(*np.subtract(r.achieved_position, r.stated_position)) < 1e-9
        assert abs(wrap(r.achieved_facing_deg - r.stated_facing_deg)) < 1e-9
    # The pivot would have put block 1 elsewhere; the gap's frames absorb the difference.
    unplaced = compose(gap_timeline, motions(*clips), foot_lock=False)
    piv_xz, piv_face = at(unplaced, lay.first[1])
    assert r1.offset_m > 1.0
    # (the unplaced pivot, moved by block 0's placement, is where the report says the pivot was)
    assert np.linalg.norm(np.subtract(r1.pivot_position, PLACED[1].position)) == pytest.approx(r1.offset_m)
    assert r1.absorbed_by == lay.joins[0].frames and r1.needs_synthesis and not r1.jumps
    assert "absorbed by the gap frames" in r1.describe()


def test_gap_into_a_placed_block_is_interpolated_and_the_provenance_is_complete(gap_placed):
    c = gap_placed
    g0, g1 = c.layout.joins[0].frames
    pf = c.per_frame()
    assert [e["i"] for e in pf] == list(range(c.n_frames))
    assert all(e["kind"] == "interpolated" for e in pf[g0 : g1 + 1])
    assert {e["kind"] for e in pf[:g0] + pf[g1 + 1 :]} == {"retrieved"}
    for e in pf:
        if e["kind"] != "retrieved":
            ws = [w for _, _, w in e["inputs"]]
            assert sum(ws) == pytest.approx(1.0, abs=1e-12) and all(w > 0 for w in ws)
    # Interpolated from block 0's last frame (source 300) to block 1's first (source 50).
    assert dict((s, f) for s, f, _ in pf[g0]["inputs"]) == {"s1": 300, "s2": 50}
    second = [dict((s, w) for s, _, w in e["inputs"])["s2"] for e in pf[g0 : g1 + 1]]
    assert np.all(np.diff(second) > 0)
    # The root path through the gap is continuous at both ends (no jump on entering or leaving).
    root = c.motion.root_positions
    steps = np.linalg.norm(np.diff(root[:, [0, 2]], axis=0), axis=-1)
    span = np.linalg.norm(root[g1 + 1, [0, 2]] - root[g0 - 1, [0, 2]])
    assert steps[g0 - 1 : g1 + 1].max() < 3.0 * span / (g1 - g0 + 2)


def test_placed_blocks_keep_their_source_poses_and_the_next_block_follows(gap_placed, clips):
    c = gap_placed
    lay = c.layout
    by_path = {cl.source: cl for cl in clips}
    keys = {s.key: s.path for s in c.sources}
    yaw_c = quat.yaw(c.motion.rotations[:, 0])
    rel_c = _unturned(c.positions, yaw_c)
    skel = c.motion.skeleton
    for e in c.per_frame()[:: 7]:
        if e["kind"] != "retrieved":
            continue
        clip = by_path[keys[e["source"]]]
        f = e["frame"]
        m = Motion(skel, clip.motion.rotations[f : f + 1], clip.motion.root_positions[f : f + 1], clip.fps)
        rel_s = _unturned(forward_kinematics(m)[1], quat.yaw(clip.motion.rotations[f : f + 1, 0]))
        np.testing.assert_allclose(rel_c[e["i"]], rel_s[0], atol=1e-6)
    # Block 2 (adjacent, unplaced) continues from block 1 without a jump.
    f2 = lay.first[2]
    root = c.motion.root_positions
    step = np.linalg.norm(root[f2, [0, 2]] - root[f2 - 1, [0, 2]])
    typical = np.median(np.linalg.norm(np.diff(root[f2 - 60 : f2, [0, 2]], axis=0), axis=-1))
    assert step < 3.0 * typical + 1e-3


def test_the_earliest_placed_block_carries_the_blocks_before_it(gap_timeline, clips):
    only1 = (BlockPlacement(1, (4.0, -1.0), -60.0),)
    c = compose(gap_timeline, motions(*clips), placements=only1, foot_lock=False)
    plain = compose(gap_timeline, motions(*clips), foot_lock=False)
    f1 = c.layout.first[1]
    xz, face = at(c, f1)
    assert np.linalg.norm(xz - only1[0].position) < MM and abs(wrap(face + 60.0)) < DEG
    (r,) = c.placements
    assert r.anchor and r.offset_m == 0.0 and r.absorbed_by is None and not r.needs_synthesis
    # Everything up to block 1 is the unplaced composition moved rigidly (pairwise distances kept).
    a, b = c.positions[: f1 + 1].reshape(-1, 3), plain.positions[: f1 + 1].reshape(-1, 3)
    idx = np.random.default_rng(0).choice(len(a), size=(400, 2))
    np.testing.assert_allclose(np.linalg.norm(a[idx[:, 0]] - a[idx[:, 1]], axis=-1),
                               np.linalg.norm(b[idx[:, 0]] - b[idx[:, 1]], axis=-1), atol=1e-9)
    np.testing.assert_allclose(c.positions[..., 1], plain.positions[..., 1], atol=1e-9)  # heights kept


def test_overlap_into_a_placed_block_is_blended(clips):
    a, b, _ = clips
    ba = block(a, 50, 300, 0.0)
    bb = block(b, 50, 280, ba.end - 0.25)  # 30 frames of overlap
    tl = Timeline((ba, bb))
    pl = (BlockPlacement(0, (0.0, 0.0), 0.0), BlockPlacement(1, (2.5, 1.0), 90.0))
    c = compose(tl, motions(a, b), placements=pl)
    a0, a1 = c.layout.joins[0].frames
    assert c.layout.joins[0].kind == "overlap" and a1 - a0 + 1 == 30
    r = c.placements[1]
    assert r.join == "overlap" and r.absorbed_by == (a0, a1)
    assert math.hypot(*np.subtract(r.achieved_position, r.stated_position)) < 1e-9
    assert all(c.provenance.kind_name(i) == "blend" for i in range(a0, a1 + 1))
    # After the overlap the composition is block 1 as placed: its first frame's root at the
    # placement, i.e. frame a1 + 1 is the source frame 50 + 30 moved by the placement's turn.
    from sketchanim.core.compose import _leg_height

    src = b.motion
    ratio = _leg_height(a.motion.skeleton) / _leg_height(src.skeleton)  # block 1 on block 0's skeleton
    theta = math.radians(90.0) - float(quat.yaw(src.rotations[50, 0]))
    q = np.array([math.cos(theta / 2), 0.0, math.sin(theta / 2), 0.0])
    d = np.array([2.5, 0.0, 1.0]) - quat.rotate(q, src.root_positions[50] * ratio)
    want = quat.rotate(q, src.root_positions[80] * ratio) + d
    np.testing.assert_allclose(c.motion.root_positions[a1 + 1, [0, 2]], want[[0, 2]], atol=1e-9)
    assert c.provenance.kind_name(a1 + 1) == "retrieved"


def test_adjacent_join_jumps_and_retrieved_only_refuses_it(clips):
    a, b, _ = clips
    ba = block(a, 0, 119, 0.0)
    bb = block(b, 0, 59, 1.0)  # adjacent
    free = Timeline((ba, bb))
    far = (BlockPlacement(1, (3.0, 3.0), 45.0), BlockPlacement(0, (0.0, 0.0), 0.0))
    c = compose(free, motions(a, b), placements=far)
    r = c.placements[1]
    assert r.join == "adjacent" and r.jumps and r.absorbed_by is None
    assert "jumps at frame 120" in r.describe()
    assert np.all(c.provenance.kind == KINDS.index("retrieved"))
    strict = free.with_retrieved_only(True)
    with pytest.raises(RetrievedOnlyError, match=r"block 1 is placed [0-9.]+ m .*needs synthesised frames") as exc:
        compose(strict, motions(a, b), placements=far)
    assert isinstance(exc.value, PlacementSynthesisError) and exc.value.report.block == 1
    # A placement where the pivot puts the block anyway needs no synthesis: accepted.
    at_pivot = (far[1], BlockPlacement(1, r.pivot_position, r.pivot_facing_deg))
    ok = compose(strict, motions(a, b), placements=at_pivot)
    assert not ok.placements[1].needs_synthesis and np.all(ok.provenance.kind == 0)
    xz, face = at(ok, 120)
    assert np.linalg.norm(xz - r.pivot_position) < MM and abs(wrap(face - r.pivot_facing_deg)) < DEG


def test_bad_placements(clips):
    a, b, _ = clips
    tl = Timeline((block(a, 0, 119, 0.0), block(b, 0, 59, 1.0)))
    with pytest.raises(TimelineError, match="placement of block 5: the timeline has 2 blocks"):
        compose(tl, motions(a, b), placements=(BlockPlacement(5, (0, 0), 0),))
    with pytest.raises(TimelineError, match="block 1 is placed twice"):
        compose(tl, motions(a, b), placements=(BlockPlacement(1, (0, 0), 0), BlockPlacement(1, (1, 0), 0)))
    with pytest.raises(TimelineError, match="finite"):
        compose(tl, motions(a, b), placements=(BlockPlacement(0, (math.nan, 0), 0),))
