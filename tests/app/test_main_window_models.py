"""The window's Qt-free models and the animation's composition (no window, no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.app.models.results_model import ResultsModel
from sketchanim.app.models.sequence_model import SequenceError, SequenceModel
from sketchanim.storage.library import MatchResult


def result(rank, clip=1, frame=10, score=0.5):
    return MatchResult(rank, clip, f"c{clip}.bvh", f"c{clip}", frame, frame / 30.0, score, 0.0, 0.0, "none",
                       30.0, 100, 1.7)


def test_sequence_blocks_follow_each_other():
    m = SequenceModel()
    events = []
    m.changed.connect(lambda: events.append(1))
    a = m.append(1, "a.bvh", 10, 39, 30.0, match_frame=25)  # 30 frames = 1 s
    b = m.append(2, "b.bvh", 0, 59, 60.0)  # 60 frames at 60 fps = 1 s
    assert (a.start, b.start) == (0.0, 1.0) and m.duration == pytest.approx(2.0)
    assert a.info["match_frame"] == 25
    assert m.to_dict() == {"format": "sketchanim.sequence/1", "retrieved_only": False, "blocks": [
        {"clip_id": 1, "source": "a.bvh", "from_frame": 10, "to_frame": 39, "start": 0.0, "match_frame": 25},
        {"clip_id": 2, "source": "b.bvh", "from_frame": 0, "to_frame": 59, "start": 1.0}]}
    m.do("move", 1, 0.5)
    assert m.blocks[1].start == 0.5 and [j.kind for j in m.timeline.joins()] == ["overlap"]
    m.remove(0)
    assert m.blocks[0].clip_id == 2 and m.blocks[0].start == 0.5  # the others keep their times
    assert len(events) == 4
    assert m.undo() and m.undo() and len(m) == 2 and m.blocks[1].start == 1.0
    assert m.redo() and m.blocks[1].start == 0.5
    assert [e["op"] for e in m.history.edits] == ["append", "append", "move", "remove", "undo", "undo", "redo"]
    with pytest.raises(SequenceError, match="no block 5"):
        m.remove(5)
    with pytest.raises(SequenceError, match="before from_frame"):
        m.append(3, "c.bvh", 10, 5, 30.0)


def test_retrieved_only_refuses_synthesised_frames():
    from sketchanim.core.timeline import RetrievedOnlyError

    m = SequenceModel()
    m.append(1, "a.bvh", 0, 29, 30.0)
    m.append(2, "b.bvh", 0, 29, 30.0)
    m.set_retrieved_only(True)
    with pytest.raises(RetrievedOnlyError, match="gap"):
        m.do("move", 1, 1.5)
    assert m.blocks[1].start == 1.0 and m.retrieved_only
    m.set_retrieved_only(False)
    m.do("move", 1, 1.5)
    with pytest.raises(RetrievedOnlyError):
        m.set_retrieved_only(True)
    assert not m.retrieved_only


def test_results_selection_and_generations():
    m = ResultsModel()
    sel = []
    m.selection_changed.connect(sel.append)
    g = m.next_generation()
    assert m.set_results(g, [result(0), result(1, 2), result(2, 3)], 12.0)
    assert m.selected == 0 and m.selected_result.clip_id == 1 and m.elapsed_ms == 12.0
    m.select_next(-1)
    assert m.selected == 2  # wraps around
    m.select_next(1)
    assert m.selected == 0
    late = m.next_generation()
    m.clear("cleared")
    assert len(m) == 0 and m.selected == -1
    assert not m.set_results(late, [result(0)])  # started before the clear: stale
    assert sel[-1] == -1


def test_clip_motions_compose_blends_an_overlap():
    """The animation's composition is core.compose: an overlap of two blocks is blended."""
    from sketchanim.app.animation import ClipMotions
    from sketchanim.core.skeleton import Motion, canonical_skeleton

    rng = np.random.default_rng(0)
    sk = canonical_skeleton()

    def motion(n):
        rot = np.zeros((n, 18, 4))
        rot[..., 0] = 1.0
        root = np.zeros((n, 3))
        root[:, 1] = 0.9
        root[:, 2] = np.linspace(0, 1, n) + rng.normal(0, 1e-3, n)
        return Motion(sk, rot, root, 30.0)

    class Lib:
        motions = {1: motion(60), 2: motion(90)}

        def clip(self, clip_id):
            return self.motions[clip_id]

        def db(self):
            lib = self

            class Db:
                def clip_motion(self, clip_id):
                    return type("C", (), {"motion": lib.motions[clip_id], "source": "x"})()
            return Db()

    m = SequenceModel()
    m.append(1, "a", 0, 59, 30.0)
    m.append(2, "b", 0, 89, 30.0)
    m.do("move", 1, 1.5)  # overlaps the last 0.5 s (15 frames) of the first block
    c = ClipMotions(Lib()).compose(m.timeline)
    kinds = c.provenance.kind
    assert c.n_frames == 45 + 90 and c.fps == 30.0
    assert (kinds[:45] == 0).all() and (kinds[45:60] == 1).all() and (kinds[60:] == 0).all()
