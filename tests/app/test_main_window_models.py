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
    assert m.to_dict() == {"format": "sketchanim.sequence/1", "retrieved_only": False, "blocks": [
        {"clip_id": 1, "source": "a.bvh", "from_frame": 10, "to_frame": 39, "start": 0.0},
        {"clip_id": 2, "source": "b.bvh", "from_frame": 0, "to_frame": 59, "start": 1.0}]}
    m.move(1, 0)
    assert [x.clip_id for x in m.blocks] == [2, 1] and m.blocks[1].start == pytest.approx(1.0)
    m.remove(0)
    assert m.blocks[0].clip_id == 1 and m.blocks[0].start == 0.0
    assert len(events) == 4
    with pytest.raises(SequenceError, match="index 5"):
        m.remove(5)
    with pytest.raises(SequenceError, match="empty"):
        m.append(3, "c.bvh", 10, 5, 30.0)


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


def test_compose_aligns_blocks_and_resamples():
    from sketchanim.app.animation import compose

    rng = np.random.default_rng(0)
    clips = {1: rng.normal(size=(50, 18, 3)).astype(np.float32), 2: rng.normal(size=(120, 18, 3)).astype(np.float32)}
    m = SequenceModel()
    m.append(1, "a", 5, 24, 30.0)  # 20 frames
    m.append(2, "b", 0, 59, 60.0)  # 1 s at 60 fps -> 30 frames at 30 fps
    pos, fps, owner = compose(m.blocks, clips.__getitem__)
    assert fps == 30.0 and pos.shape == (50, 18, 3)
    assert (owner[:20] == 0).all() and (owner[20:] == 1).all()
    np.testing.assert_allclose(pos[:20], clips[1][5:25])
    # the second block starts where the first left off (horizontally), heights untouched
    np.testing.assert_allclose(pos[20, 0, [0, 2]], pos[19, 0, [0, 2]], atol=1e-6)
    np.testing.assert_allclose(pos[20:, :, 1], clips[2][0:60:2, :, 1], atol=1e-6)
    assert compose([], clips.__getitem__)[0].shape == (0, 18, 3)
