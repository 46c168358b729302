"""The results grid of distinct answers: near-identical results as one tile "×3, expand", the
members shown and hidden again through the badge or the tile's context action, the top
result's depth-flipped alternative in the first row, and single results shown as before.

A real cyclic take animates the tiles: the shared jumping jacks (30 fps, a jack about every 34
frames): frames 20, 55 and 87 are one pose a cycle apart (within 0.02 of stature), 2 and 30
other phases. The results are made by hand, so the test knows which tiles must group.
Screenshot: tests/screenshots/results_groups.png.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import Qt  # noqa: E402

from sketchanim.app.models.results_model import ResultsModel  # noqa: E402
from sketchanim.app.results import ResultsPanel  # noqa: E402
from sketchanim.core import snapshots as S  # noqa: E402
from sketchanim.core.distinct import FLIP_MISSING, depth_flip  # noqa: E402
from sketchanim.storage.results import MatchResult, QueryOutcome, with_groups  # noqa: E402

JACKS = "cmu-bvh-variants/animated-drawings/jumping_jacks.bvh"
SHOTS = Path(__file__).resolve().parents[1] / "screenshots"


class TwoClips:
    """What the results panel asks a library for: clip 1 the jumping jacks, clip 2 the jacks'
    frame 20 reflected through the image plane of a camera 45 deg up (a take holding the top
    result's depth-flipped reading)."""

    def __init__(self, world, body, stature, flipped_body):
        self.world = {1: world, 2: flipped_body * stature}
        self.body = {1: body, 2: flipped_body}

    def clip_positions(self, clip_id):
        return self.world[clip_id]

    def body_positions(self, clip_id):
        return self.body[clip_id]


@pytest.fixture(scope="module")
def jacks(mocap):
    from sketchanim.storage.loader import load_clip

    c = load_clip(mocap / JACKS)
    world = np.asarray(c.positions, np.float32)
    stature = S.stature(positions=world)
    body, _, _ = S.normalise(world, np.arange(len(world)), stature)
    flipped = np.repeat(depth_flip(body[20], 30.0, 45.0)[None], 5, axis=0).astype(np.float32)
    return TwoClips(world, body, stature, flipped), float(c.fps), stature


def result(rank, frame, score, fps, stature, clip_id=1, az=30.0, el=10.0, n_frames=125):
    return MatchResult(rank=rank, clip_id=clip_id, source=JACKS if clip_id == 1 else "flipped.bvh",
                       name="jumping_jacks", frame=frame, time=frame / fps, score=score, azimuth_deg=az,
                       elevation_deg=el, swap="none", fps=fps, n_frames=n_frames, stature=stature)


def cyclic_outcome(fps, stature, *, top_el=0.0, with_flip=False):
    """Ranked: frames 20, 55, 87 (one pose, 0.891 each), 2, 30, 112 (2's pose a cycle later) and,
    ``with_flip``, the depth-flipped take's frame 2 scored last."""
    frames = [(20, 0.891), (55, 0.891), (87, 0.891), (2, 0.86), (30, 0.85), (112, 0.84)]
    rs = [result(k, f, s, fps, stature, el=top_el if k == 0 else 10.0) for k, (f, s) in enumerate(frames)]
    if with_flip:
        rs.append(result(len(rs), 2, 0.70, fps, stature, clip_id=2, el=45.0, n_frames=5))
    return QueryOutcome(tuple(rs), 9.0, 2000)


@pytest.fixture
def panel(qtbot, jacks):
    lib, _, _ = jacks
    model = ResultsModel()
    p = ResultsPanel(model, lib, n_previews=6, cols=3)
    qtbot.addWidget(p)
    p.resize(640, 640)
    p.show()
    qtbot.waitExposed(p)
    p.set_playing(False)
    yield p
    p.close_scene()


def shown(panel):
    """(caption's first line, badge text or None) of every visible tile, grid order."""
    out = []
    for t in panel.tiles:
        if t.isVisible():
            out.append((t.caption.text().split("\n")[0].split()[0], t.badge.text() if t.badge.isVisible() else None))
    return out


def test_one_pose_a_cycle_apart_is_one_tile_that_expands_and_collapses(qtbot, panel, jacks):
    _, fps, stature = jacks
    m = panel.model
    outcome = cyclic_outcome(fps, stature)
    m.set_outcome(m.next_generation(), outcome)
    assert m.outcome is not outcome and m.outcome.results == outcome.results  # the same results, grouped
    assert m.groups == ((0, 1, 2), (3, 5), (4,))
    assert shown(panel) == [("#1", "\u00d73, expand"), ("#4", "\u00d72, expand"), ("#5", None)]
    assert "6 results in 9 ms (3 distinct poses)" in panel.status.text()
    # the badge expands: the members follow their representative
    qtbot.mouseClick(panel.tiles[0].badge, Qt.MouseButton.LeftButton)
    assert shown(panel) == [("#1", "\u00d73, collapse"), ("#2", "like #1"), ("#3", "like #1"),
                            ("#4", "\u00d72, expand"), ("#5", None)]
    assert not panel.tiles[1].badge.isEnabled()  # a member's badge only says whose it is
    # the members play their own frames
    assert [panel._previews[i].result.frame for i in range(5)] == [20, 55, 87, 2, 30]
    # select a member, then collapse: the selection goes to its representative's tile
    qtbot.mouseClick(panel.tiles[2].image, Qt.MouseButton.LeftButton)
    assert m.selected == 2 and panel.tiles[2].selected
    qtbot.mouseClick(panel.tiles[0].badge, Qt.MouseButton.LeftButton)
    assert shown(panel) == [("#1", "\u00d73, expand"), ("#4", "\u00d72, expand"), ("#5", None)]
    assert m.selected == 0 and panel.tiles[0].selected and not panel.tiles[1].selected
    # the tile's context action does the same as the badge
    act = panel.tiles[1].group_action
    assert act.isVisible() and act.text() == "Expand group (2)" and act in panel.tiles[1].actions()
    act.trigger()
    assert shown(panel) == [("#1", "\u00d73, expand"), ("#4", "\u00d72, collapse"), ("#6", "like #4"), ("#5", None)]
    assert panel.tiles[1].group_action.text() == "Collapse group (2)"
    # Next / Previous result walk the tiles in grid order
    m.select(3)
    m.select_next(1)
    assert m.selected == 5 and panel.tiles[2].selected
    m.select_next(1)
    assert m.selected == 4
    m.select_next(1)
    assert m.selected == 0  # wraps
    panel.tiles[1].group_action.trigger()
    assert len(shown(panel)) == 3 and not panel.tiles[2].group_action.isVisible()
    # double-click on a grouped tile chooses its representative
    got = []
    panel.chosen.connect(got.append)
    qtbot.mouseDClick(panel.tiles[1].image, Qt.MouseButton.LeftButton)
    assert got and got[-1] is outcome.results[3]


def test_the_depth_flipped_alternative_takes_the_first_rows_last_tile(qtbot, panel, jacks):
    _, fps, stature = jacks
    m = panel.model
    m.set_outcome(m.next_generation(), cyclic_outcome(fps, stature, top_el=45.0, with_flip=True))
    assert m.outcome.flipped == 6 and m.outcome.note == ""
    assert shown(panel) == [("#1", "\u00d73, expand"), ("#4", "\u00d72, expand"), ("#7", None), ("#5", None)]
    assert "depth-flipped reading of #1" in panel.tiles[2].note.text() and panel.tiles[2].note.isVisible()
    assert not panel.tiles[0].note.isVisible()
    panel.tick(force=True, every_tile=True)
    qtbot.wait(50)
    SHOTS.mkdir(exist_ok=True)
    assert panel.grab().save(str(SHOTS / "results_groups.png"))
    # without the flipped take among the results: said, nothing offered
    m.set_outcome(m.next_generation(), cyclic_outcome(fps, stature, top_el=45.0))
    assert m.outcome.flipped == -1 and m.outcome.note == FLIP_MISSING
    assert f"The {FLIP_MISSING}." not in panel.status.text() and panel.tiles[0].toolTip().endswith(f"\nThe {FLIP_MISSING}.")
    assert shown(panel) == [("#1", "\u00d73, expand"), ("#4", "\u00d72, expand"), ("#5", None)]
    # a level top camera: the reflection is the pose itself (mirror and turn), nothing said
    m.set_outcome(m.next_generation(), cyclic_outcome(fps, stature, top_el=0.0))
    assert m.outcome.note == "" and "depth-flipped" not in panel.status.text()


def test_single_results_stay_as_they_were(qtbot, panel, jacks):
    _, fps, stature = jacks
    m = panel.model
    rs = tuple(result(k, f, 0.9 - 0.01 * k, fps, stature) for k, f in enumerate((2, 20, 30)))
    outcome = QueryOutcome(rs, 4.0, 100)
    m.set_outcome(m.next_generation(), outcome)
    assert m.groups == ((0,), (1,), (2,))
    assert shown(panel) == [("#1", None), ("#2", None), ("#3", None)]
    assert all(not t.group_action.isVisible() for t in panel.tiles)
    assert panel.status.text().startswith("3 results in 4 ms: ")
    assert [panel._previews[i].result for i in range(3)] == list(rs)
    # the plain path (no outcome): one tile per result, in rank order
    m.set_results(m.next_generation(), rs[:2], 2.0)
    assert m.groups == ((0,), (1,)) and shown(panel) == [("#1", None), ("#2", None)]
    m.clear("cleared")
    assert m.groups == () and m.rows == () and shown(panel) == []


def test_the_document_does_not_change(jacks):
    lib, fps, stature = jacks
    outcome = cyclic_outcome(fps, stature)
    grouped = with_groups(outcome, lib.body_positions)
    assert grouped.groups == ((0, 1, 2), (3, 5), (4,))
    assert grouped.document(3) == outcome.document(3)
    assert outcome.tiles() == tuple((i,) for i in range(6)) and grouped.tiles() == grouped.groups
    assert with_groups(QueryOutcome((), 1.0, 0), lib.body_positions).groups == ()


def test_a_clip_that_cannot_be_read_leaves_the_results_ungrouped(jacks):
    _, fps, stature = jacks

    class Broken:
        def body_positions(self, clip_id):
            raise OSError("clip 1: the stored motion cannot be read")

    m = ResultsModel()
    m.positions = Broken().body_positions
    outcome = cyclic_outcome(fps, stature)
    assert m.set_outcome(m.next_generation(), outcome)
    assert m.outcome is outcome and m.groups == tuple((i,) for i in range(6))
